"""Error figures of a Monte Carlo study: bias, RMS error, RMS z, coverage, confident wrong numbers.

One function, :func:`error_figures`, for the accuracy study and the mismatch bench: each study
picks the cycles it counts (the accuracy study every cycle with a number, the mismatch bench the
cycles of status ok) and reads the figures it reports.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

@dataclass(frozen=True)
class ErrorFigures:
    """Figures of one method on one condition (relative to the true mass unless said otherwise).

    Attributes
    ----------
    n : int
        Cycles counted.
    bias : float [-]
        Mean relative error (NaN without a cycle).
    std : float [-]
        Sample standard deviation of the relative error (NaN below two cycles).
    rms : float [-]
        RMS relative error (NaN without a cycle).
    coverage : float [-]
        Fraction of the cycles with a finite standard error whose truth lies within
        1.96 standard errors (NaN without one).
    rms_z : float [-]
        RMS of error / standard error over the same cycles (1 for an honest Gaussian error bar).
    confident_wrong : int
        Cycles with a finite standard error, error above :data:`WRONG` and above
        :data:`WRONG_SIGMAS` standard errors.
    confident_wrong_expected : float
        What an honest Gaussian error bar of the same standard errors would give.
    wrong_without_se : int
        Cycles without a finite standard error and error above :data:`WRONG`.
    errors : array [-]
        Relative errors, in cycle order.
    standard_errors : array [-]
        Relative standard errors, in cycle order.
    """

    n: int
    bias: float
    std: float
    rms: float
    coverage: float
    rms_z: float
    confident_wrong: int
    confident_wrong_expected: float
    wrong_without_se: int
    errors: np.ndarray
    standard_errors: np.ndarray


WRONG = 0.10
"""A confident wrong number: relative error above 10 % [-] ..."""

WRONG_SIGMAS = 3.0
"""... and above 3 standard errors [-]."""

COVERAGE_Z = 1.96
"""Half width of the 95 % interval in standard errors [-]."""


def error_figures(mass, standard_error, truth, *, coverage_in_mass: bool = False) -> ErrorFigures:
    """Error figures of the counted cycles of one method on one condition.

    Parameters
    ----------
    mass : array [kg]
        Estimated mass of each counted cycle.
    standard_error : array [kg]
        Its standard error (NaN or inf: none).
    truth : float or array [kg]
        The true mass, one for all cycles or one per cycle.
    coverage_in_mass : bool
        Test the 95 % interval as ``|mass - truth| <= 1.96 standard_error`` in kg (the accuracy
        study's convention) instead of on the relative error and standard error.

    Returns
    -------
    ErrorFigures
    """
    m = np.asarray(mass, dtype=float)
    se = np.asarray(standard_error, dtype=float)
    t = np.broadcast_to(np.asarray(truth, dtype=float), m.shape)
    e = (m - t) / t
    s = se / t
    n = int(e.size)
    has = np.isfinite(s)
    if coverage_in_mass:
        inside = np.abs(m[has] - t[has]) <= COVERAGE_Z * se[has]
    else:
        inside = np.abs(e[has]) <= COVERAGE_Z * s[has]
    wrong = (np.abs(e) > WRONG) & (~has | (np.abs(e) > WRONG_SIGMAS * np.where(has, s, 0.0)))
    # an honest Gaussian error bar: P(|z| > max(3, 10 % / SE)) summed over the cycles
    expected = sum(math.erfc(max(WRONG_SIGMAS, WRONG / x) / math.sqrt(2.0)) for x in s[has] if x > 0)
    return ErrorFigures(
        n=n,
        bias=float(np.mean(e)) if n else math.nan,
        std=float(np.std(e, ddof=1)) if n > 1 else math.nan,
        rms=float(np.sqrt(np.mean(e**2))) if n else math.nan,
        coverage=float(np.mean(inside)) if has.any() else math.nan,
        rms_z=float(np.sqrt(np.mean((e[has] / s[has]) ** 2))) if has.any() else math.nan,
        confident_wrong=int(np.sum(wrong & has)),
        confident_wrong_expected=float(expected),
        wrong_without_se=int(np.sum(wrong & ~has)),
        errors=e,
        standard_errors=s,
    )
