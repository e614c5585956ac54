"""The formats benches write: HDF5 and MATLAB v7.3, Parquet, TDMS, Excel.

Each file is written here from the data of the canonical long CSV and must give the same
angles, pressures, cycles and masses; each refusal names what it found.
"""

import sys

import numpy as np
import pytest
import scipy.io

from enclosed_mass.io import FORMATS, PressureFileError, detect_format, read_pressure
from helpers import ANG, P, same_as_reference

h5py = pytest.importorskip("h5py")
pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")
nptdms = pytest.importorskip("nptdms")
openpyxl = pytest.importorskip("openpyxl")

N = P.shape[0]
CYCLE = np.repeat(np.arange(1, N + 1), ANG.size).astype(float)
ANGLE = np.tile(ANG, N)
PRESSURE_BAR = P.ravel()


# --- HDF5 and MATLAB v7.3 -----------------------------------------------------------


def write_matlab_v73(path, variables):
    """A MATLAB v7.3 file as MATLAB writes it: a 512-byte text header, then HDF5 with
    every array stored transposed and tagged with its MATLAB class."""
    with h5py.File(path, "w", userblock_size=512) as f:
        for name, value in variables.items():
            ds = f.create_dataset(name, data=np.atleast_2d(np.asarray(value, dtype=float)).T)
            ds.attrs["MATLAB_class"] = np.bytes_("double")
    with open(path, "r+b") as f:
        f.write(b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Wed Dec 23 2026 HDF5 "
                b"schema 1.00 .".ljust(116))


@pytest.mark.parametrize("suffix", [".mat", ".bin"])
def test_matlab_v73_is_read_like_v7(tmp_path, reference, suffix):
    variables = {"crank_angle_deg": ANG[:, None], "pcyl_bar": P.T}  # one column per cycle
    v7 = tmp_path / "v7.mat"
    scipy.io.savemat(v7, variables)
    v73 = tmp_path / f"v73{suffix}"
    write_matlab_v73(v73, variables)
    assert detect_format(v73) == "hdf5" and detect_format(v7) == "matlab"
    same_as_reference(read_pressure(v7), reference)
    same_as_reference(read_pressure(v73), reference)
    # named as old MATLAB, it is still read (no misreading as v7)
    same_as_reference(read_pressure(v73, format="matlab"), reference)


def test_hdf5_arrays_with_unit_attribute_and_paths(tmp_path, reference):
    f = tmp_path / "run.h5"
    with h5py.File(f, "w") as h:
        g = h.create_group("run1")
        g["angle"] = ANG
        ds = g.create_dataset("cylinder_pressure", data=P * 100.0)  # rows = cycles, kPa
        ds.attrs["unit"] = "kPa"
        g["speed"] = np.array([1800.0])
    assert detect_format(f) == "hdf5"
    same_as_reference(read_pressure(f), reference)
    same_as_reference(read_pressure(f, columns="angle=run1/angle,pressure=run1/cylinder_pressure"),
                      reference)


def test_hdf5_long_arrays_and_compound_table(tmp_path, reference):
    f = tmp_path / "long.h5"
    with h5py.File(f, "w") as h:
        h["cycle"] = CYCLE
        h["crank_angle_deg"] = ANGLE
        h["pressure_bar"] = PRESSURE_BAR
    same_as_reference(read_pressure(f), reference)
    g = tmp_path / "table.h5"
    rec = np.rec.fromarrays([CYCLE, ANGLE, PRESSURE_BAR / 10], names="Cycle,CAD,p_MPa")
    with h5py.File(g, "w") as h:
        h["data/samples"] = rec
    d = read_pressure(g)
    same_as_reference(d, reference)
    assert d.notes == ("read table 'data/samples'",)


def test_hdf5_refusal_lists_the_datasets(tmp_path):
    f = tmp_path / "x.h5"
    with h5py.File(f, "w") as h:
        h["a"] = ANG
        h["b"] = P
    with pytest.raises(PressureFileError, match=r"no crank-angle variable found among \['a', 'b'\]"):
        read_pressure(f)


# --- Parquet ------------------------------------------------------------------------


