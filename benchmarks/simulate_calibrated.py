"""The tool's own simulate -> estimate with a reference calibration (issue 19, first "Done when" item).

``bench_simulate_estimate.py`` runs the six operating points with the engine file as shipped:
its noise-free error is the error of the IVC-temperature prior (the fixed heat-up and residual
assumption), which the compression does not tell (``noise_free_sources.py``). A bench has a
reference at a few steady points (air-flow meter, fuel flow and lambda); this is the same
six points after ``calibrate-reference`` on OTHER points of the same engine:

1. calibration points: the virtual engine at ``CALIBRATION_POINTS`` (none of them a test
   point), each ``--cycles`` cycles with 0.05 bar white noise as the CLI's trace CSV reads them,
   its reference the engine's trapped mass with a drawn 0.5 % meter error (seeded);
2. :func:`enclosed_mass.calibrate.calibrate_to_reference` (``mle``, its default quantities:
   the IVC-temperature map);
3. the six test points estimated noise-free and with 0.05 bar noise with the calibrated engine
   description, as ``enclosed-mass estimate --engine CALIBRATED.toml`` runs it.

Printed per test point: the error [%] and standard error [%] before (shipped file) and after
(calibrated), noise-free, and with noise the mean error, RMS z and 95 % coverage. Targets:
noise-free within 0.5 %; with noise inside the 95 % interval on >= 90 %.

Evidence class: shared-code plant (the estimators' closed model is the engine's closed phase;
the calibration learns the engine's own IVC-temperature map).

    python benchmarks/simulate_calibrated.py [--cycles 12] [--test-cycles 40] [--seed 19]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from enclosed_mass.calibrate.bench_reference import ReferencePoint
from enclosed_mass.calibrate.reference import calibrate_to_reference
from enclosed_mass.estimators import estimate
from enclosed_mass.models.description import load_engine

from bench_simulate_estimate import NOISE, POINTS, trace_point  # noqa: E402 (the same six points and traces)

CALIBRATION_POINTS = [(1000.0, 5.0), (1000.0, 9.0), (1500.0, 3.0), (1500.0, 11.5), (2500.0, 4.0), (2500.0, 8.0),
                      (3500.0, 3.0), (3500.0, 8.0), (4500.0, 2.5), (4500.0, 6.0), (5500.0, 3.0), (5500.0, 5.0)]
"""(speed [rpm], net IMEP [bar]) of the reference points; none is one of the six test points."""
METER_STD = 0.005  # the reference's relative one-sigma error


def _stats(res, truth):
    ok = res.ok
    z = (res.masses[ok] - truth) / res.standard_errors[ok]
    return (100 * float(np.nanmean(res.masses / truth - 1)), float(np.sqrt(np.mean(z**2))),
            float(np.mean(np.abs(z) < 1.96)), int(ok.sum()), ok.size)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=12, help="noisy cycles per calibration point")
    ap.add_argument("--test-cycles", type=int, default=40, help="noisy cycles per test point")
    ap.add_argument("--seed", type=int, default=19)
    args = ap.parse_args(argv)
    spec = load_engine("paper-si-1.2")
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        points, data = [], []
        for row, (speed, imep) in enumerate(CALIBRATION_POINTS, start=1):
            d, s = trace_point(spec, speed, imep, Path(tmp))
            m = s["trapped_mass_mg"] * 1e-6
            points.append(ReferencePoint(file=Path(f"virtual-{speed:g}rpm-{imep:g}bar"), speed_rpm=speed,
                                         reference_mass=m * (1.0 + rng.normal(0.0, METER_STD)),
                                         reference_kind="trapped", reference_std=METER_STD * m, row=row))
            data.append((d.theta, d.pressure[0] + NOISE * rng.standard_normal((args.cycles, d.theta.size))))
        cal = calibrate_to_reference(points, spec, data=data, method="mle")
        t_cal = time.perf_counter() - t0
        print("calibrated: " + ", ".join(f"{n} {cal.values[n]:.4g} +- {cal.std[n]:.2g}" for n in cal.names))
        for w in cal.warnings:
            print(f"  warning: {w}")
        print("\n| rpm | IMEP bar | true T_IVC K | shipped: error % (SE %) | calibrated: error % (SE %) | "
              "calibrated, noisy: mean error % | RMS z | 95 % coverage | ok/cycles |")
        print("|---|---|---|---|---|---|---|---|---|")
        clean_ok, cover_ok = True, True
        for speed, imep in POINTS:
            d, s = trace_point(spec, speed, imep, Path(tmp))
            truth = s["trapped_mass_mg"] * 1e-6
            noisy = d.pressure[0] + NOISE * rng.standard_normal((args.test_cycles, d.theta.size))
            cells = []
            for sx in (spec, cal.spec):
                c = estimate((d.theta, d.pressure), sx, speed)[0]
                cells.append(f"{100 * (c.mass / truth - 1):+.2f} ({100 * c.standard_error / truth:.2f})")
            err = 100 * (c.mass / truth - 1)
            mean_err, rms_z, cover, n_ok, n = _stats(estimate((d.theta, noisy), cal.spec, speed), truth)
            clean_ok &= bool(c.ok and abs(err) <= 0.5)
            cover_ok &= bool(cover >= 0.9)
            print(f"| {speed:g} | {imep:g} | {s['temperature_ivc_K']:.1f} | {cells[0]} | {cells[1]} | {mean_err:+.2f} "
                  f"| {rms_z:.2f} | {100 * cover:.0f} | {n_ok}/{n} |")
    print(f"\ncalibrated, noise-free within 0.5 %: {'PASS' if clean_ok else 'FAIL'}")
    print(f"calibrated, with 0.05 bar noise inside the 95 % interval on >= 90 %: {'PASS' if cover_ok else 'FAIL'}")
    print(f"calibration {t_cal:.0f} s, wall time {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
