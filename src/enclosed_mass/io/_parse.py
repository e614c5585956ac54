"""Fast parsing of delimited numeric text into float arrays (private).

A compiled single pass over the bytes splits lines and fields and converts numbers;
Python only handles what the fast path refuses. Numbers with at most 19 significant
digits and a decimal exponent of at most 22 are converted exactly like ``float()``
(Clinger's fast path: one correctly rounded multiplication or division of two exact
doubles); any other token (more digits, a larger exponent, ``nan``/``inf``) is
converted by Python's ``float`` afterwards, so every value is bit-identical to
``float(token)``.
"""

from __future__ import annotations

import re

import numba
import numpy as np

from enclosed_mass.io.pressure_data import PressureFileError

__all__ = ["parse_numeric"]

_POW10 = np.array([10.0**k for k in range(23)])

# status codes of the kernel
_OK, _BAD_TOKEN, _FIELD_COUNT, _FULL = 0, 1, 2, 3


@numba.njit(cache=True, nogil=True)
def _kernel(buf, delim, keep, out, lines, slow, first_line):  # pragma: no cover - compiled
    """Parse ``buf`` (uint8) into ``out`` (rows x kept columns), file lines into ``lines``.

    delim: byte of the separator, or 0 for runs of spaces/tabs. keep[j]: output column
    of input field j, or -1. Returns (status, rows parsed, file line of the problem,
    field of the problem, token start, token end, number of slow tokens).
    slow[k] = (row, out column, start, end) of tokens left to Python.
    """
    n = buf.size
    ncols = keep.size
    nrows_max = out.shape[0]
    i = 0
    row = 0
    line = first_line
    nslow = 0
    while i < n:
        # skip leading blanks; blank and comment lines
        while i < n and (buf[i] == 32 or buf[i] == 9 or buf[i] == 13):
            i += 1
        if i >= n:
            break
        if buf[i] == 10:
            i += 1
            line += 1
            continue
        if buf[i] == 35:  # '#'
            while i < n and buf[i] != 10:
                i += 1
            i += 1
            line += 1
            continue
        if row >= nrows_max:
            return _FULL, row, line, 0, 0, 0, nslow
        lines[row] = line
        field = 0
        while True:
            # one field: skip blanks
            while i < n and (buf[i] == 32 or buf[i] == 9) and buf[i] != delim:
                i += 1
            start = i
            neg = False
            if i < n and (buf[i] == 43 or buf[i] == 45):
                neg = buf[i] == 45
                i += 1
            mant = np.uint64(0)
            nd = 0
            exp10 = 0
            any_digit = False
            while i < n and 48 <= buf[i] <= 57:
                any_digit = True
                if mant == 0 and buf[i] == 48:
                    i += 1
                    continue
                if nd < 19:
                    mant = mant * np.uint64(10) + np.uint64(buf[i] - 48)
                else:
                    exp10 += 1
                nd += 1
                i += 1
            if i < n and buf[i] == 46:  # '.'
                i += 1
                while i < n and 48 <= buf[i] <= 57:
                    any_digit = True
                    if mant == 0 and buf[i] == 48:
                        exp10 -= 1
                        i += 1
                        continue
                    if nd < 19:
                        mant = mant * np.uint64(10) + np.uint64(buf[i] - 48)
                        exp10 -= 1
                    nd += 1
                    i += 1
            is_slow = nd > 19
            if any_digit and i < n and (buf[i] == 101 or buf[i] == 69):  # e/E
                j = i + 1
                eneg = False
                if j < n and (buf[j] == 43 or buf[j] == 45):
                    eneg = buf[j] == 45
                    j += 1
                if j < n and 48 <= buf[j] <= 57:
                    e = 0
                    while j < n and 48 <= buf[j] <= 57:
                        if e < 100000:
                            e = e * 10 + (buf[j] - 48)
                        j += 1
                    exp10 += -e if eneg else e
                    i = j
                else:
                    i = j  # 'e' without digits: a bad token, caught below
                    any_digit = False
            end = i
            valid = any_digit
            if not any_digit:
                # letters (nan, inf, garbage): take the token to the next separator
                while i < n and buf[i] != 10 and buf[i] != 13 and buf[i] != delim and not (
                    delim == 0 and (buf[i] == 32 or buf[i] == 9)
                ):
                    i += 1
                end = i
                is_slow = end > start
                valid = end > start
            # after the token: blanks, then separator or end of line
            j0 = i
            while i < n and (buf[i] == 32 or buf[i] == 9 or buf[i] == 13) and buf[i] != delim:
                i += 1
            at_end = i >= n or buf[i] == 10
            glued = (not at_end) and ((delim == 0 and i == j0) or (delim != 0 and buf[i] != delim))
            if glued:
                # garbage glued to a number ("1.5x", "0x10"): a bad token
                while i < n and buf[i] != 10 and buf[i] != delim and not (
                    delim == 0 and (buf[i] == 32 or buf[i] == 9)
                ):
                    i += 1
                return _BAD_TOKEN, row, line, field, start, i, nslow
            if not valid:
                if at_end and field > 0 and delim != 0:
                    # a trailing separator: an empty last field, dropped if surplus
                    if field >= ncols:
                        break
                return _BAD_TOKEN, row, line, field, start, start, nslow
            if field < ncols and keep[field] >= 0:
                col = keep[field]
                if is_slow or mant >= np.uint64(9007199254740992) or exp10 > 22 or exp10 < -22:
                    if nslow < slow.shape[0]:
                        slow[nslow, 0] = row
                        slow[nslow, 1] = col
                        slow[nslow, 2] = start
                        slow[nslow, 3] = end
                    nslow += 1
                    out[row, col] = 0.0
                else:
                    v = float(mant)
                    if exp10 >= 0:
                        v = v * _POW10[exp10]
                    else:
                        v = v / _POW10[-exp10]
                    out[row, col] = -v if neg else v
            field += 1
            if at_end:
                break
            if delim != 0:
                i += 1  # past the separator
        if field != ncols:
            return _FIELD_COUNT, row, line, field, 0, 0, nslow
        row += 1
        i += 1  # past '\n'
        line += 1
    return _OK, row, line, 0, 0, 0, nslow


