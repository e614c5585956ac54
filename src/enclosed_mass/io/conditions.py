r"""Operating conditions of one run or one file: what changes from point to point on a bench.

An engine file describes the engine; a bench point adds its speed, intake state, ignition, the
data's TDC offset and pegging, and the file's angle convention and pressure unit.
:class:`RunConditions` holds them (any may be unstated), :func:`engine_at` applies them to an
engine description, and :func:`prepare_pressure` applies the data corrections of an engine
description (``[indicating]``: TDC offset :math:`\delta`, corrected angle
:math:`\theta - \delta`; pegging) before an estimator sees the pressure.

A table of conditions, one row per file (``estimate --conditions CONDITIONS.csv`` and the
``POINTS.csv`` of ``calibrate-reference``), is read by :func:`read_table` with the columns of
:data:`CONDITION_COLUMNS` parsed by :func:`parse_conditions`: the same names, units and ranges
in both.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..estimators.options import SPEED_RANGE
from ..models.description import PEGGING_CHOICES, EngineSpec
from ..physics.angles import CONVENTIONS as ANGLE_CONVENTIONS
from ._common import PRESSURE_UNITS

__all__ = ["RunConditions", "CONDITION_COLUMNS", "CONDITION_RANGES", "ConditionsFileError", "read_table", "number",
           "parse_conditions", "read_conditions", "engine_at", "prepare_pressure", "pegging_fields"]

CONDITION_COLUMNS = ("file", "speed_rpm", "intake_pressure_bar", "intake_temperature_K", "ignition_deg",
                     "tdc_offset_deg", "angle_convention", "pressure_unit")
"""Columns of a conditions table (``file`` required, the rest optional; an empty cell: not stated)."""
CONDITION_RANGES = {"speed_rpm": (1.0, *SPEED_RANGE), "intake_pressure_bar": (1e5, 0.05, 20.0),
                    "intake_temperature_K": (1.0, 200.0, 500.0), "ignition_deg": (1.0, -720.0, 720.0),
                    "tdc_offset_deg": (1.0, -5.0, 5.0)}
"""Numeric column -> (factor to SI, low, high), the range at the column's unit (also the
range of estimate's flags of the same quantity)."""


class ConditionsFileError(ValueError):
    """A conditions table cannot be used (the message names the row and the column)."""


@dataclass(frozen=True)
class RunConditions:
    """Conditions of one run or file; NaN or None: not stated (the engine file's or the command's).

    Attributes
    ----------
    speed_rpm : float [rpm]
    intake_pressure : float [Pa]
    intake_temperature : float [K]
    ignition : float [rad], firing TDC at 0
    tdc_offset : float [rad], the data's angle of the true firing TDC (corrected angle = file
        angle - offset)
    angle_convention : str or None, of the pressure file: ``"tdc0"`` or ``"paper"``
    pressure_unit : str or None, of the pressure file
    pegging : str or None, one of :data:`~enclosed_mass.models.description.PEGGING_CHOICES`
    """

    speed_rpm: float = math.nan
    intake_pressure: float = math.nan
    intake_temperature: float = math.nan
    ignition: float = math.nan
    tdc_offset: float = math.nan
    angle_convention: str | None = None
    pressure_unit: str | None = None
    pegging: str | None = None

    def __post_init__(self):
        if self.pegging is not None and self.pegging not in PEGGING_CHOICES:
            raise ValueError(f"pegging {self.pegging!r}; accepted {list(PEGGING_CHOICES)}")

    def read_options(self) -> dict:
        """Reader keyword arguments (``convention``, ``pressure_unit``) that are stated."""
        out = {}
        if self.angle_convention is not None:
            out["convention"] = self.angle_convention
        if self.pressure_unit is not None:
            out["pressure_unit"] = self.pressure_unit
        return out

    def apply(self, spec: EngineSpec, speed_rpm, read_options=None):
        """(engine, speed, reader options) of a file at these conditions: :func:`engine_at`,
        the stated speed (else ``speed_rpm``) and :meth:`read_options` over ``read_options``.

        Raises
        ------
        ValueError
            As :func:`engine_at`.
        """
        return engine_at(spec, self), self.speed_or(speed_rpm), {**(read_options or {}), **self.read_options()}

    def speed_or(self, speed_rpm):
        """The speed [rpm] of a file at these conditions: the stated one, else ``speed_rpm``."""
        return self.speed_rpm if math.isfinite(self.speed_rpm) else speed_rpm


