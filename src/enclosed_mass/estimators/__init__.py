"""Enclosed-mass estimators behind one interface; every one returns an :class:`EstimateResult`.

:func:`estimate` dispatches on ``method``:

- ``"hgo"``: the paper's high-gain observer (:func:`hgo_estimate`);
- ``"ideal-gas-ivc"``: ideal gas law at IVC with an assumed temperature (:func:`ideal_gas_estimate`);
- ``"ekf"``, ``"ukf"``: Kalman filters on the physical closed-phase model
  (:func:`ekf_estimate`, :func:`ukf_estimate`);
- ``"mle"``: batch maximum likelihood with nuisance unknowns (:func:`mle_estimate`).
"""

from __future__ import annotations

import numpy as np

from .base import (CYCLE_COLUMNS, STATUSES, CycleEstimate, Diagnostics, EstimateResult, IdealGasDiagnostics,
                   KalmanDiagnostics, MleDiagnostics)
from .bound import INFORMATION_SETS, BoundResult, cramer_rao_bound
from .ekf import ekf_estimate
from .hgo import default_gain, default_lambda, hgo_estimate, hgo_observe, lqe
from .ideal_gas import ideal_gas_estimate
from .mle import mle_estimate
from .options import (EstimateOptions, HgoOptions, IdealGasOptions, KalmanOptions, MleOptions, OptionError,
                      check_speed, resolve_options, valid_fields)
from .ukf import ukf_estimate

__all__ = [
    "STATUSES",
    "CYCLE_COLUMNS",
    "EstimateOptions",
    "MleOptions",
    "HgoOptions",
    "KalmanOptions",
    "IdealGasOptions",
    "OptionError",
    "resolve_options",
    "valid_fields",
    "CycleEstimate",
    "EstimateResult",
    "Diagnostics",
    "MleDiagnostics",
    "KalmanDiagnostics",
    "IdealGasDiagnostics",
    "METHODS",
    "DEFAULT_METHOD",
    "estimate",
    "hgo_estimate",
    "hgo_observe",
    "ideal_gas_estimate",
    "ekf_estimate",
    "ukf_estimate",
    "mle_estimate",
    "cramer_rao_bound",
    "BoundResult",
    "INFORMATION_SETS",
    "default_gain",
    "default_lambda",
    "lqe",
]

METHODS = {
    "hgo": hgo_estimate,
    "ideal-gas-ivc": ideal_gas_estimate,
    "ekf": ekf_estimate,
    "ukf": ukf_estimate,
    "mle": mle_estimate,
}
DEFAULT_METHOD = "mle"
"""Chosen on the mismatch bench (``benchmarks/bench_mismatch.py``, independent Cantera plant):
``mle`` over the default compression window is the only method with RMS <= 5 % on most
conditions and no ekf/ukf-like confident wrong numbers; see README "Accuracy"."""


def estimate(data, spec, speed_rpm: float, *, method: str = DEFAULT_METHOD, options: EstimateOptions | None = None,
             **fields) -> EstimateResult:
    """Per-cycle enclosed mass of measured or simulated pressure, with any estimator.

    Parameters
    ----------
    data : PressureData or (theta, pressure)
        ``theta`` (n,) [rad], uniform, firing TDC at 0; ``pressure`` (cycles, n) [Pa].
    spec : EngineSpec
        Engine description (geometry, valve timing, ignition, gas, heat transfer).
    speed_rpm : float [rpm], within :data:`options.SPEED_RANGE`
    method : str, one of :data:`METHODS`
    options : EstimateOptions or None
        The options (common fields and the method's ``extra``); None: the defaults.
    **fields : option fields overriding ``options``, e.g. ``window="closed"``,
        ``prior_temperature=330.0``, ``unknowns="offset"`` (see :func:`valid_fields`).
        ``ideal-gas-ivc`` uses the samples right after IVC and accepts only the default
        window.

    Returns
    -------
    EstimateResult
        One :class:`CycleEstimate` per cycle (mass [kg], standard error [kg], status,
        message).

    Raises
    ------
    ValueError
        Unknown method or option name (the message lists the valid ones), an option the
        method does not use, a value out of range (:class:`OptionError`, naming field,
        value and range), a speed out of range, or input the estimator rejects as a
        whole (grid, window).
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; accepted {sorted(METHODS)}")
    speed_rpm = check_speed(speed_rpm)
    opts = resolve_options(method, options, fields)
    if hasattr(data, "theta") and hasattr(data, "pressure"):
        theta, pressure = data.theta, data.pressure
    else:
        theta, pressure = data
    theta = np.asarray(theta, dtype=float)
    return METHODS[method](theta, pressure, spec, speed_rpm, opts)
