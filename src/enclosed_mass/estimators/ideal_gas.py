r"""The classical estimate: ideal gas law at IVC with an assumed IVC temperature.

.. math::

    m = \frac{\bar p_{IVC}\, V_{IVC}}{r\, T_{IVC}}, \qquad
    T_{IVC} = (1 - x_r)(T_{im} + \Delta T_{heat}) + x_r T_{res}

:math:`\bar p_{IVC}` is the mean measured pressure over a short span after IVC (less
noise than one sample), minus a known pegging offset; :math:`T_{im}` the intake manifold
temperature, :math:`\Delta T_{heat}` the heat-up of the fresh charge in the port and
cylinder, :math:`x_r, T_{res}` the residual gas fraction and temperature (a mass-weighted
mix, the usual first-order residual correction). The standard error combines the
assumed uncertainty of :math:`T_{IVC}` (default 15 K), the noise of
:math:`\bar p_{IVC}` and the uncertainty of the absolute pressure level (pegging,
default 0.05 bar):

.. math:: \frac{\sigma_m}{m} = \sqrt{\left(\frac{\sigma_T}{T_{IVC}}\right)^2
          + \left(\frac{\sigma_{\bar p}}{\bar p_{IVC}}\right)^2
          + \left(\frac{\sigma_{\Delta p}}{\bar p_{IVC}}\right)^2 }

It is what most users have today; the temperature assumption sets its accuracy.
"""

from __future__ import annotations

import math

import numpy as np

from .. import geometry as geo
from ..engine_file import EngineSpec
from ..thermo import gas_pair, mixture_gas_constant
from .base import CycleEstimate, EstimateResult, as_cycles, uniform_step, window_indices
from .noise import noise_std

__all__ = ["ideal_gas_temperature", "engine_prior_temperature", "ideal_gas_estimate"]


def ideal_gas_temperature(intake_temperature: float, *, heat_up: float = 10.0, residual_fraction: float = 0.05,
                          residual_temperature: float = 900.0) -> float:
    """Assumed charge temperature at IVC [K] from the intake temperature [K].

    Parameters
    ----------
    intake_temperature : float [K]
    heat_up : float [K], heating of the fresh charge before IVC
    residual_fraction : float [-]
    residual_temperature : float [K]
    """
    return (1.0 - residual_fraction) * (intake_temperature + heat_up) + residual_fraction * residual_temperature


def engine_prior_temperature(spec: EngineSpec, residual_fraction: float = 0.05, heat_up: float = 10.0) -> float:
    """The default IVC-temperature assumption [K] of an engine file: intake temperature,
    heat-up and residual correction with the exhaust temperature (:func:`ideal_gas_temperature`)."""
    return ideal_gas_temperature(spec.boundary.intake_temperature, heat_up=heat_up,
                                 residual_fraction=residual_fraction,
                                 residual_temperature=spec.boundary.exhaust_temperature)


def ideal_gas_estimate(theta, pressure_2d, spec: EngineSpec, speed_rpm: float, *, temperature_ivc=None,
                       heat_up: float = 10.0, residual_fraction: float = 0.05, residual_temperature=None,
                       temperature_std: float = 15.0, offset: float = 0.0, offset_std: float = 0.05e5,
                       span: float = math.radians(4.0),
                       sigma=None, gas: str | None = None) -> EstimateResult:
    """Per-cycle trapped mass from the ideal gas law at IVC.

    Parameters
    ----------
    theta : array (n,) [rad], uniform, firing TDC at 0
    pressure_2d : array (cycles, n) [Pa]
    spec : EngineSpec
    speed_rpm : float [rpm] (unused by the law; kept for the common interface)
    temperature_ivc : float [K], optional; default :func:`ideal_gas_temperature` of the
        engine file's intake temperature
    heat_up : float [K]
    residual_fraction : float [-]
    residual_temperature : float [K], optional, default the exhaust temperature
    temperature_std : float [K], assumed uncertainty of the IVC temperature
    offset : float [Pa], known pegging offset subtracted from the pressure
    offset_std : float [Pa], uncertainty of the absolute pressure level after that
    span : float [rad], averaging span after IVC
    sigma : float [Pa], optional, pressure noise; estimated from the data if None
    gas : str, optional, gas model for r (default the engine file's)

    Returns
    -------
    EstimateResult (method ``"ideal-gas-ivc"``)
    """
    theta = np.asarray(theta, dtype=float)
    dth = uniform_step(theta)
    p = as_cycles(pressure_2d, theta.size)
    ivc = spec.valves.intake.closes
    i0, i1 = window_indices(theta, ivc, ivc + span, dth)
    g = spec.geometry
    if temperature_ivc is not None:
        t_ivc = temperature_ivc
    elif residual_temperature is None:
        t_ivc = engine_prior_temperature(spec, residual_fraction, heat_up)
    else:
        t_ivc = ideal_gas_temperature(spec.boundary.intake_temperature, heat_up=heat_up,
                                      residual_fraction=residual_fraction, residual_temperature=residual_temperature)
    gf, gb = gas_pair(spec.gas, spec.combustion.air_fuel_equivalence, gas)
    r = float(mixture_gas_constant(gf.r, gb.r, residual_fraction))
    vol = geo.volume(theta[i0:i1 + 1], g.bore, g.stroke, g.rod, g.compression_ratio)
    cycles = []
    for c in range(p.shape[0]):
        seg = p[c, i0:i1 + 1] - offset
        window = (float(theta[i0]), float(theta[i1]))
        if not np.all(np.isfinite(seg)) or np.any(seg <= 0):
            cycles.append(CycleEstimate(math.nan, math.nan, "bad_input", math.nan, math.nan, window, "ideal-gas-ivc",
                                        {"reason": "non-finite or non-positive pressure near IVC"}))
            continue
        # p V is nearly constant over a few degrees after IVC: average it, not p
        pv = float(np.mean(seg * vol))
        m = pv / (r * t_ivc)
        s = noise_std(p[c]) if sigma is None else float(sigma)
        p_mean = float(np.mean(seg))
        rel = math.sqrt((temperature_std / t_ivc) ** 2 + (s / math.sqrt(seg.size) / p_mean) ** 2
                        + (offset_std / p_mean) ** 2)
        cycles.append(CycleEstimate(m, m * rel, "ok", t_ivc, float(theta[i0]), window, "ideal-gas-ivc",
                                    {"pressure_ivc": pv / float(np.mean(vol)), "sigma": s}))
    return EstimateResult(tuple(cycles), "ideal-gas-ivc",
                          {"temperature_ivc": t_ivc, "temperature_std": temperature_std, "r": r,
                           "residual_fraction": residual_fraction, "offset": offset, "offset_std": offset_std})
