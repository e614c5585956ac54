import json

import numpy as np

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
