"""Pressure-file readers and writer: formats, validation, errors, fuzzing, real data."""

import dataclasses
import math
import pickle
import textwrap
from pathlib import Path

import numpy as np
import pytest
import scipy.io
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from enclosed_mass.physics import geometry
from enclosed_mass import preprocessing as pp
from enclosed_mass.models.description import load_engine
from enclosed_mass.io import (
    FORMATS,
    PRESSURE_UNITS,
    PressureData,
    PressureFileError,
    check_pressure_plausibility,
    detect_format,
    iter_pressure_chunks,
    read_pressure,
    write_long_csv,
)
from enclosed_mass.io.plausibility import POLYTROPIC_EXPONENT_RANGE, compression_exponent

YANMAR = Path(__file__).resolve().parents[2] / "shared" / "data" / "yanmar-l100v"
DEG = np.pi / 180
FUZZ = settings(
    max_examples=50, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


# --- synthetic data and writers ------------------------------------------------------


def motored_bar(angle_deg, n_cycles=3, seed=0):
    """Motored-like pressure [bar], shape (n_cycles, n): polytropic plus noise; peak ~60 bar."""
    th = np.deg2rad(np.asarray(angle_deg, dtype=float))
    v = geometry.volume(th, 0.086, 0.075, 0.118, 21.2)
    base = (v.max() / v) ** 1.35
    rng = np.random.default_rng(seed)
    return base[None, :] * (1 + 0.01 * rng.standard_normal((n_cycles, th.size)))


ANG = np.arange(-360.0, 360.0, 20.0)  # small files keep fuzzing fast
P = motored_bar(ANG)


def csv_long_text(angle=ANG, p=P, cycles=True, layout="restart", header=None):
    header = header or (
        "cycle,crank_angle_deg,pressure_bar" if cycles else "crank_angle_deg,pressure_bar"
    )
    lines = [header]
    for k, row in enumerate(p):
        a = angle + (720.0 * k if layout == "continuous" else 0.0)
        for ai, pi in zip(a, row):
            lines.append(f"{k + 1},{ai:.10g},{pi:.10g}" if cycles else f"{ai:.10g},{pi:.10g}")
    return "\n".join(lines) + "\n"


def wide_text(angle=ANG, p=P, placeholder=False, eol="\n", trailing="\t"):
    rows = []
    if placeholder:
        rows.append("\t".join([f"{angle[0] - 0.2:.5f}"] + ["0.98138"] * p.shape[0]) + trailing)
    for j, a in enumerate(angle):
        rows.append("\t".join([f"{a:.5f}"] + [f"{x:.5f}" for x in p[:, j]]) + trailing)
    return eol.join(rows) + eol


def indicating_text(angle=ANG, p=P, delim=";", decimal=",", angle_unit="°KW", extra=True):
    def num(x):
        return f"{x:.6f}".replace(".", decimal)

    head = ["Zyklus", "Kurbelwinkel", "Zylinderdruck"] + (["Zeit"] if extra else [])
    units = ["-", angle_unit, "bar"] + (["ms"] if extra else [])
    lines = [delim.join(head), delim.join(units)]
    for k, row in enumerate(p):
        for j, (a, x) in enumerate(zip(angle, row)):
            cells = [str(k + 1) if j == 0 else "", num(a), num(x)] + (
                [num(0.1 * j)] if extra else []
            )
            lines.append(delim.join(cells))
    return "\r\n".join(lines) + "\r\n"


def write(tmp_path, name, content):
    f = tmp_path / name
    if isinstance(content, bytes):
        f.write_bytes(content)
    else:
        f.write_text(content, encoding="utf-8")
    return f


def outcome(path, **kw):
    """The reader's result or its PressureFileError; any other exception fails the test."""
    try:
        return read_pressure(path, **kw)
    except PressureFileError as exc:
        assert str(path) in str(exc)
        return exc


# --- PressureData --------------------------------------------------------------------


def make_data(**kw):
    args = dict(theta=np.deg2rad(ANG), pressure=P * 1e5, cycle_ids=[1, 2, 3], source="x.csv")
    args.update(kw)
    return PressureData(**args)


def test_pressure_data_properties_and_read_only():
    d = make_data()
    assert (d.n_cycles, d.n_samples) == (3, ANG.size)
    assert d.resolution == pytest.approx(20 * DEG)
    np.testing.assert_array_equal(d.cycle(1), P[1] * 1e5)
    np.testing.assert_array_equal(d.cycle(-1), P[2] * 1e5)
    with pytest.raises(IndexError):
        d.cycle(3)
    with pytest.raises(ValueError):
        d.pressure[0, 0] = 1.0  # read-only
    with pytest.raises(AttributeError):
        d.source = "y"  # frozen


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(pressure=P[:, :-1] * 1e5), "shape"),
        (dict(pressure=P[0] * 1e5), "shape"),
        (dict(cycle_ids=[1, 2]), "cycle_ids"),
        (dict(cycle_ids=[1, 1, 2]), "duplicates"),
        (dict(cycle_ids=[1.5, 2, 3]), "integers"),
        (dict(theta=np.deg2rad(ANG[::-1])), "strictly increasing"),
        (dict(theta=np.deg2rad(ANG * 1.5)), "spans"),
        (dict(convention="crank"), "convention"),
    ],
)
def test_pressure_data_rejects_inconsistent_input(kw, match):
    with pytest.raises(PressureFileError, match=match):
        make_data(**kw)


@pytest.mark.parametrize("bad, word", [(np.nan, "NaN"), (np.inf, "inf"), (-np.inf, "-inf")])
def test_pressure_data_flags_the_cycle_of_a_non_finite_value(bad, word):
    p = P.copy() * 1e5
    p[1, 5] = bad
    d = make_data(pressure=p)
    assert d.cycle_problems == ("", f"{word} at -260 deg", "")
    np.testing.assert_array_equal(d.good_cycles, [True, False, True])


def test_error_message_and_pickle():
    e = PressureFileError("f.txt", "expected a number", row=3, column="2 (p)")
    assert isinstance(e, ValueError)
    assert str(e) == "f.txt, row 3, column 2 (p): expected a number"
    e2 = pickle.loads(pickle.dumps(e))
    assert (str(e2), e2.row, e2.column) == (str(e), 3, "2 (p)")


# --- csv-long ------------------------------------------------------------------------


@pytest.mark.parametrize(
    "cycles, layout",
    [(True, "restart"), (False, "restart"), (False, "continuous"), (True, "continuous")],
)
def test_csv_long_layouts(tmp_path, cycles, layout):
    f = write(tmp_path, "p.csv", csv_long_text(cycles=cycles, layout=layout))
    d = read_pressure(f)
    assert detect_format(f) == "csv-long"
    np.testing.assert_allclose(d.theta, np.deg2rad(ANG))
    np.testing.assert_allclose(d.pressure, P * 1e5, rtol=1e-9)
    np.testing.assert_array_equal(d.cycle_ids, [1, 2, 3])
    assert d.source == str(f) and d.convention == "tdc0"


