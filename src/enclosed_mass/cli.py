"""Command line: argument parsing only; the work is done by the library functions.

Edge units here: bar, deg, rpm, mg. Angles on the command line are in the indicating
convention (firing TDC at 0) unless ``--angle-convention paper`` says 0..720.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import re
import sys
from pathlib import Path

from .output_files import REPORT_MARKER

__all__ = ["main", "build_parser"]


def _angle(value_deg: float, convention: str) -> float:
    """Command-line crank angle [deg] -> internal [rad] (firing TDC at 0)."""
    return math.radians(value_deg - 360.0 if convention == "paper" else value_deg)


def _add_engine(p):
    p.add_argument("--engine", default="paper-si-1.2",
                   help="engine file (TOML) or built-in engine name (default: paper-si-1.2)")


def _methods(**flags) -> str:
    """The registry's method names (with ``flags``, those whose record fields equal them)."""
    from .estimators.registry import method_names

    return ", ".join(method_names(**flags))


def build_parser() -> argparse.ArgumentParser:
    from .estimators import DEFAULT_METHOD, METHOD_RECORDS
    from .estimators.registry import method_names

    parser = argparse.ArgumentParser(
        prog="enclosed-mass",
        description="Trapped-mass estimation from cylinder pressure, with a 0D virtual SI engine.",
    )
    sub = parser.add_subparsers(dest="command", required=True)

    s = sub.add_parser("simulate", help="simulate one operating point of the virtual engine")
    s.add_argument("--speed", type=float, required=True, help="engine speed [rpm]")
    g = s.add_mutually_exclusive_group()
    g.add_argument("--imep", type=float, help="net IMEP target [bar]; the throttle is found by root finding")
    g.add_argument("--intake-pressure", type=float, help="intake manifold pressure [bar] instead of an IMEP target")
    s.add_argument("--motored", action="store_true", help="no combustion (give --intake-pressure or use the file's)")
    s.add_argument("--ignition", type=float, help="ignition timing [deg] (default: the engine file's)")
    s.add_argument("--angle-convention", choices=("tdc0", "paper"), default="tdc0",
                   help="angles given: tdc0 = firing TDC at 0 (default), paper = 0..720 with firing TDC at 360")
    _add_engine(s)
    s.add_argument("--resolution", type=float, default=0.1, help="output grid step [deg] (default 0.1)")
    s.add_argument("--heat-transfer", choices=("woschni", "reduced"), default="woschni")
    s.add_argument("--gas", choices=("constant", "variable"), help="gas properties (default: the engine file's)")
    s.add_argument("--out", required=True, help="trace CSV to write")
    s.add_argument("--plot", help="PNG to write (p-theta, log p-log V, T, m)")
    s.add_argument("--summary", help="JSON summary to write (with --cycles: also each cycle's truth: trapped mass, "
                                     "net IMEP, burn start and duration, MFB50)")
    s.add_argument("--cycles", type=int, help="write a bench file of N fired cycles (needs --imep): cycle-to-cycle "
                                               "combustion variation, sensor noise and offset; columns cycle, "
                                               "crank_angle_deg, pressure_bar")
    s.add_argument("--noise-bar", type=float, default=0.05, help="with --cycles: white sensor noise [bar] (default 0.05)")
    s.add_argument("--cycle-variation", type=float, default=5.0,
                   help="with --cycles: burn-duration variation, relative std [%%] (default 5)")
    s.add_argument("--offset-bar", type=float, default=0.3, help="with --cycles: pegging offset [bar] (default 0.3)")
    s.add_argument("--seed", type=int, default=1, help="with --cycles: random seed (default 1)")

    c = sub.add_parser("calibrate", help="fit the reduced wall-loss constants k1, k0 against Woschni")
    _add_engine(c)
    c.add_argument("--speeds", type=float, nargs="+", help="speeds [rpm] (default 1000..5000 step 1000)")
    c.add_argument("--loads", type=float, nargs="+", help="net IMEP targets [bar] (default 2 6 10)")
    c.add_argument("--gas", choices=("constant", "variable"))
    c.add_argument("--phase", choices=("closed", "compression"), default="closed",
                   help="samples fitted: closed IVC..EVO (the paper's Fig. 2, default) or compression IVC..ignition "
                        "(better for a compression-window observer)")
    c.add_argument("--out", required=True, help="engine file (TOML) to write with the fitted k1, k0")
    c.add_argument("--plot", help="Fig. 2-like PNG (default: next to --out)")

    e = sub.add_parser("estimate", help="per-cycle enclosed mass of measured pressure files")
    e.add_argument("inputs", nargs="*",
                   help="pressure files, folders or globs: long CSV (angle, pressure[, cycle] columns by name), wide "
                        "text, indicating-system CSV, MATLAB .mat (v7.3 too), ASAM MDF4, HDF5, Parquet, TDMS, "
                        "Excel .xlsx (see docs/formats.md). One file: results of that file; "
                        "several, a folder or a glob: a resumable batch with a 'file' column (none: the files of "
                        "--conditions)")
    e.add_argument("--speed", type=float, help="engine speed [rpm] (required unless --conditions gives speed_rpm)")
    _add_engine(e)
    e.add_argument("--intake-pressure", type=float,
                   help="intake pressure of this run [bar] (default: the engine file's boundary)")
    e.add_argument("--intake-temperature", type=float,
                   help="intake temperature of this run [K] (default: the engine file's boundary)")
    e.add_argument("--tdc-offset", type=float,
                   help="the file's angle of the true firing TDC [deg]: corrected angle = file angle - offset "
                        "(default: the engine file's [indicating] tdc_offset_deg, else 0; 'enclosed-mass tdc' "
                        "measures it)")
    e.add_argument("--pegging", choices=("intake", "fit", "none"),
                   help="pressure level: intake = pegged to the intake pressure at intake BDC, fit = fitted by the "
                        f"estimator ({_methods(absolute_level=False)}), none = the file's level as absolute (default: "
                        "the engine file's [indicating] pegging, else the method's own: fit for "
                        f"{_methods(absolute_level=False)}; none for {_methods(absolute_level=True)})")
    e.add_argument("--conditions",
                   help="CONDITIONS.csv, one row per file: file, and optional speed_rpm, intake_pressure_bar, "
                        "intake_temperature_K, ignition_deg, tdc_offset_deg, angle_convention, pressure_unit (the "
                        "columns of calibrate-reference's POINTS.csv); a row's values override the flags for its file")
    e.add_argument("--method", choices=tuple(METHOD_RECORDS), default=DEFAULT_METHOD,
                   help=f"estimator (default {DEFAULT_METHOD}): " + "; ".join(
                       f"{r.name}, {r.description}" for r in METHOD_RECORDS.values()))
    e.add_argument("--window", choices=("compression", "closed"), default="compression",
                   help="compression: IVC to ignition (no combustion model); closed: IVC to EVO")
    e.add_argument("--angle-convention", choices=("tdc0", "paper"), default="tdc0",
                   help="angles of the file and of --ivc/--ignition: tdc0 = firing TDC at 0 (default), "
                        "paper = 0..720 with firing TDC at 360")
    e.add_argument("--ivc", type=float, help="inlet valve closing [deg] (default: the engine file's)")
    e.add_argument("--ignition", type=float, help="ignition / end of the compression window [deg]")
    e.add_argument("--pressure-unit", choices=("Pa", "mbar", "kPa", "bar", "MPa", "psi"),
                   help="pressure unit of the file (default: what the file states, else bar)")
    from .file_formats import FORMATS

    e.add_argument("--format", choices=FORMATS, metavar="FORMAT",
                   help=f"file format, one of {', '.join(FORMATS)} (default: detected from the content)")
    e.add_argument("--columns", metavar="angle=NAME,pressure=NAME[,cycle=NAME]",
                   help="the columns of a table (every tabular format) when their names do not tell")
    e.add_argument("--sigma", type=float, help="pressure noise [bar] (default: estimated per cycle)")
    e.add_argument("--lambda", dest="lam", type=float,
                   help=f"observer gain lambda [1/s] (method {', '.join(_taking('lam'))})")
    e.add_argument("--temperature-ivc", type=float,
                   help="prior (or, for hgo, initial) IVC temperature [K] (default: from the engine file's intake "
                        "temperature with heat-up and residual correction)")
    e.add_argument("--temperature-std", type=float, default=None,
                   help="uncertainty of that temperature [K] (default 15, or the calibrated value of an engine file "
                        "from calibrate-reference); sets the prior of "
                        f"{', '.join(n for n in method_names() if _applies('prior_temperature_std', n))}")
    e.add_argument("--channel", help="pressure channel or variable name (wildcards for MDF4; SHEET:COLUMN for Excel, "
                                     "GROUP:CHANNEL for TDMS)")
    e.add_argument("--angle-offset", type=float,
                   help="added to the file's crank angles [deg] before --angle-convention is checked, every format "
                        "(e.g. -720 for 0..720 deg with firing TDC at 0); MDF4 time master: crank angle at t = 0")
    e.add_argument("--resolution", type=float, help="MDF4: resample to this crank-angle step [deg]")
    e.add_argument("--workers", type=int, default=1, help="batch: parallel processes (default 1)")
    e.add_argument("--scheduler", help="batch: dask://HOST:PORT runs the per-file tasks on a Dask cluster")
    e.add_argument("--resume", action=argparse.BooleanOptionalAction, default=True,
                   help="batch: skip files already complete in --out (default on)")
    e.add_argument("--chunk-cycles", type=int, default=10000, help="batch: cycles per estimator call")
    e.add_argument("--no-progress", action="store_true", help="batch: no progress bar")
    e.add_argument("--out", required=True, help="result CSV: one row per cycle")
    e.add_argument("--per-file", metavar="FILE",
                   help="summary CSV, one row per input file: file, speed_rpm (batch), cycles, ok, mean_mass_mg, "
                        "mean_standard_error_mg (of that mean), cov_pct and cov_standard_error_pct (cycle-to-cycle "
                        "CoV of trapped mass, the estimates' own noise removed), prior_only")
    e.add_argument("--plot", help="PNG of the per-cycle masses with their error bars (one input file)")
    e.add_argument("--report", help="folder for report.md, report.html and figures (one input file)")

    r = sub.add_parser("reproduce", help="reproduce the paper's Cases 1 and 2 with the high-gain observer")
    r.add_argument("--out", required=True, help="folder for figures (Figs. 1, 3-8), summary.json, summary.md")
    r.add_argument("--resolution", type=float, default=0.1, help="crank-angle step [deg] (default 0.1)")
    r.add_argument("--lambda", dest="lam", type=float, help="observer gain lambda [1/s] (default: 60 x omega)")
    r.add_argument("--engine", default="paper-si-1.2",
                   help="engine file (TOML) or built-in name (default: paper-si-1.2), e.g. the file written by "
                        "'calibrate --phase compression'")

    b = sub.add_parser("benchmark", help="the accuracy study: estimators vs the Cramer-Rao bound, and real data")
    b.add_argument("--quick", action="store_true", help="a few conditions and cycles (under a minute)")
    b.add_argument("--out", required=True, help="folder for report.md, results.json and the figures")
    b.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    b.add_argument("--data", help="measured data folder (default: ../shared/data/yanmar-l100v when present)")

    cr = sub.add_parser("calibrate-reference",
                        help="calibrate the engine file to bench reference masses at steady points")
    cr.add_argument("points", help="POINTS.csv: file, speed_rpm, reference_mass_mg, reference_kind (trapped or "
                                   "fresh_air), optional reference_std_mg, intake_pressure_bar, "
                                   "intake_temperature_K, ignition_deg, angle_convention, pressure_unit")
    _add_engine(cr)
    calibrated = method_names(calibrated=True)
    cr.add_argument("--method", choices=calibrated, default=DEFAULT_METHOD,
                    help=f"estimator you will run (default {DEFAULT_METHOD})")
    cr.add_argument("--window", choices=("compression", "closed"), default="compression")
    cr.add_argument("--out", required=True, help="calibrated engine file (TOML) to write")
    cr.add_argument("--report", help="folder for reference_calibration.md and .png")
    cr.add_argument("--quantities", nargs="+",
                    help="quantities to fit (default: for "
                         f"{', '.join(n for n in calibrated if METHOD_RECORDS[n].error_budget)} the IVC-temperature "
                         "map, plus residual_fraction "
                         "with fresh-air references, since their own offset and heat-transfer unknowns absorb the "
                         f"rest; for {', '.join(n for n in calibrated if not METHOD_RECORDS[n].error_budget)} all "
                         "that apply): temperature_ivc_offset, temperature_ivc_per_rpm, "
                         "temperature_ivc_per_pa, compression_ratio, tdc_phase, cv_scale, residual_fraction; "
                         "pegging only when named. These are the Python API's SI names; the written engine file's "
                         "[calibration] table has temperature_ivc_offset_K, temperature_ivc_per_krpm_K (from "
                         "temperature_ivc_per_rpm: K per 1000 rpm), temperature_ivc_per_bar_K (from "
                         "temperature_ivc_per_pa: K per bar), tdc_phase_deg, pegging_bar")
    cr.add_argument("--no-progress", action="store_true", help="no progress bar")

    t = sub.add_parser("tdc", help="TDC offset of a motored pressure file (energy balance with the loss angle)")
    t.add_argument("motored", help="motored pressure file (any format estimate reads)")
    _add_engine(t)
    t.add_argument("--speed", type=float, required=True, help="engine speed [rpm]")
    t.add_argument("--format", help="file format (default: detected)")
    t.add_argument("--angle-convention", choices=("tdc0", "paper"), default="tdc0",
                   help="angles of the file: tdc0 = firing TDC at 0 (default), paper = 0..720 with firing TDC at 360")
    t.add_argument("--pressure-unit", choices=("Pa", "mbar", "kPa", "bar", "MPa", "psi"),
                   help="pressure unit of the file (default: what the file states, else bar)")
    t.add_argument("--channel", help="pressure channel or variable name")
    t.add_argument("--out", help="engine file (TOML) to write: --engine's with [indicating] tdc_offset_deg set, "
                                 "which estimate applies")
    t.add_argument("--json", action="store_true", help="print one JSON object (tdc_offset_deg, standard_error_deg, ...)")

    d = sub.add_parser("demo", help="the main job on an example bench file of the virtual engine: simulate 100 "
                                    "cycles, estimate them, write results.csv and a report")
    d.add_argument("--out", default="demo-out", help="folder to write into (default ./demo-out)")
    d.add_argument("--cycles", type=int, default=100, help="cycles of the example file (default 100)")

    et = sub.add_parser("engine-template", help="write a commented engine file to fill in (it loads as written)")
    et.add_argument("--kind", choices=("si", "ci", "hcci"), default="si",
                    help="typical values of a spark-ignition (default), diesel or HCCI engine")
    et.add_argument("--out", required=True, help="engine file (TOML) to write; never overwrites an existing file")

    en = sub.add_parser("engines", help="list the built-in engine files (--show NAME: print one, to copy)")
    en.add_argument("--show", metavar="NAME", help="print the built-in engine file NAME (TOML) as shipped")
    en.add_argument("--out", help="with --show: write it to this file instead (a copy to edit)")
    return parser


