"""Per-cycle results of every method on fixed inputs, as JSON: what a refactor must not move.

Inputs: the six operating points of the built-in engine (``enclosed-mass simulate``'s trace,
noise-free and ``--cycles`` cycles with 0.05 bar white noise, fixed seed) and, when the
shared data are present, the Yanmar motored and fired files (first ``--cycles`` cycles, the
shipped engine file, 1800 rpm). The output has the record format of ``bench_kalman.py
--out``, so two versions compare cycle by cycle with ``compare_runs.py``:

    PYTHONPATH=<before>/src python benchmarks/snapshot_results.py --out before.json
    PYTHONPATH=<after>/src  python benchmarks/snapshot_results.py --out after.json
    python benchmarks/compare_runs.py before.json after.json

Masses and standard errors are written in [kg].
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from enclosed_mass.models.description import load_engine
from enclosed_mass.estimators import estimate
from enclosed_mass.io import read_pressure

from bench_simulate_estimate import NOISE, POINTS, trace_point  # noqa: E402 (the same six points and traces)

YANMAR = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "yanmar-l100v"
YANMAR_SPEED = 1800.0  # [rpm]


def _records(name, theta, pressure, spec, speed, methods):
    out = []
    for m in methods:
        t0 = time.perf_counter()
        try:
            res = estimate((theta, pressure), spec, speed, method=m)
            cycles = [{"mass": _f(c.mass), "standard_error": _f(c.standard_error), "status": c.status,
                       "message": c.message} for c in res]
        except Exception as exc:  # a method that raises is a result too
            cycles = [{"mass": None, "standard_error": None, "status": f"raised {type(exc).__name__}",
                       "message": str(exc)}]
        out.append({"condition": name, "method": m, "cycles": cycles, "seconds": time.perf_counter() - t0})
        print(f"{name:28s} {m:14s} {len(cycles):4d} cycles  {sum(c['status'] == 'ok' for c in cycles):4d} ok"
              f"  {time.perf_counter() - t0:6.2f} s", flush=True)
    return out


def _f(x):
    x = float(x)
    return None if math.isnan(x) else x


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="JSON file to write")
    ap.add_argument("--cycles", type=int, default=8, help="noisy cycles per point and Yanmar cycles per file")
    ap.add_argument("--methods", default="mle,ekf,ukf,hgo,ideal-gas-ivc")
    args = ap.parse_args(argv)
    methods = args.methods.split(",")
    spec = load_engine("paper-si-1.2")
    rng = np.random.default_rng(23)
    records = []
    with tempfile.TemporaryDirectory() as tmp:
        for speed, imep in POINTS:
            data, _ = trace_point(spec, speed, imep, Path(tmp))
            noisy = data.pressure[0] + NOISE * rng.standard_normal((args.cycles, data.theta.size))
            records += _records(f"sim {speed:g} rpm {imep:g} bar", data.theta, data.pressure, spec, speed, methods)
            records += _records(f"sim {speed:g} rpm {imep:g} bar noisy", data.theta, noisy, spec, speed, methods)
    if YANMAR.is_dir():
        ys = load_engine("yanmar-l100v")
        for f in ("motored.txt", "fired-18nm-dme.txt"):
            data = read_pressure(YANMAR / f, format="wide-text", convention="tdc0", pressure_unit="bar")
            records += _records(f"yanmar {f}", data.theta, data.pressure[: args.cycles], ys, YANMAR_SPEED, methods)
    else:
        print(f"{YANMAR} missing: the Yanmar records are left out")
    with open(args.out, "w") as fh:
        json.dump(records, fh, indent=1)
    print(f"wrote {args.out}: {len(records)} records")


if __name__ == "__main__":
    main()
