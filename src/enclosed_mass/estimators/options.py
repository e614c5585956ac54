"""One options object for every estimator, validated once on construction.

:class:`EstimateOptions` holds what every method shares (window, IVC-temperature prior,
noise level, gas model, residual fraction, traces); its ``extra`` holds the small
method-specific part (:class:`MleOptions`, :class:`HgoOptions`, :class:`KalmanOptions`,
:class:`IdealGasOptions`). A value outside its accepted range raises :class:`OptionError`
naming the field, the value and the range; :func:`resolve_options` builds the object from
keyword fields, rejects unknown names with the list of valid ones, and rejects options a
method would ignore.

The IVC-temperature prior has one name everywhere: ``prior_temperature`` [K] and
``prior_temperature_std`` [K]. ``prior_temperature_std=None`` means "no prior" for every
method: the MLE then fits without it, and the methods that cannot run without one (the
Kalman filters need an initial covariance, the ideal-gas estimate an assumed temperature
uncertainty) raise saying so. A removed older name (:data:`RENAMED`) raises naming the
current one.

The numerical settings (integration steps, thresholds, tolerances) are the options'
``settings``, a :class:`.settings.NumericalSettings`; the noise floor has one user-facing
name, ``noise_floor``, whose default (None) is the settings' ``sensor_noise_floor``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from .settings import DEFAULT_SETTINGS, NumericalSettings

__all__ = ["OptionError", "EstimateOptions", "MleOptions", "HgoOptions", "KalmanOptions", "IdealGasOptions",
           "EXTRA_TYPES", "RENAMED", "TEMPERATURE_RANGE", "SPEED_RANGE", "RESIDUAL_FRACTION_RANGE",
           "WINDOWS", "resolve_options", "check_speed", "valid_fields", "TEMPERATURE_STD_RANGE",
           "SIGMA_RANGE", "LAMBDA_RANGE"]

WINDOWS = ("compression", "closed")
TEMPERATURE_RANGE = (200.0, 1000.0)
"""Plausible band of an IVC-temperature prior [K]."""
SPEED_RANGE = (100.0, 20000.0)
"""Accepted engine speed [rpm]."""
RESIDUAL_FRACTION_RANGE = (0.0, 0.5)
"""Accepted residual gas fraction [-], [0, 0.5)."""
TEMPERATURE_STD_RANGE = (0.0, 1000.0)
"""Accepted std of the IVC-temperature prior [K], (0, 1000]: wider than the plausible band
itself is no prior at all (give None for that)."""
SIGMA_RANGE = (1.0, 10e5)
"""Accepted pressure-noise std [Pa], [1 Pa, 10 bar]: no sensor chain is quieter than 1 Pa, so a
smaller value is a std in bar (0.05 for 0.05 bar) given where Pa are expected."""
LAMBDA_RANGE = (0.0, 1e8)
"""Accepted high-gain observer gain [1/s], (0, 1e8]: above any gain a sampled trace allows
(h * lambda <= 0.5 needs h < 5 ns)."""
GAS_MODELS = (None, "constant", "variable")
DEFAULT_TEMPERATURE_STD = 15.0

RENAMED = {"T0": "prior_temperature", "temperature_ivc": "prior_temperature",
           "temperature_std": "prior_temperature_std", "method": "scheme"}
"""Removed keyword names -> the option that replaced them (:func:`resolve_options` names it)."""


class OptionError(ValueError):
    """An estimator option outside its accepted range.

    Attributes
    ----------
    field : str, the option's name
    value : object, the value given
    accepted : str, the accepted range in words
    """

    def __init__(self, field_name: str, value, accepted: str):
        self.field, self.value, self.accepted = field_name, value, accepted
        super().__init__(f"option {field_name} = {value!r} is not accepted: {accepted}")


def _finite(x) -> bool:
    try:
        return math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


def _check_positive(name, value, upper, *, allow_none=True, allow_zero=False):
    """Every float option has a finite range: ``0 < value <= upper`` (or ``0 <=``), so that
    no value reaches the estimators as an overflow."""
    if value is None and allow_none:
        return
    ok = not isinstance(value, bool) and _finite(value) and (
        (float(value) >= 0 if allow_zero else float(value) > 0) and float(value) <= upper)
    if not ok:
        raise OptionError(name, value, (f">= 0 and <= {upper:g}" if allow_zero else f"> 0 and <= {upper:g}")
                          + (", or None" if allow_none else ""))


def _check_int(name, value, lo):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise OptionError(name, value, f"an integer >= {lo}")


def _check_choice(name, value, choices):
    if value not in choices:
        raise OptionError(name, value, f"one of {list(choices)}")


def _set(obj, name, value):
    object.__setattr__(obj, name, value)


def _temperature(name, value, lo=TEMPERATURE_RANGE[0], hi=TEMPERATURE_RANGE[1]):
    if not (not isinstance(value, bool) and _finite(value) and lo <= float(value) <= hi):
        raise OptionError(name, value, f"a temperature [K] within {lo:g}..{hi:g} K")
    return float(value)


@dataclass(frozen=True)
class MleOptions:
    """Options of the maximum-likelihood estimate only (:func:`mle_estimate`).

    Attributes
    ----------
    unknowns : str or tuple of str or None
        Information set (:data:`bound.INFORMATION_SETS`) or nuisance parameter names;
        None: ``"offset+heat"`` (compression window) or ``"closed-all"`` (closed).
    decimate : int [-], use every n-th sample (>= 1)
    max_nfev : int [-], function evaluations per cycle (>= 1)
    prior_mass, prior_mass_std : float [kg] or None, Gaussian mass prior (both or neither)
    heat_release : float [J] or None, initial (or fixed) total heat release
    solver : "compiled" or "scipy"
        The fit's least squares (:func:`.mle.fit_cycle`): the compiled Levenberg-Marquardt
        loop with exact Jacobians (scipy's when it does not converge), or scipy's
        ``least_squares`` alone (finite differences; slower, a cross-check)
    """

    unknowns: str | tuple | None = None
    decimate: int = 1
    max_nfev: int = 200
    prior_mass: float | None = None
    prior_mass_std: float | None = None
    heat_release: float | None = None
    solver: str = "compiled"

    def __post_init__(self):
        from .bound import information_set

        if self.unknowns is not None:
            if not isinstance(self.unknowns, str):
                _set(self, "unknowns", tuple(self.unknowns))
            try:
                information_set(self.unknowns)
            except ValueError as exc:
                raise OptionError("unknowns", self.unknowns, str(exc)) from None
        _check_int("decimate", self.decimate, 1)
        _check_int("max_nfev", self.max_nfev, 1)
        if (self.prior_mass is None) != (self.prior_mass_std is None):
            raise OptionError("prior_mass", (self.prior_mass, self.prior_mass_std),
                              "give both prior_mass [kg] and prior_mass_std [kg], or neither")
        _check_positive("prior_mass", self.prior_mass, 1.0)  # [kg]
        _check_positive("prior_mass_std", self.prior_mass_std, 1.0)
        _check_positive("heat_release", self.heat_release, 1e6, allow_zero=True)  # [J]
        _check_choice("solver", self.solver, ("compiled", "scipy"))


@dataclass(frozen=True)
class HgoOptions:
    """Options of the high-gain observer only (:func:`hgo_estimate`).

    Attributes
    ----------
    configuration : {"robust", "paper"}
        ``"robust"`` (default): gain from the noise level, weighted average of the inverse
        per-sample mass after a burn-in, read as an IVC temperature at the measured IVC level
        and fused with the IVC-temperature prior by their standard errors (noise replicates
        and the engine file's ``[uncertainty]``); status ``implausible_temperature`` when the
        fused temperature is outside the physical band
        (:mod:`enclosed_mass.estimators.hgo.robust`). ``"paper"``: the paper-faithful
        observer (high default gain, 1 % settling band, no standard error), what
        ``reproduce`` runs; ``scheme="euler"`` and ``settle_band`` apply to it only.
    lam : float [1/s] or None, observer gain lambda in (0, 1e8] (None: :func:`default_lambda` for
        "paper", the noise-based :func:`~enclosed_mass.estimators.hgo.robust.noise_lambda`
        for "robust")
    gain : array (2,) [-] or None, K0 (None: :func:`default_gain`)
    scheme : {"rk4", "euler"}, integration ("euler" only to reproduce the paper)
    interpolation : {"cubic", "linear"}, RK4 half-step interpolation of the pressure
    euler_step : float [s], > 0
    settle_band : float [-], in (0, 1)
    min_settled : float [rad], >= 0, minimum settled span for status "ok"
    heat_release_rate : array (n,) or (cycles, n) [W] or None, known heat release
    """

    configuration: str = "robust"
    lam: float | None = None
    gain: tuple | None = None
    scheme: str = "rk4"
    interpolation: str = "cubic"
    euler_step: float = 50e-6
    settle_band: float = 0.01
    min_settled: float = math.radians(10.0)
    heat_release_rate: np.ndarray | None = field(default=None, compare=False, repr=False)

    def __post_init__(self):
        _check_choice("configuration", self.configuration, ("robust", "paper"))
        _check_positive("lam", self.lam, LAMBDA_RANGE[1])
        if self.gain is not None:
            g = np.asarray(self.gain, dtype=float).ravel()
            if g.size != 2 or not np.all(np.isfinite(g)):
                raise OptionError("gain", self.gain, "two finite numbers (K0), or None")
            _set(self, "gain", tuple(float(x) for x in g))
        _check_choice("scheme", self.scheme, ("rk4", "euler"))
        _check_choice("interpolation", self.interpolation, ("cubic", "linear"))
        _check_positive("euler_step", self.euler_step, 1e-3, allow_none=False)  # [s]
        if not (_finite(self.settle_band) and 0 < float(self.settle_band) < 1):
            raise OptionError("settle_band", self.settle_band, "a fraction in (0, 1)")
        _check_positive("min_settled", self.min_settled, 4 * math.pi, allow_none=False, allow_zero=True)
        if self.configuration == "robust" and self.scheme != "rk4":
            raise OptionError("scheme", self.scheme, "'rk4' with configuration='robust' ('euler' reproduces the "
                              "paper: give configuration='paper')")


@dataclass(frozen=True)
class KalmanOptions:
    """Options of the Kalman filters only (:func:`ekf_estimate`, :func:`ukf_estimate`).

    Attributes
    ----------
    offset_std : float [Pa] or None, prior std of the pegging offset; None or 0 keeps
        the offset out of the state (known zero)
    q_temperature : float [K], >= 0, process noise of the temperature per sample
    heat_transfer_std : float [-] or None, > 0, prior std of the heat-transfer scale
        state (prior mean 1); None: the engine file's declared ``[uncertainty]
        heat_transfer_scale``. The state also absorbs what a Woschni law misses of another
        engine's wall heat and crevice flow: on the mismatch bench the MLE fits scales of
        3-5, which a 0.3 prior pulls back into a -6 % mass bias.
    passes : int [-], >= 1, filter passes per cycle; each pass after the first starts
        the offset and heat-transfer scale at the previous pass's estimate (same prior
        widths), so the linearisation of the early samples is made near the answer; the
        first pass keeps the file's heat-transfer law (scale 1) to place the offset (with
        ``smooth`` and more than one pass, by the EKF for the UKF too)
    smooth : bool, end each cycle with the smoother (the MLE's compiled Levenberg-Marquardt
        fit of the window's MAP on every sample, started from the filtered state, with the
        temperature and pegging priors and the heat-transfer scale free within its band;
        :func:`ekf.smoothed_fit`), whose covariance is the standard error; False: the filtered
        state and covariance. ``heat_transfer_std`` then only sets the filter's start
    """

    offset_std: float | None = 0.3e5
    q_temperature: float = 0.02
    heat_transfer_std: float | None = 3.0
    passes: int = 2
    smooth: bool = True

    def __post_init__(self):
        _check_positive("offset_std", self.offset_std, 1e7, allow_zero=True)  # [Pa]
        _check_positive("q_temperature", self.q_temperature, 100.0, allow_none=False, allow_zero=True)  # [K]
        _check_positive("heat_transfer_std", self.heat_transfer_std, 100.0)
        _check_int("passes", self.passes, 1)
        if self.smooth not in (True, False):
            raise OptionError("smooth", self.smooth, "True or False")


@dataclass(frozen=True)
class IdealGasOptions:
    """Options of the ideal-gas-at-IVC estimate only (:func:`ideal_gas_estimate`).

    Attributes
    ----------
    heat_up : float [K], heating of the fresh charge before IVC, within -50..300 K
    residual_temperature : float [K] or None, default the exhaust temperature
    offset : float [Pa], known pegging offset subtracted from the pressure
    offset_std : float [Pa] or None, >= 0, uncertainty of the absolute pressure level (None:
        the engine file's ``[uncertainty] pegging_bar``)
    span : float [rad], averaging span after IVC, in (0, 0.5]
    """

    heat_up: float = 10.0
    residual_temperature: float | None = None
    offset: float = 0.0
    offset_std: float | None = None
    span: float = math.radians(4.0)

    def __post_init__(self):
        if not (_finite(self.heat_up) and -50.0 <= float(self.heat_up) <= 300.0):
            raise OptionError("heat_up", self.heat_up, "a temperature rise [K] within -50..300 K")
        if self.residual_temperature is not None:
            _temperature("residual_temperature", self.residual_temperature, 200.0, 3000.0)
        if not (_finite(self.offset) and abs(float(self.offset)) <= 1e7):
            raise OptionError("offset", self.offset, "a pressure [Pa] within -1e7..1e7 Pa")
        _check_positive("offset_std", self.offset_std, 1e7, allow_zero=True)
        if not (_finite(self.span) and 0 < float(self.span) <= 0.5):
            raise OptionError("span", self.span, "an angle [rad] in (0, 0.5]")


EXTRA_TYPES = (MleOptions, HgoOptions, KalmanOptions, IdealGasOptions)
"""The method-specific options types (each method's is its registry record's ``extra``)."""


@dataclass(frozen=True)
class EstimateOptions:
    """Options shared by every estimator (SI units), plus the method's ``extra``.

    Attributes
    ----------
    window : "compression" (IVC..ignition), "closed" (IVC..EVO) or (start, end) [rad]
        ``ideal-gas-ivc`` uses the samples right after IVC and accepts only the default.
    prior_temperature : float [K] or None
        Mean of the IVC-temperature prior (hgo: the observer's initial temperature; a
        per-cycle sequence is accepted by hgo only), within :data:`TEMPERATURE_RANGE`.
        None: the engine's ideal-gas IVC temperature
        (:func:`ideal_gas.engine_prior_temperature`); hgo starts from the intake
        temperature.
    prior_temperature_std : float [K] or None
        Its standard deviation, within (0, 1000] K (default 15 K). None means no prior: the MLE fits
        without one; ekf, ukf and ideal-gas-ivc cannot and raise.
    sigma : float [Pa] or None
        White pressure-noise std, within (0, 10 bar]; None estimates it per cycle from the data.
    noise_floor : float [Pa] or None
        Lowest noise level an estimated ``sigma`` takes (the sensor chain's floor; the file's
        quantisation also counts: :func:`noise.noise_floor`), within [0, 10 bar]; None (the
        default): ``settings.sensor_noise_floor`` (0.005 bar). The floor in effect is
        :attr:`sensor_floor`.
    gas : None, "constant" or "variable"
        Gas model of the estimator's model; None: the engine file's.
    residual_fraction : float [-]
        Assumed residual gas fraction, in [0, 0.5).
    keep_traces : bool or None
        Keep per-sample arrays in ``result.traces`` (hgo, ekf, ukf); None: the method's
        default (hgo keeps them, the filters do not).
    extra : MleOptions, HgoOptions, KalmanOptions, IdealGasOptions or None
        Method-specific options; None: the method's defaults.
    settings : NumericalSettings
        The estimators' numerical settings (steps, thresholds, tolerances; default
        :data:`.settings.DEFAULT_SETTINGS`): a study changes one with
        ``dataclasses.replace(DEFAULT_SETTINGS, ...)``.

    Raises
    ------
    OptionError
        A value outside its accepted range (the message names field, value and range).
    """

    window: str | tuple = "compression"
    prior_temperature: float | tuple | None = None
    prior_temperature_std: float | None = DEFAULT_TEMPERATURE_STD
    sigma: float | None = None
    noise_floor: float | None = None
    gas: str | None = None
    residual_fraction: float = 0.05
    keep_traces: bool | None = None
    extra: MleOptions | HgoOptions | KalmanOptions | IdealGasOptions | None = None
    settings: NumericalSettings = DEFAULT_SETTINGS

    @property
    def sensor_floor(self) -> float:
        """The noise floor in effect [Pa]: ``noise_floor``, or the settings' when it is None."""
        return self.settings.sensor_noise_floor if self.noise_floor is None else self.noise_floor

    def __post_init__(self):
        w = self.window
        if isinstance(w, str):
            _check_choice("window", w, WINDOWS)
        elif isinstance(w, (tuple, list)) and len(w) == 2 and all(_finite(x) for x in w) and float(w[0]) < float(w[1]):
            _set(self, "window", (float(w[0]), float(w[1])))
        else:
            raise OptionError("window", w, "'compression', 'closed' or (start, end) [rad] with start < end")
        t = self.prior_temperature
        if t is not None:
            if np.ndim(t) == 0:
                _set(self, "prior_temperature", _temperature("prior_temperature", t))
            else:
                _set(self, "prior_temperature",
                     tuple(_temperature("prior_temperature", x) for x in np.asarray(t, dtype=float).ravel()))
        if self.prior_temperature_std is not None:
            _check_positive("prior_temperature_std", self.prior_temperature_std, TEMPERATURE_STD_RANGE[1])
            _set(self, "prior_temperature_std", float(self.prior_temperature_std))
        _check_positive("sigma", self.sigma, SIGMA_RANGE[1])
        if self.sigma is not None:
            if float(self.sigma) < SIGMA_RANGE[0]:
                raise OptionError("sigma", self.sigma, f"a noise std in Pa, {SIGMA_RANGE[0]:g} to "
                                                       f"{SIGMA_RANGE[1]:g} (0.05 bar is 5000 Pa)")
            _set(self, "sigma", float(self.sigma))
        if self.noise_floor is not None:
            if isinstance(self.noise_floor, bool) or not (
                    _finite(self.noise_floor) and 0 <= float(self.noise_floor) <= 1e6):
                raise OptionError("noise_floor", self.noise_floor, "a pressure [Pa] in [0, 1e6] or None")
            _set(self, "noise_floor", float(self.noise_floor))
        _check_choice("gas", self.gas, GAS_MODELS)
        lo, hi = RESIDUAL_FRACTION_RANGE
        if isinstance(self.residual_fraction, bool) or not (
                _finite(self.residual_fraction) and lo <= float(self.residual_fraction) < hi):
            raise OptionError("residual_fraction", self.residual_fraction, f"a fraction [-] in [{lo:g}, {hi:g})")
        _set(self, "residual_fraction", float(self.residual_fraction))
        if self.keep_traces not in (None, True, False):
            raise OptionError("keep_traces", self.keep_traces, "True, False or None")
        if self.extra is not None and not isinstance(self.extra, EXTRA_TYPES):
            raise OptionError("extra", self.extra, "MleOptions, HgoOptions, KalmanOptions, IdealGasOptions or None")
        if not isinstance(self.settings, NumericalSettings):
            raise OptionError("settings", self.settings, "a NumericalSettings")


