r"""Noise-tolerant configuration of the high-gain observer (``configuration="robust"``).

The paper's configuration (:func:`~.estimate.hgo_estimate` with ``configuration="paper"``)
runs at a high :math:`\lambda` and waits for the per-sample mass to stay within 1 % of its
final value; 50 Pa of white noise already prevent that. This configuration keeps the same
observer (same kernel, same reduced model, eqs. 14, 22-27), chooses its gain from the noise,
reduces its per-sample output to one IVC temperature with a standard error, and fuses that
with the IVC-temperature prior through their information: the observer sees the charge
temperature only through the reduced wall-loss law (a few per cent of dp/dt), so on an engine
it does not describe exactly it often carries little information, and the mass is then the
prior-dominated ideal-gas value with the prior's error, not a refusal.

1. **Noise level** per cycle from the data (:func:`~..noise.assess_noise`, a local-cubic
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
   :math:`\lambda` that gives a per-sample relative scatter ``target_scatter`` at the
   window's median :math:`|z_2| = |a_4 k_1 p T|`, within
   ``[settling limit, min(paper default, 0.5/h)]``: the settling limit keeps
   ``burn_in_time_constants`` time constants :math:`1/(\zeta\lambda)`, :math:`\zeta =
   1/\sqrt 2`, within ``max_burn_in_share`` of the window. These names, and those below, are
   fields of :class:`~..settings.NumericalSettings` (the options' ``settings``).
3. **Average over the settled span.** After the burn-in of
   ``burn_in_time_constants`` time constants the observer's reading is the weighted mean
   :math:`\bar u` of the per-sample **inverse** mass :math:`u = 1/\hat m = r \hat z_2/(a_4 k_1
   \hat z_1^2 V)`, which is linear in :math:`\hat z_2` (no Jensen bias, and samples where noise
   pushes :math:`\hat z_2` through zero still count with their sign), with weights
   :math:`w_i = (a_4 k_1 p_i^2 V_i)^2 \propto z_{2,i}^2`, the inverse of the per-sample
   variance of :math:`\hat z_2/z_2` above. As an IVC temperature, at the measured IVC level
   :math:`\overline{pV}` (the mean of :math:`pV` over :data:`IVC_SPAN` after IVC, as
   ``ideal-gas-ivc``),

   .. math:: T_{obs} = \overline{pV}\,\bar u / r .

4. **Its standard error** :math:`\sigma_{obs}` (linear in :math:`\bar u`). Noise: the spread
   over ``noise_replicates`` replicates of the data with added white noise of the
   estimated level (the observer's response to noise, its autocorrelation included, with no
   linearisation). Engine description: the observer rerun with each declared one-sigma
   uncertainty :math:`q` of the engine file's ``[uncertainty]`` table (compression ratio, TDC
   phase, cv level, heat-transfer scale of :math:`k_1, k_0`, wall temperature, pegging)
   applied both ways; half the difference of :math:`T_{obs}` is :math:`\delta T_q`, and that
   of :math:`\overline{pV}` is :math:`\delta(pV)_q`. Model error seen in the data: half the
   drift :math:`d` of :math:`u` over the span (a weighted regression on time), beyond its own
   noise :math:`\sigma_d`: :math:`\tfrac12\sqrt{\max(0, d^2 - \sigma_d^2)}`.
5. **Fusion with the prior** :math:`T_p \pm \sigma_p` (``prior_temperature``, default
   :func:`~..ideal_gas.engine_prior_temperature`; :math:`\sigma_p` the ``[uncertainty]``
   table's ``temperature_ivc``, 15 K by default):

   .. math:: w = \frac{\sigma_p^2}{\sigma_p^2 + \sigma_{obs}^2}, \qquad
             T_f = w\,T_{obs} + (1 - w)\,T_p, \qquad
             \hat m = \frac{\overline{pV}}{r\,T_f},

   and :math:`w = 0` (the prior-only ideal-gas mass) when the observer gives nothing usable:
   it diverged, did not settle, its replicates failed, or its per-sample mass drifts by more
   than ``misfit_drift`` and ``misfit_drift_sigmas`` noise sigmas (its model does not
   describe the data); the message says which. The relative standard error adds in
   quadrature the temperature part :math:`\sqrt{w^2(\sigma_{noise}^2 + \sigma_{drift}^2) +
   (1-w)^2\sigma_p^2}/T_f`, each description quantity *coherently* on both sides,
   :math:`\delta(pV)_q/\overline{pV} - w\,\delta T_q/T_f` (a pegging error moves the IVC level
   and the observer's temperature at once), the noise of :math:`\overline{pV}`, and the IVC
   level above the engine file's intake pressure (:func:`~..uncertainty.intake_level_excess`,
   counted as a possible pegging error through the same coherent pegging term). When the
   observer and the prior disagree beyond their errors, the whole error is multiplied by the
   Birge ratio :math:`S = |T_{obs} - T_p|/\sqrt{\sigma_{obs}^2 + \sigma_p^2}` (when > 1).
   ``data_information_share`` :math:`= 1 - (\sigma_{\hat m}/\hat m)^2 / (\sigma_{m_p}/m_p)^2`
   against the prior-only estimate (:func:`~..uncertainty.data_information_share`), and
   ``observer_weight`` :math:`w` are in the diagnostics; a share below
   ``min_information_share`` is said in the message (prior-dominated).
6. **Statuses.** ``implausible_temperature`` (:func:`~..uncertainty.temperature_plausible`) on
   the *fused* temperature: outside the physical band, more than ``prior_sigmas`` (4) prior sigmas from the prior
   (a precise observer far from the prior), or an IVC pressure far from the engine file's
   intake pressure (a unit error). ``bad_input`` for a non-finite or non-positive pressure in
   the window. Everything else gives a number.

References
----------
The paper, eqs. (14), (22)-(27); for the error variance of a linear observer driven by white
noise, the Lyapunov equation of any Kalman-filter text (e.g. the paper's ref. [18]); for the
Birge ratio of inconsistent measurements, the Particle Data Group's scale factor (Review of
Particle Physics, Introduction, "Averages and fits").
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.linalg import solve_continuous_lyapunov

from ...physics import geometry as geo
from ..base import CycleEstimate, as_cycles, resolve_window, uniform_step, window_indices
from ..ideal_gas import engine_prior_temperature
from ..options import IdealGasOptions
from ..settings import DEFAULT_SETTINGS, NumericalSettings
from ..noise import assess_noise
from ..uncertainty import data_information_share, intake_level_excess, temperature_plausible
from .gain import A0, C0, default_gain
from .kernel import FLAG_BAD_INPUT, FLAG_DIVERGED, T_MAX, T_MIN
from .runner import _observe_states, observer_coefficients
from .step import default_lambda

__all__ = ["IVC_SPAN", "error_variance_factor", "noise_lambda", "fuse_temperature", "robust_estimate"]

#: [rad] span after IVC over which p V is averaged for the IVC level (ideal-gas-ivc's default)
IVC_SPAN = IdealGasOptions().span
#: [-] damping of the error dynamics with the LQE gain (poles at radius lambda)
_ZETA = 1.0 / math.sqrt(2.0)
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
                 settings: NumericalSettings = DEFAULT_SETTINGS, variance_factor: float | None = None) -> float:
    r"""Observer gain :math:`\lambda` [1/s] for a noise level: the per-sample relative scatter
    :math:`\sqrt{\lambda^3\sigma^2 h \tilde P_{22}}/|z_2|` equals ``settings.target_scatter``.

    .. math:: \lambda = \left(\frac{(\text{target}\,|z_2|)^2}{\sigma^2 h \tilde P_{22}}\right)^{1/3},
              \quad \text{clipped to } \left[\frac{n_\tau}{\zeta\,s\,T_w},\;
              \min(\kappa\omega,\ 0.5/h)\right]

    (:math:`n_\tau` = ``burn_in_time_constants``, :math:`s` = ``max_burn_in_share``,
    :math:`T_w` the window duration, :math:`\kappa\omega` the paper's default with
    :math:`\kappa` = ``default_lambda_per_rad``, 0.5 = ``max_step_lambda``), then rounded down to
    a grid of ``lambda_steps_per_octave`` steps per octave (all fields of ``settings``).

    Parameters
    ----------
    sigma : float [Pa], white-noise std per sample
    z2_reference : float [Pa/s], typical :math:`|z_2| = |a_4 k_1 p T|` over the window
    step : float [s], sample step :math:`h`
    window_duration : float [s]
    speed_rpm : float [rpm]
    resolution : float [rad]
    gain : array (2,) or None, :math:`K_0`
    settings : NumericalSettings, the fields named above
    variance_factor : float [-] or None, :math:`\tilde P_{22}` = :func:`error_variance_factor` of
        ``gain``, when the caller has it already (it solves a Lyapunov equation: once per call,
        not per cycle)

    Returns
    -------
    float [1/s]
    """
    s = settings
    lam_hi = default_lambda(resolution, speed_rpm, s.default_lambda_per_rad, max_step_lambda=s.max_step_lambda)
    lam_lo = min(lam_hi, s.burn_in_time_constants / (_ZETA * s.max_burn_in_share * window_duration))
    if not (math.isfinite(sigma) and sigma > 0):
        lam = lam_hi
    else:
        p22 = error_variance_factor(gain) if variance_factor is None else variance_factor
        lam = ((s.target_scatter * abs(z2_reference)) ** 2 / (sigma**2 * step * p22)) ** (1.0 / 3.0)
        lam = min(lam_hi, max(lam_lo, lam))
    # quantise (downwards, within the limits) so that cycles of one level share a run
    q = 2.0 ** (math.floor(math.log2(lam) * s.lambda_steps_per_octave) / s.lambda_steps_per_octave)
    return float(q if q >= lam_lo * (1 - 1e-12) else lam)


# ------------------------------------------------------------------------------ one run
def _window(theta, spec, window):
    dth = uniform_step(theta)
    name, start, end = resolve_window(spec, window)
    i0, i1 = window_indices(theta, start, end, dth)
    return name, slice(i0, i1 + 1), dth


def _run(theta, p, spec, speed_rpm, window, lam, T0, q, gain, interpolation, settings):
    """Per-cycle reduction of one observer run: dict of arrays (cycles,)."""
    name, sl, dth = _window(theta, spec, window)
    th = theta[sl]
    pw = np.ascontiguousarray(p[:, sl])
    qw = None if q is None else np.ascontiguousarray(q[..., sl])
    ncyc, n = pw.shape
    g, ht, gas = spec.geometry, spec.heat_transfer, spec.gas
    omega = geo.angular_speed(speed_rpm)
    out = {k: np.full(ncyc, np.nan) for k in ("inv_mass", "drift", "drift_abs", "burn_in_angle", "span")}
    out["stop"] = np.zeros(ncyc, np.int8)
    out["stop_angle"] = np.full(ncyc, np.nan)
    t = (th - th[0]) / omega
    for lam_c in np.unique(lam):
        rows = np.flatnonzero(lam == lam_c)
        st = _observe_states(th, pw[rows], g, speed_rpm, gas.r, gas.cv, ht.k1, ht.k0, ht.wall_temperature,
                             T0[rows], lam=float(lam_c), heat_release_rate=None if qw is None else
                             (qw if qw.ndim == 1 else qw[rows]), gain=gain, interpolation=interpolation,
                             settings=settings)
        cg = st.coefficients
        # 1/m = r z2 / (a4 k1 z1^2 V): linear in z2 (eq. 27 inverted)
        inv = gas.r * st.z2 / (cg.z2_scale * st.z1**2 * cg.volume)
        stop = (st.flag == FLAG_BAD_INPUT) | (st.flag == FLAG_DIVERGED)
        kb = int(np.searchsorted(t, settings.burn_in_time_constants / (_ZETA * lam_c) - 1e-15))
        stopped = stop.any(axis=1)
        k = np.argmax(stop[stopped], axis=1)
        out["stop"][rows[stopped]] = st.flag[stopped][np.arange(k.size), k]
        out["stop_angle"][rows[stopped]] = th[k]
        if kb >= n - 2:
            continue
        live = ~stopped
        c = rows[live]
        w = (cg.z2_scale * pw[c] ** 2 * cg.volume) ** 2
        w[:, :kb] = 0.0
        w /= w.sum(axis=1, keepdims=True)
        iv = inv[live]
        # row by row (einsum): a cycle's numbers do not depend on the other cycles of the run
        mean = np.einsum("ij,ij->i", w, iv)
        dt = t[None, :] - np.einsum("ij,j->i", w, t)[:, None]
        slope = np.einsum("ij,ij->i", w, dt * iv) / np.einsum("ij,ij->i", w, dt**2)
        out["inv_mass"][c] = mean
        out["drift_abs"][c] = slope * (t[-1] - t[kb])
        out["drift"][c] = np.where(mean > 0, out["drift_abs"][c] / np.where(mean > 0, mean, 1.0), np.nan)
        out["burn_in_angle"][c] = th[kb]
        out["span"][c] = th[-1] - th[kb]
    out["theta"] = th
    out["p_ivc"] = pw[:, 0]
    out["v_ivc"] = geo.volume(th[0], g.bore, g.stroke, g.rod, g.compression_ratio)
    # the IVC level: p V is nearly constant over a few degrees after IVC, so its mean is the
    # ideal-gas numerator with the noise averaged (as ideal-gas-ivc)
    k_span = _level_samples(th, dth)
    vol = geo.volume(th[:k_span], g.bore, g.stroke, g.rod, g.compression_ratio)
    out["pv"] = np.mean(pw[:, :k_span] * vol, axis=1)
    out["p_level"] = np.mean(pw[:, :k_span], axis=1)
    out["n_level"] = k_span
    out["name"] = name
    return out


def _level_samples(th, dth):
    """Samples of the window within :data:`IVC_SPAN` of IVC (at least one)."""
    return max(1, int(np.searchsorted(th, th[0] + IVC_SPAN + 1e-9 * dth)))


def _ivc_level(th, pw, dth):
    """Mean pressure [Pa] per cycle over :data:`IVC_SPAN` after IVC (NaN for a bad cycle)."""
    with np.errstate(invalid="ignore"):
        return np.mean(pw[:, :_level_samples(th, dth)], axis=1)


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


# ------------------------------------------------------------------------------ fusion
def fuse_temperature(t_observer, std_observer, t_prior, std_prior):
    r"""Inverse-variance fusion of the observer's IVC temperature with the prior [K].

    .. math:: w = \frac{\sigma_p^2}{\sigma_p^2 + \sigma_{obs}^2}, \quad
              T_f = w\,T_{obs} + (1 - w)\,T_p, \quad
              S = \frac{|T_{obs} - T_p|}{\sqrt{\sigma_{obs}^2 + \sigma_p^2}}

    Parameters
    ----------
    t_observer, std_observer : float [K], the observer's temperature and its standard error
        (a non-finite value or error: the observer adds nothing, :math:`w = 0`)
    t_prior, std_prior : float [K], the prior (``std_prior = 0``: the prior is exact, :math:`w = 0`)

    Returns
    -------
    (T_f [K], w [-], S [-]); S is NaN when :math:`w = 0` for want of an observer reading
    """
    if not (math.isfinite(t_observer) and math.isfinite(std_observer) and std_observer >= 0):
        return float(t_prior), 0.0, math.nan
    if not std_prior > 0:
        return float(t_prior), 0.0, math.nan
    total = std_prior**2 + std_observer**2
    w = std_prior**2 / total
    return float(w * t_observer + (1.0 - w) * t_prior), float(w), float(abs(t_observer - t_prior) / math.sqrt(total))


def _prior_temperatures(spec, speed_rpm, T0, p_level):
    """Prior mean [K] per cycle: the given one, or the engine file's (its calibration map at
    this speed and the cycle's IVC level when it has one)."""
    if T0 is not None:
        return np.broadcast_to(np.asarray(T0, dtype=float), p_level.shape).copy()
    if getattr(spec, "calibration", None) is None:
        return np.full(p_level.shape, engine_prior_temperature(spec))
    return np.array([engine_prior_temperature(spec, operating_point=(speed_rpm, float(pl)))
                     if math.isfinite(pl) else engine_prior_temperature(spec) for pl in p_level])


