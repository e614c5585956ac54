r"""Compiled loops (numba) of the Kalman filters :mod:`.ekf` and :mod:`.ukf`.

State :math:`x = [\ln T, \ln m, \Delta p, s_h]` on the closed-phase model of
:mod:`enclosed_mass.models.closed_model` (its :meth:`~enclosed_mass.models.closed_model.ClosedModel.kernel_arguments`
give the model arrays): temperature [K], mass [kg], pegging offset [Pa] and the scale of
the Woschni coefficient [-]; the measurement is :math:`p = m\,r(\theta)\,T/V + \Delta p`.
Logarithms make the ideal-gas constraint (the pressure level fixes :math:`mT`) linear in
the state, which the EKF needs: in (T, m) its curvature would be mistaken for
information. The heat-transfer scale stays linear: the wall heat, hence one step of the
temperature, is linear in it, so a wide prior costs the linearisation nothing (in
:math:`\ln s_h` the EKF and UKF offset was biased by about +0.03 bar). A known offset or
heat-transfer law is a state with a vanishing prior variance.

Both filters write, per sample, the normalised innovation
:math:`e_i = (y_i - \hat y_{i|i-1}) / \sqrt{S_i}` of the prior (predicted) state, whose
squares average to 1 and which are white when the filter's covariance is consistent with
the data (the caller tests both).
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np
from numba import njit

from ..models.closed_model import J_HS, J_MASS, K_WOSCHNI_COEFFICIENT, N_J, _dtdtheta_partials, gas_constant, rk4_step, set_reference
from .noise import _correlation_time_kernel, finite_values

__all__ = ["FilterModel", "FilterPriors", "FilterTrace", "ekf_cycle", "ukf_cycle", "initial_state", "filter_pass",
           "filter_passes", "innovation_statistics", "NX", "I_T", "I_M", "I_OFFSET", "I_HEAT", "EKF", "UKF"]

#: Plausible filter temperature range [K]; a state outside it ends the cycle as diverged.
T_MIN, T_MAX = 150.0, 4000.0
#: |heat-transfer scale| beyond which the state is diverged [-]
HEAT_SCALE_MAX = 20.0
#: State indices: ln T, ln m, offset [Pa], heat-transfer scale [-]
I_T, I_M, I_OFFSET, I_HEAT = 0, 1, 2, 3
NX = 4

#: The filters' model on their grid: the angles [rad], the closed model's geometry at the
#: samples and mid-steps (volume [m3], its derivative [m3/rad], wall area [m2]; as
#: :meth:`~enclosed_mass.models.closed_model.ClosedModel.kernel_arguments`), its constants ``k``
#: (the kernels write the Woschni coefficient: a pass works on its own copy), its gas tables
#: ``gf``, ``gb``, and the volume ``v0`` [m3] and gas constant ``r_ivc`` [J/(kg K)] at the window start
FilterModel = namedtuple("FilterModel", "theta vol dvol area vol_h dvol_h area_h k gf gb v0 r_ivc")
#: A pass's priors and noise: IVC temperature mean ``t_prior`` and std ``t_std`` [K], measurement
#: noise ``sigma`` [Pa], offset std ``offset_std`` [Pa] and heat-transfer scale std ``heat_std``
#: [-] (0: known), temperature process noise per sample ``q_temperature`` [K]
FilterPriors = namedtuple("FilterPriors", "t_prior t_std sigma offset_std heat_std q_temperature")
#: A pass's output per sample: states ``x`` (n, NX), their std devs ``sd`` (n, NX), normalised
#: innovations ``e`` (n,)
FilterTrace = namedtuple("FilterTrace", "x sd e")


@njit(cache=True, inline="always")
def _predict_log_temperature(lt, lm, heat, i, fm, ref, woschni):
    """ln T [-] after one RK4 step of the model ``fm`` (:data:`FilterModel`) from sample ``i`` at
    ln T ``lt``, ln m ``lm`` and heat-transfer scale ``heat`` [-]; ``ref`` the Woschni reference
    (p1 [Pa], T1 [K], V1 [m3]); ``woschni`` is the model's Woschni constant
    ``k[K_WOSCHNI_COEFFICIENT]`` (the state's heat-transfer scale multiplies it). NaN for a
    non-positive temperature."""
    fm.k[K_WOSCHNI_COEFFICIENT] = woschni * heat
    t, _ = rk4_step(math.exp(lt), math.exp(lm), i, fm.theta, fm.vol, fm.dvol, fm.area, fm.vol_h, fm.dvol_h, fm.area_h,
                    fm.k, fm.gf, fm.gb, ref[0], ref[1], ref[2])
    return math.log(t) if t > 0.0 else math.nan


@njit(cache=True, inline="always")
def _tangent_stage(t, mass, heat, woschni, vol, dvol, area, theta, k, gf, gb, p1, t1, v1, wb, g, s, ds):
    """dT/dtheta [K/rad] at (t, theta) and, into ``ds``, its derivative along the state
    sensitivities ``s`` = dT/d(ln T0, ln m, s_h) of this stage (exact partials of the energy
    balance, :func:`closed_model._dtdtheta_partials`)."""
    f = _dtdtheta_partials(t, mass, t1, vol, dvol, area, theta, k, gf, gb, p1, t1, v1, 0.0, heat, woschni, wb, g)
    ds[0] = g[0] * s[0]
    ds[1] = g[0] * s[1] + g[1 + J_MASS] * mass
    ds[2] = g[0] * s[2] + g[1 + J_HS]
    return f


@njit(cache=True, inline="always")
def _predict_log_temperature_jacobian(lt, lm, heat, i, fm, ref, woschni, wb, g, tw, F0):
    """:func:`_predict_log_temperature` and its derivatives by ln T, ln m and the
    heat-transfer scale into ``F0[0]``, ``F0[1]``, ``F0[3]``: the tangent of the RK4 step
    (its stages' sensitivities, as the forward sensitivity equations of
    :mod:`enclosed_mass.models.closed_model`). The Woschni reference ``ref`` (p1, t1, v1) is the
    filter's, fixed over the cycle; a compression window does not burn, so it enters no
    derivative. ``wb`` (8), ``g`` (1 + N_J) and ``tw`` (5, 3) are scratch."""
    theta, vol, dvol, area, vol_h, dvol_h, area_h = fm.theta, fm.vol, fm.dvol, fm.area, fm.vol_h, fm.dvol_h, fm.area_h
    k, gf, gb = fm.k, fm.gf, fm.gb
    p1, t1, v1 = ref
    k[K_WOSCHNI_COEFFICIENT] = woschni * heat
    t = math.exp(lt)
    m = math.exp(lm)
    h = theta[i + 1] - theta[i]
    th_h = theta[i] + 0.5 * h
    s0 = (t, 0.0, 0.0)
    s, d1, d2, d3, d4 = tw[0], tw[1], tw[2], tw[3], tw[4]
    for j in range(3):
        s[j] = s0[j]
    f1 = _tangent_stage(t, m, heat, woschni, vol[i], dvol[i], area[i], theta[i], k, gf, gb, p1, t1, v1, wb, g, s, d1)
    for j in range(3):
        s[j] = s0[j] + 0.5 * h * d1[j]
    f2 = _tangent_stage(t + 0.5 * h * f1, m, heat, woschni, vol_h[i], dvol_h[i], area_h[i], th_h, k, gf, gb, p1, t1,
                        v1, wb, g, s, d2)
    for j in range(3):
        s[j] = s0[j] + 0.5 * h * d2[j]
    f3 = _tangent_stage(t + 0.5 * h * f2, m, heat, woschni, vol_h[i], dvol_h[i], area_h[i], th_h, k, gf, gb, p1, t1,
                        v1, wb, g, s, d3)
    for j in range(3):
        s[j] = s0[j] + h * d3[j]
    f4 = _tangent_stage(t + h * f3, m, heat, woschni, vol[i + 1], dvol[i + 1], area[i + 1], theta[i + 1], k, gf, gb,
                        p1, t1, v1, wb, g, s, d4)
    t_next = t + h / 6.0 * (f1 + 2.0 * f2 + 2.0 * f3 + f4)
    if not t_next > 0.0:
        return math.nan
    for j, col in ((0, 0), (1, 1), (2, 3)):
        F0[col] = (s0[j] + h / 6.0 * (d1[j] + 2.0 * d2[j] + 2.0 * d3[j] + d4[j])) / t_next
    return math.log(t_next)


@njit(cache=True)
def _kf_bad(x):
    return _temperature_bad(x) or not abs(x[3]) <= HEAT_SCALE_MAX


@njit(cache=True)
def _temperature_bad(x):
    return not (np.isfinite(x[0]) and np.isfinite(x[1])) or x[0] < math.log(T_MIN) or x[0] > math.log(T_MAX)


@njit(cache=True)
def _store_filtered(x, P, i, out_x, out_sd):
    """Write the filtered state of sample ``i`` and its standard deviations; False (nothing
    written) if the state left the plausible range (150..4000 K, |heat-transfer scale|
    <= 20)."""
    if _kf_bad(x):
        return False
    out_x[i] = x
    for j in range(x.size):
        out_sd[i, j] = np.sqrt(max(P[j, j], 0.0))
    return True


@njit(cache=True)
def ekf_cycle(y, fm, x0, p0, q, r, woschni, out):
    """Extended (iterated) Kalman filter over one cycle's window; returns a status code.

    ``y`` [Pa] measured samples; ``fm`` the model (:data:`FilterModel`, its ``k`` written);
    ``x0``, ``p0`` initial state (:data:`NX`) and covariance; ``q`` (nx,) process variance per
    step; ``r`` [Pa^2] measurement variance; ``woschni`` the model's Woschni constant
    (``k[K_WOSCHNI_COEFFICIENT]``). Writes the filtered state and its standard deviations per
    sample, and the normalised innovations, into ``out`` (:data:`FilterTrace`). Returns 0 (ok),
    1 (bad input: non-finite or non-positive sample), 3 (diverged: state left 150..4000 K
    or m <= 0).

    Measurement row :math:`H = [p_m, p_m, 1, 0]` (:math:`p_m = m r T / V`); the transition
    is the identity but for its first row (ln T), whose derivatives are the tangent of the
    RK4 step (exact partials of the energy balance: one evaluation per stage, where forward
    differences took three more RK4 steps). Written as scalar loops over the 4x4 covariance: no
    allocation per sample.
    """
    n = y.size
    nx = x0.size
    x = x0.copy()
    P = p0.copy()
    ref = set_reference(fm.k, math.exp(x[1]), math.exp(x[0]), fm.vol[0], fm.gf, fm.gb)
    H = np.zeros(nx)
    H[I_OFFSET] = 1.0
    xp = np.empty(nx)
    PH = np.empty(nx)
    K = np.empty(nx)
    A = np.empty((nx, nx))
    B = np.empty((nx, nx))
    F0 = np.zeros(nx)
    wb = np.zeros(8)
    g = np.zeros(1 + N_J)
    tw = np.zeros((5, 3))
    for i in range(n):
        if not np.isfinite(y[i]) or y[i] <= 0.0:
            return 1
        # iterated update (Gauss-Newton on the measurement): early in the window the
        # offset prior leaves ln(m T) uncertain by tens of per cent, too much for one
        # linearisation of the exponential
        for a in range(nx):
            xp[a] = x[a]
        c = gas_constant(fm.theta[i], fm.k, fm.gf, fm.gb) / fm.vol[i]
        for it in range(4):
            pm = math.exp(x[0] + x[1]) * c
            H[0] = pm
            H[1] = pm
            s = r
            for a in range(nx):
                acc = 0.0
                for b in range(nx):
                    acc += P[a, b] * H[b]
                PH[a] = acc
                s += H[a] * acc
            innov = y[i] - (pm + x[2])
            for a in range(nx):
                K[a] = PH[a] / s
                innov -= H[a] * (xp[a] - x[a])
            if it == 0:
                out.e[i] = innov / math.sqrt(s)
            for a in range(nx):
                x[a] = xp[a] + K[a] * innov
        # Joseph form keeps P symmetric positive: (I - K H) P (I - K H)^T + r K K^T
        for a in range(nx):
            for b in range(nx):
                A[a, b] = (1.0 if a == b else 0.0) - K[a] * H[b]
        for a in range(nx):
            for b in range(nx):
                acc = 0.0
                for d in range(nx):
                    acc += A[a, d] * P[d, b]
                B[a, b] = acc
        for a in range(nx):
            for b in range(a, nx):
                acc = r * K[a] * K[b]
                for d in range(nx):
                    acc += B[a, d] * A[b, d]
                P[a, b] = acc
                P[b, a] = acc
        if not _store_filtered(x, P, i, out.x, out.sd):
            return 3
        if i == n - 1:
            break
        # predict: first row of the transition from the tangent of the RK4 step
        ln = _predict_log_temperature_jacobian(x[0], x[1], x[3], i, fm, ref, woschni, wb, g, tw, F0)
        x[0] = ln
        # P <- F P F^T + diag(q): only the first row and column change
        for b in range(nx):
            acc = 0.0
            for d in range(nx):
                acc += F0[d] * P[d, b]
            PH[b] = acc  # (F P)[0, b]
        p00 = 0.0
        for d in range(nx):
            p00 += PH[d] * F0[d]
        for b in range(1, nx):
            P[0, b] = PH[b]
            P[b, 0] = PH[b]
        P[0, 0] = p00
        for a in range(nx):
            P[a, a] += q[a]
        if _kf_bad(x):
            return 3
    return 0


#: pivot order of the sigma points' Cholesky factor: the offset last, so that the last column
#: moves the offset alone (that pair predicts as the mean: :func:`ukf_cycle` propagates it once)
_PIVOTS = (I_T, I_M, I_HEAT, I_OFFSET)


@njit(cache=True)
def _sigma_points(x, P, spread, sig, L):
    r"""Symmetric sigma points x, x +- columns of the square root :math:`\Pi^T L` of
    ``spread * P``, :math:`L L^T = \Pi\,(\mathrm{spread}\,P)\,\Pi^T` (Cholesky with the
    pivots :data:`_PIVOTS`), into ``sig``; the last pair of each sign (rows ``nx`` and ``2 nx``)
    differs from x in the offset only. ``L``: the (nx, nx) scratch of the permuted factor,
    written in place (no allocation)."""
    nx = x.size
    for a in range(nx):
        for b in range(nx):
            L[a, b] = 0.0
    for j in range(nx):
        pj = _PIVOTS[j]
        d = spread * P[pj, pj]
        for c in range(j):
            d -= L[j, c] * L[j, c]
        if not d > 0.0:
            raise np.linalg.LinAlgError("Matrix is not positive definite.")
        L[j, j] = math.sqrt(d)
        for a in range(j + 1, nx):
            pa = _PIVOTS[a]
            v = spread * 0.5 * (P[pa, pj] + P[pj, pa])
            for c in range(j):
                v -= L[a, c] * L[j, c]
            L[a, j] = v / L[j, j]
    for a in range(nx):
        sig[0, a] = x[a]
    for j in range(nx):
        for a in range(nx):
            pa = _PIVOTS[a]
            sig[1 + j, pa] = x[pa] + L[a, j]
            sig[1 + nx + j, pa] = x[pa] - L[a, j]


@njit(cache=True)
def _ukf_update(x, P, yi, i, fm, r, spread, wm, wc, sig, xp, Pp, H, L, hs):
    """Iterated posterior-linearisation update of sample ``i``, in place on ``x``, ``P``.

    The measurement c exp(x0 + x1) + x2 is linear in the offset (H[2] = 1 exactly) and
    nonlinear only through u = x0 + x1. Each pass draws the sigma points of the current
    posterior (x, P), regresses the exponential part on u (slope A; residual variance
    omega, the linearisation error, added to R) and redoes the linear update of the prior
    with H = [A, A, 1, 0], the line passing through the measurement at the iterate
    (Gauss-Newton intercept, as the iterated EKF: early in the window the posterior is a
    curved ridge in (ln(m T), offset) whose sigma-point mean lies off it). Up to 8 passes,
    until ln(m T) moves by less than 1e-4. Returns the normalised innovation of the prior
    (first pass). ``hs`` (sigma points) is scratch.
    """
    nx = x.size
    ns = sig.shape[0]
    c = gas_constant(fm.theta[i], fm.k, fm.gf, fm.gb) / fm.vol[i]
    for a in range(nx):
        xp[a] = x[a]
        for b in range(nx):
            Pp[a, b] = P[a, b]
    H[I_OFFSET] = 1.0
    e0 = math.nan
    for it in range(8):
        _sigma_points(x, P, spread, sig, L)
        u = x[0] + x[1]
        fm = 0.0
        for s_ in range(ns):
            # each sigma point's exponential part, once (the offset pair's is the mean's)
            hs[s_] = hs[0] if s_ == nx or s_ == 2 * nx else math.exp(sig[s_, 0] + sig[s_, 1]) * c
            fm += wm[s_] * hs[s_]
        suu = 0.0
        suf = 0.0
        for s_ in range(ns):
            du = sig[s_, 0] + sig[s_, 1] - u
            suu += wc[s_] * du * du
            suf += wc[s_] * du * (hs[s_] - fm)
        hx = math.exp(u) * c
        A = suf / suu if suu > 0.0 else hx
        om = 0.0
        for s_ in range(ns):
            du = sig[s_, 0] + sig[s_, 1] - u
            e = hs[s_] - fm - A * du
            om += wc[s_] * e * e
        H[0] = A
        H[1] = A
        # innovation of the line through h(x) with slope H, evaluated at the prior
        innov = yi - hx - x[I_OFFSET]
        for a in range(nx):
            innov -= H[a] * (xp[a] - x[a])
        s = r + om
        for a in range(nx):
            for b in range(nx):
                s += H[a] * Pp[a, b] * H[b]
        if it == 0:
            e0 = innov / math.sqrt(s)
        u_old = u
        for a in range(nx):
            pha = 0.0
            for b in range(nx):
                pha += Pp[a, b] * H[b]
            x[a] = xp[a] + pha / s * innov
        for a in range(nx):
            pha = 0.0
            for b in range(nx):
                pha += Pp[a, b] * H[b]
            for b in range(nx):
                phb = 0.0
                for d in range(nx):
                    phb += Pp[b, d] * H[d]
                P[a, b] = Pp[a, b] - pha * phb / s
        if not (abs(x[0] + x[1] - u_old) >= 1e-4):  # converged (or non-finite: the caller stops)
            break
    return e0


@njit(cache=True)
def ukf_cycle(y, fm, x0, p0, q, r, woschni, alpha, beta, kappa, out):
    """Unscented Kalman filter (additive noise, scaled sigma points) over one cycle's window.

    Arguments and return codes as :func:`ekf_cycle`; ``alpha``, ``beta``, ``kappa`` are the
    sigma-point parameters (Julier and Uhlmann; Wan and van der Merwe). The prediction
    propagates the sigma points through the RK4 step; the measurement update is an iterated
    posterior linearisation (:func:`_ukf_update`): one unscented update of the exponential
    measurement, under the wide early prior of ln(m T) the offset prior leaves, biased the
    mass by about -3 %.
    """
    n = y.size
    nx = x0.size
    ns = 2 * nx + 1
    lam = alpha * alpha * (nx + kappa) - nx
    wm = np.full(ns, 0.5 / (nx + lam))
    wc = wm.copy()
    wm[0] = lam / (nx + lam)
    wc[0] = wm[0] + 1.0 - alpha * alpha + beta
    x = x0.copy()
    P = p0.copy()
    ref = set_reference(fm.k, math.exp(x[1]), math.exp(x[0]), fm.vol[0], fm.gf, fm.gb)
    sig = np.empty((ns, nx))
    xp = np.empty(nx)
    Pp = np.empty((nx, nx))
    H = np.zeros(nx)
    L = np.empty((nx, nx))
    hs = np.empty(ns)
    for i in range(n):
        if not np.isfinite(y[i]) or y[i] <= 0.0:
            return 1
        out.e[i] = _ukf_update(x, P, y[i], i, fm, r, nx + lam, wm, wc, sig, xp, Pp, H, L, hs)
        if not _store_filtered(x, P, i, out.x, out.sd):
            return 3
        if i == n - 1:
            break
        # predict through the RK4 step (only ln T moves)
        _sigma_points(x, P, nx + lam, sig, L)
        for s_ in range(ns):
            if _temperature_bad(sig[s_]):  # a sigma point's heat scale may be negative
                return 3
            if s_ == nx or s_ == 2 * nx:  # the offset pair: the same ln T, ln m and scale as the mean
                sig[s_, 0] = sig[0, 0]
                continue
            sig[s_, 0] = _predict_log_temperature(sig[s_, 0], sig[s_, 1], sig[s_, 3], i, fm, ref, woschni)
        for a in range(nx):
            acc = 0.0
            for s_ in range(ns):
                acc += wm[s_] * sig[s_, a]
            x[a] = acc
        for a in range(nx):
            for b in range(a, nx):
                acc = q[a] if a == b else 0.0
                for s_ in range(ns):
                    acc += wc[s_] * (sig[s_, a] - x[a]) * (sig[s_, b] - x[b])
                P[a, b] = acc
                P[b, a] = acc
        if _kf_bad(x):
            return 3
    return 0


#: prior std of a state the pass treats as known (offset [Pa], heat-transfer scale [-])
KNOWN_STD = 1e-6
#: ``kind`` codes of :func:`filter_pass` and :func:`filter_passes`
EKF, UKF = 0, 1


@njit(cache=True)
def initial_state(y, v0, r_ivc, priors, offset_start, heat_start, x0, p0):
    r"""The filters' initial state and covariance (into ``x0``, ``p0``) from the first samples.

    The mass is the ideal gas law at the mean of the first (up to) five samples,
    :math:`m_0 = (\bar p_0 - \Delta p_0) V_0 / (r T_0)` (the offset start dropped if that
    is not positive), and is correlated with T and the offset through that map:
    :math:`P_0 = J\,\mathrm{diag}(\sigma_T^2, \sigma^2/n_0, \sigma_{\Delta p}^2, \sigma_h^2)\,J^T`
    with :math:`J = \partial(\ln T, \ln m, \Delta p, s_h)/\partial(T, \bar p_0, \Delta p, s_h)`.
    A zero ``offset_std`` or ``heat_std`` is a known state (:data:`KNOWN_STD`).

    Parameters
    ----------
    y : array [Pa], the window's samples
    v0 : float [m3], r_ivc : float [J/(kg K)], volume and gas constant at the window start
    priors : FilterPriors (its ``q_temperature`` unused)
    offset_start : float [Pa], heat_start : float [-], the offset and heat-transfer scale means
    x0 : array (NX,), p0 : array (NX, NX), written
    """
    t_prior, t_std, sigma = priors.t_prior, priors.t_std, priors.sigma
    offset_std, heat_std = priors.offset_std, priors.heat_std
    n0 = min(5, y.size)
    p0_mean = 0.0
    for i in range(n0):
        p0_mean += y[i]
    p0_mean /= n0
    m0 = (p0_mean - offset_start) * v0 / (r_ivc * t_prior)
    if not m0 > 0:
        m0 = p0_mean * v0 / (r_ivc * t_prior)
        offset_start = 0.0
    x0[I_T] = math.log(t_prior)
    x0[I_M] = math.log(m0)
    x0[I_OFFSET] = offset_start
    x0[I_HEAT] = heat_start
    dp0 = p0_mean - offset_start
    jac = np.eye(NX)
    jac[I_T, I_T] = 1.0 / t_prior
    jac[I_M, I_T] = -1.0 / t_prior
    jac[I_M, I_M] = 1.0 / dp0
    jac[I_M, I_OFFSET] = -1.0 / dp0
    src = np.zeros(NX)
    src[I_T] = t_std**2
    src[I_M] = sigma**2 / n0
    src[I_OFFSET] = (offset_std if offset_std > 0 else KNOWN_STD) ** 2
    src[I_HEAT] = (heat_std if heat_std > 0 else KNOWN_STD) ** 2
    for a in range(NX):
        for b in range(NX):
            acc = 0.0
            for c in range(NX):
                acc += jac[a, c] * src[c] * jac[b, c]
            p0[a, b] = acc


@njit(cache=True)
def filter_pass(kind, y, fm, priors, offset_start, heat_start, out):
    """One pass of the EKF (``kind`` :data:`EKF`) or UKF (:data:`UKF`) over a window, from
    :func:`initial_state`, on the model ``fm`` (:data:`FilterModel`, not written) with the
    priors ``priors`` (:data:`FilterPriors`). Writes into ``out`` (:data:`FilterTrace`) the
    states as [T (K), m (kg), offset (Pa), heat-transfer scale (-)] and their standard
    deviations (the kernels run in ln T, ln m; the delta method converts back; NaN where not
    reached) and the normalised innovations; returns the kernel's status code (0 ok, 1 bad
    input, 3 diverged)."""
    x0 = np.empty(NX)
    p0 = np.empty((NX, NX))
    initial_state(y, fm.v0, fm.r_ivc, priors, offset_start, heat_start, x0, p0)
    q = np.zeros(NX)
    q[I_T] = (priors.q_temperature / priors.t_prior) ** 2
    out.x[:, :] = math.nan
    out.sd[:, :] = math.nan
    out.e[:] = math.nan
    # the kernels write the Woschni coefficient and the motored exponent: on a copy of k
    work = FilterModel(fm.theta, fm.vol, fm.dvol, fm.area, fm.vol_h, fm.dvol_h, fm.area_h, fm.k.copy(), fm.gf, fm.gb,
                       fm.v0, fm.r_ivc)
    woschni = fm.k[K_WOSCHNI_COEFFICIENT]
    r = priors.sigma**2
    if kind == EKF:
        code = ekf_cycle(y, work, x0, p0, q, r, woschni, out)
    else:
        code = ukf_cycle(y, work, x0, p0, q, r, woschni, 1.0, 2.0, 3.0 - NX, out)
    for i in range(y.size):
        for j in (I_T, I_M):
            out.x[i, j] = math.exp(out.x[i, j])
            out.sd[i, j] *= out.x[i, j]
    return code


@njit(cache=True)
def filter_passes(kind, first_kind, passes, y, fm, priors, out, first):
    """The filter passes of one cycle (:func:`filter_pass`): pass 1 with the file's
    heat-transfer law (scale 1, known) places the offset; each later pass frees the scale
    (prior std ``priors.heat_std``) and starts the offset and scale at the previous pass's end
    (same prior widths), to relinearise near the answer. Pass 1 is filter ``first_kind``'s
    when later passes follow (the smoothed filters: :data:`EKF`, which only places their
    start where the UKF's sigma points cost 9 RK4 steps per sample against the EKF's one
    tangent), else ``kind``'s. The last pass run goes into ``out``, the first successful
    one into ``first`` (both :data:`FilterTrace`). Returns (the last pass's code, the number
    of successful passes); it stops at the first pass whose code is not 0."""
    known_heat = FilterPriors(priors.t_prior, priors.t_std, priors.sigma, priors.offset_std, 0.0,
                              priors.q_temperature)
    offset_start, heat_start = 0.0, 1.0
    done = 0
    code = 0
    for n_pass in range(passes):
        kind_pass = first_kind if n_pass == 0 and passes > 1 else kind
        code = filter_pass(kind_pass, y, fm, priors if n_pass > 0 else known_heat, offset_start, heat_start, out)
        if code != 0:
            break
        if done == 0:
            first.x[:, :] = out.x
            first.sd[:, :] = out.sd
            first.e[:] = out.e
        done += 1
        offset_start = out.x[y.size - 1, I_OFFSET]
        heat_start = out.x[y.size - 1, I_HEAT]
    return code, done


@njit(cache=True)
def innovation_statistics(e):
    """(count, mean square [-], correlation time [samples]) of the finite entries of the
    normalised innovations ``e`` (:func:`uncertainty.correlation_time` with its default
    lags; NaN where none is finite): :func:`ekf.innovation_consistency`'s sums, compiled
    (its numpy calls on a window's few dozen innovations cost 10 us per cycle)."""
    f = finite_values(e)
    n = f.size
    if n == 0:
        return 0, math.nan, math.nan
    return n, np.dot(f, f) / n, _correlation_time_kernel(f, max(2, n // 4))
