r"""Pressure at IVC of each cycle: the load proxy of the calibrated IVC-temperature map.

:func:`map_load_pressure` is what the estimators (the ``[calibration]`` map's temperature prior)
and the bench-reference calibration (:mod:`enclosed_mass.calibrate.reference`) read as the
cycle's pressure at IVC: :func:`load_pressure` with the data's level error removed.
"""

from __future__ import annotations

import math

import numpy as np

from ..physics import geometry, polytropic

__all__ = ["load_pressure", "map_load_pressure", "LOAD_SPAN", "LEVEL_WINDOW_END"]

LOAD_SPAN = math.radians(2.0)
"""Half width [rad] of the straight-line fit of :func:`load_pressure` around IVC."""

_ANGLE_TOL = 1e-9  # [rad]
LEVEL_WINDOW_END = math.radians(-60.0)
"""End [rad] of the compression from IVC whose polytropic shape gives :func:`map_load_pressure`
its level (before any ignition or injection of a usual engine)."""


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


def map_load_pressure(theta, pressure, spec):
    r"""The load proxy of the calibrated IVC-temperature map [Pa]: each cycle's pressure at IVC
    (:func:`load_pressure`) with the cycle's level error removed.

    The level error is the offset that makes the cycle's compression from IVC to
    :data:`LEVEL_WINDOW_END` polytropic at the exponent
    :data:`~enclosed_mass.physics.polytropic.TYPICAL_EXPONENT`
    (:func:`enclosed_mass.preprocessing.peg_polytropic`, closed-form least squares). Adding a
    constant to a cycle moves the result by nothing, so a piezo sensor's offset (which drifts
    between files) never moves the map's temperature prior; the raw level did (0.6 bar of offset
    moved it by 6.4 K, the mass by 1.7 %, on a calibrated map of 10.7 K per bar). The fixed
    exponent leaves a bias of +0.015..+0.033 bar on the built-in engine, smooth over the map and
    the same in the calibration and the estimate; with 0.05 bar noise at 0.1 deg the offset of
    one cycle scatters by 0.006 bar (fitting the exponent too: 0.032 bar).

    Parameters
    ----------
    theta : array (n,) [rad], increasing, firing TDC at 0
    pressure : array (n,) or (cycles, n) [Pa]
    spec : EngineSpec, geometry and IVC

    Returns
    -------
    float or array (cycles,) [Pa], as :func:`load_pressure`; the raw level where the data do not
    cover the compression from IVC to :data:`LEVEL_WINDOW_END`
    """
    from ..preprocessing import peg_polytropic

    theta = np.asarray(theta, dtype=float)
    p = np.asarray(pressure, dtype=float)
    ivc = spec.valves.intake.closes
    level = load_pressure(theta, p, ivc)
    g = spec.geometry
    # a sample on either end belongs to the window whatever the file's rounding of its angle
    window = (ivc - _ANGLE_TOL, LEVEL_WINDOW_END + _ANGLE_TOL)
    try:
        offset = peg_polytropic(theta, p, geometry.volume(theta, g.bore, g.stroke, g.rod, g.compression_ratio),
                                window, exponent=polytropic.TYPICAL_EXPONENT)
    except ValueError:  # the data do not cover the window
        return level
    return level + (float(offset) if np.ndim(offset) == 0 else offset)
