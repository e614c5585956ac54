"""The paper's observer on noisy and real data: the robust configuration against the paper's.

Prints, per data set and configuration: status counts, bias, per-cycle RMS error, median
standard error (total and its noise part), 95 % coverage, confident wrong numbers (status ok,
|error| > 10 % and > 3 standard errors: the target is zero), the settling (burn-in) and the
gain. Data sets:

1. the observer's own model (the reduced model, eq. 10) with white noise 0.01-0.1 bar, with the
   engine description declared exact (noise part of the error bar only) and with the built-in
   ``[uncertainty]`` defaults;
2. the virtual engine (:func:`enclosed_mass.engine.solve_operating_point`: Woschni, valve flows,
   residual gas) with white noise 0.01-0.1 bar;
3. the independent mismatch bench (:func:`enclosed_mass.studies.mismatch.run_condition`, plants
   that share no code with the estimators), quick conditions and a few full ones;
4. the measured Yanmar L100V files (motored and fired; the fired file's reference is 404 mg
   trapped, air + DME + residual, see ``studies/yanmar_fired.py``), skipped when absent.

Run: ``python benchmarks/bench_observer_robust.py [--quick] [--cycles N] [--json OUT.json]``.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

from enclosed_mass.engine import solve_operating_point
from enclosed_mass.engine_file import Uncertainty, load_engine
from enclosed_mass.estimators import estimate
from enclosed_mass.reduced_model import simulate_reduced

WRONG, WRONG_SIGMAS = 0.10, 3.0
BAR = 1e5


def figures(truth, cycles):
    """Bench figures of one configuration on one data set (truth [kg] or None)."""
    status = {}
    for c in cycles:
        status[c.status] = status.get(c.status, 0) + 1
    ok = [c for c in cycles if c.ok]
    out = {"n": len(cycles), "status": status, "n_ok": len(ok)}
    if not ok:
        return out
    m = np.array([c.mass for c in ok])
    se = np.array([c.standard_error for c in ok])
    out["mass_mg"] = float(np.median(m) * 1e6)
    out["cycle_spread_pct"] = float(np.std(m) / np.mean(m) * 100)
    out["median_se_pct"] = float(np.nanmedian(se / m) * 100) if np.isfinite(se).any() else math.nan
    sn = [c.diagnostics.get("noise_standard_error", math.nan) for c in ok]
    out["median_noise_se_pct"] = float(np.nanmedian(np.array(sn) / m) * 100) if np.isfinite(sn).any() else math.nan
    settle = [c.diagnostics.get("settling_time", math.nan) for c in ok]
    out["settling_ms"] = float(np.nanmedian(settle) * 1e3) if np.isfinite(settle).any() else math.nan
    out["lambda"] = float(np.median([c.diagnostics.get("lam", math.nan) for c in ok]))
    if truth is not None:
        e = m / truth - 1
        fin = np.isfinite(se)
        out["bias_pct"] = float(np.mean(e) * 100)
        out["rms_pct"] = float(np.sqrt(np.mean(e**2)) * 100)
        out["coverage"] = float(np.mean(np.abs(e[fin]) <= 1.96 * se[fin] / truth)) if fin.any() else math.nan
        if np.isfinite(sn).any():
            s_n = np.array(sn)
            out["noise_coverage"] = float(np.mean(np.abs(e) <= 1.96 * s_n / truth))
        wrong = (np.abs(e) > WRONG) & (np.abs(e) > WRONG_SIGMAS * np.where(fin, se / truth, 0.0))
        out["confident_wrong"] = int(np.sum(wrong & fin))
        out["wrong_without_se"] = int(np.sum(wrong & ~fin))
    return out


def line(name, f):
    def g(k, fmt):
        v = f.get(k)
        return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)
    return (f"{name:58s} ok {f['n_ok']:3d}/{f['n']:<3d} bias {g('bias_pct', '+7.2f')} rms {g('rms_pct', '6.2f')} "
            f"SE {g('median_se_pct', '7.2f')} (noise {g('median_noise_se_pct', '5.2f')}) "
            f"cov {g('coverage', '4.2f')} (noise {g('noise_coverage', '4.2f')}) wrong {f.get('confident_wrong', '-')}"
            f" | mass {g('mass_mg', '7.1f')} mg settle {g('settling_ms', '5.2f')} ms lam {g('lambda', '7.0f')} "
            f"{f['status']}")


def run(theta, p, spec, speed, truth, **opts):
    t0 = time.perf_counter()
    res = estimate((theta, p), spec, speed, method="hgo", **opts)
    f = figures(truth, list(res))
    f["seconds"] = time.perf_counter() - t0
    return f


NO_UNCERTAINTY = Uncertainty(compression_ratio=0.0, tdc_phase=0.0, cv_level=0.0, heat_transfer_scale=0.0,
                             wall_temperature=0.0, pegging=0.0)


def matched(n, rng, out, speed=2000.0, t_ivc=340.0):
    spec = load_engine("paper-si-1.2")
    g, ht, gas = spec.geometry, spec.heat_transfer, spec.gas
    ivc, evo = spec.valves.intake.closes, spec.valves.exhaust.opens
    th = np.radians(-180.0 + 0.1 * np.arange(3601))
    closed = (th >= ivc - 1e-12) & (th <= evo + 1e-12)
    sol = simulate_reduced(th[closed], 1.0e5, t_ivc, g, speed, gas.r, gas.cv, ht.k1, ht.k0, ht.wall_temperature)
    p = np.full(th.size, 1.0e5)
    p[closed] = sol.pressure
    truth = sol.mass[0]
    print(f"\n== the observer's own model (reduced, eq. 10), {speed:g} rpm, T_IVC {t_ivc:g} K, "
          f"{truth * 1e6:.1f} mg, {n} cycles")
    for sigma in (0.01, 0.05, 0.1):
        y = p + sigma * BAR * rng.standard_normal((n, th.size))
        for label, sp, conf in (("paper", spec, "paper"), ("robust, description exact", spec.replace(
                uncertainty=NO_UNCERTAINTY), "robust"), ("robust, [uncertainty] defaults", spec, "robust")):
            f = run(th, y, sp, speed, truth, configuration=conf)
            name = f"matched sigma {sigma:g} bar, {label}"
            print(line(name, f))
            out[name] = f


def virtual(n, rng, out, points=((2000.0, 10.0), (3000.0, 6.0))):
    from enclosed_mass.calibration import calibrate_reduced_wall_loss

    spec = load_engine("paper-si-1.2")
    # the engine file's k1, k0 fitted over the compression phase (`enclosed-mass calibrate --phase
    # compression`): the built-in ones are the paper's closed-phase fit, dominated by combustion
    t0 = time.perf_counter()
    cal = calibrate_reduced_wall_loss(spec, speeds=(2000.0, 3000.0), loads=(6e5, 10e5), phase="compression",
                                      progress=False)
    spec_c = cal.spec
    print(f"\n(compression-phase k1, k0: {cal.k1:.4g}, {cal.k0:.4g} m/K, built-in {spec.heat_transfer.k1:.4g}, "
          f"{spec.heat_transfer.k0:.4g}; {time.perf_counter() - t0:.0f} s)")
    for speed, imep in points:
        trace, summ = solve_operating_point(spec, speed, imep * BAR)
        truth = summ.trapped_mass
        print(f"\n== virtual engine (Woschni, valve flows, residual), {speed:g} rpm, IMEP {imep:g} bar, "
              f"trapped {truth * 1e6:.1f} mg, {n} cycles")
        for sigma in (0.01, 0.05, 0.1):
            y = trace.pressure[None, :] + sigma * BAR * rng.standard_normal((n, trace.theta.size))
            for conf, sp, label in (("paper", spec, "paper"), ("robust", spec, "robust, built-in k1 k0"),
                                    ("robust", spec_c, "robust, compression-phase k1 k0")):
                f = run(trace.theta, y, sp, speed, truth, configuration=conf)
                name = f"virtual {speed:g} rpm {imep:g} bar sigma {sigma:g} bar, {label}"
                print(line(name, f))
                out[name] = f


def bench(n, quick, out):
    from enclosed_mass.studies import mismatch as mm

    methods = (mm.BenchMethod("hgo-paper", "hgo", "compression", {"configuration": "paper"}, "state", prior=False),
               mm.BenchMethod("hgo-robust", "hgo", "compression", {"configuration": "robust"}, "state", prior=False))
    conds = mm.conditions(quick=True)
    if not quick:
        names = {"gamma +2 %", "wall +50 K (plant)", "pegging +0.1 bar", "heat law Annand (plant)", "blow-by 0.2 mm2",
                 "all at once", "map 1500 rpm 3 bar"}
        conds += [c for c in mm.conditions(quick=False) if c.name in names]
    print(f"\n== independent mismatch bench (studies.mismatch.run_condition), {n} cycles per condition")
    for cond in conds:
        t0 = time.perf_counter()
        rec = mm.run_condition(cond, n, mm.SEED, methods=methods)
        for key, r in rec["methods"].items():
            f = {"n": r["n"], "n_ok": r["n_ok"], "status": r["status"], "bias_pct": r["bias"] * 100,
                 "rms_pct": r["rms"] * 100, "median_se_pct": r["median_se"] * 100, "coverage": r["coverage"],
                 "confident_wrong": r["confident_wrong"], "wrong_without_se": r["wrong_without_se"],
                 "mass_mg": rec["truth_mg"], "seconds": r["seconds"], "exceptions": r["exceptions"]}
            name = f"bench {cond.name}, {key}"
            print(line(name, f) + (f" EXC {r['exceptions']}" if r["exceptions"] else ""))
            out[name] = f
        print(f"   ({time.perf_counter() - t0:.1f} s, truth {rec['truth_mg']:.1f} mg)")


def yanmar(out, cycles=None):
    try:
        from enclosed_mass.studies.yanmar_fired import load_files, reference_mass
        from enclosed_mass.studies.realdata import FILES
        data = load_files(cycles=cycles)
    except FileNotFoundError as exc:
        print(f"\n== Yanmar: skipped ({exc})")
        return
    from enclosed_mass.preprocessing import shift_phase
    from enclosed_mass.studies.validation import spec_with

    spec = load_engine("yanmar-l100v")
    ref = 404e-6  # [kg] trapped: air 387.7 mg + DME 4.3 mg + residual 11.5 mg (notes/yanmar-fired.md)
    print(f"\n== Yanmar L100V (fired reference {ref * 1e6:.0f} mg trapped; air only "
          f"{reference_mass()['air_mg']:.1f} mg)")
    from enclosed_mass.calibration import calibrate_reduced_wall_loss

    corrected = spec_with(spec, compression_ratio=18.56)
    # the reduced wall-loss constants of the corrected file fitted to its virtual engine over the
    # compression phase (what `enclosed-mass calibrate --phase compression` writes)
    cal = calibrate_reduced_wall_loss(corrected, speeds=(1800.0,), loads=(2e5, 5e5), phase="compression",
                                      progress=False)
    print(f"(compression-phase k1, k0 of the corrected file: {cal.k1:.4g}, {cal.k0:.4g} m/K; the file's "
          f"{spec.heat_transfer.k1:.4g}, {spec.heat_transfer.k0:.4g})")
    variants = (("as stated", spec, 0.0), ("CR 18.56 + TDC +2.49 deg (motored calibration)", corrected, 2.49),
                ("CR 18.56 + TDC +2.49 deg + compression-phase k1 k0", cal.spec, 2.49))
    for key, d in data.items():
        speed = FILES[key][1]
        for vname, sp, shift in variants:
            th, p = (shift_phase(d.theta, d.pressure, math.radians(shift)) if shift else (d.theta, d.pressure))
            for conf in ("paper", "robust"):
                try:
                    f = run(th, p, sp, speed, ref if key == "fired" else None, configuration=conf)
                except ValueError as exc:
                    print(f"yanmar {key}, {vname}, {conf}: error {exc}")
                    continue
                name = f"yanmar {key}, {vname}, {conf}"
                print(line(name, f))
                out[name] = f


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer cycles, quick bench conditions only")
    ap.add_argument("--cycles", type=int, default=None, help="cycles per simulated data set (default 40, quick 12)")
    ap.add_argument("--json", default=None, help="write the figures to this JSON file")
    ap.add_argument("--only", default=None, help="comma list of: matched,virtual,bench,yanmar")
    a = ap.parse_args(argv)
    n = a.cycles or (12 if a.quick else 40)
    parts = set((a.only or "matched,virtual,bench,yanmar").split(","))
    rng = np.random.default_rng(20261215)
    out = {}
    t0 = time.perf_counter()
    if "matched" in parts:
        matched(n, rng, out)
    if "virtual" in parts:
        virtual(n, rng, out)
    if "bench" in parts:
        bench(max(8, n // 2), a.quick, out)
    if "yanmar" in parts:
        yanmar(out, cycles=20 if a.quick else None)
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=1, default=float)


if __name__ == "__main__":
    main()
