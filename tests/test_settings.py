"""estimators.settings: the numerical settings are validated data, and each one reaches the function
that reads it (no module global to patch)."""

import dataclasses
import math

import numpy as np
import pytest

from enclosed_mass.estimators.noise import assess_noise
from enclosed_mass.estimators.posterior import JointPosterior
from enclosed_mass.estimators.settings import DEFAULT_SETTINGS, NumericalSettings
from enclosed_mass.estimators.uncertainty import _choose, intake_level_excess, misfit, temperature_plausible


def test_the_defaults_are_the_documented_values():
    s = NumericalSettings()
    assert s == DEFAULT_SETTINGS
    assert (s.sensor_noise_floor, s.filtered_lag1, s.filtered_tau) == (500.0, -0.55, 1.6)
    assert (s.misfit_chi2, s.misfit_tau_ratio, s.misfit_tau_margin, s.prior_sigmas) == (4.0, 3.0, 6.0, 4.0)
    assert (s.hausman_limit, s.joint_step_limit, s.window_spread_share) == (3.0, 3.0, 2.0 / 3.0)
    assert (s.model_error_note, s.min_information_share, s.intake_level_tolerance) == (1.5, 0.2, 0.10)
    assert (s.budget_step_tolerance, s.budget_sample_step) == (1e-4, math.radians(1.0))
    # the observer's (hgo), formerly module constants of hgo.robust, hgo.step and hgo.kernel
    assert (s.target_scatter, s.burn_in_time_constants, s.max_burn_in_share, s.noise_replicates) == (0.1, 5.0, 0.5, 32)
    assert (s.misfit_drift, s.misfit_drift_sigmas, s.lambda_steps_per_octave) == (0.1, 3.0, 8)
    assert (s.default_lambda_per_rad, s.max_step_lambda, s.diverged_temperature) == (60.0, 0.5, 1e5)
    assert (s.filter_rescue_inflation, s.filter_rescue_tries) == (10.0, 2)  # ekf/ukf on mean cycles
    for f in dataclasses.fields(s):  # every field documented with its unit
        kind = "int" if f.name in ("noise_replicates", "lambda_steps_per_octave", "filter_rescue_tries") else "float"
        assert f"    {f.name} : {kind} [" in NumericalSettings.__doc__, f.name


@pytest.mark.parametrize("name, value, accepted", [
    ("budget_sample_step", -0.01, "0 to 0.0349066"),
    ("window_spread_share", 0.0, "0.1 to 1"),
    ("min_information_share", 1.5, "0 to 1"),
    ("misfit_chi2", math.nan, "1 to inf"),
    ("sensor_noise_floor", -1.0, "0 to 100000"),
    ("hausman_limit", "3", "0 to inf"),
    ("joint_step_limit", True, "0 to inf"),
])
def test_a_value_outside_its_range_names_the_field_the_value_and_the_range(name, value, accepted):
    with pytest.raises(ValueError, match=rf"settings\.{name} = {value!r} is outside its accepted range {accepted}"):
        NumericalSettings(**{name: value})


def test_settings_are_frozen_and_replaced_field_by_field():
    with pytest.raises(dataclasses.FrozenInstanceError):
        DEFAULT_SETTINGS.hausman_limit = 5.0
    s = dataclasses.replace(DEFAULT_SETTINGS, budget_sample_step=0, hausman_limit=np.float64(2.0))
    assert s.budget_sample_step == 0.0 and isinstance(s.budget_sample_step, float) and s.hausman_limit == 2.0
    assert DEFAULT_SETTINGS.budget_sample_step == math.radians(1.0)
    with pytest.raises(ValueError, match="window_spread_share"):
        dataclasses.replace(DEFAULT_SETTINGS, window_spread_share=2.0)


def test_the_filtered_flag_follows_its_settings():
    rng = np.random.default_rng(3)
    smooth = 1e5 + 3e4 * np.sin(np.linspace(0.0, 3.0, 600))
    averaged = smooth + np.convolve(300.0 * rng.standard_normal(604), np.ones(5) / 5, mode="valid")
    assert assess_noise(averaged).filtered
    lenient = NumericalSettings(filtered_lag1=1.0, filtered_tau=math.inf)
    assert not assess_noise(averaged, lenient).filtered
    white = smooth + 300.0 * rng.standard_normal(600)
    assert not assess_noise(white).filtered
    assert assess_noise(white, NumericalSettings(filtered_lag1=-2.0 / 3.0)).filtered  # its lag 1 is about -2/3


def test_the_misfit_verdict_follows_its_settings():
    rng = np.random.default_rng(5)
    noise = assess_noise(1e5 + 100.0 * rng.standard_normal(2000))
    residuals = 2.5 * noise.sigma * rng.standard_normal(2000)  # white, chi2 per dof about 6
    assert misfit(residuals, noise, 4, noise.sigma).misfit
    assert not misfit(residuals, noise, 4, noise.sigma, NumericalSettings(misfit_chi2=10.0)).misfit
    slow = np.repeat(noise.sigma * rng.standard_normal(100), 20)  # chi2 about 1, correlated over 20 samples
    assert misfit(slow, noise, 4, noise.sigma).misfit
    assert not misfit(slow, noise, 4, noise.sigma, NumericalSettings(misfit_tau_margin=100.0)).misfit


def test_plausibility_and_intake_level_follow_their_settings():
    assert not temperature_plausible(420.0, 340.0, 15.0)[0]  # 5.3 prior sigmas
    assert temperature_plausible(420.0, 340.0, 15.0, settings=NumericalSettings(prior_sigmas=6.0))[0]
    assert intake_level_excess(1.2e5, 1e5) == pytest.approx((1.2e5 - 1.1e5) / 1.2e5)
    assert intake_level_excess(1.2e5, 1e5, NumericalSettings(intake_level_tolerance=0.25)) == 0.0


