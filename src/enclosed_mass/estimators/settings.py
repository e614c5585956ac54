"""Numerical settings of the noise assessment, the error budget and the joint posterior, as data.

One frozen :class:`NumericalSettings` holds every tunable threshold and step of
:mod:`.noise`, :mod:`.uncertainty` and :mod:`.posterior`; their functions take it as
``settings=DEFAULT_SETTINGS``, so a study or a benchmark changes a setting by passing another
instance (``dataclasses.replace(DEFAULT_SETTINGS, budget_sample_step=0.0)``), never by
patching a module. Physical bands (the IVC temperature band, the IVC-to-intake pressure band)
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
    "window_spread_share": (0.1, 1.0),
    "model_error_note": (1.0, math.inf),
    "min_information_share": (0.0, 1.0),
    "budget_step_tolerance": (0.0, 1e-2),
    "budget_sample_step": (0.0, math.radians(2.0)),
}


@dataclass(frozen=True)
class NumericalSettings:
    """Tunable thresholds and steps of the noise assessment, the error budget and the joint posterior.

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
        (mle and ekf, 348 cycles, ``benchmarks/budget_subset.py``) the standard errors within
        1.2e-5 of the every-sample budget (1.3e-6 at 0.5 deg), no mass or status changed; the
        budget's step costs 242 us per cycle, 273 at 0.5 deg. Beyond 2 deg the quadrature was
        not measured.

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
    window_spread_share: float = 2.0 / 3.0
    model_error_note: float = 1.5
    min_information_share: float = 0.2
    budget_step_tolerance: float = 1e-4
    budget_sample_step: float = math.radians(1.0)

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            lo, hi = _RANGES[f.name]
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not lo <= value <= hi:
                raise ValueError(f"settings.{f.name} = {value!r} is outside its accepted range {lo:g} to {hi:g}")
            object.__setattr__(self, f.name, float(value))


DEFAULT_SETTINGS = NumericalSettings()
