"""Calibration to bench reference masses (issue 12): the figures of the report.

    python benchmarks/reference_calibration.py --out out/reference [--plant cantera|virtual]
        [--cycles 40] [--methods ideal-gas-ivc mle mle-cycles] [--data ../shared/data/yanmar-l100v] [--quick]
        [--no-yanmar]

1. Six steady points of a plant that the engine file gets wrong, with the IVC temperature
   varying over the map: before / after / left-out error per point and the per-cycle coverage
   of the calibrated standard error (each point estimated through ``estimate()`` with the
   calibrated engine file of the OTHER five points, as a user runs it), for ideal-gas-ivc (the
   mean of the per-cycle estimates per point), mle (its mean cycle per point) and mle-cycles
   (the mean of 40 per-cycle estimates per point, what the command line does), per-cycle
   coverage always on the single cycles; "left out as run" is the mean of those per-cycle
   estimates against the reference; the CPU time of ``estimate()`` with the calibrated file
   against the same file without its ``[calibration]`` table (process_time, this process).
   The references carry a drawn error of their stated 0.5 % std (a bench meter's).
   ``--plant cantera`` (default): the INDEPENDENT Cantera plant of :mod:`enclosed_mass.studies.plants`
   (propane-air, Hohenberg wall heat, crevice; shares no code with the estimators), compression
   ratio 10.3 against the file's 9.8, the file's cv 2 % above the plant's, IVC temperature
   320-362 K and wall 400-492 K rising with speed and load
   (:func:`~enclosed_mass.studies.reference_report.cantera_plant_points`).
   ``--plant virtual``: the project's virtual engine (shares code with the estimators).
   The ideal-gas standard error is taken without its pegging term (``offset_std=0``): the
   plants' pressure level is exact and the calibration holds the level of the points.
   Then (cantera) the mle's mean-cycle mass of one point against each quantity, finer than the
   finite-difference step (``mle_smoothness.png``): why its Gauss-Newton did not settle.
2. The Yanmar fired file with its stated air flow (one point): what the calibration has to change,
   one quantity at a time, with and without its prior (pegging in bar, TDC phase in deg).
Markdown reports and PNGs go to --out.
"""

import argparse
import math
import time
from pathlib import Path

import numpy as np

from enclosed_mass.models.description import load_engine
from enclosed_mass.calibrate.bench_reference import ReferencePoint, mass_per_cycle
from enclosed_mass.calibrate.reference import calibrate_to_reference
from enclosed_mass.studies.reference_report import (cantera_plant_points, plot_mass_smoothness,
                                                    virtual_engine_points, write_reference_report)


_ALL = ["temperature_ivc_offset", "temperature_ivc_per_rpm", "temperature_ivc_per_pa", "compression_ratio",
        "tdc_phase", "cv_scale"]


def _points(plant, cycles, **kw):
    if plant == "cantera":
        return cantera_plant_points(cycles=cycles)
    spec = load_engine("paper-si-1.2")
    return (*virtual_engine_points(spec, cycles=cycles, **kw), spec)


