"""The joint linearised posterior of a fit and the declared description (estimators.posterior)."""

import math

import numpy as np
import pytest

from enclosed_mass.estimators.noise import noise_floor, quantisation_step
from enclosed_mass.estimators.posterior import joint_posterior, window_spread
from enclosed_mass.estimators.settings import DEFAULT_SETTINGS


def _linear_problem(rng, n=200, sigma=1.0):
    """y = J b + D q + noise, b = (mass, temperature) with a prior on the second, q ~ N(0, 1)."""
    x = np.linspace(0.0, 1.0, n)
    j = np.column_stack([1.0 + x, x**2])
    d = np.vstack([np.sin(3 * x), x**3])  # two declared quantities' one-sigma changes
    b_true, q_true = np.array([2.0, -1.0]), rng.standard_normal(2)
    y = j @ b_true + d.T @ q_true + sigma * rng.standard_normal(n)
    prior = np.array([0.0, 1.0 / 0.5**2])  # the temperature-like unknown has a prior N(-1, 0.5)
    return x, j, d, y, prior, np.array([0.0, -1.0])


def test_the_step_from_the_fixed_fit_reaches_the_joint_least_squares_optimum():
    """Linear model: the fixed-description fit (q = 0) plus the step equals the full joint
    least-squares solution with every prior, and the covariance is its inverse information."""
    rng = np.random.default_rng(3)
    x, j, d, y, prior, mean = _linear_problem(rng)
    # the fixed fit: q held at 0, the prior on b included
    a_fix = j.T @ j + np.diag(prior)
    b_fix = np.linalg.solve(a_fix, j.T @ y + prior * mean)
    r = y - j @ b_fix
    post = joint_posterior(j, d, np.ones(x.size), 1.0, prior, residuals=r, full_jacobian=j, full_columns=d,
                           sigma_fit=1.0)
    # the joint solution by hand
    a = np.column_stack([j, d.T])
    info = a.T @ a + np.diag(np.concatenate([prior, [1.0, 1.0]]))
    sol = np.linalg.solve(info, a.T @ y + np.concatenate([prior * mean, [0.0, 0.0]]))
    np.testing.assert_allclose(b_fix + post.step[:2], sol[:2], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(post.step[2:], sol[2:], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(post.covariance, np.linalg.inv(info), rtol=1e-8, atol=1e-14)


def test_the_mass_variance_is_never_above_what_the_priors_alone_give():
    """With noise so large the data say nothing, the posterior of a prior-held unknown is its
    prior; the cycle part (noise alone) vanishes relative to it."""
    rng = np.random.default_rng(4)
    x, j, d, _, prior, _ = _linear_problem(rng)
    prior = np.array([1.0 / 0.3**2, 1.0 / 0.5**2])
    post = joint_posterior(j, d, np.ones(x.size), 1e6, prior)
    assert post.mass_variance == pytest.approx(0.3**2, rel=1e-6)
    assert post.cycle_variance < 1e-6 * post.mass_variance
    sharp = joint_posterior(j, d, np.ones(x.size), 1e-3, prior)
    assert sharp.mass_variance < post.mass_variance


def test_the_cycle_part_scales_with_the_white_noise():
    rng = np.random.default_rng(5)
    x, j, d, _, prior, _ = _linear_problem(rng)
    a = joint_posterior(j, d, np.ones(x.size), 2.0, prior, noise_sigma=2.0)
    b = joint_posterior(j, d, np.ones(x.size), 2.0, prior, noise_sigma=1.0)
    assert b.cycle_variance == pytest.approx(a.cycle_variance / 4, rel=1e-12)
    assert a.cycle_variance <= a.mass_variance


def test_quantities_not_counted_are_left_out():
    rng = np.random.default_rng(6)
    x, j, d, _, prior, _ = _linear_problem(rng)
    d3 = np.vstack([d, np.full(x.size, np.nan), np.zeros(x.size)])
    post = joint_posterior(j, d3, np.ones(x.size), 1.0, prior)
    assert post.quantities == (0, 1) and post.covariance.shape == (4, 4)


def test_window_spread_is_the_move_beyond_the_noise():
    """The same linear model on a sub-window: without model error the sub-window's estimate
    differs by noise alone and the spread is mostly 0 (RMS of the excess small); a model error
    that grows along the window moves it and the spread sees it."""
    rng = np.random.default_rng(7)
    spreads, errs = [], []
    for _ in range(200):
        x, j, d, y, prior, mean = _linear_problem(rng)
        for bias in (0.0, 3.0):
            yb = y + bias * x**4  # an error the model does not have, largest at the window's end
            a_fix = j.T @ j + np.diag(prior)
            b_fix = np.linalg.solve(a_fix, j.T @ yb + prior * mean)
            r = yb - j @ b_fix
            kw = dict(residuals=r, full_jacobian=j, full_columns=d, sigma_fit=1.0)
            full = joint_posterior(j, d, np.ones(x.size), 1.0, prior, **kw)
            keep = x <= 2 / 3
            sub = joint_posterior(j, d, np.ones(x.size), 1.0, prior, keep=keep, full_keep=keep, **kw)
            (spreads if bias == 0 else errs).append(window_spread(full, sub))
    assert np.mean(np.array(spreads) > 0) < 0.5
    assert np.median(errs) > 3 * np.median(spreads)


def test_bad_input_is_refused():
    j = np.ones((10, 2))
    with pytest.raises(ValueError, match="weights"):
        joint_posterior(j, np.zeros((1, 10)), np.ones(9), 1.0, np.zeros(2))
    with pytest.raises(ValueError, match="sigma_weight"):
        joint_posterior(j, np.zeros((1, 10)), np.ones(10), 0.0, np.zeros(2))
    with pytest.raises(ValueError, match="sigma_weight"):
        joint_posterior(j, np.zeros((1, 10)), np.ones(10), math.nan, np.zeros(2))


def test_noise_floor_from_the_digits_and_the_sensor():
    p = np.round(np.linspace(1e5, 2e5, 1000) / 5000.0) * 5000.0  # 0.05 bar digits
    assert quantisation_step(p) == pytest.approx(5000.0)
    assert noise_floor(p) == pytest.approx(5000.0 / math.sqrt(12.0))  # above the 0.005 bar sensor floor
    fine = np.linspace(1e5, 2e5, 1000)
    assert noise_floor(fine) == DEFAULT_SETTINGS.sensor_noise_floor == 500.0
    assert noise_floor(fine, sensor_floor=0.0) == pytest.approx(quantisation_step(fine) / math.sqrt(12.0))
    assert quantisation_step([1.0]) == 0.0 and quantisation_step([np.nan, 1.0]) == 0.0
