"""Format ``"wide-text"``: one row per crank angle, one column per cycle.

Column 1 (or the column named as an angle) is crank angle [deg], the others the pressure
of one cycle each. Two kinds of file:

- no header, whitespace (tab or space) separated: columns 2..N+1 are cycles 1..N;
- a header row (and optionally a units row under it), separated by tabs, semicolons or
  commas, with a decimal comma where the separator is not a comma:
  ``CAD,Cycle 1,Cycle 2`` or ``KW;Zyklus 1 [bar];Zyklus 2 [bar]`` (a header separated
  by spaces only is not read: names such as ``Cycle 1`` hold spaces). The columns are
  recognised by :func:`enclosed_mass.io.columns.wide_columns` (one angle column, the
  others numbered alike: ``Cycle N``, ``Zyklus N``, ``pN``, ``PCYL1_N``, ``N``; or all
  named alike, ``p [kPa]``); the cycle ids are the numbers in the names, else 1..N, and
  the unit is read from the names or the units row as in ``csv-long``. A table of
  several cylinders' cycles (``CA,PCYL1_1..PCYL1_5,PCYL3_1..PCYL3_5``) is read one
  cylinder at a time: ``channel="PCYL3"`` picks its columns.

Lines starting with ``#`` and blank lines are ignored; trailing tabs and CRLF line ends
are accepted. The angles of the single 720 deg window are kept as given, e.g.
-180..539.8 deg for the Yanmar L100V files.

Some exporters (e.g. the Yanmar L100V bench files) write a placeholder first row with
the same value in every cycle. ``repeated_first_row="auto"`` (the default) drops the
first row of a file without a header when it holds two or more cycles that are all
bit-identical there (a file with a header keeps it, as ``csv-long`` does), which a
measured sample with sensor noise never is; ``"drop"`` and ``"keep"`` force the choice.
An export pegged by forcing its first sample to one value in every cycle also loses
that sample under ``"auto"`` (one sample of the window; pass ``"keep"`` to retain it).
"""

from __future__ import annotations

import numpy as np

from enclosed_mass.io import _common as c
from enclosed_mass.io import _parse
from enclosed_mass.io._docstrings import fill_doc
from enclosed_mass.io.columns import LAYOUTS, is_unit_row, one_cylinder, wide_columns
from enclosed_mass.io.csv_long import header_fields, is_number
from enclosed_mass.io.long_table import column_label
from enclosed_mass.io.pressure_data import PressureData, PressureFileError

__all__ = ["read_wide_text", "REPEATED_FIRST_ROW", "header_layout", "finish_wide"]

REPEATED_FIRST_ROW = ("auto", "drop", "keep")


