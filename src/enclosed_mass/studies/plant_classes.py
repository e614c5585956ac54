r"""Classes of data of issue 19 (item 6) on the independent plant, and the bench that judges them.

Every class is pressure from :mod:`enclosed_mass.studies.plants` (Cantera single-zone closed
cycle, its own kinematics, wall heat and burn laws: no code or equation shared with the
estimators), made to look like a user's export by :mod:`~enclosed_mass.studies.plants.sensor`
through :func:`enclosed_mass.studies.mismatch._export` (0.05 bar white noise per cycle, 16-bit
ADC), each with its own engine file built in code and a known true trapped mass per item:

``mean-1deg``, ``mean-0.25deg``
    Ensemble-mean cycles of the SI plant of the mismatch bench (3000 rpm, 6 bar): each the mean
    of :data:`MEAN_CYCLES` noisy cycles with cycle-to-cycle combustion variation (burn start
    +-1.5 deg, duration +-8 %, :func:`mismatch._ccv_plant`; :data:`MEAN_VARIANTS` burn draws,
    each measured ``MEAN_CYCLES / MEAN_VARIANTS`` times with its own noise), at 1 and 0.25 deg.
``closed-only``
    Single SI cycles exported IVC..EVO only (the file starts exactly at IVC), 0.5 deg.
``ci-boost``
    A large-bore boosted CI engine (bore 130 mm, stroke 155 mm, CR 18, 1200 rpm; propane at
    equivalence ratio 0.5: gri30 holds no heavier fuel), a four-point boost sweep 1.7-3.5 bar at
    IVC, burn start at TDC (+-1.5 deg from cycle to cycle), mean cycles at 1 deg starting at IVC.
    The engine file is the shipped ``yanmar-l100v`` with geometry, valves, boundary, combustion
    timing and gas replaced (:func:`engine_spec_for`), one file for the whole sweep.
``hcci-egr``
    Boosted HCCI with 30-49 % burned gas at IVC (plant ``residual_fraction`` 0.30, 0.40, 0.49),
    lean propane, main heat release after TDC (burn start +2 deg, 20 deg), mean cycles at
    0.25 deg. The engine file's r and cv are matched to each mixture
    (:func:`mismatch.matched_gas`), and the estimators get the residual fraction.
``unpegged``
    Single turbo-diesel cycles (the CI engine at 2.3 bar with 15 % EGR) at 0.1 deg whose level is
    0.2 bar low (:data:`UNPEGGED_LEVEL`, instead of a drawn pegging error).
``mpa-csv``
    Single SI cycles written to a long CSV in MPa (header ``cycle,crank_angle_deg,pressure_MPa``)
    and read back by :func:`enclosed_mass.io.read_pressure` (the command line's reader): what the
    estimators get is the reader's Pa.
``mass-spread``
    Files of :data:`SPREAD_CYCLES` single SI cycles at 0.5 deg whose IVC pressure scatters by
    :data:`SPREAD_COV` (2 %) from cycle to cycle: each cycle its own true mass. One estimator call
    and one temperature prior per file (a file's prior error is common to its cycles).

**The description is drawn.** Each item (each file in ``mass-spread``) draws every quantity of
its engine file's ``[uncertainty]`` table from its declared distribution
(:func:`mismatch.draw_description`: the plant's compression ratio, cv level, wall temperature
and heat-transfer scale, the data's TDC phase and pegging error) and each item's IVC-temperature
prior is the truth + N(0, 15 K), stated as 15 K. An honest error bar then has z-scores of
RMS 1 on every class, so the issue's "RMS z 0.7-1.3" is a fair target; with the description
exact (``drawn=False``) an honest budget over-covers. The files keep their base engine's
table (``paper-si-1.2``: CR 0.3; ``yanmar-l100v``: CR 0.5; both TDC 0.3 deg, cv 1.5 %, heat
30 %, wall 30 K, pegging 0.05 bar).

Plant traces are cached in memory (``lru_cache``) and in ``.npz`` files in a temporary
directory (:func:`cache_dir`), keyed by the class, size, seed, :data:`TRACES_VERSION` and the
source of the mismatch bench and the plant package: a second bench run with new estimators re-uses them.

:func:`run_bench` runs every method on every class and on the shared Yanmar files
(:func:`yanmar_records`) and :func:`targets` checks issue 19's "Done when" lines.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tempfile
import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..cyclic_variation import mass_variation
from ..models.description import engine_from_dict, engine_to_dict, load_engine
from . import mismatch as mm
from .harness import run_estimator
from .accuracy import _jsonable
from .plants import PlantParameters, sensor, simulate_closed_cycle
from ..physics.angles import RAD_PER_DEG

__all__ = ["CLASSES", "METHODS", "PRIOR_ONLY", "ClassData", "build_class", "ci_plant", "hcci_plant", "si_plant",
           "engine_spec_for", "mean_cycle_items", "single_items", "write_mpa_csv", "estimate_items", "run_class",
           "cycle_spread", "yanmar_records", "run_bench", "targets", "report_text", "cache_dir"]

SEED = 20261224
NOISE = 0.05e5  # [Pa], white noise per exported cycle
MEAN_CYCLES = 100  # cycles averaged into one mean cycle
MEAN_VARIANTS = 20  # distinct burn draws per mean cycle (each measured MEAN_CYCLES / MEAN_VARIANTS times)
PLANT_STEP = math.radians(0.25)  # [rad], plant output grid (the 0.1-deg class: mismatch.PLANT_RESOLUTION)
SINGLE_RESOLUTION = mm.DATA_RESOLUTION  # [rad], 0.5 deg, single-cycle exports
UNPEGGED_LEVEL = -0.2e5  # [Pa], measured minus true level of the unpegged class
SPREAD_COV = 0.02  # [-], cycle-to-cycle CoV of the IVC pressure (and so of the mass)
SPREAD_CYCLES = 100
BOOST_SWEEP = (1.7e5, 2.3e5, 2.9e5, 3.5e5)  # [Pa] at IVC
HCCI_RESIDUALS = (0.30, 0.40, 0.49)  # [-], burned-gas mass fraction at IVC
MAX_RESIDUAL_OPTION = 0.49  # the estimators accept residual_fraction < 0.5
CI_SPEED, HCCI_SPEED = 1200.0, 1500.0  # [rpm]
PRIOR_STD = mm.PRIOR_TEMPERATURE_STD  # [K]
METHODS = ("mle", "ekf", "ukf", "hgo", "ideal-gas-ivc")
PRIOR_ONLY = "ideal-gas-ivc"
#: methods run on the first N items of a class only (the robust observer takes ~0.4 s a cycle)
ITEM_CAP = {"hgo": 12}
QUICK_ITEM_CAP = {"hgo": 3}
#: items per class: (quick, full); ci-boost counts per boost point, mass-spread files
ITEMS = {"quick": 3, "full": 30}
CI_ITEMS_PER_POINT = {"quick": 1, "full": 8}
SPREAD_FILES = {"quick": 1, "full": 3}
YANMAR_QUICK_CYCLES = 10


@dataclass(frozen=True)
class ClassData:
    """The items of one class of data.

    Attributes
    ----------
    key, label : str
    theta : array (n,) [rad], the items' common grid
    pressure : array (items, n) [Pa], what the estimators get
    truths : array (items,) [kg], true trapped mass (cylinder + crevice at IVC)
    priors : array (items,) [K], IVC-temperature prior of each item (equal within a file)
    pressure_ivc, temperature_ivc : array (items,) [Pa], [K], the plant's state at IVC
    file_ids : array (items,) of int; the items of one file are estimated in one call
    specs : tuple of EngineSpec, one per item
    plants : tuple of PlantParameters, one per item (the drawn plant; a mean cycle's burn varies)
    speed_rpm : float [rpm]
    cycles : array (items, mean cycles, n) [Pa] or None, the averaged cycles (``keep_cycles``)
    """

    key: str
    label: str
    theta: np.ndarray
    pressure: np.ndarray
    truths: np.ndarray
    priors: np.ndarray
    pressure_ivc: np.ndarray
    temperature_ivc: np.ndarray
    file_ids: np.ndarray
    specs: tuple
    plants: tuple
    speed_rpm: float
    cycles: np.ndarray | None = None

    @property
    def n_items(self) -> int:
        return int(self.truths.size)


# ------------------------------------------------------------------------------ plants and files
def si_plant() -> PlantParameters:
    """The mismatch bench's SI plant at its mid-load point (3000 rpm, 6 bar closed-phase IMEP)."""
    return mm.nominal_plant(mm.MID_LOAD_SPEED, mm.MID_LOAD_IMEP)


def ci_plant(pressure_ivc: float = 2.6e5, residual_fraction: float = 0.03) -> PlantParameters:
    """Large-bore boosted CI plant (bore 130 mm, stroke 155 mm, CR 18, 1200 rpm) at IVC pressure [Pa]
    and burned-gas fraction [-]; burn at TDC with a short premixed first Wiebe."""
    return PlantParameters(bore=0.130, stroke=0.155, rod=0.255, compression_ratio=18.0, ivc=-143.0 * RAD_PER_DEG,
                           evo=125.0 * RAD_PER_DEG, speed_rpm=CI_SPEED, pressure_ivc=pressure_ivc, temperature_ivc=340.0,
                           residual_fraction=residual_fraction, wall_temperature=450.0, crevice_volume=0.6e-6,
                           burn_start=0.0, burn_duration=55.0 * RAD_PER_DEG, wiebe_first_fraction=0.15,
                           wiebe_first_duration=12.0 * RAD_PER_DEG, equivalence_ratio=0.5)


def hcci_plant(residual_fraction: float = 0.4) -> PlantParameters:
    """Boosted HCCI plant (bore 102 mm, stroke 120 mm, CR 14.5, 1500 rpm, 1.8 bar and 420 K at IVC),
    lean propane with burned-gas fraction [-]; heat release after TDC (start +2 deg, 20 deg)."""
    return PlantParameters(bore=0.102, stroke=0.120, rod=0.192, compression_ratio=14.5, ivc=-150.0 * RAD_PER_DEG,
                           evo=130.0 * RAD_PER_DEG, speed_rpm=HCCI_SPEED, pressure_ivc=1.8e5, temperature_ivc=420.0,
                           residual_fraction=residual_fraction, wall_temperature=430.0, crevice_volume=0.3e-6,
                           burn_start=2.0 * RAD_PER_DEG, burn_duration=20.0 * RAD_PER_DEG, wiebe_first_fraction=0.1,
                           wiebe_first_duration=6.0 * RAD_PER_DEG, equivalence_ratio=0.4)


def engine_spec_for(plant: PlantParameters, name: str, base: str = "yanmar-l100v"):
    """An engine file for ``plant``: the shipped ``base`` file's TOML structure with geometry, valve
    timing, wall temperature, combustion timing, boundary and gas replaced, validated as a user's
    file is (:func:`~enclosed_mass.models.description.engine_from_dict`). The gas is the constant r and cv
    matched to the plant's mixture (:func:`mismatch.matched_gas`); ``[uncertainty]`` is the base's."""
    doc = engine_to_dict(load_engine(base))
    doc["engine"].update(name=name, source=f"built in code for {name} (studies.plant_classes) from {base}")
    doc["geometry"].update(bore_mm=plant.bore * 1e3, stroke_mm=plant.stroke * 1e3, rod_mm=plant.rod * 1e3,
                           compression_ratio=plant.compression_ratio)
    doc["valves"]["intake"]["closes_deg"] = math.degrees(plant.ivc)
    doc["valves"]["exhaust"]["opens_deg"] = math.degrees(plant.evo)
    doc["heat_transfer"]["wall_temperature_K"] = plant.wall_temperature
    doc["combustion"].update(ignition_deg=math.degrees(plant.burn_start),
                             duration_deg=math.degrees(plant.burn_duration))
    doc["boundary"].update(intake_pressure_bar=plant.pressure_ivc / 1e5, intake_temperature_K=plant.temperature_ivc)
    r, cv = mm.matched_gas(plant)
    doc["gas"].update(model="constant", r_J_per_kgK=r, cv_J_per_kgK=cv)
    return engine_from_dict(doc, where=f"<{name}>")


def si_spec():
    """The SI classes' engine file: the mismatch bench's ``paper-si-1.2`` with the matched gas,
    keeping the shipped ``[uncertainty]`` table."""
    cond = mm.MismatchCondition("nominal, gas matched", "plant classes")
    return mm.file_spec(cond, si_plant()).replace(uncertainty=load_engine(mm.ENGINE).uncertainty)


def _ci_spec():
    """The ``ci-boost`` class's one engine file for the whole sweep."""
    return engine_spec_for(ci_plant(), "ci-130mm-boost")


def _unpegged_plant() -> PlantParameters:
    """The ``unpegged`` class's turbo-diesel plant: the CI engine at 2.3 bar with 15 % EGR."""
    return ci_plant(2.3e5, residual_fraction=0.15)


def _hcci_specs() -> dict:
    """The ``hcci-egr`` class's engine files: burned-gas fraction -> EngineSpec."""
    return {x: engine_spec_for(hcci_plant(x), f"hcci-egr-{round(100 * x)}") for x in HCCI_RESIDUALS}


def _draws(spec, n: int, rng, drawn: bool) -> dict:
    """Per-item description draws (:func:`mismatch.draw_description`); neutral when not ``drawn``."""
    d = mm.draw_description(spec.uncertainty, n, rng)
    if drawn:
        return d
    return dict(compression_ratio=np.zeros(n), tdc_phase=np.zeros(n), cv_scale=np.ones(n), heat_scale=np.ones(n),
                wall_temperature=np.zeros(n), offset=np.zeros(n))


def _condition(plant: PlantParameters, resolution: float) -> mm.MismatchCondition:
    return mm.MismatchCondition("plant class", "plant classes", speed_rpm=plant.speed_rpm, sigma=NOISE,
                                resolution=resolution)


def _priors(temperatures, file_ids, rng) -> np.ndarray:
    """Truth + N(0, PRIOR_STD) [K], one draw per file."""
    t = np.asarray(temperatures, dtype=float)
    z = rng.standard_normal(int(np.max(file_ids)) + 1)
    return t + PRIOR_STD * z[np.asarray(file_ids)]


# ------------------------------------------------------------------------------ items
def mean_cycle_items(nominals, spec, rng, resolutions, *, drawn: bool = True, mean_cycles: int = MEAN_CYCLES,
                     variants: int = MEAN_VARIANTS, keep_cycles: bool = False) -> dict:
    """Ensemble-mean cycles, one item per plant of ``nominals``.

    Each item's plant gets the drawn description (:func:`_draws`), then ``variants`` burn
    draws (:func:`mismatch._ccv_plant`), each exported ``mean_cycles / variants`` times with its
    own noise, TDC phase and pegging error of the item; the item is their :func:`sensor.mean_cycle`.

    Parameters
    ----------
    nominals : sequence of PlantParameters, one per item
    spec : EngineSpec, the file (its ``[uncertainty]`` is drawn)
    rng : numpy Generator
    resolutions : sequence of float [rad], export grids (each item is made at every one, the
        same cycles with their own noise)
    drawn : bool
    mean_cycles, variants : int, ``mean_cycles`` a multiple of ``variants``
    keep_cycles : bool, return the averaged cycles too

    Returns
    -------
    dict: ``arrays`` ({resolution: (theta [rad], pressure (items, n) [Pa])}), ``cycles``
    ({resolution: (items, mean_cycles, n) [Pa]} or None), ``truths`` (items,) [kg], ``plants``
    (the drawn plant of each item)
    """
    if mean_cycles % variants:
        raise ValueError(f"mean_cycles = {mean_cycles} must be a multiple of variants = {variants}")
    draws = _draws(spec, len(nominals), rng, drawn)
    plants = [mm._drawn_plants(p, {k: v[i:i + 1] for k, v in draws.items()})[0] for i, p in enumerate(nominals)]
    out = {res: [] for res in resolutions}
    kept = {res: [] for res in resolutions}
    truths = []
    for i, pr in enumerate(plants):
        traces = [simulate_closed_cycle(mm._ccv_plant(pr, rng), resolution=PLANT_STEP) for _ in range(variants)]
        truths.append(traces[0].trapped_mass)  # the burn does not change the charge at IVC
        for res in resolutions:
            cond = _condition(pr, res)
            parts = [mm._export(t, cond, rng, mean_cycles // variants, phase=float(draws["tdc_phase"][i]),
                                offset=float(draws["offset"][i])) for t in traces]
            th = parts[0][0]
            cyc = np.concatenate([p for _, p in parts])
            out[res].append((th, sensor.mean_cycle(cyc)))
            if keep_cycles:
                kept[res].append(cyc)
    arrays = {res: (rows[0][0], np.array([p for _, p in rows])) for res, rows in out.items()}
    return dict(arrays=arrays, cycles={res: np.array(c) for res, c in kept.items()} if keep_cycles else None,
                truths=np.array(truths), plants=plants)


def single_items(nominals, spec, rng, resolution, *, drawn: bool = True, level: float | None = None,
                 draw_per: np.ndarray | None = None, plant_step: float = PLANT_STEP) -> dict:
    """Single noisy cycles, one per plant of ``nominals``.

    Parameters
    ----------
    nominals : sequence of PlantParameters
    spec : EngineSpec, whose ``[uncertainty]`` is drawn
    rng : numpy Generator
    resolution : float [rad], export grid
    drawn : bool
    level : float [Pa], optional, a fixed pegging error instead of the drawn one
    draw_per : array of int, optional, the description draw each item takes (items of one
        file share one draw); default one draw per item
    plant_step : float [rad], plant output grid

    Returns
    -------
    dict: ``theta`` [rad], ``pressure`` (items, n) [Pa], ``truths`` [kg], ``plants``
    """
    idx = np.arange(len(nominals)) if draw_per is None else np.asarray(draw_per)
    draws = _draws(spec, int(idx.max()) + 1, rng, drawn)
    rows, truths, plants = [], [], []
    for i, p in enumerate(nominals):
        j = int(idx[i])
        pr = mm._drawn_plants(p, {k: v[j:j + 1] for k, v in draws.items()})[0]
        res = simulate_closed_cycle(pr, resolution=plant_step)
        th, pc = mm._export(res, _condition(pr, resolution), rng, 1, phase=float(draws["tdc_phase"][j]),
                            offset=float(draws["offset"][j]) if level is None else level)
        rows.append(pc[0])
        truths.append(res.trapped_mass)
        plants.append(pr)
    return dict(theta=th, pressure=np.array(rows), truths=np.array(truths), plants=plants)


def _closed_only(theta, pressure, ivc: float, evo: float):
    """An export holding only IVC..EVO (the first sample exactly at IVC)."""
    th, p = sensor.start_at(theta, pressure, ivc)
    keep = th <= evo + 1e-9
    return th[keep], p[..., keep]


def write_mpa_csv(path, theta, pressure, decimals: int = 5) -> Path:
    """Write cycles as a long CSV in MPa: ``cycle,crank_angle_deg,pressure_MPa``.

    Parameters
    ----------
    path : str or Path (overwritten)
    theta : array (n,) [rad]; pressure : array (cycles, n) [Pa]
    decimals : int, digits of the MPa column (5: a 10 Pa step)
    """
    p = np.atleast_2d(np.asarray(pressure, dtype=float))
    n = theta.size
    table = np.column_stack([np.repeat(np.arange(1, p.shape[0] + 1), n), np.tile(np.degrees(theta), p.shape[0]),
                             p.ravel() / 1e6])
    path = Path(path)
    np.savetxt(path, table, delimiter=",", header="cycle,crank_angle_deg,pressure_MPa", comments="",
               fmt=["%d", "%.4f", f"%.{decimals}f"])
    return path


def _read_back_mpa(theta, pressure):
    """The MPa CSV round trip through the command line's reader: (theta [rad], pressure [Pa])."""
    from ..io import read_pressure

    with tempfile.TemporaryDirectory() as tmp:
        data = read_pressure(write_mpa_csv(Path(tmp) / "mpa.csv", theta, pressure))
    if data.pressure.shape != np.shape(pressure) or not np.allclose(data.theta, theta, atol=1e-6):
        raise ValueError(f"the MPa file read back as {data.pressure.shape} samples on another grid")
    return data.theta, data.pressure


# ------------------------------------------------------------------------------ classes
def _data(key, label, theta, pressure, truths, plants, specs, speed, rng, *, file_ids=None,
          cycles=None) -> ClassData:
    n = len(truths)
    file_ids = np.arange(n) if file_ids is None else np.asarray(file_ids)
    t_ivc = np.array([p.temperature_ivc for p in plants])
    return ClassData(key, label, np.asarray(theta), np.asarray(pressure), np.asarray(truths, dtype=float),
                     _priors(t_ivc, file_ids, rng), np.array([p.pressure_ivc for p in plants]), t_ivc, file_ids,
                     tuple(specs) if isinstance(specs, (list, tuple)) else (specs,) * n, tuple(plants), float(speed), cycles)


def _build_mean_si(key, n, seed, drawn, keep_cycles, mean_cycles=MEAN_CYCLES, variants=MEAN_VARIANTS, **_):
    rng = np.random.default_rng(seed)
    spec = si_spec()
    res = 1.0 * RAD_PER_DEG if key == "mean-1deg" else 0.25 * RAD_PER_DEG
    items = mean_cycle_items([si_plant()] * n, spec, rng, [res], drawn=drawn, keep_cycles=keep_cycles,
                             mean_cycles=mean_cycles, variants=variants)
    th, p = items["arrays"][res]
    label = (f"SI mean of {mean_cycles} cycles (CCV), {math.degrees(res):g} deg, 3000 rpm 6 bar, gas matched")
    return _data(key, label, th, p, items["truths"], items["plants"], spec, mm.MID_LOAD_SPEED, rng,
                 cycles=items["cycles"][res] if keep_cycles else None)


def _build_closed_only(key, n, seed, drawn, keep_cycles, **_):
    rng = np.random.default_rng(seed)
    spec, pr = si_spec(), si_plant()
    items = single_items([pr] * n, spec, rng, SINGLE_RESOLUTION, drawn=drawn)
    th, p = _closed_only(items["theta"], items["pressure"], pr.ivc, pr.evo)
    return _data(key, "SI single cycles, export IVC..EVO only (starts at IVC), 0.5 deg, gas matched", th, p,
                 items["truths"], items["plants"], spec, mm.MID_LOAD_SPEED, rng)


def _build_ci(key, n, seed, drawn, keep_cycles, mean_cycles=MEAN_CYCLES, variants=MEAN_VARIANTS, **_):
    rng = np.random.default_rng(seed)
    spec = _ci_spec()
    nominals = [ci_plant(p) for p in BOOST_SWEEP for _ in range(n)]
    items = mean_cycle_items(nominals, spec, rng, [1.0 * RAD_PER_DEG], drawn=drawn, keep_cycles=keep_cycles,
                             mean_cycles=mean_cycles, variants=variants)
    th, p = items["arrays"][1.0 * RAD_PER_DEG]
    ivc = nominals[0].ivc
    th, p = sensor.start_at(th, p, ivc)
    cycles = sensor.start_at(th, items["cycles"][1.0 * RAD_PER_DEG], ivc)[1] if keep_cycles else None
    label = ("CI bore 130 mm CR 18, 1200 rpm, boost 1.7/2.3/2.9/3.5 bar at IVC, burn at TDC, mean of "
             f"{mean_cycles} cycles at 1 deg starting at IVC, gas matched (one file for the sweep)")
    return _data(key, label, th, p, items["truths"], items["plants"], spec, CI_SPEED, rng, cycles=cycles)


def _build_hcci(key, n, seed, drawn, keep_cycles, mean_cycles=MEAN_CYCLES, variants=MEAN_VARIANTS, **_):
    rng = np.random.default_rng(seed)
    per = [HCCI_RESIDUALS[i % len(HCCI_RESIDUALS)] for i in range(n)]
    specs_by = _hcci_specs()
    items = mean_cycle_items([hcci_plant(x) for x in per], specs_by[per[0]], rng, [0.25 * RAD_PER_DEG], drawn=drawn,
                             keep_cycles=keep_cycles, mean_cycles=mean_cycles, variants=variants)
    th, p = items["arrays"][0.25 * RAD_PER_DEG]
    label = (f"HCCI 30-49 % burned gas at IVC, 1500 rpm 1.8 bar, heat release after TDC, mean of {mean_cycles} "
             "cycles at 0.25 deg, gas matched to each mixture, residual fraction given to the estimators")
    d = _data(key, label, th, p, items["truths"], items["plants"], [specs_by[x] for x in per], HCCI_SPEED, rng,
              cycles=items["cycles"][0.25 * RAD_PER_DEG] if keep_cycles else None)
    return d


def _build_unpegged(key, n, seed, drawn, keep_cycles, **_):
    rng = np.random.default_rng(seed)
    pr = _unpegged_plant()
    spec = engine_spec_for(pr, "ci-130mm-egr")
    items = single_items([pr] * n, spec, rng, mm.PLANT_RESOLUTION, drawn=drawn, level=UNPEGGED_LEVEL,
                         plant_step=mm.PLANT_RESOLUTION)
    label = "CI 2.3 bar, 15 % EGR, single cycles at 0.1 deg, unpegged: level 0.2 bar low, gas matched"
    return _data(key, label, items["theta"], items["pressure"], items["truths"], items["plants"], spec, CI_SPEED, rng)


def _build_mpa(key, n, seed, drawn, keep_cycles, **_):
    rng = np.random.default_rng(seed)
    spec, pr = si_spec(), si_plant()
    items = single_items([pr] * n, spec, rng, SINGLE_RESOLUTION, drawn=drawn)
    return _data(key, "SI single cycles, 0.5 deg, long CSV in MPa read back by io.read_pressure, gas matched",
                 items["theta"], items["pressure"], items["truths"], items["plants"], spec, mm.MID_LOAD_SPEED, rng)


def _build_spread(key, n_files, seed, drawn, keep_cycles, cycles_per_file=SPREAD_CYCLES, **_):
    rng = np.random.default_rng(seed)
    spec, pr = si_spec(), si_plant()
    file_ids = np.repeat(np.arange(n_files), cycles_per_file)
    scatter = 1.0 + SPREAD_COV * rng.standard_normal(file_ids.size)
    nominals = [mm._ccv_plant(dataclasses.replace(pr, pressure_ivc=pr.pressure_ivc * s), rng) for s in scatter]
    items = single_items(nominals, spec, rng, SINGLE_RESOLUTION, drawn=drawn, draw_per=file_ids)
    label = (f"SI files of {cycles_per_file} single cycles, 0.5 deg, IVC pressure (mass) CoV "
             f"{100 * SPREAD_COV:g} %, one prior and one call per file, gas matched")
    return _data(key, label, items["theta"], items["pressure"], items["truths"], items["plants"], spec,
                 mm.MID_LOAD_SPEED, rng, file_ids=file_ids)


#: class key -> (builder, items "quick"/"full" table): the bench's classes in print order
CLASSES = {
    "mean-1deg": (_build_mean_si, ITEMS),
    "mean-0.25deg": (_build_mean_si, ITEMS),
    "closed-only": (_build_closed_only, ITEMS),
    "ci-boost": (_build_ci, CI_ITEMS_PER_POINT),
    "hcci-egr": (_build_hcci, ITEMS),
    "unpegged": (_build_unpegged, ITEMS),
    "mpa-csv": (_build_mpa, ITEMS),
    "mass-spread": (_build_spread, SPREAD_FILES),
}
_CLASS_SEEDS = {k: SEED + 7919 * i for i, k in enumerate(CLASSES)}


def cache_dir() -> Path:
    """Directory of the ``.npz`` plant-trace cache (under the system's temporary directory)."""
    return Path(tempfile.gettempdir()) / "enclosed-mass-plant-classes"


#: bump when a class builder (or a constant it uses) changes what it makes; the cache key also
#: holds the source of the mismatch bench and of the plant package
TRACES_VERSION = 1


def _source_hash() -> str:
    here = Path(__file__).resolve().parent
    files = [here / "mismatch.py", *sorted((here / "plants").glob("*.py"))]
    blob = str(TRACES_VERSION).encode() + b"".join(f.read_bytes() for f in files)
    return hashlib.sha1(blob).hexdigest()[:16]


_ARRAYS = ("theta", "pressure", "truths", "priors", "pressure_ivc", "temperature_ivc", "file_ids")


def build_class(key: str, size: int, seed: int | None = None, *, drawn: bool = True, keep_cycles: bool = False,
                cache: bool = True, **shape) -> ClassData:
    """The items of class ``key`` (:data:`CLASSES`).

    Parameters
    ----------
    key : str
    size : int, items (``ci-boost``: per boost point; ``mass-spread``: files of
        :data:`SPREAD_CYCLES` cycles)
    seed : int, optional, default the class's bench seed
    drawn : bool, draw the description per item (see the module docstring)
    keep_cycles : bool, keep a mean cycle's averaged cycles (mean-cycle classes; not cached)
    cache : bool, use the in-memory and ``.npz`` caches (:func:`cache_dir`)
    **shape : ``mean_cycles``, ``variants`` (mean-cycle classes), ``cycles_per_file``
        (``mass-spread``): smaller items for tests (not cached)

    Raises
    ------
    ValueError
        Unknown class or a size < 1.
    """
    if key not in CLASSES:
        raise ValueError(f"unknown class {key!r}; classes: {list(CLASSES)}")
    if not (isinstance(size, int) and size >= 1):
        raise ValueError(f"size = {size!r} must be an integer >= 1")
    seed = _CLASS_SEEDS[key] if seed is None else int(seed)
    unknown = set(shape) - {"mean_cycles", "variants", "cycles_per_file"}
    if unknown:
        raise ValueError(f"unknown shape argument(s) {sorted(unknown)}")
    if keep_cycles or not cache or shape:
        data = CLASSES[key][0](key, size, seed, drawn, keep_cycles, **shape)
    else:
        data = _cached_class(key, size, seed, drawn)
    if key == "mpa-csv":  # the reader's path on every call (the cache holds the Pa traces)
        th, p = _read_back_mpa(data.theta, data.pressure)
        data = dataclasses.replace(data, theta=th, pressure=p)
    return data


@lru_cache(maxsize=32)
def _cached_class(key: str, size: int, seed: int, drawn: bool) -> ClassData:
    path = cache_dir() / f"{key}-{size}-{seed}-{int(drawn)}-{_source_hash()}.npz"
    if path.is_file():
        try:
            z = np.load(path, allow_pickle=False)
            plants = tuple(PlantParameters(**d) for d in json.loads(str(z["plants"])))
            arrays = {k: z[k] for k in _ARRAYS}
            return ClassData(key, str(z["label"]), specs=_specs_of(key, plants), plants=plants,
                             speed_rpm=float(z["speed_rpm"]), **arrays)
        except (OSError, ValueError, KeyError):
            pass  # an unreadable cache entry is rebuilt
    data = CLASSES[key][0](key, size, seed, drawn, False)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, label=data.label, speed_rpm=data.speed_rpm,
                 plants=json.dumps([dataclasses.asdict(p) for p in data.plants]),
                 **{k: getattr(data, k) for k in _ARRAYS})
        tmp.replace(path)
    except OSError:
        pass  # no cache, same results
    return data


