"""The estimator suite on the full virtual engine (truth = the engine's trapped mass)."""

import dataclasses
import math

import numpy as np
import pytest
from helpers import mutated

from enclosed_mass.models import virtual_engine as E
from enclosed_mass.models.description import Uncertainty
from enclosed_mass.estimators import METHODS, estimate
from enclosed_mass.estimators.noise import noise_std
from enclosed_mass.io.results_csv import write_estimates

IGN = math.radians(-20)


@pytest.fixture(scope="module")
def plant(paper_engine):
    spec = paper_engine.replace(combustion=dataclasses.replace(paper_engine.combustion, ignition=IGN))
    # the plant is the engine file exactly: no description uncertainty to propagate
    spec = spec.replace(uncertainty=Uncertainty(compression_ratio=0.0, tdc_phase=0.0, cv_level=0.0,
                                                heat_transfer_scale=0.0, wall_temperature=0.0, pegging=0.0))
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
    # the defaults a user has (residual fraction 0.05, the engine file's gas), never the plant's values
    kw = dict(gas="constant") if method != "ideal-gas-ivc" else {}
    res = estimate((trace.theta, p), spec, 3000.0, method=method, **kw, **opts)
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
                   prior_temperature_std=None)
    # compression only with unknown offset and heat transfer: the trace says almost nothing
    rel = res.standard_errors[res.ok] / s.trapped_mass
    assert np.all(rel > 0.2)


@pytest.mark.slow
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
        # every non-ok cycle says why (an ok one may carry a note, e.g. a prior-dominated result)
        assert "non-finite" in res[1].message, (method, res[1].message)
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
    assert lines[0] == ("cycle,mass_mg,standard_error_mg,cycle_standard_error_mg,temperature_ivc_K,settled_deg,"
                        "status,method,message")
    assert lines[1].startswith("7,") and lines[1].endswith(",ok,ideal-gas-ivc,")
    # nothing settles in the ideal-gas law: the column stays empty rather than repeating IVC
    assert lines[1].split(",")[5] == "nan"
    assert b"\r" not in path.read_bytes()



def test_ideal_gas_cycles_take_each_cycles_noise(plant):
    """ideal_gas_cycles (the prior-only reference of the model-based estimators) equals
    ideal_gas_estimate with no noise given, and with each cycle's noise the estimate with that
    sigma: the same mass, and the standard error's noise term sigma / sqrt(n) / p."""
    from enclosed_mass.estimators.ideal_gas import ideal_gas_cycles, ideal_gas_estimate
    from enclosed_mass.estimators.options import resolve_options

    spec, trace, _ = plant
    p = _noisy(trace, 0.02e5, 3)
    o = resolve_options("ideal-gas-ivc", None, {})
    plain = ideal_gas_estimate(trace.theta, p, spec, 3000.0)
    assert [c.standard_error for c in ideal_gas_cycles(trace.theta, p, spec, o)] == [
        c.standard_error for c in plain]
    noise = np.array([1e3, 1e4, 1e5])
    given = ideal_gas_cycles(trace.theta, p, spec, o, noise=noise)
    for c, s in zip(given, noise):
        ref = ideal_gas_estimate(trace.theta, p, spec, 3000.0, sigma=float(s))[list(noise).index(s)]
        assert c.mass == ref.mass and c.standard_error == pytest.approx(ref.standard_error, rel=1e-14)
    assert given[2].standard_error > given[0].standard_error

def test_an_mle_on_its_bound_says_so(plant):
    spec, trace, _ = plant
    res = estimate((trace.theta, _noisy(trace, 0.02e5, 1)), spec, 3000.0, method="mle", prior_temperature=999.0,
                   prior_temperature_std=0.01)
    # a prior outside the physical band: no prior-only floor either (it would use that prior)
    assert res[0].status == "diverged" and "temperature bound" in res[0].message, res[0].message


def test_a_cycle_the_fit_cannot_serve_gets_the_prior_only_estimate(plant):
    """Never worse than the prior: an MLE fit that ends on its temperature bound (a prior far
    from the data but inside the physical band, pinned by a tiny std) gives the prior-only
    ideal-gas estimate of the same cycle, ok, with the reason after 'prior-only: '."""
    from enclosed_mass.estimators.ideal_gas import prior_only_cycles

    spec, trace, _ = plant
    p = _noisy(trace, 0.02e5, 1)
    res = estimate((trace.theta, p), spec, 3000.0, method="mle", prior_temperature=590.0, prior_temperature_std=0.01)
    c = res[0]
    ref = prior_only_cycles(trace.theta, p, spec, prior_temperature=590.0, prior_temperature_std=0.01,
                            residual_fraction=0.05, gas=None, noise=None)[0]
    if c.diagnostics.get("estimate_source") != "prior-only":
        pytest.skip(f"the fit served this cycle: {c.status} {c.message}")
    assert c.ok and c.message.startswith("prior-only: ") and c.method == "mle"
    # the ideal gas law of the same cycle, pegged with the fit's offset where that is not 0
    assert abs(c.mass / ref.mass - 1) < 0.05 and c.standard_error > 0


