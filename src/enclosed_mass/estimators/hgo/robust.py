r"""Noise-tolerant configuration of the high-gain observer (``configuration="robust"``).

The paper's configuration (:func:`~.estimate.hgo_estimate` with ``configuration="paper"``)
runs at a high :math:`\lambda` and waits for the per-sample mass to stay within 1 % of its
final value; 50 Pa of white noise already prevent that. This configuration keeps the same
observer (same kernel, same reduced model, eqs. 14, 22-27) and changes only how its gain is
chosen and how its per-sample output is reduced to one number with a standard error.

1. **Noise level** per cycle from the data (:func:`~..uncertainty.assess_noise`, a local-cubic
   high-pass); for filtered data the level is multiplied by :math:`\sqrt{\tau}` (its
   correlation time in samples), so the white-noise replicates below are not too optimistic.
2. **Gain from the noise.** In the scaled error :math:`\epsilon = (e_1, e_2/\lambda)` the
   linearised error dynamics are :math:`\dot\epsilon = \lambda(A_0 - K_0 C_0)\epsilon - \lambda
   K_0 v`. For white measurement noise of intensity :math:`R = \sigma^2 h` (sample variance
   :math:`\sigma^2`, step :math:`h`) the steady-state covariance is
   :math:`\lambda R\,\tilde P`, with :math:`\tilde P` the solution of
   :math:`(A_0 - K_0 C_0)\tilde P + \tilde P (A_0 - K_0 C_0)^T + K_0 K_0^T = 0`, hence

   .. math:: \mathrm{Var}(e_2) = \lambda^3 \sigma^2 h\, \tilde P_{22}
             \qquad (\tilde P_{22} = 1/(2\sqrt 2) \text{ for } K_0 = [\sqrt 2, 1]).

   :math:`\delta\hat m/\hat m \approx -e_2/z_2` (eq. 27), so :func:`noise_lambda` picks the
   :math:`\lambda` that gives a per-sample relative scatter :data:`TARGET_SCATTER` at the
   window's median :math:`|z_2| = |a_4 k_1 p T|`, within
   ``[settling limit, min(paper default, 0.5/h)]``: the settling limit keeps
   :data:`BURN_IN_TIME_CONSTANTS` time constants :math:`1/(\zeta\lambda)`, :math:`\zeta =
   1/\sqrt 2`, within :data:`MAX_BURN_IN_SHARE` of the window.
3. **Average over the settled span.** After the burn-in of
   :data:`BURN_IN_TIME_CONSTANTS` time constants the estimate is the weighted mean of the
   per-sample **inverse** mass :math:`1/\hat m = r \hat z_2/(a_4 k_1 \hat z_1^2 V)`, which is
   linear in :math:`\hat z_2` (no Jensen bias, and samples where noise pushes
   :math:`\hat z_2` through zero still count with their sign), with weights
   :math:`w_i = (a_4 k_1 p_i^2 V_i)^2 \propto z_{2,i}^2`, the inverse of the per-sample
   variance of :math:`\hat z_2/z_2` above.
4. **Standard error.** Noise: the spread of the same estimate over
   :data:`NOISE_REPLICATES` replicates of the data with added white noise of the estimated
   level (the observer's response to noise, its autocorrelation included, with no
   linearisation). Engine description: the observer rerun with each declared one-sigma
   uncertainty of the engine file's ``[uncertainty]`` table (compression ratio, TDC phase,
   cv level, heat-transfer scale of :math:`k_1, k_0`, wall temperature, pegging) applied
   both ways; the half-differences of the inverse mass (nearly linear in each quantity, where
   the mass itself is not: a compression ratio 0.3 high halves it, 0.3 low multiplies it by
   ten), relative, times the mass, add in quadrature. Model error seen in the data: half the
   drift below, beyond its own noise (:math:`\tfrac12\sqrt{\max(0, d^2 - \sigma_d^2)}`).
5. **Statuses.** The per-sample inverse mass is regressed on time over the span; a drift of
   more than :data:`MISFIT_DRIFT` of the mass over the span that is also more than
   :data:`MISFIT_DRIFT_SIGMAS` noise standard errors of the drift is ``model_misfit`` (the
   observer's model does not describe the data: on its own model the mass is constant). An
   IVC temperature :math:`p_{IVC} V_{IVC}/(r \hat m)` outside the physical band (or an IVC
   pressure far from the engine file's intake pressure) is ``implausible_temperature``
   (:func:`~..uncertainty.temperature_plausible`). A span shorter than ``min_settled`` or
   a non-positive mean inverse mass is ``not_settled``.

References
----------
The paper, eqs. (14), (22)-(27); for the error variance of a linear observer driven by white
noise, the Lyapunov equation of any Kalman-filter text (e.g. the paper's ref. [18]).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.linalg import solve_continuous_lyapunov

from ... import geometry as geo
from ..base import CycleEstimate, as_cycles, resolve_window, uniform_step, window_indices
from ..uncertainty import assess_noise, temperature_plausible
from .gain import A0, C0, default_gain
from .kernel import FLAG_BAD_INPUT, FLAG_DIVERGED
from .runner import _observe_states
from .step import DEFAULT_LAMBDA_PER_RAD, max_lambda

__all__ = ["TARGET_SCATTER", "BURN_IN_TIME_CONSTANTS", "MAX_BURN_IN_SHARE", "NOISE_REPLICATES",
           "MISFIT_DRIFT", "MISFIT_DRIFT_SIGMAS", "error_variance_factor", "noise_lambda",
           "robust_estimate"]

#: [-] per-sample relative scatter of z2 (hence of the mass) the gain is chosen for
TARGET_SCATTER = 0.1
#: [-] burn-in in time constants 1/(zeta lambda) before the average starts
BURN_IN_TIME_CONSTANTS = 5.0
#: [-] largest share of the window the burn-in may take (sets the smallest lambda)
MAX_BURN_IN_SHARE = 0.5
#: [-] noise replicates of the standard error
NOISE_REPLICATES = 32
#: [-] relative drift of the mass over the span beyond which (and beyond the sigmas) a cycle is model_misfit
MISFIT_DRIFT = 0.1
MISFIT_DRIFT_SIGMAS = 3.0
#: [-] damping of the error dynamics with the LQE gain (poles at radius lambda)
_ZETA = 1.0 / math.sqrt(2.0)
_LAMBDA_STEPS_PER_OCTAVE = 8  # lambda is quantised so that equal noise gives equal lambda
_SEED = 20261215


def error_variance_factor(gain=None) -> float:
    r""":math:`\tilde P_{22}` of the scaled error dynamics for the gain :math:`K_0` [-].

    Solves :math:`(A_0 - K_0 C_0)\tilde P + \tilde P (A_0 - K_0 C_0)^T + K_0 K_0^T = 0`;
    :math:`\mathrm{Var}(e_2) = \lambda^3 \sigma^2 h \tilde P_{22}`.

    Parameters
    ----------
    gain : array (2,) [-] or None, :math:`K_0` (default :func:`default_gain`)

    Returns
    -------
    float [-]; :math:`1/(2\sqrt 2)` for :math:`K_0 = [\sqrt 2, 1]`
    """
    k = default_gain().gain if gain is None else np.asarray(gain, dtype=float)
    a = A0 - k[:, None] @ C0
    if not np.all(np.linalg.eigvals(a).real < 0):
        raise ValueError(f"gain K0 = {k} does not give stable error dynamics (A0 - K0 C0 not Hurwitz)")
    p = solve_continuous_lyapunov(a, -np.outer(k, k))
    return float(p[1, 1])


def noise_lambda(sigma, z2_reference, step, window_duration, speed_rpm, resolution, *, gain=None,
                 target=TARGET_SCATTER) -> float:
    r"""Observer gain :math:`\lambda` [1/s] for a noise level: the per-sample relative scatter
    :math:`\sqrt{\lambda^3\sigma^2 h \tilde P_{22}}/|z_2|` equals ``target``.

    .. math:: \lambda = \left(\frac{(\text{target}\,|z_2|)^2}{\sigma^2 h \tilde P_{22}}\right)^{1/3},
              \quad \text{clipped to } \left[\frac{n_\tau}{\zeta\,s\,T_w},\;
              \min(\kappa\omega,\ 0.5/h)\right]

    (:math:`n_\tau` = :data:`BURN_IN_TIME_CONSTANTS`, :math:`s` = :data:`MAX_BURN_IN_SHARE`,
    :math:`T_w` the window duration, :math:`\kappa\omega` the paper's default), then rounded
    down to a grid of 8 steps per octave.

    Parameters
    ----------
    sigma : float [Pa], white-noise std per sample
    z2_reference : float [Pa/s], typical :math:`|z_2| = |a_4 k_1 p T|` over the window
    step : float [s], sample step :math:`h`
    window_duration : float [s]
    speed_rpm : float [rpm]
    resolution : float [rad]
    gain : array (2,) or None, :math:`K_0`
    target : float [-], > 0

    Returns
    -------
    float [1/s]
    """
    lam_hi = min(DEFAULT_LAMBDA_PER_RAD * geo.angular_speed(speed_rpm), max_lambda(resolution, speed_rpm))
    lam_lo = min(lam_hi, BURN_IN_TIME_CONSTANTS / (_ZETA * MAX_BURN_IN_SHARE * window_duration))
    if not (math.isfinite(sigma) and sigma > 0):
        lam = lam_hi
    else:
        lam = ((target * abs(z2_reference)) ** 2 / (sigma**2 * step * error_variance_factor(gain))) ** (1.0 / 3.0)
        lam = min(lam_hi, max(lam_lo, lam))
    # quantise (downwards, within the limits) so that cycles of one level share a run
    q = 2.0 ** (math.floor(math.log2(lam) * _LAMBDA_STEPS_PER_OCTAVE) / _LAMBDA_STEPS_PER_OCTAVE)
    return float(q if q >= lam_lo * (1 - 1e-12) else lam)


# ------------------------------------------------------------------------------ one run
def _window(theta, spec, window):
    dth = uniform_step(theta)
    name, start, end = resolve_window(spec, window)
    i0, i1 = window_indices(theta, start, end, dth)
    return name, slice(i0, i1 + 1), dth


def _run(theta, p, spec, speed_rpm, window, lam, T0, q, gain, interpolation):
    """Per-cycle reduction of one observer run: dict of arrays (cycles,)."""
    name, sl, dth = _window(theta, spec, window)
    th = theta[sl]
    pw = np.ascontiguousarray(p[:, sl])
    qw = None if q is None else np.ascontiguousarray(q[..., sl])
    ncyc, n = pw.shape
    g, ht, gas = spec.geometry, spec.heat_transfer, spec.gas
    omega = geo.angular_speed(speed_rpm)
    out = {k: np.full(ncyc, np.nan) for k in ("inv_mass", "drift", "burn_in_angle", "span")}
    out["stop"] = np.zeros(ncyc, np.int8)
    out["stop_angle"] = np.full(ncyc, np.nan)
    t = (th - th[0]) / omega
    for lam_c in np.unique(lam):
        rows = np.flatnonzero(lam == lam_c)
        st = _observe_states(th, pw[rows], g, speed_rpm, gas.r, gas.cv, ht.k1, ht.k0, ht.wall_temperature,
                             T0[rows], lam=float(lam_c), heat_release_rate=None if qw is None else
                             (qw if qw.ndim == 1 else qw[rows]), gain=gain, interpolation=interpolation)
        cg = st.coefficients
        # 1/m = r z2 / (a4 k1 z1^2 V): linear in z2 (eq. 27 inverted)
        inv = gas.r * st.z2 / (cg.z2_scale * st.z1**2 * cg.volume)
        stop = (st.flag == FLAG_BAD_INPUT) | (st.flag == FLAG_DIVERGED)
        kb = int(np.searchsorted(t, BURN_IN_TIME_CONSTANTS / (_ZETA * lam_c) - 1e-15))
        w = (cg.z2_scale * pw[rows] ** 2 * cg.volume) ** 2
        w[:, :kb] = 0.0
        for j, c in enumerate(rows):
            if stop[j].any():
                k = int(np.argmax(stop[j]))
                out["stop"][c] = st.flag[j, k]
                out["stop_angle"][c] = th[k]
                continue
            if kb >= n - 2:
                continue
            wj = w[j] / w[j].sum()
            mean = float(wj @ inv[j])
            tm = float(wj @ t)
            dt = t - tm
            slope = float(wj @ (dt * inv[j])) / float(wj @ dt**2)
            out["inv_mass"][c] = mean
            out["drift"][c] = slope * (t[-1] - t[kb]) / mean if mean > 0 else np.nan
            out["burn_in_angle"][c] = th[kb]
            out["span"][c] = th[-1] - th[kb]
    out["theta"] = th
    out["p_ivc"] = pw[:, 0]
    out["v_ivc"] = geo.volume(th[0], g.bore, g.stroke, g.rod, g.compression_ratio)
    out["name"] = name
    return out


def _mass(run):
    im = run["inv_mass"]
    return np.where(im > 0, 1.0 / np.where(im > 0, im, 1.0), np.nan)


# ------------------------------------------------------------------------------ perturbations
def _scaled_cv(spec, s):
    return spec.replace(gas=dataclasses.replace(spec.gas, cv=spec.gas.cv * s))


def _description_runs(spec, u):
    """(name, spec up, spec down, theta shift [rad], pressure shift [Pa]) per declared uncertainty."""
    g, ht = spec.geometry, spec.heat_transfer
    out = []
    if u.compression_ratio > 0:
        out.append(("compression_ratio",
                    spec.replace(geometry=dataclasses.replace(g, compression_ratio=g.compression_ratio + u.compression_ratio)),
                    spec.replace(geometry=dataclasses.replace(g, compression_ratio=g.compression_ratio - u.compression_ratio)),
                    0.0, 0.0))
    if u.tdc_phase > 0:
        out.append(("tdc_phase", spec, spec, u.tdc_phase, 0.0))
    if u.cv_level > 0:
        out.append(("cv_level", _scaled_cv(spec, 1 + u.cv_level), _scaled_cv(spec, 1 - u.cv_level), 0.0, 0.0))
    if u.heat_transfer_scale > 0:
        def hts(s):
            return spec.replace(heat_transfer=dataclasses.replace(ht, k1=ht.k1 * s, k0=ht.k0 * s))
        out.append(("heat_transfer_scale", hts(1 + u.heat_transfer_scale), hts(1 - u.heat_transfer_scale), 0.0, 0.0))
    if u.wall_temperature > 0:
        def wall(d):
            return spec.replace(heat_transfer=dataclasses.replace(ht, wall_temperature=ht.wall_temperature + d))
        out.append(("wall_temperature", wall(u.wall_temperature), wall(-u.wall_temperature), 0.0, 0.0))
    if u.pegging > 0:
        out.append(("pegging", spec, spec, 0.0, u.pegging))
    return out


# ------------------------------------------------------------------------------ front end
def robust_estimate(theta, pressure, spec, speed_rpm, *, window, lam, T0, heat_release_rate, gain,
                    interpolation, min_settled, keep_traces, method_name="hgo-robust"):
    r"""Per-cycle mass, standard error and status of the noise-tolerant observer.

    See the module docstring for the rules. Called by :func:`~.estimate.hgo_estimate` with
    ``configuration="robust"`` (its checks of the window and heat-release input done).

    Parameters
    ----------
    theta : array (n,) [rad]; pressure : array (cycles, n) [Pa]
    spec : EngineSpec; speed_rpm : float [rpm]
    window : "compression", "closed" or (start, end) [rad]
    lam : float [1/s] or None, a fixed gain (None: :func:`noise_lambda` per cycle)
    T0 : float or array (cycles,) [K], initial temperature
    heat_release_rate : array or None [W]
    gain : array (2,) or None, :math:`K_0`
    interpolation : {"cubic", "linear"}
    min_settled : float [rad], shortest averaging span for a number
    keep_traces : bool, keep the per-sample mass of the nominal run in ``traces``

    Returns
    -------
    (list of CycleEstimate, parameters dict, traces dict or None)
    """
    p = as_cycles(pressure, theta.size)
    ncyc = p.shape[0]
    T0 = np.broadcast_to(np.asarray(T0, dtype=float), (ncyc,)).copy()
    q = None if heat_release_rate is None else np.asarray(heat_release_rate, dtype=float)
    name, sl, dth = _window(theta, spec, window)
    th = theta[sl]
    pw = p[:, sl]
    omega = geo.angular_speed(speed_rpm)
    h = dth / omega
    duration = (th[-1] - th[0]) / omega
    g, ht, gas = spec.geometry, spec.heat_transfer, spec.gas

    # 1. noise level per cycle
    sigma = np.full(ncyc, np.nan)
    filtered = np.zeros(ncyc, bool)
    for c in range(ncyc):
        good = pw[c][np.isfinite(pw[c])]
        if good.size >= 30:
            a = assess_noise(pw[c])
            s = a.sigma * (math.sqrt(a.correlation_time) if a.filtered and math.isfinite(a.correlation_time) else 1.0)
            sigma[c], filtered[c] = s, a.filtered
    # 2. gain per cycle
    if lam is None:
        from .runner import observer_coefficients
        cg = observer_coefficients(th, g, speed_rpm, gas.r, gas.cv, ht.k1, ht.k0, ht.wall_temperature)
        lam_c = np.empty(ncyc)
        for c in range(ncyc):
            pc = np.where(np.isfinite(pw[c]) & (pw[c] > 0), pw[c], np.nan)
            # |z2| = |a4 k1| p T with T from the ideal gas at T0 (the mass the start guess implies)
            t_guess = T0[c] * pc * cg.volume / (pc[0] * cg.volume[0]) if np.isfinite(pc[0]) else np.nan
            z2_ref = float(np.nanmedian(np.abs(cg.z2_scale) * pc * t_guess)) if np.isfinite(pc).any() else np.nan
            lam_c[c] = noise_lambda(sigma[c], z2_ref, h, duration, speed_rpm, dth, gain=gain) \
                if math.isfinite(z2_ref) else noise_lambda(math.nan, 1.0, h, duration, speed_rpm, dth, gain=gain)
    else:
        lam_c = np.full(ncyc, float(lam))

    def run(th_, p_, spec_):
        return _run(th_, p_, spec_, speed_rpm, window, lam_c, T0, q, gain, interpolation)

    nominal = run(theta, p, spec)
    m0 = _mass(nominal)
    # 4a. noise replicates (deterministic seed: the same data give the same numbers)
    rng = np.random.default_rng(_SEED)
    noise = rng.standard_normal((NOISE_REPLICATES, theta.size))
    rep_m = np.full((NOISE_REPLICATES, ncyc), np.nan)
    rep_drift = np.full((NOISE_REPLICATES, ncyc), np.nan)
    s_eff = np.where(np.isfinite(sigma), sigma, 0.0)
    for b in range(NOISE_REPLICATES):
        r = run(theta, p + s_eff[:, None] * noise[b][None, :], spec)
        rep_m[b], rep_drift[b] = _mass(r), r["drift"]
    # per cycle on a contiguous copy: the same numbers whatever the other cycles of the call
    se_noise, drift_std, rep_ok = np.full(ncyc, np.nan), np.full(ncyc, np.nan), np.zeros(ncyc)
    for c in range(ncyc):
        mc, dc = np.ascontiguousarray(rep_m[:, c]), np.ascontiguousarray(rep_drift[:, c])
        rep_ok[c] = np.count_nonzero(np.isfinite(mc)) / NOISE_REPLICATES
        if np.count_nonzero(np.isfinite(mc)) >= 2:
            se_noise[c] = np.std(mc[np.isfinite(mc)], ddof=1)
        if np.count_nonzero(np.isfinite(dc)) >= 2:
            drift_std[c] = np.std(dc[np.isfinite(dc)], ddof=1)
    # 4b. engine description
    budget = {}
    inv0 = nominal["inv_mass"]
    for key, up, down, dtheta, dp in _description_runs(spec, spec.uncertainty):
        # half-differences of the inverse mass (linear in z2, eq. 27), relative, times the mass
        shifts = []
        for sgn, sp in ((1.0, up), (-1.0, down)):
            try:
                shifts.append(run(theta + sgn * dtheta, p + sgn * dp, sp)["inv_mass"])
            except ValueError:  # a shifted grid no longer covers the window: one side only
                shifts.append(None)
        with np.errstate(invalid="ignore", divide="ignore"):
            if shifts[0] is not None and shifts[1] is not None:
                d = 0.5 * np.abs(shifts[0] - shifts[1]) / inv0 * m0
            elif shifts[0] is not None or shifts[1] is not None:
                d = np.abs((shifts[0] if shifts[0] is not None else shifts[1]) / inv0 - 1.0) * m0
            else:
                d = np.full(ncyc, np.inf)
        budget[key] = d
    desc2 = np.zeros(ncyc)
    for d in budget.values():
        desc2 = desc2 + np.where(np.isfinite(d), d, np.inf) ** 2

    cycles = []
    win = (float(th[0]), float(th[-1]))
    nan = float("nan")
    for c in range(ncyc):
        diag = {"configuration": "robust", "lam": float(lam_c[c]), "step_lambda": float(lam_c[c] * h),
                "sigma": float(sigma[c]), "filtered": bool(filtered[c])}
        if nominal["stop"][c] == FLAG_BAD_INPUT:
            diag["first_bad_angle"] = float(nominal["stop_angle"][c])
            cycles.append(CycleEstimate(nan, nan, "bad_input", nan, nan, win, method_name, diag))
            continue
        if nominal["stop"][c] == FLAG_DIVERGED:
            diag["diverged_angle"] = float(nominal["stop_angle"][c])
            cycles.append(CycleEstimate(nan, nan, "diverged", nan, nan, win, method_name, diag))
            continue
        span = float(nominal["span"][c])
        diag["settled_span"] = span if math.isfinite(span) else 0.0
        m = float(m0[c])
        if not (math.isfinite(m) and span >= min_settled - 1e-12):
            reason = ("the mean inverse mass over the span is not positive (noise beyond the observer's reach)"
                      if math.isfinite(span) and span >= min_settled - 1e-12 else
                      f"averaging span {math.degrees(span) if math.isfinite(span) else 0.0:.3g} deg after the "
                      f"burn-in is shorter than {math.degrees(min_settled):.3g} deg")
            diag["reason"] = reason
            cycles.append(CycleEstimate(nan, nan, "not_settled", nan, nan, win, method_name, diag))
            continue
        diag["settling_time"] = float((nominal["burn_in_angle"][c] - th[0]) / omega)
        drift = float(nominal["drift"][c])
        sn = float(se_noise[c]) if rep_ok[c] >= 0.9 else math.inf
        parts = {k: float(v[c]) for k, v in budget.items()}
        sd = math.sqrt(float(desc2[c]))
        # the drift beyond its own noise (its noise is in the replicates already)
        ds_ = float(drift_std[c]) if math.isfinite(drift_std[c]) else 0.0
        s_drift = 0.5 * math.sqrt(max(0.0, drift**2 - ds_**2)) * m
        se = math.sqrt(sn**2 + sd**2 + s_drift**2)
        t_ivc = float(nominal["p_ivc"][c] * nominal["v_ivc"] / (gas.r * m))
        diag.update(noise_standard_error=sn, description_standard_error=sd, drift=drift,
                    drift_std=float(drift_std[c]), drift_standard_error=s_drift,
                    budget=parts, replicates_ok=float(rep_ok[c]), mass_value=m)
        plausible, why = temperature_plausible(t_ivc, pressure_ivc=float(nominal["p_ivc"][c]),
                                               intake_pressure=spec.boundary.intake_pressure)
        if not plausible:
            diag["reason"] = why
            cycles.append(CycleEstimate(nan, se, "implausible_temperature", t_ivc, float(nominal["burn_in_angle"][c]),
                                        win, method_name, diag))
            continue
        ds = float(drift_std[c])
        if abs(drift) > MISFIT_DRIFT and not (abs(drift) <= MISFIT_DRIFT_SIGMAS * ds):
            diag["reason"] = (f"the per-sample mass drifts by {drift * -100:+.1f} % over the {math.degrees(span):.3g} deg "
                              f"span ({abs(drift) / ds if ds > 0 else math.inf:.1f} noise sigmas): the observer's model "
                              "does not describe the data")
            cycles.append(CycleEstimate(nan, se, "model_misfit", t_ivc, float(nominal["burn_in_angle"][c]), win,
                                        method_name, diag))
            continue
        if not math.isfinite(se):
            diag["reason"] = "the standard error is not finite (the noise replicates or a description run failed)"
            cycles.append(CycleEstimate(nan, se, "not_settled", t_ivc, nan, win, method_name, diag))
            continue
        cycles.append(CycleEstimate(m, se, "ok", t_ivc, float(nominal["burn_in_angle"][c]), win, method_name, diag))
    params = {"configuration": "robust", "lam": lam_c.tolist() if lam is None else float(lam),
              "gain": default_gain().gain if gain is None else np.asarray(gain, float), "window": name,
              "window_angles": win, "interpolation": interpolation, "min_settled": min_settled,
              "target_scatter": TARGET_SCATTER, "burn_in_time_constants": BURN_IN_TIME_CONSTANTS,
              "noise_replicates": NOISE_REPLICATES}
    traces = None
    if keep_traces:
        traces = {"theta": th, "lam": lam_c}
    return cycles, params, traces
