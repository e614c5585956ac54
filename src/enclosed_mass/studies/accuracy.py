r"""How good is each estimate? The Monte Carlo study against the full virtual engine.

Truth is the full-cycle virtual engine (Woschni wall losses, valve flows, residual gas,
temperature-dependent gas by default), never the estimators' own model. Each condition
changes one thing against a base point (3000 rpm, 6 bar IMEP, 0.05 bar noise):

- white pressure noise :math:`\sigma` in {0.01, 0.05, 0.2} bar;
- pegging offset {+-0.05, +-0.2} bar; TDC phase error {+-0.1, +-0.5} deg;
- wall heat transfer scaled +-10 %, wall temperature +-20 K (plant only);
- plant with temperature-dependent properties against estimators with constant cv;
- cycle-to-cycle variation of the burn (Wiebe start and duration);
- an operating map 1000-6000 rpm x 1-12 bar IMEP;
- a realistic combination (0.05 bar noise, +0.1 bar offset, 0.1 deg phase, +10 % heat
  transfer) at mid load.

Every cycle also draws the user's IVC-temperature prior: the true IVC temperature plus a
15 K Gaussian error (what an intake-manifold reading gives), so that the Bayesian
Cramer-Rao bound with that prior is a valid limit of the mean squared error and the
95 % interval coverage is meaningful.

Per estimator and condition: bias, standard deviation, RMSE (relative to the true mass),
the Cramer-Rao bound of the estimator's own information set, RMSE / bound, 95 % interval
coverage (fraction of truths inside mass +- 1.96 standard errors) and runtime per cycle.
Seeds are fixed per condition, so the study reproduces to the last digit whatever the
number of worker processes.
"""

from __future__ import annotations

import dataclasses
import math
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline
from tqdm.auto import tqdm

from ..models import virtual_engine as E
from ..models.closed_model import ModelParameters, closed_model
from ..models.description import EngineSpec, load_engine
from ..estimators.bound import cramer_rao_bound
from .harness import PRIOR_TEMPERATURE_STD, run_cycles
from .metrics import error_figures

__all__ = ["Condition", "StudyEstimator", "ESTIMATORS", "conditions", "run_condition", "run_study",
           "bound_table", "SEED", "PRIOR_TEMPERATURE_STD"]

SEED = 20261212
OFFSET_PRIOR_STD = 0.3e5  # [Pa], the Kalman filters' offset prior
IDEAL_GAS_OFFSET_STD = 0.05e5  # [Pa], the ideal-gas estimate's default pegging uncertainty
RESOLUTION = math.radians(0.2)  # [rad] sampling of the synthetic measurements
IGNITION = math.radians(-15.0)  # [rad] ignition of every study point


@dataclass(frozen=True)
class Condition:
    """One Monte Carlo condition (SI units).

    Attributes
    ----------
    name : str
    group : str, the error source it belongs to ("base", "noise", "offset", ...)
    speed_rpm : float [rpm]
    imep : float [Pa]
    sigma : float [Pa], white pressure noise
    offset : float [Pa], pegging offset added to the measurement
    phase : float [rad], TDC phase error: the sample labelled theta is at theta + phase
    heat_scale : float [-], plant Woschni scale
    wall_delta : float [K], plant wall temperature change
    plant_gas : str
    estimator_gas : str
    burn_variation : bool, cycle-to-cycle Wiebe variation (start 1.5 deg, duration 10 % std)
    """

    name: str
    group: str
    speed_rpm: float = 3000.0
    imep: float = 6e5
    sigma: float = 0.05e5
    offset: float = 0.0
    phase: float = 0.0
    heat_scale: float = 1.0
    wall_delta: float = 0.0
    plant_gas: str = "variable"
    estimator_gas: str = "variable"
    burn_variation: bool = False


