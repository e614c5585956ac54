"""Calibration to bench reference masses.

Statistics (left-out error, per-cycle coverage) on the INDEPENDENT Cantera plant
(:func:`enclosed_mass.studies.reference_report.cantera_plant_points`: propane-air, Hohenberg,
crevice; no code shared with the estimators), six steady points over speed x load with the IVC
temperature rising over the map (320-362 K), the plant's compression ratio 10.3 against the
file's 9.8 and the file's cv 2 % off. Each point's left-out estimate uses the calibrated engine
file of the other five through ``estimate()``, as a user runs it; a left-out point's own
reference never enters it. Bookkeeping (bad input, CLI, warnings) on the project's virtual
engine as the plant (shares code with the estimators; faster).
"""

import dataclasses
import math

import numpy as np
import pytest
from helpers import fits_own_diagnostics

from enclosed_mass.models.description import load_engine
from enclosed_mass.estimators import estimate
from enclosed_mass.calibrate.bench_reference import ReferencePoint
from enclosed_mass.estimators.ivc_pressure import map_load_pressure
from enclosed_mass.calibrate.reference import calibrate_to_reference
from enclosed_mass.studies.reference_report import cantera_plant_points, virtual_engine_points


def _plant(spec, wall_varies=True):
    return virtual_engine_points(spec, wall_varies=wall_varies, cycles=8)


@pytest.fixture(scope="module")
def engine():
    return load_engine("paper-si-1.2")


@pytest.fixture(scope="module")
def plant(engine):
    return _plant(engine)


@pytest.fixture(scope="module")
def calibrated(plant, engine):
    points, data, _ = plant
    return calibrate_to_reference(points, engine, data=data, method="ideal-gas-ivc")


@pytest.fixture(scope="module")
def cantera():
    return cantera_plant_points(cycles=20)


@pytest.fixture(scope="module")
def cantera_calibrated(cantera):
    points, data, _, spec = cantera
    return calibrate_to_reference(points, spec, data=data, method="ideal-gas-ivc")


@pytest.mark.slow
def test_cantera_plant_ivc_temperature_varies_over_the_map(cantera):
    temps = [t for _, t in cantera[2]]
    assert max(temps) - min(temps) > 30.0


@pytest.mark.slow
def test_cantera_left_out_error(cantera_calibrated):
    before = np.array([p.error_before for p in cantera_calibrated.points])
    left_out = np.array([p.error_left_out for p in cantera_calibrated.points])
    # the engine file as it is misses by 5-8 % at the loaded points
    assert np.max(np.abs(before)) > 0.05
    # predicted from the other five (issue 12: within 2 %; measured RMS about 0.5 %, max 0.9 %)
    assert np.sqrt(np.mean(left_out**2)) < 0.25 * np.sqrt(np.mean(before**2)), left_out
    assert np.max(np.abs(left_out)) < 0.02, left_out


@pytest.fixture(scope="module")
def cantera_mle(cantera):
    points, data, _, spec = cantera
    return calibrate_to_reference(points, spec, data=data, method="mle", per_point="mean_cycle")


@pytest.mark.slow
def test_cantera_mle_left_out_error_and_coverage(cantera_mle, cantera):
    # the default method: the IVC-temperature map only (its offset and heat-transfer unknowns
    # absorb the compression ratio, TDC phase and cv), each point predicted from the other five
    assert set(cantera_mle.names) == {"temperature_ivc_offset", "temperature_ivc_per_rpm", "temperature_ivc_per_pa"}
    before = np.array([p.error_before for p in cantera_mle.points])
    left_out = np.array([p.error_left_out for p in cantera_mle.points])
    assert np.max(np.abs(before)) > 0.08
    assert np.max(np.abs(left_out)) < 0.02, left_out
    data, truth = cantera[1], cantera[2]
    z = []
    for i in range(len(cantera_mle.points)):
        # the file of the other five, on each cycle of the point, through estimate()
        res = cantera_mle.left_out_cycles(i, pressure=data[i][1])
        assert res.ok.all()
        z.extend((res.masses - truth[i][0]) / res.standard_errors)
    z = np.array(z)
    assert z.size == 120
    assert 0.85 <= np.mean(np.abs(z) < 1.96) <= 0.995, np.mean(np.abs(z) < 1.96)
    # a standard error 2x too small gives RMS z ~2, 2x too large ~0.5
    assert 0.65 < np.sqrt(np.mean(z**2)) < 1.4