def _specs_of(key: str, plants) -> tuple:
    """The specs per item of a cached class, rebuilt as its builder makes them."""
    n = len(plants)
    if key in ("mean-1deg", "mean-0.25deg", "closed-only", "mpa-csv", "mass-spread"):
        return (si_spec(),) * n
    if key == "ci-boost":
        return (_ci_spec(),) * n
    if key == "unpegged":
        return (engine_spec_for(_unpegged_plant(), "ci-130mm-egr"),) * n
    by = _hcci_specs()
    return tuple(by[p.residual_fraction] for p in plants)


# ------------------------------------------------------------------------------ estimators
def _item_options(data: ClassData, i: int, method: str) -> dict:
    """Estimator options of item ``i``: HCCI gets its residual fraction (not hgo: its reduced
    model has no residual gas and refuses the option)."""
    if data.key == "hcci-egr" and method != "hgo":
        return dict(residual_fraction=min(data.plants[i].residual_fraction, MAX_RESIDUAL_OPTION))
    return {}


def estimate_items(data: ClassData, method: str, n: int | None = None) -> list:
    """``method`` on the first ``n`` items (default all), the items of one file in one call with
    the file's prior: one (CycleEstimate or None, error message) per item, in order."""
    n = data.n_items if n is None else n
    idx = np.arange(n)
    cycles = [None] * n
    for f in dict.fromkeys(data.file_ids[:n].tolist()):
        rows = idx[data.file_ids[:n] == f]
        i0 = int(rows[0])
        out = run_estimator(method, "compression", data.theta, data.pressure[rows], data.specs[i0],
                            data.speed_rpm, prior_temperature=float(data.priors[i0]),
                            prior_temperature_std=PRIOR_STD, **_item_options(data, i0, method))
        for j, c in zip(rows, out):
            cycles[int(j)] = c
    return cycles


