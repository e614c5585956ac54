"""Mismatch bench: it runs, reports every method and condition, and no estimator raises on its traces."""

import json
import math

import numpy as np
import pytest

pytest.importorskip("cantera")

from enclosed_mass.estimators import STATUSES, CycleEstimate
from enclosed_mass.studies import mismatch as mm
from enclosed_mass.studies.harness import run_estimator


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("mismatch")
    return out, mm.run_mismatch_bench(out, quick=True, n_cycles=4, progress=False)


@pytest.mark.slow
def test_quick_bench_reports_every_method_and_condition(quick):
    tmp_path, res = quick
    report = (tmp_path / "report.md").read_text()
    saved = json.loads((tmp_path / "results.json").read_text())
    names = [c.name for c in mm.conditions(quick=True)]
    assert [r["condition"]["name"] for r in saved["records"]] == names
    for rec in res["records"]:
        assert rec["condition"]["name"] in report
        assert set(rec["methods"]) == {m.name for m in mm.METHODS}
        for name, r in rec["methods"].items():
            assert f"| {name} |" in report
            assert sum(r["status"].values()) == 4
            assert set(r["status"]) <= set(STATUSES), (rec["condition"]["name"], name, r["exceptions"])
            assert r["bound"] is None or r["bound"] > 0
    assert "## Issue 8 targets" in report and mm.target_summary(res) in report


@pytest.mark.slow
def test_no_confident_wrong_number_from_mle_or_ideal_gas_on_the_quick_bench(quick):
    """Confident wrong = ok, |error| > 10 % and > 3 standard errors: none from the mle (both
    windows) or the ideal-gas estimate; every non-ok cycle of every method says why."""
    _, res = quick
    for rec in res["records"]:
        for name in mm.ZERO_WRONG_METHODS:
            r = rec["methods"][name]
            e, s = np.array(r["errors"]), np.array(r["standard_errors"])
            assert not np.any((np.abs(e) > 0.10) & (np.abs(e) > 3 * s)), (rec["condition"]["name"], name, e, s)
        for name, r in rec["methods"].items():
            assert r["without_reason"] == 0, (rec["condition"]["name"], name)
    default = mm.default_bench_method()
    start = [rec for rec in res["records"] if rec["condition"]["start_at_ivc"]]
    assert start and all(rec["methods"][default]["n_ok"] == rec["methods"][default]["n"] for rec in start)


def test_mle_error_bar_covers_every_mismatch_at_once():
    """40 cycles of the bench's 'all at once' condition (CR, heat law, wall, blow-by, gamma, phase,
    pegging and prior bias together, 1 deg data): the default's 95 % intervals cover 85-100 %
    of the cycles and the z-scores' RMS is 0.5-1.3 (a standard error 2x too small gives ~1.5 or
    more, 2x too large ~0.4), and its RMS error stays below 5 %."""
    cond = {c.name: c for c in mm.conditions()}["all at once"]
    tr = mm.condition_traces(cond, 40, seed=17)
    z, err = [], []
    for i in range(40):
        (c, msg), = run_estimator("mle", "compression", tr["theta"], tr["pressure"][i], tr["spec"], cond.speed_rpm,
                                     prior_temperature=float(tr["priors"][i]))
        assert c is not None, msg
        if c.ok:
            err.append(c.mass / tr["truth"] - 1)
            z.append((c.mass - tr["truth"]) / c.standard_error)
    z, err = np.array(z), np.array(err)
    assert z.size >= 38
    assert 0.85 <= np.mean(np.abs(z) < 1.96) <= 1.0
    assert 0.5 <= np.sqrt(np.mean(z**2)) <= 1.3, np.sqrt(np.mean(z**2))
    assert np.sqrt(np.mean(err**2)) < 0.05


def test_filtered_data_are_flagged_and_white_data_are_not():
    conds = {c.name: c for c in mm.conditions()}
    for name, filtered in (("moving average 5 pt", True), ("Butterworth 5 kHz", True), ("nominal, gas matched", False)):
        tr = mm.condition_traces(conds[name], 3, seed=5)
        for i in range(3):
            (c, _), = run_estimator("mle", "compression", tr["theta"], tr["pressure"][i], tr["spec"], 3000.0,
                                       prior_temperature=float(tr["priors"][i]))
            assert bool(c.diagnostics["filtered"]) == filtered, (name, c.diagnostics["difference_lag1"])
            assert ("filtered" in c.message) == filtered
            if c.ok:
                assert abs(c.mass / tr["truth"] - 1) < max(0.10, 3 * c.standard_error / tr["truth"])


@pytest.mark.slow
def test_every_estimator_gives_a_number_or_a_status_on_every_full_bench_trace():
    failures = []
    for k, cond in enumerate(mm.conditions(quick=False)):
        tr = mm.condition_traces(cond, 1, seed=k)
        for m in mm.METHODS:
            (c, msg), = run_estimator(m.method, m.window, tr["theta"], tr["pressure"][0], tr["spec"],
                                         cond.speed_rpm, prior_temperature=float(tr["priors"][0]), **m.options)
            if c is None:
                failures.append((cond.name, m.name, msg))
            elif c.ok:
                assert math.isfinite(c.mass) and c.mass > 0
            else:
                assert c.status in STATUSES and c.status != "ok"
    assert failures == []


