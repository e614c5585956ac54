r"""Compiled Levenberg-Marquardt solver of the MLE's per-cycle least-squares problem.

It minimises the same cost as the scipy path of :func:`~enclosed_mass.estimators.mle.fit_cycle`,

.. math::

    \Phi(u) = \tfrac12 \sum_i \left(\frac{p_i - p(\theta_i; s\odot u)}{\sigma}\right)^2
            + \tfrac12\left(\frac{s_T u_T - \bar T}{\sigma_T}\right)^2
            + \tfrac12\left(\frac{s_m u_m - \bar m}{\sigma_m}\right)^2,
    \qquad u \in [l, h],

in the scaled unknowns :math:`u = \beta / s`, with the exact model Jacobian of
:meth:`~enclosed_mass.models.closed_model.ClosedModel.pressure_and_jacobian` (forward sensitivity
equations, one model pass per iterate), the Gaussian priors as extra residual rows and
the box bounds by an active set and projection: the step
:math:`(J^TJ + \lambda\,\mathrm{diag}(J^TJ))\,\delta = -J^T r` (Marquardt) over the unknowns
not held by a bound (an unknown on its bound whose descent direction points outwards is
held), the trial point :math:`\Pi_{[l,h]}(u + \delta)`, accepted when the cost falls (then
:math:`\lambda/10`, otherwise :math:`10\lambda`, from :math:`10^{-9}`: nearly Gauss-Newton).
The whole loop is numba-compiled; per model evaluation it allocates only the model's small
scratch.

Stops (``status``, as scipy's ``least_squares``): 3 when the accepted displacement is below
``xtol`` (scaled units); 2 when the cost falls by less than ``ftol`` relatively, or the
Gauss-Newton model predicts less than ``ftol / 100`` (relatively) for the next step, or when
the optimum lies less than ``step_tol`` standard errors away (the next step not taken then): on
structured residuals (a plant the model does not describe exactly) Gauss-Newton converges
linearly, the step lengths :math:`\ell_k = \sqrt{\delta_k^T J^TJ\,\delta_k}` [standard errors]
falling by a rate :math:`\rho = \ell_k/\ell_{k-1}` (about 1/15 on the bench), so the distance
left is about :math:`\ell_k/(1-\rho)` (the last steps to ``ftol`` moved the mass by about 1e-4
of its standard error);
0 after ``max_nfev`` model evaluations; -2 when no step lowers the cost (:math:`\lambda`
overflow); -1 when the model is not finite at the start.
"""

from __future__ import annotations

import functools
import math
from collections import namedtuple
from dataclasses import dataclass

import numpy as np
from numba import njit

from .._ufunc import kernel_array
from ..models.closed_model import J_MASS, J_Q, JACOBIAN_NAMES, K_RESIDUAL_FRACTION, N_J, NODE_SHAPE, PARAMETER_NAMES, ClosedModel, _hermite_basis, evaluate, node_jacobian
from ..physics.thermo import mixture_gas_constant
from .pipeline import scaled_start
from .uncertainty import pinv_symmetric

__all__ = ["SolverResult", "solve_least_squares", "solve_from", "STATUS_MESSAGES"]

STATUS_MESSAGES = {
    3: "converged: the step fell below xtol",
    2: "converged: the cost fell by less than ftol",
    0: "the maximum number of model evaluations was reached",
    -1: "the model is not finite at the start",
    -2: "no step lowers the cost (damping overflow)",
}

