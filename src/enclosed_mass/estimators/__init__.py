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

from .base import STATUSES, CycleEstimate, EstimateResult
from .bound import INFORMATION_SETS, BoundResult, cramer_rao_bound
from .ekf import ekf_estimate
from .hgo import default_gain, default_lambda, hgo_estimate, hgo_observe, lqe
from .ideal_gas import ideal_gas_estimate
from .mle import mle_estimate
from .ukf import ukf_estimate

__all__ = [
    "STATUSES",
    "CycleEstimate",
    "EstimateResult",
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


def estimate(data, spec, speed_rpm: float, *, method: str = DEFAULT_METHOD, window="compression",
             **options) -> EstimateResult:
    """Per-cycle enclosed mass of measured or simulated pressure, with any estimator.

    Parameters
    ----------
    data : PressureData or (theta, pressure)
        ``theta`` (n,) [rad], uniform, firing TDC at 0; ``pressure`` (cycles, n) [Pa].
    spec : EngineSpec
        Engine description (geometry, valve timing, ignition, gas, heat transfer).
    speed_rpm : float [rpm]
    method : str, one of :data:`METHODS`
    window : "compression" (IVC..ignition), "closed" (IVC..EVO) or (start, end) [rad]
        ``ideal-gas-ivc`` uses the samples right after IVC whatever the window.
    **options : passed to the estimator (see each estimator's parameters)

    Returns
    -------
    EstimateResult
        One :class:`CycleEstimate` per cycle (mass [kg], standard error [kg], status).

    Raises
    ------
    ValueError
        Unknown method, or input the estimator rejects as a whole (grid, window).
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; accepted {sorted(METHODS)}")
    if hasattr(data, "theta") and hasattr(data, "pressure"):
        theta, pressure = data.theta, data.pressure
    else:
        theta, pressure = data
    theta = np.asarray(theta, dtype=float)
    if method == "ideal-gas-ivc":
        return ideal_gas_estimate(theta, pressure, spec, speed_rpm, **options)
    return METHODS[method](theta, pressure, spec, speed_rpm, window=window, **options)