def test_parquet(tmp_path, reference):
    f = tmp_path / "p.parquet"
    unit = pa.field("Zylinderdruck", pa.float64(), metadata={"unit": "bar"})
    table = pa.table({"cycle": pa.array(CYCLE.astype(np.int64)), "Crank Angle [deg]": ANGLE,
                      "Zylinderdruck": pa.array(PRESSURE_BAR, type=unit.type),
                      "label": ["x"] * ANGLE.size})
    table = table.cast(pa.schema([table.schema.field(0), table.schema.field(1), unit,
                                  table.schema.field(3)]))
    pq.write_table(table, f)
    assert detect_format(f) == "parquet"
    same_as_reference(read_pressure(f), reference)
    with pytest.raises(PressureFileError, match="column 'label' is not numeric"):
        read_pressure(f, columns="pressure=label")


def test_parquet_null_pressure_costs_its_cycle(tmp_path):
    p = PRESSURE_BAR.copy()
    mask = np.zeros(p.size, dtype=bool)
    mask[ANG.size + 100] = True  # cycle 2
    f = tmp_path / "n.parquet"
    pq.write_table(pa.table({"crank_angle_deg": ANGLE + 720 * (CYCLE - 1),
                             "pressure_bar": pa.array(p, mask=mask)}), f)
    d = read_pressure(f)
    assert d.cycle_problems[0] == "" and d.cycle_problems[2] == ""
    assert d.cycle_problems[1].startswith("NaN at")


# --- TDMS ---------------------------------------------------------------------------


def test_tdms(tmp_path, reference):
    from nptdms import ChannelObject, TdmsWriter

    f = tmp_path / "bench.tdms"
    with TdmsWriter(f) as w:
        w.write_segment([
            ChannelObject("Settings", "speed", np.array([1800.0])),
            ChannelObject("Indicating", "Cycle", CYCLE),
            ChannelObject("Indicating", "Crank Angle", ANGLE, properties={"unit_string": "deg"}),
            ChannelObject("Indicating", "PCYL1", PRESSURE_BAR * 1e5,
                          properties={"unit_string": "Pa"}),
            ChannelObject("Indicating", "Injector", np.zeros(ANGLE.size)),
        ])
    assert detect_format(f) == "tdms"
    d = read_pressure(f)
    same_as_reference(d, reference)
    assert d.notes == ("read group 'Indicating'",)
    same_as_reference(read_pressure(f, channel="Indicating:PCYL1"), reference)
    with pytest.raises(PressureFileError, match=r"no group named 'Nope'; groups: \[.*'Indicating'"):
        read_pressure(f, channel="Nope:PCYL1")


def test_truncated_tdms_keeps_the_whole_cycles_and_says_so(tmp_path, reference):
    from nptdms import ChannelObject, TdmsWriter

    f = tmp_path / "cut.tdms"
    with TdmsWriter(f) as w:
        w.write_segment([ChannelObject("g", "CAD", ANGLE), ChannelObject("g", "p_bar", PRESSURE_BAR)])
    data = f.read_bytes()
    f.write_bytes(data[: len(data) - 8 * 100])  # the last 100 pressure samples lost
    d = read_pressure(f)
    assert d.cycle_problems[:2] == ("", "") and d.cycle_problems[2].startswith("short cycle")
    np.testing.assert_allclose(d.pressure[:2], reference[0].pressure[:2], rtol=1e-9)
    assert any(n.startswith("npTDMS: ") for n in d.notes)  # its warnings kept, not printed
    assert any("different lengths [2160, 2060]" in n for n in d.notes)


def test_tdms_time_record_is_refused_with_its_channels(tmp_path):
    from nptdms import ChannelObject, TdmsWriter

    f = tmp_path / "t.tdms"
    with TdmsWriter(f) as w:
        w.write_segment([ChannelObject("Data", "Cylinder Pressure", PRESSURE_BAR,
                                       properties={"unit_string": "bar", "wf_increment": 1e-5})])
    with pytest.raises(PressureFileError, match=r"no angle column recognised; columns found: "
                       r"\['Cylinder Pressure'\]"):
        read_pressure(f)


# --- Excel --------------------------------------------------------------------------