def _cmd_simulate(a) -> int:
    if a.cycles is not None:
        return _simulate_bench(a)
    from .models.virtual_engine import simulate
    from .models.description import load_engine
    from .plots import plot_cycle

    spec = load_engine(a.engine)
    ign = _angle(a.ignition, a.angle_convention) if a.ignition is not None else None
    trace, summary = simulate(
        spec, a.speed,
        imep=a.imep * 1e5 if a.imep is not None else None,
        intake_pressure=a.intake_pressure * 1e5 if a.intake_pressure is not None else None,
        motored=a.motored, ignition=ign, heat_transfer=a.heat_transfer, gas=a.gas,
        resolution=math.radians(a.resolution),
    )
    from .output_files import atomic_write_text

    trace.to_csv(a.out)
    d = summary.to_json_dict()
    d["engine"] = spec.name
    if a.summary:
        atomic_write_text(a.summary, json.dumps(d, indent=2), "--summary")
    if a.plot:
        plot_cycle(trace, summary, a.plot)
    print(f"{spec.name}: {a.speed:g} rpm, IMEP net {d['imep_net_bar']:.3f} bar, intake {d['intake_pressure_bar']:.3f} "
          f"bar, trapped mass {d['trapped_mass_mg']:.2f} mg, peak {d['peak_pressure_bar']:.1f} bar at "
          f"{d['peak_pressure_deg']:.1f} deg, {d['cycles_to_converge']} cycles to converge")
    print(f"wrote {a.out}" + (f", {a.summary}" if a.summary else "") + (f", {a.plot}" if a.plot else ""))
    return 0


