r"""Calibration of the reduced wall-loss constants k1, k0 (paper eqs. 7-8, Fig. 2).

The virtual engine with Woschni's law is run over a grid of operating points
(speeds x loads); over each closed-valve phase the Woschni loss is the reference, and
:func:`enclosed_mass.physics.heat_transfer.fit_reduced_wall_loss` fits one pair k1, k0 to all
points by linear least squares. The per-point Fig. 2b error (RMS of the difference over
the maximum of the reference) says how well one pair serves the whole map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from tqdm.auto import tqdm

from ..physics import geometry as geo
from ..models.virtual_engine import EngineModelError, solve_operating_point
from ..models.description import EngineSpec
from ..physics.heat_transfer import ReducedWallLossFit, fit_reduced_wall_loss, reduced_wall_heat_loss

__all__ = ["WallLossPoint", "WallLossCalibration", "calibrate_reduced_wall_loss", "DEFAULT_SPEEDS", "DEFAULT_LOADS",
           "PHASES"]

DEFAULT_SPEEDS = (1000.0, 2000.0, 3000.0, 4000.0, 5000.0)  # [rpm]
DEFAULT_LOADS = (2e5, 6e5, 10e5)  # [Pa] net IMEP


@dataclass(frozen=True)
class WallLossPoint:
    """Closed-phase wall losses of one operating point.

    Attributes
    ----------
    speed_rpm : float [rpm]
    imep : float [Pa]
    theta : array [rad]
    q_woschni : array [W], reference
    q_reduced : array [W], fitted reduced law
    error : float [-], Fig. 2b error
    """

    speed_rpm: float
    imep: float
    theta: np.ndarray
    q_woschni: np.ndarray
    q_reduced: np.ndarray
    error: float


@dataclass(frozen=True)
class WallLossCalibration:
    """Result of :func:`calibrate_reduced_wall_loss`.

    Attributes
    ----------
    k1, k0 : float [m/K]
    points : tuple of WallLossPoint
    skipped : tuple of (speed_rpm, imep, reason)
    spec : EngineSpec, the input engine with the fitted k1, k0
    phase : str, the samples fitted ("closed" or "compression")
    """

    k1: float
    k0: float
    points: tuple
    skipped: tuple
    spec: EngineSpec
    phase: str = "closed"

    @property
    def max_error(self) -> float:
        """Largest Fig. 2b error over the points [-]."""
        return max(p.error for p in self.points)


PHASES = ("closed", "compression")


def calibrate_reduced_wall_loss(spec: EngineSpec, speeds=DEFAULT_SPEEDS, loads=DEFAULT_LOADS, *,
                                gas: str | None = None, phase: str = "closed", progress: bool = True) -> WallLossCalibration:
    """Fit k1, k0 of the reduced law against Woschni over an operating grid.

    Parameters
    ----------
    spec : EngineSpec
    speeds : sequence of float [rpm]
    loads : sequence of float [Pa], net IMEP targets
    gas : {"constant", "variable"}, optional, default the engine file's
    phase : {"closed", "compression"}
        Samples fitted: the closed-valve phase IVC..EVO (the paper's Fig. 2, dominated by
        combustion) or the compression IVC..ignition only, where a compression-window
        observer uses the law (its fit keeps k0/k1 near 1, i.e. no loss at the wall
        temperature; the closed-phase fit does not).
    progress : bool, show a progress bar

    Returns
    -------
    WallLossCalibration

    Raises
    ------
    EngineModelError
        If no operating point of the grid can be reached.

    References
    ----------
    Paper eqs. (7)-(8) and Fig. 2.
    """
    if phase not in PHASES:
        raise ValueError(f"phase = {phase!r}; accepted {PHASES}")
    raw, skipped = [], []
    grid = [(n, l) for n in speeds for l in loads]
    for n, load in tqdm(grid, desc="calibrating k1, k0", disable=not progress, unit="point"):
        try:
            trace, summary = solve_operating_point(spec, n, load, heat_transfer="woschni", gas=gas,
                                                   resolution=math.radians(0.5))
        except EngineModelError as exc:
            skipped.append((n, load, str(exc)))
            continue
        end = summary.evo if phase == "closed" else summary.ignition
        sel = (trace.theta > summary.ivc) & (trace.theta < end)
        g = spec.geometry
        area = geo.wall_area(trace.theta[sel], g.bore, g.stroke, g.rod, g.compression_ratio)
        raw.append(dict(speed=n, imep=load, theta=trace.theta[sel], area=area, pressure=trace.pressure[sel],
                        temperature=trace.temperature[sel], q_ref=trace.wall_heat_rate[sel],
                        omega=geo.angular_speed(n), wall_temperature=spec.heat_transfer.wall_temperature))
    if not raw:
        raise EngineModelError(f"no operating point of the calibration grid was reachable: {skipped}")
    fit: ReducedWallLossFit = fit_reduced_wall_loss(raw)
    points = tuple(
        WallLossPoint(
            speed_rpm=r["speed"], imep=r["imep"], theta=r["theta"], q_woschni=r["q_ref"],
            q_reduced=reduced_wall_heat_loss(r["area"], r["omega"], r["pressure"], r["temperature"],
                                             fit.k1, fit.k0, r["wall_temperature"]),
            error=e,
        )
        for r, e in zip(raw, fit.errors)
    )
    new_spec = spec.replace(heat_transfer=replace(spec.heat_transfer, k1=fit.k1, k0=fit.k0))
    return WallLossCalibration(k1=fit.k1, k0=fit.k0, points=points, skipped=tuple(skipped), spec=new_spec, phase=phase)
