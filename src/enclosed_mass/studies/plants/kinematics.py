r"""Crank-slider kinematics of the independent plants (written here on purpose).

Textbook slider-crank (Heywood, *Internal Combustion Engine Fundamentals*, 1988, eqs. 2.4-2.6),
with crank radius :math:`a = S/2`, rod length :math:`l`, crank angle :math:`\theta` from firing
TDC:

.. math:: s(\theta) = a\cos\theta + \sqrt{l^2 - a^2\sin^2\theta}, \qquad
          V(\theta) = V_c + \frac{\pi B^2}{4}\,(l + a - s), \qquad V_c = \frac{V_d}{r_c - 1},

.. math:: A(\theta) = 2\,\frac{\pi B^2}{4} + \pi B\,\Big(l + a - s + \frac{4 V_c}{\pi B^2}\Big) \quad
          \text{(flat head and piston crown plus the exposed liner, clearance height included).}

This module deliberately shares no code with :mod:`enclosed_mass.physics.geometry`: the mismatch bench
needs plants whose equations are written independently of the estimators'.
"""

from __future__ import annotations

import numpy as np

__all__ = ["piston_position", "cylinder_volume", "cylinder_volume_rate", "heat_transfer_area",
           "clearance_volume", "swept_volume"]


def swept_volume(bore, stroke):
    """Displacement of one cylinder [m3]: :math:`\\pi B^2 S / 4`; bore, stroke [m]."""
    return np.pi * bore**2 / 4.0 * stroke


def clearance_volume(bore, stroke, compression_ratio):
    """Clearance volume [m3]: :math:`V_d / (r_c - 1)`; bore, stroke [m], compression_ratio [-]."""
    return swept_volume(bore, stroke) / (compression_ratio - 1.0)


def piston_position(theta, stroke, rod):
    """Distance crank axis - piston pin :math:`s(\\theta)` [m] (Heywood eq. 2.5).

    Parameters
    ----------
    theta : array [rad], firing TDC at 0
    stroke, rod : float [m]
    """
    a = 0.5 * stroke
    st = np.sin(theta)
    return a * np.cos(theta) + np.sqrt(rod**2 - (a * st) ** 2)


def cylinder_volume(theta, bore, stroke, rod, compression_ratio):
    """Cylinder volume :math:`V(\\theta)` [m3] (Heywood eq. 2.4); angles [rad], lengths [m]."""
    a = 0.5 * stroke
    return clearance_volume(bore, stroke, compression_ratio) + np.pi * bore**2 / 4.0 * (
        rod + a - piston_position(theta, stroke, rod))


def cylinder_volume_rate(theta, bore, stroke, rod):
    """:math:`dV/d\\theta` [m3/rad], the analytic derivative of :func:`cylinder_volume`."""
    a = 0.5 * stroke
    st, ct = np.sin(theta), np.cos(theta)
    ds = -a * st - a**2 * st * ct / np.sqrt(rod**2 - (a * st) ** 2)
    return -np.pi * bore**2 / 4.0 * ds


def heat_transfer_area(theta, bore, stroke, rod, compression_ratio):
    """Wall area exposed to the gas [m2]: head + crown (flat) + liner (Heywood eq. 2.6).

    Parameters
    ----------
    theta : array [rad]; bore, stroke, rod : float [m]; compression_ratio : float [-]
    """
    a = 0.5 * stroke
    clearance_height = clearance_volume(bore, stroke, compression_ratio) / (np.pi * bore**2 / 4.0)
    return 2.0 * np.pi * bore**2 / 4.0 + np.pi * bore * (rod + a - piston_position(theta, stroke, rod)
                                                         + clearance_height)