def test_csv_long_cycle_column_requires_same_angles(tmp_path):
    lines = csv_long_text(cycles=True).splitlines()
    lines[1 + ANG.size] = "2,-355," + lines[1 + ANG.size].rsplit(",", 1)[1]
    f = write(tmp_path, "p.csv", "\n".join(lines) + "\n")
    with pytest.raises(PressureFileError, match="same angles") as info:
        read_pressure(f)
    assert info.value.row == 2 + ANG.size  # first row of cycle 2


@pytest.mark.parametrize(
    "col, factor", [("pressure_pa", 1e5), ("pressure_kpa", 100.0), ("pressure_mpa", 0.1)]
)
def test_csv_long_unit_from_header(tmp_path, col, factor):
    f = write(tmp_path, "p.csv", csv_long_text(p=P * factor, header=f"cycle,crank_angle_deg,{col}"))
    np.testing.assert_allclose(read_pressure(f).pressure, P * 1e5, rtol=1e-9)


def test_csv_long_plain_pressure_column_uses_pressure_unit(tmp_path):
    f = write(tmp_path, "p.csv", csv_long_text(p=P * 100, header="cycle,crank_angle_deg,pressure"))
    np.testing.assert_allclose(read_pressure(f, pressure_unit="kpa").pressure, P * 1e5, rtol=1e-9)
    with pytest.raises(PressureFileError, match="pressure_unit='kPa'"):
        read_pressure(f)  # default bar: peaks of ~6000 bar are implausible


def test_csv_long_unit_conflict_is_an_error(tmp_path):
    f = write(tmp_path, "p.csv", csv_long_text())
    with pytest.raises(PressureFileError, match="states pressure in bar"):
        read_pressure(f, pressure_unit="Pa")


def test_csv_long_wrong_unit_in_header_suggests_the_right_one(tmp_path):
    f = write(tmp_path, "p.csv", csv_long_text(header="cycle,crank_angle_deg,pressure_pa"))
    with pytest.raises(PressureFileError, match=r"probably wrong.*pressure_unit='bar'"):
        read_pressure(f)


def test_csv_long_channel_and_comments(tmp_path):
    lines = csv_long_text(header="cycle,crank_angle_deg,pressure_bar").splitlines()
    # a second, bogus pressure column under another name, plus comments and blank lines
    out = ["# exported by a test", "", lines[0] + ",p_cyl2"] + [ln + ",1.0" for ln in lines[1:]]
    f = write(tmp_path, "p.csv", "\r\n".join(out) + "\r\n")
    with pytest.raises(PressureFileError, match=r"several pressure columns fit: \['pressure_bar', "
                       r"'p_cyl2'\]; name them with columns="):
        read_pressure(f)  # two columns fit: asked, not guessed
    d = read_pressure(f, channel="PRESSURE_BAR")
    np.testing.assert_allclose(d.pressure, P * 1e5, rtol=1e-9)
    with pytest.raises(PressureFileError, match="peak pressure"):
        read_pressure(f, channel="p_cyl2")  # plain name: bar by default, peak 1 bar
    with pytest.raises(PressureFileError, match="no column named"):
        read_pressure(f, channel="nope")


@pytest.mark.parametrize(
    "mutate, match, row",
    [
        (lambda ls: ls[:5] + [ls[5].rsplit(",", 1)[0]] + ls[6:], "truncated row", 6),
        (lambda ls: ls[:4] + ["1,-300,abc"] + ls[5:], "'abc' is not a number", 5),
        (lambda ls: ls[:4] + ["nan,-300,1"] + ls[5:], "not finite", 5),
        (lambda ls: ls[:4] + ["1,inf,1"] + ls[5:], "not finite", 5),
        (lambda ls: ls[:4] + ["1.5,-300,1.0"] + ls[5:], "not an integer", 5),
        (lambda ls: ls[:3] + [ls[4], ls[3]] + ls[5:], "does not increase", 5),
        (lambda ls: ls[:3] + [ls[3]] + ls[3:], "does not increase", 5),
        (lambda ls: ls + ["3,360,1.0"], "has 37 rows, expected 36", 2 + 2 * ANG.size),
        (lambda ls: ls + [ls[1]], "appears again", 2 + 3 * ANG.size),
        (lambda ls: ls[:5] + [ls[5] + ",7"] + ls[6:], "has 4 fields, expected 3", 6),
    ],
)
def test_csv_long_bad_rows_name_the_row(tmp_path, mutate, match, row):
    lines = csv_long_text().splitlines()
    f = write(tmp_path, "bad.csv", "\n".join(mutate(lines)) + "\n")
    with pytest.raises(PressureFileError, match=match) as info:
        read_pressure(f)
    if row is not None:
        assert info.value.row == row
    assert "bad.csv" in str(info.value)


@pytest.mark.parametrize(
    "mutate, problem",
    [
        (lambda ls: ls[:4] + ["1,-300,nan"] + ls[5:], "NaN at -300 deg"),
        (lambda ls: ls[:4] + ["1,-300,inf"] + ls[5:], "inf at -300 deg"),
        (lambda ls: ls[:4] + ["1,-300,1e999"] + ls[5:], "inf at -300 deg"),
        (lambda ls: ls[:4] + ["1,-300,-inf"] + ls[5:], "-inf at -300 deg"),
        (lambda ls: ls[:4] + ["1,-300,500"] + ls[5:], "spike: 500 bar at -300 deg"),
        (lambda ls: ls[:4] + ["1,-300,1e6"] + ls[5:], "spike: 1e+06 bar at -300 deg"),
        (lambda ls: ls[:4] + ["1,-300,1e300"] + ls[5:], "spike: 1e+300 bar at -300 deg"),
    ],
)
def test_csv_long_one_bad_sample_costs_only_its_cycle(tmp_path, mutate, problem):
    lines = csv_long_text().splitlines()
    f = write(tmp_path, "bad.csv", "\n".join(mutate(lines)) + "\n")
    d = read_pressure(f)
    assert d.cycle_problems == (problem, "", "")
    np.testing.assert_allclose(d.pressure[1:] / 1e5, P[1:], rtol=1e-9)


