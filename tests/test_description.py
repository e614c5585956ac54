import copy
import math
import tomllib
from importlib import resources

import pytest

import tomli_w

from enclosed_mass.models.description import EngineFileError, builtin_engines, engine_from_dict, engine_to_dict, load_engine, write_engine


def _doc(name="paper-si-1.2"):
    raw = resources.files("enclosed_mass.models").joinpath("engines").joinpath(f"{name}.toml").read_bytes()
    return tomllib.loads(raw.decode())


def test_builtin_engines_load_in_si():
    assert {"paper-si-1.2", "yanmar-l100v"} <= set(builtin_engines())
    e = load_engine()
    assert e.geometry.bore == pytest.approx(0.069)
    assert e.geometry.stroke == pytest.approx(0.0768)
    assert e.geometry.compression_ratio == 9.8
    assert e.geometry.cylinders == 4
    assert e.valves.intake.closes == pytest.approx(math.radians(-135))
    assert e.combustion.lhv == pytest.approx(41.5e6)
    assert "geometry.rod_mm" in e.assumed
    y = load_engine("yanmar-l100v")
    assert y.geometry.compression_ratio == 21.2
    assert y.valves.intake.closes == pytest.approx(math.radians(-122))
    assert y.valves.exhaust.opens == pytest.approx(math.radians(144))


def test_round_trip(tmp_path):
    e = load_engine()
    path = write_engine(e, tmp_path / "e.toml", header="test header")
    again = load_engine(path)
    assert again.geometry == e.geometry
    assert again.valves == e.valves
    assert again.heat_transfer == e.heat_transfer
    assert again.assumed == e.assumed
    assert path.read_text().startswith("# test header")


@pytest.mark.parametrize("section,key,value,match", [
    ("geometry", "compression_ratio", 1.0, r"geometry.compression_ratio' = 1.0 .*accepted 1.5 to 40"),
    ("geometry", "bore_mm", -69.0, r"geometry.bore_mm' = -69.0"),
    ("geometry", "bore_mm", "69", r"geometry.bore_mm' = '69' has type str"),
    ("geometry", "rod_mm", 30.0, r"rod_mm' = 30 must exceed half the stroke"),
    ("geometry", "cylinders", 2.5, r"cylinders' = 2.5 must be an integer"),
    ("heat_transfer", "wall_temperature_K", float("nan"), r"wall_temperature_K' = nan"),
    ("combustion", "ignition_deg", 170.0, r"ignition_deg' = 170 deg must lie between IVC"),
])
def test_bad_values_name_field_value_and_range(section, key, value, match):
    doc = _doc()
    doc[section][key] = value
    with pytest.raises(EngineFileError, match=match):
        engine_from_dict(doc, "x.toml")


def test_missing_field_and_table():
    doc = _doc()
    del doc["geometry"]["stroke_mm"]
    with pytest.raises(EngineFileError, match=r"missing field 'geometry.stroke_mm' \[mm\], accepted range"):
        engine_from_dict(doc)
    doc = _doc()
    del doc["valves"]["exhaust"]
    with pytest.raises(EngineFileError, match=r"missing table \[valves.exhaust\]"):
        engine_from_dict(doc)


def test_unknown_field_and_bad_assumption():
    doc = _doc()
    doc["geometry"]["stroke_in"] = 3.0
    with pytest.raises(EngineFileError, match="unknown field"):
        engine_from_dict(doc)
    doc = _doc()
    doc["engine"]["assumed"] = ["geometry.piston_pin"]
    with pytest.raises(EngineFileError, match="not a field"):
        engine_from_dict(doc)


def test_paper_angle_convention_is_converted():
    doc = _doc()
    conv = copy.deepcopy(doc)
    conv["engine"]["angle_convention"] = "paper"
    for sec in (conv["valves"]["intake"], conv["valves"]["exhaust"]):
        sec["opens_deg"] += 360
        sec["closes_deg"] += 360
    conv["combustion"]["ignition_deg"] += 360
    a, b = engine_from_dict(doc), engine_from_dict(conv)
    assert a.valves == b.valves
    assert a.combustion.ignition == pytest.approx(b.combustion.ignition)
    conv["engine"]["angle_convention"] = "degrees"
    with pytest.raises(EngineFileError, match="angle_convention"):
        engine_from_dict(conv)


def test_not_a_file_or_name(tmp_path):
    with pytest.raises(EngineFileError, match="unknown engine"):
        load_engine("no-such-engine")
    bad = tmp_path / "bad.toml"
    bad.write_text("[engine\nname=")
    with pytest.raises(EngineFileError, match="not a valid TOML"):
        load_engine(bad)


