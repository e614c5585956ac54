"""Real measured data study (Yanmar L100V): internal consistency of the quick run.

The data lives outside the project (``<repo>/../shared/data/yanmar-l100v``); the tests
skip cleanly when it is absent. They check bookkeeping (the statistics are recomputed from
the per-cycle masses the study returns), that the corrections are the calibration of the
motored file and reach the estimator, and that given or failed corrections are handled
explicitly.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from enclosed_mass.estimators import STATUSES
from enclosed_mass.studies.realdata import (
    VARIANTS,
    airflow_reference,
    cycle_statistics,
    default_data_dir,
    real_data_markdown,
    real_data_study,
)

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "yanmar-l100v"


@pytest.fixture(scope="module")
def study():
    if not (DATA / "motored.txt").is_file():
        pytest.skip(f"measured data absent: {DATA}")
    return real_data_study(DATA, quick=True, progress=False)


def _entries(result):
    for fname, f in result["files"].items():
        for variant, entries in f["variants"].items():
            for e in entries:
                yield fname, variant, e


def test_default_data_dir_is_next_to_the_repo():
    assert default_data_dir() == DATA


def test_missing_data_is_an_error(tmp_path):
    with pytest.raises(FileNotFoundError):
        real_data_study(tmp_path, quick=True, progress=False)


def test_cycle_statistics_ok_cycles_only():
    m = np.array([1.0, 2.0, np.nan, 3.0])
    se = np.array([0.5, 0.5, np.nan, np.nan])
    st = ["ok", "ok", "diverged", "ok"]
    s = cycle_statistics(m, se, st)
    assert s["n_ok"] == 3 and s["status_counts"]["diverged"] == 1
    assert s["mean_mass_kg"] == pytest.approx(2.0)
    assert s["cov"] == pytest.approx(1.0 / 2.0)
    assert s["mean_se_kg"] == pytest.approx(0.5)
    assert s["se_over_scatter"] == pytest.approx(0.5)
    none = cycle_statistics([math.nan], [math.nan], ["not_settled"])
    assert none["mean_mass_kg"] is None and none["cov"] is None


def test_airflow_reference():
    ref = airflow_reference()
    # 0.005814897 kg/s at 1799.9 rpm, four stroke: about 0.388 g per cycle
    assert ref["air_kg"] == pytest.approx(0.005814897 * 120 / 1799.9)
    assert ref["trapped_fired_kg"] > ref["air_kg"] and ref["trapped_motored_kg"] > ref["air_kg"]
    assert ref["air_mg"] == pytest.approx(ref["air_kg"] * 1e6)


@pytest.mark.slow
def test_quick_study_is_json_serialisable(study):
    text = json.dumps(study, allow_nan=False)
    assert json.loads(text)["quick"] is True


@pytest.mark.slow
def test_quick_study_shape(study):
    assert set(study["files"]) >= {"motored"}
    assert study["variants"] == list(VARIANTS)
    for fname, f in study["files"].items():
        assert study["cycles"][fname] == 10
        for variant in VARIANTS:
            keys = [e["key"] for e in f["variants"][variant]]
            assert keys == study["configurations"]


@pytest.mark.slow
def test_statistics_consistent_with_per_cycle_masses(study):
    for fname, _variant, e in _entries(study):
        n = study["cycles"][fname]
        assert e["n_cycles"] == n == len(e["masses_kg"]) == len(e["statuses"])
        counts = e["status_counts"]
        assert set(counts) <= set(STATUSES)
        assert sum(counts.values()) == n
        assert counts["ok"] == e["n_ok"] == sum(s == "ok" for s in e["statuses"])
        m = np.array([np.nan if v is None else v for v in e["masses_kg"]])
        ok = np.array([s == "ok" for s in e["statuses"]])
        # a failed cycle never yields a number
        assert np.all(np.isnan(m[~ok]))
        assert np.all(np.isfinite(m[ok]))
        if e["n_ok"]:
            assert e["mean_mass_kg"] == pytest.approx(np.mean(m[ok]), rel=1e-12)
            assert e["mean_mass_mg"] == pytest.approx(e["mean_mass_kg"] * 1e6)
            assert e["ratio_to_airflow"] == pytest.approx(e["mean_mass_kg"] / study["reference"]["air_kg"])
        else:
            assert e["mean_mass_kg"] is None
        if e["n_ok"] > 1:
            std = np.std(m[ok], ddof=1)
            assert e["std_mass_kg"] == pytest.approx(std, rel=1e-9)
            assert e["cov"] == pytest.approx(std / np.mean(m[ok]), rel=1e-9)
            assert e["cov_percent"] == pytest.approx(e["cov"] * 100)
        se = np.array([np.nan if v is None else v for v in e["standard_errors_kg"]])
        if e["mean_se_kg"] is not None:
            assert e["mean_se_kg"] == pytest.approx(np.nanmean(se[ok]), rel=1e-12)
        assert e["runtime_per_cycle_s"] > 0
        assert e["masses_mg"] == [None if v is None else v * 1e6 for v in e["masses_kg"]]


@pytest.mark.slow
def test_failures_are_flagged(study):
    for _, _, e in _entries(study):
        failed = e["n_ok"] < e["n_cycles"]
        assert failed == any(f.startswith("failed cycles") for f in e["flags"])
        assert sum(e["failure_reasons"].values()) == e["n_cycles"] - e["n_ok"]
        r = e["se_over_scatter"]
        assert ("overconfident SE" in e["flags"]) == (r is not None and r < 0.5)


@pytest.mark.slow
def test_corrections_are_the_calibration_of_the_motored_file(study):
    """The study's corrections fit the motored mean cycle (checked here, independently of the fit)."""
    from enclosed_mass.models.description import load_engine
    from enclosed_mass.studies.validation import (closed_phase_figures, mean_cycle, motored_cycle_deg,
                                                  read_multicycle_text, spec_with)

    spec = load_engine("yanmar-l100v")
    theta, cycles = read_multicycle_text(DATA / "motored.txt")
    pm = mean_cycle(cycles)
    ivc, evo = math.degrees(spec.valves.intake.closes), math.degrees(spec.valves.exhaust.opens)
    for gas in ("constant", "variable"):
        c = study["corrections"][gas]
        assert c["cycles"] == cycles.shape[1]  # the whole file, not the quick run's 10 cycles
        th0, p0 = motored_cycle_deg(spec, 1800.0, intake_pressure=101325.0, gas=gas)
        nominal = closed_phase_figures(theta, pm, th0, p0, ivc, evo)
        th, p = motored_cycle_deg(spec_with(spec, compression_ratio=c["compression_ratio"]), 1800.0,
                                  intake_pressure=101325.0, gas=gas)
        fitted = closed_phase_figures(theta, pm, th, p, ivc, evo, shift=c["shift_deg"])
        assert nominal.peak_error > 0.10, gas  # the stated engine misses the peak by > 10 %
        assert abs(fitted.peak_error) < 0.01, gas
        assert fitted.rms < 0.2 * nominal.rms, gas
        assert fitted.rms == pytest.approx(c["rms_Pa"], rel=1e-6)


