r"""Pressure-noise level from the data itself.

For a signal that is smooth on the sampling scale, the second difference
:math:`\Delta^2 p_i = p_{i+1} - 2p_i + p_{i-1}` of white noise of variance
:math:`\sigma^2` has variance :math:`6\sigma^2`. A median-based spread (MAD) keeps the
combustion's curvature and single spikes from inflating the estimate:

.. math:: \hat\sigma = \frac{1.4826\, \mathrm{MAD}(\Delta^2 p)}{\sqrt 6}

The level a likelihood weights the data with is never below the noise floor
(:func:`noise_floor`): the file's digits (quantisation :math:`q/\sqrt{12}`) and what a pressure
sensor chain resolves (:data:`SENSOR_NOISE_FLOOR`). A noise-free simulation or a mean cycle whose
noise is averaged away would otherwise be weighted as if the model had to follow it to the
rounding of the last digit.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .._ufunc import kernel_array

__all__ = ["noise_std", "finite_values", "noise_floor", "quantisation_step", "SENSOR_NOISE_FLOOR"]

#: [Pa] lowest white-noise level a fit weights the data with by default (0.005 bar): a
#: piezoelectric sensor with its charge amplifier and ADC resolves a few mbar in a running
#: engine (thermal drift, vibration, cable and amplifier noise), and a mean of 100 cycles at
#: 0.05 bar has 0.005 bar of noise left
SENSOR_NOISE_FLOOR = 500.0


def noise_std(pressure) -> float:
    """White-noise standard deviation of a sampled pressure trace.

    Parameters
    ----------
    pressure : array (n,) [Pa], uniformly sampled, n >= 5; non-finite samples are dropped
        (an array of more dimensions is taken flattened)

    Returns
    -------
    float [Pa]; NaN if there are fewer than 5 finite samples
    """
    p = kernel_array(np.ravel(pressure))
    return float(_mad_noise_std(p))


@njit(cache=True)
def _mad_noise_std(p):
    # compiled: the filters, the MLE and the ideal-gas fallback call this per cycle, and two
    # np.median calls cost 0.13 ms at 1300 samples; same operations in the same order as
    # 1.4826 * median(|d2 - median(d2)|) / sqrt(6) in numpy (tests compare the two), the
    # medians by quickselect (9.1 us per call at 1200 samples, 10.2 with numba's np.median)
    finite = finite_values(p)
    n = finite.size
    if n < 5:
        return math.nan
    d2 = np.empty(n - 2)
    for i in range(n - 2):
        d2[i] = finite[i + 2] - 2.0 * finite[i + 1] + finite[i]
    centre = _median(d2)
    for i in range(n - 2):
        d2[i] = abs(d2[i] - centre)
    return 1.4826 * _median(d2) / math.sqrt(6.0)


@njit(cache=True)
def _select(x, k):
    """The k-th smallest entry of ``x`` (reordered in place): quickselect, median-of-three pivot."""
    lo, hi = 0, x.size - 1
    while hi > lo:
        mid = (lo + hi) // 2
        a, b, c = x[lo], x[mid], x[hi]
        pivot = max(min(a, b), min(max(a, b), c))
        i, j = lo, hi
        while i <= j:
            while x[i] < pivot:
                i += 1
            while x[j] > pivot:
                j -= 1
            if i <= j:
                x[i], x[j] = x[j], x[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            return x[k]
    return x[k]


@njit(cache=True)
def _median(x):
    """``np.median`` of a finite array (reordered in place): the middle entry, or the mean of
    the two middle ones."""
    n = x.size
    upper = _select(x, n // 2)
    if n % 2:
        return upper
    lower = x[0]
    for i in range(n // 2):  # the largest of the lower half, which the selection left below
        lower = max(lower, x[i])
    return (lower + upper) / 2


@njit(cache=True)
def finite_values(x):
    """The finite entries of the 1-d array ``x`` [any unit], in order (a new array; compiled,
    for the kernels that drop NaN and inf samples)."""
    out = np.empty(x.size)
    n = 0
    for v in x:
        if math.isfinite(v):
            out[n] = v
            n += 1
    return out[:n]


def quantisation_step(pressure) -> float:
    """Smallest step between distinct values of a pressure trace [Pa] (0 if fewer than two).

    Data written with a fixed number of decimals (0.01 bar in a CSV, an ADC's counts) take only
    multiples of this step.

    Parameters
    ----------
    pressure : array [Pa]; non-finite samples are dropped
    """
    p = np.ravel(np.asarray(pressure, dtype=float))
    u = np.unique(p[np.isfinite(p)])
    if u.size < 2:
        return 0.0
    return float(np.min(np.diff(u)))


def noise_floor(pressure, sensor_floor: float = SENSOR_NOISE_FLOOR) -> float:
    r"""Lowest noise level [Pa] the data support: :math:`\max(q/\sqrt{12},\ \sigma_{sensor})`.

    Parameters
    ----------
    pressure : array [Pa], the fitted samples (their digits give the quantisation step :math:`q`,
        :func:`quantisation_step`)
    sensor_floor : float [Pa], >= 0, the sensor chain's floor (default :data:`SENSOR_NOISE_FLOOR`)

    Returns
    -------
    float [Pa]
    """
    return max(quantisation_step(pressure) / math.sqrt(12.0), float(sensor_floor))