def _simulate_bench(a) -> int:
    from .models.description import load_engine
    from .io.csv_long import write_long_csv
    from .virtual_bench import simulate_bench

    if a.imep is None:
        raise ValueError("--cycles needs --imep (the net IMEP target [bar] of the operating point)")
    for flag in ("--plot", "--motored"):
        if getattr(a, flag[2:]):
            raise ValueError(f"{flag} does not apply with --cycles")
    _check_flag("--cycles", a.cycles, "an integer >= 1", lambda v: v >= 1)
    _check_flag("--noise-bar", a.noise_bar, ">= 0 bar", lambda v: v >= 0)
    _check_flag("--cycle-variation", a.cycle_variation, "0..50 %", lambda v: 0 <= v <= 50)
    _check_flag("--offset-bar", a.offset_bar, "a finite pressure [bar]", lambda v: True)
    spec = load_engine(a.engine)
    if a.ignition is not None:
        import dataclasses

        spec = spec.replace(combustion=dataclasses.replace(spec.combustion,
                                                           ignition=_angle(a.ignition, a.angle_convention)))
    bench = simulate_bench(spec, a.speed, a.imep * 1e5, n_cycles=a.cycles, noise=a.noise_bar * 1e5,
                           cycle_variation=a.cycle_variation / 100, offset=a.offset_bar * 1e5,
                           resolution=math.radians(a.resolution), seed=a.seed)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    write_long_csv(a.out, bench.data)
    if a.summary:
        from .output_files import atomic_write_text

        atomic_write_text(a.summary, json.dumps(_bench_truth(bench, spec), indent=2), "--summary")
    print(f"{spec.name}: {a.speed:g} rpm, IMEP net {bench.summary.imep_net * 1e-5:.3f} bar, {a.cycles} cycles, "
          f"trapped mass {bench.trapped_mass * 1e6:.2f} mg (true, every cycle), noise {a.noise_bar:g} bar, "
          f"offset {a.offset_bar:g} bar, burn variation {a.cycle_variation:g} %")
    print(f"wrote {a.out}" + (f", {a.summary}" if a.summary else ""))
    return 0


def _bench_truth(bench, spec) -> dict:
    """The ``--summary`` of ``simulate --cycles``: the operating point's summary (its steady
    cycle) and, under ``cycles``, each cycle's truth: trapped mass [mg] (the same every
    cycle: the burn varies after IVC), net IMEP [bar] of the true pressure, start and
    duration of the burn and MFB50 [deg]; and the sensor's offset and noise [bar]."""
    from .combustion_metrics import cycle_metrics

    d = bench.summary.to_json_dict()
    d["engine"] = spec.name
    imep = cycle_metrics(bench.data.theta, bench.true_pressure, spec).imep_net
    deg = math.degrees
    d["sensor"] = {"offset_bar": bench.offset * 1e-5, "noise_bar": bench.noise * 1e-5}
    d["cycles"] = [{"cycle": int(c), "trapped_mass_mg": bench.trapped_mass * 1e6, "imep_net_bar": float(i) * 1e-5,
                    "ignition_deg": round(deg(g), 4), "burn_duration_deg": round(deg(u), 4),
                    "mfb50_deg": round(deg(m), 4)}
                   for c, i, g, u, m in zip(bench.data.cycle_ids, imep, bench.ignition, bench.duration, bench.mfb50)]
    return d


def _cmd_calibrate(a) -> int:
    from .calibrate.wall_loss import DEFAULT_LOADS, DEFAULT_SPEEDS, calibrate_reduced_wall_loss
    from .models.description import load_engine, write_engine
    from .plots import plot_calibration

    spec = load_engine(a.engine)
    speeds = a.speeds or DEFAULT_SPEEDS
    loads = [x * 1e5 for x in a.loads] if a.loads else DEFAULT_LOADS
    cal = calibrate_reduced_wall_loss(spec, speeds, loads, gas=a.gas, phase=a.phase)
    header = (f"Calibrated by 'enclosed-mass calibrate' from {spec.name}: k1, k0 fitted against Woschni over the\n"
              f"{a.phase} phase of "
              f"speeds {list(speeds)} rpm x net IMEP {[round(x * 1e-5, 6) for x in loads]} bar; "
              f"max Fig. 2b error {100 * cal.max_error:.1f} %")
    out = write_engine(cal.spec, a.out, header=header)
    plot = Path(a.plot) if a.plot else out.with_suffix(".png")
    plot_calibration(cal, plot)
    print(f"k1 = {cal.k1:.6e} m/K, k0 = {cal.k0:.6e} m/K")
    print("point (rpm, IMEP bar): Fig. 2b error")
    for p in cal.points:
        print(f"  {p.speed_rpm:6g} rpm {p.imep * 1e-5:5.1f} bar: {100 * p.error:5.1f} %")
    for n, load, why in cal.skipped:
        print(f"  skipped {n:g} rpm {load * 1e-5:g} bar: {why}")
    print(f"wrote {out} and {plot}")
    return 0