def test_source_counts_say_what_each_ok_cycle_rests_on(plant):
    """The fit's own estimate, the fit's level at the IVC-temperature prior and the prior-only
    estimate are told apart from each cycle's diagnostics; failed cycles are not counted; the
    ideal-gas method is prior-only on every cycle."""
    from enclosed_mass.estimators.base import CycleEstimate, EstimateResult

    win = (-2.0, -0.5)

    def cycle(status="ok", **diag):
        return CycleEstimate(1e-4 if status == "ok" else math.nan, 1e-6, status, 340.0, math.nan, win, "mle", diag)

    res = EstimateResult((cycle(estimate_source="mle"), cycle(estimate_source="mle", temperature_at_prior=1.0),
                          cycle(estimate_source="prior-only"), cycle(estimate_source="prior-only"),
                          cycle("bad_input"), cycle()), "mle")
    assert res.source_counts() == {"fit": 2, "fit, IVC temperature at its prior": 1, "prior-only": 2}
    spec, trace, _ = plant
    p = _noisy(trace, 0.02e5, 3)
    assert estimate((trace.theta, p), spec, 3000.0, method="ideal-gas-ivc").source_counts() == {"prior-only": 3}
    pinned = estimate((trace.theta, p), spec, 3000.0, method="mle", prior_temperature=590.0,
                      prior_temperature_std=0.01)
    sources = pinned.source_counts()
    assert sum(sources.values()) == int(pinned.ok.sum())
    assert sources.get("prior-only", 0) == sum(c.message.startswith("prior-only: ") for c in pinned if c.ok)


@pytest.mark.parametrize("offset_bar", [0.0, 0.3])
def test_a_prior_only_budget_adds_up_to_its_standard_error(paper_engine, offset_bar):
    """The ideal gas law's budget terms (IVC-temperature prior, noise, pegging, IVC level, and the
    polytropic level doubt of an unpegged trace) are the reported standard error in quadrature."""
    spec = paper_engine
    trace, _ = E.solve_operating_point(spec, 3000.0, 6e5, ignition=IGN, resolution=math.radians(0.2))
    p = _noisy(trace, 0.02e5, 3) + offset_bar * 1e5
    for c in estimate((trace.theta, p), spec, 3000.0, method="ideal-gas-ivc"):
        terms = {k: v for k, v in c.diagnostics.extras.items() if k.startswith("budget_")}
        assert math.sqrt(sum(v * v for v in terms.values())) == pytest.approx(c.standard_error, rel=1e-9)
        assert terms["budget_temperature_ivc"] == pytest.approx(
            c.mass * spec.uncertainty.temperature_ivc / c.temperature_ivc, rel=1e-9)
        assert ("budget_level_doubt" in terms) == (offset_bar > 0)


@pytest.mark.parametrize("method", ["mle", "ekf", "ideal-gas-ivc", "hgo"])
def test_a_cycle_missing_samples_outside_its_window_keeps_its_mass(plant, method):
    """A NaN at -260 deg (gas exchange) or a cut-off tail leaves the compression window whole: the
    cycle keeps the mass it has without the gap, with the reader's message as a note; a NaN inside
    the window, or a spike anywhere, is bad_input with the reader's message."""
    from enclosed_mass.io import PressureData

    spec, trace, _ = plant
    th = trace.theta
    p = _noisy(trace, 0.02e5, 5, seed=7)
    whole = estimate((th, p), spec, 3000.0, method=method)
    at = lambda deg: int(np.argmin(np.abs(th - math.radians(deg))))  # noqa: E731
    p[1, at(-260)] = np.nan
    p[2, at(-133)] = np.nan  # just after IVC: inside every window
    p[3, -20:] = np.nan
    p[4, at(-300)] = 500e5  # a spike: the sensor's signal is not to be trusted
    data = PressureData(th, p, np.arange(1, 6), source="gaps.csv")
    res = estimate(data, spec, 3000.0, method=method)
    for c in (1, 3):  # the same mass (to the solver's tolerance: its warm starts follow the cycles run)
        assert res[c].ok and abs(res[c].mass - whole[c].mass) < 0.01 * whole[c].standard_error, res[c].message
        assert "misses samples outside the window" in res[c].message and data.cycle_problems[c] in res[c].message
    assert res[2].status == "bad_input" and res[2].message == f"{data.cycle_problems[2]} (inside the window)"
    assert res[4].status == "bad_input" and res[4].message.startswith("spike")
    assert abs(res[0].mass - whole[0].mass) < 0.01 * whole[0].standard_error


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



