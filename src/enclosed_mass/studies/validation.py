r"""Validate the virtual engine against measured motored pressure traces.

Used by ``benchmarks/validate_yanmar.py``, :mod:`enclosed_mass.studies.realdata` and
``tests/test_engine_validation.py``. The figures and :func:`calibrate_motored` are pure
functions of arrays (the simulation is a callable); :func:`calibrate_motored_engine` is
the calibration of an engine file against a measured motored mean cycle, with the
virtual engine as that callable.

Angles here are crank-angle **degrees** (firing TDC at 0), because measured files are
sampled in degrees; pressures are [Pa].

Conventions
-----------
Phase shift ``shift`` [deg]: the sample a file labels ``theta`` is taken to belong to
the true crank angle ``theta + shift`` (a positive shift moves the measured trace later,
as the thermodynamic-loss-angle correction of ``depcik/heat-release`` does).
Offset ``offset`` [Pa]: added to the measured pressure (pegging).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

__all__ = [
    "read_multicycle_text",
    "mean_cycle",
    "unwrap_cycle_deg",
    "on_grid",
    "peg_offset",
    "ClosedPhaseFigures",
    "closed_phase_figures",
    "MotoredCalibration",
    "calibrate_motored",
    "motored_cycle_deg",
    "calibrate_motored_engine",
    "spec_with",
]


def read_multicycle_text(path) -> tuple[np.ndarray, np.ndarray]:
    """Read a tab-separated multi-cycle pressure file (angle column, one column per cycle).

    The first row of each cycle repeats one value (the file's own convention, see the
    data README) and is dropped.

    Parameters
    ----------
    path : str or Path
        Column 1 crank angle [deg]; columns 2.. cylinder pressure [bar], one per cycle.

    Returns
    -------
    theta : array (n,) [deg]
    pressure : array (n, cycles) [Pa]
    """
    from ..io import read_pressure

    data = read_pressure(Path(path), format="wide-text", convention="tdc0", pressure_unit="bar")
    return np.degrees(data.theta), data.pressure.T


def mean_cycle(pressure: np.ndarray) -> np.ndarray:
    """Ensemble-average cycle of a (samples, cycles) pressure array.

    Parameters
    ----------
    pressure : array (n, cycles) [Pa]

    Returns
    -------
    array (n,) [Pa]
    """
    return np.asarray(pressure, dtype=float).mean(axis=1)


def unwrap_cycle_deg(theta_rad: np.ndarray, values: np.ndarray, start_deg: float = -180.0):
    """Map a periodic 720-deg trace onto the window ``[start_deg, start_deg + 720)``.

    Parameters
    ----------
    theta_rad : array [rad], one cycle, firing TDC at 0 (e.g. ``Trace.theta``)
    values : array, same length
    start_deg : float [deg]

    Returns
    -------
    theta_deg : array [deg], increasing, duplicates removed
    values : array
    """
    deg = np.degrees(np.asarray(theta_rad, dtype=float))
    deg = (deg - start_deg) % 720.0 + start_deg
    order = np.argsort(deg, kind="stable")
    deg, val = deg[order], np.asarray(values)[order]
    keep = np.concatenate([[True], np.diff(deg) > 1e-9])
    return deg[keep], val[keep]


def on_grid(grid_deg, theta_deg, values, shift: float = 0.0, offset: float = 0.0):
    """Sample a trace on a grid of true crank angles, with phase shift and offset.

    Parameters
    ----------
    grid_deg : array [deg], true crank angles
    theta_deg : array [deg], the trace's own angle labels (increasing)
    values : array [Pa]
    shift : float [deg], see the module conventions
    offset : float [Pa]

    Returns
    -------
    array [Pa], linear interpolation
    """
    return np.interp(np.asarray(grid_deg) - shift, theta_deg, values) + offset


def peg_offset(theta_meas, p_meas, theta_sim, p_sim, window=(-125.0, -119.0), shift: float = 0.0) -> float:
    """Offset making the measured mean pressure over a window equal the simulated one.

    Parameters
    ----------
    theta_meas, p_meas : array [deg], [Pa], measured trace
    theta_sim, p_sim : array [deg], [Pa], simulated trace
    window : (float, float) [deg], true crank angles (default around IVC of the Yanmar)
    shift : float [deg], phase shift applied to the measured trace

    Returns
    -------
    float [Pa], to add to the measured pressure
    """
    lo, hi = window
    grid = np.arange(lo, hi + 1e-9, 0.1)
    return float(np.mean(on_grid(grid, theta_sim, p_sim)) - np.mean(on_grid(grid, theta_meas, p_meas, shift)))


@dataclass(frozen=True)
class ClosedPhaseFigures:
    """Measured vs simulated figures over the closed phase.

    Attributes
    ----------
    peak_sim, peak_meas : float [Pa]
    angle_sim, angle_meas : float [deg], angle of the peak (true crank angle)
    peak_error : float [-], peak_sim / peak_meas - 1
    rms : float [Pa], root-mean-square of sim - meas over the closed phase
    shift : float [deg], phase shift applied to the measured trace
    offset : float [Pa], offset added to the measured trace
    """

    peak_sim: float
    peak_meas: float
    angle_sim: float
    angle_meas: float
    peak_error: float
    rms: float
    shift: float
    offset: float


def closed_phase_figures(theta_meas, p_meas, theta_sim, p_sim, ivc_deg: float, evo_deg: float, *,
                         shift: float = 0.0, offset: float = 0.0, step: float = 0.2) -> ClosedPhaseFigures:
    """Peak pressure, its angle and the RMS error between two traces over IVC..EVO.

    Both traces are sampled on a common grid of true crank angles with ``step``; the
    peak angle is the grid point of the maximum (resolution ``step``).

    Parameters
    ----------
    theta_meas, p_meas : array [deg], [Pa], measured (e.g. mean cycle)
    theta_sim, p_sim : array [deg], [Pa], simulated (see :func:`unwrap_cycle_deg`)
    ivc_deg, evo_deg : float [deg]
    shift : float [deg], phase shift of the measured trace
    offset : float [Pa], pegging offset added to the measured trace
    step : float [deg]

    Returns
    -------
    ClosedPhaseFigures
    """
    grid = np.arange(ivc_deg, evo_deg + 1e-9, step)
    ps = on_grid(grid, theta_sim, p_sim)
    pm = on_grid(grid, theta_meas, p_meas, shift, offset)
    i, j = int(np.argmax(ps)), int(np.argmax(pm))
    return ClosedPhaseFigures(
        peak_sim=float(ps[i]), peak_meas=float(pm[j]), angle_sim=float(grid[i]), angle_meas=float(grid[j]),
        peak_error=float(ps[i] / pm[j] - 1.0), rms=float(np.sqrt(np.mean((ps - pm) ** 2))),
        shift=float(shift), offset=float(offset),
    )


@dataclass(frozen=True)
class MotoredCalibration:
    """Result of :func:`calibrate_motored`.

    Attributes
    ----------
    compression_ratio : float [-], effective
    shift : float [deg], TDC phase shift of the measured trace
    woschni_scale : float [-]
    offset : float [Pa], pegging offset of the measured trace
    rms : float [Pa], closed-phase RMS error at the optimum
    evaluations : int
    """

    compression_ratio: float
    shift: float
    woschni_scale: float
    offset: float
    rms: float
    evaluations: int


def calibrate_motored(simulate: Callable[[float, float], tuple[np.ndarray, np.ndarray]], theta_meas, p_meas,
                      ivc_deg: float, evo_deg: float, *, compression_ratio: float = 19.0,
                      woschni_scale: float | None = None, fit_offset: bool = False, step: float = 0.2,
                      cr_bounds=(8.0, 30.0), shift_bounds=(-5.0, 5.0)) -> MotoredCalibration:
    """Least-squares effective compression ratio and TDC phase shift (optionally Woschni scale, pegging).

    Minimises the closed-phase pressure difference sim - meas (sampled every ``step``
    over IVC..EVO) with ``scipy.optimize.least_squares``.

    Parameters
    ----------
    simulate : callable (compression_ratio [-], woschni_scale [-]) -> (theta [deg], pressure [Pa])
        One motored cycle of the model (see :func:`unwrap_cycle_deg`).
    theta_meas, p_meas : array [deg], [Pa], measured mean cycle
    ivc_deg, evo_deg : float [deg]
    compression_ratio : float [-], start value
    woschni_scale : float, optional
        Fixed Woschni multiplier; None fits it too (start 1, bounds 0..10).
    fit_offset : bool
        Fit a pegging offset of the measured trace too (else it is 0: raw pegging).
    step : float [deg]
    cr_bounds, shift_bounds : (float, float)

    Returns
    -------
    MotoredCalibration
    """
    from scipy.optimize import least_squares

    grid = np.arange(ivc_deg, evo_deg + 1e-9, step)
    fit_scale = woschni_scale is None
    count = [0]

    def unpack(z):
        cr, dl = z[0], z[1]
        k = 2
        sc = z[k] if fit_scale else woschni_scale
        k += int(fit_scale)
        dp = z[k] * 1e5 if fit_offset else 0.0
        return cr, dl, sc, dp

    def residual(z):
        cr, dl, sc, dp = unpack(z)
        count[0] += 1
        th, p = simulate(cr, sc)
        return (on_grid(grid, th, p) - on_grid(grid, theta_meas, p_meas, dl, dp)) * 1e-5

    x0 = [compression_ratio, 0.0] + ([1.0] if fit_scale else []) + ([0.0] if fit_offset else [])
    lo = [cr_bounds[0], shift_bounds[0]] + ([0.0] if fit_scale else []) + ([-1.0] if fit_offset else [])
    hi = [cr_bounds[1], shift_bounds[1]] + ([10.0] if fit_scale else []) + ([1.0] if fit_offset else [])
    res = least_squares(residual, x0, bounds=(lo, hi), diff_step=1e-3)
    cr, dl, sc, dp = unpack(res.x)
    return MotoredCalibration(
        compression_ratio=float(cr), shift=float(dl), woschni_scale=float(sc), offset=float(dp),
        rms=float(np.sqrt(np.mean(res.fun**2)) * 1e5), evaluations=count[0],
    )


def spec_with(spec, *, compression_ratio: float | None = None, woschni_scale: float | None = None,
              wall_temperature: float | None = None, air_fuel_equivalence: float | None = None):
    """Copy of an engine description with some fields replaced (for sensitivity studies).

    Parameters
    ----------
    spec : EngineSpec
    compression_ratio : float [-], optional
    woschni_scale : float [-], optional
    wall_temperature : float [K], optional
    air_fuel_equivalence : float [-], optional (the "variable" gas model's fresh charge
        is fuel vapour + air at this lambda; a large value approximates pure air)

    Returns
    -------
    EngineSpec
    """
    rep = dataclasses.replace
    if compression_ratio is not None:
        spec = spec.replace(geometry=rep(spec.geometry, compression_ratio=float(compression_ratio)))
    ht = spec.heat_transfer
    if woschni_scale is not None:
        ht = rep(ht, woschni=rep(ht.woschni, scale=float(woschni_scale)))
    if wall_temperature is not None:
        ht = rep(ht, wall_temperature=float(wall_temperature))
    spec = spec.replace(heat_transfer=ht)
    if air_fuel_equivalence is not None:
        spec = spec.replace(combustion=rep(spec.combustion, air_fuel_equivalence=float(air_fuel_equivalence)))
    return spec



def motored_cycle_deg(spec, speed_rpm: float, *, intake_pressure: float, gas: str):
    """One motored cycle of the virtual engine on ``[-180, 540)`` deg (a measured file's window).

    Parameters
    ----------
    spec : EngineSpec
    speed_rpm : float [rpm]
    intake_pressure : float [Pa]
    gas : {"constant", "variable"} (a motored ``variable`` charge is air)

    Returns
    -------
    theta : array [deg], firing TDC at 0
    pressure : array [Pa]
    """
    from ..models import virtual_engine as engine

    trace, _ = engine.motored_operating_point(spec, speed_rpm, intake_pressure=intake_pressure, gas=gas)
    return unwrap_cycle_deg(trace.theta, trace.pressure)


def calibrate_motored_engine(spec, theta_meas, p_meas, speed_rpm: float, *, intake_pressure: float, gas: str,
                             woschni_scale: float | None = 1.0, fit_offset: bool = False,
                             **options) -> MotoredCalibration:
    """Effective compression ratio and TDC phase of an engine file against a measured motored cycle.

    The method of ``benchmarks/validate_yanmar.py``: the virtual engine motored at the
    measured speed and intake pressure (:func:`motored_cycle_deg`, compression ratio and
    Woschni scale replaced by :func:`spec_with`) fitted by :func:`calibrate_motored` over
    the engine file's IVC..EVO.

    Parameters
    ----------
    spec : EngineSpec
    theta_meas, p_meas : array [deg], [Pa], measured mean cycle (firing TDC at 0)
    speed_rpm : float [rpm]
    intake_pressure : float [Pa]
    gas : {"constant", "variable"}, the engine model's gas (the effective compression ratio
        also absorbs the model's gamma, so the calibration is per gas model)
    woschni_scale : float or None [-], fixed Woschni multiplier (default 1); None fits it
    fit_offset : bool, fit a pegging offset of the measured trace too
    **options : passed to :func:`calibrate_motored` (``compression_ratio`` start, ``step``,
        ``cr_bounds``, ``shift_bounds``)

    Returns
    -------
    MotoredCalibration
        ``shift`` [deg] is added to the file's angles (see the module conventions).
    """
    def simulate(compression_ratio, scale):
        return motored_cycle_deg(spec_with(spec, compression_ratio=compression_ratio, woschni_scale=scale),
                                 speed_rpm, intake_pressure=intake_pressure, gas=gas)

    ivc, evo = math.degrees(spec.valves.intake.closes), math.degrees(spec.valves.exhaust.opens)
    return calibrate_motored(simulate, theta_meas, p_meas, ivc, evo, woschni_scale=woschni_scale,
                             fit_offset=fit_offset, **options)
