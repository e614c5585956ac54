"""Numerical settings of the estimators (steps, thresholds, tolerances), as data.

One frozen :class:`NumericalSettings` holds every tunable threshold and step of the fit
pipeline: :mod:`.noise`, :mod:`.uncertainty`, :mod:`.posterior`, :mod:`.pipeline`, :mod:`.mle`,
:mod:`.ekf`, :mod:`.ideal_gas`, the dispatcher's level rule and the observer's (:mod:`.hgo`).
Functions take it as ``settings=DEFAULT_SETTINGS`` and the estimators read it from
:attr:`.options.EstimateOptions.settings`, so a study or a benchmark changes a setting by
passing another instance (``estimate(..., settings=dataclasses.replace(DEFAULT_SETTINGS,
budget_sample_step=0.0))``), never by patching a module. Physical bands (the IVC temperature band, the IVC-to-intake pressure band)
stay constants of :mod:`.uncertainty`: they are not choices of the numerics.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass

__all__ = ["NumericalSettings", "DEFAULT_SETTINGS"]

#: accepted range (closed) of each field, [field unit]
_RANGES = {
    "sensor_noise_floor": (0.0, 1e5),
    "filtered_lag1": (-2.0 / 3.0, 1.0),
    "filtered_tau": (1.0, math.inf),
    "misfit_chi2": (1.0, math.inf),
    "misfit_tau_ratio": (1.0, math.inf),
    "misfit_tau_margin": (0.0, math.inf),
    "prior_sigmas": (1.0, math.inf),
    "intake_level_tolerance": (0.0, 1.0),
    "hausman_limit": (0.0, math.inf),
    "joint_step_limit": (0.0, math.inf),
    "joint_misfit_limit": (1.0, math.inf),
    "window_spread_share": (0.1, 1.0),
    "model_error_note": (1.0, math.inf),
    "min_information_share": (0.0, 1.0),
    "budget_step_tolerance": (0.0, 1e-2),
    "budget_sample_step": (0.0, math.radians(2.0)),
    "integration_step": (math.radians(0.01), math.radians(5.0)),
    "budget_integration_step": (math.radians(0.01), math.radians(90.0)),
    "motored_integration_step": (math.radians(0.01), math.radians(10.0)),
    "motored_step_tolerance": (0.0, 1e-3),
    "filter_step": (0.0, math.radians(20.0)),
    "filter_rescue_inflation": (1.0, 1e3),
    "filter_rescue_tries": (0, 6),
    "reweight_ratio": (1.0, math.inf),
    "heat_scale_pinned_std": (0.0, math.inf),
    "level_sigmas": (0.0, math.inf),
    "level_window": (math.radians(10.0), math.radians(180.0)),
    "level_exponent_std": (0.0, 0.5),
    "target_scatter": (0.0, 1.0),
    "burn_in_time_constants": (0.0, math.inf),
    "max_burn_in_share": (0.0, 1.0),
    "noise_replicates": (2, 10000),
    "misfit_drift": (0.0, math.inf),
    "misfit_drift_sigmas": (0.0, math.inf),
    "lambda_steps_per_octave": (1, 1000),
    "default_lambda_per_rad": (0.0, 1e4),
    "max_step_lambda": (0.0, 2.0),
    "diverged_temperature": (1e3, math.inf),
}
#: the fields that are counts (kept int)
_COUNTS = ("noise_replicates", "lambda_steps_per_octave", "filter_rescue_tries")


@dataclass(frozen=True)
class NumericalSettings:
    """Numerical tunables of the estimators: noise, error budget, joint posterior, fits, filters and observer.

    Attributes
    ----------
    sensor_noise_floor : float [Pa], 0 to 1e5, default 500 (0.005 bar)
        Lowest white-noise level a fit weights the data with (:func:`.noise.noise_floor`): a
        piezoelectric sensor with its charge amplifier and ADC resolves a few mbar in a running
        engine (thermal drift, vibration, cable and amplifier noise), and a mean of 100 cycles
        at 0.05 bar has 0.005 bar of noise left.
    filtered_lag1 : float [-], -2/3 to 1, default -0.55
        Lag-1 autocorrelation of the second differences above which the data are flagged as
        filtered (:func:`.noise.assess_noise`; white noise: -2/3, standard deviation about
        1/sqrt(N); a 5-point moving average gives about -0.45).
    filtered_tau : float [samples], >= 1, default 1.6
        High-pass correlation time above which the data are flagged as filtered (white: about
        1; a 5-point moving average: about 2.5).
    misfit_chi2 : float [-], >= 1, default 4
        Chi-square per degree of freedom beyond which the fit does not describe the data
        (:func:`.uncertainty.misfit`, status ``model_misfit``).
    misfit_tau_ratio : float [-], >= 1, default 3
        A residual correlation time beyond this multiple of the noise's (plus
        ``misfit_tau_margin``) is structure the model misses.
    misfit_tau_margin : float [samples], >= 0, default 6
        The margin of ``misfit_tau_ratio``: short windows give noisy correlation times.
    prior_sigmas : float [-], >= 1, default 4
        Distance of a fitted IVC temperature from its prior, in prior sigmas, beyond which it
        is implausible (:func:`.uncertainty.temperature_plausible`).
    intake_level_tolerance : float [-], 0 to 1, default 0.10
        IVC pressure over the engine file's intake pressure accepted without doubt
        (:func:`.uncertainty.intake_level_excess`): with the intake valve open until IVC the
        charge is near the manifold pressure; tuned intake runners (ram effect) add up to
        about 10 %.
    hausman_limit : float [-], >= 0, default 3
        Largest step of the joint posterior from the fixed-description fit, in its expected
        spread (:mod:`.posterior`): beyond it the joint model does not describe the residuals
        and the fixed-description fit stands.
    joint_step_limit : float [sigmas], >= 0, default 3
        Largest change of a declared description quantity the joint posterior may make: a
        three-sigma move says the residuals come from something else.
    joint_misfit_limit : float [-], >= 1, default 1.5
        Data weight over the white noise level beyond which the joint posterior's step is not
        taken and the fixed-description fit stands with its consider error: residuals that
        large are model-form error, which the declared quantities (a compression ratio, a TDC
        phase) absorb as a spurious, systematic step (Brynjarsdottir and O'Hagan 2014).
    window_spread_share : float [-], 0.1 to 1, default 2/3
        Share of the window (from its start) of the sub-window whose estimate measures the
        model error (:func:`.posterior.window_spread`): the last third, nearest TDC, is where a
        heat-transfer law or blow-by acts differently than near IVC.
    model_error_note : float [-], >= 1, default 1.5
        Data weight over the white noise level beyond which the message says the model error
        was counted (white residuals give about 1.0-1.2).
    min_information_share : float [-], 0 to 1, default 0.2
        Data information share below which an estimate is called prior-dominated (message).
    budget_step_tolerance : float [-], 0 to 0.01, default 1e-4
        Largest integration error of the budget's coarser models, relative to the peak
        pressure (their pressure at the fit against the fit's model's), for their terms to be
        used, else half the step is tried (down to the fit's). Measured on the built-in SI
        engine's compression window at 8 deg (a ratio of about 1.2e-5): the terms within 7e-5
        of those at 5 deg, and within 1e-4 of the every-sample reference (tests); at 12 deg the
        ratio is 5.2e-5 (4.7e-5 on the independent plant's Annand condition) and the standard
        errors within 3.1e-4 of 8 deg's: 1e-4 keeps 12 deg with a margin of 2.
    budget_sample_step : float [rad], 0 to 2 deg, default 1 deg
        Largest step between the samples the budget's coarser-step models are evaluated on
        (:func:`.uncertainty.description_models`; 0: every sample): its sums are smooth in the
        angle (model differences and Jacobians, no noise), taken on the 1-deg subset of 0.1 deg
        data with cubic quadrature weights. On 0.1 deg data of the 29 mismatch-bench conditions
        (the start-at-IVC one at its 1 deg; mle and ekf, 6 cycles each, 348 cycles,
        ``benchmarks/budget_subset.py``, rerun with this object) no status changed, the standard
        errors are within 1.8e-2 relative and the masses within 2.9e-2 SE of the every-sample
        budget (1 cycle each: most within 3e-5 and 1e-2 SE, the largest on "map 1500 rpm 3
        bar"), at 0.86-0.88x its CPU time per cycle (1.11 against 1.27 ms). Beyond 2 deg the
        quadrature was not measured.
    integration_step : float [rad], 0.01 to 5 deg, default 1 deg
        Largest RK4 step of the MLE's fitted model (dense output between the nodes: every
        sample is fitted; the model differs from the every-sample integration by < 1 Pa, tests).
    budget_integration_step : float [rad], 0.01 to 90 deg, default 12 deg
        RK4 step of the error budget's perturbed models over a window without combustion: their
        terms are differences of nearby smooth compressions, equal to those of the every-sample
        reference within 1e-4 (tests); checked at every fit (``budget_step_tolerance``, else half
        the step, down to the fit's). 12 deg against 8: the standard errors within 3.1e-4 over
        the mismatch bench (mle and ekf, 6 cycles of each of its 29 conditions, no status
        changed), 0.04 ms less per cycle at 0.1 deg.
    motored_integration_step : float [rad], 0.01 to 10 deg, default 3 deg
        RK4 step of the fitted model over a window without combustion (the MLE's compression
        window and the Kalman filters' smoother): the motored compression is smooth, and at 3
        deg the model is within 0.25 Pa of the every-sample integration on the built-in SI
        engine and within 8 Pa (1.6e-6 of the peak) on the Yanmar diesel's window, at 0.6x the
        cost of a 1-deg model per evaluation on 0.1 deg data. Checked once per set-up
        (:func:`.mle.fitted_model`): beyond ``motored_step_tolerance`` the step is halved.
    motored_step_tolerance : float [-], 0 to 1e-3, default 2e-6
        Largest difference of the motored-step model from a 0.5-deg-step one at the engine
        file's nominal state, relative to the peak pressure (1e-4 of 0.05 bar noise at 25 bar).
    filter_step : float [rad], 0 to 20 deg, default 8 deg
        Largest sample step of the Kalman filters when the smoother follows them (``smooth``):
        on finer data the filter runs on every n-th sample (it only starts the smoother, which
        fits every sample). 8 deg moved the smoothed masses by < 1.4e-5 SE and the standard
        errors by < 3.5e-6 against 4 deg over the whole mismatch bench (2320 cycles, no status
        changed; 4 against 2 deg: < 1.4e-5 SE and < 8e-5) and cut the UKF's time per cycle at
        0.1 deg by about 0.6 ms; the filter's ``settled_angle`` is on that grid.
    filter_rescue_inflation : float [-], 1 to 1000, default 10
        Factor by which ekf and ukf raise the measurement noise when the filter diverges at the
        data's own (with the smoother only: the filter just starts it). A mean cycle's noise is
        averaged away while its model error is not: on the plant classes' mean cycles (SI at 1
        and 0.25 deg, CI boost, HCCI) 148 of 152 filters diverged at 1x and every one ran at
        10x; the virtual engine's six noise-free traces (``bench_simulate_estimate.py``) are
        all served too.
    filter_rescue_tries : int [-], 0 to 6, default 2
        How many times (10x, then 100x); 0 leaves a diverged filter to the prior-only floor.
    reweight_ratio : float [-], >= 1, default 1.5
        Refit with the residuals' low-frequency noise level (:func:`.uncertainty.effective_sigma`)
        when it exceeds the per-sample level by this factor (:func:`.pipeline.reweighted_sigma`;
        white residuals: about 1.0-1.2).
    heat_scale_pinned_std : float [-], >= 0, default 1
        A heat-transfer scale on its bound with a standard error below this is demanded by the
        data (:func:`.pipeline.heat_scale_pinned`, status ``model_misfit``).
    level_sigmas : float [-], >= 0, default 2.5
        Sigmas (of the polytropic shape's level estimate and of the declared pegging alike)
        beyond which a level offset is counted in the standard error (the dispatcher's level
        rule): 2.5 left the pegged plant classes' ideal-gas-ivc standard errors unchanged and
        the unpegged class (-0.2 bar) without a confident wrong number
        (``benchmarks/bench_plant_classes.py``).
    level_window : float [rad], 10 to 180 deg, default 60 deg
        The compression span after IVC on which that level is checked
        (:func:`.ideal_gas.level_offset`): nearly polytropic, and long enough for the offset's
        lever.
    level_exponent_std : float [-], 0 to 0.5, default 0.04
        Uncertainty of the polytropic exponent over that span (the file's gamma less the wall
        heat's share), counted in the level offset's standard error.
    target_scatter : float [-], 0 to 1, default 0.1
        The observer's (hgo) per-sample relative scatter of z2 (hence of the mass) its gain is
        chosen for (:func:`.hgo.robust.noise_lambda`).
    burn_in_time_constants : float [-], >= 0, default 5
        The observer's burn-in in time constants 1/(zeta lambda) before its average starts.
    max_burn_in_share : float [-], 0 to 1, default 0.5
        Largest share of the window the observer's burn-in may take (sets its smallest gain).
    noise_replicates : int [-], 2 to 10000, default 32
        Noise replicates of the observer's standard error (:mod:`.hgo.robust`).
    misfit_drift : float [-], >= 0, default 0.1
        Relative drift of the observer's mass over its span beyond which (and beyond
        ``misfit_drift_sigmas``) a cycle is ``model_misfit``.
    misfit_drift_sigmas : float [-], >= 0, default 3
        The drift's noise sigmas of that rule.
    lambda_steps_per_octave : int [-], 1 to 1000, default 8
        The observer's gain is quantised to this many steps per octave, so that equal noise
        gives an equal gain.
    default_lambda_per_rad : float [1/rad], 0 to 1e4, default 60
        The observer's default gain over the angular speed (:func:`.hgo.default_lambda`).
    max_step_lambda : float [-], 0 to 2, default 0.5
        Largest step times gain of the observer's fixed-step integrators (:func:`.hgo.check_step`).
    diverged_temperature : float [K], >= 1000, default 1e5
        An observer temperature beyond this in magnitude stops the cycle (diverged; :mod:`.hgo.kernel`).

    Raises
    ------
    ValueError
        On construction, for a field that is not a number within its accepted range (the
        message names the field, its value and the range).
    """

    sensor_noise_floor: float = 500.0
    filtered_lag1: float = -0.55
    filtered_tau: float = 1.6
    misfit_chi2: float = 4.0
    misfit_tau_ratio: float = 3.0
    misfit_tau_margin: float = 6.0
    prior_sigmas: float = 4.0
    intake_level_tolerance: float = 0.10
    hausman_limit: float = 3.0
    joint_step_limit: float = 3.0
    joint_misfit_limit: float = 1.5
    window_spread_share: float = 2.0 / 3.0
    model_error_note: float = 1.5
    min_information_share: float = 0.2
    budget_step_tolerance: float = 1e-4
    budget_sample_step: float = math.radians(1.0)
    integration_step: float = math.radians(1.0)
    budget_integration_step: float = math.radians(12.0)
    motored_integration_step: float = math.radians(3.0)
    motored_step_tolerance: float = 2e-6
    filter_step: float = math.radians(8.0)
    filter_rescue_inflation: float = 10.0
    filter_rescue_tries: int = 2
    reweight_ratio: float = 1.5
    heat_scale_pinned_std: float = 1.0
    level_sigmas: float = 2.5
    level_window: float = math.radians(60.0)
    level_exponent_std: float = 0.04
    target_scatter: float = 0.1
    burn_in_time_constants: float = 5.0
    max_burn_in_share: float = 0.5
    noise_replicates: int = 32
    misfit_drift: float = 0.1
    misfit_drift_sigmas: float = 3.0
    lambda_steps_per_octave: int = 8
    default_lambda_per_rad: float = 60.0
    max_step_lambda: float = 0.5
    diverged_temperature: float = 1.0e5

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            lo, hi = _RANGES[f.name]
            kind = numbers.Integral if f.name in _COUNTS else numbers.Real
            if isinstance(value, bool) or not isinstance(value, kind) or not lo <= value <= hi:
                raise ValueError(f"settings.{f.name} = {value!r} is outside its accepted range {lo:g} to {hi:g}"
                                 + (" (a whole number)" if f.name in _COUNTS else ""))
            object.__setattr__(self, f.name, int(value) if f.name in _COUNTS else float(value))


DEFAULT_SETTINGS = NumericalSettings()
