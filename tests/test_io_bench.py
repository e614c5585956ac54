"""Readers on a bench engineer's exports: units stated in names and attributes, metadata
blocks, partial cycles, angle offsets, multi-cylinder tables, small syntax variants."""

import numpy as np
import pytest

from enclosed_mass.io import PressureFileError, detect_format, read_pressure
from helpers import ANG, P


def same_data(d, p_bar=P, ids=(1, 2, 3)):
    """Read data ``d`` equal the readers' data set (tests/helpers.py): angles, bar, cycles."""
    np.testing.assert_allclose(d.theta, np.deg2rad(ANG), rtol=0, atol=1e-9)
    np.testing.assert_allclose(d.pressure, p_bar * 1e5, rtol=1e-9)
    np.testing.assert_array_equal(d.cycle_ids, ids)


# --- 1: radians in HDF5 and MATLAB ------------------------------------------------------


def _h5(path, angle_name, angle, attrs=None):
    h5py = pytest.importorskip("h5py")
    with h5py.File(path, "w") as f:
        ds = f.create_dataset(angle_name, data=angle)
        for k, v in (attrs or {}).items():
            ds.attrs[k] = v
        f.create_dataset("pressure", data=P.T).attrs["unit"] = "bar"
    return path


@pytest.mark.parametrize("name, attrs", [("angle", {"unit": "rad"}), ("CA_rad", None),
                                         ("angle", {"units": b"rad"})])
def test_hdf5_angles_in_rad_by_attribute_or_name(tmp_path, name, attrs):
    f = _h5(tmp_path / "p.h5", name, np.deg2rad(ANG), attrs)
    same_data(read_pressure(f))


def test_matlab_angle_in_rad_by_name(tmp_path):
    from scipy.io import savemat

    f = tmp_path / "p.mat"
    savemat(f, {"CA_rad": np.deg2rad(ANG), "pressure_bar": P.T})
    same_data(read_pressure(f))


def test_radians_without_a_unit_are_refused_with_a_hint(tmp_path):
    f = _h5(tmp_path / "p.h5", "angle", np.deg2rad(ANG))
    with pytest.raises(PressureFileError, match=r"p\.h5.*one 720 deg cycle in radians.*'rad'"):
        read_pressure(f)


def test_an_angle_unit_that_is_not_one_is_refused(tmp_path):
    f = _h5(tmp_path / "p.h5", "angle", ANG, {"unit": "s"})
    with pytest.raises(PressureFileError, match="unit 's' of crank-angle variable 'angle'"):
        read_pressure(f)


# --- 3 and 4: indicating-csv with a metadata block, names and units as everywhere --------


def indicating(header, units=None, factor=1.0, meta=()):
    """A semicolon export with decimal commas: cycle number on each cycle's first row."""
    rows = list(meta) + [header] + ([units] if units else [])
    for k in range(P.shape[0]):
        for j, (a, p) in enumerate(zip(ANG, P[k])):
            rows.append(f"{k + 1 if j == 0 else ''};{a:.10g};{p / factor:.12g}".replace(".", ","))
    return "\n".join(rows) + "\n"


def test_indicating_csv_skips_a_metadata_block(tmp_path):
    meta = ("AVL IndiCom 2019 Export", "Date: 24.12.2026", "Speed, 2000 rpm")
    f = tmp_path / "kibox.csv"
    f.write_text(indicating("Cycle;CA;PCYL1", "-;deg;bar", meta=meta))
    assert detect_format(f) == "indicating-csv"
    d = read_pressure(f)
    same_data(d)
    assert d.notes == ("skipped 3 metadata line(s) above the header: 'AVL IndiCom 2019 Export'; "
                       "'Date: 24.12.2026'; 'Speed, 2000 rpm'",)


@pytest.mark.parametrize("header, units, factor", [
    ("Cycle;CA [deg];P [bar]", None, 1.0),
    ("Zyklus;KW;P [kPa]", "-;°KW;-", 0.01),
    ("Zyklus;KW;P [kPa]", None, 0.01),
    ("Zyklus;Kurbelwinkel;Zylinderdruck;Zeit", "-;°KW;bar;ms", 1.0),
])
def test_indicating_csv_names_and_units_as_every_table(tmp_path, header, units, factor):
    f = tmp_path / "ind.csv"
    text = indicating(header, units, factor)
    if header.endswith("Zeit"):
        text = "\n".join(ln + (";0" if k > 1 else "") for k, ln in enumerate(text.splitlines()))
    f.write_text(text + "\n")
    same_data(read_pressure(f, format="indicating-csv"))
    if "kPa" in header:  # the unit in the name, with the column named as well
        same_data(read_pressure(f, format="indicating-csv", channel="P [kPa]"))