@dataclass(frozen=True)
class StudyEstimator:
    """An estimator configuration of the study and its information set for the bound.

    Attributes
    ----------
    name : str
    method : str, estimators.METHODS key
    window : str
    options : dict, passed to ``estimate``
    unknowns : str, information set of the bound ("ideal-gas" = analytic, see :func:`_bound`)
    prior : bool, the bound includes the 15 K IVC-temperature prior
    offset_prior : bool, the bound includes the filters' 0.3 bar offset prior
    """

    name: str
    method: str
    window: str
    options: dict = field(default_factory=dict)
    unknowns: str = "state"
    prior: bool = True
    offset_prior: bool = False


ESTIMATORS = (
    StudyEstimator("hgo", "hgo", "compression", {}, unknowns="state"),
    StudyEstimator("ideal-gas-ivc", "ideal-gas-ivc", "compression", {}, unknowns="ideal-gas"),
    StudyEstimator("ekf", "ekf", "compression", {}, unknowns="offset", offset_prior=True),
    StudyEstimator("ukf", "ukf", "compression", {}, unknowns="offset", offset_prior=True),
    StudyEstimator("mle-compression", "mle", "compression", {"unknowns": "offset+heat"}, unknowns="offset+heat"),
    StudyEstimator("mle-closed", "mle", "closed", {"unknowns": "closed-all"}, unknowns="closed-all"),
)


def conditions(quick: bool = False) -> list[Condition]:
    """The study's conditions; ``quick`` keeps one per main error source."""
    bar, deg = 1e5, math.radians(1.0)
    if quick:
        return [
            Condition("base", "base"),
            Condition("noise 0.2 bar", "noise", sigma=0.2 * bar),
            Condition("offset +0.2 bar", "offset", offset=0.2 * bar),
            Condition("phase +0.5 deg", "phase", phase=0.5 * deg),
            Condition("cv constant in estimators", "gas", estimator_gas="constant"),
            Condition("combined realistic", "combined", offset=0.1 * bar, phase=0.1 * deg, heat_scale=1.1),
        ]
    out = [Condition("base", "base")]
    out += [Condition(f"noise {s:g} bar", "noise", sigma=s * bar) for s in (0.01, 0.2)]
    out += [Condition(f"offset {o:+g} bar", "offset", offset=o * bar) for o in (-0.2, -0.05, 0.05, 0.2)]
    out += [Condition(f"phase {p:+g} deg", "phase", phase=p * deg) for p in (-0.5, -0.1, 0.1, 0.5)]
    out += [Condition(f"heat transfer x{h:g}", "heat", heat_scale=h) for h in (0.9, 1.1)]
    out += [Condition(f"wall {d:+g} K", "wall", wall_delta=d) for d in (-20.0, 20.0)]
    out += [Condition("cv constant in estimators", "gas", estimator_gas="constant"),
            Condition("constant cv plant and estimators", "gas", plant_gas="constant", estimator_gas="constant")]
    out += [Condition("burn variation", "burn", burn_variation=True)]
    out += [Condition(f"map {n:g} rpm {i:g} bar", "map", speed_rpm=n, imep=i * bar)
            for n in (1000.0, 2000.0, 3000.0, 4000.0, 6000.0) for i in (1.0, 6.0, 12.0)]
    out += [Condition(f"combined realistic {n:g} rpm", "combined", speed_rpm=n, offset=0.1 * bar, phase=0.1 * deg,
                      heat_scale=1.1) for n in (2000.0, 3000.0, 4000.0)]
    return out


# ------------------------------------------------------------------------------ truth
def _plant_spec(spec: EngineSpec, cond: Condition) -> EngineSpec:
    ht = spec.heat_transfer
    ht = dataclasses.replace(ht, wall_temperature=ht.wall_temperature + cond.wall_delta,
                             woschni=dataclasses.replace(ht.woschni, scale=ht.woschni.scale * cond.heat_scale))
    return spec.replace(heat_transfer=ht, combustion=dataclasses.replace(spec.combustion, ignition=IGNITION))


def _truth(spec, cond):
    plant = _plant_spec(spec, cond)
    trace, summ = E.solve_operating_point(plant, cond.speed_rpm, cond.imep, ignition=IGNITION,
                                          gas=cond.plant_gas, resolution=RESOLUTION)
    return plant, trace, summ