def _plant_case(label, plant_points, out, method, **kw):
    points, data, truth, spec = plant_points
    t = time.time()
    cal = calibrate_to_reference(points, spec, data=data, method=method, **kw)
    dt = time.time() - t
    print(f"\n## {label}: {method} {kw or ''} ({dt:.1f} s, {cal.extra['evaluations']} estimator calls)")
    print("| point | T_IVC plant [K] | T_IVC calibrated [K] | before | after | left out | left-out SE | "
          "per-cycle coverage (cycles) | per-cycle median SE |")
    print("|---|---|---|---|---|---|---|---|---|")
    z_all, as_run = [], []
    extra = {"offset_std": 0.0} if method == "ideal-gas-ivc" else {}
    for i, p in enumerate(cal.points):
        res = cal.left_out_cycles(i, pressure=data[i][1], **extra)
        ok = res.ok
        as_run.append(float(np.mean(res.masses[ok])) / p.reference_left_out - 1.0)
        z = (res.masses[ok] - truth[i][0]) / res.standard_errors[ok]
        z_all.extend(z)
        print(f"| {p.speed_rpm:g} rpm {p.load_pressure * 1e-5:.2f} bar | {truth[i][1]:.1f} | {p.temperature_ivc:.1f} | "
              f"{100 * p.error_before:+.2f} % | {100 * p.error_after:+.2f} % | {100 * p.error_left_out:+.2f} % | "
              f"{100 * p.left_out_std / p.reference_trapped:.2f} % | {np.mean(np.abs(z) < 1.96):.2f} ({z.size}/{ok.size}) "
              f"| {100 * np.median(res.standard_errors[ok]) / truth[i][0]:.2f} % |")
    z_all = np.array(z_all)
    print("left out as run (the mean of the per-cycle estimates of the point with the other five points' file, "
          "against its reference): " + ", ".join(f"{100 * v:+.2f} %" for v in as_run))
    _timing(cal, data, method, extra)
    e_b = np.array([p.error_before for p in cal.points])
    e_l = np.array([p.error_left_out for p in cal.points])
    print(f"RMS before {100 * np.sqrt(np.mean(e_b**2)):.2f} %, left out {100 * np.sqrt(np.mean(e_l**2)):.2f} % "
          f"(max {100 * np.max(np.abs(e_l)):.2f} %); per-cycle coverage {np.mean(np.abs(z_all) < 1.96):.3f} of "
          f"{z_all.size}, RMS z {np.sqrt(np.mean(z_all**2)):.2f}")
    unit = {"temperature_ivc_per_rpm": (1000.0, "K per 1000 rpm"), "temperature_ivc_per_pa": (1e5, "K per bar"),
            "tdc_phase": (180 / math.pi, "deg"), "temperature_ivc_offset": (1.0, "K")}
    for n in cal.names:
        f, u = unit.get(n, (1.0, ""))
        print(f"  {n}: prior {cal.prior_mean[n] * f:.5g} +- {cal.prior_std[n] * f:.3g} -> {cal.values[n] * f:.5g} "
              f"+- {cal.std[n] * f:.3g} {u}")
    print(f"  calibrated file: [uncertainty] temperature_ivc_K = {cal.spec.uncertainty.temperature_ivc:.2f}")
    for w in cal.warnings:
        print(f"  warning: {w}")
    tag = method + ("-" + kw["per_point"] if "per_point" in kw else "") + ("-all" if "quantities" in kw else "")
    write_reference_report(cal, out / f"{label.replace(' ', '-')}-{tag}", title=f"{label} ({method} {kw or ''})")


def _timing(cal, data, method, extra, repeats=3):
    """CPU time of estimate() on each point's cycles with the calibrated engine file against the
    same file without its [calibration] table (process_time of this process, best of ``repeats``)."""
    from enclosed_mass.estimators import estimate

    spec = cal.spec
    plain = spec.replace(calibration=None)
    kw = {} if method == "ideal-gas-ivc" else {"window": cal.window}
    best = {}
    for label, s in (("uncalibrated", plain), ("calibrated", spec)):
        estimate(data[0], s, cal.points[0].speed_rpm, method=method, **kw, **extra)  # compile, warm caches
        times = []
        for _ in range(repeats):
            t = time.process_time()
            for i, p in enumerate(cal.points):
                res = estimate(data[i], s, p.speed_rpm, method=method, **kw, **extra)
            times.append(time.process_time() - t)
        best[label] = min(times)
        groups = res.parameters.get("calibrated_prior_groups")
    cycles = sum(np.atleast_2d(d[1]).shape[0] for d in data)
    print(f"estimate() CPU time over the {cycles} cycles of the points: uncalibrated {best['uncalibrated']:.3f} s, "
          f"calibrated {best['calibrated']:.3f} s (ratio {best['calibrated'] / best['uncalibrated']:.2f}; last point "
          f"in {groups} call(s) of the estimator)")


def _smoothness(plant_points, out, point=3):
    """The mle's mean-cycle mass of one point against each quantity of a full calibration, 0.25
    finite-difference steps apart (why its Gauss-Newton did not settle): ``mle_smoothness.png``
    and the largest jump between neighbours against the smooth trend, per quantity."""
    from enclosed_mass.calibrate.reference import _FD_STEP, _Problem, _load, _point_cycles, point_engine, prior_uncertainty
    from enclosed_mass.estimators.ideal_gas import engine_prior_temperature

    points, data, _, spec = plant_points
    cyc = [_point_cycles(d, "mean_cycle", 1) for d in data]
    loads = [_load(c[0], c[1], point_engine(spec, p)) for c, p in zip(cyc, points)]
    base = point_engine(spec, points[0])
    mu = {"temperature_ivc_offset": engine_prior_temperature(base) - base.boundary.intake_temperature,
          "temperature_ivc_per_rpm": 0.0, "temperature_ivc_per_pa": 0.0,
          "compression_ratio": spec.geometry.compression_ratio, "tdc_phase": 0.0, "cv_scale": 1.0,
          "residual_fraction": 0.05, "pegging": 0.0}
    names = ["temperature_ivc_offset", "compression_ratio", "tdc_phase", "cv_scale"]
    problem = _Problem(spec, points, cyc, loads, names, mu, prior_uncertainty(spec), "mle", "compression", {},
                       float(np.mean([p.speed_rpm for p in points])), float(np.mean(loads)), 0.005)
    edge = {"temperature_ivc_offset": (1.0, "K"), "compression_ratio": (1.0, "-"), "tdc_phase": (180 / math.pi, "deg"),
            "cv_scale": (100.0, "%")}
    scans = {}
    print(f"\n## mle mass of point {point + 1} (mean cycle) against each quantity, steps of 0.25 finite-difference "
          "step")
    for n in names:
        steps = np.arange(-8, 9) * 0.25 * _FD_STEP[n]
        m = np.array([problem.mass(point, {n: mu[n] + d}) for d in steps])
        f, unit = edge[n]
        ok = np.isfinite(m)
        trend = np.polyval(np.polyfit(steps[ok], m[ok], 2), steps[ok])
        refused = f"; no mass (estimator refuses) at {', '.join(f'{d * f:+.3g}' for d in steps[~ok])} {unit}" \
            if (~ok).any() else ""
        print(f"  {n}: mass {m[ok].min() * 1e6:.2f}..{m[ok].max() * 1e6:.2f} mg; largest departure from a quadratic "
              f"trend {np.max(np.abs(m[ok] - trend)) / np.mean(m[ok]) * 100:.3f} % (one finite-difference step "
              f"moves it {abs(np.mean(np.diff(m[ok]))) * 4 / np.mean(m[ok]) * 100:.3f} %){refused}")
        scans[n] = (steps * f, m, _FD_STEP[n] * f, unit)
    print(f"  figure: {plot_mass_smoothness(scans, out / 'mle_smoothness.png')}")


