r"""Reduced closed-valve model of the paper (Sections III and V, eqs. 6-11, 22-26).

With the valves closed, pressure :math:`x_1 = p` [Pa] and temperature :math:`x_2 = T` [K]
of the cylinder charge obey the reduced model (10), whose wall loss is the reduced law (8)

.. math:: Q_{th} = A_w \omega_e x_1 (k_1 x_2 - k_0 T_w) \quad [W].

The coefficients (9) are written in **time** units: the paper's ``dV`` is
:math:`\dot V = (dV/d\theta)\,\omega_e` [m3/s] (PAPER-NOTES, "Notation").

The change of coordinates (22), :math:`z = (x_1,\; a_4 k_1 x_1 x_2)`, brings (10) into the
triangular additive form (23) that admits the high-gain observer. The paper's eq. (24) is
misprinted (three rows, ``a3 - a1``); :func:`triangular_coefficients` and
:func:`triangular_rates` (compiled; :func:`triangular_field` calls them) implement the form
derived from (10) and (22) (checked symbolically in ``tests/test_reduced_model.py``):

.. math::

    \dot z_1 &= z_2 + (a_1 - a_4 k_0 T_w) z_1 - a_2 Q \\
    \dot z_2 &= \left(\frac{\dot a_4}{a_4} + a_1 + a_3 - 2 a_4 k_0 T_w\right) z_2
               + 2\frac{z_2^2}{z_1} - 2 a_2 Q \frac{z_2}{z_1}

Sign convention: :math:`a_2, a_4 < 0` (eq. 9), hence a physical state has
:math:`z_2 = a_4 k_1 p T < 0`.

All functions are pure and take SI quantities; angles in rad with firing TDC at 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from numba import njit
from scipy.integrate import solve_ivp

from ..physics import geometry as geo

__all__ = [
    "ReducedCoefficients",
    "ReducedTrajectory",
    "reduced_coefficients",
    "reduced_vector_field",
    "transform",
    "inverse_transform",
    "triangular_coefficients",
    "triangular_rates",
    "triangular_field",
    "observer_temperature_mass",
    "simulate_reduced",
]


@dataclass(frozen=True)
class ReducedCoefficients:
    r"""Coefficients (9) of the reduced model over a crank-angle grid, in time units.

    Attributes
    ----------
    theta : array [rad]
        Crank angles, firing TDC at 0.
    a1 : array [1/s]
        :math:`a_1 = -(r/c_v + 1)\,\dot V / V`.
    a2 : array [1/m3]
        :math:`a_2 = -r/(c_v V)`; :math:`-a_2 Q` is the pressure rate [Pa/s] due to a
        heat-release rate :math:`Q` [W].
    a3 : array [1/s]
        :math:`a_3 = -r \dot V/(c_v V)`.
    a4 : array [1/(m s)]
        :math:`a_4 = -r A_w \omega_e /(c_v V)`; :math:`a_4 k_1 T` is a rate [1/s].
    da4 : array [1/(m s^2)]
        :math:`\dot a_4`, time derivative of :math:`a_4` at constant engine speed.
    volume : array [m3]
    wall_area : array [m2]
    omega : float [rad/s]
        Crankshaft angular speed.
    """

    theta: np.ndarray
    a1: np.ndarray
    a2: np.ndarray
    a3: np.ndarray
    a4: np.ndarray
    da4: np.ndarray
    volume: np.ndarray
    wall_area: np.ndarray
    omega: float

    @property
    def dlog_a4(self) -> np.ndarray:
        r""":math:`\dot a_4 / a_4 = \dot A_w/A_w - \dot V/V` [1/s]."""
        return self.da4 / self.a4


def reduced_coefficients(theta, geometry, speed_rpm, r, cv) -> ReducedCoefficients:
    r"""Coefficients :math:`a_1 \dots a_4` of the reduced model and :math:`\dot a_4`.

    .. math::

        a_1 = -\left(\frac{r}{c_v}+1\right)\frac{\dot V}{V},\quad
        a_2 = -\frac{r}{c_v V},\quad
        a_3 = -\frac{r \dot V}{c_v V},\quad
        a_4 = -\frac{r A_w \omega_e}{c_v V},

    with :math:`\dot V = \omega_e\, dV/d\theta`, :math:`\omega_e = 2\pi N/60`, and

    .. math:: \dot a_4 = a_4 \left(\frac{\dot A_w}{A_w} - \frac{\dot V}{V}\right).

    Note :math:`a_1 - a_3 = -\dot V/V`, so the reduced model keeps :math:`pV/T` constant.

    Parameters
    ----------
    theta : array [rad]
        Crank angle, firing TDC at 0.
    geometry : enclosed_mass.models.description.Geometry
        ``bore``, ``stroke``, ``rod`` [m] and ``compression_ratio`` [-].
    speed_rpm : float [rpm]
        Engine speed (> 0).
    r : float [J/(kg K)]
        Specific gas constant.
    cv : float [J/(kg K)]
        Specific heat at constant volume.

    Returns
    -------
    ReducedCoefficients
        Arrays over ``theta`` in time units.

    References
    ----------
    The paper, eq. (9); PAPER-NOTES item 1 (``a4'/a4``) and "Notation" (``dV`` = dV/dt).
    """
    theta = np.asarray(theta, dtype=float)
    if not np.all(np.isfinite(theta)):
        raise ValueError("theta [rad] contains non-finite values")
    if not (np.isfinite(speed_rpm) and speed_rpm > 0):
        raise ValueError(f"speed_rpm must be finite and > 0, got {speed_rpm!r}")
    if not (r > 0 and cv > 0):
        raise ValueError(f"r and cv [J/(kg K)] must be > 0, got r={r!r}, cv={cv!r}")
    g = geometry
    omega = float(geo.angular_speed(speed_rpm))
    V = geo.volume(theta, g.bore, g.stroke, g.rod, g.compression_ratio)
    dV = geo.volume_derivative(theta, g.bore, g.stroke, g.rod) * omega
    Aw = geo.wall_area(theta, g.bore, g.stroke, g.rod, g.compression_ratio)
    dAw = geo.wall_area_derivative(theta, g.bore, g.stroke, g.rod) * omega
    kappa = r / cv
    a1 = -(kappa + 1.0) * dV / V
    a2 = -kappa / V
    a3 = -kappa * dV / V
    a4 = -kappa * Aw * omega / V
    da4 = a4 * (dAw / Aw - dV / V)
    return ReducedCoefficients(theta, a1, a2, a3, a4, da4, V, Aw, omega)


def reduced_vector_field(x1, x2, a1, a2, a3, a4, k1, k0, wall_temperature, Q=0.0):
    r"""Right-hand side of the reduced model, eq. (10).

    .. math::

        \dot x_1 &= a_1 x_1 + a_4 x_1 (k_1 x_2 - k_0 T_w) - a_2 Q \\
        \dot x_2 &= a_3 x_2 + a_4 x_2 (k_1 x_2 - k_0 T_w) - a_2 \frac{x_2}{x_1} Q

    Parameters
    ----------
    x1 : array [Pa]
        Cylinder pressure.
    x2 : array [K]
        Cylinder temperature.
    a1, a3 : array [1/s]
    a2 : array [1/m3]
    a4 : array [1/(m s)]
        Coefficients (9), see :func:`reduced_coefficients`.
    k1, k0 : float [m/K]
        Reduced wall-loss constants, eq. (8).
    wall_temperature : float [K]
        Wall temperature.
    Q : array [W]
        Heat-release rate (known input), 0 before ignition.

    Returns
    -------
    (dx1, dx2) : tuple of arrays ([Pa/s], [K/s])

    References
    ----------
    The paper, eqs. (8)-(10).
    """
    loss = a4 * (k1 * x2 - k0 * wall_temperature)
    dx1 = a1 * x1 + loss * x1 - a2 * Q
    dx2 = a3 * x2 + loss * x2 - a2 * (x2 / x1) * Q
    return dx1, dx2


def transform(x1, x2, a4, k1):
    r"""Change of coordinates (22): :math:`z = (x_1,\; a_4 k_1 x_1 x_2)`.

    Parameters
    ----------
    x1 : array [Pa]
    x2 : array [K]
    a4 : array [1/(m s)]
    k1 : float [m/K], > 0

    Returns
    -------
    (z1, z2) : tuple of arrays ([Pa], [Pa/s]); ``z2 < 0`` for a physical state (a4 < 0).

    References
    ----------
    The paper, eq. (22).
    """
    return x1, a4 * k1 * x1 * x2


def inverse_transform(z1, z2, a4, k1):
    r"""Inverse of (22), eq. (26): :math:`x_1 = z_1,\; x_2 = z_2 / (a_4 k_1 z_1)`.

    Parameters
    ----------
    z1 : array [Pa]
    z2 : array [Pa/s]
    a4 : array [1/(m s)]
    k1 : float [m/K], > 0

    Returns
    -------
    (x1, x2) : tuple of arrays ([Pa], [K])

    References
    ----------
    The paper, eq. (26).
    """
    return z1, z2 / (a4 * k1 * z1)


@njit(cache=True, inline="always")
def triangular_coefficients(a1, a3, a4, dlog_a4, k0, wall_temperature):
    r"""Coefficients :math:`\alpha, \beta` of the triangular form (23)/(24, corrected).

    .. math::

        \alpha = a_1 - a_4 k_0 T_w, \qquad
        \beta = \frac{\dot a_4}{a_4} + a_1 + a_3 - 2 a_4 k_0 T_w

    Parameters
    ----------
    a1, a3 : float or array [1/s]
    a4 : float or array [1/(m s)]
    dlog_a4 : float or array [1/s], :math:`\dot a_4 / a_4`
    k0 : float [m/K]
    wall_temperature : float [K]

    Returns
    -------
    (alpha, beta) : floats or arrays ([1/s], [1/s])

    References
    ----------
    The paper, eqs. (23)-(24); PAPER-NOTES item 1.
    """
    loss = a4 * k0 * wall_temperature
    return a1 - loss, dlog_a4 + a1 + a3 - 2.0 * loss


@njit(cache=True, inline="always")
def triangular_rates(z1, z2, alpha, beta, a2q):
    r"""The triangular vector field (23) in terms of :func:`triangular_coefficients`.

    .. math::

        \dot z_1 = z_2 + \alpha z_1 - a_2 Q, \qquad
        \dot z_2 = \beta z_2 + 2 \frac{z_2 (z_2 - a_2 Q)}{z_1}

    This is the function the observer kernels run (compiled, inlined); called from
    Python (``triangular_rates.py_func`` for symbolic arguments) it gives the same field.

    Parameters
    ----------
    z1 : float or array [Pa]
    z2 : float or array [Pa/s]
    alpha, beta : float or array [1/s]
    a2q : float or array [Pa/s], :math:`a_2 Q`

    Returns
    -------
    (dz1, dz2) : ([Pa/s], [Pa/s^2])

    References
    ----------
    The paper, eqs. (22)-(24); PAPER-NOTES item 1.
    """
    return z2 + alpha * z1 - a2q, beta * z2 + 2.0 * z2 * (z2 - a2q) / z1


@njit(cache=True, inline="always", error_model="numpy")
def observer_temperature_mass(z1, z2, z2_scale, volume, r):
    r"""Temperature (26) and enclosed mass (27) from the triangular state.

    .. math:: T = \frac{z_2}{a_4 k_1 z_1}, \qquad m = \frac{z_1 V}{r T}

    Parameters
    ----------
    z1 : float or array [Pa]
    z2 : float or array [Pa/s]
    z2_scale : float or array [1/(s K)], :math:`a_4 k_1`
    volume : float or array [m3]
    r : float [J/(kg K)]

    Returns
    -------
    (temperature, mass) : ([K], [kg]); NaN or inf where the state is degenerate (no error).

    References
    ----------
    The paper, eqs. (26)-(27).
    """
    t = z2 / (z2_scale * z1)
    return t, z1 * volume / (r * t)


def triangular_field(z1, z2, coeffs, k0, wall_temperature, Q=0.0):
    r"""Transformed reduced model in triangular additive form, eqs. (23)-(24) corrected.

    .. math::

        \dot z_1 &= z_2 + (a_1 - a_4 k_0 T_w) z_1 - a_2 Q \\
        \dot z_2 &= \left(\frac{\dot a_4}{a_4} + a_1 + a_3 - 2 a_4 k_0 T_w\right) z_2
                   + 2\frac{z_2^2}{z_1} - 2 a_2 Q \frac{z_2}{z_1}

    i.e. :math:`\dot z = A_0 z + \phi(z)` with :math:`A_0 = [[0, 1], [0, 0]]`.
    :math:`k_1` does not appear: it is absorbed in :math:`z_2`.

    Parameters
    ----------
    z1 : array [Pa]
    z2 : array [Pa/s]
    coeffs : ReducedCoefficients or mapping with ``a1, a2, a3, a4, da4``
        Time-unit coefficients on the same points as ``z1``.
    k0 : float [m/K]
    wall_temperature : float [K]
    Q : array [W]
        Heat-release rate.

    Returns
    -------
    (dz1, dz2) : tuple of arrays ([Pa/s], [Pa/s^2])

    References
    ----------
    The paper, eqs. (22)-(24); eq. (24) is misprinted (PAPER-NOTES item 1).
    """
    c = coeffs if not isinstance(coeffs, dict) else _NS(**coeffs)
    dlog_a4 = c.da4 / c.a4 if isinstance(coeffs, dict) else c.dlog_a4
    alpha, beta = triangular_coefficients.py_func(c.a1, c.a3, c.a4, dlog_a4, k0, wall_temperature)
    return triangular_rates.py_func(z1, z2, alpha, beta, c.a2 * Q)


class _NS:
    def __init__(self, **kw):
        self.__dict__.update(kw)


@dataclass(frozen=True)
class ReducedTrajectory:
    """Solution of the reduced model on a crank-angle grid (unpacks as ``p, T, m``).

    Attributes
    ----------
    theta : array [rad]
    pressure : array [Pa]
    temperature : array [K]
    mass : array [kg], :math:`pV/(rT)`, constant up to the integration tolerance
    """

    theta: np.ndarray
    pressure: np.ndarray
    temperature: np.ndarray
    mass: np.ndarray

    def __iter__(self):
        return iter((self.pressure, self.temperature, self.mass))


def _as_rate_function(Q, theta) -> Callable[[float], float] | None:
    if Q is None:
        return None
    if callable(Q):
        return Q
    Q = np.asarray(Q, dtype=float)
    if Q.shape != theta.shape:
        raise ValueError(
            f"heat-release rate Q [W] must have the shape of theta {theta.shape}, got {Q.shape}"
        )
    if not np.all(np.isfinite(Q)):
        raise ValueError("heat-release rate Q [W] contains non-finite values")
    return lambda th: np.interp(th, theta, Q)


def simulate_reduced(
    theta, p_ivc, T_ivc, geometry, speed_rpm, r, cv, k1, k0, wall_temperature, Q=None, *, rtol=1e-11, atol=None
) -> ReducedTrajectory:
    r"""Integrate the reduced model (10) over the closed phase: the matched test plant.

    Integrated in the crank-angle domain, :math:`dx/d\theta = \dot x / \omega_e`, with
    ``scipy.integrate.solve_ivp`` (DOP853, tight tolerances) from ``theta[0]`` (taken as
    IVC) and reported on ``theta``.

    Parameters
    ----------
    theta : array [rad]
        Strictly increasing crank angles of the closed phase, firing TDC at 0.
    p_ivc : float [Pa]
        Pressure at ``theta[0]``.
    T_ivc : float [K]
        Temperature at ``theta[0]``.
    geometry : enclosed_mass.models.description.Geometry
    speed_rpm : float [rpm]
    r, cv : float [J/(kg K)]
    k1, k0 : float [m/K]
        Reduced wall-loss constants (8).
    wall_temperature : float [K]
        Wall temperature.
    Q : None, array [W] on ``theta`` (linearly interpolated) or callable ``Q(theta) [W]``
        Heat-release rate; None means no combustion.
    rtol : float [-]
    atol : float or None
        Absolute tolerance on (p [Pa], T [K]); default ``rtol`` times (p_ivc, T_ivc).

    Returns
    -------
    ReducedTrajectory
        ``pressure`` [Pa], ``temperature`` [K], ``mass`` [kg] over ``theta``.

    Raises
    ------
    ValueError
        Non-monotone or non-finite ``theta``, non-positive initial state, or a failed
        integration.

    References
    ----------
    The paper, eqs. (8)-(11).
    """
    theta = np.asarray(theta, dtype=float)
    if theta.ndim != 1 or theta.size < 2:
        raise ValueError("theta [rad] must be a 1-D array with at least 2 samples")
    if not np.all(np.isfinite(theta)) or not np.all(np.diff(theta) > 0):
        raise ValueError("theta [rad] must be finite and strictly increasing")
    if not (np.isfinite(p_ivc) and p_ivc > 0 and np.isfinite(T_ivc) and T_ivc > 0):
        raise ValueError(f"p_ivc [Pa] and T_ivc [K] must be > 0, got {p_ivc!r}, {T_ivc!r}")
    qf = _as_rate_function(Q, theta)
    g = geometry
    omega = float(geo.angular_speed(speed_rpm))

    def rhs(th, x):
        c = reduced_coefficients(th, g, speed_rpm, r, cv)
        q = 0.0 if qf is None else qf(th)
        d1, d2 = reduced_vector_field(x[0], x[1], c.a1, c.a2, c.a3, c.a4, k1, k0, wall_temperature, q)
        return [d1 / omega, d2 / omega]

    if atol is None:
        atol = [rtol * p_ivc, rtol * T_ivc]
    max_step = np.inf if Q is None or callable(Q) else float(np.min(np.diff(theta)))
    sol = solve_ivp(
        rhs, (theta[0], theta[-1]), [p_ivc, T_ivc], method="DOP853", t_eval=theta,
        rtol=rtol, atol=atol, max_step=max_step,
    )
    if not sol.success:
        raise ValueError(f"reduced-model integration failed: {sol.message}")
    p, T = sol.y
    V = geo.volume(theta, g.bore, g.stroke, g.rod, g.compression_ratio)
    return ReducedTrajectory(theta, p, T, p * V / (r * T))
