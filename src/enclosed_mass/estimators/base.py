"""Result types shared by every estimator: one :class:`CycleEstimate` per cycle.

Statuses (``CycleEstimate.status``), one of :data:`STATUSES`:

``"ok"``
    The estimate settled inside the window; ``mass`` is a number.
``"not_settled"``
    The per-sample estimate did not stay within the settling band for the minimum span
    before the window end; ``mass`` is NaN (the last value is in ``diagnostics``).
``"diverged"``
    The estimator state left the physical domain (e.g. the observer's ``zhat2`` changed
    sign, became non-finite, or the temperature left its plausible range); ``mass`` is NaN.
``"bad_input"``
    The cycle's data inside the window is non-finite or non-physical (e.g. NaN or
    non-positive pressure); ``mass`` is NaN.
``"window_not_covered"``
    The cycle's samples do not cover its estimation window; ``mass`` is NaN.
``"model_misfit"``
    The fitted model does not describe the data: the residuals are much larger than the
    noise (chi-square per degree of freedom) or systematically structured (correlated
    far beyond the noise); ``mass`` is NaN (the fit's value is in ``diagnostics``).
``"implausible_temperature"``
    The fitted IVC temperature lies outside the physical band or far outside its prior
    (e.g. pressure in the wrong unit, a wrong engine description); ``mass`` is NaN.

A status other than ``"ok"`` always comes with ``mass = NaN`` and a ``message`` saying
why: a failed cycle never yields a number, and it never affects the other cycles.

:data:`CYCLE_COLUMNS` is the one per-cycle result schema (SI units, named in the keys);
:mod:`enclosed_mass.io.results_csv` converts it to edge units (mg, deg) when writing.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["STATUSES", "SOURCES", "CYCLE_COLUMNS", "Diagnostics", "MleDiagnostics", "IdealGasDiagnostics", "KalmanDiagnostics",
           "CycleEstimate", "EstimateResult", "uniform_step", "as_cycles", "resolve_window",
           "window_indices"]

STATUSES = ("ok", "not_settled", "diverged", "bad_input", "window_not_covered", "model_misfit",
            "implausible_temperature")

SOURCES = ("fit", "fit, IVC temperature at its prior", "prior-only")
"""What an ``ok`` cycle's estimate rests on (:meth:`EstimateResult.source_counts`)."""

CYCLE_COLUMNS = ("cycle", "mass_kg", "standard_error_kg", "cycle_standard_error_kg", "temperature_ivc_K", "settled_angle_rad", "status",
                 "method", "message", "window_start_rad", "window_end_rad")
"""Columns of :meth:`EstimateResult.to_rows` (SI), the one per-cycle schema."""

_STATUS_MESSAGES = {
    "not_settled": "the estimate did not settle before the window end",
    "diverged": "the estimator state left the physical domain",
    "bad_input": "non-finite or non-positive pressure in the window",
    "window_not_covered": "the cycle's samples do not cover the window",
}


def default_message(status: str, diagnostics: dict) -> str:
    """The reason of a non-ok status when the estimator gave none (from its diagnostics)."""
    if status == "ok":
        return ""
    reason = diagnostics.get("reason") if diagnostics else None
    if isinstance(reason, str) and reason:
        return reason
    msg = _STATUS_MESSAGES.get(status, status)
    for key, what in (("first_bad_angle", "at"), ("diverged_angle", "at")):
        v = diagnostics.get(key) if diagnostics else None
        if isinstance(v, float) and math.isfinite(v):
            msg += f" {what} {math.degrees(v):.4g} deg"
    if status == "not_settled" and diagnostics and "settled_span" in diagnostics:
        msg += f" (settled span {math.degrees(diagnostics['settled_span']):.4g} deg)"
    return msg


