r"""Compiled kernel (numba) of the high-gain observer: one cycle, many cycles, Euler.

High-gain observer (the paper's eq. 25 with the sign of PAPER-NOTES item 2) in the
triangular coordinates (23), corrected eq. (24):

.. math::

    \dot{\hat z}_1 &= \hat z_2 + \alpha \hat z_1 - a_2 Q + \ell_1 (y - \hat z_1) \\
    \dot{\hat z}_2 &= \beta \hat z_2 + 2\frac{\hat z_2^2}{\hat z_1}
                      - 2 a_2 Q \frac{\hat z_2}{\hat z_1} + \ell_2 (y - \hat z_1)

with :math:`\alpha, \beta` [1/s] of :func:`enclosed_mass.models.reduced_model.triangular_coefficients`
(the field itself is :func:`enclosed_mass.models.reduced_model.triangular_rates`),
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
  :math:`\hat T = \hat z_2/(a_4 k_1 \hat z_1)` outside ``[t_min, t_max]`` (``z2_scale`` is
  :math:`a_4 k_1` [1/(s K)], so that :math:`z_2 = a_4 k_1 p T`). The
  integration goes on (the high gain usually pulls the state back); the sample's
  temperature and mass must not be used.
* ``FLAG_DIVERGED = 3``: the state diverged at or before this sample: non-finite,
  :math:`\hat z_1 \le 0`, or :math:`|\hat T| >` ``t_div`` (the state escaped; the runners pass
  ``diverged_temperature`` of :class:`~..settings.NumericalSettings`, 1e5 K by default).

After a bad input or a divergence the integration stops: that and every later sample keep
the flag and ``NaN`` states, so no number is produced from a broken trajectory.

References
----------
The paper, eqs. (14), (22)-(26); PAPER-NOTES items 1 and 2.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, prange

from ...models.reduced_model import triangular_rates

__all__ = [
    "FLAG_OK",
    "FLAG_BAD_INPUT",
    "FLAG_IMPLAUSIBLE",
    "FLAG_DIVERGED",
    "T_MIN",
    "T_MAX",
    "ObserverField",
    "ObserverSettings",
    "ObserverOutput",
    "observer_rates",
    "observer_rk4_step",
    "state_flag",
    "observe_cycle_rk4",
    "observe_batch_rk4",
    "observe_cycle_euler",
    "observe_batch_euler",
]

FLAG_OK = 0
FLAG_BAD_INPUT = 1
FLAG_IMPLAUSIBLE = 2
FLAG_DIVERGED = 3
#: Plausible temperature range [K]; an observer sample outside it is flagged implausible.
T_MIN, T_MAX = 150.0, 4000.0


class ObserverField(NamedTuple):
    """Coefficients of the observer field on a window's grid and at its half steps, and the step.

    Attributes
    ----------
    alpha, beta : float64[n] [1/s]
        Coefficients of the triangular field on the grid (see module docstring).
    alpha_m, beta_m : float64[n-1] [1/s]
        The same at the half steps (empty for the Euler kernels).
    a2 : float64[n] [1/m3]; a2_m : float64[n-1] [1/m3]
        :math:`a_2 = -r/(c_v V)` on the grid and at the half steps.
    z2_scale : float64[n] [1/(s K)]
        :math:`a_4 k_1` on the grid (temperature check only; :math:`z_2 = a_4 k_1 p T`).
    h : float [s]
        Time step (:math:`\\Delta\\theta/\\omega` for RK4).
    """

    alpha: np.ndarray
    alpha_m: np.ndarray
    beta: np.ndarray
    beta_m: np.ndarray
    a2: np.ndarray
    a2_m: np.ndarray
    z2_scale: np.ndarray
    h: float


class ObserverSettings(NamedTuple):
    """Gains, half-step interpolation and temperature bounds of an observer run.

    Attributes
    ----------
    l1 : float [1/s]; l2 : float [1/s^2]
        :math:`\\lambda K_{0,1}`, :math:`\\lambda^2 K_{0,2}`.
    cubic : bool
        Half-step interpolation of ``y`` and ``q``: cubic (True) or linear (False; RK4 only).
    t_min, t_max : float [K]
        Plausible temperature range; outside it the sample is flagged implausible.
    t_div : float [K]
        Divergence bound: :math:`|\\hat T| > t_{div}` stops the integration.
    """

    l1: float
    l2: float
    cubic: bool
    t_min: float
    t_max: float
    t_div: float


class ObserverOutput(NamedTuple):
    """Per-sample observer output, written in place: ``z1`` [Pa], ``z2`` [Pa/s] (float64) and
    ``flag`` (int8), each [n] for one cycle or [cycles, n]."""

    z1: np.ndarray
    z2: np.ndarray
    flag: np.ndarray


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
def observer_rates(z1, z2, alpha, beta, a2q, y, l1, l2):
    """Observer right-hand side (eq. 25): the triangular field plus the output injection.

    ``z1`` [Pa], ``z2`` [Pa/s], ``alpha``, ``beta`` [1/s], ``a2q`` = :math:`a_2 Q` [Pa/s],
    ``y`` measured pressure [Pa], ``l1`` [1/s], ``l2`` [1/s^2]; returns ([Pa/s], [Pa/s^2]).
    """
    dz1, dz2 = triangular_rates(z1, z2, alpha, beta, a2q)
    innovation = y - z1
    return dz1 + l1 * innovation, dz2 + l2 * innovation


@njit(cache=True, inline="always")
def observer_rk4_step(z1, z2, h, alpha0, alpha_mid, alpha1, beta0, beta_mid, beta1, a2q0, a2q_mid, a2q1,
                      y0, y_mid, y1, l1, l2):
    """One classic RK4 step of :func:`observer_rates` over ``h`` [s]: coefficients and inputs
    at the start (``0``), half step (``_mid``) and end (``1``) of the step; returns the new
    (z1 [Pa], z2 [Pa/s]). The one RK4 step of every observer kernel (single cycle, lanes,
    streaming)."""
    hh = 0.5 * h
    k11, k12 = observer_rates(z1, z2, alpha0, beta0, a2q0, y0, l1, l2)
    k21, k22 = observer_rates(z1 + hh * k11, z2 + hh * k12, alpha_mid, beta_mid, a2q_mid, y_mid, l1, l2)
    k31, k32 = observer_rates(z1 + hh * k21, z2 + hh * k22, alpha_mid, beta_mid, a2q_mid, y_mid, l1, l2)
    k41, k42 = observer_rates(z1 + h * k31, z2 + h * k32, alpha1, beta1, a2q1, y1, l1, l2)
    s = h / 6.0
    return z1 + s * (k11 + 2.0 * (k21 + k31) + k41), z2 + s * (k12 + 2.0 * (k22 + k32) + k42)


@njit(cache=True, inline="always")
def state_flag(z1, z2, z2_scale, t_min, t_max, t_div):
    """FLAG_OK, FLAG_IMPLAUSIBLE or FLAG_DIVERGED for one state (``z2_scale`` = a4 k1 [1/(s K)])."""
    if not (np.isfinite(z1) and np.isfinite(z2)) or z1 <= 0.0:
        return FLAG_DIVERGED
    t = z2 / (z2_scale * z1)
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


@njit(cache=True, inline="always")
def _start_cycle(y, q, out):
    """(has heat release, n): the samples before the first bad input are integrated; that
    sample and every later one are flagged bad input."""
    has_q = q.shape[0] > 0
    n = _first_bad_input(y, q, has_q)
    _fill_flag(out.z1, out.z2, out.flag, n, FLAG_BAD_INPUT)
    return has_q, n


@njit(cache=True, inline="always")
def _record_sample(z1, z2, i, z2_scale, settings, out):
    """Store state ``i`` and its flag; on divergence flag it and every later sample and
    return True (the integration stops)."""
    f = state_flag(z1, z2, z2_scale, settings.t_min, settings.t_max, settings.t_div)
    if f == FLAG_DIVERGED:
        _fill_flag(out.z1, out.z2, out.flag, i, FLAG_DIVERGED)
        return True
    out.z1[i] = z1
    out.z2[i] = z2
    out.flag[i] = f
    return False


@njit(cache=True)
def observe_cycle_rk4(y, q, field, settings, z1_initial, z2_initial, out):
    r"""High-gain observer over one cycle window, classic RK4 at the sample resolution.

    Parameters
    ----------
    y : float64[n] [Pa]
        Measured pressure on a uniform crank-angle grid (the window only).
    q : float64[n] or float64[0] [W]
        Heat-release rate on the grid; length 0 means no heat release.
    field : ObserverField
        Coefficients on the grid and at the half steps; ``h`` [s] is :math:`\Delta\theta/\omega`.
    settings : ObserverSettings
    z1_initial : float [Pa]; z2_initial : float [Pa/s]
        Initial state at the first sample.
    out : ObserverOutput of float64[n], float64[n], int8[n]
        Written in place.
    """
    has_q, n = _start_cycle(y, q, out)
    f, s = field, settings
    z1, z2 = z1_initial, z2_initial
    for i in range(n):
        if _record_sample(z1, z2, i, f.z2_scale[i], s, out):
            return
        if i == n - 1:
            break
        qi = q[i] if has_q else 0.0
        qn = q[i + 1] if has_q else 0.0
        qm = _mid(q, i, n, s.cubic) if has_q else 0.0
        ym = _mid(y, i, n, s.cubic)
        z1, z2 = observer_rk4_step(z1, z2, f.h, f.alpha[i], f.alpha_m[i], f.alpha[i + 1], f.beta[i], f.beta_m[i],
                                   f.beta[i + 1], f.a2[i] * qi, f.a2_m[i] * qm, f.a2[i + 1] * qn, y[i], ym,
                                   y[i + 1], s.l1, s.l2)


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
def _lanes_step(w, field, settings, i):
    """One RK4 step, sample ``i`` to ``i + 1``, of every lane (the arithmetic of
    :func:`observe_cycle_rk4`, in the same order), then the :func:`state_flag` of the new
    state into ``w[_FL]`` (``z2_scale`` of sample ``i + 1``): the same tests on the same ``t``,
    written without branches (as 0., 2., 3.). Lanes that do not step (``i + 1 >= end``)
    are reset to the benign state."""
    f = field
    al0, alm, al1 = f.alpha[i], f.alpha_m[i], f.alpha[i + 1]
    be0, bem, be1 = f.beta[i], f.beta_m[i], f.beta[i + 1]
    b0, bm, b1 = f.a2[i], f.a2_m[i], f.a2[i + 1]
    h, z2_scale = f.h, f.z2_scale[i + 1]
    l1, l2, t_min, t_max, t_div = settings.l1, settings.l2, settings.t_min, settings.t_max, settings.t_div
    fn = float(i + 1)
    for k in range(LANES):
        na, nb = observer_rk4_step(w[_Z1 * LANES + k], w[_Z2 * LANES + k], h, al0, alm, al1, be0, bem, be1,
                                   b0 * w[_Q0 * LANES + k], bm * w[_QM * LANES + k], b1 * w[_Q1 * LANES + k],
                                   w[_Y0 * LANES + k], w[_YM * LANES + k], w[_Y1 * LANES + k], l1, l2)
        step = fn < w[_END * LANES + k]
        a = na if step else _BENIGN_Z1
        b = nb if step else _BENIGN_Z2
        w[_Z1 * LANES + k] = a
        w[_Z2 * LANES + k] = b
        t = b / (z2_scale * a)
        ok = (abs(a) < np.inf) & (abs(b) < np.inf) & (a > 0.0) & (abs(t) <= t_div)
        plausible = (b < 0.0) & (t >= t_min) & (t <= t_max)
        w[_FL * LANES + k] = FLAG_OK if ok & plausible else (FLAG_IMPLAUSIBLE if ok else FLAG_DIVERGED)


@njit(cache=True)
def _observe_lanes_rk4(y, q, field, settings, z1_initial, z2_initial, out, c0, m):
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
    s, out_z1, out_z2, out_flag = settings, out.z1, out.z2, out.flag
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
            w[_Z1 * LANES + k] = z1_initial[c]
            w[_Z2 * LANES + k] = z2_initial[c]
            w[_FL * LANES + k] = state_flag(z1_initial[c], z2_initial[c], field.z2_scale[0], s.t_min, s.t_max,
                                            s.t_div)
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
                w[_YM * LANES + k] = _mid(yc, i, stop[k], s.cubic)
                w[_Y1 * LANES + k] = yc[i + 1]
                if has_q:
                    qc = q[c]
                    w[_Q0 * LANES + k] = qc[i]
                    w[_QM * LANES + k] = _mid(qc, i, stop[k], s.cubic)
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
        _lanes_step(w, field, s, i)


@njit(cache=True, parallel=True)
def observe_batch_rk4(y, q, field, settings, z1_initial, z2_initial, out):
    r""":func:`observe_cycle_rk4` over many cycles, in lane groups run in parallel.

    ``y`` is float64[cycles, n]; ``q`` float64[cycles, n] or float64[cycles, 0];
    ``z1_initial``, ``z2_initial`` float64[cycles]; outputs [cycles, n]. The coefficient arrays are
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
            observe_cycle_rk4(y[c0], q[c0], field, settings, z1_initial[c0], z2_initial[c0],
                              ObserverOutput(out.z1[c0], out.z2[c0], out.flag[c0]))
            continue
        _observe_lanes_rk4(y, q, field, settings, z1_initial, z2_initial, out, c0, min(LANES, nc - c0))


