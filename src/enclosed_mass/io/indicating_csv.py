"""Format ``"indicating-csv"``: table exports of indicating systems.

Layout (as commonly exported by combustion-analysis software; check your exporter):

- row 1: column names; row 2: units; then one row per sample;
- separated by tabs or semicolons (the header decides: tab if it contains one);
- decimal comma (a decimal point is accepted too; thousands separators are not);
- the cycle number only on each cycle's first row, blank below it (forward-filled).

Columns are recognised by name (case and punctuation ignored):

- cycle: a name starting with ``cycle``, ``zyklus`` or ``arbeitsspiel``, or ``asp``.
  Optional; without it 720 deg windows are cycles, as in ``csv-long``;
- crank angle: a name containing ``angle`` or ``winkel``, or ``ca``/``kw``/``theta``/
  ``phi``; unit deg (also ``°``, ``°CA``, ``°KW``, ``grad``) or ``rad``;
- pressure: ``channel`` (column name) if given, else the only remaining column whose
  unit is Pa, kPa, bar or MPa. Other columns (time, needle lift, ...) are ignored;
- ``columns="angle=NAME,pressure=NAME[,cycle=NAME]"`` names any of them.

Files may be UTF-8 or Latin-1 (Windows) encoded; blank lines are ignored.
"""

from __future__ import annotations

import re

import numpy as np

from enclosed_mass.io import _common as c
from enclosed_mass.io._docstrings import fill_doc
from enclosed_mass.io.columns import WIDE_TABLE, find_named, parse_columns, wide_columns
from enclosed_mass.io.pressure_data import PressureData, PressureFileError
from enclosed_mass.physics.angles import DEG_PER_RAD

__all__ = ["read_indicating_csv"]

_CYCLE_PREFIXES = ("cycle", "zyklus", "arbeitsspiel")
_CYCLE_NAMES = {"asp", "cyc"}
_ANGLE_WORDS = ("angle", "winkel")
_ANGLE_NAMES = {"ca", "kw", "theta", "phi"}
_DEG_UNITS = {
    "deg",
    "degree",
    "degrees",
    "°",
    "°ca",
    "°kw",
    "°crank",
    "degca",
    "degkw",
    "grad",
    "gradkw",
    "kw",
    "ca",
}
_BLANK_UNITS = {"", "-", "--", "none", "1"}


def _key(name: str) -> str:
    return re.sub(r"[^0-9a-zäöüß°]", "", name.lower())


def _unit_key(unit: str) -> str:
    return re.sub(r"[\s\[\]()]", "", unit.lower())


def _is_cycle(name):
    k = _key(name)
    return k in _CYCLE_NAMES or k.startswith(_CYCLE_PREFIXES)


def _is_angle(name):
    k = _key(name)
    return k in _ANGLE_NAMES or any(w in k for w in _ANGLE_WORDS)


def _pressure_unit_of(unit):
    k = _unit_key(unit)
    for u in c.PRESSURE_UNITS:
        if k == u.lower():
            return u
    return None


def _numeric_row(tokens) -> bool:
    try:
        [float(t) for t in tokens if t.strip()]
    except ValueError:
        return False
    return any(t.strip() for t in tokens)


