"""A bench file from the virtual engine: many cycles as an indicating system records them.

The operating point is run to its cyclic steady state once (:mod:`enclosed_mass.models.virtual_engine`);
each recorded cycle then gets its own burn (cycle-to-cycle combustion variation: start and
duration of the Wiebe burn drawn per cycle, the closed phase integrated again from the
same state at IVC), and the sensor adds a pegging offset and white noise. The true values
of every cycle are kept beside the pressure, so that an estimate can be checked against
them.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from .models.description import EngineSpec
from .io.pressure_data import PressureData

__all__ = ["BenchFile", "simulate_bench", "wiebe_burn_angle"]


@dataclass(frozen=True)
class BenchFile:
    """Simulated bench measurement and its truth.

    Attributes
    ----------
    data : PressureData
        Measured pressure [Pa] (offset and noise added), cycles numbered from 1.
    true_pressure : ndarray [Pa], shape (n_cycles, n_samples), without offset and noise
    trapped_mass : float [kg], in-cylinder mass at IVC (the same for every cycle)
    ignition : ndarray [rad], per-cycle start of combustion
    duration : ndarray [rad], per-cycle burn duration
    mfb50 : ndarray [rad], per-cycle angle of 50 % burned (Wiebe)
    offset : float [Pa], pegging offset added to every cycle
    noise : float [Pa], standard deviation of the white noise added
    speed_rpm : float [rpm]
    summary : enclosed_mass.models.virtual_engine.Summary of the steady-state cycle
    """

    data: PressureData
    true_pressure: np.ndarray
    trapped_mass: float
    ignition: np.ndarray
    duration: np.ndarray
    mfb50: np.ndarray
    offset: float
    noise: float
    speed_rpm: float
    summary: object


def wiebe_burn_angle(fraction, ignition, duration, a, m):
    """Crank angle [rad] where Wiebe's burned fraction reaches ``fraction``.

    Parameters
    ----------
    fraction : float or array [-], in (0, 1)
    ignition, duration : float or array [rad], start and duration of the burn
    a, m : float [-], Wiebe efficiency and form factors

    References
    ----------
    Heywood (1988) eq. 9.23, inverted.
    """
    return ignition + duration * (-np.log1p(-np.asarray(fraction, dtype=float)) / a) ** (1.0 / (m + 1.0))


def simulate_bench(spec: EngineSpec, speed_rpm: float, imep: float, *, n_cycles: int = 100,
                   noise: float = 0.05e5, cycle_variation: float = 0.05, offset: float = 0.3e5,
                   resolution: float = math.radians(0.1), seed: int = 0) -> BenchFile:
    """Simulate a bench file of ``n_cycles`` fired cycles of one operating point.

    Parameters
    ----------
    spec : EngineSpec
    speed_rpm : float [rpm]
    imep : float [Pa], net IMEP target of the steady-state cycle
    n_cycles : int [-], >= 1
    noise : float [Pa], >= 0, standard deviation of white sensor noise
    cycle_variation : float [-], >= 0, relative standard deviation of the burn duration;
        the start of combustion varies with a standard deviation of ``cycle_variation``
        times half the duration (0.05: 5 % in duration, about 1.2 deg in start)
    offset : float [Pa], pegging offset of the sensor (added to every sample)
    resolution : float [rad], crank-angle step, must divide 720 deg
    seed : int, random seed (the same seed gives the same file)

    Returns
    -------
    BenchFile
    """
    from .models.virtual_engine import closed_phase, solve_operating_point

    if int(n_cycles) != n_cycles or n_cycles < 1:
        raise ValueError(f"n_cycles = {n_cycles!r} is out of range: accepted an integer >= 1")
    for name, v in (("noise", noise), ("cycle_variation", cycle_variation)):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"{name} = {v!r} is out of range: accepted a finite value >= 0")
    if not math.isfinite(offset):
        raise ValueError(f"offset = {offset!r} is out of range: accepted a finite pressure [Pa]")
    trace, summ = solve_operating_point(spec, speed_rpm, imep, resolution=resolution)
    rng = np.random.default_rng(seed)
    cb = spec.combustion
    ign = summ.ignition + 0.5 * cycle_variation * cb.duration * rng.standard_normal(n_cycles)
    dur = np.maximum(cb.duration * (1.0 + cycle_variation * rng.standard_normal(n_cycles)), math.radians(10.0))
    theta = trace.theta[:-1]  # -360..360 deg without the repeated end point
    sel = (theta >= summ.ivc) & (theta <= summ.evo)
    true = np.tile(trace.pressure[:-1], (n_cycles, 1))
    for i in range(n_cycles):
        s = spec.replace(combustion=dataclasses.replace(cb, ignition=float(ign[i]), duration=float(dur[i])))
        res = closed_phase(s, speed_rpm, theta[sel], summ.pressure_ivc, summ.temperature_ivc,
                           residual_fraction=summ.residual_fraction, combustion=True, ignition=float(ign[i]))
        true[i, sel] = res["pressure"]
    measured = true + offset + noise * rng.standard_normal(true.shape)
    data = PressureData(theta=theta, pressure=measured, cycle_ids=np.arange(1, n_cycles + 1),
                        source="<virtual engine>", source_unit="bar")
    return BenchFile(data=data, true_pressure=true, trapped_mass=summ.trapped_mass, ignition=ign, duration=dur,
                     mfb50=wiebe_burn_angle(0.5, ign, dur, cb.wiebe_a, cb.wiebe_m), offset=float(offset),
                     noise=float(noise), speed_rpm=float(speed_rpm), summary=summ)

