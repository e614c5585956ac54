"""Enclosed-mass estimators behind one interface; every one returns an :class:`EstimateResult`.

:func:`estimate` dispatches on ``method``, a name of :data:`registry.METHOD_RECORDS` (what
each method runs, accepts and reports; :data:`DEFAULT_METHOD` when none is given).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import math
from collections.abc import MutableMapping

import numpy as np

from ..models.description import DEFAULT_INDICATING, require_described
from ..io.pressure_data import MIN_PLAUSIBLE_MAX_PA, PressureData
from ..io.quality import missing_samples_only
from .ivc_pressure import load_pressure, map_load_pressure
from .base import (CYCLE_COLUMNS, STATUSES, CycleEstimate, Diagnostics, EstimateResult, IdealGasDiagnostics,
                   KalmanDiagnostics, MleDiagnostics)
from .options import (EstimateOptions, HgoOptions, IdealGasOptions, KalmanOptions, MleOptions, OptionError,
                      check_speed, resolve_options, valid_fields)
from .registry import METHOD_RECORDS, MethodRecord, load_runner, method_record

# Public names whose modules load on first use: a run of one method imports only that
# estimator (hgo pulls scipy.linalg, the filters their kernels; the command line pays
# every import before its first cycle). The default method's module is imported below,
# with the package, so that batch workers forked after the import inherit it.
_LAZY = {
    "cramer_rao_bound": ".bound", "BoundResult": ".bound", "INFORMATION_SETS": ".bound",
    "ekf_estimate": ".ekf", "ukf_estimate": ".ukf", "mle_estimate": ".mle",
    "ideal_gas_estimate": ".ideal_gas", "FitSetup": ".setup", "fit_setup": ".setup",
    "hgo_estimate": ".hgo", "hgo_observe": ".hgo", "default_gain": ".hgo", "default_lambda": ".hgo", "lqe": ".hgo",
}


def __getattr__(name):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value  # later look-ups skip this hook
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


class _Runners(MutableMapping):
    """Method name -> estimator function, over :data:`registry.METHOD_RECORDS`: a runner's
    module is imported when it is first looked up (``name in METHODS`` and ``sorted(METHODS)``
    import nothing). An entry set here replaces the record's runner (tests do, with
    ``monkeypatch.setitem``); deleting it restores the record's."""

    def __init__(self):
        self._loaded = {}

    def __getitem__(self, method):
        if method not in self._loaded:
            # from its own module: a package attribute a test replaced is not captured
            self._loaded[method] = load_runner(METHOD_RECORDS[method])
        return self._loaded[method]

    def __setitem__(self, method, fn):
        self._loaded[method] = fn

    def __delitem__(self, method):
        del self._loaded[method]

    def __contains__(self, method):
        return method in METHOD_RECORDS

    def __iter__(self):
        return iter(METHOD_RECORDS)

    def __len__(self):
        return len(METHOD_RECORDS)

    def __repr__(self):
        return f"METHODS({sorted(METHOD_RECORDS)})"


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
    "METHOD_RECORDS",
    "MethodRecord",
    "DEFAULT_METHOD",
    "estimate",
    "FitSetup",
    "fit_setup",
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

METHODS = _Runners()
DEFAULT_METHOD = "mle"
"""Chosen on the mismatch bench (``benchmarks/bench_mismatch.py``, independent Cantera plant):
``mle`` over the default compression window is the only method with RMS <= 5 % on most
conditions and no ekf/ukf-like confident wrong numbers; see README "Accuracy"."""
METHODS[DEFAULT_METHOD]  # imported once in a batch's parent, not once per forked worker


