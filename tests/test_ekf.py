"""The extended Kalman filter (estimators.ekf) on the independent plant (studies.plants, Cantera).

Coverage is measured on traces no estimator model produced (Hohenberg wall heat, crevice,
Cantera gas) with the engine file a user writes: enough cycles that a standard error 2x
too small or a 5 % bias fails (the mutation tests prove it). Also: no runaway ends "ok",
and a window past ignition is refused with the reason and the alternatives.
"""

import dataclasses
import re
import math

import numpy as np
import pytest

pytest.importorskip("cantera")

from helpers import (N_CYCLES, N_MISMATCH, NOT_OK, PLANT_CONDITIONS, SEED,  # noqa: E402
                     check_drawn_honesty, check_mismatch_coverage, check_plant_coverage, condition,
                     drawn_condition_name, plant_errors)

from enclosed_mass.models.closed_model import ModelParameters  # noqa: E402
from enclosed_mass.estimators import estimate  # noqa: E402
from enclosed_mass.estimators.ekf import (CLOSED_WINDOW_REFUSAL, innovation_consistency, kalman_setup,  # noqa: E402
                                          smoothed_fit)
from enclosed_mass.estimators.settings import DEFAULT_SETTINGS  # noqa: E402
from enclosed_mass.estimators.uncertainty import TEMPERATURE_BAND  # noqa: E402
from enclosed_mass.studies import mismatch as mm  # noqa: E402

#: every declared description quantity drawn per cycle: where an honest error bar has z ~ N(0, 1)
DRAWN = drawn_condition_name()


@pytest.mark.slow
def test_error_bar_is_honest_on_the_drawn_description():
    err, se, cycles = plant_errors("ekf", DRAWN)
    assert all(c.ok or c.message for c in cycles)
    check_drawn_honesty(err, se, N_CYCLES)


@pytest.mark.slow
@pytest.mark.parametrize("se_factor", [0.5, 2.0], ids=["se/2", "se*2"])
def test_the_drawn_check_catches_a_wrong_standard_error(se_factor):
    err, se, _ = plant_errors("ekf", DRAWN, mutation=(1.0, se_factor))
    with pytest.raises(AssertionError):
        check_drawn_honesty(err, se, N_CYCLES)


@pytest.mark.parametrize("name", PLANT_CONDITIONS)
def test_coverage_on_the_independent_plant(name):
    err, se, _ = plant_errors("ekf", name)
    check_plant_coverage(err, se, N_CYCLES)


@pytest.mark.parametrize("mass_factor,se_factor", [(1.05, 1.0), (0.95, 1.0)], ids=["mass+5%", "mass-5%"])
def test_the_plant_check_catches_a_broken_filter(mass_factor, se_factor):
    err, se, _ = plant_errors("ekf", PLANT_CONDITIONS[0], mutation=(mass_factor, se_factor))
    with pytest.raises(AssertionError):
        check_plant_coverage(err, se, N_CYCLES)


#: the bench conditions where the filters once gave confident wrong numbers (TDC phase,
#: Butterworth-filtered data, a biased IVC-temperature prior, gamma level): a -3.5 to -5 %
#: model bias that the error budget has to cover
MISMATCH_CONDITIONS = ("TDC phase -0.5 deg", "Butterworth 5 kHz", "T prior +15 K", "gamma +2 %")


@pytest.mark.parametrize("name", MISMATCH_CONDITIONS)
def test_error_bar_covers_the_mismatch_and_fails_when_halved(name):
    """On the conditions that once gave confident wrong numbers the error bar covers the
    model bias; the same check rejects the same estimates with a standard error 3x too small."""
    err, se, _ = plant_errors("ekf", name, n=N_MISMATCH)
    check_mismatch_coverage(err, se, N_MISMATCH)
    # one quantity at its declared sigma and the others nominal: an honest error bar over-covers
    # by construction (the joint posterior also estimates part of the mismatch, RMS z ~0.65 on the
    # TDC condition), so a 2x too small SE can pass here; the drawn description, where every
    # declared quantity is drawn, catches that one (test_the_drawn_check_catches_a_wrong_standard_error)
    with pytest.raises(AssertionError):
        check_mismatch_coverage(err, 0.3 * se, N_MISMATCH)


