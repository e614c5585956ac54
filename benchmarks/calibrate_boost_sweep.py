"""calibrate-reference leave-one-out on a one-speed boost sweep (issue 19, item 5), independent plant.

The plant classes bench's large-bore boosted CI engine (``studies.plant_classes``, class
``ci-boost``: bore 130 mm, CR 18, 1200 rpm, 1.7 / 2.3 / 2.9 / 3.5 bar at IVC, mean cycles at
1 deg, files starting exactly at IVC), one mean cycle per boost point, the plant's trapped mass
as the reference (std 0.5 %), the sweep's one engine file with each point's intake pressure
stated as a bench states it. ``calibrate_to_reference`` fits the IVC-temperature map (the
speed term cannot be fitted at one speed and is dropped); each point is then estimated with
the calibration of the other three, as a user runs it. Printed per point and method: the
reference, the mass before calibration and left out, the left-out error and its predicted
standard error. Target: every left-out point within 2 %.

Evidence class: independent plant.

    python benchmarks/calibrate_boost_sweep.py [--methods mle,ideal-gas-ivc] [--item 0]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from enclosed_mass.calibrate.bench_reference import ReferencePoint
from enclosed_mass.calibrate.reference import calibrate_to_reference
from enclosed_mass.studies import plant_classes as pc


def sweep(item: int = 0):
    """(points, data, spec) of one mean cycle per boost point of the ``ci-boost`` class."""
    d = pc.build_class("ci-boost", item + 1, drawn=False)
    per_point = d.n_items // len(set(d.pressure_ivc.round(-3)))
    points, data = [], []
    for k in range(0, d.n_items, per_point):
        i = k + item
        points.append(ReferencePoint(file=Path(f"boost-{d.pressure_ivc[i] / 1e5:.1f}bar"), speed_rpm=d.speed_rpm,
                                     reference_mass=float(d.truths[i]), reference_kind="trapped",
                                     reference_std=0.005 * float(d.truths[i]),
                                     intake_pressure=float(d.plants[i].pressure_ivc)))
        data.append((d.theta, d.pressure[i:i + 1]))
    return points, data, d.specs[0]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--methods", default="mle,ideal-gas-ivc")
    ap.add_argument("--item", type=int, default=0, help="which mean cycle of each boost point")
    a = ap.parse_args(argv)
    points, data, spec = sweep(a.item)
    worst_all = 0.0
    for method in a.methods.split(","):
        t0 = time.perf_counter()
        cal = calibrate_to_reference(points, spec, data=data, method=method)
        print(f"\n## {method} ({time.perf_counter() - t0:.0f} s); fitted: {', '.join(cal.names)}")
        for w in cal.warnings:
            print(f"  note: {w}")
        print("| point | reference mg | before % | left out % | predicted SE % |")
        print("|---|---|---|---|---|")
        worst = 0.0
        for r in cal.points:
            err = r.error_left_out
            worst = max(worst, abs(err))
            print(f"| {r.file} | {r.reference_trapped * 1e6:.1f} | {100 * (r.mass_before / r.reference_before - 1):+.2f} | "
                  f"{100 * err:+.2f} | {100 * r.left_out_std / r.reference_left_out:.2f} |")
        print(f"largest left-out error {100 * worst:.2f} % ({'PASS' if worst <= 0.02 else 'FAIL'}: target 2 %)")
        worst_all = max(worst_all, worst)
    print(f"\nevery method, every left-out point within 2 %: {'PASS' if worst_all <= 0.02 else 'FAIL'}")


if __name__ == "__main__":
    main()