@njit(cache=True)
def observe_cycle_euler(y, q, field, settings, z1_initial, z2_initial, out):
    r"""Explicit-Euler observer on a fixed time grid (the paper's 50 us; reproduction only).

    Same arguments as :func:`observe_cycle_rk4` (the half-step arrays of ``field`` and
    ``settings.cubic`` unused); ``y``, ``q`` and the coefficients are given on the
    integration grid of step ``field.h`` [s].
    """
    has_q, n = _start_cycle(y, q, out)
    f, s = field, settings
    z1, z2 = z1_initial, z2_initial
    for i in range(n):
        if _record_sample(z1, z2, i, f.z2_scale[i], s, out):
            return
        qi = q[i] if has_q else 0.0
        d1, d2 = observer_rates(z1, z2, f.alpha[i], f.beta[i], f.a2[i] * qi, y[i], s.l1, s.l2)
        z1 = z1 + f.h * d1
        z2 = z2 + f.h * d2


@njit(cache=True, parallel=True)
def observe_batch_euler(y, q, field, settings, z1_initial, z2_initial, out):
    """:func:`observe_cycle_euler` over many cycles in parallel (rows of ``y``)."""
    for c in prange(y.shape[0]):
        observe_cycle_euler(y[c], q[c], field, settings, z1_initial[c], z2_initial[c],
                            ObserverOutput(out.z1[c], out.z2[c], out.flag[c]))