def estimate(data, spec, speed_rpm: float, *, method: str = DEFAULT_METHOD, options: EstimateOptions | None = None,
             setup=None, **fields) -> EstimateResult:
    """Per-cycle enclosed mass of measured or simulated pressure, with any estimator.

    Parameters
    ----------
    data : PressureData or (theta, pressure)
        ``theta`` (n,) [rad], uniform, firing TDC at 0; ``pressure`` (cycles, n) [Pa].
    spec : EngineSpec
        Engine description (geometry, valve timing, ignition, gas, heat transfer).
    speed_rpm : float [rpm], within :data:`options.SPEED_RANGE`
    method : str, one of :data:`registry.METHOD_RECORDS`
    options : EstimateOptions or None
        The options (common fields and the method's ``extra``); None: the defaults.
    **fields : option fields overriding ``options``, e.g. ``window="closed"``,
        ``prior_temperature=330.0``, ``unknowns="offset"`` (see :func:`valid_fields`); the
        method's record says which windows and options it refuses; ``settings=`` takes a
        :class:`.settings.NumericalSettings`.
    setup : FitSetup or None
        mle, ekf and ukf: the models built once for many calls of one engine, speed, grid and
        options (:func:`.setup.fit_setup`); None: built, or reused from a bounded cache keyed on
        all of them (:func:`.setup.cached_setup`).

    A :class:`PressureData` cycle the reader flagged (``cycle_problems``) gets ``bad_input`` with
    the reader's message, unless the problem is only missing samples (a short cycle, NaN or inf
    samples: :func:`enclosed_mass.io.quality.missing_samples_only`): such a cycle is estimated,
    ``bad_input`` where its window misses a sample, else ok with the reader's message as a note
    (its whole-cycle metrics are NaN).

    The engine file's ``[indicating]`` table (``spec.indicating``) is applied first: the
    data's TDC offset and pegging (:func:`enclosed_mass.io.conditions.prepare_pressure`,
    :func:`enclosed_mass.io.conditions.pegging_fields`).

    A calibrated engine file (``spec.calibration``, the ``[calibration]`` table written by
    ``calibrate-reference``) is used as it is: its TDC phase is applied to the data (one
    block here, :func:`_calibrated_run`; its pegging error too), and for a method whose record is ``calibrated`` each
    cycle gets the calibrated IVC-temperature prior (the map model at this speed and the
    cycle's pressure at IVC, std the ``[uncertainty]`` table's ``temperature_ivc_K``) and
    the calibrated residual fraction, unless the caller sets them. Traces are then not
    kept.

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
        whole (grid, window), or a ``setup`` of another method or other arguments.
    """
    record = method_record(method)
    speed_rpm = check_speed(speed_rpm)
    opts = resolve_options(method, options, fields)
    problems = ()
    if isinstance(data, PressureData):
        theta, pressure, problems = data.theta, data.pressure, data.cycle_problems
    else:
        theta, pressure = data
        _check_pascal(pressure)
    theta = np.asarray(theta, dtype=float)
    if getattr(spec, "indicating", DEFAULT_INDICATING) != DEFAULT_INDICATING:
        # the engine file's [indicating]: the data's TDC offset and pegging (conditions module)
        from ..io.conditions import pegging_fields, prepare_pressure

        theta, pressure = prepare_pressure(theta, pressure, spec)
        peg = pegging_fields(method, spec.indicating.pegging, opts)
        if peg:
            opts = resolve_options(method, opts, peg)
    if record.described:
        require_described(spec, f"method {record.name} ({record.description})", record.described)
    run = METHODS[method]
    if setup is not None:
        if method not in setup.methods:
            raise ValueError(f"the set-up was built for {'/'.join(setup.methods)}, not for method {method!r}")
        if spec.calibration is not None:
            raise ValueError("a calibrated engine file's run resamples the data and changes the description: "
                             "it builds its own set-up (pass setup=None)")
        run = functools.partial(run, setup=setup)
    if spec.calibration is not None:
        # a calibrated engine file (calibrate-reference): its TDC phase applied to the data,
        # its per-cycle IVC-temperature prior and residual fraction as the option defaults
        theta, pressure, run = _calibrated_run(theta, pressure, spec, speed_rpm, method, options, fields)
    # a cycle that only misses samples is estimated where its window is whole (the estimators
    # check their window); a spike or a dropout never reaches the estimator
    gaps = [msg if msg and missing_samples_only(msg) else "" for msg in problems]
    flagged = tuple("" if gap else msg for msg, gap in zip(problems, gaps))
    bad = [i for i, msg in enumerate(flagged) if msg]
    if not bad:
        res = _checked(run(theta, pressure, spec, speed_rpm, opts), theta, pressure, spec, method, opts)
        return _with_gap_notes(res, gaps)
    # cycles the reader flagged never reach the estimator; the others get what they get alone
    good = np.array([i for i in range(len(flagged)) if not flagged[i]], dtype=int)
    sub = None
    if good.size:
        p_good = np.asarray(pressure)[good]
        sub = _checked(run(theta, p_good, spec, speed_rpm, opts), theta, p_good, spec, method, opts)
    return _with_gap_notes(_with_flagged_cycles(sub, method, flagged, good), gaps)