#: stop when the optimum lies less than this many standard errors away (in the metric of the
#: information J^T J: the next Gauss-Newton step's length over 1 - the convergence rate) [-]
STEP_TOL = 1e-3
_LAMBDA_MAX = 1e12
# nearly Gauss-Newton from the start: the mass-temperature valley is narrow (p fixes m T), so
# Marquardt damping of the weak direction costs iterations, and a rejected step only one
_LAMBDA_START = 1e-9
_LAMBDA_MIN = 1e-15
# column of each PARAMETER_NAMES entry in the compiled Jacobian (-1: offset)
#: The compiled loop's problem: scaled start ``u0`` and box ``lo``, ``hi`` [-], the scale of each
#: unknown [unit], their columns ``cols`` in :data:`PARAMETER_NAMES`, the full parameter vector
#: ``xfull`` [SI] (the fixed values), the data ``y`` [Pa] and their noise ``sigma`` [Pa]
Problem = namedtuple("Problem", "u0 scale lo hi cols xfull y sigma")
#: Gaussian priors on unknowns: their indices in the unknowns, means and stds [unit]
Priors = namedtuple("Priors", "idx mean std")
#: When the loop stops: model evaluations at most, the tolerances (module docstring)
Stop = namedtuple("Stop", "max_nfev xtol ftol step_tol")
#: The optimum's arrays, written: scaled unknowns ``u``, model Jacobian ``jm`` [Pa / unit], model
#: pressure ``p`` [Pa], ``jf`` dp/d(JACOBIAN_NAMES), whitened residual Jacobian ``jac`` (prior rows
#: last) and its J^T J ``a``
Optimum = namedtuple("Optimum", "u jm p jf jac a")

_JAC_COLUMN = np.array([JACOBIAN_NAMES.index(n) if n != "offset" else -1 for n in PARAMETER_NAMES], dtype=np.int64)


@dataclass(frozen=True)
class SolverResult:
    """Outcome of one least-squares fit (the fields :func:`fit_cycle` callers use).

    Attributes
    ----------
    x : array [-], the scaled unknowns at the optimum (``beta / scale``)
    status : int [-], see the module docstring (> 0: converged)
    nfev : int [-], model evaluations (each with its Jacobian)
    message : str
    cost : float [-], half the sum of squared whitened residuals (priors included)
    jac : array (n + priors, k) [-], Jacobian of the whitened residuals by ``x``
    model_jacobian : array (n, k) [Pa / unit], dp/d(names) at the optimum
    model_pressure : array (n,) [Pa], model pressure at the optimum
    solver : str, ``"compiled"`` or ``"scipy"``
    parameter_jacobian : array (n, 8) [Pa / unit] or None, dp/d(``closed_model.JACOBIAN_NAMES``)
        at the optimum, every model parameter (the compiled solver's; None from scipy)
    normal_matrix : array (k, k) [-] or None, ``jac.T @ jac`` as the compiled loop formed it at
        the optimum (None from scipy, or where nothing was evaluated)
    """

    x: np.ndarray
    status: int
    nfev: int
    message: str
    cost: float
    jac: np.ndarray
    model_jacobian: np.ndarray
    model_pressure: np.ndarray
    solver: str = "compiled"
    parameter_jacobian: np.ndarray | None = None
    normal_matrix: np.ndarray | None = None

    def information(self) -> np.ndarray:
        """:math:`J^TJ` [-] of the whitened residuals by ``x`` at the optimum (the Fisher
        information in the scaled unknowns, priors included)."""
        return self.normal_matrix if self.normal_matrix is not None else self.jac.T @ self.jac

    def covariance(self, scale) -> np.ndarray:
        """Covariance [SI] of the unknowns ``x * scale`` (``scale`` [unit] of each): the
        pseudo-inverse of :meth:`information`, rescaled."""
        return pinv_symmetric(self.information(), rcond=1e-13) * np.outer(scale, scale)

    @property
    def success(self) -> bool:
        return self.status > 0


@njit(cache=True)
def _cost_and_jacobian(u, scale, cols, xfull, y, sigma, args, p, t, jfull, jm, node, pr_idx, pr_mean, pr_std):
    """Cost of the scaled unknowns ``u`` and, in ``jm``, dp/d(names) [Pa/unit]; inf if not finite.
    With ``node`` of a row per model node (a motored fit, :func:`_motored`) the model's node
    values go there instead and ``jm`` is not written (:func:`_moment_normal_equations`)."""
    for j in range(u.size):
        xfull[cols[j]] = u[j] * scale[j]
    theta, vol, nodes, nvol, ndvol, narea, mvol, mdvol, marea, k, gf, gb, coef = args
    # np.bool_, not the literal True: a literal compiles the model kernels once more (_ufunc.kernel_array)
    evaluate(xfull, theta, vol, nodes, nvol, ndvol, narea, mvol, mdvol, marea, k, gf, gb, coef, np.bool_(True), p, t,
             jfull, node)
    c = 0.0
    inv_sigma = 1.0 / sigma
    for i in range(y.size):
        r = (y[i] - p[i]) * inv_sigma
        c += r * r
    if not math.isfinite(c):
        return math.inf
    if node.shape[0] == 0:
        _names_jacobian(cols, jfull, jm)
    for q in range(pr_idx.size):
        r = (u[pr_idx[q]] * scale[pr_idx[q]] - pr_mean[q]) / pr_std[q]
        c += r * r
    return 0.5 * c


