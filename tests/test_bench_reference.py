"""The bench reference of the charge: formulas against hand-computed values, POINTS.csv reader."""

import math

import pytest

from enclosed_mass.calibrate import bench_reference as ref


def test_yanmar_air_flow_per_cycle():
    # 0.005814897 kg/s x 120 / 1799.9 rpm (four-stroke, one cylinder) = 387.68 mg
    assert ref.mass_per_cycle(0.005814897, 1799.9) == pytest.approx(387.68e-6, abs=0.01e-6)


def test_mass_per_cycle_cylinders_and_strokes():
    air = ref.air_flow_from_kg_per_h(100.0)  # 100 kg/h = 0.027778 kg/s
    assert air == pytest.approx(100.0 / 3600.0)
    # 4 cylinders at 2000 rpm: 1000 intake events per s per cylinder... 2000/2 x 4 = 4000 events/min
    assert ref.mass_per_cycle(air, 2000.0, cylinders=4) == pytest.approx(100.0 / 60.0 / 4000.0)
    assert ref.mass_per_cycle(air, 2000.0, cylinders=4, strokes=2) == pytest.approx(100.0 / 60.0 / 8000.0)
    with pytest.raises(ValueError):
        ref.mass_per_cycle(air, 2000.0, strokes=3)
    with pytest.raises(ValueError):
        ref.mass_per_cycle(-air, 2000.0)


def test_cycles_per_second_four_and_two_stroke():
    assert ref.cycles_per_second(1800.0) == pytest.approx(15.0)  # one cycle per two revolutions
    assert ref.cycles_per_second(1800.0, strokes=2) == pytest.approx(30.0)
    with pytest.raises(ValueError, match="accepted 2 or 4"):
        ref.cycles_per_second(1800.0, strokes=6)


def test_fuel_and_lambda():
    # 1 g/s fuel at lambda 1.2, AFR_st 14.7: 17.64 g/s air
    assert ref.air_flow_from_fuel(1e-3, 1.2, 14.7) == pytest.approx(17.64e-3)
    assert ref.fuel_flow(17.64e-3, 1.2, 14.7) == pytest.approx(1e-3)
    with pytest.raises(ValueError):
        ref.air_flow_from_fuel(1e-3, 0.0, 14.7)


def test_trapped_mass_premixed_and_direct_injection():
    # premixed: 300 mg air + 300/14.7 mg fuel = 320.41 mg fresh, / 0.95 = 337.27 mg
    m = ref.trapped_mass_from_fresh_air(300e-6, 0.05, air_fuel_equivalence=1.0, afr_stoich=14.7, premixed=True)
    assert m == pytest.approx(337.272e-6, rel=1e-5)
    # direct injection: the fuel is not in the cylinder at IVC
    m_di = ref.trapped_mass_from_fresh_air(300e-6, 0.05, premixed=False)
    assert m_di == pytest.approx(315.789e-6, rel=1e-5)
    back = ref.fresh_air_from_trapped_mass(m, 0.05, air_fuel_equivalence=1.0, afr_stoich=14.7, premixed=True)
    assert back == pytest.approx(300e-6)
    with pytest.raises(ValueError):
        ref.trapped_mass_from_fresh_air(300e-6, 1.0)


def test_geometric_capacity_and_plausibility():
    # Yanmar: Vd = pi/4 0.086^2 0.075 = 435.66 cm3, Vc = Vd / 20.2 = 21.57 cm3; 1.01325 bar, 307.5 K
    cap = ref.geometric_capacity(0.086, 0.075, 21.2, 1.01325e5, 307.5)
    assert cap == pytest.approx(1.01325e5 * 457.23e-6 / (287.0 * 307.5), rel=1e-4)
    assert ref.plausibility(400e-6, cap) == ""
    high = ref.plausibility(2.0 * cap, cap)
    assert "2.00 x" in high and "1.5" in high
    assert "unit slip" in ref.plausibility(0.01 * cap, cap)
    assert "positive" in ref.plausibility(math.nan, cap)


def _write(tmp_path, text, files=("a.csv",)):
    for f in files:
        (tmp_path / f).write_text("crank_angle_deg,pressure_bar\n0,1\n")
    path = tmp_path / "POINTS.csv"
    path.write_text(text)
    return path


