"""Format ``"indicating-csv"``: table exports of indicating systems (AVL IndiCom, Kistler KiBox).

Layout (as commonly exported by combustion-analysis software; check your exporter):

- a metadata block (``AVL IndiCom 2019 Export``, ``Date: ...``) may stand above the
  table: it is skipped and named in ``PressureData.notes``, as in ``csv-long``;
- column names; optionally a units row under them; then one row per sample;
- separated by tabs or semicolons (the header decides: tab if it contains one);
- decimal comma (a decimal point is accepted too; thousands separators are not);
- the cycle number only on each cycle's first row, blank below it (forward-filled).

The columns are found by name as in every tabular reader (:mod:`enclosed_mass.io.columns`:
``Zyklus``, ``Cycle``; ``KW``, ``CA [deg]``, ``Crank Angle [deg]``; ``P [bar]``,
``Zylinderdruck``, or any column in a pressure unit when no name fits), the units from
the units row or, where it has none (``-``), from the names; an angle without a unit is
in deg. ``channel`` names the pressure column, ``columns="angle=NAME,pressure=NAME
[,cycle=NAME]"`` any of them. Without a cycle column 720 deg windows are cycles, as in
``csv-long``.

Files may be UTF-8 or Latin-1 (Windows) encoded; blank lines are ignored.
"""

from __future__ import annotations

import numpy as np

from enclosed_mass.io import _common as c
from enclosed_mass.io._docstrings import fill_doc
from enclosed_mass.io.columns import WIDE_TABLE, choose_columns, parse_columns, wide_columns
from enclosed_mass.io.csv_long import csv_fields, find_header, header_fields
from enclosed_mass.io.long_table import column_label, skipped_note
from enclosed_mass.io.pressure_data import PressureData, PressureFileError

__all__ = ["read_indicating_csv", "table_fields"]


def table_fields(text):
    """Fields of a line, tab separated if it holds a tab, else by semicolons; a decimal
    comma read as a point (for telling numbers from names)."""
    return csv_fields(text.replace(",", "."), "\t" if "\t" in text else ";")


@fill_doc
def read_indicating_csv(
    path, *, convention="tdc0", pressure_unit=None, channel=None, columns=None,
    angle_offset_deg=None,
) -> PressureData:
    """Read an indicating-system CSV export (metadata, header, units row, decimal comma).

    Parameters
    ----------
    %(file_parameters)s
    channel : str, optional
        Name of the pressure column (case-insensitive) when there are several.
    %(columns)s
    %(angle_offset)s

    %(returns)s
        ``notes`` names a skipped metadata block.

    %(raises)s
        Missing header, unrecognised or ambiguous columns, truncated or non-numeric
        rows, missing first cycle number, non-finite angles, cycles of other angles,
        implausible median peak pressure (wrong unit).
        %(cycle_problems)s
    """
    source, data = c.read_numeric_bytes(path)
    c.check_convention_arg(source, convention)
    found = find_header(data, final=True, fields=table_fields)
    if found is None or found[0] is None:
        raise PressureFileError(
            source, "no header row; expected column names (a units row optional) and data",
            row=None if found is None else found[1],
        )
    header, header_row, body, units, skipped = found
    delim = "\t" if "\t" in header else ";"
    names = header_fields(header, delim)
    if len(names) < 2:
        raise PressureFileError(
            source,
            f"header has {len(names)} column(s); expected at least crank angle and pressure, "
            "separated by tabs or semicolons",
            row=header_row,
        )
    if units is not None:
        units = (list(units) + [""] * len(names))[: len(names)]
    if (not parse_columns(columns, source) and channel is None
            and wide_columns(source, names, units, header_row) is not None):
        raise PressureFileError(source, WIDE_TABLE, row=header_row)  # not one pressure column
    ch = choose_columns(source, names, units=units, columns=columns, channel=channel,
                        row=header_row)
    ja, jp, jc = ch.angle, ch.pressure, ch.cycle
    unit = c.resolve_unit(source, ch.unit, pressure_unit, column_label(jp, names))
    notes = ((skipped_note(skipped),) if skipped else ()) + ch.notes

    first = header_row + (2 if units is not None else 1)
    # decimal comma: the whole body at once, not line by line
    rel, lines = c.data_lines(c.decode_text(data[body:]).replace(",", "."), comment=None)
    del data
    drows = [r + first - 1 for r in rel]
    if not drows:
        raise PressureFileError(source, "no data rows after the header")
    cells = c.split_fields(source, lines, drows, delim, ncols=len(names))
    values = c.to_float(
        source, cells[:, [ja, jp]], drows, [ja + 1, jp + 1], [names[ja], names[jp]],
        nonfinite_ok=(1,),
    )
    angle = values[:, 0] * ch.angle_factor
    raw = values[:, 1]
    acol = column_label(ja, names)
    angle, shifted = c.file_angles(source, angle, convention, acol, angle_offset_deg)
    if jc is None:
        grid, p, present = c.split_continuous(source, angle, raw, drows, acol)
        ids = np.arange(1, p.shape[0] + 1)
    else:
        cyc_cells = np.char.strip(cells[:, jc])
        given = cyc_cells != ""
        if not given[0]:
            raise PressureFileError(
                source,
                "first data row has no cycle number; expected it on each cycle's first row",
                row=drows[0],
                column=column_label(jc, names),
            )
        idx = np.flatnonzero(given)
        nums = c.to_float(
            source,
            cyc_cells[idx][:, None],
            [drows[i] for i in idx],
            [jc + 1],
            [names[jc]],
            expected="an integer cycle number or a blank cell",
        )[:, 0]
        # forward-fill: each row takes the last cycle number given at or above it
        last = np.maximum.accumulate(np.where(given, np.arange(given.size), 0))
        filled = np.empty(given.size)
        filled[idx] = nums
        grid, p, ids, present = c.group_by_cycle(
            source, filled[last], angle, raw, drows, column_label(jc, names), acol
        )
    return c.finish(source, grid, p, unit, ids, convention, acol, column_label(jp, names),
                    present=present, notes=notes + shifted)
