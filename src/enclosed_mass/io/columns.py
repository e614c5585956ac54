"""Which column of a table is the crank angle, the pressure and the cycle number.

Shared by every tabular reader (csv-long, Parquet, Excel, TDMS, HDF5 tables). A column
name is split into a *key* and a *unit*:

- the unit is taken from brackets at the end (``Crank Angle [deg]``, ``p (MPa)``,
  ``PCYL1 {bar}``; longer text with spaces there is a label, ``Pressure (Cyl 1)``), from ``/ unit`` or ``in unit`` at the end (``p / bar``), or from a
  last ``_``/space/``.``-separated word that is a unit (``pcyl1_bar``, ``pressure_kpa``,
  ``crank_angle_deg``); a separate unit (a units row, a channel property) may be given;
- the key is the rest, lower case, letters and digits only (``Crank Angle`` ->
  ``crankangle``); for pressure a trailing channel number is ignored (``pcyl1``).

Angle keys are :data:`ANGLE_KEYS`, pressure keys :data:`PRESSURE_KEYS`, cycle keys
:data:`CYCLE_KEYS`. When no pressure name fits, a column whose unit is a pressure unit
is a pressure candidate whatever its name (``Kanal 3 [bar]``); a column with a pressure
name but a unit that is not a pressure unit (``pcyl [V]``) is not. Exactly one candidate of each role is taken; two that fit are an
error asking for ``columns={"angle": ..., "pressure": ...}`` (``--columns`` on the
command line), and a refusal lists the columns found.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from enclosed_mass.io import _common as c
from enclosed_mass.io.pressure_data import PressureFileError
from enclosed_mass.physics.angles import DEG_PER_RAD

__all__ = [
    "ANGLE_KEYS",
    "PRESSURE_KEYS",
    "CYCLE_KEYS",
    "ROLES",
    "ColumnChoice",
    "WideChoice",
    "LAYOUTS",
    "WIDE_TABLE",
    "wide_columns",
    "one_cylinder",
    "split_name",
    "parse_columns",
    "choose_columns",
    "is_unit_row",
    "find_named",
    "pressure_unit_of",
    "GAUGE_NOTE",
    "TIME_SAMPLED",
    "angle_factor_of",
]

ROLES = ("angle", "pressure", "cycle")

ANGLE_KEYS = frozenset({
    "crankangle", "crankangledeg", "crankangledegrees", "crank", "cad", "ca", "cadeg", "angle",
    "angledeg", "theta", "thetadeg", "phi", "kw", "kurbelwinkel", "winkel", "deg", "degca",
    "crankdeg", "kurbelwinkelgrad",
})
"""Keys (see the module docstring) of crank-angle columns."""

PRESSURE_KEYS = frozenset({
    "pressure", "p", "pcyl", "pcylinder", "cylinderpressure", "cylpressure", "cylpress",
    "incylinderpressure", "pressurecyl", "pressurecylinder", "press", "pc", "pzyl", "mean",
    "zylinderdruck", "zyldruck", "druck", "brennraumdruck", "pbr",
})
"""Keys of cylinder-pressure columns (a trailing channel number is ignored)."""

CYCLE_KEYS = frozenset({
    "cycle", "cycles", "cycleno", "cyclenr", "cyclenumber", "cyclenum", "cycleid", "cyc",
    "ncycle", "zyklus", "zyklusnr", "zyklusnummer", "arbeitsspiel", "asp",
})
"""Keys of cycle-number columns."""

_ANGLE_UNITS = {
    "deg": 1.0, "degree": 1.0, "degrees": 1.0, "°": 1.0, "°ca": 1.0, "°kw": 1.0, "degca": 1.0,
    "degcrank": 1.0, "°crank": 1.0, "cad": 1.0, "grad": 1.0, "gradkw": 1.0, "rad": DEG_PER_RAD,
}
_NO_UNIT = {"", "-", "--", "1", "none", "#", "no", "nr"}
_BRACKETS = tuple(
    re.compile(r"^(.*?)\s*" + re.escape(o) + r"\s*(.*?)\s*" + re.escape(c) + r"\s*$")
    for o, c in ("[]", "()", "{}")
)
_ABSOLUTE = re.compile(r"(bar|pa|psi)\s*\(\s*(?:a|abs)\s*\)", re.IGNORECASE)
_SLASH = re.compile(r"^(.*?\S)\s*(?:/|\s+in\s+)\s*([^\s/]+)\s*$", re.IGNORECASE)


_GAUGE = ("(g)", "(gauge)", "gauge", "(rel)", "rel", "g")


def _unit_and_gauge(text):
    """(canonical pressure unit or None, True for a gauge unit such as ``barg``)."""
    k = str(text).strip().lower().replace(" ", "")
    for suffix in ("(a)", "(abs)", "abs"):  # absolute is what every reader assumes
        if k.endswith(suffix) and len(k) > len(suffix):
            k = k[: -len(suffix)]
    if k.endswith("a") and k[:-1] in c._UNIT_LOOKUP and k not in c._UNIT_LOOKUP:
        return c._UNIT_LOOKUP[k[:-1]], False  # bara, kPaa, psia
    if k in c._UNIT_LOOKUP:
        return c._UNIT_LOOKUP[k], False
    base = next((k[: -len(g)] for g in _GAUGE if k.endswith(g) and k[: -len(g)] in c._UNIT_LOOKUP),
                None)
    return (c._UNIT_LOOKUP[base], True) if base else (None, False)


def pressure_unit_of(text):
    """Canonical pressure unit of a unit text (``"bar"``, ``"kPa"``, ``"bar(a)"``, gauge
    ``"barg"``, ``"bar(g)"``), or None."""
    return _unit_and_gauge(text)[0]


GAUGE_NOTE = (
    "pressure column {name!r} states a gauge unit ({unit!r}): read as {canon} relative to "
    "ambient, not absolute; the estimators need absolute pressure: peg the data or add "
    "the ambient pressure (the plausibility check's gauge advice applies)"
)
"""The note of a pressure column in a gauge unit (``barg``, ``bar(g)``)."""


def angle_factor_of(text):
    """Factor [deg/unit] of an angle unit text (``"deg"``, ``"°KW"``, ``"rad"``), or None."""
    return _ANGLE_UNITS.get(str(text).strip().strip("[]()").strip().lower().replace(" ", ""))


def _is_unit(text) -> bool:
    return pressure_unit_of(text) is not None or angle_factor_of(text) is not None


def _strip_unit(name):
    """(name without its unit, unit text or None); see the module docstring."""
    s = _ABSOLUTE.sub(r"\1", str(name).strip().strip("\"'").strip())  # bar(a): bar
    unit = None
    m = next((m for m in (b.match(s) for b in _BRACKETS) if m and m.group(1)), None)
    if m:
        # "[V]" is a unit (of another quantity); "(Cyl 1)" is a label, not a unit
        s = m.group(1)
        unit = m.group(2) if (" " not in m.group(2) and len(m.group(2)) <= 8) else None
        unit = unit or None
    else:
        m = _SLASH.match(s)
        if m and _is_unit(m.group(2)):
            s, unit = m.group(1), m.group(2)
        else:
            words = [w for w in re.split(r"[_\s.\-]+", s) if w]
            if len(words) > 1 and _is_unit(words[-1]):
                unit = words[-1]
                s = " ".join(words[:-1])
    return s, unit


def _key(text) -> str:
    return re.sub(r"[^0-9a-zäöüß°]", "", text.lower())


def split_name(name):
    """(key, unit text or None) of a column name; see the module docstring."""
    s, unit = _strip_unit(name)
    return _key(s), unit


def _units_of(split, units):
    """Unit text of each column: the separate unit where given, else the name's."""
    out = []
    for j, (_, u) in enumerate(split):
        extra = None if units is None or j >= len(units) else str(units[j] or "").strip()
        out.append(extra if extra and extra.lower() not in _NO_UNIT else u)
    return out