@pytest.mark.slow
def test_corrected_variants_reach_the_estimator(study):
    """The corrected variant's masses are those of the shifted data on the corrected engine."""
    from enclosed_mass.models.description import load_engine
    from enclosed_mass.estimators import estimate
    from enclosed_mass.io import read_pressure
    from enclosed_mass.preprocessing import shift_phase
    from enclosed_mass.studies.validation import spec_with

    spec = load_engine("yanmar-l100v")
    data = read_pressure(DATA / "motored.txt")
    f = study["files"]["motored"]
    by_variant = {v: next(e for e in f["variants"][v] if e["key"] == "ideal-gas-ivc") for v in ("nominal", "corrected")}
    c = study["corrections"][by_variant["corrected"]["gas"]]
    th, p = shift_phase(data.theta, data.pressure[:10], math.radians(c["shift_deg"]))
    direct = estimate((th, p), spec_with(spec, compression_ratio=c["compression_ratio"]), f["speed_rpm"],
                      method="ideal-gas-ivc", gas=by_variant["corrected"]["gas"])
    assert by_variant["corrected"]["masses_kg"] == pytest.approx(list(direct.masses), rel=1e-12)
    assert by_variant["nominal"]["applied"]["shift_deg"] == 0.0
    # not vacuous: the nominal variant gives other masses (larger clearance volume, earlier samples)
    ratio = by_variant["corrected"]["mean_mass_kg"] / by_variant["nominal"]["mean_mass_kg"]
    assert abs(ratio - 1.0) > 0.002