# ------------------------------------------------------------------------------ the call's runs
@dataclasses.dataclass(frozen=True)
class _Call:
    """What every cycle of one call shares, and its per-cycle inputs (arrays (cycles,))."""

    spec: object
    theta: np.ndarray  # [rad], the window's angles
    omega: float  # [rad/s]
    step: float  # [s]
    min_settled: float  # [rad]
    method_name: str
    prior_std: float  # [K]
    prior: np.ndarray  # [K]
    sigma: np.ndarray  # [Pa]
    filtered: np.ndarray  # bool
    lam: np.ndarray  # [1/s]
    settings: NumericalSettings


@dataclasses.dataclass(frozen=True)
class _Runs:
    """The observer's runs of one call: the nominal one, the spread over the noise replicates
    and the signed half-differences over the engine description's uncertainties."""

    nominal: dict
    inv_mass_std: np.ndarray  # [1/kg]
    drift_std: np.ndarray  # [1/kg], of the absolute drift of 1/m
    replicates_ok: np.ndarray  # [-], share of replicates that ran through
    temperature_shift: dict  # {quantity: array (cycles,) [K]}
    level_shift: dict  # {quantity: array (cycles,) [Pa m^3]}


@dataclasses.dataclass(frozen=True)
class _Reading:
    """One cycle's observer reading as an IVC temperature and its error, or why it has none."""

    temperature: float  # [K]
    std: float  # [K]
    noise: float  # [K]
    drift: float  # [K]
    description: dict  # {quantity: [K]}
    refusal: str  # "" when usable