@njit(cache=True)
def _names_jacobian(cols, jfull, jm):
    """dp/d(names) (n, k) from dp/d(JACOBIAN_NAMES) (the offset's column: 1)."""
    for j in range(cols.size):
        col = cols[j]
        if col == 2:  # offset
            for i in range(jm.shape[0]):
                jm[i, j] = 1.0
        else:
            jc = _JAC_COLUMN[col]
            for i in range(jm.shape[0]):
                jm[i, j] = jfull[i, jc]


@njit(cache=True)
def _normal_equations(u, scale, y, sigma, p, jm, pr_idx, pr_mean, pr_std, a, g):
    """J^T J and J^T r of the whitened residuals r in the scaled unknowns (priors included)."""
    n = y.size
    inv_sigma = 1.0 / sigma
    r = np.empty(n)
    for i in range(n):
        r[i] = (y[i] - p[i]) * inv_sigma
    jt = np.ascontiguousarray(jm.T)
    _whitened_normal_equations(jt @ jm, jt @ r, u, scale, sigma, pr_idx, pr_mean, pr_std, a, g)


@njit(cache=True)
def _whitened_normal_equations(mm, v, u, scale, sigma, pr_idx, pr_mean, pr_std, a, g):
    """``a``, ``g`` from jm^T jm and jm^T r (jm = dp/d(names), r whitened): the whitened
    Jacobian is jm diag(w), w = -scale / sigma; then the priors' rows."""
    k = u.size
    w = np.empty(k)
    for j in range(k):
        w[j] = -scale[j] / sigma
    for j in range(k):
        g[j] = v[j] * w[j]
        for l in range(k):
            a[j, l] = mm[j, l] * (w[j] * w[l])
    for q in range(pr_idx.size):
        j = pr_idx[q]
        d = scale[j] / pr_std[q]
        a[j, j] += d * d
        g[j] += d * (u[j] * scale[j] - pr_mean[q]) / pr_std[q]


def _motored(model: ClosedModel, names, fixed) -> bool:
    """Whether a fit can take its normal equations from the node values (:func:`_moment_setup`):
    no heat release and no combustion parameter among the unknowns (the model's temperature
    sensitivities are then Hermite cubics between the nodes, the pressure's those over V)."""
    return (fixed.heat_release == 0.0 and not any(JACOBIAN_NAMES.index(n) >= J_Q for n in names if n != "offset")
            and model.theta.size > 1)


@functools.cache
def _no_moments():
    """The empty :func:`_moment_setup` a fit that is not motored passes (the same types)."""
    return _moment_setup(np.empty(0), np.empty(0), np.zeros(1, dtype=np.int64), False)


def _moments(model: ClosedModel, motored: bool):
    """The model's :func:`_moment_setup` (computed once per model: 30 us at 1200 samples), or
    an empty one when the fit is not motored."""
    if not motored:
        return _no_moments()
    setup = model._derived.get("moments")
    if setup is None:
        theta, vol, nodes = model.solver_arguments()[:3]
        setup = model._derived.setdefault("moments", _moment_setup(theta, vol, nodes, True))
    return setup


@njit(cache=True)
def _moment_setup(theta, vol, nodes, wanted):
    """Per sample its step ``q`` and Hermite basis (as the model's dense output; the last sample
    at the end of the last step) and 1/V [1/m3]; per step the moments G_q = sum phi phi^T / V^2
    and e_q = sum phi / V over its samples [1/m6], [1/m3] (empty if not ``wanted``)."""
    n = theta.size if wanted else 0
    nq = nodes.size - 1 if wanted else 0
    step = np.empty(n, dtype=np.int64)
    phi = np.empty((n, 4))
    inv_v = np.empty(n)
    gram = np.zeros((nq, 4, 4))
    emom = np.zeros((nq, 4))
    for q in range(nq):
        ia, ib = nodes[q], nodes[q + 1]
        h = theta[ib] - theta[ia]
        last = ib + 1 if q == nq - 1 else ib
        for i in range(ia, last):
            step[i] = q
            phi[i, 0], phi[i, 1], phi[i, 2], phi[i, 3] = _hermite_basis((theta[i] - theta[ia]) / h)
            inv_v[i] = 1.0 / vol[i]
            for b in range(4):
                emom[q, b] += phi[i, b] * inv_v[i]
                for c in range(4):
                    gram[q, b, c] += phi[i, b] * phi[i, c] * inv_v[i] * inv_v[i]
    return step, phi, inv_v, gram, emom