def run_class(data: ClassData, methods=METHODS, caps=None) -> dict:
    """Every method on the items of one class (files of several items in one call each).

    ``caps``: method -> the number of first items it runs on (default :data:`ITEM_CAP`).

    Returns
    -------
    dict (JSON-able): ``key``, ``label``, ``n_items``, ``truth_mg`` (min, max), ``methods``:
    name -> :func:`mismatch.metrics` figures plus ``items``, ``masses``, ``standard_errors_all``,
    ``cycle_standard_errors`` [kg] per item run (NaN where not ok), ``statuses``, ``seconds``,
    then ``prior_se`` (median prior-only SE on the method's ok items [-]), ``se_ratio`` and, for
    ``mass-spread``, ``spread`` (:func:`cycle_spread`)
    """
    caps = ITEM_CAP if caps is None else caps
    names = list(dict.fromkeys([*methods, PRIOR_ONLY]))
    rec = dict(key=data.key, label=data.label, n_items=data.n_items,
               truth_mg=[float(data.truths.min() * 1e6), float(data.truths.max() * 1e6)],
               pressure_ivc_bar=[float(data.pressure_ivc.min() / 1e5), float(data.pressure_ivc.max() / 1e5)],
               methods={})
    for name in names:
        t0 = time.perf_counter()
        n = min(data.n_items, caps.get(name, data.n_items))
        cycles = estimate_items(data, name, n)
        r = mm.metrics(data.truths[:n], cycles)
        ok = [c is not None and c.ok for c, _ in cycles]
        r["items"] = n
        r["masses"] = [c.mass if o else math.nan for (c, _), o in zip(cycles, ok)]
        r["standard_errors_all"] = [c.standard_error if o else math.nan for (c, _), o in zip(cycles, ok)]
        r["cycle_standard_errors"] = [getattr(c, "cycle_standard_error", math.nan) if o else math.nan
                                      for (c, _), o in zip(cycles, ok)]
        r["statuses"] = ["exception" if c is None else c.status for c, _ in cycles]
        r["messages"] = sorted({(c.message if c is not None else msg)[:160] for c, msg in cycles
                                if c is None or not c.ok})[:5]
        r["seconds"] = time.perf_counter() - t0
        rec["methods"][name] = r
    prior = np.array(rec["methods"][PRIOR_ONLY]["standard_errors_all"]) / data.truths
    for r in rec["methods"].values():
        se = np.array(r["standard_errors_all"]) / data.truths[:r["items"]]
        both = np.isfinite(se) & np.isfinite(prior[:se.size])
        r["prior_se"] = float(np.median(prior[:se.size][both])) if both.any() else math.nan
        r["se_ratio"] = float(np.median(se[both]) / r["prior_se"]) if both.any() and r["prior_se"] > 0 else math.nan
        if data.key == "mass-spread":
            r["spread"] = cycle_spread(data, r)
    return rec