def _noise_levels(pw, settings):
    """White-noise level [Pa] per cycle, scaled by sqrt(correlation time) for filtered data."""
    ncyc = pw.shape[0]
    sigma = np.full(ncyc, np.nan)
    filtered = np.zeros(ncyc, bool)
    for c in range(ncyc):
        if np.count_nonzero(np.isfinite(pw[c])) < 30:
            continue
        a = assess_noise(pw[c], settings)
        s = a.sigma * (math.sqrt(a.correlation_time) if a.filtered and math.isfinite(a.correlation_time) else 1.0)
        sigma[c], filtered[c] = s, a.filtered
    return sigma, filtered


def _noise_gains(th, pw, spec, speed_rpm, sigma, T0, step, duration, resolution, gain, settings):
    """:func:`noise_lambda` [1/s] per cycle at the cycle's typical |z2|."""
    g, ht, gas = spec.geometry, spec.heat_transfer, spec.gas
    cg = observer_coefficients(th, g, speed_rpm, gas.r, gas.cv, ht.k1, ht.k0, ht.wall_temperature)
    p22 = error_variance_factor(gain)
    lam = np.empty(pw.shape[0])
    for c in range(pw.shape[0]):
        pc = np.where(np.isfinite(pw[c]) & (pw[c] > 0), pw[c], np.nan)
        # |z2| = |a4 k1| p T with T from the ideal gas at T0 (the mass the start guess implies)
        t_guess = T0[c] * pc * cg.volume / (pc[0] * cg.volume[0]) if np.isfinite(pc[0]) else np.nan
        z2_ref = float(np.nanmedian(np.abs(cg.z2_scale) * pc * t_guess)) if np.isfinite(pc).any() else np.nan
        if math.isfinite(z2_ref):
            lam[c] = noise_lambda(sigma[c], z2_ref, step, duration, speed_rpm, resolution, gain=gain,
                                  settings=settings, variance_factor=p22)
        else:
            lam[c] = noise_lambda(math.nan, 1.0, step, duration, speed_rpm, resolution, gain=gain,
                                  settings=settings, variance_factor=p22)
    return lam


