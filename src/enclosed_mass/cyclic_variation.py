r"""Cycle-to-cycle variation of the trapped mass, with the estimates' own noise removed.

The masses of :math:`n` cycles scatter by the true cycle-to-cycle variation :math:`\tau` and by
each estimate's error that is independent between cycles (its ``cycle_standard_error``
:math:`s_i`: the pressure noise, and the switch to another estimate for that cycle); what is
common to the cycles of a file (prior, engine description) moves every cycle alike and does not
enter. With :math:`m_i \sim N(\mu, \tau^2 + s_i^2)` (the random-effects model of a
meta-analysis) :math:`\tau^2` and :math:`\mu` are taken at their maximum likelihood, so that
cycles with a large own error count little:

.. math::

    \max_{\mu, \tau^2 \ge 0} -\tfrac12 \sum_i \left[\ln(\tau^2 + s_i^2)
        + \frac{(m_i - \mu)^2}{\tau^2 + s_i^2}\right],
    \qquad \widehat{\mathrm{CoV}} = \hat\tau / \hat\mu

and the standard error from the Fisher information of :math:`\tau^2`,
:math:`I = \tfrac12 \sum_i (\tau^2 + s_i^2)^{-2}`, as :math:`\sigma_\tau = I^{-1/2} / (2\tau)`
(:math:`I^{-1/4}` when :math:`\tau` is at 0).

References
----------
R. DerSimonian and N. Laird, "Meta-analysis in clinical trials", Controlled Clinical Trials 7
(1986) 177-188 (the random-effects model of heteroscedastic estimates).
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
    observed = float(m.std(ddof=1) / m.mean())
    s2 = s**2

    s2 = np.maximum(s2, 1e-12 * float(np.mean(m)) ** 2)  # an exact estimate: a tiny floor, no division by 0

    def profile(tau2):  # -log likelihood at the best mean for this tau^2, and that mean
        w = 1.0 / (tau2 + s2)
        mu = float(np.sum(w * m) / np.sum(w))
        return 0.5 * float(np.sum(np.log(tau2 + s2) + w * (m - mu) ** 2)), mu

    from scipy.optimize import minimize_scalar

    top = float(m.var(ddof=1)) * 4.0 + float(s2.max())
    scale = top if top > 0 else 1.0
    res = minimize_scalar(lambda x: profile(x * scale)[0], bounds=(0.0, 1.0), method="bounded",
                          options={"xatol": 1e-10})
    tau2 = float(res.x) * scale
    if profile(0.0)[0] <= profile(tau2)[0]:
        tau2 = 0.0
    mean = profile(tau2)[1]
    info = 0.5 * float(np.sum(1.0 / (tau2 + s2) ** 2)) if np.all(tau2 + s2 > 0) else math.inf
    tau = math.sqrt(tau2)
    se_tau2 = 1.0 / math.sqrt(info) if info > 0 else math.inf
    se = se_tau2 / (2.0 * tau) if tau > 0 and se_tau2 < tau2 else math.sqrt(se_tau2)
    return MassVariation(mean, tau / mean, se / mean, observed, n)
