"""Reproduction of the paper's Section V: files, summary keys, matched accuracy, honest mismatch.

One run at 0.2 CAD (both cases matched, the honest configurations for Case 1 only) is shared
by the tests (module fixture); it takes a few seconds.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from enclosed_mass.studies.reproduce import (
    CASES,
    CONFIGURATIONS,
    MATCHED,
    cad_to_ms,
    reproduce_paper,
    settling_index,
)

RES_DEG = 0.2
FIGURES = [
    f"{c}_{q}.png" for c in ("case1", "case2") for q in ("pressure", "temperature", "mass", "mass_error")
] + ["fig1_pressure.png"]
ROW_KEYS = {
    "case", "configuration", "plant", "observer", "speed_rpm", "true_mass_mg", "mass_at_it_mg",
    "error_at_it_pct", "mass_before_evo_mg", "error_before_evo_pct", "compression", "closed",
    "estimator", "lambda_per_s", "K0", "h_lambda", "status", "meets_target_at_it",
}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    summary = reproduce_paper(out, resolution_deg=RES_DEG, progress=False, honest_cases=("case1",))
    return out, summary


@pytest.mark.slow
def test_files_exist(run):
    out, summary = run
    for name in FIGURES + ["summary.json", "summary.md"]:
        f = out / name
        assert f.is_file() and f.stat().st_size > 0, name
    for name in FIGURES:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    assert sorted(summary["figures"]) == sorted(FIGURES)


@pytest.mark.slow
def test_summary_json_keys_and_roundtrip(run):
    out, summary = run
    data = json.loads((out / "summary.json").read_text())
    assert data == json.loads(json.dumps(summary))
    for key in ("engine", "resolution_deg", "observer", "cases", "results", "rows", "checks",
                "figures", "conclusions"):
        assert key in data, key
    assert data["resolution_deg"] == RES_DEG
    assert set(data["results"]) == {"case1", "case2"}
    assert set(data["results"]["case1"]) == {c.key for c in CONFIGURATIONS}
    assert set(data["results"]["case2"]) == {MATCHED}
    for row in data["rows"]:
        assert ROW_KEYS <= set(row), ROW_KEYS - set(row)
        assert {"settling_cad", "settling_ms"} <= set(row["compression"])
        assert {"compression", "closed"} <= set(row["estimator"])
    # the paper's cases, angles converted from its 0..720 convention (firing TDC at 360)
    assert data["cases"]["case1"]["ignition_deg"] == pytest.approx(-5.0)
    assert data["cases"]["case2"]["ignition_deg"] == pytest.approx(-25.0)
    for c in CASES:
        r = data["results"][c.key][MATCHED]
        assert r["speed_rpm"] == c.speed_rpm
        assert r["imep_net_bar"] == pytest.approx(c.imep * 1e-5, rel=1e-3)


@pytest.mark.slow
def test_matched_meets_one_percent(run):
    _, summary = run
    for c in CASES:
        r = summary["results"][c.key][MATCHED]
        assert r["status"] == {"compression": "ok", "closed": "ok"}
        assert abs(r["error_at_it_pct"]) < 1.0
        assert abs(r["error_before_evo_pct"]) < 1.0
        assert r["meets_target_at_it"] is True
        assert summary["checks"][f"{c.key}_matched_below_1pct_at_it"] is True
        # the estimate settles within 1 % of the true mass well before IT
        assert r["compression"]["settling_cad"] is not None
        assert r["compression"]["settling_cad"] < 30.0
        # the plant keeps its mass over the closed phase (the reference is meaningful)
        assert r["plant_closed_mass_drift_pct"] < 1e-6


@pytest.mark.slow
def test_settling_ms_is_computed_from_speed(run):
    _, summary = run
    n_checked = 0
    for r in summary["rows"]:
        n = r["speed_rpm"]
        for s in (r["compression"], r["closed"]):
            if s["settling_cad"] is None:
                assert s["settling_ms"] is None
                continue
            assert s["settling_ms"] == pytest.approx(s["settling_cad"] / (6.0 * n) * 1000.0, rel=1e-6)
            n_checked += 1
        for e in r["estimator"].values():
            if e["settled_cad_after_ivc"] is not None:
                assert e["settled_ms"] == pytest.approx(
                    e["settled_cad_after_ivc"] / (6.0 * n) * 1000.0, rel=1e-6)
        # h * lambda from the speed and resolution
        h = math.radians(RES_DEG) / (2 * math.pi * n / 60.0)
        assert r["h_lambda"] == pytest.approx(h * r["lambda_per_s"], rel=1e-6)
        assert r["h_lambda"] <= 0.5
    assert n_checked >= 2
    assert cad_to_ms(12.0, 2000.0) == pytest.approx(1.0)


@pytest.mark.slow
def test_honest_woschni_plant_error_is_reported_and_larger(run):
    # measured at 0.1 CAD: about +44 % at IT and -5 % before EVO (Case 1); the test does not
    # pin these numbers, only that they are reported and exceed the matched error
    _, summary = run
    matched = summary["results"]["case1"][MATCHED]
    for key in ("woschni", "variable-reduced", "variable-woschni"):
        r = summary["results"]["case1"][key]
        assert r["error_at_it_pct"] is not None and math.isfinite(r["error_at_it_pct"])
        assert abs(r["error_at_it_pct"]) > abs(matched["error_at_it_pct"])
        assert r["true_mass_mg"] > 0
    w = summary["results"]["case1"]["woschni"]
    assert w["plant"] == {"heat_transfer": "woschni", "gas": "constant"}
    assert w["error_before_evo_pct"] is not None and math.isfinite(w["error_before_evo_pct"])


@pytest.mark.slow
def test_markdown_table_and_conclusions(run):
    out, summary = run
    md = (out / "summary.md").read_text()
    assert "| case | configuration |" in md
    assert "## What this shows" in md
    assert "met in every case" in md
    n_rows = sum(1 for line in md.splitlines() if line.startswith("| case1 ") or line.startswith("| case2 "))
    assert n_rows == len(summary["rows"]) == 5
    assert summary["conclusions"] in md


def test_settling_index():
    m = np.array([1.5, 1.2, 0.995, 1.02, 1.005, 1.0, 0.999])
    assert settling_index(m, 1.0) == 4
    assert settling_index(np.array([1.0, 1.0, np.nan]), 1.0) is None
    assert settling_index(np.array([1.0, np.nan, 1.0]), 1.0) == 2
    assert settling_index(np.ones(3), 1.0) == 0


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="unknown case"):
        reproduce_paper(tmp_path, cases=("case3",), progress=False)
    with pytest.raises(ValueError, match="honest case"):
        reproduce_paper(tmp_path, cases=("case1",), honest_cases=("case2",), progress=False)
    with pytest.raises(ValueError, match="h\\*lambda"):
        reproduce_paper(tmp_path, resolution_deg=1.0, lam=1e6, cases=("case1",),
                        honest_cases=(), figures=False, progress=False)