# --- 5: angle_offset_deg for every format that reads its angle from a column -------------

# a 0..720 deg record with firing TDC at 0: the readers' data set rolled by half a cycle
A720 = np.r_[ANG[360:], ANG[:360] + 720.0]
P720 = np.roll(P, -360, axis=1)


def _offset_files(tmp_path):
    from scipy.io import savemat

    long = tmp_path / "long.csv"
    long.write_text("cycle,crank_angle_deg,pressure_bar\n" + "".join(
        f"{k + 1},{a:.10g},{p:.12g}\n" for k in range(3) for a, p in zip(A720, P720[k])))
    wide = tmp_path / "wide.txt"
    wide.write_text("".join(f"{a:.10g}\t" + "\t".join(f"{p:.12g}" for p in P720[:, j]) + "\n"
                            for j, a in enumerate(A720)))
    ind = tmp_path / "ind.csv"
    ind.write_text("\n".join(["Zyklus;KW;P [bar]"] + [
        f"{k + 1 if j == 0 else ''};{a:.10g};{p:.12g}".replace(".", ",")
        for k in range(3) for j, (a, p) in enumerate(zip(A720, P720[k]))]) + "\n")
    mat = tmp_path / "p.mat"
    savemat(mat, {"crank_angle_deg": A720, "pressure_bar": P720.T})
    return {"csv-long": long, "wide-text": wide, "indicating-csv": ind, "matlab": mat}


@pytest.mark.parametrize("fmt", ["csv-long", "wide-text", "indicating-csv", "matlab"])
def test_angle_offset_reads_0_to_720_with_tdc_at_0(tmp_path, fmt):
    f = _offset_files(tmp_path)[fmt]
    with pytest.raises(PressureFileError, match="looks like the 'paper' convention"):
        read_pressure(f, format=fmt)
    d = read_pressure(f, format=fmt, angle_offset_deg=-720.0)
    np.testing.assert_allclose(d.theta, np.deg2rad(A720 - 720.0), rtol=0, atol=1e-9)
    np.testing.assert_allclose(d.pressure, P720 * 1e5, rtol=1e-9)
    assert d.notes[-1] == ("crank angles shifted by -720 deg (angle_offset_deg): read as "
                           "-720..-1 deg (tdc0)")
    with pytest.raises(PressureFileError, match="angle_offset_deg must be finite"):
        read_pressure(f, format=fmt, angle_offset_deg="x")


def test_angle_offset_in_the_csv_long_chunks(tmp_path):
    from enclosed_mass.io import iter_pressure_chunks

    f = _offset_files(tmp_path)["csv-long"]
    whole = read_pressure(f, angle_offset_deg=-720.0)
    chunks = list(iter_pressure_chunks(f, 2, angle_offset_deg=-720.0))
    np.testing.assert_array_equal(np.vstack([c.pressure for c in chunks]), whole.pressure)
    np.testing.assert_array_equal(chunks[1].theta, whole.theta)
    assert chunks[0].notes == whole.notes


# --- 6: a wide table of several cylinders, narrowed by channel= ---------------------------


def test_wide_table_of_two_cylinders_is_read_one_cylinder_at_a_time(tmp_path):
    names = ["CA"] + [f"PCYL{z}_{k}" for z in (1, 3) for k in (1, 2, 3)]
    rows = [",".join(names)] + [
        ",".join([f"{a:.10g}"] + [f"{z * p:.12g}" for z in (0.5, 1.0) for p in P[:, j]])
        for j, a in enumerate(ANG)]
    f = tmp_path / "wide.csv"
    f.write_text("\n".join(rows) + "\n")
    assert detect_format(f) == "wide-text"
    with pytest.raises(PressureFileError, match=r"2 cylinders \['PCYL1', 'PCYL3'\]; choose one "
                                                "with channel="):
        read_pressure(f)
    same_data(read_pressure(f, channel="PCYL3"))
    same_data(read_pressure(f, channel="pcyl3_*"))
    same_data(read_pressure(f, channel="PCYL1"), p_bar=0.5 * P)
    with pytest.raises(PressureFileError, match=r"no cylinder 'PCYL2'.*\['PCYL1', 'PCYL3'\]"):
        read_pressure(f, channel="PCYL2")


