"""The estimator methods as records: what each one runs, accepts, refuses and reports.

One :class:`MethodRecord` per method in :data:`METHOD_RECORDS`; the dispatcher
(:func:`enclosed_mass.estimators.estimate`), the options check
(:func:`~enclosed_mass.estimators.options.resolve_options`), the command line and the
generated documentation page read them, so that a method is described here only.
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from dataclasses import dataclass, field

from .options import WINDOWS, HgoOptions, IdealGasOptions, KalmanOptions, MleOptions

__all__ = ["MethodRecord", "METHOD_RECORDS", "method_record", "method_names", "load_runner"]

_NO_NOISE_MODEL = "the observer has no noise model"


@dataclass(frozen=True)
class MethodRecord:
    """What one estimator method is and supports.

    Attributes
    ----------
    name : str, the method's name (``estimate(method=...)``, ``--method``)
    runner : str, ``"module.function"`` under :mod:`enclosed_mass.estimators`, imported on first
        use; called as ``runner(theta, pressure, spec, speed_rpm, options)``
    extra : type, its method-specific options (:class:`~.options.MleOptions`, ...)
    description : str, one line
    standard_error : str, what its standard error covers, one line ("" when it reports none)
    windows : tuple of str, the named windows it serves (of :data:`~.options.WINDOWS`)
    custom_window : bool, it accepts a ``(start, end)`` [rad] window
    window_reason : str, why the options check refuses the other windows; "" when the estimator
        refuses them itself (it also checks a ``(start, end)`` window against the engine's ignition)
    refuses : mapping str -> str, common options it does not use (a non-default value is an
        error) and why
    needs_prior : str, why it cannot run without an IVC-temperature prior ("" when it can)
    per_cycle_prior : bool, it accepts one ``prior_temperature`` [K] per cycle
    variable_gas : bool, it accepts ``gas="variable"``
    absolute_level : bool, it takes the measured pressure level as absolute (fits no offset)
    calibrated : bool, a calibrated engine file gives it the per-cycle IVC-temperature prior
        (and ``calibrate-reference`` calibrates for it)
    error_budget : bool, it counts the engine file's ``[uncertainty]`` terms itself (a
        calibrated engine file zeroes them: the calibration's prior std holds them)
    prior_floor : bool, a cycle it cannot serve gets the prior-only ideal-gas estimate
    described : tuple of str, engine-file fields it needs given, not defaulted
    """

    name: str
    runner: str
    extra: type
    description: str
    standard_error: str
    windows: tuple = WINDOWS
    custom_window: bool = True
    window_reason: str = ""
    refuses: Mapping = field(default_factory=dict)
    needs_prior: str = ""
    per_cycle_prior: bool = False
    variable_gas: bool = True
    absolute_level: bool = False
    calibrated: bool = True
    error_budget: bool = True
    prior_floor: bool = True
    described: tuple = ()


_RECORDS = (
    MethodRecord(
        "mle", "mle.mle_estimate", MleOptions,
        "maximum likelihood fit of the physical closed-phase model with nuisance unknowns",
        "noise, the prior, misfit inflation and the engine file's [uncertainty] it does not fit",
        refuses={"keep_traces": "it keeps no per-sample traces"}),
    MethodRecord(
        "ekf", "ekf.ekf_estimate", KalmanOptions,
        "extended Kalman filter on the physical closed-phase model, ended by the smoother",
        "noise, the priors, misfit inflation and the engine file's [uncertainty] it does not estimate",
        windows=("compression",),  # refused by the filter itself (ekf.CLOSED_WINDOW_REFUSAL)
        needs_prior="a Kalman filter cannot start from"),
    MethodRecord(
        "ukf", "ukf.ukf_estimate", KalmanOptions,
        "unscented Kalman filter on the physical closed-phase model, ended by the smoother",
        "noise, the priors, misfit inflation and the engine file's [uncertainty] it does not estimate",
        windows=("compression",),
        needs_prior="a Kalman filter cannot start from"),
    MethodRecord(
        "hgo", "hgo.hgo_estimate", HgoOptions,
        "the paper's high-gain observer on the reduced model, read as an IVC temperature and fused with the prior",
        "robust: noise replicates, the engine file's [uncertainty] and the prior; paper: none",
        refuses={"sigma": _NO_NOISE_MODEL, "noise_floor": _NO_NOISE_MODEL,
                 "prior_temperature_std": "the observer fuses its reading with the prior of std [uncertainty] "
                                          "temperature_ivc of the engine file (set it there)",
                 "residual_fraction": "the reduced model has no residual gas"},
        per_cycle_prior=True, variable_gas=False, absolute_level=True, calibrated=False, error_budget=False,
        described=("heat_transfer.k1_m_per_K", "heat_transfer.k0_m_per_K")),
    MethodRecord(
        "ideal-gas-ivc", "ideal_gas.ideal_gas_estimate", IdealGasOptions,
        "ideal gas law at IVC with an assumed temperature (intake, heat-up and residual gas)",
        "the temperature prior, the noise of the IVC pressure, the pegging uncertainty",
        windows=("compression",), custom_window=False,
        window_reason="it uses the samples right after IVC (set extra span instead)",
        refuses={"keep_traces": "it keeps no per-sample traces"},
        needs_prior="leaves the ideal-gas estimate without a standard error",
        absolute_level=True, error_budget=False, prior_floor=False),
)

METHOD_RECORDS: dict[str, MethodRecord] = {r.name: r for r in _RECORDS}
"""Every method's record by name (tests add one with ``monkeypatch.setitem``)."""


def method_record(method: str) -> MethodRecord:
    """The record of ``method``; ValueError naming the accepted ones for any other name."""
    try:
        return METHOD_RECORDS[method]
    except (KeyError, TypeError):
        raise ValueError(f"unknown method {method!r}; accepted {sorted(METHOD_RECORDS)}") from None


def load_runner(record: MethodRecord):
    """The estimator function of ``record``, imported from its own module."""
    module, _, name = record.runner.rpartition(".")
    return getattr(importlib.import_module(f".{module}", __package__), name)


def method_names(**flags) -> tuple:
    """The names of the methods whose record fields equal ``flags`` (e.g. ``calibrated=True``)."""
    return tuple(n for n, r in METHOD_RECORDS.items() if all(getattr(r, k) == v for k, v in flags.items()))
