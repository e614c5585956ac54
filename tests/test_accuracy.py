"""The accuracy study: the quick benchmark runs, its report is internally consistent, and the
RMSE of each estimator lies in a Monte Carlo band of its Cramer-Rao bound."""

import json
import math

import numpy as np
import pytest
from scipy.stats import chi2

from enclosed_mass.cli import main
from enclosed_mass.studies.accuracy import ESTIMATORS, conditions, metrics, run_condition


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    assert main(["benchmark", "--quick", "--out", str(out), "--workers", "1", "--data", str(out / "none")]) == 0
    return out, json.loads((out / "results.json").read_text())


@pytest.mark.slow
def test_files_written(quick_report):
    out, res = quick_report
    for f in ("report.md", "results.json", "noise.png", "sensitivity.png"):
        assert (out / f).stat().st_size > 1000
    text = (out / "report.md").read_text()
    assert "Cramer-Rao" in text and "| condition | estimator |" in text


@pytest.mark.slow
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


def _rmse_band(n, alpha=1e-3):
    """Range of RMSE / true RMS error from n cycles outside which a draw has probability < alpha each side.

    n RMSE^2 / MSE is chi-square with n degrees of freedom for unbiased Gaussian errors; a bias
    only narrows the spread for a given MSE (variance 2 (1 - b^4 / MSE^2) / n), so the central
    chi-square band is the widest case.
    """
    return math.sqrt(chi2.ppf(alpha, n) / n), math.sqrt(chi2.ppf(1 - alpha, n) / n)


#: estimators whose bound is a lower bound of their MSE: not ideal-gas-ivc, whose bound counts
#: a 0.05 bar pegging uncertainty the study does not draw (see the report's note)
BOUNDED = ("hgo", "ekf", "ukf", "mle-compression", "mle-closed")


@pytest.mark.slow
def test_bound_below_every_rmse_within_monte_carlo_error(quick_report):
    _, res = quick_report
    checked = 0
    for rec in res["conditions"]:
        for name, m in rec["metrics"].items():
            if name not in BOUNDED or m["rmse"] is None or m["bound"] is None or m["n_ok"] < 3:
                continue
            low, _ = _rmse_band(m["n_ok"])  # 0.38 at the quick run's 6 cycles
            assert m["rmse"] >= low * m["bound"], (rec["condition"]["name"], name, m["rmse"] / m["bound"])
            checked += 1
    assert checked >= 20


def test_rmse_within_a_band_of_the_bound_at_the_base_point():
    """40 cycles of the base point: no estimator beats its bound, the model-based ones stay near it.

    Lower side: the chi-square band (0.67x at 40 cycles, per-check false alarm 1e-3). Upper side:
    1.5x the bound, widened by the same band (1.35x): the estimators' joint posterior treats the
    declared description as unknown (exact on this shared-code plant), which costs up to ~1.3x the
    fixed-description bound here (ekf 1.71x measured with the band); a 5 % bias (RMSE ~2.2x the
    bound here) still fails.

    ``mle-closed`` returns the compression-window estimate of a cycle whose closed-window fit is
    prior-dominated once the declared engine-description uncertainty is counted (the closed
    window's mass is very sensitive to the compression ratio: its CR term is 20-35 % here), so
    its RMSE lies between its own bound (lower side) and the compression window's (upper side).
    """
    est = [e for e in ESTIMATORS if e.name in ("ekf", "ukf", "mle-compression", "mle-closed")]
    n = 40
    got = metrics(run_condition(conditions(quick=True)[0], 0, n, estimators=est))
    low, high = _rmse_band(n)
    for name, m in got.items():
        assert m["n_ok"] == n, name
        upper = max(m["bound"], got["mle-compression"]["bound"]) if name == "mle-closed" else m["bound"]
        assert low * m["bound"] <= m["rmse"] <= 1.5 * high * upper, (name, m["rmse"] / m["bound"])


@pytest.mark.slow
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
    a = run_condition(cond, 1, 2, estimators=ESTIMATORS[1:3])
    b = run_condition(cond, 1, 2, estimators=ESTIMATORS[1:3])
    assert a["estimators"]["ekf"]["mass"] == b["estimators"]["ekf"]["mass"]
    assert metrics(a)["ekf"]["rmse"] == metrics(b)["ekf"]["rmse"]
