r"""Extended Kalman filter on the physical closed-phase model, mass as a constant state.

State :math:`x = [\ln T, \ln m, \Delta p]` (temperature [K], mass [kg] and, optionally,
the pegging offset [Pa]; the logarithms make the ideal-gas constraint of the pressure
level linear in the state, so the linearisation does not mistake its curvature for
information); dynamics: the closed-phase energy balance of
:mod:`enclosed_mass.closed_model` advanced one sample by RK4 (mass and offset constant);
measurement :math:`p_i = m\,r(\theta_i)\,T/V_i + \Delta p + v_i`.

Noise covariances (documented defaults):

- measurement :math:`R = \sigma^2`, :math:`\sigma` given or estimated from the data
  (:func:`noise.noise_std`);
- process: temperature :math:`q_T` = (0.02 K)^2 per sample (model error of the
  energy balance), mass and offset 0 (constants);
- initial: :math:`T \sim N(\bar T_{IVC}, \sigma_T^2)` with the ideal-gas prior
  (15 K), offset :math:`N(0, \sigma_{\Delta p}^2)` (0.3 bar) when estimated, and the
  mass from the ideal gas law at the first samples, correlated with both through
  :math:`m = (\bar p_0 - \Delta p) V_0 / (r T)`.

The filtered mass and its standard deviation at the window end are the estimate and its
standard error. Over the closed window the heat release is the engine file's Wiebe law
with the fuel proportional to the mass state.
"""

from __future__ import annotations

import math

import numpy as np

from ..closed_model import ModelParameters, closed_model
from ..engine_file import EngineSpec
from . import kalman_kernels
from .base import (CycleEstimate, EstimateResult, KalmanDiagnostics, as_cycles,
                   resolve_window, uniform_step, window_indices)
from .hgo import settled_start_index
from .ideal_gas import engine_prior_temperature
from .noise import noise_std
from .options import EstimateOptions, resolve_options

__all__ = ["ekf_estimate", "kalman_setup", "run_filter"]


def kalman_setup(theta, spec: EngineSpec, speed_rpm: float, window, *, gas=None, residual_fraction=0.05):
    """Model, window indices and kernel constants shared by the EKF and the UKF."""
    theta = np.asarray(theta, dtype=float)
    dth = uniform_step(theta)
    name, a, b = resolve_window(spec, window)
    i0, i1 = window_indices(theta, a, b, dth)
    th = theta[i0:i1 + 1]
    model = closed_model(spec, speed_rpm, th, gas=gas, residual_fraction=residual_fraction)
    cb = spec.combustion
    # the kernels set the heat release per step from the mass state (q_per_mass)
    constants = ModelParameters(mass=math.nan, temperature_ivc=math.nan, ignition=cb.ignition,
                                duration=cb.duration, wiebe_m=cb.wiebe_m)
    k = model.kernel_arguments(constants)[-3]
    fired = name == "closed" or b > cb.ignition
    q_per_mass = cb.lhv * (1 - residual_fraction) / (1 + cb.afr_stoich * cb.air_fuel_equivalence) if fired else 0.0
    return name, i0, i1, model, k, q_per_mass


def run_filter(kind, seg, model, k, q_per_mass, *, t_prior, t_std, sigma, offset_std, q_temperature):
    """One cycle through the EKF or UKF kernel; returns (status code, states, std devs).

    States and standard deviations are returned as [T (K), m (kg), offset (Pa)]: the
    kernels run in (ln T, ln m, offset) and the delta method converts back.
    """
    nx = 3 if offset_std else 2
    n0 = min(5, seg.size)
    p0_mean = float(np.mean(seg[:n0]))
    v0 = model.volume_ivc
    r0 = model.r_ivc
    m0 = p0_mean * v0 / (r0 * t_prior)
    x0 = np.array([math.log(t_prior), math.log(m0), 0.0][:nx])
    # ln m = ln(p0 - dp) + ln(V0 / r) - ln T: initial covariance through that map
    jac = np.array([[1.0 / t_prior, 0.0, 0.0], [-1.0 / t_prior, 1.0 / p0_mean, -1.0 / p0_mean], [0.0, 0.0, 1.0]])
    src = np.diag([t_std**2, sigma**2 / n0, (offset_std or 0.0) ** 2])
    p0 = (jac @ src @ jac.T)[:nx, :nx]
    q = np.array([(q_temperature / t_prior) ** 2, 0.0, 0.0][:nx])
    out_x = np.full((seg.size, nx), np.nan)
    out_sd = np.full((seg.size, nx), np.nan)
    theta, *geom, _, gf, gb = model.kernel_arguments(ModelParameters(math.nan, math.nan))
    if kind == "ekf":
        code = kalman_kernels.ekf_cycle(seg, theta, *geom, k, gf, gb, x0, p0, q, sigma**2, q_per_mass,
                                        out_x, out_sd)
    else:
        code = kalman_kernels.ukf_cycle(seg, theta, *geom, k, gf, gb, x0, p0, q, sigma**2, q_per_mass,
                                        1.0, 2.0, 3.0 - nx, out_x, out_sd)
    for j in range(2):
        out_x[:, j] = np.exp(out_x[:, j])
        out_sd[:, j] *= out_x[:, j]
    return code, out_x, out_sd


