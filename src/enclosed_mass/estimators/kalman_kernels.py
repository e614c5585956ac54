r"""Compiled loops (numba) of the Kalman filters :mod:`.ekf` and :mod:`.ukf`.

State :math:`x = [\ln T, \ln m, \Delta p, s_h]` on the closed-phase model of
:mod:`enclosed_mass.closed_model` (its :meth:`~enclosed_mass.closed_model.ClosedModel.kernel_arguments`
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

import numpy as np
from numba import njit

from ..closed_model import K_WOSCHNI_COEFFICIENT, gas_constant, rk4_step, set_reference

__all__ = ["ekf_cycle", "ukf_cycle", "NX", "I_T", "I_M", "I_OFFSET", "I_HEAT"]

#: Plausible filter temperature range [K]; a state outside it ends the cycle as diverged.
T_MIN, T_MAX = 150.0, 4000.0
#: |heat-transfer scale| beyond which the state is diverged [-]
HEAT_SCALE_MAX = 20.0
#: State indices: ln T, ln m, offset [Pa], heat-transfer scale [-]
I_T, I_M, I_OFFSET, I_HEAT = 0, 1, 2, 3
NX = 4


@njit(cache=True)
def _kf_measure(x, i, theta, vol, k, gf, gb):
    return math.exp(x[0] + x[1]) * gas_constant(theta[i], k, gf, gb) / vol[i] + x[2]


@njit(cache=True)
def _kf_predict(x, i, theta, vol, dvol, area, vol_h, dvol_h, area_h, k, gf, gb, p1, t1, v1, woschni):
    """One RK4 step of the state; ``woschni`` [-] is the engine file's Woschni coefficient
    (the state's heat-transfer scale multiplies it)."""
    m = math.exp(x[1])
    k[K_WOSCHNI_COEFFICIENT] = woschni * x[3]
    y = x.copy()
    t, _ = rk4_step(math.exp(x[0]), m, i, theta, vol, dvol, area, vol_h, dvol_h, area_h, k, gf, gb, p1, t1, v1)
    y[0] = math.log(t) if t > 0.0 else math.nan
    return y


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
def ekf_cycle(y, theta, vol, dvol, area, vol_h, dvol_h, area_h, k, gf, gb, x0, p0, q, r, woschni, out_x, out_sd,
              out_e):
    """Extended (iterated) Kalman filter over one cycle's window; returns a status code.

    ``y`` [Pa] measured samples; ``x0``, ``p0`` initial state (:data:`NX`) and covariance;
    ``q`` (nx,) process variance per step; ``r`` [Pa^2] measurement variance; ``woschni``
    [-] the file's Woschni coefficient. Writes the filtered state and its standard
    deviations per sample, and the normalised innovations into ``out_e``. Returns 0 (ok),
    1 (bad input: non-finite or non-positive sample), 3 (diverged: state left 150..4000 K
    or m <= 0).
    """
    n = y.size
    nx = x0.size
    x = x0.copy()
    P = p0.copy()
    p1, t1, v1 = set_reference(k, math.exp(x[1]), math.exp(x[0]), vol[0], gf, gb)
    H = np.zeros(nx)
    H[I_OFFSET] = 1.0
    for i in range(n):
        if not np.isfinite(y[i]) or y[i] <= 0.0:
            return 1
        # iterated update (Gauss-Newton on the measurement): early in the window the
        # offset prior leaves ln(m T) uncertain by tens of per cent, too much for one
        # linearisation of the exponential
        xp = x.copy()
        for it in range(4):
            pm = math.exp(x[0] + x[1]) * gas_constant(theta[i], k, gf, gb) / vol[i]
            H[0] = pm
            H[1] = pm
            PH = P @ H
            s = H @ PH + r
            K = PH / s
            innov = y[i] - _kf_measure(x, i, theta, vol, k, gf, gb) - H @ (xp - x)
            if it == 0:
                out_e[i] = innov / math.sqrt(s)
            x = xp + K * innov
        IKH = np.eye(nx) - np.outer(K, H)
        P = IKH @ P @ IKH.T + r * np.outer(K, K)  # Joseph form keeps P symmetric positive
        if not _store_filtered(x, P, i, out_x, out_sd):
            return 3
        if i == n - 1:
            break
        # predict: Jacobian of the RK4 step by forward differences
        xn = _kf_predict(x, i, theta, vol, dvol, area, vol_h, dvol_h, area_h, k, gf, gb, p1, t1, v1, woschni)
        F = np.eye(nx)
        for j in (I_T, I_M, I_HEAT):
            dx = x.copy()
            step = 1e-6
            dx[j] += step
            xd = _kf_predict(dx, i, theta, vol, dvol, area, vol_h, dvol_h, area_h, k, gf, gb, p1, t1, v1, woschni)
            F[0, j] = (xd[0] - xn[0]) / step
        x = xn
        P = F @ P @ F.T + np.diag(q)
        if _kf_bad(x):
            return 3
    return 0


@njit(cache=True)
def _sigma_points(x, P, spread, sig):
    """Symmetric sigma points x, x +- columns of chol(spread * P), into ``sig``."""
    nx = x.size
    L = np.linalg.cholesky(spread * (0.5 * (P + P.T)))
    sig[0] = x
    for j in range(nx):
        sig[1 + j] = x + L[:, j]
        sig[1 + nx + j] = x - L[:, j]


@njit(cache=True)
def _ukf_update(x, P, yi, i, theta, vol, k, gf, gb, r, spread, wm, wc, sig, xp, Pp, H):
    """Iterated posterior-linearisation update of sample ``i``, in place on ``x``, ``P``.

    The measurement c exp(x0 + x1) + x2 is linear in the offset (H[2] = 1 exactly) and
    nonlinear only through u = x0 + x1. Each pass draws the sigma points of the current
    posterior (x, P), regresses the exponential part on u (slope A; residual variance
    omega, the linearisation error, added to R) and redoes the linear update of the prior
    with H = [A, A, 1, 0], the line passing through the measurement at the iterate
    (Gauss-Newton intercept, as the iterated EKF: early in the window the posterior is a
    curved ridge in (ln(m T), offset) whose sigma-point mean lies off it). Up to 8 passes,
    until ln(m T) moves by less than 1e-4. Returns the normalised innovation of the prior
    (first pass).
    """
    nx = x.size
    ns = sig.shape[0]
    c = gas_constant(theta[i], k, gf, gb) / vol[i]
    for a in range(nx):
        xp[a] = x[a]
        for b in range(nx):
            Pp[a, b] = P[a, b]
    H[I_OFFSET] = 1.0
    e0 = math.nan
    for it in range(8):
        _sigma_points(x, P, spread, sig)
        u = x[0] + x[1]
        fm = 0.0
        for s_ in range(ns):
            fm += wm[s_] * math.exp(sig[s_, 0] + sig[s_, 1]) * c
        suu = 0.0
        suf = 0.0
        for s_ in range(ns):
            du = sig[s_, 0] + sig[s_, 1] - u
            suu += wc[s_] * du * du
            suf += wc[s_] * du * (math.exp(sig[s_, 0] + sig[s_, 1]) * c - fm)
        hx = math.exp(u) * c
        A = suf / suu if suu > 0.0 else hx
        om = 0.0
        for s_ in range(ns):
            du = sig[s_, 0] + sig[s_, 1] - u
            e = math.exp(sig[s_, 0] + sig[s_, 1]) * c - fm - A * du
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
def ukf_cycle(y, theta, vol, dvol, area, vol_h, dvol_h, area_h, k, gf, gb, x0, p0, q, r, woschni, alpha, beta,
              kappa, out_x, out_sd, out_e):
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
    p1, t1, v1 = set_reference(k, math.exp(x[1]), math.exp(x[0]), vol[0], gf, gb)
    sig = np.empty((ns, nx))
    xp = np.empty(nx)
    Pp = np.empty((nx, nx))
    H = np.zeros(nx)
    for i in range(n):
        if not np.isfinite(y[i]) or y[i] <= 0.0:
            return 1
        out_e[i] = _ukf_update(x, P, y[i], i, theta, vol, k, gf, gb, r, nx + lam, wm, wc, sig, xp, Pp, H)
        if not _store_filtered(x, P, i, out_x, out_sd):
            return 3
        if i == n - 1:
            break
        # predict through the RK4 step
        _sigma_points(x, P, nx + lam, sig)
        for s_ in range(ns):
            if _temperature_bad(sig[s_]):  # a sigma point's heat scale may be negative
                return 3
            sig[s_] = _kf_predict(sig[s_], i, theta, vol, dvol, area, vol_h, dvol_h, area_h, k, gf, gb, p1, t1, v1,
                                  woschni)
        x = np.zeros(nx)
        for s_ in range(ns):
            x += wm[s_] * sig[s_]
        P = np.diag(q.copy())
        for s_ in range(ns):
            d = sig[s_] - x
            P += wc[s_] * np.outer(d, d)
        if _kf_bad(x):
            return 3
    return 0
