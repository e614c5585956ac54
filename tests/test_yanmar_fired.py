"""The Yanmar fired file against its stated air flow (studies/yanmar_fired.py, issue 8 item 7).

Physics checks on the pure functions (analytic cases) and, on the measured files
(``../shared/data/yanmar-l100v``, skipped when absent, via the ``yanmar_dir`` fixture of
conftest.py), properties the evidence must have whatever the numbers turn out to be.
"""

import math

import numpy as np
import pytest

from enclosed_mass.physics import geometry as geo
from enclosed_mass.models.description import load_engine
from enclosed_mass.studies import yanmar_fired as yf


@pytest.fixture(scope="module")
def spec():
    return load_engine("yanmar-l100v")


# ------------------------------------------------------------------ analytic checks
def test_reference_mass_is_flow_over_cycle_frequency():
    r = yf.reference_mass(0.006, 1800.0)
    assert r["cycles_per_s"] == pytest.approx(15.0)  # 4-stroke: a cycle every 2 revolutions
    assert r["air_kg"] == pytest.approx(0.006 / 15.0)
    assert yf.reference_mass(0.006, 1800.0, strokes=2)["air_kg"] == pytest.approx(0.006 / 30.0)
    with pytest.raises(ValueError):
        yf.reference_mass(0.006, 1800.0, strokes=3)
    with pytest.raises(ValueError):
        yf.reference_mass(0.006, 0.0)


def test_stated_air_flow_is_0388_g_per_cycle():
    r = yf.reference_mass()
    assert r["air_kg"] == pytest.approx(0.3877e-3, rel=1e-3)
    assert r["air_kg"] * r["cycles_per_s"] == pytest.approx(yf.AIR_FLOW)


def test_displaced_mass_is_ideal_gas_density_times_volume(spec):
    d = yf.displaced_mass(spec, 1e5, 300.0, r=287.0)
    g = spec.geometry
    assert d["displaced_kg"] == pytest.approx(1e5 / (287.0 * 300.0) * geo.displacement_volume(g.bore, g.stroke))
    assert d["ivc_kg"] < d["displaced_kg"] < d["bdc_kg"]


def test_implied_temperature_inverts_the_ideal_gas_law():
    m = 4e-4
    t = yf.implied_ivc_temperature(m, 1.2e5, 3.8e-4, 287.0)
    assert m == pytest.approx(1.2e5 * 3.8e-4 / (287.0 * t))


def test_heat_up_and_residual_inverses_reproduce_the_mixing_temperature():
    from enclosed_mass.estimators.ideal_gas import ideal_gas_temperature

    t = ideal_gas_temperature(300.0, heat_up=25.0, residual_fraction=0.04, residual_temperature=800.0)
    assert yf.required_heat_up(t, 300.0, 0.04, 800.0) == pytest.approx(25.0)
    assert yf.required_residual_fraction(t, 300.0, 25.0, 800.0) == pytest.approx(0.04)


def test_charge_gas_constant_is_mass_weighted():
    ra = yf.thermo.air().r
    assert yf.charge_gas_constant(1.0) == pytest.approx(ra)
    r = yf.charge_gas_constant(0.9, 0.1)
    assert r == pytest.approx(0.9 * ra + 0.1 * yf.dme_gas_constant())
    assert yf.dme_gas_constant() == pytest.approx(180.5, abs=0.5)  # 8.314 / 0.04607


def test_polytropic_fit_recovers_exponent_and_offset(spec):
    th = np.radians(np.arange(-120.0, -30.0, 0.2))
    v = geo.volume(th, spec.geometry.bore, spec.geometry.stroke, spec.geometry.rod, 19.0)
    p = 1.1e5 * (v[0] / v) ** 1.34 + 0.15e5
    f = yf.polytropic_fit(th, p, v, (math.radians(-100.0), math.radians(-40.0)))
    assert f["exponent"] == pytest.approx(1.34, abs=1e-4)
    assert f["error_Pa"] == pytest.approx(0.15e5, abs=50.0)
    fixed = yf.polytropic_fit(th, p, v, (math.radians(-100.0), math.radians(-40.0)), exponent=1.34)
    assert fixed["error_Pa"] == pytest.approx(0.15e5, abs=50.0)


