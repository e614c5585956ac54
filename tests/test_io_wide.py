"""Wide tables with a header row: one angle column, one pressure column per cycle."""

import numpy as np
import pytest

from enclosed_mass.io import PressureFileError, detect_format, read_pressure
from enclosed_mass.io.columns import wide_columns
from helpers import ANG, P

IDS = (3, 4, 7)  # cycle numbers in the names: kept, not renumbered


def cells(factor=1.0):
    """Angle and pressure cells as text, (n_samples,) and (n_cycles, n_samples)."""
    return [f"{a:.10g}" for a in ANG], [[f"{x * factor:.12g}" for x in row] for row in P]


def long_csv(tmp_path, ids=IDS, factor=1.0, unit="bar"):
    """The same numbers as a long CSV: the reference every wide variant must equal."""
    a, p = cells(factor)
    rows = [f"cycle,crank_angle_deg,pressure_{unit.lower()}"] + [
        f"{k},{a[i]},{p[n][i]}" for n, k in enumerate(ids) for i in range(len(a))
    ]
    f = tmp_path / "long.csv"
    f.write_text("\n".join(rows) + "\n")
    return read_pressure(f)


def wide_file(tmp_path, header, sep=",", decimal=".", units=None, factor=1.0, name="w.csv"):
    a, p = cells(factor)
    lines = [sep.join(header)] + ([sep.join(units)] if units else [])
    lines += [sep.join([a[i]] + [row[i] for row in p]).replace(".", decimal)
              for i in range(len(a))]
    f = tmp_path / name
    f.write_text("\r\n".join(lines) + "\r\n")
    return f


def same(d, ref):
    np.testing.assert_array_equal(d.theta, ref.theta)
    np.testing.assert_array_equal(d.pressure, ref.pressure)
    np.testing.assert_array_equal(d.cycle_ids, ref.cycle_ids)


@pytest.mark.parametrize("sep", [",", ";", "\t"])
def test_wide_csv_reads_like_the_long_csv(tmp_path, sep):
    f = wide_file(tmp_path, ["CAD"] + [f"Cycle {k}" for k in IDS], sep=sep)
    assert detect_format(f) == "wide-text"
    same(read_pressure(f), long_csv(tmp_path))


def test_semicolon_and_decimal_comma(tmp_path):
    f = wide_file(tmp_path, ["Kurbelwinkel [°KW]"] + [f"Zyklus {k}" for k in IDS], sep=";",
                  decimal=",")
    assert detect_format(f) == "wide-text"
    same(read_pressure(f), long_csv(tmp_path))


@pytest.mark.parametrize(
    "names, ids",
    [
        ([f"p{k}" for k in IDS], IDS),
        ([f"PCYL1_{k}" for k in IDS], IDS),
        ([str(k) for k in IDS], IDS),
        (["Druck"] * 3, (1, 2, 3)),  # all named alike: cycles 1..N
    ],
)
def test_cycle_names(tmp_path, names, ids):
    f = wide_file(tmp_path, ["crank_angle_deg"] + names)
    same(read_pressure(f), long_csv(tmp_path, ids=ids))


@pytest.mark.parametrize(
    "header, units, unit",
    [
        ([f"Cycle {k} [kPa]" for k in IDS], None, "kPa"),
        (["p [kPa]"] * 3, None, "kPa"),
        ([f"Cycle {k}" for k in IDS], ["deg", "MPa", "MPa", "MPa"], "MPa"),
    ],
)
def test_units_from_the_header(tmp_path, header, units, unit):
    factor = {"kPa": 100.0, "MPa": 0.1}[unit]
    f = wide_file(tmp_path, ["CAD"] + header, units=units, factor=factor)
    d = read_pressure(f)
    assert d.source_unit == unit
    ref = long_csv(tmp_path, ids=IDS if "Cycle 3" in header[0] else (1, 2, 3), factor=factor,
                   unit=unit)
    same(d, ref)
    with pytest.raises(PressureFileError, match=f"states pressure in {unit}"):
        read_pressure(f, pressure_unit="bar")