@njit(cache=True, inline="always")
def _point_mass(u, scale, cols, xfull):
    """The mass [kg] at the scaled unknowns ``u`` (the fixed one of ``xfull`` if not fitted)."""
    mass = xfull[0]
    for j in range(u.size):
        if cols[j] == 0:
            mass = u[j] * scale[j]
    return mass


@njit(cache=True)
def _moment_normal_equations(u, scale, cols, xfull, y, sigma, p, node, theta, nodes, r_gas, setup, pr_idx, pr_mean,
                             pr_std, a, g):
    r""":func:`_normal_equations` of a motored fit from the node values, without the per-sample
    Jacobian: the pressure's sensitivity to a parameter is :math:`(r/V_i)\,\phi(\tau_i)\cdot C_q`
    on step :math:`q` (the temperature's Hermite coefficients :math:`C_q`, times the mass, plus
    the temperature's own for the mass), so :math:`J^TJ = r^2\sum_q C_q^T G_q C_q` and
    :math:`J^Tr = r\sum_q C_q^T \sum_{i\in q}\phi(\tau_i) r_i / V_i` (the offset's column: 1).
    Equal to the per-sample sums to rounding (tests)."""
    step, phi, inv_v, gram, emom = setup
    k = u.size
    n = y.size
    nq = nodes.size - 1
    mass = _point_mass(u, scale, cols, xfull)
    inv_sigma = 1.0 / sigma
    rmom = np.zeros((nq, 4))
    rsum = 0.0
    for i in range(n):
        ri = (y[i] - p[i]) * inv_sigma
        rsum += ri
        w = ri * inv_v[i]
        q = step[i]
        for b in range(4):
            rmom[q, b] += phi[i, b] * w
    mm = np.zeros((k, k))
    v = np.zeros(k)
    coef = np.zeros((4, k))
    gc = np.zeros((4, k))
    for q in range(nq):
        h = theta[nodes[q + 1]] - theta[nodes[q]]
        for j in range(k):
            col = cols[j]
            if col == 2:
                for b in range(4):
                    coef[b, j] = 0.0
                continue
            jc = _JAC_COLUMN[col]
            coef[0, j] = mass * node[q, 0, jc]
            coef[1, j] = mass * h * node[q, 1, jc]
            coef[2, j] = mass * node[q + 1, 0, jc]
            coef[3, j] = mass * h * node[q + 1, 1, jc]
            if jc == J_MASS:
                coef[0, j] += node[q, 0, N_J]
                coef[1, j] += h * node[q, 1, N_J]
                coef[2, j] += node[q + 1, 0, N_J]
                coef[3, j] += h * node[q + 1, 1, N_J]
        for b in range(4):
            for j in range(k):
                s = 0.0
                for c in range(4):
                    s += gram[q, b, c] * coef[c, j]
                gc[b, j] = s
        for j in range(k):
            if cols[j] == 2:
                continue
            sv = 0.0
            for b in range(4):
                sv += coef[b, j] * rmom[q, b]
            v[j] += r_gas * sv
            for l in range(k):
                if cols[l] == 2:
                    se = 0.0
                    for b in range(4):
                        se += coef[b, j] * emom[q, b]
                    mm[j, l] += r_gas * se
                    continue
                sg = 0.0
                for b in range(4):
                    sg += coef[b, j] * gc[b, l]
                mm[j, l] += r_gas * r_gas * sg
    for j in range(k):
        if cols[j] == 2:
            v[j] = rsum
            for l in range(k):
                mm[j, l] = mm[l, j] if cols[l] != 2 else float(n)
    _whitened_normal_equations(mm, v, u, scale, sigma, pr_idx, pr_mean, pr_std, a, g)