def test_the_joint_or_fixed_choice_follows_its_settings():
    """A joint mass step of 2 of its expected spreads is taken by default (limit 3), refused at a
    limit of 1 (the fixed fit then stands, with the step as its disagreement); a declared quantity
    moved by 2 sigmas likewise with ``joint_step_limit``."""
    cov = np.diag([1.0, 1.0, 1.0])
    post = JointPosterior(np.array([2.0, 0.0, 0.5]), cov, 0.5, (0,))
    # consider variance 2, joint variance 1: the step's expected spread is 1, the step 2 of it
    assert _choose(post, [], math.sqrt(2.0), 2, True, DEFAULT_SETTINGS).joint
    refused = _choose(post, [], math.sqrt(2.0), 2, True, NumericalSettings(hausman_limit=1.0))
    assert not refused.joint and refused.disagreement == 2.0 and not np.any(refused.step)
    moved = JointPosterior(np.array([0.0, 0.0, 2.0]), cov, 0.5, (0,))
    assert _choose(moved, [], math.sqrt(2.0), 2, True, DEFAULT_SETTINGS).joint
    assert not _choose(moved, [], math.sqrt(2.0), 2, True, NumericalSettings(joint_step_limit=1.0)).joint


def test_the_options_carry_the_settings_and_one_noise_floor():
    from enclosed_mass.estimators.options import EstimateOptions, OptionError

    assert EstimateOptions().settings is DEFAULT_SETTINGS
    with pytest.raises(OptionError, match="settings"):
        EstimateOptions(settings={"sensor_noise_floor": 100.0})
    # noise_floor None: the settings' floor; given, it is the floor
    assert EstimateOptions().sensor_floor == DEFAULT_SETTINGS.sensor_noise_floor
    high = NumericalSettings(sensor_noise_floor=2e4)
    assert EstimateOptions(settings=high).sensor_floor == 2e4
    assert EstimateOptions(settings=high, noise_floor=100.0).sensor_floor == 100.0
    with pytest.raises(OptionError, match="noise_floor"):
        EstimateOptions(noise_floor=-1.0)


def test_the_settings_reach_the_estimate():
    from enclosed_mass.estimators import estimate
    from enclosed_mass.models import virtual_engine as E
    from enclosed_mass.models.description import load_engine

    spec = load_engine()
    trace, _ = E.solve_operating_point(spec, 3000.0, 6e5, resolution=math.radians(0.5))
    p = trace.pressure[None, :] + 0.05e5 * np.random.default_rng(7).standard_normal((1, trace.theta.size))
    base = estimate((trace.theta, p), spec, 3000.0, method="mle")[0]
    assert base.ok and base.diagnostics["sigma"] < 1e4
    floored = estimate((trace.theta, p), spec, 3000.0, method="mle", settings=NumericalSettings(
        sensor_noise_floor=3e4))[0]
    assert floored.diagnostics["sigma"] == 3e4
    assert floored.diagnostics["standard_error_fisher"] > 1.1 * base.diagnostics["standard_error_fisher"]


def test_the_level_check_follows_its_settings():
    from enclosed_mass.estimators.ideal_gas import level_offset
    from enclosed_mass.models import virtual_engine as E
    from enclosed_mass.models.description import load_engine

    spec = load_engine()
    trace, _ = E.solve_operating_point(spec, 3000.0, 6e5, resolution=math.radians(0.5))
    p = trace.pressure[None, :] + 0.02e5 * np.random.default_rng(9).standard_normal((1, trace.theta.size))
    offset, std = level_offset(trace.theta, p, spec)
    exact, exact_std = level_offset(trace.theta, p, spec, settings=NumericalSettings(level_exponent_std=0.0))
    assert exact[0] == pytest.approx(offset[0], rel=0.2, abs=200.0) and exact_std[0] < std[0]
    short = NumericalSettings(level_window=math.radians(20.0))
    assert level_offset(trace.theta, p, spec, settings=short)[0][0] != offset[0]


def test_under_model_form_error_the_temperature_is_held_at_its_prior():
    """The estimate of a cycle whose residuals exceed ``joint_misfit_limit`` x the noise: the fit's
    pressure level at the IVC-temperature prior, m T / T_prior, its error the larger of the
    consider error and the prior's own part; the per-cycle switch measured from the joint estimate."""
    from enclosed_mass.estimators.uncertainty import _at_prior_temperature
    from enclosed_mass.models.closed_model import ModelParameters

    fit = ModelParameters(mass=1e-3, temperature_ivc=360.0, offset=1e3)
    post = JointPosterior(np.array([5e-5, 2.0, 0.0, 0.7]), np.eye(4), 0.5, (0,))
    names = ("mass", "temperature_ivc", "offset")
    c = _at_prior_temperature(fit, names, post, 1e-5, 340.0, 15.0)
    assert c.at_prior and not c.joint
    assert 1e-3 + c.step[0] == pytest.approx(1e-3 * 360.0 / 340.0)
    assert c.step[1] == pytest.approx(-20.0) and c.step[2] == 0.0 and c.step[3] == 0.0
    assert math.sqrt(c.variance) == pytest.approx(1e-3 * 360.0 / 340.0 * 15.0 / 340.0)  # the prior's part
    assert _at_prior_temperature(fit, names, post, 1e-4, 340.0, 15.0).variance == pytest.approx(1e-8)
    assert c.switch == pytest.approx(abs(1e-3 * 360.0 / 340.0 - 1.05e-3))
    assert DEFAULT_SETTINGS.joint_misfit_limit == 1.5
    with pytest.raises(ValueError, match="joint_misfit_limit"):
        NumericalSettings(joint_misfit_limit=0.5)
