"""Helpers shared by the pressure-file readers (private).

csv-long and wide-text are parsed by the compiled parser of :mod:`._parse` (one pass over
the bytes); indicating-csv (decimal comma, blank cycle cells) is split line by line and
converted column-wise by numpy, with a cell-by-cell pass only after a failure, to name
the offending cell.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from enclosed_mass.physics.angles import CONVENTIONS, CYCLE_DEG, check_convention, to_internal
from enclosed_mass.io.pressure_data import PressureData, PressureFileError, first_not_increasing
from enclosed_mass.io.quality import cycle_peaks, find_cycle_problems
from enclosed_mass.preprocessing import CycleSplitError, split_cycles

PSI = 6894.757293168361
"""One pound-force per square inch [Pa]."""

PRESSURE_UNITS = {"Pa": 1.0, "kPa": 1e3, "bar": 1e5, "MPa": 1e6, "psi": PSI, "mbar": 1e2}
"""Accepted pressure units and their factor to Pa."""

TYPICAL_PEAK_BAR = 50.0
"""Peak pressure [bar] of a typical fired or motored cycle: units that make a trace
plausible are named in the order of their peak's distance (log) to it."""

PLAUSIBLE_PEAK_BAR = (2.0, 300.0)
"""Range [bar] a cycle's peak pressure must fall in after unit conversion."""

_UNIT_LOOKUP = {u.lower(): u for u in PRESSURE_UNITS}


def canonical_unit(unit, source) -> str:
    """Canonical spelling of a pressure unit (case-insensitive) or PressureFileError."""
    key = str(unit).strip().strip("[]()").strip().lower()
    if key not in _UNIT_LOOKUP:
        raise PressureFileError(
            source, f"unknown pressure unit {unit!r}; expected one of {', '.join(PRESSURE_UNITS)}"
        )
    return _UNIT_LOOKUP[key]


def resolve_unit(source, stated, requested, where=None) -> str:
    """Unit stated by the file wins; an explicit different request is an error."""
    req = None if requested is None else canonical_unit(requested, source)
    if stated is not None and req is not None and stated != req:
        raise PressureFileError(
            source,
            f"the file states pressure in {stated} but pressure_unit={requested!r} was "
            "given; omit pressure_unit or fix the file",
            column=where,
        )
    return stated or req or "bar"


def optional_import(fmt, source):
    """Import the optional dependency of a format, or a one-line error naming the install."""
    import importlib

    from enclosed_mass.file_formats import EXTRAS

    module, package, extra = EXTRAS[fmt]
    try:
        return importlib.import_module(module)
    except ImportError:
        raise PressureFileError(
            source,
            f"format {fmt!r} needs the optional dependency {package}: "
            f"pip install 'enclosed-mass[{extra}]' (or pip install {package})",
        ) from None


def angle_offset(source, value) -> float:
    """``angle_offset_deg`` as a float [deg], or PressureFileError if it is not finite."""
    try:
        off = float(value)
    except (TypeError, ValueError):
        off = float("nan")
    if not np.isfinite(off):
        raise PressureFileError(source, f"angle_offset_deg must be finite [deg], got {value!r}")
    return off


def file_angles(source, angle, convention, column, offset_deg=None):
    """The file's crank angles [deg] plus ``angle_offset_deg``, checked against the
    convention (:func:`check_angles`), and the notes saying what was shifted.

    The one place where every reader that reads its angle from a column applies
    ``angle_offset_deg`` [deg]: before the convention check, so that a 0..720 deg record
    with firing TDC at 0 is read as tdc0 with an offset of -720 deg.
    """
    notes = ()
    if offset_deg is not None:
        off = angle_offset(source, offset_deg)
        if off:
            angle = angle + off
            notes = (f"crank angles shifted by {off:+g} deg (angle_offset_deg): read as "
                     f"{angle.min():.6g}..{angle.max():.6g} deg ({convention})",)
    check_angles(source, angle, convention, column)
    return angle, notes


def check_convention_arg(source, convention) -> None:
    if convention not in CONVENTIONS:
        raise PressureFileError(
            source,
            f"unknown angle convention {convention!r}; expected one of {CONVENTIONS} "
            "('tdc0': firing TDC at 0 deg; 'paper': firing TDC at 360 deg)",
        )


def unreadable(source: str, exc: OSError) -> PressureFileError:
    """The reader's error for a file the system cannot open or read."""
    if isinstance(exc, FileNotFoundError):
        return PressureFileError(source, "file not found")
    if isinstance(exc, IsADirectoryError):
        return PressureFileError(source, "is a directory; expected a pressure file")
    return PressureFileError(source, f"cannot be read: {exc.strerror or exc}")


