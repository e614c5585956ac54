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
  4500 rpm 6 bar);
* the **drawn description** (group ``drawn description``): every quantity of the engine file's
  ``[uncertainty]`` table drawn per cycle from its declared distribution (normal, the declared
  one-sigma): the plant's compression ratio, cv level (``PlantParameters.cv_scale``), wall
  temperature and heat-transfer scale, the data's TDC phase and pegging offset, the prior's
  error; once with the nominal plant laws, once with Annand and blow-by on top. This is what the
  table claims, so there the 95 % interval of an honest error bar covers 95 % of the cycles
  (target 90-98 %, :data:`DRAWN_CYCLE_FACTOR` x the cycles of the other conditions: 200 by
  default, so 95 % and 85 % are 4 binomial sigmas apart). The fixed conditions above hold one
  quantity at its declared one sigma and the others nominal; an error bar that adds every
  declared term in quadrature over-covers them (see :func:`drawn_markdown`).

The engine file declares exactly those sizes in its ``[uncertainty]`` table
(:func:`declared_uncertainty`: CR 0.5, TDC 0.5 deg, a cv level equal to a 2 % gamma level,
heat transfer 30 %, wall 50 K, IVC temperature 15 K, pegging 0.1 bar): "every mismatch at its
declared size".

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

Every estimator call goes through :func:`enclosed_mass.studies.harness.run_estimator`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..models.closed_model import ModelParameters, closed_model
from ..models.description import Uncertainty, load_engine
from ..estimators import EstimateOptions, cramer_rao_bound
from ..estimators.bound import information_set
from .accuracy import StudyEstimator, _jsonable
from .harness import PRIOR_TEMPERATURE_STD, run_cycles
from .metrics import error_figures
from .plants import PlantParameters, make_charge, sensor, simulate_closed_cycle
from .plants import kinematics
from ..physics.angles import RAD_PER_DEG

__all__ = ["MismatchCondition", "METHODS", "conditions", "condition_traces",
           "run_condition", "run_mismatch_bench", "meets_target", "bench_targets", "default_bench_method",
           "target_summary", "targets_markdown", "metrics", "report_markdown", "SEED", "condition_cycles",
           "draw_description", "DRAWN_QUANTITIES", "drawn_bound", "description_columns", "linearised_shifts",
           "budget_diagnosis", "budget_markdown", "drawn_markdown", "method_bound"]

SEED = 20261215
ENGINE = "paper-si-1.2"
OFFSET_PRIOR_STD = 0.3e5  # [Pa], the Kalman filters' default offset prior (for their bound)
#: what the bench's engine file declares in its [uncertainty] table: issue 8's sizes of what a
#: user's file always gets a little wrong (CR 0.5, TDC 0.5 deg, gamma level 2 %, wall 50 K, prior
#: 15 K, pegging 0.1 bar), so that every fixed condition is a one-sigma mismatch of the
#: declaration and the drawn conditions draw from the same table
DECLARED_GAMMA_LEVEL = 0.02  # [-], relative, of gamma (a cv level of about 7.7 % at gamma 1.35)
DECLARED = dict(compression_ratio=0.5, tdc_phase=0.5 * RAD_PER_DEG, heat_transfer_scale=0.3,
                wall_temperature=50.0, temperature_ivc=15.0, pegging=0.1e5)
PLANT_RESOLUTION = math.radians(0.1)  # [rad], plant output grid
DATA_RESOLUTION = math.radians(0.5)  # [rad], nominal export
DATA_RANGE = (math.radians(-180.0), math.radians(180.0))  # [rad], nominal export range
ADC_LSB = 250e5 / 2**16  # [Pa], 16-bit over 0..250 bar
CREVICE_VOLUME = 0.5e-6  # [m3], about 1.5 % of the clearance volume
BLOWBY_AREA = 0.2e-6  # [m2], C_d A: about 1 % of the charge lost by EVO at mid load
MID_LOAD_SPEED, MID_LOAD_IMEP = 3000.0, 6e5  # [rpm], [Pa]: the mid-load point
DRAWN_NAME = "drawn description (every [uncertainty] quantity per cycle)"
DRAWN_GROUP = "drawn description"
DRAWN_CYCLE_FACTOR = 5  # the drawn conditions get 5x the cycles (200 by default): a coverage to +-1.5 %
#: methods run on the first N cycles of a drawn condition only (the robust observer takes ~1 s a cycle)
DRAWN_METHOD_CYCLES = {"hgo": 40}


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
    drawn : bool, every quantity of the file's ``[uncertainty]`` table drawn per cycle
        (:func:`draw_description`); the plant changes above are applied first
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
    drawn: bool = False


#: the bench's estimator configurations, each with the information set of its bound
METHODS = (
    StudyEstimator("mle-compression", "mle", "compression", {"unknowns": "offset+heat"}, "offset+heat"),
    StudyEstimator("mle-closed", "mle", "closed", {"unknowns": "closed-all"}, "closed-all"),
    StudyEstimator("ekf", "ekf", "compression", {}, "offset", offset_prior=True),
    StudyEstimator("ukf", "ukf", "compression", {}, "offset", offset_prior=True),
    StudyEstimator("ideal-gas-ivc", "ideal-gas-ivc", "compression", {}, "ideal-gas"),
    StudyEstimator("hgo", "hgo", "compression", {}, "state", prior=False),
)