def _angle_ok(key, unit) -> bool:
    return key in ANGLE_KEYS and (unit is None or angle_factor_of(unit) is not None)


LAYOUTS = (
    "layouts read: a long table (crank angle, pressure and optional cycle columns, one "
    "sample per row) or a wide table (crank angle, then one column per cycle named like "
    "'Cycle 1', 'Zyklus 1', 'p1', 'PCYL1_1', '1', or all alike such as 'p [bar]'); "
    "rename the cycle columns so, or convert to a long CSV 'cycle,crank_angle_deg,"
    "pressure_bar' (enclosed_mass.io.write_long_csv)"
)
"""What a refusal of an unrecognised table says about the layouts read."""

WIDE_TABLE = (
    "a wide table (crank angle, then one pressure column per cycle); read it as format "
    "'wide-text' (text/CSV with the header on its first line, detected so) or 'excel', or "
    "convert it to a long CSV 'cycle,crank_angle_deg,pressure_bar' "
    "(enclosed_mass.io.write_long_csv)"
)
"""What a long-table reader says about a wide table it cannot read."""

_TIME_KEY = re.compile(r"(?:time|zeit|t|timestamp)(?:s|sec|ms|us)?")
TIME_SAMPLED = (
    "column {name!r} looks like time: time-sampled data must be converted to crank angle "
    "first (at a constant speed crank_angle_deg = angle at t = 0 + 6 * speed_rpm * t, as "
    "the mdf4 reader converts a time master with speed_rpm and angle_offset_deg), then "
    "written as a long table with a crank_angle_deg column"
)
"""What a refusal of a table without an angle but with a time column says."""