def test_gas_charge_option():
    assert load_engine("yanmar-l100v").gas.charge == "air"
    assert load_engine().gas.charge == "premixed"
    doc = _doc()
    doc["gas"]["charge"] = "stratified"
    with pytest.raises(EngineFileError, match="gas.charge"):
        engine_from_dict(doc)


def test_uncertainty_table_defaults_validation_and_round_trip(tmp_path):
    from enclosed_mass.models.description import DEFAULT_UNCERTAINTY

    e = load_engine()
    assert e.uncertainty.compression_ratio == 0.3
    assert e.uncertainty.tdc_phase == pytest.approx(math.radians(0.3))
    assert e.uncertainty.cv_level == pytest.approx(0.015)
    assert e.uncertainty.heat_transfer_scale == pytest.approx(0.3)
    assert e.uncertainty.pegging == pytest.approx(5000.0)
    assert load_engine("yanmar-l100v").uncertainty.compression_ratio == 0.5
    # absent table or absent keys: the documented defaults
    doc = _doc()
    del doc["uncertainty"]
    assert engine_from_dict(doc).uncertainty == DEFAULT_UNCERTAINTY
    doc = _doc()
    doc["uncertainty"] = {"wall_temperature_K": 50.0}
    u = engine_from_dict(doc).uncertainty
    assert u.wall_temperature == 50.0 and u.compression_ratio == DEFAULT_UNCERTAINTY.compression_ratio
    # written back and read again
    changed = e.replace(uncertainty=u)
    assert load_engine(write_engine(changed, tmp_path / "u.toml")).uncertainty == u
    for key, value, match in [("compression_ratio", -0.1, r"uncertainty.compression_ratio' = -0.1 .*accepted 0.0 to 3"),
                              ("temperature_ivc_K", 0.0, r"temperature_ivc_K' = 0.0 .*accepted 1.0 to 200"),
                              ("pegging_bar", "0.05", "has type str"),
                              ("pegging_mbar", 50.0, r"unknown field\(s\) \['pegging_mbar'\] in \[uncertainty\]")]:
        doc = _doc()
        doc["uncertainty"][key] = value
        with pytest.raises(EngineFileError, match=match):
            engine_from_dict(doc, "x.toml")


@pytest.mark.parametrize("edit,match", [
    (lambda d: d.update(geometri=d["geometry"]), r"unknown table \[geometri\]; accepted tables: \[.*'geometry'"),
    (lambda d: d.update(speed_rpm=3000), r"unknown root-level key 'speed_rpm'; accepted tables"),
    (lambda d: d["engine"].update(version=2), r"unknown field\(s\) \['version'\] in \[engine\]; accepted: .*'name'"),
    (lambda d: d["gas"].update(gamma=1.4), r"unknown field\(s\) \['gamma'\] in \[gas\]; accepted: .*'cv_J_per_kgK'"),
    (lambda d: d["heat_transfer"].update(annand={"a": 0.4}), r"unknown table \[heat_transfer.annand\]"),
    (lambda d: d["valves"].update(overlap_deg=20.0), r"unknown field\(s\) \['overlap_deg'\] in \[valves\]"),
])
def test_unknown_tables_and_keys_are_errors(edit, match):
    doc = _doc()
    edit(doc)
    with pytest.raises(EngineFileError, match=match):
        engine_from_dict(doc, "x.toml")


# ----------------------------------------------------------------------------- [calibration]
def _calibrated_spec():
    from enclosed_mass.models.description import CalibrationTable

    cal = CalibrationTable(temperature_ivc_offset=47.0, temperature_ivc_per_rpm=0.0108, temperature_ivc_per_pa=3.1e-4,
                      speed_center=2500.0, load_center=0.55e5, tdc_phase=math.radians(-0.07), cv_scale=1.01,
                      residual_fraction=0.07, temperature_ivc_offset_std=1.9, tdc_phase_std=math.radians(0.28),
                      method="ideal-gas-ivc", points=6)
    return load_engine("paper-si-1.2").replace(calibration=cal)


