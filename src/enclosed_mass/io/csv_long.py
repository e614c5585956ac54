"""Format ``"csv-long"``: one sample per row, comma separated, with a header.

Columns (any order, extra columns ignored) are found by name, in the usual spellings
(:mod:`enclosed_mass.io.columns`: ``crank_angle_deg``, ``CAD``, ``Crank Angle [deg]``,
``theta``; ``pressure_bar``, ``p``, ``PCYL1 [bar]``, ``mean``, ``Zylinderdruck``;
``cycle``), the pressure unit from the name (``[bar]``, ``_kpa``, ``(MPa)``) or from a
units row under the header, else ``pressure_unit`` (default bar). ``columns=
"angle=NAME,pressure=NAME[,cycle=NAME]"`` names them when the header does not tell, and
``channel`` names the pressure column.

- crank angle [deg] (or [rad], converted), required;
- pressure, required;
- cycle, optional, integer cycle number; the rows of one cycle must be contiguous
  and every cycle must have the same angles, up to whole 720 deg cycles (angles may
  restart or count on from cycle to cycle).

Lines above the header (a metadata block: ``Date: ...``, ``Engine: ...``) are skipped
and named in ``PressureData.notes``: the header is the last line without numbers above
the first row of numbers.

Without a ``cycle`` column, consecutive 720 deg windows are cycles: the angle either
keeps increasing (-360..1079.8) or restarts each cycle (see
:func:`enclosed_mass.preprocessing.split_cycles`). Lines starting with ``#`` and blank
lines are ignored. :func:`write_long_csv` writes ``cycle,crank_angle_deg,pressure_bar``.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from enclosed_mass.physics.angles import CYCLE_DEG, from_internal
from enclosed_mass.io import _common as c
from enclosed_mass.io import _parse
from enclosed_mass.io._docstrings import fill_doc
from enclosed_mass.io.columns import choose_columns, is_unit_row
from enclosed_mass.io.long_table import assemble, column_label, skipped_note
from enclosed_mass.io.pressure_data import PressureData, PressureFileError
from enclosed_mass.io.quality import find_cycle_problems

__all__ = [
    "read_csv_long",
    "iter_csv_long_chunks",
    "write_long_csv",
    "ANGLE_COLUMN",
    "PRESSURE_COLUMNS",
]

ANGLE_COLUMN = "crank_angle_deg"
PRESSURE_COLUMNS = {
    "pressure_pa": "Pa",
    "pressure_kpa": "kPa",
    "pressure_bar": "bar",
    "pressure_mpa": "MPa",
    "pressure_psi": "psi",
    "pressure": None,
}
"""Canonical pressure column names and the unit they state (None: not stated); any
spelling :mod:`enclosed_mass.io.columns` recognises is read too."""

_HEADER_SCAN_LINES = 1000  # lines searched for the header above the first data row
_BLOCK = 1 << 22
_READ_BLOCK = 1 << 20  # whole-file reads: small blocks keep the transient copies small


@dataclass(frozen=True)
class _Layout:
    names: list
    ja: int
    jp: int
    jc: int | None
    unit: str
    angle_factor: float
    notes: tuple


def csv_fields(text, delimiter=","):
    """Fields of a line separated by ``delimiter`` (a comma), blanks and quotes stripped."""
    return [t.strip().strip("\"'").strip() for t in text.split(delimiter)]


def header_fields(text, delimiter=","):
    """:func:`csv_fields` of a header (or units) line, without the empty fields of a
    trailing separator."""
    fields = csv_fields(text, delimiter)
    while len(fields) > 1 and not fields[-1]:
        fields.pop()
    return fields


def is_number(token) -> bool:
    """True when ``float`` reads the token (``nan`` and ``inf`` included)."""
    try:
        float(token)
    except ValueError:
        return False
    return True


def is_numeric_row(fields) -> bool:
    """Two or more fields, all numbers (a data row; a trailing empty field is allowed)."""
    while len(fields) > 2 and not fields[-1]:
        fields = fields[:-1]  # trailing comma
    return len(fields) >= 2 and all(is_number(t) for t in fields)


def find_header(data, final, fields=csv_fields):
    """(header, header line, offset after header [and units row], units, skipped lines).

    The header is the last line before the first all-numeric row whose fields are all
    non-numeric (lines between them are broken data rows, reported by the parser); a
    units row directly under the header (every cell a unit, or every cell blank) is taken
    as units. Lines above the header are a metadata block. None if more data is needed
    to decide; without any numeric row, the first line is the header. ``fields(text)``
    splits a line into its fields (default: comma separated).
    """
    seen = []  # (text, line, offset after it) of the lines above the first numeric row
    pos, line = 0, 1
    numeric = False
    while len(seen) < _HEADER_SCAN_LINES:
        text, ln, after = c.first_line(data, pos, line)
        if text is None:
            if not final:
                return None
            break
        if after > len(data) and not final:
            return None  # an incomplete line: more data needed
        if is_numeric_row(fields(text)):
            numeric = True
            break
        seen.append((text, ln, after))
        pos, line = after, ln + 1
    if not seen:
        return (None, line, 0, None, []) if numeric else None
    h = 0
    for k in range(len(seen) - 1, -1, -1):
        f = fields(seen[k][0])
        # without a row of numbers (a header-only file) the header has two names at least
        if (numeric or len(f) >= 2) and any(f) and not any(is_number(t) for t in f if t):
            h = k
            break
    units = None
    cells = fields(seen[h][0])
    if h > 0 and is_unit_row(cells) and len(fields(seen[h - 1][0])) == len(cells):
        units = cells
        h -= 1
    elif h + 1 < len(seen) and not any(below := fields(seen[h + 1][0])) and len(below) == len(cells):
        units = below  # an empty units row
    body = seen[h + 1][2] if units is not None else seen[h][2]
    return seen[h][0], seen[h][1], body, units, [t for t, _, _ in seen[:h]]


def _layout(source, header, header_row, units, skipped, pressure_unit, channel, columns):
    names = header_fields(header)
    if len(names) < 2:
        raise PressureFileError(
            source,
            f"header has fewer than two columns; expected e.g. '{ANGLE_COLUMN},pressure_bar'",
            row=header_row,
        )
    ch = choose_columns(source, names, units=units, columns=columns, channel=channel,
                        row=header_row)
    unit = c.resolve_unit(source, ch.unit, pressure_unit, column_label(ch.pressure, names))
    notes = ((skipped_note(skipped),) if skipped else ()) + ch.notes
    return _Layout(names, ch.angle, ch.pressure, ch.cycle, unit, ch.angle_factor, notes)


@fill_doc
def read_csv_long(path, *, convention="tdc0", pressure_unit=None, channel=None,
                  columns=None, angle_offset_deg=None) -> PressureData:
    """Read a long-format CSV pressure file.

    Parameters
    ----------
    %(file_parameters)s
    channel : str, optional
        Name of the pressure column, when several are present or it has another name.
    %(columns)s
    %(angle_offset)s

    %(returns)s
        ``notes`` names a skipped metadata block.

    %(raises)s
        Missing or unrecognised header (listing the columns found), truncated or
        non-numeric rows, non-finite angles or cycle numbers, non-increasing angles
        within a cycle, a cycle longer than the others or with other angles, implausible
        median peak pressure (wrong unit).
        %(cycle_problems)s
    """
    source = str(path)
    c.check_convention_arg(source, convention)
    with _open(source, path) as fh:
        n_max = _count_lines(fh)
        lay, blocks = _start(source, fh, _READ_BLOCK, pressure_unit, channel, columns)
        # the columns are filled block by block into arrays allocated once: no copy of
        # the file's bytes and no growing lists (peak memory ~ 30 bytes per sample)
        angle, raw = np.empty(n_max), np.empty(n_max)
        cycle = np.empty(n_max) if lay.jc is not None else None
        lines = np.empty(n_max, dtype=np.int32)
        buf = None
        r = 0
        for part, line in blocks:
            need = part.count(b"\n") + 1
            if buf is None or buf[0].shape[0] < need:
                buf = (np.empty((need, 3 if lay.jc is not None else 2)),
                       np.empty(need, dtype=np.int32))
            a, p, cyc, ln = _parse_rows(source, part, line, lay, buf)
            m = a.size
            angle[r : r + m], raw[r : r + m], lines[r : r + m] = a, p, ln
            if cycle is not None:
                cycle[r : r + m] = cyc
            r += m
        del buf
    if r == 0:
        raise PressureFileError(source, "no data rows after the header")
    for arr in (angle, raw, cycle, lines):
        if arr is not None:
            arr.resize(r, refcheck=False)  # in place: nothing else refers to them yet
    return assemble(source, angle, raw, cycle, lines, lay.names, lay.ja, lay.jp, lay.jc,
                    lay.unit, convention, notes=lay.notes, angle_offset_deg=angle_offset_deg)


def _count_lines(fh) -> int:
    """Newlines in the file + 1 (an upper bound of its data rows); rewinds it."""
    n = 1
    while True:
        block = fh.read(_BLOCK)
        if not block:
            break
        n += block.count(b"\n")
    fh.seek(0)
    return n


def _open(source, path):
    """The file opened for reading; a non-regular one (a pipe) is read once, into memory."""
    if not Path(path).is_file():
        _, data = c.read_bytes(path)  # raises the reader's message (missing, directory, ...)
        return io.BytesIO(data)
    try:
        return open(path, "rb")
    except OSError as exc:
        raise PressureFileError(source, f"cannot be read: {exc.strerror or exc}") from None


def _start(source, fh, block_bytes, pressure_unit, channel, columns):
    """Layout of the file's header and a generator of its parsed data blocks."""
    head = b""
    while True:
        more = fh.read(block_bytes)
        head += more
        if head.find(b"\x00") >= 0:
            nul = head.find(b"\x00")
            raise PressureFileError(
                source, f"binary content (NUL byte at offset {nul}); expected a text file"
            )
        found = find_header(head, final=not more)
        if found is not None or not more:
            break
    if not head.strip():
        raise PressureFileError(source, "file is empty; expected crank angle and pressure data")
    if found is None or found[0] is None:
        raise PressureFileError(
            source, f"no header row; expected e.g. '{ANGLE_COLUMN},pressure_bar'",
            row=None if found is None else found[1],
        )
    header, header_row, body, units, skipped = found
    lay = _layout(source, header, header_row, units, skipped, pressure_unit, channel, columns)
    line = header_row + 1 + (1 if units is not None else 0)
    return lay, _blocks(source, fh, head[body:], line, lay, block_bytes)