@dataclass(frozen=True)
class Diagnostics(Mapping):
    """Typed per-cycle diagnostics of one method; also a read-only mapping over its fields
    and ``extras`` (``diag["sigma"]``, ``diag.get("at_bound")`` work as on a dict).

    Attributes
    ----------
    extras : dict, method-specific extra values (keys documented by the method)
    """

    extras: dict = field(default_factory=dict, compare=False, kw_only=True)

    def as_dict(self) -> dict:
        """The fields (without ``extras``) and the extras in one flat dict."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "extras"}
        out.update(self.extras)
        return out

    def __getitem__(self, key):
        # as as_dict()[key], without building the dict (the estimators read a key per cycle)
        if key in self.extras:
            return self.extras[key]
        if key != "extras" and key in self.__dataclass_fields__:
            return getattr(self, key)
        raise KeyError(key)

    def __iter__(self):
        return iter(self.as_dict())

    def __len__(self) -> int:
        return len(self.as_dict())


@dataclass(frozen=True)
class MleDiagnostics(Diagnostics):
    """Of one fitted MLE cycle. ``extras``: every fitted parameter by name (SI) and its
    standard error as ``<name>_std``.

    Attributes
    ----------
    sigma : float [Pa], noise level used
    residual_rms : float [Pa], RMS of the fit residuals
    nfev : int [-], model evaluations
    optimizer_status : int [-], the solver's status, scipy ``least_squares`` codes (<= 0: not
        converged), from the compiled solver or its scipy fallback
    at_bound : tuple of str, mass or temperature ending on its box bound
    """

    sigma: float
    residual_rms: float
    nfev: int
    optimizer_status: int
    at_bound: tuple = ()


@dataclass(frozen=True)
class IdealGasDiagnostics(Diagnostics):
    """Of one ideal-gas-at-IVC cycle.

    Attributes
    ----------
    pressure_ivc : float [Pa], mean pressure after IVC (offset removed, volume-weighted)
    sigma : float [Pa], noise level used
    """

    pressure_ivc: float
    sigma: float


@dataclass(frozen=True)
class KalmanDiagnostics(Diagnostics):
    """Of one EKF/UKF cycle, at the window end.

    Attributes
    ----------
    sigma : float [Pa], measurement noise used
    temperature_end, temperature_end_std : float [K], filtered temperature and its std
    offset, offset_std : float [Pa], filtered pegging offset and its std (NaN when the
        offset is not in the state)
    """

    sigma: float
    temperature_end: float
    temperature_end_std: float
    offset: float = math.nan
    offset_std: float = math.nan


@dataclass(frozen=True)
class CycleEstimate:
    """Estimate of the enclosed mass of one cycle.

    Attributes
    ----------
    mass : float [kg]
        Enclosed (trapped) mass; NaN unless ``status == "ok"``.
    standard_error : float [kg]
        One-sigma uncertainty of ``mass``, NaN when the estimator does not provide one.
    status : str
        One of :data:`STATUSES` (see the module docstring).
    temperature_ivc : float [K]
        Estimated gas temperature at the start of the window (IVC), NaN if unknown.
    settled_angle : float [rad]
        First crank angle after which the per-sample estimate stays settled; NaN if it
        never settles.
    window : tuple of float [rad]
        (start, end) crank angles of the samples used, firing TDC at 0.
    method : str
        Estimator name, e.g. ``"hgo-rk4"``.
    diagnostics : Diagnostics or dict
        Estimator-specific information: a typed :class:`Diagnostics` of the method
        (mle, ekf, ukf, ideal-gas-ivc; also a read-only mapping) or a dict (hgo, failed cycles).
    message : str
        Empty when ``status == "ok"``; otherwise why (e.g. "optimizer ended on the
        temperature bound"). Filled from the status and diagnostics when not given.
    cycle_standard_error : float [kg]
        The part of ``standard_error`` independent between the cycles of one file (the
        pressure noise); the rest (IVC-temperature prior, engine description, model error,
        pegging) is common to the cycles of a steady file. NaN when not known.
    """

    mass: float
    standard_error: float
    status: str
    temperature_ivc: float
    settled_angle: float
    window: tuple[float, float]
    method: str
    diagnostics: dict = field(default_factory=dict, compare=False)
    message: str = ""
    cycle_standard_error: float = math.nan

    def __post_init__(self):
        if self.status not in STATUSES:
            raise ValueError(f"status {self.status!r} is not one of {STATUSES}")
        if self.status != "ok" and not math.isnan(self.mass):
            raise ValueError(f"a cycle with status {self.status!r} must have mass = NaN")
        if self.status != "ok" and not self.message:
            object.__setattr__(self, "message", default_message(self.status, self.diagnostics))

    @property
    def ok(self) -> bool:
        """True when ``status == "ok"``."""
        return self.status == "ok"


@dataclass(frozen=True)
class EstimateResult:
    """Estimates of many cycles, with optional per-sample traces.

    Attributes
    ----------
    cycles : tuple of CycleEstimate
        One per input cycle, in input order.
    method : str
        Estimator name.
    parameters : dict
        Estimator settings actually used (e.g. ``lam`` [1/s], ``K0``).
    traces : dict or None
        Per-sample arrays (cycles x samples) when the estimator keeps them, e.g.
        ``theta`` [rad], ``mass`` [kg], ``temperature`` [K], ``flag`` [-].
    cycle_ids : tuple of int or None
        The input's cycle numbers (those of the file), one per cycle; None: numbered by
        position from 0. :func:`enclosed_mass.estimate` sets them.
    metrics : CombustionMetrics or None
        Per-cycle IMEP, peak pressure and MFB angles
        (:mod:`enclosed_mass.combustion_metrics`), when computed.
    """

    cycles: tuple[CycleEstimate, ...]
    method: str
    parameters: dict = field(default_factory=dict, compare=False)
    traces: dict | None = field(default=None, compare=False, repr=False)
    cycle_ids: tuple | None = field(default=None, compare=False)
    metrics: Any = field(default=None, compare=False, repr=False)

    def __len__(self) -> int:
        return len(self.cycles)

    def __getitem__(self, i) -> CycleEstimate:
        return self.cycles[i]

    def __iter__(self):
        return iter(self.cycles)

    @property
    def masses(self) -> np.ndarray:
        """Per-cycle masses [kg] (NaN where the status is not ``"ok"``)."""
        return np.array([c.mass for c in self.cycles], dtype=float)

    @property
    def standard_errors(self) -> np.ndarray:
        """Per-cycle standard errors [kg] (NaN when unavailable)."""
        return np.array([c.standard_error for c in self.cycles], dtype=float)

    @property
    def cycle_standard_errors(self) -> np.ndarray:
        """Per-cycle standard errors [kg] of the part independent between cycles (NaN when unknown)."""
        return np.array([c.cycle_standard_error for c in self.cycles], dtype=float)

    @property
    def statuses(self) -> np.ndarray:
        """Per-cycle statuses (str array), see :data:`STATUSES`."""
        return np.array([c.status for c in self.cycles], dtype=object)

    @property
    def ok(self) -> np.ndarray:
        """Boolean mask of cycles with status ``"ok"``."""
        return np.array([c.ok for c in self.cycles], dtype=bool)

    @property
    def settled_angles(self) -> np.ndarray:
        """Per-cycle settled angles [rad] (NaN if not settled)."""
        return np.array([c.settled_angle for c in self.cycles], dtype=float)

    def status_counts(self) -> dict[str, int]:
        """Number of cycles per status."""
        out = {s: 0 for s in STATUSES}
        for c in self.cycles:
            out[c.status] += 1
        return out

    def source_counts(self) -> dict[str, int]:
        """Number of ``ok`` cycles per source of their estimate, in :data:`SOURCES` order (only
        those that occur).

        ``"fit"``: the method's own estimate (the fit's joint posterior or its fixed-description
        fit); ``"fit, IVC temperature at its prior"``: the fit's pressure level at the
        IVC-temperature prior (model-form error: the compression's shape did not tell the
        temperature); ``"prior-only"``: the pegged ideal-gas estimate at that prior, where the
        fit added nothing (its message says why). From each cycle's diagnostics
        ``estimate_source`` and ``temperature_at_prior``; a method that sets neither counts as
        ``"fit"``.
        """
        out = {s: 0 for s in SOURCES}
        for c in self.cycles:
            if not c.ok:
                continue
            d = c.diagnostics
            if d.get("estimate_source", c.method) == "prior-only":
                out["prior-only"] += 1
            elif d.get("temperature_at_prior", 0.0):
                out["fit, IVC temperature at its prior"] += 1
            else:
                out["fit"] += 1
        return {k: v for k, v in out.items() if v}

    @property
    def cycle_numbers(self) -> np.ndarray:
        """Cycle number of each cycle (int): :attr:`cycle_ids`, else the position from 0."""
        if self.cycle_ids is not None:
            return np.asarray(self.cycle_ids, dtype=int)
        return np.arange(len(self.cycles))

    def to_rows(self) -> list[dict[str, Any]]:
        """One flat dict per cycle with the keys of :data:`CYCLE_COLUMNS` (SI units);
        ``cycle`` is the cycle number (:attr:`cycle_numbers`)."""
        return [dict(zip(CYCLE_COLUMNS, (int(i), c.mass, c.standard_error, c.cycle_standard_error, c.temperature_ivc,
                                         c.settled_angle, c.status, c.method, c.message, c.window[0], c.window[1])))
                for i, c in zip(self.cycle_numbers, self.cycles)]

    def to_dataframe(self):
        """The result as a pandas DataFrame with the columns and edge units of the result
        file (:data:`enclosed_mass.io.results_csv.RESULT_COLUMNS`, mg, deg, bar; the metric
        columns when :attr:`metrics` is set), one row per cycle, ``cycle`` the cycle
        number. Needs pandas (``pip install pandas``)."""
        from ..io.results_csv import results_dataframe

        return results_dataframe(self)


# ------------------------------------------------ input checks shared by the estimators
def uniform_step(theta):
    """Step [rad] of a uniform, strictly increasing grid ``theta`` [rad]; ValueError otherwise."""
    d = np.diff(theta)
    if not np.all(d > 0):
        raise ValueError("theta [rad] must be strictly increasing (got a non-monotone grid)")
    step = (theta[-1] - theta[0]) / (theta.size - 1)
    if np.max(np.abs(d - step)) > 1e-6 * step:
        raise ValueError(
            "theta [rad] must be uniformly spaced: the estimators run at the data's own "
            f"resolution (steps range {np.degrees(d.min()):.6g}..{np.degrees(d.max()):.6g} deg); "
            "resample the data first"
        )
    return float(step)


def as_cycles(pressure, n):
    """Pressure [Pa] as a (cycles, n) array; a single cycle (n,) becomes one row."""
    p = np.asarray(pressure, dtype=float)
    if p.ndim == 1:
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != n:
        raise ValueError(
            f"pressure [Pa] must have shape (cycles, {n}) matching theta, got {np.shape(pressure)}"
        )
    return p


def resolve_window(spec, window):
    """(name, start [rad], end [rad]) of ``"compression"`` (IVC..ignition), ``"closed"``
    (IVC..EVO) or an explicit (start, end) [rad]."""
    ivc = spec.valves.intake.closes
    if window == "compression":
        return "compression", ivc, spec.combustion.ignition
    if window == "closed":
        return "closed", ivc, spec.valves.exhaust.opens
    if isinstance(window, (tuple, list)) and len(window) == 2:
        a, b = float(window[0]), float(window[1])
        if not (a < b):
            raise ValueError(f"window (start, end) [rad] must have start < end, got {window}")
        return "custom", a, b
    raise ValueError(
        f"window must be 'compression', 'closed' or (start, end) [rad], got {window!r}"
    )


def window_indices(theta, start, end, dth):
    """First and last sample index of the window on ``theta``; ValueError if not covered."""
    tol = 1e-9 * max(1.0, abs(dth))
    if theta[0] > start + dth - tol or theta[-1] < end - dth + tol:
        raise ValueError(
            f"the data covers {np.degrees(theta[0]):.4g}..{np.degrees(theta[-1]):.4g} deg but "
            f"the window needs {np.degrees(start):.4g}..{np.degrees(end):.4g} deg "
            "(firing TDC at 0; a window is given in rad): window not covered"
        )
    i0 = int(np.searchsorted(theta, start - tol, side="left"))
    i1 = int(np.searchsorted(theta, end + tol, side="right")) - 1
    if i1 - i0 < 4:
        raise ValueError("the window holds fewer than 5 samples")
    return i0, i1