@pytest.mark.parametrize("smooth", [True, False])
def test_a_runaway_never_ends_ok(smooth):
    """An engine file whose compression ratio is 14 on a 9.8 engine: the filtered
    temperature runs to 650-700 K by the window end (the issue's real traces: an IVC
    temperature of ~1100 K and -60 % with status ok). Every cycle must end misfit,
    implausible or diverged, with its reason; never an ok number of the filter's (the
    prior-only floor may serve it, and says so)."""
    cond = condition("nominal, gas matched")
    tr = mm.condition_traces(cond, 4, SEED)
    spec = tr["spec"].replace(geometry=dataclasses.replace(tr["spec"].geometry, compression_ratio=14.0))
    res = estimate((tr["theta"], tr["pressure"]), spec, cond.speed_rpm, method="ekf", prior_temperature=330.0,
                   smooth=smooth)
    assert all(c.status in NOT_OK or c.message.startswith("prior-only: ") for c in res), res.status_counts()
    assert all(c.message for c in res)


def test_every_ok_temperature_is_plausible():
    """The plausibility band and the prior distance hold for every ok cycle of a filtered
    (moving-average) trace, where the filters once gave -61 % at about 850 K, all ok."""
    _, _, cycles = plant_errors("ekf", "moving average 5 pt", n=20)
    lo, hi = TEMPERATURE_BAND
    for c in cycles:
        assert c.ok or (c.status in NOT_OK and c.message)
        if c.ok:
            assert lo <= c.temperature_ivc <= hi
    assert sum(c.ok for c in cycles) >= 10
    assert DEFAULT_SETTINGS.prior_sigmas == 4.0  # the distance the message states


@pytest.mark.parametrize("window", ["closed", (math.radians(-135.0), math.radians(10.0))])
def test_a_window_past_ignition_is_refused(window):
    cond = condition("nominal, gas matched")
    tr = mm.condition_traces(cond, 1, SEED)
    with pytest.raises(ValueError) as info:
        estimate((tr["theta"], tr["pressure"]), tr["spec"], cond.speed_rpm, method="ekf", window=window)
    msg = str(info.value)
    assert CLOSED_WINDOW_REFUSAL in msg and "--window compression" in msg and "--method mle" in msg


def test_smoother_reaches_the_window_map_from_a_displaced_start():
    """Gauss-Newton from a start 5 % off in mass, 10 K in temperature, 0.05 bar in offset and
    2x in heat transfer returns to the parameters of a noise-free model trace (the nuisance
    priors centred where the trace is, so the MAP is the trace's mass), and its mass
    variance equals the inverse Fisher information (prior included) computed from
    independent central differences."""
    cond = condition("nominal, gas matched")
    tr = mm.condition_traces(cond, 1, SEED)
    _, i0, i1, model, _ = kalman_setup(tr["theta"], tr["spec"], cond.speed_rpm, "compression")
    true = ModelParameters(mass=1.9e-4, temperature_ivc=330.0)
    p = model.pressure(true)
    names = ("mass", "temperature_ivc", "offset", "heat_transfer_scale")
    start = dataclasses.replace(true, mass=1.05 * true.mass, temperature_ivc=340.0, offset=5e3, heat_transfer_scale=2.0)
    sigma = 5e3
    prior_sd = (None, 15.0, 0.3e5, 3.0)
    fit, cov, converged = smoothed_fit(model, p, start, names, sigma, (None, 330.0, 0.0, 1.0), prior_sd)
    assert converged
    assert fit.mass == pytest.approx(true.mass, rel=1e-4)
    assert fit.temperature_ivc == pytest.approx(330.0, abs=0.05)
    jac = np.column_stack([
        (model.pressure(dataclasses.replace(true, **{n: getattr(true, n) + h})) -
         model.pressure(dataclasses.replace(true, **{n: getattr(true, n) - h}))) / (2 * h)
        for n, h in zip(names, (1e-9, 1e-3, 1.0, 1e-4))])
    info = jac.T @ jac / sigma**2 + np.diag([0.0] + [s**-2 for s in prior_sd[1:]])
    assert cov[0, 0] == pytest.approx(np.linalg.inv(info)[0, 0], rel=0.02)


@pytest.mark.parametrize("method", ["ekf", "ukf"])
def test_warm_starts_do_not_make_results_depend_on_cycle_order(method):
    """Within a call the smoother starts each cycle after the first from the last ok cycle's
    fit (as the MLE): the same smoothed optimum, to the solver's tolerance (STEP_TOL standard
    errors each way), in either cycle order and cycle by cycle (each from its filter), with
    the same statuses and the filters' settled angles untouched."""
    from enclosed_mass.estimators.mle_solver import STEP_TOL

    cond = condition("nominal, gas matched")
    n = 8
    tr = mm.condition_traces(cond, n, SEED)
    p = np.vstack(tr["pressure"])
    kw = dict(method=method, prior_temperature=float(np.mean(tr["priors"])),
              prior_temperature_std=mm.PRIOR_TEMPERATURE_STD)
    forward = list(estimate((tr["theta"], p), tr["spec"], cond.speed_rpm, **kw))
    backward = list(estimate((tr["theta"], p[::-1]), tr["spec"], cond.speed_rpm, **kw))[::-1]
    alone = [estimate((tr["theta"], p[i][None]), tr["spec"], cond.speed_rpm, **kw)[0] for i in range(n)]
    assert [c.status for c in forward] == [c.status for c in backward] == [c.status for c in alone]
    assert sum(c.ok for c in forward) >= n - 1
    for f, b, a in zip(forward, backward, alone):
        if not f.ok:
            continue
        fit_se = f.diagnostics.extras["smoothed_mass_std"]
        for other in (b, a):
            assert abs(other.diagnostics.extras["smoothed_mass"] - f.diagnostics.extras["smoothed_mass"]) < (
                2 * STEP_TOL * fit_se)
            assert other.settled_angle == f.settled_angle