def test_read_points(tmp_path):
    path = _write(tmp_path, "file,speed_rpm,reference_mass_mg,reference_kind,ignition_deg,angle_convention,"
                            "intake_temperature_K\n"
                            "a.csv,2000,300,fresh_air,350,paper,310\n"
                            "a.csv,3000,250.5,trapped,,,\n")
    points, left_out = ref.read_points(path)
    assert left_out == []
    a, b = points
    assert a.file == tmp_path / "a.csv" and a.speed_rpm == 2000.0 and a.reference_kind == "fresh_air"
    assert a.reference_mass == pytest.approx(300e-6)
    assert a.reference_std == pytest.approx(3e-6)  # default 1 %
    assert a.ignition == pytest.approx(math.radians(-10.0))  # paper 350 deg = -10 deg
    assert a.intake_temperature == 310.0 and math.isnan(a.intake_pressure)
    assert b.angle_convention == "tdc0" and math.isnan(b.ignition) and b.row == 2


@pytest.mark.parametrize("text, words", [
    ("file,speed_rpm,reference_mass_mg,reference_kind,air_flow\na.csv,2000,300,trapped,1\n", ["unknown", "air_flow"]),
    ("file,speed_rpm,reference_kind\na.csv,2000,trapped\n", ["missing", "reference_mass_mg"]),
    ("file,speed_rpm,reference_mass_mg,reference_kind\na.csv,2000,abc,trapped\n",
     ["row 1", "reference_mass_mg", "not a number"]),
    ("file,speed_rpm,reference_mass_mg,reference_kind\na.csv,2000,300,trapped\na.csv,-5,300,trapped\n",
     ["row 2", "speed_rpm", "out of range"]),
    ("file,speed_rpm,reference_mass_mg,reference_kind\na.csv,2000,300,air\n", ["row 1", "reference_kind"]),
    ("file,speed_rpm,reference_mass_mg,reference_kind,pressure_unit\na.csv,2000,300,trapped,torr\n",
     ["row 1", "pressure_unit"]),
    ("file,speed_rpm,reference_mass_mg,reference_kind\n", ["no points"]),
])
def test_read_points_errors(tmp_path, text, words):
    path = _write(tmp_path, text)
    with pytest.raises(ref.ReferenceFileError) as exc:
        ref.read_points(path)
    for w in words:
        assert w in str(exc.value)


def test_read_points_missing_file_left_out(tmp_path):
    path = _write(tmp_path, "file,speed_rpm,reference_mass_mg,reference_kind\na.csv,2000,300,trapped\n"
                            "gone.csv,2000,300,trapped\n")
    points, left_out = ref.read_points(path)
    assert len(points) == 1
    (row, file, why), = left_out
    assert row == 2 and "gone.csv" in why and "does not exist" in why
    with pytest.raises(ref.ReferenceFileError, match="does not exist"):
        ref.read_points(tmp_path / "nope.csv")


def test_load_pressure_is_the_value_at_ivc_with_less_noise():
    import math

    import numpy as np

    from enclosed_mass.estimators.ivc_pressure import load_pressure

    theta = np.radians(np.arange(-360.0, 360.0, 0.5))
    ivc = math.radians(-130.0)
    line = 0.5e5 + 2e4 * (theta - ivc)  # a straight line near IVC: exact
    assert load_pressure(theta, line, ivc) == pytest.approx(0.5e5, rel=1e-12)
    rng = np.random.default_rng(3)
    noisy = line[None, :] + rng.normal(0.0, 5e3, (400, theta.size))
    fit = load_pressure(theta, noisy, ivc)
    single = np.array([np.interp(ivc, theta, row) for row in noisy])
    assert abs(np.mean(fit) - 0.5e5) < 4 * 5e3 / math.sqrt(400)
    # 9 samples within +-2 deg: the noise falls by about 3 (straight-line fit at the centre)
    assert np.std(fit) < 0.45 * np.std(single)
    assert math.isnan(load_pressure(theta, line, math.radians(400.0)))


def test_points_errors_name_the_table_columns(tmp_path, capsys):
    from enclosed_mass.cli import main

    path = _write(tmp_path, "file,speed_rpm,reference_mass_mg,reference_kind\na.csv,2000 rpm,300,trapped\n")
    assert main(["calibrate-reference", str(path), "--out", str(tmp_path / "cal.toml"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "row 1, column 'speed_rpm': '2000 rpm' is not a number" in err and "--speed" not in err, err
