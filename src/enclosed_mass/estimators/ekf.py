r"""Extended Kalman filter on the physical closed-phase model, mass as a constant state.

State :math:`x = [\ln T, \ln m, \Delta p, s_h]` (temperature [K], mass [kg], pegging
offset [Pa] and the scale of the engine file's Woschni coefficient [-]; the logarithms
make the ideal-gas constraint of the pressure level linear in the state, so the
linearisation does not mistake its curvature for information); dynamics: the closed-phase
energy balance of :mod:`enclosed_mass.models.closed_model` advanced one sample by RK4 (mass,
offset and heat-transfer scale constant); measurement
:math:`p_i = m\,r(\theta_i)\,T/V_i + \Delta p + v_i`.

Compression window only. Over a window that reaches past the engine file's ignition the
filter would have to take the heat release from the mass (fuel = air / AFR): the pressure
rise of the combustion then reads as information about the mass that the file's LHV, AFR,
efficiency and burn law do not carry, and the filtered covariance was about 15x too small
(median |z| 15 on a matched plant). Such a window is refused (``ValueError`` naming
``window="compression"`` and ``method="mle"``).

Noise covariances (documented defaults):

- measurement :math:`R = \sigma^2`, :math:`\sigma` given, or per cycle the larger of the
  second-difference (:func:`noise.noise_std`) and the high-pass
  (:func:`noise.assess_noise`) estimates: a low-pass filtered trace has small
  second differences but not a small high-pass;
- process: temperature :math:`q_T` = (0.02 K)^2 per sample (integration error of the
  energy balance); mass, offset and heat-transfer scale 0 (constants);
- initial: :math:`T \sim N(\bar T_{IVC}, \sigma_T^2)` with the ideal-gas prior (15 K),
  offset :math:`N(0, \sigma_{\Delta p}^2)` (0.3 bar; ``offset_std`` None: known zero),
  heat-transfer scale :math:`s_h \sim N(1, \sigma_h^2)` (``heat_transfer_std``, default
  3; the file's declared 0.3 would pull the scale of another engine's wall heat, 3-5 on the
  bench, back into a mass bias), and the mass from the ideal gas law at the
  first samples, correlated with T and the offset through
  :math:`m = (\bar p_0 - \Delta p) V_0 / (r T)`.

The heat-transfer scale is a state because wall heat is the first structural error of a
compression model (a Hohenberg or Annand engine against Woschni, crevice flow): with it
fixed the filters read the plant's wall heat as a temperature change and were about -10 %
off at the mismatch bench's nominal point with 3.6 % standard errors (coverage 15-25 %).

Per cycle (``passes`` = 2 by default): pass 1 keeps the file's heat-transfer law (scale 1,
known) and places the offset; pass 2 frees the scale and starts the offset and scale at
pass 1's estimate (same prior widths), so the early, nonlinear part of the window is
linearised near the answer. With the smoother, pass 1 is the EKF's for the UKF too: it
only places the start of pass 2, which only starts the smoother, and the UKF's own pass 1
cost 0.1 ms per cycle at 0.1 deg; on the mismatch bench (2320 cycles) this moved the UKF's
smoothed masses by at most 7e-6 of their standard error, with no status change and the same
settled angle on 1099 of 1152 ukf cycles. The UKF's own estimate (``smooth=False``) keeps its
own pass 1: started from the EKF's, it lost 5 of 1116 numbers on the bench. A pass 2 that ends with a scale outside
:data:`HEAT_SCALE_BAND` (a wall that heats the charge: the wrong branch of the offset/heat
trade-off), or a pass 2 whose state left its range, hands pass 1's state to the smoother
instead. With the smoother one pass gives the same smoothed estimate (to 1e-3 of its
standard error, tests) but the pass-1 filter, the file's wall heat fixed, drifts through the
window, so ``settled_angle`` (the filter's) moved from -15..-63 deg to about -17 deg on the
bench's nominal traces; the EKF's second pass costs no time (the smoother then needs about one
Levenberg-Marquardt step fewer), the UKF's about 0.1 ms per cycle at 0.1 deg (0.34 ms at 2-deg
filter steps).

The window's estimate is the iterated smoother's (``smooth`` = True, :func:`smoothed_fit`:
Gauss-Newton on the window's MAP from the filtered state (in a call of several cycles, each
cycle after the first from the last ok cycle's smoothed fit, as the MLE's warm start: the
filtered state was the worse start, about 1.5 more model evaluations per cycle; the optimum
is the same to the solver's tolerance in either cycle order, tests), every sample of the window, the
MLE's compiled Levenberg-Marquardt loop with exact Jacobians, the filter's temperature and
offset priors and the heat-transfer scale free within :data:`HEAT_SCALE_BAND` as in the
MLE: its filter prior N(1, 3) only starts the filter, and in the smoother it pulled the mass
by about -0.3 % on the mismatch bench); its covariance is the noise standard error. One
filter pass alone left, on 0.1 deg data, residuals correlated over 100 samples
(``model_misfit`` on 6 of 10 bench cycles where the MLE gave 10 ok). A smoother that ends on
a bound of the band with the scale pinned by the data (std < 1) gives ``model_misfit``: a
compression ratio 4 too high was read as 30x the wall heat, -13 %, "ok". Because the
filter only starts the smoother, it runs on every n-th sample of finer data (steps of at
most the settings' ``filter_step``, 8 deg: the smoothed masses on the mismatch bench moved by at most
1.4e-5 of their standard error against 4 deg steps, as 4 deg against 2 and by 3e-5 2 deg against
1 deg); with ``smooth=False`` it runs on every sample.

As the MLE, a smoothed fit whose residuals' low-frequency level
(:func:`uncertainty.effective_sigma`) exceeds the per-sample noise by
the settings' ``reweight_ratio`` (filtered, interpolated or averaged data) is refitted with that
level, so the priors keep their share of the information; with ``smooth=False`` the filter
passes are rerun with it (measurement noise R from that level: on the bench's moving-average
and Butterworth data the EKF's own estimates gave 2 + 7 confident wrong numbers without it
and 0 + 1 with it, the UKF's 1 + 3 and 0 + 1).

Error budget (as the MLE's, :func:`uncertainty.apply_error_budget`, on the smoothed
parameters, whose standard errors go into the diagnostics as ``smoothed_<name>_std``, the
IVC temperature's also as ``temperature_ivc_std`` so that the budget takes each description
term at its largest over the IVC temperature +- its standard error): the noise standard error inflated by the residual misfit, plus in quadrature the
declared uncertainty of the engine description not in the state (compression ratio, TDC
phase, cv level, wall temperature); ``model_misfit``, ``implausible_temperature`` (so no
runaway to 1100 K is ever "ok") and the pegged ideal-gas fallback follow the same rules.
The noise-and-prior term is the larger of the fitted state's and that at the IVC
temperature one standard error lower (the budget's ``fit_prior_information``; the same rule as
the description terms: a cycle whose prior sits high reads a low mass with an error linearised
where it is smallest). Without those two steps the filters gave 5 confident wrong numbers
each on the mismatch bench (-11 to -12 %, 3.1-3.4 standard errors), with them 1 (the
cycle whose drawn IVC-temperature prior is 3.6 of its 15 K above the plant's, at the
+15 K prior-bias condition; the MLE has the same cycle at -3.2 standard errors).

The smoothed estimate's consistency test is the budget's residual test (chi-square and
correlation); with ``smooth=False`` the filtered state and covariance are the estimate
(the IVC temperature refitted by :func:`ivc_temperature`) and the test is the innovations'
(:func:`innovation_consistency`: mean square within the settings' ``misfit_chi2``, correlation time
within that of the noise, else ``model_misfit``). The innovation figures are in the
diagnostics either way.

References
----------
Bell, B. M., "The iterated Kalman smoother as a Gauss-Newton method", SIAM J. Optim. 4(3), 1994.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .._ufunc import kernel_array
from ..models.closed_model import ClosedModel, ModelParameters, closed_model
from ..models.description import EngineSpec
from . import kalman_kernels
from .base import CycleEstimate, EstimateResult, KalmanDiagnostics, as_cycles, resolve_window, uniform_step, window_indices
from .hgo import settled_start_index
from .ideal_gas import engine_prior_temperature
from .kalman_kernels import I_HEAT, I_M, I_OFFSET, I_T, NX, FilterModel, FilterPriors, FilterTrace
from .mle import fitted_model
from .mle_solver import solve_from
from .options import EstimateOptions, resolve_options
from .pipeline import (UNKNOWNS, bad_samples, cycle_sigmas, failed, heat_scale_message, heat_scale_pinned, on_bound,
                       prior_only_reference, reweighted_sigma, run_cycles, warm_start)
from .settings import DEFAULT_SETTINGS, NumericalSettings
from .setup import FitSetup, checked_setup
from .noise import assess_noise
from .uncertainty import apply_error_budget, description_models

__all__ = ["ekf_estimate", "kalman_setup", "setup_key", "build_models", "run_filter", "filter_model", "filter_priors", "ivc_temperature", "smoothed_fit",
           "innovation_consistency",
           "CLOSED_WINDOW_REFUSAL"]

#: Why the filters refuse a window past ignition (the message of the ValueError)
CLOSED_WINDOW_REFUSAL = (
    "the Kalman filters serve the compression window only: past ignition they would take the heat release "
    "from the mass state (fuel = air / AFR), so the combustion's pressure rise reads as mass information the "
    "engine file's LHV, AFR and burn law do not carry, and their standard error was about 15x too small; use "
    "--window compression (window='compression') with ekf/ukf, or --method mle (it fits the heat release)")

#: [-] physical band of the heat-transfer scale (the MLE's box); the smoother ending on
#: either bound gives ``model_misfit``
HEAT_SCALE_BAND = (UNKNOWNS["heat_transfer_scale"].lower, UNKNOWNS["heat_transfer_scale"].upper)


def kalman_setup(theta, spec: EngineSpec, speed_rpm: float, window, *, gas=None, residual_fraction=0.05):
    """Model and window indices shared by the EKF and the UKF.

    Returns
    -------
    (window name, i0, i1, ClosedModel on theta[i0:i1+1], kernel constants k)

    Raises
    ------
    ValueError
        A window that ends after the engine file's ignition (:data:`CLOSED_WINDOW_REFUSAL`).
    """
    theta = np.asarray(theta, dtype=float)
    dth = uniform_step(theta)
    name, a, b = resolve_window(spec, window)
    if name == "closed" or b > spec.combustion.ignition + 1e-9:
        raise ValueError(f"window {name!r} ends at {math.degrees(b):.4g} deg, after the ignition at "
                         f"{math.degrees(spec.combustion.ignition):.4g} deg: " + CLOSED_WINDOW_REFUSAL)
    i0, i1 = window_indices(theta, a, b, dth)
    model = closed_model(spec, speed_rpm, theta[i0:i1 + 1], gas=gas, residual_fraction=residual_fraction)
    k = model.kernel_arguments(ModelParameters(mass=math.nan, temperature_ivc=math.nan))[-3]
    return name, i0, i1, model, k


#: the compiled passes' ``kind`` code of each filter
_KIND = {"ekf": kalman_kernels.EKF, "ukf": kalman_kernels.UKF}


def run_filter(kind, seg, model: ClosedModel, k, *, t_prior, t_std, sigma, offset_std, heat_std, q_temperature,
               offset_start=0.0, heat_start=1.0):
    """One cycle through the EKF or UKF kernel.

    Parameters
    ----------
    kind : "ekf" or "ukf"
    seg : array (n,) [Pa], the window's samples
    model : ClosedModel on the window; k : its kernel constants (not written)
    t_prior, t_std : float [K], IVC-temperature prior
    sigma : float [Pa], measurement noise
    offset_std : float [Pa] or None, offset prior (None or 0: known zero)
    heat_std : float [-], prior std of the heat-transfer scale (mean 1; 0: known)
    q_temperature : float [K], temperature process noise per sample
    offset_start : float [Pa], heat_start : float [-]
        Initial offset and heat-transfer scale (prior means of the first pass; a later pass
        starts from the previous one's estimate to relinearise, with the same prior widths)

    Returns
    -------
    (status code, states (n, 4), std devs (n, 4), normalised innovations (n,))
        states as [T (K), m (kg), offset (Pa), heat-transfer scale (-)]: the kernels run in
        (ln T, ln m, offset, s_h) and the delta method converts back.
    """
    seg = kernel_array(seg)
    out = _trace(seg.size)
    code = kalman_kernels.filter_pass(_KIND[kind], seg, filter_model(model, k),
                                      filter_priors(t_prior, t_std, sigma, offset_std, heat_std, q_temperature),
                                      float(offset_start), float(heat_start), out)
    return code, out.x, out.sd, out.e


def filter_model(model: ClosedModel, k) -> FilterModel:
    """The compiled passes' model (:data:`kalman_kernels.FilterModel`) of ``model`` with the
    kernel constants ``k``."""
    theta, *geom, _, gf, gb = model.kernel_arguments(ModelParameters(math.nan, math.nan))
    return FilterModel(theta, *geom, k, gf, gb, float(model.volume_ivc), float(model.r_ivc))


def filter_priors(t_prior, t_std, sigma, offset_std, heat_std, q_temperature) -> FilterPriors:
    """The compiled passes' priors (:data:`kalman_kernels.FilterPriors`; None or 0: a known state)."""
    return FilterPriors(float(t_prior), float(t_std), float(sigma), float(offset_std or 0.0), float(heat_std or 0.0),
                        float(q_temperature))


def _trace(n: int) -> FilterTrace:
    return FilterTrace(np.empty((n, NX)), np.empty((n, NX)), np.empty(n))


def ivc_temperature(model: ClosedModel, pressure, fit: ModelParameters, sigma: float, prior_temperature: float,
                    prior_temperature_std: float, iterations: int = 4) -> float:
    r"""IVC temperature [K] that best fits ``pressure`` at the other parameters of ``fit``.

    Gauss-Newton on

    .. math:: \sum_i \left(\frac{p_i - p(\theta_i; T)}{\sigma}\right)^2
              + \left(\frac{T - \bar T}{\sigma_T}\right)^2

    The filter ends with the state at the window end; the error budget's residuals and
    plausibility need the state at its start, and the ideal gas law at the first samples
    alone would carry their noise (a few per cent at IVC pressures) into it.

    Parameters
    ----------
    model : ClosedModel; pressure : array [Pa] on ``model.theta``; fit : ModelParameters
    sigma : float [Pa]; prior_temperature, prior_temperature_std : float [K]

    Returns
    -------
    float [K] (NaN if the model fails)
    """
    p = np.asarray(pressure, dtype=float)
    t = float(fit.temperature_ivc)
    for _ in range(iterations):
        base = model.pressure(dataclasses.replace(fit, temperature_ivc=t))
        dt = 1e-4 * t
        up = model.pressure(dataclasses.replace(fit, temperature_ivc=t + dt))
        g = (up - base) / dt
        if not (np.all(np.isfinite(base)) and np.all(np.isfinite(g))):
            return math.nan
        num = float(g @ (p - base)) / sigma**2 - (t - prior_temperature) / prior_temperature_std**2
        den = float(g @ g) / sigma**2 + 1.0 / prior_temperature_std**2
        step = num / den
        t += step
        if abs(step) < 1e-3:
            break
    return t


def smoothed_fit(model: ClosedModel, pressure, fit: ModelParameters, names, sigma: float, prior_mean, prior_std,
                 iterations: int = 200):
    r"""The iterated smoother's pass of a filtered cycle: Gauss-Newton on the window's MAP.

    .. math:: \min_\beta \sum_i \left(\frac{p_i - p(\theta_i;\beta)}{\sigma}\right)^2
              + \sum_j \left(\frac{\beta_j - \bar\beta_j}{\sigma_j}\right)^2

    started from the filtered state (or, in :func:`ekf_estimate` and :func:`ukf_estimate`, the
    last ok cycle's smoothed fit), with the filter's own priors, in the box of
    :data:`pipeline.UNKNOWNS` (the heat-transfer scale in :data:`HEAT_SCALE_BAND`). For a constant state
    the fixed-interval smoother of the linearised system ends where the filter ends; the
    filter's linearisation, though, was made along its own early, uncertain trajectory, and
    on oversampled data (0.1 deg) its end state left residuals correlated over 100 samples
    (``model_misfit`` on 6 of 10 bench cycles where the MLE gave 10 ok). Iterating the
    smoother is Gauss-Newton on the batch problem (Bell 1994), so its covariance
    :math:`(J^T J/\sigma^2 + \mathrm{diag}(\sigma_j^{-2}))^{-1}` is the consistent one.

    The iterations are the MLE's compiled Levenberg-Marquardt loop
    (:func:`.mle_solver.solve_least_squares`, exact Jacobians from the forward sensitivity
    equations, Gaussian priors as extra residual rows, active-set box bounds); ``model``
    may be built with a coarser RK4 step than the filter's (``integration_step``, dense
    output at every sample), which the estimators do.

    Parameters
    ----------
    model : ClosedModel; pressure : array [Pa] on ``model.theta``
    fit : ModelParameters, the start (filtered state, or a previous cycle's fit)
    names : sequence of str, the state's parameters (first: mass, then temperature_ivc)
    sigma : float [Pa]
    prior_mean, prior_std : sequence per name [SI]; a std of None or 0: no prior
    iterations : int, model evaluations at most

    Returns
    -------
    (ModelParameters, covariance (k, k) [SI] or None, converged: bool)

    References
    ----------
    Bell, B. M., "The iterated Kalman smoother as a Gauss-Newton method", SIAM J. Optim. 4(3), 1994.
    """
    fit, cov, res = _smooth(model, pressure, fit, names, sigma, prior_mean, prior_std, iterations)
    return fit, cov, res is not None and res.status > 0


def _smooth(model, pressure, start, names, sigma, prior_mean, prior_std, max_nfev=200):
    """:func:`smoothed_fit` with the solver's result (None if the start is not finite)."""
    names = tuple(names)
    p = kernel_array(pressure)
    x0 = start.vector(names)
    if not (math.isfinite(float(x0.sum())) and math.isfinite(float(p.sum()))):  # a sum: any NaN or inf
        return start, None, None
    priors = [(n, m, sd) for n, m, sd in zip(names, prior_mean, prior_std) if sd]
    res, scale = solve_from(model, p, start, names, sigma, priors=priors, max_nfev=max_nfev)
    if res.status <= 0 or not math.isfinite(float(res.information().sum())):  # a sum: any NaN or inf
        return start, None, res
    return start.with_vector(names, res.x * scale), res.covariance(scale), res


def innovation_consistency(innovations, noise_correlation_time: float,
                           settings: NumericalSettings = DEFAULT_SETTINGS) -> tuple[float, float, bool]:
    r"""Consistency of a filter's normalised innovations :math:`e_i` over the window.

    A filter whose covariance describes the data has :math:`\overline{e^2} \approx 1` and
    white :math:`e`. Inconsistent: :math:`\overline{e^2}` > ``settings.misfit_chi2``, or a
    correlation time (:func:`noise.correlation_time`) beyond ``settings.misfit_tau_ratio``
    times the noise's plus ``settings.misfit_tau_margin`` (the thresholds of the MLE's
    residual test).

    Parameters
    ----------
    innovations : array (n,) [-]
    noise_correlation_time : float [samples], of the data's high-pass
    settings : NumericalSettings

    Returns
    -------
    (mean square [-], correlation time [samples], inconsistent)
    """
    n, nis, tau = kalman_kernels.innovation_statistics(kernel_array(np.ravel(innovations)))
    if n == 0:
        return math.nan, math.nan, True
    tau_n = noise_correlation_time if math.isfinite(noise_correlation_time) else 1.0
    s = settings
    return nis, tau, bool(nis > s.misfit_chi2 or tau > s.misfit_tau_ratio * tau_n + s.misfit_tau_margin)


def setup_key(theta, spec: EngineSpec, speed_rpm: float, o: EstimateOptions) -> tuple:
    """What the filters' models of a call depend on (:func:`build_models`): the engine, speed,
    grid, window, gas, residual fraction, whether the smoother follows the filter (the filter's
    coarser grid) and the settings."""
    return ("kalman", spec, float(speed_rpm), theta.tobytes(), o.window, o.gas, o.residual_fraction,
            bool(o.extra.smooth), o.settings)


def build_models(key: tuple) -> tuple:
    """(window name, i0, i1, filter stride, filter model, kernel constants, smoother model,
    description models) of a :func:`setup_key`. Smoothed, the filter steps every ``stride``-th
    sample of the window (the largest stride whose step is <= the settings' ``filter_step``), else
    every sample; the smoother and the error budget use every sample with the MLE's motored model
    (:func:`mle.fitted_model`: RK4 nodes every ``motored_integration_step``, dense output at every
    sample)."""
    _, spec, speed_rpm, grid, window, gas, rf, smooth, settings = key
    theta = np.frombuffer(grid, dtype=float).copy()  # writable, as the kernels were compiled for
    filter_step = settings.filter_step if smooth else 0.0
    name, i0, i1, full, k = kalman_setup(theta, spec, speed_rpm, window, gas=gas, residual_fraction=rf)
    dth = float(full.theta[1] - full.theta[0])
    stride = max(1, int(math.floor(filter_step / dth * (1 + 1e-9)))) if filter_step > 0 else 1
    model = full
    if stride > 1 and (i1 - i0) // stride >= 8:
        model = closed_model(spec, speed_rpm, full.theta[::stride], gas=gas, residual_fraction=rf)
        k = model.kernel_arguments(ModelParameters(mass=math.nan, temperature_ivc=math.nan))[-3]
    else:
        stride = 1
    # the compression window is motored: the smoother's model and the budget's perturbed ones at
    # the MLE's motored steps (the budget checks its models against the fit's at every cycle)
    fit_model = fitted_model(spec, speed_rpm, full.theta, gas=gas, residual_fraction=rf, motored=True,
                             integration_step=settings.integration_step, settings=settings)
    description = description_models(spec, speed_rpm, fit_model.theta, fit_model,
                                     integration_step=settings.budget_integration_step, settings=settings)
    return name, i0, i1, stride, model, k, fit_model, description


def _in_band(heat_transfer_scale) -> bool:
    return bool(HEAT_SCALE_BAND[0] <= heat_transfer_scale <= HEAT_SCALE_BAND[1])


def _filter_passes(kind, seg, fm: FilterModel, priors: FilterPriors, passes, *, ekf_start=False):
    """The filter passes of one cycle (:func:`kalman_kernels.filter_passes`: pass 1 with the
    file's heat-transfer law places the offset; later passes free the scale and relinearise
    from the previous estimate, same prior widths): (code, states, std devs, innovations,
    pass 1's (states, std devs, innovations) or None). ``ekf_start``: pass 1 by the EKF
    whatever ``kind`` (when later passes follow)."""
    out, first = _trace(seg.size), _trace(seg.size)
    code, done = kalman_kernels.filter_passes(_KIND[kind], _KIND["ekf"] if ekf_start else _KIND[kind], int(passes),
                                              seg, fm, priors, out, first)
    return code, out.x, out.sd, out.e, tuple(first) if done else None


def _filtered_residuals(model, seg, end, sigma, t_prior, t_std):
    """(the IVC temperature [K] refitted at a filtered end state (:func:`ivc_temperature`), the
    residuals [Pa] there or None where the model fails)."""
    fit = ModelParameters(mass=float(end[I_M]), temperature_ivc=t_prior, offset=float(end[I_OFFSET]),
                          heat_transfer_scale=float(end[I_HEAT]))
    t = ivc_temperature(model, seg, fit, sigma, t_prior, t_std)
    if not math.isfinite(t):
        return t, None
    resid = seg - model.pressure(dataclasses.replace(fit, temperature_ivc=t))
    return t, (resid if np.all(np.isfinite(resid)) else None)


@dataclasses.dataclass(frozen=True)
class _Setup:
    """What every cycle of one call shares: the window, its models, the state and its priors."""

    kind: str  # "ekf" or "ukf"
    name: str  # the window's name
    i0: int
    i1: int
    window: tuple  # [rad]
    stride: int  # the filter steps every stride-th sample
    model: ClosedModel  # the filter's, on its grid
    filter_model: FilterModel  # the same for the compiled passes
    fit_model: ClosedModel  # the smoother's and the budget's, every sample
    description: object  # the budget's description models
    names: tuple  # the smoother's unknowns
    prior_mean: tuple  # per name [SI], None: no prior
    prior_sd: tuple
    fit_prior: np.ndarray  # the priors' information per name [1/SI^2]
    t_prior: float  # [K]
    t_std: float  # [K]
    offset_std: float | None  # [Pa]
    heat_std: float  # [-]
    q_temperature: float  # [K]
    passes: int
    smooth: bool


def _setup(kind, theta, spec: EngineSpec, speed_rpm: float, o: EstimateOptions, setup: FitSetup | None) -> _Setup:
    """The window, the models (the caller's set-up, or the cached one) and the priors of a call."""
    rf = o.residual_fraction
    offset_std = o.extra.offset_std
    heat_std = o.extra.heat_transfer_std if o.extra.heat_transfer_std is not None else (
        spec.uncertainty.heat_transfer_scale)
    # smoothed: the filter only starts the smoother, on a grid of at most settings.filter_step
    name, i0, i1, stride, model, k, fit_model, description = checked_setup(
        kind, setup, setup_key(theta, spec, speed_rpm, o), build_models).models
    t_prior = o.prior_temperature if o.prior_temperature is not None else engine_prior_temperature(spec, rf)
    t_std = o.prior_temperature_std
    names = ("mass", "temperature_ivc") + (("offset",) if offset_std else ()) + (
        ("heat_transfer_scale",) if heat_std else ())
    # the smoother's priors are the filter's for the temperature and the offset; the mass has
    # none and the heat-transfer scale only its band (as the MLE's): its filter prior N(1, 3)
    # is there to start the filter, and in the smoother it pulled the mass by about -0.3 % on
    # the mismatch bench, whose plant has 2-5x the file's Woschni heat
    priors = {"mass": (None, None), "temperature_ivc": (t_prior, t_std), "offset": (0.0, offset_std),
              "heat_transfer_scale": (1.0, None)}
    prior_mean = tuple(priors[n][0] for n in names)
    prior_sd = tuple(priors[n][1] for n in names)
    fit_prior = np.array([sd**-2 if sd else 0.0 for sd in prior_sd])
    return _Setup(kind, name, i0, i1, (float(theta[i0]), float(theta[i1])), stride, model, filter_model(model, k),
                  fit_model, description, names, prior_mean, prior_sd, fit_prior,
                  t_prior, t_std, offset_std, heat_std, o.extra.q_temperature, o.extra.passes, o.extra.smooth)


def _passes(w: _Setup, seg_f, sigma, *, ekf_start=False):
    """:func:`_filter_passes` of one cycle with the call's priors at the noise ``sigma`` [Pa]."""
    priors = filter_priors(w.t_prior, w.t_std, sigma, w.offset_std, w.heat_std, w.q_temperature)
    return _filter_passes(w.kind, seg_f, w.filter_model, priors, w.passes, ekf_start=ekf_start)


def _filter(w: _Setup, o: EstimateOptions, seg, seg_f, sigma):
    """The filter passes of one cycle, rerun at the residuals' low-frequency noise level when the
    filter's own estimate is the answer (``smooth=False``; :func:`pipeline.reweighted_sigma`):
    (code, states, std devs, innovations, pass 1's or None, sigma [Pa], the IVC temperature [K]
    of the returned end state at that sigma when it was refitted here, else None)."""
    code, xs, sd, innov, first = _passes(w, seg_f, sigma, ekf_start=w.smooth)
    t_ivc = None
    if not w.smooth and o.sigma is None and code == 0 and _in_band(xs[-1, I_HEAT]):
        # filtered, interpolated or averaged data: as the MLE and the smoother refit
        t_ivc, resid = _filtered_residuals(w.fit_model, seg, xs[-1], sigma, w.t_prior, w.t_std)
        s_eff = reweighted_sigma(resid, len(w.names), sigma, o.settings) if resid is not None else None
        if s_eff is not None:
            again = _passes(w, seg_f, s_eff)
            if again[0] == 0 and _in_band(again[1][-1, I_HEAT]):
                return (*again, s_eff, None)
    return code, xs, sd, innov, first, sigma, t_ivc


def _rescued(w: _Setup, o: EstimateOptions, seg, seg_f, sigma, diverged):
    """A diverged filter run again at an inflated measurement noise.

    The filter only starts the smoother (which refits at the residuals' own level), so a
    measurement noise far below the model's error -- a mean cycle, whose noise the averaging
    removed -- must not end the cycle: the noise is raised by
    ``settings.filter_rescue_inflation`` up to ``settings.filter_rescue_tries`` times, as an
    innovation-based adaptive filter raises its R when the innovations exceed it (Mehra 1970).
    Returns the first run (:func:`_filter`'s tuple) that does not diverge, or ``diverged``."""
    st = o.settings
    for k in range(1, st.filter_rescue_tries + 1):
        again = _filter(w, o, seg, seg_f, sigma * st.filter_rescue_inflation ** k)
        if again[0] == 0:
            return again
    return diverged


def _divergence_message(w: _Setup, xs, n: int) -> str:
    """Where the filter's state left its range (``n`` filter samples)."""
    last = int(np.sum(np.isfinite(xs[:, I_M])))
    msg = (f"filter state left {kalman_kernels.T_MIN:g}..{kalman_kernels.T_MAX:g} K, or its heat-transfer "
           f"scale left -{kalman_kernels.HEAT_SCALE_MAX:g}..{kalman_kernels.HEAT_SCALE_MAX:g}, at "
           f"{math.degrees(w.model.theta[min(last, n - 1)]):.4g} deg")
    if last > 0:
        msg += f" (last valid: {xs[last - 1, I_T]:.0f} K, scale {xs[last - 1, I_HEAT]:.3g})"
    return msg


def _smoother_start_temperature(w: _Setup, seg, fit: ModelParameters) -> float:
    """The IVC temperature [K] of the filtered mass and offset at the first samples' level (the
    smoother refits it with every sample); the prior outside the box."""
    t_ivc = (float(seg[:5].sum()) / 5 - fit.offset) * w.fit_model.volume_ivc / (w.fit_model.r_ivc * fit.mass)
    box = UNKNOWNS["temperature_ivc"]
    return t_ivc if box.lower < t_ivc < box.upper else w.t_prior


def _smoothed(w: _Setup, o: EstimateOptions, seg, fit: ModelParameters, warm, sigma, diag: KalmanDiagnostics):
    """The iterated smoother of one cycle from the filtered state (or the last ok cycle's fit),
    refitted at the residuals' low-frequency level when that exceeds ``sigma`` [Pa]: (fit,
    mass std [kg], solver result, nuisance unknowns on their bound, sigma [Pa], diagnostics),
    or a CycleEstimate without a number."""
    names = w.names
    start = fit if warm is None else warm_start(w.fit_model, seg, warm, names, fit)
    fit, cov, res = _smooth(w.fit_model, seg, start, names, sigma, w.prior_mean, w.prior_sd)
    if cov is not None and o.sigma is None:
        # filtered, interpolated or averaged data (or structured residuals): as the MLE
        s_eff = reweighted_sigma(seg - res.model_pressure, len(names), sigma, o.settings)
        if s_eff is not None:
            refit, recov, reres = _smooth(w.fit_model, seg, fit, names, s_eff, w.prior_mean, w.prior_sd)
            if recov is not None:
                fit, cov, res, sigma = refit, recov, reres, s_eff
                diag = dataclasses.replace(diag, sigma=sigma)
    if cov is None or not (fit.mass > 0 and cov[0, 0] > 0):
        return failed("diverged", w.window, w.kind, "the smoother's Gauss-Newton iterations did not converge from "
                      "the filtered state", diag)
    values = [float(getattr(fit, n)) for n in names]
    # a nuisance parameter on its box bound is named in the message (as the MLE's)
    on = tuple((n, UNKNOWNS[n].lower, UNKNOWNS[n].upper) for n, v in zip(names, values)
               if n in ("offset", "heat_transfer_scale") and on_bound(n, v))
    sds = [math.sqrt(max(float(cov[i, i]), 0.0)) for i in range(len(names))]
    diag.extras.update({"smoothed_" + n: v for n, v in zip(names, values)})
    diag.extras.update({f"smoothed_{n}_std": float(v) for n, v in zip(names, sds)})
    # the budget takes each description term at its largest over the IVC temperature
    # +- its standard error (the MLE's key; the filter's own stds keep theirs)
    diag.extras["temperature_ivc_std"] = float(sds[1])
    h = fit.heat_transfer_scale
    h_std = float(sds[names.index("heat_transfer_scale")]) if w.heat_std else math.inf
    diag.extras["smoothed_heat_transfer_scale_std"] = h_std
    if heat_scale_pinned(h, h_std, upper_only=False, settings=o.settings):
        return failed("model_misfit", w.window, w.kind, heat_scale_message(h, h_std), diag)
    return fit, math.sqrt(cov[0, 0]), res, on, sigma, diag


def _estimate_cycle(w: _Setup, o: EstimateOptions, spec, speed_rpm, seg, warm, noise, white_sigma, fallback, masses):
    """One cycle: filter, smoother, error budget, consistency: (CycleEstimate, smoothed fit or None);
    the filter's mass trace goes into ``masses`` (its row of the traces)."""
    kind, win = w.kind, w.window
    if not (white_sigma > 0):
        return failed("bad_input", win, kind, "no pressure noise in the window (constant or quantised trace?)"), None
    seg_f = np.ascontiguousarray(seg[::w.stride])
    code, xs, sd, innov, first, s, t_filtered = _filter(w, o, seg, seg_f, white_sigma)
    if code != 0 and w.smooth and o.sigma is None:
        code, xs, sd, innov, first, s, t_filtered = _rescued(w, o, seg, seg_f, white_sigma,
                                                             (code, xs, sd, innov, first, s, t_filtered))
    if code != 0 and first is not None and w.smooth:
        # the free heat-transfer scale ran away in a later pass: smooth from pass 1
        code, (xs, sd, innov) = 0, first
    elif code == 0 and not _in_band(xs[-1, I_HEAT]):
        # a wall that heats the charge during compression: the filter took the wrong
        # branch of the (offset, heat) trade-off; the smoother restarts from the file's law
        if not w.smooth:
            masses[:] = xs[:, I_M]
            return failed("diverged", win, kind, f"filtered heat-transfer scale {xs[-1, I_HEAT]:.3g} outside "
                          f"{HEAT_SCALE_BAND[0]:g}..{HEAT_SCALE_BAND[1]:g}"), None
        xs, sd, innov = first
    masses[:] = xs[:, I_M]
    if code != 0:
        return failed("diverged", win, kind, _divergence_message(w, xs, seg_f.size)), None
    end = xs[-1]
    fit = ModelParameters(mass=float(end[I_M]), temperature_ivc=w.t_prior, offset=float(end[I_OFFSET]),
                          heat_transfer_scale=float(end[I_HEAT]))
    if w.smooth:
        t_ivc = _smoother_start_temperature(w, seg, fit)
    else:  # refitted already by _filter where it tested the residuals' level
        t_ivc = t_filtered if t_filtered is not None else ivc_temperature(w.fit_model, seg, fit, s, w.t_prior,
                                                                           w.t_std)
    # the innovations' noise correlation time on the filter's grid
    nis, tau_e, inconsistent = innovation_consistency(innov, max(1.0, noise.correlation_time / w.stride), o.settings)
    diag = KalmanDiagnostics(
        sigma=s, temperature_end=float(end[I_T]), temperature_end_std=float(sd[-1, I_T]),
        offset=float(end[I_OFFSET]) if w.offset_std else math.nan,
        offset_std=float(sd[-1, I_OFFSET]) if w.offset_std else math.nan,
        extras={"heat_transfer_scale": float(end[I_HEAT]), "heat_transfer_scale_std": float(sd[-1, I_HEAT]),
                "innovation_mean_square": nis, "innovation_correlation_time": tau_e,
                "standard_error_filter": float(sd[-1, I_M])})
    if not math.isfinite(t_ivc):
        return failed("diverged", win, kind, "the model fails at the filtered state (IVC temperature)", diag), None
    fit = dataclasses.replace(fit, temperature_ivc=t_ivc)
    se_mass = float(sd[-1, I_M])
    res, on = None, ()
    if w.smooth:
        smoothed = _smoothed(w, o, seg, fit, warm, s, diag)
        if isinstance(smoothed, CycleEstimate):
            return smoothed, None
        fit, se_mass, res, on, s, diag = smoothed
    else:
        # the filtered state: its IVC temperature uncertain as the filtered end temperature
        diag.extras["temperature_ivc_std"] = float(sd[-1, I_T] / end[I_T] * t_ivc)
    est = apply_error_budget(
        spec=spec, speed_rpm=speed_rpm, theta=w.fit_model.theta, pressure=seg, model=w.fit_model,
        fit=fit, names=w.names, sigma=s,
        mass_standard_error=se_mass, diagnostics=diag, window=win, method=kind,
        prior_temperature=w.t_prior, prior_temperature_std=w.t_std, prior_mass_std=None, noise_pressure=seg,
        fallback=fallback, jacobian=res.model_jacobian if res is not None else None, description=w.description,
        nuisance_at_bound=on, model_pressure=res.model_pressure if res is not None else None, noise=noise,
        parameter_jacobian=res.parameter_jacobian if res is not None else None,
        fit_prior_information=w.fit_prior if w.smooth else None, white_sigma=white_sigma, optimum=w.smooth,
        settings=o.settings)
    # the smoothed estimate is tested by its residuals (chi2 and correlation, in the
    # budget); the filter's own estimate by its innovations
    if est.ok and inconsistent and not w.smooth:
        est = failed("model_misfit", win, kind, f"the filter's innovations are inconsistent with its covariance: "
                     f"mean square {nis:.3g} (consistent: 1), correlation time {tau_e:.3g} samples", est.diagnostics)
    elif est.ok and est.diagnostics.extras.get("estimate_source") == kind:
        j = settled_start_index(xs[:, I_M])
        est = dataclasses.replace(est, settled_angle=float(w.model.theta[j]))
    return est, (fit if w.smooth else None)


def _estimate(kind, theta, pressure_2d, spec, speed_rpm, o: EstimateOptions, setup: FitSetup | None = None
              ) -> EstimateResult:
    theta = np.asarray(theta, dtype=float)
    p = as_cycles(pressure_2d, theta.size)
    w = _setup(kind, theta, spec, speed_rpm, o, setup)
    segments = kernel_array(p[:, w.i0:w.i1 + 1])
    bad, bad_cycles = bad_samples(segments)
    # each cycle's noise first: the prior-only reference uses it too
    noises = [None if bad_cycles[c] else assess_noise(segments[c], o.settings) for c in range(p.shape[0])]
    sigmas = cycle_sigmas(segments, bad_cycles, o.sigma, o.sensor_floor, assessed=noises)
    fallback = prior_only_reference(theta, p, spec, prior_temperature=w.t_prior, prior_temperature_std=w.t_std,
                                    residual_fraction=o.residual_fraction, gas=o.gas, noise=sigmas,
                                    settings=o.settings)
    masses = np.full((p.shape[0], w.model.theta.size), math.nan)

    def estimate_cycle(c, seg, warm):
        return _estimate_cycle(w, o, spec, speed_rpm, seg, warm, noises[c], float(sigmas[c]),
                               fallback[c] if fallback is not None else None, masses[c])

    cycles = run_cycles(segments, bad, w.fit_model.theta, w.window, kind, estimate_cycle)
    traces = {"theta": w.model.theta, "mass": masses} if o.keep_traces else None
    return EstimateResult(tuple(cycles), kind,
                          {"window": w.name, "gas": w.model.gas, "prior_temperature": w.t_prior,
                           "prior_temperature_std": w.t_std, "offset_std": w.offset_std,
                           "heat_transfer_scale_std": w.heat_std, "q_temperature": w.q_temperature,
                           "unknowns": w.names, "residual_fraction": o.residual_fraction, "options": o}, traces)


def ekf_estimate(theta, pressure_2d, spec: EngineSpec, speed_rpm: float, options: EstimateOptions | None = None, *,
                 setup: FitSetup | None = None, **fields) -> EstimateResult:
    """Per-cycle trapped mass with an extended Kalman filter (compression window).

    Parameters
    ----------
    theta : array (n,) [rad], uniform, firing TDC at 0
    pressure_2d : array (cycles, n) [Pa]
    spec : EngineSpec (its ``uncertainty.heat_transfer_scale`` is the prior of the
        heat-transfer state; the rest of the table enters the error budget)
    speed_rpm : float [rpm]
    options : EstimateOptions or None
        Common options: window (``"compression"`` or a (start, end) [rad] that ends at
        or before ignition; anything past ignition raises), ``gas``, ``sigma`` [Pa]
        (measurement noise, estimated per cycle if None), ``prior_temperature`` [K]
        (default the ideal-gas IVC temperature), ``prior_temperature_std`` [K] (the initial
        temperature std, default 15; None is an error: the filter cannot start without
        it), ``residual_fraction`` [-], ``keep_traces`` (keep the per-sample mass
        of the filter, on its grid: ``traces["theta"]``, every sample or, smoothed, steps of
        at most the settings' ``filter_step``);
        :class:`KalmanOptions` in ``extra``: ``offset_std`` [Pa] (None or 0 keeps the
        offset known zero), ``q_temperature`` [K] (process noise of the temperature per
        sample), ``heat_transfer_std`` [-] (prior std of the heat-transfer scale state,
        default 3; None: the file's declared one; the smoother keeps the scale free within
        :data:`HEAT_SCALE_BAND`), ``passes`` (default 2) and ``smooth``
        (default True: the iterated smoother's estimate and covariance).
    setup : FitSetup or None
        The models, built once for many calls of one engine, speed, grid and options
        (:func:`.setup.fit_setup`); None: built, or reused, by :func:`.setup.cached_setup`.
    **fields : any field of those two, overriding ``options`` (see :func:`resolve_options`)

    Returns
    -------
    EstimateResult (method ``"ekf"``); a cycle's diagnostics are a
    :class:`KalmanDiagnostics` whose ``extras`` hold the filtered heat-transfer scale and
    its std, the innovations' mean square and correlation time, the filter's own mass std
    (``standard_error_filter``), with the smoother each smoothed parameter and its standard
    error (``smoothed_<name>``, ``smoothed_<name>_std`` [SI]; ``temperature_ivc_std`` [K])
    and the error budget of :func:`uncertainty.apply_error_budget`.

    Raises
    ------
    ValueError
        A window past ignition (:data:`CLOSED_WINDOW_REFUSAL`), or a ``setup`` built for other
        arguments (:func:`.setup.checked_setup`).
    """
    return _estimate("ekf", theta, pressure_2d, spec, speed_rpm, resolve_options("ekf", options, fields), setup)