def test_residual_gas_blowdown_is_cooler_than_evo_and_small(spec):
    g = spec.geometry
    vol = lambda deg: float(geo.volume(math.radians(deg), g.bore, g.stroke, g.rod, 20.0))  # noqa: E731
    r = yf.residual_gas(2.6e5, vol(144.0), vol(0.0), 0.39e-3, 4e-6, 13e-6)
    assert r["temperature_residual_K"] < r["temperature_evo_K"]
    # ideal gas at EVO holds exactly with the converged residual
    m = 0.39e-3 + 4e-6 + 13e-6 + r["residual_kg"]
    assert r["temperature_evo_K"] == pytest.approx(2.6e5 * vol(144.0) / (m * r["r_burned"]), rel=1e-9)
    assert 0.01 < r["residual_fraction"] < 0.06  # CR ~20 diesel
    with pytest.raises(ValueError):
        yf.residual_gas(0.9e5, vol(144.0), vol(0.0), 0.39e-3, 4e-6, 13e-6)


def test_hot_charge_compresses_with_a_lower_exponent(spec):
    cold = yf.model_exponent(spec, 330.0, compression_ratio=18.6)
    hot = yf.model_exponent(spec, 470.0, compression_ratio=18.6)
    assert 1.25 < hot["exponent"] < cold["exponent"] < 1.42


def test_valve_seating_burst_is_found():
    th = np.radians(np.arange(-180.0, -100.0, 0.2))
    rng = np.random.default_rng(1)
    p = 1e5 + 500.0 * rng.standard_normal(th.size)
    burst = (np.degrees(th) >= -150.0) & (np.degrees(th) < -144.0)
    p[burst] += 2e4 * np.sin(np.arange(burst.sum()) * 2.0)
    s = yf.valve_closing_signature(th, p)
    assert -152.0 <= s["onset_deg"] <= -148.0
    assert math.isnan(yf.valve_closing_signature(th, 1e5 + 500.0 * rng.standard_normal(th.size))["onset_deg"])


# --------------------------------------------------------------- on the measured files
@pytest.fixture(scope="module")
def study(request):
    d = request.getfixturevalue("yanmar_dir")
    return yf.fired_study(d, cycles=20, estimators=False)


def test_reference_volumetric_efficiency_is_physical(study):
    assert 0.7 < study["volumetric_efficiency"] < 1.1


def test_pressure_based_mass_exceeds_reference_by_the_reported_factor(study):
    """The gap the table reports is p V / (r T) at IVC over the trapped reference."""
    t = study["temperature"]
    lf = study["levels"]["fired"]["corrected"]
    m = lf["ivc_mean_Pa"] * lf["volume_ivc_m3"] / (t["r_charge"] * t["evidence_K"])
    assert study["pressure_based_kg"] == pytest.approx(m)
    factor = study["pressure_based_kg"] / study["reference"]["trapped_kg"]
    assert factor == pytest.approx(t["implied_by_reference_K"] / t["evidence_K"], rel=1e-9)
    assert factor > 1.2  # the +28-50 % of issue 8
    rows = {r["cause"]: r for r in yf.evidence_table(study)}
    assert rows["IVC temperature"]["mass_change"] == pytest.approx(1.0 / factor - 1.0)


def test_reference_implies_an_implausible_ivc_temperature(study):
    t = study["temperature"]
    assert t["implied_by_reference_K"] > t["plausible_K"][1] + 50.0
    assert t["required_residual_fraction"] > 4 * study["residual"]["residual_fraction"]


def test_levels_bdc_matches_manifold_and_drift_is_a_level_shift(study):
    for key in ("motored", "fired"):
        lv = study["levels"][key]["stated"]
        assert abs(lv["bdc_mean_Pa"] - yf.INTAKE_PRESSURE) < 0.1e5
        assert lv["bdc_to_ivc_exponent"] > 1.4  # faster than a closed charge
        assert lv["bdc_ivc_correlation"] > 0.8


def test_residual_of_the_fired_file_is_small(study):
    r = study["residual"]
    assert 0.01 < r["residual_fraction"] < 0.06
    assert 500.0 < r["temperature_residual_K"] < r["temperature_evo_K"] < 1500.0


def test_motored_compression_exponent_is_polytropic(study):
    f = study["polytropic_fits"]["motored"]["-100..-40"]
    assert 1.28 < f["exponent"] < 1.42


def test_run_estimator_on_the_fired_file(yanmar_dir, spec):
    d = yf.load_files(yanmar_dir, cycles=3)["fired"]
    r = yf.run_estimator(d.theta, d.pressure, spec, yf.FIRED_SPEED, method="ideal-gas-ivc")
    assert r["n_cycles"] == 3 and r["n_ok"] >= 1
    ref = yf.reference_mass()["air_kg"]
    assert 0.5 * ref < r["mean_mass_kg"] < 2.0 * ref