def _check_flag(flag, value, accepted, ok) -> None:
    """One line naming the flag, the value and the accepted range (exit 2 in :func:`main`)."""
    try:
        good = math.isfinite(value) and ok(value)
    except TypeError:
        good = False
    if not good:
        raise ValueError(f"{flag} {value:g} is out of range: accepted {accepted}")


def _applies(option: str, method: str) -> bool:
    """The method's registry record does not refuse the common ``option``."""
    from .estimators.registry import method_record

    return option not in method_record(method).refuses


def _taking(option: str) -> tuple:
    """The methods whose own options (the record's ``extra``) include ``option``."""
    import dataclasses

    from .estimators.registry import METHOD_RECORDS

    return tuple(n for n, r in METHOD_RECORDS.items() if option in {f.name for f in dataclasses.fields(r.extra)})


# flag of each estimator option, for messages in the CLI's words
_OPTION_FLAGS = {"prior_temperature": "--temperature-ivc", "prior_temperature_std": "--temperature-std",
                 "sigma": "--sigma", "lam": "--lambda", "window": "--window"}


def _estimate_setup(a):
    """Engine (with --ivc/--ignition), method, the one EstimateOptions and the reader
    options of the estimate command; every flag range-checked here."""
    import dataclasses

    from .io.conditions import CONDITION_RANGES, RunConditions, engine_at, pegging_fields
    from .models.description import load_engine
    from .estimators import METHOD_RECORDS
    from .estimators.options import (LAMBDA_RANGE, SIGMA_RANGE, SPEED_RANGE, TEMPERATURE_RANGE,
                                     TEMPERATURE_STD_RANGE, resolve_options)

    method = a.method
    record = METHOD_RECORDS[method]
    lo, hi = SPEED_RANGE
    if a.speed is None and not a.conditions:
        raise ValueError("--speed is required (or give speed_rpm in a --conditions table)")
    if a.speed is not None:
        _check_flag("--speed", a.speed, f"{lo:g}..{hi:g} rpm", lambda v: lo <= v <= hi)
    for flag, value, column, unit in (("--intake-pressure", a.intake_pressure, "intake_pressure_bar", "bar"),
                                      ("--intake-temperature", a.intake_temperature, "intake_temperature_K", "K"),
                                      ("--tdc-offset", a.tdc_offset, "tdc_offset_deg", "deg")):
        if value is not None:  # the range of the conditions table's column
            _, lo, hi = CONDITION_RANGES[column]
            _check_flag(flag, value, f"{lo:g}..{hi:g} {unit}", lambda v, lo=lo, hi=hi: lo <= v <= hi)
    t_lo, t_hi = TEMPERATURE_RANGE
    if a.temperature_ivc is not None:
        _check_flag("--temperature-ivc", a.temperature_ivc, f"{t_lo:g}..{t_hi:g} K", lambda v: t_lo <= v <= t_hi)
    for flag, value, (lo, hi), unit, scale, note in (
            ("--temperature-std", a.temperature_std, TEMPERATURE_STD_RANGE, "K", 1.0, ""),
            ("--sigma", a.sigma, SIGMA_RANGE, "bar", 1e-5, " (omit it to estimate the noise per cycle)"),
            ("--lambda", a.lam, LAMBDA_RANGE, "1/s", 1.0, "")):
        if value is not None:  # the option's own range (exclusive low end), in the flag's unit
            _check_flag(flag, value, f"> {lo * scale:g} and <= {hi * scale:g} {unit}{note}",
                        lambda v, lo=lo * scale, hi=hi * scale: lo < v <= hi)
    offset = 360.0 if a.angle_convention == "paper" else 0.0
    conv = f"--angle-convention {a.angle_convention}"
    if a.ivc is not None:
        _check_flag("--ivc", a.ivc, f"{-360 + offset:g}..{offset:g} deg ({conv}: before firing TDC)",
                    lambda v: -360.0 + offset <= v < offset)
    if a.ignition is not None:
        _check_flag("--ignition", a.ignition, f"{-180 + offset:g}..{90 + offset:g} deg ({conv})",
                    lambda v: -180.0 + offset <= v <= 90.0 + offset)
    if a.resolution is not None:
        _check_flag("--resolution", a.resolution, "0.001 to 10 deg", lambda v: 1e-3 <= v <= 10)
    if a.angle_offset is not None:
        _check_flag("--angle-offset", a.angle_offset, "-720 to 720 deg", lambda v: -720 <= v <= 720)
    if a.workers < 1:
        raise ValueError(f"--workers {a.workers} is out of range: accepted an integer >= 1")
    if a.chunk_cycles < 1:
        raise ValueError(f"--chunk-cycles {a.chunk_cycles} is out of range: accepted an integer >= 1")
    for flag, given, applies in (("--sigma", a.sigma, _applies("sigma", method)),
                                 ("--temperature-std", a.temperature_std, _applies("prior_temperature_std", method)),
                                 ("--lambda", a.lam, method in _taking("lam")),
                                 ("--window", a.window, a.window in record.windows or not record.window_reason)):
        if given is not None and not applies:
            raise ValueError(f"{flag} does not apply to --method {method}")

    spec = load_engine(a.engine)
    if a.ivc is not None:
        spec = spec.replace(valves=dataclasses.replace(
            spec.valves, intake=dataclasses.replace(spec.valves.intake, closes=_angle(a.ivc, a.angle_convention))))
    if a.ignition is not None:
        spec = spec.replace(combustion=dataclasses.replace(spec.combustion,
                                                           ignition=_angle(a.ignition, a.angle_convention)))
    if not spec.valves.intake.closes < spec.combustion.ignition:
        raise ValueError(f"--ignition must come after IVC ({math.degrees(spec.valves.intake.closes):g} deg tdc0), "
                         f"got {math.degrees(spec.combustion.ignition):g} deg tdc0")
    spec = engine_at(spec, RunConditions(
        intake_pressure=a.intake_pressure * 1e5 if a.intake_pressure is not None else math.nan,
        intake_temperature=a.intake_temperature if a.intake_temperature is not None else math.nan,
        tdc_offset=math.radians(a.tdc_offset) if a.tdc_offset is not None else math.nan, pegging=a.pegging))
    fields = {"window": a.window, "prior_temperature": a.temperature_ivc,
              "sigma": a.sigma * 1e5 if a.sigma is not None else None}
    if a.temperature_std is not None:
        fields["prior_temperature_std"] = a.temperature_std
    if a.lam is not None:
        fields["lam"] = a.lam
    try:
        options = resolve_options(method, None, fields)
    except ValueError as exc:  # in the CLI's words
        msg = str(exc)
        for name, flag in _OPTION_FLAGS.items():
            msg = msg.replace(f"option {name} =", f"{flag} (option {name}) =")
        raise ValueError(msg) from None
    pegging_fields(method, spec.indicating.pegging, options)  # a pegging the method cannot do fails here
    read = dict(format=a.format, convention=a.angle_convention, pressure_unit=a.pressure_unit)
    for key, val in (("channel", a.channel), ("columns", a.columns), ("angle_offset_deg", a.angle_offset),
                     ("resolution_deg", a.resolution)):
        if val is not None:
            read[key] = val
    return spec, method, options, read


