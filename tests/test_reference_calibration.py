"""Calibration to bench reference masses, against the project's virtual engine as the plant.

The plant (:func:`enclosed_mass.engine.simulate_cycle`) has a compression ratio 0.5 above the
engine file's, a cv 2 % above it and a wall temperature that rises with speed and load, so
its IVC temperature varies over the map (341-367 K). The estimators get only the plant's
pressure (with noise) and, at the calibration points, the plant's trapped mass as the bench
reference; a left-out point's own reference never enters its estimate. This plant shares code
with the estimators (the independent Cantera plants are another helper's work).
"""

import dataclasses
import math

import numpy as np
import pytest

from enclosed_mass.engine_file import load_engine
from enclosed_mass.reference import ReferencePoint
from enclosed_mass.reference_calibration import calibrate_to_reference
from enclosed_mass.studies.reference_report import virtual_engine_points


def _plant(spec, wall_varies=True):
    return virtual_engine_points(spec, wall_varies=wall_varies)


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


def test_plant_ivc_temperature_varies_over_the_map(plant):
    temps = [t for _, t in plant[2]]
    assert max(temps) - min(temps) > 20.0


def test_left_out_point_within_two_percent(calibrated):
    before = np.array([p.error_before for p in calibrated.points])
    left_out = np.array([p.error_left_out for p in calibrated.points])
    assert np.all(np.abs(left_out) < 0.02), left_out
    # the engine file as it is misses by several percent at the loaded points
    assert np.max(np.abs(before)) > 0.05
    assert np.mean(np.abs(left_out)) < 0.3 * np.mean(np.abs(before))


def test_calibrated_temperature_model_follows_the_plant(calibrated, plant):
    t_true = np.array([t for _, t in plant[2]])
    t_fit = np.array([p.temperature_ivc for p in calibrated.points])
    # the map model tracks the plant's rise over the map (slope), not only its mean
    assert np.corrcoef(t_true, t_fit)[0, 1] > 0.9
    assert calibrated.values["temperature_ivc_per_rpm"] > 0


def test_per_cycle_coverage_of_calibrated_standard_error(calibrated, plant):
    z = []
    for i, p in enumerate(calibrated.points):
        res = calibrated.left_out_cycles(i, offset_std=0.0)  # the plant's pressure level is exact
        assert res.ok.all()
        z.extend((res.masses - plant[2][i][0]) / res.standard_errors)
    z = np.array(z)
    coverage = np.mean(np.abs(z) < 1.96)
    assert 0.85 <= coverage <= 1.0, coverage
    # RMS z near 1: a standard error 2x too small gives ~1.8, 2x too large ~0.45
    assert 0.6 < np.sqrt(np.mean(z**2)) < 1.4


def test_prior_dominated_quantity_is_reported(calibrated):
    # the ideal-gas law does not use cv: the points cannot inform it
    assert any("cv_scale is prior-dominated" in w for w in calibrated.warnings)
    assert calibrated.std["cv_scale"] == pytest.approx(calibrated.prior_std["cv_scale"], rel=0.05)


def test_left_out_point_never_sees_its_reference(plant, engine, calibrated):
    points, data, _ = plant
    changed = list(points)
    changed[3] = dataclasses.replace(points[3], reference_mass=1.1 * points[3].reference_mass)
    cal = calibrate_to_reference(changed, engine, data=data, method="ideal-gas-ivc")
    assert cal.points[3].mass_left_out == pytest.approx(calibrated.points[3].mass_left_out, rel=1e-9)
    assert cal.points[3].mass_after > calibrated.points[3].mass_after * 1.002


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
    lines.append(f"missing.csv,2000,200,trapped,1")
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
    from enclosed_mass.reference_calibration import estimate_calibrated, write_calibrated_engine

    path = write_calibrated_engine(calibrated, tmp_path / "cal.toml")
    points, data, truth = plant
    for i in (0, 5):
        res = estimate_calibrated(data[i], path, points[i].speed_rpm)
        assert res.method == "ideal-gas-ivc" and res.ok.all()
        # the calibrated file reproduces the calibration's own (all-points) mass of the point
        assert np.mean(res.masses) == pytest.approx(calibrated.points[i].mass_after, rel=2e-3)
        assert abs(np.mean(res.masses) / truth[i][0] - 1) < 0.02


def test_yanmar_fired_one_point(yanmar_dir):
    from enclosed_mass.reference import mass_per_cycle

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