def _blocks(source, fh, carry, line, lay, block_bytes):
    """(bytes, file line of its first line) of each block of whole lines."""
    eof = False
    while not eof:
        block = fh.read(block_bytes)
        eof = not block
        buf = carry + block
        cut = len(buf) if eof else buf.rfind(b"\n") + 1
        if cut <= 0 and not eof:
            carry = buf
            continue
        part, carry = buf[:cut], buf[cut:]
        del buf, block
        if part.find(b"\x00") >= 0:
            raise PressureFileError(source, "binary content (NUL byte); expected a text file")
        if part:
            yield part, line
        line += part.count(b"\n")
        del part


def _parse_rows(source, data, first_line, lay, buf=None):
    """Angle [deg], pressure, cycle (or None) and file lines of the data rows in ``data``.

    With ``buf`` (float and int32 buffers) the values are views of it; else contiguous
    arrays of their own.
    """
    names, ja, jp, jc = lay.names, lay.ja, lay.jp, lay.jc
    use = [ja, jp] + ([jc] if jc is not None else [])
    values, lines = _parse.parse_numeric(
        source,
        data,
        delimiter=",",
        ncols=len(names),
        keep=use,
        first_line=first_line,
        names=names,
        expected="a finite number",
        out=None if buf is None else buf[0],
        lines=None if buf is None else buf[1],
    )
    c.check_finite(
        source, values, lines, [j + 1 for j in use], [names[j] for j in use],
        "a finite number", nonfinite_ok=(1,),
    )
    if lay.angle_factor != 1.0:
        values[:, 0] *= lay.angle_factor
    if buf is not None:
        return values[:, 0], values[:, 1], values[:, 2] if jc is not None else None, lines
    cols = [np.array(values[:, k]) for k in range(values.shape[1])]  # the block is freed
    return cols[0], cols[1], cols[2] if jc is not None else None, lines