# ------------------------------------------------------------ bias and coverage, and their mutation check
# A matched plant (the estimators' own closed-phase model, known mass and IVC temperature)
# with white noise, a pegging offset and an IVC-temperature prior drawn with the spreads the
# estimators assume: the only errors left are those the standard error claims to cover, so
# z = (m - m_true) / se must be N(0, 1). Enough cycles that a 5 % mass bias or a standard
# error wrong by 2x fails (CHECKS below); the mutation test proves it for every method.
from enclosed_mass import estimators as est_mod  # noqa: E402
from enclosed_mass.models.closed_model import ModelParameters, closed_model  # noqa: E402
from enclosed_mass.models.description import load_engine  # noqa: E402

SPEED = 3000.0
T_TRUE = 340.0
SIGMA = 0.02e5
OFFSET_STD = 0.05e5  # the ideal-gas estimate's assumed level uncertainty; well inside the others'
T_STD = 15.0  # the default prior std of every method


def _matched_trace(spec, window):
    th = np.arange(-math.pi, math.pi + 1e-9, math.radians(0.5))
    cb = spec.combustion
    end = spec.valves.exhaust.opens if window == "closed" else cb.ignition
    inside = (th >= spec.valves.intake.closes - 1e-9) & (th <= end + 1e-9)
    cm = closed_model(spec, SPEED, th[inside], gas="constant", residual_fraction=0.05)
    mass = cm.mass_from_state(0.6e5, T_TRUE)
    q = cb.lhv * mass * 0.95 / (1 + cb.afr_stoich * cb.air_fuel_equivalence) if window == "closed" else 0.0
    par = ModelParameters(mass=mass, temperature_ivc=T_TRUE, heat_release=q, ignition=cb.ignition,
                          duration=cb.duration, wiebe_m=cb.wiebe_m)
    p = np.full(th.size, 0.6e5)
    p[inside] = cm.pressure(par)
    return th, p, mass


@pytest.fixture(scope="module")
def matched():
    spec = load_engine()
    return spec, {w: _matched_trace(spec, w) for w in ("compression", "closed")}


# (method, window, cycles); the per-cycle prior needs one call per cycle
CASES = [("ideal-gas-ivc", "compression", 400), ("mle", "compression", 200), ("mle", "closed", 80),
         ("ekf", "compression", 200), ("ukf", "compression", 200)]


def _run_case(matched, method, window, n, seed=1):
    spec, traces = matched
    th, p, mass = traces[window]
    rng = np.random.default_rng(seed)
    kw = {} if method == "ideal-gas-ivc" else {"window": window, "gas": "constant"}
    out = []
    for _ in range(n):
        pi = p + SIGMA * rng.standard_normal(p.size) + OFFSET_STD * rng.standard_normal()
        c = estimate((th, pi[None]), spec, SPEED, method=method,
                     prior_temperature=T_TRUE + T_STD * rng.standard_normal(), **kw)[0]
        assert c.ok, c.message
        out.append((c.mass, c.standard_error))
    m, se = np.array(out).T
    return m / mass - 1, (m - mass) / se


def _check_bias_and_coverage(rel_err, z):
    """Raises AssertionError for a biased estimate or a dishonest standard error."""
    assert abs(np.mean(rel_err)) < 0.02, f"mean relative error {np.mean(rel_err):+.4f}"
    assert abs(np.mean(z)) < 0.35, f"mean z {np.mean(z):+.3f}"
    assert 0.7 < np.std(z) < 1.4, f"std of z {np.std(z):.3f} (1 for an honest standard error)"
    assert 0.85 < np.mean(np.abs(z) < 1.96) <= 1.0, f"95 % coverage {np.mean(np.abs(z) < 1.96):.3f}"


@pytest.mark.parametrize("method,window,n", CASES)
def test_bias_and_coverage_on_a_matched_plant(matched, method, window, n):
    _check_bias_and_coverage(*_run_case(matched, method, window, n))


