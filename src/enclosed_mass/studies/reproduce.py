r"""Reproduce the paper's Section V (Figs. 1, 3-8) on the built-in virtual engine, honestly.

The paper's two cases (PAPER-NOTES item 7) are run on the built-in ``paper-si-1.2``
engine:

* Case 1: N = 2000 rpm, net IMEP = 10 bar, IT = 355 CA (paper convention) = -5 deg;
* Case 2: N = 4000 rpm, net IMEP = 1.02 bar, IT = 335 CA = -25 deg.

Each case is simulated with several *plant* configurations while the observer stays the
same (constant r, cv, the reduced wall-loss law eq. 8 with the engine file's calibrated
k1, k0):

``matched``
    Plant with the reduced wall-loss law and constant gas properties: over the closed
    phase the plant *is* the observer's model. This is what the paper's Figs. 3-8 show.
``woschni``
    Plant with Woschni's wall losses (constant gas): wall-loss model mismatch.
``variable-reduced``
    Plant with temperature-dependent gas properties (NASA-7), reduced wall-loss law:
    cv(T) mismatch only.
``variable-woschni``
    Plant with temperature-dependent gas and Woschni: both mismatches.

For each plant the observer (:func:`enclosed_mass.estimators.hgo.hgo_estimate`, RK4 at
the data resolution) runs on the plant pressure over two windows: ``"compression"``
(IVC..IT, no heat release) and ``"closed"`` (IVC..EVO, with the plant's Wiebe
heat-release rate as the known input). Reported per case and configuration:

* the true trapped mass of the plant (mass at IVC);
* the observer's per-sample estimate at IT (last sample of the compression window) and
  just before EVO (last sample of the closed window before EVO), and their errors;
* the settling angle: the first angle after which the per-sample estimate stays within
  1 % of the **true** mass up to the window end, in CAD after IVC and in ms
  (:math:`t = \Delta\theta_{CAD} / (6 N)`), computed, never copied (PAPER-NOTES item 6);
  None when it never settles there;
* the estimator's own result (its mass, status and self-referenced settled angle, see
  :func:`~enclosed_mass.estimators.hgo.hgo_estimate`);
* :math:`\lambda` [1/s], :math:`K_0`, :math:`h\lambda`.

:func:`reproduce_paper` writes the figures, ``summary.json`` and ``summary.md`` and
returns the summary dict.

References
----------
The paper, Section V and Figs. 1, 3-8; PAPER-NOTES items 6, 7 and "What the numbers say".
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from ..physics import geometry as geo
from . import figures as report_figures
from ..models.virtual_engine import solve_operating_point
from ..models.description import load_engine
from ..estimators.hgo import default_gain, default_lambda, hgo_estimate

__all__ = [
    "PaperCase",
    "Configuration",
    "CASES",
    "CONFIGURATIONS",
    "MATCHED",
    "TARGET_ERROR",
    "reproduce_paper",
    "settling_index",
    "cad_to_ms",
]

#: Accuracy target of the matched configuration [-] (|mass error| before IT).
TARGET_ERROR = 0.01
#: Band used for the settling angle relative to the true mass [-].
SETTLE_BAND = 0.01


@dataclass(frozen=True)
class PaperCase:
    """One of the paper's simulation cases.

    Attributes
    ----------
    key : str
        ``"case1"`` or ``"case2"`` (prefix of the figure files).
    speed_rpm : float [rpm]
    imep : float [Pa], net IMEP target
    ignition_paper_deg : float [deg], ignition timing in the paper's 0..720 convention
    figures : tuple of int
        The paper's figure numbers (pressure, temperature, mass).
    """

    key: str
    speed_rpm: float
    imep: float
    ignition_paper_deg: float
    figures: tuple[int, int, int]

    @property
    def ignition(self) -> float:
        """Ignition timing [rad], firing TDC at 0 (paper CA - 360 deg)."""
        return math.radians(self.ignition_paper_deg - 360.0)

    @property
    def label(self) -> str:
        return (f"{self.key.replace('case', 'Case ')}: N = {self.speed_rpm:g} rpm, "
                f"IMEP = {self.imep * 1e-5:g} bar, IT = {self.ignition_paper_deg:g} CA")


@dataclass(frozen=True)
class Configuration:
    """A plant configuration (the observer never changes).

    Attributes
    ----------
    key : str
    heat_transfer : {"reduced", "woschni"}, plant wall-loss law
    gas : {"constant", "variable"}, plant gas properties
    description : str
    """

    key: str
    heat_transfer: str
    gas: str
    description: str


CASES = (
    PaperCase("case1", 2000.0, 10.0e5, 355.0, (3, 4, 5)),
    PaperCase("case2", 4000.0, 1.02e5, 335.0, (6, 7, 8)),
)
MATCHED = "matched"
CONFIGURATIONS = (
    Configuration(MATCHED, "reduced", "constant",
                  "plant = observer model (reduced wall losses, constant cv)"),
    Configuration("woschni", "woschni", "constant",
                  "plant with Woschni wall losses (constant cv)"),
    Configuration("variable-reduced", "reduced", "variable",
                  "plant with cv(T) (NASA-7), reduced wall losses"),
    Configuration("variable-woschni", "woschni", "variable",
                  "plant with cv(T) (NASA-7) and Woschni wall losses"),
)
_CASE_BY_KEY = {c.key: c for c in CASES}
_CONF_BY_KEY = {c.key: c for c in CONFIGURATIONS}


def cad_to_ms(cad, speed_rpm):
    """Crank-angle span [CAD] to time [ms] at ``speed_rpm``: :math:`1000\\,\\Delta\\theta/(6N)`."""
    return float(cad) / (6.0 * float(speed_rpm)) * 1000.0


def settling_index(mass, true_mass, band=SETTLE_BAND):
    r"""First index after which the estimate stays within ``band`` of the true mass.

    .. math:: k = \min\{k : |\hat m_j / m - 1| \le \text{band}\ \forall j \ge k\}

    Non-finite samples count as outside the band.

    Parameters
    ----------
    mass : array (n,) [kg], per-sample estimate
    true_mass : float [kg]
    band : float [-]

    Returns
    -------
    int or None
        None when the last sample is outside the band (never settled).
    """
    mass = np.asarray(mass, dtype=float)
    with np.errstate(invalid="ignore"):
        out = ~(np.abs(mass / true_mass - 1.0) <= band)
    if mass.size == 0 or out[-1]:
        return None
    idx = np.flatnonzero(out)
    return int(idx[-1] + 1) if idx.size else 0


def _f(x):
    """JSON-safe float (None for NaN/inf)."""
    if x is None:
        return None
    x = float(x)
    if not math.isfinite(x):
        return None
    return x


def _last_before(theta, angle):
    """Index of the last sample strictly before ``angle``."""
    return int(np.searchsorted(theta, angle - 1e-9, side="left")) - 1


def _settling(theta, mass, true_mass, speed_rpm):
    k = settling_index(mass, true_mass)
    if k is None:
        return {"settling_cad": None, "settling_ms": None}
    cad = math.degrees(theta[k] - theta[0])
    return {"settling_cad": _f(cad), "settling_ms": _f(cad_to_ms(cad, speed_rpm))}


def _estimator_result(res, ivc, true_mass, speed_rpm):
    c = res.cycles[0]
    out = {"status": c.status, "mass_mg": _f(c.mass * 1e6),
           "error_pct": _f((c.mass / true_mass - 1.0) * 100.0)}
    if math.isfinite(c.settled_angle):
        cad = math.degrees(c.settled_angle - ivc)
        out["settled_cad_after_ivc"] = _f(cad)
        out["settled_ms"] = _f(cad_to_ms(cad, speed_rpm))
    else:
        out["settled_cad_after_ivc"] = None
        out["settled_ms"] = None
    out["final_mass_mg"] = _f(c.diagnostics.get("final_mass", math.nan) * 1e6)
    return out


def _run_point(spec, case: PaperCase, conf: Configuration, resolution, lam):
    """Simulate one plant and run the observer over both windows."""
    trace, summ = solve_operating_point(
        spec, case.speed_rpm, case.imep, ignition=case.ignition,
        heat_transfer=conf.heat_transfer, gas=conf.gas, resolution=resolution,
    )
    # the observer reads IVC, IT, EVO from the spec: give it this case's ignition
    spec_it = dataclasses.replace(spec, combustion=dataclasses.replace(spec.combustion,
                                                                       ignition=case.ignition))
    ivc, evo = spec.valves.intake.closes, spec.valves.exhaust.opens
    if abs(summ.ivc - ivc) > 1e-9 or abs(summ.evo - evo) > 1e-9:
        raise RuntimeError("engine summary IVC/EVO differ from the engine file's valve timing")
    lam_c = default_lambda(resolution, case.speed_rpm) if lam is None else float(lam)
    comp = hgo_estimate(trace.theta, trace.pressure, spec_it, case.speed_rpm,
                        window="compression", lam=lam_c, configuration="paper")
    closed = hgo_estimate(trace.theta, trace.pressure, spec_it, case.speed_rpm,
                          window="closed", lam=lam_c, heat_release_rate=trace.heat_release_rate,
                          configuration="paper")
    m_true = summ.trapped_mass
    th_c, m_c = comp.traces["theta"], comp.traces["mass"][0]
    th_l, m_l = closed.traces["theta"], closed.traces["mass"][0]
    i_evo = _last_before(th_l, evo)
    m_it = m_c[-1]
    m_evo = m_l[i_evo]
    # plant mass over the closed phase (no blow-by: should be the trapped mass)
    sel = (trace.theta >= ivc) & (trace.theta <= evo)
    plant_drift = float(np.max(np.abs(trace.mass[sel] / m_true - 1.0)))
    row = {
        "case": case.key,
        "configuration": conf.key,
        "description": conf.description,
        "plant": {"heat_transfer": conf.heat_transfer, "gas": conf.gas},
        "observer": {"heat_transfer": "reduced (eq. 8)", "gas": "constant",
                     "r_J_per_kgK": spec.gas.r, "cv_J_per_kgK": spec.gas.cv,
                     "k1_m_per_K": spec.heat_transfer.k1, "k0_m_per_K": spec.heat_transfer.k0,
                     "T0_K": spec.boundary.intake_temperature},
        "speed_rpm": case.speed_rpm,
        "imep_target_bar": case.imep * 1e-5,
        "imep_net_bar": _f(summ.imep_net * 1e-5),
        "intake_pressure_bar": _f(summ.intake_pressure * 1e-5),
        "true_mass_mg": _f(m_true * 1e6),
        "plant_closed_mass_drift_pct": _f(plant_drift * 100.0),
        "mass_at_it_mg": _f(m_it * 1e6),
        "error_at_it_pct": _f((m_it / m_true - 1.0) * 100.0),
        "mass_before_evo_mg": _f(m_evo * 1e6),
        "error_before_evo_pct": _f((m_evo / m_true - 1.0) * 100.0),
        "before_evo_deg": _f(math.degrees(th_l[i_evo])),
        "compression": _settling(th_c, m_c, m_true, case.speed_rpm),
        "closed": _settling(th_l[: i_evo + 1], m_l[: i_evo + 1], m_true, case.speed_rpm),
        "estimator": {
            "compression": _estimator_result(comp, ivc, m_true, case.speed_rpm),
            "closed": _estimator_result(closed, ivc, m_true, case.speed_rpm),
        },
        "flagged_samples_closed": int(np.count_nonzero(closed.traces["flag"][0] != 0)),
        "lambda_per_s": _f(comp.parameters["lam"]),
        "K0": [float(k) for k in comp.parameters["gain"]],
        "h_lambda": _f(comp.parameters["step_lambda"]),
        "status": {"compression": comp.cycles[0].status, "closed": closed.cycles[0].status},
    }
    row["meets_target_at_it"] = bool(row["error_at_it_pct"] is not None
                                     and abs(row["error_at_it_pct"]) < TARGET_ERROR * 100)
    row["meets_target_before_evo"] = bool(row["error_before_evo_pct"] is not None
                                          and abs(row["error_before_evo_pct"]) < TARGET_ERROR * 100)
    data = {"trace": trace, "summary": summ, "theta": th_l, "mass": m_l,
            "temperature": closed.traces["temperature"][0]}
    return row, data


# --------------------------------------------------------------------------- figures
def _figures(out: Path, spec, runs, case_keys) -> list[str]:
    g = spec.geometry
    ivc, evo = spec.valves.intake.closes, spec.valves.exhaust.opens
    names = []
    fig1 = []
    for ck in case_keys:
        case = _CASE_BY_KEY[ck]
        events = {"IVC": ivc, "IT": case.ignition, "EVO": evo}
        m = runs[(ck, MATCHED)]
        tr, th, mhat, That = m["trace"], m["theta"], m["mass"], m["temperature"]
        vol = geo.volume(th, g.bore, g.stroke, g.rod, g.compression_ratio)
        phat = mhat * spec.gas.r * That / vol  # = zhat1, the observer's pressure
        fp, ft, fm = case.figures
        for q, true, est, fig in (("pressure", tr.pressure, phat, fp),
                                  ("temperature", tr.temperature, That, ft)):
            name = f"{ck}_{q}.png"
            report_figures.plot_observer_quantity(
                tr.theta, true, th, est, events, out / name, quantity=q,
                title=f"Fig. {fig}-like. {case.label}: cylinder {q} (matched plant)",
            )
            names.append(name)
        name = f"{ck}_mass.png"
        report_figures.plot_mass_estimate(
            tr.theta, tr.mass, th, mhat, events, out / name,
            title=f"Fig. {fm}-like. {case.label}: cylinder mass estimation (matched plant)",
        )
        names.append(name)
        errors = {}
        for conf in CONFIGURATIONS:
            r = runs.get((ck, conf.key))
            if r is None:
                continue
            errors[f"{conf.key}: {conf.description}"] = r["mass"] / r["summary"].trapped_mass - 1.0
        name = f"{ck}_mass_error.png"
        report_figures.plot_mass_error(th, errors, events, out / name,
                              title=f"{case.label}: observer mass error per plant configuration")
        names.append(name)
        lines = []
        w = runs.get((ck, "woschni"))
        if w is not None:
            lines.append(("Woschni wall losses", w["trace"].theta, w["trace"].pressure, "-"))
        lines.append(("reduced wall losses (matched plant)", tr.theta, tr.pressure,
                      "--" if lines else "-"))
        fig1.append({"label": case.label, "events": events, "lines": lines,
                     "legend_title": "virtual engine, constant cv"})
    name = "fig1_pressure.png"
    report_figures.plot_pressure_cases(fig1, out / name,
                              title="Fig. 1-like: cylinder pressure of the virtual engine")
    names.append(name)
    return names


# --------------------------------------------------------------------------- summary text
def _fmt(x, spec="+.2f", none="n/a"):
    return none if x is None else format(x, spec)


def _markdown(summary) -> str:
    rows = summary["rows"]
    lines = [
        "# Reproduction of the paper's Section V (Figs. 1, 3-8)",
        "",
        f"Engine `{summary['engine']}` (`{summary['engine_source']}`), resolution {summary['resolution_deg']:g} CAD, observer "
        "RK4 with constant r, cv and the reduced wall-loss law (calibrated k1 = "
        f"{summary['observer']['k1_m_per_K']:.4g} m/K, k0 = {summary['observer']['k0_m_per_K']:.4g} m/K), "
        f"T0 = {summary['observer']['T0_K']:g} K. Errors are per-sample observer estimate vs the "
        "plant's trapped mass. Settling: first angle after which the estimate stays within 1 % of "
        "the true mass (compression window IVC..IT); 'n/s' = never within 1 %. "
        "Estimator mass and status: what `hgo_estimate` itself returns (mean over its "
        "self-referenced settled span; '-' = no number, with the status saying why) for the "
        "compression (IVC..IT) / closed (IVC..EVO) window.",
        "",
        "| case | configuration | plant (wall loss, gas) | true mass [mg] | est. at IT [mg] | "
        "error at IT [%] | est. before EVO [mg] | error before EVO [%] | settling [CAD after IVC] | "
        "settling [ms] | estimator mass, compr. / closed [mg] | lambda [1/s] | K0 | h*lambda | status |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|---|",
    ]
    for r in rows:
        s = r["compression"]
        lines.append(
            f"| {r['case']} | {r['configuration']} | {r['plant']['heat_transfer']}, {r['plant']['gas']} "
            f"| {_fmt(r['true_mass_mg'], '.2f')} | {_fmt(r['mass_at_it_mg'], '.2f')} "
            f"| {_fmt(r['error_at_it_pct'], '+.3f')} | {_fmt(r['mass_before_evo_mg'], '.2f')} "
            f"| {_fmt(r['error_before_evo_pct'], '+.3f')} | {_fmt(s['settling_cad'], '.1f', 'n/s')} "
            f"| {_fmt(s['settling_ms'], '.3f', 'n/s')} "
            f"| {_fmt(r['estimator']['compression']['mass_mg'], '.2f', '-')} / "
            f"{_fmt(r['estimator']['closed']['mass_mg'], '.2f', '-')} | {r['lambda_per_s']:.4g} "
            f"| [{r['K0'][0]:.4g}, {r['K0'][1]:.4g}] | {r['h_lambda']:.3f} "
            f"| {r['status']['compression']} / {r['status']['closed']} |"
        )
    lines += ["", "## What this shows", "", _conclusions(summary), ""]
    lines += ["## Figures", ""] + [f"- `{f}`" for f in summary["figures"]] + [""]
    return "\n".join(lines)


def _conclusions(summary) -> str:
    rows = summary["rows"]
    by = {(r["case"], r["configuration"]): r for r in rows}
    cases = summary["cases_run"]
    parts = []
    matched = [by[(c, MATCHED)] for c in cases if (c, MATCHED) in by]
    if matched:
        ok = all(r["meets_target_at_it"] for r in matched)
        errs = ", ".join(f"{r['case']} {_fmt(r['error_at_it_pct'], '+.3g')} %" for r in matched)
        sett = ", ".join(
            f"{r['case']} {_fmt(r['compression']['settling_cad'], '.1f', 'n/s')} CAD = "
            f"{_fmt(r['compression']['settling_ms'], '.3f', 'n/s')} ms" for r in matched)
        evo = ", ".join(f"{r['case']} {_fmt(r['error_before_evo_pct'], '+.3g')} %" for r in matched)
        parts.append(
            f"With the matched plant (the observer's model is exact over the closed phase) the "
            f"error at IT is {errs}: the < 1 % target is {'met in every case' if ok else 'NOT met in every case'}. "
            f"The estimate enters and stays in the 1 % band {sett} after IVC, and with the Wiebe "
            f"heat release as input it holds through combustion (before EVO: {evo})."
        )
    honest = [r for r in rows if r["configuration"] != MATCHED]
    if honest:
        meet = [f"{r['case']}/{r['configuration']}" for r in honest if r["meets_target_at_it"]]
        worst = max(honest, key=lambda r: abs(r["error_at_it_pct"]) if r["error_at_it_pct"] is not None else math.inf)
        items = "; ".join(
            f"{r['case']}/{r['configuration']}: {_fmt(r['error_at_it_pct'], '+.1f')} % at IT, "
            f"{_fmt(r['error_before_evo_pct'], '+.1f')} % before EVO" for r in honest)
        parts.append(
            f"With an honest plant and the unchanged observer the errors are {items}. "
            + (f"Only {', '.join(meet)} meet(s) 1 % at IT. " if meet else "None of them meets 1 % at IT. ")
            + f"The largest error at IT is {_fmt(worst['error_at_it_pct'], '+.1f')} % "
            f"({worst['case']}/{worst['configuration']}). Before ignition the mass reaches the pressure "
            "only through the wall-loss term, so a small model mismatch in the pressure rate becomes a "
            "large mass error; the matched result measures the numerics, not the method's accuracy "
            "on a real engine."
        )
    return "\n\n".join(parts)


# --------------------------------------------------------------------------- entry point
def reproduce_paper(out_dir, *, resolution_deg: float = 0.1, lam: float | None = None,
                    progress: bool = True, cases: Sequence[str] | None = None,
                    honest_cases: Sequence[str] | None = None, figures: bool = True,
                    engine: str = "paper-si-1.2") -> dict:
    r"""Run the paper's Section V cases, write figures and summaries, return the summary.

    Parameters
    ----------
    out_dir : str or Path
        Output folder (created if missing). Written: ``summary.json``, ``summary.md`` and,
        with ``figures``, ``case1_pressure.png``, ``case1_temperature.png``,
        ``case1_mass.png``, ``case1_mass_error.png`` (likewise ``case2_*``) and
        ``fig1_pressure.png``.
    resolution_deg : float [deg]
        Crank-angle resolution of the virtual engine and of the observer; must divide 720.
    lam : float [1/s] or None
        Observer :math:`\lambda` for every case; default
        :func:`~enclosed_mass.estimators.hgo.default_lambda` per case (speed, resolution).
        :math:`h\lambda \le 0.5` is enforced by the observer (ValueError otherwise).
    progress : bool
        Show a tqdm progress bar over the operating points.
    cases : sequence of {"case1", "case2"} or None
        Cases to run (default both).
    honest_cases : sequence of str or None
        Cases for which the honest (mismatched) configurations run as well; default all of
        ``cases``; ``()`` runs only the matched configuration.
    figures : bool
        Write the PNG figures.
    engine : str or Path
        Engine (built-in name or TOML file, e.g. one written by ``enclosed-mass calibrate``);
        the paper's is ``"paper-si-1.2"``. The observer takes its k1, k0 from it.

    Returns
    -------
    dict
        JSON-compatible summary: ``engine`` (its name), ``engine_source`` (the name or path
        given), ``resolution_deg``, ``observer``,
        ``cases`` (per case: speed, IMEP, ignition in both conventions, IVC, EVO) and
        ``results`` (``results[case][configuration]`` = a row, also listed flat in
        ``rows``), ``checks`` (matched target met per case), ``figures``, ``conclusions``.
        Row keys: ``true_mass_mg``, ``mass_at_it_mg``, ``error_at_it_pct``,
        ``mass_before_evo_mg``, ``error_before_evo_pct``, ``compression`` /
        ``closed`` (``settling_cad``, ``settling_ms``), ``estimator``, ``lambda_per_s``,
        ``K0``, ``h_lambda``, ``status``, ``meets_target_at_it``, ...
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    case_keys = [c.key for c in CASES] if cases is None else list(cases)
    for ck in case_keys:
        if ck not in _CASE_BY_KEY:
            raise ValueError(f"unknown case {ck!r}; expected one of {sorted(_CASE_BY_KEY)}")
    honest_keys = case_keys if honest_cases is None else list(honest_cases)
    for ck in honest_keys:
        if ck not in case_keys:
            raise ValueError(f"honest case {ck!r} is not among the cases run {case_keys}")
    resolution = math.radians(resolution_deg)
    spec = load_engine(engine)

    tasks = [(ck, conf) for ck in case_keys for conf in CONFIGURATIONS
             if conf.key == MATCHED or ck in honest_keys]
    rows, runs = [], {}
    bar = tqdm(tasks, desc="reproducing paper", unit="point", disable=not progress)
    for ck, conf in bar:
        bar.set_postfix_str(f"{ck} {conf.key}")
        row, data = _run_point(spec, _CASE_BY_KEY[ck], conf, resolution, lam)
        rows.append(row)
        runs[(ck, conf.key)] = data
    bar.close()

    results: dict = {}
    for r in rows:
        results.setdefault(r["case"], {})[r["configuration"]] = r
    summary = {
        "engine": spec.name,
        "engine_source": str(engine),
        "resolution_deg": float(resolution_deg),
        "target_error_pct": TARGET_ERROR * 100,
        "observer": {"method": "hgo-rk4", "heat_transfer": "reduced (eq. 8)", "gas": "constant",
                     "r_J_per_kgK": spec.gas.r, "cv_J_per_kgK": spec.gas.cv,
                     "k1_m_per_K": spec.heat_transfer.k1, "k0_m_per_K": spec.heat_transfer.k0,
                     "T0_K": spec.boundary.intake_temperature,
                     "K0": [float(k) for k in default_gain().gain],
                     "lambda": "default_lambda per case" if lam is None else float(lam)},
        "configurations": {c.key: {"heat_transfer": c.heat_transfer, "gas": c.gas,
                                   "description": c.description} for c in CONFIGURATIONS},
        "cases_run": case_keys,
        "honest_cases_run": honest_keys,
        "cases": {
            ck: {"speed_rpm": c.speed_rpm, "imep_bar": c.imep * 1e-5,
                 "ignition_paper_CA": c.ignition_paper_deg,
                 "ignition_deg": math.degrees(c.ignition),
                 "ivc_deg": math.degrees(spec.valves.intake.closes),
                 "evo_deg": math.degrees(spec.valves.exhaust.opens),
                 "paper_figures": list(c.figures), "label": c.label}
            for ck, c in _CASE_BY_KEY.items() if ck in case_keys
        },
        "results": results,
        "rows": rows,
        "checks": {
            f"{ck}_matched_below_1pct_at_it": results[ck][MATCHED]["meets_target_at_it"]
            for ck in case_keys
        },
        "figures": [],
    }
    if figures:
        summary["figures"] = _figures(out, spec, runs, case_keys)
    summary["conclusions"] = _conclusions(summary)
    from ..output_files import atomic_write_text

    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2, allow_nan=False) + "\n")
    atomic_write_text(out / "summary.md", _markdown(summary))
    return summary