# defaulted engine-file fields that change an estimate (the others only the virtual engine)
_ESTIMATE_DEFAULTS = ("combustion.ignition_deg", "heat_transfer.wall_temperature_K", "heat_transfer.woschni.coefficient",
                      "heat_transfer.woschni.c1_closed")


def _named_inputs_exist(inputs) -> None:
    """A file or folder named on the command line (not a glob) must exist."""
    for s in inputs:
        is_glob = any(ch in s for ch in "*?[") and not os.path.lexists(s)
        if not is_glob and not os.path.exists(s):
            why = " (a dangling link)" if os.path.islink(s) else ""
            raise ValueError(f"input {s} not found{why}")


def _status_line(counts) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(counts.items(), key=lambda kv: -kv[1])) or "no rows"


def _cmd_estimate(a) -> int:
    spec, method, options, read = _estimate_setup(a)
    shaping = [k for k in spec.defaulted if k in _ESTIMATE_DEFAULTS]
    if shaping:
        print(f"enclosed-mass estimate: note: the engine file leaves out {', '.join(shaping)}: assumed defaults "
              "(docs/engine-files.md)", file=sys.stderr)
    table = labels = None
    if a.conditions:
        from .io.conditions import read_conditions

        names = {}
        table = read_conditions(a.conditions, names)
        if not a.inputs:  # the table's files: their rows name them as the table does
            a.inputs = [str(p) for p in table]
            labels = {str(p): names[p] for p in table}
    elif not a.inputs:
        raise ValueError("no input: give pressure files, folders or globs (or --conditions)")
    _named_inputs_exist(a.inputs)
    single = len(a.inputs) == 1 and Path(a.inputs[0]).is_file()
    if not single:
        return _estimate_batch(a, spec, method, options, read, table, labels)
    speed = a.speed
    label = labels[a.inputs[0]] if labels else a.inputs[0]
    if table is not None:
        cond = table.get(Path(a.inputs[0]).resolve())
        if cond is None:
            raise ValueError(f"--conditions {a.conditions} has no row for {a.inputs[0]}")
        spec, speed, read = cond.apply(spec, speed, read)
        if speed is None:
            raise ValueError(f"--speed is required: --conditions gives no speed_rpm for {a.inputs[0]}")
    from .analysis import with_metrics
    from .estimators import estimate
    from .io import check_pressure_plausibility, read_pressure
    from .batch import progress_path_of
    from .output_files import OutputLock, lock_path_of, refuse_inputs_as_output
    from .io.results_csv import write_estimates

    refuse_inputs_as_output([a.out], a.inputs, flag="--out")
    refuse_inputs_as_output([lock_path_of(a.out)], a.inputs, flag="the lock file of --out")
    batch_record = progress_path_of(a.out)
    if a.resume and os.path.lexists(batch_record):
        raise ValueError(f"--out {a.out} is the result of a batch run (progress record {batch_record.name}); "
                         "one file's rows would replace it: choose another --out, or pass --no-resume to "
                         "replace it and its progress record")
    with OutputLock(a.out), _terminate_as_interrupt():
        data = read_pressure(a.inputs[0], speed_rpm=speed, **read)
        for note in data.notes:
            print(f"enclosed-mass estimate: note: {note}", file=sys.stderr)
        check_pressure_plausibility(data, spec, strict=True)
        result = with_metrics(estimate(data, spec, speed, method=method, options=options), data, spec, speed)
        write_estimates(a.out, result, data.cycle_ids, source=str(a.inputs[0]))
        if a.per_file:
            from .batch import file_summary
            from .io.results_csv import write_per_file

            write_per_file(a.per_file, [file_summary(label, result.statuses, result.masses, result.standard_errors,
                                                     result.cycle_standard_errors,
                                                     result.source_counts().get("prior-only", 0))], speed=False)
        if os.path.lexists(batch_record):  # --no-resume over a batch result: its record is stale
            os.unlink(batch_record)
        if a.report:
            from .studies.measured_report import write_measured_report

            write_measured_report(result, data, spec, speed, a.report,
                                  title=f"{a.inputs[0]}: {method}, {options.window} window")
        if a.plot:
            from .plots import plot_estimates

            plot_estimates(result, data.cycle_ids, a.plot, title=f"{a.inputs[0]}: {method}, {options.window} window")
    counts = {k: v for k, v in result.status_counts().items() if v}
    ok = result.ok
    if ok.any():
        import numpy as np

        from .cyclic_variation import mass_variation

        var = mass_variation(result.masses[ok], result.cycle_standard_errors[ok])
        sources = result.source_counts()
        print(f"{data.n_cycles} cycles, {method}: mean mass {1e6 * result.masses[ok].mean():.2f} mg, "
              f"per-cycle standard error, mean over the ok cycles {1e6 * result.standard_errors[ok].mean():.2f} mg "
              f"({1e6 * np.nanmean(result.cycle_standard_errors[ok]):.2f} mg of it independent between cycles); "
              "estimates: " + ", ".join(f"{k} {v}" for k, v in sources.items()))
        if var.cycles >= 3:
            print(f"cycle-to-cycle CoV of trapped mass {100 * var.cov:.2f} % +- {100 * var.cov_standard_error:.2f} % "
                  f"(the estimates' own cycle noise removed; as estimated {100 * var.cov_observed:.2f} %)")
        _prior_only_note(sources.get("prior-only", 0))
    print(f"wrote {a.out}" + (f", {a.plot}" if a.plot else "") + (f", {a.per_file}" if a.per_file else "")
          + (f", {Path(a.report) / 'report.md'} and report.html" if a.report else ""))
    print(f"enclosed-mass estimate: 1 file, {data.n_cycles} cycles: {_status_line(counts)}"
          + ("" if ok.any() else "; nothing estimated"), file=sys.stderr)
    return 0 if ok.any() else 1


_PER_FILE_LINES = 20  # a batch of at most this many files prints its per-file table


