"""estimators.noise: the compiled noise_std against the numpy formula it replaces; the high-pass
assessment's pieces (correlation time, median, Savitzky-Golay weights) against their references."""

import math

import numpy as np
import pytest

from enclosed_mass.estimators.noise import _median, _savgol_coeffs, correlation_time, noise_std


def _numpy_noise_std(pressure):
    """The formula in numpy: 1.4826 MAD(second difference) / sqrt(6) over the finite samples."""
    p = np.asarray(pressure, dtype=float)
    p = p[np.isfinite(p)]
    if p.size < 5:
        return float("nan")
    d2 = p[2:] - 2 * p[1:-1] + p[:-2]
    mad = np.median(np.abs(d2 - np.median(d2)))
    return float(1.4826 * mad / np.sqrt(6.0))


def test_noise_std_equals_numpy_formula_bit_for_bit():
    rng = np.random.default_rng(11)
    for k in range(300):
        n = int(rng.integers(5, 2000))  # odd and even lengths: both median branches
        theta = np.linspace(-np.pi, np.pi, n)
        p = 1e5 + rng.uniform(1e5, 5e6) * np.exp(-theta ** 2 / 0.2) + rng.normal(0.0, rng.uniform(1.0, 1e4), n)
        if k % 3 == 0:
            p[rng.integers(0, n, size=3)] = [np.nan, np.inf, -np.inf]
        assert noise_std(p) == _numpy_noise_std(p)


def test_noise_std_recovers_white_noise_level():
    rng = np.random.default_rng(3)
    theta = np.linspace(-np.pi, 0.0, 1300)
    smooth = 1e5 * (1.0 + 20.0 * np.exp(-theta ** 2 / 0.5))
    for sigma in (50.0, 2000.0):
        estimates = [noise_std(smooth + rng.normal(0.0, sigma, theta.size)) for _ in range(40)]
        assert np.mean(estimates) == pytest.approx(sigma, rel=0.05)


def test_noise_std_too_few_finite_samples_is_nan():
    assert math.isnan(noise_std([1.0, 2.0, 3.0, 4.0]))
    assert math.isnan(noise_std([1.0, np.nan, 3.0, np.inf, 5.0, 6.0]))
    assert math.isnan(noise_std([]))


def test_noise_std_accepts_lists_ints_and_strided_views():
    rng = np.random.default_rng(5)
    p = rng.normal(1e5, 30.0, (3, 401))
    assert noise_std(p[:, ::2][1]) == _numpy_noise_std(p[:, ::2][1])
    assert noise_std(p) == _numpy_noise_std(p)  # flattened, as numpy's boolean mask does
    ints = (1000 * np.arange(50) + rng.integers(-20, 20, 50)).tolist()
    assert noise_std(ints) == _numpy_noise_std(ints)
    assert isinstance(noise_std(ints), float)


def test_correlation_time_of_white_noise_and_of_an_ar1_series():
    rng = np.random.default_rng(1)
    assert correlation_time(rng.standard_normal(4000)) < 1.15
    ar = np.zeros(4000)
    e = rng.standard_normal(4000)
    for i in range(1, 4000):
        ar[i] = 0.8 * ar[i - 1] + e[i]
    assert correlation_time(ar, 200) == pytest.approx((1 + 0.8) / (1 - 0.8), rel=0.25)


def test_compiled_median_equals_numpy():
    """The noise kernels' quickselect median is numpy's median (odd, even, ties, sorted)."""
    rng = np.random.default_rng(8)
    for n in (1, 2, 3, 10, 11, 1200, 1201):
        for x in (rng.standard_normal(n), np.round(rng.standard_normal(n), 1), np.sort(rng.standard_normal(n))):
            assert _median(x.copy()) == np.median(x)


def test_savgol_coefficients_equal_scipy():
    """The high-pass's local-polynomial weights (assess_noise) are scipy's Savitzky-Golay ones."""
    from scipy.signal import savgol_coeffs

    for w in range(4, 64):
        for order in (1, 2, 3):
            np.testing.assert_allclose(_savgol_coeffs(w, order), savgol_coeffs(w, order), rtol=0, atol=1e-15)
