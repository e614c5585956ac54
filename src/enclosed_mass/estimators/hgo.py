r"""The paper's high-gain observer of the cylinder temperature, and the mass from it.

Observer (eqs. 14, 25, sign of PAPER-NOTES item 2) on the triangular form (23)/(24,
corrected, see :mod:`enclosed_mass.reduced_model`):

.. math::

    \dot{\hat z} = A_0 \hat z + \phi(\hat z, Q) + \Lambda K_0 (y - C_0 \hat z),
    \qquad \Lambda = \mathrm{diag}(\lambda, \lambda^2),

with :math:`y = p` the measured pressure. The temperature and the mass follow from (26),
(27) and (11):

.. math::

    \hat T = \frac{\hat z_2}{a_4 k_1 \hat z_1}, \qquad
    \hat m = \frac{\hat z_1 V}{r \hat T} = \frac{a_4 k_1 \hat z_1^2 V}{r \hat z_2}.

Numerics (PAPER-NOTES, "What the numbers say"):

* The observer runs in the crank-angle domain at the data's own (uniform) resolution
  :math:`\Delta\theta` with classic RK4, i.e. a time step :math:`h = \Delta\theta/\omega`.
  :math:`h\lambda \le 0.5` is enforced (:func:`check_step`); the pressure at the half
  steps is interpolated with a 4-point cubic (default) or linearly
  (see :mod:`enclosed_mass.kernels`).
* ``method="euler"``: explicit Euler at a fixed time step (the paper's 50 us), the
  pressure linearly interpolated onto that grid -- for reproducing the paper only; it is
  inaccurate (1-16 % mass error).

Choosing :math:`\lambda`
    With the LQE gain of :func:`default_gain` (:math:`K_0 = [\sqrt 2, 1]`) the linear error
    dynamics :math:`\lambda(A_0 - K_0 C_0)` have both poles at radius :math:`\lambda`,
    damping 0.707: the error decays like :math:`e^{-0.707\lambda t}`. Measured in crank
    angle the decay rate is :math:`0.707\lambda/\omega` per rad, so a *fixed angular*
    convergence needs :math:`\lambda \propto \omega`. :func:`default_lambda` takes
    :math:`\lambda = \kappa\,\omega` with :math:`\kappa` = :data:`DEFAULT_LAMBDA_PER_RAD`
    (= 60 per rad: settling to 1 % in about 5-10 CAD from a 20 % initial temperature error,
    at any speed), capped at the RK4 limit :math:`0.5/h = 0.5\,\omega/\Delta\theta`. Larger
    :math:`\lambda` converges faster but amplifies pressure noise (the :math:`\hat z_2`
    channel sees :math:`\lambda^2 K_{0,2}` times the noise); with noisy data choose the
    smallest :math:`\lambda` that settles well before the window end. Measured on the
    matched plant (2000 rpm, 0.1 CAD, white noise): at 50 Pa the per-sample mass scatter is
    0.3 % (lambda = 3e3) to 1.5 % (1e4); at 500 Pa (0.005 bar) lambda = 1e4 no longer
    settles to 1 % and lambda ~ 1e3-3e3 is needed; at 5000 Pa the 1 % criterion fails for
    every lambda (status ``"not_settled"`` -- see ``settle_band``).

Enabled at IVC, stopped at the window end, re-initialised every cycle (each row of the
input is an independent cycle): :math:`\hat z_1(IVC) = y(IVC)`,
:math:`\hat z_2(IVC) = a_4 k_1 y(IVC) T_0` with :math:`T_0` the intake-manifold temperature
or a user value.

References
----------
The paper, eqs. (11), (14), (15), (22)-(27); PAPER-NOTES items 1, 2, 6.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange
from scipy.linalg import solve_continuous_are

from .. import geometry as geo
from .. import kernels
from ..reduced_model import reduced_coefficients
from .base import CycleEstimate, EstimateResult, as_cycles, resolve_window, uniform_step, window_indices
from .options import EstimateOptions, resolve_options

__all__ = [
    "A0",
    "C0",
    "DEFAULT_LAMBDA_PER_RAD",
    "MAX_STEP_LAMBDA",
    "LqeDesign",
    "lqe",
    "default_gain",
    "max_lambda",
    "default_lambda",
    "check_step",
    "ObserverCoefficients",
    "observer_coefficients",
    "HgoTrace",
    "hgo_observe",
    "settled_index",
    "hgo_estimate",
]

A0 = np.array([[0.0, 1.0], [0.0, 0.0]])
C0 = np.array([[1.0, 0.0]])
#: Default :math:`\lambda/\omega` [1/rad] (see "Choosing lambda" in the module docstring).
DEFAULT_LAMBDA_PER_RAD = 60.0
#: Largest allowed :math:`h \lambda` [-] for the fixed-step integrators.
MAX_STEP_LAMBDA = 0.5
#: Plausible temperature range [K]; an observer sample outside it is flagged implausible.
T_MIN, T_MAX = 150.0, 4000.0
#: Divergence bound [K]: an observer temperature beyond it in magnitude stops the cycle.
T_DIVERGED = 1.0e5


# --------------------------------------------------------------------------- gain design
@dataclass(frozen=True)
class LqeDesign:
    """Kalman (LQE) observer design, like python-control's ``lqe``.

    Attributes
    ----------
    gain : array (n,) [-]
        :math:`K_0` (for one output).
    riccati : array (n, n) [-]
        Stabilising solution :math:`P` of the filter Riccati equation.
    poles : array (n,) [-]
        Eigenvalues of :math:`A_0 - K_0 C_0` (all with negative real part).
    process_noise : float [-]
        Intensity :math:`q` of the process noise entering the last state.
    measurement_noise : float [-]
        Intensity :math:`r` of the measurement noise.
    """

    gain: np.ndarray
    riccati: np.ndarray
    poles: np.ndarray
    process_noise: float
    measurement_noise: float


def lqe(A, G, C, QN, RN):
    r"""Continuous-time Kalman gain (linear quadratic estimator).

    Solves :math:`A P + P A^T - P C^T R_N^{-1} C P + G Q_N G^T = 0` for the stabilising
    :math:`P` and returns :math:`L = P C^T R_N^{-1}`.

    Parameters
    ----------
    A : array (n, n); G : array (n, k); C : array (p, n)
    QN : array (k, k), process-noise intensity; RN : array (p, p), measurement-noise
        intensity (positive definite).

    Returns
    -------
    L : array (n, p)
    P : array (n, n)
    E : array (n,), eigenvalues of :math:`A - L C`

    References
    ----------
    Naidu, *Optimal Control Systems*, 2003 (the paper's ref. [18]);
    python-control ``lqe``.
    """
    A = np.atleast_2d(np.asarray(A, float))
    G = np.atleast_2d(np.asarray(G, float))
    C = np.atleast_2d(np.asarray(C, float))
    QN = np.atleast_2d(np.asarray(QN, float))
    RN = np.atleast_2d(np.asarray(RN, float))
    P = solve_continuous_are(A.T, C.T, G @ QN @ G.T, RN)
    L = P @ C.T @ np.linalg.inv(RN)
    E = np.linalg.eigvals(A - L @ C)
    return L, P, E


def default_gain(process_noise=1.0, measurement_noise=1.0) -> LqeDesign:
    r"""LQE gain :math:`K_0` for :math:`(A_0, C_0)` with noise on the second state.

    With :math:`G = [0, 1]^T`, process-noise intensity :math:`q` and measurement-noise
    intensity :math:`r` the solution is analytic:
    :math:`K_0 = [\sqrt 2\,s,\; s^2]`, :math:`s = (q/r)^{1/4}`, poles
    :math:`s(-1 \pm j)/\sqrt 2`. Because :math:`\Lambda K_0` with :math:`\lambda` equals the
    unit-weight design with :math:`s\lambda`, the weights only rescale :math:`\lambda`; the
    defaults :math:`q = r = 1` leave the bandwidth to :math:`\lambda` alone
    (:math:`K_0 = [\sqrt 2, 1]`, damping 0.707, pole radius 1).

    Parameters
    ----------
    process_noise : float [-], > 0
    measurement_noise : float [-], > 0

    Returns
    -------
    LqeDesign

    References
    ----------
    The paper, Section V ("K0 deduced from a Kalman filter"), eq. (25).
    """
    if not (process_noise > 0 and measurement_noise > 0):
        raise ValueError("noise intensities must be > 0")
    L, P, E = lqe(A0, [[0.0], [1.0]], C0, [[process_noise]], [[measurement_noise]])
    return LqeDesign(L[:, 0].copy(), P, E, float(process_noise), float(measurement_noise))


# --------------------------------------------------------------------------- step limits
def max_lambda(resolution, speed_rpm, *, step=None):
    r"""Largest :math:`\lambda` allowed by :math:`h\lambda \le 0.5`.

    Parameters
    ----------
    resolution : float [rad]
        Crank-angle step of the data.
    speed_rpm : float [rpm]
    step : float [s] or None
        Time step, if fixed (Euler); otherwise :math:`h = \Delta\theta/\omega`.

    Returns
    -------
    float [1/s]
    """
    h = step if step is not None else resolution / geo.angular_speed(speed_rpm)
    return MAX_STEP_LAMBDA / h


def default_lambda(resolution, speed_rpm, per_rad=DEFAULT_LAMBDA_PER_RAD):
    r"""Default observer gain :math:`\lambda = \min(\kappa\,\omega,\; 0.5\,\omega/\Delta\theta)`.

    Parameters
    ----------
    resolution : float [rad]
        Crank-angle step of the data.
    speed_rpm : float [rpm]
    per_rad : float [1/rad]
        :math:`\kappa`, the error decay per crank angle (see module docstring).

    Returns
    -------
    float [1/s]
        E.g. 1.26e4 at 2000 rpm, 2.5e4 at 4000 rpm (0.1 CAD data).
    """
    omega = geo.angular_speed(speed_rpm)
    return float(min(per_rad * omega, max_lambda(resolution, speed_rpm)))


def check_step(resolution, speed_rpm, lam, *, step=None):
    r"""Raise if the fixed-step integration violates :math:`h\lambda \le 0.5`.

    Parameters
    ----------
    resolution : float [rad]
        Crank-angle step of the data.
    speed_rpm : float [rpm]
    lam : float [1/s]
    step : float [s] or None
        Fixed time step (Euler); default :math:`h = \Delta\theta/\omega`.

    Returns
    -------
    float [-]
        :math:`h\lambda`.

    Raises
    ------
    ValueError
        Naming the resolution, the speed, lambda, and the largest resolution (or step)
        and lambda allowed.
    """
    omega = geo.angular_speed(speed_rpm)
    h = step if step is not None else resolution / omega
    hl = h * lam
    if not np.isfinite(hl) or hl > MAX_STEP_LAMBDA * (1 + 1e-12):
        if step is None:
            res_max = MAX_STEP_LAMBDA * omega / lam
            raise ValueError(
                f"h*lambda = {hl:.3g} exceeds {MAX_STEP_LAMBDA}: resolution "
                f"{math.degrees(resolution):.4g} deg at {speed_rpm:g} rpm is a step "
                f"h = {h * 1e6:.4g} us, with lambda = {lam:.4g} 1/s; the coarsest resolution "
                f"allowed at this speed and lambda is {math.degrees(res_max):.4g} deg "
                f"(or use lambda <= {MAX_STEP_LAMBDA / h:.4g} 1/s)"
            )
        raise ValueError(
            f"h*lambda = {hl:.3g} exceeds {MAX_STEP_LAMBDA}: Euler step h = {h * 1e6:.4g} us "
            f"with lambda = {lam:.4g} 1/s at {speed_rpm:g} rpm; the largest step allowed is "
            f"{MAX_STEP_LAMBDA / lam * 1e6:.4g} us (or use lambda <= {MAX_STEP_LAMBDA / h:.4g} 1/s)"
        )
    return hl


# --------------------------------------------------------------------------- coefficients
@dataclass(frozen=True)
class ObserverCoefficients:
    r"""Time-unit coefficients of the observer field on a grid (and at its half steps).

    Attributes
    ----------
    theta : array [rad]
    alpha : array [1/s], :math:`a_1 - a_4 k_0 T_w`
    beta : array [1/s], :math:`\dot a_4/a_4 + a_1 + a_3 - 2 a_4 k_0 T_w`
    a2 : array [1/m3]
    a4k1 : array [1/(s K)], :math:`a_4 k_1`
    volume : array [m3]
    omega : float [rad/s]
    """

    theta: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    a2: np.ndarray
    a4k1: np.ndarray
    volume: np.ndarray
    omega: float


def observer_coefficients(theta, geometry, speed_rpm, r, cv, k1, k0, Tw) -> ObserverCoefficients:
    r"""Coefficients :math:`\alpha, \beta, a_2, a_4 k_1` of the observer field (23)/(24).

    Parameters
    ----------
    theta : array [rad]
    geometry : enclosed_mass.engine_file.Geometry
    speed_rpm : float [rpm]
    r, cv : float [J/(kg K)]
    k1, k0 : float [m/K]
    Tw : float [K]

    Returns
    -------
    ObserverCoefficients

    References
    ----------
    The paper, eqs. (9), (24) (corrected, PAPER-NOTES item 1).
    """
    c = reduced_coefficients(theta, geometry, speed_rpm, r, cv)
    alpha = c.a1 - c.a4 * k0 * Tw
    beta = c.dlog_a4 + c.a1 + c.a3 - 2.0 * c.a4 * k0 * Tw
    return ObserverCoefficients(c.theta, alpha, beta, c.a2, c.a4 * k1, c.volume, c.omega)


# --------------------------------------------------------------------------- observer run
@dataclass(frozen=True)
class HgoTrace:
    """Per-sample observer output over the window (arrays cycles x samples).

    Attributes
    ----------
    theta : array (n,) [rad]
    z1 : array [Pa]; z2 : array [Pa/s]
        Observer states (NaN where flagged).
    temperature : array [K]
        :math:`\\hat T`, eq. (26).
    mass : array [kg]
        :math:`\\hat m`, eq. (27).
    flag : array int8 [-]
        Per-sample flags, see :mod:`enclosed_mass.kernels` (0 ok, 1 bad input,
        2 implausible sample, 3 diverged); temperature and mass are NaN where flag != 0.
    lam : float [1/s]
    step_lambda : float [-], :math:`h\\lambda`
    gain : array (2,) [-], :math:`K_0`
    """

    theta: np.ndarray
    z1: np.ndarray
    z2: np.ndarray
    temperature: np.ndarray
    mass: np.ndarray
    flag: np.ndarray
    lam: float
    step_lambda: float
    gain: np.ndarray


def hgo_observe(theta, pressure, geometry, speed_rpm, r, cv, k1, k0, Tw, T0, *,
                lam, heat_release_rate=None, gain=None, method="rk4", interpolation="cubic",
                euler_step=50e-6, t_min=T_MIN, t_max=T_MAX, t_div=T_DIVERGED) -> HgoTrace:
    r"""Run the high-gain observer over a window for one or many cycles.

    The first sample is the observer's enabling angle (IVC).

    Parameters
    ----------
    theta : array (n,) [rad]
        Uniform, strictly increasing crank angles of the window, firing TDC at 0.
    pressure : array (n,) or (cycles, n) [Pa]
        Measured pressure.
    geometry : enclosed_mass.engine_file.Geometry
    speed_rpm : float [rpm]
    r, cv : float [J/(kg K)]
    k1, k0 : float [m/K]
        Reduced wall-loss constants of the observer model, eq. (8).
    Tw : float [K]
    T0 : float or array (cycles,) [K]
        Initial temperature guess at the first sample.
    lam : float [1/s]
        High-gain parameter :math:`\lambda`.
    heat_release_rate : None or array (n,) or (cycles, n) [W]
        Known heat-release rate; None means zero.
    gain : array (2,) [-] or None
        :math:`K_0`; default :func:`default_gain`.
    method : {"rk4", "euler"}
    interpolation : {"cubic", "linear"}
        Pressure (and heat-release-rate) interpolation at the RK4 half steps.
    euler_step : float [s]
        Fixed time step of ``method="euler"``.
    t_min, t_max : float [K]
        Plausible temperature range (outside: sample flagged implausible, kept integrating).
    t_div : float [K]
        Divergence bound on :math:`|\hat T|` (beyond: cycle stopped, flagged diverged).

    Returns
    -------
    HgoTrace

    Raises
    ------
    ValueError
        Bad grid (non-monotone, non-uniform), shape mismatch, :math:`h\lambda > 0.5`,
        non-positive ``k1``, ``lam`` or ``T0``.

    References
    ----------
    The paper, eqs. (14), (22)-(27).
    """
    st = _observe_states(theta, pressure, geometry, speed_rpm, r, cv, k1, k0, Tw, T0, lam=lam,
                         heat_release_rate=heat_release_rate, gain=gain, method=method,
                         interpolation=interpolation, euler_step=euler_step, t_min=t_min,
                         t_max=t_max, t_div=t_div)
    T, m = _temperature_mass(st, r)
    return HgoTrace(st.theta, st.z1, st.z2, T, m, st.flag, st.lam, st.step_lambda, st.gain)


@dataclass(frozen=True)
class _States:
    """Raw observer output of :func:`_observe_states` (what :class:`HgoTrace` is made of)."""

    theta: np.ndarray
    z1: np.ndarray
    z2: np.ndarray
    flag: np.ndarray
    coefficients: ObserverCoefficients
    lam: float
    step_lambda: float
    gain: np.ndarray


def _temperature_mass(st, r):
    """Per-sample temperature [K] and mass [kg] (eqs. 26, 27), NaN where flagged."""
    cg = st.coefficients
    with np.errstate(invalid="ignore", divide="ignore"):
        T = st.z2 / (cg.a4k1 * st.z1)
        m = st.z1 * cg.volume / (r * T)
    T[st.flag != 0] = np.nan
    m[st.flag != 0] = np.nan
    return T, m


def _observe_states(theta, pressure, geometry, speed_rpm, r, cv, k1, k0, Tw, T0, *,
                    lam, heat_release_rate=None, gain=None, method="rk4",
                    interpolation="cubic", euler_step=50e-6, t_min=T_MIN, t_max=T_MAX,
                    t_div=T_DIVERGED) -> _States:
    """:func:`hgo_observe` without the per-sample temperature and mass (same checks)."""
    theta = np.asarray(theta, dtype=float)
    if theta.ndim != 1 or theta.size < 4:
        raise ValueError("theta [rad] must be 1-D with at least 4 samples")
    if not np.all(np.isfinite(theta)):
        raise ValueError("theta [rad] contains non-finite values")
    dth = uniform_step(theta)
    n = theta.size
    p = as_cycles(pressure, n)
    ncyc = p.shape[0]
    if not (k1 > 0):
        raise ValueError(f"k1 [m/K] must be > 0 (it scales z2 = a4 k1 p T), got {k1!r}")
    if not (np.isfinite(lam) and lam > 0):
        raise ValueError(f"lam [1/s] must be finite and > 0, got {lam!r}")
    T0 = np.broadcast_to(np.asarray(T0, dtype=float), (ncyc,)).copy()
    if not np.all(np.isfinite(T0) & (T0 >= t_min) & (T0 <= t_max)):
        raise ValueError(
            f"T0 [K] must be finite and within the plausible range {t_min:g}..{t_max:g} K, "
            f"got {T0[~(np.isfinite(T0) & (T0 >= t_min) & (T0 <= t_max))][:3]}"
        )
    if heat_release_rate is None:
        q = np.zeros((ncyc, 0))
    else:
        q = np.asarray(heat_release_rate, dtype=float)
        if q.ndim == 1:
            q = np.broadcast_to(q, (ncyc, q.size))
        if q.shape != (ncyc, n):
            raise ValueError(
                f"heat_release_rate [W] must have shape ({n},) or ({ncyc}, {n}), got {q.shape}"
            )
        q = np.ascontiguousarray(q)
    K0 = default_gain().gain if gain is None else np.asarray(gain, dtype=float)
    l1, l2 = float(lam * K0[0]), float(lam**2 * K0[1])

    cg = observer_coefficients(theta, geometry, speed_rpm, r, cv, k1, k0, Tw)
    omega = cg.omega
    z1 = np.empty((ncyc, n))
    z2 = np.empty((ncyc, n))
    flag = np.empty((ncyc, n), dtype=np.int8)
    y0 = p[:, 0]
    z10 = y0.copy()
    z20 = cg.a4k1[0] * y0 * T0

    if method == "rk4":
        if interpolation not in ("cubic", "linear"):
            raise ValueError(f"interpolation must be 'cubic' or 'linear', got {interpolation!r}")
        hl = check_step(dth, speed_rpm, lam)
        h = dth / omega
        cm = observer_coefficients(theta[:-1] + 0.5 * dth, geometry, speed_rpm, r, cv, k1, k0, Tw)
        kernels.observe_batch_rk4(
            np.ascontiguousarray(p), q, cg.alpha, cm.alpha, cg.beta, cm.beta, cg.a2, cm.a2,
            cg.a4k1, h, l1, l2, z10, z20, interpolation == "cubic", t_min, t_max, t_div,
            z1, z2, flag,
        )
    elif method == "euler":
        hl = check_step(dth, speed_rpm, lam, step=euler_step)
        dth_e = euler_step * omega
        ne = int(math.floor((theta[-1] - theta[0]) / dth_e + 1e-9)) + 1
        th_e = theta[0] + dth_e * np.arange(ne)
        ce = observer_coefficients(th_e, geometry, speed_rpm, r, cv, k1, k0, Tw)
        ye = _resample(p, theta, th_e)
        qe = _resample(q, theta, th_e) if q.shape[1] else q
        e1 = np.empty((ncyc, ne))
        e2 = np.empty((ncyc, ne))
        ef = np.empty((ncyc, ne), dtype=np.int8)
        kernels.observe_batch_euler(
            ye, qe, ce.alpha, ce.beta, ce.a2, ce.a4k1, euler_step, l1, l2, z10, z20,
            t_min, t_max, t_div, e1, e2, ef,
        )
        z1 = _resample(e1, th_e, theta)
        z2 = _resample(e2, th_e, theta)
        flag = _resample_flag(ef, th_e, theta)
        stop = (flag == kernels.FLAG_DIVERGED) | (flag == kernels.FLAG_BAD_INPUT)
        z1[stop] = np.nan
        z2[stop] = np.nan
    else:
        raise ValueError(f"method must be 'rk4' or 'euler', got {method!r}")
    return _States(theta, z1, z2, flag, cg, float(lam), float(hl), K0)


def _bracket(x_from, x_to):
    """Left indices and weights to interpolate a uniform grid ``x_from`` at ``x_to``."""
    d = (x_from[-1] - x_from[0]) / (x_from.size - 1)
    s = (x_to - x_from[0]) / d
    j = np.clip(np.floor(s).astype(np.int64), 0, x_from.size - 2)
    w = np.clip(s - j, 0.0, 1.0)
    return j, w


def _resample(v, x_from, x_to):
    j, w = _bracket(x_from, x_to)
    return np.ascontiguousarray((1.0 - w) * v[:, j] + w * v[:, j + 1])


def _resample_flag(f, x_from, x_to):
    j, w = _bracket(x_from, x_to)
    a = f[:, j]
    b = np.where(w > 0, f[:, j + 1], a)
    return np.maximum(a, b).astype(np.int8)


# --------------------------------------------------------------------------- per cycle
def settled_index(mass, band=0.01, valid=None):
    r"""First index after which the per-sample mass stays valid and within ``band`` of its
    final value.

    .. math:: k = \min\{k : |\hat m_j - \hat m_{n-1}| \le \text{band}\,|\hat m_{n-1}|
              \text{ and sample } j \text{ valid } \forall j \ge k\}

    Parameters
    ----------
    mass : array (n,) [kg]
        Per-sample estimate over the window.
    band : float [-]
        Relative settling band (0.01 = 1 %).
    valid : array (n,) of bool or None
        Usable samples (default: finite ``mass``).

    Returns
    -------
    int
        Index into ``mass``; ``n`` when the last sample is not valid (never settled).
    """
    mass = np.asarray(mass, dtype=float)
    n = mass.size
    valid = np.isfinite(mass) if valid is None else (np.asarray(valid, bool) & np.isfinite(mass))
    if n == 0 or not valid[-1]:
        return n
    final = mass[-1]
    with np.errstate(invalid="ignore"):
        out = ~valid | (np.abs(mass - final) > band * abs(final))
    idx = np.flatnonzero(out)
    return int(idx[-1] + 1) if idx.size else 0


# Per-cycle reduction of hgo_estimate, compiled: status, settled index, mean and spread of
# the settled part of each row, without per-sample temperature/mass arrays or Python work
# per cycle. Codes of ``_reduce_cycles``:
_R_OK, _R_BAD_INPUT, _R_DIVERGED, _R_NEVER_SETTLED, _R_SHORT_SPAN = 0, 1, 2, 3, 4
_PW_BLOCKSIZE = 128  # numpy's pairwise-summation block (numpy/_core/src/umath/loops_utils.h)


@njit(cache=True)
def _pairwise_sum(a, lo, n):
    """``np.sum(a[lo:lo+n])`` for float64, bit for bit: numpy's pairwise summation (8
    partial sums below 128 elements, halving above), which ``np.mean``/``np.std`` use."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    if n <= _PW_BLOCKSIZE:
        r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
        r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
        i = 8
        while i < n - (n % 8):
            j = lo + i
            r0 += a[j]
            r1 += a[j + 1]
            r2 += a[j + 2]
            r3 += a[j + 3]
            r4 += a[j + 4]
            r5 += a[j + 5]
            r6 += a[j + 6]
            r7 += a[j + 7]
            i += 8
        res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        while i < n:
            res += a[lo + i]
            i += 1
        return res
    n2 = n // 2
    n2 -= n2 % 8
    return _pairwise_sum(a, lo, n2) + _pairwise_sum(a, lo + n2, n - n2)


