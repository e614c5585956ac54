"""The estimator suite on the full virtual engine (truth = the engine's trapped mass)."""

import dataclasses
import math

import numpy as np
import pytest

from enclosed_mass import engine as E
from enclosed_mass.estimators import METHODS, estimate
from enclosed_mass.estimators.noise import noise_std
from enclosed_mass.results import write_estimates

IGN = math.radians(-20)


@pytest.fixture(scope="module")
def plant(paper_engine):
    spec = paper_engine.replace(combustion=dataclasses.replace(paper_engine.combustion, ignition=IGN))
    trace, summary = E.solve_operating_point(spec, 3000.0, 6e5, ignition=IGN, resolution=math.radians(0.2))
    return spec, trace, summary


def _noisy(trace, sigma, n, seed=0):
    rng = np.random.default_rng(seed)
    return trace.pressure[None, :] + sigma * rng.standard_normal((n, trace.theta.size))


@pytest.mark.parametrize("method,opts,honest_se", [
    ("mle", dict(unknowns="offset"), True),
    ("mle", dict(window="closed", unknowns="closed-all"), True),
    ("ekf", dict(), True),
    ("ukf", dict(offset_std=None), True),
    ("ideal-gas-ivc", dict(offset_std=0.0), True),  # the synthetic trace is pegged exactly
])
def test_estimators_recover_the_engine_mass(plant, method, opts, honest_se):
    """Every estimate within 6 % of the truth; where the standard error is honest, each
    estimate also lies within 4 of its standard errors (prior 15 K on ~340 K)."""
    spec, trace, s = plant
    p = _noisy(trace, 0.02e5, 4)
    res = estimate((trace.theta, p), spec, 3000.0, method=method, gas="constant",
                   residual_fraction=s.residual_fraction, **opts) if method != "ideal-gas-ivc" else \
        estimate((trace.theta, p), spec, 3000.0, method=method, residual_fraction=s.residual_fraction, **opts)
    assert np.all(res.ok), res.status_counts()
    err = res.masses - s.trapped_mass
    se = res.standard_errors
    assert np.all(se > 0) and np.all(se / s.trapped_mass < 0.06)
    assert np.all(np.abs(err) / s.trapped_mass < 0.06), err / s.trapped_mass
    if honest_se:
        assert np.all(np.abs(err) < 4 * se), (err / se)


def test_mle_standard_error_is_honest_without_prior(plant):
    spec, trace, s = plant
    p = _noisy(trace, 0.05e5, 3)
    res = estimate((trace.theta, p), spec, 3000.0, method="mle", unknowns="offset+heat", gas="constant",
                   prior_temperature_std=None, residual_fraction=s.residual_fraction)
    # compression only with unknown offset and heat transfer: the trace says almost nothing
    rel = res.standard_errors[res.ok] / s.trapped_mass
    assert np.all(rel > 0.2)


def test_bad_cycle_does_not_lose_the_others(plant):
    spec, trace, s = plant
    p = _noisy(trace, 0.02e5, 3)
    # a NaN right after IVC lies in every estimator's window
    i = np.searchsorted(trace.theta, spec.valves.intake.closes) + 2
    p[1, i] = np.nan
    for method in ("mle", "ekf", "ukf", "ideal-gas-ivc", "hgo"):
        kw = dict(gas="constant") if method in ("mle", "ekf", "ukf") else {}
        res = estimate((trace.theta, p), spec, 3000.0, method=method, **kw)
        alone = estimate((trace.theta, p[[0, 2]]), spec, 3000.0, method=method, **kw)
        assert res.statuses[1] == "bad_input"
        assert math.isnan(res.masses[1])
        # the other cycles get exactly what they get without the bad one
        assert list(res.statuses[[0, 2]]) == list(alone.statuses)
        np.testing.assert_array_equal(res.masses[[0, 2]], alone.masses)