def _cycle_starts(angle, cycle):
    """0-based rows where a cycle starts (row 0 included), as :func:`read_csv_long` splits."""
    if cycle is not None:
        return np.flatnonzero(np.r_[True, cycle[1:] != cycle[:-1]])
    d = np.diff(angle)
    restart = np.flatnonzero(d < 0) + 1
    bounds = np.r_[0, restart, angle.size]
    starts = [0]
    for a, b in zip(bounds[:-1], bounds[1:]):
        seg = angle[a:b]
        if a > 0:
            starts.append(a)
        if seg.size and seg[-1] - seg[0] > CYCLE_DEG * (1 + 1e-12):
            k = np.floor((seg - seg[0]) / CYCLE_DEG + 1e-9)
            starts.extend((a + np.flatnonzero(np.diff(k)) + 1).tolist())
    return np.asarray(starts, dtype=np.int64)


def iter_csv_long_chunks(
    path,
    cycles_per_chunk,
    *,
    convention="tdc0",
    pressure_unit=None,
    channel=None,
    columns=None,
    angle_offset_deg=None,
    block_bytes=_BLOCK,
):
    """Read a long-format CSV file as consecutive chunks of whole cycles.

    The file is read in blocks of ``block_bytes``; memory is bounded by one chunk and
    one block, not by the file (a record of 1e6 cycles streams in constant memory).
    Cycles, their grid, problems and errors are as in :func:`read_csv_long`; every
    chunk has the first chunk's grid (a short cycle is NaN-padded to it).

    Parameters
    ----------
    path : str or Path
    cycles_per_chunk : int
        Cycles per yielded chunk (the last chunk may have fewer).
    convention, pressure_unit, channel, columns, angle_offset_deg
        As in :func:`read_csv_long`.
    block_bytes : int
        Bytes read at a time.

    Yields
    ------
    PressureData
        ``cycles_per_chunk`` cycles each, cycle ids continuing across chunks.

    %(raises)s
        As :func:`read_csv_long`; a problem found in a later part of the file is raised
        after the chunks before it were yielded. A cycle number reappearing in a later
        chunk is not detected (only within a chunk).
    """
    source = str(path)
    c.check_convention_arg(source, convention)
    k = int(cycles_per_chunk)
    if k < 1 or k != cycles_per_chunk:
        raise PressureFileError(
            source, f"cycles_per_chunk must be an integer >= 1, got {cycles_per_chunk!r}"
        )
    with _open(source, path) as fh:
        lay, blocks = _start(source, fh, block_bytes, pressure_unit, channel, columns)
        pend = None  # (angle, raw, cycle, lines) not yet emitted
        state = {"ref": None, "a0": None, "done": 0}
        for part, line in blocks:
            new = _parse_rows(source, part, line, lay)
            if not new[0].size:
                continue
            pend = new if pend is None else tuple(
                None if a is None else np.concatenate([a, b]) for a, b in zip(pend, new)
            )
            chunks, pend = _split_chunks(pend, k, eof=False)
            for rows in chunks:
                yield _chunk(source, rows, lay, convention, state, angle_offset_deg)
        if pend is not None:
            for rows in _split_chunks(pend, k, eof=True)[0]:
                yield _chunk(source, rows, lay, convention, state, angle_offset_deg)
        if state["done"] == 0:
            raise PressureFileError(source, "no data rows after the header")


