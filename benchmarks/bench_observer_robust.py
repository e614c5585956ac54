"""The paper's observer on noisy and real data: the robust configuration against the paper's.

Prints, per data set and configuration: status counts, bias, per-cycle RMS error, median
standard error (total and its noise part), 95 % coverage, confident wrong numbers (status ok,
|error| > 10 % and > 3 standard errors: the target is zero), the settling (burn-in) and the
gain. Data sets:

1. the observer's own model (the reduced model, eq. 10) with white noise 0.01-0.1 bar, with the
   engine description declared exact (noise part of the error bar only) and with the built-in
   ``[uncertainty]`` defaults;
2. the virtual engine (:func:`enclosed_mass.models.virtual_engine.solve_operating_point`: Woschni, valve flows,
   residual gas) with white noise 0.01-0.1 bar;
3. the independent mismatch bench (:func:`enclosed_mass.studies.mismatch.run_condition`, plants
   that share no code with the estimators), quick conditions and a few full ones;
4. the measured Yanmar L100V files (motored and fired; the fired file's reference is 404 mg
   trapped, air + DME + residual, see ``studies/yanmar_fired.py``), skipped when absent; also
   with the engine file's pegging uncertainty set to the file's measured per-cycle level
   scatter at intake BDC;
5. (``--only reading``) the observer's own reading (its averaged IVC temperature and standard
   error) on the independent plant at 1 Pa of noise;
6. (``--only mismatch``) every condition of the mismatch bench (``studies.mismatch``), the
   observer and ``ideal-gas-ivc`` on the same traces and priors: ok count, RMS, coverage,
   confident wrong numbers, the observer's weight and information share, pooled totals.

Run: ``python benchmarks/bench_observer_robust.py [--quick] [--cycles N] [--json OUT.json]
[--only matched,virtual,bench,yanmar,reading,mismatch] [--conditions NAME,...]``; the whole
mismatch bench at 40 cycles: ``--only mismatch --cycles 40`` (about 20 min of CPU).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time

import numpy as np

from enclosed_mass.models.virtual_engine import solve_operating_point
from enclosed_mass.models.description import Uncertainty, load_engine
from enclosed_mass.estimators import estimate
from enclosed_mass.models.reduced_model import simulate_reduced
from enclosed_mass.studies.metrics import error_figures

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
        f = error_figures(m, se, truth)
        out["bias_pct"] = f.bias * 100
        out["rms_pct"] = f.rms * 100
        out["coverage"] = f.coverage
        if np.isfinite(sn).any():
            out["noise_coverage"] = float(np.mean(np.abs(f.errors) <= 1.96 * np.array(sn) / truth))
        out["confident_wrong"] = f.confident_wrong
        out["wrong_without_se"] = f.wrong_without_se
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
    from enclosed_mass.calibrate.wall_loss import calibrate_reduced_wall_loss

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
    from enclosed_mass.studies.accuracy import StudyEstimator

    methods = (StudyEstimator("hgo-paper", "hgo", "compression", {"configuration": "paper"}, "state", prior=False),
               StudyEstimator("hgo-robust", "hgo", "compression", {"configuration": "robust"}, "state", prior=False))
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


def mismatch_full(n, out, with_ideal_gas=True, names=None):
    """Every mismatch-bench condition (``studies.mismatch.conditions()``) with the observer only
    (and ``ideal-gas-ivc``, the prior-only estimate it falls back to, on the same traces):
    status counts, bias, RMS, median SE, 95 % coverage, CWN, and the observer's median weight
    and information share. Calls the bench's own ``condition_traces``, ``run_cycles`` and
    ``metrics`` (the same traces, priors and figures as ``run_condition``)."""
    from enclosed_mass.studies import mismatch as mm
    from enclosed_mass.studies.harness import PRIOR_TEMPERATURE_STD, run_cycles

    methods = [("hgo-robust", "hgo")] + ([("ideal-gas-ivc", "ideal-gas-ivc")] if with_ideal_gas else [])
    print(f"\n== mismatch bench, every condition, {n} cycles per condition (seed {mm.SEED})")
    totals = {k: {"n": 0, "n_ok": 0, "cwn": 0, "covered": 0, "n_se": 0, "err2": [], "cpu": 0.0} for k, _ in methods}
    for cond in mm.conditions():
        if names and not any(x in cond.name for x in names):
            continue
        tr = mm.condition_traces(cond, n, mm.SEED)
        for key, method in methods:
            t0 = time.process_time()
            cycles, _ = run_cycles(method, "compression", tr["theta"], tr["pressure"][:n], tr["priors"][:n], tr["spec"],
                                   cond.speed_rpm, prior_temperature_std=PRIOR_TEMPERATURE_STD)
            cpu = time.process_time() - t0
            r = mm.metrics(tr["truth"], cycles)
            ok = [c for c, _ in cycles if c is not None and c.ok]
            share = np.array([c.diagnostics.get("data_information_share", math.nan) for c in ok], dtype=float)
            weight = [c.diagnostics.get("observer_weight", math.nan) for c in ok] if method == "hgo" else []
            f = {"n": r["n"], "n_ok": r["n_ok"], "status": r["status"], "bias_pct": r["bias"] * 100,
                 "rms_pct": r["rms"] * 100, "median_se_pct": r["median_se"] * 100, "coverage": r["coverage"],
                 "confident_wrong": r["confident_wrong"], "wrong_without_se": r["wrong_without_se"],
                 "without_reason": r["without_reason"], "exceptions": r["exceptions"], "cpu_s": cpu,
                 "median_information_share": float(np.nanmedian(share)) if np.isfinite(share).any() else math.nan,
                 "median_observer_weight": float(np.nanmedian(weight)) if weight else math.nan,
                 "max_observer_weight": float(np.nanmax(weight)) if weight else math.nan}
            t = totals[key]
            t["n"] += r["n"]
            t["n_ok"] += r["n_ok"]
            t["cwn"] += r["confident_wrong"]
            t["err2"] += [e**2 for e in r["errors"]]
            t["covered"] += sum(abs(e) <= 1.96 * s for e, s in zip(r["errors"], r["standard_errors"]) if s == s)
            t["n_se"] += sum(1 for s in r["standard_errors"] if s == s)
            t["cpu"] += cpu
            name = f"mismatch {cond.name}, {key}"
            print(f"{name:70s} ok {f['n_ok']:3d}/{f['n']:<3d} bias {f['bias_pct']:+6.2f} rms {f['rms_pct']:6.2f} "
                  f"SE {f['median_se_pct']:6.2f} cov {f['coverage']:4.2f} CWN {f['confident_wrong']} "
                  f"share {f['median_information_share']:.3f} w {f['median_observer_weight']:.4f} "
                  f"(max {f['max_observer_weight']:.3f}) {f['status']} cpu {cpu:.1f} s"
                  + (f" EXC {f['exceptions']}" if f["exceptions"] else ""))
            out[name] = f
    for key, t in totals.items():
        if not t["n"]:
            continue
        rms = math.sqrt(np.mean(t["err2"])) * 100 if t["err2"] else math.nan
        cov = t["covered"] / t["n_se"] if t["n_se"] else math.nan
        print(f"TOTAL {key}: ok {t['n_ok']}/{t['n']}, pooled RMS {rms:.2f} %, pooled coverage {cov:.3f}, "
              f"CWN {t['cwn']}, cpu {t['cpu']:.0f} s")
        out[f"mismatch total, {key}"] = {"n": t["n"], "n_ok": t["n_ok"], "rms_pct": rms, "coverage": cov,
                                         "confident_wrong": t["cwn"], "cpu_s": t["cpu"]}


def observer_reading(out, names=("nominal, gas matched", "gamma +2 %", "CR file -0.5 (plant 10.3)")):
    """What the observer itself reads on the independent plant, nearly noise-free (1 Pa): its
    averaged IVC temperature after the burn-in and its standard error, against the plant's IVC
    temperature, with the engine file's ``[uncertainty]`` and with the description declared
    exact (noise only). Shows whether a refusal of the reading is the observer's state or the
    noise."""
    from enclosed_mass.studies import mismatch as mm

    print("\n== the observer's own reading on the independent plant, 1 Pa noise (2 cycles)")
    for cond in mm.conditions():
        if cond.name not in names:
            continue
        cond = dataclasses.replace(cond, sigma=1.0)
        tr = mm.condition_traces(cond, 2, mm.SEED)
        for label, sp in (("[uncertainty] defaults", tr["spec"]),
                          ("description exact", tr["spec"].replace(uncertainty=NO_UNCERTAINTY))):
            res = estimate((tr["theta"], tr["pressure"]), sp, cond.speed_rpm, method="hgo",
                           prior_temperature=float(tr["temperature_ivc"]))
            for c in res:
                d = c.diagnostics
                name = f"reading {cond.name}, {label}"
                print(f"{name:70s} plant T_IVC {tr['temperature_ivc']:.0f} K: observer reads "
                      f"{d.get('observer_reading_temperature', math.nan):.0f} +- "
                      f"{d.get('observer_reading_temperature_std', math.nan):.0f} K (drift {d.get('drift', math.nan):+.2f}, "
                      f"{d.get('observer_status', c.status)[:60]}), weight {d.get('observer_weight', math.nan):.4f}, "
                      f"status {c.status}, mass/true {c.mass / tr['truth']:.3f}")
                out.setdefault(name, []).append({k: d.get(k) for k in ("observer_reading_temperature",
                                                                       "observer_reading_temperature_std",
                                                                       "observer_weight",
                                                                       "drift")})


def yanmar(out, cycles=None):
    try:
        from enclosed_mass.studies.yanmar_fired import load_files, reference_mass
        from enclosed_mass.studies.realdata import FILES, PEG_WINDOW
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
    from enclosed_mass.calibrate.wall_loss import calibrate_reduced_wall_loss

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
        # the file's per-cycle level scatter at intake BDC (valve open: the manifold pressure every
        # cycle), measured here, as the engine file's pegging uncertainty of a second variant
        bdc = (d.theta >= PEG_WINDOW[0] - 1e-9) & (d.theta <= PEG_WINDOW[1] + 1e-9)
        level_std = float(np.std(d.pressure[:, bdc].mean(axis=1), ddof=1))
        print(f"({key}: per-cycle level scatter at intake BDC {level_std / BAR:.3f} bar; declared pegging "
              f"uncertainty {spec.uncertainty.pegging / BAR:.3f} bar)")
        wide = spec.replace(uncertainty=dataclasses.replace(spec.uncertainty, pegging=level_std))
        for vname, sp, shift in variants + ((f"as stated, pegging uncertainty {level_std / BAR:.2f} bar (measured "
                                             "BDC level scatter)", wide, 0.0),):
            th, p = (shift_phase(d.theta, d.pressure, math.radians(shift)) if shift else (d.theta, d.pressure))
            for conf in (("paper", "robust") if "pegging uncertainty" not in vname else ("robust",)):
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
    ap.add_argument("--only", default=None, help="comma list of: matched,virtual,bench,yanmar,reading,mismatch (reading: the "
                    "observer's own reading on the independent plant; mismatch: every bench condition, hgo and "
                    "ideal-gas-ivc; these two not in the default set)")
    ap.add_argument("--conditions", default=None, help="mismatch: comma list of name fragments of the conditions")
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
    if "reading" in parts:
        observer_reading(out)
    if "mismatch" in parts:
        mismatch_full(a.cycles or 10, out, names=a.conditions.split(",") if a.conditions else None)
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=1, default=float)


if __name__ == "__main__":
    main()
