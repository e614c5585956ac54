"""The demo and the report of a measured file, through the command line."""

import csv

import pytest

from enclosed_mass.cli import main
from enclosed_mass.studies.measured_report import FIGURES


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_demo_writes_bench_results_and_report(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--cycles", "8"]) == 0
    bench = _rows(out / "bench.csv")
    assert {r["cycle"] for r in bench} == {str(i) for i in range(1, 9)}
    rows = _rows(out / "results.csv")
    assert [r["cycle"] for r in rows] == [str(i) for i in range(1, 9)]  # a result for every cycle
    assert all(r["status"] for r in rows) and "mfb50_deg" in rows[0]
    for name in FIGURES:
        assert (out / "report" / name).stat().st_size > 5000, name
    md = (out / "report" / "report.md").read_text()
    assert "mass.png" in md and "net IMEP" in md
    assert "<img src='pv.png'" in (out / "report" / "report.html").read_text()
    out = capsys.readouterr().out
    assert "true" in out and "estimates: " in out  # what the estimates rest on (fit or prior-only)
    assert "What the ok cycles' estimates rest on: " in md


def test_simulate_cycles_then_estimate_with_report(tmp_path, capsys):
    bench, res, rep = tmp_path / "b.csv", tmp_path / "r.csv", tmp_path / "rep"
    assert main(["simulate", "--speed", "2000", "--imep", "6", "--cycles", "3", "--resolution", "0.5",
                 "--noise-bar", "0.02", "--offset-bar", "0.2", "--seed", "4", "--out", str(bench)]) == 0
    assert main(["estimate", str(bench), "--speed", "2000", "--out", str(res), "--report", str(rep)]) in (0, 1)
    rows = _rows(res)
    assert [r["cycle"] for r in rows] == ["1", "2", "3"]
    assert all(float(r["imep_net_bar"]) == pytest.approx(6.0, abs=0.2) for r in rows)
    assert (rep / "report.md").exists() and (rep / "mass.png").exists() and (rep / "report.html").exists()


def test_simulate_cycles_needs_an_imep_and_sane_flags(tmp_path, capsys):
    out = str(tmp_path / "b.csv")
    assert main(["simulate", "--speed", "2000", "--cycles", "3", "--out", out]) == 2
    assert "--cycles needs --imep" in capsys.readouterr().err
    assert main(["simulate", "--speed", "2000", "--imep", "6", "--cycles", "3", "--noise-bar", "-1",
                 "--out", out]) == 2
    assert "--noise-bar -1 is out of range" in capsys.readouterr().err
    assert not (tmp_path / "b.csv").exists()


def test_report_takes_one_input(tmp_path, capsys):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    a.write_text("x")
    b.write_text("x")
    assert main(["estimate", str(a), str(b), "--speed", "2000", "--out", str(tmp_path / "r.csv"),
                 "--report", str(tmp_path / "rep")]) == 2
    assert "--report takes exactly one input file" in capsys.readouterr().err