# --- 7: mbar, gauge units, quoted fields, cylinder-numbered names, an empty row -----------


def long_csv(tmp_path, header, factor=1.0, quote="", cells=None):
    q = quote
    rows = [header] + [f"{q}{k + 1}{q},{q}{a:.10g}{q},{q}{p / factor:.12g}{q}"
                       for k in range(3) for a, p in zip(ANG, P[k])]
    f = tmp_path / "p.csv"
    f.write_text("\n".join(rows) + "\n")
    return f


@pytest.mark.parametrize("header", ["cycle,crank_angle_deg,pressure_mbar",
                                    "cycle,crank_angle_deg,P [mbar]", "cycle,CA,p_mbar"])
def test_mbar(tmp_path, header):
    d = read_pressure(long_csv(tmp_path, header, factor=1e-3))
    same_data(d)
    assert d.source_unit == "mbar"


def test_mbar_in_an_indicating_units_row(tmp_path):
    f = tmp_path / "ind.csv"
    f.write_text(indicating("Zyklus;KW;P", "-;°KW;mbar", factor=1e-3))
    same_data(read_pressure(f))


@pytest.mark.parametrize("name, unit", [("pressure [barg]", "barg"), ("P [bar(g)]", "bar(g)"),
                                        ("p_barg", "barg")])
def test_gauge_bar_is_read_as_bar_with_a_note(tmp_path, name, unit):
    d = read_pressure(long_csv(tmp_path, f"cycle,crank_angle_deg,{name}"))
    same_data(d)
    assert d.source_unit == "bar"
    assert d.notes == (f"pressure column {name!r} states a gauge unit ({unit!r}): "
                       "read as bar relative to ambient, not absolute; the estimators need "
                       "absolute pressure: peg the data or add the ambient pressure (the "
                       "plausibility check's gauge advice applies)",)


def test_quoted_numbers(tmp_path):
    same_data(read_pressure(long_csv(tmp_path, '"cycle","crank_angle_deg","pressure_bar"',
                                     quote='"')))


def test_two_cylinder_numbered_pressure_names_are_two_candidates(tmp_path):
    pa = pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq

    n = ANG.size
    t = pa.table({"cycle": np.repeat([1, 2, 3], n), "CrankAngle": np.tile(ANG, 3),
                  "Cyl1_Pressure": P.ravel(), "Cyl3_Pressure": 2 * P.ravel()})
    f = tmp_path / "p.parquet"
    pq.write_table(t, f)
    with pytest.raises(PressureFileError, match=r"several pressure columns fit: "
                                                r"\['Cyl1_Pressure', 'Cyl3_Pressure'\]"):
        read_pressure(f)
    same_data(read_pressure(f, channel="Cyl1_Pressure"))


def test_an_empty_row_in_a_long_csv_costs_only_its_cycle(tmp_path):
    f = long_csv(tmp_path, "cycle,crank_angle_deg,pressure_bar")
    lines = f.read_text().splitlines()
    lines[720 + 101] = ",,"  # cycle 2 at -260 deg
    f.write_text("\n".join(lines) + "\n")
    d = read_pressure(f)
    assert d.cycle_problems[0] == d.cycle_problems[2] == ""
    assert d.cycle_problems[1] == "short cycle: 719 of 720 samples"
    assert np.isnan(d.pressure[1, 100]) and np.isfinite(np.delete(d.pressure[1], 100)).all()
    np.testing.assert_allclose(d.pressure[[0, 2]], P[[0, 2]] * 1e5, rtol=1e-9)
    lines[5] = "1,-355,"  # an empty cell alone stays an error, as before
    f.write_text("\n".join(lines) + "\n")
    with pytest.raises(PressureFileError, match="empty cell"):
        read_pressure(f)


# --- 8: time-sampled tables ---------------------------------------------------------------


def test_a_time_column_without_an_angle_says_to_convert_it(tmp_path):
    f = tmp_path / "t.csv"
    f.write_text("time_s,pressure_bar\n" + "".join(f"{k * 1e-5:.6g},{p:.6g}\n"
                                                   for k, p in enumerate(P[0])))
    with pytest.raises(PressureFileError, match=r"no angle column recognised.*column 'time_s' "
                                                r"looks like time: time-sampled data must be "
                                                r"converted to crank angle first.*speed_rpm"):
        read_pressure(f)
