r"""Polytropic compression :math:`p V^n = C`: a trace's exponent and the pressure offset its shape implies.

The law of a closed charge compressed with a nearly constant ratio of heat loss to work; the
estimators' level check, the thermodynamic pegging of :mod:`enclosed_mass.preprocessing`, the
readers' plausibility check and the studies' diagnostics all read it from here.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["TYPICAL_EXPONENT", "exponent", "offset", "offset_lever", "exponent_and_offset"]

TYPICAL_EXPONENT = 1.32
"""A typical exponent [-] of an engine's compression before combustion (wall heat below the
isentropic 1.35-1.4 of its charge): the thermodynamic pegging's default."""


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


def exponent_and_offset(volume, pressure) -> tuple[float, float, float]:
    r"""Polytropic exponent and pressure offset of a trace together: :math:`(p_i + \Delta p) V_i^n = C`.

    For each trial :math:`n` the offset and :math:`C` are the straight line of :func:`offset`;
    the pair with the smallest residual wins (a scan, then a parabola through the best three).
    An unpegged trace's level error lowers (a positive offset) or raises (a negative one) the
    exponent :func:`exponent` reads; this reads the shape without it.

    Parameters
    ----------
    volume : array (n,) [m3], positive, not constant
    pressure : array (n,) [Pa], finite

    Returns
    -------
    (n [-], offset [Pa], rms [Pa])
        The exponent, the offset to *add*, and the RMS of the residuals
        :math:`p_i + \Delta p - C V_i^{-n}`; NaNs where a pressure is not finite.
    """
    v = np.asarray(volume, dtype=float)
    p = np.asarray(pressure, dtype=float)
    if not np.all(np.isfinite(p)) or v.size < 5:
        return math.nan, math.nan, math.nan
    ns = np.arange(1.0, 1.8001, 0.005)  # the trial exponents
    lnv = np.log(v / v.mean())
    x = np.exp(-ns[:, None] * lnv[None, :])  # (trials, n): _shape for every trial at once
    xc = x - x.mean(axis=1, keepdims=True)
    pc = p - p.mean()
    slope = xc @ pc / np.einsum("ij,ij->i", xc, xc)
    rss = np.sum((pc[None, :] - slope[:, None] * xc) ** 2, axis=1)
    k = int(np.argmin(rss))
    n = float(ns[k])
    if 0 < k < ns.size - 1:  # the parabola's vertex through the best three
        r0, r1, r2 = rss[k - 1], rss[k], rss[k + 1]
        den = r0 - 2.0 * r1 + r2
        if den > 0:
            n += 0.5 * (r0 - r2) / den * float(ns[k + 1] - ns[k])
    dp = float(offset(p, v, n))
    xs = _shape(v, n)
    c = float(np.sum((xs - xs.mean()) * (p - p.mean())) / np.sum((xs - xs.mean()) ** 2))
    rms = float(np.sqrt(np.mean((p + dp - c * xs) ** 2)))
    return n, dp, rms