def cycle_spread(data: ClassData, r: dict) -> dict:
    r"""Cycle-to-cycle figures of a multi-cycle class, per file and pooled.

    Per file with >= 3 ok cycles: the true CoV :math:`s(m_t)/\bar m_t`, the estimated one
    (:func:`enclosed_mass.cyclic_variation.mass_variation` of the masses and the cycles'
    ``cycle_standard_error`` :math:`\sigma_c`; NaN if the result has none), the raw CoV of the
    estimates, and the z against the file's mean error,
    :math:`z_i = (\hat m_i - m_{t,i} - \overline{(\hat m - m_t)})/\sigma_{c,i}`, its RMS.

    Returns
    -------
    dict: ``files`` (list of per-file dicts: ``n_ok``, ``cov_true``, ``cov_estimated``,
    ``cov_raw``, ``rms_z_cycle`` [-]), ``max_cov_error`` [-] (largest
    :math:`|CoV_{est} - CoV_{true}|`), ``rms_z_cycle`` (pooled over the files)
    """
    n = r["items"]
    m, cse = np.array(r["masses"]), np.array(r["cycle_standard_errors"], dtype=float)
    t, fid = data.truths[:n], data.file_ids[:n]
    files, zs = [], []
    for f in dict.fromkeys(fid.tolist()):
        sel = (fid == f) & np.isfinite(m)
        if sel.sum() < 3:
            files.append(dict(file=int(f), n_ok=int(sel.sum())))
            continue
        mf, tf, cf = m[sel], t[sel], cse[sel]
        e = mf - tf
        est = mass_variation(mf, cf).cov if np.all(np.isfinite(cf)) else math.nan  # the library's estimate
        z = (e - e.mean()) / cf
        zs.append(z)
        files.append(dict(file=int(f), n_ok=int(sel.sum()), cov_true=float(np.std(tf, ddof=1) / tf.mean()),
                          cov_estimated=est, cov_raw=float(np.std(mf, ddof=1) / mf.mean()),
                          rms_z_cycle=float(np.sqrt(np.mean(z**2)))))
    errs = [abs(d["cov_estimated"] - d["cov_true"]) for d in files if "cov_true" in d]
    allz = np.concatenate(zs) if zs else np.array([])
    return dict(files=files, max_cov_error=float(max(errs)) if errs and np.all(np.isfinite(errs)) else math.nan,
                rms_z_cycle=float(np.sqrt(np.mean(allz**2))) if allz.size else math.nan)