def _burn_cycle(plant, cond, trace, summ, rng):
    """A cycle whose burn differs (Wiebe start and duration), same trapped charge."""
    cb = plant.combustion
    ign = IGNITION + math.radians(1.5) * rng.standard_normal()
    dur = cb.duration * (1 + 0.1 * rng.standard_normal())
    p = plant.replace(combustion=dataclasses.replace(cb, duration=max(dur, math.radians(10.0)), ignition=ign))
    sel = (trace.theta >= summ.ivc) & (trace.theta <= summ.evo)
    res = E.closed_phase(p, cond.speed_rpm, trace.theta[sel], summ.pressure_ivc, summ.temperature_ivc,
                         residual_fraction=summ.residual_fraction, combustion=True, ignition=ign, gas=cond.plant_gas)
    out = trace.pressure.copy()
    out[sel] = res["pressure"]
    return out


def _measure(theta, p_true, cond, rng):
    """What a sensor gives: phase error, offset and white noise on the true pressure."""
    p = CubicSpline(theta, p_true)(theta + cond.phase) if cond.phase else p_true
    return p + cond.offset + cond.sigma * rng.standard_normal(theta.size)


# ------------------------------------------------------------------------------ bounds
def _model_truth(spec, cond, trace, summ, window_end, gas):
    theta = trace.theta
    sel = (theta >= summ.ivc - 1e-9) & (theta <= window_end + 1e-9)
    cm = closed_model(spec, cond.speed_rpm, theta[sel], gas=gas, residual_fraction=summ.residual_fraction)
    cb = spec.combustion
    par = ModelParameters(mass=summ.trapped_mass, temperature_ivc=summ.temperature_ivc, offset=cond.offset,
                          heat_release=cb.lhv * summ.fuel_mass, ignition=IGNITION, duration=cb.duration,
                          wiebe_m=cb.wiebe_m)
    return cm, par


def _bound(est: StudyEstimator, spec, cond, trace, summ) -> float:
    """Relative Cramer-Rao bound of the estimator's information set [-]."""
    if est.unknowns == "ideal-gas":
        n = int(round(math.radians(4.0) / RESOLUTION)) + 1
        rel_t = PRIOR_TEMPERATURE_STD / summ.temperature_ivc
        # its information: the two priors (temperature, absolute level) and the IVC samples
        return math.sqrt(rel_t**2 + (cond.sigma / math.sqrt(n) / summ.pressure_ivc) ** 2
                         + (IDEAL_GAS_OFFSET_STD / summ.pressure_ivc) ** 2)
    end = spec.valves.exhaust.opens if est.window == "closed" else IGNITION
    gas = cond.estimator_gas
    cm, par = _model_truth(spec, cond, trace, summ, end, gas)
    b = cramer_rao_bound(cm, par, est.unknowns, cond.sigma,
                         prior_temperature_std=PRIOR_TEMPERATURE_STD if est.prior else None,
                         prior_offset_std=OFFSET_PRIOR_STD if est.offset_prior else None)
    return b.relative


# ------------------------------------------------------------------------------ run
def _estimator_spec(spec):
    return spec.replace(combustion=dataclasses.replace(spec.combustion, ignition=IGNITION))


def _options(est, cond):
    """Option fields of ``est`` on ``cond``: the filters and fits get the condition's gas, the
    observer and the ideal-gas estimate their own."""
    if est.method in ("hgo", "ideal-gas-ivc"):
        return dict(est.options)
    return dict(est.options, gas=cond.estimator_gas)