_CYLINDER_PREFIX = re.compile(r"^(?:cyl|cylinder|zyl|zylinder)\d+(?=.)")
_NUMBERED = re.compile(r"^(.*?)[\s_.\-#:]*(\d+)$")
# a pressure name with a single number is a cylinder's channel (pcyl1..pcyl4 of one
# engine), not a cycle: a wide table needs the cycle number after it (PCYL1_1)
_CYLINDER_WORDS = ("cyl", "zyl")


def _cycle_stem(stem, sep) -> bool:
    """True when the text before a column's number names a cycle column of a wide table."""
    k = _key(stem)
    if not k or k in CYCLE_KEYS or k.startswith(("cycle", "zyklus", "arbeitsspiel")):
        return True
    if k in PRESSURE_KEYS:
        return not any(w in k for w in _CYLINDER_WORDS)
    # a channel number, then the cycle's (PCYL1_1, p2.17)
    return _channel_stem(stem, sep)


def _channel_stem(stem, sep) -> bool:
    """True when the text before a column's number is a pressure channel's (``PCYL1_``)."""
    k = _key(stem)
    return bool(sep) and bool(k) and k[-1].isdigit() and k.rstrip("0123456789") in PRESSURE_KEYS


@dataclass(frozen=True)
class WideChoice:
    """The columns of a wide table: crank angle, then one pressure column per cycle.

    Attributes
    ----------
    angle : int
        0-based position of the crank-angle column [deg after ``angle_factor``].
    pressure : tuple of int
        Positions of the cycles' pressure columns, in file order.
    ids : tuple of int
        Cycle number of each pressure column (from its name, else 1..N).
    unit : str or None
        Pressure unit stated by the names or a units row (None: not stated).
    angle_factor : float
        Factor from the file's angle unit to deg [deg/unit].
    cylinders : tuple of str
        The channels (``PCYL1``, ``PCYL3``) of a table holding the cycles of several
        cylinders (``PCYL1_1..``, ``PCYL3_1..``); empty for one cylinder. Such a table
        is read only with ``channel=`` naming one (:func:`one_cylinder`).
    """

    angle: int
    pressure: tuple
    ids: tuple
    unit: str | None
    angle_factor: float = 1.0
    cylinders: tuple = ()


def one_cylinder(source, choice, row=None) -> None:
    """Refuse a wide table of several cylinders' cycles read without ``channel=``."""
    if len(choice.cylinders) > 1:
        raise PressureFileError(
            source, f"a wide table of the cycles of {len(choice.cylinders)} cylinders "
            f"{list(choice.cylinders)}; choose one with channel= (e.g. channel="
            f"{choice.cylinders[-1]!r}, --channel {choice.cylinders[-1]})", row=row,
        )


