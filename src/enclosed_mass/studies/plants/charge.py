r"""Cantera thermodynamics of the plants' cylinder charge: fresh mixture, products, blends.

The fresh charge is a premixed fuel-air mixture (equivalence ratio :math:`\phi`) of a fuel the
mechanism holds; gri30 has no iso-octane, so the default surrogate is **propane** (C3H8) in
``gri30.yaml`` with dry air O2:N2:Ar = 0.2095:0.7809:0.0093 (mole). The products are Cantera's
chemical equilibrium (constant T, p) of the fresh charge at a reference state (default
1800 K, 40 bar), then frozen. Residual gas is that product mixture.

The charge at burned mass fraction :math:`b` (residual included) is the ideal-gas mixture
:math:`Y(b) = (1-b) Y_f + b Y_p`; mass-specific properties are linear in :math:`b`:

.. math:: u(T, b) = (1-b)\,u_f(T) + b\,u_p(T), \quad c_v(T,b) = (1-b)\,c_{v,f} + b\,c_{v,p},
          \quad R(b) = (1-b) R_f + b R_p,

with absolute internal energies (formation enthalpies included) from Cantera, so burning at
constant T releases :math:`u_f - u_p`. Transport (conductivity, viscosity) is Cantera's
mixture-averaged model of each mixture, blended linearly in :math:`b` (an approximation used only
by the Annand wall-heat law).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cantera as ct
import numpy as np

__all__ = ["AIR", "REFERENCE_TEMPERATURE", "Charge", "make_charge"]

AIR = "O2:0.2095, N2:0.7809, AR:0.0093"
REFERENCE_TEMPERATURE = 298.15  # [K] of the heating value


@dataclass(frozen=True)
class Charge:
    """Fresh and burned mixtures of one charge (two Cantera solutions with fixed composition).

    Attributes
    ----------
    fresh, products : cantera.Solution (state changed by the property calls; not thread-safe)
    r_fresh, r_products : float [J/(kg K)], specific gas constants
    heating_value : float [J/kg of fresh charge], :math:`u_f - u_p` at 298.15 K
    fuel, mechanism : str; equivalence_ratio : float [-]
    """

    fresh: object
    products: object
    r_fresh: float
    r_products: float
    heating_value: float
    fuel: str
    mechanism: str
    equivalence_ratio: float

    def _both(self, temperature, attr):
        self.fresh.TP = temperature, ct.one_atm
        self.products.TP = temperature, ct.one_atm
        return getattr(self.fresh, attr), getattr(self.products, attr)

    def gas_constant(self, b):
        """R(b) [J/(kg K)] at burned mass fraction b [-]."""
        return (1.0 - b) * self.r_fresh + b * self.r_products

    def internal_energy(self, temperature, b):
        """Absolute u(T, b) [J/kg]; temperature [K], b [-]."""
        uf, up = self._both(temperature, "int_energy_mass")
        return (1.0 - b) * uf + b * up

    def enthalpy(self, temperature, b):
        """Absolute h(T, b) [J/kg]."""
        hf, hp = self._both(temperature, "enthalpy_mass")
        return (1.0 - b) * hf + b * hp

    def properties(self, temperature, b):
        """(u [J/kg], cv [J/(kg K)], u_p - u_f [J/kg]) at T [K] and b [-]: one Cantera pass."""
        self.fresh.TP = temperature, ct.one_atm
        self.products.TP = temperature, ct.one_atm
        uf, up = self.fresh.int_energy_mass, self.products.int_energy_mass
        cf, cp = self.fresh.cv_mass, self.products.cv_mass
        return (1.0 - b) * uf + b * up, (1.0 - b) * cf + b * cp, up - uf

    def transport(self, temperature, b):
        """(conductivity [W/(m K)], viscosity [Pa s]) at T [K], blended in b [-]."""
        self.fresh.TP = temperature, ct.one_atm
        self.products.TP = temperature, ct.one_atm
        k = (1.0 - b) * self.fresh.thermal_conductivity + b * self.products.thermal_conductivity
        mu = (1.0 - b) * self.fresh.viscosity + b * self.products.viscosity
        return k, mu

    def entropy(self, temperature, pressure, b):
        """Mass-specific entropy [J/(kg K)] of the blended mixture at (T [K], p [Pa])."""
        gas = _solution(self.mechanism)
        self.fresh.TP = temperature, pressure
        self.products.TP = temperature, pressure
        y = (1.0 - b) * self.fresh.Y + b * self.products.Y
        gas.TPY = temperature, pressure, y
        return gas.entropy_mass

    def gamma(self, temperature, b):
        """cp/cv [-] at T [K], b [-]."""
        _, cv, _ = self.properties(temperature, b)
        return 1.0 + self.gas_constant(b) / cv


@functools.lru_cache(maxsize=4)
def _solution(mechanism):
    return ct.Solution(mechanism)


@functools.lru_cache(maxsize=16)
def make_charge(fuel: str = "C3H8", equivalence_ratio: float = 1.0, mechanism: str = "gri30.yaml",
                equilibrium_temperature: float = 1800.0, equilibrium_pressure: float = 40e5) -> Charge:
    """Build (and cache) the fresh and product mixtures of a premixed charge.

    Parameters
    ----------
    fuel : str, a species of ``mechanism`` (default propane)
    equivalence_ratio : float [-], > 0
    mechanism : str, a Cantera YAML file
    equilibrium_temperature : float [K], products' equilibrium temperature (then frozen)
    equilibrium_pressure : float [Pa]

    Raises
    ------
    ValueError
        Unknown fuel or a non-positive equivalence ratio.
    """
    if not equivalence_ratio > 0:
        raise ValueError(f"equivalence_ratio = {equivalence_ratio} must be > 0")
    fresh = ct.Solution(mechanism)
    if fuel not in fresh.species_names:
        raise ValueError(f"fuel {fuel!r} is not a species of {mechanism}")
    fresh.TP = REFERENCE_TEMPERATURE, ct.one_atm
    fresh.set_equivalence_ratio(equivalence_ratio, fuel, AIR)
    y_fresh = fresh.Y.copy()
    products = ct.Solution(mechanism)
    products.TPY = equilibrium_temperature, equilibrium_pressure, y_fresh
    products.equilibrate("TP")
    y_prod = products.Y.copy()
    fresh.TPY = REFERENCE_TEMPERATURE, ct.one_atm, y_fresh
    products.TPY = REFERENCE_TEMPERATURE, ct.one_atm, y_prod
    r_f = ct.gas_constant / fresh.mean_molecular_weight
    r_p = ct.gas_constant / products.mean_molecular_weight
    hv = fresh.int_energy_mass - products.int_energy_mass
    return Charge(fresh, products, float(r_f), float(r_p), float(hv), fuel, mechanism, float(equivalence_ratio))


def mixture_gamma(charge: Charge, temperature, b) -> np.ndarray:
    """Vectorised cp/cv [-] over temperatures [K] at fixed b [-]."""
    return np.array([charge.gamma(float(t), b) for t in np.atleast_1d(temperature)])