def _replicate_spread(run, theta, p, spec, sigma, replicates):
    """(std of 1/m, std of its drift, share run through) per cycle over ``replicates`` noise replicates."""
    ncyc = p.shape[0]
    # deterministic seed: the same data give the same numbers
    noise = np.random.default_rng(_SEED).standard_normal((replicates, theta.size))
    rep_inv = np.full((replicates, ncyc), np.nan)
    rep_drift = np.full((replicates, ncyc), np.nan)
    s_eff = np.where(np.isfinite(sigma), sigma, 0.0)
    for b in range(replicates):
        r = run(theta, p + s_eff[:, None] * noise[b][None, :], spec)
        rep_inv[b], rep_drift[b] = r["inv_mass"], r["drift_abs"]
    # per cycle on a contiguous copy: the same numbers whatever the other cycles of the call
    s_inv, s_drift_abs, rep_ok = np.full(ncyc, np.nan), np.full(ncyc, np.nan), np.zeros(ncyc)
    for c in range(ncyc):
        ic, dc = np.ascontiguousarray(rep_inv[:, c]), np.ascontiguousarray(rep_drift[:, c])
        rep_ok[c] = np.count_nonzero(np.isfinite(ic)) / replicates
        if np.count_nonzero(np.isfinite(ic)) >= 2:
            s_inv[c] = np.std(ic[np.isfinite(ic)], ddof=1)
        if np.count_nonzero(np.isfinite(dc)) >= 2:
            s_drift_abs[c] = np.std(dc[np.isfinite(dc)], ddof=1)
    return s_inv, s_drift_abs, rep_ok


