r"""Working-gas properties: the paper's constant cv, r, and temperature-dependent mixtures.

A gas is described by a :class:`GasProperties` record: its specific gas constant and a
mass-basis NASA-7 style polynomial

.. math::

    c_p(T) = \sum_{k=0}^{4} c_k T^k, \qquad
    h(T) = \sum_{k=0}^{4} \frac{c_k}{k+1} T^{k+1} + c_5, \qquad
    u(T) = h(T) - r T, \qquad c_v = c_p - r

with one coefficient set below and one above ``t_mid``. Mixtures are linear in mass
fraction, so the in-cylinder gas (fresh charge plus burned gas with burned mass fraction
``x``) is :func:`mix` of two records, cheaply, inside the compiled right-hand side.

Two models:

- ``constant`` (the paper): :math:`c_p` constant, :math:`c_5 = 0`, so :math:`u = c_v T`
  exactly as in the paper's eq. (2).
- ``variable``: species data of NASA TM-4513 (McBride, Gordon, Reno 1993) for N2, O2,
  CO2, H2O and iso-octane vapour; fresh charge = fuel vapour + air at the air-fuel
  equivalence ratio :math:`\lambda`; burned gas = complete-combustion products
  (:math:`\lambda \ge 1`). Enthalpies are *sensible* (zero at 298.15 K per species), so
  chemical energy enters only through the heat release :math:`LHV\,\dot m_{fuel}`.

The record is also a flat float array (:meth:`GasProperties.as_array`) for numba kernels;
:func:`cp_scalar`, :func:`h_scalar`, :func:`u_scalar` evaluate it at one temperature.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from importlib import resources

import numpy as np
from numba import njit

from .._ufunc import law

__all__ = [
    "R_UNIVERSAL",
    "T_REF",
    "GasProperties",
    "constant_gas",
    "species_gas",
    "fresh_charge",
    "burned_gas",
    "air",
    "gas_pair",
    "mix",
    "mixture_gas_constant",
    "mixture_cp",
    "cp",
    "cv",
    "enthalpy",
    "internal_energy",
    "gamma",
    "cp_scalar",
    "h_scalar",
    "u_scalar",
    "PROPS_LEN",
]

R_UNIVERSAL = 8314.46261815324  # [J/(kmol K)]
T_REF = 298.15  # [K] reference of sensible enthalpy
T_MID = 1000.0  # [K] common range boundary of the NASA data used here
PROPS_LEN = 14  # r, t_mid, 6 low, 6 high

# air as 21 % O2, 79 % N2 by mole; the argon is lumped into nitrogen
_AIR_N2_PER_O2 = 0.79 / 0.21


@dataclass(frozen=True)
class GasProperties:
    """Mass-basis thermodynamic polynomial of a gas or gas mixture.

    Attributes
    ----------
    r : float [J/(kg K)]
        Specific gas constant.
    low : tuple of 6 float
        :math:`c_0..c_4` [J/(kg K^{k+1})] and :math:`c_5` [J/kg] for T <= t_mid.
    high : tuple of 6 float
        The same above ``t_mid``.
    t_mid : float [K]
    name : str
    """

    r: float
    low: tuple
    high: tuple
    t_mid: float = T_MID
    name: str = ""

    def as_array(self) -> np.ndarray:
        """Flat array ``[r, t_mid, low(6), high(6)]`` for compiled kernels."""
        return np.array([self.r, self.t_mid, *self.low, *self.high], dtype=float)


def constant_gas(r: float, cv_value: float, name: str = "constant") -> GasProperties:
    """The paper's gas: constant :math:`r` and :math:`c_v`, with :math:`u = c_v T`.

    Parameters
    ----------
    r : float [J/(kg K)]
    cv_value : float [J/(kg K)]
    """
    coeffs = (cv_value + r, 0.0, 0.0, 0.0, 0.0, 0.0)
    return GasProperties(r=float(r), low=coeffs, high=coeffs, name=name)


def _load_species() -> dict:
    raw = resources.files("enclosed_mass").joinpath("data").joinpath("nasa7.toml").read_bytes()
    return tomllib.loads(raw.decode("utf-8"))


_SPECIES = _load_species()


def _species_mass_coeffs(key: str) -> tuple[float, np.ndarray, np.ndarray]:
    """(r [J/(kg K)], low6, high6) of one species, sensible enthalpy (h(T_REF) = 0)."""
    s = _SPECIES[key]
    if abs(s["t_mid"] - T_MID) > 1e-9:
        raise ValueError(f"species {key}: t_mid {s['t_mid']} K differs from {T_MID} K")
    r = R_UNIVERSAL / s["molar_mass_kg_per_kmol"]
    out = []
    for a in (s["low"], s["high"]):
        c = np.array([r * a[k] for k in range(5)] + [r * a[5]])  # h = r*(sum a_k T^(k+1)/(k+1) + a5)
        out.append(c)
    low, high = out
    # sensible: shift both ranges by the same constant, keeping h continuous at t_mid
    h_ref = _h_poly(low, T_REF)
    low[5] -= h_ref
    high[5] -= h_ref
    return r, low, high


def _h_poly(c, t):
    return sum(c[k] * t ** (k + 1) / (k + 1) for k in range(5)) + c[5]


def species_gas(mass_fractions: dict[str, float], name: str = "") -> GasProperties:
    """Mixture of NASA-7 species given by mass fraction (sensible enthalpy basis).

    Parameters
    ----------
    mass_fractions : dict
        Species key (``N2``, ``O2``, ``CO2``, ``H2O``, ``isooctane``) -> mass fraction [-];
        normalised to sum to 1.
    name : str

    Returns
    -------
    GasProperties

    References
    ----------
    McBride, Gordon, Reno, NASA TM-4513, 1993.
    """
    total = sum(mass_fractions.values())
    if total <= 0:
        raise ValueError("mass fractions must sum to a positive number")
    r = 0.0
    low = np.zeros(6)
    high = np.zeros(6)
    for key, y in mass_fractions.items():
        if key not in _SPECIES:
            raise ValueError(f"unknown species {key!r}; known: {sorted(_SPECIES)}")
        rs, lo, hi = _species_mass_coeffs(key)
        w = y / total
        r += w * rs
        low += w * lo
        high += w * hi
    return GasProperties(r=r, low=tuple(low), high=tuple(high), name=name)


def _mass_fractions(moles: dict[str, float]) -> dict[str, float]:
    mass = {k: n * _SPECIES[k]["molar_mass_kg_per_kmol"] for k, n in moles.items() if n > 0}
    total = sum(mass.values())
    return {k: m / total for k, m in mass.items()}


def _check_lambda(air_fuel_equivalence: float) -> None:
    if not (air_fuel_equivalence >= 1.0):
        raise ValueError(
            f"air_fuel_equivalence = {air_fuel_equivalence}: the variable gas model has "
            "complete-combustion products only; accepted lambda >= 1"
        )


def air() -> GasProperties:
    """Dry air, 21 % O2 and 79 % N2 by mole (argon lumped into N2)."""
    return species_gas(_mass_fractions({"O2": 1.0, "N2": _AIR_N2_PER_O2}), name="air")


def _oxygen_per_fuel(air_fuel_equivalence, fuel) -> float:
    """Moles of O2 per mole of fuel at air-fuel equivalence ``air_fuel_equivalence`` [-]
    (checked; the only fuel is iso-octane, 12.5 O2 at lambda 1)."""
    _check_lambda(air_fuel_equivalence)
    if fuel != "isooctane":
        raise ValueError(f"unknown fuel {fuel!r}; accepted 'isooctane'")
    return 12.5 * air_fuel_equivalence


def fresh_charge(air_fuel_equivalence: float = 1.0, fuel: str = "isooctane") -> GasProperties:
    r"""Fuel vapour and air at air-fuel equivalence ratio :math:`\lambda`.

    Iso-octane: :math:`C_8H_{18} + 12.5\lambda (O_2 + 3.76 N_2)`.

    Parameters
    ----------
    air_fuel_equivalence : float [-], lambda >= 1
    fuel : str, only "isooctane"
    """
    o2 = _oxygen_per_fuel(air_fuel_equivalence, fuel)
    moles = {"isooctane": 1.0, "O2": o2, "N2": o2 * _AIR_N2_PER_O2}
    return species_gas(_mass_fractions(moles), name=f"fresh charge lambda={air_fuel_equivalence:g}")


def burned_gas(air_fuel_equivalence: float = 1.0, fuel: str = "isooctane") -> GasProperties:
    r"""Complete-combustion products of the fresh charge (no dissociation).

    :math:`8 CO_2 + 9 H_2O + 12.5(\lambda - 1) O_2 + 47\lambda N_2` per mole of iso-octane.

    Parameters
    ----------
    air_fuel_equivalence : float [-], lambda >= 1
    fuel : str, only "isooctane"
    """
    o2 = _oxygen_per_fuel(air_fuel_equivalence, fuel)
    moles = {"CO2": 8.0, "H2O": 9.0, "O2": o2 - 12.5, "N2": o2 * _AIR_N2_PER_O2}
    return species_gas(_mass_fractions(moles), name=f"burned gas lambda={air_fuel_equivalence:g}")


def gas_pair(gas_spec, air_fuel_equivalence: float, model: str | None = None):
    """Fresh-charge and burned-gas properties for an engine's gas settings.

    Parameters
    ----------
    gas_spec : description.Gas
    air_fuel_equivalence : float [-]
    model : str, optional
        "constant" or "variable"; default ``gas_spec.model``.

    Returns
    -------
    (GasProperties, GasProperties)
        Fresh charge and burned gas (identical records for the constant model). With
        ``gas_spec.charge == "air"`` (direct injection) the fresh charge is air.
    """
    model = model or gas_spec.model
    if model == "constant":
        g = constant_gas(gas_spec.r, gas_spec.cv)
        return g, g
    if model == "variable":
        burned = burned_gas(air_fuel_equivalence, gas_spec.fuel)
        if gas_spec.charge == "air":
            return air(), burned
        return fresh_charge(air_fuel_equivalence, gas_spec.fuel), burned
    raise ValueError(f"gas model {model!r}; accepted 'constant' or 'variable'")


@law("float64(float64, float64, float64)")
def mixture_gas_constant(r_fresh, r_burned, burned_fraction):
    r"""Specific gas constant of a fresh/burned mixture, mass-weighted.

    .. math:: r = (1 - x)\, r_f + x\, r_b

    Parameters
    ----------
    r_fresh : float [J/(kg K)]
    r_burned : float [J/(kg K)]
    burned_fraction : float [-], mass fraction :math:`x` of burned gas

    Returns
    -------
    float [J/(kg K)]
    """
    return (1.0 - burned_fraction) * r_fresh + burned_fraction * r_burned


def mix(a: GasProperties, b: GasProperties, x: float) -> GasProperties:
    """Mass-weighted mixture ``(1 - x) a + x b``.

    Parameters
    ----------
    a, b : GasProperties
    x : float [-], mass fraction of ``b``
    """
    if a.t_mid != b.t_mid:
        raise ValueError("cannot mix polynomials with different t_mid")
    low = tuple((1 - x) * p + x * q for p, q in zip(a.low, b.low))
    high = tuple((1 - x) * p + x * q for p, q in zip(a.high, b.high))
    return GasProperties(r=float(mixture_gas_constant(a.r, b.r, x)), low=low, high=high, t_mid=a.t_mid)


# ----------------------------------------------------------------------- evaluation
def _nasa7(g: GasProperties, temperature, polynomial):
    """``polynomial(t, c)`` of the flattened temperatures [K] with each one's NASA-7
    coefficients ``c`` (7, n) of its range, in the shape of ``temperature``."""
    t = np.asarray(temperature, dtype=float)
    lo = np.asarray(g.low)[:, None]
    hi = np.asarray(g.high)[:, None]
    tt = t.ravel()
    c = np.where(tt[None, :] <= g.t_mid, lo, hi)
    return polynomial(tt, c).reshape(t.shape)


def cp(g: GasProperties, temperature):
    """Specific heat at constant pressure.

    Parameters
    ----------
    g : GasProperties
    temperature : array [K]

    Returns
    -------
    array [J/(kg K)]
    """
    return _nasa7(g, temperature, lambda t, c: c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * c[4]))))


def cv(g: GasProperties, temperature):
    """Specific heat at constant volume :math:`c_v = c_p - r` [J/(kg K)].

    Parameters
    ----------
    g : GasProperties
    temperature : array [K]
    """
    return cp(g, temperature) - g.r


def gamma(g: GasProperties, temperature):
    """Ratio of specific heats :math:`c_p/c_v` [-].

    Parameters
    ----------
    g : GasProperties
    temperature : array [K]
    """
    c = cp(g, temperature)
    return c / (c - g.r)


def enthalpy(g: GasProperties, temperature):
    """Specific (sensible) enthalpy [J/kg].

    Parameters
    ----------
    g : GasProperties
    temperature : array [K]
    """
    return _nasa7(g, temperature,
                  lambda t, c: t * (c[0] + t * (c[1] / 2 + t * (c[2] / 3 + t * (c[3] / 4 + t * c[4] / 5)))) + c[5])


def internal_energy(g: GasProperties, temperature):
    """Specific (sensible) internal energy :math:`u = h - r T` [J/kg].

    Parameters
    ----------
    g : GasProperties
    temperature : array [K]
    """
    return enthalpy(g, temperature) - g.r * np.asarray(temperature, dtype=float)


@njit(cache=True)
def cp_scalar(props, t):
    """cp [J/(kg K)] of a flat property array (see GasProperties.as_array) at t [K]."""
    o = 2 if t <= props[1] else 8
    return props[o] + t * (props[o + 1] + t * (props[o + 2] + t * (props[o + 3] + t * props[o + 4])))


@njit(cache=True)
def h_scalar(props, t):
    """Sensible enthalpy [J/kg] of a flat property array at t [K]."""
    o = 2 if t <= props[1] else 8
    return (
        t
        * (
            props[o]
            + t * (props[o + 1] / 2 + t * (props[o + 2] / 3 + t * (props[o + 3] / 4 + t * props[o + 4] / 5)))
        )
        + props[o + 5]
    )


@njit(cache=True)
def u_scalar(props, t):
    """Sensible internal energy [J/kg] of a flat property array at t [K]."""
    return h_scalar(props, t) - props[0] * t


@njit(cache=True)
def mixture_cp(fresh, burned, burned_fraction, t):
    r"""cp [J/(kg K)] of a fresh/burned mixture (flat property arrays, mass fraction
    ``burned_fraction`` [-] of burned gas) at t [K]: :math:`(1 - x)\,c_{p,f} + x\,c_{p,b}`."""
    return (1.0 - burned_fraction) * cp_scalar(fresh, t) + burned_fraction * cp_scalar(burned, t)
