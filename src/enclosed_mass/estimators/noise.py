r"""Pressure-noise level from the data itself.

For a signal that is smooth on the sampling scale, the second difference
:math:`\Delta^2 p_i = p_{i+1} - 2p_i + p_{i-1}` of white noise of variance
:math:`\sigma^2` has variance :math:`6\sigma^2`. A median-based spread (MAD) keeps the
combustion's curvature and single spikes from inflating the estimate:

.. math:: \hat\sigma = \frac{1.4826\, \mathrm{MAD}(\Delta^2 p)}{\sqrt 6}
"""

from __future__ import annotations

import numpy as np

__all__ = ["noise_std"]


def noise_std(pressure) -> float:
    """White-noise standard deviation of a sampled pressure trace.

    Parameters
    ----------
    pressure : array (n,) [Pa], uniformly sampled, n >= 5

    Returns
    -------
    float [Pa]; NaN if there are fewer than 5 finite samples
    """
    p = np.asarray(pressure, dtype=float)
    p = p[np.isfinite(p)]
    if p.size < 5:
        return float("nan")
    d2 = p[2:] - 2 * p[1:-1] + p[:-2]
    mad = np.median(np.abs(d2 - np.median(d2)))
    return float(1.4826 * mad / np.sqrt(6.0))