def test_calibration_round_trips(tmp_path):
    spec = _calibrated_spec()
    path = write_engine(spec, tmp_path / "cal.toml")
    text = path.read_text()
    assert "[calibration]" in text and "temperature_ivc_per_krpm_K = 10.8" in text
    assert "temperature_ivc_per_bar_K = 31" in text and "tdc_phase_deg = -0.07" in text
    back = load_engine(path)
    assert back.replace(calibration=None) == spec.replace(calibration=None)
    import dataclasses

    got, want = dataclasses.asdict(back.calibration), dataclasses.asdict(spec.calibration)
    assert (got.pop("method"), got.pop("window")) == (want.pop("method"), want.pop("window"))
    assert got == pytest.approx(want, rel=1e-11)
    assert back.calibration.temperature_ivc(300.0, 3500.0, 0.65e5) == pytest.approx(300 + 47 + 10.8 + 3.1)
    assert load_engine("paper-si-1.2").calibration is None


def test_calibration_without_residual_fraction_and_defaults(tmp_path):
    doc = engine_to_dict(load_engine("paper-si-1.2"))
    doc["calibration"] = {"temperature_ivc_offset_K": 40.0}
    (tmp_path / "c.toml").write_text(tomli_w.dumps(doc))
    cal = load_engine(tmp_path / "c.toml").calibration
    assert cal.residual_fraction is None and cal.cv_scale == 1.0 and cal.tdc_phase == 0.0 and cal.method == "mle"


@pytest.mark.parametrize("key, value, match", [
    ("temperature_ivc_offset_K", 400.0, "-50.0 to 300.0"),
    ("temperature_ivc_per_krpm_K", 150.0, "-100.0 to 100.0"),
    ("temperature_ivc_per_bar_K", -101.0, "-100.0 to 100.0"),
    ("tdc_phase_deg", 6.0, "-5.0 to 5.0"),
    ("cv_scale", 1.3, "0.8 to 1.2"),
    ("residual_fraction", 0.6, "0.0 to 0.5"),
    ("temperature_ivc_offset_std_K", -1.0, "0.0 to"),
    ("cv_scale", "high", "expected a number"),
    ("temperature_ivc_offset", 40.0, "unknown field"),
    ("method", "hgo", "accepted"),
    ("method", 3, "must be a string"),
])
def test_calibration_bad_values_rejected(tmp_path, key, value, match):
    doc = engine_to_dict(_calibrated_spec())
    doc["calibration"][key] = value
    (tmp_path / "bad.toml").write_text(tomli_w.dumps(doc))
    with pytest.raises(EngineFileError, match=match):
        load_engine(tmp_path / "bad.toml")


def test_calibration_requires_the_offset(tmp_path):
    doc = engine_to_dict(_calibrated_spec())
    del doc["calibration"]["temperature_ivc_offset_K"]
    (tmp_path / "bad.toml").write_text(tomli_w.dumps(doc))
    with pytest.raises(EngineFileError, match="missing field 'calibration.temperature_ivc_offset_K'"):
        load_engine(tmp_path / "bad.toml")


def test_write_engine_creates_the_folder(tmp_path):
    from enclosed_mass.models.description import load_engine, write_engine

    spec = load_engine()
    out = write_engine(spec, tmp_path / "new" / "folder" / "engine.toml")
    assert load_engine(out).geometry == spec.geometry


# ----------------------------------------------------------------- what an estimate needs (issue 20)
def _minimal_doc():
    """Only what an estimate needs: geometry, IVC, EVO, gas, boundary."""
    return {
        "engine": {"name": "minimal"},
        "geometry": {"bore_mm": 86.0, "stroke_mm": 75.0, "rod_mm": 118.0, "compression_ratio": 17.0, "cylinders": 1},
        "valves": {"intake": {"closes_deg": -130.0}, "exhaust": {"opens_deg": 130.0}},
        "gas": {"r_J_per_kgK": 287.0, "cv_J_per_kgK": 718.0},
        "boundary": {"intake_pressure_bar": 1.0, "intake_temperature_K": 305.0, "exhaust_pressure_bar": 1.05,
                     "exhaust_temperature_K": 700.0},
    }


