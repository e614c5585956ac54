r"""Mismatch bench: the estimators on pressure from an independent plant, with a user's engine file.

Issue 8, item 1. The traces come from :mod:`enclosed_mass.studies.plants` (Cantera propane-air
charge with residual gas, Hohenberg or Annand wall heat, crevice, blow-by, a double-Wiebe burn: no
code or equation shared with the estimators), made to look like exported data by
:mod:`enclosed_mass.studies.plants.sensor`. The estimators get the built-in engine file
``paper-si-1.2`` whose geometry and timing equal the plant's nominal values; each condition then
gets one thing a user's file or data gets a little wrong, at its declared size:

* compression ratio +-0.5 (the plant's differs from the file's 9.8), TDC phase +-0.5 deg,
  gamma level +-2 % (the file's constant cv against the plant's Cantera gas), wall temperature
  +-50 K (plant), IVC-temperature prior +-15 K, pegging offset +-0.1 bar, heat-transfer law
  (Annand instead of Hohenberg in the plant), blow-by;
* data shapes: 1 deg resolution, mean cycle of 10 cycles with cycle-to-cycle burn variation
  (and, to separate its lower noise, white noise at the mean cycle's level 0.016 bar), a
  5-point moving average, a causal 2nd-order Butterworth at 5 kHz, data that start at IVC;
* all mismatches at once, and a small speed x load map (1500 rpm 3 bar, 2000 rpm 9 bar,
  4500 rpm 6 bar).

"gas matched" means the file's constant r and cv are the plant's IVC-composition R and the mean
Cantera cv over the compression stroke; "built-in gas" keeps the file's 287 / 820 J/(kg K);
"file gas variable" switches the file to the library's NASA-polynomial gas (iso-octane, not the
plant's propane). Every other condition uses the matched file.
Each cycle has its own noise and its own IVC-temperature prior, drawn as
truth + bias + N(0, 15 K) (the prior's stated standard deviation is 15 K).

Per condition and method over N cycles: bias, RMS [%] (ok cycles), median standard error [%],
95 % interval coverage, confident wrong numbers (status ok, |error| > 10 % and > 3 standard
errors), status counts, and the Cramer-Rao bound of the method's information set on that data
grid (evaluated with the estimators' closed model at the plant's true state: the limit of the
estimator's own model, not a plant).

Every estimator call goes through :func:`run_estimator`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..closed_model import ModelParameters, closed_model
from ..engine_file import load_engine
from ..estimators import EstimateOptions, cramer_rao_bound, estimate
from ..estimators.options import EXTRA_OPTIONS
from .accuracy import StudyEstimator, _jsonable
from .plants import PlantParameters, make_charge, sensor, simulate_closed_cycle

__all__ = ["MismatchCondition", "BenchMethod", "METHODS", "conditions", "run_estimator", "condition_traces",
           "run_condition", "run_mismatch_bench", "meets_target", "bench_targets", "default_bench_method",
           "target_summary", "targets_markdown", "metrics", "report_markdown", "SEED"]

SEED = 20261215
ENGINE = "paper-si-1.2"
PRIOR_TEMPERATURE_STD = 15.0  # [K], stated to the estimators and drawn in the bench
OFFSET_PRIOR_STD = 0.3e5  # [Pa], the Kalman filters' default offset prior (for their bound)
IDEAL_GAS_OFFSET_STD = 0.05e5  # [Pa], the ideal-gas estimate's default level uncertainty
PLANT_RESOLUTION = math.radians(0.1)  # [rad], plant output grid
DATA_RESOLUTION = math.radians(0.5)  # [rad], nominal export
DATA_RANGE = (math.radians(-180.0), math.radians(180.0))  # [rad], nominal export range
ADC_LSB = 250e5 / 2**16  # [Pa], 16-bit over 0..250 bar
CREVICE_VOLUME = 0.5e-6  # [m3], about 1.5 % of the clearance volume
BLOWBY_AREA = 0.2e-6  # [m2], C_d A: about 1 % of the charge lost by EVO at mid load
WRONG = 0.10  # a confident wrong number: |error| > 10 % ...
WRONG_SIGMAS = 3.0  # ... and > 3 standard errors
_DEG = math.pi / 180.0
_COMMON_FIELDS = {f.name for f in dataclasses.fields(EstimateOptions) if f.name != "extra"}


@dataclass(frozen=True)
class MismatchCondition:
    """One bench condition: operating point, plant changes, engine-file changes, data shape.

    Attributes
    ----------
    name, group : str
    speed_rpm : float [rpm]; imep : float [Pa], closed-phase IMEP target of the plant
    sigma : float [Pa], white noise per sample
    plant : tuple of (field, value), PlantParameters overrides
    file_gas : "matched", "builtin" or "variable" (the library's NASA-polynomial gas); gamma_scale : float [-], file gamma / matched gamma
    phase : float [rad], TDC phase error of the data; offset : float [Pa], pegging error
    prior_bias : float [K], bias of the IVC-temperature prior
    resolution : float [rad]; mean_cycles : int (1: single cycles)
    moving_average : int points (0: none); butterworth_hz : float [Hz] (0: none)
    start_at_ivc : bool, the export begins exactly at IVC
    """

    name: str
    group: str
    speed_rpm: float = 3000.0
    imep: float = 6e5
    sigma: float = 0.05e5
    plant: tuple = ()
    file_gas: str = "matched"
    gamma_scale: float = 1.0
    phase: float = 0.0
    offset: float = 0.0
    prior_bias: float = 0.0
    resolution: float = DATA_RESOLUTION
    mean_cycles: int = 1
    moving_average: int = 0
    butterworth_hz: float = 0.0
    start_at_ivc: bool = False


#: an estimator configuration and the information set of its bound (the accuracy study's)
BenchMethod = StudyEstimator


METHODS = (
    BenchMethod("mle-compression", "mle", "compression", {"unknowns": "offset+heat"}, "offset+heat"),
    BenchMethod("mle-closed", "mle", "closed", {"unknowns": "closed-all"}, "closed-all"),
    BenchMethod("ekf", "ekf", "compression", {}, "offset", offset_prior=True),
    BenchMethod("ukf", "ukf", "compression", {}, "offset", offset_prior=True),
    BenchMethod("ideal-gas-ivc", "ideal-gas-ivc", "compression", {}, "ideal-gas"),
    BenchMethod("hgo", "hgo", "compression", {}, "state", prior=False),
)


def conditions(quick: bool = False) -> list[MismatchCondition]:
    """The bench's conditions (``quick``: one per main kind, for tests and a first look)."""
    bar, deg = 1e5, _DEG
    if quick:
        return [
            MismatchCondition("nominal, gas matched", "nominal"),
            MismatchCondition("nominal, built-in gas", "nominal", file_gas="builtin"),
            MismatchCondition("CR file -0.5 (plant 10.3)", "compression ratio", plant=(("compression_ratio", 10.3),)),
            MismatchCondition("TDC phase +0.5 deg", "phase", phase=0.5 * deg),
            MismatchCondition("moving average 5 pt", "data shape", moving_average=5),
            MismatchCondition("starts at IVC, 1 deg", "data shape", resolution=1.0 * deg, start_at_ivc=True),
        ]
    out = [MismatchCondition("nominal, gas matched", "nominal"),
           MismatchCondition("nominal, built-in gas", "nominal", file_gas="builtin"),
           MismatchCondition("nominal, file gas variable (NASA iso-octane)", "nominal", file_gas="variable")]
    out += [MismatchCondition(f"CR file {-d:+g} (plant {9.8 + d:g})", "compression ratio",
                              plant=(("compression_ratio", 9.8 + d),)) for d in (0.5, -0.5)]
    out += [MismatchCondition(f"TDC phase {p:+g} deg", "phase", phase=p * deg) for p in (0.5, -0.5)]
    out += [MismatchCondition(f"gamma {g:+g} %", "gamma", gamma_scale=1 + g / 100) for g in (2.0, -2.0)]
    out += [MismatchCondition(f"wall {d:+g} K (plant)", "wall temperature", plant=(("wall_temperature", 400.0 + d),))
            for d in (50.0, -50.0)]
    out += [MismatchCondition(f"T prior {d:+g} K", "temperature prior", prior_bias=d) for d in (15.0, -15.0)]
    out += [MismatchCondition(f"pegging {o:+g} bar", "pegging", offset=o * bar) for o in (0.1, -0.1)]
    out += [MismatchCondition("heat law Annand (plant)", "heat transfer", plant=(("heat_law", "annand"),)),
            MismatchCondition("blow-by 0.2 mm2", "blow-by", plant=(("blowby_area", BLOWBY_AREA),))]
    out += [MismatchCondition("1 deg resolution", "data shape", resolution=1.0 * deg),
            MismatchCondition("mean of 10 cycles (CCV)", "data shape", mean_cycles=10),
            MismatchCondition("noise 0.016 bar (white, the mean cycle's level)", "noise", sigma=0.05 * bar / math.sqrt(10)),
            MismatchCondition("moving average 5 pt", "data shape", moving_average=5),
            MismatchCondition("Butterworth 5 kHz", "data shape", butterworth_hz=5000.0),
            MismatchCondition("starts at IVC, 1 deg", "data shape", resolution=1.0 * deg, start_at_ivc=True)]
    out += [MismatchCondition("all at once", "combined", plant=(("compression_ratio", 10.3), ("heat_law", "annand"),
                                                                ("wall_temperature", 450.0),
                                                                ("blowby_area", BLOWBY_AREA)),
                              gamma_scale=1.02, phase=0.5 * deg, offset=0.1 * bar, prior_bias=15.0,
                              resolution=1.0 * deg)]
    out += [MismatchCondition(f"map {n:g} rpm {i:g} bar", "map", speed_rpm=n, imep=i * bar)
            for n, i in ((1500.0, 3.0), (2000.0, 9.0), (4500.0, 6.0))]
    return out


# ------------------------------------------------------------------------------ estimators
def run_estimator(method, window, theta, pressure, spec, speed_rpm, *, prior_temperature=None,
                  prior_temperature_std=PRIOR_TEMPERATURE_STD, **fields):
    """The bench's ONLY call into the estimators (adapt here when their options change).

    Builds one :class:`~enclosed_mass.estimators.EstimateOptions` (common fields and the
    method's ``extra``) and calls :func:`~enclosed_mass.estimators.estimate` with it.

    Parameters
    ----------
    method : str, an ``estimators.METHODS`` key; window : str
    theta : array (n,) [rad]; pressure : array (cycles, n) or (n,) [Pa]
    spec : EngineSpec; speed_rpm : float [rpm]
    prior_temperature, prior_temperature_std : float [K], the IVC-temperature prior (hgo: its
        start temperature; it has no prior std)
    **fields : further option fields: common ones (``sigma``, ``gas``, ...) or the method's
        ``extra`` (e.g. ``unknowns`` for mle)

    Returns
    -------
    list of (CycleEstimate or None, error message or ""): one per cycle; an exception of the
    whole call gives (None, message) for every cycle.
    """
    p = np.atleast_2d(np.asarray(pressure, dtype=float))
    try:
        common = {k: fields.pop(k) for k in list(fields) if k in _COMMON_FIELDS}
        if method != "hgo":
            common["prior_temperature_std"] = prior_temperature_std
        if method != "ideal-gas-ivc":  # it uses the samples right after IVC: no window
            common["window"] = window
        opts = EstimateOptions(prior_temperature=prior_temperature, extra=EXTRA_OPTIONS[method](**fields), **common)
        res = estimate((theta, p), spec, speed_rpm, method=method, options=opts)
        return [(c, "") for c in res]
    except Exception as exc:  # the bench records it: "every estimator gives a number or a status"
        return [(None, f"{type(exc).__name__}: {exc}")] * p.shape[0]


# ------------------------------------------------------------------------------ plant and data
def _base_plant(speed_rpm: float) -> PlantParameters:
    spec = load_engine(ENGINE)
    g, v = spec.geometry, spec.valves
    return PlantParameters(bore=g.bore, stroke=g.stroke, rod=g.rod, compression_ratio=g.compression_ratio,
                           ivc=v.intake.closes, evo=v.exhaust.opens, speed_rpm=speed_rpm,
                           wall_temperature=spec.heat_transfer.wall_temperature,
                           burn_start=spec.combustion.ignition, crevice_volume=CREVICE_VOLUME)


@lru_cache(maxsize=64)
def _plant(params: PlantParameters):
    return simulate_closed_cycle(params, resolution=PLANT_RESOLUTION)


@lru_cache(maxsize=16)
def nominal_plant(speed_rpm: float, imep: float) -> PlantParameters:
    """Nominal plant whose IVC pressure gives the closed-phase IMEP ``imep`` [Pa] (secant steps)."""
    base = _base_plant(speed_rpm)
    p0 = 0.55e5 * imep / 5.7e5
    pr = dataclasses.replace(base, pressure_ivc=p0)
    for _ in range(3):
        r = _plant(pr)
        if abs(r.imep_closed / imep - 1) < 0.01:
            break
        pr = dataclasses.replace(pr, pressure_ivc=pr.pressure_ivc * imep / r.imep_closed)
    return pr


def matched_gas(params: PlantParameters) -> tuple[float, float]:
    """(r [J/(kg K)], cv [J/(kg K)]) a constant-property file would need to match the plant:
    R of the IVC composition and the mean Cantera cv over the compression stroke."""
    res = _plant(params)
    ch = make_charge(params.fuel, params.equivalence_ratio, params.mechanism)
    sel = res.theta <= params.burn_start
    cvs = [ch.properties(float(t), params.residual_fraction)[1] for t in res.temperature[sel][::10]]
    return ch.gas_constant(params.residual_fraction), float(np.mean(cvs))


def file_spec(cond: MismatchCondition, nominal: PlantParameters):
    """The engine file the estimators get for this condition."""
    spec = load_engine(ENGINE)
    if cond.file_gas == "variable":
        return spec.replace(gas=dataclasses.replace(spec.gas, model="variable"))
    if cond.file_gas == "builtin":
        r, cv = spec.gas.r, spec.gas.cv
    else:
        r, cv = matched_gas(nominal)
    gamma = (1 + r / cv) * cond.gamma_scale
    return spec.replace(gas=dataclasses.replace(spec.gas, model="constant", r=r, cv=r / (gamma - 1)))


def _ccv_plant(pr: PlantParameters, rng) -> PlantParameters:
    return dataclasses.replace(pr, burn_start=pr.burn_start + 1.5 * _DEG * rng.standard_normal(),
                               burn_duration=pr.burn_duration * (1 + 0.08 * rng.standard_normal()))


def _export(res, cond: MismatchCondition, rng, n_cycles: int):
    """Noisy exported cycles of one exact plant trace: (theta [rad], pressure (n_cycles, n) [Pa])."""
    th_f, p_f = sensor.extend_outside_closed_phase(res.theta, res.pressure, DATA_RANGE[0], DATA_RANGE[1],
                                                   PLANT_RESOLUTION)
    if cond.phase:
        p_f = sensor.tdc_phase_error(th_f, p_f, cond.phase)
    th, p = sensor.resample(th_f, p_f, cond.resolution)
    p = sensor.white_noise(np.broadcast_to(p, (n_cycles, p.size)), cond.sigma, rng)
    if cond.butterworth_hz:
        p = sensor.butterworth_lowpass(p, cond.butterworth_hz, 6.0 * cond.speed_rpm / math.degrees(cond.resolution))
    p = sensor.pegging_offset(sensor.quantise(p, ADC_LSB), cond.offset)
    return th, p


def condition_traces(cond: MismatchCondition, n_cycles: int, seed: int):
    """Bench traces of one condition.

    Returns
    -------
    dict with theta [rad], pressure (n_cycles, n) [Pa], truth (trapped mass [kg]),
    temperature_ivc [K], priors (n_cycles,) [K], spec, plant (PlantParameters), sigma_eff [Pa],
    imep [Pa], heat_release [J]
    """
    rng = np.random.default_rng(seed)
    nominal = nominal_plant(cond.speed_rpm, cond.imep)
    pr = dataclasses.replace(nominal, **dict(cond.plant)) if cond.plant else nominal
    res = _plant(pr)
    if cond.mean_cycles > 1:
        variants = [_plant(_ccv_plant(pr, np.random.default_rng(seed + 1000 + k))) for k in range(cond.mean_cycles)]
        rows = []
        for _ in range(n_cycles):
            cyc = [_export(v, cond, rng, 1)[1][0] for v in variants]
            rows.append(sensor.mean_cycle(np.array(cyc)))
        th = _export(res, cond, rng, 1)[0]
        p = np.array(rows)
    else:
        th, p = _export(res, cond, rng, n_cycles)
    if cond.moving_average:
        p = sensor.moving_average(p, cond.moving_average)
    if cond.start_at_ivc:
        th, p = sensor.start_at(th, p, pr.ivc)
    priors = res.temperature_ivc + cond.prior_bias + PRIOR_TEMPERATURE_STD * rng.standard_normal(n_cycles)
    return dict(theta=th, pressure=p, truth=res.trapped_mass, temperature_ivc=res.temperature_ivc, priors=priors,
                spec=file_spec(cond, nominal), plant=pr, sigma_eff=cond.sigma / math.sqrt(cond.mean_cycles),
                imep=res.imep_closed, heat_release=res.heat_release_total)


# ------------------------------------------------------------------------------ bound
def method_bound(m: BenchMethod, tr: dict, cond: MismatchCondition) -> float:
    """Relative Cramer-Rao bound [-] of the method's information set on this condition's grid
    (white noise of ``sigma_eff``; the filters' correlation is not in it)."""
    spec, th, pr = tr["spec"], tr["theta"], tr["plant"]
    if m.unknowns == "ideal-gas":
        n = int(round(math.radians(4.0) / cond.resolution)) + 1
        p_ivc = float(np.interp(pr.ivc, th, tr["pressure"][0]))
        return math.sqrt((PRIOR_TEMPERATURE_STD / tr["temperature_ivc"]) ** 2
                         + (tr["sigma_eff"] / math.sqrt(n) / p_ivc) ** 2 + (IDEAL_GAS_OFFSET_STD / p_ivc) ** 2)
    end = spec.valves.exhaust.opens if m.window == "closed" else spec.combustion.ignition
    sel = (th >= spec.valves.intake.closes - 1e-9) & (th <= end + 1e-9)
    try:
        cm = closed_model(spec, cond.speed_rpm, th[sel])
        par = ModelParameters(mass=tr["truth"], temperature_ivc=tr["temperature_ivc"], offset=cond.offset,
                              heat_release=tr["heat_release"] if m.window == "closed" else 0.0,
                              ignition=pr.burn_start, duration=pr.burn_duration, wiebe_m=2.0)
        b = cramer_rao_bound(cm, par, m.unknowns, tr["sigma_eff"],
                             prior_temperature_std=PRIOR_TEMPERATURE_STD if m.prior else None,
                             prior_offset_std=OFFSET_PRIOR_STD if m.offset_prior else None)
        return float(b.relative)
    except ValueError:
        return math.nan


# ------------------------------------------------------------------------------ run
def metrics(truth: float, cycles: list) -> dict:
    """Bench figures of one method on one condition from (CycleEstimate or None, error) pairs."""
    status, err, se = {}, [], []
    for c, msg in cycles:
        key = "exception" if c is None else c.status
        status[key] = status.get(key, 0) + 1
        if c is not None and c.ok:
            err.append(c.mass / truth - 1)
            se.append(c.standard_error / truth)
    e, s = np.array(err), np.array(se)
    finite_se = np.isfinite(s)
    out = dict(n=len(cycles), n_ok=int(e.size), status=status)
    out["bias"] = float(e.mean()) if e.size else math.nan
    out["rms"] = float(np.sqrt(np.mean(e**2))) if e.size else math.nan
    out["median_se"] = float(np.median(s[finite_se])) if finite_se.any() else math.nan
    out["coverage"] = float(np.mean(np.abs(e[finite_se]) <= 1.96 * s[finite_se])) if finite_se.any() else math.nan
    wrong = (np.abs(e) > WRONG) & (~finite_se | (np.abs(e) > WRONG_SIGMAS * np.where(finite_se, s, 0.0)))
    out["confident_wrong"] = int(np.sum(wrong & finite_se))
    out["wrong_without_se"] = int(np.sum(wrong & ~finite_se))
    out["without_reason"] = int(sum(1 for c, _ in cycles if c is None or (not c.ok and not c.message)))
    out["exceptions"] = sorted({msg for c, msg in cycles if c is None})
    out["errors"] = [float(x) for x in e]  # relative, ok cycles, in cycle order
    out["standard_errors"] = [float(x) for x in s]
    return out


TARGET_RMS = 0.05  # [-] default per-cycle RMS at mid load, every mismatch at its declared size
TARGET_RMS_MATCHED = 0.03  # [-] ... when the gas description matches
TARGET_BOUND_FACTOR = 1.2  # or within 1.2x the bound where the bound itself exceeds 4 %
TARGET_BOUND_ABOVE = 0.04
TARGET_COVERAGE = (0.90, 0.98)
ZERO_WRONG_METHODS = ("mle-compression", "mle-closed", "ideal-gas-ivc")  # the targets' "mle, ideal-gas"
MID_LOAD = (3000.0, 6e5)  # [rpm], [Pa]


def meets_target(r: dict, rms_limit: float = TARGET_RMS) -> bool:
    """Issue 8's per-condition target: RMS <= ``rms_limit`` (or <= 1.2 x the bound where the bound
    exceeds 4 %), coverage 90-98 %, no confident wrong number, a number on every cycle."""
    def num(x):
        return math.nan if x is None else float(x)

    rms, coverage, bound = num(r["rms"]), num(r["coverage"]), num(r["bound"])
    if not (math.isfinite(rms) and math.isfinite(coverage)) or r["n_ok"] < r["n"]:
        return False
    bound = bound if math.isfinite(bound) else 0.0
    limit = max(rms_limit, TARGET_BOUND_FACTOR * bound) if bound > TARGET_BOUND_ABOVE else rms_limit
    lo, hi = TARGET_COVERAGE
    return bool(rms <= limit and lo <= coverage <= hi and r["confident_wrong"] == 0)


def default_bench_method(methods=METHODS) -> str:
    """Name of the bench configuration that is the library's default (method and window)."""
    from ..estimators import DEFAULT_METHOD

    window = EstimateOptions().window
    for m in methods:
        if m.method == DEFAULT_METHOD and (m.window == window or m.method == "ideal-gas-ivc"):
            return m.name
    return DEFAULT_METHOD


def bench_targets(result: dict) -> list[dict]:
    """Issue 8's targets checked on a bench result, one row per (target, method).

    Rows: ``target`` (text), ``method``, ``value`` (text), ``met`` (bool). The default's
    per-condition target counts the mid-load conditions (3000 rpm, 6 bar: every mismatch at its
    declared size), the map points are reported beside it; "gas matched" is the nominal
    matched-gas condition; zero confident wrong numbers is required of mle (both windows) and
    ideal-gas-ivc and reported for every method; every method must give a number or a status
    with a reason on every trace; the default must give a number on every trace that starts at
    IVC at 1 deg.
    """
    recs = result["records"]
    names = list(recs[0]["methods"]) if recs else []
    default = default_bench_method()
    rows = []

    def mid(rec):
        c = rec["condition"]
        return c["speed_rpm"] == MID_LOAD[0] and c["imep"] == MID_LOAD[1]

    if default in names:
        mids = [rec for rec in recs if mid(rec)]
        met = [meets_target(rec["methods"][default]) for rec in mids]
        rows.append(dict(target="default at mid load: RMS <= 5 % (or <= 1.2x a bound > 4 %), coverage 90-98 %, "
                                "no CWN, a number on every cycle (per condition)", method=default,
                         value=f"{sum(met)}/{len(met)} conditions", met=bool(met) and all(met)))
        maps = [rec for rec in recs if not mid(rec)]
        if maps:
            mm = [meets_target(rec["methods"][default]) for rec in maps]
            rows.append(dict(target="default on the speed x load map (reported, not a target)", method=default,
                             value=f"{sum(mm)}/{len(mm)} conditions", met=None))
        matched = [rec for rec in recs if rec["condition"]["name"] == "nominal, gas matched"]
        for rec in matched:
            r = rec["methods"][default]
            rows.append(dict(target="default with the gas description matched: RMS <= 3 %, coverage 90-98 %",
                             method=default, value=f"RMS {_pct(r['rms'])} %, coverage {_pct(r['coverage'], 0)} %",
                             met=meets_target(r, TARGET_RMS_MATCHED)))
        starts = [rec for rec in recs if rec["condition"]["start_at_ivc"]]
        for rec in starts:
            r = rec["methods"][default]
            rows.append(dict(target="default gives a number on traces that start at IVC at 1 deg", method=default,
                             value=f"{r['n_ok']}/{r['n']} cycles", met=r["n_ok"] == r["n"]))
    for name in names:
        rs = [rec["methods"][name] for rec in recs]
        cwn = sum(r["confident_wrong"] for r in rs)
        rows.append(dict(target="zero confident wrong numbers on the whole bench", method=name, value=str(cwn),
                         met=(cwn == 0) if name in ZERO_WRONG_METHODS else None))
    for name in names:
        rs = [rec["methods"][name] for rec in recs]
        bad = sum(r.get("without_reason", 0) for r in rs)
        rows.append(dict(target="a number or a status with a reason on every trace", method=name,
                         value=f"{bad} traces without", met=bad == 0))
    return rows


def run_condition(cond: MismatchCondition, n_cycles: int, seed: int, methods=METHODS) -> dict:
    """Every method on the traces of one condition; returns its record (JSON-able)."""
    tr = condition_traces(cond, n_cycles, seed)
    rec = dict(condition=dataclasses.asdict(cond), truth_mg=tr["truth"] * 1e6, temperature_ivc_K=tr["temperature_ivc"],
               imep_closed_bar=tr["imep"] / 1e5, file_r=tr["spec"].gas.r, file_cv=tr["spec"].gas.cv, methods={})
    for m in methods:
        t0 = time.perf_counter()
        cycles = []
        for i in range(n_cycles):
            cycles += run_estimator(m.method, m.window, tr["theta"], tr["pressure"][i], tr["spec"], cond.speed_rpm,
                                    prior_temperature=float(tr["priors"][i]),
                                    prior_temperature_std=PRIOR_TEMPERATURE_STD, **m.options)
        r = metrics(tr["truth"], cycles)
        r["bound"] = method_bound(m, tr, cond)
        r["seconds"] = time.perf_counter() - t0
        rec["methods"][m.name] = r
    return rec


def run_mismatch_bench(out_dir, quick: bool = False, *, n_cycles: int | None = None, seed: int = SEED,
                       progress: bool = True) -> dict:
    """Run the bench, write ``report.md`` and ``results.json`` into ``out_dir``; return the results.

    Parameters
    ----------
    out_dir : path, created if missing
    quick : bool, the reduced condition set and 3 cycles (well under a minute)
    n_cycles : int, optional, cycles per condition (default 3 quick, 40 full)
    seed : int
    progress : bool, print one line per condition
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    n = n_cycles or (3 if quick else 40)
    t0 = time.perf_counter()
    records = []
    for k, cond in enumerate(conditions(quick)):
        rec = run_condition(cond, n, seed + 7919 * k)
        records.append(rec)
        if progress:
            print(f"[{k + 1}/{len(conditions(quick))}] {cond.name}: " + ", ".join(
                f"{name} {_pct(r['rms'])}" for name, r in rec["methods"].items()), flush=True)
    result = dict(quick=quick, n_cycles=n, seed=seed, engine=ENGINE, seconds=time.perf_counter() - t0,
                  plant="studies.plants.closed_cycle (Cantera gri30, C3H8/air, phi 1, residual 0.08, T_ivc 330 K, "
                        "Hohenberg, crevice 0.5 cm3, double Wiebe)", records=records)
    (out / "results.json").write_text(json.dumps(_jsonable(result), indent=1))
    (out / "report.md").write_text(report_markdown(result))
    return result


# ------------------------------------------------------------------------------ report
def _pct(x, digits=1):
    return "-" if x is None or not np.isfinite(x) else f"{100 * x:.{digits}f}"


def _status_text(status: dict) -> str:
    return " ".join(f"{k}:{v}" for k, v in sorted(status.items()))


def report_markdown(result: dict) -> str:
    """The bench's markdown report: one table row per condition and method."""
    lines = ["# Mismatch bench (independent plant, user's engine file)", "",
             f"{'quick' if result['quick'] else 'full'} run, {result['n_cycles']} cycles per condition, seed "
             f"{result['seed']}, engine file `{result['engine']}`, {result['seconds']:.0f} s.", "",
             f"Plant: {result['plant']}. Noise 0.05 bar per sample unless stated; each cycle's IVC-temperature prior "
             "is truth + bias + N(0, 15 K). Errors are relative to the true trapped mass; RMS and bias over ok "
             "cycles; coverage = share of ok cycles within 1.96 standard errors; CWN = confident wrong numbers "
             "(ok, |error| > 10 % and > 3 standard errors); CRB = Cramer-Rao bound of the method's information "
             "set (its own model, priors included) on the condition's grid.", "",
             "| condition | truth mg | IMEP bar | method | bias % | RMS % | CRB % | median SE % | coverage % | CWN | target | statuses |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for rec in result["records"]:
        c = rec["condition"]
        for name, r in rec["methods"].items():
            lines.append(f"| {c['name']} | {rec['truth_mg']:.1f} | {rec['imep_closed_bar']:.2f} | {name} | "
                         f"{_pct(r['bias'])} | {_pct(r['rms'])} | {_pct(r['bound'])} | {_pct(r['median_se'], 2)} | "
                         f"{_pct(r['coverage'], 0)} | {r['confident_wrong']} | {'met' if meets_target(r) else 'no'} | "
                         f"{_status_text(r['status'])} |")
    lines += ["", "## Summary per method", "",
              "| method | target met | RMS <= 5 % | coverage 90-98 % | median RMS % | confident wrong numbers | "
              "wrong > 10 % without SE | cycles without a number |",
              "|---|---|---|---|---|---|---|---|"]
    names = list(result["records"][0]["methods"]) if result["records"] else []
    for name in names:
        rs = [rec["methods"][name] for rec in result["records"]]
        rms_ok = sum(1 for r in rs if np.isfinite(r["rms"]) and r["rms"] <= 0.05)
        cov_ok = sum(1 for r in rs if np.isfinite(r["coverage"]) and 0.90 <= r["coverage"] <= 0.98)
        met = sum(1 for r in rs if meets_target(r))
        rms = [r["rms"] for r in rs if np.isfinite(r["rms"])]
        lines.append(f"| {name} | {met}/{len(rs)} | {rms_ok}/{len(rs)} | {cov_ok}/{len(rs)} | "
                     f"{_pct(float(np.median(rms))) if rms else '-'} | {sum(r['confident_wrong'] for r in rs)} | "
                     f"{sum(r['wrong_without_se'] for r in rs)} | "
                     f"{sum(r['n'] - r['n_ok'] for r in rs)}/{sum(r['n'] for r in rs)} |")
    lines += ["", targets_markdown(result)]
    exc = {m for rec in result["records"] for r in rec["methods"].values() for m in r["exceptions"]}
    if exc:
        lines += ["", "Exceptions raised by estimators (cycle counted as 'exception'):", ""]
        lines += [f"- {m}" for m in sorted(exc)]
    return "\n".join(lines) + "\n"


def target_summary(result: dict) -> str:
    """One line: how many of issue 8's targets the bench result meets."""
    judged = [t for t in bench_targets(result) if t["met"] is not None]
    return (f"Summary: {sum(t['met'] for t in judged)} of {len(judged)} targets met "
            f"(default `{default_bench_method()}`, {'quick' if result['quick'] else 'full'} bench)")


def targets_markdown(result: dict, level: int = 2) -> str:
    """Issue 8's targets as a markdown section (table and summary line)."""
    lines = ["#" * level + " Issue 8 targets", "", "| target | method | measured | met |", "|---|---|---|---|"]
    lines += [f"| {t['target']} | {t['method']} | {t['value']} | "
              f"{'-' if t['met'] is None else ('yes' if t['met'] else 'NO')} |" for t in bench_targets(result)]
    lines += ["", f"**{target_summary(result)}**; '-' rows are reported, not targets.", ""]
    return "\n".join(lines)


