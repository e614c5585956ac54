"""Classes of data of issue 19 on the independent plant: the traces' physics (not the estimators')."""

import math

import numpy as np
import pytest

pytest.importorskip("cantera")

from enclosed_mass.studies import plant_classes as pc
from enclosed_mass.studies.plants import make_charge
from enclosed_mass.studies.plants import kinematics as kin

DEG = math.pi / 180
BAR = 1e5
TINY = dict(mean_cycles=10, variants=5)  # mean cycles of 10 cycles from 5 burn draws


def _ideal_gas_truth(p):
    """Trapped mass of a plant from its IVC state: p (V_ivc / T_ivc + V_cr / T_wall) / R(b0)."""
    r = make_charge(p.fuel, p.equivalence_ratio, p.mechanism).gas_constant(p.residual_fraction)
    v = float(kin.cylinder_volume(p.ivc, p.bore, p.stroke, p.rod, p.compression_ratio))
    return p.pressure_ivc * (v / p.temperature_ivc + p.crevice_volume / p.wall_temperature) / r


def _check_truths(data):
    assert np.all(data.truths > 0)
    expected = np.array([_ideal_gas_truth(p) for p in data.plants])
    np.testing.assert_allclose(data.truths, expected, rtol=1e-9)


def _noise_std(p):
    """Sample noise [Pa] of a smooth trace from its second differences (white noise: var/6)."""
    return float(np.std(np.diff(p, 2)) / math.sqrt(6.0))


@pytest.fixture(scope="module")
def mean_items():
    rng = np.random.default_rng(3)
    return pc.mean_cycle_items([pc.si_plant()], pc.si_spec(), rng, [1.0 * DEG], keep_cycles=True, **TINY)


def test_mean_cycle_is_the_mean_of_its_cycles(mean_items):
    th, p = mean_items["arrays"][1.0 * DEG]
    cycles = mean_items["cycles"][1.0 * DEG][0]
    assert cycles.shape == (10, th.size)
    np.testing.assert_allclose(p[0], cycles.mean(axis=0), rtol=0, atol=1e-9)
    pr = mean_items["plants"][0]
    # before the burn the cycles differ by the noise only; after it by the burn variation too
    comp = (th > pr.ivc + 10 * DEG) & (th < pr.burn_start - 10 * DEG)
    assert 0.5 * pc.NOISE < np.std(cycles[:, comp], axis=0).mean() < 1.5 * pc.NOISE
    peak_spread = np.std(cycles.max(axis=1))
    assert peak_spread > 5 * pc.NOISE
    # averaging 10 cycles divides the noise by about sqrt(10)
    assert _noise_std(p[0][comp]) < 0.6 * _noise_std(cycles[0][comp])


def test_mean_cycle_truth_is_the_ivc_state(mean_items):
    pr = mean_items["plants"][0]
    assert mean_items["truths"][0] == pytest.approx(_ideal_gas_truth(pr), rel=1e-9)


def test_mean_cycle_rejects_a_count_not_a_multiple_of_the_variants():
    with pytest.raises(ValueError, match="multiple"):
        pc.mean_cycle_items([pc.si_plant()], pc.si_spec(), np.random.default_rng(0), [DEG], mean_cycles=10,
                            variants=3)


def test_si_mean_class_resolutions_and_truths():
    for key, res in (("mean-1deg", 1.0), ("mean-0.25deg", 0.25)):
        d = pc.build_class(key, 1, cache=False, **TINY)
        assert np.diff(d.theta) == pytest.approx(res * DEG)
        _check_truths(d)
        assert d.priors.shape == d.truths.shape


def test_closed_only_export_starts_at_ivc_and_ends_by_evo():
    d = pc.build_class("closed-only", 2, cache=False)
    pr = d.plants[0]
    assert d.theta[0] == pytest.approx(pr.ivc, abs=1e-9)
    assert pr.evo - pc.SINGLE_RESOLUTION < d.theta[-1] <= pr.evo + 1e-9
    assert d.pressure.shape == (2, d.theta.size)
    _check_truths(d)


def test_ci_boost_sweep():
    d = pc.build_class("ci-boost", 1, drawn=False, cache=False, **TINY)
    assert d.n_items == 4
    np.testing.assert_allclose(np.sort(d.pressure_ivc), pc.BOOST_SWEEP)
    assert np.all((1.7 * BAR <= d.pressure_ivc) & (d.pressure_ivc <= 3.5 * BAR))
    pr = d.plants[0]
    assert d.theta[0] == pytest.approx(pr.ivc, abs=1e-9)  # mean cycles starting exactly at IVC
    assert np.diff(d.theta) == pytest.approx(1.0 * DEG)
    # the exported level at IVC is the plant's IVC pressure (noise of a 10-cycle mean, ADC step)
    np.testing.assert_allclose(d.pressure[:, 0], d.pressure_ivc, atol=4 * pc.NOISE / math.sqrt(10) + 400.0)
    g = d.specs[0].geometry
    assert 0.12 < g.bore < 0.14 and 0.15 <= g.stroke <= 0.16 and 17 <= g.compression_ratio <= 21
    assert d.speed_rpm == 1200.0
    assert -2 * DEG <= pc.ci_plant().burn_start <= 2 * DEG
    assert d.specs[0].combustion.ignition == pytest.approx(pc.ci_plant().burn_start)
    # boost raises the mass in proportion to the IVC pressure (same T, V)
    np.testing.assert_allclose(d.truths / d.pressure_ivc, d.truths[0] / d.pressure_ivc[0], rtol=1e-9)
    _check_truths(d)