@pytest.mark.slow
def test_cantera_calibrated_temperature_model_follows_the_plant(cantera_calibrated, cantera):
    t_true = np.array([t for _, t in cantera[2]])
    t_fit = np.array([p.temperature_ivc for p in cantera_calibrated.points])
    assert np.corrcoef(t_true, t_fit)[0, 1] > 0.9
    assert cantera_calibrated.values["temperature_ivc_per_rpm"] > 0
    assert cantera_calibrated.values["temperature_ivc_per_pa"] > 0


@pytest.mark.slow
def test_cantera_per_cycle_coverage_of_calibrated_standard_error(cantera_calibrated, cantera):
    truth = cantera[2]
    z = []
    for i in range(len(cantera_calibrated.points)):
        # the calibrated file of the other five points, through estimate(); the plant's pressure
        # level is exact, so the ideal-gas pegging term is left out of the standard error
        res = cantera_calibrated.left_out_cycles(i, offset_std=0.0)
        assert res.ok.all()
        z.extend((res.masses - truth[i][0]) / res.standard_errors)
    z = np.array(z)
    assert z.size == 120
    coverage = np.mean(np.abs(z) < 1.96)
    assert 0.85 <= coverage <= 0.99, coverage
    # RMS z near 1: a standard error 2x too small gives ~2.5, 2x too large ~0.6
    assert 0.75 < np.sqrt(np.mean(z**2)) < 1.45


def test_uninformed_quantities_are_reported(calibrated):
    # the ideal-gas law does not use cv: not fitted, said so; the compression ratio barely
    # changes the IVC volume the law uses: prior-dominated
    assert "cv_scale" not in calibrated.names
    assert any("cv_scale not fitted" in w for w in calibrated.warnings)
    assert any("compression_ratio is prior-dominated" in w for w in calibrated.warnings)
    assert calibrated.std["compression_ratio"] == pytest.approx(calibrated.prior_std["compression_ratio"], rel=0.05)


def test_left_out_point_never_sees_its_reference(plant, engine):
    points, data, _ = plant
    quick = dict(data=data, method="ideal-gas-ivc", quantities=["temperature_ivc_offset", "temperature_ivc_per_rpm"])
    cal = calibrate_to_reference(points, engine, **quick)
    changed = list(points)
    changed[3] = dataclasses.replace(points[3], reference_mass=1.1 * points[3].reference_mass)
    cal2 = calibrate_to_reference(changed, engine, **quick)
    assert cal2.points[3].mass_left_out == pytest.approx(cal.points[3].mass_left_out, rel=1e-9)
    assert cal2.points[3].mass_after > cal.points[3].mass_after * 1.002


def test_correlated_quantities_are_named(plant, engine):
    points, data, truth = plant
    # fresh-air references: the residual fraction and the IVC temperature both scale every point
    fresh = [dataclasses.replace(p, reference_kind="fresh_air",
                                 reference_mass=p.reference_mass * 0.95 / (1 + 1 / 14.7)) for p in points]
    cal = calibrate_to_reference(fresh, engine, data=data, method="ideal-gas-ivc",
                                 quantities=["temperature_ivc_offset", "residual_fraction"])
    assert any("temperature_ivc_offset and residual_fraction" in w for w in cal.warnings), cal.warnings


def test_implausible_reference_left_out(plant, engine):
    points, data, _ = plant
    bad = list(points)
    bad[1] = dataclasses.replace(points[1], reference_mass=4.0 * points[1].reference_mass)
    cal = calibrate_to_reference(bad, engine, data=data, method="ideal-gas-ivc",
                                 quantities=["temperature_ivc_offset"])
    assert len(cal.points) == 5
    (row, _, why), = cal.left_out
    assert row == 2 and "row 2" in why and "left out" in why and "holds at the intake state" in why
    with pytest.raises(ValueError, match="no usable point"):
        calibrate_to_reference(bad[1:2], engine, data=data[1:2], method="ideal-gas-ivc")


def test_unsupported_method_and_quantity(plant, engine):
    points, data, _ = plant
    with pytest.raises(ValueError, match="temperature prior"):
        calibrate_to_reference(points, engine, data=data, method="hgo")
    with pytest.raises(ValueError, match="unknown quantities"):
        calibrate_to_reference(points, engine, data=data, method="ideal-gas-ivc", quantities=["wall_temperature"])


