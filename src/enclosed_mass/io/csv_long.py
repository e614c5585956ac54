"""Format ``"csv-long"``: one sample per row, comma separated, with a header.

Columns (header names case-insensitive, any order, extra columns ignored):

- ``crank_angle_deg`` [deg], required;
- pressure, required: ``pressure_bar``, ``pressure_pa``, ``pressure_kpa`` or
  ``pressure_mpa`` (unit in the name), or plain ``pressure`` with the unit given by
  ``pressure_unit`` (default bar); ``channel`` picks a column by name instead;
- ``cycle``, optional, integer cycle number; the rows of one cycle must be contiguous
  and every cycle must have the same angles, up to whole 720 deg cycles (angles may
  restart or count on from cycle to cycle).

Without a ``cycle`` column, consecutive 720 deg windows are cycles: the angle either
keeps increasing (-360..1079.8) or restarts each cycle (see
:func:`enclosed_mass.preprocessing.split_cycles`). Lines starting with ``#`` and blank
lines are ignored. :func:`write_long_csv` writes ``cycle,crank_angle_deg,pressure_bar``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from enclosed_mass.angles import CYCLE_DEG, from_internal
from enclosed_mass.io import _common as c
from enclosed_mass.io import _parse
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
"""Recognised pressure column names and the unit they state (None: not stated)."""

_CYCLE_COLUMN = "cycle"


def _col(j, names):
    return f"{j + 1} ({names[j]})"


def read_csv_long(path, *, convention="tdc0", pressure_unit=None, channel=None) -> PressureData:
    """Read a long-format CSV pressure file.

    Parameters
    ----------
    path : str or Path
    convention : str
        Angle convention of the file, ``"tdc0"`` or ``"paper"``.
    pressure_unit : str, optional
        ``"Pa"``, ``"kPa"``, ``"bar"`` or ``"MPa"``; needed only if the pressure column
        does not state its unit (default then bar). Contradicting the header is an error.
    channel : str, optional
        Name of the pressure column, when several are present or it has another name.

    Returns
    -------
    PressureData
        theta [rad] (tdc0), pressure [Pa].

    Raises
    ------
    PressureFileError
        Missing or unrecognised header, truncated or non-numeric rows, non-finite
        angles or cycle numbers, non-increasing angles within a cycle, a cycle longer
        than the others or with other angles, implausible median peak pressure (wrong
        unit). A NaN/inf pressure, a spike, a dropout or a short cycle (NaN-padded) is
        not an error: it is named in ``cycle_problems``.
    """
    source, data = c.read_numeric_bytes(path)
    c.check_convention_arg(source, convention)
    header, header_row, body = c.first_line(data)
    if header is None:
        raise PressureFileError(source, "no header row; expected 'crank_angle_deg,pressure_bar'")
    held = [data]
    del data  # _read_body frees the file's bytes once they are parsed
    return _read_body(source, held, header, header_row, body, convention, pressure_unit, channel)


def _header(source, header, header_row, pressure_unit, channel):
    """Column positions (angle, pressure, cycle or None), names and unit of a header."""
    names = [h.strip().strip("\"'").strip().lower() for h in header.split(",")]
    while len(names) > 1 and not names[-1]:
        names.pop()  # trailing comma
    expected = f"a header with '{ANGLE_COLUMN}' and one of {', '.join(PRESSURE_COLUMNS)}"
    rows = [header_row]
    if len(names) < 2:
        raise PressureFileError(
            source, f"header has fewer than two columns; expected {expected}", row=rows[0]
        )
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise PressureFileError(source, f"duplicate header names {dup}", row=rows[0])
    if ANGLE_COLUMN not in names:
        raise PressureFileError(
            source,
            f"header {names} has no '{ANGLE_COLUMN}' column; expected {expected}",
            row=rows[0],
        )
    ja = names.index(ANGLE_COLUMN)
    if channel is not None:
        key = str(channel).strip().lower()
        if key not in names:
            raise PressureFileError(
                source, f"no column named {channel!r}; columns are {names}", row=rows[0]
            )
        jp = names.index(key)
    else:
        found = [j for j, n in enumerate(names) if n in PRESSURE_COLUMNS]
        if not found:
            raise PressureFileError(
                source, f"header {names} has no pressure column; expected {expected}", row=rows[0]
            )
        if len(found) > 1:
            raise PressureFileError(
                source,
                f"several pressure columns {[names[j] for j in found]}; choose one with channel=",
                row=rows[0],
            )
        jp = found[0]
    unit = c.resolve_unit(source, PRESSURE_COLUMNS.get(names[jp]), pressure_unit, _col(jp, names))
    jc = names.index(_CYCLE_COLUMN) if _CYCLE_COLUMN in names else None
    return names, ja, jp, jc, unit


def _parse_rows(source, data, body, body_line, names, ja, jp, jc):
    """Angle, pressure, cycle (or None) and file lines of the data rows in ``data[body:]``."""
    use = [ja, jp] + ([jc] if jc is not None else [])
    values, lines = _parse.parse_numeric(
        source,
        data,
        start=body,
        delimiter=",",
        ncols=len(names),
        keep=use,
        first_line=body_line,
        names=names,
        expected="a finite number",
    )
    c.check_finite(
        source, values, lines, [j + 1 for j in use], [names[j] for j in use],
        "a finite number", nonfinite_ok=(1,),
    )
    cycle = values[:, 2] if jc is not None else None
    return values[:, 0], values[:, 1], cycle, lines


def _read_body(source, held, header, header_row, body, convention, pressure_unit, channel):
    names, ja, jp, jc, unit = _header(source, header, header_row, pressure_unit, channel)
    angle, raw, cycle, drows = _parse_rows(
        source, held.pop(), body, header_row + 1, names, ja, jp, jc
    )
    if angle.size == 0:
        raise PressureFileError(source, "no data rows after the header")
    return _assemble(source, angle, raw, cycle, drows, names, ja, jp, jc, unit, convention)


def _assemble(source, angle, raw, cycle, drows, names, ja, jp, jc, unit, convention,
              check_unit=True):
    acol = _col(ja, names)
    c.check_angles(source, angle, convention, acol)
    if jc is not None:
        grid, p, ids, present = c.group_by_cycle(
            source, cycle, angle, raw, drows, _col(jc, names), acol
        )
    else:
        grid, p, present = c.split_continuous(source, angle, raw, drows, acol)
        ids = np.arange(1, p.shape[0] + 1)
    return c.finish(source, grid, p, unit, ids, convention, acol, _col(jp, names),
                    present=present, check_unit=check_unit)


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
    block_bytes=1 << 22,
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
    convention, pressure_unit, channel
        As in :func:`read_csv_long`.
    block_bytes : int
        Bytes read at a time.

    Yields
    ------
    PressureData
        ``cycles_per_chunk`` cycles each, cycle ids continuing across chunks.

    Raises
    ------
    PressureFileError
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
    if not Path(path).is_file():
        c.read_bytes(path)  # raises the reader's message (missing, directory, ...)
    with open(path, "rb") as fh:
        head = b""
        while True:
            more = fh.read(block_bytes)
            head += more
            header, header_row, body = c.first_line(head)
            if not more or (header is not None and body <= len(head)):
                break
        if not head.strip():
            raise PressureFileError(source, "file is empty; expected crank angle and pressure data")
        if header is None:
            raise PressureFileError(source, "no header row; expected 'crank_angle_deg,pressure_bar'")
        names, ja, jp, jc, unit = _header(source, header, header_row, pressure_unit, channel)
        carry = head[body:]
        line = header_row + 1
        pend = None  # (angle, raw, cycle, lines) not yet emitted
        state = {"ref": None, "a0": None, "done": 0}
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
            if part.find(b"\x00") >= 0:
                raise PressureFileError(source, "binary content (NUL byte); expected a text file")
            new = _parse_rows(source, part, 0, line, names, ja, jp, jc) if part else None
            line += part.count(b"\n")
            del part, buf
            if new is not None and new[0].size:
                pend = new if pend is None else tuple(
                    None if a is None else np.concatenate([a, b]) for a, b in zip(pend, new)
                )
            while pend is not None and pend[0].size:
                starts = _cycle_starts(pend[0], pend[2])
                if starts.size > k:
                    n_rows = int(starts[k])
                elif eof:
                    n_rows = pend[0].size
                else:
                    break
                rows = tuple(None if a is None else a[:n_rows] for a in pend)
                pend = tuple(None if a is None else a[n_rows:] for a in pend)
                yield _chunk(source, rows, names, ja, jp, jc, unit, convention, state)
        if pend is None and state["done"] == 0:
            raise PressureFileError(source, "no data rows after the header")


def _chunk(source, rows, names, ja, jp, jc, unit, convention, state):
    angle, raw, cycle, lines = rows
    if state["a0"] is None:
        state["a0"] = float(angle[0])
    # later chunks of a record counting on: back to the first cycle's angles
    shift = np.round((angle[0] - state["a0"]) / CYCLE_DEG) * CYCLE_DEG
    if shift:
        angle = angle - shift
    d = _assemble(source, angle, np.array(raw), cycle, lines, names, ja, jp, jc, unit, convention)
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
        cycle_problems=problems, source_unit=unit,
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
