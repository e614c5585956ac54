"""Per-run conditions: the conditions table, engine_at, the data corrections, and estimate's flags."""

import csv
import dataclasses
import math

import numpy as np
import pytest

from enclosed_mass.io import conditions as cnd
from enclosed_mass.cli import main
from enclosed_mass.models.description import EngineFileError, Indicating, engine_from_dict, engine_to_dict, load_engine
from enclosed_mass.models.description import write_engine

DEG = math.pi / 180


def _long_csv(path, trace, cycles=2, seed=0, shift_deg=0.0):
    """The trace as a long CSV; its angles are file angles = true angle + shift_deg."""
    rng = np.random.default_rng(seed)
    rows = ["cycle,crank_angle_deg,pressure_bar"]
    deg = np.degrees(trace.theta[:-1])
    for c in range(cycles):
        p = trace.pressure[:-1] * 1e-5 + 0.005 * rng.standard_normal(deg.size)
        rows += [f"{c + 1},{a + shift_deg:.4f},{v:.6f}" for a, v in zip(deg, p)]
    path.write_text("\n".join(rows) + "\n")


def _masses(path):
    with open(path, newline="") as fh:
        return [(r.get("file", ""), r["cycle"], r["mass_mg"], r["status"]) for r in csv.DictReader(fh)]


# a boost sweep at one speed: intake pressure [bar], intake temperature [K], the file's TDC offset [deg]
SWEEP = ((0.7, 300.0, 0.0), (1.0, 305.0, 0.0), (1.3, 315.0, 1.0), (1.6, 325.0, -0.6))


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    from enclosed_mass.models.virtual_engine import simulate

    folder = tmp_path_factory.mktemp("sweep")
    spec = load_engine()
    files = []
    for i, (p_in, t_in, offset) in enumerate(SWEEP):
        point = spec.replace(boundary=dataclasses.replace(spec.boundary, intake_pressure=p_in * 1e5,
                                                          intake_temperature=t_in))
        trace, _ = simulate(point, 2000.0, intake_pressure=p_in * 1e5, resolution=0.5 * DEG)
        f = folder / f"point{i}.csv"
        _long_csv(f, trace, cycles=2, seed=i, shift_deg=offset)
        per_point = point.replace(indicating=Indicating(tdc_offset=offset * DEG))
        write_engine(per_point, folder / f"point{i}.toml")
        files.append(f)
    table = folder / "conditions.csv"
    lines = ["file,speed_rpm,intake_pressure_bar,intake_temperature_K,tdc_offset_deg"]
    lines += [f"point{i}.csv,2000,{p},{t},{o}" for i, (p, t, o) in enumerate(SWEEP)]
    table.write_text("\n".join(lines) + "\n")
    return folder, files, table


def test_boost_sweep_one_engine_file_equals_per_point_engine_files(sweep, tmp_path):
    folder, files, table = sweep
    out = tmp_path / "batch.csv"
    assert main(["estimate", "--conditions", str(table), "--method", "ideal-gas-ivc", "--out", str(out),
                 "--no-progress"]) == 0
    batch = _masses(out)
    assert len(batch) == 8 and all(s == "ok" for *_, s in batch)
    single = []
    for i, f in enumerate(files):
        o = tmp_path / f"single{i}.csv"
        assert main(["estimate", str(f), "--speed", "2000", "--engine", str(folder / f"point{i}.toml"),
                     "--method", "ideal-gas-ivc", "--out", str(o)]) == 0
        single += [(str(f), c, m, s) for _, c, m, s in _masses(o)]
    assert [(c, m) for _, c, m, _ in batch] == [(c, m) for _, c, m, _ in single]
    # and the conditions matter: the boost points hold more mass, the same engine without them differs
    mean = [np.mean([float(m) for f, _, m, _ in batch if f.endswith(f"point{i}.csv")]) for i in range(4)]
    assert mean == sorted(mean) and mean[-1] > 1.8 * mean[0]
    plain = tmp_path / "plain.csv"
    assert main(["estimate", *map(str, files), "--speed", "2000", "--method", "ideal-gas-ivc", "--out", str(plain),
                 "--no-progress"]) == 0
    assert [m for *_, m, _ in _masses(plain)] != [m for *_, m, _ in batch]