@njit(cache=True, parallel=True)
def _reduce_cycles(pw, bad_q, z1, z2, flag, a4k1, volume, r, band, theta, min_settled,
                   code, where, n_implausible, k_settled, final_mass, mean, std):
    """Per row ``c``: exactly the decisions and numbers of the per-cycle loop of
    :func:`hgo_estimate` (via :func:`settled_index`, ``np.mean``, ``np.std``), from the
    observer states. ``pw`` [Pa] is the window's pressure (bad-input test), ``bad_q`` a
    non-finite heat-release rate per row. Outputs: ``code`` (``_R_*``), ``where`` (index
    of the first bad-input / diverged flag, as ``argmax``), ``n_implausible``,
    ``k_settled``, ``final_mass`` [kg], ``mean`` and ``std`` [kg] of the settled part.
    The per-sample mass is :func:`_temperature_mass`'s arithmetic."""
    nc, n = flag.shape
    for c in prange(nc):
        n_implausible[c] = 0
        k_settled[c] = n
        final_mass[c] = np.nan
        mean[c] = np.nan
        std[c] = np.nan
        bad = bad_q[c]
        if not bad:
            for j in range(n):
                if not (np.isfinite(pw[c, j]) and pw[c, j] > 0.0):
                    bad = True
                    break
        if bad:
            code[c] = _R_BAD_INPUT
            where[c] = 0
            for j in range(n):
                if flag[c, j] == kernels.FLAG_BAD_INPUT:
                    where[c] = j
                    break
            continue
        kd = -1
        ni = 0
        for j in range(n):
            f = flag[c, j]
            if f == kernels.FLAG_DIVERGED:
                kd = j
                break
            ni += f == kernels.FLAG_IMPLAUSIBLE
        if kd >= 0:
            code[c] = _R_DIVERGED
            where[c] = kd
            continue
        n_implausible[c] = ni
        m = np.empty(n)
        for j in range(n):
            if flag[c, j] != 0:
                m[j] = np.nan
            else:
                t = z2[c, j] / (a4k1[j] * z1[c, j])
                m[j] = z1[c, j] * volume[j] / (r * t)
        final = m[n - 1]
        final_mass[c] = final
        # settled_index(m, band, valid=flag == FLAG_OK)
        k = n
        if flag[c, n - 1] == kernels.FLAG_OK and np.isfinite(final):
            tol = band * abs(final)
            k = 0
            for j in range(n - 1, -1, -1):
                if flag[c, j] != kernels.FLAG_OK or not np.isfinite(m[j]) or abs(m[j] - final) > tol:
                    k = j + 1
                    break
        k_settled[c] = k
        if k >= n:
            code[c] = _R_NEVER_SETTLED
            continue
        if theta[n - 1] - theta[k] < min_settled - 1e-12:
            code[c] = _R_SHORT_SPAN
            continue
        code[c] = _R_OK
        cnt = n - k
        mu = _pairwise_sum(m, k, cnt) / cnt
        for j in range(k, n):
            d = m[j] - mu
            m[j] = d * d
        std[c] = math.sqrt(_pairwise_sum(m, k, cnt) / cnt)
        mean[c] = mu


