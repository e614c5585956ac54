r"""Pressure at IVC of each cycle: the load proxy of the calibrated IVC-temperature map.

:func:`load_pressure` is what the estimators (the ``[calibration]`` map's temperature prior) and
the bench-reference calibration (:mod:`enclosed_mass.calibrate.reference`) read as the cycle's
pressure at IVC.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["load_pressure", "LOAD_SPAN"]

LOAD_SPAN = math.radians(2.0)
"""Half width [rad] of the straight-line fit of :func:`load_pressure` around IVC."""


def load_pressure(theta, pressure, ivc: float, span: float = LOAD_SPAN):
    r"""Pressure at IVC [Pa] of each cycle, the load proxy of the calibrated IVC-temperature map.

    The value at :math:`\theta_{IVC}` of a straight line fitted by least squares to the samples
    within :math:`\theta_{IVC} \pm` ``span``: near BDC the pressure is a straight line over a few
    degrees, so the value is that of the mean cycle (to well under 0.1 % there), while the noise
    of a single cycle's value falls by the square root of the number of samples (a single
    sample's noise, e.g. 0.05 bar, times a map slope of 50 K per bar would scatter each cycle's
    temperature prior by 2.5 K). Fewer than three samples in the span: linear interpolation.

    Parameters
    ----------
    theta : array (n,) [rad], increasing
    pressure : array (n,) or (cycles, n) [Pa]
    ivc : float [rad]
    span : float [rad], half width of the fit

    Returns
    -------
    float or array (cycles,) [Pa]; NaN where ``ivc`` is outside ``theta``
    """
    theta = np.asarray(theta, dtype=float)
    p = np.asarray(pressure, dtype=float)
    single = p.ndim == 1
    p2 = np.atleast_2d(p)
    if not theta[0] <= ivc <= theta[-1]:
        out = np.full(p2.shape[0], math.nan)
    else:
        sel = np.flatnonzero(np.abs(theta - ivc) <= span)
        if sel.size < 3:
            out = np.array([np.interp(ivc, theta, row) for row in p2])
        else:
            x = theta[sel] - ivc
            xc = x - x.mean()
            seg = p2[:, sel]
            slope = (seg - seg.mean(axis=1, keepdims=True)) @ xc / float(xc @ xc)
            out = seg.mean(axis=1) - slope * x.mean()
    return float(out[0]) if single else out