def _with_gap_notes(result: EstimateResult, gaps) -> EstimateResult:
    """``result`` with the reader's message of each cycle that misses samples (``gaps``, "" for
    the others): a note on an ok cycle (the samples are outside its window), the message of a
    cycle its window check refused."""
    if not any(gaps):
        return result
    cycles = list(result.cycles)
    for i, gap in enumerate(gaps):
        if not gap:
            continue
        c = cycles[i]
        if c.ok:
            note = f"the file misses samples outside the window ({gap}): the mass stands, whole-cycle figures do not"
            cycles[i] = dataclasses.replace(c, message="; ".join(x for x in (c.message, note) if x))
        elif c.status == "bad_input":
            cycles[i] = dataclasses.replace(c, message=f"{gap} (inside the window)")
    return dataclasses.replace(result, cycles=tuple(cycles))


#: statuses of a model-based estimate that the prior-only estimate replaces (the data cover the
#: window and are plausible; the method could not use them)
FLOORED_STATUSES = ("diverged", "model_misfit", "not_settled")


def _checked(result: EstimateResult, theta, pressure, spec, method: str, opts) -> EstimateResult:
    """Every method's result through the same two rules.

    1. **Plausible level.** An ok cycle whose pressure at IVC is outside
       :data:`uncertainty.PRESSURE_RATIO_BAND` times the engine file's intake pressure gets
       ``implausible_temperature`` (a wrong pressure unit or engine file): the rule of
       :func:`uncertainty.temperature_plausible`, for every method.
    2. **Never worse than the prior.** A cycle a model-based method could not serve
       (:data:`FLOORED_STATUSES`) gets the prior-only ideal-gas estimate
       (:func:`ideal_gas.prior_only_cycles`) with status ok and the reason after "prior-only: ".
    """
    from .ideal_gas import engine_prior_temperature, prior_only_cycles
    from .pipeline import failed
    from .uncertainty import PRESSURE_RATIO_BAND, TEMPERATURE_BAND, prior_only_estimate

    if not isinstance(result, EstimateResult) or not result.cycles:
        return result  # a replaced registry entry may return its own kind of result
    cycles = list(result.cycles)
    p = np.atleast_2d(np.asarray(pressure, dtype=float))
    if p.shape[0] != len(cycles):
        return result
    intake = spec.boundary.intake_pressure
    level = load_pressure(theta, p, spec.valves.intake.closes)
    lo, hi = PRESSURE_RATIO_BAND
    changed = False
    for i, c in enumerate(cycles):
        ratio = float(level[i]) / intake if intake else math.nan
        if c.ok and math.isfinite(ratio) and not lo <= ratio <= hi:
            cycles[i] = failed(
                "implausible_temperature", c.window, c.method,
                f"IVC pressure {level[i] * 1e-5:.4g} bar is {ratio:.3g} x the engine file's intake "
                f"pressure {intake * 1e-5:.4g} bar (accepted {lo:g}-{hi:g} x): pressure unit or engine file wrong?",
                c.diagnostics)
            changed = True
    floor = [i for i, c in enumerate(cycles) if c.status in FLOORED_STATUSES]
    t = opts.prior_temperature if np.ndim(opts.prior_temperature) == 0 else None
    t_prior = t if t is not None else engine_prior_temperature(spec, opts.residual_fraction)
    t_std = opts.prior_temperature_std
    # no floor without a prior (the caller asked for the data alone) or with one outside the physical band
    if floor and METHOD_RECORDS[method].prior_floor and t_std and TEMPERATURE_BAND[0] <= t_prior <= TEMPERATURE_BAND[1]:
        sub = prior_only_cycles(theta, p[floor], spec, prior_temperature=t_prior, prior_temperature_std=t_std,
                                residual_fraction=opts.residual_fraction, gas=opts.gas, noise=None,
                                settings=opts.settings)
        for i, po in zip(floor, sub or ()):
            if po.ok:
                c = cycles[i]
                cycles[i] = prior_only_estimate(po, c.method, f"{c.status}: {c.message}")
                changed = True
    changed |= _level_doubt(cycles, theta, p, level, spec, method, opts)
    if not changed:
        return result
    import dataclasses

    return dataclasses.replace(result, cycles=tuple(cycles))