def test_long_tables_stay_long():
    # a cycle column, one pressure column, or cylinder channels: not a wide table
    assert wide_columns("f", ["cycle", "CAD", "Cycle 1", "Cycle 2"]) is None
    assert wide_columns("f", ["CAD", "p1 [bar]"]) is None
    assert wide_columns("f", ["CAD", "pcyl1_bar", "pcyl2_bar"]) is None
    assert wide_columns("f", ["CAD", "p_intake [bar]", "PCYL1 [bar]"]) is None
    assert wide_columns("f", ["CAD", "Cycle 1 [bar]", "Cycle 2 [kPa]"]) is None
    ch = wide_columns("f", ["Cycle 1", "CAD [rad]", "Cycle 2"])
    assert (ch.angle, ch.pressure, ch.ids, ch.unit) == (1, (0, 2), (1, 2), None)
    assert ch.angle_factor == pytest.approx(180 / np.pi)


def test_a_long_csv_named_like_a_wide_one_says_how_to_read_it(tmp_path):
    f = wide_file(tmp_path, ["CAD"] + [f"Cycle {k}" for k in IDS])
    with pytest.raises(PressureFileError, match="a wide table.*format 'wide-text'") as info:
        read_pressure(f, format="csv-long")
    assert "pressure=NAME" not in str(info.value)


def test_unreadable_layout_names_the_layouts(tmp_path):
    f = wide_file(tmp_path, ["CAD", "A", "B", "C"])
    with pytest.raises(PressureFileError, match="layouts read: a long table.*or a wide table"):
        read_pressure(f)
    with pytest.raises(PressureFileError, match="not that of a wide table; layouts read"):
        read_pressure(f, format="wide-text")


@pytest.mark.parametrize(
    "edit, match, row, column",
    [
        (lambda ls: ls[:5] + [ls[5].rsplit(",", 1)[0]] + ls[6:], "truncated row", 6, None),
        (lambda ls: ls[:4] + [ls[4] + ",1.0"] + ls[5:], "has 5 fields", 5, None),
        (lambda ls: ls[:3] + [ls[3].replace(",", ",x", 1)] + ls[4:], "not a number", 4,
         "2 (Cycle 3)"),
        (lambda ls: [ls[0].replace("Cycle 7", "Cycle 4")] + ls[1:], "duplicate cycle names", 1,
         "4 (Cycle 4)"),
    ],
)
def test_bad_wide_files_name_the_row_and_column(tmp_path, edit, match, row, column):
    f = wide_file(tmp_path, ["CAD"] + [f"Cycle {k}" for k in IDS])
    lines = f.read_text().splitlines()
    f.write_text("\n".join(edit(lines)) + "\n")
    with pytest.raises(PressureFileError, match=match) as info:
        read_pressure(f, format="wide-text")
    assert info.value.source == str(f) and str(f) in str(info.value)
    assert (info.value.row, info.value.column) == (row, column)


def test_excel_wide_sheet(tmp_path):
    openpyxl = pytest.importorskip("openpyxl")
    ref = long_csv(tmp_path)
    a, p = cells()
    for header in ([f"Cycle {k} [bar]" for k in IDS], list(IDS)):
        wb = openpyxl.Workbook()
        ws = wb.active
        ws.append(["Engine", "test"])  # a metadata row above the header
        ws.append(["CAD"] + header)
        for i in range(len(a)):
            ws.append([float(a[i])] + [float(row[i]) for row in p])
        f = tmp_path / "w.xlsx"
        wb.save(f)
        d = read_pressure(f)
        same(d, ref)
        assert d.notes[0] == "read sheet 'Sheet'"
    ws.cell(row=10, column=3, value="n/a")
    wb.save(f)
    with pytest.raises(PressureFileError, match=r"cell C10 of sheet 'Sheet' holds 'n/a'"):
        read_pressure(f)


def test_indicating_csv_reader_on_a_wide_table_says_how_to_read_it(tmp_path):
    f = wide_file(tmp_path, ["KW"] + [f"Zyklus {k}" for k in IDS], sep=";", decimal=",",
                  units=["°KW", "bar", "bar", "bar"])
    same(read_pressure(f), long_csv(tmp_path))
    with pytest.raises(PressureFileError, match="a wide table.*format 'wide-text'") as info:
        read_pressure(f, format="indicating-csv")
    assert "channel=" not in str(info.value)