def conditions(quick: bool = False) -> list[MismatchCondition]:
    """The bench's conditions (``quick``: one per main kind, for tests and a first look)."""
    bar, deg = 1e5, RAD_PER_DEG
    if quick:
        return [
            MismatchCondition("nominal, gas matched", "nominal"),
            MismatchCondition("nominal, built-in gas", "nominal", file_gas="builtin"),
            MismatchCondition("CR file -0.5 (plant 10.3)", "compression ratio", plant=(("compression_ratio", 10.3),)),
            MismatchCondition("TDC phase +0.5 deg", "phase", phase=0.5 * deg),
            MismatchCondition("moving average 5 pt", "data shape", moving_average=5),
            MismatchCondition("starts at IVC, 1 deg", "data shape", resolution=1.0 * deg, start_at_ivc=True),
            MismatchCondition(DRAWN_NAME, DRAWN_GROUP, drawn=True),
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
    out += [MismatchCondition(DRAWN_NAME, DRAWN_GROUP, drawn=True),
            MismatchCondition(DRAWN_NAME + " + Annand + blow-by", DRAWN_GROUP, drawn=True,
                              plant=(("heat_law", "annand"), ("blowby_area", BLOWBY_AREA)))]
    out += [MismatchCondition(f"map {n:g} rpm {i:g} bar", "map", speed_rpm=n, imep=i * bar)
            for n, i in ((1500.0, 3.0), (2000.0, 9.0), (4500.0, 6.0))]
    return out


def condition_cycles(cond: MismatchCondition, n_cycles: int, quick: bool = False) -> int:
    """Cycles of a condition when the others get ``n_cycles``: x :data:`DRAWN_CYCLE_FACTOR` if drawn
    (not in a quick run, which stays small)."""
    return n_cycles * DRAWN_CYCLE_FACTOR if cond.drawn and not quick else n_cycles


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


def declared_uncertainty(gamma: float) -> Uncertainty:
    r"""The bench file's ``[uncertainty]`` table (:data:`DECLARED`), its cv level from the
    declared gamma level :math:`s_\gamma` at ``gamma`` [-]: the mean over both signs of
    :math:`|(\gamma - 1)/(\gamma (1 \pm s_\gamma) - 1) - 1|` (cv = r / (gamma - 1))."""
    cv_level = 0.5 * sum(abs((gamma - 1.0) / (gamma * (1.0 + s * DECLARED_GAMMA_LEVEL) - 1.0) - 1.0) for s in (1, -1))
    return Uncertainty(cv_level=float(cv_level), **DECLARED)


def file_spec(cond: MismatchCondition, nominal: PlantParameters):
    """The engine file the estimators get for this condition, with :func:`declared_uncertainty`
    at the plant's matched gamma."""
    spec = load_engine(ENGINE)
    r_m, cv_m = matched_gas(nominal)
    spec = spec.replace(uncertainty=declared_uncertainty(1.0 + r_m / cv_m))
    if cond.file_gas == "variable":
        return spec.replace(gas=dataclasses.replace(spec.gas, model="variable"))
    r, cv = (spec.gas.r, spec.gas.cv) if cond.file_gas == "builtin" else (r_m, cv_m)
    gamma = (1 + r / cv) * cond.gamma_scale
    return spec.replace(gas=dataclasses.replace(spec.gas, model="constant", r=r, cv=r / (gamma - 1)))


def _ccv_plant(pr: PlantParameters, rng) -> PlantParameters:
    return dataclasses.replace(pr, burn_start=pr.burn_start + 1.5 * RAD_PER_DEG * rng.standard_normal(),
                               burn_duration=pr.burn_duration * (1 + 0.08 * rng.standard_normal()))


def _export(res, cond: MismatchCondition, rng, n_cycles: int, *, phase: float | None = None,
            offset: float | None = None):
    """Noisy exported cycles of one exact plant trace: (theta [rad], pressure (n_cycles, n) [Pa]).

    ``phase`` [rad] and ``offset`` [Pa] replace the condition's own when given."""
    phase = cond.phase if phase is None else phase
    offset = cond.offset if offset is None else offset
    th_f, p_f = sensor.extend_outside_closed_phase(res.theta, res.pressure, DATA_RANGE[0], DATA_RANGE[1],
                                                   PLANT_RESOLUTION)
    if phase:
        p_f = sensor.tdc_phase_error(th_f, p_f, phase)
    th, p = sensor.resample(th_f, p_f, cond.resolution)
    p = sensor.white_noise(np.broadcast_to(p, (n_cycles, p.size)), cond.sigma, rng)
    if cond.butterworth_hz:
        p = sensor.butterworth_lowpass(p, cond.butterworth_hz, 6.0 * cond.speed_rpm / math.degrees(cond.resolution))
    p = sensor.pegging_offset(sensor.quantise(p, ADC_LSB), offset)
    return th, p


#: description quantities drawn per cycle by :func:`draw_description`, in the order of their draws
DRAWN_QUANTITIES = ("compression_ratio", "tdc_phase", "cv_level", "heat_transfer_scale", "wall_temperature",
                    "pegging")


def draw_description(uncertainty, n_cycles: int, rng) -> dict:
    r"""Per-cycle draws of the engine description from its declared one-sigma uncertainties.

    Each quantity :math:`q` is :math:`q_{file} + \sigma_q z`, :math:`z \sim N(0, 1)`, one
    independent draw per cycle and quantity (:data:`DRAWN_QUANTITIES`); relative ones are
    factors :math:`1 + \sigma_q z` (the heat-transfer scale kept >= 0.05).

    Parameters
    ----------
    uncertainty : description.Uncertainty, the file's declared one-sigma uncertainties
    n_cycles : int
    rng : numpy Generator

    Returns
    -------
    dict of arrays (n_cycles,): ``compression_ratio`` [-] (added to the file's), ``tdc_phase``
    [rad], ``cv_scale`` [-] and ``heat_scale`` [-] (factors on the plant's), ``wall_temperature``
    [K] (added), ``offset`` [Pa]
    """
    z = rng.standard_normal((len(DRAWN_QUANTITIES), n_cycles))
    u = uncertainty
    return dict(compression_ratio=u.compression_ratio * z[0], tdc_phase=u.tdc_phase * z[1],
                cv_scale=1.0 + u.cv_level * z[2], heat_scale=np.maximum(0.05, 1.0 + u.heat_transfer_scale * z[3]),
                wall_temperature=u.wall_temperature * z[4], offset=u.pegging * z[5])


def _drawn_plants(pr: PlantParameters, draws: dict) -> list:
    return [dataclasses.replace(pr, compression_ratio=pr.compression_ratio + float(draws["compression_ratio"][i]),
                                cv_scale=float(draws["cv_scale"][i]), heat_scale=pr.heat_scale * float(
                                    draws["heat_scale"][i]),
                                wall_temperature=pr.wall_temperature + float(draws["wall_temperature"][i]))
            for i in range(draws["offset"].size)]


def condition_traces(cond: MismatchCondition, n_cycles: int, seed: int):
    """Bench traces of one condition.

    Returns
    -------
    dict with theta [rad], pressure (n_cycles, n) [Pa], truth (trapped mass [kg] of the
    condition's plant, before any draw), truths (n_cycles,) [kg] (each cycle's; equal to truth
    unless drawn), temperature_ivc [K], priors (n_cycles,) [K], spec, plant (PlantParameters),
    sigma_eff [Pa], imep [Pa], heat_release [J], draws (:func:`draw_description`, drawn only)
    """
    rng = np.random.default_rng(seed)
    nominal = nominal_plant(cond.speed_rpm, cond.imep)
    pr = dataclasses.replace(nominal, **dict(cond.plant)) if cond.plant else nominal
    res = _plant(pr)
    spec = file_spec(cond, nominal)
    truths, draws = np.full(n_cycles, res.trapped_mass), None
    if cond.drawn:
        if cond.mean_cycles > 1 or cond.phase or cond.offset:
            raise ValueError("a drawn condition draws its own phase and offset, and has single cycles")
        draws = draw_description(spec.uncertainty, n_cycles, rng)
        rows = []
        for i, pi in enumerate(_drawn_plants(pr, draws)):
            ri = simulate_closed_cycle(pi, resolution=PLANT_RESOLUTION)
            truths[i] = ri.trapped_mass
            th, pc = _export(ri, cond, rng, 1, phase=float(draws["tdc_phase"][i]), offset=float(draws["offset"][i]))
            rows.append(pc[0])
        p = np.array(rows)
    elif cond.mean_cycles > 1:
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
    return dict(theta=th, pressure=p, truth=res.trapped_mass, truths=truths, temperature_ivc=res.temperature_ivc,
                priors=priors, spec=spec, plant=pr, sigma_eff=cond.sigma / math.sqrt(cond.mean_cycles),
                imep=res.imep_closed, heat_release=res.heat_release_total, draws=draws)


# ------------------------------------------------------------------------------ bound
def method_bound(m: StudyEstimator, tr: dict, cond: MismatchCondition) -> float:
    """Relative Cramer-Rao bound [-] of the method's information set on this condition's grid
    (white noise of ``sigma_eff``; the filters' correlation is not in it). A drawn condition
    gets :func:`drawn_bound`."""
    if cond.drawn:
        return drawn_bound(m, tr, cond)
    spec, th, pr = tr["spec"], tr["theta"], tr["plant"]
    if m.unknowns == "ideal-gas":
        n = int(round(math.radians(4.0) / cond.resolution)) + 1
        p_ivc = float(np.interp(pr.ivc, th, tr["pressure"][0]))
        return math.sqrt((PRIOR_TEMPERATURE_STD / tr["temperature_ivc"]) ** 2
                         + (tr["sigma_eff"] / math.sqrt(n) / p_ivc) ** 2 + (spec.uncertainty.pegging / p_ivc) ** 2)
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


def description_columns(spec, speed_rpm: float, theta, params: ModelParameters, skip=()) -> dict:
    """Model pressure change [Pa] per declared one sigma of each description quantity.

    The estimators' closed model at ``params`` on ``theta`` [rad]: ``compression_ratio`` and
    ``wall_temperature`` by central differences of rebuilt models (+- one sigma, halved),
    ``tdc_phase`` as :math:`\\sigma_\\phi\\,dp/d\\theta`, ``cv_level``, ``heat_transfer_scale`` and
    ``pegging`` from the model's sensitivities to ``cv_scale``, ``heat_transfer_scale`` and
    ``offset``. Quantities declared 0, or whose model parameter is in ``skip``, are left out.

    Returns
    -------
    dict of str -> array (n,) [Pa]
    """
    u, theta = spec.uncertainty, np.asarray(theta, dtype=float)
    cm = closed_model(spec, speed_rpm, theta)
    out = {}
    own = [(q, n, s) for q, n, s in (("cv_level", "cv_scale", u.cv_level),
                                     ("heat_transfer_scale", "heat_transfer_scale", u.heat_transfer_scale),
                                     ("pegging", "offset", u.pegging)) if n not in skip and s > 0]
    if own:
        jac = cm.sensitivities(params, [n for _, n, _ in own])
        out.update({q: jac[:, k] * s for k, (q, _, s) in enumerate(own)})

    def rebuilt_difference(section, attr, step):
        def p_at(v):
            sub = dataclasses.replace(getattr(spec, section), **{attr: v})
            return closed_model(spec.replace(**{section: sub}), speed_rpm, theta).pressure(params)
        v = getattr(getattr(spec, section), attr)
        return 0.5 * (p_at(v + step) - p_at(v - step))

    if u.compression_ratio > 0:
        out["compression_ratio"] = rebuilt_difference("geometry", "compression_ratio", u.compression_ratio)
    if u.wall_temperature > 0:
        out["wall_temperature"] = rebuilt_difference("heat_transfer", "wall_temperature", u.wall_temperature)
    if u.tdc_phase > 0:
        out["tdc_phase"] = np.gradient(cm.pressure(params), theta) * u.tdc_phase
    return out


def _truth_parameters(m: StudyEstimator, tr: dict):
    """(fitted samples [rad], ModelParameters at the file's description and the plant's truth)."""
    spec, th, pr = tr["spec"], tr["theta"], tr["plant"]
    end = spec.valves.exhaust.opens if m.window == "closed" else spec.combustion.ignition
    sel = (th >= spec.valves.intake.closes - 1e-9) & (th <= end + 1e-9)
    par = ModelParameters(mass=tr["truth"], temperature_ivc=tr["temperature_ivc"],
                          heat_release=tr["heat_release"] if m.window == "closed" else 0.0,
                          ignition=pr.burn_start, duration=pr.burn_duration, wiebe_m=2.0)
    return th[sel], par


def _fisher(m: StudyEstimator, tr: dict, ths, par, names):
    """Scaled Fisher information of the method's unknowns ``names`` with its priors, and the scale."""
    cm = closed_model(tr["spec"], tr["plant"].speed_rpm, ths)
    jac = cm.sensitivities(par, names)
    scale = np.abs(par.vector(names))
    scale[scale == 0] = 1.0
    js = jac * scale
    fisher = js.T @ js / tr["sigma_eff"] ** 2
    if m.prior:
        i = names.index("temperature_ivc")
        fisher[i, i] += (scale[i] / PRIOR_TEMPERATURE_STD) ** 2
    if m.offset_prior and "offset" in names:
        i = names.index("offset")
        fisher[i, i] += (scale[i] / OFFSET_PRIOR_STD) ** 2
    return js, fisher, scale


def drawn_bound(m: StudyEstimator, tr: dict, cond: MismatchCondition) -> float:
    r"""Relative Bayesian Cramer-Rao bound [-] of a drawn condition.

    The method's information set plus every declared quantity it does not fit (compression
    ratio, TDC phase, cv level, wall temperature, heat-transfer scale, pegging offset) as a
    nuisance unknown with its declared Gaussian prior, linearised at the file's description:

    .. math:: F = \frac{1}{\sigma^2}[J\;D]^T[J\;D] + \mathrm{diag}(F_{prior}, I), \qquad
              \mathrm{bound} = \sqrt{(F^{-1})_{mm}}/m

    with :math:`D` the :func:`description_columns` (model pressure change per declared one
    sigma). The ideal-gas estimate's analytic bound gains the IVC volume's dependence on CR and
    phase.
    """
    spec, pr = tr["spec"], tr["plant"]
    u, g = spec.uncertainty, spec.geometry
    if m.unknowns == "ideal-gas":
        n = int(round(math.radians(4.0) / cond.resolution)) + 1
        p_ivc = pr.pressure_ivc
        base = math.hypot(PRIOR_TEMPERATURE_STD / tr["temperature_ivc"], tr["sigma_eff"] / math.sqrt(n) / p_ivc,
                          u.pegging / p_ivc)

        def vol(cr, angle):
            return float(kinematics.cylinder_volume(angle, g.bore, g.stroke, g.rod, cr))

        v0 = vol(g.compression_ratio, pr.ivc)
        d_cr = 0.5 * (vol(g.compression_ratio + u.compression_ratio, pr.ivc)
                      - vol(g.compression_ratio - u.compression_ratio, pr.ivc)) / v0
        d_ph = 0.5 * (vol(g.compression_ratio, pr.ivc + u.tdc_phase)
                      - vol(g.compression_ratio, pr.ivc - u.tdc_phase)) / v0
        return math.sqrt(base**2 + d_cr**2 + d_ph**2)
    try:
        ths, par = _truth_parameters(m, tr)
        names = list(information_set(m.unknowns))
        cols = list(description_columns(spec, cond.speed_rpm, ths, par, skip=names).values())
        js, fisher, scale = _fisher(m, tr, ths, par, names)
        d = np.column_stack(cols)
        k = len(names)
        full = np.zeros((k + d.shape[1],) * 2)
        full[:k, :k] = fisher
        full[:k, k:] = js.T @ d / tr["sigma_eff"] ** 2
        full[k:, :k] = full[:k, k:].T
        full[k:, k:] = d.T @ d / tr["sigma_eff"] ** 2 + np.eye(d.shape[1])  # the declared one-sigma priors
        cov = np.linalg.pinv(full, rcond=1e-15, hermitian=True)
        return float(math.sqrt(max(cov[0, 0], 0.0)) * scale[0] / tr["truth"])
    except ValueError:
        return math.nan


def linearised_shifts(m: StudyEstimator, tr: dict) -> dict:
    r"""Relative mass shift [-] per declared one sigma of each quantity the method does not fit,
    by the linearised least-squares rule at the truth (the budget's rule without its max over
    the IVC temperature +- SE): :math:`\delta\hat\beta = F^{-1} J^T D_q / \sigma^2`, first entry."""
    ths, par = _truth_parameters(m, tr)
    names = list(information_set(m.unknowns))
    cols = description_columns(tr["spec"], tr["plant"].speed_rpm, ths, par, skip=names)
    js, fisher, scale = _fisher(m, tr, ths, par, names)
    fi = np.linalg.pinv(fisher, rcond=1e-15, hermitian=True)
    return {q: abs(float((fi @ js.T @ d)[0] / tr["sigma_eff"] ** 2 * scale[0] / tr["truth"])) for q, d in cols.items()}


# ------------------------------------------------------------------------------ budget against the plant
DIAGNOSIS_METHODS = ("mle-compression", "ekf", "ukf")  # the methods that report ``budget_<q>``
DIAGNOSIS_CYCLES = 20  # per quantity and sign in the full bench (common random numbers: little noise)


def _diagnosis_cases(nominal: PlantParameters, u) -> dict:
    """quantity -> function of the sign (+1/-1): the plant/data changes at one declared sigma."""
    rep = dataclasses.replace
    return {
        "compression_ratio": lambda sg: dict(plant=rep(nominal, compression_ratio=nominal.compression_ratio
                                                       + sg * u.compression_ratio)),
        "tdc_phase": lambda sg: dict(phase=sg * u.tdc_phase),
        "cv_level": lambda sg: dict(plant=rep(nominal, cv_scale=1.0 + sg * u.cv_level)),
        "heat_transfer_scale": lambda sg: dict(plant=rep(nominal, heat_scale=1.0 + sg * u.heat_transfer_scale)),
        "wall_temperature": lambda sg: dict(plant=rep(nominal, wall_temperature=nominal.wall_temperature
                                                      + sg * u.wall_temperature)),
        "pegging": lambda sg: dict(offset=sg * u.pegging),
    }


def budget_diagnosis(n_cycles: int = 20, seed: int = SEED, methods=DIAGNOSIS_METHODS,
                     speed_rpm: float = MID_LOAD_SPEED, imep: float = MID_LOAD_IMEP) -> dict:
    r"""Each budget term against the plant: the mass error a one-sigma change of a declared
    quantity causes on the independent plant, and the term ``budget_<q>`` the estimator reports.

    The matched-gas nominal condition; for each quantity :math:`q` of :data:`DRAWN_QUANTITIES`
    the plant (or the data) at :math:`q \pm \sigma_q` with the same noise and prior per cycle
    (common random numbers), so :math:`(e_+ - e_-)/2` per cycle is the plant's one-sigma
    effect with little noise (:math:`e` the relative error against each plant's own truth).

    Returns
    -------
    dict with ``rows``: one per (quantity, method): ``plant`` (mean of :math:`(e_+ - e_-)/2`
    [-], signed), ``plant_se`` (its standard error), ``budget`` (median reported term over the
    nominal cycles [-], relative), ``linearised`` (:func:`linearised_shifts` at the truth, the
    default only, else None), ``n`` (cycles ok in both); ``n_cycles``, ``sigmas`` (the declared
    values, SI)
    """
    cond = MismatchCondition("nominal, gas matched", "nominal", speed_rpm=speed_rpm, imep=imep)
    nominal = nominal_plant(speed_rpm, imep)
    spec = file_spec(cond, nominal)
    u = spec.uncertainty
    base = _plant(nominal)
    priors = base.temperature_ivc + PRIOR_TEMPERATURE_STD * np.random.default_rng(seed).standard_normal(n_cycles)

    def traces(plant=None, phase=0.0, offset=0.0):
        res = _plant(plant) if plant is not None else base
        th, p = _export(res, cond, np.random.default_rng(seed + 1), n_cycles, phase=phase, offset=offset)
        return th, p, res.trapped_mass

    def run(m, th, p):
        return [c for c, _ in run_cycles(m.method, m.window, th, p, priors, spec, speed_rpm, **m.options)[0]]

    by_name = {m.name: m for m in METHODS}
    cases = _diagnosis_cases(nominal, u)
    th0, p0, truth0 = traces()
    tr0 = dict(spec=spec, theta=th0, plant=nominal, truth=truth0, temperature_ivc=base.temperature_ivc,
               heat_release=base.heat_release_total, sigma_eff=cond.sigma)
    rows = []
    for name in methods:
        m = by_name[name]
        nominal_fits = run(m, th0, p0)
        lin = linearised_shifts(m, tr0) if name == default_bench_method() else {}
        for q, case in cases.items():
            ups, downs = (traces(**case(+1.0)), traces(**case(-1.0)))
            fits_up, fits_down = run(m, ups[0], ups[1]), run(m, downs[0], downs[1])
            # the budget terms are the fixed-description fit's response: its own mass ("fit_mass")
            d = np.array([0.5 * ((_fit_mass(a) / ups[2] - 1) - (_fit_mass(b) / downs[2] - 1))
                          for a, b in zip(fits_up, fits_down) if a is not None and b is not None and a.ok and b.ok])
            terms = [t / truth0 for t in (_fit_budget_term(c, q) for c in nominal_fits if c is not None and c.ok)
                     if t is not None]
            rows.append(dict(quantity=q, method=name, n=int(d.size),
                             plant=float(d.mean()) if d.size else math.nan,
                             plant_se=float(d.std(ddof=1) / math.sqrt(d.size)) if d.size > 1 else math.nan,
                             budget=float(np.median(terms)) if terms else math.nan,
                             linearised=lin.get(q, 0.0 if lin else None) if lin else None))
    sigmas = {q: getattr(u, q) for q in DRAWN_QUANTITIES}
    return dict(rows=rows, n_cycles=n_cycles, sigmas=sigmas, seed=seed)


def _fit_budget_term(c, q):
    """The fixed-description fit's budget term ``q`` of a cycle [kg] (a prior-only cycle keeps it
    as ``fit_budget_<q>``), None where it has none."""
    d = c.diagnostics
    return d.get(f"fit_budget_{q}", d.get(f"budget_{q}")) if hasattr(d, "get") else None


def _fit_mass(c) -> float:
    """The fixed-description fit's mass of a cycle [kg] (the reported one where it has none)."""
    return float(c.diagnostics.get("fit_mass", c.mass)) if hasattr(c.diagnostics, "get") else c.mass


_SIGMA_TEXT = {"compression_ratio": lambda v: f"{v:g}", "tdc_phase": lambda v: f"{math.degrees(v):g} deg",
               "cv_level": lambda v: f"{100 * v:g} %", "heat_transfer_scale": lambda v: f"{100 * v:g} %",
               "wall_temperature": lambda v: f"{v:g} K", "pegging": lambda v: f"{v / 1e5:g} bar"}


def budget_markdown(diag: dict, level: int = 2) -> str:
    """The :func:`budget_diagnosis` table as a markdown section."""
    lines = ["#" * level + " Budget terms against the plant", "",
             f"Matched-gas nominal point, {diag['n_cycles']} cycles: each declared quantity at +- its one sigma "
             "in the plant (or the data), same noise and prior per cycle; 'plant' = mean of (e+ - e-)/2 "
             "(+- its standard error), 'budget' = median `budget_<q>` the estimator reports on the nominal "
             "cycles (0: fitted, not counted), 'linearised' = the budget's rule at the truth without its max over "
             "T_IVC +- SE (default only). All relative to the mass [%].", "",
             "| quantity | declared sigma | method | plant % | budget % | budget / plant | linearised % | cycles |",
             "|---|---|---|---|---|---|---|---|"]
    for r in diag["rows"]:
        q = r["quantity"]
        ratio = (r["budget"] / abs(r["plant"]) if r["plant"] and np.isfinite(r["plant"]) and abs(r["plant"]) > 0
                 else math.nan)
        lin = "-" if r["linearised"] is None else _pct(r["linearised"], 2)
        lines.append(f"| {q} | {_SIGMA_TEXT[q](diag['sigmas'][q])} | {r['method']} | {_pct(r['plant'], 2)} +- "
                     f"{_pct(r['plant_se'], 2)} | {_pct(r['budget'], 2)} | "
                     f"{'-' if not np.isfinite(ratio) else f'{ratio:.2f}'} | {lin} | {r['n']} |")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------ run
def metrics(truth, cycles: list) -> dict:
    """Bench figures of one method on one condition from (CycleEstimate or None, error) pairs.

    ``truth`` [kg]: the true mass, one for all cycles or one per cycle (drawn conditions).
    ``rms_z`` is the RMS of error / standard error (1 for an honest Gaussian error bar);
    ``confident_wrong_expected`` the number of confident wrong numbers an honest Gaussian error
    bar of the same standard errors would give (a few per thousand cycles at SE ~ 4 %)."""
    truths = np.broadcast_to(np.asarray(truth, dtype=float), (len(cycles),))
    status, counted = {}, []
    for (c, _msg), t in zip(cycles, truths):
        key = "exception" if c is None else c.status
        status[key] = status.get(key, 0) + 1
        if c is not None and c.ok:
            counted.append((c.mass, c.standard_error, t))
    m, se, t = np.array(counted, dtype=float).reshape(-1, 3).T
    f = error_figures(m, se, t)
    finite_se = np.isfinite(f.standard_errors)
    out = dict(n=len(cycles), n_ok=f.n, status=status, bias=f.bias, rms=f.rms)
    out["median_se"] = float(np.median(f.standard_errors[finite_se])) if finite_se.any() else math.nan
    out.update(coverage=f.coverage, rms_z=f.rms_z, confident_wrong=f.confident_wrong,
               confident_wrong_expected=f.confident_wrong_expected, wrong_without_se=f.wrong_without_se)
    out["without_reason"] = int(sum(1 for c, _ in cycles if c is None or (not c.ok and not c.message)))
    out["exceptions"] = sorted({msg for c, msg in cycles if c is None})
    out["errors"] = [float(x) for x in f.errors]  # relative, ok cycles, in cycle order
    out["standard_errors"] = [float(x) for x in f.standard_errors]
    return out


TARGET_RMS = 0.05  # [-] default per-cycle RMS at mid load, every mismatch at its declared size
TARGET_RMS_MATCHED = 0.03  # [-] ... when the gas description matches
TARGET_BOUND_FACTOR = 1.2  # or within 1.2x the bound where the bound itself exceeds 4 %
TARGET_BOUND_ABOVE = 0.04
TARGET_COVERAGE = (0.90, 0.98)
ZERO_WRONG_METHODS = ("mle-compression", "mle-closed", "ideal-gas-ivc")  # the targets' "mle, ideal-gas"
MID_LOAD = (MID_LOAD_SPEED, MID_LOAD_IMEP)  # [rpm], [Pa]


def meets_target(r: dict, rms_limit: float = TARGET_RMS, coverage: bool = True, every_number: bool = True) -> bool:
    """Issue 8's per-condition target: RMS <= ``rms_limit`` (or <= 1.2 x the bound where the bound
    exceeds 4 %; the larger of the method's bound and ``bound_described``, that of its information
    set with the engine file's declared description as priors), coverage 90-98 % (unless
    ``coverage`` is False), no confident wrong number, a number on every cycle (``every_number``;
    else a number or a status with a reason)."""
    def num(x):
        return math.nan if x is None else float(x)

    rms, cov, bound = num(r["rms"]), num(r["coverage"]), num(r["bound"])
    described = num(r.get("bound_described"))
    if math.isfinite(described):  # the bound of the information set, the declared priors included
        bound = max(bound, described) if math.isfinite(bound) else described
    if not (math.isfinite(rms) and math.isfinite(cov)):
        return False
    if (r["n_ok"] < r["n"]) if every_number else (r["without_reason"] or r["exceptions"]):
        return False
    bound = bound if math.isfinite(bound) else 0.0
    limit = max(rms_limit, TARGET_BOUND_FACTOR * bound) if bound > TARGET_BOUND_ABOVE else rms_limit
    lo, hi = TARGET_COVERAGE
    covered = lo <= cov <= hi if coverage else True
    return bool(rms <= limit and covered and r["confident_wrong"] == 0)


def default_bench_method(methods=METHODS) -> str:
    """Name of the bench configuration that is the library's default (method and window)."""
    from ..estimators import DEFAULT_METHOD

    window = EstimateOptions().window
    for m in methods:
        if m.method == DEFAULT_METHOD and (m.window == window or m.method == "ideal-gas-ivc"):
            return m.name
    return DEFAULT_METHOD


def bench_targets(result: dict) -> list[dict]:
    r"""Issue 8's targets checked on a bench result, one row per (target, method).

    Rows: ``target`` (text), ``method``, ``value`` (text), ``met`` (bool, None: reported).

    * **Coverage** (90-98 %) is the target on the **drawn description** conditions, where every
      declared quantity is drawn per cycle from its declared distribution: there the z-scores
      of an honest error bar are N(0, 1). A fixed condition holds one quantity at c times its
      declared sigma (c = 1: the file declares issue 8's sizes) and the others nominal, while
      the standard error adds every
      declared term in quadrature, :math:`SE^2 = SE_{noise}^2 + \sum_q \delta m_q^2`: its
      error is about :math:`c\,\delta m_k` + noise, so its z-scores have a spread below 1
      unless :math:`c^2 \delta m_k^2` exceeds the sum of all the other terms, and it covers
      more than 95 % where :math:`c\,\delta m_k` is small (98-100 % on this bench). Their
      coverage is reported (conditions in 90-98 % and conditions >= 90 %), not a target.
    * The default's per-condition accuracy target (RMS <= 5 %, or <= 1.2 x a bound above 4 %,
      no CWN, a number on every cycle) counts the fixed mid-load conditions (3000 rpm, 6 bar);
      the map points are reported beside it; "gas matched" is the nominal matched-gas
      condition (RMS <= 3 %, or <= 1.2 x its bound where that exceeds 4 %; its coverage is
      reported: nothing is off there while every declared term is counted). The drawn
      conditions need a number or a status with a reason on every cycle (a fit that needs the
      heat-transfer scale on its bound is ``model_misfit`` by design).
    * Zero confident wrong numbers is required of mle (both windows) and ideal-gas-ivc and
      reported for every method (on the drawn conditions also against the number an exact
      Gaussian error bar gives: about 0.5 per 200 cycles at an SE of 4-10 %, so an honest error
      bar can miss "zero" there); every method must give a number or a status with a reason on
      every trace; the default must give a number on every trace that starts at IVC at 1 deg.
    """
    recs = result["records"]
    names = list(recs[0]["methods"]) if recs else []
    default = default_bench_method()
    rows = []

    def mid(rec):
        c = rec["condition"]
        return c["speed_rpm"] == MID_LOAD[0] and c["imep"] == MID_LOAD[1]

    if default in names:
        for rec in [rec for rec in recs if rec["condition"].get("drawn")]:
            r = rec["methods"][default]
            rows.append(dict(target=f"default on '{rec['condition']['name']}': coverage 90-98 %, RMS <= 5 % "
                                    "(or <= 1.2x a bound > 4 %), no CWN, a number or a status with a reason on "
                                    "every cycle",
                             method=default, value=f"coverage {_pct(r['coverage'], 1)} % of {r['n_ok']}/{r['n']} "
                                                   f"with a number, RMS z {r['rms_z']:.2f}, RMS {_pct(r['rms'])} % "
                                                   f"(bound {_pct(r['bound'])} %)",
                             met=meets_target(r, every_number=False)))
        mids = [rec for rec in recs if mid(rec) and not rec["condition"].get("drawn")]
        met = [meets_target(rec["methods"][default], coverage=False) for rec in mids]
        if mids:
            described = [rec["methods"][default].get("bound_described") for rec in mids]
            described = [b for b in described if b is not None and np.isfinite(b)]
            span = f"{_pct(min(described))}-{_pct(max(described))} %" if described else "-"
            rows.append(dict(target="default at mid load, fixed conditions: RMS <= 5 % (or <= 1.2x the bound of its "
                                    "information set with the declared description as priors, where > 4 %), no CWN, "
                                    "a number on every cycle (per condition)", method=default,
                             value=f"{sum(met)}/{len(met)} conditions (that bound {span})",
                             met=bool(met) and all(met)))
            covs = [rec["methods"][default]["coverage"] for rec in mids]
            lo, hi = TARGET_COVERAGE
            rows.append(dict(target="default at mid load, fixed conditions: coverage (reported; an honest budget "
                                    "over-covers one quantity at a time)", method=default,
                             value=f"{sum(1 for c in covs if lo <= c <= hi)}/{len(covs)} in 90-98 %, "
                                   f"{sum(1 for c in covs if c >= lo)}/{len(covs)} >= 90 %", met=None))
        maps = [rec for rec in recs if not mid(rec) and not rec["condition"].get("drawn")]
        if maps:
            mm = [meets_target(rec["methods"][default]) for rec in maps]
            rows.append(dict(target="default on the speed x load map (reported, not a target)", method=default,
                             value=f"{sum(mm)}/{len(mm)} conditions", met=None))
        matched = [rec for rec in recs if rec["condition"]["name"] == "nominal, gas matched"]
        for rec in matched:
            r = rec["methods"][default]
            rows.append(dict(target="default with the gas description matched: RMS <= 3 % (or <= 1.2x a bound > "
                                    "4 %); coverage reported (nothing is off while every declared term is counted)",
                             method=default, value=f"RMS {_pct(r['rms'])} % (bound {_pct(r['bound'])} %), coverage "
                                                   f"{_pct(r['coverage'], 0)} %",
                             met=meets_target(r, TARGET_RMS_MATCHED, coverage=False)))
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
        drawn = [rec["methods"][name] for rec in recs if rec["condition"].get("drawn")]
        if drawn:
            rows.append(dict(target="confident wrong numbers on the drawn conditions, against what an exact "
                                    "Gaussian error bar of the same SEs gives (reported)", method=name,
                             value=f"{sum(r['confident_wrong'] for r in drawn)} (honest: "
                                   f"{sum(r.get('confident_wrong_expected', 0.0) for r in drawn):.1f})", met=None))
    for name in names:
        rs = [rec["methods"][name] for rec in recs]
        bad = sum(r.get("without_reason", 0) for r in rs)
        rows.append(dict(target="a number or a status with a reason on every trace", method=name,
                         value=f"{bad} traces without", met=bad == 0))
    return rows


def run_condition(cond: MismatchCondition, n_cycles: int, seed: int, methods=METHODS) -> dict:
    """Every method on the traces of one condition; returns its record (JSON-able).

    A drawn condition runs a method of :data:`DRAWN_METHOD_CYCLES` on its first cycles only."""
    tr = condition_traces(cond, n_cycles, seed)
    rec = dict(condition=dataclasses.asdict(cond), truth_mg=tr["truth"] * 1e6, temperature_ivc_K=tr["temperature_ivc"],
               imep_closed_bar=tr["imep"] / 1e5, file_r=tr["spec"].gas.r, file_cv=tr["spec"].gas.cv, methods={})
    if cond.drawn:
        rec["truth_range_mg"] = [float(tr["truths"].min() * 1e6), float(tr["truths"].max() * 1e6)]
    for m in methods:
        t0 = time.perf_counter()
        n = min(n_cycles, DRAWN_METHOD_CYCLES.get(m.method, n_cycles)) if cond.drawn else n_cycles
        cycles, _ = run_cycles(m.method, m.window, tr["theta"], tr["pressure"][:n], tr["priors"][:n], tr["spec"],
                               cond.speed_rpm, **m.options)
        r = metrics(tr["truths"][:n], cycles)
        r["bound"] = method_bound(m, tr, cond)
        # the information set with the declared description as priors (the drawn bound): what
        # a user's file with this [uncertainty] table allows, also where one quantity is fixed
        r["bound_described"] = r["bound"] if cond.drawn else drawn_bound(m, tr, cond)
        r["seconds"] = time.perf_counter() - t0
        rec["methods"][m.name] = r
    return rec


def run_mismatch_bench(out_dir, quick: bool = False, *, n_cycles: int | None = None, seed: int = SEED,
                       progress: bool = True, groups=None, methods=None) -> dict:
    """Run the bench, write ``report.md`` and ``results.json`` into ``out_dir``; return the results.

    Parameters
    ----------
    out_dir : path, created if missing
    quick : bool, the reduced condition set and 3 cycles (well under a minute)
    n_cycles : int, optional, cycles per condition (default 3 quick, 40 full; in a full run the
        drawn conditions get :data:`DRAWN_CYCLE_FACTOR` times as many)
    seed : int
    progress : bool, print one line per condition
    groups : sequence of str, optional, run only the conditions of these groups (each with the
        seed it has in the whole bench, so its figures are the whole bench's)
    methods : sequence of str, optional, only these :data:`METHODS` names (default all)
    """
    chosen = METHODS if methods is None else tuple(m for m in METHODS if m.name in methods)
    if methods is not None and len(chosen) != len(set(methods)):
        raise ValueError(f"unknown method in {list(methods)}; known: {[m.name for m in METHODS]}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    n = n_cycles or (3 if quick else 40)
    t0 = time.perf_counter()
    records = []
    todo = [(k, c) for k, c in enumerate(conditions(quick)) if groups is None or c.group in groups]
    if not todo:
        raise ValueError(f"no condition in the groups {list(groups)}; groups: "
                         f"{sorted({c.group for c in conditions(quick)})}")
    for j, (k, cond) in enumerate(todo):
        rec = run_condition(cond, condition_cycles(cond, n, quick), seed + 7919 * k, chosen)
        records.append(rec)
        if progress:
            print(f"[{j + 1}/{len(todo)}] {cond.name}: " + ", ".join(
                f"{name} {_pct(r['rms'])}" for name, r in rec["methods"].items()), flush=True)
    diagnosed = tuple(m.name for m in chosen if m.name in DIAGNOSIS_METHODS)
    diagnosis = budget_diagnosis(n_cycles=3 if quick else DIAGNOSIS_CYCLES, seed=seed, methods=diagnosed)
    if progress:
        print(f"budget diagnosis: {len(diagnosis['rows'])} rows", flush=True)
    result = dict(quick=quick, n_cycles=n, seed=seed, engine=ENGINE, seconds=time.perf_counter() - t0,
                  groups=None if groups is None else list(groups),
                  budget_diagnosis=diagnosis,
                  plant="studies.plants.closed_cycle (Cantera gri30, C3H8/air, phi 1, residual 0.08, T_ivc 330 K, "
                        "Hohenberg, crevice 0.5 cm3, double Wiebe)", records=records)
    from ..output_files import atomic_write_text

    atomic_write_text(out / "results.json", json.dumps(_jsonable(result), indent=1))
    atomic_write_text(out / "report.md", report_markdown(result))
    return result


# ------------------------------------------------------------------------------ report
def _pct(x, digits=1):
    return "-" if x is None or not np.isfinite(x) else f"{100 * x:.{digits}f}"


def _status_text(status: dict) -> str:
    return " ".join(f"{k}:{v}" for k, v in sorted(status.items()))


def report_markdown(result: dict) -> str:
    """The bench's markdown report: one table row per condition and method."""
    lines = ["# Mismatch bench (independent plant, user's engine file)", "",
             f"{'quick' if result['quick'] else 'full'} run, {result['n_cycles']} cycles per condition"
             f"{'' if result['quick'] else f' ({DRAWN_CYCLE_FACTOR}x on the drawn conditions)'}, seed "
             f"{result['seed']}, engine file `{result['engine']}`, {result['seconds']:.0f} s"
             f"{'' if not result.get('groups') else ', only the groups ' + ', '.join(result['groups'])}.", "",
             f"Plant: {result['plant']}. Noise 0.05 bar per sample unless stated; each cycle's IVC-temperature prior "
             "is truth + bias + N(0, 15 K). Errors are relative to the true trapped mass; RMS and bias over ok "
             "cycles; coverage = share of ok cycles within 1.96 standard errors; CWN = confident wrong numbers "
             "(ok, |error| > 10 % and > 3 standard errors); CRB = Cramer-Rao bound of the method's information "
             "set (its own model, priors included) on the condition's grid (drawn conditions: with every declared "
             "quantity the method does not fit as a nuisance with its declared prior). 'target' = RMS <= 5 % (or "
             "<= 1.2x a bound > 4 %), no CWN, a number on every cycle, and on the drawn conditions coverage 90-98 % "
             "(the section 'Drawn description' says why only there).", "",
             "| condition | truth mg | IMEP bar | method | bias % | RMS % | CRB % | median SE % | coverage % | CWN | target | statuses |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for rec in result["records"]:
        c = rec["condition"]
        for name, r in rec["methods"].items():
            lines.append(f"| {c['name']} | {rec['truth_mg']:.1f} | {rec['imep_closed_bar']:.2f} | {name} | "
                         f"{_pct(r['bias'])} | {_pct(r['rms'])} | {_pct(r['bound'])} | {_pct(r['median_se'], 2)} | "
                         f"{_pct(r['coverage'], 0)} | {r['confident_wrong']} | "
                         f"{'met' if meets_target(r, coverage=bool(c.get('drawn'))) else 'no'} | "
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
        met = sum(1 for rec in result["records"]
                  if meets_target(rec["methods"][name], coverage=bool(rec["condition"].get("drawn"))))
        rms = [r["rms"] for r in rs if np.isfinite(r["rms"])]
        lines.append(f"| {name} | {met}/{len(rs)} | {rms_ok}/{len(rs)} | {cov_ok}/{len(rs)} | "
                     f"{_pct(float(np.median(rms))) if rms else '-'} | {sum(r['confident_wrong'] for r in rs)} | "
                     f"{sum(r['wrong_without_se'] for r in rs)} | "
                     f"{sum(r['n'] - r['n_ok'] for r in rs)}/{sum(r['n'] for r in rs)} |")
    lines += ["", drawn_markdown(result)]
    if result.get("budget_diagnosis"):
        lines += ["", budget_markdown(result["budget_diagnosis"])]
    lines += ["", targets_markdown(result)]
    exc = {m for rec in result["records"] for r in rec["methods"].values() for m in r["exceptions"]}
    if exc:
        lines += ["", "Exceptions raised by estimators (cycle counted as 'exception'):", ""]
        lines += [f"- {m}" for m in sorted(exc)]
    return "\n".join(lines) + "\n"


def _binomial_range(n: int, p: float = 0.95) -> str:
    # the central 95 % range of the coverage of n cycles when the true coverage is p
    if n <= 0:
        return "-"
    half = 1.96 * math.sqrt(p * (1 - p) / n)
    return f"{100 * max(0.0, p - half):.0f}-{100 * min(1.0, p + half):.0f}"


def drawn_markdown(result: dict, level: int = 2) -> str:
    """The drawn-description section: why coverage is judged there, and each method's figures."""
    recs = [rec for rec in result["records"] if rec["condition"].get("drawn")]
    lines = ["#" * level + " Drawn description: where coverage is judged", "",
             "Every quantity of the engine file's `[uncertainty]` table is drawn per cycle from its declared "
             "distribution (normal, the declared one sigma): the plant's compression ratio, cv level "
             "(sensible energy scaled), wall temperature and heat-transfer scale, the data's TDC phase and "
             "pegging offset, and the IVC-temperature prior's error (15 K). That is exactly what the table "
             "claims, so the z-scores (error / standard error) of an honest error bar are N(0, 1) there: RMS z "
             "near 1 and 95 % coverage (target 90-98 %; the binomial range of an exact 95 % is given).", "",
             "The fixed conditions above hold one quantity at its declared one sigma (the bench file declares "
             "issue 8's sizes: CR 0.5, TDC 0.5 deg, gamma level 2 % as a cv level, wall 50 K, prior 15 K, pegging "
             "0.1 bar), the others nominal. The standard error adds every declared term in quadrature (SE^2 = "
             "SE_noise^2 + sum_q dm_q^2), so on such a condition the error (about dm_k + noise) is smaller than "
             "the SE unless dm_k^2 exceeds the sum of all the other terms: an honest budget over-covers them. "
             "Their coverage is reported, not a target.", "",
             "'CWN if honest' = the confident wrong numbers (|error| > 10 % and > 3 SE) that an exact Gaussian "
             "error bar with these standard errors would give: sum over cycles of P(|z| > max(3, 10 % / SE)). "
             "With SE near 4-5 % it is about 0.3-0.5 per 200 cycles, so an honest error bar does not guarantee "
             "zero on a large drawn group.", ""]
    if not recs:
        return "\n".join(lines + ["(no drawn condition in this run)", ""])
    lines += ["| condition | method | ok/n | bias % | RMS % | CRB % | median SE % | coverage % | exact-95 % range | "
              "RMS z | CWN | CWN if honest | statuses |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for rec in recs:
        for name, r in rec["methods"].items():
            lines.append(f"| {rec['condition']['name']} | {name} | {r['n_ok']}/{r['n']} | {_pct(r['bias'])} | "
                         f"{_pct(r['rms'])} | {_pct(r['bound'])} | {_pct(r['median_se'], 2)} | "
                         f"{_pct(r['coverage'], 1)} | {_binomial_range(r['n_ok'])} | "
                         f"{'-' if not np.isfinite(r.get('rms_z', math.nan)) else format(r['rms_z'], '.2f')} | "
                         f"{r['confident_wrong']} | {r.get('confident_wrong_expected', math.nan):.2f} | "
                         f"{_status_text(r['status'])} |")
    capped = ", ".join(f"{k} on the first {v}" for k, v in DRAWN_METHOD_CYCLES.items())
    lines += ["", f"Methods run on fewer cycles here (CPU time): {capped}.", ""]
    return "\n".join(lines)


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