def read_bytes(path) -> tuple[str, bytes]:
    source = str(path)
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise unreadable(source, exc) from None
    if not data or data.isspace():  # no copy of the file, unlike strip()
        raise PressureFileError(source, "file is empty; expected crank angle and pressure data")
    return source, data


HEAD_BYTES = 1 << 20
"""Bytes a binary reader looks at before its library opens the file (as format detection)."""


def read_head(path, n: int = HEAD_BYTES) -> tuple[str, bytes]:
    """File name and the first ``n`` bytes of a binary file, with :func:`read_bytes`'s errors
    (unreadable, empty or only whitespace) but without reading the whole file into memory:
    the format's library reads it."""
    source = str(path)
    try:
        with open(path, "rb") as f:
            head = f.read(n)
            blank = not head or head.isspace()
            while blank and (more := f.read(n)):  # whitespace so far: the rest decides
                blank = more.isspace()
    except OSError as exc:
        raise unreadable(source, exc) from None
    if blank:
        raise PressureFileError(source, "file is empty; expected crank angle and pressure data")
    return source, head


def decode_text(data) -> str:
    """Text of a file's bytes: UTF-8 (BOM dropped), else Latin-1 as exported by Windows tools."""
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        return data.decode("latin-1")


def read_numeric_bytes(path) -> tuple[str, bytes]:
    """File name and raw bytes of a text file (NUL bytes are an error)."""
    source, data = read_bytes(path)
    nul = data.find(b"\x00")
    if nul >= 0:
        raise PressureFileError(
            source, f"binary content (NUL byte at offset {nul}); expected a text file"
        )
    return source, data


def first_line(data, start=0, line=1, comment=b"#"):
    """(text, line number, offset after it) of the first non-blank, non-comment line.

    ``text`` is None when there is none. Decoded as UTF-8 (BOM dropped), else Latin-1.
    """
    n = len(data)
    i = start
    while i < n:
        j = data.find(b"\n", i)
        j = n if j < 0 else j
        raw = bytes(data[i:j])
        if i == 0 and raw.startswith(b"\xef\xbb\xbf"):
            raw = raw[3:]
        s = raw.strip()
        if s and not (comment and s.startswith(comment)):
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError:
                text = raw.decode("latin-1")
            return text.rstrip("\r"), line, j + 1
        i = j + 1
        line += 1
    return None, line, n


def data_lines(text, comment="#") -> tuple[list[int], list[str]]:
    """Non-blank, non-comment lines with their 1-based line numbers."""
    rows, lines = [], []
    for i, line in enumerate(text.split("\n"), start=1):
        s = line.strip()
        if not s or (comment and s.startswith(comment)):
            continue
        rows.append(i)
        lines.append(line.rstrip("\r"))
    return rows, lines


def split_fields(source, lines, rows, delimiter, ncols=None, min_cols=2, what="") -> np.ndarray:
    """Fields of each line as a 2D str array; every row must have ``ncols`` fields.

    Surplus trailing fields that are blank (a trailing delimiter) are dropped.
    """
    tokens = [ln.split(delimiter) for ln in lines]
    lens = np.fromiter(map(len, tokens), dtype=np.int64, count=len(tokens))
    if ncols is None:
        ncols = int(lens[0])
        while ncols > 1 and delimiter is not None and not tokens[0][ncols - 1].strip():
            ncols -= 1
    if ncols < min_cols:
        raise PressureFileError(
            source,
            f"has {ncols} column(s); expected at least {min_cols}{what}",
            row=rows[0],
        )
    for i in np.flatnonzero(lens > ncols):
        extra = tokens[i][ncols:]
        if any(t.strip() for t in extra):
            raise PressureFileError(
                source, f"has {lens[i]} fields, expected {ncols} like the first row", row=rows[i]
            )
        tokens[i] = tokens[i][:ncols]
    short = np.flatnonzero(lens < ncols)
    if short.size:
        i = int(short[0])
        raise PressureFileError(
            source,
            f"has {lens[i]} fields, expected {ncols} like the first row (truncated row?)",
            row=rows[i],
        )
    return np.array(tokens, dtype=str).reshape(len(tokens), ncols)


