"""Format ``"excel"``: Excel workbooks (``.xlsx``, ``.xlsm``) through the optional dependency openpyxl.

``pip install 'enclosed-mass[excel]'``. One sheet holds a long table, one sample per row,
as in ``csv-long``:

- the sheet: ``channel="SHEET:COLUMN"`` (``--channel``), else the only sheet, else the
  only sheet whose header has recognisable angle and pressure columns;
- the header: the last row of text above the first row of numbers (rows above it, a
  metadata block, are skipped and named in ``PressureData.notes``); a row of units under
  it (``deg``, ``bar``) states the units;
- the columns: found by name (:mod:`enclosed_mass.io.columns`), or named by
  ``columns="angle=NAME,pressure=NAME[,cycle=NAME]"``;
- a cycle number given only on each cycle's first row (blank below) is carried down.

A sheet may instead hold a wide table: one angle column and one pressure column per
cycle (``CAD | Cycle 1 | Cycle 2``, also ``Zyklus N``, ``pN``, ``PCYL1_N``, the numbers
alone, or every column named alike, ``p [bar]``; see
:func:`enclosed_mass.io.columns.wide_columns`), taken when ``channel`` and ``columns``
are not given; the cycle ids are the numbers in the names (else 1..N), the unit comes
from the names or the units row.

Cell values are read as stored (formulas: the value Excel last computed). An empty
pressure cell is a NaN sample (a problem of its cycle); a text cell is an error naming
the cell (``C12``). Old ``.xls`` workbooks are not read: save as ``.xlsx``.
"""

from __future__ import annotations

import numbers

import numpy as np

from enclosed_mass.io import _common as c
from enclosed_mass.io._docstrings import fill_doc
from enclosed_mass.io.columns import choose_columns, is_unit_row, one_cylinder, wide_columns
from enclosed_mass.io.long_table import pick_table, read_table, skipped_note
from enclosed_mass.io.pressure_data import PressureData, PressureFileError
from enclosed_mass.io.wide_text import finish_wide

__all__ = ["read_excel"]

_SCAN_ROWS = 1000  # rows searched for the header