# ------------------------------------------------------------------------------ shared Yanmar files
def yanmar_records(methods=METHODS, *, quick: bool = False, data_dir=None) -> dict:
    """Every method on the shared Yanmar L100V files with the shipped ``yanmar-l100v`` file.

    Motored: the share of cycles with a number. Fired: the mean mass of the ok cycles against
    the trapped reference of :func:`yanmar_fired.fired_study` (air flow + DME + residual,
    about 404 mg), in units of the mean reported standard error.

    Returns
    -------
    dict: ``skipped`` (the reason, the files absent) or ``reference_mg``, ``cycles`` and per
    method ``motored`` and ``fired`` (the :func:`yanmar_fired.run_estimator` summaries plus
    ``share_ok``, ``error``, ``z``)
    """
    from . import yanmar_fired as yf
    from .realdata import FILES

    try:
        files = yf.load_files(data_dir, cycles=YANMAR_QUICK_CYCLES if quick else None)
        ref = yf.fired_study(data_dir, estimators=False)["reference"]["trapped_kg"]
    except FileNotFoundError as exc:
        return dict(skipped=str(exc))
    spec = load_engine("yanmar-l100v")
    out = dict(reference_mg=ref * 1e6, cycles=int(files["motored"].n_cycles), methods={})
    for name in methods:
        rec = {}
        for key, d in files.items():
            t0 = time.perf_counter()
            try:
                r = yf.run_estimator(d.theta, d.pressure, spec, FILES[key][1], method=name)
            except Exception as exc:  # recorded: every method gets a line
                r = dict(n_ok=0, n_cycles=d.n_cycles, mean_mass_kg=math.nan, mean_se_kg=math.nan,
                         statuses=["exception"] * d.n_cycles, error_message=f"{type(exc).__name__}: {exc}")
            r.pop("masses_kg", None)
            st = r.pop("statuses")
            r["status"] = {s: st.count(s) for s in sorted(set(st))}
            r["share_ok"] = r["n_ok"] / r["n_cycles"]
            if key == "fired":
                r["error"] = r["mean_mass_kg"] / ref - 1.0
                r["z"] = (r["mean_mass_kg"] - ref) / r["mean_se_kg"] if r["mean_se_kg"] > 0 else math.nan
            r["seconds"] = time.perf_counter() - t0
            rec[key] = r
        out["methods"][name] = rec
    return out


