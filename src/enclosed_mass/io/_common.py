"""Helpers shared by the pressure-file readers (private).

Text is parsed line by line only to split fields; numbers are converted column-wise by
numpy. A cell-by-cell pass runs only after a failure, to name the offending cell.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from enclosed_mass.angles import CONVENTIONS, CYCLE_DEG, check_convention, to_internal
from enclosed_mass.io.pressure_data import PressureData, PressureFileError
from enclosed_mass.preprocessing import CycleSplitError, split_cycles

PRESSURE_UNITS = {"Pa": 1.0, "kPa": 1e3, "bar": 1e5, "MPa": 1e6}
"""Accepted pressure units and their factor to Pa."""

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


def check_convention_arg(source, convention) -> None:
    if convention not in CONVENTIONS:
        raise PressureFileError(
            source,
            f"unknown angle convention {convention!r}; expected one of {CONVENTIONS} "
            "('tdc0': firing TDC at 0 deg; 'paper': firing TDC at 360 deg)",
        )


def read_bytes(path) -> tuple[str, bytes]:
    source = str(path)
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise PressureFileError(source, "file not found") from None
    except IsADirectoryError:
        raise PressureFileError(source, "is a directory; expected a pressure file") from None
    except OSError as exc:
        raise PressureFileError(source, f"cannot be read: {exc.strerror or exc}") from None
    if not data.strip():
        raise PressureFileError(source, "file is empty; expected crank angle and pressure data")
    return source, data


def read_text(path) -> tuple[str, str]:
    """File name and decoded text (UTF-8, else Latin-1 as exported by Windows tools)."""
    source, data = read_bytes(path)
    nul = data.find(b"\x00")
    if nul >= 0:
        raise PressureFileError(
            source, f"binary content (NUL byte at offset {nul}); expected a text file"
        )
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError:
        text = data.decode("latin-1")
    return source, text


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


def to_float(source, cells, rows, columns, names, expected="a finite number") -> np.ndarray:
    """Convert a 2D str array to float, naming the first bad or non-finite cell."""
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
    bad = ~np.isfinite(values)
    if bad.any():
        i, j = (int(k) for k in np.argwhere(bad)[0])
        raise PressureFileError(
            source,
            f"value {cells[i, j].strip()!r} is not finite; expected {expected}",
            row=rows[i],
            column=f"{columns[j]} ({names[j]})",
        )
    return values


def check_increasing(source, angle, rows, column) -> None:
    d = np.diff(angle)
    if np.any(d <= 0):
        i = int(np.argmax(d <= 0)) + 1
        raise PressureFileError(
            source,
            f"crank angle {angle[i]:.10g} deg does not increase from {angle[i - 1]:.10g} deg "
            f"(row {rows[i - 1]}); expected strictly increasing angles",
            row=rows[i],
            column=column,
        )


def check_angles(source, angle, convention, column) -> None:
    """Stated convention must fit the file's angles."""
    try:
        check_convention(angle, convention)
    except ValueError as exc:
        raise PressureFileError(source, str(exc), column=column) from None


def split_continuous(source, angle, pressure, rows, column):
    """Cycles of a long record without cycle numbers (angles restart or run on)."""
    if angle.size < 2:
        raise PressureFileError(
            source, f"has {angle.size} data row(s); expected at least 2 crank angles", column=column
        )
    try:
        grid, p = split_cycles(np.deg2rad(angle), pressure, cycle_length=np.deg2rad(CYCLE_DEG))
    except CycleSplitError as exc:
        msg = str(exc).split(": ", 1)[-1]
        raise PressureFileError(source, msg, row=rows[exc.index], column=column) from None
    return np.rad2deg(grid), p