def test_minimal_file_loads_with_the_rest_assumed():
    from enclosed_mass.models.description import ASSUMED_DEFAULTS

    spec = engine_from_dict(_minimal_doc())
    assert spec.valves.intake.closes == pytest.approx(math.radians(-130.0))
    assert set(spec.defaulted) == set(ASSUMED_DEFAULTS) | {"heat_transfer.k1_m_per_K", "heat_transfer.k0_m_per_K"}
    assert set(spec.defaulted) <= set(spec.assumed)
    assert spec.combustion.lhv == pytest.approx(44e6) and spec.heat_transfer.woschni.coefficient == 130.0
    assert spec.combustion.ignition == pytest.approx(math.radians(-30.0))
    # written back, the defaults stay defaults (left out, still listed as assumed on load)
    doc = engine_to_dict(spec)
    assert "max_lift_mm" not in doc["valves"]["intake"] and doc["engine"]["assumed"] == []
    assert engine_from_dict(doc) == spec
    # a field given is the file's own, not assumed
    d = _minimal_doc()
    d["combustion"] = {"ignition_deg": -8.0}
    spec2 = engine_from_dict(d)
    assert "combustion.ignition_deg" not in spec2.defaulted and "combustion.lhv_MJ_per_kg" in spec2.defaulted


def test_minimal_file_estimates_but_the_virtual_engine_refuses_it():
    import numpy as np

    from enclosed_mass.models.virtual_engine import simulate
    from enclosed_mass.estimators import estimate

    spec = engine_from_dict(_minimal_doc())
    with pytest.raises(EngineFileError, match=r"virtual engine needs the field\(s\).*max_lift_mm"):
        simulate(spec, 1800.0, motored=True)
    full = load_engine("yanmar-l100v")
    trace, _ = simulate(full, 1800.0, motored=True, resolution=math.radians(0.5))
    cut = {k: v for k, v in engine_to_dict(full).items() if k in ("engine", "geometry", "gas", "boundary")}
    cut["engine"] = {"name": "cut"}
    cut["valves"] = {"intake": {"closes_deg": -122.0}, "exhaust": {"opens_deg": 144.0}}
    cut["combustion"] = {"ignition_deg": -9.6}
    cut["heat_transfer"] = {"wall_temperature_K": 400.0}
    minimal = engine_from_dict(cut)
    data = (trace.theta[:-1], trace.pressure[None, :-1])
    m_min = estimate(data, minimal, 1800.0, method="ideal-gas-ivc").masses
    m_full = estimate(data, full, 1800.0, method="ideal-gas-ivc").masses
    np.testing.assert_allclose(m_min, m_full, rtol=1e-9)  # the lifts, Wiebe, LHV, AFR do not change it
    with pytest.raises(EngineFileError, match="hgo.*k1_m_per_K"):
        estimate(data, minimal, 1800.0, method="hgo")


def test_every_error_of_a_file_at_once():
    d = _minimal_doc()
    d["geometry"]["bore_mm"] = 5000.0
    d["geometry"]["colour"] = "red"
    del d["boundary"]["intake_temperature_K"]
    d["gas"]["model"] = "ideal"
    d["combustion"] = {"lhv_MJ_per_kg": "a lot"}
    d["wheels"] = {"count": 4}
    with pytest.raises(EngineFileError) as exc:
        engine_from_dict(d, "my.toml")
    msg = str(exc.value)
    assert msg.startswith("my.toml: 6 errors:")
    for words in ("geometry.bore_mm' = 5000.0", "['colour']", "missing field 'boundary.intake_temperature_K'",
                  "gas.model", "combustion.lhv_MJ_per_kg' = 'a lot'", "unknown table [wheels]"):
        assert words in msg
    # relations are checked once the fields are valid, all of them too
    d = _minimal_doc()
    d["geometry"]["rod_mm"] = 80.0
    d["valves"]["intake"]["closes_deg"] = 10.0
    with pytest.raises(EngineFileError) as exc:
        engine_from_dict(d)
    assert "2 errors" in str(exc.value) or "3 errors" in str(exc.value)
    assert "rod_mm" in str(exc.value) and "bracket" in str(exc.value)


def test_a_geometry_made_in_python_is_checked_as_the_file_is():
    """spec.replace with a dataclasses.replace'd geometry gets the engine file's ranges (a CR of -1
    failed deep in the virtual engine's ODE solver with a ZeroDivisionError)."""
    import dataclasses

    import pytest

    from enclosed_mass.models.description import EngineFileError, load_engine

    spec = load_engine("paper-si-1.2")
    with pytest.raises(EngineFileError, match=r"geometry.compression_ratio' = -1.0 .*accepted 1.5 to 40.0"):
        spec.replace(geometry=dataclasses.replace(spec.geometry, compression_ratio=-1.0))
    with pytest.raises(EngineFileError, match="geometry.bore_mm"):
        dataclasses.replace(spec.geometry, bore=float("nan"))
    assert spec.replace(geometry=dataclasses.replace(spec.geometry, compression_ratio=10.3)).geometry.compression_ratio == 10.3