def test_given_corrections_are_used_and_checked():
    if not (DATA / "motored.txt").is_file():
        pytest.skip(f"measured data absent: {DATA}")
    given = {"constant": {"compression_ratio": 19.0, "shift_deg": 1.0},
             "variable": {"compression_ratio": 19.5, "shift_deg": 1.5}}
    r = real_data_study(DATA, cycles=2, configurations=["ideal-gas-ivc"], variants=("corrected",),
                        corrections=given, progress=False)
    assert r["corrections"]["constant"] == {**given["constant"], "source": "given"}
    e = r["files"]["motored"]["variants"]["corrected"][0]
    assert e["applied"]["compression_ratio"] == 19.0 and e["applied"]["shift_deg"] == 1.0
    with pytest.raises(ValueError, match="variable"):
        real_data_study(DATA, cycles=2, corrections={"constant": given["constant"]}, progress=False)
    with pytest.raises(ValueError, match="compression ratio"):
        real_data_study(DATA, cycles=2, corrections={**given, "variable": {"compression_ratio": 0.5,
                                                                            "shift_deg": 0.0}}, progress=False)


def test_failed_calibration_is_an_error_not_a_default(monkeypatch):
    if not (DATA / "motored.txt").is_file():
        pytest.skip(f"measured data absent: {DATA}")
    from enclosed_mass.studies import validation

    def broken(*args, **kwargs):
        raise ValueError("no convergence")

    monkeypatch.setattr(validation, "calibrate_motored_engine", broken)
    with pytest.raises(RuntimeError, match="calibration of the motored file failed.*no convergence"):
        real_data_study(DATA, cycles=2, configurations=["ideal-gas-ivc"], progress=False)


@pytest.mark.slow
def test_markdown_holds_the_tables(study):
    md = real_data_markdown(study)
    assert md.startswith("## Real measured data")
    assert "| configuration | variant | ok/N | mean [mg] | CoV [%]" in md
    assert "### Findings" in md
    for _fname, _variant, e in _entries(study):
        assert f"| {e['label']}" in md
    rows = [ln for ln in md.splitlines() if ln.startswith("| ") and "configuration" not in ln]
    n_entries = sum(1 for _ in _entries(study))
    assert len(rows) == n_entries
    # every row has the same number of cells as the header
    ncols = md.splitlines()[[i for i, ln in enumerate(md.splitlines()) if ln.startswith("| configuration")][0]].count("|")
    assert all(r.count("|") == ncols for r in rows)
    assert f"{study['reference']['air_mg']:.1f} mg" in md


@pytest.mark.slow
def test_custom_fired_window_and_subsets():
    if not (DATA / "motored.txt").is_file():
        pytest.skip(f"measured data absent: {DATA}")
    r = real_data_study(DATA, cycles=3, configurations=["mle-oh-c"], variants=("nominal",),
                        fired_window=(math.radians(-122.0), math.radians(-35.0)), progress=False)
    assert r["cycles"]["motored"] == 3 and r["configurations"] == ["mle-oh-c"]
    if "fired" in r["files"]:
        assert r["files"]["fired"]["window_deg"] == pytest.approx([-122.0, -35.0])
    assert r["files"]["motored"]["window_deg"] == pytest.approx([-122.0, -9.6])
    with pytest.raises(ValueError):
        real_data_study(DATA, cycles=2, configurations=["nope"], progress=False)
