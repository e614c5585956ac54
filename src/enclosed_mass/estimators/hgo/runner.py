r"""Observer runner: coefficients on the grid, input checks, the compiled kernel, traces.

References
----------
The paper, eqs. (9), (14), (22)-(27); PAPER-NOTES items 1 and 2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..._ufunc import kernel_array
from ...models.reduced_model import observer_temperature_mass, reduced_coefficients, triangular_coefficients
from ..base import as_cycles, uniform_step
from . import kernel
from .gain import default_gain
from ..settings import DEFAULT_SETTINGS, NumericalSettings
from .kernel import T_MAX, T_MIN
from .step import check_step

__all__ = ["ObserverCoefficients", "observer_coefficients", "HgoTrace", "hgo_observe"]


@dataclass(frozen=True)
class ObserverCoefficients:
    r"""Time-unit coefficients of the observer field on a grid (and at its half steps).

    Attributes
    ----------
    theta : array [rad]
    alpha : array [1/s], :math:`a_1 - a_4 k_0 T_w`
    beta : array [1/s], :math:`\dot a_4/a_4 + a_1 + a_3 - 2 a_4 k_0 T_w`
    a2 : array [1/m3]
    z2_scale : array [1/(s K)], :math:`a_4 k_1` (:math:`z_2 = a_4 k_1 p T`, eq. 22)
    volume : array [m3]
    omega : float [rad/s]
    """

    theta: np.ndarray
    alpha: np.ndarray
    beta: np.ndarray
    a2: np.ndarray
    z2_scale: np.ndarray
    volume: np.ndarray
    omega: float


def observer_coefficients(theta, geometry, speed_rpm, r, cv, k1, k0, wall_temperature) -> ObserverCoefficients:
    r"""Coefficients :math:`\alpha, \beta, a_2, a_4 k_1` of the observer field (23)/(24).

    Parameters
    ----------
    theta : array [rad]
    geometry : enclosed_mass.models.description.Geometry
    speed_rpm : float [rpm]
    r, cv : float [J/(kg K)]
    k1, k0 : float [m/K]
    wall_temperature : float [K]

    Returns
    -------
    ObserverCoefficients

    References
    ----------
    The paper, eqs. (9), (24) (corrected, PAPER-NOTES item 1).
    """
    c = reduced_coefficients(theta, geometry, speed_rpm, r, cv)
    alpha, beta = triangular_coefficients(c.a1, c.a3, c.a4, c.dlog_a4, k0, wall_temperature)
    return ObserverCoefficients(c.theta, alpha, beta, c.a2, c.a4 * k1, c.volume, c.omega)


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
        Per-sample flags, see :mod:`.kernel` (0 ok, 1 bad input,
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


def hgo_observe(theta, pressure, geometry, speed_rpm, r, cv, k1, k0, wall_temperature, initial_temperature, *,
                lam, heat_release_rate=None, gain=None, method="rk4", interpolation="cubic",
                euler_step=50e-6, t_min=T_MIN, t_max=T_MAX,
                settings: NumericalSettings = DEFAULT_SETTINGS) -> HgoTrace:
    r"""Run the high-gain observer over a window for one or many cycles.

    The first sample is the observer's enabling angle (IVC).

    Parameters
    ----------
    theta : array (n,) [rad]
        Uniform, strictly increasing crank angles of the window, firing TDC at 0.
    pressure : array (n,) or (cycles, n) [Pa]
        Measured pressure.
    geometry : enclosed_mass.models.description.Geometry
    speed_rpm : float [rpm]
    r, cv : float [J/(kg K)]
    k1, k0 : float [m/K]
        Reduced wall-loss constants of the observer model, eq. (8).
    wall_temperature : float [K]
    initial_temperature : float or array (cycles,) [K]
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
    settings : NumericalSettings
        Its ``diverged_temperature`` [K] (the bound on :math:`|\hat T|` beyond which the cycle
        is stopped and flagged diverged) and ``max_step_lambda`` (the largest :math:`h\lambda`).

    Returns
    -------
    HgoTrace

    Raises
    ------
    ValueError
        Bad grid (non-monotone, non-uniform), shape mismatch, :math:`h\lambda > 0.5`,
        non-positive ``k1``, ``lam`` or ``initial_temperature``.

    References
    ----------
    The paper, eqs. (14), (22)-(27).
    """
    st = _observe_states(theta, pressure, geometry, speed_rpm, r, cv, k1, k0, wall_temperature, initial_temperature, lam=lam,
                         heat_release_rate=heat_release_rate, gain=gain, method=method,
                         interpolation=interpolation, euler_step=euler_step, t_min=t_min,
                         t_max=t_max, settings=settings)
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
    T, m = observer_temperature_mass(st.z1, st.z2, cg.z2_scale, cg.volume, float(r))
    T[st.flag != 0] = np.nan
    m[st.flag != 0] = np.nan
    return T, m


def _observe_states(theta, pressure, geometry, speed_rpm, r, cv, k1, k0, wall_temperature, initial_temperature, *,
                    lam, heat_release_rate=None, gain=None, method="rk4",
                    interpolation="cubic", euler_step=50e-6, t_min=T_MIN, t_max=T_MAX,
                    settings: NumericalSettings = DEFAULT_SETTINGS) -> _States:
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
    t_init = np.broadcast_to(np.asarray(initial_temperature, dtype=float), (ncyc,)).copy()
    plausible = np.isfinite(t_init) & (t_init >= t_min) & (t_init <= t_max)
    if not np.all(plausible):
        raise ValueError(
            f"T0 [K] must be finite and within the plausible range {t_min:g}..{t_max:g} K, "
            f"got {t_init[~plausible][:3]}"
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
        q = kernel_array(q)  # read-only input too: one compiled signature
    K0 = default_gain().gain if gain is None else np.asarray(gain, dtype=float)
    l1, l2 = float(lam * K0[0]), float(lam**2 * K0[1])

    cg = observer_coefficients(theta, geometry, speed_rpm, r, cv, k1, k0, wall_temperature)
    omega = cg.omega
    z1 = np.empty((ncyc, n))
    z2 = np.empty((ncyc, n))
    flag = np.empty((ncyc, n), dtype=np.int8)
    y0 = p[:, 0]
    z1_initial = y0.copy()
    z2_initial = cg.z2_scale[0] * y0 * t_init  # eq. (22)

    if method == "rk4":
        if interpolation not in ("cubic", "linear"):
            raise ValueError(f"interpolation must be 'cubic' or 'linear', got {interpolation!r}")
        hl = check_step(dth, speed_rpm, lam, max_step_lambda=settings.max_step_lambda)
        h = dth / omega
        cm = observer_coefficients(theta[:-1] + 0.5 * dth, geometry, speed_rpm, r, cv, k1, k0, wall_temperature)
        kernel.observe_batch_rk4(
            np.ascontiguousarray(p), q,
            kernel.ObserverField(cg.alpha, cm.alpha, cg.beta, cm.beta, cg.a2, cm.a2, cg.z2_scale, h),
            kernel.ObserverSettings(l1, l2, interpolation == "cubic", float(t_min), float(t_max),
                                    settings.diverged_temperature),
            z1_initial, z2_initial, kernel.ObserverOutput(z1, z2, flag),
        )
    elif method == "euler":
        hl = check_step(dth, speed_rpm, lam, step=euler_step, max_step_lambda=settings.max_step_lambda)
        dth_e = euler_step * omega
        ne = int(math.floor((theta[-1] - theta[0]) / dth_e + 1e-9)) + 1
        th_e = theta[0] + dth_e * np.arange(ne)
        ce = observer_coefficients(th_e, geometry, speed_rpm, r, cv, k1, k0, wall_temperature)
        ye = _resample(p, theta, th_e)
        qe = _resample(q, theta, th_e) if q.shape[1] else q
        e1 = np.empty((ncyc, ne))
        e2 = np.empty((ncyc, ne))
        ef = np.empty((ncyc, ne), dtype=np.int8)
        none = np.empty(0)  # no half steps
        kernel.observe_batch_euler(
            ye, qe, kernel.ObserverField(ce.alpha, none, ce.beta, none, ce.a2, none, ce.z2_scale, euler_step),
            kernel.ObserverSettings(l1, l2, False, float(t_min), float(t_max), settings.diverged_temperature),
            z1_initial, z2_initial, kernel.ObserverOutput(e1, e2, ef),
        )
        z1 = _resample(e1, th_e, theta)
        z2 = _resample(e2, th_e, theta)
        flag = _resample_flag(ef, th_e, theta)
        stop = (flag == kernel.FLAG_DIVERGED) | (flag == kernel.FLAG_BAD_INPUT)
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
    return np.ascontiguousarray(np.maximum(a, b), dtype=np.int8)  # C order, as the RK4 path's flags