@pytest.mark.parametrize("fmt", ["csv-long", "csv-long-nocycle", "wide-text", "indicating-csv"])
def test_every_text_reader_flags_nan_spike_dropout_and_keeps_the_rest(tmp_path, fmt):
    p = motored_bar(ANG, n_cycles=6, seed=3)
    p[0, 4] = np.nan  # -280 deg
    p[2, 18] = 1e6  # a 1e6 bar spike at TDC (0 deg)
    p[3] = 1.0 + 0.001 * np.arange(ANG.size) / ANG.size  # dropout: peak about 1 bar
    p[4, 9] = p[4, 9] + 0.6 * p[:, 18].max()  # a one-sample spike of 37 bar at -180 deg
    text = {
        "csv-long": lambda: csv_long_text(p=p),
        "csv-long-nocycle": lambda: csv_long_text(p=p, cycles=False, layout="continuous"),
        "wide-text": lambda: wide_text(p=p).replace("nan", "NaN"),
        "indicating-csv": lambda: indicating_text(p=p),
    }[fmt]()
    d = read_pressure(write(tmp_path, "f.txt", text), format=FORMAT_OF.get(fmt, fmt))
    probs = d.cycle_problems
    assert probs[0] == "NaN at -280 deg"
    assert probs[1] == "" and probs[5] == ""
    assert probs[2] == "spike: 1e+06 bar at 0 deg"
    assert probs[3].startswith("dropout: peak 1 bar, median cycle ")
    assert probs[4].startswith("spike: ") and "at -180 deg" in probs[4]
    np.testing.assert_allclose(d.pressure[[1, 5]] / 1e5, p[[1, 5]], rtol=1e-5)


def test_short_cycle_is_padded_and_flagged(tmp_path):
    lines = csv_long_text().splitlines()
    f = write(tmp_path, "short.csv", "\n".join(lines[:-1]) + "\n")  # cycle 3 loses -> 340 deg
    d = read_pressure(f)
    assert d.pressure.shape == (3, ANG.size)
    assert d.cycle_problems == ("", "", f"short cycle: {ANG.size - 1} of {ANG.size} samples")
    assert np.isnan(d.pressure[2, -1]) and np.all(np.isfinite(d.pressure[2, :-1]))
    # a short cycle whose first samples are missing lands on the same grid
    g = write(tmp_path, "late.csv", "\n".join([lines[0]] + lines[3:]) + "\n")
    e = read_pressure(g)
    assert e.cycle_problems[0] == f"short cycle: {ANG.size - 2} of {ANG.size} samples"
    assert np.all(np.isnan(e.pressure[0, :2]))
    np.testing.assert_allclose(e.pressure[0, 2:] / 1e5, P[0, 2:], rtol=1e-9)

@pytest.mark.parametrize(
    "text, match",
    [
        ("", "empty"),
        ("   \n\n", "empty"),
        ("crank_angle_deg,pressure_bar\n", "no data rows"),
        ("crank_angle_deg\n1\n2\n", "fewer than two columns"),
        ("time_s,pressure_bar\n1,2\n", r"no angle column recognised; columns found: \['time_s', "
         r"'pressure_bar'\]"),
        ("crank_angle_deg,temperature\n1,2\n", "no pressure column"),
        ("crank_angle_deg,pressure_bar,pressure_pa\n1,2,3\n", "several pressure columns"),
        ("crank_angle_deg,pressure_bar\n-10,50\n", "at least 2"),
    ],
)
def test_csv_long_bad_files(tmp_path, text, match):
    f = write(tmp_path, "bad.csv", text)
    with pytest.raises(PressureFileError, match=match):
        read_pressure(f, format="csv-long")


def test_csv_long_truncated_last_cycle_without_cycle_column(tmp_path):
    lines = csv_long_text(cycles=False, layout="continuous").splitlines()[:-5]
    f = write(tmp_path, "p.csv", "\n".join(lines) + "\n")
    d = read_pressure(f)
    assert d.cycle_problems == ("", "", f"short cycle: {ANG.size - 5} of {ANG.size} samples")
    assert np.all(np.isnan(d.pressure[2, -5:]))


def test_paper_convention_and_mismatch(tmp_path):
    f = write(tmp_path, "p.csv", csv_long_text(angle=ANG + 360.0))
    d = read_pressure(f, convention="paper")
    np.testing.assert_allclose(d.theta, np.deg2rad(ANG), atol=1e-12)
    assert d.convention == "paper"
    with pytest.raises(PressureFileError, match="convention='paper'"):
        read_pressure(f)  # tdc0 default: 0..700 deg looks like paper
    g = write(tmp_path, "q.csv", csv_long_text())
    with pytest.raises(PressureFileError, match="suggest 'tdc0'"):
        read_pressure(g, convention="paper")


# --- writer round trip ---------------------------------------------------------------


@pytest.mark.parametrize("convention", ["tdc0", "paper"])
def test_write_read_round_trip(tmp_path, convention):
    d = make_data(cycle_ids=[7, 3, 12])
    f = write_long_csv(tmp_path / "out.csv", d, convention=convention)
    assert f.read_text().splitlines()[0] == "cycle,crank_angle_deg,pressure_bar"
    e = read_pressure(f, convention=convention)
    np.testing.assert_allclose(e.theta, d.theta, rtol=0, atol=1e-12)
    np.testing.assert_allclose(e.pressure, d.pressure, rtol=1e-11)
    np.testing.assert_array_equal(e.cycle_ids, [7, 3, 12])


@settings(
    max_examples=50, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    n_cycles=st.integers(1, 4),
    n_samples=st.integers(2, 40),
    start=st.floats(-360, 0),
    span=st.floats(10, 720),
    convention=st.sampled_from(["tdc0", "paper"]),
    seed=st.integers(0, 2**16),
)
def test_round_trip_property(tmp_path, n_cycles, n_samples, start, span, convention, seed):
    theta = np.deg2rad(np.linspace(start, min(start + span, 360.0), n_samples))
    assume(np.all(np.diff(theta) > 1e-9))
    rng = np.random.default_rng(seed)
    p = rng.uniform(0.5e5, 100e5, (n_cycles, n_samples))
    p[:, 0] = 50e5  # plausible peak in every cycle
    ids = rng.choice(10_000, size=n_cycles, replace=False)
    d = PressureData(theta=theta, pressure=p, cycle_ids=ids, source="mem", convention="tdc0")
    f = write_long_csv(tmp_path / "rt.csv", d, convention=convention)
    e = read_pressure(f, convention=convention)
    np.testing.assert_allclose(e.theta, d.theta, rtol=0, atol=1e-10)
    np.testing.assert_allclose(e.pressure, d.pressure, rtol=1e-10)
    np.testing.assert_array_equal(e.cycle_ids, ids)


def test_writer_rejects_unknown_convention(tmp_path):
    with pytest.raises(ValueError, match="unknown angle convention"):
        write_long_csv(tmp_path / "x.csv", make_data(), convention="abs")


# --- wide-text -----------------------------------------------------------------------


