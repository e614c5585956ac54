r"""Batch maximum-likelihood estimate of the trapped mass (nonlinear least squares).

Per cycle, the closed-phase model of :mod:`enclosed_mass.models.closed_model` is fitted to the
measured pressure over the window,

.. math::

    \hat\beta = \arg\min_\beta \sum_i \left(\frac{p_i - p(\theta_i;\beta)}{\sigma}\right)^2
        + \left(\frac{T_{IVC} - \bar T_{IVC}}{\sigma_T}\right)^2,

with :math:`\beta` = (mass, IVC temperature, nuisance unknowns of the information set:
pegging offset, heat-transfer scale, cv level and, over the closed window, the Wiebe heat
release, start, duration and exponent). With white Gaussian noise this is the maximum
likelihood (maximum a posteriori with the prior) estimate; its covariance is taken from
the Fisher information at the optimum,
:math:`\mathrm{Cov} \approx (J^T J)^{-1}` of the whitened residuals (prior included), so
the standard error states what the data and the prior can support: without the prior a
compression-only fit with unknown offset and heat transfer has a huge standard error,
and says so.

:math:`\sigma` is given or estimated per cycle from the data (:func:`noise.noise_std`);
the prior :math:`\bar T_{IVC}` defaults to the ideal-gas assumption
(:func:`ideal_gas.ideal_gas_temperature`) with :math:`\sigma_T` = 15 K.

After the fit, :func:`uncertainty.apply_error_budget` completes the standard error with the
engine file's declared ``[uncertainty]`` (propagated), inflates it when the residuals are
larger or more correlated than the noise, counts an IVC pressure above the intake pressure
as a possible pegging error, gives ``model_misfit`` or ``implausible_temperature`` instead
of a number the data do not support, and says when the estimate is prior-dominated (see
that module).

Cost (``benchmarks/bench_mle.py``): the model and the budget's perturbed models are built
once per engine, speed, window grid and settings (a :class:`.setup.FitSetup`, passed as
``setup=`` or kept in :func:`.setup.cached_setup`); over a window without combustion the
perturbed models run at the settings' ``budget_integration_step``, checked against the fit at
every cycle, on a subset of the samples (``budget_sample_step``, cubic quadrature weights);
every budget run of a cycle is one compiled call.

Robustness steps of this module (measured on the independent mismatch bench,
:mod:`enclosed_mass.studies.mismatch`):

- the noise weight is the residuals' low-frequency level
  (:func:`uncertainty.effective_sigma`) when it exceeds the per-sample level by
   the settings' ``reweight_ratio`` (filtered, interpolated or averaged data; structured residuals):
  one refit from the optimum keeps the prior's share of the information;
- a nuisance parameter on its box bound is named in the message;
- over the closed window, a cycle whose fit does not follow the combustion
  (``model_misfit``) gets the compression-window estimate, with the reason in the message.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..models.closed_model import ClosedModel, ModelParameters, closed_model
from ..models.description import EngineSpec
from .base import (CycleEstimate, EstimateResult, MleDiagnostics, as_cycles,
                   resolve_window, uniform_step, window_indices)
from .bound import information_set
from .ideal_gas import engine_prior_temperature
from .mle_solver import SolverResult, solve_from
from .options import EstimateOptions, resolve_options
from .pipeline import (UNKNOWNS, bad_samples, bound_message, cycle_sigmas, failed, heat_scale_message,
                       heat_scale_pinned, on_bound, prior_only_reference, reweighted_sigma, run_cycles, scaled_start,
                       warm_start)
from .settings import DEFAULT_SETTINGS, NumericalSettings
from .setup import FitSetup, checked_setup
from .uncertainty import apply_error_budget, description_models

__all__ = ["mle_estimate", "fit_cycle", "fitted_model", "setup_key", "build_models", "DEFAULT_UNKNOWNS"]

DEFAULT_UNKNOWNS = {"compression": "offset+heat", "closed": "closed-all"}

def fit_cycle(model: ClosedModel, pressure: np.ndarray, start: ModelParameters, names, sigma: float, *,
              prior_temperature: float | None = None, prior_temperature_std: float | None = None,
              prior_mass: float | None = None, prior_mass_std: float | None = None, max_nfev: int = 200,
              solver: str = "compiled"):
    """Least-squares fit of one cycle; returns (parameters, covariance, result).

    The compiled Levenberg-Marquardt loop of :mod:`.mle_solver` with exact model Jacobians
    runs first; if it does not converge (status <= 0) the scipy ``least_squares`` path
    (finite differences, trust-region reflective) runs from the same start and its result
    is returned (``result.solver == "scipy"``).

    Parameters
    ----------
    model : ClosedModel, on the window's grid
    pressure : array [Pa], measured, on ``model.theta``
    start : ModelParameters, initial values (and the fixed values of the others)
    names : sequence of str, unknowns (first two: mass, temperature_ivc)
    sigma : float [Pa]
    prior_temperature, prior_temperature_std : float [K], optional Gaussian prior
    prior_mass, prior_mass_std : float [kg], optional Gaussian prior on the mass
    max_nfev : int
    solver : {"compiled", "scipy"}, "scipy" skips the compiled loop

    Returns
    -------
    (ModelParameters, array, SolverResult)
        Covariance in the SI units of ``names``; the result has ``status`` (> 0:
        converged), ``nfev``, ``message``, ``solver``, the residual Jacobian ``jac`` and
        the model's ``model_jacobian`` [Pa / unit] and ``model_pressure`` [Pa] at the optimum.

    Raises
    ------
    ValueError
        For pressure not matching the model grid or not finite, sigma not finite and > 0,
        unknown names, or an unknown solver.
    """
    names = list(names)
    pressure = np.asarray(pressure, dtype=float)
    if pressure.shape != model.theta.shape:
        raise ValueError(f"pressure has shape {pressure.shape}, the model grid {model.theta.shape}")
    if not np.all(np.isfinite(pressure)):
        raise ValueError("pressure [Pa] must be finite")
    if not (math.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma = {sigma!r} Pa must be finite and > 0")
    unknown = [n for n in names if n not in UNKNOWNS]
    if unknown or names[:2] != ["mass", "temperature_ivc"] or len(set(names)) != len(names):
        raise ValueError(f"names {names} must start with mass, temperature_ivc and be distinct of {list(UNKNOWNS)}")
    if solver not in ("compiled", "scipy"):
        raise ValueError(f"solver {solver!r}; accepted 'compiled' or 'scipy'")
    priors = []
    if prior_temperature is not None and prior_temperature_std is not None:
        priors.append(("temperature_ivc", prior_temperature, prior_temperature_std))
    if prior_mass is not None and prior_mass_std is not None:
        priors.append(("mass", prior_mass, prior_mass_std))
    res = None
    if solver == "compiled":
        res, scale = solve_from(model, pressure, start, names, sigma, priors=priors, max_nfev=max_nfev)
    if res is None or not res.status > 0:
        res, scale = _fit_scipy(model, pressure, start, names, sigma, priors, max_nfev)
    return start.with_vector(names, res.x * scale), res.covariance(scale), res


def _fit_scipy(model, pressure, start, names, sigma, priors, max_nfev) -> tuple[SolverResult, np.ndarray]:
    """The reference path: scipy's trust-region reflective least squares, finite differences,
    in the scaled unknowns of :func:`.pipeline.scaled_start`: (result, scale)."""
    scale, lo, hi, u0 = scaled_start(start.vector(names), tuple(names))
    idx = [(names.index(n), m, s) for n, m, s in priors]

    def residuals(u):
        params = start.with_vector(names, u * scale)
        r = (pressure - model.pressure(params)) / sigma
        r = np.where(np.isfinite(r), r, 1e6)
        if idx:
            r = np.append(r, [(u[i] * scale[i] - m) / s for i, m, s in idx])
        return r

    from scipy.optimize import least_squares  # the fallback only: keeps scipy.optimize out of start-up

    res = least_squares(residuals, u0, bounds=(lo, hi), x_scale=1.0, method="trf", max_nfev=max_nfev,
                        diff_step=1e-6, xtol=1e-10, ftol=1e-10)
    p, jm = model.pressure_and_jacobian(start.with_vector(names, res.x * scale), names)
    return SolverResult(x=res.x, status=int(res.status), nfev=int(res.nfev), message=str(res.message),
                        cost=float(res.cost), jac=res.jac, model_jacobian=jm, model_pressure=p,
                        solver="scipy"), scale


def fitted_model(spec: EngineSpec, speed_rpm: float, theta, *, gas=None, residual_fraction: float = 0.05,
                 motored: bool = False, integration_step: float | None = DEFAULT_SETTINGS.integration_step,
                 settings: NumericalSettings = DEFAULT_SETTINGS) -> ClosedModel:
    """The closed model a fit uses on ``theta``: RK4 nodes every ``integration_step``, or over a
    window without combustion (``motored``) every ``settings.motored_integration_step``.

    The motored step is checked once here, at the engine file's nominal state (intake density,
    the default IVC-temperature prior, the file's wall heat): where the model differs from a
    0.5-deg-step one by more than ``settings.motored_step_tolerance`` of the peak pressure (a window
    that ends close to TDC, a high compression ratio) the step is halved, down to
    ``integration_step``.

    Parameters
    ----------
    spec : EngineSpec; speed_rpm : float [rpm]; theta : array (n,) [rad], the fitted samples
    gas : str or None; residual_fraction : float [-]
    motored : bool, the window has no combustion (the model's heat release is 0)
    integration_step : float [rad] or None, the step of a fired window and the finest motored
        one (None: every sample, for either)
    settings : NumericalSettings, its ``motored_integration_step`` and ``motored_step_tolerance``

    Returns
    -------
    ClosedModel
    """
    def build(step):
        return closed_model(spec, speed_rpm, theta, gas=gas, residual_fraction=residual_fraction,
                            integration_step=step)

    if not motored or integration_step is None or not settings.motored_integration_step > 1.5 * integration_step:
        return build(integration_step)
    reference = build(min(math.radians(0.5), integration_step))
    t0 = engine_prior_temperature(spec, residual_fraction)
    nominal = ModelParameters(mass=reference.mass_from_state(spec.boundary.intake_pressure, t0), temperature_ivc=t0)
    p_ref = reference.pressure(nominal)
    peak = float(np.max(np.abs(p_ref)))
    step = settings.motored_integration_step
    while step > 1.5 * integration_step:
        model = build(step)
        err = float(np.max(np.abs(model.pressure(nominal) - p_ref)))
        if err <= settings.motored_step_tolerance * peak:  # NaN (a failed model) is not
            return model
        step *= 0.5
    return build(integration_step)


def _window(theta, spec: EngineSpec, o: EstimateOptions):
    """(window name, i0, i1, fitted samples, their angles [rad], unknowns, fired) of a call."""
    x = o.extra
    name, start_angle, end_angle = resolve_window(spec, o.window)
    i0, i1 = window_indices(theta, start_angle, end_angle, uniform_step(theta))
    sl = slice(i0, i1 + 1, x.decimate)
    unknowns = x.unknowns if x.unknowns is not None else DEFAULT_UNKNOWNS.get(name, "offset+heat")
    names = information_set(unknowns)
    fired = name == "closed" or any(n in names for n in ("heat_release", "ignition", "duration", "wiebe_m"))
    return name, i0, i1, sl, theta[sl], names, fired


def setup_key(theta, spec: EngineSpec, speed_rpm: float, o: EstimateOptions) -> tuple:
    """What the MLE's models of a call depend on (:func:`build_models`): the engine, speed, the
    fitted angles, gas, residual fraction, whether the window is motored (no combustion, no
    initial heat release: the budget's models at the coarser step) and the settings."""
    *_, th, _, fired = _window(theta, spec, o)
    return _key(spec, speed_rpm, th, fired, o)


def _key(spec: EngineSpec, speed_rpm: float, th, fired: bool, o: EstimateOptions) -> tuple:
    """:func:`setup_key` from the call's fitted angles ``th`` [rad] and ``fired`` (:func:`_window`)."""
    motored = not fired and not o.extra.heat_release
    return ("mle", spec, float(speed_rpm), th.tobytes(), o.gas, o.residual_fraction, motored, o.settings)


def build_models(key: tuple) -> tuple:
    """(fitted model, the budget's description models) of a :func:`setup_key`: the fitted model
    (:func:`fitted_model`, motored over a motored window) on the fitted angles, the description
    models at the settings' ``budget_integration_step`` over a motored window, else at the fit's."""
    _, spec, speed_rpm, grid, gas, rf, motored, settings = key
    th = np.frombuffer(grid, dtype=float)  # read-only: the models share it
    model = fitted_model(spec, speed_rpm, th, gas=gas, residual_fraction=rf, motored=motored,
                         integration_step=settings.integration_step, settings=settings)
    step = settings.budget_integration_step if motored else None
    return model, description_models(spec, speed_rpm, th, model, integration_step=step, settings=settings)


def _model_error(diagnostics, settings: NumericalSettings) -> bool:
    """The fit's data weight is above the white noise by the settings' ``model_error_note``."""
    w, n = diagnostics.get("sigma_weight", 0.0), diagnostics.get("sigma_white", math.inf)
    return w > settings.model_error_note * n


def _compression_where_misfit(theta, p, spec, speed_rpm, o, cycles):
    """Closed-window cycles whose fit does not follow the combustion: the compression-window
    estimate of the same cycle (its own budget and checks), with the reason in the message.

    The single-zone Wiebe model cannot follow every burn (double Wiebe, crevice flow, a
    different gas after combustion); its residuals then say so (``model_misfit``) and the
    mass, which the closed window gets mostly from the compression anyway, is taken from
    IVC..ignition instead of being dropped.
    """
    s = o.settings
    bad = [i for i, c in enumerate(cycles) if c.status == "model_misfit" or (c.ok and (
        c.diagnostics.get("data_information_share", 1.0) < s.min_information_share or _model_error(c.diagnostics, s)))]
    if not bad:
        return cycles
    extra = dataclasses.replace(o.extra, unknowns=None, heat_release=None)
    sub = mle_estimate(theta, p[bad], spec, speed_rpm, dataclasses.replace(o, window="compression", extra=extra))
    out = list(cycles)
    for i, c in zip(bad, sub.cycles):
        d = cycles[i].diagnostics
        why = cycles[i].message if not cycles[i].ok else (
            f"the model does not follow the data (residual level {d['sigma_weight'] / d['sigma_white']:.2g} x the "
            "noise)") if _model_error(d, s) else (
            f"the declared engine description leaves the data little to add ({cycles[i].message.split('; ')[0]}; "
            f"fit {cycles[i].mass * 1e6:.4g} +- {cycles[i].standard_error * 1e6:.2g} mg)")
        note = f"closed window: {why}; compression-window estimate (IVC..ignition)"
        out[i] = dataclasses.replace(c, message=note + (f"; {c.message}" if c.message else ""))
    return out


def mle_estimate(theta, pressure_2d, spec: EngineSpec, speed_rpm: float, options: EstimateOptions | None = None, *,
                 setup: FitSetup | None = None, **fields) -> EstimateResult:
    """Per-cycle maximum-likelihood trapped mass with a standard error from the Fisher information.

    Parameters
    ----------
    theta : array (n,) [rad], uniform, firing TDC at 0
    pressure_2d : array (cycles, n) [Pa]
    spec : EngineSpec
    speed_rpm : float [rpm]
    options : EstimateOptions or None
        Common options (window, ``prior_temperature`` [K] default the ideal-gas IVC
        temperature, ``prior_temperature_std`` [K] default 15, None: no prior, ``sigma``
        [Pa] default estimated per cycle, ``gas``, ``residual_fraction`` [-]) and
        :class:`MleOptions` in ``extra`` (``unknowns``: default ``"offset+heat"``
        (compression) or ``"closed-all"`` (closed); ``decimate``: every n-th sample, the
        bound grows by about sqrt(n); ``max_nfev``; ``prior_mass``, ``prior_mass_std``
        [kg], e.g. from an air-flow meter; ``heat_release`` [J], initial total heat release).
    setup : FitSetup or None
        The models, built once for many calls of one engine, speed, grid and options
        (:func:`.setup.fit_setup`); None: built, or reused, by :func:`.setup.cached_setup`.
    **fields : any field of those two, overriding ``options`` (see :func:`resolve_options`)

    Returns
    -------
    EstimateResult (method ``"mle"``); a fitted cycle's diagnostics are an
    :class:`MleDiagnostics` (sigma [Pa], residual RMS [Pa], ``at_bound``; in ``extras``
    every fitted parameter with its standard error, ``scipy_fallback`` (1.0 when the compiled
    solver did not converge and scipy's was used) and the error budget of
    :func:`uncertainty.apply_error_budget`: ``budget_<quantity>`` [kg],
    ``standard_error_fisher``/``_noise``/``_total`` [kg], ``chi2_per_dof``,
    ``data_information_share``, ``filtered``, ``estimate_source``). The fit uses the whole
    window at once: ``settled_angle`` is NaN (nothing settles).

    Raises
    ------
    ValueError
        A ``setup`` built for other arguments (:func:`.setup.checked_setup`), or what the
        options check raises.
    """
    o = resolve_options("mle", options, fields)
    theta = np.asarray(theta, dtype=float)
    p = as_cycles(pressure_2d, theta.size)
    w = _setup(theta, spec, speed_rpm, o, setup)
    x = o.extra
    segments = p[:, w.samples]
    noise_windows = p[:, w.i0:w.i1 + 1]  # undecimated: the noise of every sample
    bad, bad_cycles = bad_samples(segments)
    # each cycle's noise first: the prior-only reference uses it too
    sigmas = cycle_sigmas(noise_windows, bad_cycles, o.sigma, o.sensor_floor)
    fallback = prior_only_reference(theta, p, spec, prior_temperature=w.prior_temperature,
                                    prior_temperature_std=o.prior_temperature_std,
                                    residual_fraction=o.residual_fraction, gas=o.gas, noise=sigmas,
                                    prior_mass=x.prior_mass, settings=o.settings)
    first_pressure = segments[:, :5].mean(axis=1)  # of each cycle: its cold-start mass

    def estimate_cycle(c, seg, warm):
        return _estimate_cycle(w, o, spec, speed_rpm, seg, warm, noise_windows[c], float(first_pressure[c]),
                               float(sigmas[c]), fallback[c] if fallback is not None else None)

    cycles = run_cycles(segments, bad, w.theta, w.window, "mle", estimate_cycle)
    if w.name == "closed" and o.window == "closed":
        cycles = _compression_where_misfit(theta, p, spec, speed_rpm, o, cycles)
    return EstimateResult(tuple(cycles), "mle",
                          {"window": w.name, "unknowns": w.names, "gas": w.model.gas,
                           "prior_temperature": w.prior_temperature, "prior_temperature_std": o.prior_temperature_std,
                           "prior_mass": x.prior_mass, "prior_mass_std": x.prior_mass_std,
                           "residual_fraction": o.residual_fraction, "decimate": x.decimate, "options": o})


@dataclasses.dataclass(frozen=True)
class _Setup:
    """What every cycle of one call shares: the window, the unknowns, the models, the prior."""

    name: str  # the window's name
    i0: int
    i1: int
    samples: slice  # the fitted samples (every ``decimate``-th of i0..i1)
    theta: np.ndarray  # [rad], the fitted samples' angles
    window: tuple  # [rad], first and last fitted angle
    names: tuple  # the unknowns
    fired: bool  # the window or the unknowns include the combustion
    model: ClosedModel
    description: object  # the budget's description models
    prior_temperature: float  # [K]


def _setup(theta, spec: EngineSpec, speed_rpm: float, o: EstimateOptions, setup: FitSetup | None) -> _Setup:
    """The window, the unknowns and the models (the caller's set-up, or the cached one) of a call."""
    name, i0, i1, sl, th, names, fired = _window(theta, spec, o)
    model, description = checked_setup("mle", setup, _key(spec, speed_rpm, th, fired, o), build_models).models
    rf = o.residual_fraction
    t_prior = o.prior_temperature if o.prior_temperature is not None else engine_prior_temperature(spec, rf)
    return _Setup(name, i0, i1, sl, th, (float(th[0]), float(th[-1])), tuple(names), fired, model, description,
                  t_prior)


def _cold_start(w: _Setup, spec: EngineSpec, o: EstimateOptions, first_pressure: float) -> ModelParameters:
    """A cycle's start without a previous fit: the ideal-gas mass of its first samples [Pa] at the
    prior temperature, the engine file's burn and, fired, its heat release from that mass."""
    cb = spec.combustion
    rf = o.residual_fraction
    m0 = w.model.mass_from_state(first_pressure, w.prior_temperature)
    q0 = o.extra.heat_release if o.extra.heat_release is not None else (
        cb.lhv * m0 * (1 - rf) / (1 + cb.afr_stoich * cb.air_fuel_equivalence) if w.fired else 0.0)
    return ModelParameters(mass=m0, temperature_ivc=w.prior_temperature, heat_release=q0, ignition=cb.ignition,
                           duration=cb.duration, wiebe_m=cb.wiebe_m)


def _fit_weighted(w: _Setup, o: EstimateOptions, seg, start: ModelParameters, sigma: float):
    """The cycle's fit (:func:`fit_cycle`) and, with the noise estimated, one refit from the
    optimum at the residuals' low-frequency level when that exceeds it
    (:func:`pipeline.reweighted_sigma`): (fit, covariance, result, sigma [Pa])."""
    x = o.extra
    kw = dict(prior_temperature=w.prior_temperature, prior_temperature_std=o.prior_temperature_std,
              prior_mass=x.prior_mass, prior_mass_std=x.prior_mass_std, max_nfev=x.max_nfev, solver=x.solver)
    fit, cov, res = fit_cycle(w.model, seg, start, w.names, sigma, **kw)
    s_eff = reweighted_sigma(seg - res.model_pressure, len(w.names), sigma, o.settings) if o.sigma is None else None
    if s_eff is not None:
        try:
            return (*fit_cycle(w.model, seg, fit, w.names, s_eff, **kw), s_eff)
        except (ValueError, np.linalg.LinAlgError):
            pass  # keep the first fit; its misfit inflation still applies
    return fit, cov, res, sigma


def _diagnostics(names, fit: ModelParameters, cov, res, seg, sigma: float) -> MleDiagnostics:
    """The fit's diagnostics: every unknown with its standard error, the residual RMS, the
    unknowns (mass, IVC temperature) on their box bound."""
    se = np.sqrt(np.maximum(cov.diagonal(), 0.0))
    values = [float(v) for v in fit.vector(names)]
    resid = seg - res.model_pressure
    extras = dict(zip(names, values))
    extras.update({f"{n}_std": float(e) for n, e in zip(names, se)})
    extras["scipy_fallback"] = float(res.solver == "scipy")  # 1: the compiled solver did not converge
    at_bound = tuple(n for n, v in zip(names, values) if n in ("mass", "temperature_ivc") and on_bound(n, v))
    return MleDiagnostics(sigma=sigma, residual_rms=math.sqrt(float(resid @ resid) / resid.size), nfev=int(res.nfev),
                          optimizer_status=int(res.status), at_bound=at_bound, extras=extras)


def _no_number(diag: MleDiagnostics, res, fit: ModelParameters, mass_std: float) -> str:
    """Why a fit gives no number ("" if it does)."""
    if diag.at_bound:
        return bound_message(diag.at_bound)
    if not res.status > 0:
        return f"optimizer stopped without converging: {res.message}"
    if not np.isfinite(fit.mass):
        return "the fitted mass is not finite"
    if not np.isfinite(mass_std):
        return "the mass standard error is not finite (singular Fisher information)"
    return ""


def _heat_scale_misfit(est: CycleEstimate, extras: dict, settings: NumericalSettings) -> CycleEstimate:
    """``model_misfit`` for an ok fit whose heat-transfer scale ended on its upper bound while the
    data pin it (:func:`pipeline.heat_scale_pinned`). On the mismatch bench's drawn description
    (every ``[uncertainty]`` quantity drawn per cycle) such cycles are 9-11 % low with 35-53 %
    coverage of their 95 % interval; the others have RMS z 0.90-0.96 and 94-96 %
    (``benchmarks/heat_scale_bound.py``)."""
    h, h_std = extras.get("heat_transfer_scale"), extras.get("heat_transfer_scale_std", math.inf)
    if h is None or not heat_scale_pinned(h, h_std, upper_only=True, settings=settings):
        return est
    return dataclasses.replace(est, mass=math.nan, standard_error=math.nan, status="model_misfit",
                               temperature_ivc=math.nan, message=heat_scale_message(h, h_std))


def _estimate_cycle(w: _Setup, o: EstimateOptions, spec, speed_rpm, seg, warm, noise_pressure, first_pressure,
                    white_sigma, fallback):
    """One cycle: start (cold or warm), fit, error budget, plausibility: (CycleEstimate, fit)."""
    s = white_sigma if white_sigma > 0 else 1e-3 * float(np.max(seg))
    start = _cold_start(w, spec, o, first_pressure)
    if warm is not None:
        start = warm_start(w.model, seg, warm, w.names, start)
    try:
        fit, cov, res, s = _fit_weighted(w, o, seg, start, s)
    except (ValueError, np.linalg.LinAlgError) as exc:
        return failed("diverged", w.window, "mle", f"fit failed: {exc}"), None
    diag = _diagnostics(w.names, fit, cov, res, seg, s)
    mass_std = math.sqrt(max(float(cov[0, 0]), 0.0))
    msg = _no_number(diag, res, fit, mass_std)
    if msg:
        return failed("diverged", w.window, "mle", msg, diag), None
    nuisance_at_bound = tuple((n, UNKNOWNS[n].lower, UNKNOWNS[n].upper) for n in w.names
                              if n not in ("mass", "temperature_ivc") and on_bound(n, float(getattr(fit, n))))
    # post-fit error budget: description uncertainty, misfit, plausibility, degradation
    est = apply_error_budget(
        spec=spec, speed_rpm=speed_rpm, theta=w.theta, pressure=seg, model=w.model, fit=fit, names=w.names,
        sigma=s, mass_standard_error=mass_std, diagnostics=diag, window=w.window, method="mle",
        prior_temperature=w.prior_temperature if o.prior_temperature_std else None,
        prior_temperature_std=o.prior_temperature_std, prior_mass_std=o.extra.prior_mass_std,
        noise_pressure=noise_pressure, fallback=fallback, jacobian=res.model_jacobian, description=w.description,
        nuisance_at_bound=nuisance_at_bound, model_pressure=res.model_pressure,
        parameter_jacobian=res.parameter_jacobian, white_sigma=white_sigma, settings=o.settings)
    return (_heat_scale_misfit(est, diag.extras, o.settings) if est.ok else est), fit