def group_by_cycle(source, cycle, angle, pressure, rows, cycle_column, angle_column):
    """Rows grouped by a cycle-number column into (angle grid, pressure 2D, ids)."""
    bad = (cycle != np.round(cycle)) | (np.abs(cycle) > 2**53)
    if bad.any():
        i = int(np.argmax(bad))
        raise PressureFileError(
            source,
            f"cycle number {cycle[i]:g} is not an integer of at most 2**53",
            row=rows[i],
            column=cycle_column,
        )
    cycle = cycle.astype(np.int64)
    starts = np.flatnonzero(np.r_[True, cycle[1:] != cycle[:-1]])
    ids = cycle[starts]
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
    stops = np.r_[starts[1:], cycle.size]
    n = int(stops[0] - starts[0])
    for a, b, c in zip(starts, stops, ids):
        check_increasing(source, angle[a:b], rows[a:b], angle_column)
        if b - a != n:
            raise PressureFileError(
                source,
                f"cycle {c} has {b - a} rows, expected {n} like cycle {ids[0]} (truncated cycle?)",
                row=rows[a],
                column=cycle_column,
            )
    a2 = angle.reshape(ids.size, n)
    # cycles may count on (cycle 2 at 360..1080): remove whole cycles first
    turns = np.round((a2[:, :1] - a2[:1, :1]) / CYCLE_DEG) * CYCLE_DEG
    a2 = a2 - turns
    off = np.abs(a2 - a2[0]) > 1e-6 * max(1.0, float(np.abs(a2[0]).max()))
    if off.any():
        c, j = (int(k) for k in np.argwhere(off)[0])
        raise PressureFileError(
            source,
            f"cycle {ids[c]} has crank angle {a2[c, j] + turns[c, 0]:.10g} deg where cycle "
            f"{ids[0]} has {a2[0, j]:.10g} deg; expected the same angles in every cycle "
            f"(up to whole {CYCLE_DEG:g} deg cycles)",
            row=rows[starts[c] + j],
            column=angle_column,
        )
    return a2[0].copy(), pressure.reshape(ids.size, n), ids


def check_plausible(source, raw, unit, ids, column=None) -> None:
    """Every cycle's peak must be 2..300 bar; otherwise suggest the unit that fits."""
    with np.errstate(over="ignore"):  # huge values become inf and fail the range test
        _check_plausible(source, raw, unit, ids, column)


def _check_plausible(source, raw, unit, ids, column):
    lo, hi = PLAUSIBLE_PEAK_BAR
    peak_raw = raw.max(axis=1)
    peak_bar = peak_raw * PRESSURE_UNITS[unit] / 1e5
    bad = (peak_bar < lo) | (peak_bar > hi)
    if not bad.any():
        return
    c = int(np.argmax(bad))
    fits = []
    for u, f in PRESSURE_UNITS.items():
        b = peak_raw * f / 1e5
        if u != unit and np.all((b >= lo) & (b <= hi)):
            fits.append((u, float(b.min()), float(b.max())))
    if fits:
        hint = "; ".join(
            f"read as {u} the peaks would be {bmin:.4g}..{bmax:.4g} bar (pressure_unit='{u}')"
            for u, bmin, bmax in fits
        )
        advice = f"the pressure unit is probably wrong: {hint}"
    else:
        advice = (
            f"no unit of {', '.join(PRESSURE_UNITS)} makes every cycle plausible; "
            "check the column, the sensor scaling and for broken cycles"
        )
    raise PressureFileError(
        source,
        f"peak pressure of cycle {ids[c]} is {peak_bar[c]:.4g} bar with the values read as "
        f"{unit}; expected {lo:g}..{hi:g} bar; {advice}",
        column=column,
    )


def finish(
    source, angle, raw, unit, ids, convention, angle_column, pressure_column=None, rows=None
):
    """Validate a parsed table and build :class:`PressureData` in SI units.

    ``angle`` [deg] (file convention, 1D grid), ``raw`` (n_cycles, n_samples) in ``unit``.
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
    check_plausible(source, raw, unit, ids, pressure_column)
    # a huge value overflows to inf here, which PressureData reports (cycle and angle)
    with np.errstate(over="ignore"):
        pressure = raw * PRESSURE_UNITS[unit]
    return PressureData(
        theta=to_internal(angle, convention),
        pressure=pressure,
        cycle_ids=np.asarray(ids, dtype=np.int64),
        source=source,
        convention=convention,
    )