def run_condition(cond: Condition, index: int, n_cycles: int, estimators=ESTIMATORS,
                  engine: str = "paper-si-1.2") -> dict:
    """Monte Carlo of one condition; the seed depends only on ``index``.

    Returns
    -------
    dict with the truth, and per estimator the per-cycle masses [kg], standard errors
    [kg], statuses, the bound [-] and the runtime per cycle [s].
    """
    spec = load_engine(engine)
    try:
        plant, trace, summ = _truth(spec, cond)
    except E.EngineModelError as exc:
        return {"condition": dataclasses.asdict(cond), "skipped": str(exc)}
    est_spec = _estimator_spec(spec)
    rng = np.random.default_rng([SEED, index])
    meas, priors = [], []
    for _ in range(n_cycles):
        p_true = _burn_cycle(plant, cond, trace, summ, rng) if cond.burn_variation else trace.pressure
        meas.append(_measure(trace.theta, p_true, cond, rng))
        priors.append(summ.temperature_ivc + PRIOR_TEMPERATURE_STD * rng.standard_normal())
    out = {"condition": dataclasses.asdict(cond), "true_mass": summ.trapped_mass,
           "temperature_ivc": summ.temperature_ivc, "residual_fraction": summ.residual_fraction,
           "intake_pressure": summ.intake_pressure, "estimators": {}}
    for est in estimators:
        cycles, seconds = run_cycles(est.method, est.window, trace.theta, meas, priors, est_spec, cond.speed_rpm,
                                     prior_temperature_std=PRIOR_TEMPERATURE_STD, **_options(est, cond))
        masses, ses, statuses, finals = [], [], [], []
        for c, msg in cycles:
            if c is None:  # a whole-input rejection (e.g. h*lambda) is a status here
                masses.append(math.nan)
                ses.append(math.nan)
                finals.append(math.nan)
                statuses.append("rejected: " + msg[:80])
                continue
            masses.append(c.mass)
            ses.append(c.standard_error)
            statuses.append(c.status)
            # the observer's last value, even when it never settled (what a user would read)
            finals.append(float(c.diagnostics.get("final_mass", c.mass)))
        runtime = seconds / n_cycles
        try:
            bound = _bound(est, est_spec, cond, trace, summ)
        except ValueError:
            bound = math.nan
        out["estimators"][est.name] = {"mass": masses, "standard_error": ses, "status": statuses,
                                       "final_mass": finals, "bound": bound, "runtime": runtime}
    return out


def metrics(record: dict) -> dict:
    """Bias, std, RMSE, bound, ratio, coverage per estimator of one condition record.

    All relative to the true mass [-] except ``runtime_ms`` [ms] and counts.
    """
    out = {}
    truth = record["true_mass"]
    for name, r in record["estimators"].items():
        m = np.array(r["mass"], dtype=float)
        se = np.array(r["standard_error"], dtype=float)
        ok = np.isfinite(m)
        f = error_figures(m[ok], se[ok], truth, coverage_in_mass=True)
        fin = np.array(r.get("final_mass", r["mass"]), dtype=float)
        fin_err = (fin[np.isfinite(fin)] - truth) / truth
        has_se = ok & np.isfinite(se)
        out[name] = {
            "n": len(m), "n_ok": f.n,
            "bias": f.bias,
            "std": f.std,
            "rmse": f.rms,
            "bound": r["bound"],
            "ratio": f.rms / r["bound"] if r["bound"] and np.isfinite(r["bound"]) and f.n else math.nan,
            "coverage": f.coverage,
            "mean_standard_error": float(np.mean(se[has_se]) / truth) if has_se.any() else math.nan,
            "runtime_ms": 1e3 * r["runtime"],
            "rmse_final_value": float(np.sqrt(np.mean(fin_err**2))) if fin_err.size else math.nan,
            "statuses": {s: r["status"].count(s) for s in sorted(set(r["status"]))},
        }
    return out