def read_table(path, columns, required, what="table") -> list[tuple[int, dict]]:
    """Rows of a CSV table with a header: (1-based row, {column: stripped text}).

    Parameters
    ----------
    path : str or Path
    columns : sequence of str, the accepted columns (any order)
    required : sequence of str, columns that must be there, each cell non-empty
    what : str, the table's name in messages

    Raises
    ------
    ConditionsFileError
        No such file, an unknown or missing column, no rows, an empty required cell.
    """
    path = Path(path)
    if not path.is_file():
        raise ConditionsFileError(f"{path}: {what} file does not exist")
    with path.open(newline="", encoding="utf-8-sig") as fh:
        first = fh.readline()
        other = next((sep for sep in (";", "\t") if sep in first and "," not in first), None)
        if other is not None:  # e.g. a spreadsheet's export with decimal commas
            raise ConditionsFileError(f"{path}: the header is separated by {other!r}: a {what} table must be "
                                      "comma-separated, with '.' as the decimal point")
        fh.seek(0)
        reader = csv.DictReader(fh)
        header = [h.strip() for h in (reader.fieldnames or [])]
        unknown = [h for h in header if h not in columns]
        if unknown:
            raise ConditionsFileError(f"{path}: unknown column(s) {unknown}; accepted {list(columns)}")
        missing = [c for c in required if c not in header]
        if missing:
            raise ConditionsFileError(f"{path}: missing column(s) {missing}; required {list(required)}")
        rows = [{(k or "").strip(): (v or "").strip() for k, v in r.items()} for r in reader]
    if not rows:
        raise ConditionsFileError(f"{path}: no {what} (only a header)")
    for i, r in enumerate(rows, start=1):
        for c in required:
            if not r.get(c):
                raise ConditionsFileError(f"{path}: row {i}, column '{c}': empty")
    return list(enumerate(rows, start=1))


def number(text: str, column: str, where: str, factor: float, low: float, high: float) -> float:
    """A cell as a number in SI (``factor``), within ``low..high`` at the edge unit."""
    try:
        value = float(text)
    except ValueError:
        raise ConditionsFileError(f"{where}, column '{column}': {text!r} is not a number") from None
    if not math.isfinite(value) or not (low <= value <= high):
        raise ConditionsFileError(f"{where}, column '{column}': {value:g} is out of range; "
                                  f"accepted {low:g} to {high:g}")
    return value * factor


def parse_conditions(row: dict, where: str) -> RunConditions:
    """The :data:`CONDITION_COLUMNS` of one row (``file`` apart) as :class:`RunConditions`.

    ``ignition_deg`` is in the row's ``angle_convention`` (default ``tdc0``); the TDC offset is an
    angle difference, the same in both conventions.
    """
    conv = row.get("angle_convention") or None
    if conv is not None and conv not in ANGLE_CONVENTIONS:
        raise ConditionsFileError(f"{where}, column 'angle_convention': {conv!r}; accepted {list(ANGLE_CONVENTIONS)}")
    unit = row.get("pressure_unit") or None
    if unit is not None and unit not in PRESSURE_UNITS:
        raise ConditionsFileError(f"{where}, column 'pressure_unit': {unit!r}; accepted {list(PRESSURE_UNITS)}")

    def opt(column):
        return number(row[column], column, where, *CONDITION_RANGES[column]) if row.get(column) else math.nan

    ign = opt("ignition_deg")
    if math.isfinite(ign):
        ign = math.radians(ign - 360.0 if conv == "paper" else ign)
    return RunConditions(speed_rpm=opt("speed_rpm"), intake_pressure=opt("intake_pressure_bar"),
                         intake_temperature=opt("intake_temperature_K"), ignition=ign,
                         tdc_offset=math.radians(opt("tdc_offset_deg")), angle_convention=conv, pressure_unit=unit)


def read_conditions(path, names=None) -> dict[Path, RunConditions]:
    """A conditions table (``estimate --conditions``): {pressure file: its conditions}.

    Columns :data:`CONDITION_COLUMNS` (header row, any order; only ``file`` required, relative
    to the table's folder). A file listed twice is an error.

    Parameters
    ----------
    path : str or Path
    names : dict, optional
        Filled with {pressure file: its ``file`` cell as written}, in the table's order.

    Raises
    ------
    ConditionsFileError
    """
    path = Path(path)
    out: dict[Path, RunConditions] = {}
    for i, r in read_table(path, CONDITION_COLUMNS, ("file",), what="conditions"):
        file = Path(r["file"])
        file = file if file.is_absolute() else path.parent / file
        key = Path(file).resolve()
        if key in out:
            raise ConditionsFileError(f"{path}: row {i}, column 'file': {r['file']} is listed twice")
        out[key] = parse_conditions(r, f"{path}: row {i}")
        if names is not None:
            names[key] = r["file"]
    return out