def test_wide_text_placeholder_row_is_dropped(tmp_path):
    f = write(tmp_path, "w.txt", wide_text(placeholder=True, eol="\r\n"))
    assert detect_format(f) == "wide-text"
    d = read_pressure(f)
    np.testing.assert_allclose(d.theta, np.deg2rad(ANG), atol=1e-12)
    np.testing.assert_allclose(d.pressure, P * 1e5, rtol=1e-5)
    k = read_pressure(f, repeated_first_row="keep")
    assert k.n_samples == ANG.size + 1
    with pytest.raises(PressureFileError, match="repeated_first_row"):
        read_pressure(f, repeated_first_row="maybe")


def test_wide_text_distinct_first_row_is_kept(tmp_path):
    f = write(tmp_path, "w.txt", wide_text(trailing=""))
    assert read_pressure(f).n_samples == ANG.size
    assert read_pressure(f, repeated_first_row="drop").n_samples == ANG.size - 1


def test_wide_text_single_cycle_auto_keeps_first_row(tmp_path):
    f = write(tmp_path, "w.txt", wide_text(p=P[:1]))
    assert read_pressure(f).n_samples == ANG.size


@pytest.mark.parametrize(
    "text, match, row",
    [
        ("1.0\n2.0\n3.0\n", "at least 2", 1),
        ("angle p1 p2\n1 2 3\n", "not a number", 1),
        ("0 1 2\n1 3\n", "truncated row", 2),
        ("0 1 2\n1 3 4 5\n", "has 4 fields", 2),
        ("0 1 2\n0 3 4\n", "does not increase", 2),
        ("nan 50 2\n1 3 4\n", "not finite", 1),
        ("0 50 50\n", "at least 2", None),
    ],
)
def test_wide_text_bad_files(tmp_path, text, match, row):
    f = write(tmp_path, "w.txt", text)
    with pytest.raises(PressureFileError, match=match) as info:
        read_pressure(f, format="wide-text")
    assert info.value.row == row


def test_wide_text_units(tmp_path):
    f = write(tmp_path, "w.txt", wide_text(p=P * 1e5))
    np.testing.assert_allclose(read_pressure(f, pressure_unit="Pa").pressure, P * 1e5, rtol=1e-6)
    with pytest.raises(PressureFileError, match=r"probably wrong.*pressure_unit='Pa'"):
        read_pressure(f)
    # MPa read as bar is caught only if the true peak is below 20 bar (2 "bar")
    g = write(tmp_path, "g.txt", wide_text(p=P / 4 / 10))
    with pytest.raises(PressureFileError, match="pressure_unit='MPa'"):
        read_pressure(g)
    h = write(tmp_path, "h.txt", wide_text(p=P * 1e300))
    with pytest.raises(PressureFileError, match="no unit"):
        read_pressure(h)
    with pytest.raises(PressureFileError, match="unknown pressure unit"):
        read_pressure(f, pressure_unit="torr")
    with pytest.raises(PressureFileError, match="no header naming its columns"):
        read_pressure(f, channel="cycle 1")


# --- indicating-csv ------------------------------------------------------------------


@pytest.mark.parametrize("delim, decimal", [(";", ","), ("\t", ","), (";", ".")])
def test_indicating_csv(tmp_path, delim, decimal):
    f = tmp_path / "ind.csv"
    f.write_bytes(indicating_text(delim=delim, decimal=decimal).encode("cp1252"))  # '°' in Latin-1
    assert detect_format(f) == "indicating-csv"
    d = read_pressure(f)
    np.testing.assert_allclose(d.theta, np.deg2rad(ANG), atol=1e-12)
    np.testing.assert_allclose(d.pressure, P * 1e5, rtol=1e-6)
    np.testing.assert_array_equal(d.cycle_ids, [1, 2, 3])


def test_indicating_csv_rad_angles_and_no_cycle_column(tmp_path):
    text = indicating_text(angle=np.deg2rad(ANG), angle_unit="rad")
    lines = [";".join(ln.split(";")[1:]) for ln in text.splitlines()]
    f = write(tmp_path, "ind.csv", "\n".join(lines) + "\n")
    d = read_pressure(f, format="indicating-csv")
    np.testing.assert_allclose(d.theta, np.deg2rad(ANG), atol=1e-6)
    assert d.n_cycles == 3


def test_indicating_csv_channel_choice(tmp_path):
    text = indicating_text(extra=False)
    lines = text.splitlines()
    lines[0] += ";Saugrohrdruck"
    lines[1] += ";bar"
    lines[2:] = [ln + ";1,0" for ln in lines[2:]]
    f = write(tmp_path, "ind.csv", "\n".join(lines) + "\n")
    # the cylinder pressure's name wins over another column in bar, as in every table
    np.testing.assert_allclose(read_pressure(f).pressure, P * 1e5, rtol=1e-6)
    f = write(tmp_path, "ind2.csv", "\n".join(ln.replace("Saugrohrdruck", "Zylinderdruck2")
                                              for ln in lines) + "\n")
    with pytest.raises(PressureFileError, match="several pressure columns"):
        read_pressure(f)
    np.testing.assert_allclose(
        read_pressure(f, channel="zylinderdruck").pressure, P * 1e5, rtol=1e-6
    )


@pytest.mark.parametrize(
    "edit, match, row",
    [
        (lambda ls: [ls[0], ls[1], ";" + ls[2].split(";", 1)[1]] + ls[3:], "no cycle number", 3),
        (lambda ls: [ls[0], "-;furlong;bar;ms"] + ls[2:], "no angle column recognised", 1),
        (lambda ls: [ls[0], "-;°KW;V;ms"] + ls[2:], "no pressure column recognised", 1),
        (lambda ls: ls[:4] + [";-320,0;1,2,3;0"] + ls[5:], "not a number", 5),
        (lambda ls: ls[:4] + [";-320,0"] + ls[5:], "truncated row", 5),
        (lambda ls: ls[:4] + ["x;-320,0;1,0;0"] + ls[5:], "integer cycle number", 5),
        (lambda ls: ["Zyklus;Druck;Zylinderdruck;Zeit"] + ls[1:], "no angle column recognised", 1),
        (lambda ls: ["Zyklus"] + ls[2:], "header has 1 column", 1),
    ],
)
def test_indicating_csv_bad_files(tmp_path, edit, match, row):
    lines = indicating_text().splitlines()
    f = write(tmp_path, "ind.csv", "\n".join(edit(lines)) + "\n")
    with pytest.raises(PressureFileError, match=match) as info:
        read_pressure(f, format="indicating-csv")
    assert info.value.row == row