def bound_table(engine: str = "paper-si-1.2", speed_rpm: float = 3000.0, p_ivc: float = 0.6e5,
                t_ivc: float = 340.0, sigma: float = 0.05e5, resolution: float = math.radians(0.1)) -> list[dict]:
    """Cramer-Rao bounds per information set, window, gas and prior (the issue's table).

    Parameters
    ----------
    engine : str
    speed_rpm : float [rpm]
    p_ivc : float [Pa]
    t_ivc : float [K]
    sigma : float [Pa]
    resolution : float [rad]

    Returns
    -------
    list of dict rows with ``relative`` bounds [-]
    """
    spec = _estimator_spec(load_engine(engine))
    rows = []
    for window in ("compression", "closed"):
        end = IGNITION if window == "compression" else spec.valves.exhaust.opens
        th = np.arange(spec.valves.intake.closes, end + 1e-9, resolution)
        for gas in ("constant", "variable"):
            cm = closed_model(spec, speed_rpm, th, gas=gas, residual_fraction=0.05)
            m = cm.mass_from_state(p_ivc, t_ivc)
            cb = spec.combustion
            q = cb.lhv * m * 0.95 / (1 + cb.afr_stoich * cb.air_fuel_equivalence)
            par = ModelParameters(mass=m, temperature_ivc=t_ivc, heat_release=q if window == "closed" else 0.0,
                                  ignition=IGNITION, duration=cb.duration, wiebe_m=cb.wiebe_m)
            sets = ["state", "offset", "offset+heat", "offset+heat+cv"] + (["closed-all"] if window == "closed" else [])
            for s in sets:
                row = {"window": window, "gas": gas, "unknowns": s}
                row["relative"] = cramer_rao_bound(cm, par, s, sigma).relative
                row["relative_with_prior"] = cramer_rao_bound(cm, par, s, sigma,
                                                              prior_temperature_std=PRIOR_TEMPERATURE_STD).relative
                rows.append(row)
    return rows


def _worker(args):
    cond, index, n_cycles = args
    return index, run_condition(cond, index, n_cycles)


def run_study(quick: bool = False, *, n_cycles: int | None = None, workers: int = 2, progress: bool = True) -> dict:
    """Run every condition and return the raw records, the metrics and the bound table.

    Parameters
    ----------
    quick : bool, a few conditions and cycles (under a minute)
    n_cycles : int, optional, cycles per condition (default 6 quick, 40 full)
    workers : int, processes (1 = in this process)
    progress : bool

    Returns
    -------
    dict: ``conditions`` (records with ``metrics``), ``bounds``, ``settings``
    """
    conds = conditions(quick)
    n = n_cycles or (6 if quick else 40)
    jobs = [(c, i, n) for i, c in enumerate(conds)]
    records: list = [None] * len(jobs)
    bar = tqdm(total=len(jobs), desc="study conditions", disable=not progress, unit="cond")
    if workers > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            for i, rec in pool.map(_worker, jobs):
                records[i] = rec
                bar.update()
    else:
        for job in jobs:
            i, rec = _worker(job)
            records[i] = rec
            bar.update()
    bar.close()
    for rec in records:
        if "skipped" not in rec:
            rec["metrics"] = metrics(rec)
    return {
        "settings": {"quick": quick, "cycles_per_condition": n, "seed": SEED, "resolution_deg": math.degrees(RESOLUTION),
                     "ignition_deg": math.degrees(IGNITION), "prior_temperature_std_K": PRIOR_TEMPERATURE_STD,
                     "estimators": [dataclasses.asdict(e) for e in ESTIMATORS]},
        "bounds": bound_table(),
        "conditions": records,
    }


# ------------------------------------------------------------------------------ report
def _pct(x, digits=2):
    return "-" if x is None or not np.isfinite(x) else f"{100 * x:.{digits}f}"


def _num(x, digits=2):
    return "-" if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


def check_targets(study: dict, default: str = "mle-closed") -> dict:
    """The issue's targets, computed from the study.

    - each estimator's RMSE within 1.2x of its own bound (per condition);
    - the default estimator under 3 % RMS in the realistic combined conditions;
    - 95 % interval coverage between 90 % and 98 %.
    """
    out = {}
    recs = [r for r in study["conditions"] if "metrics" in r]
    names = list(recs[0]["metrics"]) if recs else []
    for name in names:
        ratios = np.array([r["metrics"][name]["ratio"] for r in recs], dtype=float)
        cover = np.array([r["metrics"][name]["coverage"] for r in recs], dtype=float)
        fin = np.isfinite(ratios)
        fc = np.isfinite(cover)
        out[name] = {
            "conditions_with_estimates": int(fin.sum()),
            "within_1.2x_bound": int(np.sum(ratios[fin] <= 1.2)),
            "median_ratio": float(np.median(ratios[fin])) if fin.any() else math.nan,
            "coverage_in_90_98": int(np.sum((cover[fc] >= 0.90) & (cover[fc] <= 0.98))),
            "coverage_median": float(np.median(cover[fc])) if fc.any() else math.nan,
        }
    comb = [r for r in recs if r["condition"]["group"] == "combined"]
    if comb and default in names:
        rm = [r["metrics"][default]["rmse"] for r in comb]
        out["combined_default"] = {"estimator": default, "rmse": rm, "max_rmse": float(np.nanmax(rm)),
                                   "meets_3pct": bool(np.nanmax(rm) < 0.03)}
    return out


