"""Long tables (one sample per row) to :class:`PressureData` (private).

Shared by the tabular readers: csv-long, Parquet, Excel, TDMS and HDF5 tables. A reader
gives the column names (and units where the format stores them) and a way to fetch one
column as floats; the columns are found by :func:`enclosed_mass.io.columns.choose_columns`
and the rows grouped into cycles as in ``csv-long``: by the cycle column, else into
consecutive 720 deg windows.
"""

from __future__ import annotations

import numpy as np

from enclosed_mass.io import _common as c
from enclosed_mass.io.columns import choose_columns
from enclosed_mass.io.pressure_data import PressureData, PressureFileError

__all__ = ["column_label", "assemble", "read_table", "pick_table", "skipped_note"]


def column_label(j, names) -> str:
    """``"2 (pcyl1_bar)"``: 1-based position and name, for messages."""
    return f"{j + 1} ({names[j]})"


def skipped_note(texts, what="line") -> str:
    """The note of a metadata block skipped above a header (its first lines quoted)."""
    shown = "; ".join(repr(t.strip()[:60]) for t in texts[:3])
    more = f" and {len(texts) - 3} more" if len(texts) > 3 else ""
    return f"skipped {len(texts)} metadata {what}(s) above the header: {shown}{more}"


def assemble(source, angle, raw, cycle, rows, names, ja, jp, jc, unit, convention,
             check_unit=True, notes=(), angle_offset_deg=None) -> PressureData:
    """Cycles of parsed long-table columns: angle [deg], raw pressure [unit], cycle or None.

    ``rows`` are the 1-based file lines (or table rows) of the samples, for messages;
    ``angle_offset_deg`` [deg] is added to the angles (:func:`._common.file_angles`).
    """
    acol = column_label(ja, names)
    angle, shifted = c.file_angles(source, angle, convention, acol, angle_offset_deg)
    notes = tuple(notes) + shifted
    if jc is not None:
        grid, p, ids, present = c.group_by_cycle(
            source, cycle, angle, raw, rows, column_label(jc, names), acol
        )
        if p.base is raw and p.size == raw.size and raw.flags.c_contiguous and raw.base is None:
            raw.shape = p.shape  # the reader's own array, as cycles: no copy in finish
            p = raw
    else:
        grid, p, present = c.split_continuous(source, angle, raw, rows, acol)
        ids = np.arange(1, p.shape[0] + 1)
    return c.finish(source, grid, p, unit, ids, convention, acol, column_label(jp, names),
                    present=present, check_unit=check_unit, notes=notes)


def read_table(source, names, get_column, *, units=None, columns=None, channel=None,
               pressure_unit=None, convention="tdc0", rows=None, notes=(),
               angle_offset_deg=None) -> PressureData:
    """Read a long table whose columns are fetched by ``get_column(j)``.

    Parameters
    ----------
    source : str
        File name for messages.
    names : sequence of str
        Column names.
    get_column : callable
        ``get_column(j)`` -> 1D array of the values of column ``j`` (floats; NaN for an
        empty cell).
    units : sequence of str, optional
        Units stored by the format, one per column (they override a unit in the name).
    columns, channel
        Explicit column choice, see :func:`enclosed_mass.io.columns.choose_columns`.
    pressure_unit : str, optional
        Unit when the table does not state it (default bar); contradicting it is an error.
    convention : str
        Angle convention of the table.
    rows : array of int, optional
        Row number (1-based, for messages) of each value; default 1, 2, ...
    notes : tuple of str
        Passed on to :attr:`PressureData.notes`.
    angle_offset_deg : float, optional [deg]
        Added to the angles, see :func:`assemble`.

    Returns
    -------
    PressureData

    Raises
    ------
    PressureFileError
        Columns not found or ambiguous, non-finite angle or cycle values, and
        everything :func:`assemble` refuses. Columns of different lengths (a truncated
        record) are cut to the shortest, with a note.
    """
    c.check_convention_arg(source, convention)
    choice = choose_columns(source, names, units=units, columns=columns, channel=channel)
    ja, jp, jc = choice.angle, choice.pressure, choice.cycle
    unit = c.resolve_unit(source, choice.unit, pressure_unit, column_label(jp, names))
    notes = tuple(notes) + choice.notes
    use = [ja, jp] + ([jc] if jc is not None else [])
    values = [np.asarray(get_column(j), dtype=float).ravel() for j in use]
    n = min(v.size for v in values)
    if any(v.size != n for v in values):
        # a record cut short (the logger stopped): the rows all columns have are kept and
        # the last cycle is then short, flagged in cycle_problems
        notes = tuple(notes) + (
            f"columns {[names[j] for j in use]} have different lengths "
            f"{[v.size for v in values]}: the last rows of the longer ones were dropped "
            "(a truncated record?)",
        )
        values = [v[:n] for v in values]
    if n == 0:
        raise PressureFileError(source, "no data rows in the table")
    rows = np.arange(1, n + 1) if rows is None else np.asarray(rows)
    c.check_finite(source, np.column_stack(values), rows, [j + 1 for j in use],
                   [names[j] for j in use], "a finite number", nonfinite_ok=(1,))
    angle = values[0] * choice.angle_factor if choice.angle_factor != 1.0 else values[0]
    cycle = values[2] if jc is not None else None
    return assemble(source, angle, values[1], cycle, rows, names, ja, jp, jc, unit, convention,
                    notes=notes, angle_offset_deg=angle_offset_deg)


def pick_table(source, tables, what, channel=None, columns=None):
    """The one table (sheet, group) of a file holding the angle and pressure columns.

    Parameters
    ----------
    source : str
        File name for messages.
    tables : dict
        Table name -> (column names, units or None).
    what : str
        What a table is called in the format (``"sheet"``, ``"group"``), for messages.
    channel : str, optional
        ``"TABLE:COLUMN"`` picks the table and its pressure column, ``"COLUMN"`` only the
        column.
    columns : dict or str, optional
        As :func:`enclosed_mass.io.columns.choose_columns`.

    Returns
    -------
    (str, str or None)
        The table's name and the pressure column named by ``channel`` (or None).

    Raises
    ------
    PressureFileError
        No table or several fit (listing them with their columns).
    """
    if not tables:
        raise PressureFileError(source, f"has no {what} with data")
    if channel is not None and ":" in str(channel):
        name, _, col = str(channel).rpartition(":")
        if name in tables:
            return name, col.strip() or None
        raise PressureFileError(
            source, f"no {what} named {name!r}; {what}s: {list(tables)}"
        )
    if len(tables) == 1:
        return next(iter(tables)), channel
    fits = []
    for name, (names, units) in tables.items():
        try:
            choose_columns(source, names, units=units, columns=columns, channel=channel)
        except PressureFileError:
            continue
        fits.append(name)
    if len(fits) == 1:
        return fits[0], channel
    listing = "; ".join(f"{n!r}: {list(cols)}" for n, (cols, _) in tables.items())
    why = "no" if not fits else "several"
    raise PressureFileError(
        source,
        f"{why} {what}s with recognisable angle and pressure columns ({what}s and columns: "
        f"{listing}); choose one with channel='{what.upper()}:COLUMN', and the columns "
        "with columns='angle=NAME,pressure=NAME[,cycle=NAME]' if their names do not tell",
    )
