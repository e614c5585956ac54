"""Engine description as data: TOML engine files, validated into frozen dataclasses.

An engine file is TOML with one table per physical concept. Keys carry their unit in
their name (``bore_mm``, ``wall_temperature_K``), so a file reads without a manual;
:func:`load_engine` converts every value to SI and checks it against an accepted range.
A bad file fails with one :class:`EngineFileError` naming the field, the value and the
accepted range.

Angles in engine files are crank-angle degrees in the indicating convention
(firing TDC at 0, cycle -360..360); a file may say ``angle_convention = "paper"``
(0..720, firing TDC at 360) in its ``[engine]`` table, and is converted on load.

Built-in engines live in ``enclosed_mass/models/engines/*.toml``; :func:`builtin_engines`
lists them, ``load_engine("paper-si-1.2")`` loads one by name.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import tomli_w

from ..physics.angles import RAD_PER_DEG

__all__ = [
    "EngineFileError",
    "Geometry",
    "Valve",
    "Valves",
    "Woschni",
    "HeatTransfer",
    "Combustion",
    "Gas",
    "Boundary",
    "Uncertainty",
    "DEFAULT_UNCERTAINTY",
    "CalibrationTable",
    "Indicating",
    "DEFAULT_INDICATING",
    "PEGGING_CHOICES",
    "EngineSpec",
    "load_engine",
    "builtin_engines",
    "engine_to_dict",
    "write_engine",
    "require_described",
    "ASSUMED_DEFAULTS",
    "DEFAULT_ENGINE",
]

DEFAULT_ENGINE = "paper-si-1.2"


class EngineFileError(ValueError):
    """An engine file is missing a field, has a wrong type or an out-of-range value."""


@dataclass(frozen=True)
class Geometry:
    """Cylinder geometry.

    Attributes
    ----------
    bore : float [m]
    stroke : float [m]
    rod : float [m], connecting-rod length
    compression_ratio : float [-]
    cylinders : int [-]
    """

    bore: float
    stroke: float
    rod: float
    compression_ratio: float
    cylinders: int

    def __post_init__(self):
        # the engine file's ranges also for a Geometry made in Python (spec.replace): a CR of -1
        # failed deep in the virtual engine's ODE solver
        _check_ranges(self, "geometry", "Geometry")


@dataclass(frozen=True)
class Valve:
    """One valve group (all intake or all exhaust valves of a cylinder).

    Attributes
    ----------
    opens : float [rad], crank angle where lift leaves zero (firing TDC at 0)
    closes : float [rad], crank angle where lift returns to zero, > opens
    max_lift : float [m]
    diameter : float [m], reference (inner seat) diameter
    count : int [-], valves of this kind per cylinder
    discharge_coefficient : float [-]
    """

    opens: float
    closes: float
    max_lift: float
    diameter: float
    count: int
    discharge_coefficient: float


@dataclass(frozen=True)
class Valves:
    """Intake and exhaust valve groups."""

    intake: Valve
    exhaust: Valve


@dataclass(frozen=True)
class Woschni:
    r"""Woschni (1967) correlation constants, paper eq. (4) (corrected, PAPER-NOTES 5).

    :math:`h = C\,B^{-0.2}\,p_{bar}^{0.8}\,T^{-0.53}\,w^{0.8}`,
    :math:`w = C_1 \bar S_p + C_2 \frac{V_d T_1}{p_1 V_1}(p - p_{mot})`.

    Attributes
    ----------
    coefficient : float [W m^-1.8 bar^-0.8 K^0.53 s^0.8], 130 in Woschni's original
    c1_gas_exchange : float [-]
    c1_closed : float [-]
    c2_combustion : float [m/(s K)]
    scale : float [-], multiplier of h (1 = Woschni)
    """

    coefficient: float
    c1_gas_exchange: float
    c1_closed: float
    c2_combustion: float
    scale: float = 1.0


@dataclass(frozen=True)
class HeatTransfer:
    """Wall heat transfer.

    Attributes
    ----------
    wall_temperature : float [K]
    woschni : Woschni
    k1 : float [m/K], reduced wall-loss constant, eq. (8)
    k0 : float [m/K], reduced wall-loss constant, eq. (8)
    """

    wall_temperature: float
    woschni: Woschni
    k1: float
    k0: float


@dataclass(frozen=True)
class Combustion:
    """Wiebe combustion defaults and fuel.

    Attributes
    ----------
    wiebe_a : float [-], efficiency parameter (6.908 gives 99.9 % burned)
    wiebe_m : float [-], form factor
    duration : float [rad], burn duration Delta_theta
    ignition : float [rad], default ignition (start of combustion), firing TDC at 0
    lhv : float [J/kg], lower heating value
    afr_stoich : float [-], stoichiometric air-fuel mass ratio
    air_fuel_equivalence : float [-], lambda = AFR / AFR_stoich
    """

    wiebe_a: float
    wiebe_m: float
    duration: float
    ignition: float
    lhv: float
    afr_stoich: float
    air_fuel_equivalence: float


@dataclass(frozen=True)
class Gas:
    """Working-gas properties.

    Attributes
    ----------
    model : str, "constant" (paper) or "variable" (NASA polynomials, see thermo)
    r : float [J/(kg K)], specific gas constant of the constant model
    cv : float [J/(kg K)], specific heat at constant volume of the constant model
    fuel : str, fuel species for the variable model ("isooctane")
    charge : str, "premixed" (fuel vapour in the fresh charge, port injection) or "air"
        (direct injection: the fresh charge is air; the burned gas stays the fuel's
        products)
    """

    model: str
    r: float
    cv: float
    fuel: str = "isooctane"
    charge: str = "premixed"


@dataclass(frozen=True)
class Boundary:
    """Manifold boundary conditions and defaults of the operating point.

    Attributes
    ----------
    intake_pressure : float [Pa], default for motored runs
    intake_temperature : float [K]
    exhaust_pressure : float [Pa]
    exhaust_temperature : float [K]
    """

    intake_pressure: float
    intake_temperature: float
    exhaust_pressure: float
    exhaust_temperature: float


@dataclass(frozen=True)
class Uncertainty:
    """One-sigma uncertainties of the engine description, propagated into every standard
    error (:mod:`enclosed_mass.estimators.uncertainty`).

    Attributes
    ----------
    compression_ratio : float [-], absolute
    tdc_phase : float [rad], of the data's crank angle against the true TDC
    cv_level : float [-], relative uncertainty of the gas's cv level (``gas.cv_J_per_kgK``
        or the NASA polynomials); gamma - 1 scales as 1/cv
    heat_transfer_scale : float [-], relative uncertainty of the wall-heat coefficient
    wall_temperature : float [K]
    temperature_ivc : float [K], the IVC-temperature prior's standard deviation
    pegging : float [Pa], absolute pressure level (pegging offset)
    """

    compression_ratio: float = 0.3
    tdc_phase: float = 0.3 * RAD_PER_DEG
    cv_level: float = 0.015
    heat_transfer_scale: float = 0.3
    wall_temperature: float = 30.0
    temperature_ivc: float = 15.0
    pegging: float = 0.05e5


DEFAULT_UNCERTAINTY = Uncertainty()


@dataclass(frozen=True)
class CalibrationTable:
    r"""A calibration to bench reference masses (the optional ``[calibration]`` table,
    written by ``enclosed-mass calibrate-reference``; :mod:`enclosed_mass.calibrate.reference`).

    :func:`enclosed_mass.estimators.estimate` uses it as it is: the IVC-temperature prior of
    each cycle from the map model

    .. math:: T_{IVC} = T_{im} + a_0 + a_1 (N - N_0) + a_2 (p_{IVC} - p_0)

    (:func:`~enclosed_mass.estimators.ideal_gas.engine_prior_temperature`, :math:`p_{IVC}`
    the cycle's pressure at IVC) with the ``[uncertainty]`` table's ``temperature_ivc_K``
    as its standard deviation, the TDC phase and pegging applied to the data, and the residual fraction
    as the default of the options. The compression ratio and cv are calibrated in place in
    ``[geometry]`` and ``[gas]``; ``cv_scale`` records the factor already applied to
    ``gas.cv_J_per_kgK``.

    Attributes
    ----------
    temperature_ivc_offset : float [K], a0, above the intake temperature, within -50..300 K
    temperature_ivc_per_rpm : float [K/rpm], a1, within +-0.1 K/rpm (+-100 K per 1000 rpm)
    temperature_ivc_per_pa : float [K/Pa], a2, within +-1e-3 K/Pa (+-100 K per bar)
    speed_center : float [rpm], N0
    load_center : float [Pa], p0 (mean-cycle pressure at IVC over the points)
    tdc_phase : float [rad], the file's angle of the true firing TDC (corrected angle
        :math:`\theta - \delta`), within +-5 deg
    cv_scale : float [-], within 0.8..1.2 (already applied in ``[gas]``)
    residual_fraction : float [-] or None, within 0..0.5; None: not calibrated (the
        options' own default)
    pegging : float [Pa], the pressure level error of the data (subtracted), within +-2 bar
    *_std : float, standard errors (same units), >= 0
    method : str, the estimator it was calibrated for; window : str
    points : int, steady points used
    """

    temperature_ivc_offset: float
    temperature_ivc_per_rpm: float = 0.0
    temperature_ivc_per_pa: float = 0.0
    speed_center: float = 0.0
    load_center: float = 0.0
    tdc_phase: float = 0.0
    cv_scale: float = 1.0
    residual_fraction: float | None = None
    temperature_ivc_offset_std: float = 0.0
    temperature_ivc_per_rpm_std: float = 0.0
    temperature_ivc_per_pa_std: float = 0.0
    tdc_phase_std: float = 0.0
    cv_scale_std: float = 0.0
    residual_fraction_std: float = 0.0
    pegging: float = 0.0
    pegging_std: float = 0.0
    method: str = "mle"
    window: str = "compression"
    points: int = 0

    def __post_init__(self):
        _check_ranges(self, "calibration", "Calibration")
        if self.method not in _CALIBRATION_METHODS:
            raise EngineFileError(f"Calibration: field 'calibration.method' = {self.method!r}; "
                                  f"accepted {list(_CALIBRATION_METHODS)}")
        if self.window not in ("compression", "closed", "custom"):
            raise EngineFileError(f"Calibration: field 'calibration.window' = {self.window!r}; "
                                  "accepted 'compression', 'closed' or 'custom'")

    def temperature_ivc(self, intake_temperature: float, speed_rpm: float, pressure_ivc: float) -> float:
        """The map model's IVC temperature [K] at intake temperature [K], speed [rpm] and
        IVC pressure [Pa] (a non-finite pressure: the load centre)."""
        p = pressure_ivc if math.isfinite(pressure_ivc) else self.load_center
        return (intake_temperature + self.temperature_ivc_offset + self.temperature_ivc_per_rpm
                * (speed_rpm - self.speed_center) + self.temperature_ivc_per_pa * (p - self.load_center))


PEGGING_CHOICES = ("intake", "fit", "none")
"""Pegging of the data (:class:`Indicating`): ``intake`` pegs each cycle to the intake
pressure near intake BDC and takes that level as known, ``fit`` has the estimator fit the
level (mle, ekf, ukf), ``none`` takes the file's level as absolute."""


@dataclass(frozen=True)
class Indicating:
    r"""How the pressure data relate to the engine (the optional ``[indicating]`` table;
    applied by :func:`enclosed_mass.estimators.estimate` through
    :func:`enclosed_mass.io.conditions.prepare_pressure`).

    Attributes
    ----------
    tdc_offset : float [rad], the data's angle of the true firing TDC: the corrected angle is
        :math:`\theta_{file} - \delta`, within +-5 deg (``enclosed-mass tdc`` measures it)
    tdc_offset_std : float [rad], its standard error (informative), >= 0
    pegging : str or None, one of :data:`PEGGING_CHOICES`; None: the method's own (mle, ekf,
        ukf fit the level; ideal-gas-ivc and hgo take it as absolute)
    """

    tdc_offset: float = 0.0
    tdc_offset_std: float = 0.0
    pegging: str | None = None

    def __post_init__(self):
        if not (math.isfinite(self.tdc_offset) and abs(self.tdc_offset) <= 5.0 * RAD_PER_DEG + 1e-12):
            raise EngineFileError(f"Indicating: tdc_offset = {math.degrees(self.tdc_offset):g} deg is out of range; "
                                  "accepted -5 to 5 deg")
        if not (math.isfinite(self.tdc_offset_std) and self.tdc_offset_std >= 0):
            raise EngineFileError(f"Indicating: tdc_offset_std = {self.tdc_offset_std!r} must be >= 0")
        if self.pegging is not None and self.pegging not in PEGGING_CHOICES:
            raise EngineFileError(f"Indicating: pegging = {self.pegging!r}; accepted {list(PEGGING_CHOICES)}")


DEFAULT_INDICATING = Indicating()


@dataclass(frozen=True)
class EngineSpec:
    """A whole engine description (one cylinder simulated; ``cylinders`` is informative).

    ``uncertainty`` holds the description's declared one-sigma uncertainties (the
    optional ``[uncertainty]`` table; :data:`DEFAULT_UNCERTAINTY` when absent);
    ``calibration`` a calibration to bench reference masses (the optional
    ``[calibration]`` table, :class:`CalibrationTable`; None when absent); ``indicating`` the
    data's TDC offset and pegging (the optional ``[indicating]`` table, :class:`Indicating`);
    ``defaulted`` the fields the file left out that took their default (dotted keys, also in
    ``assumed``; :data:`ASSUMED_DEFAULTS`).
    """

    name: str
    geometry: Geometry
    valves: Valves
    heat_transfer: HeatTransfer
    combustion: Combustion
    gas: Gas
    boundary: Boundary
    assumed: tuple[str, ...] = ()
    source: str = ""
    uncertainty: Uncertainty = DEFAULT_UNCERTAINTY
    calibration: CalibrationTable | None = None
    indicating: Indicating = DEFAULT_INDICATING
    defaulted: tuple[str, ...] = ()

    def replace(self, **changes) -> "EngineSpec":
        """Return a copy with top-level fields replaced (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)


# ----------------------------------------------------------------------------- schema
# (toml key, dataclass attribute, factor to SI, offset to SI, low, high, low_open, high_open)


@dataclass(frozen=True)
class _Field:
    key: str
    attr: str
    factor: float
    low: float
    high: float
    unit: str
    kind: type = float
    angle: bool = False
    required: bool = True
    default: Any = None
    assumed: bool = False  # defaulted: listed in EngineSpec.defaulted (and so assumed)

    def to_si(self, value):
        """A value at the file's units [``unit``] in SI."""
        return self.kind(value * self.factor) if self.kind is int else float(value) * self.factor

    def to_file(self, value):
        """An SI value at the file's units, as written (12 significant digits)."""
        return int(value) if self.kind is int else float(f"{float(value) / self.factor:.12g}")


def _check_ranges(obj, section: str, label: str) -> None:
    """EngineFileError naming the first field of ``obj`` (a dataclass of table ``section``) that
    is not a finite number inside the schema's range (a field not required may be None)."""
    for f in _SCHEMA[section]:
        value = getattr(obj, f.attr)
        if value is None and not f.required:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or not (
                f.low <= value / f.factor <= f.high):
            raise EngineFileError(f"{label}: field '{section}.{f.key}' = {value!r} (SI) is out of range; "
                                  f"accepted {f.low} to {f.high} [{f.unit}]")


def _f(key, attr, factor, low, high, unit, **kw):
    return _Field(key, attr, factor, low, high, unit, **kw)


def _d(key, attr, factor, low, high, unit, default, **kw):
    """A field an estimate does not need: defaulted (at the file's units) and listed as assumed."""
    return _Field(key, attr, factor, low, high, unit, required=False, default=default, assumed=True, **kw)


_SCHEMA: dict[str, list[_Field]] = {
    "geometry": [
        _f("bore_mm", "bore", 1e-3, 20.0, 500.0, "mm"),
        _f("stroke_mm", "stroke", 1e-3, 20.0, 1000.0, "mm"),
        _f("rod_mm", "rod", 1e-3, 20.0, 3000.0, "mm"),
        _f("compression_ratio", "compression_ratio", 1.0, 1.5, 40.0, "-"),
        _f("cylinders", "cylinders", 1, 1, 24, "-", kind=int),
    ],
    "valves.intake": [
        _d("opens_deg", "opens", RAD_PER_DEG, -720.0, 720.0, "deg", -370.0, angle=True),
        _f("closes_deg", "closes", RAD_PER_DEG, -720.0, 720.0, "deg", angle=True),
        _d("max_lift_mm", "max_lift", 1e-3, 0.5, 50.0, "mm", 8.0),
        _d("diameter_mm", "diameter", 1e-3, 5.0, 300.0, "mm", 30.0),
        _d("count", "count", 1, 1, 4, "-", 2, kind=int),
        _d("discharge_coefficient", "discharge_coefficient", 1.0, 0.3, 1.0, "-", 0.7),
    ],
    "valves.exhaust": [
        _f("opens_deg", "opens", RAD_PER_DEG, -720.0, 720.0, "deg", angle=True),
        _d("closes_deg", "closes", RAD_PER_DEG, -720.0, 720.0, "deg", 370.0, angle=True),
        _d("max_lift_mm", "max_lift", 1e-3, 0.5, 50.0, "mm", 7.0),
        _d("diameter_mm", "diameter", 1e-3, 5.0, 300.0, "mm", 26.0),
        _d("count", "count", 1, 1, 4, "-", 2, kind=int),
        _d("discharge_coefficient", "discharge_coefficient", 1.0, 0.3, 1.0, "-", 0.7),
    ],
    # wall temperature and Woschni's constants: Woschni's original and a typical wall; k1, k0 (the
    # reduced law of hgo and 'simulate --heat-transfer reduced'): 0 = not calibrated
    "heat_transfer": [
        _d("wall_temperature_K", "wall_temperature", 1.0, 250.0, 1000.0, "K", 400.0),
        _d("k1_m_per_K", "k1", 1.0, 0.0, 1e-3, "m/K", 0.0),
        _d("k0_m_per_K", "k0", 1.0, 0.0, 1e-3, "m/K", 0.0),
    ],
    "heat_transfer.woschni": [
        _d("coefficient", "coefficient", 1.0, 10.0, 1000.0, "W m^-1.8 bar^-0.8 K^0.53 s^0.8", 130.0),
        _d("c1_gas_exchange", "c1_gas_exchange", 1.0, 0.0, 20.0, "-", 6.18),
        _d("c1_closed", "c1_closed", 1.0, 0.0, 20.0, "-", 2.28),
        _d("c2_combustion_m_per_sK", "c2_combustion", 1.0, 0.0, 0.1, "m/(s K)", 3.24e-3),
        _f("scale", "scale", 1.0, 0.0, 10.0, "-", required=False, default=1.0),
    ],
    # the ignition ends the compression window: its default -30 deg is early for most engines
    "combustion": [
        _d("wiebe_a", "wiebe_a", 1.0, 0.1, 20.0, "-", 6.908),
        _d("wiebe_m", "wiebe_m", 1.0, 0.0, 10.0, "-", 2.0),
        _d("duration_deg", "duration", RAD_PER_DEG, 5.0, 180.0, "deg", 50.0),
        _d("ignition_deg", "ignition", RAD_PER_DEG, -720.0, 720.0, "deg", -30.0, angle=True),
        _d("lhv_MJ_per_kg", "lhv", 1e6, 10.0, 150.0, "MJ/kg", 44.0),
        _d("afr_stoich", "afr_stoich", 1.0, 1.0, 40.0, "-", 15.1),
        _d("air_fuel_equivalence", "air_fuel_equivalence", 1.0, 0.5, 10.0, "-", 1.0),
    ],
    "gas": [
        _f("r_J_per_kgK", "r", 1.0, 100.0, 1000.0, "J/(kg K)"),
        _f("cv_J_per_kgK", "cv", 1.0, 300.0, 3000.0, "J/(kg K)"),
    ],
    "boundary": [
        _f("intake_pressure_bar", "intake_pressure", 1e5, 0.05, 10.0, "bar"),
        _f("intake_temperature_K", "intake_temperature", 1.0, 200.0, 500.0, "K"),
        _f("exhaust_pressure_bar", "exhaust_pressure", 1e5, 0.5, 10.0, "bar"),
        _f("exhaust_temperature_K", "exhaust_temperature", 1.0, 300.0, 1500.0, "K"),
    ],
    # optional table: every key defaults to DEFAULT_UNCERTAINTY (documented in Uncertainty)
    "uncertainty": [
        _f("compression_ratio", "compression_ratio", 1.0, 0.0, 3.0, "-", required=False,
           default=DEFAULT_UNCERTAINTY.compression_ratio),
        _f("tdc_phase_deg", "tdc_phase", RAD_PER_DEG, 0.0, 5.0, "deg", required=False,
           default=DEFAULT_UNCERTAINTY.tdc_phase),
        _f("cv_level_percent", "cv_level", 1e-2, 0.0, 20.0, "%", required=False,
           default=DEFAULT_UNCERTAINTY.cv_level),
        _f("heat_transfer_scale_percent", "heat_transfer_scale", 1e-2, 0.0, 100.0, "%", required=False,
           default=DEFAULT_UNCERTAINTY.heat_transfer_scale),
        _f("wall_temperature_K", "wall_temperature", 1.0, 0.0, 300.0, "K", required=False,
           default=DEFAULT_UNCERTAINTY.wall_temperature),
        _f("temperature_ivc_K", "temperature_ivc", 1.0, 1.0, 200.0, "K", required=False,
           default=DEFAULT_UNCERTAINTY.temperature_ivc),
        _f("pegging_bar", "pegging", 1e5, 0.0, 2.0, "bar", required=False,
           default=DEFAULT_UNCERTAINTY.pegging),
    ],
    # optional table written by calibrate-reference (CalibrationTable); the words method/window apart
    "calibration": [
        _f("temperature_ivc_offset_K", "temperature_ivc_offset", 1.0, -50.0, 300.0, "K"),
        _f("temperature_ivc_per_krpm_K", "temperature_ivc_per_rpm", 1e-3, -100.0, 100.0, "K per 1000 rpm",
           required=False, default=0.0),
        _f("temperature_ivc_per_bar_K", "temperature_ivc_per_pa", 1e-5, -100.0, 100.0, "K per bar",
           required=False, default=0.0),
        _f("speed_center_rpm", "speed_center", 1.0, 0.0, 20000.0, "rpm", required=False, default=0.0),
        _f("load_center_bar", "load_center", 1e5, 0.0, 50.0, "bar", required=False, default=0.0),
        _f("tdc_phase_deg", "tdc_phase", RAD_PER_DEG, -5.0, 5.0, "deg", required=False, default=0.0),
        _f("cv_scale", "cv_scale", 1.0, 0.8, 1.2, "-", required=False, default=1.0),
        _f("residual_fraction", "residual_fraction", 1.0, 0.0, 0.5, "-", required=False, default=None),
        _f("temperature_ivc_offset_std_K", "temperature_ivc_offset_std", 1.0, 0.0, 1000.0, "K", required=False,
           default=0.0),
        _f("temperature_ivc_per_krpm_std_K", "temperature_ivc_per_rpm_std", 1e-3, 0.0, 1000.0, "K per 1000 rpm",
           required=False, default=0.0),
        _f("temperature_ivc_per_bar_std_K", "temperature_ivc_per_pa_std", 1e-5, 0.0, 1000.0, "K per bar",
           required=False, default=0.0),
        _f("tdc_phase_std_deg", "tdc_phase_std", RAD_PER_DEG, 0.0, 90.0, "deg", required=False, default=0.0),
        _f("cv_scale_std", "cv_scale_std", 1.0, 0.0, 1.0, "-", required=False, default=0.0),
        _f("residual_fraction_std", "residual_fraction_std", 1.0, 0.0, 1.0, "-", required=False, default=0.0),
        _f("pegging_bar", "pegging", 1e5, -2.0, 2.0, "bar", required=False, default=0.0),
        _f("pegging_std_bar", "pegging_std", 1e5, 0.0, 10.0, "bar", required=False, default=0.0),
        _f("points", "points", 1, 0, 100000, "-", kind=int, required=False, default=0),
    ],
    # optional table: the data's TDC offset and pegging (Indicating); the word pegging apart
    "indicating": [
        _f("tdc_offset_deg", "tdc_offset", RAD_PER_DEG, -5.0, 5.0, "deg", required=False, default=0.0),
        _f("tdc_offset_std_deg", "tdc_offset_std", RAD_PER_DEG, 0.0, 5.0, "deg", required=False, default=0.0),
    ],
}
_CALIBRATION_WORDS = ("method", "window")
_CALIBRATION_METHODS = ("mle", "ekf", "ukf", "ideal-gas-ivc")

# tables (dotted) and the keys of [engine] and [gas] a file may hold; anything else is an error
_TABLES = ("engine", "geometry", "valves", "valves.intake", "valves.exhaust", "heat_transfer",
           "heat_transfer.woschni", "combustion", "gas", "boundary", "uncertainty", "calibration", "indicating")
_ENGINE_KEYS = ("name", "angle_convention", "source", "assumed")
_GAS_WORDS = ("model", "fuel", "charge")

_OPTIONAL_TABLES = ("heat_transfer", "heat_transfer.woschni", "combustion")
ASSUMED_DEFAULTS = tuple(f"{s}.{f.key}" for s, fs in _SCHEMA.items() for f in fs
                         if f.assumed and f.key not in ("k1_m_per_K", "k0_m_per_K"))
"""Fields an estimate does not need: when a file leaves them out they default and are listed
as assumed; the virtual engine needs them (k1, k0 only for the reduced wall-loss law)."""

_GAS_MODELS = ("constant", "variable")
_FUELS = ("isooctane",)
_CHARGES = ("premixed", "air")


def _table(doc: dict, dotted: str, errs: list, optional: bool = False) -> dict:
    """The table ``dotted`` of ``doc`` ({} when absent: an error unless ``optional``)."""
    node: Any = doc
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            if not optional:
                errs.append(f"missing table [{dotted}]")
            return {}
        node = node[part]
    if not isinstance(node, dict):
        errs.append(f"[{dotted}] must be a table, got {type(node).__name__}")
        return {}
    return node


def _read_fields(table: dict, section: str, paper_angles: bool, errs: list, defaulted: list | None = None) -> dict:
    """The fields of one table in SI; problems go to ``errs`` (the field then gets a placeholder),
    assumed fields left out to ``defaulted`` (dotted keys)."""
    out = {}
    known = {f.key for f in _SCHEMA[section]}
    subtables = {k for k, v in table.items() if isinstance(v, dict) and f"{section}.{k}" in _TABLES}
    unknown = set(table) - known - subtables
    if unknown:
        errs.append(f"unknown field(s) {sorted(unknown)} in [{section}]; accepted: {sorted(known)}")
    for f in _SCHEMA[section]:
        name = f"{section}.{f.key}"
        placeholder = f.to_si(f.low)
        if f.key not in table:
            if f.required:
                errs.append(f"missing field '{name}' [{f.unit}], accepted range {f.low} to {f.high}")
                out[f.attr] = placeholder
            elif f.assumed:
                out[f.attr] = f.to_si(f.default)
                if defaulted is not None:
                    defaulted.append(name)
            else:
                out[f.attr] = f.default
            continue
        value = table[f.key]
        out[f.attr] = placeholder
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            errs.append(f"field '{name}' = {value!r} has type {type(value).__name__}, expected a number [{f.unit}]")
            continue
        if f.kind is int and (not isinstance(value, int)):
            errs.append(f"field '{name}' = {value!r} must be an integer")
            continue
        shift = 360.0 if (f.angle and paper_angles) else 0.0
        if not math.isfinite(value) or not (f.low + shift <= value <= f.high + shift):
            errs.append(f"field '{name}' = {value!r} [{f.unit}] is out of range; "
                        f"accepted {f.low + shift} to {f.high + shift} [{f.unit}]")
            continue
        value = value - shift
        out[f.attr] = f.to_si(value)
    return out


def _check_relations(spec: EngineSpec, errs: list) -> None:
    g = spec.geometry
    if g.rod <= 0.5 * g.stroke:
        errs.append(f"field 'geometry.rod_mm' = {g.rod * 1e3:g} must exceed half the stroke "
                    f"({0.5 * g.stroke * 1e3:g} mm); accepted range > {0.5 * g.stroke * 1e3:g} mm")
    elif g.rod < 1.2 * g.stroke:
        errs.append(f"field 'geometry.rod_mm' = {g.rod * 1e3:g} is implausibly short; "
                    f"accepted range >= 1.2 x stroke = {1.2 * g.stroke * 1e3:g} mm")
    for kind in ("intake", "exhaust"):
        v: Valve = getattr(spec.valves, kind)
        span = (v.closes - v.opens) / RAD_PER_DEG
        if not (90.0 <= span <= 400.0):
            errs.append(f"valves.{kind}: closes_deg - opens_deg = {span:g} deg; "
                        f"accepted 90 to 400 deg (closes after opens)")
        if v.max_lift > 0.5 * v.diameter:
            errs.append(f"field 'valves.{kind}.max_lift_mm' = {v.max_lift * 1e3:g} exceeds "
                        f"half the valve diameter; accepted 0.5 to {0.5 * v.diameter * 1e3:g} mm")
    ivc = spec.valves.intake.closes
    evo = spec.valves.exhaust.opens
    if not (-2 * math.pi < ivc < 0 < evo < 2 * math.pi):
        errs.append(f"IVC ({ivc / RAD_PER_DEG:g} deg) and EVO ({evo / RAD_PER_DEG:g} deg) must bracket "
                    f"firing TDC: accepted -360 < IVC < 0 < EVO < 360 deg (indicating convention)")
    ign = spec.combustion.ignition
    if not (ivc < ign < evo):
        errs.append(f"field 'combustion.ignition_deg' = {ign / RAD_PER_DEG:g} deg must lie between "
                    f"IVC ({ivc / RAD_PER_DEG:g}) and EVO ({evo / RAD_PER_DEG:g}) deg")
    if spec.heat_transfer.k1 <= 0 and "heat_transfer.k1_m_per_K" not in spec.defaulted:
        errs.append(f"field 'heat_transfer.k1_m_per_K' = {spec.heat_transfer.k1!r} must be "
                    "> 0 (run 'enclosed-mass calibrate' to fit it, or leave it out)")


def _check_structure(doc: dict, errs: list) -> None:
    """Unknown tables, root-level keys and [engine] keys are errors naming the accepted ones."""
    tops = sorted({t.split(".")[0] for t in _TABLES})
    for key, value in doc.items():
        if key not in tops:
            what = f"table [{key}]" if isinstance(value, dict) else f"root-level key '{key}'"
            errs.append(f"unknown {what}; accepted tables: {tops} (no root-level keys)")
        elif not isinstance(value, dict):
            errs.append(f"'{key}' must be a table [{key}], got {type(value).__name__}")
    head = doc.get("engine", {})
    extra = sorted(set(head) - set(_ENGINE_KEYS)) if isinstance(head, dict) else []
    if extra:
        errs.append(f"unknown field(s) {extra} in [engine]; accepted: {sorted(_ENGINE_KEYS)}")
    gas = doc.get("gas", {})
    known_gas = {f.key for f in _SCHEMA["gas"]} | set(_GAS_WORDS)
    extra = sorted(set(gas) - known_gas) if isinstance(gas, dict) else []
    if extra:
        errs.append(f"unknown field(s) {extra} in [gas]; accepted: {sorted(known_gas)}")

    def walk(node, prefix):
        for k, v in node.items():
            if isinstance(v, dict):
                dotted = f"{prefix}.{k}"
                if dotted not in _TABLES:
                    subs = sorted(t for t in _TABLES if t.startswith(prefix + "."))
                    errs.append(f"unknown table [{dotted}]; accepted sub-tables of [{prefix}]: {subs or 'none'}")
                    continue
                walk(v, dotted)
    for key, value in doc.items():
        if key in tops and isinstance(value, dict):
            walk(value, key)
    valves = doc.get("valves", {})
    extra = sorted(k for k in valves if not isinstance(valves[k], dict)) if isinstance(valves, dict) else []
    if extra:
        errs.append(f"unknown field(s) {extra} in [valves]; accepted: sub-tables "
                    "[valves.intake] and [valves.exhaust] only")


def _raise_all(errs: list, where: str) -> None:
    """One :class:`EngineFileError` with every problem of a file (one per line when several)."""
    if len(errs) == 1:
        raise EngineFileError(f"{where}: {errs[0]}")
    if errs:
        raise EngineFileError(f"{where}: {len(errs)} errors:\n" + "\n".join(f"  - {e}" for e in errs))


def engine_from_dict(doc: dict, where: str = "<engine>") -> EngineSpec:
    """Validate a parsed engine document (the TOML structure) into an :class:`EngineSpec`.

    Required for estimation: ``[engine] name``, ``[geometry]``, the intake valve's
    ``closes_deg`` (IVC), the exhaust valve's ``opens_deg`` (EVO), ``[gas]`` and
    ``[boundary]``. The other fields of ``[valves.*]``, ``[heat_transfer]`` (and
    ``[heat_transfer.woschni]``) and ``[combustion]`` default (:data:`ASSUMED_DEFAULTS`) and are
    listed in ``spec.defaulted`` and ``spec.assumed``; the virtual engine refuses a description
    with them defaulted (:func:`require_described`).

    Parameters
    ----------
    doc : dict
        Parsed TOML content.
    where : str
        Name used in error messages (usually the file path).

    Raises
    ------
    EngineFileError
        Naming the field, its value and the accepted range; every problem of the file at once.
    """
    errs: list[str] = []
    _check_structure(doc, errs)
    head = _table(doc, "engine", errs)
    name = head.get("name")
    if not isinstance(name, str) or not name:
        errs.append("field 'engine.name' must be a non-empty string")
        name = "?"
    convention = head.get("angle_convention", "tdc0")
    if convention not in ("tdc0", "paper"):
        errs.append(f"field 'engine.angle_convention' = {convention!r}; "
                    "accepted 'tdc0' (firing TDC at 0) or 'paper' (firing TDC at 360)")
    paper = convention == "paper"
    assumed = head.get("assumed", [])
    if not isinstance(assumed, list) or not all(isinstance(a, str) for a in assumed):
        errs.append("field 'engine.assumed' must be a list of field names")
        assumed = []
    source = head.get("source", "")
    if not isinstance(source, str):
        errs.append("field 'engine.source' must be a string")
        source = ""
    defaulted: list[str] = []

    def read(section):
        return _read_fields(_table(doc, section, errs, optional=section in _OPTIONAL_TABLES), section, paper,
                            errs, defaulted)

    gas_t = _table(doc, "gas", errs)
    model = gas_t.get("model", "constant")
    if model not in _GAS_MODELS:
        errs.append(f"field 'gas.model' = {model!r}; accepted {list(_GAS_MODELS)}")
        model = "constant"
    fuel = gas_t.get("fuel", "isooctane")
    if fuel not in _FUELS:
        errs.append(f"field 'gas.fuel' = {fuel!r}; accepted {list(_FUELS)}")
        fuel = "isooctane"
    charge = gas_t.get("charge", "premixed")
    if charge not in _CHARGES:
        errs.append(f"field 'gas.charge' = {charge!r}; accepted {list(_CHARGES)}")
        charge = "premixed"
    gas_fields = _read_fields({k: v for k, v in gas_t.items() if k not in _GAS_WORDS}, "gas", paper, errs)
    sections = {s: read(s) for s in ("geometry", "valves.intake", "valves.exhaust", "heat_transfer",
                                     "heat_transfer.woschni", "combustion", "boundary")}
    unc_t = doc.get("uncertainty", {})
    if not isinstance(unc_t, dict):
        errs.append(f"[uncertainty] must be a table, got {type(unc_t).__name__}")
        unc_t = {}
    uncertainty = Uncertainty(**_read_fields(unc_t, "uncertainty", False, errs))

    def optional_table(reader, absent):
        try:
            return reader(doc, where)
        except EngineFileError as exc:
            errs.append(str(exc).removeprefix(f"{where}: "))
            return absent

    calibration = optional_table(_read_calibration, None)
    indicating = optional_table(_read_indicating, DEFAULT_INDICATING)
    all_keys = {f"{s}.{f.key}" for s, fs in _SCHEMA.items() for f in fs}
    for a in assumed:
        prefix = a.rstrip("*").rstrip(".")
        if a not in all_keys and not any(k.startswith(prefix + ".") for k in all_keys):
            errs.append(f"'engine.assumed' names {a!r}, which is not a field of the file")
    _raise_all(errs, where)
    spec = EngineSpec(
        name=name,
        geometry=Geometry(**sections["geometry"]),
        valves=Valves(intake=Valve(**sections["valves.intake"]), exhaust=Valve(**sections["valves.exhaust"])),
        heat_transfer=HeatTransfer(woschni=Woschni(**sections["heat_transfer.woschni"]),
                                   **sections["heat_transfer"]),
        combustion=Combustion(**sections["combustion"]),
        gas=Gas(model=model, fuel=fuel, charge=charge, **gas_fields),
        boundary=Boundary(**sections["boundary"]),
        assumed=tuple(dict.fromkeys([*assumed, *defaulted])),
        source=source,
        uncertainty=uncertainty,
        calibration=calibration,
        indicating=indicating,
        defaulted=tuple(defaulted),
    )
    _check_relations(spec, errs)
    _raise_all(errs, where)
    return spec


def require_described(spec: EngineSpec, what: str = "the virtual engine", keys=None) -> None:
    """Refuse a description whose fields ``keys`` (default: every assumed default but k1, k0)
    were defaulted on load: ``what`` needs them as the engine's own.

    Raises
    ------
    EngineFileError
        Naming the defaulted fields.
    """
    keys = ASSUMED_DEFAULTS if keys is None else keys
    missing = [k for k in keys if k in getattr(spec, "defaulted", ())]
    if missing:
        raise EngineFileError(f"{spec.name}: {what} needs the field(s) {missing}, which the engine file leaves "
                              "out (defaulted for estimation only); give them")


def _read_calibration(doc: dict, where: str) -> CalibrationTable | None:
    """The optional [calibration] table: numbers through the schema, method and window words."""
    if "calibration" not in doc:
        return None
    table = doc["calibration"]
    if not isinstance(table, dict):
        raise EngineFileError(f"{where}: [calibration] must be a table, got {type(table).__name__}")
    words = {}
    for key in _CALIBRATION_WORDS:
        if key in table:
            if not isinstance(table[key], str):
                raise EngineFileError(f"{where}: field 'calibration.{key}' = {table[key]!r} must be a string")
            words[key] = table[key]
    numbers = {k: v for k, v in table.items() if k not in _CALIBRATION_WORDS}
    errs: list[str] = []
    fields = _read_fields(numbers, "calibration", False, errs)
    _raise_all([f"{e} (and the words {list(_CALIBRATION_WORDS)})" if e.startswith("unknown field") else e
                for e in errs], where)
    try:
        return CalibrationTable(**fields, **words)
    except EngineFileError as exc:
        raise EngineFileError(f"{where}: {exc}") from None


def _read_indicating(doc: dict, where: str) -> Indicating:
    """The optional [indicating] table: numbers through the schema, the word pegging."""
    table = doc.get("indicating", {})
    if not isinstance(table, dict):
        raise EngineFileError(f"{where}: [indicating] must be a table, got {type(table).__name__}")
    pegging = table.get("pegging")
    if pegging is not None and pegging not in PEGGING_CHOICES:
        raise EngineFileError(f"{where}: field 'indicating.pegging' = {pegging!r}; accepted {list(PEGGING_CHOICES)}")
    errs: list[str] = []
    fields = _read_fields({k: v for k, v in table.items() if k != "pegging"}, "indicating", False, errs)
    _raise_all([f"{e} (and the word 'pegging')" if e.startswith("unknown field") else e for e in errs], where)
    return Indicating(pegging=pegging, **fields)


def builtin_engines() -> list[str]:
    """Names of the engine files shipped in the package."""
    files = resources.files("enclosed_mass.models").joinpath("engines")
    return sorted(p.name[:-5] for p in files.iterdir() if p.name.endswith(".toml"))


MAX_ENGINE_FILE_BYTES = 1 << 20
"""Largest engine file read [bytes] (1 MiB; the built-in ones are a few kB)."""
_NONBLOCK = getattr(os, "O_NONBLOCK", 0)


def _read_engine_bytes(path: Path) -> bytes:
    """The bytes of an engine file: a regular file of at most :data:`MAX_ENGINE_FILE_BYTES`
    (a device or a pipe would be read without end, or hang)."""
    import stat

    from ..output_files import file_kind

    try:
        with open(path, "rb", buffering=0, opener=lambda p, flags: os.open(p, flags | _NONBLOCK)) as f:
            mode = os.fstat(f.fileno()).st_mode
            if not stat.S_ISREG(mode):
                raise EngineFileError(f"engine file {path} is {file_kind(mode)}, not a regular file")
            data = f.read(MAX_ENGINE_FILE_BYTES + 1)
    except OSError as exc:
        raise EngineFileError(f"engine file {path} cannot be read: {exc.strerror or exc}") from None
    if len(data) > MAX_ENGINE_FILE_BYTES:
        raise EngineFileError(f"engine file {path} is larger than {MAX_ENGINE_FILE_BYTES >> 20} MiB; "
                              "an engine file is a short TOML text")
    return data


def _resolve(engine: str | Path) -> tuple[str, bytes]:
    path = Path(engine)
    if path.suffix == ".toml" or path.exists():
        if not path.exists():
            raise EngineFileError(f"engine file {path} does not exist")
        return str(path), _read_engine_bytes(path)
    names = builtin_engines()
    if str(engine) not in names:
        raise EngineFileError(
            f"unknown engine {engine!r}: neither a file nor a built-in engine; built-in: {names}"
        )
    res = resources.files("enclosed_mass.models").joinpath("engines").joinpath(f"{engine}.toml")
    return f"built-in engine {engine}", res.read_bytes()


def load_engine(engine: str | Path = DEFAULT_ENGINE) -> EngineSpec:
    """Load and validate an engine file.

    Parameters
    ----------
    engine : str or Path
        A path to a TOML file, or the name of a built-in engine (see
        :func:`builtin_engines`); default the paper's 1.2 l SI engine.

    Returns
    -------
    EngineSpec
        All values in SI units, angles in rad with firing TDC at 0.

    Raises
    ------
    EngineFileError
        If the file is missing, is not TOML, or a field is missing, mistyped or out of
        range (the message names the field, its value and the accepted range).
    """
    where, raw = _resolve(engine)
    try:
        doc = tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise EngineFileError(f"{where}: not a valid TOML file: {exc}") from None
    return engine_from_dict(doc, where)


def engine_to_dict(spec: EngineSpec) -> dict:
    """Inverse of :func:`engine_from_dict`: the TOML structure (edge units, tdc0 angles)."""
    doc: dict[str, Any] = {
        "engine": {"name": spec.name, "angle_convention": "tdc0",
                   "assumed": [a for a in spec.assumed if a not in spec.defaulted]}
    }
    if spec.source:
        doc["engine"]["source"] = spec.source
    objects = {
        "geometry": spec.geometry,
        "valves.intake": spec.valves.intake,
        "valves.exhaust": spec.valves.exhaust,
        "heat_transfer": spec.heat_transfer,
        "heat_transfer.woschni": spec.heat_transfer.woschni,
        "combustion": spec.combustion,
        "gas": spec.gas,
        "boundary": spec.boundary,
        "uncertainty": spec.uncertainty,
    }
    for section, obj in objects.items():
        node = doc
        for part in section.split("."):
            node = node.setdefault(part, {})
        for f in _SCHEMA[section]:
            if f"{section}.{f.key}" in spec.defaulted:
                continue  # left out, so that it defaults (and is listed as assumed) again
            value = getattr(obj, f.attr)
            node[f.key] = f.to_file(value)
    cal = spec.calibration
    if cal is not None:
        node = doc["calibration"] = {"method": cal.method, "window": cal.window}
        for f in _SCHEMA["calibration"]:
            value = getattr(cal, f.attr)
            if value is not None:
                node[f.key] = f.to_file(value)
    ind = spec.indicating
    if ind != DEFAULT_INDICATING:
        node = doc["indicating"] = {}
        for f in _SCHEMA["indicating"]:
            node[f.key] = f.to_file(getattr(ind, f.attr))
        if ind.pegging is not None:
            node["pegging"] = ind.pegging
    doc["gas"]["model"] = spec.gas.model
    doc["gas"]["fuel"] = spec.gas.fuel
    doc["gas"]["charge"] = spec.gas.charge
    return doc


def write_engine(spec: EngineSpec, path: str | Path, header: str = "") -> Path:
    """Write an engine file that :func:`load_engine` reads back to an equal spec.

    Parameters
    ----------
    spec : EngineSpec
    path : str or Path
    header : str
        Comment lines put at the top of the file (e.g. how k1, k0 were calibrated).
    """
    from ..output_files import atomic_write_bytes

    path = Path(path)
    text = tomli_w.dumps(engine_to_dict(spec))
    comment = "".join(f"# {line}\n" for line in header.splitlines()) if header else ""
    atomic_write_bytes(path, (comment + text).encode("utf-8"), flag="engine file")
    return path
