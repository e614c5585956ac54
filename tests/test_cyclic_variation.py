"""Cycle-to-cycle variation of trapped mass (enclosed_mass.cyclic_variation)."""

import numpy as np
import pytest

from enclosed_mass.cyclic_variation import mass_variation


def test_noise_is_removed_and_the_error_covers():
    """400 files of 100 cycles, a true CoV of 2 % and each estimate's own noise of 3 %: the
    estimated CoV is within 0.1 points of the files' true CoV on average (the square root of an
    unbiased variance is a little low) and its standard error is right (RMS z 0.8-1.2); the raw
    CoV of the estimates is 3.6 %."""
    rng = np.random.default_rng(1)
    z, covs, truths = [], [], []
    for _ in range(400):
        truth = 1e-4 * (1 + 0.02 * rng.standard_normal(100))
        est = truth + 3e-6 * rng.standard_normal(100)
        v = mass_variation(est, np.full(100, 3e-6))
        covs.append(v.cov)
        truths.append(np.std(truth, ddof=1) / np.mean(truth))
        z.append((v.cov - truths[-1]) / v.cov_standard_error)
    assert abs(np.mean(covs) - np.mean(truths)) < 1e-3
    assert 0.8 <= np.sqrt(np.mean(np.square(z))) <= 1.2
    assert v.cov_observed == pytest.approx(0.036, abs=0.006)


def test_constant_mass_with_noise_has_no_variation():
    rng = np.random.default_rng(2)
    est = 1e-4 + 1e-6 * rng.standard_normal(200)
    v = mass_variation(est, np.full(200, 1e-6))
    assert v.cov < 3 * v.cov_standard_error and v.cov_standard_error < 0.005


def test_too_few_cycles_and_bad_input():
    assert np.isnan(mass_variation([1e-4, 1.1e-4]).cov)
    assert mass_variation([1e-4, np.nan, 1.1e-4, 1.2e-4]).cycles == 3
    with pytest.raises(ValueError, match="cycle standard errors"):
        mass_variation([1.0, 2.0, 3.0], [0.1, 0.1])
