r"""Error budget of a fitted trapped mass: noise that survives filtering, the declared
uncertainty of the engine description, misfit inflation, plausibility and degradation.

A fit's Fisher standard error counts white pressure noise only. Here it is completed:

1. **Noise** (:func:`assess_noise`). The noise is taken from a high-pass of the data (the
   residual of a local cubic), not from second differences alone: low-pass filtered or
   interpolated data have small second differences but correlated samples. The lag-1
   autocorrelation of the second differences,

   .. math:: \rho_1(\Delta^2 e) = -\tfrac{2}{3} \text{ for white noise},

   and the correlation time of the high-pass flag data that are not white (a 5-point moving
   average gives about -0.45 and 2.5 samples).
   The residuals' integrated autocorrelation time
   :math:`\tau = 1 + 2\sum_{k\ge1}\rho_k` gives the effective number of independent
   samples :math:`N_{eff} = N/\tau` (:func:`correlation_time`).
2. **Engine description** (:func:`description_budget`). For each declared one-sigma
   uncertainty :math:`\sigma_q` of the engine file's ``[uncertainty]`` table that the fit
   does not estimate itself, the linearised least-squares (implicit-function) rule

   .. math:: \delta\hat\beta_q = F^{-1} J^T W\, \frac{\partial p}{\partial q}\,\sigma_q,
             \qquad F = J^T W J + F_{prior},\; W = \sigma^{-2} I,

   gives the shift of the fitted mass :math:`\delta\hat m_q` (first entry) when
   :math:`q` is off by one sigma; the contributions add in quadrature.
3. **Misfit** (:func:`misfit`). :math:`\chi^2/\nu` of the residuals against the
   high-pass noise level, with :math:`\nu = N - k`, and the residual correlation time
   against the noise's. The noise standard error is multiplied by
   :math:`\sqrt{\max(1, \tau_r \chi^2_{fit}/\nu)}` (the sandwich covariance of a fit
   with correlated residuals, for sensitivities that are smooth on the sampling scale).
   :math:`\chi^2/\nu` > :data:`MISFIT_CHI2` or :math:`\tau_r` > :data:`MISFIT_TAU_RATIO`
   :math:`\tau_{noise}` + :data:`MISFIT_TAU_MARGIN` gives status ``model_misfit``.
4. **Plausibility** (:func:`temperature_plausible`): an IVC temperature outside
   :data:`TEMPERATURE_BAND` or more than :data:`PRIOR_SIGMAS` prior sigmas from the prior
   gives ``implausible_temperature``.
5. **Degradation** (:func:`data_information_share`). The share of the information about
   the mass that came from the data,
   :math:`s = 1 - \sigma^2_{fit}/\sigma^2_{prior}` with :math:`\sigma_{prior}` the error of
   the prior-only ideal-gas estimate (intake-temperature prior and pegging only). Below
   :data:`MIN_INFORMATION_SHARE` the fit is kept (it holds the prior and the fitted pegging
   offset) and its message says it is prior-dominated.
6. **Level** (:func:`intake_level_excess`): an IVC pressure above the engine file's intake
   pressure (plus a ram tolerance) is counted as a possible pegging error, since the
   compression shape cannot tell it from a hotter charge.

:func:`apply_error_budget` runs the five steps on one fitted cycle (used by
:mod:`enclosed_mass.estimators.mle`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import savgol_coeffs

from ..closed_model import ClosedModel, ModelParameters, closed_model
from ..engine_file import EngineSpec, Uncertainty
from .base import CycleEstimate

__all__ = [
    "NoiseAssessment",
    "assess_noise",
    "correlation_time",
    "description_budget",
    "description_models",
    "mass_shift",
    "pinv_symmetric",
    "inflated_covariance",
    "Misfit",
    "misfit",
    "effective_sigma",
    "temperature_plausible",
    "data_information_share",
    "apply_error_budget",
    "TEMPERATURE_BAND",
    "PRIOR_SIGMAS",
    "MISFIT_CHI2",
    "MISFIT_TAU_RATIO",
    "MISFIT_TAU_MARGIN",
    "MIN_INFORMATION_SHARE",
    "INTAKE_LEVEL_TOLERANCE",
    "intake_level_excess",
    "PRESSURE_RATIO_BAND",
    "FILTERED_LAG1",
    "FILTERED_TAU",
]

#: [K] physical band of a charge temperature at IVC
TEMPERATURE_BAND = (250.0, 600.0)
#: [-] distance from the prior, in prior sigmas, beyond which a temperature is implausible
PRIOR_SIGMAS = 4.0
#: [-] chi-square per degree of freedom beyond which the fit does not describe the data
MISFIT_CHI2 = 4.0
#: [-] residual correlation time beyond this multiple of the noise's (plus the margin) is structure
MISFIT_TAU_RATIO = 3.0
MISFIT_TAU_MARGIN = 6.0
#: [-] band of the IVC pressure over the engine file's intake pressure: a charge below 0.15 x
#: (the virtual engine's most throttled point at a 1 bar file) or above 5 x (boost) implies a
#: charge temperature at the file's intake density far outside the physical band: a wrong
#: pressure unit (MPa read as bar, bar passed as Pa) or a wrong engine file
PRESSURE_RATIO_BAND = (0.15, 5.0)
#: [-] data information share below which the estimate is called prior-dominated (message)
MIN_INFORMATION_SHARE = 0.2
#: [-] IVC pressure over the engine file's intake pressure accepted without doubt: with the
#: intake valve open until IVC the charge is near the manifold pressure; tuned intake runners
#: (ram effect) add up to about 10 %
INTAKE_LEVEL_TOLERANCE = 0.10
#: [-] lag-1 autocorrelation of second differences above which the data are flagged as filtered
#: (white noise: -2/3, standard deviation about 1/sqrt(N))
FILTERED_LAG1 = -0.55
#: [-] high-pass correlation time [samples] above which the data are flagged as filtered (white: ~1)
FILTERED_TAU = 1.6

_WHITE_D2_LAG1 = -2.0 / 3.0
_HIGHPASS_SAMPLES = 21  # local-cubic window of the high-pass


def _autocorrelation(x, max_lag):
    x = np.asarray(x, dtype=float) - np.mean(x)
    den = float(np.dot(x, x))
    if den <= 0:
        return np.zeros(max_lag)
    return np.array([float(np.dot(x[k:], x[:-k])) / den for k in range(1, max_lag + 1)])


def correlation_time(residuals, max_lag: int | None = None) -> float:
    r"""Integrated autocorrelation time of a residual series [samples].

    .. math:: \tau = 1 + 2\sum_{k=1}^{K}\rho_k,

    summed up to the first lag whose autocorrelation is not positive (Geyer's initial
    positive sequence, simplified), so white noise gives :math:`\tau \approx 1` and a
    slow systematic residual a large :math:`\tau`.

    Parameters
    ----------
    residuals : array (n,) [any unit]
    max_lag : int, optional, default n // 4

    Returns
    -------
    float [-], >= 1 (N_eff = n / tau)
    """
    r = np.asarray(residuals, dtype=float)
    n = r.size
    if n < 8:
        return 1.0
    # the lags one by one up to the first non-positive one (the same sums as _autocorrelation)
    x = r - np.mean(r)
    den = float(np.dot(x, x))
    total = 0.0
    for k in range(1, (max_lag or max(2, n // 4)) + 1) if den > 0 else ():
        v = float(np.dot(x[k:], x[:-k])) / den
        if v <= 0:
            break
        total += v
    return max(1.0, 1.0 + 2.0 * total)


@dataclass(frozen=True)
class NoiseAssessment:
    """Noise level and correlation of a pressure trace.

    Attributes
    ----------
    sigma : float [Pa], per-sample standard deviation of the high-pass (local-cubic residual)
    difference_lag1 : float [-], lag-1 autocorrelation of the second differences (-2/3 if white)
    correlation_time : float [-], integrated autocorrelation time of the high-pass [samples]
    effective_samples : float [-], n / correlation_time
    filtered : bool, True when the data do not look like white noise on a smooth signal
        (low-pass filtered, interpolated or averaged)
    """

    sigma: float
    difference_lag1: float
    correlation_time: float
    effective_samples: float
    filtered: bool


@functools.lru_cache(maxsize=4)
def _local_cubic_operator(w):
    # savgol_filter(., w, 3, mode="interp") as a convolution and two edge projections, built once
    x = np.arange(w, dtype=float)
    vander = np.vander(x, 4)
    hat = vander @ np.linalg.pinv(vander)  # cubic least-squares fit of w samples, evaluated on them
    return savgol_coeffs(w, 3), hat[: w // 2], hat[w - w // 2:]


def _local_cubic(p, w):
    """The same numbers as ``savgol_filter(p, w, 3, mode="interp")`` (to rounding), p.size >= w."""
    coeffs, left, right = _local_cubic_operator(w)
    out = np.empty_like(p)
    half = w // 2
    out[half:p.size - half] = np.convolve(p, coeffs, mode="valid")
    out[:half] = left @ p[:w]
    out[p.size - half:] = right @ p[p.size - w:]
    return out


def assess_noise(pressure) -> NoiseAssessment:
    r"""Noise level and correlation of a uniformly sampled pressure trace.

    The high-pass :math:`e = p - S p` (:math:`S` a 21-sample local cubic,
    Savitzky-Golay) keeps the noise and removes a smooth signal; for white noise
    :math:`\mathrm{Var}(e) = \sigma^2 (1 - h_0)` with :math:`h_0` the filter's central
    weight, so :math:`\hat\sigma = \mathrm{std}(e)/\sqrt{1-h_0}`. A filtered trace keeps
    its correlated noise in :math:`e` (its correlation time shows it), where second
    differences would see almost none of it. The flag uses the lag-1 autocorrelation of
    the second differences, :math:`-2/3` for white noise.

    Parameters
    ----------
    pressure : array (n,) [Pa], n >= 30

    Returns
    -------
    NoiseAssessment
    """
    p = np.asarray(pressure, dtype=float)
    p = p[np.isfinite(p)]
    if p.size < 30:
        return NoiseAssessment(math.nan, math.nan, math.nan, math.nan, False)
    w = _HIGHPASS_SAMPLES
    e = p - _local_cubic(p, w)
    h0 = _local_cubic_operator(w)[0][w // 2]
    # robust spread: a few spikes or the combustion's onset do not set the level
    mad = float(np.median(np.abs(e - np.median(e))))
    sigma = 1.4826 * mad / math.sqrt(1.0 - h0)
    d2 = p[2:] - 2 * p[1:-1] + p[:-2]
    lag1 = float(_autocorrelation(d2, 1)[0])
    tau = correlation_time(e, max_lag=w)
    filtered = bool(lag1 > FILTERED_LAG1 or tau > FILTERED_TAU)
    return NoiseAssessment(float(sigma), lag1, float(tau), p.size / tau, filtered)


def pinv_symmetric(a, rcond: float) -> np.ndarray:
    """Pseudo-inverse of a symmetric matrix, as ``np.linalg.pinv(a, rcond, hermitian=True)``
    (the same cutoff ``rcond * max|eigenvalue|``) from one ``eigh``, without its sorting."""
    w, v = np.linalg.eigh(a)
    big = np.abs(w) > rcond * np.max(np.abs(w))
    inv = np.divide(1.0, w, out=np.zeros_like(w), where=big)
    return (v * inv) @ v.T


def _information(jacobian, sigma, prior_information):
    j = np.asarray(jacobian, dtype=float)
    d = np.linalg.norm(j, axis=0)
    d = np.where(d > 0, d, 1.0)
    js = j / d
    f_data = js.T @ js / sigma**2
    f_prior = np.zeros_like(f_data)
    if prior_information is not None:
        f_prior = np.diag(np.asarray(prior_information, dtype=float) / d**2)
    return js, d, f_data, f_prior


def mass_shift(jacobian, delta_pressure, sigma: float, prior_information=None) -> np.ndarray:
    r"""Linearised shift of the fitted parameters when the model changes by ``delta_pressure``.

    .. math:: \delta\hat\beta = (J^T J/\sigma^2 + F_{prior})^{-1} J^T \delta p / \sigma^2

    Parameters
    ----------
    jacobian : array (n, k) [Pa / parameter unit], dp/dbeta of the model at the optimum
    delta_pressure : array (n,) or (n, q) [Pa], model pressure change due to the description
        error (q errors at once: one column of shifts each)
    sigma : float [Pa]
    prior_information : array (k,) [1/unit^2], optional, diagonal prior information

    Returns
    -------
    array (k,) or (k, q) [parameter units]; the mass shift is the first entry (row)
    """
    js, d, f_data, f_prior = _information(jacobian, sigma, prior_information)
    g = js.T @ np.asarray(delta_pressure, dtype=float) / sigma**2
    return (pinv_symmetric(f_data + f_prior, rcond=1e-13) @ g) / (d if g.ndim == 1 else d[:, None])


def inflated_covariance(jacobian, sigma: float, inflation: float, prior_information=None) -> np.ndarray:
    r"""Parameter covariance when the data's noise variance is ``inflation``\ :sup:`2` times
    the fit's weight (sandwich form; the prior keeps its own weight):

    .. math:: C = F^{-1}\,(f^2 J^T J/\sigma^2 + F_{prior})\,F^{-1}, \qquad
              F = J^T J/\sigma^2 + F_{prior}

    Parameters
    ----------
    jacobian : array (n, k) [Pa / parameter unit]
    sigma : float [Pa]
    inflation : float [-], f
    prior_information : array (k,) [1/unit^2], optional

    Returns
    -------
    array (k, k) [parameter units^2]
    """
    js, d, f_data, f_prior = _information(jacobian, sigma, prior_information)
    fi = pinv_symmetric(f_data + f_prior, rcond=1e-13)
    c = fi @ (inflation**2 * f_data + f_prior) @ fi
    return c / np.outer(d, d)


def _prior_information(names, prior_temperature_std, prior_mass_std):
    prior = np.zeros(len(names))
    if prior_temperature_std:
        prior[list(names).index("temperature_ivc")] = prior_temperature_std**-2
    if prior_mass_std:
        prior[0] = prior_mass_std**-2
    return prior


def _widened(spec: EngineSpec) -> EngineSpec:
    # a shifted grid may step past IVC/EVO by the phase error; the model only checks them
    v = spec.valves
    wide = dataclasses.replace(v, intake=dataclasses.replace(v.intake, closes=v.intake.closes - 0.05),
                               exhaust=dataclasses.replace(v.exhaust, opens=v.exhaust.opens + 0.05))
    return spec.replace(valves=wide)


def description_models(spec: EngineSpec, speed_rpm: float, theta, model: ClosedModel,
                       uncertainty: Uncertainty | None = None) -> dict:
    """The perturbed models of :func:`description_budget`, built once for every cycle on one grid.

    Parameters
    ----------
    spec, speed_rpm, theta, model, uncertainty : as for :func:`description_budget`

    Returns
    -------
    dict of str -> (ClosedModel, ClosedModel): the models at the quantity plus and minus
    its one-sigma uncertainty (``compression_ratio``, ``tdc_phase``, ``wall_temperature``,
    where declared)
    """
    u = uncertainty or spec.uncertainty
    theta = np.asarray(theta, dtype=float)
    gas, xr = model.gas, model.residual_fraction
    step = model.integration_step if math.isfinite(model.integration_step) else None

    def rebuilt(s, th=theta):
        return closed_model(s, speed_rpm, th, gas=gas, residual_fraction=xr, integration_step=step)

    out = {}
    g = spec.geometry
    if u.compression_ratio > 0:
        def cr(v):
            return rebuilt(spec.replace(geometry=dataclasses.replace(g, compression_ratio=v)))
        out["compression_ratio"] = (cr(g.compression_ratio + u.compression_ratio),
                                    cr(g.compression_ratio - u.compression_ratio))
    if u.tdc_phase > 0:
        wide = _widened(spec)
        out["tdc_phase"] = (rebuilt(wide, theta + u.tdc_phase), rebuilt(wide, theta - u.tdc_phase))
    if u.wall_temperature > 0:
        ht = spec.heat_transfer

        def wall(v):
            return rebuilt(spec.replace(heat_transfer=dataclasses.replace(ht, wall_temperature=v)))
        out["wall_temperature"] = (wall(ht.wall_temperature + u.wall_temperature),
                                   wall(ht.wall_temperature - u.wall_temperature))
    return out


def description_budget(spec: EngineSpec, speed_rpm: float, theta, model: ClosedModel, fit: ModelParameters,
                       names, sigma: float, *, prior_temperature_std: float | None = None,
                       prior_mass_std: float | None = None, uncertainty: Uncertainty | None = None,
                       jacobian=None, models: dict | None = None) -> dict:
    r"""One-sigma mass shifts [kg] from the declared uncertainty of the engine description.

    For each quantity :math:`q` the model pressure change
    :math:`\delta p_q = (p(q + \sigma_q) - p(q - \sigma_q))/2` at the fitted parameters is
    propagated by :func:`mass_shift`. Quantities the fit estimates (``names``) are not
    counted again: ``offset`` covers pegging, ``heat_transfer_scale`` heat transfer,
    ``cv_scale`` the cv level. The IVC-temperature prior is in the fit's own covariance.

    Parameters
    ----------
    spec : EngineSpec, the description the fit used
    speed_rpm : float [rpm]
    theta : array (n,) [rad], the fitted samples
    model : ClosedModel, the fit's model on ``theta``
    fit : ModelParameters, the optimum
    names : sequence of str, fitted parameters (first: mass)
    sigma : float [Pa], the fit's noise weight
    prior_temperature_std, prior_mass_std : float, optional, [K] and [kg], the fit's priors
    uncertainty : Uncertainty, optional, default ``spec.uncertainty``
    jacobian : array (n, k) [Pa / unit], optional, dp/d(names) at the optimum (computed if None)
    models : dict, optional, :func:`description_models` of the same arguments (built if None)

    Returns
    -------
    dict of str -> float [kg]: ``compression_ratio``, ``tdc_phase``, ``cv_level``,
    ``heat_transfer_scale``, ``wall_temperature``, ``pegging`` (0 where fitted)
    """
    u = uncertainty or spec.uncertainty
    names = list(names)
    jac = model.sensitivities(fit, names) if jacobian is None else jacobian
    prior = _prior_information(names, prior_temperature_std, prior_mass_std)
    models = description_models(spec, speed_rpm, theta, model, u) if models is None else models

    def half_difference(up, down):
        return 0.5 * (up - down)

    deltas = {key: half_difference(up.pressure(fit), down.pressure(fit)) for key, (up, down) in models.items()}
    for key, attr, rel in (("cv_level", "cv_scale", True), ("heat_transfer_scale", "heat_transfer_scale", True),
                           ("pegging", "offset", False)):
        s = getattr(u, key)
        if attr in names or s <= 0:
            deltas[key] = None
            continue
        base = getattr(fit, attr)
        step = s * base if rel else s
        deltas[key] = half_difference(model.pressure(dataclasses.replace(fit, **{attr: base + step})),
                                      model.pressure(dataclasses.replace(fit, **{attr: base - step})))
    out = {}
    keys = ("compression_ratio", "tdc_phase", "cv_level", "heat_transfer_scale", "wall_temperature", "pegging")
    finite = []
    for key in keys:
        dp = deltas.get(key)
        if dp is None or not np.all(np.isfinite(dp)):
            out[key] = 0.0 if dp is None else math.inf
            continue
        finite.append(key)
    if finite:  # one inverse of the information for every quantity
        shifts = mass_shift(jac, np.column_stack([deltas[key] for key in finite]), sigma, prior)[0]
        out.update({key: abs(float(v)) for key, v in zip(finite, shifts)})
    return {key: out[key] for key in keys}


@dataclass(frozen=True)
class Misfit:
    """Consistency of the fit residuals with the noise.

    Attributes
    ----------
    chi2_per_dof : float [-], residual variance over the noise variance, times N/(N - k)
    residual_correlation_time : float [-] [samples]
    noise_correlation_time : float [-] [samples]
    inflation : float [-], factor on the noise standard error
    misfit : bool, the residuals show a model the data do not follow
    """

    chi2_per_dof: float
    residual_correlation_time: float
    noise_correlation_time: float
    inflation: float
    misfit: bool


def misfit(residuals, noise: NoiseAssessment, n_parameters: int, sigma_fit: float) -> Misfit:
    r"""Misfit inflation and verdict from the fit residuals.

    .. math:: \frac{\chi^2}{\nu} = \frac{\sum_i r_i^2}{(N-k)\,\hat\sigma^2}, \qquad
              f = \sqrt{\max\!\left(1, \frac{\tau_r \sum_i r_i^2}{(N-k)\sigma_{fit}^2}\right)}

    (the variance of a mean of correlated residuals is :math:`\tau_r` times that of white ones;
    a fit weighted with the residuals' own low-frequency level :func:`effective_sigma` has
    :math:`f \approx 1`)

    :math:`\hat\sigma` is the high-pass noise level (:func:`assess_noise`), so a filtered
    trace whose second differences understate its noise is not a misfit; the inflation
    :math:`f` is relative to the weight :math:`\sigma_{fit}` that the fit's covariance used.

    Parameters
    ----------
    residuals : array (n,) [Pa], data minus model
    noise : NoiseAssessment of the same data
    n_parameters : int [-], fitted parameters k
    sigma_fit : float [Pa]

    Returns
    -------
    Misfit
    """
    r = np.asarray(residuals, dtype=float)
    dof = max(1, r.size - int(n_parameters))
    ss = float(np.sum(r**2))
    chi2 = ss / (dof * noise.sigma**2) if noise.sigma > 0 else math.inf
    tau_r = correlation_time(r)
    tau_n = noise.correlation_time if math.isfinite(noise.correlation_time) else 1.0
    inflation = math.sqrt(max(1.0, ss * tau_r / (dof * sigma_fit**2)))
    bad = (not math.isfinite(chi2)) or chi2 > MISFIT_CHI2 or tau_r > MISFIT_TAU_RATIO * tau_n + MISFIT_TAU_MARGIN
    return Misfit(float(chi2), float(tau_r), float(tau_n), float(inflation), bool(bad))


def effective_sigma(residuals, n_parameters: int) -> float:
    r"""White-noise level [Pa] equivalent to correlated residuals at low frequency.

    .. math:: \sigma_{eff} = \sqrt{\tau_r \sum_i r_i^2 / (N - k)}

    A smooth model sees the noise's spectral density at low frequency, :math:`\sigma^2\tau`
    for a correlation time :math:`\tau` [samples]: low-pass filtered, interpolated or
    averaged data have a small per-sample (second-difference) noise but the same
    low-frequency noise as before filtering. Weighting the fit with it keeps the
    IVC-temperature prior's share of the information where it belongs.

    Parameters
    ----------
    residuals : array (n,) [Pa], data minus model
    n_parameters : int [-], fitted parameters k

    Returns
    -------
    float [Pa]
    """
    r = np.asarray(residuals, dtype=float)
    dof = max(1, r.size - int(n_parameters))
    return float(math.sqrt(correlation_time(r) * float(np.sum(r**2)) / dof))


def temperature_plausible(temperature_ivc: float, prior_temperature: float | None = None,
                          prior_temperature_std: float | None = None, *, pressure_ivc: float | None = None,
                          intake_pressure: float | None = None) -> tuple[bool, str]:
    r"""Whether a fitted IVC temperature [K] is physical and consistent with its prior [K].

    Three checks: :math:`T_{IVC}` within :data:`TEMPERATURE_BAND`; within
    :data:`PRIOR_SIGMAS` prior sigmas of the prior; and the temperature that the IVC
    pressure implies at the engine file's intake density,
    :math:`T_{IVC}\,p_{IVC}/p_{im}`, consistent with a charge near the intake pressure
    (:math:`p_{IVC}/p_{im}` within :data:`PRESSURE_RATIO_BAND`). The last one catches a
    pressure scale error, which the fit itself reads as a smaller mass at a plausible
    temperature (the shape of a compression does not depend on the pressure scale).

    Parameters
    ----------
    temperature_ivc : float [K], fitted
    prior_temperature, prior_temperature_std : float [K], optional
    pressure_ivc : float [Pa], optional, fitted absolute pressure at IVC
    intake_pressure : float [Pa], optional, the engine file's intake pressure

    Returns
    -------
    (bool, str): the verdict and, when False, why
    """
    lo, hi = TEMPERATURE_BAND
    if not (lo <= temperature_ivc <= hi):
        return False, f"IVC temperature {temperature_ivc:.0f} K outside the physical band {lo:.0f}-{hi:.0f} K"
    if prior_temperature is not None and prior_temperature_std:
        z = (temperature_ivc - prior_temperature) / prior_temperature_std
        if abs(z) > PRIOR_SIGMAS:
            return False, (f"IVC temperature {temperature_ivc:.0f} K is {z:+.1f} prior sigmas from the prior "
                           f"{prior_temperature:.0f} +- {prior_temperature_std:.0f} K")
    if pressure_ivc is not None and intake_pressure:
        ratio = pressure_ivc / intake_pressure
        a, b = PRESSURE_RATIO_BAND
        if not (a <= ratio <= b):
            return False, (f"IVC pressure {pressure_ivc * 1e-5:.4g} bar is {ratio:.3g} x the engine file's intake "
                           f"pressure {intake_pressure * 1e-5:.4g} bar (accepted {a:g}-{b:g} x): the charge would be "
                           f"at {temperature_ivc * ratio:.0f} K at intake density; pressure unit or engine file wrong?")
    return True, ""


def intake_level_excess(pressure_ivc: float, intake_pressure: float | None) -> float:
    r"""Relative mass uncertainty [-] from an IVC pressure above the intake pressure.

    With the intake valve open until IVC the charge is near the manifold pressure. A level
    :math:`p_{IVC}` above :math:`(1 + t)\,p_{im}` (:data:`INTAKE_LEVEL_TOLERANCE` :math:`t`)
    is either a pegging error or a charge the engine file does not describe (hot, late IVC);
    the compression shape cannot tell a pegging error from a hot charge (a hot charge with
    more wall heat lowers the polytropic exponent as a positive offset does). The excess is
    therefore counted as a possible pegging error, one sigma:

    .. math:: \frac{\delta m}{m} = \frac{\max(0,\; p_{IVC} - (1 + t)\,p_{im})}{p_{IVC}}

    Parameters
    ----------
    pressure_ivc : float [Pa], absolute IVC pressure (offset removed)
    intake_pressure : float [Pa] or None, the engine file's intake pressure

    Returns
    -------
    float [-], 0 when the level is consistent (or no intake pressure is known)
    """
    if not intake_pressure or not (pressure_ivc > 0):
        return 0.0
    return float(max(0.0, pressure_ivc - (1.0 + INTAKE_LEVEL_TOLERANCE) * intake_pressure) / pressure_ivc)


def data_information_share(standard_error: float, prior_standard_error: float) -> float:
    r"""Share of the information about the mass that came from the data [-].

    .. math:: s = 1 - \sigma^2_{fit} / \sigma^2_{prior}, \text{ clipped to } [0, 1]

    Parameters
    ----------
    standard_error : float [kg], of the fit, every error term included
    prior_standard_error : float [kg], of the prior-only (pegged ideal-gas) estimate
    """
    if not (prior_standard_error > 0) or not math.isfinite(standard_error):
        return 0.0
    return float(min(1.0, max(0.0, 1.0 - (standard_error / prior_standard_error) ** 2)))


def apply_error_budget(*, spec: EngineSpec, speed_rpm: float, theta, pressure, model: ClosedModel,
                       fit: ModelParameters, names, sigma: float, mass_standard_error: float, diagnostics: dict,
                       window: tuple[float, float], method: str, prior_temperature: float | None,
                       prior_temperature_std: float | None, prior_mass_std: float | None,
                       noise_pressure, fallback=None, jacobian=None, description: dict | None = None,
                       nuisance_at_bound: tuple = ()) -> CycleEstimate:
    r"""The post-fit step of a model-based estimator: one fitted cycle to its final estimate.

    Standard error

    .. math:: \sigma_m = \sqrt{(f\,\sigma_{m,noise})^2 + \sum_q \delta\hat m_q^2}

    (:func:`misfit` inflation :math:`f`, :func:`description_budget` terms, each the largest
    over the fitted IVC temperature +- its standard error at the same pressure level, and the
    :func:`intake_level_excess` term ``intake_level``); then ``implausible_temperature``,
    ``model_misfit`` or the fit. A nuisance parameter on its box bound is named in the message
    (and ``nuisance_at_bound``): the model needs a value outside its range, the mass absorbs
    the rest. On plants drawn from the declared description uncertainty (tests) such cycles
    are covered by the budget like the others, so they keep their number.

    When the data's information share (against the prior-only, pegged ideal-gas estimate
    ``fallback``) is below :data:`MIN_INFORMATION_SHARE` the fit is kept (it contains the
    prior and its fitted pegging offset) and the message says it is prior-dominated, with
    the share. Replacing it by the ideal-gas estimate was measured worse on the mismatch
    bench (filtered data) and on the shared-code plant (closed window RMS 3.5 -> 6.6 %); the
    ideal-gas value pegged with the fitted offset is kept in ``pegged_ideal_gas_mass``.

    Parameters
    ----------
    spec, speed_rpm, model, fit, names, sigma : as for :func:`description_budget`
    theta : array (n,) [rad], fitted samples
    pressure : array (n,) [Pa], fitted data
    mass_standard_error : float [kg], the fit's noise-only (Fisher) standard error
    diagnostics : Diagnostics, the fit's; a copy with the budget in ``extras`` goes into the result
    window : (float, float) [rad]
    method : str
    prior_temperature, prior_temperature_std : float [K] or None
    prior_mass_std : float [kg] or None
    noise_pressure : array [Pa], undecimated window data for :func:`assess_noise`
    fallback : CycleEstimate, optional, the prior-only (ideal-gas, offset 0) estimate of the
        same cycle: the reference of the information share
    nuisance_at_bound : tuple of (name, low, high), fitted nuisance parameters that ended on
        their box bound
    jacobian : array (n, k) [Pa / unit], optional, dp/d(names) at ``fit`` (e.g. the fit's own;
        computed if None)
    description : dict, optional, :func:`description_models` for ``theta`` (built if None)

    Returns
    -------
    CycleEstimate; ``diagnostics`` gain ``budget_<q>`` [kg], ``standard_error_noise`` [kg],
    ``standard_error_total`` [kg] (of the fit, also when its status is not ok),
    ``misfit_inflation``, ``chi2_per_dof``, ``residual_correlation_time``,
    ``noise_correlation_time``, ``filtered``, ``data_information_share``,
    ``pegged_ideal_gas_mass`` [kg]; the reason of a status, or of a prior-dominated estimate,
    is the result's ``message``
    """
    diag = dict(diagnostics.extras)
    noise = assess_noise(noise_pressure)
    p_fit = model.pressure(fit)
    resid = np.asarray(pressure, dtype=float) - p_fit
    mis = misfit(resid, noise, len(names), sigma)
    jac = model.sensitivities(fit, list(names)) if jacobian is None else jacobian
    budget = description_budget(spec, speed_rpm, theta, model, fit, names, sigma,
                                prior_temperature_std=prior_temperature_std, prior_mass_std=prior_mass_std,
                                jacobian=jac, models=description)
    # the terms are linearised at the fitted state, whose IVC temperature is uncertain by its
    # standard error (mostly the prior's); they vary strongly across it (the CR term by ~2x per
    # 40 K), so each is taken at its largest over T +- SE, at the same pressure level (m T fixed)
    t_se = float(diagnostics.extras.get("temperature_ivc_std", 0.0) or 0.0)
    if t_se > 0 and math.isfinite(t_se):
        for dt in (-t_se, t_se):
            t_alt = float(fit.temperature_ivc) + dt
            if not TEMPERATURE_BAND[0] <= t_alt <= TEMPERATURE_BAND[1]:
                continue
            alt = dataclasses.replace(fit, temperature_ivc=t_alt, mass=fit.mass * fit.temperature_ivc / t_alt)
            try:
                other = description_budget(spec, speed_rpm, theta, model, alt, names, sigma,
                                           prior_temperature_std=prior_temperature_std,
                                           prior_mass_std=prior_mass_std, models=description)
            except (ValueError, np.linalg.LinAlgError):
                continue
            for k, v in other.items():
                budget[k] = max(budget[k], v * fit.mass / alt.mass)
    p_ivc = float(p_fit[0] - fit.offset)
    budget["intake_level"] = float(fit.mass) * intake_level_excess(p_ivc, spec.boundary.intake_pressure)
    # the misfit inflates the data's share of the information, not the prior's
    prior = _prior_information(names, prior_temperature_std, prior_mass_std)
    c1 = inflated_covariance(jac, sigma, 1.0, prior)[0, 0]
    cf = inflated_covariance(jac, sigma, mis.inflation, prior)[0, 0]
    se_noise = mass_standard_error * math.sqrt(cf / c1) if c1 > 0 else mis.inflation * mass_standard_error
    se = math.sqrt(se_noise**2 + sum(v**2 for v in budget.values()))
    diag.update({f"budget_{k}": v for k, v in budget.items()})
    diag.update({"standard_error_fisher": float(mass_standard_error), "standard_error_noise": float(se_noise),
                 "standard_error_total": float(se),
                 "misfit_inflation": mis.inflation, "chi2_per_dof": mis.chi2_per_dof,
                 "residual_correlation_time": mis.residual_correlation_time,
                 "noise_correlation_time": mis.noise_correlation_time, "noise_sigma_highpass": noise.sigma,
                 "difference_lag1": noise.difference_lag1, "filtered": noise.filtered,
                 "pressure_ivc_fit": p_ivc})
    has_prior = fallback is not None and fallback.ok
    share = data_information_share(se, fallback.standard_error) if has_prior else 1.0
    diag["data_information_share"] = share
    if has_prior:
        p_fb = getattr(fallback.diagnostics, "pressure_ivc", math.nan)
        diag["pegged_ideal_gas_mass"] = float(fallback.mass * (1.0 - fit.offset / p_fb)) if p_fb > 0 else math.nan
    t_ivc = float(fit.temperature_ivc)

    def typed():
        return dataclasses.replace(diagnostics, extras=diag)

    def failed(status, message):
        return CycleEstimate(math.nan, math.nan, status, math.nan, math.nan, window, method, typed(), message)

    plausible, why = temperature_plausible(t_ivc, prior_temperature, prior_temperature_std, pressure_ivc=p_ivc,
                                           intake_pressure=spec.boundary.intake_pressure)
    if not plausible:
        return failed("implausible_temperature", why)
    if mis.misfit:
        return failed("model_misfit", f"the model does not follow the data: chi2/dof {mis.chi2_per_dof:.2g}, "
                                      f"residual correlation {mis.residual_correlation_time:.3g} samples against "
                                      f"the noise's {mis.noise_correlation_time:.3g}")
    if not math.isfinite(se):
        return failed("model_misfit", "the engine description's uncertainty could not be propagated")
    notes = []
    if nuisance_at_bound:
        notes.append(" and ".join(f"{n} ended on its bound ({lo:g}..{hi:g})" for n, lo, hi in nuisance_at_bound)
                     + ": the model needs a value outside its range; the mass absorbs the rest, within the "
                       "description budget")
        diag["nuisance_at_bound"] = ",".join(n for n, _, _ in nuisance_at_bound)
    if budget["intake_level"] > 0:
        notes.append(f"IVC pressure {p_ivc * 1e-5:.3g} bar is above the intake pressure "
                     f"{spec.boundary.intake_pressure * 1e-5:.3g} bar (+{100 * INTAKE_LEVEL_TOLERANCE:g} %): a pegging "
                     "error or a hotter charge, which the compression shape cannot tell apart; counted in the error "
                     f"({100 * budget['intake_level'] / fit.mass:.2g} %)")
    if has_prior and share < MIN_INFORMATION_SHARE:
        notes.append(f"prior-dominated: the data add little to the IVC-temperature and pegging priors "
                     f"(information share {share:.2f} < {MIN_INFORMATION_SHARE})")
    if noise.filtered:
        notes.append("filtered or correlated data: noise from the residual correlation")
    diag["estimate_source"] = method
    return CycleEstimate(float(fit.mass), float(se), "ok", t_ivc, math.nan, window, method, typed(), "; ".join(notes))
