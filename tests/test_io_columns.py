"""Columns found by name: header spellings, units in names, metadata blocks, columns=."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from enclosed_mass.io import PressureFileError, detect_format, read_pressure, write_long_csv
from enclosed_mass.io.columns import choose_columns, parse_columns, split_name
from helpers import ANG, P, same_as_reference

# the readers' shared data set is in tests/helpers.py, its canonical reading the conftest's reference


def long_text(header, factor=1.0, cycles=True, extra=None, sep=","):
    """A long table: [cycle,] angle, pressure (bar / factor) [, extra column]."""
    rows = [header]
    for k in range(P.shape[0]):
        for a, p in zip(ANG, P[k]):
            cells = ([str(k + 1)] if cycles else []) + [f"{a:.10g}", f"{p / factor:.12g}"]
            if extra is not None:
                cells.append(extra)
            rows.append(sep.join(cells))
    return "\n".join(rows) + "\n"


@pytest.mark.parametrize(
    "header, factor, extra",
    [
        ("cycle,crank_angle_deg,pressure_bar", 1.0, None),
        ("Cycle,CAD,p", 1.0, None),
        ("cycle,CA,P", 1.0, None),
        ("cycle,angle,pcyl", 1.0, None),
        ("cycle,theta,pressure", 1.0, None),
        ("Cycle No.,Crank Angle [deg],PCYL1 [bar]", 1.0, None),
        ("zyklus,Kurbelwinkel,Zylinderdruck", 1.0, None),
        ("cycle,crank angle (deg),cylinder pressure", 1.0, None),
        ('"cycle","Crank Angle [deg]","p (MPa)"', 10.0, None),
        ("cycle,crank_angle_deg,pcyl1_kpa", 0.01, None),
        ("cycle,crank_angle_deg,pcyl1_bar,inj1_signal", 1.0, "0"),
        ("cycle,CAD,mean,su", 10.0, "0.001"),  # MPa with its uncertainty; unit given below
        ("cycle,crank_angle_deg,pressure / bar", 1.0, None),
    ],
)
def test_header_spellings_give_the_canonical_data(tmp_path, reference, header, factor, extra):
    f = tmp_path / "p.csv"
    f.write_text(long_text(header, factor, extra=extra))
    assert detect_format(f) == "csv-long"
    unit = "MPa" if header.endswith("mean,su") else None
    same_as_reference(read_pressure(f, pressure_unit=unit), reference)


def test_header_without_cycle_column_and_angle_in_rad(tmp_path, reference):
    f = tmp_path / "p.csv"
    rows = ["theta [rad],p [bar]"] + [
        f"{np.deg2rad(a + 720 * k):.15g},{p:.12g}" for k in range(3) for a, p in zip(ANG, P[k])
    ]
    f.write_text("\n".join(rows) + "\n")
    same_as_reference(read_pressure(f), reference)


def test_metadata_block_is_skipped_and_reported(tmp_path, reference):
    meta = "Date: 2026-12-23 10:15\nEngine: Yanmar L100V\nSpeed, 1800 rpm\nOperator,A. Smith\n\n"
    f = tmp_path / "export.csv"
    f.write_text(meta + long_text("Cycle,Crank Angle [deg],PCYL1 [bar]"))
    assert detect_format(f) == "csv-long"
    d = read_pressure(f)
    same_as_reference(d, reference)
    assert len(d.notes) == 1
    assert d.notes[0].startswith("skipped 4 metadata line(s) above the header: "
                                 "'Date: 2026-12-23 10:15'; 'Engine: Yanmar L100V'")
    # the streamed reader sees the same block and the same data
    from enclosed_mass.io import iter_pressure_chunks

    chunks = list(iter_pressure_chunks(f, 2))
    assert [c.n_cycles for c in chunks] == [2, 1] and chunks[0].notes == d.notes
    np.testing.assert_allclose(np.vstack([c.pressure for c in chunks]), d.pressure)


def test_units_row_under_the_header(tmp_path, reference):
    text = long_text("cycle,angle,pressure").split("\n", 1)
    f = tmp_path / "p.csv"
    f.write_text(text[0] + "\n-,deg,kPa\n" + long_text("x", factor=0.01).split("\n", 1)[1])
    same_as_reference(read_pressure(f), reference)


def test_two_columns_that_fit_are_asked_and_columns_names_them(tmp_path, reference):
    f = tmp_path / "p.csv"
    rows = ["cycle,crank_angle_deg,pcyl1_bar,pcyl2_bar"] + [
        f"{k + 1},{a:.10g},{p:.12g},{2 * p:.12g}" for k in range(3) for a, p in zip(ANG, P[k])
    ]
    f.write_text("\n".join(rows) + "\n")
    with pytest.raises(PressureFileError, match=r"several pressure columns fit: \['pcyl1_bar', "
                       r"'pcyl2_bar'\]; name them with columns='angle=NAME,pressure=NAME"):
        read_pressure(f)
    same_as_reference(read_pressure(f, columns="pressure=pcyl1_bar"), reference)
    same_as_reference(read_pressure(f, columns={"angle": "crank_angle_deg",
                                                "pressure": "PCYL1_BAR", "cycle": "cycle"}),
                      reference)
    d2 = read_pressure(f, columns="angle=crank_angle_deg,pressure=pcyl2_bar")
    np.testing.assert_allclose(d2.pressure, 2 * reference[0].pressure, rtol=1e-9)


def test_unrecognised_header_lists_the_columns_and_columns_reads_it(tmp_path, reference):
    f = tmp_path / "p.csv"
    f.write_text(long_text("n,x,y"))
    with pytest.raises(PressureFileError, match=r"no angle column recognised; columns found: "
                       r"\['n', 'x', 'y'\]"):
        read_pressure(f)
    same_as_reference(read_pressure(f, columns="angle=x,pressure=y,cycle=n"), reference)
    with pytest.raises(PressureFileError, match=r"no column named 'z' \(pressure\)"):
        read_pressure(f, columns="angle=x,pressure=z")


@pytest.mark.parametrize(
    "spec, match",
    [("angle", "not ROLE=NAME"), ("speed=x", "unknown column role"),
     ("angle=a,angle=b", "given twice"), ("angle=", "empty name")],
)
def test_bad_columns_option(spec, match):
    with pytest.raises(PressureFileError, match=match):
        parse_columns(spec)


def test_a_pressure_name_goes_before_a_pressure_unit():
    ch = choose_columns("f", ["CAD", "p_intake [bar]", "PCYL1 [bar]", "p_rail [MPa]"])
    assert (ch.angle, ch.pressure, ch.unit) == (0, 2, "bar")
    ch = choose_columns("f", ["CAD", "Kanal 3 [kPa]"])  # no name fits: the unit tells
    assert (ch.pressure, ch.unit) == (1, "kPa")
    with pytest.raises(PressureFileError, match=r"several pressure columns fit: "
                       r"\['Kanal 3 \[kPa\]', 'Kanal 4 \[bar\]'\]"):
        choose_columns("f", ["CAD", "Kanal 3 [kPa]", "Kanal 4 [bar]"])


def test_wrong_unit_in_a_name_is_refused():
    with pytest.raises(PressureFileError, match="not an angle unit"):
        choose_columns("f", ["crank angle [s]", "p [bar]"], columns="angle=crank angle [s]")
    with pytest.raises(PressureFileError, match="no pressure column recognised"):
        choose_columns("f", ["CAD", "pcyl [V]"])  # a voltage is not a pressure


@pytest.mark.parametrize(
    "name, key, unit",
    [("crank_angle_deg", "crankangle", "deg"), ("Crank Angle [deg]", "crankangle", "deg"),
     ("PCYL1 [bar]", "pcyl1", "bar"), ("p (MPa)", "p", "MPa"), ("pcyl1_kpa", "pcyl1", "kpa"),
     ("CAD", "cad", None), ("inj1_signal", "inj1signal", None), ("p / bar", "p", "bar"),
     ("p [bar(a)]", "p", "bar"), ("pressure in bar", "pressure", "bar"), ("p {kPa}", "p", "kPa"),
     ("Cylinder Pressure (Cyl 1)", "cylinderpressure", None), ("pcyl [V]", "pcyl", "V"),
     ("x()", "x", None)],
)
def test_split_name(name, key, unit):
    assert split_name(name) == (key, unit)


def test_header_without_data_rows_and_no_header(tmp_path):
    f = tmp_path / "p.csv"
    f.write_text("Date: today\nCAD,p\n")
    with pytest.raises(PressureFileError, match="no data rows"):
        read_pressure(f, format="csv-long")
    f.write_text("1,2\n3,4\n")
    with pytest.raises(PressureFileError, match="no header row"):
        read_pressure(f, format="csv-long")


# --- command line --------------------------------------------------------------------


def _masses_mg(path):
    import csv

    with open(path) as f:
        return np.array([float(r["mass_mg"]) for r in csv.DictReader(f)])


def test_cli_reads_cad_mean_su_with_columns_and_notes(tmp_path, reference, capsys):
    from enclosed_mass.cli import main

    f = tmp_path / "published.csv"
    f.write_text("Source: a data set\n" + long_text("cycle,CAD,mean,su", 10.0, extra="0.001"))
    ref = tmp_path / "canonical.csv"
    write_long_csv(ref, reference[0])
    args = ["--speed", "1800", "--engine", "yanmar-l100v", "--method", "ideal-gas-ivc"]
    assert main(["estimate", str(ref), *args, "--out", str(tmp_path / "a.csv")]) == 0
    assert main(["estimate", str(f), *args, "--pressure-unit", "MPa",
                 "--columns", "angle=CAD,pressure=mean", "--out", str(tmp_path / "b.csv")]) == 0
    err = capsys.readouterr().err
    assert "note: skipped 1 metadata line(s) above the header: 'Source: a data set'" in err
    a, b = _masses_mg(tmp_path / "a.csv"), _masses_mg(tmp_path / "b.csv")
    assert a.size == 3 and np.all(np.isfinite(a))
    np.testing.assert_allclose(b, a, rtol=1e-6)
    # two pressure columns: the refusal lists them and names the flag
    g = tmp_path / "two.csv"
    g.write_text(long_text("cycle,CAD,pcyl1_bar,pcyl2_bar", extra="1.0"))
    assert main(["estimate", str(g), *args, "--out", str(tmp_path / "c.csv")]) == 2
    err = capsys.readouterr().err
    assert "several pressure columns fit: ['pcyl1_bar', 'pcyl2_bar']" in err
    assert "--columns angle=NAME,pressure=NAME[,cycle=NAME]" in err


def test_cli_help_lists_the_formats(capsys):
    from enclosed_mass.cli import build_parser
    from enclosed_mass.io import FORMATS

    sub = build_parser()._subparsers._group_actions[0].choices["estimate"]
    text = "".join(sub.format_help().split())  # help lines wrap, also at hyphens
    assert "fileformat,oneof" + ",".join(FORMATS) in text
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["estimate", "x", "--speed", "1", "--out", "o", "--format", "xls"])
    assert exc.value.code == 2


def test_indicating_csv_takes_columns(tmp_path, reference):
    rows = ["Nr;Winkel 2;Kanal 1", "-;deg;bar"] + [
        f"{k + 1 if j == 0 else ''};{a:.10g};{p:.12g}".replace(".", ",")
        for k in range(3) for j, (a, p) in enumerate(zip(ANG, P[k]))
    ]
    f = tmp_path / "ind.txt"
    f.write_text("\n".join(rows) + "\n")
    assert detect_format(f) == "indicating-csv"
    same_as_reference(read_pressure(f, columns="cycle=Nr,angle=winkel 2,pressure=Kanal 1"),
                      reference)
    with pytest.raises(PressureFileError, match="no column named 'x' \\(angle\\)"):
        read_pressure(f, columns="angle=x")


def test_a_pipe_is_read_once(tmp_path, reference):
    import os
    import threading

    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    text = "Date: today\n" + long_text("cycle,CAD,p")

    def feed():
        with open(fifo, "w") as f:
            f.write(text)

    t = threading.Thread(target=feed, daemon=True)  # never blocks the run if not read
    t.start()
    try:
        d = read_pressure(fifo, format="csv-long")
    finally:
        t.join(timeout=10)
    same_as_reference(d, reference)


_META_LINE = st.text(alphabet="abcXYZ019:;,.- []=", min_size=1, max_size=30).filter(
    lambda s: s.strip() and not s.strip().startswith("#")
    # a row of numbers (comma-, semicolon- or space-separated) starts the data: not metadata
    and not all(_is_float(t) for t in s.split(","))
    and not all(_is_float(t) for t in s.replace(";", " ").replace(",", " ").split())
)


def _is_float(t):
    try:
        float(t)
    except ValueError:
        return False
    return True


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(meta=st.lists(_META_LINE, max_size=6))
def test_any_metadata_block_gives_the_same_data(tmp_path, reference, meta):
    f = tmp_path / "m.csv"
    f.write_text("".join(m + "\n" for m in meta) + long_text("cycle,crank_angle_deg,pressure_bar"))
    assert detect_format(f) == "csv-long"
    d = read_pressure(f)
    np.testing.assert_allclose(d.pressure, reference[0].pressure, rtol=1e-9)
    assert len(d.notes) == (1 if meta else 0)
    if meta:
        assert d.notes[0].startswith(f"skipped {len(meta)} metadata line(s)")