@pytest.mark.parametrize("method", ["ekf", "ukf"])
def test_filters_refuse_the_closed_window(matched, method):
    """Over the closed window the filters took the heat release from the mass and their
    standard error was ~16x too small (std of z 16, coverage 0.13 on this matched plant):
    they now refuse it and name the alternatives (tests/test_ekf.py, tests/test_ukf.py)."""
    spec, traces = matched
    th, p, _ = traces["closed"]
    with pytest.raises(ValueError, match="--window compression.*--method mle"):
        estimate((th, p[None]), spec, SPEED, method=method, window="closed", gas="constant")


@pytest.mark.parametrize("mass_factor,se_factor", [(1.05, 1.0), (1.0, 0.5)], ids=["mass+5%", "se/2"])
@pytest.mark.parametrize("method,window,n", CASES)
def test_the_statistical_check_catches_a_broken_estimator(matched, monkeypatch, method, window, n, mass_factor,
                                                          se_factor):
    """Mutation check: the estimator, patched to scale its masses by 1.05 or its standard
    errors by 1/2, must fail the bias-and-coverage check."""
    monkeypatch.setitem(est_mod.METHODS, method, mutated(est_mod.METHODS[method], mass_factor, se_factor))
    rel_err, z = _run_case(matched, method, window, n)
    with pytest.raises(AssertionError):
        _check_bias_and_coverage(rel_err, z)


@pytest.mark.slow
def test_hgo_bias_on_its_matched_plant(matched):
    """The observer's default (robust) configuration on the reduced model it is built on, 200
    noise realisations (5 Pa) of one trace: a 5 % mass bias fails it, and it now gives a finite
    standard error (the paper configuration, configuration="paper", gives NaN; tests/test_hgo.py)."""
    rel = _hgo_rel_errors(est_mod.METHODS["hgo"])
    assert abs(np.mean(rel)) < 0.02, np.mean(rel)
    assert np.all(np.isfinite(_HGO_SE)) and np.all(np.asarray(_HGO_SE) > 0)


_HGO_SE = []


def _hgo_rel_errors(fn):
    from enclosed_mass.models.reduced_model import simulate_reduced

    spec = load_engine()
    g, ht, gas = spec.geometry, spec.heat_transfer, spec.gas
    th = np.arange(-math.pi, math.pi + 1e-9, math.radians(0.2))
    closed = (th >= spec.valves.intake.closes - 1e-12) & (th <= spec.valves.exhaust.opens + 1e-12)
    sol = simulate_reduced(th[closed], 1.0e5, T_TRUE, g, 2000.0, gas.r, gas.cv, ht.k1, ht.k0, ht.wall_temperature)
    p = np.full(th.size, 1.0e5)
    p[closed] = sol.pressure
    rng = np.random.default_rng(4)
    res = fn(th, p[None, :] + 5.0 * rng.standard_normal((200, th.size)), spec, 2000.0)
    assert np.all(res.ok), res.status_counts()
    _HGO_SE[:] = list(res.standard_errors)
    return res.masses / sol.mass[0] - 1


@pytest.mark.slow
def test_hgo_bias_check_catches_a_5_percent_bias():
    rel = _hgo_rel_errors(mutated(est_mod.METHODS["hgo"], 1.05, 1.0))
    assert not abs(np.mean(rel)) < 0.02


@pytest.mark.slow
def test_reader_flagged_cycles_are_bad_input_and_cost_nothing_else(plant):
    """A cycle the reader flagged (spike, dropout, NaN outside the window) never reaches
    the estimator; the others get exactly what they get without it."""
    from enclosed_mass.io import PressureData

    spec, trace, s = plant
    p = _noisy(trace, 0.02e5, 4, seed=3)
    p[2, 10] = 1e6 * 1e5  # a 1e6 bar spike outside every window
    data = PressureData(trace.theta, p, cycle_ids=np.arange(4), source="test", convention="tdc0")
    assert data.cycle_problems[2] and not any(data.cycle_problems[i] for i in (0, 1, 3))
    for method in ("ideal-gas-ivc", "mle", "hgo"):
        res = estimate(data, spec, 3000.0, method=method)
        alone = estimate((trace.theta, p[[0, 1, 3]]), spec, 3000.0, method=method)
        assert len(res) == 4 and res.statuses[2] == "bad_input"
        assert "spike" in res[2].message and math.isnan(res.masses[2])
        np.testing.assert_array_equal(res.masses[[0, 1, 3]], alone.masses)
        if res.traces is not None:
            for key, arr in res.traces.items():
                if np.ndim(arr) == 2 and np.shape(arr)[0] == 4:
                    assert np.all(np.isnan(arr[2])), key