def test_cli_calibrate_reference(tmp_path, plant, engine, capsys):
    from enclosed_mass.cli import main

    points, data, _ = plant
    lines = ["file,speed_rpm,reference_mass_mg,reference_kind,reference_std_mg"]
    for i, (p, (theta, pressure)) in enumerate(zip(points[:4], data[:4])):
        rows = [f"{math.degrees(t):.6f},{v * 1e-5:.8f},{c}" for c in range(3) for t, v in zip(theta, pressure[c])]
        (tmp_path / f"p{i}.csv").write_text("crank_angle_deg,pressure_bar,cycle\n" + "\n".join(rows) + "\n")
        lines.append(f"p{i}.csv,{p.speed_rpm:g},{p.reference_mass * 1e6:.6f},trapped,{p.reference_std * 1e6:.6f}")
    lines.append("missing.csv,2000,200,trapped,1")
    lines.append(f"p0.csv,1500,{points[0].reference_mass * 1e9:.3f},trapped,1")  # mg read as ug: implausible
    (tmp_path / "POINTS.csv").write_text("\n".join(lines) + "\n")
    out = tmp_path / "cal.toml"
    rc = main(["calibrate-reference", str(tmp_path / "POINTS.csv"), "--method", "ideal-gas-ivc", "--out", str(out),
               "--report", str(tmp_path / "rep"), "--no-progress",
               "--quantities", "temperature_ivc_offset", "compression_ratio"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "left out: row 5" in text and "left out: row 6" in text
    spec = load_engine(out)  # the [calibration] table does not disturb the engine file
    assert spec.geometry.compression_ratio != engine.geometry.compression_ratio
    assert "[calibration]" in out.read_text() and "temperature_ivc_offset_K" in out.read_text()
    md = (tmp_path / "rep" / "reference_calibration.md").read_text()
    assert "Left out" in md and (tmp_path / "rep" / "reference_calibration.png").stat().st_size > 0
    (tmp_path / "BAD.csv").write_text("file,speed_rpm,reference_mass_mg,reference_kind,lambda\np0.csv,1,1,trapped,1\n")
    rc = main(["calibrate-reference", str(tmp_path / "BAD.csv"), "--out", str(tmp_path / "x.toml"), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and "unknown column" in err and err.count("\n") == 1
    assert not (tmp_path / "x.toml").exists()


def test_estimate_calibrated_uses_the_calibrated_file(tmp_path, calibrated, plant):
    from enclosed_mass.calibrate.reference import estimate_calibrated, write_calibrated_engine

    path = write_calibrated_engine(calibrated, tmp_path / "cal.toml")
    points, data, truth = plant
    for i in (0, 5):
        res = estimate_calibrated(data[i], path, points[i].speed_rpm)
        assert res.method == "ideal-gas-ivc" and res.ok.all()
        # the calibrated file reproduces the calibration's own (all-points) mass of the point
        assert np.mean(res.masses) == pytest.approx(calibrated.points[i].mass_after, rel=2e-3)
        assert abs(np.mean(res.masses) / truth[i][0] - 1) < 0.02


def test_yanmar_fired_one_point(yanmar_dir):
    from enclosed_mass.calibrate.bench_reference import mass_per_cycle

    spec = load_engine("yanmar-l100v")
    air = mass_per_cycle(0.005814897, 1799.9)
    point = ReferencePoint(file=yanmar_dir / "fired-18nm-dme.txt", speed_rpm=1799.9, reference_mass=air,
                           reference_kind="fresh_air", reference_std=0.03 * air)
    # the data alone (no prior on the offset): the IVC temperature the reference needs
    cal = calibrate_to_reference([point], spec, method="ideal-gas-ivc", quantities=["temperature_ivc_offset"],
                                 prior_std_override={"temperature_ivc_offset": 1e4})
    p = cal.points[0]
    assert abs(p.error_after) < 0.005
    assert 440.0 < p.temperature_ivc < 510.0  # yanmar-fired.md: ~476 K; a plausible charge is 330-360 K


def test_estimate_applies_the_calibration(calibrated, plant):
    from enclosed_mass.models.description import CalibrationTable

    points, data, _ = plant
    theta, p = data[3]
    speed = points[3].speed_rpm
    spec = calibrated.spec
    plain = spec.replace(calibration=None)
    base = CalibrationTable(**{**dataclasses.asdict(spec.calibration), "tdc_phase": 0.0, "residual_fraction": None})
    flat = spec.replace(calibration=base)
    # per cycle: the map's prior at the cycle's own pressure at IVC, the [uncertainty] std; cycles
    # whose priors lie within 0.1 std share one call at their mean (off their own by <= 0.05 std)
    res = estimate((theta, p), flat, speed, method="ideal-gas-ivc")
    temps = np.array(res.parameters["calibrated_prior_temperature"])
    p_ivc = map_load_pressure(theta, p, spec)  # the map's load proxy: the pressure at IVC, level error removed
    expect = np.array([base.temperature_ivc(spec.boundary.intake_temperature, speed, x) for x in p_ivc])
    std = spec.uncertainty.temperature_ivc
    assert np.max(np.abs(temps - expect)) <= 0.05 * std + 1e-9
    assert 1 <= res.parameters["calibrated_prior_groups"] <= p.shape[0]
    for c in (0, p.shape[0] - 1):
        ref = estimate((theta, p[c:c + 1]), plain, speed, method="ideal-gas-ivc", prior_temperature=float(temps[c]),
                       prior_temperature_std=std)
        assert res.cycles[c].mass == pytest.approx(ref.cycles[0].mass, rel=1e-12)
        assert res.cycles[c].standard_error == pytest.approx(ref.cycles[0].standard_error, rel=1e-12)
    # the caller's own prior wins over the calibration's
    own = estimate((theta, p), flat, speed, method="ideal-gas-ivc", prior_temperature=350.0)
    assert np.allclose(own.masses, estimate((theta, p), plain, speed, method="ideal-gas-ivc",
                                            prior_temperature=350.0,
                                            prior_temperature_std=spec.uncertainty.temperature_ivc).masses)
    # TDC phase: data whose true TDC sits at file angle +2 deg, corrected by the calibration
    delta = math.radians(2.0)
    th_late, p_late = theta, np.array([np.interp(theta - delta, theta, row) for row in p])
    shifted = spec.replace(calibration=dataclasses.replace(base, tdc_phase=delta))
    fixed = estimate((th_late, p_late), shifted, speed, method="ideal-gas-ivc", prior_temperature=340.0)
    truth = estimate((theta, p), flat, speed, method="ideal-gas-ivc", prior_temperature=340.0)
    wrong = estimate((th_late, p_late), flat, speed, method="ideal-gas-ivc", prior_temperature=340.0)
    err_fixed = abs(np.mean(fixed.masses) / np.mean(truth.masses) - 1)
    err_wrong = abs(np.mean(wrong.masses) / np.mean(truth.masses) - 1)
    assert err_fixed < 2e-3 and err_wrong > 5 * err_fixed, (err_fixed, err_wrong)


def test_calibrated_file_round_trips_and_cli_estimate_uses_it(tmp_path, calibrated, plant):
    from enclosed_mass.cli import main
    from enclosed_mass.models.description import write_engine
    from enclosed_mass.calibrate.reference import write_calibrated_engine

    path = write_calibrated_engine(calibrated, tmp_path / "cal.toml")
    spec = load_engine(path)
    assert spec.calibration.temperature_ivc_offset == pytest.approx(calibrated.values["temperature_ivc_offset"])
    assert spec.geometry.compression_ratio == pytest.approx(calibrated.values["compression_ratio"], rel=1e-10)
    write_engine(spec, tmp_path / "again.toml")
    assert load_engine(tmp_path / "again.toml") == spec
    assert spec.uncertainty.temperature_ivc < 15.0  # the calibrated standard error, not the default
    points, data, _ = plant
    theta, p = data[2]
    # the file holds the data exactly (Pa, repr): cycles whose priors lie within 0.1 std share one
    # call at their midpoint, so a rounding of the data may regroup them (0.1 % of mass here)
    rows = [f"{math.degrees(t):.6f},{float(v)!r},{c}" for c in range(p.shape[0]) for t, v in zip(theta, p[c])]
    (tmp_path / "tr.csv").write_text("crank_angle_deg,pressure_Pa,cycle\n" + "\n".join(rows) + "\n")
    rc = main(["estimate", str(tmp_path / "tr.csv"), "--engine", str(path), "--speed", f"{points[2].speed_rpm:g}",
               "--method", "ideal-gas-ivc", "--out", str(tmp_path / "m.csv")])
    assert rc == 0
    import csv

    with open(tmp_path / "m.csv") as fh:
        out = list(csv.DictReader(r for r in fh if not r.startswith("#")))
    key = next(k for k in out[0] if k.startswith("mass"))
    direct = estimate((theta, p), spec, points[2].speed_rpm, method="ideal-gas-ivc")
    np.testing.assert_allclose([float(r[key]) for r in out], direct.masses * 1e6, rtol=1e-5)


def test_estimate_subtracts_the_calibrated_pegging(calibrated, plant):
    from enclosed_mass.models.description import CalibrationTable

    points, data, _ = plant
    theta, p = data[1]
    base = CalibrationTable(**{**dataclasses.asdict(calibrated.spec.calibration), "tdc_phase": 0.0})
    flat = calibrated.spec.replace(calibration=base)
    pegged = calibrated.spec.replace(calibration=dataclasses.replace(base, pegging=0.2e5))
    kw = dict(method="ideal-gas-ivc", prior_temperature=340.0)
    ref = estimate((theta, p), flat, points[1].speed_rpm, **kw)
    assert np.allclose(estimate((theta, p + 0.2e5), pegged, points[1].speed_rpm, **kw).masses, ref.masses, rtol=1e-12)
    assert not np.allclose(estimate((theta, p + 0.2e5), flat, points[1].speed_rpm, **kw).masses, ref.masses, rtol=1e-2)


def test_calibrated_mle_groups_cycles_and_counts_the_description_once(calibrated, plant):
    from enclosed_mass.models.description import CalibrationTable

    points, data, _ = plant
    theta, p = data[4]
    speed = points[4].speed_rpm
    spec = calibrated.spec
    flat = spec.replace(calibration=CalibrationTable(**{**dataclasses.asdict(spec.calibration), "tdc_phase": 0.0}))
    res = estimate((theta, p), flat, speed, method="mle")
    assert res.ok.all()
    # a steady point: its priors spread by the IVC-pressure noise only, a few groups, not one call per cycle
    assert res.parameters["calibrated_prior_groups"] < p.shape[0]
    temps = res.parameters["calibrated_prior_temperature"]
    # each cycle as if run alone with its group's prior: the same mass (warm starts change nothing)
    plain = flat.replace(calibration=None)
    for c in (0, p.shape[0] - 1):
        alone = estimate((theta, p[c:c + 1]), plain, speed, method="mle", prior_temperature=temps[c],
                         prior_temperature_std=spec.uncertainty.temperature_ivc)
        assert res.cycles[c].mass == pytest.approx(alone.cycles[0].mass, rel=1e-5)
        # the calibrated quantities' uncertainty is in the temperature std: not counted again per quantity
        # (the fits' own errors: either result may be the prior-only floor, the same for both)
        assert (res.cycles[c].diagnostics["standard_error_consider"]
                < alone.cycles[0].diagnostics["standard_error_consider"])
    d = fits_own_diagnostics(res.cycles[0].diagnostics)  # the fit's terms (also under a prior-only floor)
    assert d["budget_compression_ratio"] == 0.0 and d["budget_tdc_phase"] == 0.0
    assert d["budget_cv_level"] == 0.0 and d["budget_wall_temperature"] == 0.0


def test_a_quantity_the_estimator_refuses_either_way_is_held_by_its_prior(plant, engine, monkeypatch):
    import enclosed_mass.calibrate.reference as rc

    points, data, _ = plant
    mass = rc._Problem.mass
    cr0 = engine.geometry.compression_ratio

    def refusing(self, i, q, pressure=None, temperature_std=None):
        # point 1 gets no mass whenever the compression ratio leaves the file's value
        if pressure is None and i == 0 and abs(q.get("compression_ratio", cr0) - cr0) > 1e-9:
            return math.nan
        return mass(self, i, q, pressure=pressure, temperature_std=temperature_std)

    monkeypatch.setattr(rc._Problem, "mass", refusing)
    cal = calibrate_to_reference(points, engine, data=data, method="ideal-gas-ivc",
                                 quantities=["temperature_ivc_offset", "compression_ratio"], refit_left_out=2)
    assert any(w.startswith("compression_ratio: the estimator refuses") for w in cal.warnings), cal.warnings
    assert cal.values["compression_ratio"] == pytest.approx(cr0)
    assert len(cal.points) == len(points)


def test_a_sensor_offset_never_moves_the_calibrated_temperature_prior(calibrated, plant):
    """The map's load proxy is the pressure at IVC with the data's level error removed
    (ivc_pressure.map_load_pressure): the same cycles 0.3 bar high or low get the same per-cycle
    prior, so a piezo offset that drifts between files moves no mass (the raw level moved the
    prior by the map's slope times the offset)."""

    points, data, _ = plant
    theta, p = data[4]
    spec = calibrated.spec
    base = map_load_pressure(theta, p, spec)
    for shift in (0.3e5, -0.3e5):
        np.testing.assert_allclose(map_load_pressure(theta, p + shift, spec), base, atol=1.0)  # [Pa]
    flat = spec.replace(calibration=dataclasses.replace(spec.calibration, tdc_phase=0.0))
    res = estimate((theta, p), flat, points[4].speed_rpm, method="mle")
    high = estimate((theta, p + 0.3e5), flat, points[4].speed_rpm, method="mle")
    np.testing.assert_allclose(high.parameters["calibrated_prior_temperature"],
                               res.parameters["calibrated_prior_temperature"], atol=1e-6)