def test_single_file_flags_equal_an_engine_file(sweep, tmp_path):
    folder, files, _ = sweep
    flags, engine = tmp_path / "flags.csv", tmp_path / "engine.csv"
    p, t, o = SWEEP[2]
    assert main(["estimate", str(files[2]), "--speed", "2000", "--intake-pressure", str(p), "--intake-temperature",
                 str(t), "--tdc-offset", str(o), "--method", "ideal-gas-ivc", "--out", str(flags)]) == 0
    assert main(["estimate", str(files[2]), "--speed", "2000", "--engine", str(folder / "point2.toml"),
                 "--method", "ideal-gas-ivc", "--out", str(engine)]) == 0
    assert _masses(flags) == _masses(engine)


def test_estimate_flag_errors(sweep, tmp_path, capsys):
    _, files, table = sweep
    out = str(tmp_path / "x.csv")
    assert main(["estimate", str(files[0]), "--out", out]) == 2
    assert "--speed is required" in capsys.readouterr().err
    assert main(["estimate", str(files[0]), "--speed", "2000", "--tdc-offset", "7", "--out", out]) == 2
    assert "--tdc-offset 7 is out of range" in capsys.readouterr().err
    assert main(["estimate", str(files[0]), "--speed", "2000", "--intake-pressure", "30", "--out", out]) == 2
    assert "--intake-pressure" in capsys.readouterr().err
    assert main(["estimate", str(files[0]), "--speed", "2000", "--method", "ideal-gas-ivc", "--pegging", "fit",
                 "--out", out]) == 2
    assert "pegging 'fit' does not apply" in capsys.readouterr().err
    # a batch input without a row in the table
    other = tmp_path / "other.csv"
    other.write_bytes(files[0].read_bytes())
    assert main(["estimate", str(files[0]), str(other), "--conditions", str(table), "--method", "ideal-gas-ivc",
                 "--out", out, "--no-progress"]) == 2
    assert "no row for the input" in capsys.readouterr().err


@pytest.mark.parametrize("text, words", [
    ("file,speed_rpm,boost_bar\na.csv,2000,1\n", ["unknown column", "boost_bar", "tdc_offset_deg"]),
    ("speed_rpm\n2000\n", ["missing column", "file"]),
    ("file,tdc_offset_deg\na.csv,9\n", ["row 1", "tdc_offset_deg", "out of range"]),
    ("file,speed_rpm\na.csv,25000\n", ["row 1", "speed_rpm", "accepted 100 to 20000"]),  # the estimators' range
    ("file,intake_pressure_bar\na.csv,x\n", ["row 1", "not a number"]),
    ("file,angle_convention\na.csv,crank\n", ["row 1", "angle_convention"]),
    ("file\na.csv\na.csv\n", ["row 2", "listed twice"]),
    ("file\n", ["no conditions"]),
])
def test_read_conditions_errors(tmp_path, text, words):
    path = tmp_path / "c.csv"
    path.write_text(text)
    with pytest.raises(cnd.ConditionsFileError) as exc:
        cnd.read_conditions(path)
    for w in words:
        assert w in str(exc.value)


def test_read_conditions_units_and_conventions(tmp_path):
    path = tmp_path / "c.csv"
    path.write_text("file,speed_rpm,intake_pressure_bar,ignition_deg,angle_convention,tdc_offset_deg,pressure_unit\n"
                    "a.csv,1500,1.2,350,paper,0.5,kPa\nb.csv,,,,,,\n")
    table = cnd.read_conditions(path)
    a, b = table[(tmp_path / "a.csv").resolve()], table[(tmp_path / "b.csv").resolve()]
    assert a.speed_rpm == 1500 and a.intake_pressure == pytest.approx(1.2e5)
    assert a.ignition == pytest.approx(-10 * DEG) and a.tdc_offset == pytest.approx(0.5 * DEG)
    assert a.read_options() == {"convention": "paper", "pressure_unit": "kPa"}
    assert math.isnan(b.speed_rpm) and math.isnan(b.tdc_offset) and b.read_options() == {}