def test_hcci_mixture_and_matched_gas():
    d = pc.build_class("hcci-egr", 3, cache=False, **TINY)
    fractions = [p.residual_fraction for p in d.plants]
    assert sorted(fractions) == sorted(pc.HCCI_RESIDUALS)
    assert all(0.3 <= x <= 0.5 for x in fractions)
    for p, spec in zip(d.plants, d.specs):
        ch = make_charge(p.fuel, p.equivalence_ratio, p.mechanism)
        assert spec.gas.r == pytest.approx(ch.gas_constant(p.residual_fraction), rel=1e-6)
        assert p.burn_start > 0  # the main heat release after TDC
    # more burned gas, a different gas constant: each mixture its own file
    assert len({s.gas.r for s in d.specs}) == 3
    assert np.diff(d.theta) == pytest.approx(0.25 * DEG)
    _check_truths(d)


def test_unpegged_level_is_02_bar_low():
    d = pc.build_class("unpegged", 2, drawn=False, cache=False)
    pr = d.plants[0]
    before = d.theta < pr.ivc - 5 * DEG  # held at the IVC pressure before IVC
    assert before.sum() > 100
    level = d.pressure[:, before].mean(axis=1) - d.pressure_ivc
    np.testing.assert_allclose(level, pc.UNPEGGED_LEVEL, atol=4 * pc.NOISE / math.sqrt(before.sum()) + 200.0)
    assert np.diff(d.theta) == pytest.approx(0.1 * DEG)
    _check_truths(d)


def test_mpa_class_reads_back_in_pa(tmp_path):
    d = pc.build_class("mpa-csv", 2, cache=False)
    raw = pc.CLASSES["mpa-csv"][0]("mpa-csv", 2, pc._CLASS_SEEDS["mpa-csv"], True, False)
    assert d.pressure.max() > 10 * BAR  # Pa, not MPa
    np.testing.assert_allclose(d.pressure, raw.pressure, rtol=0, atol=5.0 + 1e-6)  # the file's 10 Pa step
    path = pc.write_mpa_csv(tmp_path / "x.csv", raw.theta, raw.pressure[:1])
    assert path.read_text().splitlines()[0] == "cycle,crank_angle_deg,pressure_MPa"


def test_mass_spread_class():
    d = pc.build_class("mass-spread", 2, cache=False, cycles_per_file=15)
    assert d.n_items == 30
    for f in (0, 1):
        sel = d.file_ids == f
        assert np.ptp(d.priors[sel]) == 0  # one prior per file
        ratio = d.truths[sel] / d.pressure_ivc[sel]  # one description per file: mass follows p_IVC
        assert np.std(ratio) / ratio.mean() < 1e-9
    cov = np.std(d.truths, ddof=1) / d.truths.mean()
    assert 0.012 < cov < 0.03
    _check_truths(d)


def test_build_class_rejects_bad_input():
    with pytest.raises(ValueError, match="unknown class"):
        pc.build_class("nope", 1)
    with pytest.raises(ValueError, match="size"):
        pc.build_class("closed-only", 0)
    with pytest.raises(ValueError, match="shape"):
        pc.build_class("closed-only", 1, cycles=3)


def _fake(truths, masses, cse, files):
    data = pc.ClassData("x", "x", np.zeros(2), np.zeros((len(truths), 2)), np.asarray(truths), np.zeros(len(truths)),
                        np.ones(len(truths)), np.ones(len(truths)), np.asarray(files), (), (), 1000.0)
    return data, dict(items=len(truths), masses=list(masses), cycle_standard_errors=list(cse))


def test_cycle_spread_recovers_the_cov_and_the_z():
    rng = np.random.default_rng(5)
    n = 4000
    t = 1e-4 * (1 + 0.02 * rng.standard_normal(n))
    s = 1e-6 * np.ones(n)  # 1 % cycle SE
    m = t * 1.04 + s * rng.standard_normal(n)  # a common +4 % error and the per-cycle noise
    data, r = _fake(t, m, s, np.zeros(n, dtype=int))
    out = pc.cycle_spread(data, r)
    f = out["files"][0]
    assert f["cov_estimated"] == pytest.approx(f["cov_true"], abs=0.001)
    assert f["cov_raw"] > f["cov_true"] + 0.001  # the noise inflates the raw scatter
    assert out["rms_z_cycle"] == pytest.approx(1.0, abs=0.05)
    # without a cycle standard error there is no estimate (never a silent 0)
    data, r = _fake(t, m, np.full(n, np.nan), np.zeros(n, dtype=int))
    assert math.isnan(pc.cycle_spread(data, r)["files"][0]["cov_estimated"])


def test_targets_judge_the_default():
    def method(n_ok, bias, rms_z, ratio, cwn=0):
        return dict(n=10, n_ok=n_ok, bias=bias, rms_z=rms_z, median_se=0.03, prior_se=0.03 / ratio,
                    se_ratio=ratio, confident_wrong=cwn)

    good = dict(key="a", methods={"mle": method(10, 0.01, 1.0, 1.0), "ekf": method(3, 0.2, 3.0, 2.0, cwn=1)})
    res = dict(default="mle", methods=["mle", "ekf"], records=[good], yanmar=dict(skipped="absent"))
    rows = {t["target"]: t["passed"] for t in pc.targets(res)}
    assert rows["a: default gives a number on 100 % of items"]
    assert rows["a: RMS z in 0.7-1.3"]
    assert rows["zero confident wrong numbers (mle, all classes)"]
    assert not rows["zero confident wrong numbers (ekf, all classes)"]
    bad = dict(key="a", methods={"mle": method(9, 0.06, 0.5, 1.6)})
    rows = {t["target"]: t["passed"] for t in pc.targets(dict(res, records=[bad], methods=["mle"]))}
    assert not any(v for k, v in rows.items() if k.startswith("a:"))