# --- matlab --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "variables",
    [
        {"crank_angle_deg": ANG, "pressure_bar": P.T},  # columns = cycles
        {"CA": ANG[None, :], "p": P},  # rows = cycles, row-vector angle
        {"angle": ANG, "pressure_pa": P.T * 1e5},  # unit from the name
        {"theta": np.tile(ANG[:, None], (1, 3)), "pcyl": P.T},  # 2D angle repeating a grid
        {"ca": np.concatenate([ANG + 720 * k for k in range(3)]), "p": P.ravel()},  # continuous
    ],
)
def test_matlab_layouts(tmp_path, variables):
    f = tmp_path / "m.mat"
    scipy.io.savemat(f, {**variables, "speed": 1800.0, "note": "x"})
    assert detect_format(f) == "matlab"
    d = read_pressure(f)
    np.testing.assert_allclose(d.theta, np.deg2rad(ANG), atol=1e-12)
    np.testing.assert_allclose(d.pressure, P * 1e5, rtol=1e-12)


def test_matlab_nan_costs_only_its_cycle(tmp_path):
    p = P.copy()
    p[1, 3] = np.nan
    f = tmp_path / "n.mat"
    scipy.io.savemat(f, {"crank_angle_deg": ANG, "pressure_bar": p.T})
    d = read_pressure(f)
    assert d.cycle_problems == ("", "NaN at -300 deg", "")
    # a continuous record cut short: the last cycle is padded and flagged
    scipy.io.savemat(f, {"ca": np.concatenate([ANG + 720 * k for k in range(3)])[:-4],
                         "p": P.ravel()[:-4]})
    assert read_pressure(f).cycle_problems[2] == f"short cycle: {ANG.size - 4} of {ANG.size} samples"


def test_matlab_errors_list_variables(tmp_path):
    f = tmp_path / "m.mat"
    scipy.io.savemat(f, {"alpha": ANG, "druck": P.T})
    with pytest.raises(
        PressureFileError, match=r"no crank-angle variable found among \['alpha', 'druck'\]"
    ):
        read_pressure(f)
    d = read_pressure(f, channel="druck", angle_variable="alpha")
    assert d.n_cycles == 3
    with pytest.raises(PressureFileError, match="no numeric variable 'x'"):
        read_pressure(f, channel="x", angle_variable="alpha")
    g = tmp_path / "g.mat"
    scipy.io.savemat(g, {"ca": ANG, "p": P[:, :-1].T})
    with pytest.raises(PressureFileError, match="neither dimension"):
        read_pressure(g)
    h = tmp_path / "h.mat"
    scipy.io.savemat(h, {"ca": ANG[::-1], "p": P.T})
    with pytest.raises(PressureFileError, match="does not increase"):
        read_pressure(h)


def test_matlab_corrupt_file(tmp_path):
    f = write(tmp_path, "m.mat", b"MATLAB 5.0 MAT-file garbage" + bytes(range(256)))
    with pytest.raises(PressureFileError, match="MATLAB"):
        read_pressure(f)


# --- detection and dispatch ----------------------------------------------------------


def test_mdf4_needs_asammdf(tmp_path):
    f = write(tmp_path, "rec.mf4", b"MDF     4.10    ")
    assert detect_format(f) == "mdf4"
    with pytest.raises(PressureFileError, match="mdf4"):
        read_pressure(f)
    try:
        import asammdf  # noqa: F401
    except ImportError:
        with pytest.raises(PressureFileError, match="optional dependency asammdf"):
            read_pressure(f)


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(format="xlsx"), "unknown format"),
        (dict(convention="TDC"), "unknown angle convention"),
        (dict(pressure_unit="atm"), "unknown pressure unit"),
        (dict(speed_rpm=-5), "speed_rpm"),
        (dict(speed_rpm="fast"), "speed_rpm"),
        (dict(bogus=1), "does not take"),
    ],
)
def test_bad_arguments(tmp_path, kw, match):
    f = write(tmp_path, "p.csv", csv_long_text())
    with pytest.raises(PressureFileError, match=match):
        read_pressure(f, **kw)


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(PressureFileError, match="not found"):
        read_pressure(tmp_path / "nope.csv")
    with pytest.raises(PressureFileError, match="directory"):
        read_pressure(tmp_path)
    for fmt in ("csv-long", "wide-text", "indicating-csv", "matlab"):
        with pytest.raises(PressureFileError, match="not found"):
            read_pressure(tmp_path / "nope.x", format=fmt)


@pytest.mark.parametrize("content", [b"", b"# only a comment\n", b"hello world\n", b"\x00\x01\x02"])
def test_undetectable_files(tmp_path, content):
    f = write(tmp_path, "x.dat", content)
    with pytest.raises(PressureFileError):
        detect_format(f)


def test_speed_rpm_accepted(tmp_path):
    f = write(tmp_path, "p.csv", csv_long_text())
    assert read_pressure(f, speed_rpm=1800).n_cycles == 3


def test_formats_and_units_constants():
    assert set(FORMATS) == {"csv-long", "wide-text", "indicating-csv", "matlab", "mdf4", "hdf5",
                            "parquet", "tdms", "excel"}
    assert PRESSURE_UNITS == ("Pa", "kPa", "bar", "MPa", "psi", "mbar")


# --- fuzzing: bad input gives PressureFileError, never another exception -------------

VALID = {
    "csv-long": csv_long_text().encode(),
    "csv-long-nocycle": csv_long_text(cycles=False, layout="continuous").encode(),
    "wide-text": wide_text(placeholder=True).encode(),
    "indicating-csv": indicating_text().encode("cp1252"),
}
FORMAT_OF = {"csv-long-nocycle": "csv-long"}


@FUZZ
@given(
    data=st.binary(max_size=2000),
    fmt=st.sampled_from([None, "csv-long", "wide-text", "indicating-csv", "matlab"]),
)
def test_fuzz_random_bytes(tmp_path, data, fmt):
    f = write(tmp_path, "fuzz.mat" if fmt == "matlab" else "fuzz.txt", data)
    result = outcome(f, format=fmt)
    assert isinstance(result, (PressureData, PressureFileError))


@FUZZ
@given(kind=st.sampled_from(sorted(VALID)), cut=st.floats(0, 1))
def test_fuzz_truncated_files(tmp_path, kind, cut):
    data = VALID[kind]
    f = write(tmp_path, "trunc.txt", data[: int(cut * len(data))])
    result = outcome(f, format=FORMAT_OF.get(kind, kind))
    assert isinstance(result, (PressureData, PressureFileError))