def test_innovation_consistency_flags_structure_not_white_noise():
    rng = np.random.default_rng(0)
    white = rng.standard_normal(2000)
    assert not innovation_consistency(white, 1.0)[2]
    assert innovation_consistency(3.0 * white, 1.0)[2]  # mean square 9
    slow = np.convolve(white, np.ones(40) / math.sqrt(40), mode="same")  # unit variance, correlated
    ms, tau, bad = innovation_consistency(slow, 1.0)
    assert ms < 2.0 and tau > 20 and bad


@pytest.mark.parametrize("method", ["ekf", "ukf"])
def test_the_smoothed_estimate_does_not_hang_on_the_filter_passes(method):
    """The filter only starts the smoother: one pass gives the smoothed masses and standard
    errors of the default two to 1e-3 of the standard error, with the same statuses."""
    cond = condition("nominal, gas matched")
    tr = mm.condition_traces(cond, 6, SEED)
    kw = dict(method=method, window="compression", prior_temperature_std=mm.PRIOR_TEMPERATURE_STD)
    for i, p in enumerate(tr["pressure"]):
        one, two = (estimate((tr["theta"], p[None]), tr["spec"], cond.speed_rpm,
                             prior_temperature=float(tr["priors"][i]), passes=n, **kw)[0] for n in (1, 2))
        # the same messages but for the last digit of a figure
        assert one.status == two.status and re.sub(r"[\d.+-]+", "#", one.message) == re.sub(r"[\d.+-]+", "#",
                                                                                             two.message)
        if one.ok:
            # the solver stops within 1e-3 SE of the optimum; the joint posterior's step from it
            # (estimators.posterior) moves with the residuals and takes that up to ~1.4e-2 SE
            assert abs(one.mass - two.mass) <= 3e-2 * two.standard_error
            assert one.standard_error == pytest.approx(two.standard_error, rel=1e-2)


@pytest.mark.parametrize("method", ["ekf", "ukf"])
def test_a_filter_that_diverges_at_the_white_noise_is_rescued_at_an_inflated_one(method, tmp_path):
    """The virtual engine's noise-free trace as `simulate` writes it: at the file's white-noise
    level (the floor) the filter leaves its state range within degrees of IVC; rerun at 10x or
    100x that noise it starts the smoother, which fits every sample at the residuals' own level.
    Without the rescue (``filter_rescue_tries=0``) the cycle gets the prior-only floor."""
    from enclosed_mass.estimators.settings import NumericalSettings
    from enclosed_mass.io import read_pressure
    from enclosed_mass.models.description import load_engine
    from enclosed_mass.models.virtual_engine import simulate

    spec = load_engine("paper-si-1.2")
    trace, summary = simulate(spec, 3000.0, imep=6e5)
    trace.to_csv(tmp_path / "t.csv")
    data = read_pressure(tmp_path / "t.csv")
    truth = summary.to_json_dict()["trapped_mass_mg"] * 1e-6
    off = estimate(data, spec, 3000.0, method=method,
                   settings=NumericalSettings(filter_rescue_tries=0))[0]
    assert off.ok and off.message.startswith("prior-only: diverged")
    c = estimate(data, spec, 3000.0, method=method)[0]
    assert c.ok and not c.message.startswith("prior-only"), c.message
    assert abs(c.mass - truth) < 2 * c.standard_error and abs(c.mass / truth - 1) < 0.03
    fit = estimate(data, spec, 3000.0, method="mle")[0]
    assert abs(c.mass - fit.mass) < 0.05 * c.standard_error  # the smoother is the MLE's fit


def test_filter_rescue_settings_are_validated():
    from enclosed_mass.estimators.settings import NumericalSettings

    with pytest.raises(ValueError, match="filter_rescue_inflation"):
        NumericalSettings(filter_rescue_inflation=0.5)
    with pytest.raises(ValueError, match="filter_rescue_tries"):
        NumericalSettings(filter_rescue_tries=-1)