def to_float(
    source, cells, rows, columns, names, expected="a finite number", nonfinite_ok=()
) -> np.ndarray:
    """Convert a 2D str array to float, naming the first bad or non-finite cell.

    Columns (0-based positions in ``cells``) listed in ``nonfinite_ok`` may hold NaN or
    inf (pressure: a problem of its cycle, not of the file).
    """
    try:
        values = cells.astype(float)
    except ValueError:
        values = None
    if values is None:
        first = None
        for j in range(cells.shape[1]):
            try:
                cells[:, j].astype(float)
                continue
            except ValueError:
                pass
            for i, cell in enumerate(cells[:, j]):
                try:
                    float(cell)
                except ValueError:
                    if first is None or i < first[0]:
                        first = (i, j)
                    break
        i, j = first if first is not None else (0, 0)
        cell = cells[i, j].strip()
        got = f"{cell[:40]!r} is not a number" if cell else "empty cell"
        raise PressureFileError(
            source,
            f"{got}; expected {expected}",
            row=rows[i],
            column=f"{columns[j]} ({names[j]})",
        )
    check_finite(source, values, rows, columns, names, expected, nonfinite_ok, cells)
    return values


def check_finite(source, values, rows, columns, names, expected, nonfinite_ok=(), cells=None):
    """The first non-finite value outside the ``nonfinite_ok`` columns is an error."""
    first = None
    for j in range(values.shape[1]):
        if j in nonfinite_ok:
            continue
        bad = ~np.isfinite(values[:, j])
        if bad.any():
            i = int(np.argmax(bad))
            if first is None or i < first[0]:
                first = (i, j)
    if first is not None:
        i, j = first
        text = cells[i, j].strip() if cells is not None else repr(float(values[i, j]))
        raise PressureFileError(
            source,
            f"value {text!r} is not finite; expected {expected}",
            row=rows[i],
            column=f"{columns[j]} ({names[j]})",
        )


def check_increasing(source, angle, rows, column) -> None:
    i = first_not_increasing(angle)
    if i is not None:
        raise PressureFileError(
            source,
            f"crank angle {angle[i]:.10g} deg does not increase from {angle[i - 1]:.10g} deg "
            f"(row {rows[i - 1]}); expected strictly increasing angles",
            row=rows[i],
            column=column,
        )


_RAD_CYCLE = np.deg2rad(CYCLE_DEG)  # one cycle in rad: 12.57


def check_angles(source, angle, convention, column) -> None:
    """Stated convention must fit the file's angles [deg]; radians read as deg are refused.

    A whole record within +-4*pi that spans about 4*pi (one 720 deg cycle in rad) is a
    file in rad whose unit was not stated: read as deg it would be a 12.6 deg window.
    """
    lim = _RAD_CYCLE * 1.001  # deg data pass on their maximum alone: one pass, no minimum
    if angle.size >= 10 and (hi := float(angle.max())) <= lim \
            and (lo := float(angle.min())) >= -lim and hi - lo >= 0.95 * _RAD_CYCLE:
        raise PressureFileError(
            source,
            f"crank angles span only {lo:.4g}..{hi:.4g} deg, which is one 720 deg cycle in "
            "radians: the angles are probably in rad; state the unit (a unit 'rad' in the "
            "name, 'CA_rad' or 'CA [rad]', a units row, or a 'unit' attribute 'rad') or convert "
            "them to deg",
            column=column,
        )
    try:
        check_convention(angle, convention)
    except ValueError as exc:
        raise PressureFileError(source, str(exc), column=column) from None


def split_continuous(source, angle, pressure, rows, column):
    """Cycles of a long record without cycle numbers (angles restart or run on).

    Returns (grid [deg], pressure (n_cycles, n_samples), samples present per cycle):
    a short cycle (e.g. the truncated last one) is NaN-padded, not an error.
    """
    if angle.size < 2:
        raise PressureFileError(
            source, f"has {angle.size} data row(s); expected at least 2 crank angles", column=column
        )
    try:
        grid, p, present = split_cycles(
            np.deg2rad(angle), pressure, cycle_length=np.deg2rad(CYCLE_DEG), pad_short=True
        )
    except CycleSplitError as exc:
        msg = str(exc).split(": ", 1)[-1]
        raise PressureFileError(source, msg, row=rows[exc.index], column=column) from None
    return np.rad2deg(grid), p, present


def _first_true(mask_of, n, block=1 << 20):
    """First index where ``mask_of(a, b)`` (the mask of elements a..b-1) is True, or None;
    evaluated block by block so that no temporary is as large as the data."""
    for a in range(0, n, block):
        m = mask_of(a, min(a + block, n))
        if m.any():
            return a + int(np.argmax(m))
    return None