@pytest.mark.slow
@FUZZ
@given(
    kind=st.sampled_from(sorted(VALID)),
    line=st.integers(0, 10_000),
    field=st.integers(0, 10),
    cell=st.one_of(
        st.sampled_from(
            [
                "nan",
                "NaN",
                "inf",
                "-inf",
                "1e999",
                "1e300",
                "-1e300",
                "",
                "1,5",
                "abc",
                "0x10",
                "--",
            ]
        ),
        st.text(max_size=8),
        st.floats(allow_nan=True, allow_infinity=True).map(repr),
    ),
)
def test_fuzz_mutated_cells(tmp_path, kind, line, field, cell):
    text = VALID[kind].decode("latin-1")
    lines = text.splitlines()
    i = line % len(lines)
    sep = "," if kind.startswith("csv") else ";" if kind == "indicating-csv" else "\t"
    parts = lines[i].split(sep)
    parts[field % len(parts)] = cell
    lines[i] = sep.join(parts)
    f = write(tmp_path, "mut.txt", "\n".join(lines).encode("latin-1", errors="replace"))
    result = outcome(f, format=FORMAT_OF.get(kind, kind))
    assert isinstance(result, (PressureData, PressureFileError))
    if isinstance(result, PressureData):
        # a non-finite sample costs its cycle, with a message, never the file
        for row, problem in zip(result.pressure, result.cycle_problems):
            assert np.all(np.isfinite(row)) or problem
        assert np.all(np.diff(result.theta) > 0)


@FUZZ
@given(perm=st.permutations(range(ANG.size)))
def test_fuzz_shuffled_angles(tmp_path, perm):
    identity = list(perm) == list(range(ANG.size))
    rows = wide_text().splitlines()
    f = write(tmp_path, "shuf.txt", "\n".join(rows[j] for j in perm) + "\n")
    g_lines = csv_long_text(p=P[:1], cycles=False).splitlines()
    g = write(tmp_path, "shuf.csv", "\n".join([g_lines[0]] + [g_lines[1 + j] for j in perm]) + "\n")
    for path in (f, g):
        result = outcome(path)
        assert isinstance(result, PressureData if identity else PressureFileError)


def test_large_file_reads_whole(tmp_path):
    # reading speed is a benchmark figure, not a test; here: every row arrives
    ang = np.arange(-360.0, 360.0, 0.1)
    f = write(tmp_path, "big.csv", csv_long_text(angle=ang, p=motored_bar(ang, n_cycles=5)))
    d = read_pressure(f)  # 36 000 rows
    assert d.pressure.shape == (5, ang.size)
    np.testing.assert_allclose(d.pressure[0] * 1e-5, motored_bar(ang, n_cycles=5)[0], rtol=1e-9)


# --- real data: Yanmar L100V (skipped when ../shared is absent) ----------------------


def _yanmar(name):
    f = YANMAR / name
    if not f.is_file():
        pytest.skip(f"real data not available at {f}")
    return f


@pytest.fixture(scope="module")
def motored():
    return read_pressure(_yanmar("motored.txt"))


@pytest.fixture(scope="module")
def fired():
    return read_pressure(_yanmar("fired-18nm-dme.txt"))


def test_yanmar_files_shape(motored, fired):
    for d in (motored, fired):
        assert d.n_cycles == 60
        assert d.n_samples == 3599  # placeholder first row at -180 deg dropped
        assert np.rad2deg(d.theta[0]) == pytest.approx(-179.8)
        assert np.rad2deg(d.theta[-1]) == pytest.approx(539.8)
        assert np.rad2deg(d.resolution) == pytest.approx(0.2)
    assert detect_format(_yanmar("motored.txt")) == "wide-text"


def test_yanmar_motored_mean_peak(motored):
    mean = motored.pressure.mean(axis=0)
    i = int(np.argmax(mean))
    assert mean[i] / 1e5 == pytest.approx(51.7, abs=0.1)
    assert np.rad2deg(motored.theta[i]) == pytest.approx(-2.6, abs=0.3)


def test_yanmar_fired_peaks_above_motored(motored, fired):
    assert np.all(fired.pressure.max(axis=1) > motored.pressure.max(axis=1).max())


def test_yanmar_paper_convention_is_rejected():
    with pytest.raises(PressureFileError, match="suggest 'tdc0'"):
        read_pressure(_yanmar("motored.txt"), convention="paper")


def test_yanmar_pegging_methods_agree_cycle_by_cycle(motored, fired):
    # two independent references of the absolute level: the intake pressure at BDC and
    # a polytropic compression; on a ~1 bar BDC signal each must be right to a few
    # 0.01 bar, and they must see the same per-cycle drift of the sensor
    v = geometry.volume(motored.theta, 0.086, 0.075, 0.118, 21.2)
    for d, spread in ((motored, 0.05e5), (fired, 0.15e5)):
        _, off = pp.peg_to_intake(d.theta, d.pressure, 101325.0)
        dp = pp.peg_polytropic(d.theta, d.pressure, v, (-100 * DEG, -60 * DEG))
        assert off.shape == dp.shape == (60,)
        assert abs(off.mean()) < 0.05e5  # the bench data are absolute to 0.05 bar
        assert np.std(off - dp) < spread
        assert abs(np.mean(off - dp)) < 0.2e5  # n = 1.32 against the engine's ~1.37
        assert np.corrcoef(off, dp)[0, 1] > 0.9


def test_yanmar_round_trip_through_long_csv(tmp_path, motored):
    f = write_long_csv(tmp_path / "m.csv", motored)
    d = read_pressure(f)
    np.testing.assert_allclose(d.theta, motored.theta, atol=1e-12)
    np.testing.assert_allclose(d.pressure, motored.pressure, rtol=1e-11)


def test_yanmar_is_plausible_for_its_engine_and_mpa_is_caught(motored, fired):
    spec = load_engine("yanmar-l100v")
    for d in (motored, fired):
        assert check_pressure_plausibility(d, spec) == ()
        assert all(not m for m in d.cycle_problems)  # no false alarm on measured data
    tenth = PressureData(motored.theta, motored.pressure / 10, motored.cycle_ids,
                         source="m.txt", source_unit="bar")
    (msg,) = check_pressure_plausibility(tenth, spec)
    assert "look like MPa" in msg and "--pressure-unit MPa" in msg


# --- plausibility against the engine (unit, gauge, compression) ----------------------


def _compression_trace(spec, n=1.32, p_in=1.0e5, step_deg=1.0):
    """Analytic trace [Pa]: intake at p_in, polytropic compression from IVC, mirrored."""
    g = spec.geometry
    th = np.deg2rad(np.arange(-360.0, 360.0, step_deg))
    v = geometry.volume(th, g.bore, g.stroke, g.rod, g.compression_ratio)
    ivc = spec.valves.intake.closes
    v_ivc = geometry.volume(ivc, g.bore, g.stroke, g.rod, g.compression_ratio)
    p = np.where(np.abs(th) <= -ivc, p_in * (v_ivc / v) ** n, p_in)
    return th, p


