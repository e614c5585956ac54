r"""Every estimator on the measured Yanmar L100V pressure (issue 4, "Real measured data").

:func:`real_data_study` runs the estimators of :mod:`enclosed_mass.estimators` on the
measured motored file and on the fired file (``window="compression"``: IVC -122 deg to
injection at -9.6 deg, so the combustion never enters), each in three *variants* of
model and data:

``nominal``
    The engine file as given (CR 21.2) and the data as measured (raw pegging, file TDC).
``corrected``
    An effective compression ratio and a TDC phase shift calibrated on the mean cycle of
    the whole motored file by the method of ``benchmarks/validate_yanmar.py``
    (:func:`enclosed_mass.studies.validation.calibrate_motored_engine`, Woschni 1, least
    squares over IVC..EVO), computed in every run (or given explicitly as
    ``corrections``), applied as ``spec_with(compression_ratio=...)`` and
    :func:`enclosed_mass.preprocessing.shift_phase`. The calibration is made per gas model
    (the effective CR also absorbs the model's gamma).
``corrected+pegged``
    ``corrected`` plus per-cycle pegging to the intake pressure at intake BDC
    (:func:`enclosed_mass.preprocessing.peg_to_intake`, -180..-170 deg, 1.01325 bar). The
    absolute level of a raw file can drift from cycle to cycle while the peak varies much
    less (measured per file in ``pressure_level``): an estimator that takes the absolute
    pressure as true inherits that drift.

For every (file, variant, configuration) the result holds the per-cycle masses and
standard errors, the mean over ``ok`` cycles, the cycle-to-cycle standard deviation and
coefficient of variation (the true mass barely varies between motored cycles, so this is
the estimator's own scatter on real noise), the mean reported standard error and its
ratio to the observed scatter (< 0.5: overconfident), status counts, runtime per cycle and
the ratio to the mass implied by the measured air flow.

Reference mass. The data README states an air flow of 0.005814897 kg/s at 1799.9 rpm
(fired test): 0.3877 g of air per cycle. The trapped mass is larger: it also holds the
residual gas (clearance volume at exhaust pressure, see :func:`airflow_reference`) and, fired, the
fumigated DME (0.065 g/s, 4.3 mg per cycle). Blow-by during compression makes the
mass at the window end smaller than at IVC. The motored file is a different test (speed
not stated): its air flow is unknown and only assumed similar.

All figures are SI inside (``*_kg``, ``*_s``, ``*_rad``) with edge-unit copies
(``*_mg``, ``*_ms``, ``*_percent``, ``*_deg``); the dict is JSON-serialisable (NaN is
written as ``None``).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

__all__ = [
    "AIR_FLOW",
    "FIRED_SPEED",
    "MOTORED_SPEED",
    "GAS_MODELS",
    "calibrate_corrections",
    "CONFIGURATIONS",
    "QUICK_CONFIGURATIONS",
    "VARIANTS",
    "default_data_dir",
    "airflow_reference",
    "cycle_statistics",
    "real_data_study",
    "real_data_markdown",
]

AIR_FLOW = 0.005814897  # [kg/s], data README (fired test)
DME_FLOW = 0.065004e-3  # [kg/s], "added gas", data README (fired test)
FIRED_SPEED = 1799.9  # [rpm], data README
MOTORED_SPEED = 1800.0  # [rpm], "about 1800 rpm" (not stated)
INTAKE_PRESSURE = 101325.0  # [Pa], stated intake and exhaust pressure
PEG_WINDOW = (math.radians(-180.0), math.radians(-170.0))  # [rad], intake BDC (file starts at -180)
FILES = {"motored": ("motored.txt", MOTORED_SPEED), "fired": ("fired-18nm-dme.txt", FIRED_SPEED)}
VARIANTS = ("nominal", "corrected", "corrected+pegged")

#: model gases the corrections are calibrated for (one effective CR and shift each)
GAS_MODELS = ("constant", "variable")

PRIOR_STD_K = 15.0  # [K], IVC-temperature prior std of the MLE offset+heat configurations
OVERCONFIDENT = 0.5  # mean reported SE below this fraction of the observed scatter
ABSURD = (0.5, 2.0)  # mean mass outside this range of the air-flow mass
#: plausible mean IVC temperature [K] (intake 307.5 K, a few % of residual, wall heating)
PLAUSIBLE_TIVC = (290.0, 420.0)
#: crank angles [deg] of the local polytropic-exponent diagnostic (heat release before injection?)
EXPONENT_ANGLES = (-90.0, -70.0, -50.0, -40.0, -30.0, -25.0, -20.0, -15.0, -12.0, -10.0)


def _cfg(key, label, method, gas="constant", **options):
    return {"key": key, "label": label, "method": method, "gas": gas, "options": options}


#: the configurations of the full study: (key, label, method, model gas, options)
CONFIGURATIONS = (
    _cfg("ideal-gas-ivc", "ideal gas at IVC (T assumed)", "ideal-gas-ivc"),
    _cfg("hgo", "HGO, default lambda", "hgo"),
    _cfg("hgo-lam1e3", "HGO, lambda 1e3 1/s", "hgo", lam=1e3),
    _cfg("hgo-lam3e3", "HGO, lambda 3e3 1/s", "hgo", lam=3e3),
    _cfg("ekf", "EKF (T, m, offset)", "ekf"),
    _cfg("ukf", "UKF (T, m, offset)", "ukf"),
    _cfg("mle-state-c", "MLE state, const gas", "mle", unknowns="state", gas="constant"),
    _cfg("mle-offset-c", "MLE offset, const gas", "mle", unknowns="offset", gas="constant"),
    _cfg("mle-oh-c", "MLE offset+heat +prior, const gas", "mle", unknowns="offset+heat", gas="constant",
         prior_temperature_std=PRIOR_STD_K),
    _cfg("mle-oh-c-noprior", "MLE offset+heat no prior, const", "mle", unknowns="offset+heat", gas="constant",
         prior_temperature_std=None),
    _cfg("mle-state-v", "MLE state, var gas", "mle", unknowns="state", gas="variable"),
    _cfg("mle-offset-v", "MLE offset, var gas", "mle", unknowns="offset", gas="variable"),
    _cfg("mle-oh-v", "MLE offset+heat +prior, var gas", "mle", unknowns="offset+heat", gas="variable",
         prior_temperature_std=PRIOR_STD_K),
)
QUICK_CONFIGURATIONS = ("ideal-gas-ivc", "hgo", "hgo-lam1e3", "ekf", "mle-state-c", "mle-oh-c")


def default_data_dir() -> Path:
    """The measured Yanmar data beside the project: ``../shared/data/yanmar-l100v`` from the
    working directory (the project root), else from this source checkout; the first that
    exists, or the working-directory one (which may not exist)."""
    rel = Path("shared") / "data" / "yanmar-l100v"
    candidates = [Path.cwd().resolve().parent / rel, Path(__file__).resolve().parents[2].parent / rel]
    return next((c for c in candidates if c.is_dir()), candidates[0])


def airflow_reference(spec=None, *, compression_ratio=None) -> dict:
    """Mass per cycle implied by the measured air flow, and what the trapped mass adds to it.

    Residual gas: clearance volume at the exhaust pressure, ideal gas at 700 K (fired,
    engine file's exhaust temperature) and 400 K (motored, assumed); a first-order guess.

    Returns
    -------
    dict, SI with mg copies: ``air_kg`` (fired test), ``dme_kg``, ``residual_fired_kg``,
    ``residual_motored_kg``, ``trapped_fired_kg`` (air + DME + residual), ``trapped_motored_kg``
    (same air assumed + residual), and the inputs.
    """
    from ..calibrate.bench_reference import cycles_per_second
    from ..physics import geometry as geo
    from ..models.description import load_engine

    spec = spec or load_engine("yanmar-l100v")
    g = spec.geometry
    cr = g.compression_ratio if compression_ratio is None else compression_ratio
    vc = geo.displacement_volume(g.bore, g.stroke) / (cr - 1.0)
    cycles_per_s = cycles_per_second(FIRED_SPEED)
    air = AIR_FLOW / cycles_per_s
    dme = DME_FLOW / cycles_per_s
    res_f = INTAKE_PRESSURE * vc / (287.0 * 700.0)
    res_m = INTAKE_PRESSURE * vc / (287.0 * 400.0)
    out = {"air_flow_kg_per_s": AIR_FLOW, "speed_rpm": FIRED_SPEED, "air_kg": air, "dme_kg": dme,
           "clearance_volume_m3": vc, "compression_ratio": cr,
           "residual_fired_kg": res_f, "residual_motored_kg": res_m,
           "trapped_fired_kg": air + dme + res_f, "trapped_motored_kg": air + res_m}
    out.update({k.replace("_kg", "_mg"): v * 1e6 for k, v in list(out.items()) if k.endswith("_kg")})
    return out


def _num(x):
    """Float or None (JSON has no NaN)."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _list(a):
    return [_num(v) for v in np.asarray(a, dtype=float)]


def cycle_statistics(masses, standard_errors, statuses) -> dict:
    """Statistics of one configuration's per-cycle estimates, over ``ok`` cycles only.

    Parameters
    ----------
    masses, standard_errors : array (cycles,) [kg] (NaN where not ok or unavailable)
    statuses : sequence of str

    Returns
    -------
    dict: ``n_cycles``, ``n_ok``, ``status_counts``, ``mean_mass_kg``, ``std_mass_kg``
    (ddof 1), ``cov`` [-], ``mean_se_kg`` (mean reported SE over ok cycles with one),
    ``se_over_scatter`` [-]; None where undefined.
    """
    from ..estimators import STATUSES

    m = np.asarray(masses, dtype=float)
    se = np.asarray(standard_errors, dtype=float)
    st = list(statuses)
    ok = np.array([s == "ok" for s in st], dtype=bool) & np.isfinite(m)
    counts = {s: 0 for s in STATUSES}
    for s in st:
        counts[s] = counts.get(s, 0) + 1
    mo = m[ok]
    mean = float(np.mean(mo)) if mo.size else math.nan
    std = float(np.std(mo, ddof=1)) if mo.size > 1 else math.nan
    cov = std / mean if mo.size > 1 and mean != 0 else math.nan
    se_ok = se[ok & np.isfinite(se)]
    mean_se = float(np.mean(se_ok)) if se_ok.size else math.nan
    ratio = mean_se / std if math.isfinite(mean_se) and math.isfinite(std) and std > 0 else math.nan
    return {"n_cycles": len(st), "n_ok": int(ok.sum()), "status_counts": counts, "mean_mass_kg": _num(mean),
            "std_mass_kg": _num(std), "cov": _num(cov), "mean_se_kg": _num(mean_se),
            "se_over_scatter": _num(ratio)}


def calibrate_corrections(spec, motored, gases=GAS_MODELS) -> dict:
    """Effective compression ratio and TDC shift per model gas from the motored file.

    Parameters
    ----------
    spec : EngineSpec, the Yanmar engine file
    motored : PressureData, the motored file (all its cycles: the mean cycle is fitted)
    gases : sequence of {"constant", "variable"}

    Returns
    -------
    dict gas -> ``{"compression_ratio" [-], "shift_deg" [deg] (added to the file's angles),
    "rms_Pa" [Pa] (closed-phase RMS at the optimum), "evaluations", "cycles", "source"}``

    Raises
    ------
    RuntimeError
        When the calibration fails for a gas (no correction is then invented).
    """
    from .validation import calibrate_motored_engine

    theta_deg = np.degrees(motored.theta)
    mean_p = motored.pressure.mean(axis=0)
    out = {}
    for gas in gases:
        try:
            cal = calibrate_motored_engine(spec, theta_deg, mean_p, MOTORED_SPEED, intake_pressure=INTAKE_PRESSURE,
                                           gas=gas, woschni_scale=1.0)
        except (ValueError, RuntimeError, FloatingPointError) as exc:
            raise RuntimeError(f"calibration of the motored file failed for the {gas} gas model: {exc}") from exc
        out[gas] = {"compression_ratio": cal.compression_ratio, "shift_deg": cal.shift, "rms_Pa": cal.rms,
                    "evaluations": cal.evaluations, "cycles": int(motored.pressure.shape[0]),
                    "source": "calibrate_motored_engine on the motored mean cycle"}
    return out


def _given_corrections(corrections) -> dict:
    """Validate corrections passed by the caller: every gas model, both numbers, finite."""
    missing = [g for g in GAS_MODELS if g not in corrections]
    if missing:
        raise ValueError(f"corrections lack the gas models {missing}; give {list(GAS_MODELS)}, each with "
                         "compression_ratio [-] and shift_deg [deg]")
    out = {}
    for gas in GAS_MODELS:
        c = corrections[gas]
        try:
            cr, shift = float(c["compression_ratio"]), float(c["shift_deg"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"corrections[{gas!r}] = {c!r}: needs numbers compression_ratio and shift_deg") from exc
        if not (math.isfinite(shift) and math.isfinite(cr) and cr > 1.0):
            raise ValueError(f"corrections[{gas!r}]: compression ratio {cr} (must exceed 1), shift {shift} deg")
        out[gas] = {"compression_ratio": cr, "shift_deg": shift, "source": "given"}
    return out


def _prepared(data, spec, variant, gas, corrections):
    """(theta, pressure, spec, applied) for one variant and model gas."""
    from ..preprocessing import peg_to_intake, shift_phase
    from .validation import spec_with

    if variant == "nominal":
        return data.theta, data.pressure, spec, {"compression_ratio": spec.geometry.compression_ratio,
                                                 "shift_deg": 0.0, "peg_offset_Pa": None}
    c = corrections[gas]
    th, p = shift_phase(data.theta, data.pressure, math.radians(c["shift_deg"]))
    applied = {"compression_ratio": c["compression_ratio"], "shift_deg": c["shift_deg"], "peg_offset_Pa": None}
    if variant == "corrected+pegged":
        p, off = peg_to_intake(th, p, INTAKE_PRESSURE, window=PEG_WINDOW)
        applied["peg_offset_Pa"] = _list(off)
    return th, p, spec_with(spec, compression_ratio=c["compression_ratio"]), applied


def _run(cfg, theta, pressure, spec, speed, window="compression"):
    from ..estimators import estimate

    opts = dict(cfg["options"])
    if cfg["method"] in ("mle", "ekf", "ukf", "ideal-gas-ivc"):
        opts["gas"] = cfg["gas"]
    kw = {} if cfg["method"] == "ideal-gas-ivc" else {"window": window}
    estimate((theta, pressure[:1]), spec, speed, method=cfg["method"], **kw, **opts)  # compile / warm up
    t0 = time.perf_counter()
    res = estimate((theta, pressure), spec, speed, method=cfg["method"], **kw, **opts)
    dt = (time.perf_counter() - t0) / pressure.shape[0]
    return res, dt


def _entry(cfg, res, dt, reference_kg, applied):
    st = list(res.statuses)
    stats = cycle_statistics(res.masses, res.standard_errors, st)
    temps = np.array([c.temperature_ivc if c.ok else np.nan for c in res.cycles], dtype=float)
    e = {"key": cfg["key"], "label": cfg["label"], "method": cfg["method"], "gas": cfg["gas"],
         "options": {k: _num(v) if isinstance(v, float) or v is None else v for k, v in cfg["options"].items()},
         "masses_kg": _list(res.masses), "standard_errors_kg": _list(res.standard_errors), "statuses": st,
         **stats, "runtime_per_cycle_s": dt, "applied": applied,
         "mean_temperature_ivc_K": _num(np.nanmean(temps)) if np.any(np.isfinite(temps)) else None}
    if cfg["method"] == "hgo":
        fm = np.array([c.diagnostics.get("final_mass", np.nan) for c in res.cycles], dtype=float)
        lam = res.parameters.get("lam")  # the robust observer chooses one per cycle
        e["lam_per_s"] = _num(None if lam is None else float(np.median(lam)))
        e["final_masses_kg"] = _list(fm)
        good = fm[np.isfinite(fm)]
        e["final_mass_mean_kg"] = _num(np.mean(good)) if good.size else None
        e["final_mass_cov"] = _num(np.std(good, ddof=1) / np.mean(good)) if good.size > 1 else None
    reasons = {}
    for c in res.cycles:
        if c.ok:
            continue
        dg = c.diagnostics or {}
        if dg.get("at_bound"):
            why = "at bound: " + ", ".join(dg["at_bound"])
        elif "diverged_angle" in dg:
            why = "observer diverged"
        elif c.status == "not_settled":
            why = "not settled"
        elif "optimizer_status" in dg and dg["optimizer_status"] <= 0:
            why = f"optimizer status {dg['optimizer_status']}"
        else:
            why = str(dg.get("reason", c.status))
        reasons[why] = reasons.get(why, 0) + 1
    e["failure_reasons"] = reasons
    mean = e["mean_mass_kg"]
    e["ratio_to_airflow"] = _num(mean / reference_kg) if mean is not None else None
    flags = []
    if e["n_ok"] < e["n_cycles"]:
        bad = {k: v for k, v in e["status_counts"].items() if k != "ok" and v}
        flags.append("failed cycles " + ", ".join(f"{k} {v}" for k, v in bad.items())
                     + " (" + ", ".join(f"{k}: {v}" for k, v in reasons.items()) + ")")
    if mean is not None and not (ABSURD[0] <= mean / reference_kg <= ABSURD[1]):
        flags.append("absurd mass")
    r = e["se_over_scatter"]
    if r is not None and r < OVERCONFIDENT:
        flags.append("overconfident SE")
    t = e["mean_temperature_ivc_K"]
    if t is not None and not (PLAUSIBLE_TIVC[0] <= t <= PLAUSIBLE_TIVC[1]):
        flags.append(f"implausible T_IVC {t:.0f} K")
    if e["n_ok"] and e["mean_se_kg"] is None:
        flags.append("no SE")
    e["flags"] = flags
    # edge units
    for k in ("mean_mass_kg", "std_mass_kg", "mean_se_kg", "final_mass_mean_kg"):
        if k in e:
            e[k.replace("_kg", "_mg")] = None if e[k] is None else e[k] * 1e6
    e["masses_mg"] = [None if v is None else v * 1e6 for v in e["masses_kg"]]
    e["cov_percent"] = None if e["cov"] is None else e["cov"] * 100
    e["runtime_per_cycle_ms"] = dt * 1e3
    return e


def real_data_study(data_dir=None, *, quick=False, progress=True, corrections=None, cycles=None,
                    configurations=None, variants=VARIANTS, fired_window="compression") -> dict:
    """Run every estimator on the measured Yanmar files, nominal and corrected.

    Parameters
    ----------
    data_dir : str or Path, optional
        Folder holding ``motored.txt`` and ``fired-18nm-dme.txt``; default
        :func:`default_data_dir`. A missing fired file is skipped (recorded in ``skipped``).
    quick : bool
        10 cycles and :data:`QUICK_CONFIGURATIONS` (a few seconds) instead of all 60 cycles
        and :data:`CONFIGURATIONS` (about 2 minutes).
    progress : bool, tqdm progress bar
    corrections : dict, optional
        ``{gas: {"compression_ratio": [-], "shift_deg": [deg]}}`` for both of
        :data:`GAS_MODELS`, used as given; default: computed by
        :func:`calibrate_corrections` on the whole motored file (about a second).
    cycles : int, optional, number of cycles per file (overrides ``quick``'s 10)
    configurations : sequence of str, optional, keys of :data:`CONFIGURATIONS`
    variants : sequence of str, subset of :data:`VARIANTS`
    fired_window : "compression" or (start, end) [rad]
        Window of the fired file (default IVC..injection at -9.6 deg). Heat released before
        the stated injection shows in ``pressure_level[...]["polytropic_exponent"]``; an
        earlier window end, e.g. ``(spec IVC, radians(-35))``, keeps the window clear of it.
        The motored file always uses ``"compression"``.

    Returns
    -------
    dict (JSON-serialisable): ``data_dir``, ``quick``, ``cycles``, ``reference`` (see
    :func:`airflow_reference`), ``corrections`` (per gas), ``noise_Pa`` per file,
    ``pressure_level`` per file (cycle-to-cycle drift of the absolute level), ``files``
    (``{file: {"speed_rpm", "window_deg", "variants": {variant: [entry, ...]}}}``, each
    entry as described in the module docstring, with per-cycle ``masses_kg`` /
    ``masses_mg`` for a figure), ``runtime_s``, ``skipped``.

    Raises
    ------
    FileNotFoundError
        When the motored file is absent.
    ValueError
        Unknown configurations or variants, or incomplete ``corrections``.
    RuntimeError
        When the calibration of the corrections fails.
    """
    from tqdm.auto import tqdm

    from ..models.description import load_engine
    from ..estimators.noise import noise_std
    from ..io import read_pressure

    t_start = time.perf_counter()
    data_dir = Path(data_dir) if data_dir is not None else default_data_dir()
    if not (data_dir / FILES["motored"][0]).is_file():
        raise FileNotFoundError(f"measured data not found: {data_dir / FILES['motored'][0]}")
    corrections = _given_corrections(corrections) if corrections is not None else None
    ncyc = cycles if cycles is not None else (10 if quick else None)
    keys = configurations if configurations is not None else (QUICK_CONFIGURATIONS if quick else
                                                              [c["key"] for c in CONFIGURATIONS])
    by_key = {c["key"]: c for c in CONFIGURATIONS}
    unknown = [k for k in keys if k not in by_key]
    if unknown:
        raise ValueError(f"unknown configurations {unknown}; known {list(by_key)}")
    bad_v = [v for v in variants if v not in VARIANTS]
    if bad_v:
        raise ValueError(f"unknown variants {bad_v}; known {VARIANTS}")
    cfgs = [by_key[k] for k in keys]
    spec = load_engine("yanmar-l100v")

    data, skipped = {}, []
    for name, (fname, speed) in FILES.items():
        path = data_dir / fname
        if not path.is_file():
            skipped.append(f"{fname}: absent")
            continue
        d = read_pressure(path)
        if name == "motored" and corrections is None:
            corrections = calibrate_corrections(spec, d)  # on every cycle of the file
        if ncyc is not None:
            d = type(d)(**{**_fields(d), "pressure": d.pressure[:ncyc], "cycle_ids": d.cycle_ids[:ncyc]})
        data[name] = (d, speed)
    reference = airflow_reference(spec)
    ref_kg = reference["air_kg"]

    out_files, noise, level = {}, {}, {}
    tasks = [(f, v, c) for f in data for v in variants for c in cfgs]
    bar = tqdm(tasks, desc="real data", unit="run", disable=not progress)
    cache = {}
    for fname, variant, cfg in bar:
        d, speed = data[fname]
        bar.set_postfix_str(f"{fname} {variant} {cfg['key']}")
        ck = (fname, variant, cfg["gas"])
        if ck not in cache:
            cache[ck] = _prepared(d, spec, variant, cfg["gas"], corrections)
        th, p, sp, applied = cache[ck]
        window = fired_window if fname == "fired" else "compression"
        try:
            res, dt = _run(cfg, th, p, sp, speed, window)
        except ValueError as exc:  # an estimator rejecting the input as a whole
            entry = {"key": cfg["key"], "label": cfg["label"], "method": cfg["method"], "gas": cfg["gas"],
                     "error": str(exc), "flags": ["rejected input"], "n_cycles": p.shape[0], "n_ok": 0}
        else:
            entry = _entry(cfg, res, dt, ref_kg, applied)
        f = out_files.setdefault(fname, {"speed_rpm": speed, "source": str(data_dir / FILES[fname][0]),
                                         "window_deg": _window_deg(spec, window),
                                         "variants": {v: [] for v in variants}})
        f["variants"][variant].append(entry)
    for fname, (d, _) in data.items():
        th = d.theta
        i0, i1 = np.searchsorted(th, spec.valves.intake.closes), np.searchsorted(th, spec.combustion.ignition)
        noise[fname] = _num(np.median([noise_std(row[i0:i1]) for row in d.pressure]))
        ivc = (th >= spec.valves.intake.closes) & (th <= spec.valves.intake.closes + math.radians(4.0))
        bdc = (th >= PEG_WINDOW[0]) & (th <= PEG_WINDOW[1])
        peaks = d.pressure.max(axis=1)
        level[fname] = {"polytropic_exponent": _exponents(d, spec, corrections["variable"]),
                        "p_ivc_mean_Pa": _num(d.pressure[:, ivc].mean()),
                        "p_ivc_std_Pa": _num(d.pressure[:, ivc].mean(axis=1).std(ddof=1)),
                        "p_bdc_std_Pa": _num(d.pressure[:, bdc].mean(axis=1).std(ddof=1)),
                        "peak_mean_Pa": _num(peaks.mean()), "peak_std_Pa": _num(peaks.std(ddof=1))}
    return {"data_dir": str(data_dir), "quick": bool(quick), "cycles": {f: int(d.pressure.shape[0])
                                                                          for f, (d, _) in data.items()},
            "variants": list(variants), "configurations": [c["key"] for c in cfgs],
            "reference": reference, "corrections": corrections,
            "nominal_compression_ratio": spec.geometry.compression_ratio, "noise_Pa": noise,
            "noise_bar": {k: None if v is None else v * 1e-5 for k, v in noise.items()},
            "pressure_level": level, "files": out_files, "prior_temperature_K": _prior_temperature(spec), "skipped": skipped,
            "thresholds": {"overconfident_se_over_scatter": OVERCONFIDENT, "absurd_ratio_to_airflow": list(ABSURD)},
            "runtime_s": time.perf_counter() - t_start}


def _exponents(d, spec, corr):
    """Local polytropic exponent -dln p/dln V (+-3 deg) of the corrected, pegged mean cycle.

    About 1.30-1.36 on a motored compression; a jump before injection means heat release
    (or a model/data problem) inside the compression window.
    """
    from ..physics import geometry as geo
    from ..physics import polytropic
    from ..preprocessing import peg_to_intake, shift_phase

    th, p = shift_phase(d.theta, d.pressure, math.radians(corr["shift_deg"]))
    p, _ = peg_to_intake(th, p, INTAKE_PRESSURE, window=PEG_WINDOW)
    pm = p.mean(axis=0)
    g = spec.geometry
    vol = geo.volume(th, g.bore, g.stroke, g.rod, corr["compression_ratio"])
    deg = np.degrees(th)
    out = {}
    for a in EXPONENT_ANGLES:
        m = (deg > a - 3.0) & (deg < a + 3.0)
        if m.sum() >= 3 and np.all(pm[m] > 0):
            out[f"{a:g}"] = _num(polytropic.exponent(vol[m], pm[m]))
    return out


def _window_deg(spec, window):
    if window == "compression":
        return [math.degrees(spec.valves.intake.closes), math.degrees(spec.combustion.ignition)]
    return [math.degrees(float(window[0])), math.degrees(float(window[1]))]


def _prior_temperature(spec):
    from ..estimators.ideal_gas import ideal_gas_temperature

    return ideal_gas_temperature(spec.boundary.intake_temperature, residual_fraction=0.05,
                                 residual_temperature=spec.boundary.exhaust_temperature)


def _fields(d):
    import dataclasses

    return {f.name: getattr(d, f.name) for f in dataclasses.fields(d)}


# ------------------------------------------------------------------------------ report
def _f(x, fmt="{:.1f}"):
    return "–" if x is None else fmt.format(x)


def _estimator_failures(e):
    """Cycles the estimator itself lost (diverged / not settled); bad input is the data's fault."""
    c = e.get("status_counts") or {}
    return sum(v for k, v in c.items() if k not in ("ok", "bad_input"))


def _credible(result, fname, variants=None):
    """Configurations that pass every check in every variant, most robust first.

    Checks per variant (all of :data:`VARIANTS` run, or ``variants``): no cycle lost by the
    estimator (diverged / not settled; ``bad_input`` cycles are the data's), no absurd mean, mean SE >= OVERCONFIDENT x the
    observed scatter, mean IVC temperature within PLAUSIBLE_TIVC. Ranked by the spread
    of the mean over the variants (sensitivity to the CR / phase / pegging corrections),
    then by the CoV. Closeness to the air-flow mass is *not* a criterion (the reference is
    the fired test's air only, see the module docstring).

    Returns
    -------
    list of (key, spread [-], worst CoV [-], [entries per variant])
    """
    allv = result["files"].get(fname, {}).get("variants", {})
    use = [v for v in (variants or allv) if v in allv]
    out = []
    for key in result["configurations"]:
        es = [e for v in use for e in allv[v] if e["key"] == key]
        if len(es) != len(use) or not es:
            continue
        good = all(_estimator_failures(e) == 0 and e.get("mean_mass_kg") is not None and e.get("cov") is not None
                   and (e.get("se_over_scatter") or 0.0) >= OVERCONFIDENT
                   and not any(fl.startswith(("absurd", "implausible")) for fl in e.get("flags", []))
                   for e in es)
        if good:
            out.append((key, _spread(result, fname, key, use) or 0.0, max(e["cov"] for e in es), es))
    out.sort(key=lambda t: (t[1], t[2]))
    return out


def _spread(result, fname, key, variants=None):
    """Relative range of one configuration's mean over the variants (model sensitivity)."""
    allv = result["files"][fname]["variants"]
    means = [e["mean_mass_kg"] for v in (variants or allv) for e in allv.get(v, [])
             if e["key"] == key and e.get("mean_mass_kg") is not None]
    if len(means) < 2:
        return None
    return (max(means) - min(means)) / np.mean(means)


def real_data_markdown(result) -> str:
    """A report section (markdown): per-file tables and findings computed from the numbers.

    Parameters
    ----------
    result : dict from :func:`real_data_study`

    Returns
    -------
    str
    """
    ref = result["reference"]
    lines = ["## Real measured data: Yanmar L100V", ""]
    lines.append(
        "Estimation windows (IVC to injection unless stated): "
        + ", ".join(f"{f} {v['window_deg'][0]:.1f}..{v['window_deg'][1]:.1f} deg" for f, v in result["files"].items())
        + "; " + ", ".join(f"{f}: {n} cycles" for f, n in result["cycles"].items())
        + (" (quick run)" if result["quick"] else "") + ". Measured noise (median per cycle): "
        + ", ".join(f"{f} {_f(v, '{:.3f}')} bar" for f, v in result["noise_bar"].items()) + ".")
    lines.append("")
    lines.append(
        f"Reference: the measured air flow (fired test, {ref['speed_rpm']} rpm) is "
        f"**{ref['air_mg']:.1f} mg of air per cycle**. The trapped mass also holds residual gas "
        f"(clearance volume at exhaust pressure: ~{ref['residual_fired_mg']:.0f} mg at 700 K fired, "
        f"~{ref['residual_motored_mg']:.0f} mg at 400 K motored) and, fired, {ref['dme_mg']:.1f} mg of DME, so "
        f"a correct estimator should read about {ref['trapped_fired_mg']:.0f} mg (fired) and, if the motored "
        f"test breathed the same air, ~{ref['trapped_motored_mg']:.0f} mg (motored; its air flow is not "
        "stated). `ratio` below is mean / air-flow mass; a trapped-mass estimator should be slightly above 1.")
    lines.append("")
    corr = result["corrections"]
    def _corr(g, c):
        fit = (f", closed-phase RMS {c['rms_Pa'] * 1e-5:.3f} bar over the {c['cycles']}-cycle mean"
               if "rms_Pa" in c else "")
        return f"{g} gas: CR {c['compression_ratio']:.2f}, shift {c['shift_deg']:+.2f} deg ({c['source']}{fit})"

    lines.append(f"Variants: `nominal` = engine file (CR {result['nominal_compression_ratio']:.1f}), data as "
                 "measured; `corrected` = effective CR and TDC shift of the motored calibration ("
                 + "; ".join(_corr(g, c) for g, c in corr.items()) + "); `corrected+pegged` = also pegged per "
                 "cycle to 1.01325 bar at intake BDC (-180..-170 deg).")
    lines.append("")
    for fname, lvl in result["pressure_level"].items():
        lines.append(f"- Absolute level, {fname}: p(IVC..IVC+4 deg) {lvl['p_ivc_mean_Pa'] * 1e-5:.3f} bar, "
                     f"cycle-to-cycle std {lvl['p_ivc_std_Pa'] * 1e-5:.3f} bar (at BDC "
                     f"{lvl['p_bdc_std_Pa'] * 1e-5:.3f} bar), while the peak varies by "
                     f"{lvl['peak_std_Pa'] * 1e-5:.3f} bar of {lvl['peak_mean_Pa'] * 1e-5:.1f} bar: the raw "
                     "pegging drifts from cycle to cycle.")
        ex = lvl.get("polytropic_exponent") or {}
        if ex:
            lines.append(f"- Local polytropic exponent of the corrected, pegged mean {fname} cycle: "
                         + ", ".join(f"{a} deg {_f(n, '{:.2f}')}" for a, n in ex.items()) + ".")
    lines.append("")
    hdr = ("| configuration | variant | ok/N | mean [mg] | CoV [%] | mean SE [mg] | SE/scatter | T_IVC [K] "
           "| ratio | ms/cycle | flags |")
    sep = "|---|---|---|---|---|---|---|---|---|---|---|"
    for fname, f in result["files"].items():
        lines += [f"### {fname} ({f['speed_rpm']} rpm)", "", hdr, sep]
        keys = result["configurations"]
        for key in keys:
            for variant in result["variants"]:
                for e in f["variants"][variant]:
                    if e["key"] != key:
                        continue
                    counts = f"{e['n_ok']}/{e['n_cycles']}"
                    extra = ""
                    if e.get("final_mass_mean_mg") is not None:
                        extra = f" (final value {e['final_mass_mean_mg']:.0f} mg, lambda {e['lam_per_s']:.3g} 1/s)"
                    lines.append(
                        f"| {e['label']}{extra} | {variant} | {counts} | {_f(e.get('mean_mass_mg'))} | "
                        f"{_f(e.get('cov_percent'), '{:.2f}')} | {_f(e.get('mean_se_mg'), '{:.2f}')} | "
                        f"{_f(e.get('se_over_scatter'), '{:.2f}')} | {_f(e.get('mean_temperature_ivc_K'), '{:.0f}')} | "
                        f"{_f(e.get('ratio_to_airflow'), '{:.2f}')} | {_f(e.get('runtime_per_cycle_ms'), '{:.2f}')} | "
                        f"{'; '.join(e.get('flags', [])) or 'ok'} |")
        lines.append("")
    lines += ["### Findings", "", _findings(result), ""]
    return "\n".join(lines)


def _findings(result) -> str:
    ref = result["reference"]["air_kg"]
    parts = []
    for fname, f in result["files"].items():
        fails, overconf, absurd = [], [], []
        for variant, entries in f["variants"].items():
            for e in entries:
                tag = f"{e['label']} ({variant})"
                if _estimator_failures(e):
                    fails.append(f"{tag}: {e['n_ok']}/{e['n_cycles']} ok")
                if "overconfident SE" in e.get("flags", []):
                    overconf.append(f"{tag}: SE {e['mean_se_mg']:.1f} mg vs scatter {e['std_mass_mg']:.1f} mg")
                if "absurd mass" in e.get("flags", []):
                    absurd.append(f"{tag}: {e['mean_mass_mg']:.0f} mg")
        s = [f"**{fname}**:"]
        if fails:
            s.append(f"cycles lost by the estimator (diverged / not settled) in {len(fails)} runs "
                     f"({'; '.join(fails)}).")
        if absurd:
            s.append(f"Absurd means (outside {ABSURD[0]:g}-{ABSURD[1]:g} x the air-flow mass) in {'; '.join(absurd)}.")
        if overconf:
            s.append(f"Overconfident standard errors (mean SE < {OVERCONFIDENT:g} x the observed scatter) in "
                     f"{'; '.join(overconf)}.")
        spreads = []
        for key in result["configurations"]:
            sp = _spread(result, fname, key)
            if sp is not None and sp > 0.1:
                spreads.append(f"{key} {sp * 100:.0f} %")
        if spreads:
            s.append("Means that move by more than 10 % between nominal and corrected model/data (the answer "
                     f"is set by the model error, not the data): {', '.join(spreads)}.")
        ex = result["pressure_level"].get(fname, {}).get("polytropic_exponent") or {}
        late = {a: n for a, n in ex.items() if n is not None and float(a) >= -40.0}
        if late:
            a_max = max(late, key=late.get)
            if late[a_max] > 1.45:
                s.append(f"The local polytropic exponent reaches {late[a_max]:.2f} at {a_max} deg (a motored "
                         "compression stays at 1.30-1.36): heat is released inside the compression window "
                         "before the stated injection, so a compression-only model is wrong at its end.")
        cand = _credible(result, fname)
        if cand:
            key, spread, cov, es = cand[0]
            s.append(f"Most credible by the numbers (no cycle lost, honest SE, plausible T_IVC in every variant; "
                     f"least sensitive to the corrections): {es[0]['label']}: "
                     + ", ".join(f"{v} {e['mean_mass_mg']:.0f} mg ({e['mean_mass_kg'] / ref:.2f} x air flow, "
                                 f"CoV {e['cov_percent']:.2f} %, SE {e['mean_se_mg']:.1f} mg)"
                                 for v, e in zip(result["variants"], es))
                     + f"; spread over the variants {spread * 100:.1f} %. Also passing: "
                     + (", ".join(f"{c[0]} (spread {c[1] * 100:.1f} %)" for c in cand[1:]) or "none") + ".")
        else:
            s.append("No configuration passes every check in every variant (no cycle lost by the estimator, "
                     "honest SE, plausible T_IVC, no absurd mean).")
        corr_v = [v for v in result["variants"] if v != "nominal"]
        cand_c = _credible(result, fname, corr_v) if corr_v else []
        if cand_c:
            means = [e["mean_mass_kg"] for c in cand_c for e in c[3]]
            s.append(f"Passing in the corrected variants ({', '.join(corr_v)}): "
                     + ", ".join(c[3][0]["label"] + " " + " / ".join(f"{e['mean_mass_mg']:.0f}" for e in c[3]) + " mg"
                                 for c in cand_c)
                     + f"; together {min(means) * 1e6:.0f}-{max(means) * 1e6:.0f} mg = "
                     f"{min(means) / ref:.2f}-{max(means) / ref:.2f} x the air-flow mass.")
        elif corr_v:
            s.append("No configuration passes every check in the corrected variants.")
        parts.append(" ".join(s))
    mle_oh = [e for f in result["files"].values() for v in f["variants"].values() for e in v
              if e["key"] in ("mle-oh-c", "mle-oh-v") and e.get("mean_temperature_ivc_K") is not None]
    tp = result.get("prior_temperature_K")
    if mle_oh and tp is not None:
        t = np.mean([e["mean_temperature_ivc_K"] for e in mle_oh])
        head = (f"The MLE with offset+heat and the {PRIOR_STD_K:g} K prior ends at T_IVC ~{t:.0f} K on average "
                f"(prior {tp:.1f} +- {PRIOR_STD_K:g} K)")
        if abs(t - tp) <= PRIOR_STD_K:
            parts.append(head + ": within one prior standard deviation, so that estimate (and its small CoV) is "
                         "mostly the prior's ideal-gas answer with a fitted offset, and its SE mostly the prior's.")
        else:
            parts.append(head + f": {abs(t - tp):.0f} K from the prior, more than its standard deviation, so the "
                         "data moves the temperature (and the mass with it).")
    return "\n\n".join(parts)