def _cleaned(data, start, delimiter):
    """``data`` without double quotes around numbers (``"1.0"``) and with rows of only
    empty fields (``,,``) made blank lines (skipped: their cycle is then short, a problem
    of that cycle), or None when there is neither. Only on the error path: a file of
    plain numbers is not scanned for them."""
    body = bytes(data[start:])
    new = body.replace(b'"', b"")
    if delimiter is not None:
        d = re.escape(delimiter.encode())
        new = re.sub(rb"(?m)^[ \t]*" + d + rb"[ \t\r" + d + rb"]*$", b"", new)
    return None if new == body else bytes(data[:start]) + new


def parse_numeric(
    source,
    data,
    *,
    delimiter,
    ncols,
    keep,
    first_line=1,
    names=None,
    expected="a number",
    max_rows=None,
    start=0,
    out=None,
    lines=None,
):
    """Parse numeric rows of ``data`` into floats.

    Parameters
    ----------
    source : str
        File name for messages.
    data : bytes
        Lines of numbers from offset ``start`` on (blank lines and lines starting with
        ``#`` are skipped); not copied.
    delimiter : str or None
        Field separator (one character), or None for runs of spaces and tabs.
    ncols : int
        Fields every row must have (a surplus empty field after a trailing separator
        is accepted).
    keep : sequence of int
        0-based fields to return, in this order.
    first_line : int
        1-based line number in the file of the first line of ``data``.
    names : sequence of str, optional
        Column names for messages, one per field.
    max_rows : int, optional
        Rows to allocate; default the number of lines.
    start : int
        Offset in ``data`` of the first line.
    out, lines : ndarray, optional
        Buffers to parse into (float64 (rows, len(keep)), int32 (rows,)), reused by a
        caller that parses block after block; views of them are returned.

    Returns
    -------
    values : ndarray [-], shape (n_rows, len(keep))
    lines : ndarray of int32, shape (n_rows,)
        1-based file line of each row.

    Raises
    ------
    PressureFileError
        A token that is not a number, or a row with another number of fields, naming
        the row (file line) and column. Numbers in double quotes are read, and a row of
        only empty fields is skipped like a blank line (see :func:`_cleaned`).
    """
    start = min(int(start), len(data))
    buf = np.frombuffer(data, dtype=np.uint8, offset=start) if start < len(data) else np.zeros(
        0, dtype=np.uint8
    )
    buf.setflags(write=False)  # bytes and bytearray alike: one compiled signature (_ufunc.kernel_array)
    keep_map = np.full(ncols, -1, dtype=np.int64)
    for k, j in enumerate(keep):
        keep_map[j] = k
    given = out is not None
    if given:
        nmax = min(out.shape[0], lines.shape[0])
    else:
        nmax = int(max_rows) if max_rows is not None else data.count(b"\n", start) + 1
        out = np.empty((nmax, len(keep)))
        lines = np.empty(nmax, dtype=np.int32)
    slow = np.zeros((256, 4), dtype=np.int64)
    d = np.uint8(0 if delimiter is None else ord(delimiter))
    while True:
        st, nrow, line, field, a, b, nslow = _kernel(buf, d, keep_map, out, lines, slow, first_line)
        if nslow > slow.shape[0]:
            slow = np.zeros((nslow, 4), dtype=np.int64)  # more slow tokens than room: redo
            continue
        break
    names = names or [f"field {j + 1}" for j in range(ncols)]

    def col(j):
        return f"{j + 1} ({names[j]})" if j < len(names) else str(j + 1)

    def again(cleaned):
        return parse_numeric(source, cleaned, delimiter=delimiter, ncols=ncols, keep=keep,
                             first_line=first_line, names=names, expected=expected,
                             max_rows=max_rows, start=start, out=out if given else None,
                             lines=lines if given else None)

    if st == _BAD_TOKEN and (cleaned := _cleaned(data, start, delimiter)) is not None:
        return again(cleaned)
    if st == _BAD_TOKEN:
        text = bytes(buf[a:b]).strip().decode("latin-1")
        got = f"{text[:40]!r} is not a number" if text else "empty cell"
        raise PressureFileError(source, f"{got}; expected {expected}", row=line, column=col(field))
    if st == _FIELD_COUNT:
        what = f"has {field} fields, expected {ncols} like the first row" + (
            " (truncated row?)" if field < ncols else ""
        )
        raise PressureFileError(source, what, row=line)
    if st == _FULL:
        raise PressureFileError(source, f"more than {nmax} data rows", row=line)
    for k in range(nslow):
        r, c, s0, s1 = (int(x) for x in slow[k])
        tok = bytes(buf[s0:s1]).decode("latin-1")
        try:
            out[r, c] = float(tok)
        except ValueError:
            if (cleaned := _cleaned(data, start, delimiter)) is not None:
                return again(cleaned)  # a quoted number, left to Python by the kernel
            raise PressureFileError(
                source,
                f"{tok[:40]!r} is not a number; expected {expected}",
                row=int(lines[r]),
                column=col(list(keep)[c]),
            ) from None
    if given:
        return out[:nrow], lines[:nrow]
    if nrow < nmax:
        # give back the rows allocated for blank lines (a copy only when it saves memory)
        out = out[:nrow].copy() if nrow < 0.9 * nmax else out[:nrow]
        lines = lines[:nrow].copy()
    return out, lines
