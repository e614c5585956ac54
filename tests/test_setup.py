"""estimators.setup: a set-up built once serves many calls with the results of a fresh build, is
refused by a call it was not built for, and the default path's cache is keyed on the settings."""

import dataclasses
import math

import numpy as np
import pytest

from enclosed_mass.estimators import estimate, fit_setup
from enclosed_mass.estimators import setup as fit_setups
from enclosed_mass.estimators.settings import DEFAULT_SETTINGS
from enclosed_mass.models.description import load_engine

SPEC = load_engine()
SPEED = 3000.0


@pytest.fixture(scope="module")
def data():
    from enclosed_mass.models import virtual_engine as E

    trace, _ = E.solve_operating_point(SPEC, SPEED, 6e5, resolution=math.radians(0.5))
    p = trace.pressure[None, :] + 0.05e5 * np.random.default_rng(2).standard_normal((3, trace.theta.size))
    return trace.theta, p


def _numbers(result):
    return [(c.status, c.mass, c.standard_error, c.message) for c in result]


@pytest.mark.parametrize("method", ["mle", "ekf", "ukf"])
def test_a_set_up_serves_many_calls_as_a_fresh_build(data, method):
    theta, p = data
    fit_setups.clear_cache()
    fresh = estimate((theta, p), SPEC, SPEED, method=method)
    built = fit_setup(method, theta, SPEC, SPEED)
    assert method in built.methods
    for rows in (p[:1], p[1:]):  # two "files" of the same engine, speed and grid
        again = estimate((theta, rows), SPEC, SPEED, method=method, setup=built)
        ref = estimate((theta, rows), SPEC, SPEED, method=method)
        assert _numbers(again) == _numbers(ref)
    assert _numbers(estimate((theta, p), SPEC, SPEED, method=method, setup=built)) == _numbers(fresh)


def test_a_set_up_is_refused_by_a_call_it_was_not_built_for(data):
    theta, p = data
    built = fit_setup("mle", theta, SPEC, SPEED)
    with pytest.raises(ValueError, match="another method, engine, speed, grid, window or settings"):
        estimate((theta, p), SPEC, 2000.0, method="mle", setup=built)
    other = dataclasses.replace(DEFAULT_SETTINGS, budget_sample_step=0.0)
    with pytest.raises(ValueError, match="another method"):
        estimate((theta, p), SPEC, SPEED, method="mle", setup=built, settings=other)
    with pytest.raises(ValueError, match="not for method 'ekf'"):
        estimate((theta, p), SPEC, SPEED, method="ekf", setup=built)
    with pytest.raises(ValueError, match="has no set-up"):
        fit_setup("hgo", theta, SPEC, SPEED)


def test_the_cache_is_keyed_on_the_settings_and_bounded():
    fit_setups.clear_cache()
    built = []

    def build(key):
        built.append(key)
        return ("models of", key)

    a = fit_setups.cached_setup("mle", ("mle", DEFAULT_SETTINGS), build)
    assert fit_setups.cached_setup("mle", ("mle", DEFAULT_SETTINGS), build) is a and len(built) == 1
    other = dataclasses.replace(DEFAULT_SETTINGS, integration_step=math.radians(0.5))
    b = fit_setups.cached_setup("mle", ("mle", other), build)
    assert b is not a and b.models == ("models of", ("mle", other))
    for i in range(fit_setups.CACHE_SIZE):
        fit_setups.cached_setup("mle", ("mle", i), build)
    assert fit_setups.cached_setup("mle", ("mle", DEFAULT_SETTINGS), build) is not a  # dropped, rebuilt
    assert len(built) == fit_setups.CACHE_SIZE + 3
    unhashable = fit_setups.cached_setup("mle", ("mle", []), build)
    assert unhashable.models == ("models of", ("mle", []))
    fit_setups.clear_cache()


def test_the_model_steps_are_the_settings(data):
    theta, _ = data
    s = dataclasses.replace(DEFAULT_SETTINGS, integration_step=math.radians(2.0), filter_step=math.radians(4.0))
    model, _ = fit_setup("mle", theta, SPEC, SPEED, window="closed", settings=s).models
    assert model.integration_step == pytest.approx(math.radians(2.0))
    stride = fit_setup("ekf", theta, SPEC, SPEED, settings=s).models[3]
    assert stride == 8  # 4 deg on 0.5 deg data
    assert fit_setup("ekf", theta, SPEC, SPEED).models[3] == 16