def test_conditions_carry_their_declared_mismatch():
    conds = {c.name: c for c in mm.conditions()}
    tr = mm.condition_traces(conds["CR file -0.5 (plant 10.3)"], 1, seed=0)
    assert tr["plant"].compression_ratio == pytest.approx(10.3)
    assert tr["spec"].geometry.compression_ratio == pytest.approx(9.8)
    nominal = mm.condition_traces(conds["nominal, gas matched"], 400, seed=1)
    g0 = 1 + nominal["spec"].gas.r / nominal["spec"].gas.cv
    g1 = mm.condition_traces(conds["gamma +2 %"], 1, seed=0)["spec"]
    assert 1 + g1.gas.r / g1.gas.cv == pytest.approx(1.02 * g0, rel=1e-12)
    # the nominal prior is unbiased with the stated 15 K spread; the biased one is +15 K off
    d = nominal["priors"] - nominal["temperature_ivc"]
    assert abs(d.mean()) < 3 * 15 / math.sqrt(400) and np.std(d) == pytest.approx(15.0, rel=0.15)
    hot = mm.condition_traces(conds["T prior +15 K"], 400, seed=1)
    assert (hot["priors"] - hot["temperature_ivc"]).mean() == pytest.approx(15.0, abs=3 * 15 / math.sqrt(400))
    # the plant's IMEP is the condition's target, the noise is in the traces
    assert nominal["imep"] == pytest.approx(6e5, rel=0.02)
    start = mm.condition_traces(conds["starts at IVC, 1 deg"], 1, seed=0)
    assert start["theta"][0] == pytest.approx(start["plant"].ivc) and np.allclose(np.diff(start["theta"]),
                                                                                  math.radians(1.0))


def _cycle(mass, se, status="ok"):
    return CycleEstimate(mass if status == "ok" else math.nan, se, status, 330.0, 0.0, (0.0, 1.0), "x")


def test_metrics_definitions():
    truth = 1.0
    cycles = [(_cycle(1.2, 0.05), ""),   # 20 % off, 4 SE: confident wrong
              (_cycle(1.2, 0.10), ""),   # 20 % off, 2 SE: wrong but not confident
              (_cycle(1.05, 0.01), ""),  # 5 % off by 5 SE but < 10 %: not counted
              (_cycle(1.0, 0.02), ""),
              (_cycle(math.nan, math.nan, "diverged"), ""),
              (None, "ValueError: boom")]
    r = mm.metrics(truth, cycles)
    assert r["n"] == 6 and r["n_ok"] == 4
    assert r["status"] == {"ok": 4, "diverged": 1, "exception": 1}
    assert r["confident_wrong"] == 1
    assert r["bias"] == pytest.approx((0.2 + 0.2 + 0.05 + 0.0) / 4)
    assert r["rms"] == pytest.approx(math.sqrt((0.04 + 0.04 + 0.0025) / 4))
    # within 1.96 SE: only the exact one (0.2 > 1.96 * 0.1, 0.05 > 1.96 * 0.01)
    assert r["coverage"] == pytest.approx(1 / 4)
    assert r["exceptions"] == ["ValueError: boom"]


def test_meets_target_definition():
    base = dict(n=40, n_ok=40, rms=0.04, coverage=0.95, confident_wrong=0, bound=0.03)
    assert mm.meets_target(base)
    assert not mm.meets_target({**base, "rms": 0.06})
    assert mm.meets_target({**base, "rms": 0.06, "bound": 0.055})  # within 1.2x a bound above 4 %
    assert not mm.meets_target({**base, "coverage": 0.99})  # over-wide error bars miss the target too
    assert not mm.meets_target({**base, "confident_wrong": 1})
    assert not mm.meets_target({**base, "n_ok": 39})
    assert not mm.meets_target({**base, "rms": None})


def test_meets_target_without_coverage():
    base = dict(n=40, n_ok=40, rms=0.04, coverage=1.0, confident_wrong=0, bound=0.03)
    assert not mm.meets_target(base) and mm.meets_target(base, coverage=False)
    assert not mm.meets_target({**base, "rms": 0.06}, coverage=False)


def test_description_draws_have_the_declared_spread():
    from enclosed_mass.models.description import load_engine

    u = load_engine(mm.ENGINE).uncertainty
    d = mm.draw_description(u, 4000, np.random.default_rng(3))
    tol = 4 * math.sqrt(2 / 4000)  # 4 sigma of a sample std, relative
    for key, sd in (("compression_ratio", u.compression_ratio), ("tdc_phase", u.tdc_phase),
                    ("wall_temperature", u.wall_temperature), ("offset", u.pegging)):
        assert abs(d[key].mean()) < 4 * sd / math.sqrt(4000), key
        assert np.std(d[key]) == pytest.approx(sd, rel=tol), key
    assert np.std(d["cv_scale"]) == pytest.approx(u.cv_level, rel=tol)
    assert np.std(d["heat_scale"]) == pytest.approx(u.heat_transfer_scale, rel=tol)
    # independent draws: no correlation between quantities
    z = np.array([d[k] for k in ("compression_ratio", "tdc_phase", "cv_scale", "heat_scale", "wall_temperature",
                                 "offset")])
    c = np.corrcoef(z)
    assert np.all(np.abs(c[np.triu_indices(6, 1)]) < 0.07)