def _print_per_file(summaries) -> None:
    """The per-file summaries as a short table (mg, %)."""
    width = max([4] + [len(s.file) for s in summaries])
    print(f"  {'file':{width}s}  ok/cycles  mean mass [mg]  SE of mean [mg]  CoV [%]")
    for s in summaries:
        cov = f"{100 * s.cov:.2f} +- {100 * s.cov_standard_error:.2f}" if math.isfinite(s.cov) else "-"
        print(f"  {s.file:{width}s}  {f'{s.ok}/{s.cycles}':>9s}  {1e6 * s.mean:14.2f}  {1e6 * s.standard_error:15.2f}"
              f"  {cov}")


def _estimate_batch(a, spec, method, options, read, table=None, labels=None) -> int:
    from .batch import run_batch, usable_cores

    if a.plot or a.report:
        raise ValueError(f"{'--plot' if a.plot else '--report'} takes exactly one input file")
    workers = a.workers
    if a.scheduler is None and workers > usable_cores():
        print(f"enclosed-mass estimate: note: --workers {workers} capped at the {usable_cores()} usable cores",
              file=sys.stderr)
        workers = usable_cores()
    s = run_batch(a.inputs, spec, a.speed, a.out, method=method, window=options.window, workers=workers,
                  scheduler=a.scheduler, resume=a.resume, progress=not a.no_progress, read_options=read,
                  estimate_options=options, chunk_cycles=a.chunk_cycles, reword=_cli_words, conditions=table,
                  exclude=[f for f in (a.conditions, a.per_file) if f], labels=labels)
    for f, msg in s.file_errors:
        print(f"  file_error {f}: {msg}")
    if s.dropped:
        print(f"  removed the rows of {len(s.dropped)} file(s) no longer among the inputs: {', '.join(s.dropped)}")
    if len(s.file_summaries) <= _PER_FILE_LINES:
        _print_per_file(s.file_summaries)
    if a.per_file:
        from .io.results_csv import write_per_file

        write_per_file(a.per_file, s.file_summaries)
    print(f"wrote {s.out_path} (resume log {s.progress_path})" + (f", {a.per_file}" if a.per_file else ""))
    estimated = s.output_counts.get("ok", 0) > 0
    prior_only = s.output_sources.get("prior-only", 0)
    if prior_only:
        print(f"estimates: prior-only {prior_only} of the {s.output_counts['ok']} ok rows")
    _prior_only_note(prior_only)
    print(f"enclosed-mass estimate: {s.files} files ({s.processed} processed, {s.skipped} already complete) "
          f"in {s.elapsed:.1f} s, {sum(s.output_counts.values())} rows: {_status_line(s.output_counts)}"
          + ("" if estimated else "; nothing estimated"), file=sys.stderr)
    return 0 if estimated else 1


def _print_reproduction(summary, folder: Path) -> None:
    for row in summary["rows"]:
        print(f"  {row['case']:6s} {row['configuration']:17s} true {row['true_mass_mg']:7.2f} mg  error at IT "
              f"{row['error_at_it_pct']:+8.3f} %  before EVO {row['error_before_evo_pct']:+8.3f} %")
    print(f"wrote {folder / 'summary.md'}, summary.json and {len(summary['figures'])} figures")


def _cmd_reproduce(a) -> int:
    from .studies.reproduce import reproduce_paper

    summary = reproduce_paper(a.out, resolution_deg=a.resolution, lam=a.lam, progress=True, engine=a.engine)
    print(f"engine {summary['engine_source']} ({summary['engine']}): k1 = {summary['observer']['k1_m_per_K']:.4e} "
          f"m/K, k0 = {summary['observer']['k0_m_per_K']:.4e} m/K")
    _print_reproduction(summary, Path(a.out))
    return 0


def _cmd_benchmark(a) -> int:
    from .studies.accuracy import write_report

    study = write_report(a.out, quick=a.quick, workers=a.workers, progress=True, data_dir=a.data)
    print("estimators by median RMSE over all conditions:")
    for name, v in study["ranking"]:
        print(f"  {name:16s} {'-' if v == float('inf') else f'{100 * v:.2f} %'}")
    print(f"wrote {Path(a.out) / 'report.md'}, results.json and figures")
    _benchmark_mismatch(a)
    return 0


def _cmd_calibrate_reference(a) -> int:
    from .models.description import load_engine
    from .calibrate.bench_reference import read_points
    from .calibrate.reference import calibrate_to_reference, write_calibrated_engine

    spec = load_engine(a.engine)
    points, missing = read_points(a.points)
    from .output_files import refuse_inputs_as_output

    refuse_inputs_as_output([a.out], [p.file for p in points], flag="--out")
    cal = calibrate_to_reference(points, spec, method=a.method, window=a.window, progress=not a.no_progress,
                                 left_out=missing, quantities=a.quantities)
    header = (f"Calibrated by 'enclosed-mass calibrate-reference {a.points}' from {spec.name}: {len(cal.points)} "
              f"point(s), estimator {cal.method}; fitted {', '.join(cal.names)}")
    out = write_calibrated_engine(cal, a.out, header=header)
    for _, _, why in cal.left_out:
        print(f"left out: {why}")
    for p in cal.points:
        left = "" if len(cal.points) == 1 else (f", left out {100 * p.error_left_out:+.2f} % "
                                                f"(SE {100 * p.left_out_std / p.reference_trapped:.2f} %)")
        print(f"  row {p.row} {p.speed_rpm:g} rpm: reference {p.reference_trapped * 1e6:.2f} mg trapped, before "
              f"{100 * p.error_before:+.2f} %, after {100 * p.error_after:+.2f} %{left}, T_IVC {p.temperature_ivc:.1f} K")
    for w in cal.warnings:
        print(f"warning: {w}")
    written = [str(out)]
    if a.report:
        from .studies.reference_report import write_reference_report

        md = write_reference_report(cal, a.report)
        written += [str(md), str(md.with_suffix(".png"))]
    print("wrote " + ", ".join(written))
    return 0


def _benchmark_mismatch(a) -> None:
    """The mismatch bench (independent Cantera plant, issue 8) as a section of the report."""
    import importlib.util

    from .output_files import atomic_write_text

    report = Path(a.out) / "report.md"
    if importlib.util.find_spec("cantera") is None:
        note = "Mismatch bench skipped: Cantera (a test extra) is not installed."
        atomic_write_text(report, report.read_text() + f"\n## Mismatch bench\n\n{note}\n")
        print(note)
        return
    from .studies.mismatch import run_mismatch_bench, target_summary, targets_markdown

    res = run_mismatch_bench(Path(a.out) / "mismatch", quick=a.quick, progress=False)
    atomic_write_text(report, report.read_text() + "\n## Mismatch bench (independent plant)\n\nPer condition: "
                      "mismatch/report.md (bound next to each result).\n\n" + targets_markdown(res, level=3))
    print(f"mismatch bench: {target_summary(res)}; wrote {Path(a.out) / 'mismatch' / 'report.md'}")


