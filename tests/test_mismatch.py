"""Mismatch bench: it runs, reports every method and condition, and no estimator raises on its traces."""

import json
import math

import numpy as np
import pytest

pytest.importorskip("cantera")

from enclosed_mass.estimators import STATUSES, CycleEstimate
from enclosed_mass.studies import mismatch as mm


def test_quick_bench_reports_every_method_and_condition(tmp_path):
    res = mm.run_mismatch_bench(tmp_path, quick=True, n_cycles=2, progress=False)
    report = (tmp_path / "report.md").read_text()
    saved = json.loads((tmp_path / "results.json").read_text())
    names = [c.name for c in mm.conditions(quick=True)]
    assert [r["condition"]["name"] for r in saved["records"]] == names
    for rec in res["records"]:
        assert rec["condition"]["name"] in report
        assert set(rec["methods"]) == {m.name for m in mm.METHODS}
        for name, r in rec["methods"].items():
            assert f"| {name} |" in report
            assert sum(r["status"].values()) == 2
            assert set(r["status"]) <= set(STATUSES), (rec["condition"]["name"], name, r["exceptions"])
            assert r["bound"] is None or r["bound"] > 0


def test_every_estimator_gives_a_number_or_a_status_on_every_full_bench_trace():
    failures = []
    for k, cond in enumerate(mm.conditions(quick=False)):
        tr = mm.condition_traces(cond, 1, seed=k)
        for m in mm.METHODS:
            (c, msg), = mm.run_estimator(m.method, m.window, tr["theta"], tr["pressure"][0], tr["spec"],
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