def test_unknown_method_and_uncovered_window(plant):
    spec, trace, _ = plant
    with pytest.raises(ValueError, match="unknown method"):
        estimate((trace.theta, trace.pressure), spec, 3000.0, method="oracle")
    short = trace.theta < math.radians(-60)
    with pytest.raises(ValueError, match="window not covered"):
        estimate((trace.theta[short], trace.pressure[short]), spec, 3000.0, method="mle")
    assert set(METHODS) == {"hgo", "ideal-gas-ivc", "ekf", "ukf", "mle"}


def test_noise_std_recovers_white_noise():
    rng = np.random.default_rng(3)
    th = np.linspace(0, 3, 4000)
    p = 1e5 * (1 + np.sin(th)) + 500.0 * rng.standard_normal(th.size)
    assert noise_std(p) == pytest.approx(500.0, rel=0.05)
    assert math.isnan(noise_std([1.0, 2.0]))


def test_result_csv(plant, tmp_path):
    spec, trace, s = plant
    res = estimate((trace.theta, _noisy(trace, 0.02e5, 2)), spec, 3000.0, method="ideal-gas-ivc")
    path = write_estimates(tmp_path / "r.csv", res, [7, 8])
    lines = path.read_text().splitlines()
    assert lines[0] == "cycle,mass_mg,standard_error_mg,temperature_ivc_K,settled_deg,status,method"
    assert lines[1].startswith("7,") and lines[1].endswith(",ok,ideal-gas-ivc")


def test_mle_mass_prior_pulls_and_shrinks(plant):
    spec, trace, s = plant
    p = _noisy(trace, 0.05e5, 2)
    kw = dict(method="mle", unknowns="offset+heat", gas="constant", prior_temperature_std=None)
    free = estimate((trace.theta, p), spec, 3000.0, **kw)
    tight = estimate((trace.theta, p), spec, 3000.0, prior_mass=s.trapped_mass, prior_mass_std=0.01 * s.trapped_mass,
                     **kw)
    assert np.all(tight.standard_errors < 0.0101 * s.trapped_mass)
    # without any prior the compression trace barely identifies the mass (or the fit fails)
    assert np.all(tight.standard_errors[free.ok] < free.standard_errors[free.ok])
    assert np.all(np.abs(tight.masses / s.trapped_mass - 1) < 0.04)
    with pytest.raises(ValueError, match="prior_mass"):
        estimate((trace.theta, p), spec, 3000.0, method="mle", prior_mass=1e-4)



def test_ukf_unbiased_under_the_offset_prior(paper_engine):
    """Study base condition, 0.3 bar offset prior: early in the window ln(m T) is uncertain
    by tens of per cent, where one unscented update of the exponential measurement biased
    the mass by about -3 % (coverage ~0.75); the iterated posterior-linearisation update
    is unbiased, covers and is about as accurate as the (iterated) EKF."""
    from enclosed_mass.studies.accuracy import Condition, _estimator_spec, _measure, _truth

    cond = Condition("base", "base")
    _, trace, summ = _truth(paper_engine, cond)
    spec = _estimator_spec(paper_engine)
    rng = np.random.default_rng(0)
    n = 40
    p = np.array([_measure(trace.theta, trace.pressure, cond, rng) for _ in range(n)])
    t_prior = summ.temperature_ivc + 15.0 * rng.standard_normal(n)
    out = {}
    for method in ("ukf", "ekf"):
        cs = [estimate((trace.theta, p[i][None]), spec, 3000.0, method=method, prior_temperature=t_prior[i],
                       gas="variable")[0] for i in range(n)]
        assert all(c.status == "ok" for c in cs)
        out[method] = (np.array([c.mass for c in cs]) / summ.trapped_mass - 1,
                       np.array([c.standard_error for c in cs]) / summ.trapped_mass)
    err, se = out["ukf"]
    assert abs(np.mean(err)) < 0.01, np.mean(err)
    assert np.max(np.abs(err)) < 0.1, err
    assert np.mean(np.abs(err) <= 1.96 * se) >= 0.85
    assert np.sqrt(np.mean(err**2)) < 1.2 * np.sqrt(np.mean(out["ekf"][0] ** 2))