def _is_num(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def _blank(v) -> bool:
    return v is None or (isinstance(v, str) and not v.strip())


def _wide_header(cells) -> bool:
    try:
        return wide_columns("", [_text(v) for v in cells]) is not None
    except PressureFileError:  # two columns of one cycle: said with the file's name later
        return True


def _layout(rows):
    """(header index, units or None, first data index, metadata rows) of a sheet's rows."""
    first = None
    for i, r in enumerate(rows[:_SCAN_ROWS]):
        cells = [v for v in r if not _blank(v)]
        if len(cells) >= 2 and all(_is_num(v) for v in cells):
            first = i
            break
    if first is None:
        return None
    h = None
    for i in range(first - 1, -1, -1):
        cells = [v for v in rows[i] if not _blank(v)]
        # a wide table may number its cycle columns with numbers (CAD | 1 | 2 | 3)
        if cells and (not any(_is_num(v) for v in cells) or _wide_header(cells)):
            h = i
            break
    if h is None:
        return None
    units = None
    if h > 0 and is_unit_row([v for v in rows[h] if not _blank(v)]):
        units, h = rows[h], h - 1
    meta = [r for r in rows[:h] if any(not _blank(v) for v in r)]
    return h, units, h + (2 if units is not None else 1), meta


def _text(v) -> str:
    """A header cell as text; a whole number as an integer (``3``, not ``3.0``)."""
    if _blank(v):
        return ""
    if _is_num(v) and float(v).is_integer():
        return str(int(v))
    return str(v).strip()


def _col_letter(j):
    s = ""
    j += 1
    while j:
        j, r = divmod(j - 1, 26)
        s = chr(65 + r) + s
    return s


@fill_doc
def read_excel(path, *, convention="tdc0", pressure_unit=None, channel=None,
               columns=None, angle_offset_deg=None) -> PressureData:
    """Read crank angle and cylinder pressure from a sheet of an Excel workbook.

    Parameters
    ----------
    %(file_parameters)s
    channel : str, optional
        ``"SHEET:COLUMN"`` or ``"SHEET:"`` (the sheet) or ``"COLUMN"`` (the pressure
        column).
    %(columns)s
    %(angle_offset)s

    %(returns)s
        ``notes`` names the sheet and a skipped metadata block.

    %(raises)s
        openpyxl missing (naming the pip install), unreadable workbook, no or several
        sheets that fit, no header, columns not found or ambiguous (listing those
        present), a text cell among the numbers, and everything ``csv-long`` refuses.
        %(cycle_problems)s
    """
    source, _ = c.read_head(path)
    openpyxl = c.optional_import("excel", source)
    try:
        wb = openpyxl.load_workbook(str(path), read_only=True, data_only=True)
    except Exception as exc:  # openpyxl raises many types for corrupt input
        raise PressureFileError(
            source, f"not a readable .xlsx workbook ({type(exc).__name__}: {exc})"
        ) from None
    sheets = {}
    try:
        for ws in wb.worksheets:
            rows = [tuple(r) for r in ws.iter_rows(values_only=True)]
            lay = _layout(rows)
            if lay is not None:
                sheets[ws.title] = (rows, lay)
    except Exception as exc:  # damaged sheet XML
        raise PressureFileError(
            source, f"not a readable .xlsx workbook ({type(exc).__name__}: {exc})"
        ) from None
    finally:
        wb.close()
    tables = {}
    wide = {}
    for name, (rows, (h, units, _, _)) in sheets.items():
        names = [_text(v) for v in rows[h]]
        while names and not names[-1]:
            names.pop()  # cells right of the table
        tables[name] = (names, None if units is None else
                        ["" if _blank(v) else str(v) for v in units])
        if channel is None and columns is None:
            choice = wide_columns(source, names, tables[name][1], row=h + 1)
            if choice is not None:
                wide[name] = choice
    if not tables:
        raise PressureFileError(
            source, "no sheet has a header row above rows of numbers; expected column "
            "names (e.g. 'Crank Angle [deg]', 'p [bar]') above one row per sample, or an "
            "angle column and one column per cycle",
        )
    try:
        sheet, col = pick_table(source, tables, "sheet", channel, columns)
    except PressureFileError:
        if len(wide) != 1:
            raise
        sheet, col = next(iter(wide)), None  # the only sheet with a wide table
    rows, (h, _, body, meta) = sheets[sheet]
    names, units = tables[sheet]
    data = rows[body:]
    while data and all(_blank(v) for v in data[-1]):
        data.pop()
    file_rows = np.arange(body + 1, body + 1 + len(data))

    def get(j):
        out = np.full(len(data), np.nan)
        for i, r in enumerate(data):
            v = r[j] if j < len(r) else None
            if _blank(v):
                continue
            if not _is_num(v):
                raise PressureFileError(
                    source, f"cell {_col_letter(j)}{body + 1 + i} of sheet {sheet!r} holds "
                    f"{str(v)[:40]!r}; expected a number", column=names[j],
                )
            out[i] = float(v)
        return out

    notes = [f"read sheet {sheet!r}"]
    if meta:
        notes.append(skipped_note([" ".join(str(v) for v in r if not _blank(v)) for r in meta],
                                  "row"))
    if sheet in wide:
        ch = wide[sheet]
        one_cylinder(source, ch)
        c.check_convention_arg(source, convention)
        unit = c.resolve_unit(source, ch.unit, pressure_unit)
        acol = f"{_col_letter(ch.angle)} ({names[ch.angle]})"
        angle = get(ch.angle)
        c.check_finite(source, angle[:, None], file_rows, [acol], [f"sheet {sheet!r}"],
                       "a finite number")
        raw = np.empty((len(ch.pressure), angle.size))
        for k, j in enumerate(ch.pressure):
            raw[k] = get(j)  # an empty cell: a NaN sample, a problem of its cycle
        return finish_wide(source, angle, raw, file_rows, np.asarray(ch.ids), unit, convention,
                           acol, notes=tuple(notes), angle_factor=ch.angle_factor,
                           angle_offset_deg=angle_offset_deg)

    cyc_col = choose_columns(source, names, units=units, columns=columns, channel=col).cycle

    def get_filled(j):
        v = get(j)
        if j == cyc_col and v.size and np.isfinite(v[0]):
            given = np.isfinite(v)
            last = np.maximum.accumulate(np.where(given, np.arange(v.size), 0))
            v = v[last]
        return v

    return read_table(source, names, get_filled, units=units, columns=columns, channel=col,
                      pressure_unit=pressure_unit, convention=convention, rows=file_rows,
                      notes=tuple(notes), angle_offset_deg=angle_offset_deg)
