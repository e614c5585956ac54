"""One call from a pressure file to its per-cycle results: the top-level
:func:`enclosed_mass.estimate`.

It reads the file (or takes :class:`~enclosed_mass.io.PressureData`), loads the engine
file, runs an estimator (:func:`enclosed_mass.estimators.estimate`) and adds the cycle
numbers of the file and the combustion metrics of every cycle
(:func:`enclosed_mass.combustion_metrics.cycle_metrics`), so that the result, its table
(:meth:`~enclosed_mass.estimators.EstimateResult.to_dataframe`) and its file
(:func:`enclosed_mass.io.results_csv.write_estimates`) carry the same cycle numbers and columns.
"""

from __future__ import annotations

import dataclasses
import math
import os

import numpy as np

__all__ = ["estimate", "with_metrics", "result_metrics"]


def with_metrics(result, data, spec, speed_rpm):
    """``result`` with the cycle numbers of ``data`` and the combustion metrics of its cycles.

    Parameters
    ----------
    result : EstimateResult, of ``data``'s cycles in order
    data : PressureData
    spec : EngineSpec
    speed_rpm : float [rpm]

    The pegging offset an estimator fitted (``diagnostics["offset"]``) is removed for the
    peak pressure and MFB angles, and each ok cycle's mass sets its wall heat
    (:func:`result_metrics`).
    """
    return dataclasses.replace(result, cycle_ids=tuple(int(i) for i in data.cycle_ids),
                               metrics=result_metrics(result, data.theta, data.pressure, spec, speed_rpm))


def result_metrics(result, theta, pressure, spec, speed_rpm):
    """The combustion metrics of the cycles an estimate was made of.

    Parameters
    ----------
    result : EstimateResult, of ``pressure``'s cycles in order
    theta : array (n,) [rad], firing TDC at 0
    pressure : array (cycles, n) [Pa]
    spec : EngineSpec
    speed_rpm : float [rpm]

    Returns
    -------
    CycleMetrics (:func:`enclosed_mass.combustion_metrics.cycle_metrics`) of the data as the
    estimators saw them (the engine file's ``[indicating]`` TDC offset and intake pegging
    applied, :func:`enclosed_mass.io.conditions.prepare_pressure`), with each cycle's fitted
    pegging offset (``diagnostics["offset"]`` [Pa], else none) removed and its mass [kg] (NaN
    where the cycle has none) setting its wall heat; NaN for a ``bad_input`` cycle (corrupt data).
    """
    from .combustion_metrics import cycle_metrics
    from .io.conditions import prepare_pressure
    from .models.description import DEFAULT_INDICATING

    if getattr(spec, "indicating", DEFAULT_INDICATING) != DEFAULT_INDICATING:
        theta, pressure = prepare_pressure(theta, np.atleast_2d(np.asarray(pressure, dtype=float)), spec)

    def diag(c, key):
        v = c.diagnostics.get(key) if c.diagnostics else None
        return float(v) if isinstance(v, (int, float)) and math.isfinite(v) else math.nan

    offsets = np.array([diag(c, "offset") for c in result.cycles])
    metrics = cycle_metrics(theta, pressure, spec, offset=offsets, mass=result.masses, speed_rpm=speed_rpm)
    # a cycle the reader or the window check found corrupt (a spike, a unit error, a gap in the
    # window) has no figures either: its IMEP would be the spike's
    bad = result.statuses == "bad_input"
    if not bad.any():
        return metrics
    return dataclasses.replace(metrics, **{f.name: np.where(bad, np.nan, getattr(metrics, f.name))
                                           for f in dataclasses.fields(metrics)})


def estimate(data, engine="paper-si-1.2", speed_rpm: float | None = None, *, method: str | None = None,
             read_options: dict | None = None, **fields):
    """Per-cycle enclosed mass and combustion metrics of a pressure file.

    Parameters
    ----------
    data : str, Path, PressureData or (theta, pressure)
        A pressure file of any supported format (read with :func:`enclosed_mass.read_pressure`
        and ``read_options``), data already read, or arrays: theta (n,) [rad] (firing TDC at 0)
        and pressure (cycles, n) or (n,) [Pa], cycles numbered from 1.
    engine : str, Path or EngineSpec
        Engine file (TOML), built-in engine name, or a loaded spec.
    speed_rpm : float [rpm], required
    method : str, optional, one of :data:`enclosed_mass.estimators.METHODS` (default ``"mle"``)
    read_options : dict, optional, e.g. ``{"pressure_unit": "bar", "convention": "paper"}``
    **fields : estimator option fields, e.g. ``window="closed"`` (see
        :func:`enclosed_mass.estimators.estimate`)

    Returns
    -------
    EstimateResult
        With ``cycle_ids`` (the file's cycle numbers) and ``metrics`` set.

    Examples
    --------
    >>> import enclosed_mass as em
    >>> result = em.estimate("bench.csv", "paper-si-1.2", speed_rpm=2000)  # doctest: +SKIP
    >>> result.to_dataframe()[["cycle", "mass_mg", "imep_net_bar"]]  # doctest: +SKIP
    """
    from . import _kernel_cache

    _kernel_cache.install()
    from .models.description import EngineSpec, load_engine
    from .estimators import DEFAULT_METHOD
    from .estimators import estimate as run
    from .io import PressureData, read_pressure

    if speed_rpm is None:
        raise ValueError("speed_rpm [rpm] is required")
    spec = engine if isinstance(engine, EngineSpec) else load_engine(engine)
    if isinstance(data, tuple) and len(data) == 2:
        theta, pressure = np.asarray(data[0], dtype=float), np.atleast_2d(np.asarray(data[1], dtype=float))
        data = PressureData(theta, pressure, np.arange(1, pressure.shape[0] + 1))
    elif isinstance(data, (str, os.PathLike)):
        data = read_pressure(data, speed_rpm=speed_rpm, **(read_options or {}))
    elif not isinstance(data, PressureData):
        raise TypeError(f"data is a {type(data).__name__}; expected a file path, PressureData or "
                        "(theta [rad], pressure [Pa]) arrays")
    result = run(data, spec, speed_rpm, method=method or DEFAULT_METHOD, **fields)
    return with_metrics(result, data, spec, speed_rpm)