def _description_shifts(run, theta, p, spec, nominal):
    """Signed half-differences of T_obs [K] and of the IVC level p V [Pa m^3] per declared
    uncertainty: ({quantity: array}, {quantity: array})."""
    r = spec.gas.r
    t_obs = nominal["pv"] * nominal["inv_mass"] / r
    ncyc = p.shape[0]
    d_temp, d_pv = {}, {}
    for key, up, down, dtheta, dp in _description_runs(spec, spec.uncertainty):
        sides = []
        for sgn, sp in ((1.0, up), (-1.0, down)):
            try:
                rr = run(theta + sgn * dtheta, p + sgn * dp, sp)
                sides.append((sgn, rr["pv"] * rr["inv_mass"] / r, rr["pv"]))
            except ValueError:  # a shifted grid no longer covers the window: one side only
                pass
        if len(sides) == 2:
            d_temp[key] = 0.5 * (sides[0][1] - sides[1][1])
            d_pv[key] = 0.5 * (sides[0][2] - sides[1][2])
        elif sides:
            sgn, tt, pv_ = sides[0]
            d_temp[key] = sgn * (tt - t_obs)
            d_pv[key] = sgn * (pv_ - nominal["pv"])
        else:
            d_temp[key] = np.full(ncyc, np.inf)
            d_pv[key] = np.full(ncyc, np.inf)
    return d_temp, d_pv


# ------------------------------------------------------------------------------ one cycle
def _not_settled_reason(call, runs, c):
    """Why the observer's nominal run of cycle c gives no reading ("" when it does)."""
    nominal = runs.nominal
    span = float(nominal["span"][c])
    if nominal["stop"][c] == FLAG_DIVERGED:
        return f"the observer diverged at {math.degrees(float(nominal['stop_angle'][c])):.4g} deg"
    if not (math.isfinite(span) and span >= call.min_settled - 1e-12):
        return (f"the observer's averaging span {math.degrees(span) if math.isfinite(span) else 0.0:.3g} deg "
                f"after its burn-in is shorter than {math.degrees(call.min_settled):.3g} deg")
    if runs.replicates_ok[c] < 0.9:
        return f"only {100 * runs.replicates_ok[c]:.0f} % of the observer's noise replicates ran through"
    return ""


