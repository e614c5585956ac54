"""ASAM MDF4 reader: angle and time masters, channel selection, errors, fuzzing."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

asammdf = pytest.importorskip("asammdf")
from asammdf import MDF, Signal  # noqa: E402

from enclosed_mass.io import PressureFileError, detect_format, read_pressure  # noqa: E402

FUZZ = settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
N_RPM = 1800.0


def cycle_bar(angle_deg, peak=40.0):
    """Motored-like pressure [bar] periodic in 720 deg with firing TDC at 0 deg (tdc0)."""
    a = (np.asarray(angle_deg) + 360.0) % 720.0 - 360.0
    return 1.0 + peak * np.exp(-(a**2) / 2000.0)


def write_mdf(path, groups):
    """groups: list of (master values, master name, sync type 1 time / 2 angle, [signals])."""
    m = MDF(version="4.10")
    for master, mname, sync, sigs in groups:
        m.append([
            Signal(np.asarray(v, float), master, name=n, unit=u, master_metadata=(mname, sync))
            for n, v, u in sigs
        ])
    m.save(path, overwrite=True)
    m.close()
    return path


@pytest.fixture(scope="module")
def angle_file(tmp_path_factory):
    """3 cycles, angle master -360..1799.5 deg, pressure in bar plus a temperature channel."""
    a = np.arange(-360.0, 1800.0, 0.5)
    p = cycle_bar(a) * (1.0 + 0.01 * np.floor((a + 360) / 720))  # cycles differ by 1 %
    f = tmp_path_factory.mktemp("mdf") / "angle.mf4"
    return write_mdf(f, [(a, "crank_angle", 2, [("Cyl1_Pressure", p, "bar"),
                                                  ("Coolant_T", 0 * a + 90, "degC")])])


@pytest.fixture(scope="module")
def time_file(tmp_path_factory):
    """Time master, 0.25 s at 1800 rpm sampled at 100 kHz (0.108 deg), angle 100 deg at t=0,
    records starting at t = 0; pressure in kPa; two groups."""
    fs = 100e3
    t = np.arange(0.0, 0.25, 1.0 / fs)
    a = 100.0 + 6.0 * N_RPM * t
    f = tmp_path_factory.mktemp("mdf") / "time.mf4"
    t2 = np.arange(0.0, 0.25, 0.01)
    return write_mdf(f, [
        (t, "time", 1, [("PCYL1", cycle_bar(a) * 100.0, "kPa"), ("PCYL2", cycle_bar(a) * 1e5, "Pa")]),
        (t2, "time", 1, [("Speed", 0 * t2 + N_RPM, "rpm")]),
    ])


# ----------------------------------------------------------------------------- angle master
def test_detected_and_read_with_angle_master(angle_file):
    assert detect_format(angle_file) == "mdf4"
    d = read_pressure(angle_file)  # the only pressure-like channel is found
    assert d.n_cycles == 3 and d.n_samples == 1440
    np.testing.assert_array_equal(d.cycle_ids, [1, 2, 3])
    np.testing.assert_allclose(np.rad2deg(d.theta[[0, -1]]), [-360.0, 359.5])
    expected = cycle_bar(np.rad2deg(d.theta)) * 1e5
    for k in range(3):
        np.testing.assert_allclose(d.pressure[k], expected * (1 + 0.01 * k), rtol=1e-12)
    assert d.convention == "tdc0" and d.source == str(angle_file)


def test_angle_master_offset_and_resolution(angle_file):
    d = read_pressure(angle_file, channel="Cyl1_Pressure", angle_offset_deg=0.5, resolution_deg=1.0)
    assert d.n_cycles == 3
    np.testing.assert_allclose(np.diff(d.theta), math.radians(1.0), rtol=1e-9)
    # the master is shifted by +0.5 deg: the sample recorded at -0.5 deg belongs to 0 deg
    i = int(np.argmin(np.abs(d.theta)))
    assert abs(d.theta[i]) < 1e-9
    assert d.pressure[0, i] == pytest.approx(cycle_bar(-0.5) * 1e5, rel=1e-12)


def test_angle_master_paper_convention_is_checked(tmp_path):
    a = np.arange(0.0, 1440.0, 1.0)  # 0..720 paper-style angles, two cycles
    f = write_mdf(tmp_path / "paper.mf4", [(a, "angle", 2, [("p_cyl", cycle_bar(a - 360.0), "bar")])])
    d = read_pressure(f, convention="paper")
    assert d.n_cycles == 2
    np.testing.assert_allclose(np.rad2deg(d.theta[[0, -1]]), [-360.0, 359.0])
    assert d.pressure[0, 360] == pytest.approx(41e5)
    with pytest.raises(PressureFileError, match="paper"):
        read_pressure(f, convention="tdc0")


def test_angle_master_in_radians(tmp_path):
    a = np.arange(-360.0, 360.0, 1.0)
    f = tmp_path / "rad.mf4"
    m = MDF(version="4.10")
    m.append([Signal(cycle_bar(a), np.deg2rad(a), name="pressure", unit="bar",
                     master_metadata=("crank_angle", 2))])
    m.save(f, overwrite=True)
    m.close()
    # asammdf stores the angle master with unit "deg"; patch the unit to rad via a copy
    with MDF(f) as src:
        src.groups[0].channels[src.masters_db[0]].unit = "rad"
        src.save(tmp_path / "rad2.mf4", overwrite=True)
    d = read_pressure(tmp_path / "rad2.mf4")
    np.testing.assert_allclose(np.rad2deg(d.theta[[0, -1]]), [-360.0, 359.0])


# ----------------------------------------------------------------------------- time master
def test_time_master_needs_speed_and_offset(time_file):
    with pytest.raises(PressureFileError, match=r"time master.*speed_rpm.*angle_offset_deg") as e:
        read_pressure(time_file, channel="PCYL1")
    assert str(time_file) in str(e.value) and "'PCYL1'" in str(e.value)
    with pytest.raises(PressureFileError, match="missing: angle_offset_deg"):
        read_pressure(time_file, channel="PCYL1", speed_rpm=N_RPM)


def test_time_master_converted_to_angle(time_file):
    d = read_pressure(time_file, channel="PCYL1", speed_rpm=N_RPM, angle_offset_deg=100.0)
    # 100..2800 deg: complete tdc0 cycles start at 360 and 1080 and 1800 deg (ends 2520)
    assert d.n_cycles == 3
    step = 6.0 * N_RPM / 100e3  # 0.108 deg per sample, rounded to divide 720 deg
    n = round(720.0 / step)
    assert d.n_samples == n
    np.testing.assert_allclose(np.diff(d.theta), math.radians(720.0 / n), rtol=1e-9)
    assert np.rad2deg(d.theta[0]) == pytest.approx(-360.0)
    expected = cycle_bar(np.rad2deg(d.theta)) * 1e5
    # linear interpolation of a 0.108 deg record: error ~ step^2 p''/8, tiny
    np.testing.assert_allclose(d.pressure, np.broadcast_to(expected, d.pressure.shape), rtol=2e-4)
    assert d.pressure.max() == pytest.approx(41e5, rel=1e-4)


def test_time_master_names_the_partial_cycles_it_drops(time_file):
    d = read_pressure(time_file, channel="PCYL1", speed_rpm=N_RPM, angle_offset_deg=100.0)
    note, = d.notes  # as csv-long names the short cycles it keeps, in cycle_problems
    assert "dropped the incomplete cycle(s)" in note
    assert "100..360 deg before cycle 1" in note and "2520..2799.89 deg after cycle 3" in note
    whole = read_pressure(time_file, channel="PCYL1", speed_rpm=N_RPM, angle_offset_deg=360.0)
    assert "before cycle 1" not in whole.notes[0]  # the record starts a cycle


def test_time_master_wildcard_and_resolution(time_file):
    d = read_pressure(time_file, channel="*cyl2", speed_rpm=N_RPM, angle_offset_deg=100.0,
                      resolution_deg=0.5)
    assert d.n_samples == 1440 and d.n_cycles == 3
    d1 = read_pressure(time_file, channel="pcyl1", speed_rpm=N_RPM, angle_offset_deg=100.0,
                       resolution_deg=0.5)  # case-insensitive exact name
    np.testing.assert_allclose(d.pressure, d1.pressure, rtol=1e-12)  # kPa and Pa channels agree


def test_time_master_offset_moves_the_cycles(time_file):
    # if the angle at t = 0 were 460 deg instead of 100, the same samples are 360 deg later
    a = read_pressure(time_file, channel="PCYL1", speed_rpm=N_RPM, angle_offset_deg=100.0,
                      resolution_deg=1.0)
    b = read_pressure(time_file, channel="PCYL1", speed_rpm=N_RPM, angle_offset_deg=460.0,
                      resolution_deg=1.0)
    i0 = int(np.argmin(np.abs(a.theta)))
    assert a.pressure[0, i0] == pytest.approx(41e5, rel=1e-4)  # TDC at theta = 0
    assert b.pressure[0, i0] < 2e5  # now gas-exchange TDC sits at theta = 0


def test_time_master_too_short(tmp_path):
    t = np.arange(0.0, 0.05, 1e-5)  # 540 deg at 1800 rpm
    f = write_mdf(tmp_path / "short.mf4",
                  [(t, "time", 1, [("pressure", cycle_bar(6 * N_RPM * t), "bar")])])
    with pytest.raises(PressureFileError, match="at least one complete 720 deg cycle"):
        read_pressure(f, speed_rpm=N_RPM, angle_offset_deg=0.0)


def test_bad_resolution(time_file):
    with pytest.raises(PressureFileError, match="does not divide"):
        read_pressure(time_file, channel="PCYL1", speed_rpm=N_RPM, angle_offset_deg=0.0,
                      resolution_deg=0.7)


# ----------------------------------------------------------------------------- channels, errors
def test_missing_channel_lists_available(time_file):
    with pytest.raises(PressureFileError) as e:
        read_pressure(time_file, channel="Cylinder_Pressure")
    msg = str(e.value)
    assert str(time_file) in msg and "'Cylinder_Pressure'" in msg
    assert "available channels: 'PCYL1', 'PCYL2', 'Speed'" in msg
    assert "'time'" not in msg  # masters are not offered


def test_wildcard_errors(time_file):
    with pytest.raises(PressureFileError, match=r"matches 2 channels \('PCYL1', 'PCYL2'\)"):
        read_pressure(time_file, channel="PCYL*")
    with pytest.raises(PressureFileError, match="matches no channel; available channels"):
        read_pressure(time_file, channel="*boost*")
    with pytest.raises(PressureFileError, match="several channels look like cylinder pressure"):
        read_pressure(time_file)


def test_wrong_channel_unit_and_unit_conflict(time_file, angle_file):
    with pytest.raises(PressureFileError, match="channel 'Speed' has unit 'rpm'; expected a pressure unit"):
        read_pressure(time_file, channel="Speed")
    with pytest.raises(PressureFileError, match="states pressure in bar"):
        read_pressure(angle_file, channel="Cyl1_Pressure", pressure_unit="kPa")


def test_implausible_pressure_names_channel(tmp_path):
    a = np.arange(-360.0, 360.0, 1.0)
    f = write_mdf(tmp_path / "pa.mf4", [(a, "angle", 2, [("pressure", cycle_bar(a), "")])])
    assert read_pressure(f).pressure.max() == pytest.approx(41e5)  # empty unit: bar
    with pytest.raises(PressureFileError, match=r"channel 'pressure'.*pressure_unit='bar'"):
        read_pressure(f, pressure_unit="Pa")


def test_non_finite_sample_costs_only_its_cycle(tmp_path):
    a = np.arange(-360.0, 360.0, 1.0)
    p = np.concatenate([cycle_bar(a)] * 3)
    p[a.size + 17] = np.nan  # cycle 2, -343 deg
    a3 = np.concatenate([a, a + 720, a + 1440])
    f = write_mdf(tmp_path / "nan.mf4", [(a3, "angle", 2, [("pressure", p, "bar")])])
    d = read_pressure(f)
    assert d.cycle_problems == ("", "NaN at -343 deg", "")
    # resampled: the NaN spoils only the targets next to it, in its own cycle
    e = read_pressure(f, resolution_deg=0.5)
    assert e.cycle_problems[0] == e.cycle_problems[2] == ""
    assert e.cycle_problems[1].startswith("NaN at -343")


def test_same_name_in_two_groups_needs_group(tmp_path):
    a = np.arange(-360.0, 360.0, 1.0)
    f = write_mdf(tmp_path / "two.mf4", [(a, "angle", 2, [("pressure", cycle_bar(a), "bar")]),
                                          (a, "angle", 2, [("pressure", 2 * cycle_bar(a), "bar")])])
    with pytest.raises(PressureFileError, match=r"occurs in groups \[0, 1\]; pass group="):
        read_pressure(f)
    assert read_pressure(f, group=1).pressure.max() == pytest.approx(82e5)


def test_options_are_checked(angle_file):
    with pytest.raises(PressureFileError, match="does not take"):
        read_pressure(angle_file, bogus=1)
    with pytest.raises(PressureFileError, match="group must be a 0-based integer"):
        read_pressure(angle_file, format="mdf4", group="x")
    with pytest.raises(PressureFileError, match="angle_offset_deg must be finite"):
        read_pressure(angle_file, angle_offset_deg=float("nan"))


def test_missing_empty_and_foreign_files(tmp_path):
    with pytest.raises(PressureFileError, match="not found"):
        read_pressure(tmp_path / "none.mf4", format="mdf4")
    (tmp_path / "empty.mf4").write_bytes(b"")
    with pytest.raises(PressureFileError, match="empty"):
        read_pressure(tmp_path / "empty.mf4")
    (tmp_path / "text.mf4").write_text("crank_angle_deg,pressure_bar\n0,1\n")
    with pytest.raises(PressureFileError, match="MDF file identification"):
        read_pressure(tmp_path / "text.mf4")


# ----------------------------------------------------------------------------- properties
@FUZZ
@given(data=st.binary(min_size=0, max_size=2000), prefix=st.sampled_from([b"", b"MDF     4.10    "]))
def test_fuzz_random_bytes(tmp_path, data, prefix):
    f = tmp_path / "fuzz.mf4"
    f.write_bytes(prefix + data)
    with pytest.raises(PressureFileError):
        read_pressure(f, speed_rpm=N_RPM, angle_offset_deg=0.0)


@pytest.mark.slow
@FUZZ
@given(frac=st.floats(0.0, 0.999))
def test_fuzz_truncated_file(tmp_path, angle_file, frac):
    raw = angle_file.read_bytes()
    f = tmp_path / "cut.mf4"
    f.write_bytes(raw[: int(frac * len(raw))])
    with pytest.raises(PressureFileError):
        read_pressure(f)


@pytest.mark.slow
@FUZZ
@given(pos=st.lists(st.integers(0, 10**9), min_size=1, max_size=8), val=st.integers(0, 255))
def test_fuzz_mutated_file_reads_or_fails_cleanly(tmp_path, time_file, pos, val):
    raw = bytearray(time_file.read_bytes())
    for p in pos:
        raw[p % len(raw)] = val
    f = tmp_path / "mut.mf4"
    f.write_bytes(bytes(raw))
    try:
        d = read_pressure(f, channel="PCYL1", speed_rpm=N_RPM, angle_offset_deg=100.0)
    except PressureFileError:
        return
    assert np.all(np.isfinite(d.pressure))