# ------------------------------------------------------------------------------ bench
def run_bench(*, quick: bool = False, methods=METHODS, classes=None, items: int | None = None, progress: bool = True,
              yanmar: bool = True, data_dir=None, cache: bool = True) -> dict:
    """Every method on every class (and on the Yanmar files); the result is JSON-able.

    Parameters
    ----------
    quick : bool, :data:`ITEMS` "quick" sizes and :data:`QUICK_ITEM_CAP`
    methods : sequence of estimator method names (``ideal-gas-ivc`` always runs: the prior-only
        reference)
    classes : sequence of class keys, optional (default all)
    items : int, optional, size of every class (see :func:`build_class`)
    progress : bool, print a line per class
    yanmar : bool, run the shared Yanmar files (skipped cleanly when absent)
    data_dir : path of the Yanmar files, optional
    cache : bool, use the plant-trace caches
    """
    from ..estimators import DEFAULT_METHOD, METHODS as KNOWN

    unknown = [m for m in methods if m not in KNOWN]
    if unknown:
        raise ValueError(f"unknown method(s) {unknown}; known: {sorted(KNOWN)}")
    keys = list(CLASSES) if classes is None else list(classes)
    bad = [k for k in keys if k not in CLASSES]
    if bad:
        raise ValueError(f"unknown class(es) {bad}; classes: {list(CLASSES)}")
    size_key = "quick" if quick else "full"
    caps = QUICK_ITEM_CAP if quick else ITEM_CAP
    t0 = time.perf_counter()
    records = []
    for k in keys:
        t1 = time.perf_counter()
        data = build_class(k, items or CLASSES[k][1][size_key], cache=cache)
        t2 = time.perf_counter()
        rec = run_class(data, methods, caps)
        rec["seconds_plant"], rec["seconds_estimators"] = t2 - t1, time.perf_counter() - t2
        records.append(rec)
        if progress:
            print(f"[{len(records)}/{len(keys)}] {k}: {data.n_items} items, plant {t2 - t1:.0f} s, estimators "
                  f"{time.perf_counter() - t2:.0f} s", flush=True)
    ym = yanmar_records(methods, quick=quick, data_dir=data_dir) if yanmar else dict(skipped="not requested")
    if progress:
        print(f"Yanmar: {ym.get('skipped', 'done')}", flush=True)
    return dict(quick=quick, methods=list(methods), default=DEFAULT_METHOD, seconds=time.perf_counter() - t0,
                noise_bar=NOISE / 1e5, records=records, yanmar=ym)


