"""The studies' Monte Carlo harness: one estimator configuration on the cycles of a condition.

Every estimator call of the accuracy study and the mismatch bench goes through
:func:`run_estimator` (the one place to adapt when the estimators' options change);
:func:`run_cycles` runs it on each cycle of a condition with that cycle's IVC-temperature prior.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from ..estimators import EstimateOptions, estimate
from ..estimators.registry import method_record

PRIOR_TEMPERATURE_STD = 15.0
"""Standard deviation [K] of the IVC-temperature prior, stated to the estimators and drawn in
the studies (what an intake-manifold reading gives)."""

_COMMON_FIELDS = {f.name for f in dataclasses.fields(EstimateOptions) if f.name != "extra"}


def run_estimator(method, window, theta, pressure, spec, speed_rpm, *, prior_temperature=None,
                  prior_temperature_std=PRIOR_TEMPERATURE_STD, **fields):
    """One estimator call of a study on one or more cycles.

    Builds one :class:`~enclosed_mass.estimators.EstimateOptions` (common fields and the
    method's ``extra``) and calls :func:`~enclosed_mass.estimators.estimate` with it.

    Parameters
    ----------
    method : str
        An ``estimators.METHODS`` key.
    window : str
        The fit window (not passed to ``ideal-gas-ivc``, which uses the samples right after IVC).
    theta : array (n,) [rad]
    pressure : array (cycles, n) or (n,) [Pa]
    spec : EngineSpec
    speed_rpm : float [rpm]
    prior_temperature, prior_temperature_std : float [K]
        The IVC-temperature prior (hgo: its start temperature; it has no prior std).
    **fields
        Further option fields: common ones (``sigma``, ``gas``, ...) or the method's ``extra``
        (e.g. ``unknowns`` for mle).

    Returns
    -------
    list of (CycleEstimate or None, error message or "")
        One per cycle; an exception of the whole call gives (None, message) for every cycle.
    """
    p = np.atleast_2d(np.asarray(pressure, dtype=float))
    try:
        common = {k: fields.pop(k) for k in list(fields) if k in _COMMON_FIELDS}
        if method != "hgo":
            common["prior_temperature_std"] = prior_temperature_std
        if method != "ideal-gas-ivc":
            common["window"] = window
        opts = EstimateOptions(prior_temperature=prior_temperature, extra=method_record(method).extra(**fields), **common)
        res = estimate((theta, p), spec, speed_rpm, method=method, options=opts)
        return [(c, "") for c in res]
    except Exception as exc:  # the studies record it: "every estimator gives a number or a status"
        return [(None, f"{type(exc).__name__}: {exc}")] * p.shape[0]


def run_cycles(method, window, theta, pressures, priors, spec, speed_rpm, **fields):
    """:func:`run_estimator` on each cycle, with the cycle's own IVC-temperature prior.

    Parameters
    ----------
    method, window, theta, spec, speed_rpm, **fields
        As in :func:`run_estimator`.
    pressures : sequence of array (n,) [Pa]
        One trace per cycle.
    priors : sequence of float [K]
        The IVC-temperature prior of each cycle.

    Returns
    -------
    cycles : list of (CycleEstimate or None, error message or "")
        One per cycle, in order.
    seconds : float [s]
        Wall time of the calls.
    """
    t0 = time.perf_counter()
    cycles = []
    for p, prior in zip(pressures, priors):
        cycles += run_estimator(method, window, theta, p, spec, speed_rpm, prior_temperature=float(prior), **fields)
    return cycles, time.perf_counter() - t0
