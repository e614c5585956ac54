import json

import numpy as np
import pytest

from enclosed_mass.cli import main


def test_simulate_writes_trace_summary_plot(tmp_path):
    out, summ, plot = tmp_path / "t.csv", tmp_path / "s.json", tmp_path / "p.png"
    rc = main(["simulate", "--speed", "2000", "--imep", "6", "--resolution", "0.5", "--out", str(out),
               "--summary", str(summ), "--plot", str(plot)])
    assert rc == 0
    d = json.loads(summ.read_text())
    assert abs(d["imep_net_bar"] - 6.0) < 1e-3
    assert plot.stat().st_size > 10_000
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert data[0, 0] == -360.0 and data[-1, 0] == 360.0


def test_simulate_motored_with_paper_angles(tmp_path):
    out, summ = tmp_path / "m.csv", tmp_path / "m.json"
    rc = main(["simulate", "--speed", "1800", "--motored", "--intake-pressure", "1.0", "--engine", "yanmar-l100v",
               "--resolution", "1", "--out", str(out), "--summary", str(summ)])
    assert rc == 0
    assert json.loads(summ.read_text())["combustion"] is False
    rc = main(["simulate", "--speed", "2000", "--intake-pressure", "0.8", "--ignition", "345",
               "--angle-convention", "paper", "--resolution", "1", "--out", str(out), "--summary", str(summ)])
    assert rc == 0
    assert abs(json.loads(summ.read_text())["ignition_deg"] + 15.0) < 1e-9