@njit(cache=True, inline="always")
def _iterate_normal_equations(motored, u, scale, cols, xfull, y, sigma, p, jm, node, theta, nodes, r_gas, setup,
                              pr_idx, pr_mean, pr_std, a, g):
    """J^T J and J^T r at the iterate ``u``: from the node values for a motored fit
    (:func:`_moment_normal_equations`), else from the per-sample Jacobian ``jm``."""
    if motored:
        _moment_normal_equations(u, scale, cols, xfull, y, sigma, p, node, theta, nodes, r_gas, setup, pr_idx,
                                 pr_mean, pr_std, a, g)
    else:
        _normal_equations(u, scale, y, sigma, p, jm, pr_idx, pr_mean, pr_std, a, g)


@njit(cache=True)
def _solve_damped(a, g, lam, free, delta, work):
    """Solve (A + lam diag(A)) delta = -g on the free unknowns by Cholesky (delta = 0 on the
    others); False if not positive definite."""
    k = g.size
    dmax = 0.0
    for j in range(k):
        dmax = max(dmax, a[j, j])
    for j in range(k):
        for l in range(k):
            work[j, l] = a[j, l] if free[j] and free[l] else 0.0
        work[j, j] = work[j, j] + lam * max(a[j, j], 1e-12 * dmax) if free[j] else 1.0
    for j in range(k):
        s = work[j, j]
        for m in range(j):
            s -= work[j, m] * work[j, m]
        if not (s > 0.0):
            return False
        work[j, j] = math.sqrt(s)
        for i in range(j + 1, k):
            s = work[i, j]
            for m in range(j):
                s -= work[i, m] * work[j, m]
            work[i, j] = s / work[j, j]
    for i in range(k):  # forward: L z = -g
        s = -g[i] if free[i] else 0.0
        for m in range(i):
            s -= work[i, m] * delta[m]
        delta[i] = s / work[i, i]
    for i in range(k - 1, -1, -1):  # back: L^T delta = z
        s = delta[i]
        for m in range(i + 1, k):
            s -= work[m, i] * delta[m]
        delta[i] = s / work[i, i]
    return True