def test_drawn_condition_builds_each_cycle_from_its_draws():
    """Each cycle's truth is its drawn plant's trapped mass (p/R (V_IVC(CR)/T + V_cr/T_w), an
    independent formula), and its data carry its drawn pegging offset (the level before IVC)."""
    from enclosed_mass.studies.plants import kinematics, make_charge

    cond = next(c for c in mm.conditions() if c.drawn and not c.plant)
    tr = mm.condition_traces(cond, 4, seed=9)
    d, pr = tr["draws"], tr["plant"]
    r = make_charge().gas_constant(pr.residual_fraction)
    for i in range(4):
        cr = pr.compression_ratio + d["compression_ratio"][i]
        v = kinematics.cylinder_volume(pr.ivc, pr.bore, pr.stroke, pr.rod, cr)
        m = pr.pressure_ivc / r * (v / pr.temperature_ivc + pr.crevice_volume / (pr.wall_temperature
                                                                                 + d["wall_temperature"][i]))
        assert tr["truths"][i] == pytest.approx(m, rel=1e-9)
        before = tr["theta"] < pr.ivc - math.radians(1.0)
        level = tr["pressure"][i][before].mean() - pr.pressure_ivc
        assert level == pytest.approx(d["offset"][i], abs=0.02e5)
    assert np.ptp(tr["truths"]) > 0


@pytest.mark.slow
def test_default_error_bar_is_honest_on_the_drawn_description():
    """80 cycles of the drawn description (every declared quantity drawn per cycle): the default's
    z-scores have an RMS of 0.7-1.25 (a standard error 2x too large gives ~0.45, 2x too small ~1.7)
    and its 95 % intervals cover 85-100 %."""
    cond = next(c for c in mm.conditions() if c.drawn and not c.plant)
    tr = mm.condition_traces(cond, 80, seed=23)
    z = []
    for i in range(80):
        (c, msg), = run_estimator("mle", "compression", tr["theta"], tr["pressure"][i], tr["spec"], cond.speed_rpm,
                                     prior_temperature=float(tr["priors"][i]), unknowns="offset+heat")
        assert c is not None, msg
        assert c.ok or c.message
        if c.ok:
            z.append((c.mass - tr["truths"][i]) / c.standard_error)
    z = np.array(z)
    # the others are model_misfit with a reason (a heat-transfer scale pinned on its upper bound)
    assert z.size >= 60
    assert 0.7 <= np.sqrt(np.mean(z**2)) <= 1.25, np.sqrt(np.mean(z**2))
    assert 0.85 <= np.mean(np.abs(z) < 1.96)


@pytest.fixture(scope="module")
def diagnosis():
    return mm.budget_diagnosis(n_cycles=10, methods=("mle-compression",))


@pytest.mark.parametrize("quantity", ["compression_ratio", "tdc_phase", "cv_level", "wall_temperature"])
def test_budget_term_matches_the_plant(diagnosis, quantity):
    """The default's budget term of each declared quantity is within 0.67-1.5x the mass shift a
    one-sigma change of it causes on the independent plant (same noise, both signs)."""
    row = next(r for r in diagnosis["rows"] if r["quantity"] == quantity)
    assert row["n"] == 10
    assert abs(row["plant"]) > 3 * row["plant_se"]
    assert 0.67 <= row["budget"] / abs(row["plant"]) <= 1.5, row


def test_fitted_quantities_have_no_budget_term_and_no_plant_shift(diagnosis):
    for q in ("heat_transfer_scale", "pegging"):
        row = next(r for r in diagnosis["rows"] if r["quantity"] == q)
        assert row["budget"] == 0.0
        assert abs(row["plant"]) < 0.003, row  # the fit estimates them: 30 % heat, 0.05 bar move the mass < 0.3 %


def test_bench_runs_only_the_chosen_groups_and_methods(tmp_path):
    res = mm.run_mismatch_bench(tmp_path, quick=True, n_cycles=2, progress=False, groups=["nominal"],
                                methods=["ideal-gas-ivc"])
    assert [r["condition"]["group"] for r in res["records"]] == ["nominal", "nominal"]
    assert all(set(r["methods"]) == {"ideal-gas-ivc"} for r in res["records"])
    assert res["budget_diagnosis"]["rows"] == []
    assert "only the groups nominal" in (tmp_path / "report.md").read_text()
    with pytest.raises(ValueError, match="no condition"):
        mm.run_mismatch_bench(tmp_path, quick=True, groups=["no such group"], progress=False)
    with pytest.raises(ValueError, match="unknown method"):
        mm.run_mismatch_bench(tmp_path, quick=True, methods=["mle"], progress=False)