def test_errors_exit_2_with_message(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[engine]\nname = 'x'\n")
    assert main(["simulate", "--speed", "2000", "--engine", str(bad), "--out", str(tmp_path / "x.csv")]) == 2
    assert "missing table" in capsys.readouterr().err
    assert main(["simulate", "--speed", "2000", "--imep", "70", "--out", str(tmp_path / "x.csv")]) == 2
    assert "reachable range" in capsys.readouterr().err


def test_calibrate_and_engines(tmp_path, capsys):
    out = tmp_path / "cal.toml"
    assert main(["calibrate", "--speeds", "2000", "3000", "--loads", "6", "--out", str(out)]) == 0
    assert out.exists() and out.with_suffix(".png").exists()
    assert main(["engines"]) == 0
    assert "paper-si-1.2" in capsys.readouterr().out


def _long_csv(path, trace, cycles=2, seed=0):
    rng = np.random.default_rng(seed)
    rows = ["cycle,crank_angle_deg,pressure_bar"]
    deg = np.degrees(trace.theta[:-1])
    for c in range(cycles):
        p = trace.pressure[:-1] * 1e-5 + 0.01 * rng.standard_normal(deg.size)
        rows += [f"{c + 1},{a:.4f},{v:.6f}" for a, v in zip(deg, p)]
    path.write_text("\n".join(rows) + "\n")


def test_estimate_command(tmp_path, capsys):
    import math

    from enclosed_mass.models import virtual_engine as E
    from enclosed_mass.models.description import load_engine

    trace, s = E.solve_operating_point(load_engine(), 3000.0, 6e5, resolution=math.radians(0.5))
    src = tmp_path / "p.csv"
    _long_csv(src, trace)
    out, plot = tmp_path / "r.csv", tmp_path / "r.png"
    assert main(["estimate", str(src), "--speed", "3000", "--out", str(out), "--plot", str(plot)]) == 0
    rows = out.read_text().splitlines()
    assert rows[0] == ("cycle,mass_mg,standard_error_mg,cycle_standard_error_mg,temperature_ivc_K,settled_deg,status,"
                       "method,message,imep_gross_bar,imep_net_bar,pmax_bar,pmax_deg,mfb10_deg,mfb50_deg,mfb90_deg")
    assert len(rows) == 3 and plot.exists()
    assert main(["estimate", str(src), "--speed", "3000", "--out", str(out), "--report", str(tmp_path / "rep")]) == 0
    from enclosed_mass.cli import _REPORT_MARKER  # the report it writes is its own: the next run replaces it

    assert _REPORT_MARKER.search((tmp_path / "rep" / "report.md").read_text())
    from enclosed_mass.output_files import REPORT_MARKER
    assert (tmp_path / "rep" / "report.md").read_text().splitlines()[0] == REPORT_MARKER
    assert _REPORT_MARKER.fullmatch(REPORT_MARKER)
    assert b"\r" not in out.read_bytes()  # LF, as the batch output
    # a cycle that fails says why in the message column (single-file mode too)
    bad = tmp_path / "bad.csv"
    lines = src.read_text().splitlines()
    k = 1 + int(np.searchsorted(np.degrees(trace.theta[:-1]), -100.0))
    lines[k] = lines[k].rsplit(",", 1)[0] + ",0.0"  # a non-physical sample in cycle 1's window
    bad.write_text("\n".join(lines) + "\n")
    assert main(["estimate", str(bad), "--speed", "3000", "--out", str(out)]) == 0
    rows = out.read_text().splitlines()[1:]
    assert ",bad_input,mle,non-finite or non-positive pressure at" in rows[0], rows[0]
    assert ",ok,mle,," in rows[1]  # an empty message, then the combustion metrics
    masses = [float(r.split(",")[1]) for r in rows[1:]]
    assert all(abs(m / (s.trapped_mass * 1e6) - 1) < 0.1 for m in masses)
    # the observer refuses a resolution too coarse for the lambda asked for
    assert main(["estimate", str(src), "--speed", "3000", "--method", "hgo", "--lambda", "1e5",
                 "--out", str(out)]) == 2
    assert "lambda" in capsys.readouterr().err
    # wrong unit: pressures in bar read as Pa are implausible
    assert main(["estimate", str(src), "--speed", "3000", "--pressure-unit", "Pa", "--out", str(out)]) == 2


def _woschni_error_at_it(summary):
    return {r["case"]: r["error_at_it_pct"] for r in summary["rows"] if r["configuration"] == "woschni"}


@pytest.mark.slow
def test_reproduce_command_with_the_compression_phase_engine(tmp_path):
    """README: the compression-phase k1, k0 cut the observer's error at IT against a Woschni
    plant from about +44 % / +22 % (Cases 1 / 2) to about +8 % / -6 %."""
    out = tmp_path / "rep"
    assert main(["reproduce", "--out", str(out), "--resolution", "0.5"]) == 0
    s = json.loads((out / "summary.json").read_text())
    matched = [r for r in s["rows"] if r["configuration"] == "matched"]
    assert len(matched) == 2 and all(abs(r["error_at_it_pct"]) < 1 for r in matched)
    default = _woschni_error_at_it(s)
    assert default["case1"] > 30.0 and default["case2"] > 15.0

    engine = tmp_path / "compression.toml"
    assert main(["calibrate", "--phase", "compression", "--out", str(engine)]) == 0
    out2 = tmp_path / "rep-compression"
    assert main(["reproduce", "--engine", str(engine), "--out", str(out2), "--resolution", "0.5"]) == 0
    s2 = json.loads((out2 / "summary.json").read_text())
    from enclosed_mass.models.description import load_engine

    fitted = load_engine(engine).heat_transfer
    assert s2["engine_source"] == str(engine)
    assert s2["observer"]["k1_m_per_K"] == fitted.k1 and s2["observer"]["k0_m_per_K"] == fitted.k0
    assert all(abs(r["error_at_it_pct"]) < 1 for r in s2["rows"] if r["configuration"] == "matched")
    compression = _woschni_error_at_it(s2)
    assert 4.0 < compression["case1"] < 12.0
    assert -10.0 < compression["case2"] < -2.0


def _bench_folder(folder, cycles):
    """``folder`` with run0.csv, run1.csv (3000 rpm, 6 bar, ``cycles`` noisy cycles) and an unreadable broken.csv."""
    import math

    from enclosed_mass.models import virtual_engine as E
    from enclosed_mass.models.description import load_engine

    trace, _ = E.solve_operating_point(load_engine(), 3000.0, 6e5, resolution=math.radians(0.5))
    folder.mkdir()
    for i in range(2):
        _long_csv(folder / f"run{i}.csv", trace, cycles=cycles, seed=i)
    (folder / "broken.csv").write_text("crank_angle_deg,pressure_bar\n0,1\n")
    return folder


def test_estimate_batch_resumes(tmp_path):
    folder = _bench_folder(tmp_path / "bench", cycles=2)
    out = tmp_path / "all.csv"
    args = ["estimate", str(folder), "--speed", "3000", "--method", "ideal-gas-ivc", "--out", str(out), "--no-progress"]
    assert main(args) == 0
    rows = out.read_text().splitlines()
    assert rows[0].startswith("file,cycle,mass_mg")
    assert sum(",ok," in r for r in rows) == 4
    assert sum("file_error" in r for r in rows) == 1
    before = out.read_bytes()
    assert main(args) == 0  # resumed: nothing left to do
    assert out.read_bytes() == before


def test_report_folder_checked_before_anything_is_read(tmp_path, capsys):
    """--report names a folder: an existing file, a path through a file, an input or another
    output is refused naming the flag (exit 2), and nothing is written."""
    src = tmp_path / "k2.csv"
    src.write_text("crank_angle_deg,pressure_bar\n0,1\n")
    out = tmp_path / "r.csv"
    cases = [(["--report", str(src)], "--report"), (["--report", str(src / "sub")], "cannot be made a folder"),
             (["--report", str(out)], "also the --out file"), (["--plot", str(out)], "also the --out file"),
             (["--report", str(tmp_path), "--plot", str(tmp_path / "mass.png")], "its report writes mass.png")]
    for extra, words in cases:
        assert main(["estimate", str(src), "--speed", "2000", "--out", str(out), *extra]) == 2
        assert words in capsys.readouterr().err
        assert not out.exists()
    assert main(["calibrate-reference", str(src), "--out", str(tmp_path / "c.toml"), "--report", str(src)]) == 2
    assert "--report" in capsys.readouterr().err
    # a report.md the tool did not write is never replaced
    notes = tmp_path / "notes"
    notes.mkdir()
    (notes / "report.md").write_text("my notes\n")
    assert main(["estimate", str(src), "--speed", "2000", "--out", str(out), "--report", str(notes)]) == 2
    assert "report.md exists and was not written by enclosed-mass" in capsys.readouterr().err
    assert (notes / "report.md").read_text() == "my notes\n" and not out.exists()
    demo = tmp_path / "demo"
    (demo / "report").mkdir(parents=True)
    (demo / "report" / "report.md").write_text("my notes\n")
    assert main(["demo", "--out", str(demo), "--cycles", "1"]) == 2
    assert "report.md exists and was not written by enclosed-mass" in capsys.readouterr().err
    assert sorted(p.name for p in demo.rglob("*")) == ["report", "report.md"]


def test_engines_show_copies_a_builtin_file(tmp_path, capsys):
    from enclosed_mass.models.description import load_engine

    assert main(["engines", "--show", "yanmar-l100v"]) == 0
    shown = capsys.readouterr().out
    copy = tmp_path / "mine.toml"
    assert main(["engines", "--show", "yanmar-l100v", "--out", str(copy)]) == 0
    assert copy.read_text() == shown
    assert load_engine(copy) == load_engine("yanmar-l100v")
    for args, words in ((["--show", "nope"], "no built-in engine"), (["--out", str(copy)], "--out needs --show"),
                        (["--show", "yanmar-l100v", "--out", str(tmp_path)], "is a folder")):
        assert main(["engines", *args]) == 2
        assert words in capsys.readouterr().err


def test_simulate_cycles_writes_the_truth_summary(tmp_path):
    out, summ = tmp_path / "b.csv", tmp_path / "s.json"
    assert main(["simulate", "--speed", "2000", "--imep", "6", "--cycles", "3", "--resolution", "0.5",
                 "--out", str(out), "--summary", str(summ)]) == 0
    d = json.loads(summ.read_text())
    assert abs(d["imep_net_bar"] - 6.0) < 1e-3 and [c["cycle"] for c in d["cycles"]] == [1, 2, 3]
    assert all(c["trapped_mass_mg"] == d["trapped_mass_mg"] for c in d["cycles"])
    imeps = [c["imep_net_bar"] for c in d["cycles"]]
    assert all(abs(i - 6.0) < 0.2 for i in imeps) and len(set(imeps)) == 3  # the burn varies cycle to cycle
    assert d["sensor"] == pytest.approx({"offset_bar": 0.3, "noise_bar": 0.05})


def test_estimate_explains_prior_only(tmp_path, capsys):
    """Where a cycle is prior-only, estimate (one file and a batch) says what it means, in the
    demo's words."""
    bench = tmp_path / "b.csv"
    assert main(["simulate", "--speed", "2000", "--imep", "6", "--cycles", "3", "--resolution", "0.5",
                 "--out", str(bench)]) == 0
    capsys.readouterr()
    note = "prior-only: the mass is the ideal gas law at the engine file's IVC-temperature prior"
    assert main(["estimate", str(bench), "--speed", "2000", "--out", str(tmp_path / "r.csv")]) == 0
    out = capsys.readouterr().out
    assert "estimates: fit 2, prior-only 1" in out and note in out  # seed 1 at 0.5 deg
    copy = tmp_path / "b2.csv"
    copy.write_bytes(bench.read_bytes())
    assert main(["estimate", str(bench), str(copy), "--speed", "2000", "--out", str(tmp_path / "all.csv"),
                 "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "estimates: prior-only 2 of the 6 ok rows" in out and note in out


def test_calibrate_reference_quantities_help_maps_the_file_names(capsys):
    with pytest.raises(SystemExit):
        main(["calibrate-reference", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for words in ("temperature_ivc_per_krpm_K (from temperature_ivc_per_rpm: K per 1000 rpm)",
                  "temperature_ivc_per_bar_K (from temperature_ivc_per_pa: K per bar)"):
        assert words in text


def test_manual_synopsis_has_every_command_and_flag():
    """docs/manual.md's command-line synopsis follows the parsers: every command, and every
    flag of it on its lines."""
    import re
    from pathlib import Path

    from enclosed_mass.cli import build_parser

    manual = (Path(__file__).resolve().parents[1] / "docs" / "manual.md").read_text()
    block = manual.split("## Command line", 1)[1].split("```", 2)[1]
    synopsis = {m.group(1): m.group(2) for m in re.finditer(r"^enclosed-mass (\S+)(.*(?:\n {8,}.*)*)", block, re.M)}
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    assert set(synopsis) == set(sub.choices)
    for name, p in sub.choices.items():
        for act in p._actions:
            for flag in act.option_strings:
                if flag not in ("-h", "--help"):
                    assert re.search(re.escape(flag) + r"(?![\w-])", synopsis[name]), (name, flag)
        for act in p._actions:
            if act.choices and act.option_strings and act.dest not in ("method", "format"):
                for choice in act.choices:
                    assert choice in synopsis[name], (name, act.option_strings, choice)


def test_estimate_per_file_summary(tmp_path, capsys):
    """--per-file: one row per input from the rows as written, the same in a batch, a resumed batch
    and one file; the mean's error keeps the common part whole and averages the independent part."""
    import csv
    import math
    import re
    from pathlib import Path

    from enclosed_mass.batch import file_summary
    from enclosed_mass.cyclic_variation import mass_variation

    folder = _bench_folder(tmp_path / "map", cycles=4)
    out, per_file = tmp_path / "all.csv", folder / "points.csv"  # inside the folder: never an input
    args = ["estimate", str(folder), "--speed", "3000", "--out", str(out), "--per-file", str(per_file),
            "--no-progress"]
    for _ in range(2):  # fresh and resumed from the progress records (no re-estimate, no re-read)
        assert main(args) == 0
        printed = capsys.readouterr().out
        with open(per_file, newline="") as fh:
            table = list(csv.DictReader(fh))
        assert [r["file"] for r in table] == [str(folder / n) for n in ("broken.csv", "run0.csv", "run1.csv")]
        assert re.search(r"run1\.csv +4/4 ", printed) and "SE of mean [mg]" in printed, printed
    with open(out, newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["file"].endswith("run0.csv")]
    m, se, cse = (np.array([float(r[c]) for r in rows]) for c in ("mass_mg", "standard_error_mg",
                                                                 "cycle_standard_error_mg"))
    var = mass_variation(m, cse)
    expected = math.hypot(np.mean(np.sqrt(se**2 - cse**2)), math.sqrt(np.mean(cse**2) / 4))
    row = table[1]
    assert (row["speed_rpm"], row["cycles"], row["ok"], row["prior_only"]) == ("3000.0", "4", "4", "0")
    assert float(row["mean_mass_mg"]) == pytest.approx(np.mean(m), rel=1e-12)  # the plain mean, as the run summary
    assert float(row["mean_standard_error_mg"]) == pytest.approx(expected, rel=1e-12)
    assert expected < np.mean(se) and expected > np.mean(np.sqrt(se**2 - cse**2))  # common part stays
    assert float(row["cov_pct"]) == pytest.approx(100 * var.cov, abs=1e-9)
    assert float(row["cov_standard_error_pct"]) == pytest.approx(100 * var.cov_standard_error, rel=1e-9)
    assert (table[0]["cycles"], table[0]["ok"], table[0]["mean_mass_mg"]) == ("0", "0", "nan")
    # one file: the same row without the speed column; the summary line says what its error is
    single = tmp_path / "one.csv"
    assert main(["estimate", str(folder / "run0.csv"), "--speed", "3000", "--out", str(tmp_path / "r.csv"),
                 "--per-file", str(single)]) == 0
    assert "per-cycle standard error, mean over the ok cycles" in capsys.readouterr().out
    with open(single, newline="") as fh:
        (one,) = list(csv.DictReader(fh))
    assert "speed_rpm" not in one
    assert float(one["mean_standard_error_mg"]) == pytest.approx(float(row["mean_standard_error_mg"]), rel=1e-9)
    # an output of its own: not --out, nor its progress file
    for target in (out, Path(str(out) + ".progress")):
        assert main([*args[:-3], "--per-file", str(target), "--no-progress"]) == 2
        assert "--per-file" in capsys.readouterr().err
    assert file_summary("x", ["bad_input"], [math.nan], [math.nan], [math.nan]).ok == 0
