r"""Pressure-noise level from the data itself.

For a signal that is smooth on the sampling scale, the second difference
:math:`\Delta^2 p_i = p_{i+1} - 2p_i + p_{i-1}` of white noise of variance
:math:`\sigma^2` has variance :math:`6\sigma^2`. A median-based spread (MAD) keeps the
combustion's curvature and single spikes from inflating the estimate:

.. math:: \hat\sigma = \frac{1.4826\, \mathrm{MAD}(\Delta^2 p)}{\sqrt 6}
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .._ufunc import kernel_array

__all__ = ["noise_std"]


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
    # 1.4826 * median(|d2 - median(d2)|) / sqrt(6) in numpy (tests compare the two)
    finite = np.empty(p.size)
    n = 0
    for x in p:
        if math.isfinite(x):
            finite[n] = x
            n += 1
    if n < 5:
        return math.nan
    d2 = np.empty(n - 2)
    for i in range(n - 2):
        d2[i] = finite[i + 2] - 2.0 * finite[i + 1] + finite[i]
    centre = np.median(d2)
    for i in range(n - 2):
        d2[i] = abs(d2[i] - centre)
    return 1.4826 * np.median(d2) / math.sqrt(6.0)
