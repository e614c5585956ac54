r"""The bench reference of the charge: what an air-flow meter, a fuel flow with lambda or a
stated trapped mass says the cylinder holds, per cycle and cylinder.

Bench quantities are flows of the whole engine; the estimators give a mass per cycle in one
cylinder. For a four-stroke engine (one intake event every two revolutions)

.. math:: m_{cyc} = \frac{\dot m \; 120}{N \, n_{cyl}}

with :math:`\dot m` [kg/s], :math:`N` [rpm] and :math:`n_{cyl}` cylinders. A fuel flow
with the air-fuel equivalence ratio :math:`\lambda` and the stoichiometric ratio
:math:`AFR_{st}` gives the air flow :math:`\dot m_{air} = \lambda\,AFR_{st}\,\dot m_{fuel}`.

The cylinder at IVC holds more than the fresh air: the fuel when it is premixed (port
injection, :math:`m_{fuel} = m_{air} / (\lambda AFR_{st})`; not for direct injection, where
the fuel enters after IVC) and the residual gas (mass fraction :math:`x_r` of the trapped
charge):

.. math:: m_{trapped} = \frac{m_{air}\,(1 + 1/(\lambda AFR_{st}))}{1 - x_r} \;\text{(premixed)},
          \qquad m_{trapped} = \frac{m_{air}}{1 - x_r} \;\text{(direct injection)}

A reference is checked against what the cylinder can hold: the displaced plus clearance
volume filled with intake gas at the intake state, :math:`m_{max} = p_{im}(V_d + V_c)/(r\,T_{im})`.
A trapped reference above :math:`1.5\,m_{max}` (boost the intake pressure does not show) or
below :math:`0.05\,m_{max}` (a unit slip, e.g. kg/h read as g/s) is implausible and is left
out with a message, never used.

:class:`ReferencePoint` is one steady bench point; :func:`read_points` reads the
``POINTS.csv`` of ``enclosed-mass calibrate-reference``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from ..physics import geometry as geo
from ..io.conditions import CONDITION_COLUMNS, ConditionsFileError, number, parse_conditions, read_table

__all__ = [
    "ReferenceFileError",
    "ReferencePoint",
    "POINT_COLUMNS",
    "REQUIRED_COLUMNS",
    "air_flow_from_kg_per_h",
    "air_flow_from_fuel",
    "fuel_flow",
    "cycles_per_second",
    "mass_per_cycle",
    "fresh_charge_mass",
    "trapped_mass_from_fresh_air",
    "fresh_air_from_trapped_mass",
    "geometric_capacity",
    "plausibility",
    "read_points",
]

PLAUSIBLE_HIGH = 1.5
"""Highest accepted trapped reference, as a multiple of :func:`geometric_capacity` [-]."""
PLAUSIBLE_LOW = 0.05
"""Lowest accepted trapped reference, as a multiple of :func:`geometric_capacity` [-]."""
DEFAULT_REFERENCE_REL_STD = 0.01
"""Relative standard uncertainty of a reference without ``reference_std_mg`` [-] (a good
air-flow meter's)."""


class ReferenceFileError(ValueError):
    """A POINTS.csv cannot be used as a whole, or one of its values is malformed (the message
    names the row and the column)."""


# ---------------------------------------------------------------------------- bench formulas
def air_flow_from_kg_per_h(air_flow_kg_per_h: float) -> float:
    """Air mass flow [kg/s] from a flow meter's reading [kg/h] (edge conversion, / 3600)."""
    return float(air_flow_kg_per_h) / 3600.0


def air_flow_from_fuel(fuel_flow: float, air_fuel_equivalence: float, afr_stoich: float) -> float:
    r"""Air mass flow [kg/s] from the fuel flow and lambda: :math:`\dot m_{air} = \lambda AFR_{st} \dot m_{fuel}`.

    Parameters
    ----------
    fuel_flow : float [kg/s]
    air_fuel_equivalence : float [-], lambda = AFR / AFR_st
    afr_stoich : float [-], stoichiometric air-fuel mass ratio
    """
    if not (fuel_flow > 0 and air_fuel_equivalence > 0 and afr_stoich > 0):
        raise ValueError("fuel flow, lambda and AFR_stoich must be positive")
    return float(fuel_flow) * float(air_fuel_equivalence) * float(afr_stoich)


def fuel_flow(air_flow: float, air_fuel_equivalence: float, afr_stoich: float) -> float:
    r"""Fuel mass flow [kg/s] from the air flow [kg/s]: :math:`\dot m_{air} / (\lambda AFR_{st})`."""
    if not (air_flow > 0 and air_fuel_equivalence > 0 and afr_stoich > 0):
        raise ValueError("air flow, lambda and AFR_stoich must be positive")
    return float(air_flow) / (float(air_fuel_equivalence) * float(afr_stoich))


def cycles_per_second(speed_rpm: float, strokes: int = 4) -> float:
    r"""Working cycles per second [1/s] of one cylinder: :math:`f = \frac{N}{60} \frac{2}{s}`.

    Parameters
    ----------
    speed_rpm : float [rpm]
    strokes : int, 4 (one working cycle per two revolutions) or 2
    """
    if strokes not in (2, 4):
        raise ValueError(f"strokes = {strokes!r}; accepted 2 or 4")
    return float(speed_rpm) / 60.0 * 2.0 / strokes


def mass_per_cycle(mass_flow: float, speed_rpm: float, cylinders: int = 1, strokes: int = 4) -> float:
    r"""Mass per cycle and cylinder [kg] of an engine mass flow.

    .. math:: m = \frac{\dot m \; 60 \, (s/2)}{N \, n_{cyl}}, \quad = \frac{120\,\dot m}{N\,n_{cyl}}
              \text{ for a four-stroke } (s = 4)

    Parameters
    ----------
    mass_flow : float [kg/s], whole engine
    speed_rpm : float [rpm]
    cylinders : int [-]
    strokes : int, 4 (one intake event per two revolutions) or 2
    """
    f = cycles_per_second(speed_rpm, strokes)
    if not (mass_flow > 0 and speed_rpm > 0 and int(cylinders) >= 1):
        raise ValueError("mass flow and speed must be positive and cylinders >= 1")
    return float(mass_flow) / (f * int(cylinders))


def fresh_charge_mass(air_mass: float, air_fuel_equivalence: float, afr_stoich: float,
                      premixed: bool) -> float:
    r"""Fresh charge at IVC [kg]: air plus the fuel when it is premixed.

    :math:`m_{fresh} = m_{air}(1 + 1/(\lambda AFR_{st}))` for a premixed (port-injected)
    charge, :math:`m_{air}` for direct injection.

    Parameters
    ----------
    air_mass : float [kg]
    air_fuel_equivalence : float [-]
    afr_stoich : float [-]
    premixed : bool
    """
    if not premixed:
        return float(air_mass)
    return float(air_mass) * (1.0 + 1.0 / (float(air_fuel_equivalence) * float(afr_stoich)))


def trapped_mass_from_fresh_air(air_mass: float, residual_fraction: float, *, air_fuel_equivalence: float = 1.0,
                                afr_stoich: float = 14.7, premixed: bool = True) -> float:
    r"""Trapped mass at IVC [kg] from the fresh air per cycle.

    .. math:: m_{trapped} = \frac{m_{fresh}}{1 - x_r}

    with :math:`m_{fresh}` from :func:`fresh_charge_mass`.

    Parameters
    ----------
    air_mass : float [kg], fresh air per cycle and cylinder
    residual_fraction : float [-], residual gas mass fraction of the trapped charge, in [0, 1)
    air_fuel_equivalence, afr_stoich : float [-]
    premixed : bool, fuel in the charge at IVC (port injection) or not (direct injection)
    """
    if not (0.0 <= residual_fraction < 1.0):
        raise ValueError(f"residual fraction = {residual_fraction!r}; accepted [0, 1)")
    return fresh_charge_mass(air_mass, air_fuel_equivalence, afr_stoich, premixed) / (1.0 - residual_fraction)


def fresh_air_from_trapped_mass(trapped_mass: float, residual_fraction: float, *, air_fuel_equivalence: float = 1.0,
                                afr_stoich: float = 14.7, premixed: bool = True) -> float:
    """Inverse of :func:`trapped_mass_from_fresh_air`: fresh air per cycle [kg] of a trapped mass [kg]."""
    return trapped_mass / trapped_mass_from_fresh_air(1.0, residual_fraction, air_fuel_equivalence=air_fuel_equivalence,
                                                      afr_stoich=afr_stoich, premixed=premixed)


def geometric_capacity(bore: float, stroke: float, compression_ratio: float, intake_pressure: float,
                       intake_temperature: float, gas_constant: float = 287.0) -> float:
    r"""Mass the whole cylinder volume holds at the intake state [kg].

    .. math:: m_{max} = \frac{p_{im}\,(V_d + V_c)}{r\,T_{im}}

    Parameters
    ----------
    bore, stroke : float [m]
    compression_ratio : float [-]
    intake_pressure : float [Pa]
    intake_temperature : float [K]
    gas_constant : float [J/(kg K)]
    """
    vd = geo.displacement_volume(bore, stroke)
    vc = geo.clearance_volume(bore, stroke, compression_ratio)
    return float(intake_pressure) * (vd + vc) / (float(gas_constant) * float(intake_temperature))


def plausibility(trapped_mass: float, capacity: float) -> str:
    """Empty string if a trapped reference [kg] is plausible against the capacity [kg]
    (:func:`geometric_capacity`), else the reason."""
    if not (math.isfinite(trapped_mass) and trapped_mass > 0):
        return f"reference {trapped_mass!r} kg is not a positive number"
    ratio = trapped_mass / capacity
    if ratio > PLAUSIBLE_HIGH:
        return (f"reference {trapped_mass * 1e6:.1f} mg trapped is {ratio:.2f} x what the cylinder holds at the "
                f"intake state ({capacity * 1e6:.1f} mg); accepted up to {PLAUSIBLE_HIGH:g} x")
    if ratio < PLAUSIBLE_LOW:
        return (f"reference {trapped_mass * 1e6:.3g} mg trapped is only {ratio:.3f} x what the cylinder holds at the "
                f"intake state ({capacity * 1e6:.1f} mg); a unit slip? accepted from {PLAUSIBLE_LOW:g} x")
    return ""


# ---------------------------------------------------------------------------- points
@dataclass(frozen=True)
class ReferencePoint:
    """One steady bench point with a reference for its charge.

    Attributes
    ----------
    file : Path, pressure file (any format ``estimate`` reads)
    speed_rpm : float [rpm]
    reference_mass : float [kg], per cycle and cylinder
    reference_kind : str, ``"trapped"`` (everything in the cylinder at IVC) or ``"fresh_air"``
    reference_std : float [kg], standard uncertainty of ``reference_mass``
    intake_pressure : float [Pa] or NaN (not stated: the engine file's)
    intake_temperature : float [K] or NaN (not stated: the engine file's)
    ignition : float [rad] or NaN (not stated: the engine file's), firing TDC at 0
    angle_convention : str, of the pressure file: ``"tdc0"`` or ``"paper"``
    pressure_unit : str or None, of the pressure file (None: what the file states)
    tdc_offset : float [rad] or NaN (not stated: the engine file's), the file's angle of the
        true firing TDC
    row : int, 1-based data row in POINTS.csv (0 if not from a file)
    """

    file: Path
    speed_rpm: float
    reference_mass: float
    reference_kind: str
    reference_std: float
    intake_pressure: float = math.nan
    intake_temperature: float = math.nan
    ignition: float = math.nan
    angle_convention: str = "tdc0"
    pressure_unit: str | None = None
    tdc_offset: float = math.nan
    row: int = 0


REQUIRED_COLUMNS = ("file", "speed_rpm", "reference_mass_mg", "reference_kind")
POINT_COLUMNS = REQUIRED_COLUMNS + ("reference_std_mg",) + tuple(c for c in CONDITION_COLUMNS
                                                               if c not in REQUIRED_COLUMNS)
"""The columns of a POINTS.csv: the reference columns and the conditions of
:data:`enclosed_mass.io.conditions.CONDITION_COLUMNS` (the same reader as ``estimate --conditions``)."""
_KINDS = ("trapped", "fresh_air")


def _reference_mg(text: str, column: str, where: str, positive: bool) -> float:
    """A reference mass cell [mg] in kg: > 0 (or >= 0 for a standard uncertainty), up to 1e6 mg."""
    value = number(text, column, where, 1e-6, 0.0, 1e6)
    if positive and value <= 0:
        raise ConditionsFileError(f"{where}, column '{column}': {text} is out of range; accepted > 0 to 1e+06")
    return value


def read_points(path) -> tuple[list[ReferencePoint], list[tuple[int, str, str]]]:
    """Read a POINTS.csv of steady bench points.

    One row per point; columns (header row, any order): ``file`` (pressure file, relative to
    the CSV's folder), ``speed_rpm``, ``reference_mass_mg`` (per cycle and cylinder),
    ``reference_kind`` (``trapped`` or ``fresh_air``), and optional ``reference_std_mg``
    (default 1 % of the reference), ``intake_pressure_bar``, ``intake_temperature_K``,
    ``ignition_deg`` (in the row's angle convention), ``angle_convention`` (``tdc0`` or
    ``paper``, default ``tdc0``), ``pressure_unit`` (Pa, kPa, bar, MPa, psi), ``tdc_offset_deg``
    (the file's angle of the true firing TDC). An empty optional cell means "not stated". The
    condition columns are those of ``estimate --conditions``, read by the same functions
    (:func:`enclosed_mass.io.conditions.read_table`, :func:`~enclosed_mass.io.conditions.parse_conditions`).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    (points, left_out)
        ``points``: the usable :class:`ReferencePoint` s; ``left_out``: (row, file, reason) of
        the rows whose pressure file does not exist.

    Raises
    ------
    ReferenceFileError
        Missing CSV, unknown or missing columns, or a malformed value (naming row and column).
    """
    path = Path(path)
    try:
        rows = read_table(path, POINT_COLUMNS, REQUIRED_COLUMNS, what="points")
    except ConditionsFileError as exc:
        raise ReferenceFileError(str(exc)) from None
    points, left_out = [], []
    for i, r in rows:
        where = f"{path}: row {i}"
        kind = r["reference_kind"]
        if kind not in _KINDS:
            raise ReferenceFileError(f"{where}, column 'reference_kind': {kind!r}; accepted {list(_KINDS)}")
        try:
            cond = parse_conditions(r, where)
            mass = _reference_mg(r["reference_mass_mg"], "reference_mass_mg", where, positive=True)
            std = (_reference_mg(r["reference_std_mg"], "reference_std_mg", where, positive=False)
                   if r.get("reference_std_mg") else math.nan)
        except ConditionsFileError as exc:
            raise ReferenceFileError(str(exc)) from None
        if not math.isfinite(cond.speed_rpm):
            raise ReferenceFileError(f"{where}, column 'speed_rpm': empty")
        file = Path(r["file"])
        file = file if file.is_absolute() else path.parent / file
        if not file.is_file():
            left_out.append((i, str(file), f"row {i}: pressure file {file} does not exist"))
            continue
        points.append(ReferencePoint(
            file=file, speed_rpm=cond.speed_rpm, reference_mass=mass,
            reference_kind=kind, reference_std=std if math.isfinite(std) else DEFAULT_REFERENCE_REL_STD * mass,
            intake_pressure=cond.intake_pressure, intake_temperature=cond.intake_temperature,
            ignition=cond.ignition, angle_convention=cond.angle_convention or "tdc0",
            pressure_unit=cond.pressure_unit, tdc_offset=cond.tdc_offset, row=i))
    return points, left_out