def _split_chunks(pend, k, eof):
    """Rows of whole ``k``-cycle chunks from the pending rows, and the rows left over."""
    chunks = []
    while pend is not None and pend[0].size:
        starts = _cycle_starts(pend[0], pend[2])
        if starts.size > k:
            n_rows = int(starts[k])
        elif eof:
            n_rows = pend[0].size
        else:
            break
        chunks.append(tuple(None if a is None else a[:n_rows] for a in pend))
        pend = tuple(None if a is None else a[n_rows:] for a in pend)
    return chunks, pend


def _chunk(source, rows, lay, convention, state, angle_offset_deg):
    angle, raw, cycle, lines = rows
    names, ja, jp, jc, unit = lay.names, lay.ja, lay.jp, lay.jc, lay.unit
    if state["a0"] is None:
        state["a0"] = float(angle[0])
    # later chunks of a record counting on: back to the first cycle's angles
    shift = np.round((angle[0] - state["a0"]) / CYCLE_DEG) * CYCLE_DEG
    if shift:
        angle = angle - shift
    d = assemble(source, angle, np.array(raw), cycle, lines, names, ja, jp, jc, unit, convention,
                 notes=lay.notes, angle_offset_deg=angle_offset_deg)
    ref = state["ref"]
    if ref is None:
        state["ref"] = ref = d.theta
    ids = d.cycle_ids if jc is not None else d.cycle_ids + state["done"]
    theta, p, problems = d.theta, d.pressure, d.cycle_problems
    if theta.size != ref.size or np.any(np.abs(theta - ref) > 1e-9):
        idx = np.clip(np.searchsorted(ref, theta - 1e-9), 0, ref.size - 1)
        if theta.size > ref.size or np.any(np.abs(ref[idx] - theta) > 1e-9):
            raise PressureFileError(
                source,
                f"cycles {ids[0]}..{ids[-1]} have crank angles {np.rad2deg(theta[0]):.10g}..."
                f"{np.rad2deg(theta[-1]):.10g} deg in {theta.size} samples, not on the grid of "
                f"the first cycles ({ref.size} samples); expected the same angles in every cycle",
            )
        full = np.full((p.shape[0], ref.size), np.nan)
        full[:, idx] = p
        p = full  # every cycle of this chunk is short of the grid
        problems = find_cycle_problems(
            from_internal(ref, convention), p, np.full(p.shape[0], theta.size)
        )
        theta = ref
    state["done"] += d.n_cycles
    return PressureData(
        theta=theta, pressure=p, cycle_ids=ids, source=source, convention=convention,
        cycle_problems=problems, source_unit=unit, notes=d.notes,
    )


def write_long_csv(path, data: PressureData, convention="tdc0") -> Path:
    """Write pressure data as ``cycle,crank_angle_deg,pressure_bar`` (one sample per row).

    Parameters
    ----------
    path : str or Path
        Output file (overwritten).
    data : PressureData
    convention : str
        Angle convention of the written angles, ``"tdc0"`` or ``"paper"``; read the
        file back with the same convention.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    ValueError
        Unknown convention.
    """
    angle = from_internal(data.theta, convention)
    n = data.n_samples
    table = np.column_stack(
        [
            np.repeat(data.cycle_ids, n),
            np.tile(angle, data.n_cycles),
            data.pressure.ravel() / 1e5,
        ]
    )
    from enclosed_mass.output_files import atomic_writer

    path = Path(path)
    # 12 significant digits: round-trips to ~1e-12 relative, far below sensor noise
    with atomic_writer(path, "pressure file") as f:
        np.savetxt(
            f,
            table,
            fmt=["%d", "%.12g", "%.12g"],
            delimiter=",",
            header="cycle,crank_angle_deg,pressure_bar",
            comments="",
        )
    return path
