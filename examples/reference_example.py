"""Worked example of issue 12: from bench points to per-cycle masses of a transient file.

    python examples/reference_example.py [--out out/reference-example] [--cycles 40]

Generates, from the INDEPENDENT Cantera plant (:mod:`enclosed_mass.studies.plants`, through
:func:`enclosed_mass.studies.reference_report.cantera_plant_points`), what a bench gives:

* ``bench/point-N.csv``: six steady points (long CSV: crank_angle_deg, pressure_bar, cycle);
* ``bench/POINTS.csv``: one row per point with the plant's trapped mass as the reference
  (``reference_kind`` trapped, 0.5 % standard uncertainty; step 1 shows the air-flow helper);
* ``my-engine.toml``: the user's engine file (compression ratio 9.8 against the plant's 10.3,
  cv 2 % off);
* ``transient.csv``: 12 single cycles at 2000 rpm with the load ramping from 3.5 to 7.5 bar
  IMEP (the IVC temperature follows the map), and ``transient-truth.csv``,

then runs the README's three commands as subprocesses and compares the per-cycle masses of
the transient with the plant's trapped mass.
"""

import argparse
import csv
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

from enclosed_mass.models.description import write_engine
from enclosed_mass.studies.mismatch import MismatchCondition, condition_traces
from enclosed_mass.studies.reference_report import cantera_plant_points, cantera_plant_state


def _write_long_csv(path, theta, pressure):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["crank_angle_deg", "pressure_bar", "cycle"])
        for c, row in enumerate(np.atleast_2d(pressure)):
            w.writerows([f"{math.degrees(t):.4f}", f"{v * 1e-5:.6f}", c] for t, v in zip(theta, row))


def _run(cmd):
    print("$ " + " ".join(cmd[:2] + [c if len(c) < 90 else c[:87] + "..." for c in cmd[2:]]), flush=True)
    done = subprocess.run(cmd, capture_output=True, text=True)
    print(done.stdout.rstrip())
    if done.returncode != 0:
        print(done.stderr, file=sys.stderr)
        raise SystemExit(f"command failed with exit code {done.returncode}")
    return done.stdout


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="out/reference-example")
    ap.add_argument("--cycles", type=int, default=40, help="cycles per steady point")
    ap.add_argument("--method", default="mle", choices=("mle", "ideal-gas-ivc"),
                    help="the estimator to calibrate and run (default: the default method, mle)")
    a = ap.parse_args()
    out = Path(a.out)
    (out / "bench").mkdir(parents=True, exist_ok=True)

    points, data, truth, spec = cantera_plant_points(cycles=a.cycles)
    write_engine(spec, out / "my-engine.toml", header="the user's engine file of the worked example "
                 "(compression ratio and cv off the plant's)")
    rows = ["file,speed_rpm,reference_mass_mg,reference_kind,reference_std_mg"]
    for k, (p, (theta, pressure)) in enumerate(zip(points, data), start=1):
        _write_long_csv(out / "bench" / f"point-{k}.csv", theta, pressure)
        rows.append(f"point-{k}.csv,{p.speed_rpm:g},{p.reference_mass * 1e6:.4f},trapped,{p.reference_std * 1e6:.4f}")
    (out / "bench" / "POINTS.csv").write_text("\n".join(rows) + "\n")

    # the transient: one cycle per load step at 2000 rpm, the plant's state following the map
    speed, cr = 2000.0, spec.geometry.compression_ratio + 0.5
    cycles, masses, temps = [], [], []
    for k, imep in enumerate(np.linspace(3.5e5, 7.5e5, 12)):
        t_ivc, wall = cantera_plant_state(speed, imep)
        cond = MismatchCondition(f"transient {k}", "reference", speed_rpm=speed, imep=float(imep),
                                 plant=(("compression_ratio", cr), ("temperature_ivc", t_ivc),
                                        ("wall_temperature", wall)))
        tr = condition_traces(cond, 1, 4242 + k)
        theta = tr["theta"]
        cycles.append(tr["pressure"][0])
        masses.append(tr["truth"])
        temps.append(tr["temperature_ivc"])
    _write_long_csv(out / "transient.csv", theta, np.array(cycles))
    (out / "transient-truth.csv").write_text("cycle,trapped_mass_mg,temperature_ivc_K\n" + "".join(
        f"{c},{m * 1e6:.4f},{t:.2f}\n" for c, (m, t) in enumerate(zip(masses, temps))))

    py = sys.executable
    # 1. bench quantities -> mg per cycle and cylinder (e.g. 20.9 kg/h of air, 4 cylinders, 2000 rpm)
    _run([py, "-c", "from enclosed_mass.calibrate.bench_reference import air_flow_from_kg_per_h, mass_per_cycle; "
                    "print(f'{1e6 * mass_per_cycle(air_flow_from_kg_per_h(20.9), 2000, cylinders=4):.2f} mg')"])
    # 2. calibrate the engine file to the points
    _run([py, "-m", "enclosed_mass.cli", "calibrate-reference", str(out / "bench" / "POINTS.csv"),
          "--engine", str(out / "my-engine.toml"), "--method", a.method,
          "--out", str(out / "my-engine-calibrated.toml"), "--report", str(out / "report"), "--no-progress"])
    # 3. per-cycle masses of the transient with the calibrated file, as it is
    _run([py, "-m", "enclosed_mass.cli", "estimate", str(out / "transient.csv"), "--engine",
          str(out / "my-engine-calibrated.toml"), "--speed", f"{speed:g}", "--method", a.method,
          "--out", str(out / "transient-masses.csv")])
    # ... and the same with the engine file as it is, for comparison
    _run([py, "-m", "enclosed_mass.cli", "estimate", str(out / "transient.csv"), "--engine",
          str(out / "my-engine.toml"), "--speed", f"{speed:g}", "--method", a.method,
          "--out", str(out / "transient-masses-uncalibrated.csv")])

    def read(path):
        with open(path) as fh:
            rows = list(csv.DictReader(row for row in fh if not row.startswith("#")))
        key = next(k for k in rows[0] if k.startswith("mass"))
        se = next(k for k in rows[0] if k.startswith("standard_error"))
        return np.array([float(r[key]) for r in rows]), np.array([float(r[se]) for r in rows])

    m_cal, se_cal = read(out / "transient-masses.csv")
    m_raw, _ = read(out / "transient-masses-uncalibrated.csv")
    truth_mg = np.array(masses) * 1e6
    e_cal, e_raw = m_cal / truth_mg - 1, m_raw / truth_mg - 1
    print("\ncycle  truth mg  calibrated mg (SE)   error   uncalibrated error")
    for c in range(truth_mg.size):
        print(f"{c:5d}  {truth_mg[c]:8.2f}  {m_cal[c]:8.2f} ({se_cal[c]:.2f})  {100 * e_cal[c]:+6.2f} %  "
              f"{100 * e_raw[c]:+6.2f} %")
    print(f"RMS error calibrated {100 * np.sqrt(np.mean(e_cal**2)):.2f} %, uncalibrated "
          f"{100 * np.sqrt(np.mean(e_raw**2)):.2f} %; cycles within 1.96 SE "
          f"{np.mean(np.abs(m_cal - truth_mg) <= 1.96 * se_cal):.2f}"
          + (" (SE includes the ideal-gas pegging term 0.05 bar)" if a.method == "ideal-gas-ivc" else ""))


if __name__ == "__main__":
    main()
