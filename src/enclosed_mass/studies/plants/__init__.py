"""Independent plants of the mismatch bench: equations and code of their own.

Nothing in this package imports the estimators' model modules (closed_model, engine,
estimators, thermo, heat_transfer, combustion, kernels, reduced_model, geometry); the
thermodynamics is Cantera's. ``tests/test_plants.py`` checks the imports.
"""

from .charge import Charge, make_charge
from .closed_cycle import PlantParameters, PlantResult, burn_fraction, orifice_mass_flow, simulate_closed_cycle
from . import sensor

__all__ = ["Charge", "make_charge", "PlantParameters", "PlantResult", "burn_fraction", "orifice_mass_flow",
           "simulate_closed_cycle", "sensor"]
