"""Calibration to bench reference masses (issue 12): the figures of the report.

    python benchmarks/reference_calibration.py --out out/reference [--data ../shared/data/yanmar-l100v] [--quick]

1. The virtual engine as the plant (compression ratio +0.5, cv +2 %, wall temperature rising over
   the map; shares code with the estimators), six steady points: before / after / left-out error
   per point and the per-cycle coverage of the calibrated standard error, for ideal-gas-ivc (per
   cycle) and mle (mean cycle; with --quick skipped).
2. The Yanmar fired file with its stated air flow (one point): what the calibration has to change,
   one quantity at a time, with and without its prior.
Markdown reports and PNGs go to --out.
"""

import argparse
import math
import time
from pathlib import Path

import numpy as np

from enclosed_mass.engine_file import load_engine
from enclosed_mass.reference import ReferencePoint, mass_per_cycle
from enclosed_mass.reference_calibration import calibrate_to_reference
from enclosed_mass.studies.reference_report import virtual_engine_points, write_reference_report


def _plant_case(label, spec, out, method, wall_varies, **kw):
    points, data, truth = virtual_engine_points(spec, wall_varies=wall_varies)
    t = time.time()
    cal = calibrate_to_reference(points, spec, data=data, method=method, **kw)
    dt = time.time() - t
    print(f"\n## {label}: {method} {kw or ''} ({dt:.1f} s, {cal.extra['evaluations']} estimator calls)")
    print("| point | T_IVC plant [K] | T_IVC calibrated [K] | before | after | left out | left-out SE | "
          "per-cycle coverage |")
    print("|---|---|---|---|---|---|---|---|")
    z_all = []
    for i, p in enumerate(cal.points):
        m, se, ok = cal.left_out_cycles(i)
        z = (m[ok] - truth[i][0]) / se[ok]
        z_all.extend(z)
        print(f"| {p.speed_rpm:g} rpm {p.load_pressure * 1e-5:.2f} bar | {truth[i][1]:.1f} | {p.temperature_ivc:.1f} | "
              f"{100 * p.error_before:+.2f} % | {100 * p.error_after:+.2f} % | {100 * p.error_left_out:+.2f} % | "
              f"{100 * p.left_out_std / p.reference_trapped:.2f} % | {np.mean(np.abs(z) < 1.96):.2f} ({z.size}) |")
    z_all = np.array(z_all)
    e_b = np.array([p.error_before for p in cal.points])
    e_l = np.array([p.error_left_out for p in cal.points])
    print(f"RMS before {100 * np.sqrt(np.mean(e_b**2)):.2f} %, left out {100 * np.sqrt(np.mean(e_l**2)):.2f} % "
          f"(max {100 * np.max(np.abs(e_l)):.2f} %); per-cycle coverage {np.mean(np.abs(z_all) < 1.96):.3f} of "
          f"{z_all.size}, RMS z {np.sqrt(np.mean(z_all**2)):.2f}")
    for n in cal.names:
        print(f"  {n}: prior {cal.prior_mean[n]:.5g} -> {cal.values[n]:.5g} +- {cal.std[n]:.3g}")
    for w in cal.warnings:
        print(f"  warning: {w}")
    write_reference_report(cal, out / f"{label.replace(' ', '-')}-{method}", title=f"{label} ({method})")


def _yanmar(data_dir, out, quick):
    spec = load_engine("yanmar-l100v")
    air = mass_per_cycle(0.005814897, 1799.9)
    point = ReferencePoint(file=Path(data_dir) / "fired-18nm-dme.txt", speed_rpm=1799.9, reference_mass=air,
                           reference_kind="fresh_air", reference_std=0.03 * air, row=1)
    print(f"\n## Yanmar fired, stated air flow 0.005814897 kg/s at 1799.9 rpm = {air * 1e6:.2f} mg air per cycle "
          "(reference std 3 % assumed)")
    print("| estimator | quantity | prior std | before | after | fitted (prior) | T_IVC [K] |")
    print("|---|---|---|---|---|---|---|")
    loose = {"temperature_ivc_offset": 1e4, "compression_ratio": 100.0, "tdc_phase": 1.0, "residual_fraction": 10.0}
    cases = [("ideal-gas-ivc", {}, "temperature_ivc_offset", True), ("mle", {}, "temperature_ivc_offset", False),
             ("mle", {}, "temperature_ivc_offset", True), ("mle", {"per_point": "mean_cycle"}, "temperature_ivc_offset",
                                                         True)]
    if not quick:
        cases += [("mle", {}, "compression_ratio", True), ("mle", {}, "tdc_phase", True),
                  ("mle", {}, "residual_fraction", True), ("mle", {}, None, False)]
    for method, kw, q, no_prior in cases:
        try:
            cal = calibrate_to_reference([point], spec, method=method, quantities=[q] if q else None,
                                         prior_std_override={q: loose[q]} if (q and no_prior) else None, **kw)
        except ValueError as exc:
            print(f"| {method} {kw or ''} | {q} | none | failed: {exc} |")
            continue
        p = cal.points[0]
        unit = {"tdc_phase": 180 / math.pi}
        fitted = "; ".join(f"{n} {cal.values[n] * unit.get(n, 1):.4g} +- {cal.std[n] * unit.get(n, 1):.3g} "
                           f"({cal.prior_mean[n] * unit.get(n, 1):.4g})" for n in cal.names)
        prior = "none" if no_prior else "default"
        print(f"| {method} {kw.get('per_point', 'cycles')} | {q or 'all'} | {prior} | {100 * p.error_before:+.2f} % | "
              f"{100 * p.error_after:+.2f} % | {fitted} | {p.temperature_ivc:.1f} |")
        if q is None:
            for w in cal.warnings:
                print(f"  warning: {w}")
            write_reference_report(cal, out / "yanmar-fired-all", title="Yanmar fired, all quantities (mle)")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="out/reference")
    ap.add_argument("--data", default=str(Path(__file__).resolve().parents[1].parent / "shared/data/yanmar-l100v"))
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    spec = load_engine("paper-si-1.2")
    _plant_case("plant wall varies", spec, out, "ideal-gas-ivc", True)
    if not a.quick:
        _plant_case("plant wall varies", spec, out, "mle", True, per_point="mean_cycle")
        _plant_case("plant wall fixed", spec, out, "mle", False, per_point="mean_cycle")
        _plant_case("plant wall fixed", spec, out, "ideal-gas-ivc", False)
    if Path(a.data).is_dir():
        _yanmar(a.data, out, a.quick)
    else:
        print(f"no Yanmar data at {a.data}: skipped")


if __name__ == "__main__":
    main()