def _observer_reading(call, runs, c, diag):
    """The observer's IVC temperature of cycle c with its error budget [K]; adds the span and
    drift diagnostics to ``diag``."""
    nominal, nan = runs.nominal, math.nan
    span = float(nominal["span"][c])
    diag["settled_span"] = span if math.isfinite(span) else 0.0
    why_not = _not_settled_reason(call, runs, c)
    if nominal["stop"][c] == FLAG_DIVERGED:
        diag["diverged_angle"] = float(nominal["stop_angle"][c])
    drift_abs = float(nominal["drift_abs"][c])
    sd_abs = float(runs.drift_std[c]) if math.isfinite(runs.drift_std[c]) else 0.0
    inv = float(nominal["inv_mass"][c])
    drift_rel = drift_abs / abs(inv) if inv != 0 and math.isfinite(inv) else nan
    diag.update(drift=float(nominal["drift"][c]), drift_std=sd_abs / inv if inv > 0 else nan)
    s = call.settings
    if not why_not and abs(drift_rel) > s.misfit_drift and not (abs(drift_abs) <= s.misfit_drift_sigmas * sd_abs):
        why_not = (f"the observer's per-sample mass drifts by {drift_rel * -100:+.1f} % over the "
                   f"{math.degrees(span):.3g} deg span ({abs(drift_abs) / sd_abs if sd_abs > 0 else math.inf:.1f} "
                   "noise sigmas): its model does not describe the data")
    pv, r = float(nominal["pv"][c]), call.spec.gas.r
    scale = pv / r  # [K kg]: T = scale * (1/m)
    s_inv = runs.inv_mass_std[c]
    s_noise = scale * float(s_inv) if math.isfinite(s_inv) else math.inf
    s_drift = scale * 0.5 * math.sqrt(max(0.0, drift_abs**2 - sd_abs**2)) if math.isfinite(drift_abs) else math.inf
    dts = {k: float(v[c]) for k, v in runs.temperature_shift.items()}
    s_obs = math.sqrt(s_noise**2 + s_drift**2 + sum(v**2 for v in dts.values()))
    if not why_not and not math.isfinite(s_obs):
        why_not = "the engine description's uncertainty could not be propagated through the observer"
    return _Reading(pv * inv / r, s_obs, s_noise, s_drift, dts, why_not)


def _relative_errors(call, runs, c, reading, w, tf):
    """Relative one-sigma terms of m = pV / (r T_f) [-]: (fused, prior-only, level excess)."""
    u, nominal = call.spec.uncertainty, runs.nominal
    pv, tp, s_prior = float(nominal["pv"][c]), float(call.prior[c]), call.prior_std
    p_lvl = float(nominal["p_level"][c])
    rel = {"temperature_prior": (1 - w) * s_prior / tf}
    if w > 0:
        rel["observer_noise"] = w * reading.noise / tf
        rel["observer_drift"] = w * reading.drift / tf
    rel_prior = {"temperature_prior": s_prior / tp}
    for k, d_pv in runs.level_shift.items():
        dpv = float(d_pv[c])
        # coherent: a pegging error moves the IVC level and the observer's temperature at once
        rel[k] = abs(dpv / pv - (w * reading.description[k] / tf if w > 0 else 0.0))
        rel_prior[k] = abs(dpv / pv)
    sigma = call.sigma[c]
    rel["pressure_noise"] = rel_prior["pressure_noise"] = (
        float(sigma) / math.sqrt(int(nominal["n_level"])) / p_lvl if math.isfinite(sigma) else 0.0)
    level = intake_level_excess(p_lvl, call.spec.boundary.intake_pressure, settings=call.settings)
    # the level above the intake pressure counted as a possible pegging error, through the
    # coherent pegging term when there is one (per Pa of offset)
    if level > 0:
        if "pegging" in rel and u.pegging > 0:
            rel["intake_level"] = rel["pegging"] * level * p_lvl / u.pegging
        else:
            rel["intake_level"] = level
        rel_prior["intake_level"] = level
    return rel, rel_prior, level


def _error_diagnostics(call, runs, c, reading, fusion, rel, rel_prior):
    """The error part of a cycle's diagnostics (masses [kg], temperatures [K])."""
    tf, w, birge, inflation = fusion
    nominal, nan = runs.nominal, math.nan
    pv, tp = float(nominal["pv"][c]), float(call.prior[c])
    inv = float(nominal["inv_mass"][c])
    r = call.spec.gas.r
    m = pv / (r * tf)
    rel_tot = inflation * math.sqrt(sum(v**2 for v in rel.values()))
    rel_p = math.sqrt(sum(v**2 for v in rel_prior.values()))
    m_prior = pv / (r * tp)
    desc_keys = list(runs.level_shift) + (["intake_level"] if "intake_level" in rel else [])
    used = not reading.refusal
    return dict(
        observer_temperature=reading.temperature if used else nan,
        observer_temperature_std=reading.std if used else nan,
        observer_reading_temperature=reading.temperature, observer_reading_temperature_std=reading.std,
        observer_mass=1.0 / inv if inv > 0 else nan, observer_status=reading.refusal or "used",
        observer_weight=w, birge_ratio=birge, prior_temperature=tp, prior_temperature_std=call.prior_std,
        prior_mass=m_prior, prior_standard_error=m_prior * rel_p,
        data_information_share=data_information_share(rel_tot, rel_p),
        budget={k: m * inflation * v for k, v in rel.items()},
        noise_standard_error=m * inflation * math.sqrt(rel.get("observer_noise", 0.0)**2 + rel["pressure_noise"]**2),
        description_standard_error=m * inflation * math.sqrt(sum(rel[k]**2 for k in desc_keys)),
        standard_error_total=m * rel_tot, replicates_ok=float(runs.replicates_ok[c]),
        pressure_ivc=float(nominal["p_level"][c]),
        observer_temperature_budget={"noise": reading.noise, "drift": reading.drift, **reading.description})