@njit(cache=True)
def _levenberg_marquardt(problem, args, priors, stop, motored, setup, out):
    """The compiled loop on ``problem`` (:data:`Problem`) with the model's solver arguments
    ``args``, the ``priors`` (:data:`Priors`) and ``stop`` (:data:`Stop`); returns (status, nfev,
    cost) and writes the optimum into ``out`` (:data:`Optimum`). ``motored`` (:func:`_motored`):
    the iterates' normal equations from the node values (:func:`_moment_normal_equations`, with
    the model's :func:`_moment_setup` ``setup``), the per-sample Jacobian once, at the optimum."""
    u0, scale, lo, hi, cols, xfull, y, sigma = problem
    pr_idx, pr_mean, pr_std = priors
    max_nfev, xtol, ftol, step_tol = stop
    u_out, jm_out, p_out, jf_out, jac_out, a_out = out
    k = u0.size
    n = y.size
    theta, vol, nodes = args[0], args[1], args[2]
    nn = nodes.size if motored else 0
    dense_n = 1 if motored else n
    p = np.empty(n)
    t = np.empty(n)
    jfull = np.empty((dense_n, 8))
    jm = np.empty((dense_n, k))
    node = np.empty((nn, NODE_SHAPE[0], NODE_SHAPE[1]))
    # the trial point's model: swapped with the current one when accepted (no copies per step)
    p_trial = np.empty(n)
    t_trial = np.empty(n)
    jfull_trial = np.empty((dense_n, 8))
    jm_trial = np.empty((dense_n, k))
    node_trial = np.empty((nn, NODE_SHAPE[0], NODE_SHAPE[1]))
    r_gas = mixture_gas_constant(args[10][0], args[11][0], args[9][K_RESIDUAL_FRACTION])
    a = np.empty((k, k))
    g = np.empty(k)
    work = np.empty((k, k))
    delta = np.empty(k)
    u = np.empty(k)
    ut = np.empty(k)
    for j in range(k):
        u[j] = min(max(u0[j], lo[j]), hi[j])
    cost = _cost_and_jacobian(u, scale, cols, xfull, y, sigma, args, p, t, jfull, jm, node, pr_idx, pr_mean, pr_std)
    nfev = 1
    if not math.isfinite(cost):
        return -1, nfev, cost
    lam = _LAMBDA_START
    status = 0
    _iterate_normal_equations(motored, u, scale, cols, xfull, y, sigma, p, jm, node, theta, nodes, r_gas, setup,
                              pr_idx, pr_mean, pr_std, a, g)
    free = np.empty(k, dtype=np.bool_)
    last_length = 0.0  # the last accepted step's length in standard errors (0: none, or not comparable)
    last_held = -1  # and its active set (bit j: unknown j held on its bound)
    while nfev < max_nfev:
        # active set: an unknown on its bound with the descent direction -g pointing outwards
        held = 0
        for j in range(k):
            free[j] = not ((u[j] <= lo[j] and g[j] > 0.0) or (u[j] >= hi[j] and g[j] < 0.0))
            if not free[j]:
                held |= 1 << j
        if not _solve_damped(a, g, lam, free, delta, work):
            lam *= 10.0
            if lam > _LAMBDA_MAX:
                status = -2
                break
            continue
        step = 0.0
        clipped = False
        for j in range(k):
            ut[j] = min(max(u[j] + delta[j], lo[j]), hi[j])
            clipped = clipped or ut[j] != u[j] + delta[j]
            step = max(step, abs(ut[j] - u[j]) / (1.0 + abs(u[j])))
        if step < xtol:
            status = 3
            break
        # the reduction the local quadratic model predicts for the step: below ftol, it is done
        pred = 0.0
        for j in range(k):
            aj = 0.0
            for l in range(k):
                aj += a[j, l] * (ut[l] - u[l])
            pred -= g[j] * (ut[j] - u[j]) + 0.5 * (ut[j] - u[j]) * aj
        if lam <= 1e-6 and 0.0 <= pred < 0.01 * ftol * cost:
            status = 2
            break
        # the step's length in standard errors (the information's metric) and, against the last
        # accepted step's (same active set, neither projected on a bound), the rate r of the
        # linear convergence: the optimum lies about length / (1 - r) away
        length = 0.0 if clipped or not pred > 0.0 else math.sqrt(2.0 * pred)
        if (lam <= 1e-6 and held == last_held and 0.0 < length < last_length
                and length / (1.0 - length / last_length) < step_tol):
            status = 2
            break
        c_new = _cost_and_jacobian(ut, scale, cols, xfull, y, sigma, args, p_trial, t_trial, jfull_trial, jm_trial,
                                   node_trial, pr_idx, pr_mean, pr_std)
        nfev += 1
        if c_new < cost:
            reduction = cost - c_new
            for j in range(k):
                u[j] = ut[j]
            p, p_trial = p_trial, p
            t, t_trial = t_trial, t
            jfull, jfull_trial = jfull_trial, jfull
            jm, jm_trial = jm_trial, jm
            node, node_trial = node_trial, node
            cost = c_new
            last_length = length
            last_held = held
            lam = max(lam / 10.0, _LAMBDA_MIN)
            _iterate_normal_equations(motored, u, scale, cols, xfull, y, sigma, p, jm, node, theta, nodes, r_gas,
                                      setup, pr_idx, pr_mean, pr_std, a, g)
            if reduction < ftol * cost:
                status = 2
                break
        else:
            last_length = 0.0
            lam *= 10.0
            if lam > _LAMBDA_MAX:
                status = -2
                break
    for j in range(k):
        u_out[j] = u[j]
    if motored:
        node_jacobian(theta, vol, nodes, node, t, _point_mass(u, scale, cols, xfull), args[9], args[10], args[11],
                      jf_out)
        _names_jacobian(cols, jf_out, jm_out)
    else:
        jm_out[:, :] = jm
        jf_out[:, :] = jfull
    p_out[:] = p
    a_out[:, :] = a
    _whitened_jacobian(jm_out, scale, sigma, pr_idx, pr_std, jac_out)
    return status, nfev, cost


@njit(cache=True)
def _whitened_jacobian(jm, scale, sigma, pr_idx, pr_std, out):
    """d(residual / sigma)/du of the data rows (``-jm scale / sigma``), then the priors' rows."""
    n, k = jm.shape
    for i in range(n):
        for j in range(k):
            out[i, j] = -jm[i, j] * (scale[j] / sigma)
    for q in range(pr_idx.size):
        for j in range(k):
            out[n + q, j] = 0.0
        out[n + q, pr_idx[q]] = scale[pr_idx[q]] / pr_std[q]


