r"""Compiled inner loops (numba) of the estimators. Nothing but loops lives here.

High-gain observer (the paper's eq. 25 with the sign of PAPER-NOTES item 2) in the
triangular coordinates (23), corrected eq. (24):

.. math::

    \dot{\hat z}_1 &= \hat z_2 + \alpha \hat z_1 - a_2 Q + \ell_1 (y - \hat z_1) \\
    \dot{\hat z}_2 &= \beta \hat z_2 + 2\frac{\hat z_2^2}{\hat z_1}
                      - 2 a_2 Q \frac{\hat z_2}{\hat z_1} + \ell_2 (y - \hat z_1)

with :math:`\alpha = a_1 - a_4 k_0 T_w` [1/s],
:math:`\beta = \dot a_4/a_4 + a_1 + a_3 - 2 a_4 k_0 T_w` [1/s],
:math:`\ell_1 = \lambda K_{0,1}` [1/s], :math:`\ell_2 = \lambda^2 K_{0,2}` [1/s^2].

Crank-angle domain: the samples are uniform in :math:`\theta`; since
:math:`d/d\theta = (1/\omega)\,d/dt` at constant speed, a step of :math:`\Delta\theta`
[rad] is a time step :math:`h = \Delta\theta/\omega` [s] of the time-unit field above; the
kernels take that ``h``.

Classic RK4 from sample *i* to *i+1* needs the field at the half step. The
coefficients (:math:`\alpha, \beta, a_2`) are passed exactly at the half steps
(computed from the geometry by the caller). The measured pressure ``y`` and the
heat-release rate ``q`` are known only on the samples and are interpolated at the half
step inside the kernel:

* ``cubic = False``: linear, :math:`y_{i+1/2} = (y_i + y_{i+1})/2`, error
  :math:`-\Delta^2 y''/8` -- the observer is then second order in the step;
* ``cubic = True`` (default of the estimators): 4-point Lagrange,
  :math:`y_{i+1/2} = (-y_{i-1} + 9 y_i + 9 y_{i+1} - y_{i+2})/16` (one-sided
  :math:`(5, 15, -5, 1)/16` at the ends), error :math:`O(\Delta^4)` -- fourth order.
  Its noise gain (sum of squared weights 0.64 against 0.5) is nearly the same.

Per-sample flags (``int8``):

* ``FLAG_OK = 0``;
* ``FLAG_BAD_INPUT = 1``: a pressure sample is non-finite or <= 0 (or ``q`` is
  non-finite) at or before this sample;
* ``FLAG_IMPLAUSIBLE = 2``: this sample's state is outside the physical domain but
  finite: :math:`\hat z_2 \ge 0` (physical :math:`z_2 = a_4 k_1 p T < 0` because
  :math:`a_4 < 0`; at :math:`\hat z_2 = 0` the temperature passes through zero and the
  mass through infinity) or
  :math:`\hat T = \hat z_2/(a_4 k_1 \hat z_1)` outside ``[t_min, t_max]``. The
  integration goes on (the high gain usually pulls the state back); the sample's
  temperature and mass must not be used.
* ``FLAG_DIVERGED = 3``: the state diverged at or before this sample: non-finite,
  :math:`\hat z_1 \le 0`, or :math:`|\hat T| >` ``t_div`` (the state escaped).

After a bad input or a divergence the integration stops: that and every later sample keep
the flag and ``NaN`` states, so no number is produced from a broken trajectory.

References
----------
The paper, eqs. (14), (22)-(26); PAPER-NOTES items 1 and 2.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .closed_model import K_Q, gas_constant, rk4_step, set_reference

__all__ = [
    "FLAG_OK",
    "FLAG_BAD_INPUT",
    "FLAG_IMPLAUSIBLE",
    "FLAG_DIVERGED",
    "observe_cycle_rk4",
    "observe_batch_rk4",
    "observe_cycle_euler",
    "observe_batch_euler",
]

FLAG_OK = 0
FLAG_BAD_INPUT = 1
FLAG_IMPLAUSIBLE = 2
FLAG_DIVERGED = 3


@njit(cache=True, inline="always")
def _mid(v, i, n, cubic):
    """Value of a uniformly sampled series half-way between samples i and i+1."""
    if not cubic or n < 4:
        return 0.5 * (v[i] + v[i + 1])
    if i == 0:
        return (5.0 * v[0] + 15.0 * v[1] - 5.0 * v[2] + v[3]) * 0.0625
    if i == n - 2:
        return (v[n - 4] - 5.0 * v[n - 3] + 15.0 * v[n - 2] + 5.0 * v[n - 1]) * 0.0625
    return (9.0 * (v[i] + v[i + 1]) - v[i - 1] - v[i + 2]) * 0.0625


@njit(cache=True, inline="always")
def _field(z1, z2, alpha, beta, a2q, y, l1, l2):
    """Observer right-hand side [Pa/s], [Pa/s^2]; a2q = a2*Q [Pa/s]."""
    inv = 1.0 / z1
    innov = y - z1
    d1 = z2 + alpha * z1 - a2q + l1 * innov
    d2 = beta * z2 + 2.0 * z2 * (z2 - a2q) * inv + l2 * innov
    return d1, d2


@njit(cache=True, inline="always")
def _state_flag(z1, z2, a4k1, t_min, t_max, t_div):
    """FLAG_OK, FLAG_IMPLAUSIBLE or FLAG_DIVERGED for one state."""
    if not (np.isfinite(z1) and np.isfinite(z2)) or z1 <= 0.0:
        return FLAG_DIVERGED
    t = z2 / (a4k1 * z1)
    if not (abs(t) <= t_div):
        return FLAG_DIVERGED
    if z2 >= 0.0 or not (t >= t_min and t <= t_max):
        return FLAG_IMPLAUSIBLE
    return FLAG_OK


@njit(cache=True, inline="always")
def _bad_input(y, q, i, has_q):
    if not (np.isfinite(y[i]) and y[i] > 0.0):
        return True
    if has_q and not np.isfinite(q[i]):
        return True
    return False


@njit(cache=True)
def _first_bad_input(y, q, has_q):
    """Index of the first non-finite or non-positive pressure (or non-finite q), else n."""
    for i in range(y.shape[0]):
        if _bad_input(y, q, i, has_q):
            return i
    return y.shape[0]


@njit(cache=True)
def _fill_flag(out_z1, out_z2, out_flag, start, code):
    for j in range(start, out_z1.shape[0]):
        out_z1[j] = np.nan
        out_z2[j] = np.nan
        out_flag[j] = code


@njit(cache=True)
def observe_cycle_rk4(y, q, alpha, alpha_m, beta, beta_m, a2, a2_m, a4k1, h, l1, l2,
                      z10, z20, cubic, t_min, t_max, t_div, out_z1, out_z2, out_flag):
    r"""High-gain observer over one cycle window, classic RK4 at the sample resolution.

    Parameters
    ----------
    y : float64[n] [Pa]
        Measured pressure on a uniform crank-angle grid (the window only).
    q : float64[n] or float64[0] [W]
        Heat-release rate on the grid; length 0 means no heat release.
    alpha, beta : float64[n] [1/s]
        Coefficients of the triangular field on the grid (see module docstring).
    alpha_m, beta_m : float64[n-1] [1/s]
        The same at the half steps.
    a2 : float64[n] [1/m3]; a2_m : float64[n-1] [1/m3]
        :math:`a_2 = -r/(c_v V)` on the grid and at the half steps.
    a4k1 : float64[n] [1/(s K)]
        :math:`a_4 k_1` on the grid (temperature check only).
    h : float [s]
        Time step :math:`\Delta\theta/\omega`.
    l1 : float [1/s]; l2 : float [1/s^2]
        :math:`\lambda K_{0,1}`, :math:`\lambda^2 K_{0,2}`.
    z10 : float [Pa]; z20 : float [Pa/s]
        Initial state at the first sample.
    cubic : bool
        Half-step interpolation of ``y`` and ``q``: cubic (True) or linear (False).
    t_min, t_max : float [K]
        Plausible temperature range; outside it the sample is flagged implausible.
    t_div : float [K]
        Divergence bound: :math:`|\hat T| > t_{div}` stops the integration.
    out_z1, out_z2 : float64[n] ([Pa], [Pa/s]); out_flag : int8[n]
        Outputs, written in place.
    """
    has_q = q.shape[0] > 0
    n = _first_bad_input(y, q, has_q)
    _fill_flag(out_z1, out_z2, out_flag, n, FLAG_BAD_INPUT)
    z1 = z10
    z2 = z20
    for i in range(n):
        f = _state_flag(z1, z2, a4k1[i], t_min, t_max, t_div)
        if f == FLAG_DIVERGED:
            _fill_flag(out_z1, out_z2, out_flag, i, FLAG_DIVERGED)
            return
        out_z1[i] = z1
        out_z2[i] = z2
        out_flag[i] = f
        if i == n - 1:
            break
        qi = q[i] if has_q else 0.0
        qn = q[i + 1] if has_q else 0.0
        qm = _mid(q, i, n, cubic) if has_q else 0.0
        ym = _mid(y, i, n, cubic)
        a2q0 = a2[i] * qi
        a2qm = a2_m[i] * qm
        a2q1 = a2[i + 1] * qn
        hh = 0.5 * h
        k11, k12 = _field(z1, z2, alpha[i], beta[i], a2q0, y[i], l1, l2)
        k21, k22 = _field(z1 + hh * k11, z2 + hh * k12, alpha_m[i], beta_m[i], a2qm, ym, l1, l2)
        k31, k32 = _field(z1 + hh * k21, z2 + hh * k22, alpha_m[i], beta_m[i], a2qm, ym, l1, l2)
        k41, k42 = _field(z1 + h * k31, z2 + h * k32, alpha[i + 1], beta[i + 1], a2q1,
                          y[i + 1], l1, l2)
        s = h / 6.0
        z1 = z1 + s * (k11 + 2.0 * (k21 + k31) + k41)
        z2 = z2 + s * (k12 + 2.0 * (k22 + k32) + k42)


#: Cycles advanced together by :func:`observe_batch_rk4`: independent dependency chains
#: interleaved in one thread (the single-cycle RK4 is bound by the latency of its chain)
#: and computed with SIMD instructions (one AVX2 vector holds 4 lanes).
LANES = 8
# Lane work buffer of :func:`_observe_lanes_rk4`: float64[_NW * LANES], field f of lane k
# at f * LANES + k. One flat array with constant offsets lets the compiler prove that the
# fields do not overlap, which it needs to vectorise the 8-trip lane loops.
_Z1, _Z2, _Y0, _YM, _Y1, _Q0, _QM, _Q1, _END, _FL = range(10)
_NW = 10
_BENIGN_Z1 = 1.0e5  # state and input of an idle lane (finished, stopped or padding): keep
_BENIGN_Z2 = -1.0e5  # its arithmetic finite and normal; its results are never stored


@njit(cache=True, error_model="numpy")
def _lanes_step(w, al0, alm, al1, be0, bem, be1, b0, bm, b1, h, l1, l2, i, a4k1,
                t_min, t_max, t_div):
    """One RK4 step, sample ``i`` to ``i + 1``, of every lane (the arithmetic of
    :func:`observe_cycle_rk4`, in the same order), then the :func:`_state_flag` of the new
    state into ``w[_FL]`` (``a4k1`` of sample ``i + 1``): the same tests on the same ``t``,
    written without branches (as 0., 2., 3.). Lanes that do not step (``i + 1 >= end``)
    are reset to the benign state."""
    hh = 0.5 * h
    s = h / 6.0
    fn = float(i + 1)
    for k in range(LANES):
        a = w[_Z1 * LANES + k]
        b = w[_Z2 * LANES + k]
        ym = w[_YM * LANES + k]
        a2q0 = b0 * w[_Q0 * LANES + k]
        a2qm = bm * w[_QM * LANES + k]
        a2q1 = b1 * w[_Q1 * LANES + k]
        k11, k12 = _field(a, b, al0, be0, a2q0, w[_Y0 * LANES + k], l1, l2)
        k21, k22 = _field(a + hh * k11, b + hh * k12, alm, bem, a2qm, ym, l1, l2)
        k31, k32 = _field(a + hh * k21, b + hh * k22, alm, bem, a2qm, ym, l1, l2)
        k41, k42 = _field(a + h * k31, b + h * k32, al1, be1, a2q1, w[_Y1 * LANES + k], l1, l2)
        na = a + s * (k11 + 2.0 * (k21 + k31) + k41)
        nb = b + s * (k12 + 2.0 * (k22 + k32) + k42)
        step = fn < w[_END * LANES + k]
        a = na if step else _BENIGN_Z1
        b = nb if step else _BENIGN_Z2
        w[_Z1 * LANES + k] = a
        w[_Z2 * LANES + k] = b
        t = b / (a4k1 * a)
        ok = (abs(a) < np.inf) & (abs(b) < np.inf) & (a > 0.0) & (abs(t) <= t_div)
        plausible = (b < 0.0) & (t >= t_min) & (t <= t_max)
        w[_FL * LANES + k] = FLAG_OK if ok & plausible else (FLAG_IMPLAUSIBLE if ok else FLAG_DIVERGED)


@njit(cache=True)
def _observe_lanes_rk4(y, q, alpha, alpha_m, beta, beta_m, a2, a2_m, a4k1, h, l1, l2,
                       z10, z20, cubic, t_min, t_max, t_div, out_z1, out_z2, out_flag, c0, m):
    """Rows ``c0 .. c0+m-1`` (``m <= LANES``) of :func:`observe_batch_rk4` in lock-step.

    Lane ``k`` performs exactly the arithmetic of :func:`observe_cycle_rk4` on row
    ``c0+k``, in the same order. Per lane, ``end[k]`` is the number of samples it writes:
    first its first bad input (the single-cycle kernel's ``n``), lowered to the sample of
    divergence if the state diverges. The lane writes sample ``i`` while ``i < end[k]`` and
    steps while ``i + 1 < end[k]``. Idle lanes (finished, diverged, or padding past ``m``)
    go on computing on benign values, so the vectorised lane loop (:func:`_lanes_step`:
    RK4 step and flag of the new state) has no branches; the scalar loop around it ends
    diverged lanes, stores the live lanes' samples and gathers their next inputs.
    """
    has_q = q.shape[1] > 0
    stop = np.zeros(LANES, np.int64)
    end = np.zeros(LANES, np.int64)
    w = np.zeros(_NW * LANES)
    w[_Z1 * LANES:(_Z1 + 1) * LANES] = _BENIGN_Z1
    w[_Z2 * LANES:(_Z2 + 1) * LANES] = _BENIGN_Z2
    w[_Y0 * LANES:(_Y1 + 1) * LANES] = _BENIGN_Z1
    nmax = 0
    for k in range(m):
        c = c0 + k
        nk = _first_bad_input(y[c], q[c], has_q)
        _fill_flag(out_z1[c], out_z2[c], out_flag[c], nk, FLAG_BAD_INPUT)
        stop[k] = nk
        end[k] = nk
        w[_END * LANES + k] = nk
        if nk > 0:
            w[_Z1 * LANES + k] = z10[c]
            w[_Z2 * LANES + k] = z20[c]
            w[_FL * LANES + k] = _state_flag(z10[c], z20[c], a4k1[0], t_min, t_max, t_div)
        nmax = max(nmax, nk)
    for i in range(nmax):
        n_step = 0
        for k in range(m):
            if i >= end[k]:
                continue
            c = c0 + k
            if w[_FL * LANES + k] == FLAG_DIVERGED:  # the lane ends here
                _fill_flag(out_z1[c], out_z2[c], out_flag[c], i, FLAG_DIVERGED)
                end[k] = i
                w[_END * LANES + k] = i
                continue
            out_z1[c, i] = w[_Z1 * LANES + k]
            out_z2[c, i] = w[_Z2 * LANES + k]
            out_flag[c, i] = np.int8(w[_FL * LANES + k])
            if i + 1 < end[k]:
                n_step += 1
                yc = y[c]
                w[_Y0 * LANES + k] = yc[i]
                w[_YM * LANES + k] = _mid(yc, i, stop[k], cubic)
                w[_Y1 * LANES + k] = yc[i + 1]
                if has_q:
                    qc = q[c]
                    w[_Q0 * LANES + k] = qc[i]
                    w[_QM * LANES + k] = _mid(qc, i, stop[k], cubic)
                    w[_Q1 * LANES + k] = qc[i + 1]
            else:  # the lane ends after this sample: benign inputs from now on
                w[_Y0 * LANES + k] = _BENIGN_Z1
                w[_YM * LANES + k] = _BENIGN_Z1
                w[_Y1 * LANES + k] = _BENIGN_Z1
                w[_Q0 * LANES + k] = 0.0
                w[_QM * LANES + k] = 0.0
                w[_Q1 * LANES + k] = 0.0
        if n_step == 0:
            break
        _lanes_step(w, alpha[i], alpha_m[i], alpha[i + 1], beta[i], beta_m[i], beta[i + 1],
                    a2[i], a2_m[i], a2[i + 1], h, l1, l2, i, a4k1[i + 1], t_min, t_max, t_div)


@njit(cache=True, parallel=True)
def observe_batch_rk4(y, q, alpha, alpha_m, beta, beta_m, a2, a2_m, a4k1, h, l1, l2,
                      z10, z20, cubic, t_min, t_max, t_div, out_z1, out_z2, out_flag):
    r""":func:`observe_cycle_rk4` over many cycles, in lane groups run in parallel.

    ``y`` is float64[cycles, n]; ``q`` float64[cycles, n] or float64[cycles, 0];
    ``z10``, ``z20`` float64[cycles]; outputs [cycles, n]. The coefficient arrays are
    shared by all cycles (same grid and speed).

    The cycles are taken :data:`LANES` (8) at a time and advanced in lock-step
    (:func:`_observe_lanes_rk4`): one cycle's RK4 is a serial chain of dependent divisions
    and multiply-adds, so a single cycle leaves the core mostly waiting on latency; 8
    independent chains fill the pipeline (and let the compiler vectorise across lanes).
    Each lane keeps its own stop (first bad input) and divergence sample; the last group
    may be partial (a last group of one cycle runs the single-cycle kernel). The lane
    groups are spread over the threads (``prange``). Every lane performs exactly the
    operations of the single-cycle kernel in the same order, so the results are identical
    bit for bit (tested). One difference off the normal path: an RK4 stage that hits
    ``zhat1 = 0`` exactly gives ``inf`` here (numpy error model, the sample after
    is flagged diverged) where the single-cycle kernel raises ``ZeroDivisionError``.
    """
    nc = y.shape[0]
    for g in prange((nc + LANES - 1) // LANES):
        c0 = g * LANES
        if nc - c0 == 1:  # a lone cycle: the lanes would only add padding work
            observe_cycle_rk4(y[c0], q[c0], alpha, alpha_m, beta, beta_m, a2, a2_m, a4k1, h,
                              l1, l2, z10[c0], z20[c0], cubic, t_min, t_max, t_div,
                              out_z1[c0], out_z2[c0], out_flag[c0])
            continue
        _observe_lanes_rk4(y, q, alpha, alpha_m, beta, beta_m, a2, a2_m, a4k1, h, l1, l2,
                           z10, z20, cubic, t_min, t_max, t_div, out_z1, out_z2, out_flag,
                           c0, min(LANES, nc - c0))


@njit(cache=True)
def observe_cycle_euler(y, q, alpha, beta, a2, a4k1, h, l1, l2, z10, z20, t_min, t_max,
                        t_div, out_z1, out_z2, out_flag):
    r"""Explicit-Euler observer on a fixed time grid (the paper's 50 us; reproduction only).

    Same arguments as :func:`observe_cycle_rk4` without half-step arrays; ``y``, ``q`` and
    the coefficients are given on the integration grid of step ``h`` [s].
    """
    has_q = q.shape[0] > 0
    n = _first_bad_input(y, q, has_q)
    _fill_flag(out_z1, out_z2, out_flag, n, FLAG_BAD_INPUT)
    z1 = z10
    z2 = z20
    for i in range(n):
        f = _state_flag(z1, z2, a4k1[i], t_min, t_max, t_div)
        if f == FLAG_DIVERGED:
            _fill_flag(out_z1, out_z2, out_flag, i, FLAG_DIVERGED)
            return
        out_z1[i] = z1
        out_z2[i] = z2
        out_flag[i] = f
        qi = q[i] if has_q else 0.0
        d1, d2 = _field(z1, z2, alpha[i], beta[i], a2[i] * qi, y[i], l1, l2)
        z1 = z1 + h * d1
        z2 = z2 + h * d2


@njit(cache=True, parallel=True)
def observe_batch_euler(y, q, alpha, beta, a2, a4k1, h, l1, l2, z10, z20, t_min, t_max,
                        t_div, out_z1, out_z2, out_flag):
    """:func:`observe_cycle_euler` over many cycles in parallel (rows of ``y``)."""
    for c in prange(y.shape[0]):
        observe_cycle_euler(y[c], q[c], alpha, beta, a2, a4k1, h, l1, l2, z10[c], z20[c],
                            t_min, t_max, t_div, out_z1[c], out_z2[c], out_flag[c])


# ----------------------------------------------------------------- Kalman filters
# State x = [ln T, ln m, offset (Pa)] on the closed-phase model of closed_model; the
# measurement is p = m r(theta) T / V + offset. Logarithms make the ideal-gas constraint
# (the pressure level fixes m T) linear in the state, which the EKF needs: in (T, m) its
# curvature would be mistaken for information. ``nx`` = 2 leaves the offset out.

@njit(cache=True)
def _kf_measure(x, i, theta, vol, k, gf, gb):
    return math.exp(x[0] + x[1]) * gas_constant(theta[i], k, gf, gb) / vol[i] + (x[2] if x.size > 2 else 0.0)


@njit(cache=True)
def _kf_predict(x, i, theta, vol, dvol, area, vol_h, dvol_h, area_h, k, gf, gb, p1, t1, v1, q_per_mass):
    m = math.exp(x[1])
    k[K_Q] = q_per_mass * m  # heat release scales with the fuel, hence with the mass
    y = x.copy()
    t, _ = rk4_step(math.exp(x[0]), m, i, theta, vol, dvol, area, vol_h, dvol_h, area_h, k, gf, gb, p1, t1, v1)
    y[0] = math.log(t) if t > 0.0 else math.nan
    return y


@njit(cache=True)
def _kf_bad(x):
    return not (np.isfinite(x[0]) and np.isfinite(x[1])) or x[0] < math.log(150.0) or x[0] > math.log(4000.0)


@njit(cache=True)
def ekf_cycle(y, theta, vol, dvol, area, vol_h, dvol_h, area_h, k, gf, gb, x0, p0, q, r, q_per_mass, out_x, out_sd):
    """Extended (iterated) Kalman filter over one cycle's window; returns a status code.

    ``y`` [Pa] measured samples; ``x0``, ``p0`` initial state and covariance; ``q``
    (nx,) process variance per step; ``r`` [Pa^2] measurement variance. Writes the
    filtered state and its standard deviations per sample. Returns 0 (ok), 1 (bad input:
    non-finite or non-positive sample), 3 (diverged: state left 150..4000 K or m <= 0).
    """
    n = y.size
    nx = x0.size
    x = x0.copy()
    P = p0.copy()
    p1, t1, v1 = set_reference(k, math.exp(x[1]), math.exp(x[0]), vol[0], gf, gb)
    H = np.zeros(nx)
    for i in range(n):
        if not np.isfinite(y[i]) or y[i] <= 0.0:
            return 1
        # iterated update (Gauss-Newton on the measurement): early in the window the
        # offset prior leaves ln(m T) uncertain by tens of per cent, too much for one
        # linearisation of the exponential
        xp = x.copy()
        if nx > 2:
            H[2] = 1.0
        for _ in range(4):
            pm = math.exp(x[0] + x[1]) * gas_constant(theta[i], k, gf, gb) / vol[i]
            H[0] = pm
            H[1] = pm
            PH = P @ H
            s = H @ PH + r
            K = PH / s
            innov = y[i] - _kf_measure(x, i, theta, vol, k, gf, gb) - H @ (xp - x)
            x = xp + K * innov
        IKH = np.eye(nx) - np.outer(K, H)
        P = IKH @ P @ IKH.T + r * np.outer(K, K)  # Joseph form keeps P symmetric positive
        if _kf_bad(x):
            return 3
        out_x[i] = x
        for j in range(nx):
            out_sd[i, j] = np.sqrt(max(P[j, j], 0.0))
        if i == n - 1:
            break
        # predict: Jacobian of the RK4 step by forward differences
        xn = _kf_predict(x, i, theta, vol, dvol, area, vol_h, dvol_h, area_h, k, gf, gb, p1, t1, v1, q_per_mass)
        F = np.eye(nx)
        for j in range(2):
            dx = x.copy()
            step = 1e-6
            dx[j] += step
            xd = _kf_predict(dx, i, theta, vol, dvol, area, vol_h, dvol_h, area_h, k, gf, gb, p1, t1, v1, q_per_mass)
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
    with H = [A, A, 1], the line passing through the measurement at the iterate
    (Gauss-Newton intercept, as the iterated EKF: early in the window the posterior is a
    curved ridge in (ln(m T), offset) whose sigma-point mean lies off it). Up to 8 passes,
    until ln(m T) moves by less than 1e-4.
    """
    nx = x.size
    ns = sig.shape[0]
    c = gas_constant(theta[i], k, gf, gb) / vol[i]
    for a in range(nx):
        xp[a] = x[a]
        for b in range(nx):
            Pp[a, b] = P[a, b]
    if nx > 2:
        H[2] = 1.0
    for _ in range(8):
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
        innov = yi - hx - (x[2] if nx > 2 else 0.0)
        for a in range(nx):
            innov -= H[a] * (xp[a] - x[a])
        s = r + om
        for a in range(nx):
            for b in range(nx):
                s += H[a] * Pp[a, b] * H[b]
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


@njit(cache=True)
def ukf_cycle(y, theta, vol, dvol, area, vol_h, dvol_h, area_h, k, gf, gb, x0, p0, q, r, q_per_mass, alpha, beta,
              kappa, out_x, out_sd):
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
        _ukf_update(x, P, y[i], i, theta, vol, k, gf, gb, r, nx + lam, wm, wc, sig, xp, Pp, H)
        if _kf_bad(x):
            return 3
        out_x[i] = x
        for j in range(nx):
            out_sd[i, j] = np.sqrt(max(P[j, j], 0.0))
        if i == n - 1:
            break
        # predict through the RK4 step
        _sigma_points(x, P, nx + lam, sig)
        for s_ in range(ns):
            if _kf_bad(sig[s_]):
                return 3
            sig[s_] = _kf_predict(sig[s_], i, theta, vol, dvol, area, vol_h, dvol_h, area_h, k, gf, gb, p1, t1, v1,
                                  q_per_mass)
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
