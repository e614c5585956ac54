r"""Pressure-noise level from the data itself: the one home of the package's noise estimators.

Two estimators, for two questions:

- :func:`noise_std`, the white-noise level. For a signal that is smooth on the sampling scale,
  the second difference :math:`\Delta^2 p_i = p_{i+1} - 2p_i + p_{i-1}` of white noise of
  variance :math:`\sigma^2` has variance :math:`6\sigma^2`. A median-based spread (MAD) keeps
  the combustion's curvature and single spikes from inflating the estimate:

  .. math:: \hat\sigma = \frac{1.4826\, \mathrm{MAD}(\Delta^2 p)}{\sqrt 6}

- :func:`assess_noise`, the level and correlation of noise that may not be white. It is taken
  from a high-pass of the data (the residual of a local cubic), not from second differences
  alone: low-pass filtered or interpolated data have small second differences but correlated
  samples. The lag-1 autocorrelation of the second differences,
  :math:`\rho_1(\Delta^2 e) = -\tfrac{2}{3}` for white noise, and the correlation time of the
  high-pass flag data that are not white (a 5-point moving average gives about -0.45 and 2.5
  samples). The integrated autocorrelation time :math:`\tau = 1 + 2\sum_{k\ge1}\rho_k`
  (:func:`correlation_time`) gives the effective number of independent samples
  :math:`N_{eff} = N/\tau`.

The level a likelihood weights the data with is never below the noise floor
(:func:`noise_floor`): the file's digits (quantisation :math:`q/\sqrt{12}`) and what a pressure
sensor chain resolves (:attr:`.settings.NumericalSettings.sensor_noise_floor`). A noise-free
simulation or a mean cycle whose noise is averaged away would otherwise be weighted as if the
model had to follow it to the rounding of the last digit.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .._ufunc import kernel_array
from .settings import DEFAULT_SETTINGS, NumericalSettings

__all__ = ["noise_std", "assess_noise", "NoiseAssessment", "correlation_time", "finite_values", "noise_floor",
           "quantisation_step"]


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


def noise_floor(pressure, sensor_floor: float = DEFAULT_SETTINGS.sensor_noise_floor) -> float:
    r"""Lowest noise level [Pa] the data support: :math:`\max(q/\sqrt{12},\ \sigma_{sensor})`.

    Parameters
    ----------
    pressure : array [Pa], the fitted samples (their digits give the quantisation step :math:`q`,
        :func:`quantisation_step`)
    sensor_floor : float [Pa], >= 0, the sensor chain's floor (default
        :attr:`.settings.NumericalSettings.sensor_noise_floor`)

    Returns
    -------
    float [Pa]
    """
    return max(quantisation_step(pressure) / math.sqrt(12.0), float(sensor_floor))


_HIGHPASS_SAMPLES = 21  # local-cubic window of the high-pass


def correlation_time(residuals, max_lag: int | None = None) -> float:
    r"""Integrated autocorrelation time of a residual series [samples].

    .. math:: \tau = 1 + 2\sum_{k=1}^{K}\rho_k,

    summed up to the first lag whose autocorrelation is not positive (Geyer's initial
    positive sequence, simplified), so white noise gives :math:`\tau \approx 1` and a
    slow systematic residual a large :math:`\tau`.

    Parameters
    ----------
    residuals : array (n,) [any unit]
    max_lag : int, optional, default n // 4

    Returns
    -------
    float [-], >= 1 (N_eff = n / tau)
    """
    r = np.ascontiguousarray(residuals, dtype=float)
    return _correlation_time_kernel(r, int(max_lag or max(2, r.size // 4)))


@njit(cache=True)
def _correlation_time_kernel(r, max_lag):
    """:func:`correlation_time` with its ``max_lag`` resolved (compiled)."""
    n = r.size
    if n < 8:
        return 1.0
    # the lags one by one up to the first non-positive one
    x = r - np.mean(r)
    den = np.dot(x, x)
    total = 0.0
    if den > 0:
        for k in range(1, max_lag + 1):
            v = np.dot(x[k:], x[:n - k]) / den
            if v <= 0:
                break
            total += v
    return max(1.0, 1.0 + 2.0 * total)


@dataclass(frozen=True)
class NoiseAssessment:
    """Noise level and correlation of a pressure trace.

    Attributes
    ----------
    sigma : float [Pa], per-sample standard deviation of the high-pass (local-cubic residual)
    difference_lag1 : float [-], lag-1 autocorrelation of the second differences (-2/3 if white)
    correlation_time : float [-], integrated autocorrelation time of the high-pass [samples]
    effective_samples : float [-], n / correlation_time
    filtered : bool, True when the data do not look like white noise on a smooth signal
        (low-pass filtered, interpolated or averaged)
    """

    sigma: float
    difference_lag1: float
    correlation_time: float
    effective_samples: float
    filtered: bool


def _savgol_coeffs(w, order):
    """Smoothing (zeroth-derivative) Savitzky-Golay convolution coefficients of window ``w``
    and polynomial ``order``: ``scipy.signal.savgol_coeffs(w, order)`` in numpy (importing
    scipy.signal costs the command line ~0.5 s)."""
    pos = w // 2 if w % 2 else w // 2 - 0.5
    x = np.arange(-pos, w - pos, dtype=float)[::-1]  # reversed: coefficients for a convolution
    a = x ** np.arange(order + 1, dtype=float)[:, None]
    y = np.zeros(order + 1)
    y[0] = 1.0
    return np.linalg.lstsq(a, y, rcond=np.finfo(float).eps * max(a.shape))[0]


@functools.lru_cache(maxsize=4)
def _local_cubic_operator(w):
    # savgol_filter(., w, 3, mode="interp") as a convolution and two edge projections, built once
    x = np.arange(w, dtype=float)
    vander = np.vander(x, 4)
    hat = vander @ np.linalg.pinv(vander)  # cubic least-squares fit of w samples, evaluated on them
    return (_savgol_coeffs(w, 3), np.ascontiguousarray(hat[: w // 2]), np.ascontiguousarray(hat[w - w // 2:]))


def assess_noise(pressure, settings: NumericalSettings = DEFAULT_SETTINGS) -> NoiseAssessment:
    r"""Noise level and correlation of a uniformly sampled pressure trace.

    The high-pass :math:`e = p - S p` (:math:`S` a 21-sample local cubic,
    Savitzky-Golay) keeps the noise and removes a smooth signal; for white noise
    :math:`\mathrm{Var}(e) = \sigma^2 (1 - h_0)` with :math:`h_0` the filter's central
    weight, so :math:`\hat\sigma = \mathrm{std}(e)/\sqrt{1-h_0}`. A filtered trace keeps
    its correlated noise in :math:`e` (its correlation time shows it), where second
    differences would see almost none of it. The flag uses the lag-1 autocorrelation of
    the second differences, :math:`-2/3` for white noise.

    Parameters
    ----------
    pressure : array (n,) [Pa], n >= 30
    settings : NumericalSettings, its ``filtered_lag1`` and ``filtered_tau`` set the flag

    Returns
    -------
    NoiseAssessment
    """
    p = kernel_array(pressure)
    w = _HIGHPASS_SAMPLES
    coeffs, left, right = _local_cubic_operator(w)
    n, mad, lag1, tau = _noise_kernel(p, coeffs, left, right)
    if n < 30:
        return NoiseAssessment(math.nan, math.nan, math.nan, math.nan, False)
    sigma = 1.4826 * mad / math.sqrt(1.0 - coeffs[w // 2])
    filtered = bool(lag1 > settings.filtered_lag1 or tau > settings.filtered_tau)
    return NoiseAssessment(float(sigma), float(lag1), float(tau), n / tau, filtered)


@njit(cache=True)
def _noise_kernel(pressure, coeffs, left, right):
    """The finite samples' count, the MAD of the high-pass (residual of the local cubic of
    :func:`_local_cubic_operator`, as ``savgol_filter(p, w, 3, mode="interp")``), the
    lag-1 autocorrelation of the second differences and the high-pass correlation time over
    ``coeffs.size`` lags (compiled; :func:`assess_noise`)."""
    p = finite_values(pressure)
    n = p.size
    w = coeffs.size
    if n < 30 or n < w:
        return n, math.nan, math.nan, math.nan
    half = w // 2
    m = n - w + 1
    smooth = np.zeros(m)
    for j in range(w):  # the convolution's valid part, one weight at a time (vectorised over samples)
        c = coeffs[w - 1 - j]
        for i in range(m):
            smooth[i] += c * p[i + j]
    e = np.empty(n)
    for i in range(m):
        e[i + half] = p[i + half] - smooth[i]
    for i in range(half):  # the edges: cubic fits of the first and last w samples
        e[i] = p[i] - np.dot(left[i], p[:w])
        e[n - half + i] = p[n - half + i] - np.dot(right[i], p[n - w:])
    # robust spread: a few spikes or the combustion's onset do not set the level
    mad = _median(np.abs(e - _median(e.copy())))
    # lag-1 autocorrelation of the second differences, without temporaries
    mean = 0.0
    for i in range(1, n - 1):
        mean += p[i + 1] - 2 * p[i] + p[i - 1]
    mean /= n - 2
    den = 0.0
    num = 0.0
    prev = p[2] - 2 * p[1] + p[0] - mean
    den += prev * prev
    for i in range(2, n - 1):
        x = p[i + 1] - 2 * p[i] + p[i - 1] - mean
        den += x * x
        num += x * prev
        prev = x
    lag1 = num / den if den > 0 else 0.0
    return n, mad, lag1, _correlation_time_kernel(e, w)
