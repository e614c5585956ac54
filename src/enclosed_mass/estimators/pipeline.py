"""The fit pipeline that mle, ekf and ukf share: the table of unknowns, the per-cycle sequence
(bad input, noise, prior-only reference, warm start), the reweighting rule, the pinned-heat-scale
rule and the per-cycle messages.

Each method keeps only what is its own: how it fits one cycle (the MLE's least squares, the
Kalman filters' passes and smoother) and the checks only it makes.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from ..models.closed_model import ClosedModel, ModelParameters
from .base import CycleEstimate
from .ideal_gas import level_doubt, prior_only_cycles, with_level_doubt
from .ivc_pressure import load_pressure
from .noise import noise_floor, noise_std
from .settings import DEFAULT_SETTINGS, NumericalSettings
from .uncertainty import effective_sigma

__all__ = ["Unknown", "UNKNOWNS", "box", "scaled_start", "on_bound",
           "reweighted_sigma", "bad_samples", "cycle_sigmas", "prior_only_reference", "apply_level_doubt",
           "run_cycles", "failed",
           "bad_input_message", "bound_message", "heat_scale_pinned", "heat_scale_message", "warm_start"]


@dataclass(frozen=True)
class Unknown:
    """One fitted unknown: its box bounds and its typical size (the smallest scale of the
    solver's unit step), in its SI unit."""

    lower: float
    upper: float
    typical: float


#: every unknown a fit may have: box bounds that keep the model physical (a fit ending on one
#: is flagged) and typical sizes [SI]
UNKNOWNS = {
    "mass": Unknown(1e-7, 1.0, 1e-4),
    "temperature_ivc": Unknown(200.0, 800.0, 300.0),
    "offset": Unknown(-3e5, 3e5, 1e4),
    "heat_transfer_scale": Unknown(0.05, 10.0, 1.0),
    "cv_scale": Unknown(0.5, 2.0, 1.0),
    "heat_release": Unknown(0.0, 1e5, 100.0),
    "ignition": Unknown(-math.pi, math.pi / 2, 0.1),
    "duration": Unknown(math.radians(5.0), math.radians(150.0), 0.5),
    "wiebe_m": Unknown(0.0, 6.0, 1.0),
}


@functools.lru_cache(maxsize=32)
def box(names: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(typical sizes, lower bounds, upper bounds) [SI] of the unknowns ``names``."""
    rows = [UNKNOWNS[n] for n in names]
    return (np.array([u.typical for u in rows]), np.array([u.lower for u in rows]),
            np.array([u.upper for u in rows]))


def scaled_start(x0: np.ndarray, names: tuple):
    """The solver's scaled problem at the start ``x0`` [SI]: (scale, lower, upper, u0).

    Each unknown is divided by the larger of its start's size and its typical size; the
    start is moved 1e-9 inside the scaled box.
    """
    typical, lower, upper = box(names)
    scale = np.maximum(np.abs(x0), typical)
    lo = lower / scale
    hi = upper / scale
    u0 = np.minimum(np.maximum(x0 / scale, lo + 1e-9), hi - 1e-9)  # np.clip, without its 5 us
    return scale, lo, hi, u0


def on_bound(name: str, value: float) -> bool:
    """Whether a fitted value [SI] ended on (or beyond) its box bound (mass and temperature:
    relative tolerance 1e-6; the others: 1e-6 of the bound span)."""
    u = UNKNOWNS[name]
    if name in ("mass", "temperature_ivc"):
        return not (u.lower * (1 + 1e-6) < value < u.upper * (1 - 1e-6))
    tol = 1e-6 * (u.upper - u.lower)
    return not (u.lower + tol < value < u.upper - tol)


def reweighted_sigma(residual: np.ndarray, n_unknowns: int, sigma: float,
                     settings: NumericalSettings = DEFAULT_SETTINGS) -> float | None:
    """The noise weight [Pa] of a refit, or None when the first fit's weight stands.

    Filtered, interpolated or averaged data (or structured residuals) have a low-frequency
    residual level (:func:`uncertainty.effective_sigma`) above the per-sample noise; weighting
    the data by it when it exceeds ``sigma`` [Pa] by ``settings.reweight_ratio`` keeps the
    prior's share of the information.
    """
    s_eff = effective_sigma(residual, n_unknowns)
    return s_eff if s_eff > settings.reweight_ratio * sigma else None


def warm_start(model: ClosedModel, pressure, previous: ModelParameters, names, cold: ModelParameters):
    """Start of a cycle's fit from the previous cycle's optimum (same engine and window).

    The fitted unknowns other than the mass come from ``previous``; the mass from this
    cycle's first samples at the previous temperature and offset (ideal gas), so a cycle-to-
    cycle change of the charge costs nothing. The optimum does not depend on the start
    (beyond the solver's tolerance): the cost has one minimum near the data.

    Parameters
    ----------
    model : ClosedModel
    pressure : array [Pa], this cycle's data on ``model.theta``
    previous : ModelParameters, the previous cycle's fit
    names : sequence of str, the unknowns
    cold : ModelParameters, the cold start (its fixed, not fitted, values are kept)

    Returns
    -------
    ModelParameters
    """
    values = previous.vector(names)
    offset = previous.offset if "offset" in names else cold.offset
    temperature = previous.temperature_ivc if "temperature_ivc" in names else cold.temperature_ivc
    m = model.mass_from_state(float(pressure[:5].sum()) / 5 - offset, temperature)  # = np.mean of the 5
    if not (math.isfinite(m) and UNKNOWNS["mass"].lower < m < UNKNOWNS["mass"].upper):
        return cold
    values[list(names).index("mass")] = m
    return cold.with_vector(names, values)


def bad_samples(segments: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(non-finite or non-positive samples (cycles, n), cycles with any) of the window's data [Pa]."""
    bad = ~np.isfinite(segments) | (segments <= 0)
    return bad, bad.any(axis=1)


def cycle_sigmas(noise_windows: np.ndarray, bad_cycles: np.ndarray, sigma: float | None, floor,
                 assessed=None) -> np.ndarray:
    """Each cycle's measurement noise [Pa]: ``sigma`` if given, else the larger of the second-
    difference estimate (:func:`noise.noise_std`), the noise floor and, if given, the high-pass
    estimate of ``assessed[c]`` (:func:`uncertainty.assess_noise`); NaN for a bad cycle.

    Parameters
    ----------
    noise_windows : array (cycles, n) [Pa], the samples the noise is taken from
    bad_cycles : array (cycles,) of bool
    sigma : float [Pa] or None
    floor : float [Pa], the sensor chain's floor in effect (:attr:`.options.EstimateOptions.sensor_floor`)
    assessed : sequence of noise assessments (or None per bad cycle), optional
    """
    out = np.empty(noise_windows.shape[0])
    for c, y in enumerate(noise_windows):
        if bad_cycles[c]:
            out[c] = math.nan
        elif sigma is not None:
            out[c] = float(sigma)
        else:
            ns, nf = noise_std(y), noise_floor(y, floor)
            out[c] = max(ns, assessed[c].sigma, nf) if assessed is not None else max(ns, nf)
    return out


def prior_only_reference(theta, pressure_2d, spec, *, prior_temperature, prior_temperature_std, residual_fraction,
                         gas, noise, prior_mass=None, settings: NumericalSettings = DEFAULT_SETTINGS):
    """Each cycle's prior-only estimate (:func:`ideal_gas.prior_only_cycles` at the cycle's fit
    noise ``noise`` [Pa]), with its :func:`ideal_gas.level_doubt` in its error: the reference of
    the data information share; None with a mass prior or without a temperature prior (the fit
    then stands on its own)."""
    if prior_mass is not None or not prior_temperature_std:
        return None
    ref = prior_only_cycles(theta, pressure_2d, spec, prior_temperature=prior_temperature,
                            prior_temperature_std=prior_temperature_std, residual_fraction=residual_fraction,
                            gas=gas, noise=noise, settings=settings)
    if ref is None:
        return None
    # the level doubt the prior-only estimate carries is part of its error before the fit is
    # measured against it (unpegged data: 15 % where the fit's level error is 5 %)
    ok = [i for i, c in enumerate(ref) if c.ok]
    if not ok:
        return ref
    p = np.atleast_2d(np.asarray(pressure_2d, dtype=float))[ok]
    ref = list(ref)
    apply_level_doubt(ref, ok, theta, p, load_pressure(theta, p, spec.valves.intake.closes), spec,
                      residual_fraction=residual_fraction, gas=gas, settings=settings)
    return tuple(ref)


def apply_level_doubt(cycles: list, todo, theta, pressure, level, spec, *, residual_fraction, gas,
                      settings: NumericalSettings = DEFAULT_SETTINGS) -> bool:
    """The :func:`ideal_gas.level_doubt` of the cycles ``todo`` counted in their error
    (:func:`ideal_gas.with_level_doubt`), in place in ``cycles``; whether any changed.

    ``pressure`` (len(todo), n) [Pa] and ``level`` (len(todo),) [Pa], their pressure at IVC,
    are those cycles' rows.
    """
    term, offset, offset_std = level_doubt(theta, pressure, spec, [cycles[i].mass for i in todo], level,
                                           residual_fraction=residual_fraction, gas=gas, settings=settings)
    changed = False
    for j, i in enumerate(todo):
        if term[j] > 0:
            cycles[i] = with_level_doubt(cycles[i], float(term[j]), float(offset[j]), float(offset_std[j]))
            changed = True
    return changed


def run_cycles(segments, bad, theta, window, method, estimate_cycle) -> list:
    """The per-cycle sequence: a bad cycle is refused with its message, the others go through
    ``estimate_cycle(c, segment, warm)`` -> (CycleEstimate, fit or None), ``warm`` being the
    last ok cycle's fit (the next cycle's start).

    Parameters
    ----------
    segments : array (cycles, n) [Pa]; bad : array (cycles, n) of bool, :func:`bad_samples`
    theta : array (n,) [rad], the segments' angles; window : (start, end) [rad]; method : str
    estimate_cycle : callable
    """
    cycles = []
    warm = None
    for c, seg in enumerate(segments):
        if bad[c].any():
            cycles.append(failed("bad_input", window, method, bad_input_message(theta, bad[c])))
            continue
        est, fit = estimate_cycle(c, seg, warm)
        cycles.append(est)
        if est.ok and fit is not None:
            warm = fit
    return cycles


def failed(status: str, window, method: str, message: str, diagnostics=None) -> CycleEstimate:
    """A cycle without a number: ``status`` (``bad_input``, ``diverged``, ``model_misfit``) and why."""
    nan = math.nan
    return CycleEstimate(nan, nan, status, nan, nan, window, method, {} if diagnostics is None else diagnostics,
                         message)


def bad_input_message(theta, bad_row) -> str:
    """Where a cycle's first non-finite or non-positive sample is (``theta`` [rad])."""
    return f"non-finite or non-positive pressure at {math.degrees(theta[int(np.argmax(bad_row))]):.4g} deg"


def bound_message(names) -> str:
    """The fit ended on the box bound of ``names`` (mass, IVC temperature)."""
    return "optimizer ended on the " + " and ".join(
        f"{n.replace('_ivc', '')} bound ({UNKNOWNS[n].lower:g}..{UNKNOWNS[n].upper:g})" for n in names)


def heat_scale_pinned(h: float, h_std: float, *, upper_only: bool,
                      settings: NumericalSettings = DEFAULT_SETTINGS) -> bool:
    """Whether a fitted heat-transfer scale ``h`` [-] sits on its bound while the data pin it
    (std ``h_std`` < ``settings.heat_scale_pinned_std``): the compression does not follow the engine
    file, and the mass takes up what the scale cannot (``model_misfit``).

    ``upper_only`` (the MLE): the upper bound only, on it within 1e-6 of the span; a near-
    adiabatic compression keeps its number (on plants drawn from the declared description,
    tests/test_uncertainty.py, those cycles, 79 of 200, were covered like the others, 92 %,
    RMS z 1.10). Otherwise (the Kalman smoother) either bound, within 1e-3 of it: a compression
    ratio 4 too high was read as 30x the wall heat, -13 %, "ok".
    """
    if not h_std < settings.heat_scale_pinned_std:
        return False
    u = UNKNOWNS["heat_transfer_scale"]
    if upper_only:
        return on_bound("heat_transfer_scale", h) and h >= 0.5 * (u.lower + u.upper)
    return not u.lower * 1.001 < h < u.upper * 0.999


def heat_scale_message(h: float, h_std: float) -> str:
    """Why a pinned heat-transfer scale on its bound gives ``model_misfit``."""
    u = UNKNOWNS["heat_transfer_scale"]
    return (f"the fit needs {h:.3g} x the engine file's wall heat (its bound {u.lower:g}..{u.upper:g}, "
            f"std {h_std:.2g}): the compression does not follow the file (compression ratio, cv level, TDC phase "
            "or heat-transfer law?), and the mass would absorb the rest")