TARGET_MEAN_ERROR = 0.05
TARGET_RMS_Z = (0.7, 1.3)
TARGET_SE_RATIO = 1.5
TARGET_COV_POINTS = 0.003  # [-], +-0.3 percentage points
TARGET_MOTORED_SHARE = 0.95
TARGET_FIRED_Z = 2.0


def targets(result: dict) -> list[dict]:
    """Issue 19's "Done when" lines this bench measures: dicts ``target``, ``value``, ``passed``."""
    d = result["default"]
    rows = []

    def add(target, value, passed):
        rows.append(dict(target=target, value=value, passed=bool(passed)))

    for rec in result["records"]:
        r = rec["methods"].get(d)
        if r is None:
            continue
        k = rec["key"]
        add(f"{k}: default gives a number on 100 % of items", f"{r['n_ok']}/{r['n']}", r["n_ok"] == r["n"])
        add(f"{k}: |mean error| <= 5 %", f"{_pct(r['bias'])} %",
            math.isfinite(r["bias"]) and abs(r["bias"]) <= TARGET_MEAN_ERROR)
        lo, hi = TARGET_RMS_Z
        add(f"{k}: RMS z in 0.7-1.3", _num(r["rms_z"]), math.isfinite(r["rms_z"]) and lo <= r["rms_z"] <= hi)
        add(f"{k}: median SE <= 1.5 x prior-only", f"{_pct(r['median_se'])} % / {_pct(r['prior_se'])} % = "
            f"{_num(r['se_ratio'])}", math.isfinite(r["se_ratio"]) and r["se_ratio"] <= TARGET_SE_RATIO)
        if "spread" in r:
            s = r["spread"]
            add(f"{k}: cycle-to-cycle CoV within +-0.3 points", "; ".join(
                f"true {_pct(f.get('cov_true'), 2)} % est {_pct(f.get('cov_estimated'), 2)} %" for f in s["files"]),
                math.isfinite(s["max_cov_error"]) and s["max_cov_error"] <= TARGET_COV_POINTS)
            add(f"{k}: RMS z against the file's mean error (cycle SE) in 0.7-1.3", _num(s["rms_z_cycle"]),
                math.isfinite(s["rms_z_cycle"]) and lo <= s["rms_z_cycle"] <= hi)
    for name in result["methods"]:
        cwn = sum(rec["methods"][name]["confident_wrong"] for rec in result["records"] if name in rec["methods"])
        add(f"zero confident wrong numbers ({name}, all classes)", str(cwn), cwn == 0)
    ym = result.get("yanmar", {})
    if "skipped" not in ym and d in ym.get("methods", {}):
        mot, fired = ym["methods"][d]["motored"], ym["methods"][d]["fired"]
        add("Yanmar motored: default gives a number on >= 95 % of cycles", f"{mot['n_ok']}/{mot['n_cycles']}",
            mot["share_ok"] >= TARGET_MOTORED_SHARE)
        add(f"Yanmar fired: default within 2 SE of the {ym['reference_mg']:.0f} mg reference",
            f"{_mg(fired['mean_mass_kg'])} mg, SE {_mg(fired['mean_se_kg'])} mg, z {_num(fired['z'])}",
            math.isfinite(fired["z"]) and abs(fired["z"]) <= TARGET_FIRED_Z)
    return rows