_COMMON = tuple(f.name for f in dataclasses.fields(EstimateOptions) if f.name != "extra")
_DEFAULTS = EstimateOptions()

def valid_fields(method: str) -> list[str]:
    """Keyword fields accepted for ``method``: the common ones and the method's extra."""
    from .registry import method_record  # the registry imports the option types from here

    return list(_COMMON) + [f.name for f in dataclasses.fields(method_record(method).extra)]


def resolve_options(method: str, options: EstimateOptions | None = None, fields: dict | None = None) -> EstimateOptions:
    """The validated options of one method, from an options object and/or keyword fields.

    Parameters
    ----------
    method : str, one of :data:`~.registry.METHOD_RECORDS`, whose record says what it refuses
    options : EstimateOptions or None, the base (default: all defaults)
    fields : dict or None, keyword fields overriding ``options`` (common names or the
        method's extra names)

    Returns
    -------
    EstimateOptions, with ``extra`` of the method's type

    Raises
    ------
    ValueError
        An unknown method or field name (the message lists the valid ones, or names the
        option that replaced a removed name), an option the method ignores set to a non-default value,
        or no temperature prior for a method that needs one.
    OptionError
        A value outside its accepted range.
    """
    from .registry import method_names, method_record  # the registry imports the option types from here

    record = method_record(method)
    kind = record.extra
    if options is None:
        options = EstimateOptions()
    elif not isinstance(options, EstimateOptions):
        raise TypeError(f"options must be an EstimateOptions, got {type(options).__name__}")
    extra = options.extra if options.extra is not None else kind()
    if not isinstance(extra, kind):
        raise ValueError(f"options.extra is a {type(extra).__name__} but method {method!r} takes {kind.__name__}")
    fields = dict(fields or {})
    extra_names = {f.name for f in dataclasses.fields(kind)}
    unknown = sorted(k for k in fields if k not in _COMMON and k not in extra_names)
    if unknown:
        valid = valid_fields(method)
        renamed = [f"{k} is now {RENAMED[k]}" for k in unknown if RENAMED.get(k) in valid]
        raise ValueError(f"unknown option(s) {unknown} for method {method!r}"
                         + (f" ({'; '.join(renamed)})" if renamed else "") + f"; valid: {valid}")
    common = {k: v for k, v in fields.items() if k in _COMMON}
    own = {k: v for k, v in fields.items() if k in extra_names}
    out = dataclasses.replace(options, **common, extra=dataclasses.replace(extra, **own))
    for name, why in record.refuses.items():
        value = getattr(out, name)
        if value != getattr(_DEFAULTS, name) and not (name == "keep_traces" and value is False):
            raise ValueError(f"method {method!r} does not use {name} = {value!r}: {why}")
    w = out.window
    if record.window_reason and (w not in record.windows if isinstance(w, str) else not record.custom_window):
        raise ValueError(f"method {method!r} does not use window = {w!r}: {record.window_reason}")
    if not record.per_cycle_prior and isinstance(out.prior_temperature, tuple):
        raise OptionError("prior_temperature", out.prior_temperature,
                          f"one temperature [K] (per-cycle values are accepted by "
                          f"{', '.join(method_names(per_cycle_prior=True))} only) for {method!r}")
    if not record.variable_gas and out.gas == "variable":
        raise ValueError(f"method {method!r} does not use gas = 'variable': the reduced model has constant r, cv")
    if out.prior_temperature_std is None and record.needs_prior:
        raise ValueError(f"method {method!r} needs a temperature prior: prior_temperature_std = None means no prior, "
                         f"which {record.needs_prior}; give a std [K] > 0")
    return out


def check_speed(speed_rpm) -> float:
    """Engine speed [rpm] as float; OptionError outside :data:`SPEED_RANGE`."""
    lo, hi = SPEED_RANGE
    if isinstance(speed_rpm, bool) or not (_finite(speed_rpm) and lo <= float(speed_rpm) <= hi):
        raise OptionError("speed_rpm", speed_rpm, f"an engine speed [rpm] within {lo:g}..{hi:g} rpm")
    return float(speed_rpm)
