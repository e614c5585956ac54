r"""Cycle-to-cycle variation of the trapped mass, with the estimates' own noise removed.

The masses of :math:`n` cycles scatter by the true cycle-to-cycle variation and by each
estimate's error that is independent between cycles (its ``cycle_standard_error``
:math:`s_i`, the pressure noise); what is common to the cycles of a file (prior, engine
description) moves every cycle alike and does not enter. With :math:`\bar m` the mean and
:math:`v` the sample variance,

.. math::

    \widehat{\mathrm{CoV}} = \frac{\sqrt{\max\left(0,\; v - \overline{s^2}\right)}}{\bar m},
    \qquad
    \sigma_{\mathrm{CoV}} \approx \frac{\sigma_v}{2\,\bar m\,\sqrt{\max(v - \overline{s^2}, \epsilon)}},
    \quad \sigma_v = v\sqrt{2/(n-1)}

(the variance of a Gaussian sample variance; the delta method for the square root).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["MassVariation", "mass_variation"]


@dataclass(frozen=True)
class MassVariation:
    """Cycle-to-cycle variation of trapped mass.

    Attributes
    ----------
    mean : float [kg]
    cov : float [-], the true cycle-to-cycle coefficient of variation (noise removed)
    cov_standard_error : float [-]
    cov_observed : float [-], of the estimates as they are (noise included)
    cycles : int [-], cycles used
    """

    mean: float
    cov: float
    cov_standard_error: float
    cov_observed: float
    cycles: int


def mass_variation(masses, cycle_standard_errors=None) -> MassVariation:
    """Cycle-to-cycle CoV of the trapped mass with its standard error.

    Parameters
    ----------
    masses : array (n,) [kg], per-cycle estimates (non-finite ones are left out)
    cycle_standard_errors : array (n,) [kg], optional, each estimate's error independent
        between cycles (NaN or None: taken as 0, the observed CoV)

    Returns
    -------
    MassVariation; NaN figures for fewer than 3 finite cycles

    Raises
    ------
    ValueError
        For arrays of different lengths.
    """
    m = np.asarray(masses, dtype=float).ravel()
    s = np.zeros_like(m) if cycle_standard_errors is None else np.asarray(cycle_standard_errors, dtype=float).ravel()
    if s.shape != m.shape:
        raise ValueError(f"{m.size} masses but {s.size} cycle standard errors")
    keep = np.isfinite(m)
    m, s = m[keep], np.where(np.isfinite(s[keep]), s[keep], 0.0)
    n = m.size
    if n < 3:
        return MassVariation(float(np.mean(m)) if n else math.nan, math.nan, math.nan, math.nan, n)
    mean = float(m.mean())
    v = float(m.var(ddof=1))
    true_var = v - float(np.mean(s**2))
    sv = v * math.sqrt(2.0 / (n - 1))
    # below the noise the CoV is 0 and its error the square root of the variance's error
    se = sv / (2.0 * math.sqrt(true_var)) if true_var > sv else math.sqrt(sv)
    return MassVariation(mean, math.sqrt(max(true_var, 0.0)) / mean, se / mean, math.sqrt(v) / mean, n)
