"""The quick benchmark runs, and its report is internally consistent (not its values)."""

import json
import math

import numpy as np
import pytest

from enclosed_mass.cli import main
from enclosed_mass.study import conditions, metrics, run_condition


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    assert main(["benchmark", "--quick", "--out", str(out), "--workers", "1", "--data", str(out / "none")]) == 0
    return out, json.loads((out / "results.json").read_text())


def test_files_written(quick_report):
    out, res = quick_report
    for f in ("report.md", "results.json", "noise.png", "sensitivity.png"):
        assert (out / f).stat().st_size > 1000
    text = (out / "report.md").read_text()
    assert "Cramer-Rao" in text and "| condition | estimator |" in text


def test_metrics_follow_from_the_recorded_estimates(quick_report):
    _, res = quick_report
    for rec in res["conditions"]:
        truth = rec["true_mass"]
        for name, r in rec["estimators"].items():
            m = np.array([np.nan if v is None else v for v in r["mass"]], dtype=float)
            se = np.array([np.nan if v is None else v for v in r["standard_error"]], dtype=float)
            got = rec["metrics"][name]
            ok = np.isfinite(m)
            assert got["n_ok"] == ok.sum()
            assert sum(got["statuses"].values()) == len(m)
            if ok.any():
                err = (m[ok] - truth) / truth
                assert got["rmse"] == pytest.approx(np.sqrt(np.mean(err**2)), rel=1e-9)
                assert got["bias"] == pytest.approx(np.mean(err), rel=1e-9, abs=1e-15)
            has = ok & np.isfinite(se)
            if has.any():
                cover = np.mean(np.abs(m[has] - truth) <= 1.96 * se[has])
                assert got["coverage"] == pytest.approx(cover)
            if got["ratio"] is not None:
                assert got["ratio"] == pytest.approx(got["rmse"] / got["bound"], rel=1e-9)


def test_bound_below_every_rmse_within_monte_carlo_error(quick_report):
    _, res = quick_report
    for rec in res["conditions"]:
        for name, m in rec["metrics"].items():
            if m["rmse"] is None or m["bound"] is None or m["n_ok"] < 3:
                continue
            # chi-square spread of an RMSE from n samples: generous 3-sigma band
            slack = 1 - 3 / math.sqrt(2 * m["n_ok"])
            assert m["rmse"] >= max(slack, 0.0) * m["bound"], (rec["condition"]["name"], name)


def test_bound_table_orders_information_sets(quick_report):
    _, res = quick_report
    rows = {(b["window"], b["gas"], b["unknowns"]): b for b in res["bounds"]}
    for window in ("compression", "closed"):
        for gas in ("constant", "variable"):
            a = rows[(window, gas, "state")]["relative"]
            b = rows[(window, gas, "offset")]["relative"]
            c = rows[(window, gas, "offset+heat")]["relative"]
            assert a <= b * (1 + 1e-9) <= c * (1 + 1e-9)
            assert rows[(window, gas, "offset+heat")]["relative_with_prior"] <= c


def test_seeded_and_reproducible():
    cond = conditions(quick=True)[1]
    from enclosed_mass.study import ESTIMATORS

    a = run_condition(cond, 1, 2, estimators=ESTIMATORS[1:3])
    b = run_condition(cond, 1, 2, estimators=ESTIMATORS[1:3])
    assert a["estimators"]["ekf"]["mass"] == b["estimators"]["ekf"]["mass"]
    assert metrics(a)["ekf"]["rmse"] == metrics(b)["ekf"]["rmse"]
