"""The fit pipeline mle, ekf and ukf share: bounds and scales, the bound tests, reweighting,
per-cycle noise, the per-cycle sequence, the pinned-heat-scale rule and the messages."""

import dataclasses
import math

import numpy as np
import pytest

from enclosed_mass.models.closed_model import ModelParameters
from enclosed_mass.estimators.base import CycleEstimate
from enclosed_mass.estimators.settings import DEFAULT_SETTINGS
from enclosed_mass.estimators.pipeline import (
    UNKNOWNS, bad_samples, bound_message, box, cycle_sigmas, failed,
    heat_scale_pinned, on_bound, prior_only_reference, reweighted_sigma, run_cycles, scaled_start, warm_start)

HEAT = UNKNOWNS["heat_transfer_scale"]


def test_box_is_the_table_in_the_order_asked():
    typical, lo, hi = box(("offset", "mass"))
    np.testing.assert_array_equal(typical, [UNKNOWNS["offset"].typical, UNKNOWNS["mass"].typical])
    np.testing.assert_array_equal(lo, [-3e5, 1e-7])
    np.testing.assert_array_equal(hi, [3e5, 1.0])


def test_scaled_start_scales_by_the_larger_size_and_moves_inside_the_box():
    names = ("mass", "temperature_ivc", "offset")
    x0 = np.array([5e-4, 200.0, 10.0])  # the temperature on its lower bound, the offset small
    scale, lo, hi, u0 = scaled_start(x0, names)
    np.testing.assert_array_equal(scale, [5e-4, 300.0, 1e4])  # |x0| or the typical size
    np.testing.assert_allclose(lo * scale, [1e-7, 200.0, -3e5])
    assert u0[1] == pytest.approx(lo[1] + 1e-9, abs=1e-15) and u0[1] > lo[1]
    assert u0[0] == 1.0 and u0[2] == pytest.approx(1e-3)


def test_on_bound_is_relative_for_mass_and_temperature_and_of_the_span_otherwise():
    assert on_bound("temperature_ivc", 800.0 * (1 - 1e-7))
    assert not on_bound("temperature_ivc", 800.0 * (1 - 1e-5))
    assert on_bound("mass", 0.5e-7)  # beyond
    span = HEAT.upper - HEAT.lower
    assert on_bound("heat_transfer_scale", HEAT.upper - 0.5e-6 * span)
    assert not on_bound("heat_transfer_scale", HEAT.upper - 2e-6 * span)
    assert on_bound("offset", -3e5)


def test_reweighting_applies_to_correlated_residuals_only():
    rng = np.random.default_rng(1)
    white = rng.normal(0.0, 100.0, 4000)
    assert reweighted_sigma(white, 4, 100.0) is None
    smooth = np.convolve(white, np.ones(25) / 25, mode="same")  # a moving average: small per sample
    per_sample = float(np.std(np.diff(smooth, 2)) / math.sqrt(6))
    s = reweighted_sigma(smooth, 4, per_sample)
    assert s is not None and s > DEFAULT_SETTINGS.reweight_ratio * per_sample
    # the ratio is the settings': above the factor found here, the first fit's weight stands
    higher = dataclasses.replace(DEFAULT_SETTINGS, reweight_ratio=1.01 * s / per_sample)
    assert reweighted_sigma(smooth, 4, per_sample, higher) is None
    assert s == pytest.approx(100.0 / math.sqrt(25) * 5, rel=0.5)  # the low-frequency level is kept


def test_cycle_sigmas_given_estimated_floored_and_bad():
    rng = np.random.default_rng(2)
    y = 1e5 + rng.normal(0.0, 300.0, (3, 2000))
    bad = np.array([False, True, False])
    given = cycle_sigmas(y, bad, 50.0, 0.0)
    assert given[0] == 50.0 and math.isnan(given[1])
    est = cycle_sigmas(y, bad, None, 0.0)
    assert est[0] == pytest.approx(300.0, rel=0.1)
    floored = cycle_sigmas(y, bad, None, 1e4)
    assert floored[2] == 1e4

    class Assessed:
        sigma = 5e3

    assert cycle_sigmas(y, bad, None, 0.0, assessed=[Assessed, None, Assessed])[0] == 5e3


def test_bad_samples_marks_non_finite_and_non_positive():
    seg = np.array([[1.0, 2.0], [1.0, np.nan], [0.0, 1.0]])
    samples, cycles = bad_samples(seg)
    assert cycles.tolist() == [False, True, True]
    assert samples[2].tolist() == [True, False]


def test_no_prior_only_reference_with_a_mass_prior_or_without_a_temperature_prior(paper_engine):
    kw = dict(prior_temperature=330.0, residual_fraction=0.05, gas=None, noise=np.array([1e3]))
    theta = np.linspace(-math.pi, 0.0, 181)
    p = np.full((1, theta.size), 1e5)
    assert prior_only_reference(theta, p, paper_engine, prior_temperature_std=15.0, prior_mass=1e-4, **kw) is None
    assert prior_only_reference(theta, p, paper_engine, prior_temperature_std=None, **kw) is None


def _cycle(status):
    if status != "ok":
        return failed(status, (0.0, 1.0), "test", "why")
    return CycleEstimate(1.0, 0.1, status, 300.0, math.nan, (0.0, 1.0), "test", {}, "")


