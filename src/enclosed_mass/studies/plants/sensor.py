"""Data imperfections of measured cylinder pressure, as pure functions (no state, no I/O).

Each function takes angles [rad] and/or pressures [Pa] (1-D or (cycles, n)) and returns new
arrays; nothing is modified in place. These make a plant's exact trace look like what a user's
indicating system exports: noise, pegging offset, TDC phase error, resampling, a start exactly
at IVC, mean-cycle averaging, low-pass filtering (moving average, a causal Butterworth as a
charge amplifier applies) and ADC quantisation.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.signal import butter, lfilter, lfilter_zi

__all__ = ["white_noise", "pegging_offset", "tdc_phase_error", "resample", "start_at", "mean_cycle",
           "moving_average", "butterworth_lowpass", "quantise", "extend_outside_closed_phase"]


def white_noise(pressure, sigma, rng):
    """Pressure plus independent Gaussian noise of standard deviation ``sigma`` [Pa]."""
    if not sigma >= 0:
        raise ValueError(f"sigma = {sigma} Pa must be >= 0")
    p = np.asarray(pressure, dtype=float)
    return p + sigma * rng.standard_normal(p.shape)


def pegging_offset(pressure, offset):
    """Pressure plus a constant pegging error ``offset`` [Pa] (measured minus true)."""
    return np.asarray(pressure, dtype=float) + offset


def tdc_phase_error(theta, pressure, phase):
    """Samples labelled ``theta`` that were taken at ``theta + phase`` [rad] (a wrong TDC).

    A positive ``phase`` means the data's TDC mark is early: the pressure at the label theta is
    the true pressure at ``theta + phase`` (cubic-spline interpolation of the exact trace; the
    first and last ``|phase|`` are extrapolated by the spline's end polynomials).
    """
    theta = np.asarray(theta, dtype=float)
    p = np.asarray(pressure, dtype=float)
    return CubicSpline(theta, p, axis=-1)(theta + phase)


def resample(theta, pressure, resolution, start=None, end=None):
    """Uniform resampling [rad] of a trace by cubic spline (what an export at ``resolution`` gives).

    Returns
    -------
    (theta_new [rad], pressure_new [Pa])
    """
    theta = np.asarray(theta, dtype=float)
    if not resolution > 0:
        raise ValueError(f"resolution = {resolution} rad must be > 0")
    start = theta[0] if start is None else start
    end = theta[-1] if end is None else end
    if start < theta[0] - 1e-12 or end > theta[-1] + 1e-12:
        raise ValueError("resampling range leaves the trace")
    n = int(math.floor((end - start) / resolution + 1e-9)) + 1
    th = start + resolution * np.arange(n)
    return th, CubicSpline(theta, np.asarray(pressure, dtype=float), axis=-1)(th)


def start_at(theta, pressure, angle):
    """Drop the samples before ``angle`` [rad] (an export that begins exactly at IVC)."""
    theta = np.asarray(theta, dtype=float)
    i = int(np.searchsorted(theta, angle - 1e-9))
    return theta[i:], np.asarray(pressure)[..., i:]


def mean_cycle(pressures):
    """Ensemble average over cycles (axis 0) [Pa]: the 'mean cycle' many systems export."""
    p = np.asarray(pressures, dtype=float)
    if p.ndim != 2 or p.shape[0] < 1:
        raise ValueError("pressures must be (cycles, n) with at least one cycle")
    return p.mean(axis=0)


def moving_average(pressure, points):
    """Centred moving average over an odd number of ``points`` (edges: the nearest sample repeated)."""
    if points < 1 or points % 2 == 0:
        raise ValueError(f"points = {points} must be a positive odd integer")
    p = np.asarray(pressure, dtype=float)
    h = points // 2
    pad = np.concatenate([np.repeat(p[..., :1], h, axis=-1), p, np.repeat(p[..., -1:], h, axis=-1)], axis=-1)
    c = np.cumsum(np.concatenate([np.zeros(p.shape[:-1] + (1,)), pad], axis=-1), axis=-1)
    return (c[..., points:] - c[..., :-points]) / points


def butterworth_lowpass(pressure, cutoff_hz, sample_rate_hz, order=2):
    """Causal Butterworth low-pass (a charge amplifier's filter), started in steady state.

    Parameters
    ----------
    pressure : array [Pa], samples in time order
    cutoff_hz : float [Hz], -3 dB frequency
    sample_rate_hz : float [Hz] (crank-angle data: 6 N / resolution_deg, N in rpm)
    order : int
    """
    if not (0 < cutoff_hz < 0.5 * sample_rate_hz):
        raise ValueError(f"cutoff {cutoff_hz} Hz must be in (0, Nyquist {0.5 * sample_rate_hz} Hz)")
    b, a = butter(order, cutoff_hz / (0.5 * sample_rate_hz))
    p = np.asarray(pressure, dtype=float)
    zi = lfilter_zi(b, a)
    if p.ndim == 1:
        return lfilter(b, a, p, zi=zi * p[0])[0]
    return np.array([lfilter(b, a, row, zi=zi * row[0])[0] for row in p])


def quantise(pressure, lsb):
    """Round to an ADC step ``lsb`` [Pa] (e.g. 200 bar / 2**16)."""
    if not lsb > 0:
        raise ValueError(f"lsb = {lsb} Pa must be > 0")
    return np.round(np.asarray(pressure, dtype=float) / lsb) * lsb


def extend_outside_closed_phase(theta, pressure, start, end, step, *, blowdown_pressure=1.05e5,
                                blowdown_angle=math.radians(15.0)):
    """Extend a closed-phase trace (IVC..EVO) to ``start..end`` [rad] on a ``step`` grid.

    Before IVC the pressure is held at its IVC value (the intake manifold level at closing);
    after EVO it relaxes exponentially to ``blowdown_pressure`` [Pa] with angle constant
    ``blowdown_angle`` [rad]. These samples are not physics; they exist so that the data have
    the usual full-range shape. The estimators use only IVC..EVO.

    Returns
    -------
    (theta_new [rad] uniform from ``start``, pressure_new [Pa]); IVC and EVO need not be on the grid.
    """
    theta = np.asarray(theta, dtype=float)
    p = np.asarray(pressure, dtype=float)
    n = int(math.floor((end - start) / step + 1e-9)) + 1
    th = start + step * np.arange(n)
    inside = (th >= theta[0]) & (th <= theta[-1])
    out = np.empty(th.size)
    out[inside] = CubicSpline(theta, p)(th[inside])
    out[th < theta[0]] = p[0]
    after = th > theta[-1]
    out[after] = blowdown_pressure + (p[-1] - blowdown_pressure) * np.exp(-(th[after] - theta[-1]) / blowdown_angle)
    return th, out