def rank_estimators(study: dict) -> list[tuple[str, float]]:
    """Estimators ordered by their median RMSE over all conditions (NaN = no estimate)."""
    recs = [r for r in study["conditions"] if "metrics" in r]
    names = list(recs[0]["metrics"]) if recs else []
    score = []
    for n in names:
        v = np.array([r["metrics"][n]["rmse"] for r in recs], dtype=float)
        frac_ok = np.mean([r["metrics"][n]["n_ok"] / max(r["metrics"][n]["n"], 1) for r in recs])
        med = float(np.median(v[np.isfinite(v)])) if np.isfinite(v).any() and frac_ok > 0.5 else math.inf
        score.append((n, med))
    return sorted(score, key=lambda t: t[1])


def report_markdown(study: dict, real: dict | None = None, real_md: str | None = None) -> str:
    """The benchmark report (markdown) from :func:`run_study`'s result."""
    s = study["settings"]
    lines = ["# enclosed-mass benchmark: how good is each trapped-mass estimate?", ""]
    lines += [f"Truth: the full virtual engine (`paper-si-1.2`, Woschni, valve flows, residual gas; "
              f"temperature-dependent gas unless stated), ignition {s['ignition_deg']:g} deg, sampling "
              f"{s['resolution_deg']:g} deg, {s['cycles_per_condition']} cycles per condition, seed {s['seed']}"
              f"{' (quick run)' if s['quick'] else ''}. Every cycle draws the user's IVC-temperature prior "
              f"(truth + N(0, {s['prior_temperature_std_K']:g} K)). Errors are relative to the true trapped mass.", ""]
    lines += ["## The limit: Cramer-Rao bounds per information set", "",
              "3000 rpm, p_IVC 0.6 bar, T_IVC 340 K, sigma 0.05 bar, 0.1 deg sampling; relative standard deviation "
              "of the mass. The state (mass, IVC temperature) is always unknown; the information set adds nuisance "
              "unknowns.", "",
              "| window | gas | unknowns | bound [%] | with 15 K prior [%] |", "|---|---|---|---:|---:|"]
    for b in study["bounds"]:
        lines.append(f"| {b['window']} | {b['gas']} | {b['unknowns']} | {_pct(b['relative'], 1)} | "
                     f"{_pct(b['relative_with_prior'], 1)} |")
    lines += ["", "## Estimators per condition", "",
              "RMSE / bound uses the bound of the estimator's own information set (hgo: state, no prior; "
              "ideal-gas-ivc: the 15 K prior, its 0.05 bar pegging uncertainty and the IVC samples (the pegging error is not drawn per cycle, so where the offset is 0 its RMSE can fall below that bound); ekf, ukf: offset with 0.3 bar and 15 K priors; "
              "mle-compression: offset + heat-transfer scale, 15 K prior; mle-closed: offset, heat-transfer "
              "scale, heat release, Wiebe start, duration, exponent, 15 K prior). Coverage: fraction of truths "
              "inside the reported 95 % interval. hgo reports no standard error; its 'final' column is the "
              "observer's value at IT even when it never settled.", "",
              "| condition | estimator | ok | bias [%] | std [%] | RMSE [%] | bound [%] | RMSE/bound | coverage [%] "
              "| mean SE [%] | final-value RMSE [%] | ms/cycle |",
              "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for rec in study["conditions"]:
        c = rec["condition"]
        if "metrics" not in rec:
            lines.append(f"| {c['name']} | (skipped: {rec.get('skipped', '')[:60]}) |||||||||||")
            continue
        for name, m in rec["metrics"].items():
            lines.append(f"| {c['name']} | {name} | {m['n_ok']}/{m['n']} | {_pct(m['bias'])} | {_pct(m['std'])} | "
                         f"{_pct(m['rmse'])} | {_pct(m['bound'])} | {_num(m['ratio'])} | {_pct(m['coverage'], 0)} | "
                         f"{_pct(m['mean_standard_error'])} | {_pct(m['rmse_final_value'])} | "
                         f"{_num(m['runtime_ms'], 1)} |")
    ranking = rank_estimators(study)
    best = ranking[0][0] if ranking else "-"
    targets = check_targets(study, default=best)
    lines += ["", "## Targets", "",
              "| estimator | conditions with estimates | RMSE within 1.2x bound | median RMSE/bound | "
              "coverage in 90-98 % | median coverage [%] |", "|---|---:|---:|---:|---:|---:|"]
    for name, t in targets.items():
        if name == "combined_default":
            continue
        lines.append(f"| {name} | {t['conditions_with_estimates']} | {t['within_1.2x_bound']} | "
                     f"{_num(t['median_ratio'])} | {t['coverage_in_90_98']} | {_pct(t['coverage_median'], 0)} |")
    if "combined_default" in targets:
        cd = targets["combined_default"]
        lines += ["", f"Realistic combined errors (0.05 bar noise, +0.1 bar offset, 0.1 deg phase, heat transfer "
                      f"+10 %), estimator `{cd['estimator']}`: RMSE "
                      + ", ".join(_pct(x) for x in cd["rmse"]) + f" % (target < 3 %: "
                      f"{'met' if cd['meets_3pct'] else 'not met'})."]
    lines += ["", "## Which estimator", "",
              "Median RMSE over all conditions (estimators with estimates for at least half the cycles):", ""]
    lines += [f"{i + 1}. `{n}`: {_pct(v)} %" for i, (n, v) in enumerate(ranking)]
    lines += ["", "## Figures", "", "- `noise.png`: RMSE against noise with each bound",
              "- `sensitivity.png`: RMSE per error source", "- `map.png`: RMSE over the operating map"]
    lines += ["", "## Real measured data", ""]
    if real_md:
        lines.append(real_md)
    else:
        lines.append("Not run: " + (real or {}).get("skipped", "the measured data folder is absent."))
    return "\n".join(lines) + "\n"


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return None if not np.isfinite(x) else float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    return x


def write_report(out_dir, *, quick: bool = False, workers: int = 2, progress: bool = True,
                 data_dir=None) -> dict:
    """Run the study (and the real-data section when the data is there); write the report.

    Writes ``report.md``, ``results.json`` and ``noise.png``, ``sensitivity.png``,
    ``map.png`` (the map only in the full study) into ``out_dir``.

    Returns
    -------
    dict, the content of results.json
    """
    import json
    from pathlib import Path

    from . import figures
    from .realdata import default_data_dir, real_data_markdown, real_data_study

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    study = run_study(quick, workers=workers, progress=progress)
    real, real_md = None, None
    if data_dir is None:
        data_dir = default_data_dir()
    if Path(data_dir).is_dir():
        try:
            real = real_data_study(data_dir, quick=quick, progress=progress)
            real_md = real_data_markdown(real)
        except RuntimeError as exc:  # a failed calibration: the report says so, the study above is kept
            real = {"skipped": f"real-data study failed: {exc}"}
    else:
        real = {"skipped": f"measured data folder {data_dir} is absent"}
    study["targets"] = check_targets(study, default=(rank_estimators(study) or [("-", 0)])[0][0])
    study["ranking"] = rank_estimators(study)
    study["real_data"] = real
    from ..output_files import atomic_write_text

    atomic_write_text(out / "report.md", report_markdown(study, real, real_md))
    atomic_write_text(out / "results.json", json.dumps(_jsonable(study), indent=1))
    figures.plot_study_noise(study, out / "noise.png")
    figures.plot_study_sensitivity(study, out / "sensitivity.png")
    if any(r["condition"]["group"] == "map" for r in study["conditions"]):
        figures.plot_study_map(study, out / "map.png")
    return study