def _cmd_tdc(a) -> int:
    import dataclasses

    from .models.description import load_engine, write_engine
    from .estimators.options import SPEED_RANGE
    from .io import read_pressure
    from .calibrate.tdc import tdc_offset_of_engine

    lo, hi = SPEED_RANGE
    _check_flag("--speed", a.speed, f"{lo:g}..{hi:g} rpm", lambda v: lo <= v <= hi)
    spec = load_engine(a.engine)
    read = {k: v for k, v in (("format", a.format), ("pressure_unit", a.pressure_unit), ("channel", a.channel))
            if v is not None}
    data = read_pressure(a.motored, speed_rpm=a.speed, convention=a.angle_convention, **read)
    res = tdc_offset_of_engine(data.theta, data.pressure, spec, a.speed)
    d = res.to_json_dict()
    if a.out:
        ind = dataclasses.replace(spec.indicating, tdc_offset=res.offset, tdc_offset_std=res.standard_error)
        write_engine(spec.replace(indicating=ind), a.out,
                     header=f"Written by 'enclosed-mass tdc {a.motored} --speed {a.speed:g}' from {spec.name}: "
                            f"[indicating] tdc_offset_deg = {d['tdc_offset_deg']:+.3f} +- "
                            f"{d['standard_error_deg']:.3f} deg")
        d["engine_file"] = str(a.out)
    if a.json:
        print(json.dumps(d))
        return 0
    print(f"tdc offset: {d['tdc_offset_deg']:+.2f} deg +- {d['standard_error_deg']:.2f} deg")
    print(f"  ({d['cycles']} cycles averaged; loss angle {d['loss_angle_deg']:.2f} deg: the pressure peak before the "
          f"true TDC; standard error parts: noise {d['statistical_error_deg']:.3f}, compression ratio "
          f"{d['compression_ratio_error_deg']:.3f}, loss model {d['model_error_deg']:.3f} deg)")
    print("  corrected angle = file angle - offset" + (f"; wrote {a.out}" if a.out else ""))
    for w in res.warnings:
        print(f"warning: {w}")
    return 0


def _cmd_demo(a) -> int:
    from .studies.demo import DEMO_POINT, run_demo

    _check_flag("--cycles", a.cycles, "an integer >= 1", lambda v: v >= 1)
    d = DEMO_POINT
    print(f"example bench file: {d['engine']}, {d['speed_rpm']:g} rpm, IMEP {d['imep_bar']:g} bar, {a.cycles} cycles, "
          f"noise {d['noise_bar']:g} bar, offset {d['offset_bar']:g} bar, burn variation {d['cycle_variation_pct']:g} %")
    s = run_demo(a.out, n_cycles=a.cycles)
    print(f"estimated ({_status_line(s['status_counts'])}): mean trapped mass {s['mean_mass_mg']:.2f} mg, "
          f"standard error {s['mean_standard_error_mg']:.2f} mg (true {s['true_mass_mg']:.2f} mg), net IMEP "
          f"{s['mean_imep_net_bar']:.3f} bar (true {s['true_imep_net_bar']:.3f} bar); estimates: "
          + ", ".join(f"{k} {v}" for k, v in s["source_counts"].items()))
    print("wrote " + ", ".join(s["files"]))
    _prior_only_note(s["source_counts"].get("prior-only", 0))
    print("next: your own file with 'enclosed-mass estimate FILE --speed RPM --engine ENGINE.toml --out results.csv "
          "--report report'; the paper's observer study with 'enclosed-mass reproduce --out DIR'")
    return 0


def _prior_only_note(cycles: int) -> None:
    """What ``prior-only`` in the estimates' sources means, and the way out, if ``cycles`` > 0."""
    if cycles:
        print("prior-only: the mass is the ideal gas law at the engine file's IVC-temperature prior (a fit, where "
              "there was one, added nothing to it); a bench reference at a few steady points narrows that prior: "
              "'enclosed-mass calibrate-reference POINTS.csv --out CALIBRATED.toml'")


def _cmd_engine_template(a) -> int:
    from .models.description import load_engine
    from .models.engine_template import write_engine_template

    out = write_engine_template(a.out, a.kind)
    spec = load_engine(out)
    print(f"wrote {out} ({a.kind}); it loads as written, with {len(spec.defaulted)} fields defaulted (assumed) "
          "until you fill them in")
    return 0


def _cmd_engines(a) -> int:
    from importlib import resources

    from .models.description import builtin_engines, load_engine

    names = builtin_engines()
    if a.show is None:
        if a.out:
            raise ValueError("--out needs --show NAME (the built-in engine file to write)")
        for name in names:
            print(f"{name}: {load_engine(name).name}")
        return 0
    if a.show not in names:
        raise ValueError(f"--show {a.show}: no built-in engine of that name; built-in: {', '.join(names)}")
    shipped = resources.files("enclosed_mass.models").joinpath("engines", f"{a.show}.toml")
    text = shipped.read_text(encoding="utf-8")
    if not a.out:
        sys.stdout.write(text)
        return 0
    from .output_files import atomic_write_text, refuse_inputs_as_output

    if isinstance(shipped, Path):  # an installed file (not one inside a zip): never written over itself
        refuse_inputs_as_output([a.out], [shipped], flag="--out")
    atomic_write_text(a.out, text, "--out")
    print(f"wrote {a.out} (built-in engine {a.show}): edit it and pass it as --engine {a.out}")
    return 0


_COMMANDS = {"simulate": _cmd_simulate, "calibrate": _cmd_calibrate, "estimate": _cmd_estimate,
             "reproduce": _cmd_reproduce, "benchmark": _cmd_benchmark, "demo": _cmd_demo,
             "calibrate-reference": _cmd_calibrate_reference, "tdc": _cmd_tdc,
             "engine-template": _cmd_engine_template,
             "engines": _cmd_engines}


# Python keyword names in library messages -> the flags of this command line
_CLI_WORDS = (
    (r"\bresume=False\b", "--no-resume"),
    (r"\bresume=True\b", "resuming"),
    (r"\bout_path\b", "--out"),
    (r"\bchunk_cycles\b", "--chunk-cycles"),
    (r"\bspeed_rpm\b", "--speed"),
    (r"\bworkers\b(?= must)", "--workers"),
    (r"\bangle_offset_deg\b", "--angle-offset"),
    (r"\bresolution_deg\b", "--resolution"),
    (r"\bprior_temperature_std\b", "--temperature-std"),
    (r"\bprior_temperature\b", "--temperature-ivc"),
)
_CLI_VALUED = {"format": "--format", "convention": "--angle-convention", "pressure_unit": "--pressure-unit",
               "channel": "--channel", "columns": "--columns", "scheduler": "--scheduler", "method": "--method", "window": "--window"}


