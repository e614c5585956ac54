r"""Error budget of a fitted trapped mass: noise that survives filtering, the declared
uncertainty of the engine description, misfit inflation, plausibility and degradation.

A fit's Fisher standard error counts white pressure noise only. Here it is completed:

1. **Noise** (:func:`.noise.assess_noise`): the level and correlation time of a high-pass of the
   data, which keeps the correlated noise of filtered or interpolated data that second
   differences miss.
2. **Engine description** (the terms of :func:`apply_error_budget`). For each declared one-sigma
   uncertainty :math:`\sigma_q` of the engine file's ``[uncertainty]`` table that the fit
   does not estimate itself, the linearised least-squares (implicit-function) rule

   .. math:: \delta\hat\beta_q = F^{-1} J^T W\, \frac{\partial p}{\partial q}\,\sigma_q,
             \qquad F = J^T W J + F_{prior},\; W = \sigma^{-2} I,

   gives the shift of the fitted mass :math:`\delta\hat m_q` (first entry) when
   :math:`q` is off by one sigma; the contributions add in quadrature. Compression ratio,
   TDC phase and wall temperature: :math:`\partial p/\partial q\,\sigma_q` is the half
   difference of models built with :math:`q \pm \sigma_q`; cv level, heat-transfer scale and
   pegging are parameters of the model: :math:`\sigma_q` times its exact sensitivity (the half
   difference differs by :math:`O(\sigma_q^2)`, 3e-4 of the cv term at a 1.5 % cv uncertainty);
   a quantity the fit estimates is not counted again (``offset`` covers pegging,
   ``heat_transfer_scale`` heat transfer, ``cv_scale`` the cv level). The wall-temperature
   pair runs at the fitted heat-transfer scale clipped to the declared level
   :math:`1 \pm \sigma_{heat}`: the term is the flux change :math:`h A\,\delta T_w`. Every
   model run of a cycle's terms happens in one compiled call; over a window without
   combustion the perturbed models may use a coarser RK4 step than the fit
   (:func:`description_models`), checked at every fit against the fit's own model
   (``budget_step_tolerance`` of :class:`.settings.NumericalSettings`).
3. **Misfit** (:func:`misfit`). :math:`\chi^2/\nu` of the residuals against the
   high-pass noise level, with :math:`\nu = N - k`, and the residual correlation time
   against the noise's. The noise standard error is multiplied by
   :math:`\sqrt{\max(1, \tau_r \chi^2_{fit}/\nu)}` (the sandwich covariance of a fit
   with correlated residuals, for sensitivities that are smooth on the sampling scale).
   :math:`\chi^2/\nu` > ``misfit_chi2`` or :math:`\tau_r` > ``misfit_tau_ratio``
   :math:`\tau_{noise}` + ``misfit_tau_margin`` (the settings) gives status ``model_misfit``.
4. **Plausibility** (:func:`temperature_plausible`): an IVC temperature outside
   :data:`TEMPERATURE_BAND` or more than ``prior_sigmas`` prior sigmas from the prior
   gives ``implausible_temperature``.
5. **Degradation** (:func:`data_information_share`). The share of the information about
   the mass that came from the data,
   :math:`s = 1 - \sigma^2_{fit}/\sigma^2_{prior}` with :math:`\sigma_{prior}` the error of
   the prior-only ideal-gas estimate (intake-temperature prior and pegging only). Below
   ``min_information_share`` the fit is kept (it holds the prior and the fitted pegging
   offset) and its message says it is prior-dominated.
6. **Level** (:func:`intake_level_excess`): an IVC pressure above the engine file's intake
   pressure (plus a ram tolerance) is counted as a possible pegging error, since the
   compression shape cannot tell it from a hotter charge.

:func:`apply_error_budget` runs the steps on one fitted cycle (used by
:mod:`enclosed_mass.estimators.mle`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from ..models.closed_model import JACOBIAN_NAMES, NODE_SHAPE, PARAMETER_NAMES, ClosedModel, ModelParameters, closed_model, evaluate
from ..models.description import EngineSpec, Uncertainty
from .base import CycleEstimate, Diagnostics
from .noise import NoiseAssessment, assess_noise, correlation_time
from .posterior import joint_posterior, window_spread
from .settings import DEFAULT_SETTINGS, NumericalSettings

__all__ = [
    "description_models",
    "DescriptionModels",
    "mass_shift",
    "pinv_symmetric",
    "inflated_covariance",
    "Misfit",
    "misfit",
    "effective_sigma",
    "temperature_plausible",
    "data_information_share",
    "apply_error_budget",
    "prior_only_estimate",
    "Sensitivities",
    "TEMPERATURE_BAND",
    "intake_level_excess",
    "intake_excess_text",
    "PRESSURE_RATIO_BAND",
]

#: [K] physical band of a charge temperature at IVC
TEMPERATURE_BAND = (250.0, 600.0)
#: [-] band of the IVC pressure over the engine file's intake pressure: a charge below 0.15 x
#: (the virtual engine's most throttled point at a 1 bar file) or above 5 x (boost) implies a
#: charge temperature at the file's intake density far outside the physical band: a wrong
#: pressure unit (MPa read as bar, bar passed as Pa) or a wrong engine file
PRESSURE_RATIO_BAND = (0.15, 5.0)

LEVEL_DOUBT_NOTE = "the compression's polytropic shape puts the pressure level"
"""How the note of :func:`.ideal_gas.with_level_doubt` starts (a message part removed once the
level is corrected)."""


@njit(cache=True)
def _pinv_symmetric(a, rcond):
    # non-finite input: numpy's eigh gives NaN eigenvalues, which pass no cutoff (zero inverse)
    if not np.all(np.isfinite(a)):
        return np.zeros_like(a)
    w, v = np.linalg.eigh(a)
    cut = rcond * np.max(np.abs(w))
    inv = np.zeros_like(w)
    for i in range(w.size):
        if abs(w[i]) > cut:
            inv[i] = 1.0 / w[i]
    return (v * inv) @ v.T


def pinv_symmetric(a, rcond: float) -> np.ndarray:
    """Pseudo-inverse of a symmetric matrix, as ``np.linalg.pinv(a, rcond, hermitian=True)``
    (the same cutoff ``rcond * max|eigenvalue|``) from one ``eigh``, without its sorting
    (compiled: a few microseconds for the budget's small matrices)."""
    return _pinv_symmetric(np.ascontiguousarray(a, dtype=float), float(rcond))


@njit(cache=True)
def _information_kernel(j, sigma, prior):
    """Column norms ``d`` of the Jacobian (1 for a zero column), the data and prior information
    of the normalised unknowns and the pseudo-inverse of their sum."""
    return _weighted_information(j, j, sigma, prior)


@njit(cache=True)
def _weighted_information(j, jw, sigma, prior):
    """:func:`_information_kernel` of the sums over samples with quadrature weights: ``jw`` is
    ``j`` with each row times its sample's weight (``j`` itself: every sample once)."""
    k = j.shape[1]
    gram = np.ascontiguousarray(jw.T) @ j
    d = np.ones(k)
    for a in range(k):
        if gram[a, a] > 0:
            d[a] = math.sqrt(gram[a, a])
    f_data = np.empty((k, k))
    f_prior = np.zeros((k, k))
    for a in range(k):
        for b in range(k):
            f_data[a, b] = gram[a, b] / (d[a] * d[b]) / sigma**2
        f_prior[a, a] = prior[a] / d[a] ** 2
    return d, f_data, f_prior, _pinv_symmetric(f_data + f_prior, 1e-13)


def _information(jacobian, sigma, prior_information):
    j = np.ascontiguousarray(jacobian, dtype=float)
    prior = np.zeros(j.shape[1]) if prior_information is None else np.asarray(prior_information, dtype=float)
    return _information_kernel(j, float(sigma), np.ascontiguousarray(prior))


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
    j = np.asarray(jacobian, dtype=float)
    d, f_data, f_prior, fi = _information(j, sigma, prior_information)
    dp = np.asarray(delta_pressure, dtype=float)
    g = j.T @ dp / (d if dp.ndim == 1 else d[:, None]) / sigma**2
    return (fi @ g) / (d if g.ndim == 1 else d[:, None])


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
    d, f_data, f_prior, fi = _information(jacobian, sigma, prior_information)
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


#: (key of the [uncertainty] table, model parameter, relative) of the description quantities
#: that are parameters of the fit's own model: their terms perturb that parameter
_PARAMETER_QUANTITIES = (("cv_level", "cv_scale", True), ("heat_transfer_scale", "heat_transfer_scale", True),
                         ("pegging", "offset", False))
_EMPTY = np.empty(0)
_EMPTY_JACOBIAN = np.empty((0, len(JACOBIAN_NAMES)))
_HEAT_SCALE = PARAMETER_NAMES.index("heat_transfer_scale")
_BUDGET_KEYS = ("compression_ratio", "tdc_phase", "cv_level", "heat_transfer_scale", "wall_temperature", "pegging")
# fewer samples than this: every sample
_MIN_BUDGET_SAMPLES = 16


def _stacked(models):
    """The :meth:`ClosedModel.solver_arguments` of models on grids of one size and one node
    layout, stacked along a first axis (one row per model) for the budget's compiled kernel."""
    args = [m.solver_arguments() for m in models]
    nodes, gf, gb = args[0][2], args[0][10], args[0][11]
    if any(a[1].shape != args[0][1].shape or not np.array_equal(a[2], nodes) or not np.array_equal(a[10], gf)
           or not np.array_equal(a[11], gb) for a in args[1:]):
        raise ValueError("the description models must share the fit's grid, RK4 nodes and gas (description_models)")

    def stack(i):
        return np.ascontiguousarray(np.stack([a[i] for a in args]))
    return (stack(0), stack(1), nodes, *(stack(i) for i in range(3, 10)), gf, gb,
            np.array([a[12] for a in args], dtype=float))


@dataclass(frozen=True)
class DescriptionModels:
    """The perturbed models of the description terms on one grid, built once for every cycle.

    Attributes
    ----------
    pairs : dict of str -> (ClosedModel, ClosedModel), the models at the quantity plus and
        minus its one-sigma uncertainty (``compression_ratio``, ``tdc_phase``,
        ``wall_temperature``, where declared)
    nominal : ClosedModel, the fit's model at the budget's integration step: the terms of the
        quantities that are model parameters (cv level, heat transfer, pegging) and the
        Jacobians away from the fit come from it
    integration_step : float [rad], RK4 step of every model here
    samples : array of int or None, the fitted samples the models are evaluated on (None: all)
    weights : array or None, the quadrature weight of each of those samples [-] in the sums over
        the fitted samples (:func:`quadrature_subset`; None: 1 each)
    settings : NumericalSettings, the ``budget_sample_step`` these were built with and the
        ``budget_step_tolerance`` they are checked against
    """

    pairs: dict
    nominal: ClosedModel
    integration_step: float
    samples: np.ndarray | None = None
    weights: np.ndarray | None = None
    settings: NumericalSettings = DEFAULT_SETTINGS
    _stack: tuple | None = dataclasses.field(default=None, repr=False, compare=False)
    # the same models at a finer step, built when these are not accurate enough (:meth:`finer`)
    _fine: list = dataclasses.field(default_factory=list, repr=False, compare=False)
    _plans: dict = dataclasses.field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        if self._stack is None:
            models = [self.nominal, *(m for pair in self.pairs.values() for m in pair)]
            object.__setattr__(self, "_stack", _stacked(models))

    def finer(self, spec: EngineSpec, speed_rpm: float, theta, model: ClosedModel,
              uncertainty: Uncertainty | None = None) -> "DescriptionModels":
        """The same models at half the step (``model``'s step where that is not coarser), built once."""
        if not self._fine:
            step = 0.5 * self.integration_step
            own = model.integration_step if math.isfinite(model.integration_step) else 0.0
            self._fine.append(description_models(spec, speed_rpm, theta, model, uncertainty,
                                                 integration_step=step if step > 1.5 * own else None,
                                                 settings=self.settings))
        return self._fine[0]


def quadrature_subset(n: int, stride: int) -> tuple[np.ndarray, np.ndarray]:
    r"""Every ``stride``-th of ``n`` uniform samples and weights that give sums over all of them.

    Each sample :math:`i` is shared among the four kept samples around it with the weights of
    the cubic through them (Lagrange; one-sided at the ends, past the last kept sample as well),
    so that :math:`\sum_j w_j f(\theta_{k_j}) = \sum_i f(\theta_i)` exactly for a cubic
    :math:`f` and to :math:`O(h^4 f^{(4)})` for a smooth one; the weights sum to ``n``.

    Parameters
    ----------
    n : int [-], samples; stride : int [-], >= 1

    Returns
    -------
    (kept indices (m,), weights (m,) [-]); every sample with weight 1 when fewer than four
    would be kept
    """
    kept = np.arange(0, n, stride)
    if stride == 1 or kept.size < 4:
        return np.arange(n), np.ones(n)
    t = np.arange(n) / stride  # position in kept-sample units
    first = np.clip(np.floor(t).astype(int) - 1, 0, kept.size - 4)  # the cubic's first node
    w = np.zeros(kept.size)
    for a in range(4):
        basis = np.ones(n)
        for b in range(4):
            if b != a:
                basis *= (t - (first + b)) / (a - b)
        np.add.at(w, first + a, basis)
    return kept, w


def description_models(spec: EngineSpec, speed_rpm: float, theta, model: ClosedModel,
                       uncertainty: Uncertainty | None = None, *, integration_step: float | None = None,
                       settings: NumericalSettings = DEFAULT_SETTINGS) -> DescriptionModels:
    """The perturbed models of the description terms, built once for every cycle on one grid.

    Parameters
    ----------
    spec : EngineSpec, the description the fit used
    speed_rpm : float [rpm]
    theta : array (n,) [rad], the fitted samples
    model : ClosedModel, the fit's model on ``theta``
    uncertainty : Uncertainty, optional, default ``spec.uncertainty``
    integration_step : float [rad], optional, RK4 step of the perturbed models; default
        ``model``'s. A coarser step serves a smooth (motored) window at a fraction of the
        cost: the budget checks it against ``model`` at each fit (``settings.budget_step_tolerance``)
        and uses ``model``'s step where it is not accurate enough. With it the models are also
        evaluated on every n-th fitted sample only (steps of at most
        ``settings.budget_sample_step``), the budget's sums over the samples taken with the
        weights of :func:`quadrature_subset`.
    settings : NumericalSettings

    Returns
    -------
    DescriptionModels
    """
    u = uncertainty or spec.uncertainty
    theta = np.asarray(theta, dtype=float)
    gas, xr = model.gas, model.residual_fraction
    own = model.integration_step if math.isfinite(model.integration_step) else None
    step = own if integration_step is None else integration_step
    samples = weights = None
    if integration_step is not None and theta.size > 1:
        stride = max(1, int(math.floor(settings.budget_sample_step / (theta[1] - theta[0]) * (1 + 1e-9))))
        if theta.size // stride >= _MIN_BUDGET_SAMPLES and stride > 1:
            samples, weights = quadrature_subset(theta.size, stride)
            theta = theta[samples]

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
    nominal = model if integration_step is None else rebuilt(spec)
    return DescriptionModels(out, nominal, float(nominal.integration_step), samples, weights, settings)


@functools.lru_cache(maxsize=8)
def _pairs(spec, speed_rpm, grid, gas, residual_fraction, step, u):
    """The perturbed models of :func:`description_models` for a model of these arguments
    (``grid``: the angles' bytes), built once for every cycle and call that needs them."""
    th = np.frombuffer(grid, dtype=float)
    model = closed_model(spec, speed_rpm, th, gas=gas, residual_fraction=residual_fraction, integration_step=step)
    return description_models(spec, speed_rpm, th, model, u).pairs


def _as_description(models, spec, speed_rpm, theta, model, u) -> DescriptionModels:
    if models is None:  # the pairs depend on the model only through its gas, residual fraction and step
        step = model.integration_step if math.isfinite(model.integration_step) else None
        key = (spec, float(speed_rpm), np.asarray(theta, dtype=float).tobytes(), model.gas,
               float(model.residual_fraction), step, u)
        try:
            pairs = _pairs(*key)
        except TypeError:  # an engine description that cannot be hashed
            return description_models(spec, speed_rpm, theta, model, u)
        return DescriptionModels(pairs, model, float(model.integration_step))
    return models


def _coarser(desc: DescriptionModels, model: ClosedModel) -> bool:
    a, b = desc.integration_step, model.integration_step
    return math.isfinite(a) and a > (b if math.isfinite(b) else 0.0) * (1 + 1e-9)


class _Plan(NamedTuple):
    """How the terms of one point are computed (the same for every point and cycle), per
    quantity of ``_BUDGET_KEYS``: ``kind`` 0 not counted, 1 half difference of a pair of
    perturbed models (stack rows ``models[2 i]``, ``models[2 i + 1]``, first run ``first``),
    2 a parameter of the model (Jacobian column ``column``, -1: the offset; ``relative``:
    the step is ``size`` times the parameter's value, else ``size``). A named tuple: the
    compiled :func:`_budget_kernel` takes it as one argument."""

    kind: np.ndarray
    first: np.ndarray
    column: np.ndarray
    parameter: np.ndarray  # its index in PARAMETER_NAMES (the value of a relative step)
    relative: np.ndarray
    size: np.ndarray
    models: np.ndarray  # stack rows of a point's pair runs
    name_columns: np.ndarray  # JACOBIAN_NAMES column of each fitted name (-1: offset)
    scale_low: np.ndarray  # pair runs at the heat-transfer scale clipped to [low, high] (nan: as fitted)
    scale_high: np.ndarray
    parameters: bool  # a parameter quantity is counted: the nominal's Jacobian at the fit is needed


def _plan(desc: DescriptionModels, names, u) -> _Plan:
    cache_key = (tuple(names), u)
    plan = desc._plans.get(cache_key)
    if plan is not None:
        return plan
    pairs = list(desc.pairs)
    params = {key: (attr, rel) for key, attr, rel in _PARAMETER_QUANTITIES}
    kind, first, column, parameter, relative, size, models = [], [], [], [], [], [], []
    scale_low, scale_high = [], []
    for key in _BUDGET_KEYS:
        k, f, c, a, r, s = 0, -1, -1, -1, False, 0.0
        lo = hi = math.nan
        if key == "wall_temperature":
            # the wall term is the flux change h A dT_w: at the heat-transfer level the file
            # declares (1 +- its uncertainty), not at the fitted scale, which also absorbs the
            # model's other shape errors (about 4.5 on the independent Hohenberg plant, where the
            # term came out 3.2x the plant's one-sigma mass shift: studies.mismatch.budget_diagnosis)
            lo, hi = max(0.05, 1.0 - u.heat_transfer_scale), 1.0 + u.heat_transfer_scale
        if key in desc.pairs:
            q = pairs.index(key)
            k, f = 1, len(models)
            models += [1 + 2 * q, 2 + 2 * q]
        elif key in params and params[key][0] not in names and getattr(u, key) > 0:
            attr, r = params[key]
            k, s = 2, float(getattr(u, key))
            c = -1 if attr == "offset" else JACOBIAN_NAMES.index(attr)
            a = PARAMETER_NAMES.index(attr)
        kind.append(k)
        scale_low.append(lo)
        scale_high.append(hi)
        first.append(f)
        column.append(c)
        parameter.append(a)
        relative.append(r)
        size.append(s)
    name_columns = [-1 if n == "offset" else JACOBIAN_NAMES.index(n) for n in names]

    def ints(x):
        return np.array(x, dtype=np.int64)
    plan = _Plan(ints(kind), ints(first), ints(column), ints(parameter), np.array(relative, dtype=np.bool_),
                 np.array(size, dtype=float), ints(models), ints(name_columns), np.array(scale_low, dtype=float),
                 np.array(scale_high, dtype=float), 2 in kind)
    desc._plans[cache_key] = plan
    return plan


@njit(cache=True)
def _run(stack, m, x, p, t, jac, want_jacobian, no_nodes):
    """Model ``m`` of the stacked :meth:`ClosedModel.solver_arguments` at ``x`` into ``p`` (and ``jac``);
    ``no_nodes``: an empty (0, *NODE_SHAPE) array (the dense Jacobian, :func:`closed_model.evaluate`)."""
    theta, vol, nodes, nvol, ndvol, narea, mvol, mdvol, marea, k, gf, gb, coefficient = stack
    evaluate(x, theta[m], vol[m], nodes, nvol[m], ndvol[m], narea[m], mvol[m], mdvol[m], marea[m], k[m], gf, gb,
             coefficient[m], want_jacobian, p, t, jac, no_nodes)


class _AtFit(NamedTuple):
    """What :func:`_budget_kernel` takes of the fit, on the samples the budget's models run on."""

    jacobian: np.ndarray  # (n, k) [Pa / unit], dp/d(fitted unknowns) at the fit
    parameter_jacobian: np.ndarray  # (n, 8) [Pa / unit], dp/d(JACOBIAN_NAMES) of the fit's model (or (0, 8))
    pressure: np.ndarray  # (n,) [Pa], the fit's model pressure (or empty where not needed)
    weights: np.ndarray  # (n,) [-], quadrature weights of the samples in sums over every fitted one
    sigma: float  # [Pa], the fit's noise weight
    prior: np.ndarray  # (k,) [1/unit^2], the budget's diagonal prior information
    fit_prior: np.ndarray  # (k,) [1/unit^2], the fit's whole prior information (or empty)


class _BudgetOut(NamedTuple):
    """The arrays :func:`_budget_kernel` fills, one row per point (the fit, then each alternative)."""

    terms: np.ndarray  # (points, quantities) [kg]
    noise_var: np.ndarray  # (points,) [kg^2]
    columns: np.ndarray  # (points, quantities, n) [Pa]
    jacobians: np.ndarray  # (points, n, k) [Pa / unit]


@njit(cache=True)
def _budget_kernel(base, centre_row, check, stack, plan, at_fit, out):
    """The description terms of the points ``base`` (rows: parameter vectors, the first the fit)
    into ``terms`` [kg] (0 not counted, inf not finite), every model run here, point by point:
    ``stack`` the models' :func:`_stacked` arguments, ``plan`` a :class:`_Plan`, ``at_fit`` an
    :class:`_AtFit`, ``out`` a :class:`_BudgetOut` (each field named below as itself).

    Per point: the nominal model (stack row 0) with its Jacobian (at the fit only with
    ``centre_row`` 2; 1: its pressure only, 0: not run), then each counted quantity: the half
    difference of its pair of perturbed models (kind 1, stack rows ``models[first]``,
    ``models[first + 1]``) or ``size`` times the nominal's derivative by the parameter
    ``column`` (kind 2; relative: times the parameter's value), projected on the point's
    Jacobian (the fit's ``jac0``; elsewhere the nominal's ``name_columns``): the mass entry
    of (J^T J/sigma^2 + F_prior)^-1 J^T dp/sigma^2 (:func:`mass_shift`). At the fit the
    parameter quantities use ``jac0_full`` (dp/d(JACOBIAN_NAMES) of the fit's model) unless
    ``centre_row`` is 2. A pair with a finite ``scale_low``/``scale_high`` runs at the point's
    heat-transfer scale clipped to that range.

    With a non-empty ``fit_prior`` (the fit's whole diagonal prior information per unknown
    [1/unit^2]), ``noise_var[pt]`` of each point colder than the fit is the mass entry of
    (J^T J/sigma^2 + diag(fit_prior))^-1 there [kg^2] (the noise-and-prior variance at that
    point; NaN elsewhere).

    Every sum over the samples (J^T J, J^T dp) takes each sample with its quadrature weight
    ``weights`` (:func:`quadrature_subset`; ones: every fitted sample).

    Each point's pressure change of each counted quantity goes into ``columns[pt, q]`` [Pa] (NaN:
    not counted or not finite) and its Jacobian into ``jacobians[pt]`` [Pa / unit]: the columns
    of the joint posterior (:mod:`.posterior`).

    Returns the mass entries of F^-1 F_data F^-1 and F^-1 F_prior F^-1 of the fit's Jacobian
    (:func:`inflated_covariance` = their sum at inflation 1) [kg^2] and, with ``check``, the
    largest difference of the nominal's pressure at the fit from the fit's model pressure
    ``p_fit``, relative to its peak (inf if not finite)."""
    kind, first, column, parameter, relative, size = (plan.kind, plan.first, plan.column, plan.parameter,
                                                      plan.relative, plan.size)
    models, name_columns, scale_low, scale_high = plan.models, plan.name_columns, plan.scale_low, plan.scale_high
    jac0, jac0_full, p_fit, weights, sigma, prior, fit_prior = at_fit
    terms, noise_var, columns, jacobians = out
    n_points = base.shape[0]
    n = jac0.shape[0]
    kk = jac0.shape[1]
    up = np.empty(n)
    down = np.empty(n)
    dp = np.empty(n)
    p = np.empty(n)
    t = np.empty(n)
    jac = np.empty((n, 8))
    none = np.empty((1, 8))  # the Jacobian argument of the pressure-only runs
    no_nodes = np.empty((0, NODE_SHAPE[0], NODE_SHAPE[1]))
    j = np.empty((n, kk))
    jw = np.empty((n, kk))  # the point's Jacobian, rows times their weights
    g = np.empty((kind.size, kk))
    index = np.empty(kind.size, dtype=np.int64)
    c_data = c_prior = math.nan
    err = 0.0
    for pt in range(n_points):
        x = base[pt]
        # np.int64 and np.bool_, not literals: each literal value compiles the model kernels once more
        if pt > 0 or centre_row == 2:
            _run(stack, np.int64(0), x, p, t, jac, np.bool_(True), no_nodes)
        elif centre_row == 1:
            _run(stack, np.int64(0), x, p, t, none, np.bool_(False), no_nodes)
        if pt == 0:
            jm = jac0
            jp = p if centre_row == 2 else p_fit
            jf = jac if centre_row == 2 else jac0_full
            if check:
                peak = 0.0
                for i in range(n):
                    e = abs(p[i] - p_fit[i])
                    err = max(err, e) if math.isfinite(e) else math.inf
                    peak = max(peak, abs(p_fit[i]))
                err = err / peak if peak > 0 else math.inf
        else:
            for i in range(n):
                for c in range(kk):
                    col = name_columns[c]
                    j[i, c] = (1.0 if math.isfinite(p[i]) else math.nan) if col < 0 else jac[i, col]
            jm, jp, jf = j, p, jac
        for i in range(n):
            for c in range(kk):
                jw[i, c] = jm[i, c] * weights[i]
                jacobians[pt, i, c] = jm[i, c]
        d, f_data, f_prior, fi = _weighted_information(jm, jw, sigma, prior)
        noise_var[pt] = math.nan
        if pt > 0 and fit_prior.size > 0 and x[1] < base[0, 1]:  # only the colder points are used
            dn, _, _, fin = _weighted_information(jm, jw, sigma, fit_prior)
            noise_var[pt] = fin[0, 0] / dn[0] ** 2
        if pt == 0:
            row = fi[0]
            c_data = (row @ f_data @ row) / d[0] ** 2
            c_prior = (row @ f_prior @ row) / d[0] ** 2
        m = 0
        for q in range(kind.size):
            terms[pt, q] = 0.0
            columns[pt, q, :] = math.nan
            if kind[q] == 0:
                continue
            if kind[q] == 1:
                xq = x
                if math.isfinite(scale_low[q]):
                    xq = x.copy()
                    xq[_HEAT_SCALE] = min(max(x[_HEAT_SCALE], scale_low[q]), scale_high[q])
                _run(stack, models[first[q]], xq, up, t, none, np.bool_(False), no_nodes)
                _run(stack, models[first[q] + 1], xq, down, t, none, np.bool_(False), no_nodes)
                step = 0.5
            else:  # sigma_q dp/dq: the exact sensitivity of the model
                step = size[q] * x[parameter[q]] if relative[q] else size[q]
            if kind[q] == 1:
                for i in range(n):
                    dp[i] = step * (up[i] - down[i])
            elif column[q] < 0:
                for i in range(n):
                    dp[i] = step * (1.0 if math.isfinite(jp[i]) else math.nan)
            else:
                for i in range(n):
                    dp[i] = step * jf[i, column[q]]
            if np.all(np.isfinite(dp)):
                g[m] = dp @ jw
                index[m] = q
                m += 1
                columns[pt, q, :] = dp
            else:
                terms[pt, q] = math.inf
        for a in range(m):  # J^T dp of the normalised unknowns, then the mass entry of F^-1 g
            s = 0.0
            for c in range(kk):
                s += fi[0, c] * (g[a, c] / d[c] / sigma**2)
            terms[pt, index[a]] = abs(s / d[0])
    return c_data, c_prior, err


def _budgets(spec, speed_rpm, theta, model, fit, names, sigma, prior, u, jacobian, desc, alternatives,
             model_pressure=None, parameter_jacobian=None, fit_prior=None):
    """The description terms at ``fit`` (Jacobian ``jacobian``, optionally the fit's model's
    dp/d(JACOBIAN_NAMES) ``parameter_jacobian``) and at each of ``alternatives`` ((mass [kg],
    IVC temperature [K]) in place of the fit's; the nominal's Jacobian there), every model run
    in one compiled call; returns the terms (a dict per point, None where the information
    cannot be inverted) and the mass entries of the fit's F^-1 F_data F^-1 and F^-1 F_prior
    F^-1 [kg^2], and with ``fit_prior`` (the fit's diagonal prior information [1/unit^2]) the
    mass entry of the noise-and-prior covariance at each alternative colder than the fit (NaN
    at the others and where not counted) [kg^2]. Description models at a coarser step than ``model`` are checked at the fit:
    when their pressure differs from the fit's model by more than their
    ``settings.budget_step_tolerance`` of the peak, the same is done at half their step (down to ``model``'s)."""
    plan = _plan(desc, names, u)
    coarse = _coarser(desc, model)
    base = np.empty((1 + len(alternatives), len(PARAMETER_NAMES)))
    base[:] = fit.vector(PARAMETER_NAMES)
    for i, (m_alt, t_alt) in enumerate(alternatives):
        base[1 + i, :2] = m_alt, t_alt
    terms = np.zeros((base.shape[0], len(_BUDGET_KEYS)))
    full = parameter_jacobian is not None
    if coarse or (plan.parameters and full):
        p_fit = model.pressure(fit) if model_pressure is None else np.ascontiguousarray(model_pressure, dtype=float)
    else:
        p_fit = _EMPTY
    centre_row = 2 if plan.parameters and not full else (1 if coarse else 0)
    jac0 = np.asarray(jacobian, dtype=float)
    jac0_full = np.asarray(parameter_jacobian, dtype=float) if full else _EMPTY_JACOBIAN
    if desc.samples is not None:  # the models run on a subset of the fitted samples
        jac0 = jac0[desc.samples]
        jac0_full = jac0_full[desc.samples] if full else jac0_full
        p_fit = p_fit[desc.samples] if p_fit.size else p_fit
    weights = desc.weights if desc.weights is not None else np.ones(jac0.shape[0])
    jac0 = np.ascontiguousarray(jac0)
    jac0_full = np.ascontiguousarray(jac0_full)
    p_fit = np.ascontiguousarray(p_fit)
    noise_var = np.full(base.shape[0], math.nan)
    fit_prior = _EMPTY if fit_prior is None else np.ascontiguousarray(fit_prior, dtype=float)
    columns = np.empty((base.shape[0], len(_BUDGET_KEYS), jac0.shape[0]))
    jacobians = np.empty((base.shape[0], jac0.shape[0], jac0.shape[1]))
    try:
        c_data, c_prior, err = _budget_kernel(
            base, centre_row, coarse, desc._stack, plan,
            _AtFit(jac0, jac0_full, p_fit, weights, float(sigma), prior, fit_prior),
            _BudgetOut(terms, noise_var, columns, jacobians))
    except np.linalg.LinAlgError:
        if not alternatives:
            raise
        # an alternative whose information cannot be inverted is not counted (the centre's error raises)
        out, c, _, sens = _budgets(spec, speed_rpm, theta, model, fit, names, sigma, prior, u, jacobian, desc, [],
                                   model_pressure, parameter_jacobian)
        return out + [None] * len(alternatives), c, [math.nan] * len(alternatives), sens
    if coarse and not err <= desc.settings.budget_step_tolerance:
        return _budgets(spec, speed_rpm, theta, model, fit, names, sigma, prior, u, jacobian,
                        desc.finer(spec, speed_rpm, theta, model, u), alternatives, model_pressure,
                        parameter_jacobian, fit_prior)
    sens = Sensitivities(columns, jacobians, desc.samples, weights)
    return ([dict(zip(_BUDGET_KEYS, terms[i].tolist())) for i in range(base.shape[0])], (c_data, c_prior),
            noise_var[1:].tolist(), sens)


@dataclass(frozen=True)
class Sensitivities:
    """What the budget's models give the joint posterior (:mod:`.posterior`), per point (the
    fit, then each temperature alternative).

    Attributes
    ----------
    columns : array (points, quantities, n) [Pa], the pressure change of each quantity of
        ``_BUDGET_KEYS`` at its declared one sigma (NaN: not counted)
    jacobians : array (points, n, k) [Pa / unit], dp/d(fitted unknowns)
    samples : array of int or None, the fitted samples these rows are (None: all)
    weights : array (n,) [-], their quadrature weights in sums over every fitted sample
    """

    columns: np.ndarray
    jacobians: np.ndarray
    samples: np.ndarray | None
    weights: np.ndarray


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


def misfit(residuals, noise: NoiseAssessment, n_parameters: int, sigma_fit: float,
           settings: NumericalSettings = DEFAULT_SETTINGS) -> Misfit:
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
    settings : NumericalSettings, its ``misfit_chi2``, ``misfit_tau_ratio`` and
        ``misfit_tau_margin`` set the verdict

    Returns
    -------
    Misfit
    """
    r = np.ascontiguousarray(residuals, dtype=float)
    dof = max(1, r.size - int(n_parameters))
    ss = float(r @ r)
    chi2 = ss / (dof * noise.sigma**2) if noise.sigma > 0 else math.inf
    tau_r = correlation_time(r)
    tau_n = noise.correlation_time if math.isfinite(noise.correlation_time) else 1.0
    inflation = math.sqrt(max(1.0, ss * tau_r / (dof * sigma_fit**2)))
    bad = ((not math.isfinite(chi2)) or chi2 > settings.misfit_chi2
           or tau_r > settings.misfit_tau_ratio * tau_n + settings.misfit_tau_margin)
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
    return float(math.sqrt(correlation_time(r) * float(r @ r) / dof))


def temperature_plausible(temperature_ivc: float, prior_temperature: float | None = None,
                          prior_temperature_std: float | None = None, *, pressure_ivc: float | None = None,
                          intake_pressure: float | None = None,
                          settings: NumericalSettings = DEFAULT_SETTINGS) -> tuple[bool, str]:
    r"""Whether a fitted IVC temperature [K] is physical and consistent with its prior [K].

    Three checks: :math:`T_{IVC}` within :data:`TEMPERATURE_BAND`; within
    ``settings.prior_sigmas`` prior sigmas of the prior; and the temperature that the IVC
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
    settings : NumericalSettings

    Returns
    -------
    (bool, str): the verdict and, when False, why
    """
    lo, hi = TEMPERATURE_BAND
    if not (lo <= temperature_ivc <= hi):
        return False, f"IVC temperature {temperature_ivc:.0f} K outside the physical band {lo:.0f}-{hi:.0f} K"
    if prior_temperature is not None and prior_temperature_std:
        z = (temperature_ivc - prior_temperature) / prior_temperature_std
        if abs(z) > settings.prior_sigmas:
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


def intake_excess_text(pressure_ivc: float, intake_pressure: float, settings: NumericalSettings) -> str:
    """The IVC level above the intake pressure, for a message: ``"+12 %, tolerance 10 %"``."""
    return (f"+{100 * (pressure_ivc / intake_pressure - 1):.2g} %, tolerance "
            f"{100 * settings.intake_level_tolerance:g} %")


def intake_level_excess(pressure_ivc: float, intake_pressure: float | None,
                        settings: NumericalSettings = DEFAULT_SETTINGS) -> float:
    r"""Relative mass uncertainty [-] from an IVC pressure above the intake pressure.

    With the intake valve open until IVC the charge is near the manifold pressure. A level
    :math:`p_{IVC}` above :math:`(1 + t)\,p_{im}` (``settings.intake_level_tolerance`` :math:`t`)
    is either a pegging error or a charge the engine file does not describe (hot, late IVC);
    the compression shape cannot tell a pegging error from a hot charge (a hot charge with
    more wall heat lowers the polytropic exponent as a positive offset does). The excess is
    therefore counted as a possible pegging error, one sigma:

    .. math:: \frac{\delta m}{m} = \frac{\max(0,\; p_{IVC} - (1 + t)\,p_{im})}{p_{IVC}}

    Parameters
    ----------
    pressure_ivc : float [Pa], absolute IVC pressure (offset removed)
    intake_pressure : float [Pa] or None, the engine file's intake pressure
    settings : NumericalSettings

    Returns
    -------
    float [-], 0 when the level is consistent (or no intake pressure is known)
    """
    if not intake_pressure or not (pressure_ivc > 0):
        return 0.0
    return float(max(0.0, pressure_ivc - (1.0 + settings.intake_level_tolerance) * intake_pressure) / pressure_ivc)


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
                       noise_pressure, fallback=None, jacobian=None,
                       description: DescriptionModels | None = None, nuisance_at_bound: tuple = (),
                       model_pressure=None, noise: NoiseAssessment | None = None,
                       parameter_jacobian=None, fit_prior_information=None,
                       white_sigma: float | None = None, optimum: bool = True,
                       settings: NumericalSettings = DEFAULT_SETTINGS) -> CycleEstimate:
    r"""The post-fit step of a model-based estimator: one fitted cycle to its final estimate.

    Standard error

    .. math:: \sigma_m = \sqrt{(f\,\sigma_{m,noise})^2 + \sum_q \delta\hat m_q^2}

    (:func:`misfit` inflation :math:`f`, the description terms :math:`\delta\hat m_q`, each the largest
    over the fitted IVC temperature +- its standard error at the same pressure level, and the
    :func:`intake_level_excess` term ``intake_level``); then ``implausible_temperature``,
    ``model_misfit`` or the fit. A nuisance parameter on its box bound is named in the message
    (and ``nuisance_at_bound``): the model needs a value outside its range, the mass absorbs
    the rest. On plants drawn from the declared description uncertainty (tests) such cycles
    are covered by the budget like the others, so they keep their number.

    When the data's information share (against the prior-only, pegged ideal-gas estimate
    ``fallback``) is below ``settings.min_information_share`` the fit is kept (it contains the
    prior and its fitted pegging offset) and the message says it is prior-dominated, with
    the share. Replacing it by the ideal-gas estimate was measured worse on the mismatch
    bench (filtered data) and on the shared-code plant (closed window RMS 3.5 -> 6.6 %); the
    ideal-gas value pegged with the fitted offset is kept in ``pegged_ideal_gas_mass``.

    Parameters
    ----------
    spec : EngineSpec, the description the fit used
    speed_rpm : float [rpm]
    model : ClosedModel, the fit's model on ``theta``
    fit : ModelParameters, the optimum
    names : sequence of str, fitted parameters (first: mass)
    sigma : float [Pa], the fit's noise weight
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
    description : DescriptionModels, optional, :func:`description_models` for ``theta`` (built
        if None)
    model_pressure : array (n,) [Pa], optional, the model pressure at ``fit`` (e.g. the fit's
        own; computed if None)
    noise : NoiseAssessment, optional, :func:`assess_noise` of ``noise_pressure`` (computed if None)
    parameter_jacobian : array (n, 8) [Pa / unit], optional, dp/d(``closed_model.JACOBIAN_NAMES``)
        of ``model`` at ``fit`` (e.g. the compiled fit's own): the terms of the quantities that are
        model parameters (cv level, heat transfer, pegging) at the fit come from it (computed if None)
    fit_prior_information : array (k,) [1/unit^2], optional, the fit's whole diagonal prior
        information per unknown of ``names`` (0: none). Given, the noise-and-prior term is the
        larger of ``mass_standard_error`` and the Fisher standard error at the IVC temperature
        one standard error lower (mass :math:`m T/T'`, the same pressure level) with these
        priors, the rule of the description terms applied to it: the term varies across the
        range as :math:`m\,\sigma_T/T`, so a cycle whose prior sits high reads a low mass with
        an error linearised where it is smallest (the Kalman filters' smoother; without this
        they gave 5 confident wrong numbers each on the mismatch bench, with it 1)

    white_sigma : float [Pa], optional, the white noise level (with its floor) the fit started from,
        before a reweighting to the residuals' level: the reference of the model-error note
    optimum : bool, ``fit`` is the optimum of its weighted least squares (with its priors): the
        joint posterior's step starts from its vanishing gradient (:mod:`.posterior`); False
        (a filter's own estimate): the posterior's variance without a step
    settings : NumericalSettings, the thresholds of the noise flag, the misfit, the joint-or-fixed
        choice, the window spread, the plausibility and the messages (the description models'
        own ``budget_sample_step`` and ``budget_step_tolerance`` where ``description`` is given)

    Steps: the temperature alternatives (:func:`_temperature_alternatives`), the description terms
    (:func:`_budgets`) and the consider error (:func:`_consider`), the joint posterior and its
    window spread (:func:`_joint`), the joint-or-fixed choice (:func:`_choose`) or, where the data
    weight passes ``settings.joint_misfit_limit`` x the white noise (model-form error), the fit's
    level at the IVC-temperature prior (:func:`_at_prior_temperature`), the reported
    estimate (:func:`_reported`), the prior-only reference (:func:`_prior_reference`), the
    plausibility, the notes and the outcome (:func:`_outcome`).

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
    names = list(names)
    u = spec.uncertainty
    noise = assess_noise(noise_pressure, settings) if noise is None else noise
    p_fit = model.pressure(fit) if model_pressure is None else np.asarray(model_pressure, dtype=float)
    resid = np.asarray(pressure, dtype=float) - p_fit
    mis = misfit(resid, noise, len(names), sigma, settings)
    jac = model.sensitivities(fit, names) if jacobian is None else jacobian
    prior = _prior_information(names, prior_temperature_std, prior_mass_std)
    alternatives = _temperature_alternatives(fit, diagnostics.extras.get("temperature_ivc_std", 0.0))
    desc = _as_description(description, spec, speed_rpm, theta, model, u)
    terms, parts, noise_alt, sens = _budgets(spec, speed_rpm, theta, model, fit, names, sigma, prior, u, jac, desc,
                                             alternatives, p_fit, parameter_jacobian, fit_prior_information)
    consider = _consider(terms, parts, noise_alt, alternatives, float(fit.mass), mass_standard_error, mis.inflation)
    joint_prior = prior if fit_prior_information is None else np.asarray(fit_prior_information, dtype=float)
    post, var_alt, spread = _joint(sens, theta, resid if optimum else None, jac, sigma, mis.inflation, noise.sigma,
                                   joint_prior, [m for m, _ in alternatives], float(fit.mass),
                                   settings.window_spread_share)
    white = max(noise.sigma, float(white_sigma or 0.0))
    ratio = sigma * mis.inflation / white if white > 0 else math.inf
    if ratio > settings.joint_misfit_limit and prior_temperature is not None and prior_temperature_std:
        choice = _at_prior_temperature(fit, names, post, consider.total, prior_temperature, prior_temperature_std)
    else:
        choice = _choose(post, var_alt, consider.total, len(names), optimum, settings)
    rep = _reported(fit, names, p_fit, choice, post, spread, consider, noise.sigma / sigma,
                    spec.boundary.intake_pressure, settings)
    budget = {**consider.budget, "intake_level": rep.level}
    diag.update({f"budget_{k}": v for k, v in budget.items()})
    diag.update(_budget_diagnostics(consider, choice, rep, mis, noise, float(fit.mass), sigma))
    for i, q in enumerate(post.quantities):  # the description quantities the data informed, in sigmas
        diag[f"joint_{_BUDGET_KEYS[q]}"] = float(choice.step[len(names) + i])
    fallback = _prior_reference(fallback, fit, names, diag, mis.inflation, u.pegging)
    share = data_information_share(rep.standard_error, fallback.standard_error) if fallback is not None else 1.0
    diag["data_information_share"] = share
    if fallback is not None:
        p_fb = getattr(fallback.diagnostics, "pressure_ivc", math.nan)
        diag["pegged_ideal_gas_mass"] = float(fallback.mass * (1.0 - fit.offset / p_fb)) if p_fb > 0 else math.nan

    plausible, why = temperature_plausible(rep.temperature_ivc, prior_temperature, prior_temperature_std,
                                           pressure_ivc=rep.pressure_ivc, intake_pressure=spec.boundary.intake_pressure,
                                           settings=settings)
    if not plausible:
        return CycleEstimate(math.nan, math.nan, "implausible_temperature", math.nan, math.nan, window, method,
                             dataclasses.replace(diagnostics, extras=diag), why)
    diag["sigma_white"] = white
    if nuisance_at_bound:
        diag["nuisance_at_bound"] = ",".join(n for n, _, _ in nuisance_at_bound)
    notes = _model_error_notes(rep, choice, mis, sigma * mis.inflation, white, settings)
    notes += _bound_and_level_notes(rep, nuisance_at_bound, spec.boundary.intake_pressure, settings)
    return _outcome(rep, fallback, share, notes, noise.filtered, window, method, diagnostics, diag, settings)


def _temperature_alternatives(fit: ModelParameters, temperature_std) -> list:
    """(mass [kg], IVC temperature [K]) at the fitted IVC temperature -+ its standard error
    ``temperature_std`` [K] at the same pressure level (``m T`` fixed), where within
    :data:`TEMPERATURE_BAND`.

    The budget's terms are linearised at the fitted state, whose IVC temperature is uncertain by
    its standard error (mostly the prior's); they vary strongly across it (the compression-ratio
    term by about 2x per 40 K), so each is taken at its largest over this range.
    """
    t_se = float(temperature_std or 0.0)
    alternatives = []
    if t_se > 0 and math.isfinite(t_se):
        for dt in (-t_se, t_se):
            t_alt = float(fit.temperature_ivc) + dt
            if TEMPERATURE_BAND[0] <= t_alt <= TEMPERATURE_BAND[1]:
                alternatives.append((fit.mass * fit.temperature_ivc / t_alt, t_alt))
    return alternatives


@dataclass(frozen=True)
class _Consider:
    """The fixed-description ("consider") error of a fit, kept as a diagnostic: the joint
    posterior replaces it where its model holds (:func:`_choose`)."""

    budget: dict  # description terms, each its largest over the temperature alternatives [kg]
    fisher: float  # noise-and-prior standard error, its largest at the colder end [kg]
    noise: float  # the same with the misfit inflation on the data part [kg]
    total: float  # noise and description terms in quadrature [kg]
    data_part: float  # the mass entry of F^-1 F_data F^-1 at the fit [kg^2]


def _consider(terms, parts, noise_alt, alternatives, mass: float, mass_standard_error: float,
              inflation: float) -> _Consider:
    """:class:`_Consider` from the :func:`_budgets` of a fit of mass ``mass`` [kg] and its
    temperature ``alternatives``, its Fisher ``mass_standard_error`` [kg] and misfit ``inflation`` [-]."""
    budget, *others = terms
    budget = dict(budget)
    for var in noise_alt:  # the colder end only: the larger mass and error
        if var > 0:
            mass_standard_error = max(mass_standard_error, math.sqrt(var))
    for (m_alt, _), other in zip(alternatives, others):
        if other is None:
            continue
        for k, v in other.items():
            budget[k] = max(budget[k], v * mass / m_alt)
    data_part, prior_part = parts
    c1 = data_part + prior_part
    cf = inflation**2 * data_part + prior_part
    se_noise = mass_standard_error * math.sqrt(cf / c1) if c1 > 0 else inflation * mass_standard_error
    total = math.sqrt(se_noise**2 + sum(v**2 for v in budget.values()))
    return _Consider(budget, float(mass_standard_error), se_noise, total, data_part)


@dataclass(frozen=True)
class _Reported:
    """The estimate a cycle reports and its errors, before the plausibility and prior checks."""

    mass: float  # [kg]
    temperature_ivc: float  # [K]
    pressure_ivc: float  # the fitted absolute IVC pressure [Pa]
    level: float  # intake-level term [kg]
    spread: float  # window-spread model error [kg] (0 where not measured)
    standard_error: float  # [kg]
    cycle_standard_error: float  # its part independent between cycles [kg]


def _reported(fit: ModelParameters, names, p_fit, choice: _Choice, post, spread: float, consider: _Consider,
              noise_ratio: float, intake_pressure, settings: NumericalSettings) -> _Reported:
    """The fit moved by the chosen step, with the intake-level and window-spread terms in its
    error; ``noise_ratio`` [-] is the white noise over the fit's weight."""
    step = choice.step
    mass = float(fit.mass + step[0])
    t_ivc = float(fit.temperature_ivc + step[1]) if len(names) > 1 else float(fit.temperature_ivc)
    offset = float(fit.offset + step[names.index("offset")]) if "offset" in names else float(fit.offset)
    p_ivc = float(p_fit[0] - offset)
    level = float(mass) * intake_level_excess(p_ivc, intake_pressure, settings)
    spread = spread if math.isfinite(spread) else 0.0
    se = math.sqrt(choice.variance + level**2 + spread**2) if choice.variance >= 0 else math.nan
    # the choice between the joint and the fixed-description estimate is made per cycle: where it
    # falls on the fixed one, their disagreement is a per-cycle error too
    cycle_var = (post.cycle_variance if choice.joint
                 else consider.data_part * noise_ratio**2 + choice.disagreement**2 + choice.switch**2)
    se_cycle = min(math.sqrt(max(cycle_var, 0.0)), se) if math.isfinite(cycle_var) else math.nan
    return _Reported(mass, t_ivc, p_ivc, level, spread, float(se), se_cycle)


def _budget_diagnostics(consider: _Consider, choice: _Choice, rep: _Reported, mis: Misfit, noise: NoiseAssessment,
                        fit_mass: float, sigma: float) -> dict:
    """The budget's numbers for the result's diagnostics (a fit of mass ``fit_mass`` [kg]
    weighted with ``sigma`` [Pa])."""
    return {"standard_error_fisher": consider.fisher, "standard_error_noise": float(consider.noise),
            "standard_error_consider": float(consider.total), "standard_error_total": rep.standard_error,
            "standard_error_cycle": float(rep.cycle_standard_error), "joint_mass_shift": float(choice.step[0]),
            "joint_hausman": float(math.sqrt(choice.hausman)), "joint_largest_step": choice.largest_step,
            "joint": float(choice.joint), "temperature_at_prior": float(choice.at_prior),
            "model_error_disagreement": choice.disagreement,
            "model_error_window": rep.spread, "fit_mass": fit_mass, "sigma_weight": float(sigma * mis.inflation),
            "misfit_inflation": mis.inflation, "chi2_per_dof": mis.chi2_per_dof,
            "residual_correlation_time": mis.residual_correlation_time,
            "noise_correlation_time": mis.noise_correlation_time, "noise_sigma_highpass": noise.sigma,
            "difference_lag1": noise.difference_lag1, "filtered": noise.filtered,
            "pressure_ivc_fit": rep.pressure_ivc}


def _prior_reference(fallback, fit: ModelParameters, names, diag: dict, inflation: float,
                     pegging: float) -> CycleEstimate | None:
    """The prior-only estimate the fit is measured against (None: none, or not ok), pegged with the
    fit's offset where the fit has one (:func:`_pegged`, its std times the misfit ``inflation``;
    the declared ``pegging`` [Pa] without one)."""
    if fallback is None or not fallback.ok:
        return None
    if "offset" not in names:
        return fallback
    off_std = diag.get("offset_std", diag.get("smoothed_offset_std", math.nan))
    off_std = float(off_std) * inflation if off_std is not None and math.isfinite(off_std) else pegging
    out = _pegged(fallback, float(fit.offset), off_std, pegging, diag)
    if "prior_only_pegged_offset" not in diag and "level_doubt" in fallback.diagnostics:
        diag["prior_only_level_doubt"] = float(fallback.diagnostics["level_doubt"])
    return out


def _model_error_notes(rep: _Reported, choice: _Choice, mis: Misfit, sigma_weight: float, white: float,
                       settings: NumericalSettings) -> list:
    """The message's notes on the model error counted in the standard error: the window spread,
    the joint and fixed fits' disagreement, a data weight ``sigma_weight`` [Pa] above the white
    noise ``white`` [Pa] by ``settings.model_error_note``."""
    notes = []
    if rep.spread > 0.3 * rep.standard_error:
        notes.append(f"model error counted: the mass moves by {rep.spread * 1e6:.3g} mg beyond the noise when the "
                     "window loses its last third")
    if choice.disagreement > 0.1 * rep.standard_error:
        notes.append(f"model error counted: the fit and its joint fit with the declared description differ by "
                     f"{choice.disagreement * 1e6:.3g} mg ({math.sqrt(choice.hausman):.2g} x their expected spread)")
    if choice.at_prior:
        notes.append("the IVC temperature held at its prior: under this model error the compression's shape "
                     "does not tell it; the mass is the fit's pressure level at it")
    if sigma_weight > settings.model_error_note * white:
        notes.append(f"model error counted: the residuals' low-frequency level {sigma_weight * 1e-5:.2g} bar "
                     f"is {sigma_weight / white:.2g} x the noise {white * 1e-5:.2g} bar (correlated over "
                     f"{mis.residual_correlation_time:.3g} samples), the data weighted with it")
    return notes


def _bound_and_level_notes(rep: _Reported, nuisance_at_bound, intake_pressure: float,
                           settings: NumericalSettings) -> list:
    """The message's notes on nuisance parameters on their box bounds and on an IVC pressure above
    the intake pressure ``intake_pressure`` [Pa]."""
    notes = []
    if nuisance_at_bound:
        notes.append(" and ".join(f"{n} ended on its bound ({lo:g}..{hi:g})" for n, lo, hi in nuisance_at_bound)
                     + ": the model needs a value outside its range; the mass absorbs the rest, within the "
                       "description budget")
    if rep.level > 0:
        notes.append(f"IVC pressure {rep.pressure_ivc * 1e-5:.3g} bar is above the intake pressure "
                     f"{intake_pressure * 1e-5:.3g} bar ({intake_excess_text(rep.pressure_ivc, intake_pressure, settings)}):"
                     " a pegging error or a hotter charge, which the compression shape cannot tell apart; counted in "
                     f"the error ({100 * rep.level / rep.mass:.2g} %)")
    return notes


def _outcome(rep: _Reported, fallback: CycleEstimate | None, share: float, notes: list, filtered: bool, window,
             method: str, diagnostics: Diagnostics, diag: dict, settings: NumericalSettings) -> CycleEstimate:
    """The cycle's result: the fit, or the prior-only estimate ``fallback`` where the fit adds
    nothing to it (or has no finite error), else ``model_misfit``; the diagnostics are
    ``diagnostics`` with the extras ``diag``, ``share`` [-] is the data's information share."""
    mass, se = rep.mass, rep.standard_error

    def typed():
        return dataclasses.replace(diagnostics, extras=diag)

    if not (math.isfinite(se) and math.isfinite(mass) and mass > 0):
        if fallback is not None:
            return prior_only_estimate(fallback, method, "; ".join(["the engine description's uncertainty could "
                                       "not be propagated through the fit", *notes]), typed())  # no fit mass
        return CycleEstimate(math.nan, math.nan, "model_misfit", math.nan, math.nan, window, method, typed(),
                             "the engine description's uncertainty could not be propagated")
    if fallback is not None and not se < fallback.standard_error:
        return prior_only_estimate(fallback, method, "; ".join([
            f"the fit adds nothing to the IVC-temperature and pegging priors (fit {mass * 1e6:.4g} +- "
            f"{se * 1e6:.2g} mg against +- {fallback.standard_error * 1e6:.2g} mg)", *notes]), typed(),
            fit_mass=mass)
    if fallback is not None and share < settings.min_information_share:
        notes = [*notes, f"prior-dominated: the data add little to the IVC-temperature and pegging priors "
                         f"(information share {share:.2f} < {settings.min_information_share:g})"]
    if filtered:
        notes = [*notes, "filtered or correlated data: noise from the residual correlation"]
    diag["estimate_source"] = method
    return CycleEstimate(mass, float(se), "ok", rep.temperature_ivc, math.nan, window, method, typed(),
                         "; ".join(notes), cycle_standard_error=rep.cycle_standard_error)


@dataclass(frozen=True)
class _Choice:
    """The estimate a cycle reports: the joint posterior's, or the fixed-description fit's."""

    step: np.ndarray  # from the fit [SI, sigmas] (zeros: the fixed fit)
    variance: float  # of the mass [kg^2]
    joint: bool
    hausman: float  # the joint step over its expected spread, squared [-]
    largest_step: float  # of a declared quantity [sigmas]
    disagreement: float  # [kg], the two estimates' difference where the joint one is rejected
    switch: float = 0.0  # [kg], from the joint estimate, of an estimate chosen per cycle (a per-cycle error)
    at_prior: bool = False  # the IVC temperature held at its prior (model-form error)


def _at_prior_temperature(fit: ModelParameters, names, post, se_consider: float, prior_temperature: float,
                          prior_temperature_std: float) -> _Choice:
    r"""The estimate of a cycle whose residuals are model-form error: the fit's pressure level at the
    IVC-temperature prior, :math:`m' = m\,T/T_{prior}`, standard error the larger of the fixed fit's
    consider error and the prior's own part :math:`m'\sigma_T/T_{prior}`.

    A discrepancy the model does not describe is confounded with every parameter that shapes
    the trace (Brynjarsdottir and O'Hagan 2014): the declared quantities (the joint posterior's
    step) and the IVC temperature, which the data inform only through the compression's fine
    shape (the temperature dependence of :math:`c_v` and of the wall heat). Measured on the
    independent plant's mean cycles, CI, HCCI and unpegged classes: the joint step moved the
    compression ratio by -1 to -1.6 sigmas on every class (mass +2 to +5 %) and the fitted
    temperature by +8 K on average at 0.25 deg; the fit's pressure level is what the data do tell.
    """
    step = np.zeros_like(post.step)
    mass = float(fit.mass) * float(fit.temperature_ivc) / prior_temperature
    step[0] = mass - float(fit.mass)
    if "temperature_ivc" in names:
        step[list(names).index("temperature_ivc")] = prior_temperature - float(fit.temperature_ivc)
    var = max(se_consider**2, (mass * prior_temperature_std / prior_temperature) ** 2)
    # the cycles of a file that stay joint take its step: the switch is measured from there
    joint_mass = float(fit.mass + post.step[0]) if math.isfinite(float(post.step[0])) else float(fit.mass)
    return _Choice(step, var, False, math.nan, math.nan, 0.0, switch=abs(mass - joint_mass), at_prior=True)


def _choose(post, var_alt, se_consider: float, n_names: int, optimum: bool,
            settings: NumericalSettings) -> _Choice:
    """The joint estimate where its model holds, else the fixed-description fit.

    The joint step from the fixed fit has the variance ``se_consider^2 - var_joint`` (nested
    estimators, Hausman's test). A step that moves the mass beyond ``settings.hausman_limit`` of
    that spread, or a declared quantity beyond ``settings.joint_step_limit`` of its sigmas, says the
    residuals come from something the declared quantities are not: then the fixed fit stands,
    with its consider error and the two estimates' disagreement (the model error it measures)
    in quadrature (not for a filter's own estimate, ``optimum`` False, which has no step).
    """
    step = post.step if np.all(np.isfinite(post.step)) else np.zeros_like(post.step)
    var_joint = max([post.mass_variance, *var_alt])
    hausman = step[0] ** 2 / (se_consider**2 - var_joint) if se_consider**2 > var_joint else math.inf
    q_step = float(np.max(np.abs(step[n_names:]))) if step.size > n_names else 0.0
    joint = (hausman <= settings.hausman_limit**2 and q_step <= settings.joint_step_limit
             and math.isfinite(var_joint))
    if joint:
        return _Choice(step, var_joint, True, hausman, q_step, 0.0)
    disagreement = abs(float(step[0])) if optimum else 0.0
    return _Choice(np.zeros_like(step), se_consider**2 + disagreement**2, False, hausman, q_step, disagreement)


def _joint(sens: Sensitivities, theta, residuals, jacobian, sigma, inflation, noise_sigma, prior, alt_masses,
           mass, spread_share: float) -> tuple:
    """The joint posterior at the fit (with its step, sums over every fitted sample), the mass
    variance at each temperature alternative, scaled to the fit's mass [kg^2], and the model error
    of the sub-window of the first ``spread_share`` [-] of the window (:func:`posterior.window_spread`)."""
    sigma_w = float(sigma) * float(inflation)
    th = np.asarray(theta, dtype=float)
    cols = sens.columns[0]
    if sens.samples is None:
        full_cols = cols
    else:  # the quantities' changes are smooth: interpolated onto every fitted sample
        sub = th[sens.samples]
        full_cols = np.array([np.interp(th, sub, c) for c in cols])
    post = joint_posterior(sens.jacobians[0], cols, sens.weights, sigma_w, prior, noise_sigma=noise_sigma,
                           residuals=residuals, full_jacobian=jacobian, full_columns=full_cols, sigma_fit=sigma)
    # the same estimate from the window without its end (nearest TDC), linearised at the fit
    spread = 0.0
    if residuals is not None:
        sub_th = th if sens.samples is None else th[sens.samples]
        cut = th[0] + spread_share * (th[-1] - th[0])
        try:
            sub = joint_posterior(sens.jacobians[0], cols, sens.weights, sigma_w, prior, residuals=residuals,
                                  full_jacobian=jacobian, full_columns=full_cols, sigma_fit=sigma,
                                  keep=sub_th <= cut, full_keep=th <= cut)
            spread = window_spread(post, sub)
        except (ValueError, np.linalg.LinAlgError):
            spread = math.nan
    var_alt = []
    for i, m_alt in enumerate(alt_masses):
        try:
            alt = joint_posterior(sens.jacobians[1 + i], sens.columns[1 + i], sens.weights, sigma_w, prior)
        except (ValueError, np.linalg.LinAlgError):
            continue
        if math.isfinite(alt.mass_variance):
            var_alt.append(alt.mass_variance * (mass / m_alt) ** 2)
    return post, var_alt, spread


def _pegged(prior_only: CycleEstimate, offset: float, offset_std: float, pegging: float, diag: dict) -> CycleEstimate:
    """The prior-only estimate pegged with the fit's offset [Pa] (its std ``offset_std`` [Pa] in
    place of the declared ``pegging`` [Pa]) where that offset is not consistent with 0 within 3
    of their combined sigmas (unpegged data: the offset-0 estimate would carry the level error);
    else the estimate as it is. ``diag`` records which."""
    p = getattr(prior_only.diagnostics, "pressure_ivc", math.nan)
    if not (p > 0 and math.isfinite(offset) and math.isfinite(offset_std)):
        return prior_only
    if abs(offset) <= 3.0 * math.hypot(offset_std, pegging):
        return prior_only
    m = prior_only.mass * (1.0 - offset / p)
    doubt = float(prior_only.diagnostics.get("level_doubt", 0.0)) / prior_only.mass  # the level is corrected now
    rel2 = ((prior_only.standard_error / prior_only.mass) ** 2 - doubt**2 - (pegging / p) ** 2
            + (offset_std / (p - offset)) ** 2)
    diag["prior_only_pegged_offset"] = offset
    d = prior_only.diagnostics
    if isinstance(d, Diagnostics):  # its budget at the pegged level: the fit's offset error, no level doubt
        scale = m / prior_only.mass
        budget = {k: v * scale for k, v in d.extras.items() if k.startswith("budget_") and k != "budget_level_doubt"}
        budget["budget_pegging"] = m * offset_std / (p - offset)
        extras = {k: v for k, v in d.extras.items() if not k.startswith("budget_")}
        prior_only = dataclasses.replace(prior_only, diagnostics=dataclasses.replace(d, extras={**extras, **budget}))
    return dataclasses.replace(prior_only, mass=float(m), standard_error=float(m * math.sqrt(max(rel2, 0.0))),
                               message="; ".join(x for x in (f"pegged with the fit's offset {offset * 1e-5:+.3g} bar",
                                                             *prior_only.message.split("; ")) if x
                                                 and not x.startswith(LEVEL_DOUBT_NOTE)))


def prior_only_estimate(prior_only: CycleEstimate, method: str, why: str, diagnostics=None, *,
                        fit_mass: float | None = None) -> CycleEstimate:
    """The prior-only (pegged ideal-gas) estimate of a cycle in place of a model-based one that adds
    nothing or could not be made, status ``ok``, with the reason after ``"prior-only: "``.

    Parameters
    ----------
    prior_only : CycleEstimate, ok, of :func:`ideal_gas.prior_only_cycles`
    method : str, the method asked for (the result's method)
    why : str, what the model-based estimate could not add
    diagnostics : Diagnostics, optional, the fit's (default the prior-only one's)
    fit_mass : float [kg], optional, the fit's own estimate of the cycle: the switch between the two
        is made per cycle, so their difference joins the cycle-to-cycle part of the error
        (``cycle_standard_error``)

    Returns
    -------
    CycleEstimate
    """
    own = prior_only.diagnostics
    d = own if diagnostics is None else diagnostics
    extras = dict(d.extras if isinstance(d, Diagnostics) else d)
    if diagnostics is not None:  # the budget is the reported estimate's: the prior-only one's terms; the fit's keep "fit_"
        budget = {k: v for k, v in own.extras.items() if k.startswith("budget_")} if isinstance(own, Diagnostics) else {}
        extras = {**{(f"fit_{k}" if k.startswith("budget_") else k): v for k, v in extras.items()}, **budget}
    extras["estimate_source"] = "prior-only"
    d = dataclasses.replace(d, extras=extras) if isinstance(d, Diagnostics) else extras
    cycle = prior_only.cycle_standard_error
    if fit_mass is not None and math.isfinite(fit_mass):
        cycle = math.hypot(cycle, prior_only.mass - fit_mass)
    return CycleEstimate(prior_only.mass, prior_only.standard_error, "ok", prior_only.temperature_ivc, math.nan,
                         prior_only.window, method, d,
                         f"prior-only: {why}" + (f"; {prior_only.message}" if prior_only.message else ""),
                         cycle_standard_error=cycle)