def _data(th, p, unit="bar", cycles=4):
    rng = np.random.default_rng(5)
    pc = p[None, :] * (1 + 0.002 * rng.standard_normal((cycles, th.size)))
    return PressureData(th, pc, np.arange(1, cycles + 1), source="t.csv", source_unit=unit)


def test_plausibility_absolute_trace_passes():
    spec = load_engine()
    th, p = _compression_trace(spec)
    assert check_pressure_plausibility(_data(th, p), spec) == ()


@pytest.mark.parametrize("factor, unit", [(0.1, "MPa"), (100.0, "kPa")])
def test_plausibility_names_the_unit_that_fits(factor, unit):
    spec = load_engine()
    th, p = _compression_trace(spec)
    (msg,) = check_pressure_plausibility(_data(th, p * factor), spec)
    assert f"pressures look like {unit}" in msg and f"--pressure-unit {unit}" in msg
    assert "peak" in msg and "BDC" in msg
    with pytest.raises(PressureFileError, match=f"look like {unit}"):
        check_pressure_plausibility(_data(th, p * factor), spec, strict=True)


def test_plausibility_refuses_a_unit_that_passes_only_as_deep_throttling():
    """psi read as kPa is 0.145 x the true level: it passes the bands as a deeply throttled
    engine, but psi puts the BDC pressure at the intake pressure (issue 22, case 1)."""
    from enclosed_mass.io._common import PSI

    spec = load_engine()
    th, p = _compression_trace(spec, p_in=1.1e5)  # BDC 1.1 x the file's intake pressure
    as_kpa = _data(th, p / PSI * 1e3, unit="kPa")  # psi numbers read as kPa, in Pa
    (msg,) = check_pressure_plausibility(as_kpa, spec)
    assert "probably wrong" in msg and "--pressure-unit psi" in msg
    assert check_pressure_plausibility(_data(th, p / PSI * PSI, unit="psi"), spec) == ()
    # a truly throttled trace in bar (0.2 x the intake pressure) is not refused: MPa
    # would put it at 2 x, no nearer
    assert check_pressure_plausibility(_data(th, 0.2 / 1.1 * p), spec) == ()
    # and stating that intake pressure in the engine file accepts the kPa reading
    low = spec.replace(boundary=dataclasses.replace(spec.boundary, intake_pressure=p[0] / PSI * 1e3))
    assert check_pressure_plausibility(as_kpa, low) == ()


@pytest.mark.parametrize("offset_bar", [1.0, 0.9])
def test_plausibility_recognises_gauge_pressure(offset_bar):
    spec = load_engine()
    th, p = _compression_trace(spec)
    (msg,) = check_pressure_plausibility(_data(th, p - offset_bar * 1e5), spec)
    assert "gauge" in msg and "add the ambient or intake pressure" in msg and "peg" in msg
    # pegged again, it passes
    d = _data(th, p - offset_bar * 1e5)
    pegged, _ = pp.peg_to_intake(d.theta, d.pressure, spec.boundary.intake_pressure)
    fixed = PressureData(d.theta, pegged, d.cycle_ids, source_unit="bar")
    assert check_pressure_plausibility(fixed, spec) == ()


@pytest.mark.parametrize("offset_bar", [0.3, -0.3])
def test_plausibility_takes_an_unpegged_level_the_fits_offset_can_take(offset_bar):
    """A level error bends the plain exponent out of its band (1.03 / 1.86 here); polytropic
    with an offset and plausible as read and corrected, the trace passes: the fits take the
    offset (issue 19: unpegged part-load files were refused)."""
    spec = load_engine()
    th, p = _compression_trace(spec, p_in=0.6e5)
    d = _data(th, p + offset_bar * 1e5)
    g = spec.geometry
    vol = geometry.volume(th, g.bore, g.stroke, g.rod, g.compression_ratio)
    n = compression_exponent(th, np.median(d.pressure, axis=0), vol, (spec.valves.intake.closes, math.radians(-30)))
    assert not POLYTROPIC_EXPONENT_RANGE[0] <= n <= POLYTROPIC_EXPONENT_RANGE[1]
    assert check_pressure_plausibility(d, spec) == ()


def test_plausibility_reads_one_noisy_unpegged_cycle_as_unpegged():
    """One cycle, 0.05 bar white noise, 0.3 bar offset at a throttled level: the offset fit's
    residual is the noise (1.1 % of the rise in the walkthrough's case), not another shape."""
    spec = load_engine()
    th, p = _compression_trace(spec, p_in=0.47e5, step_deg=0.1)
    rng = np.random.default_rng(11)
    one = PressureData(th, (p + 0.3e5 + 0.05e5 * rng.standard_normal(th.size))[None, :], np.array([1]),
                       source="one.csv", source_unit="bar")
    assert check_pressure_plausibility(one, spec) == ()


def test_plausibility_names_the_intake_pressure_when_only_it_does_not_fit():
    """An unpegged trace checked against an intake pressure 10 x too high (a typo in a
    conditions table): polytropic with its level error, but then 0.1 x the intake pressure; the
    message names the intake pressure, not the compression ratio."""
    spec = load_engine()
    th, p = _compression_trace(spec, p_in=0.45e5)
    typo = spec.replace(boundary=dataclasses.replace(spec.boundary, intake_pressure=4.5e5))
    (msg,) = check_pressure_plausibility(_data(th, p + 0.3e5), typo)
    assert "level error of +0.299 bar" in msg and "check the intake pressure" in msg and "compression ratio" not in msg


def test_plausibility_gauge_advice_names_the_offset_and_intake_pegging_is_applied_first():
    """A throttled trace 0.3 bar low reads 0.05 x the intake pressure at BDC: refused with the
    offset the compression implies (not the intake pressure's 1 bar); pegged to the run's
    intake pressure (``[indicating] pegging = "intake"``, ``--pegging intake``) it passes."""
    spec = load_engine()
    th, p = _compression_trace(spec, p_in=0.35e5)
    low = _data(th, p - 0.3e5)
    (msg,) = check_pressure_plausibility(low, spec)
    assert "gauge" in msg and "about 0.301 bar" in msg and "--pegging intake" in msg
    run = spec.replace(boundary=dataclasses.replace(spec.boundary, intake_pressure=0.35e5),
                       indicating=dataclasses.replace(spec.indicating, pegging="intake"))
    assert check_pressure_plausibility(low, run) == ()


def test_plausibility_flags_a_compression_that_does_not_fit_the_geometry():
    spec = load_engine()
    th, p = _compression_trace(spec)
    wrong = dataclasses.replace(
        spec, geometry=dataclasses.replace(spec.geometry, compression_ratio=30.0)
    )
    (msg,) = check_pressure_plausibility(_data(th, p), wrong)
    assert "polytropic exponent" in msg and "compression ratio" in msg
    # the trace implies the true ratio (n = 1.3 assumed against the true 1.32)
    implied = float(msg.split("compression ratio of ")[1].split(" ")[0])
    assert implied == pytest.approx(spec.geometry.compression_ratio, rel=0.15)