def _wide_layout(source, names, split, unit_of, row, channel=None):
    """WideChoice of cleaned names, or None when they are not a wide table's header.

    Wide: one angle column, and two or more other columns, all numbered alike (one stem,
    :func:`_cycle_stem`) or all the same pressure name; one unit for all of them. Stems
    of cylinder channels (``PCYL1_N``, ``PCYL3_N``) that differ are several cylinders:
    ``channel`` (``"PCYL3"``, ``"PCYL3_*"``) keeps that cylinder's columns.
    """
    angles = [j for j in range(len(names)) if _angle_ok(split[j][0], unit_of[j])]
    if len(angles) != 1:
        return None
    ja = angles[0]
    cols = [j for j in range(len(names)) if j != ja]
    stated = {None if unit_of[j] is None else pressure_unit_of(unit_of[j]) or "?"
              for j in cols}
    if len(cols) < 2 or len(stated) != 1 or "?" in stated:
        return None  # units that differ, or one that is not a pressure unit (pcyl [V])
    unit = stated.pop()
    texts = [_strip_unit(names[j])[0] for j in cols]
    ms = [_NUMBERED.match(t) for t in texts]
    cylinders = ()
    stems = {_key(m.group(1)): m.group(1) for m in ms} if all(ms) else {}
    seps = [t[len(m.group(1)) : m.start(2)] for t, m in zip(texts, ms)] if stems else []
    channels = all(_channel_stem(m.group(1), s) for m, s in zip(ms, seps))
    if len(stems) > 1 and not channels:
        return None
    if stems and channels and (len(stems) > 1 or channel is not None):
        if channel is None:
            cylinders = tuple(stems.values())
        else:
            want = _key(str(channel).rstrip("*?").strip())
            keep = [i for i, m in enumerate(ms) if _key(m.group(1)) == want]
            if not keep:
                raise PressureFileError(
                    source, f"no cylinder {channel!r} in the wide table; its cylinders are "
                    f"{list(stems.values())}", row=row,
                )
            cols, texts, ms = ([x[i] for i in keep] for x in (cols, texts, ms))
    if cylinders:
        ids = [int(m.group(2)) for m in ms]
    elif all(ms) and len({_key(m.group(1)) for m in ms}) == 1:
        sep = texts[0][len(ms[0].group(1)) : ms[0].start(2)]
        if not _cycle_stem(ms[0].group(1), sep):
            return None
        ids = [int(m.group(2)) for m in ms]
        seen = {}
        for j, k in zip(cols, ids):
            if k in seen:
                raise PressureFileError(
                    source, f"duplicate cycle names {names[seen[k]]!r} (column {seen[k] + 1}) "
                    f"and {names[j]!r}: cycle {k} twice; expected one column per cycle",
                    row=row, column=f"{j + 1} ({names[j]})",
                )
            seen[k] = j
    elif len({n.lower() for n in (names[j] for j in cols)}) == 1 and (
        split[cols[0]][0].rstrip("0123456789") in PRESSURE_KEYS or unit is not None
    ):
        ids = list(range(1, len(cols) + 1))  # 'p [bar]' in every column: cycles 1..N
    else:
        return None
    ua = unit_of[ja]
    factor = 1.0 if ua is None else angle_factor_of(ua)
    return WideChoice(angle=ja, pressure=tuple(cols), ids=tuple(ids), unit=unit,
                      angle_factor=factor, cylinders=cylinders)


def wide_columns(source, names, units=None, row=None, channel=None) -> WideChoice | None:
    """The columns of a wide table's header, or None when it is not one.

    A header :func:`choose_columns` reads (one pressure column, or a cycle column) is a
    long table, not a wide one: the wide layout is only taken where the long one fails.

    Parameters
    ----------
    source, names, units, row
        As :func:`choose_columns`.
    channel : str, optional
        The cylinder (``"PCYL3"``) of a table of several cylinders' cycles.

    Returns
    -------
    WideChoice or None

    Raises
    ------
    PressureFileError
        Two columns named for the same cycle, a ``channel`` that is none of the
        table's cylinders.
    """
    names = [str(n).strip().strip("\"'").strip() for n in names]
    split = [split_name(n) for n in names]
    lay = _wide_layout(source, names, split, _units_of(split, units), row, channel)
    if lay is None:
        return None
    try:
        choose_columns(source, names, units=units, row=row)
    except PressureFileError:
        return lay
    return None