def group_by_cycle(source, cycle, angle, pressure, rows, cycle_column, angle_column):
    """Rows grouped by a cycle-number column into (angle grid, pressure 2D, ids, present).

    The common grid is that of the most frequent cycle length (the longest of equally
    frequent ones); a shorter cycle whose angles lie on it is NaN-padded (``present``
    counts its real samples); a longer one, or angles off the grid, is an error.
    """
    i = _first_true(lambda a, b: (cycle[a:b] != np.round(cycle[a:b]))
                    | (np.abs(cycle[a:b]) > 2**53), cycle.size)
    if i is not None:
        raise PressureFileError(
            source,
            f"cycle number {cycle[i]:g} is not an integer of at most 2**53",
            row=rows[i],
            column=cycle_column,
        )
    # integers of at most 2**53 compare exactly as floats: no int64 copy of the column
    same = cycle[1:] == cycle[:-1]
    starts = np.flatnonzero(np.r_[True, ~same])
    ids = cycle[starts].astype(np.int64)
    uniq, first = np.unique(ids, return_index=True)
    if uniq.size != ids.size:
        seen = np.zeros(ids.size, dtype=bool)
        seen[first] = True
        k = int(np.argmin(seen))
        raise PressureFileError(
            source,
            f"cycle {ids[k]} appears again after other cycles; expected the rows of each "
            "cycle to be contiguous",
            row=rows[starts[k]],
            column=cycle_column,
        )
    i = _first_true(lambda a, b: same[a:b] & (angle[a + 1 : b + 1] <= angle[a:b]), same.size)
    if i is not None:
        i += 1
        check_increasing(source, angle[i - 1 : i + 1], rows[i - 1 : i + 1], angle_column)
    stops = np.r_[starts[1:], cycle.size]
    lengths = stops - starts
    vals, counts = np.unique(lengths, return_counts=True)
    n = int(vals[counts == counts.max()].max())
    r = int(np.argmax(lengths == n))
    longer = np.flatnonzero(lengths > n)
    if longer.size:
        k = int(longer[0])
        raise PressureFileError(
            source,
            f"cycle {ids[k]} has {lengths[k]} rows, expected {n} like cycle {ids[r]} "
            "(the most frequent length)",
            row=rows[starts[k]],
            column=cycle_column,
        )
    ref = angle[starts[r] : stops[r]]
    full = lengths == n
    tol = 1e-6 * max(1.0, float(np.abs(ref).max()))
    fs = starts[full]
    a2 = angle[fs[:, None] + np.arange(n)[None, :]] if not full.all() else angle.reshape(-1, n)
    # cycles may count on (cycle 2 at 360..1080): remove whole cycles first
    turns = np.round((a2[:, :1] - ref[0]) / CYCLE_DEG) * CYCLE_DEG
    step = max(1, (1 << 20) // n)  # cycles compared at a time: small temporaries
    for a in range(0, a2.shape[0], step):
        off = np.abs(a2[a : a + step] - turns[a : a + step] - ref) > tol
        if off.any():
            break
    if off.any():
        c, j = (int(k) for k in np.argwhere(off)[0])
        c += a
        kc = int(np.flatnonzero(full)[c])
        raise PressureFileError(
            source,
            f"cycle {ids[kc]} has crank angle {a2[c, j]:.10g} deg where cycle "
            f"{ids[r]} has {ref[j]:.10g} deg; expected the same angles in every cycle "
            f"(up to whole {CYCLE_DEG:g} deg cycles)",
            row=rows[fs[c] + j],
            column=angle_column,
        )
    del a2
    if full.all():
        return ref.copy(), pressure.reshape(ids.size, n), ids, lengths
    p = np.full((ids.size, n), np.nan)
    p[full] = pressure[fs[:, None] + np.arange(n)[None, :]]
    for k in np.flatnonzero(~full):
        a, b = starts[k], stops[k]
        seg = angle[a:b]
        seg = seg - np.round((seg[0] - ref[0]) / CYCLE_DEG) * CYCLE_DEG
        idx = np.clip(np.searchsorted(ref, seg - tol), 0, n - 1)
        miss = np.abs(ref[idx] - seg) > tol
        if miss.any():
            j = int(np.argmax(miss))
            raise PressureFileError(
                source,
                f"cycle {ids[k]} (short: {b - a} of {n} rows) has crank angle "
                f"{angle[a + j]:.10g} deg, which is not on the grid of cycle {ids[r]}; "
                "expected the same angles in every cycle",
                row=rows[a + j],
                column=angle_column,
            )
        p[k, idx] = pressure[a:b]
    return ref.copy(), p, ids, lengths


def check_plausible(source, raw, unit, ids, column=None) -> None:
    """The median cycle peak must be 2..300 bar; otherwise suggest the unit that fits.

    A single cycle outside the range is not the file's problem but the cycle's (a spike
    or a dropout, see :mod:`enclosed_mass.io.quality`).
    """
    with np.errstate(over="ignore", invalid="ignore"):
        _check_plausible(source, raw, unit, ids, column)


def _check_plausible(source, raw, unit, ids, column):
    lo, hi = PLAUSIBLE_PEAK_BAR
    peaks = cycle_peaks(raw)
    has = np.isfinite(peaks)
    if not has.any():
        raise PressureFileError(
            source, "no cycle has a single finite pressure value", column=column
        )
    peak_raw = peaks[has]
    med_raw = float(np.median(peak_raw))
    med_bar = med_raw * PRESSURE_UNITS[unit] / 1e5
    if lo <= med_bar <= hi:
        return
    fits = []
    for u, f in PRESSURE_UNITS.items():
        b = med_raw * f / 1e5
        if u != unit and lo <= b <= hi:
            fits.append((u, b))
    fits.sort(key=lambda ub: abs(np.log(ub[1] / TYPICAL_PEAK_BAR)))
    if fits:
        hint = "; ".join(
            f"read as {u} the median peak would be {b:.4g} bar (pressure_unit='{u}')"
            for u, b in fits
        )
        # a unit the file states wins over the option (resolve_unit): the fix is then in the file
        advice = (f"the pressure unit is probably wrong: {hint}; where the file states its unit (a column "
                  "name or a units row), correct it there")
    else:
        advice = (
            f"no unit of {', '.join(PRESSURE_UNITS)} makes it plausible; "
            "check the column and the sensor scaling"
        )
    raise PressureFileError(
        source,
        f"median peak pressure of the {int(has.sum())} cycles is {med_bar:.4g} bar with the "
        f"values read as {unit}; expected {lo:g}..{hi:g} bar; {advice}",
        column=column,
    )


def finish(
    source,
    angle,
    raw,
    unit,
    ids,
    convention,
    angle_column,
    pressure_column=None,
    rows=None,
    present=None,
    check_unit=True,
    notes=(),
):
    """Validate a parsed table and build :class:`PressureData` in SI units.

    ``angle`` [deg] (file convention, 1D grid), ``raw`` (n_cycles, n_samples) in ``unit``
    (converted in place when it is a float array the reader owns), ``present`` the real
    samples per cycle (short cycles are NaN-padded). Per-cycle problems are found by
    :func:`enclosed_mass.io.quality.find_cycle_problems`.
    """
    if angle.size < 2:
        raise PressureFileError(
            source,
            f"has {angle.size} sample(s) per cycle; expected at least 2",
            column=angle_column,
        )
    if rows is not None:
        check_increasing(source, angle, rows, angle_column)
    span = float(angle[-1] - angle[0])
    if span > CYCLE_DEG * (1 + 1e-9):
        raise PressureFileError(
            source,
            f"crank angles of one cycle span {span:.10g} deg ({angle[0]:.10g}..{angle[-1]:.10g}); "
            f"expected at most {CYCLE_DEG:g} deg",
            column=angle_column,
        )
    if check_unit:
        check_plausible(source, raw, unit, ids, pressure_column)
    # a huge value overflows to inf here: a problem of its cycle (a spike)
    with np.errstate(over="ignore", invalid="ignore"):
        if isinstance(raw, np.ndarray) and raw.dtype == np.float64 and raw.flags.writeable:
            pressure = raw
            pressure *= PRESSURE_UNITS[unit]
        else:
            pressure = np.asarray(raw, dtype=float) * PRESSURE_UNITS[unit]
    pressure = np.ascontiguousarray(pressure)
    if pressure.base is not None:
        pressure = pressure.copy()
    pressure.setflags(write=False)
    problems = find_cycle_problems(angle, pressure, present)
    return PressureData(
        theta=to_internal(angle, convention),
        pressure=pressure,
        cycle_ids=np.asarray(ids, dtype=np.int64),
        source=source,
        convention=convention,
        cycle_problems=problems,
        source_unit=unit,
        notes=notes,
    )