def test_run_cycles_refuses_bad_cycles_and_starts_from_the_last_ok_fit():
    theta = np.radians([-10.0, -9.0, -8.0])
    seg = np.array([[1.0, 1.0, 1.0], [1.0, -1.0, 1.0], [2.0, 2.0, 2.0], [3.0, 3.0, 3.0], [4.0, 4.0, 4.0]])
    bad, _ = bad_samples(seg)
    seen = []

    def estimate(c, s, warm):
        seen.append((c, warm))
        status = "diverged" if c == 2 else "ok"
        return _cycle(status), f"fit {c}"

    cycles = run_cycles(seg, bad, theta, (0.0, 1.0), "test", estimate)
    assert [c.status for c in cycles] == ["ok", "bad_input", "diverged", "ok", "ok"]
    assert cycles[1].message == "non-finite or non-positive pressure at -9 deg"
    assert math.isnan(cycles[1].mass)
    # the failed cycle 2 is no start; the bad cycle 1 is never fitted
    assert seen == [(0, None), (2, "fit 0"), (3, "fit 0"), (4, "fit 3")]


def test_the_pinned_heat_scale_rule_of_each_method():
    pinned = 0.5 * DEFAULT_SETTINGS.heat_scale_pinned_std
    # the MLE: the upper bound only, within 1e-6 of the span
    assert heat_scale_pinned(HEAT.upper, pinned, upper_only=True)
    assert not heat_scale_pinned(HEAT.lower, pinned, upper_only=True)
    assert not heat_scale_pinned(HEAT.upper * 0.9995, pinned, upper_only=True)
    # the smoother: either bound, within 1e-3 of it
    assert heat_scale_pinned(HEAT.lower, pinned, upper_only=False)
    assert heat_scale_pinned(HEAT.upper * 0.9995, pinned, upper_only=False)
    assert not heat_scale_pinned(HEAT.upper * 0.99, pinned, upper_only=False)
    # data that do not pin the scale keep their number
    for upper_only in (True, False):
        assert not heat_scale_pinned(HEAT.upper, 2 * DEFAULT_SETTINGS.heat_scale_pinned_std, upper_only=upper_only)
        wider = dataclasses.replace(DEFAULT_SETTINGS, heat_scale_pinned_std=4.0)  # the settings' threshold
        assert heat_scale_pinned(HEAT.upper, 2.0, upper_only=upper_only, settings=wider)
        assert not heat_scale_pinned(HEAT.upper, math.inf, upper_only=upper_only)


def test_bound_message_names_each_bound():
    assert bound_message(("mass", "temperature_ivc")) == (
        "optimizer ended on the mass bound (1e-07..1) and temperature bound (200..800)")


class _IdealGas:
    """mass_from_state of a fixed volume [m3] and gas constant [J/(kg K)]."""

    def mass_from_state(self, pressure, temperature):
        return pressure * 5e-4 / (287.0 * temperature)


def test_warm_start_takes_the_previous_unknowns_and_this_cycles_mass():
    names = ("mass", "temperature_ivc", "offset")
    previous = ModelParameters(mass=4e-4, temperature_ivc=350.0, offset=2e3, heat_transfer_scale=3.0)
    cold = ModelParameters(mass=1e-4, temperature_ivc=330.0, heat_transfer_scale=1.5)
    seg = np.full(20, 1.2e5)
    start = warm_start(_IdealGas(), seg, previous, names, cold)
    assert start.temperature_ivc == 350.0 and start.offset == 2e3
    assert start.heat_transfer_scale == 1.5  # not fitted: the cold start's
    assert start.mass == pytest.approx((1.2e5 - 2e3) * 5e-4 / (287.0 * 350.0))
    # a mass outside its box: the cold start
    assert warm_start(_IdealGas(), np.full(20, 1e12), previous, names, cold) is cold


def test_the_prior_only_reference_carries_the_level_doubt_of_unpegged_data(reduced_cycle, paper_engine):
    """A trace 0.3 bar low (unpegged): the prior-only reference counts m |dp| / p_IVC in its error
    (ideal_gas.level_doubt) before a fit is measured against it; the pegged trace has no such term."""
    th, p = reduced_cycle
    kw = dict(prior_temperature=330.0, prior_temperature_std=15.0, residual_fraction=0.05, gas=None,
              noise=np.array([1e3, 1e3]))
    pegged, low = prior_only_reference(th, np.array([p, p - 0.3e5]), paper_engine, **kw)
    assert pegged.ok and low.ok and "level_doubt" not in pegged.diagnostics
    term = low.diagnostics["level_doubt"]
    assert term == pytest.approx(low.mass * 0.3e5 / 0.7e5, rel=0.15)
    assert low.standard_error == pytest.approx(math.hypot(pegged.standard_error * low.mass / pegged.mass, term),
                                               rel=0.05)
    assert "polytropic shape puts the pressure level" in low.message


def test_a_level_doubt_note_is_one_message_part():
    """The note is removed whole once the level is corrected (uncertainty._pegged splits on '; ')."""
    from enclosed_mass.estimators.ideal_gas import with_level_doubt
    from enclosed_mass.estimators.uncertainty import LEVEL_DOUBT_NOTE

    c = with_level_doubt(CycleEstimate(1e-3, 1e-4, "ok", 330.0, math.nan, (0.0, 1.0), "test", {}, "first"),
                         2e-4, -0.3e5, 0.01e5)
    assert c.message.split("; ")[0] == "first" and len(c.message.split("; ")) == 2
    assert c.message.split("; ")[1].startswith(LEVEL_DOUBT_NOTE)
    assert c.standard_error == pytest.approx(math.hypot(1e-4, 2e-4))