@fill_doc
def read_wide_text(
    path, *, convention="tdc0", pressure_unit=None, channel=None, repeated_first_row="auto",
    angle_offset_deg=None,
) -> PressureData:
    """Read a wide (angle x cycles) pressure file, with or without a header row.

    Parameters
    ----------
    %(file_parameters)s
    channel : str, optional
        The cylinder of a table holding several cylinders' cycles (``"PCYL3"`` picks
        ``PCYL3_1``, ``PCYL3_2``, ...; ``"PCYL3_*"`` too); a file without a header has
        no names to pick by.
    repeated_first_row : {"auto", "drop", "keep"}
        Handling of a placeholder first row, see the module docstring.
    %(angle_offset)s

    %(returns)s
        Cycle ids from the header's names, else 1..N.

    %(raises)s
        Empty file, fewer than two columns, a header that is not a wide table's (naming
        the layouts read), two columns of one cycle, rows of unequal length, non-numeric
        cells, non-finite angles, non-increasing angles, window longer than 720 deg,
        implausible median peak pressure (wrong unit).
        %(cycle_problems)s
    """
    source, data = c.read_numeric_bytes(path)
    c.check_convention_arg(source, convention)
    if repeated_first_row not in REPEATED_FIRST_ROW:
        raise PressureFileError(
            source,
            f"repeated_first_row must be one of {REPEATED_FIRST_ROW}, got {repeated_first_row!r}",
        )
    first, first_row, after = c.first_line(data)
    if first is None:
        raise PressureFileError(source, "no data rows; expected crank angle and pressure columns")
    tokens = first.split()
    # a header needs a separator: names with spaces ('Cycle 1') cannot be split on spaces
    if all(is_number(t) for t in tokens) or not any(d in first for d in _SEPARATORS):
        if channel is not None:
            raise PressureFileError(
                source, f"channel={channel!r} given, but the file has no header naming its "
                "columns; expected a header such as 'CA,PCYL1_1,PCYL1_2,PCYL3_1,...'",
                row=first_row,
            )
        unit = c.resolve_unit(source, None, pressure_unit)
        ncols = len(tokens)
        if ncols < 2:
            raise PressureFileError(
                source,
                f"has {ncols} column(s); expected at least 2 (crank angle [deg], then one "
                "pressure column per cycle)",
                row=first_row,
            )
        names = ["crank angle"] + [f"cycle {k}" for k in range(1, ncols)]
        expected = ("a finite number (wide-text files have no header, or one separated by "
                    "tabs, semicolons or commas)")
        keep, delimiter, start, line = list(range(ncols)), None, 0, 1
        ids, factor, header = np.arange(1, ncols), 1.0, None
    else:
        header = first
        second, second_row, after2 = c.first_line(data, after, first_row + 1)
        lay = header_layout(source, first, second, first_row, channel)
        if lay is None:
            raise PressureFileError(
                source, f"header {first.strip()[:60]!r} is not that of a wide table; {LAYOUTS}",
                row=first_row,
            )
        delimiter, names, units, ch = lay
        one_cylinder(source, ch, first_row)
        unit = c.resolve_unit(source, ch.unit, pressure_unit)
        start, line = (after2, second_row + 1) if units is not None else (after, first_row + 1)
        if delimiter != "," and data.find(b",", start) >= 0:
            data = data.replace(b",", b".")  # decimal comma, as indicating-csv reads it
        ncols, keep, expected = len(names), [ch.angle, *ch.pressure], "a finite number"
        ids, factor = np.asarray(ch.ids), ch.angle_factor
    values, rows = _parse.parse_numeric(
        source, data, delimiter=delimiter, ncols=ncols, keep=keep, first_line=line,
        start=start, names=names, expected=expected,
    )
    del data
    c.check_finite(
        source, values, rows, [j + 1 for j in keep], [names[j] for j in keep], expected,
        nonfinite_ok=range(1, len(keep)),
    )
    first = values[0, 1:]
    drop = repeated_first_row == "drop" or (
        repeated_first_row == "auto" and header is None and first.size >= 2
        and np.all(first == first[0])
    )
    if drop:
        values, rows = values[1:], rows[1:]
    if values.shape[0] < 2:
        raise PressureFileError(
            source,
            f"has {values.shape[0]} data row(s)"
            f"{' after the placeholder first row' if drop else ''}; "
            "expected at least 2 crank angles",
        )
    angle = values[:, 0].copy()
    raw = np.ascontiguousarray(values[:, 1:].T)
    del values, first
    acol = column_label(keep[0], names)
    return finish_wide(source, angle, raw, rows, ids, unit, convention, acol,
                       angle_factor=factor, angle_offset_deg=angle_offset_deg)


_SEPARATORS = ("\t", ";", ",")


def header_layout(source, header, second=None, row=None, channel=None):
    """Separator, names, units and columns of a wide table's header, or None if not one.

    Parameters
    ----------
    source : str
        File name for messages.
    header : str
        The header line.
    second : str, optional
        The line under it: a units row (``deg;bar;bar``) when every cell is a unit.
    row : int, optional
        Line number of the header, for messages.
    channel : str, optional
        The cylinder of a table of several cylinders' cycles (:func:`wide_columns`).

    Returns
    -------
    (str, list of str, list of str or None, WideChoice) or None
        Separator (tab, semicolon or comma), column names, units row, the columns.

    Raises
    ------
    PressureFileError
        Two columns named for the same cycle.
    """
    delimiter = next((d for d in _SEPARATORS if d in header), None)
    if delimiter is None:
        return None
    names = header_fields(header, delimiter)
    units = None
    if second is not None:
        cells = header_fields(second, delimiter)
        if len(cells) <= len(names) and is_unit_row(cells):
            units = cells + [""] * (len(names) - len(cells))
    choice = wide_columns(source, names, units, row, channel)
    return None if choice is None else (delimiter, names, units, choice)


def finish_wide(source, angle, raw, rows, ids, unit, convention, angle_column, notes=(),
                angle_factor=1.0, angle_offset_deg=None):
    """:class:`PressureData` of a wide table's angle [file unit] and (n_cycles, n_samples)
    pressure.

    ``rows`` are the file lines (or sheet rows) of the samples, for messages;
    ``angle_factor`` [deg/file unit] converts the angles to deg (rad files), then
    ``angle_offset_deg`` [deg] is added (:func:`._common.file_angles`).
    """
    if angle_factor != 1.0:
        angle = angle * angle_factor
    c.check_increasing(source, angle, rows, angle_column)
    angle, shifted = c.file_angles(source, angle, convention, angle_column, angle_offset_deg)
    return c.finish(source, angle, raw, unit, ids, convention, angle_column,
                    notes=tuple(notes) + shifted)