def test_points_csv_shares_the_conditions_reader(tmp_path):
    from enclosed_mass.calibrate.bench_reference import POINT_COLUMNS, read_points

    assert set(cnd.CONDITION_COLUMNS) <= set(POINT_COLUMNS)
    (tmp_path / "a.csv").write_text("x")
    path = tmp_path / "points.csv"
    path.write_text("file,speed_rpm,reference_mass_mg,reference_kind,tdc_offset_deg\na.csv,2000,300,trapped,-1.5\n")
    (pt,), _ = read_points(path)
    assert pt.tdc_offset == pytest.approx(-1.5 * DEG)
    path.write_text("file,speed_rpm,reference_mass_mg,reference_kind,tdc_offset_deg\na.csv,2000,300,trapped,8\n")
    with pytest.raises(ValueError, match="tdc_offset_deg.*out of range"):
        read_points(path)


def test_engine_at_overrides_only_what_is_stated():
    spec = load_engine()
    same = cnd.engine_at(spec, cnd.RunConditions())
    assert same == spec
    c = cnd.RunConditions(intake_temperature=320.0, tdc_offset=0.4 * DEG, pegging="intake")
    at = cnd.engine_at(spec, c)
    assert at.boundary.intake_temperature == 320.0 and at.boundary.intake_pressure == spec.boundary.intake_pressure
    assert at.indicating == Indicating(tdc_offset=0.4 * DEG, pegging="intake")
    with pytest.raises(ValueError, match="between IVC"):
        cnd.engine_at(spec, cnd.RunConditions(ignition=170 * DEG))
    with pytest.raises(ValueError, match="-5 to 5 deg"):
        cnd.engine_at(spec, cnd.RunConditions(tdc_offset=6 * DEG))
    with pytest.raises(ValueError, match="pegging"):
        cnd.RunConditions(pegging="polytropic")


def test_prepare_pressure_shifts_and_pegs():
    spec = load_engine()
    theta = np.arange(-360.0, 360.0, 0.5) * DEG
    true = 1e5 + 20e5 * np.exp(-(theta / 0.5) ** 2)  # a peak at the true TDC
    file_theta = theta + 1.0 * DEG  # the file's angle of the true TDC is +1 deg
    level = 0.3e5
    at = spec.replace(indicating=Indicating(tdc_offset=1.0 * DEG, pegging="intake"))
    th, p = cnd.prepare_pressure(file_theta, (true + level)[None, :], at)
    assert abs(th[np.argmax(p[0])]) < 1e-9  # the peak back at 0
    bdc = (th >= -190 * DEG) & (th <= -170 * DEG)
    assert p[0, bdc].mean() == pytest.approx(spec.boundary.intake_pressure, rel=1e-9)
    with pytest.raises(ValueError, match="intake BDC"):
        cnd.prepare_pressure(theta[theta > -150 * DEG], true[None, theta > -150 * DEG],
                             spec.replace(indicating=Indicating(pegging="intake")))
    th0, p0 = cnd.prepare_pressure(theta, true[None, :], spec)
    assert th0 is theta
    np.testing.assert_allclose(th, theta, rtol=0, atol=1e-12)  # moved, not resampled: every sample kept


def test_pegging_fields_per_method():
    from enclosed_mass.estimators.options import resolve_options

    mle = resolve_options("mle")
    assert cnd.pegging_fields("mle", None, mle) == {} and cnd.pegging_fields("mle", "fit", mle) == {}
    assert cnd.pegging_fields("mle", "none", mle) == {"unknowns": ("heat_transfer_scale",)}
    closed = resolve_options("mle", None, {"window": "closed"})
    assert "offset" not in cnd.pegging_fields("mle", "intake", closed)["unknowns"]
    assert cnd.pegging_fields("ekf", "none", resolve_options("ekf")) == {"offset_std": 0.0}
    assert cnd.pegging_fields("ideal-gas-ivc", "intake", resolve_options("ideal-gas-ivc")) == {}
    with pytest.raises(ValueError, match="does not apply"):
        cnd.pegging_fields("hgo", "fit", resolve_options("hgo"))