def test_pressure_in_bar_passed_as_pa_is_an_error(plant):
    spec, trace, _ = plant
    for method in ("mle", "ideal-gas-ivc"):
        with pytest.raises(ValueError, match="must be in Pa"):
            estimate((trace.theta, trace.pressure[None, :] / 1e5), spec, 3000.0, method=method)
    # a NaN or inf sample does not hide it (the largest finite sample decides)
    for bad in (np.nan, np.inf):
        p = trace.pressure[None, :] / 1e5
        p[0, 10] = bad
        with pytest.raises(ValueError, match="must be in Pa"):
            estimate((trace.theta, p), spec, 3000.0, method="mle")


def test_diagnostics_mapping_reads_fields_and_extras_as_its_dict():
    """A cycle's diagnostics read as the flat dict of ``as_dict``: fields, then extras (which
    win on a shared name); an unknown key, or ``extras`` itself, is a KeyError."""
    from enclosed_mass.estimators.base import KalmanDiagnostics

    d = KalmanDiagnostics(sigma=1.0, temperature_end=600.0, temperature_end_std=3.0, offset=math.nan,
                          offset_std=math.nan, extras={"heat_transfer_scale": 2.0, "sigma": 5.0})
    flat = d.as_dict()
    assert set(d) == set(flat) and len(d) == len(flat)
    for key, value in flat.items():
        assert d[key] == value or (math.isnan(d[key]) and math.isnan(value))
    assert d["sigma"] == 5.0
    for key in ("extras", "no such key"):
        with pytest.raises(KeyError):
            d[key]
    assert d.get("no such key", 7) == 7


def test_an_unpegged_level_is_counted_where_the_level_is_taken_as_absolute(plant):
    """ideal-gas-ivc takes the measured level as absolute: on the same cycles 0.1 bar low
    (unpegged, 17 % of the IVC pressure) its standard error counts the offset the compression's
    shape shows and covers the truth; on the pegged cycles nothing is added."""
    spec, trace, s = plant
    p = _noisy(trace, 0.02e5, 3)
    pegged = estimate((trace.theta, p), spec, 3000.0, method="ideal-gas-ivc")
    low = estimate((trace.theta, p - 0.1e5), spec, 3000.0, method="ideal-gas-ivc")
    for a, b in zip(pegged, low):
        assert "polytropic shape" not in a.message
        assert "polytropic shape" in b.message and b.standard_error > 2 * a.standard_error
        assert abs(a.mass - s.trapped_mass) < 2 * a.standard_error
        assert abs(b.mass - s.trapped_mass) < 2 * b.standard_error


def test_level_offset_recovers_a_polytropic_offset(paper_engine):
    from enclosed_mass.physics import geometry as geo
    from enclosed_mass.estimators.ideal_gas import level_offset

    g = paper_engine.geometry
    th = np.radians(np.arange(-180.0, 0.0, 0.5))
    v = geo.volume(th, g.bore, g.stroke, g.rod, g.compression_ratio)
    n = 1.0 + paper_engine.gas.r / paper_engine.gas.cv - 0.02
    p = 0.6e5 * (v.max() / v) ** n
    offset, std = level_offset(th, np.stack([p, p - 0.2e5]), paper_engine)
    assert offset[0] == pytest.approx(0.0, abs=10.0) and offset[1] == pytest.approx(0.2e5, rel=1e-6)
    assert np.all(std > 0)
    # data that do not reach IVC + 60 deg: no figure
    assert np.all(np.isnan(level_offset(th[:50], p[None, :50], paper_engine)[0]))


@pytest.mark.parametrize("method", ["mle", "ekf", "hgo", "ideal-gas-ivc"])
def test_every_method_refuses_a_level_the_engine_file_cannot_have(plant, method):
    """One plausibility rule for every method (issue 22, case 6): an engine file whose intake
    pressure is 8 bar for data at 0.6 bar at IVC (a wrong file, or a pressure unit off by 10)
    gives implausible_temperature with the figures, never ok."""
    spec, trace, _ = plant
    wrong = spec.replace(boundary=dataclasses.replace(spec.boundary, intake_pressure=8e5))
    kw = {} if method in ("ideal-gas-ivc", "hgo") else {"gas": "constant"}
    res = estimate((trace.theta, _noisy(trace, 0.02e5, 2)), wrong, 3000.0, method=method, **kw)
    for c in res:
        assert c.status == "implausible_temperature", (c.status, c.message)
        assert "x the engine file's intake pressure" in c.message