def _notes(call, c, reading, diag, level, rel, inflation):
    """The message of a cycle with a number."""
    p_lvl, p_im = diag["pressure_ivc"], call.spec.boundary.intake_pressure
    notes = []
    if reading.refusal:
        notes.append(f"prior-only (ideal gas at the IVC-temperature prior): {reading.refusal}")
    elif diag["data_information_share"] < call.settings.min_information_share:
        notes.append(f"prior-dominated: the observer adds little to the IVC-temperature prior (observer "
                     f"{reading.temperature:.0f} +- {reading.std:.0f} K, weight {diag['observer_weight']:.2f}; "
                     f"information share {diag['data_information_share']:.2f} < {call.settings.min_information_share})")
    if inflation > 1:
        notes.append(f"observer and prior disagree by {diag['birge_ratio']:.1f} sigmas: error inflated by that factor")
    if level > 0:
        notes.append(f"IVC pressure {p_lvl * 1e-5:.3g} bar is above the intake pressure {p_im * 1e-5:.3g} bar: "
                     f"a pegging error or a hotter charge; counted in the error "
                     f"({100 * rel['intake_level'] * inflation:.2g} %)")
    if call.filtered[c]:
        notes.append("filtered or correlated data: noise level from the residual correlation")
    return "; ".join(notes)


def _cycle_estimate(call, runs, c):
    """Cycle c's CycleEstimate: the reading fused with the prior, its error, status and message."""
    nominal, nan, th = runs.nominal, math.nan, call.theta
    win = (float(th[0]), float(th[-1]))
    lam = float(call.lam[c])
    diag = {"configuration": "robust", "lam": lam, "step_lambda": float(lam * call.step),
            "sigma": float(call.sigma[c]), "filtered": bool(call.filtered[c])}
    pv = float(nominal["pv"][c])
    if nominal["stop"][c] == FLAG_BAD_INPUT or not (math.isfinite(pv) and pv > 0):
        diag["first_bad_angle"] = float(nominal["stop_angle"][c])
        return CycleEstimate(nan, nan, "bad_input", nan, nan, win, call.method_name, diag)
    reading = _observer_reading(call, runs, c, diag)
    tp, s_prior = float(call.prior[c]), call.prior_std
    if reading.refusal:
        tf, w, birge = fuse_temperature(nan, nan, tp, s_prior)
        diag["estimate_source"] = "prior-only"
    else:
        tf, w, birge = fuse_temperature(reading.temperature, reading.std, tp, s_prior)
    inflation = birge if birge > 1 else 1.0
    m = pv / (call.spec.gas.r * tf)
    rel, rel_prior, level = _relative_errors(call, runs, c, reading, w, tf)
    diag.update(_error_diagnostics(call, runs, c, reading, (tf, w, birge, inflation), rel, rel_prior))
    se = diag["standard_error_total"]
    burn = float(nominal["burn_in_angle"][c])
    settled = burn if not reading.refusal else nan
    if math.isfinite(burn) and not reading.refusal:
        diag["settling_time"] = float((burn - th[0]) / call.omega)
    plausible, why = temperature_plausible(tf, tp, s_prior if s_prior > 0 else None, pressure_ivc=diag["pressure_ivc"],
                                           intake_pressure=call.spec.boundary.intake_pressure,
                                           settings=call.settings)
    if not plausible:
        diag["reason"] = why + (f" (the observer reads {reading.temperature:.0f} +- {reading.std:.0f} K)"
                                if w > 0 else "")
        return CycleEstimate(nan, se, "implausible_temperature", tf, settled, win, call.method_name, diag,
                             diag["reason"])
    if not (math.isfinite(se) and m > 0):
        diag["reason"] = "the standard error is not finite"
        return CycleEstimate(nan, se, "not_settled", tf, nan, win, call.method_name, diag, diag["reason"])
    return CycleEstimate(m, se, "ok", tf, settled, win, call.method_name, diag,
                         _notes(call, c, reading, diag, level, rel, inflation))


