r"""Wall heat transfer: Woschni's correlation (paper eqs. 3-4) and the reduced law (eqs. 7-8).

The per-sample laws are numba ufuncs: they take scalars or arrays from Python and are
called with scalars from the compiled engine right-hand side, so there is one
implementation of each law.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._ufunc import law

__all__ = [
    "woschni_gas_velocity",
    "woschni_coefficient",
    "woschni_bore_factor",
    "woschni_state_coefficient",
    "wall_heat_loss",
    "reduced_wall_heat_loss",
    "ReducedWallLossFit",
    "fit_reduced_wall_loss",
    "fig2b_error",
]


@law("float64(float64, float64, float64, float64, float64, float64, float64, float64, float64)")
def woschni_gas_velocity(c1, mean_piston_speed, c2, displacement, t_ivc, p_ivc, v_ivc, pressure, motored_pressure):
    r"""Woschni's characteristic gas velocity.

    .. math:: w = C_1 \bar S_p + C_2 \frac{V_d T_1}{p_1 V_1} \max(p - p_{mot}, 0)

    The combustion term is clipped at zero: a motored reference slightly above the
    actual pressure (heat losses) must not lower the velocity.

    Parameters
    ----------
    c1 : float [-]
    mean_piston_speed : float [m/s]
    c2 : float [m/(s K)]
    displacement : float [m3]
    t_ivc : float [K], temperature at the reference state (IVC)
    p_ivc : float [Pa], pressure at the reference state
    v_ivc : float [m3], volume at the reference state
    pressure : float [Pa]
    motored_pressure : float [Pa]

    Returns
    -------
    float [m/s]

    References
    ----------
    Paper eq. (4) (V_p = mean piston speed, V_s = displacement; PAPER-NOTES item 5).
    Woschni, SAE 670931, 1967.
    """
    if c2 == 0.0:
        return c1 * mean_piston_speed
    return c1 * mean_piston_speed + c2 * displacement * t_ivc / (p_ivc * v_ivc) * max(pressure - motored_pressure, 0.0)


@law("float64(float64, float64, float64, float64, float64)")
def woschni_coefficient(pressure, temperature, bore, gas_velocity, coefficient):
    r"""Woschni (1967) heat-transfer coefficient.

    .. math:: h_c = C\, B^{-0.2}\, (p/10^5)^{0.8}\, T^{-0.53}\, w^{0.8}

    Parameters
    ----------
    pressure : float [Pa]
    temperature : float [K]
    bore : float [m]
    gas_velocity : float [m/s], see :func:`woschni_gas_velocity`
    coefficient : float [W m^-1.8 bar^-0.8 K^0.53 s^0.8], 130 in Woschni's original
        (times any scale factor)

    Returns
    -------
    float [W/(m2 K)]

    References
    ----------
    Paper eq. (4), with the exponents of Woschni's original (p in bar).
    """
    return woschni_state_coefficient(pressure, temperature, gas_velocity, coefficient * woschni_bore_factor(bore))


@law("float64(float64)")
def woschni_bore_factor(bore):
    r"""The bore's factor :math:`B^{-0.2}` of :func:`woschni_coefficient`.

    Parameters
    ----------
    bore : float [m]

    Returns
    -------
    float [m^-0.2]
    """
    return bore**-0.2


@law("float64(float64, float64, float64, float64)")
def woschni_state_coefficient(pressure, temperature, gas_velocity, bore_coefficient):
    r"""Woschni's coefficient (:func:`woschni_coefficient`) with the constant factors in one:

    .. math:: h_c = C_B\, (p/10^5)^{0.8}\, T^{-0.53}\, w^{0.8}, \qquad C_B = C\, B^{-0.2}

    The compiled models take :math:`C_B` once per engine (:func:`woschni_bore_factor`): the
    power of the bore was 12 % of a right-hand-side evaluation.

    Parameters
    ----------
    pressure : float [Pa]
    temperature : float [K]
    gas_velocity : float [m/s], see :func:`woschni_gas_velocity`
    bore_coefficient : float [W m^-2 bar^-0.8 K^0.53 s^0.8], :math:`C B^{-0.2}` (times any
        scale factor)

    Returns
    -------
    float [W/(m2 K)]
        That of :func:`woschni_coefficient`, which calls this one with :math:`C_B = C B^{-0.2}`.

    References
    ----------
    Paper eq. (4), with the exponents of Woschni's original (p in bar).
    """
    # one exp and two logs: this runs in every right-hand-side evaluation of the compiled models
    return bore_coefficient * math.exp(0.8 * math.log(pressure * 1e-5 * gas_velocity) - 0.53 * math.log(temperature))


@law("float64(float64, float64, float64, float64)")
def wall_heat_loss(h, area, temperature, wall_temperature):
    r"""Convective wall loss :math:`Q_{th} = h_c A_w (T - T_w)` (positive: gas loses heat).

    Parameters
    ----------
    h : float [W/(m2 K)]
        Convective heat-transfer coefficient, e.g. :func:`woschni_coefficient`.
    area : float [m2]
    temperature : float [K]
        Bulk gas temperature.
    wall_temperature : float [K]
        Mean temperature of the walls (head, liner, piston crown).

    Returns
    -------
    float [W]

    References
    ----------
    Paper eq. (3).
    """
    return h * area * (temperature - wall_temperature)


@law("float64(float64, float64, float64, float64, float64, float64, float64)")
def reduced_wall_heat_loss(area, omega, pressure, temperature, k1, k0, wall_temperature):
    r"""The paper's reduced wall-loss law.

    .. math:: Q_{th} = A_w\, \omega_e\, p\, (k_1 T - k_0 T_w)

    Parameters
    ----------
    area : float [m2]
    omega : float [rad/s]
    pressure : float [Pa]
    temperature : float [K]
    k1, k0 : float [m/K]
        The reduced law's coefficients, fitted by
        :func:`enclosed_mass.calibrate.wall_loss.calibrate_reduced_wall_loss`.
    wall_temperature : float [K]

    Returns
    -------
    float [W]
        Heat flow from the gas to the walls (positive: gas loses heat).

    References
    ----------
    Paper eqs. (7)-(8).
    """
    return area * omega * pressure * (k1 * temperature - k0 * wall_temperature)


def fig2b_error(reference, model):
    r"""The paper's Fig. 2b error: :math:`\|Q_{model} - Q_{ref}\| / \max|Q_{ref}|`.

    The norm is the root mean square over samples (the paper does not say which norm;
    RMS keeps the figure independent of the sampling).

    Parameters
    ----------
    reference, model : array [W]

    Returns
    -------
    float [-]
    """
    reference = np.asarray(reference, dtype=float)
    model = np.asarray(model, dtype=float)
    return float(np.sqrt(np.mean((model - reference) ** 2)) / np.max(np.abs(reference)))


@dataclass(frozen=True)
class ReducedWallLossFit:
    """Least-squares fit of the reduced law to reference wall losses.

    Attributes
    ----------
    k1, k0 : float [m/K]
    errors : tuple of float [-], Fig. 2b error per operating point
    """

    k1: float
    k0: float
    errors: tuple


def fit_reduced_wall_loss(points):
    r"""Fit :math:`k_1, k_0` of eq. (8) to reference wall losses by linear least squares.

    The reduced law is linear in the constants,
    :math:`Q = (A_w \omega p T) k_1 - (A_w \omega p T_w) k_0`, so the fit is one
    ``lstsq`` over all samples of all points. Each point is weighted by the inverse of
    its peak loss, so that low-load points count as much as high-load ones (the
    Fig. 2b error is relative too).

    Parameters
    ----------
    points : sequence of dict
        Each with arrays ``area`` [m2], ``pressure`` [Pa], ``temperature`` [K],
        ``q_ref`` [W] over the closed-valve phase, and scalars ``omega`` [rad/s],
        ``wall_temperature`` [K].

    Returns
    -------
    ReducedWallLossFit

    References
    ----------
    Paper eqs. (7)-(8) and Fig. 2.
    """
    rows, rhs = [], []
    for pt in points:
        base = np.asarray(pt["area"]) * pt["omega"] * np.asarray(pt["pressure"])
        w = 1.0 / np.max(np.abs(pt["q_ref"]))
        rows.append(np.column_stack([base * np.asarray(pt["temperature"]), -base * pt["wall_temperature"]]) * w)
        rhs.append(np.asarray(pt["q_ref"]) * w)
    a = np.vstack(rows)
    b = np.concatenate(rhs)
    scale = np.abs(a).max(axis=0)
    sol, *_ = np.linalg.lstsq(a / scale, b, rcond=None)
    k1, k0 = sol / scale
    errors = tuple(
        fig2b_error(
            pt["q_ref"],
            reduced_wall_heat_loss(pt["area"], pt["omega"], pt["pressure"], pt["temperature"], k1, k0, pt["wall_temperature"]),
        )
        for pt in points
    )
    return ReducedWallLossFit(k1=float(k1), k0=float(k0), errors=errors)