def engine_at(spec: EngineSpec, conditions: RunConditions) -> EngineSpec:
    """The engine description at these conditions: intake state, ignition, TDC offset and
    pegging where stated, the rest the engine file's.

    Raises
    ------
    ValueError
        An ignition not between IVC and EVO.
    """
    from ..models.description import EngineFileError

    c = conditions
    b = spec.boundary
    boundary = dataclasses.replace(
        b, intake_pressure=c.intake_pressure if math.isfinite(c.intake_pressure) else b.intake_pressure,
        intake_temperature=c.intake_temperature if math.isfinite(c.intake_temperature) else b.intake_temperature)
    combustion = spec.combustion
    if math.isfinite(c.ignition):
        ivc, evo = spec.valves.intake.closes, spec.valves.exhaust.opens
        if not ivc < c.ignition < evo:
            raise ValueError(f"ignition {math.degrees(c.ignition):g} deg (tdc0) must lie between IVC "
                             f"({math.degrees(ivc):g}) and EVO ({math.degrees(evo):g}) deg")
        combustion = dataclasses.replace(combustion, ignition=c.ignition)
    ind = spec.indicating
    changes = {}
    if math.isfinite(c.tdc_offset):
        changes["tdc_offset"] = c.tdc_offset
    if c.pegging is not None:
        changes["pegging"] = c.pegging
    try:
        indicating = dataclasses.replace(ind, **changes) if changes else ind
    except EngineFileError as exc:
        raise ValueError(str(exc).replace("Indicating: ", "")) from None
    return spec.replace(boundary=boundary, combustion=combustion, indicating=indicating)


def prepare_pressure(theta, pressure, spec: EngineSpec):
    r"""The data corrections of ``spec.indicating``: the TDC offset (the grid moved to the corrected
    angles :math:`\theta - \delta`) and ``pegging = "intake"``
    (:func:`~enclosed_mass.preprocessing.peg_to_intake` at the engine's intake pressure over
    :data:`~enclosed_mass.preprocessing.INTAKE_BDC_WINDOW`).

    Parameters
    ----------
    theta : array (n,) [rad], file angles
    pressure : array (cycles, n) [Pa]
    spec : EngineSpec

    Returns
    -------
    (theta, pressure) : arrays [rad], [Pa]; the inputs themselves when nothing applies

    Raises
    ------
    ValueError
        Intake pegging without samples at intake BDC.
    """
    from ..preprocessing import INTAKE_BDC_WINDOW, peg_to_intake

    ind = spec.indicating
    if ind.tdc_offset != 0.0:
        # the samples keep their values at their corrected angles (as a calibrated TDC phase):
        # no resampling, no sample lost at the edges
        theta = np.asarray(theta, dtype=float) - ind.tdc_offset
    if ind.pegging == "intake":
        theta = np.asarray(theta, dtype=float)
        inside = (theta >= INTAKE_BDC_WINDOW[0]) & (theta <= INTAKE_BDC_WINDOW[1])
        if inside.sum() < 2:
            raise ValueError("pegging 'intake' needs samples at intake BDC (-190..-170 deg); the data cover "
                             f"{math.degrees(theta[0]):g}..{math.degrees(theta[-1]):g} deg: use pegging 'fit' or 'none'")
        p = np.asarray(pressure, dtype=float)
        # a cycle with NaN at BDC keeps NaN (bad_input from the estimator), never a wrong level
        pressure, _ = peg_to_intake(theta, p, spec.boundary.intake_pressure, window=INTAKE_BDC_WINDOW)
    return theta, pressure


def pegging_fields(method: str, pegging: str | None, options) -> dict:
    """Option fields that make ``method`` treat the pressure level as ``pegging`` says.

    ``fit``: the level is fitted (the default of mle, ekf and ukf; ideal-gas-ivc and hgo
    cannot: an error). ``intake`` and ``none``: the level is taken as known (mle without the
    ``offset`` unknown, ekf and ukf with ``offset_std = 0``); its declared uncertainty
    (``[uncertainty] pegging_bar``) stays in the standard error. None: nothing changes.

    Parameters
    ----------
    method : str
    pegging : str or None
    options : EstimateOptions, resolved for ``method``

    Returns
    -------
    dict of option fields (empty when the options already do it)
    """
    if pegging is None:
        return {}
    if pegging not in PEGGING_CHOICES:
        raise ValueError(f"pegging {pegging!r}; accepted {list(PEGGING_CHOICES)}")
    from ..estimators.registry import method_names

    if method not in method_names(absolute_level=False):  # the methods that fit their own offset
        if pegging == "fit":
            raise ValueError(f"pegging 'fit' does not apply to method {method}: it takes the pressure level as "
                             "absolute; use pegging 'intake' or 'none', or method mle, ekf or ukf")
        return {}
    if pegging == "fit":
        return {}
    if method == "mle":
        from ..estimators.bound import information_set
        from ..estimators.mle import DEFAULT_UNKNOWNS

        unknowns = options.extra.unknowns
        if unknowns is None:
            window = options.window if isinstance(options.window, str) else "compression"
            unknowns = DEFAULT_UNKNOWNS.get(window, "offset+heat")
        names = tuple(n for n in information_set(unknowns)[2:] if n != "offset")
        return {"unknowns": names}
    return {"offset_std": 0.0}