def solve_least_squares(model: ClosedModel, pressure, x0, names, scale, lower, upper, sigma: float, *,
                        priors=(), max_nfev: int = 200, xtol: float = 1e-10, ftol: float = 1e-10,
                        step_tol: float = STEP_TOL, fixed=None) -> SolverResult:
    """Fit ``names`` of the closed model to ``pressure`` with the compiled LM loop.

    Parameters
    ----------
    model : ClosedModel
    pressure : array (n,) [Pa], on ``model.theta``, finite
    x0 : array (k,) [-], scaled start (``beta / scale``)
    names : sequence of str, the unknowns (of :data:`PARAMETER_NAMES`)
    scale : array (k,) [unit], of each unknown
    lower, upper : array (k,) [-], scaled box bounds
    sigma : float [Pa], > 0
    priors : sequence of (name, mean [unit], std [unit]), Gaussian priors on unknowns
    max_nfev : int, model evaluations (each with its Jacobian)
    xtol, ftol : float [-], stopping tolerances (module docstring)
    step_tol : float [-], stop when the optimum lies less than this many standard errors away
        (:data:`STEP_TOL`; 0: to ``xtol``/``ftol``)
    fixed : ModelParameters, values of the parameters not in ``names``

    Returns
    -------
    SolverResult
    """
    y = kernel_array(pressure)
    names = list(names)
    k = len(names)
    cols = np.array([PARAMETER_NAMES.index(n) for n in names], dtype=np.int64)
    xfull = fixed.vector(PARAMETER_NAMES)
    pr_idx = np.array([names.index(n) for n, _, _ in priors], dtype=np.int64)
    pr_mean = np.array([float(m) for _, m, _ in priors], dtype=float)
    pr_std = np.array([float(s) for _, _, s in priors], dtype=float)
    u_out = np.empty(k)
    jm = np.empty((y.size, k))
    p = np.empty(y.size)
    jf = np.empty((y.size, len(JACOBIAN_NAMES)))
    jac = np.empty((y.size + len(priors), k))
    normal = np.empty((k, k))
    motored = _motored(model, names, fixed)
    problem = Problem(np.asarray(x0, dtype=float), np.asarray(scale, dtype=float), np.asarray(lower, dtype=float),
                      np.asarray(upper, dtype=float), cols, xfull, y, float(sigma))
    status, nfev, cost = _levenberg_marquardt(
        problem, model.solver_arguments(), Priors(pr_idx, pr_mean, pr_std),
        Stop(int(max_nfev), float(xtol), float(ftol), float(step_tol)), motored, _moments(model, motored),
        Optimum(u_out, jm, p, jf, jac, normal))
    if status == -1:  # nothing was evaluated where the model is finite
        u_out = np.asarray(x0, dtype=float).copy()
        jm[:] = np.nan
        p[:] = np.nan
        jf[:] = np.nan
        _whitened_jacobian(jm, np.asarray(scale, dtype=float), float(sigma), pr_idx, pr_std, jac)
        normal = None
    return SolverResult(x=u_out, status=int(status), nfev=int(nfev), message=STATUS_MESSAGES[int(status)],
                        cost=float(cost), jac=jac, model_jacobian=jm, model_pressure=p, parameter_jacobian=jf,
                        normal_matrix=normal)


def solve_from(model: ClosedModel, pressure, start, names, sigma: float, *, priors=(),
               max_nfev: int = 200) -> tuple[SolverResult, np.ndarray]:
    """:func:`solve_least_squares` from ``start`` (ModelParameters: the start of ``names`` and the
    values of the others) in the scaled unknowns of :func:`.pipeline.scaled_start`: (result,
    scale [unit]); the fit is ``result.x * scale``, its covariance ``result.covariance(scale)``."""
    scale, lo, hi, u0 = scaled_start(start.vector(names), tuple(names))
    res = solve_least_squares(model, pressure, u0, names, scale, lo, hi, sigma, priors=priors, max_nfev=max_nfev,
                              fixed=start)
    return res, scale