def _level_doubt(cycles: list, theta, p, level, spec, method: str, opts) -> bool:
    """An ok estimate that takes the measured level as absolute (its record's ``absolute_level``,
    and every prior-only one) where the compression's polytropic shape puts that level off by
    more than the settings' ``level_sigmas``, of that shape estimate (:func:`ideal_gas.level_offset`) and of the
    declared pegging alike: the offset is counted in its standard error, not applied
    (unpegged data: the ideal gas law inherits the level error one to one). In place; whether
    any cycle changed. ``level`` [Pa]: each cycle's pressure at IVC (:func:`reference.load_pressure`)."""
    from .pipeline import apply_level_doubt

    # a prior-only estimate pegged with its fit's offset has its level corrected already; one
    # whose reference was checked (pipeline.prior_only_reference) carries its term
    todo = [i for i, c in enumerate(cycles) if c.ok and (
        METHOD_RECORDS[method].absolute_level or c.message.startswith("prior-only"))
        and not {"prior_only_pegged_offset", "level_doubt", "prior_only_level_doubt"} & set(c.diagnostics)]
    if not todo:
        return False
    return apply_level_doubt(cycles, todo, theta, p[todo], level[todo], spec, residual_fraction=opts.residual_fraction,
                             gas=opts.gas, settings=opts.settings)


def _check_pascal(pressure):
    """Raw arrays get the reader's unit check: cylinder pressure never stays below 1000 Pa."""
    p = np.abs(np.asarray(pressure, dtype=float))
    top = float(p.max()) if p.size else math.nan
    if not math.isfinite(top):  # NaN or inf among the samples: the largest finite one (3 passes, not 1)
        finite = p[np.isfinite(p)]
        top = float(finite.max()) if finite.size else math.nan
    if top < MIN_PLAUSIBLE_MAX_PA:
        raise ValueError(f"pressure never exceeds {top:.4g} in magnitude: it must be in Pa "
                         "(this looks like bar or MPa: multiply by 1e5 or 1e6)")


def _given(name: str, options, fields: dict) -> bool:
    """The caller set option ``name`` (a keyword field or a non-default value)."""
    if name in fields:
        return True
    return options is not None and getattr(options, name) != getattr(EstimateOptions(), name)