@fill_doc
def read_indicating_csv(
    path, *, convention="tdc0", pressure_unit=None, channel=None, columns=None
) -> PressureData:
    """Read an indicating-system CSV export (header, units row, decimal comma).

    Parameters
    ----------
    %(file_parameters)s
    channel : str, optional
        Name of the pressure column (case-insensitive) when there are several.
    %(columns)s

    %(returns)s

    %(raises)s
        Missing header or units row, unrecognised or ambiguous columns, truncated or
        non-numeric rows, missing first cycle number, non-finite angles, cycles of
        other angles, implausible median peak pressure (wrong unit).
        %(cycle_problems)s
    """
    source, text = c.read_text(path)
    c.check_convention_arg(source, convention)
    rows, lines = c.data_lines(text, comment=None)
    if not lines:
        raise PressureFileError(
            source, "no header row; expected column names, a units row and data"
        )
    delim = "\t" if "\t" in lines[0] else ";"
    names = [h.strip().strip("\"'").strip() for h in lines[0].split(delim)]
    while len(names) > 1 and not names[-1]:
        names.pop()
    if len(names) < 2:
        raise PressureFileError(
            source,
            f"header has {len(names)} column(s); expected at least crank angle and pressure, "
            "separated by tabs or semicolons",
            row=rows[0],
        )
    if len(lines) < 2:
        raise PressureFileError(source, "no units row under the header", row=rows[0])
    units_tok = [u.strip().strip("\"'").strip() for u in lines[1].split(delim)]
    if _numeric_row([t.replace(",", ".") for t in units_tok]):
        raise PressureFileError(
            source,
            "expected a units row under the header (e.g. '-;deg;bar'), found numbers",
            row=rows[1],
        )
    if len(units_tok) < len(names):
        units_tok += [""] * (len(names) - len(units_tok))
    units = units_tok[: len(names)]

    def col(j):
        return f"{j + 1} ({names[j]})"

    given = parse_columns(columns, source)
    if not given and channel is None and wide_columns(source, names, units, rows[0]) is not None:
        raise PressureFileError(source, WIDE_TABLE, row=rows[0])  # not one pressure column
    if "pressure" in given:
        if channel is not None and str(channel).strip() != given["pressure"]:
            raise PressureFileError(source, "channel= and columns= name different pressure columns")
        channel = given["pressure"]
    cyc = [j for j, n in enumerate(names) if _is_cycle(n)]
    if "cycle" in given:
        cyc = [find_named(source, names, given["cycle"], "cycle", rows[0])]
    ang = [j for j, n in enumerate(names) if _is_angle(n) and j not in cyc]
    if "angle" in given:
        ang = [find_named(source, names, given["angle"], "angle", rows[0])]
    if len(cyc) > 1:
        raise PressureFileError(
            source, f"several cycle columns {[names[j] for j in cyc]}", row=rows[0]
        )
    if not ang:
        raise PressureFileError(
            source,
            f"no crank-angle column among {names}; expected a name like 'Crank angle' or 'KW'",
            row=rows[0],
        )
    if len(ang) > 1:
        raise PressureFileError(
            source, f"several crank-angle columns {[names[j] for j in ang]}", row=rows[0]
        )
    ja = ang[0]
    jc = cyc[0] if cyc else None
    ukey = _unit_key(units[ja])
    if ukey in _DEG_UNITS:
        angle_factor = 1.0
    elif ukey == "rad":
        angle_factor = DEG_PER_RAD
    else:
        raise PressureFileError(
            source,
            f"crank-angle unit {units[ja]!r} not recognised; expected deg (°, °CA, °KW) or rad",
            row=rows[1],
            column=col(ja),
        )

    others = [j for j in range(len(names)) if j not in (ja, jc)]
    if channel is not None:
        match = [j for j in range(len(names)) if names[j].lower() == str(channel).strip().lower()]
        if not match:
            raise PressureFileError(
                source, f"no column named {channel!r}; columns are {names}", row=rows[0]
            )
        jp = match[0]
        stated = _pressure_unit_of(units[jp])
        if stated is None and _unit_key(units[jp]) not in _BLANK_UNITS:
            raise PressureFileError(
                source,
                f"unit {units[jp]!r} is not a pressure unit; "
                f"expected one of {', '.join(c.PRESSURE_UNITS)}",
                row=rows[1],
                column=col(jp),
            )
    else:
        found = [j for j in others if _pressure_unit_of(units[j])]
        if not found:
            raise PressureFileError(
                source,
                f"no column with a pressure unit ({', '.join(c.PRESSURE_UNITS)}) in units row "
                f"{units}; name the pressure column with channel=",
                row=rows[1],
            )
        if len(found) > 1:
            raise PressureFileError(
                source,
                f"several pressure columns {[names[j] for j in found]}; choose one with channel=",
                row=rows[0],
            )
        jp = found[0]
        stated = _pressure_unit_of(units[jp])
    unit = c.resolve_unit(source, stated, pressure_unit, col(jp))

    drows = rows[2:]
    if not drows:
        raise PressureFileError(source, "no data rows after the header and units rows")
    dlines = [ln.replace(",", ".") for ln in lines[2:]]
    cells = c.split_fields(source, dlines, drows, delim, ncols=len(names))
    values = c.to_float(
        source, cells[:, [ja, jp]], drows, [ja + 1, jp + 1], [names[ja], names[jp]],
        nonfinite_ok=(1,),
    )
    angle = values[:, 0] * angle_factor
    raw = values[:, 1]
    acol = col(ja)
    c.check_angles(source, angle, convention, acol)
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
                column=col(jc),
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
            source, filled[last], angle, raw, drows, col(jc), acol
        )
    return c.finish(source, grid, p, unit, ids, convention, acol, col(jp), present=present)