def write_workbook(path, extra_sheet=True, metadata=True, units_row=True, first_row_only=True):
    wb = openpyxl.Workbook()
    ws = wb.active
    ws.title = "Info"
    ws.append(["Engine", "Yanmar L100V"])
    ws = wb.create_sheet("Run 3")
    if metadata:
        ws.append(["Exported by", "bench PC 2"])
        ws.append(["Speed", "1800 rpm"])
        ws.append([])
    ws.append(["Cycle", "Crank Angle", "Cylinder Pressure", "Comment"])
    if units_row:
        ws.append(["-", "deg", "bar", ""])
    for i, (c, a, p) in enumerate(zip(CYCLE, ANGLE, PRESSURE_BAR)):
        first = i % ANG.size == 0
        ws.append([int(c) if first or not first_row_only else None, float(a), float(p), None])
    if extra_sheet:
        other = wb.create_sheet("Copy")
        other.append(["CAD", "p [bar]"])
        for a, p in zip(ANGLE + 720 * (CYCLE - 1), PRESSURE_BAR):
            other.append([float(a), float(p)])
    wb.save(path)


def test_excel(tmp_path, reference):
    f = tmp_path / "run.xlsx"
    write_workbook(f, extra_sheet=False)
    assert detect_format(f) == "excel"
    d = read_pressure(f)
    same_as_reference(d, reference)
    assert d.notes[0] == "read sheet 'Run 3'"
    assert d.notes[1].startswith("skipped 2 metadata row(s) above the header: "
                                 "'Exported by bench PC 2'")


def test_excel_sheet_by_channel_or_columns(tmp_path, reference):
    f = tmp_path / "two.xlsx"
    write_workbook(f, metadata=False, units_row=False, first_row_only=False)
    with pytest.raises(PressureFileError, match=r"several sheets with recognisable angle and "
                       r"pressure columns .*'Run 3': \['Cycle', 'Crank Angle', "
                       r"'Cylinder Pressure', 'Comment'\].*channel='SHEET:COLUMN'"):
        read_pressure(f)
    same_as_reference(read_pressure(f, channel="Copy:p [bar]"), reference)
    same_as_reference(read_pressure(f, channel="Run 3:"), reference)
    same_as_reference(read_pressure(f, channel="Run 3:", columns="angle=Crank Angle,"
                                    "pressure=Cylinder Pressure,cycle=Cycle"), reference)


def test_excel_text_cell_names_the_cell(tmp_path):
    f = tmp_path / "bad.xlsx"
    wb = openpyxl.Workbook()
    ws = wb.active
    ws.append(["CAD", "p"])
    for a, p in zip(ANGLE, PRESSURE_BAR):
        ws.append([float(a), float(p)])
    ws["B5"] = "n/a"
    wb.save(f)
    with pytest.raises(PressureFileError, match=r"cell B5 of sheet 'Sheet' holds 'n/a'"):
        read_pressure(f)


# --- every format: a missing extra is one line naming the pip install --------------


@pytest.mark.parametrize(
    "fmt, module, extra",
    [("mdf4", "asammdf", "mdf"), ("hdf5", "h5py", "hdf5"), ("parquet", "pyarrow.parquet", "parquet"),
     ("tdms", "nptdms", "tdms"), ("excel", "openpyxl", "excel")],
)
def test_missing_extra_names_the_pip_install(tmp_path, monkeypatch, fmt, module, extra):
    f = tmp_path / "x.bin"
    f.write_bytes(b"not read: the dependency is checked first")
    monkeypatch.setitem(sys.modules, module, None)  # import raises ImportError
    with pytest.raises(PressureFileError) as err:
        read_pressure(f, format=fmt)
    msg = str(err.value)
    assert "\n" not in msg and f"pip install 'enclosed-mass[{extra}]'" in msg


@pytest.mark.parametrize(
    "fmt, content",
    [("hdf5", b"\x89HDF\r\n\x1a\n" + b"\x01" * 100), ("parquet", b"PAR1garbagePAR1"),
     ("tdms", b"TDSm" + b"\x07" * 60), ("excel", b"PK\x03\x04" + b"\x00" * 60)],
)
def test_corrupt_file_is_a_pressure_file_error(tmp_path, fmt, content):
    assert fmt in FORMATS
    f = tmp_path / "x.bin"
    f.write_bytes(content)
    with pytest.raises(PressureFileError, match="not a readable|holds no channel data"):
        read_pressure(f, format=fmt)
    if fmt != "excel":  # a ZIP that is no workbook is refused by detection already
        assert detect_format(f) == fmt