def _calibrated_run(theta, pressure, spec, speed_rpm, method, options, fields):
    r"""The engine file's ``[calibration]`` (:class:`~enclosed_mass.models.description.CalibrationTable`)
    as it is: (theta [rad], pressure [Pa], runner).

    The data are resampled onto the grid corrected by the TDC phase :math:`\delta`
    (:func:`~enclosed_mass.preprocessing.shift_phase`, angle :math:`\theta - \delta`, a sample
    up to one step past the data's edge extrapolated) and the
    calibrated pegging error is subtracted. For the methods with a temperature prior, unless
    the caller set them: each cycle's prior is
    :func:`~.ideal_gas.engine_prior_temperature` at this speed and the cycle's pressure at
    IVC (:func:`~enclosed_mass.estimators.ivc_pressure.load_pressure`), its std the ``[uncertainty]``
    table's ``temperature_ivc_K`` (the calibration's predicted mass standard error as a
    temperature: its fitted-quantity covariance propagated), the residual fraction the
    calibrated one.

    The calibration fitted the compression ratio, TDC phase, cv level and the temperature map
    jointly to the reference masses, so whatever the wall temperature and those quantities
    still do to the mass is in that propagated std; mle, ekf and ukf therefore get the
    description with their own per-quantity terms (``[uncertainty]`` compression ratio, TDC
    phase, cv level, wall temperature) at zero instead of counting them a second time (they
    doubled the standard error on the Cantera bench: RMS z 0.49, coverage 100 %). The file
    keeps them as the fitted quantities' standard errors.

    Cycles whose priors lie within a tenth of the prior std of each other run in one call
    of the method (warm starts, one model set-up) with the group's middle prior: no cycle's
    prior is off its own by more than 0.05 std, so its mass moves by less than 0.05 of the
    prior's share of the standard error. A steady file is one or a few calls, as
    uncalibrated. A prior outside the accepted band gives the cycle ``bad_input``.
    """
    import dataclasses

    from ..preprocessing import shift_phase
    from .ideal_gas import engine_prior_temperature
    from .pipeline import failed

    cal = spec.calibration
    pressure = np.asarray(pressure, dtype=float)
    if cal.tdc_phase != 0.0:
        # resampled onto the file's grid; a sample within one step past the data's edge is
        # extrapolated, not lost (a file that starts exactly at IVC keeps its first sample)
        step = float(theta[1] - theta[0]) if theta.size > 1 else 0.0
        theta, pressure = shift_phase(theta, pressure, -cal.tdc_phase, kind="cubic", edge=abs(step))
    if cal.pegging != 0.0:
        pressure = pressure - cal.pegging
    record = METHOD_RECORDS[method]
    if not record.calibrated:
        return theta, pressure, METHODS[method]
    defaults = {}
    if not _given("prior_temperature_std", options, fields):
        defaults["prior_temperature_std"] = spec.uncertainty.temperature_ivc
    if cal.residual_fraction is not None and not _given("residual_fraction", options, fields):
        defaults["residual_fraction"] = cal.residual_fraction
    own_prior = _given("prior_temperature", options, fields)
    run_spec = spec
    if record.error_budget:
        run_spec = spec.replace(uncertainty=dataclasses.replace(
            spec.uncertainty, compression_ratio=0.0, tdc_phase=0.0, cv_level=0.0, wall_temperature=0.0))

    def run(th, p, spec_, speed, opts):
        p = np.atleast_2d(np.asarray(p, dtype=float))
        spec_ = run_spec if spec_ is spec else spec_
        n = p.shape[0]
        if n == 0:
            return EstimateResult((), method, {"calibrated_prior_temperature": ()}, None)
        if own_prior:
            o = resolve_options(method, opts, defaults)
            res = METHODS[method](th, p, spec_, speed, o)
            params = dict(res.parameters)
            params["calibrated_prior_temperature"] = None
            return EstimateResult(res.cycles, method, params, None)
        temps = np.array([engine_prior_temperature(spec_, operating_point=(speed, float(pl)))
                          for pl in np.atleast_1d(map_load_pressure(th, p, spec_))])
        std = defaults.get("prior_temperature_std", opts.prior_temperature_std) or spec.uncertainty.temperature_ivc
        width = 0.1 * float(std)
        # groups: runs of sorted priors no wider than `width`, each at its midpoint
        cycles, used, first = [None] * n, np.full(n, math.nan), None
        order = np.argsort(np.where(np.isfinite(temps), temps, np.inf), kind="stable")
        groups, start = [], 0
        for k in range(1, n + 1):
            if k == n or not (temps[order[k]] - temps[order[start]] <= width):
                groups.append(order[start:k])
                start = k
        for g in groups:
            g = np.sort(g)
            t_g = 0.5 * float(np.min(temps[g]) + np.max(temps[g]))  # no cycle's prior off by > width / 2
            try:
                o = resolve_options(method, opts, {**defaults, "prior_temperature": t_g})
            except OptionError as exc:
                for c in g:
                    cycles[c] = f"calibrated IVC-temperature prior: {exc}"
                continue
            res = METHODS[method](th, p[g], spec_, speed, o)
            first = res if first is None else first
            for c, ce in zip(g, res.cycles):
                cycles[c], used[c] = ce, t_g
        window = first.cycles[0].window if first is not None else (math.nan, math.nan)
        cycles = [c if isinstance(c, CycleEstimate) else failed("bad_input", window, method, c) for c in cycles]
        params = dict(first.parameters) if first is not None else {}
        params["calibrated_prior_temperature"] = tuple(float(t) for t in used)
        params["calibrated_prior_groups"] = len(groups)
        return EstimateResult(tuple(cycles), method, params, None)

    return theta, pressure, run


def _with_flagged_cycles(sub, method, problems, good):
    """The result of the good cycles with a ``bad_input`` cycle, carrying the reader's
    message, in the place of every flagged one (traces get NaN rows there)."""
    from .pipeline import failed

    n = len(problems)
    window = sub.cycles[0].window if sub is not None and sub.cycles else (math.nan, math.nan)
    name = sub.method if sub is not None else method
    cycles = [failed("bad_input", window, name, msg) for msg in problems]
    for j, i in enumerate(good):
        cycles[i] = sub.cycles[j]
    traces = None
    if sub is not None and sub.traces is not None:
        traces = {}
        for key, arr in sub.traces.items():
            arr = np.asarray(arr)
            if arr.ndim == 2 and arr.shape[0] == good.size:
                full = np.full((n, arr.shape[1]), np.nan)
                full[good] = arr
                traces[key] = full
            else:
                traces[key] = arr
    params = sub.parameters if sub is not None else {}
    return EstimateResult(tuple(cycles), name, params, traces)