def _hgo_fields(fields):
    """``method`` ("rk4"/"euler") is the older name of :class:`HgoOptions` ``scheme``."""
    if "method" in fields:
        fields = dict(fields)
        fields["scheme"] = fields.pop("method")
    return fields


def hgo_estimate(theta, pressure_2d, spec, speed_rpm, options: EstimateOptions | None = None,
                 **fields) -> EstimateResult:
    r"""Enclosed mass per cycle with the paper's high-gain observer.

    For each cycle (row of ``pressure_2d``) the observer is enabled at the window start
    (IVC) and runs to the window end; the per-sample mass :math:`\hat m` (eq. 27) is
    reduced to one number per cycle:

    * settled angle :math:`\theta_s`: the first angle after which
      :math:`|\hat m - \hat m_{end}| \le` ``settle_band`` :math:`|\hat m_{end}|`
      (:func:`settled_index`);
    * mass: the **mean** of :math:`\hat m` over :math:`[\theta_s, \theta_{end}]` (less
      noise-sensitive than the final value, which is in ``diagnostics["final_mass"]``);
    * status ``"ok"`` if the settled span :math:`\theta_{end} - \theta_s \ge`
      ``min_settled``, otherwise ``"not_settled"``; ``"bad_input"`` if the window holds a
      non-finite or non-positive pressure (or non-finite heat-release rate);
      ``"diverged"`` if the observer state left the physical domain (see
      :mod:`enclosed_mass.kernels`). A failed cycle gets ``mass = NaN`` and never affects
      the others.

    The standard error is NaN: the observer gives no uncertainty of its own (the
    samples of :math:`\hat m` are strongly correlated); ``diagnostics["settled_std"]`` is
    the spread of :math:`\hat m` over the settled part.

    Parameters
    ----------
    theta : array (n,) [rad]
        Uniform, strictly increasing crank angles of the data, firing TDC at 0 (convert
        the paper's 0..720 convention at the edges).
    pressure_2d : array (cycles, n) or (n,) [Pa]
        Measured cylinder pressure, one cycle per row.
    spec : enclosed_mass.engine_file.EngineSpec
        Geometry, gas (``r``, ``cv``), heat transfer (``k1``, ``k0``,
        ``wall_temperature``), valve timing (IVC, EVO) and ignition.
    speed_rpm : float [rpm]
    options : EstimateOptions or None
        Common options used: ``window``, ``prior_temperature`` (the ``T0`` below),
        ``keep_traces`` (default True here); ``sigma``, ``prior_temperature_std``,
        ``residual_fraction`` and ``gas="variable"`` are errors (the observer has no
        noise model, prior or residual gas). :class:`HgoOptions` in ``extra``: the
        others below (``method`` is its field ``scheme``).
    **fields : any field of those two, overriding ``options`` (see :func:`resolve_options`)

    Fields:

    window : "compression", "closed" or (start, end) [rad]
        ``"compression"``: IVC to ignition, no heat release (``heat_release_rate`` must be
        None). ``"closed"``: IVC to EVO, needs ``heat_release_rate``. A tuple: that window,
        with ``heat_release_rate`` optional (zero if None).
    lam : float [1/s] or None
        :math:`\lambda`; default :func:`default_lambda` for the data's resolution and speed.
    T0 : float or array (cycles,) [K] or None
        Initial temperature at IVC; default ``spec.boundary.intake_temperature``.
    heat_release_rate : array (n,) or (cycles, n) [W] or None
        Known heat-release rate on ``theta``.
    method : {"rk4", "euler"}
        ``"euler"`` (fixed ``euler_step``) only to reproduce the paper.
    interpolation : {"cubic", "linear"}
        RK4 half-step interpolation of the measured pressure.
    euler_step : float [s]
    settle_band : float [-]
    min_settled : float [rad]
        Minimum settled span for status ``"ok"``.
    gain : array (2,) [-] or None
        :math:`K_0`; default :func:`default_gain`.
    keep_traces : bool
        Keep per-sample arrays in ``result.traces`` (theta, mass, temperature, flag).
        ``False`` (large batches) skips the per-sample temperature and mass arrays; the
        per-cycle reduction (status, settled index, mean and spread of the settled part)
        is compiled (``_reduce_cycles``) either way and gives the same numbers bit for bit.

    Returns
    -------
    EstimateResult
        ``method = "hgo-rk4"`` or ``"hgo-euler"``; ``parameters`` holds ``lam`` [1/s],
        ``step_lambda`` [-], ``gain``, ``window`` name and angles [rad].

    Raises
    ------
    ValueError
        A bad grid, a window not covered by ``theta``, :math:`h\lambda > 0.5` (message
        with the resolution, speed, lambda and the limit), inconsistent heat-release input.

    References
    ----------
    The paper, eqs. (11), (14), (22)-(27); PAPER-NOTES items 1, 2 and 6.
    """
    o = resolve_options("hgo", options, _hgo_fields(fields))
    x = o.extra
    window, lam, heat_release_rate, method = o.window, x.lam, x.heat_release_rate, x.scheme
    interpolation, euler_step, settle_band, min_settled, gain = (x.interpolation, x.euler_step, x.settle_band,
                                                                 x.min_settled, x.gain)
    T0 = o.prior_temperature if not isinstance(o.prior_temperature, tuple) else np.array(o.prior_temperature)
    keep_traces = True if o.keep_traces is None else o.keep_traces
    theta = np.asarray(theta, dtype=float)
    if theta.ndim != 1 or theta.size < 5 or not np.all(np.isfinite(theta)):
        raise ValueError("theta [rad] must be a finite 1-D array with at least 5 samples")
    dth = uniform_step(theta)
    p = as_cycles(pressure_2d, theta.size)
    ncyc = p.shape[0]
    name, start, end = resolve_window(spec, window)
    if name == "compression" and heat_release_rate is not None:
        raise ValueError(
            "window='compression' runs without heat release (IVC to ignition); pass "
            "window='closed' to use heat_release_rate"
        )
    if name == "closed" and heat_release_rate is None:
        raise ValueError("window='closed' (IVC to EVO) needs heat_release_rate [W]")
    i0, i1 = window_indices(theta, start, end, dth)
    sl = slice(i0, i1 + 1)
    th = theta[sl]
    pw = p[:, sl]
    q = None
    if heat_release_rate is not None:
        q = np.asarray(heat_release_rate, dtype=float)
        if q.shape not in ((theta.size,), (ncyc, theta.size)):
            raise ValueError(
                f"heat_release_rate [W] must have shape ({theta.size},) or "
                f"({ncyc}, {theta.size}), got {q.shape}"
            )
        q = q[..., sl]
    if lam is None:
        lam = default_lambda(dth, speed_rpm) if method == "rk4" else min(
            DEFAULT_LAMBDA_PER_RAD * geo.angular_speed(speed_rpm), MAX_STEP_LAMBDA / euler_step
        )
    if T0 is None:
        T0 = spec.boundary.intake_temperature
    g, ht, gas = spec.geometry, spec.heat_transfer, spec.gas
    st = _observe_states(
        th, pw, g, speed_rpm, gas.r, gas.cv, ht.k1, ht.k0, ht.wall_temperature, T0,
        lam=lam, heat_release_rate=q, gain=gain, method=method, interpolation=interpolation,
        euler_step=euler_step,
    )
    mname = f"hgo-{method}"
    bad_q = np.zeros(ncyc, dtype=np.bool_)
    if q is not None:
        bad_q |= ~np.all(np.isfinite(np.broadcast_to(q, pw.shape)), axis=1)
    code = np.empty(ncyc, np.int8)
    where = np.empty(ncyc, np.int64)
    n_impl = np.empty(ncyc, np.int64)
    k_set = np.empty(ncyc, np.int64)
    final_mass = np.empty(ncyc)
    mean = np.empty(ncyc)
    std = np.empty(ncyc)
    cg = st.coefficients
    _reduce_cycles(pw, bad_q, st.z1, st.z2, st.flag, cg.a4k1, cg.volume, float(gas.r),
                   float(settle_band), th, float(min_settled), code, where, n_impl, k_set,
                   final_mass, mean, std)
    V0 = geo.volume(th[0], g.bore, g.stroke, g.rod, g.compression_ratio)
    omega = geo.angular_speed(speed_rpm)
    # one CycleEstimate per cycle (the API); the numbers come from the compiled reduction
    win = (float(th[0]), float(th[-1]))
    nan = float("nan")
    lam_, hl_ = st.lam, st.step_lambda
    th_l = th.tolist()
    th0, th_end = th_l[0], th_l[-1]
    p0 = pw[:, 0].tolist()
    r_gas = gas.r
    cycles = []
    append = cycles.append
    for c, cd, wh, ni, k, fm, mu, sd in zip(range(ncyc), code.tolist(), where.tolist(),
                                             n_impl.tolist(), k_set.tolist(),
                                             final_mass.tolist(), mean.tolist(), std.tolist()):
        if cd == _R_BAD_INPUT:
            diag = {"lam": lam_, "step_lambda": hl_, "first_bad_angle": th_l[wh]}
            append(CycleEstimate(nan, nan, "bad_input", nan, nan, win, mname, diag))
            continue
        if cd == _R_DIVERGED:
            diag = {"lam": lam_, "step_lambda": hl_, "diverged_angle": th_l[wh]}
            append(CycleEstimate(nan, nan, "diverged", nan, nan, win, mname, diag))
            continue
        diag = {"lam": lam_, "step_lambda": hl_, "implausible_samples": ni, "final_mass": fm}
        if cd == _R_NEVER_SETTLED:
            diag["settled_span"] = 0.0
            append(CycleEstimate(nan, nan, "not_settled", nan, nan, win, mname, diag))
            continue
        diag["settled_span"] = float(th[-1] - th[k])
        diag["settling_time"] = float((th[k] - th[0]) / omega)
        if cd == _R_SHORT_SPAN:
            append(CycleEstimate(nan, nan, "not_settled", nan, nan, win, mname, diag))
            continue
        diag["settled_std"] = sd
        t_ivc = float(p0[c] * V0 / (r_gas * mu))
        append(CycleEstimate(mu, nan, "ok", t_ivc, th_l[k], win, mname, diag))
    params = {
        "lam": st.lam, "step_lambda": st.step_lambda, "gain": st.gain, "window": name,
        "window_angles": (float(th[0]), float(th[-1])), "interpolation": interpolation,
        "settle_band": settle_band, "min_settled": min_settled,
    }
    traces = None
    if keep_traces:
        T, m = _temperature_mass(st, gas.r)
        traces = {"theta": th, "mass": m, "temperature": T, "flag": st.flag}
    return EstimateResult(tuple(cycles), mname, params, traces)