@dataclass(frozen=True)
class ColumnChoice:
    """The columns of a table that hold angle, pressure and (optional) cycle number.

    Attributes
    ----------
    angle, pressure : int
        0-based positions of the crank-angle [deg after ``angle_factor``] and pressure
        columns.
    cycle : int or None
        Position of the cycle-number column.
    unit : str or None
        Pressure unit stated by the name or units row (None: not stated).
    angle_factor : float
        Factor from the file's angle unit to deg [deg/unit] (1 for deg).
    notes : tuple of str
        What the reader should add to ``PressureData.notes`` (a gauge unit).
    """

    angle: int
    pressure: int
    cycle: int | None
    unit: str | None
    angle_factor: float = 1.0
    notes: tuple = ()


def parse_columns(spec, source="<arguments>"):
    """``"angle=NAME,pressure=NAME[,cycle=NAME]"`` (or a dict) as a dict of role -> name.

    Raises
    ------
    PressureFileError
        Unknown role, a role given twice, an empty name.
    """
    if spec is None:
        return {}
    if isinstance(spec, dict):
        items = list(spec.items())
    else:
        items = []
        for part in str(spec).split(","):
            if not part.strip():
                continue
            role, eq, name = part.partition("=")
            if not eq:
                raise PressureFileError(
                    source, f"columns entry {part.strip()!r} is not ROLE=NAME; "
                    "expected e.g. 'angle=CAD,pressure=mean[,cycle=cycle]'",
                )
            items.append((role, name))
    out = {}
    for role, name in items:
        role = str(role).strip().lower()
        if role not in ROLES:
            raise PressureFileError(
                source, f"unknown column role {role!r}; expected {', '.join(ROLES)}"
            )
        if role in out:
            raise PressureFileError(source, f"column role {role!r} given twice")
        if not str(name).strip():
            raise PressureFileError(source, f"column role {role!r} has an empty name")
        out[role] = str(name).strip()
    return out


def find_named(source, names, wanted, role, row=None) -> int:
    """Position of the column named ``wanted`` (exact, else case-insensitive) or an error."""
    exact = [j for j, n in enumerate(names) if str(n).strip() == wanted]
    if not exact:
        low = wanted.lower()
        exact = [j for j, n in enumerate(names) if str(n).strip().lower() == low]
    if len(exact) != 1:
        why = "no" if not exact else "more than one"
        raise PressureFileError(
            source, f"{why} column named {wanted!r} ({role}); columns are {list(names)}", row=row
        )
    return exact[0]