def _pct(x, digits=1):
    return "-" if x is None or not np.isfinite(x) else f"{100 * x:.{digits}f}"


def _num(x, digits=2):
    return "-" if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


def _mg(x):
    return "-" if x is None or not np.isfinite(x) else f"{1e6 * x:.0f}"


def _status(st: dict) -> str:
    return " ".join(f"{k}:{v}" for k, v in sorted(st.items()))


def report_text(result: dict) -> str:
    """The bench's tables (markdown) and its PASS/FAIL lines."""
    lines = [f"# Plant classes bench (issue 19, item 6), {'quick' if result['quick'] else 'full'} run, "
             f"{result['seconds']:.0f} s", "",
             "Independent plant (studies.plants: Cantera gri30, own kinematics, Hohenberg wall heat, crevice, "
             "double Wiebe); every item draws its engine file's [uncertainty] table and its IVC-temperature prior "
             "(truth + N(0, 15 K)). Errors relative to each item's true trapped mass, over ok items; z = error / "
             "SE; 'prior SE' = median SE of the prior-only ideal-gas-ivc on the same items, 'ratio' = median SE / "
             "prior SE; CWN = ok, |error| > 10 % and > 3 SE.", ""]
    for rec in result["records"]:
        lines += [f"## {rec['key']}: {rec['label']}", "",
                  f"{rec['n_items']} items, true mass {rec['truth_mg'][0]:.1f}-{rec['truth_mg'][1]:.1f} mg, IVC "
                  f"{rec['pressure_ivc_bar'][0]:.2f}-{rec['pressure_ivc_bar'][1]:.2f} bar", "",
                  "| method | items | ok % | mean err % | RMS err % | RMS z | median SE % | prior SE % | ratio | CWN "
                  "| statuses |", "|---|---|---|---|---|---|---|---|---|---|---|"]
        for name, r in rec["methods"].items():
            lines.append(f"| {name} | {r['n']} | {_pct(r['n_ok'] / r['n'], 0)} | {_pct(r['bias'])} | {_pct(r['rms'])} "
                         f"| {_num(r['rms_z'])} | {_pct(r['median_se'])} | {_pct(r['prior_se'])} | "
                         f"{_num(r['se_ratio'])} | {r['confident_wrong']} | {_status(r['status'])} |")
        spread = [(n, r["spread"]) for n, r in rec["methods"].items() if "spread" in r]
        if spread:
            lines += ["", "| method | file | ok | true CoV % | est. CoV % (cycle SE) | raw CoV % | "
                          "RMS z vs file mean |",
                      "|---|---|---|---|---|---|---|"]
            for name, s in spread:
                for f in s["files"]:
                    lines.append(f"| {name} | {f['file']} | {f['n_ok']} | {_pct(f.get('cov_true'), 2)} | "
                                 f"{_pct(f.get('cov_estimated'), 2)} | {_pct(f.get('cov_raw'), 2)} | "
                                 f"{_num(f.get('rms_z_cycle'))} |")
        msgs = {m for r in rec["methods"].values() for m in r["messages"]}
        if msgs:
            lines += ["", "Messages (first of each method, cut):", ""] + [f"- {m}" for m in sorted(msgs)[:8]]
        lines.append("")
    ym = result.get("yanmar", {})
    lines += ["## Shared Yanmar L100V files (shipped yanmar-l100v engine file)", ""]
    if "skipped" in ym:
        lines.append(f"skipped: {ym['skipped']}")
    else:
        lines += [f"{ym['cycles']} cycles per file; fired reference {ym['reference_mg']:.0f} mg trapped", "",
                  "| method | motored ok | motored statuses | fired mean mg | fired mean SE mg | error % | z | fired "
                  "statuses |", "|---|---|---|---|---|---|---|---|"]
        for name, r in ym["methods"].items():
            mo, fi = r["motored"], r["fired"]
            lines.append(f"| {name} | {mo['n_ok']}/{mo['n_cycles']} | {_status(mo['status'])} | "
                         f"{_mg(fi['mean_mass_kg'])} | {_mg(fi['mean_se_kg'])} | {_pct(fi['error'])} | "
                         f"{_num(fi['z'])} | {_status(fi['status'])} |")
    rows = targets(result)
    lines += ["", f"## Targets of issue 19 (default `{result['default']}`)", ""]
    lines += [f"{'PASS' if t['passed'] else 'FAIL'}  {t['target']}: {t['value']}" for t in rows]
    lines += ["", f"{sum(t['passed'] for t in rows)} of {len(rows)} targets pass", ""]
    return "\n".join(lines)


def write_json(result: dict, path) -> Path:
    """The bench result as JSON (NaN as null)."""
    path = Path(path)
    path.write_text(json.dumps(_jsonable(result), indent=1))
    return path