def test_indicating_table_round_trip_and_errors():
    spec = load_engine().replace(indicating=Indicating(tdc_offset=-1.25 * DEG, tdc_offset_std=0.1 * DEG,
                                                       pegging="none"))
    doc = engine_to_dict(spec)
    assert doc["indicating"] == {"tdc_offset_deg": -1.25, "tdc_offset_std_deg": 0.1, "pegging": "none"}
    assert engine_from_dict(doc) == spec
    assert "indicating" not in engine_to_dict(load_engine())
    for bad, word in (({"tdc_offset_deg": 6.0}, "out of range"), ({"pegging": "polytropic"}, "pegging"),
                      ({"offset": 1.0}, "unknown field")):
        d = engine_to_dict(load_engine())
        d["indicating"] = bad
        with pytest.raises(EngineFileError, match=word):
            engine_from_dict(d)


def test_estimate_applies_the_indicating_offset(sweep):
    """estimate() on a shifted file with the offset in the engine file = on the unshifted file."""
    from enclosed_mass.estimators import estimate
    from enclosed_mass.io import read_pressure

    folder, files, _ = sweep
    spec = load_engine(folder / "point2.toml")  # file 2 is shifted by +1 deg
    d = read_pressure(files[2])
    with_offset = estimate(d, spec, 2000.0, method="ideal-gas-ivc").masses
    without = estimate(d, spec.replace(indicating=Indicating()), 2000.0, method="ideal-gas-ivc").masses
    unshifted = estimate((d.theta - 1.0 * DEG, d.pressure), spec.replace(indicating=Indicating()), 2000.0,
                         method="ideal-gas-ivc").masses
    np.testing.assert_allclose(with_offset, unshifted, rtol=1e-12)
    assert not np.allclose(with_offset, without, rtol=2e-3)


def test_table_errors_name_the_table_columns(tmp_path, capsys):
    """The table's own column names, not the --speed flag (the CLI rewords only library keywords)."""
    pressure = tmp_path / "a.csv"
    pressure.write_text("cycle,crank_angle_deg,pressure_bar\n")
    out = str(tmp_path / "r.csv")
    cases = [("file,speed_rpm\na.csv,2000 rpm\n", ["row 1, column 'speed_rpm': '2000 rpm' is not a number"]),
             ("file,speed_rpm,boost_bar\na.csv,2000,1\n", ["['boost_bar']", "accepted ['file', 'speed_rpm',"]),
             ("file;speed_rpm\na.csv;2000\n", ["separated by ';'", "must be comma-separated"])]
    for text, words in cases:
        (tmp_path / "c.csv").write_text(text)
        assert main(["estimate", str(pressure), "--conditions", str(tmp_path / "c.csv"), "--out", out]) == 2
        err = capsys.readouterr().err
        assert "--speed" not in err, err
        for w in words:
            assert w in err, err


def test_conditions_table_inside_the_batched_folder(sweep, tmp_path):
    """The table is not an input of the folder it sits in (as --out and its progress file are not)."""
    _, files, table = sweep
    folder = tmp_path / "map"
    folder.mkdir()
    for f in [*files, table]:
        (folder / f.name).write_bytes(f.read_bytes())
    out = tmp_path / "batch.csv"
    assert main(["estimate", str(folder), "--conditions", str(folder / "conditions.csv"), "--method",
                 "ideal-gas-ivc", "--out", str(out), "--no-progress"]) == 0
    assert sorted({f for f, *_ in _masses(out)}) == sorted(str(folder / f.name) for f in files)


def test_table_only_mode_names_the_files_as_the_table_does(sweep, tmp_path, monkeypatch):
    """No INPUT: the file column is the table's own file cell, whatever the working folder."""
    _, files, table = sweep
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "batch.csv"
    assert main(["estimate", "--conditions", str(table), "--method", "ideal-gas-ivc", "--out", str(out),
                 "--no-progress"]) == 0
    with open(table, newline="") as fh:
        listed = [r["file"] for r in csv.DictReader(fh)]
    assert [f for f, *_ in _masses(out)][::2] == listed == [f.name for f in files]