def _estimate(kind, theta, pressure_2d, spec, speed_rpm, *, window, gas, sigma, prior_temperature,
              prior_temperature_std, offset_std, q_temperature, residual_fraction, keep_traces):
    theta = np.asarray(theta, dtype=float)
    p = as_cycles(pressure_2d, theta.size)
    name, i0, i1, model, k, qpm = kalman_setup(theta, spec, speed_rpm, window, gas=gas,
                                                 residual_fraction=residual_fraction)
    t_prior = prior_temperature if prior_temperature is not None else engine_prior_temperature(
        spec, residual_fraction)
    win = (float(theta[i0]), float(theta[i1]))
    cycles, masses = [], []
    for c in range(p.shape[0]):
        seg = np.ascontiguousarray(p[c, i0:i1 + 1])
        s = float(sigma) if sigma is not None else noise_std(seg)
        if not np.all(np.isfinite(seg)) or np.any(seg <= 0) or not (s > 0):
            cycles.append(CycleEstimate(math.nan, math.nan, "bad_input", math.nan, math.nan, win, kind,
                                        {"reason": "non-finite or non-positive pressure in the window"}))
            masses.append(np.full(seg.size, np.nan))
            continue
        code, xs, sd = run_filter(kind, seg, model, k.copy(), qpm, t_prior=t_prior, t_std=prior_temperature_std,
                                  sigma=s, offset_std=offset_std, q_temperature=q_temperature)
        masses.append(xs[:, 1])
        if code != 0:
            status = "bad_input" if code == 1 else "diverged"
            cycles.append(CycleEstimate(math.nan, math.nan, status, math.nan, math.nan, win, kind,
                                        {"reason": "filter state left 150..4000 K or m <= 0" if code == 3 else
                                         "non-finite sample"}))
            continue
        j = settled_start_index(xs[:, 1])
        diag = KalmanDiagnostics(sigma=s, temperature_end=float(xs[-1, 0]), temperature_end_std=float(sd[-1, 0]),
                                 **({"offset": float(xs[-1, 2]), "offset_std": float(sd[-1, 2])}
                                    if xs.shape[1] > 2 else {}))
        # the IVC temperature follows from the final mass and the first samples
        t_ivc = float(np.mean(seg[:5]) - (xs[-1, 2] if xs.shape[1] > 2 else 0.0)) * model.volume_ivc / (
            model.r_ivc * xs[-1, 1])
        cycles.append(CycleEstimate(float(xs[-1, 1]), float(sd[-1, 1]), "ok", t_ivc, float(model.theta[j]), win,
                                    kind, diag))
    traces = {"theta": model.theta, "mass": np.array(masses)} if keep_traces else None
    return EstimateResult(tuple(cycles), kind,
                          {"window": name, "gas": model.gas, "prior_temperature": t_prior,
                           "prior_temperature_std": prior_temperature_std, "offset_std": offset_std,
                           "q_temperature": q_temperature, "residual_fraction": residual_fraction}, traces)


def ekf_estimate(theta, pressure_2d, spec: EngineSpec, speed_rpm: float, options: EstimateOptions | None = None,
                 **fields) -> EstimateResult:
    """Per-cycle trapped mass with an extended Kalman filter.

    Parameters
    ----------
    theta : array (n,) [rad], uniform, firing TDC at 0
    pressure_2d : array (cycles, n) [Pa]
    spec : EngineSpec
    speed_rpm : float [rpm]
    options : EstimateOptions or None
        Common options: window, ``gas``, ``sigma`` [Pa] (measurement noise, estimated per
        cycle if None), ``prior_temperature`` [K] (default the ideal-gas IVC temperature),
        ``prior_temperature_std`` [K] (the initial temperature std, default 15; None is an
        error: the filter cannot start without it), ``residual_fraction`` [-],
        ``keep_traces`` (keep the per-sample mass); :class:`KalmanOptions` in ``extra``:
        ``offset_std`` [Pa] (None or 0 keeps the offset out of the state, known zero) and
        ``q_temperature`` [K] (process noise of the temperature per sample).
    **fields : any field of those two, overriding ``options`` (see :func:`resolve_options`)

    Returns
    -------
    EstimateResult (method ``"ekf"``)
    """
    o = resolve_options("ekf", options, fields)
    return _estimate("ekf", theta, pressure_2d, spec, speed_rpm, window=o.window, gas=o.gas, sigma=o.sigma,
                     prior_temperature=o.prior_temperature, prior_temperature_std=o.prior_temperature_std,
                     offset_std=o.extra.offset_std, q_temperature=o.extra.q_temperature,
                     residual_fraction=o.residual_fraction, keep_traces=bool(o.keep_traces))
