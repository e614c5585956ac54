r"""Polytropic compression :math:`p V^n = C`: a trace's exponent and the pressure offset its shape implies.

The law of a closed charge compressed with a nearly constant ratio of heat loss to work; the
estimators' level check, the thermodynamic pegging of :mod:`enclosed_mass.preprocessing`, the
readers' plausibility check and the studies' diagnostics all read it from here.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["exponent", "offset", "offset_lever"]


def exponent(volume, pressure) -> float:
    r"""Polytropic exponent of a trace: the least-squares slope of :math:`-\ln p` on :math:`\ln V`.

    Parameters
    ----------
    volume : array (n,) [m3]
    pressure : array (n,) [Pa], any unit (the slope is scale-free)

    Returns
    -------
    float [-]
        :math:`n` of :math:`p V^n = C`; NaN where a pressure is not finite and positive or the
        volume is constant.
    """
    v = np.asarray(volume, dtype=float)
    p = np.asarray(pressure, dtype=float)
    if not np.all(np.isfinite(p)) or np.any(p <= 0):
        return math.nan
    x = np.log(v)
    y = np.log(p)
    xc = x - x.mean()
    sxx = float(xc @ xc)
    if sxx <= 0:
        return math.nan
    return float(-(xc @ (y - y.mean())) / sxx)


def _shape(volume, exponent):
    """:math:`x = (V/\\bar V)^{-n}`: normalised by the mean volume so x is O(1) whatever the engine size."""
    v = np.asarray(volume, dtype=float)
    return (v / v.mean()) ** -float(exponent)


def offset(pressure, volume, exponent):
    r"""Offset that makes a trace polytropic: :math:`(p_i + \Delta p) V_i^n = C` by least squares.

    With :math:`x_i = V_i^{-n}` this is the straight line :math:`p_i = C x_i - \Delta p`, solved
    in closed form (Randolph, SAE 900170, 1990; Brunt & Pond, SAE 970036, 1997).

    Parameters
    ----------
    pressure : array (..., n) [Pa]
    volume : array (n,) [m3], positive
    exponent : float [-], n

    Returns
    -------
    array pressure.shape[:-1] [Pa], the offset to *add* to each trace

    Raises
    ------
    ValueError
        The volume is (nearly) constant.
    """
    x = _shape(volume, exponent)
    xc = x - x.mean()
    sxx = float(xc @ xc)
    if sxx <= 1e-24 * x.size:
        raise ValueError("volume is (nearly) constant over the pegging window; choose a compression window")
    p = np.asarray(pressure, dtype=float)
    slope = (p - p.mean(axis=-1, keepdims=True)) @ xc / sxx
    return -(p.mean(axis=-1) - slope * x.mean())


def offset_lever(volume, exponent) -> float:
    r"""Standard error of :func:`offset` per unit of white pressure noise [-].

    :math:`\sqrt{1/N + \bar x^2 / S_{xx}}`, the intercept's lever of the straight line
    :math:`p = C x - \Delta p`, :math:`x = (V/\bar V)^{-n}`.

    Parameters
    ----------
    volume : array (n,) [m3]
    exponent : float [-]
    """
    x = _shape(volume, exponent)
    return math.sqrt(1.0 / x.size + x.mean() ** 2 / float(np.sum((x - x.mean()) ** 2)))