def _cli_words(msg: str) -> str:
    """Name command-line flags (``--angle-convention paper``) where a library message names
    Python keywords (``convention='paper'``)."""
    import re

    def valued(m):
        val = next((g for g in m.groups()[1:] if g is not None), None)
        return _CLI_VALUED[m.group(1)] + (f" {val}" if val else "")

    msg = re.sub(r"\b(" + "|".join(_CLI_VALUED) + r")=(?:'([^']*)'|\"([^\"]*)\"|([^\s,;)]+))?", valued, msg)
    for pattern, flag in _CLI_WORDS:
        msg = re.sub(pattern, flag, msg)
    return re.sub(r"(--[\w-]+ [^\s()]+) \(\1\)", r"\1", msg)  # "use --x v (x='v')" said once


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C so that the same cleanup runs."""

    signum = 15


@contextlib.contextmanager
def _terminate_as_interrupt():
    """SIGTERM raises :class:`_Terminated` (main thread, default handler only)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread() or \
            signal.getsignal(signal.SIGTERM) != signal.SIG_DFL:
        yield
        return

    def handler(signum, frame):
        raise _Terminated()

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def main(argv=None) -> int:
    """Entry point of the ``enclosed-mass`` console script.

    Exit status: 0 done; 1 ``estimate`` estimated nothing (every file or cycle failed);
    2 an error (bad option or input, output locked by another run, output = input);
    130 / 143 interrupted by SIGINT / SIGTERM (finished batch results are kept).
    """
    import signal

    from . import _kernel_cache

    _kernel_cache.install()  # before any kernel module is imported: the parser reads the method registry
    args = build_parser().parse_args(argv)
    try:
        _check_outputs(args)
        return _COMMANDS[args.command](args)
    except KeyboardInterrupt as exc:  # also SIGTERM, as BatchInterrupted or _Terminated
        signum = getattr(exc, "signum", signal.SIGINT)
        kept = "; finished results are kept, the same command resumes" if getattr(exc, "out_path", None) else ""
        print(f"enclosed-mass {args.command}: interrupted by {signal.Signals(signum).name}{kept}", file=sys.stderr)
        return 128 + int(signum)
    except Exception as exc:
        if not isinstance(exc, _user_errors()):
            raise
        # a table's message names its own columns (speed_rpm), not the flags
        msg = str(exc) if isinstance(exc, _table_errors()) else _cli_words(str(exc))
        print(f"enclosed-mass {args.command}: error: {msg}", file=sys.stderr)
        return 2


# files each command writes, and reads besides an engine file, by flag
_WRITES = {"simulate": ("out", "plot", "summary"), "calibrate": ("out", "plot"), "estimate": ("out", "plot", "per_file"),
           "calibrate-reference": ("out",), "tdc": ("out",), "engine-template": ("out",), "engines": ("out",)}
_READS = {"estimate": ("inputs", "conditions"), "calibrate-reference": ("points",), "tdc": ("motored",)}
# report folders by flag, and the names their writers replace there
_REPORT_FILES = ("report.md", "report.html", "*.png")  # studies.measured_report's
_REPORTS = {"estimate": ("report", _REPORT_FILES),
            "calibrate-reference": ("report", ("reference_calibration.md", "reference_calibration.png"))}
# a line only studies.measured_report writes in report.md: a report.md without it is the user's own
# its REPORT_MARKER, or the source line of a report written before that marker
_REPORT_MARKER = re.compile(rf"^{re.escape(REPORT_MARKER)}$|^Source `.*`, engine .*, method \S+, \d+ cycles\.$",
                            re.MULTILINE)


def _check_outputs(a) -> None:
    """Every file and folder a command is asked to write, before anything is read or
    written: a file not a device, pipe, socket or folder, not one of its inputs (nor
    the engine file), not another output; a report folder a folder or a new path, its
    report files none of the inputs and outputs, its report.md ours."""
    from .output_files import check_output_target, refuse_inputs_as_output

    inputs = []
    for name in _READS.get(a.command, ()):
        value = getattr(a, name)
        inputs += value if isinstance(value, list) else [value] if value else []
    if os.path.isfile(getattr(a, "engine", None) or ""):
        inputs.append(a.engine)
    outs = [(f"--{name.replace('_', '-')}", getattr(a, name)) for name in _WRITES.get(a.command, ())
            if getattr(a, name)]
    if a.command == "calibrate" and not a.plot:  # its default, next to --out
        outs.append(("--plot", str(Path(a.out).with_suffix(".png"))))
    if a.command == "estimate":  # the files a batch writes beside --out
        from .batch import progress_path_of
        from .output_files import lock_path_of

        beside = [("--out progress", progress_path_of(a.out)), ("--out lock", lock_path_of(a.out))]
    else:
        beside = []
    for i, (flag, path) in enumerate(outs):
        check_output_target(path, flag)
        refuse_inputs_as_output([path], inputs, flag=flag)
        for other, earlier in outs[:i] + (beside if i else []):
            if os.path.realpath(path) == os.path.realpath(earlier):
                raise ValueError(f"{flag} {path} is also the {other} file: each output needs its own file")
    if a.command == "demo":
        _check_report_folder("--out", a.out, (), inputs, [])
        _check_report_folder("--out", Path(a.out) / "report", _REPORT_FILES, inputs, [])
    elif a.command in _REPORTS and getattr(a, _REPORTS[a.command][0]):
        name, files = _REPORTS[a.command]
        _check_report_folder(f"--{name}", getattr(a, name), files, inputs, outs)


def _check_report_folder(flag, folder, files, inputs, outs) -> None:
    """``folder`` can be written into, is none of the ``inputs`` and ``outs`` ((flag,
    path) of the output files), and its ``files`` (names, globs) replace none of them; a
    ``report.md`` there is ours."""
    import fnmatch

    from .output_files import check_output_folder, refuse_foreign_file, refuse_inputs_as_output

    check_output_folder(folder, flag)
    refuse_inputs_as_output([folder], inputs, flag=flag)  # an input folder (a batch's)
    real = os.path.realpath(folder)
    for what, f in [("the input", f) for f in inputs] + [(f"the {o} file", p) for o, p in outs]:
        if os.path.realpath(f) == real:
            raise ValueError(f"{flag} {folder} is also {what}: choose a folder of its own")
        name = os.path.basename(f)
        if os.path.dirname(os.path.realpath(f)) == real and any(fnmatch.fnmatch(name, g) for g in files):
            raise ValueError(f"{flag} {folder}: its report writes {name}, which is {what} {f}: choose another "
                             "folder")
    if "report.md" in files:
        refuse_foreign_file(Path(folder) / "report.md", _REPORT_MARKER, flag)


def _table_errors() -> tuple:
    """Exception classes of the conditions and points tables (those of the loaded modules)."""
    return tuple(getattr(sys.modules[module], name) for module, name in (
        ("enclosed_mass.io.conditions", "ConditionsFileError"),
        ("enclosed_mass.calibrate.bench_reference", "ReferenceFileError")) if module in sys.modules)


def _user_errors() -> tuple:
    """Exception classes reported as one line with exit status 2. The engine's own are
    taken from the modules only when loaded (an error of a module never imported cannot
    have been raised), so that ``estimate`` does not import the virtual engine."""
    errors = [ValueError, RuntimeError, ConnectionError, OSError]
    for module, name in (("enclosed_mass.models.virtual_engine", "EngineModelError"),
                         ("enclosed_mass.models.description", "EngineFileError")):
        if module in sys.modules:
            errors.append(getattr(sys.modules[module], name))
    return tuple(errors)


if __name__ == "__main__":
    sys.exit(main())