def test_pressure_data_subset_keeps_problems_and_stale_ones_are_recomputed(tmp_path):
    lines = csv_long_text().splitlines()
    d = read_pressure(write(tmp_path, "s.csv", "\n".join(lines[:-1]) + "\n"))
    short = f"short cycle: {ANG.size - 1} of {ANG.size} samples"
    assert d.cycle_problems[2] == short
    sub = d.subset([2, 0])
    assert sub.cycle_problems == (short, "") and list(sub.cycle_ids) == [3, 1]
    # a copy with fewer cycles but the old problems: found again from the data
    stale = PressureData(d.theta, d.pressure[2:], d.cycle_ids[2:], cycle_problems=d.cycle_problems)
    assert stale.cycle_problems == ("NaN at 340 deg",)


def test_pressure_data_rejects_bar_passed_as_pa():
    with pytest.raises(PressureFileError, match=r"must be in Pa.*bar"):
        make_data(pressure=P)  # ~1..60, i.e. bar
    make_data(pressure=P * 1e5)  # the same in Pa is fine


# --- chunked reading and the compiled parser ------------------------------------------


@pytest.mark.parametrize("cycles, layout", [(True, "restart"), (False, "continuous")])
@pytest.mark.parametrize("per_chunk, block", [(1, 64), (2, 300), (4, 1 << 20)])
def test_chunks_equal_the_whole_file(tmp_path, cycles, layout, per_chunk, block):
    p = motored_bar(ANG, n_cycles=5, seed=2)
    p[2, 7] = np.nan
    text = csv_long_text(p=p, cycles=cycles, layout=layout)
    f = write(tmp_path, "c.csv", "\n".join(text.splitlines()[:-3]) + "\n")  # last cycle short
    whole = read_pressure(f)
    chunks = list(iter_pressure_chunks(f, per_chunk, block_bytes=block))
    assert [c.n_cycles for c in chunks][:-1] == [per_chunk] * (len(chunks) - 1)
    np.testing.assert_array_equal(np.concatenate([c.pressure for c in chunks]), whole.pressure)
    np.testing.assert_array_equal(np.concatenate([c.cycle_ids for c in chunks]), whole.cycle_ids)
    assert sum((c.cycle_problems for c in chunks), ()) == whole.cycle_problems
    assert whole.cycle_problems[2] == "NaN at -220 deg"
    assert whole.cycle_problems[4] == f"short cycle: {ANG.size - 3} of {ANG.size} samples"
    for c in chunks:
        np.testing.assert_array_equal(c.theta, whole.theta)


def test_chunks_of_other_formats_and_errors(tmp_path):
    f = write(tmp_path, "w.txt", wide_text(p=motored_bar(ANG, n_cycles=5)))
    whole = read_pressure(f)
    chunks = list(iter_pressure_chunks(f, 2))
    assert [c.n_cycles for c in chunks] == [2, 2, 1]
    np.testing.assert_array_equal(np.concatenate([c.pressure for c in chunks]), whole.pressure)
    with pytest.raises(PressureFileError, match="cycles_per_chunk"):
        list(iter_pressure_chunks(f, 0))
    g = write(tmp_path, "bad.csv", csv_long_text().replace("1,-300,", "1,-300,x", 1))
    with pytest.raises(PressureFileError, match="not a number") as info:
        list(iter_pressure_chunks(g, 1))
    assert info.value.row == 5
    with pytest.raises(PressureFileError, match="file not found"):
        list(iter_pressure_chunks(tmp_path / "missing.csv", 1))


@FUZZ
@given(values=st.lists(st.floats(allow_nan=False, allow_infinity=True), min_size=1, max_size=30),
       fmt=st.sampled_from(["%r", "%.5f", "%.12g", "%.3e", "%.17g"]))
def test_parser_is_bit_identical_to_float(values, fmt):
    from enclosed_mass.io._parse import parse_numeric

    tokens = [fmt % v if fmt != "%r" else repr(v) for v in values]
    text = ("\n".join(f"{i} {t}" for i, t in enumerate(tokens)) + "\n").encode()
    out, lines = parse_numeric("x", text, delimiter=None, ncols=2, keep=[1])
    ref = np.array([float(t) for t in tokens])
    np.testing.assert_array_equal(out[:, 0], ref)
    np.testing.assert_array_equal(np.signbit(out[:, 0]), np.signbit(ref))
    np.testing.assert_array_equal(lines, np.arange(1, len(tokens) + 1))



def test_first_not_increasing_names_the_first_sample_that_does_not_rise():
    from enclosed_mass.io.pressure_data import first_not_increasing

    assert first_not_increasing(np.array([0.0, 1.0, 2.0])) is None
    assert first_not_increasing(np.array([0.0, 1.0, 1.0, 0.5])) == 2
    assert first_not_increasing(np.array([0.0, -1.0])) == 1


def test_unreadable_file_errors_name_the_cause(tmp_path):
    from enclosed_mass.io._common import unreadable

    assert "file not found" in str(unreadable("x", FileNotFoundError()))
    assert "is a directory" in str(unreadable("x", IsADirectoryError()))
    assert "cannot be read: denied" in str(unreadable("x", PermissionError(13, "denied")))


READERS = ("read_csv_long", "read_tdms", "read_indicating_csv", "read_wide_text", "read_matlab",
           "read_excel", "read_hdf5", "read_parquet", "read_mdf4", "read_pressure")


@pytest.mark.parametrize("name", READERS)
def test_reader_docstrings_are_filled_with_the_shared_paragraphs(name):
    import enclosed_mass.io as eio
    from enclosed_mass.io._docstrings import READER_DOCS

    doc = getattr(eio, name).__doc__
    assert "%(" not in doc
    # section entries at the section's indentation, the Raises sentence at its entry's text
    for key, pad in (("file_parameters", 4), ("returns", 4), ("raises", 4),
                     ("cycle_problems", 8)):
        assert textwrap.indent(READER_DOCS[key], " " * pad) + "\n" in doc, (name, key)


def test_fill_puts_the_fragment_at_the_placeholder_indentation_and_refuses_unknown_names():
    from enclosed_mass.io._docstrings import fill

    doc = "Summary.\n\n    Parameters\n    ----------\n    %(x)s\n    y : int\n"
    assert fill(doc, {"x": "x : float [Pa]\n    Pressure."}) == (
        "Summary.\n\n    Parameters\n    ----------\n    x : float [Pa]\n        Pressure.\n"
        "    y : int\n")
    with pytest.raises(KeyError):
        fill(doc, {})
