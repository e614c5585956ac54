"""The unscented Kalman filter (estimators.ukf): the checks of tests/test_ekf.py (tests/helpers.py) on its own
estimates, and its iterated measurement update under the wide offset prior."""

import dataclasses
import math

import numpy as np
import pytest

pytest.importorskip("cantera")

from helpers import (N_CYCLES, N_MISMATCH, NOT_OK, PLANT_CONDITIONS, SEED,  # noqa: E402
                     check_drawn_honesty, check_mismatch_coverage, check_plant_coverage, condition,
                     drawn_condition_name, plant_errors)

from enclosed_mass.estimators import estimate  # noqa: E402
from enclosed_mass.estimators.ekf import CLOSED_WINDOW_REFUSAL  # noqa: E402
from enclosed_mass.studies import mismatch as mm  # noqa: E402

DRAWN = drawn_condition_name()


@pytest.mark.parametrize("name", PLANT_CONDITIONS)
def test_coverage_on_the_independent_plant(name):
    err, se, _ = plant_errors("ukf", name)
    check_plant_coverage(err, se, N_CYCLES)


@pytest.mark.slow
def test_error_bar_is_honest_on_the_drawn_description_and_the_check_catches_a_halved_one():
    err, se, _ = plant_errors("ukf", DRAWN)
    check_drawn_honesty(err, se, N_CYCLES)
    with pytest.raises(AssertionError):
        check_drawn_honesty(err, 0.5 * se, N_CYCLES)


@pytest.mark.parametrize("name", ["Butterworth 5 kHz", "T prior +15 K"])
def test_error_bar_covers_the_mismatch_and_fails_when_halved(name):
    err, se, _ = plant_errors("ukf", name, n=N_MISMATCH)
    check_mismatch_coverage(err, se, N_MISMATCH)
    # fixed conditions over-cover by construction (test_ekf's twin says why); 3x too small fails
    with pytest.raises(AssertionError):
        check_mismatch_coverage(err, 0.3 * se, N_MISMATCH)


def test_unfiltered_update_matches_ekf_and_covers_without_the_smoother():
    """The filter alone (smooth=False: the UKF's own state and covariance at the window end,
    then the error budget) still covers on the plant; its iterated posterior-linearisation
    update keeps it unbiased under the 0.3 bar offset prior (one unscented update of the
    exponential measurement once biased the mass by about -3 %)."""
    err, se, _ = plant_errors("ukf", PLANT_CONDITIONS[0], n=40, smooth=False)
    check_plant_coverage(err, se, 40)


def test_a_runaway_never_ends_ok():
    cond = condition("nominal, gas matched")
    tr = mm.condition_traces(cond, 4, SEED)
    spec = tr["spec"].replace(geometry=dataclasses.replace(tr["spec"].geometry, compression_ratio=14.0))
    res = estimate((tr["theta"], tr["pressure"]), spec, cond.speed_rpm, method="ukf", prior_temperature=330.0)
    assert all(c.status in NOT_OK or c.message.startswith("prior-only: ") for c in res), res.status_counts()
    assert all(c.message for c in res)


@pytest.mark.parametrize("window", ["closed", (math.radians(-135.0), math.radians(10.0))])
def test_a_window_past_ignition_is_refused(window):
    cond = condition("nominal, gas matched")
    tr = mm.condition_traces(cond, 1, SEED)
    with pytest.raises(ValueError, match="--method mle") as info:
        estimate((tr["theta"], tr["pressure"]), tr["spec"], cond.speed_rpm, method="ukf", window=window)
    assert CLOSED_WINDOW_REFUSAL in str(info.value)


def test_ukf_unbiased_under_the_offset_prior(paper_engine):
    """Study base condition (the accuracy study's matched plant, variable gas), 0.3 bar
    offset prior: unbiased, covers, no outlier beyond 3.5 of its standard errors (the
    heat-transfer state widens the spread: a 10 % cap on |error| no longer fits) and about
    as accurate as the EKF."""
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
        assert all(c.status == "ok" for c in cs), [c.message for c in cs if not c.ok]
        out[method] = (np.array([c.mass for c in cs]) / summ.trapped_mass - 1,
                       np.array([c.standard_error for c in cs]) / summ.trapped_mass)
    err, se = out["ukf"]
    assert abs(np.mean(err)) < 0.01, np.mean(err)
    assert np.max(np.abs(err / se)) < 3.5, err / se
    assert np.mean(np.abs(err) <= 1.96 * se) >= 0.85
    assert np.sqrt(np.mean(err**2)) < 1.2 * np.sqrt(np.mean(out["ekf"][0] ** 2))