def choose_columns(source, names, units=None, columns=None, channel=None, row=None,
                   cycle_optional=True) -> ColumnChoice:
    """Find the angle, pressure and cycle columns of a table by name.

    Parameters
    ----------
    source : str
        File name for messages.
    names : sequence of str
        Column names as in the file.
    units : sequence of str, optional
        A unit per column (units row, channel property); overrides the unit in the name.
    columns : dict or str, optional
        Explicit choice, see :func:`parse_columns`; unnamed roles are still found by name.
    channel : str, optional
        Name of the pressure column (same as ``columns={"pressure": channel}``).
    row : int, optional
        Line of the header, for messages.

    Returns
    -------
    ColumnChoice

    Raises
    ------
    PressureFileError
        No angle or pressure column, or two that fit (listing the columns found and
        asking for ``columns=``), duplicate names, a unit that contradicts the role.
    """
    names = [str(n).strip().strip("\"'").strip() for n in names]
    given = parse_columns(columns, source)
    if channel is not None:
        if "pressure" in given and given["pressure"] != str(channel).strip():
            raise PressureFileError(source, "channel= and columns= name different pressure columns")
        given["pressure"] = str(channel).strip()
    split = [split_name(n) for n in names]
    unit_of = _units_of(split, units)
    listing = f"columns found: {names}"
    ask = "name them with columns='angle=NAME,pressure=NAME[,cycle=NAME]'"

    def pick(role, candidates):
        if role in given:
            return find_named(source, names, given[role], role, row)
        if len(candidates) == 1:
            return candidates[0]
        if not candidates and role == "cycle":
            return None
        # a table without a cycle column may be meant as a wide one: say which layouts
        # are read rather than ask for one column (which would read one cycle)
        layouts = ""
        if role == "pressure" and jc is None:
            if not given and _wide_layout(source, names, split, unit_of, row) is not None:
                raise PressureFileError(source, f"{WIDE_TABLE}; {listing}", row=row)
            layouts = f"; {LAYOUTS}"
        if not candidates:
            timed = [n for n, (k, u) in zip(names, split) if _TIME_KEY.fullmatch(k)
                     or (u or "").strip("[]() ").lower() in ("s", "ms", "us", "µs")]
            if role == "angle" and timed:
                layouts += f"; {TIME_SAMPLED.format(name=timed[0])}"
            raise PressureFileError(
                source, f"no {role} column recognised; {listing}; {ask}{layouts}", row=row
            )
        raise PressureFileError(
            source,
            f"several {role} columns fit: {[names[j] for j in candidates]}; {ask}{layouts}",
            row=row,
        )

    def angle_ok(j):
        return _angle_ok(split[j][0], unit_of[j])

    def pressure_named(j):
        k, u = split[j][0], unit_of[j]
        k = _CYLINDER_PREFIX.sub("", k)  # Cyl1_Pressure, Zyl3Druck: the cylinder's channel
        named = k in PRESSURE_KEYS or k.rstrip("0123456789") in PRESSURE_KEYS
        return named and (u is None or pressure_unit_of(u) is not None)

    def pressure_by_unit(j):
        return unit_of[j] is not None and pressure_unit_of(unit_of[j]) is not None

    def cycle_ok(j):
        return split[j][0] in CYCLE_KEYS

    taken_names = {given[r].lower() for r in given}
    free = [j for j in range(len(names)) if names[j].lower() not in taken_names]
    jc = None
    ja = pick("angle", [j for j in free if angle_ok(j)])
    jc = pick("cycle", [j for j in free if cycle_ok(j) and j != ja])
    rest = [j for j in free if j not in (ja, jc)]
    # a cylinder-pressure name first; any other column in a pressure unit (an intake or
    # rail pressure) only when no name fits
    jp = pick("pressure", [j for j in rest if pressure_named(j)]
              or [j for j in rest if pressure_by_unit(j)])
    chosen = [j for j in (ja, jp, jc) if j is not None]
    if len(set(chosen)) != len(chosen):
        raise PressureFileError(
            source, f"one column chosen for two roles; {listing}", row=row
        )
    dup = [names[j] for j in chosen if [n.lower() for n in names].count(names[j].lower()) > 1]
    if dup:
        raise PressureFileError(source, f"duplicate column names {sorted(set(dup))}", row=row)
    ua = unit_of[ja]
    factor = 1.0 if ua is None else angle_factor_of(ua)
    if factor is None:
        raise PressureFileError(
            source, f"unit {ua!r} of angle column {names[ja]!r} is not an angle unit "
            "(deg or rad)", row=row,
        )
    up = unit_of[jp]
    unit = None if up is None else pressure_unit_of(up)
    if up is not None and unit is None:
        raise PressureFileError(
            source, f"unit {up!r} of pressure column {names[jp]!r} is not a pressure unit; "
            f"expected one of {', '.join(c.PRESSURE_UNITS)}", row=row,
        )
    notes = ()
    if up is not None and _unit_and_gauge(up)[1]:
        notes = (GAUGE_NOTE.format(name=names[jp], unit=up, canon=unit),)
    return ColumnChoice(angle=ja, pressure=jp, cycle=jc, unit=unit, angle_factor=factor,
                        notes=notes)


_OTHER_UNIT = re.compile(r"[^\s\d.+\-][^\s]{0,7}")  # ms, V, °C, 1/min is not taken


def is_unit_row(cells) -> bool:
    """True when every non-blank cell is a unit (a units row under a header): at least
    one a pressure or angle unit, the others such or a short word of another quantity's
    unit (``ms``, ``V``, ``°C`` of a time, needle-lift or temperature column)."""
    toks = [str(t).strip().strip("\"'").strip().strip("[]()") for t in cells]
    filled = [t for t in toks if t.lower() not in _NO_UNIT]
    known = [_is_unit(t) for t in filled]
    return any(known) and all(k or _OTHER_UNIT.fullmatch(t) for k, t in zip(known, filled))