# ------------------------------------------------------------------------------ front end
def robust_estimate(theta, pressure, spec, speed_rpm, *, window, lam, T0, heat_release_rate, gain,
                    interpolation, min_settled, keep_traces, method_name="hgo",
                    settings: NumericalSettings = DEFAULT_SETTINGS):
    r"""Per-cycle mass, standard error and status of the noise-tolerant observer fused with the prior.

    See the module docstring for the rules. Called by :func:`~.estimate.hgo_estimate` with
    ``configuration="robust"`` (its checks of the window and heat-release input done).

    Parameters
    ----------
    theta : array (n,) [rad]; pressure : array (cycles, n) [Pa]
    spec : EngineSpec; speed_rpm : float [rpm]
    window : "compression", "closed" or (start, end) [rad]
    lam : float [1/s] or None, a fixed gain (None: :func:`noise_lambda` per cycle)
    T0 : float or array (cycles,) [K] or None, the IVC-temperature prior's mean, also the
        observer's start (None: :func:`~..ideal_gas.engine_prior_temperature`); its standard
        deviation is ``spec.uncertainty.temperature_ivc``
    heat_release_rate : array or None [W]
    gain : array (2,) or None, :math:`K_0`
    interpolation : {"cubic", "linear"}
    min_settled : float [rad], shortest averaging span for the observer to count
    keep_traces : bool, keep theta and the per-cycle gain in ``traces``
    settings : NumericalSettings, the observer's tunables (gain, burn-in, replicates, drift
        rule; see the module docstring) and the thresholds of the noise assessment and the
        plausibility checks

    Returns
    -------
    (list of CycleEstimate, parameters dict, traces dict or None). Diagnostics of a cycle with a
    number: ``observer_temperature`` [K] and ``observer_temperature_std`` [K] (NaN when the
    observer gave nothing, ``observer_status`` says why; ``observer_reading_temperature`` and
    ``observer_reading_temperature_std`` hold its reading either way), ``observer_mass`` [kg],
    ``observer_weight`` :math:`w`, ``birge_ratio`` :math:`S`, ``prior_temperature`` [K],
    ``prior_temperature_std`` [K], ``prior_mass`` [kg] and ``prior_standard_error`` [kg] (the
    ideal-gas value at the prior), ``data_information_share``, ``budget`` (one-sigma mass
    shifts [kg] per term), ``noise_standard_error`` [kg], ``description_standard_error`` [kg],
    ``drift`` (relative), ``drift_std``, ``lam`` [1/s], ``sigma`` [Pa].
    """
    p = as_cycles(pressure, theta.size)
    q = None if heat_release_rate is None else np.asarray(heat_release_rate, dtype=float)
    name, sl, dth = _window(theta, spec, window)
    th, pw = theta[sl], p[:, sl]
    omega = geo.angular_speed(speed_rpm)
    h = dth / omega
    t_prior = _prior_temperatures(spec, speed_rpm, T0, _ivc_level(th, pw, dth))
    # the observer starts from the prior (within its plausible range)
    T0 = np.clip(np.where(np.isfinite(t_prior), t_prior, spec.boundary.intake_temperature), T_MIN, T_MAX)
    sigma, filtered = _noise_levels(pw, settings)
    if lam is None:
        lam_c = _noise_gains(th, pw, spec, speed_rpm, sigma, T0, h, (th[-1] - th[0]) / omega, dth, gain,
                            settings)
    else:
        lam_c = np.full(p.shape[0], float(lam))

    def run(th_, p_, spec_):
        return _run(th_, p_, spec_, speed_rpm, window, lam_c, T0, q, gain, interpolation, settings)

    nominal = run(theta, p, spec)
    runs = _Runs(nominal, *_replicate_spread(run, theta, p, spec, sigma, settings.noise_replicates),
                 *_description_shifts(run, theta, p, spec, nominal))
    s_prior = float(spec.uncertainty.temperature_ivc)
    call = _Call(spec, th, omega, h, min_settled, method_name, s_prior, t_prior, sigma, filtered, lam_c, settings)
    cycles = [_cycle_estimate(call, runs, c) for c in range(p.shape[0])]
    params = {"configuration": "robust", "lam": lam_c.tolist() if lam is None else float(lam),
              "gain": default_gain().gain if gain is None else np.asarray(gain, float), "window": name,
              "window_angles": (float(th[0]), float(th[-1])), "interpolation": interpolation,
              "min_settled": min_settled, "target_scatter": settings.target_scatter,
              "burn_in_time_constants": settings.burn_in_time_constants,
              "noise_replicates": settings.noise_replicates,
              "prior_temperature_std": s_prior, "prior_temperature": t_prior.tolist()}
    return cycles, params, ({"theta": th, "lam": lam_c} if keep_traces else None)
