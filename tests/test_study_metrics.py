"""The studies' one set of error figures (studies.metrics.error_figures)."""

import math

import numpy as np
import pytest

from enclosed_mass.studies.metrics import error_figures


def test_figures_of_known_errors():
    truth = 2e-4  # [kg]
    mass = truth * np.array([1.01, 0.97, 1.20, 1.00])
    se = truth * np.array([0.01, 0.01, 0.01, np.nan])
    f = error_figures(mass, se, truth)
    e = np.array([0.01, -0.03, 0.20, 0.0])
    assert f.n == 4
    assert f.bias == pytest.approx(e.mean())
    assert f.rms == pytest.approx(math.sqrt(np.mean(e**2)))
    assert f.std == pytest.approx(np.std(e, ddof=1))
    assert f.coverage == pytest.approx(1 / 3)  # only the first of the three with a standard error
    assert f.rms_z == pytest.approx(math.sqrt((1 + 9 + 400) / 3))
    assert f.confident_wrong == 1  # 20 % and 20 standard errors off
    assert f.wrong_without_se == 0
    assert f.confident_wrong_expected == pytest.approx(3 * math.erfc(10 / math.sqrt(2)))
    np.testing.assert_allclose(f.errors, e, atol=1e-12)
    np.testing.assert_allclose(f.standard_errors[:3], 0.01)


def test_per_cycle_truth_and_a_wrong_number_without_standard_error():
    truth = np.array([1e-4, 2e-4])
    f = error_figures(truth * [1.0, 1.5], [np.inf, np.inf], truth)
    assert f.bias == pytest.approx(0.25)
    assert math.isnan(f.coverage) and math.isnan(f.rms_z)
    assert (f.confident_wrong, f.wrong_without_se) == (0, 1)


def test_coverage_in_mass_and_relative_agree_and_no_cycle_gives_nan():
    rng = np.random.default_rng(1)
    truth = 3e-4
    se = truth * 0.02 * np.ones(200)
    mass = truth + se * rng.standard_normal(200)
    a = error_figures(mass, se, truth)
    b = error_figures(mass, se, truth, coverage_in_mass=True)
    assert a.coverage == pytest.approx(b.coverage, abs=0.01)
    assert 0.88 < a.coverage < 0.99
    empty = error_figures([], [], truth)
    assert empty.n == 0 and math.isnan(empty.bias) and math.isnan(empty.rms) and math.isnan(empty.std)
