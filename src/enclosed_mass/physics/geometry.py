"""Crank-slider kinematics of one cylinder: volume, its rate, wall area, piston speed.

Angle convention (internal): crank angle ``theta`` [rad] with firing top dead centre
at 0, so one four-stroke cycle spans -2*pi..2*pi (the indicating convention,
-360..360 deg). The paper's 0..720 deg convention (firing TDC at 360) is converted at
the edges only, see :mod:`enclosed_mass.physics.angles`.

All functions are pure and take SI quantities. The crank-slider laws (piston position,
volume, its rate, wall area) are numba ufuncs: one implementation serves numpy arrays in
Python and scalars inside the compiled engine and closed-phase models.
"""

from __future__ import annotations

import math

import numpy as np

from .._ufunc import law

__all__ = [
    "displacement_volume",
    "clearance_volume",
    "piston_position",
    "piston_velocity",
    "volume",
    "volume_derivative",
    "wall_area",
    "wall_area_derivative",
    "mean_piston_speed",
    "angular_speed",
]


def displacement_volume(bore, stroke):
    r"""Swept (displacement) volume of one cylinder.

    .. math:: V_d = \frac{\pi}{4} B^2 S

    Parameters
    ----------
    bore : float [m]
    stroke : float [m]

    Returns
    -------
    float [m3]
    """
    return 0.25 * np.pi * bore**2 * stroke


@law("float64(float64, float64, float64)")
def clearance_volume(bore, stroke, compression_ratio):
    r"""Clearance volume :math:`V_c = V_d / (\varepsilon - 1)`.

    Parameters
    ----------
    bore : float [m]
    stroke : float [m]
    compression_ratio : float [-], > 1

    Returns
    -------
    float [m3]

    Raises
    ------
    ValueError
        If ``compression_ratio <= 1``.
    """
    if not (compression_ratio > 1.0):
        raise ValueError("compression_ratio must be > 1")
    return 0.25 * math.pi * bore * bore * stroke / (compression_ratio - 1.0)


@law("float64(float64, float64, float64)")
def piston_position(theta, stroke, rod):
    r"""Piston distance from top dead centre.

    .. math:: x(\theta) = l + a - a\cos\theta - \sqrt{l^2 - a^2 \sin^2\theta},
              \quad a = S/2

    Parameters
    ----------
    theta : array [rad], 0 at TDC
    stroke : float [m]
    rod : float [m], connecting-rod length (centre to centre), > stroke/2

    Returns
    -------
    array [m], 0 at TDC, ``stroke`` at BDC
    """
    a = 0.5 * stroke
    return rod + a - a * math.cos(theta) - math.sqrt(rod * rod - (a * math.sin(theta)) ** 2)


@law("float64(float64, float64, float64)")
def piston_velocity(theta, stroke, rod):
    r"""Piston speed per crank angle :math:`dx/d\theta`.

    .. math:: \frac{dx}{d\theta} = a \sin\theta
              \left(1 + \frac{a\cos\theta}{\sqrt{l^2 - a^2\sin^2\theta}}\right)

    Parameters
    ----------
    theta : array [rad]
    stroke, rod : float [m]

    Returns
    -------
    array [m/rad]
    """
    a = 0.5 * stroke
    s = math.sin(theta)
    c = math.cos(theta)
    return a * s * (1.0 + a * c / math.sqrt(rod * rod - (a * s) ** 2))


@law("float64(float64, float64, float64, float64, float64)")
def volume(theta, bore, stroke, rod, compression_ratio):
    r"""Cylinder gas volume (crank-slider).

    .. math:: V(\theta) = V_c + \frac{\pi B^2}{4} x(\theta)

    Parameters
    ----------
    theta : array [rad], firing TDC at 0
    bore, stroke, rod : float [m]
    compression_ratio : float [-], > 1

    Returns
    -------
    array [m3]

    References
    ----------
    Heywood, J. B., *Internal Combustion Engine Fundamentals*, 1988, eq. 2.5.
    """
    return clearance_volume(bore, stroke, compression_ratio) + 0.25 * math.pi * bore * bore * piston_position(
        theta, stroke, rod)


@law("float64(float64, float64, float64, float64)")
def volume_derivative(theta, bore, stroke, rod):
    r"""Volume change per crank angle, :math:`dV/d\theta = (\pi B^2/4)\, dx/d\theta`.

    Multiply by the angular speed :math:`\omega` [rad/s] for the paper's ``dV``
    (= dV/dt).

    Parameters
    ----------
    theta : array [rad]
    bore, stroke, rod : float [m]

    Returns
    -------
    array [m3/rad]
    """
    return 0.25 * math.pi * bore * bore * piston_velocity(theta, stroke, rod)


@law("float64(float64, float64, float64, float64, float64)")
def wall_area(theta, bore, stroke, rod, compression_ratio):
    r"""Heat-transfer wall area: flat piston crown, flat head and exposed liner.

    .. math:: A_w(\theta) = \frac{\pi B^2}{2} + \pi B \left(x(\theta) + h_c\right),
              \quad h_c = \frac{V_c}{\pi B^2/4}

    Parameters
    ----------
    theta : array [rad]
    bore, stroke, rod : float [m]
    compression_ratio : float [-], > 1

    Returns
    -------
    array [m2]
    """
    h_c = clearance_volume(bore, stroke, compression_ratio) / (0.25 * math.pi * bore * bore)
    return 0.5 * math.pi * bore * bore + math.pi * bore * (piston_position(theta, stroke, rod) + h_c)


@law("float64(float64, float64, float64, float64)")
def wall_area_derivative(theta, bore, stroke, rod):
    r"""Wall-area change per crank angle :math:`dA_w/d\theta = \pi B\, dx/d\theta`.

    Parameters
    ----------
    theta : array [rad]
    bore, stroke, rod : float [m]
        As in :func:`wall_area`; its clearance height does not change with the angle, so
        the compression ratio drops out.

    Returns
    -------
    array [m2/rad]
    """
    return math.pi * bore * piston_velocity(theta, stroke, rod)


def mean_piston_speed(stroke, speed_rpm):
    r"""Mean piston speed :math:`\bar S_p = 2 S N / 60`.

    Parameters
    ----------
    stroke : float [m]
    speed_rpm : float [rpm] (an edge unit: engine speed is quoted in rpm)

    Returns
    -------
    float [m/s]
    """
    return 2.0 * stroke * speed_rpm / 60.0


def angular_speed(speed_rpm):
    r"""Crankshaft angular speed :math:`\omega_e = 2\pi N/60`.

    Parameters
    ----------
    speed_rpm : float [rpm]

    Returns
    -------
    float [rad/s]

    References
    ----------
    The paper's eq. (5) factor :math:`2N\pi/60` (PAPER-NOTES item 4: N in rpm).
    """
    return 2.0 * np.pi * speed_rpm / 60.0