def _yanmar(data_dir, out, quick):
    spec = load_engine("yanmar-l100v")
    air = mass_per_cycle(0.005814897, 1799.9)
    point = ReferencePoint(file=Path(data_dir) / "fired-18nm-dme.txt", speed_rpm=1799.9, reference_mass=air,
                           reference_kind="fresh_air", reference_std=0.03 * air, row=1)
    print(f"\n## Yanmar fired, stated air flow 0.005814897 kg/s at 1799.9 rpm = {air * 1e6:.2f} mg air per cycle "
          "(reference std 3 % assumed)")
    print("| estimator | quantity | prior std | before | after | fitted (prior) | T_IVC [K] |")
    print("|---|---|---|---|---|---|---|")
    loose = {"temperature_ivc_offset": 1e4, "compression_ratio": 100.0, "tdc_phase": 1.0, "residual_fraction": 10.0,
             "pegging": 1e6}
    cases = [("ideal-gas-ivc", {}, "temperature_ivc_offset", True), ("ideal-gas-ivc", {}, "pegging", True),
             ("ideal-gas-ivc", {}, "pegging", False), ("mle", {}, "temperature_ivc_offset", False),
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
        unit = {"tdc_phase": 180 / math.pi, "pegging": 1e-5}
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
    ap.add_argument("--plant", choices=("cantera", "virtual"), default="cantera")
    ap.add_argument("--cycles", type=int, default=40, help="cycles per steady point (default 40)")
    ap.add_argument("--methods", nargs="+", default=["ideal-gas-ivc", "mle", "mle-cycles"],
                    help="ideal-gas-ivc, mle (calibrated on each point's mean cycle), mle-cycles (on the mean of "
                         "40 per-cycle estimates per point, as the command line), ekf, ukf (mean cycle), mle-all, "
                         "ekf-all (also the compression ratio, TDC phase and cv: over-fitted)")
    ap.add_argument("--data", default=str(Path(__file__).resolve().parents[1].parent / "shared/data/yanmar-l100v"))
    ap.add_argument("--quick", action="store_true", help="ideal-gas-ivc only, fewer Yanmar cases")
    ap.add_argument("--no-yanmar", action="store_true")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    t = time.time()
    pts = _points(a.plant, a.cycles)
    print(f"# plant {a.plant}: {len(pts[0])} steady points, {a.cycles} cycles each ({time.time() - t:.1f} s)")
    variants = {"ideal-gas-ivc": ("ideal-gas-ivc", {}), "mle": ("mle", {"per_point": "mean_cycle"}),
                "mle-cycles": ("mle", {"per_point": "cycles", "max_cycles": 40}),
                "ekf": ("ekf", {"per_point": "mean_cycle"}), "ukf": ("ukf", {"per_point": "mean_cycle"}),
                "ekf-all": ("ekf", {"per_point": "mean_cycle", "quantities": _ALL}),
                "mle-all": ("mle", {"per_point": "mean_cycle", "quantities": _ALL})}
    for name in (["ideal-gas-ivc"] if a.quick else a.methods):
        method, kw = variants[name]
        _plant_case(f"{a.plant} plant", pts, out, method, **kw)
    if not a.quick and a.plant == "cantera":
        _smoothness(pts, out)
    if a.no_yanmar:
        return
    if Path(a.data).is_dir():
        _yanmar(a.data, out, a.quick)
    else:
        print(f"no Yanmar data at {a.data}: skipped")


if __name__ == "__main__":
    main()
