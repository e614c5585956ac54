"""The tool's own simulate -> estimate (issue 19, first "Done when" item), on the shared-code engine.

For each of six operating points of the built-in engine (1000 rpm full load to 5000 rpm part
load), the virtual engine's trace is written as the CLI's trace CSV (``enclosed-mass
simulate``'s writer, so the estimator sees the file's digits) and read back; every method then
estimates it noise-free and with 0.05 bar white noise (``--cycles`` noisy cycles per point).
Printed per point and method: status counts, the noise-free error [%], and with noise the mean
error [%], RMS z and the share of cycles whose 95 % interval covers the truth. Targets: ok on
every cycle; noise-free within 0.5 %; with noise inside the 95 % interval on >= 90 %.

Evidence class: shared-code plant (the estimators' closed model is the engine's closed phase).

    python benchmarks/bench_simulate_estimate.py [--cycles 40] [--methods mle,ekf,ukf,hgo,ideal-gas-ivc]
                                                 [--noise-floor BAR]
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from enclosed_mass.models.virtual_engine import simulate
from enclosed_mass.models.description import load_engine
from enclosed_mass.estimators import estimate
from enclosed_mass.io import read_pressure

POINTS = [(1000.0, 11.0), (2000.0, 10.0), (3000.0, 6.0), (4000.0, 3.0), (2000.0, 2.0), (5000.0, 4.0)]
NOISE = 0.05e5  # [Pa]


def trace_point(spec, speed, imep_bar, folder: Path):
    """The trace CSV the CLI's simulate writes, read back (PressureData), and the virtual
    engine's summary (its JSON dict: ``trapped_mass_mg``, ``temperature_ivc_K``, ...)."""
    trace, summary = simulate(spec, speed, imep=imep_bar * 1e5)  # as `enclosed-mass simulate` runs it
    path = folder / f"sim-{speed:g}-{imep_bar:g}.csv"
    trace.to_csv(path)  # the CLI's writer: the file's digits as a user gets them
    return read_pressure(path), summary.to_json_dict()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=40, help="noisy cycles per point")
    ap.add_argument("--methods", default="mle,ekf,ukf,hgo,ideal-gas-ivc")
    ap.add_argument("--seed", type=int, default=19)
    ap.add_argument("--noise-floor", type=float, default=None, help="the estimators' noise floor [bar] (default theirs)")
    args = ap.parse_args(argv)
    spec = load_engine("paper-si-1.2")
    rng = np.random.default_rng(args.seed)
    methods = args.methods.split(",")
    t0 = time.perf_counter()
    rows, every_ok, clean_ok, cover_ok = [], True, True, True
    with tempfile.TemporaryDirectory() as tmp:
        for speed, imep in POINTS:
            data, summary = trace_point(spec, speed, imep, Path(tmp))
            truth = summary["trapped_mass_mg"] * 1e-6
            noisy = data.pressure[0] + NOISE * rng.standard_normal((args.cycles, data.theta.size))
            for m in methods:
                kw = {} if args.noise_floor is None or m == "hgo" else {"noise_floor": args.noise_floor * 1e5}
                clean = estimate((data.theta, data.pressure), spec, speed, method=m, **kw)[0]
                res = estimate((data.theta, noisy), spec, speed, method=m, **kw)
                ok = res.ok
                z = (res.masses[ok] - truth) / res.standard_errors[ok]
                err_clean = 100 * (clean.mass / truth - 1)
                cover = float(np.mean(np.abs(z) < 1.96)) if z.size else math.nan
                rows.append((speed, imep, m, clean.status, err_clean, 100 * np.nanmean(res.masses / truth - 1),
                             float(np.sqrt(np.mean(z**2))) if z.size else math.nan, cover, int(ok.sum()), ok.size,
                             clean.message[:60]))
                every_ok &= bool(clean.ok and ok.all())
                if m == "mle":
                    clean_ok &= bool(clean.ok and abs(err_clean) <= 0.5)
                    cover_ok &= bool(cover >= 0.9)
    print("| rpm | IMEP bar | method | noise-free status | noise-free error % | noisy mean error % | RMS z | "
          "95 % coverage | ok/cycles | noise-free message |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]:g} | {r[1]:g} | {r[2]} | {r[3]} | {r[4]:+.2f} | {r[5]:+.2f} | {r[6]:.2f} | {100 * r[7]:.0f} | "
              f"{r[8]}/{r[9]} | {r[10]} |")
    print(f"\nok on every cycle, every method: {'PASS' if every_ok else 'FAIL'}")
    print(f"default (mle) noise-free within 0.5 %: {'PASS' if clean_ok else 'FAIL'}")
    print(f"default (mle) with 0.05 bar noise inside the 95 % interval on >= 90 %: {'PASS' if cover_ok else 'FAIL'}")
    print(f"wall time {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
