r"""The classical estimate: ideal gas law at IVC with an assumed IVC temperature.

.. math::

    m = \frac{\bar p_{IVC}\, V_{IVC}}{r\, T_{IVC}}, \qquad
    T_{IVC} = (1 - x_r)(T_{im} + \Delta T_{heat}) + x_r T_{res}

:math:`\bar p_{IVC}` is the mean measured pressure over a short span after IVC (less
noise than one sample), minus a known pegging offset; :math:`T_{im}` the intake manifold
temperature, :math:`\Delta T_{heat}` the heat-up of the fresh charge in the port and
cylinder, :math:`x_r, T_{res}` the residual gas fraction and temperature (a mass-weighted
mix, the usual first-order residual correction). The standard error combines the
assumed uncertainty of :math:`T_{IVC}` (default 15 K), the noise of
:math:`\bar p_{IVC}` and the uncertainty of the absolute pressure level (pegging,
default 0.05 bar):

.. math:: \frac{\sigma_m}{m} = \sqrt{\left(\frac{\sigma_T}{T_{IVC}}\right)^2
          + \left(\frac{\sigma_{\bar p}}{\bar p_{IVC}}\right)^2
          + \left(\frac{\sigma_{\Delta p}}{\bar p_{IVC}}\right)^2 + \epsilon_{level}^2 }

with :math:`\epsilon_{level}` the share of :math:`\bar p_{IVC}` above the engine file's intake
pressure (plus a 10 % ram tolerance), a possible pegging error or a hotter charge than assumed
(:func:`uncertainty.intake_level_excess`; 0 for a charge at or below the intake pressure).

It is what most users have today; the temperature assumption sets its accuracy.
"""

from __future__ import annotations

import math

import numpy as np

from ..physics import geometry as geo
from ..physics import polytropic
from ..models.description import EngineSpec
from ..physics.thermo import gamma as thermo_gamma
from ..physics.thermo import gas_pair, mixture_gas_constant
from .base import (CycleEstimate, Diagnostics, EstimateResult, IdealGasDiagnostics, as_cycles,
                   uniform_step, window_indices)
from .noise import noise_std
from .options import EstimateOptions, resolve_options
from .settings import DEFAULT_SETTINGS, NumericalSettings
from .uncertainty import LEVEL_DOUBT_NOTE, intake_excess_text, intake_level_excess

__all__ = ["ideal_gas_temperature", "engine_prior_temperature", "ideal_gas_estimate", "ideal_gas_cycles",
           "prior_only_cycles", "level_offset", "level_doubt", "with_level_doubt"]


def ideal_gas_temperature(intake_temperature: float, *, heat_up: float = 10.0, residual_fraction: float = 0.05,
                          residual_temperature: float = 900.0) -> float:
    """Assumed charge temperature at IVC [K] from the intake temperature [K].

    Parameters
    ----------
    intake_temperature : float [K]
    heat_up : float [K], heating of the fresh charge before IVC
    residual_fraction : float [-]
    residual_temperature : float [K]
    """
    return (1.0 - residual_fraction) * (intake_temperature + heat_up) + residual_fraction * residual_temperature


def engine_prior_temperature(spec: EngineSpec, residual_fraction: float = 0.05, heat_up: float = 10.0, *,
                             operating_point: tuple | None = None) -> float:
    """The default IVC-temperature assumption [K] of an engine file.

    Without a ``[calibration]`` table: intake temperature, heat-up and residual correction
    with the exhaust temperature (:func:`ideal_gas_temperature`). With one
    (``spec.calibration``, written by ``calibrate-reference``): its map model
    :meth:`~enclosed_mass.models.description.CalibrationTable.temperature_ivc` at ``operating_point``
    = (speed [rpm], pressure at IVC [Pa]), or at the map centre when it is None; then
    ``residual_fraction`` and ``heat_up`` are not used (the calibrated offset holds both).
    """
    cal = getattr(spec, "calibration", None)
    if cal is not None:
        speed, p_ivc = operating_point if operating_point is not None else (cal.speed_center, cal.load_center)
        return cal.temperature_ivc(spec.boundary.intake_temperature, float(speed), float(p_ivc))
    return ideal_gas_temperature(spec.boundary.intake_temperature, heat_up=heat_up,
                                 residual_fraction=residual_fraction,
                                 residual_temperature=spec.boundary.exhaust_temperature)


def ideal_gas_estimate(theta, pressure_2d, spec: EngineSpec, speed_rpm: float,
                       options: EstimateOptions | None = None, **fields) -> EstimateResult:
    """Per-cycle trapped mass from the ideal gas law at IVC.

    Parameters
    ----------
    theta : array (n,) [rad], uniform, firing TDC at 0
    pressure_2d : array (cycles, n) [Pa]
    spec : EngineSpec
    speed_rpm : float [rpm] (unused by the law; kept for the common interface)
    options : EstimateOptions or None
        Common options: ``prior_temperature`` [K] (the assumed IVC temperature; default
        :func:`ideal_gas_temperature` of the engine file's intake temperature),
        ``prior_temperature_std`` [K] (its assumed uncertainty, default 15; None is an
        error: no standard error without it), ``sigma`` [Pa] (default estimated from the
        data), ``gas`` (for r), ``residual_fraction`` [-]. The window is fixed (IVC to
        IVC + span): any window but the default is an error. :class:`IdealGasOptions` in
        ``extra``: ``heat_up`` [K], ``residual_temperature`` [K] (default the exhaust
        temperature), ``offset`` [Pa] known pegging offset subtracted, ``offset_std`` [Pa]
        uncertainty of the absolute level (default the engine file's ``[uncertainty]
        pegging_bar``), ``span`` [rad] averaging span after IVC.
    **fields : any field of those two, overriding ``options`` (see :func:`resolve_options`)

    Returns
    -------
    EstimateResult (method ``"ideal-gas-ivc"``); ``settled_angle`` is NaN (nothing settles).
    """
    return ideal_gas_cycles(theta, pressure_2d, spec, resolve_options("ideal-gas-ivc", options, fields))


def ideal_gas_cycles(theta, pressure_2d, spec: EngineSpec, options: EstimateOptions, noise=None) -> EstimateResult:
    """:func:`ideal_gas_estimate` with resolved options and, optionally, each cycle's noise.

    Parameters
    ----------
    theta, pressure_2d, spec : as for :func:`ideal_gas_estimate`
    options : EstimateOptions of ``"ideal-gas-ivc"`` (:func:`resolve_options`)
    noise : array (cycles,) [Pa], optional, each cycle's white-noise level (e.g. the one a
        model-based estimator estimated on its window, whose prior-only reference this is);
        default ``options.sigma``, else :func:`noise.noise_std` of each whole cycle

    Returns
    -------
    EstimateResult, as :func:`ideal_gas_estimate`
    """
    o = options
    x = o.extra
    offset_std = spec.uncertainty.pegging if x.offset_std is None else float(x.offset_std)
    rf = o.residual_fraction
    theta = np.asarray(theta, dtype=float)
    dth = uniform_step(theta)
    p = as_cycles(pressure_2d, theta.size)
    ivc = spec.valves.intake.closes
    i0, i1 = window_indices(theta, ivc, ivc + x.span, dth)
    g = spec.geometry
    if o.prior_temperature is not None:
        t_ivc = o.prior_temperature
    elif x.residual_temperature is None:
        t_ivc = engine_prior_temperature(spec, rf, x.heat_up)
    else:
        t_ivc = ideal_gas_temperature(spec.boundary.intake_temperature, heat_up=x.heat_up,
                                      residual_fraction=rf, residual_temperature=x.residual_temperature)
    t_std = o.prior_temperature_std
    gf, gb = gas_pair(spec.gas, spec.combustion.air_fuel_equivalence, o.gas)
    r = float(mixture_gas_constant(gf.r, gb.r, rf))
    th = theta[i0:i1 + 1]
    vol = geo.volume(th, g.bore, g.stroke, g.rod, g.compression_ratio)
    cycles = []
    nan = math.nan
    window = (float(theta[i0]), float(theta[i1]))
    segments = p[:, i0:i1 + 1] - x.offset
    bad_samples = ~np.isfinite(segments) | (segments <= 0)
    bad_cycles = bad_samples.any(axis=1)
    # p V is nearly constant over a few degrees after IVC: average it, not p
    pv_mean = (segments * vol).mean(axis=1)
    p_means = segments.mean(axis=1)
    vol_mean = float(np.mean(vol))
    for c in range(p.shape[0]):
        if bad_cycles[c]:
            msg = (f"non-finite or non-positive pressure at {math.degrees(th[int(np.argmax(bad_samples[c]))]):.4g} "
                   "deg (near IVC)")
            cycles.append(CycleEstimate(nan, nan, "bad_input", nan, nan, window, "ideal-gas-ivc", {}, msg))
            continue
        seg = segments[c]
        pv = float(pv_mean[c])
        m = pv / (r * t_ivc)
        s = (noise_std(p[c]) if o.sigma is None else o.sigma) if noise is None else float(noise[c])
        p_mean = float(p_means[c])
        level = intake_level_excess(p_mean, spec.boundary.intake_pressure, settings=o.settings)
        rel_noise = s / math.sqrt(seg.size) / p_mean  # the part independent between cycles
        rel = math.sqrt((t_std / t_ivc) ** 2 + rel_noise**2
                        + (offset_std / p_mean) ** 2 + level**2)
        msg = "" if not level else (
            f"IVC pressure {p_mean * 1e-5:.3g} bar is above the intake pressure "
            f"{spec.boundary.intake_pressure * 1e-5:.3g} bar "
            f"({intake_excess_text(p_mean, spec.boundary.intake_pressure, o.settings)}): a pegging error "
            f"or a hotter charge than assumed; counted in the error ({100 * level:.2g} %)")
        cycles.append(CycleEstimate(m, m * rel, "ok", t_ivc, nan, window, "ideal-gas-ivc",
                                    IdealGasDiagnostics(pressure_ivc=pv / vol_mean, sigma=s,
                                                        extras={"relative_intake_level": level,
                                                                "estimate_source": "prior-only",
                                                                **_budget(m, t_std / t_ivc, rel_noise,
                                                                          offset_std / p_mean, level)}), msg,
                                    cycle_standard_error=m * rel_noise))
    return EstimateResult(tuple(cycles), "ideal-gas-ivc",
                          {"temperature_ivc": t_ivc, "temperature_std": t_std, "r": r,
                           "residual_fraction": rf, "offset": x.offset, "offset_std": offset_std, "options": o})


def prior_only_cycles(theta, pressure_2d, spec: EngineSpec, *, prior_temperature: float,
                      prior_temperature_std: float, residual_fraction: float, gas, noise,
                      settings: NumericalSettings = DEFAULT_SETTINGS):
    """The prior-only reference of a model-based estimator, per cycle, or None.

    The ideal gas law at IVC with the estimator's IVC-temperature prior, offset 0 and the
    engine file's declared pegging uncertainty, each cycle with the noise level ``noise``
    [Pa] the estimator found in its window: the reference of
    :func:`uncertainty.data_information_share`. None when those options are refused (e.g. no
    temperature std) or the data do not reach IVC (``ValueError``).

    Parameters
    ----------
    theta, pressure_2d, spec : as for :func:`ideal_gas_estimate`
    prior_temperature, prior_temperature_std : float [K]
    residual_fraction : float [-]; gas : str or None
    noise : array (cycles,) [Pa]
    settings : NumericalSettings, the estimator's (its intake-level tolerance)

    Returns
    -------
    tuple of CycleEstimate, or None
    """
    try:
        o = resolve_options("ideal-gas-ivc", None, dict(
            prior_temperature=prior_temperature, prior_temperature_std=prior_temperature_std, offset=0.0,
            offset_std=spec.uncertainty.pegging, residual_fraction=residual_fraction, gas=gas,
            settings=settings))
        return ideal_gas_cycles(theta, pressure_2d, spec, o, noise=noise).cycles
    except ValueError:
        return None


def level_offset(theta, pressure, spec: EngineSpec, *, residual_fraction: float = 0.05, gas=None,
                 settings: NumericalSettings = DEFAULT_SETTINGS):
    r"""The pressure level's offset that the compression's polytropic shape implies, per cycle.

    An estimate that takes the measured level as absolute (the ideal gas law at IVC, the
    observer, the prior-only floor) carries an unpegged level into the mass one to one. The
    compression right after IVC is nearly polytropic, :math:`(p + \Delta p) V^n = C`
    (:func:`enclosed_mass.preprocessing.peg_polytropic`, Randolph's method), with :math:`n` the
    engine file's :math:`\gamma` less 0.02 for the wall heat. The offset's standard error adds the
    exponent's uncertainty ``settings.level_exponent_std`` (the half difference at :math:`n \pm
    \sigma_n`) and the noise's, :math:`\sigma\sqrt{1/N + \bar x^2/S_{xx}}` of the straight line
    :math:`p = C x - \Delta p` (:math:`x = V^{-n}`, each cycle's :func:`noise.noise_std`).

    Parameters
    ----------
    theta : array (n,) [rad]; pressure : array (cycles, n) [Pa]; spec : EngineSpec
    residual_fraction : float [-]; gas : str or None, the gas model (default the file's)
    settings : NumericalSettings, its ``level_window`` and ``level_exponent_std``

    Returns
    -------
    (offset, offset_std) : arrays (cycles,) [Pa], the offset to add to the data (NaN where the
    data do not cover IVC .. IVC + ``settings.level_window``)
    """
    from ..preprocessing import peg_polytropic

    theta = np.asarray(theta, dtype=float)
    p = np.atleast_2d(np.asarray(pressure, dtype=float))
    nan = np.full(p.shape[0], math.nan)
    ivc = spec.valves.intake.closes
    window = (ivc, ivc + settings.level_window)
    if theta[0] > ivc + 1e-9 or theta[-1] < window[1]:
        return nan, nan
    g = spec.geometry
    vol = geo.volume(theta, g.bore, g.stroke, g.rod, g.compression_ratio)
    gf, _ = gas_pair(spec.gas, spec.combustion.air_fuel_equivalence, gas)
    n = float(np.asarray(thermo_gamma(gf, engine_prior_temperature(spec, residual_fraction)))) - 0.02
    try:
        mid = peg_polytropic(theta, p, vol, window, exponent=n)
        up = peg_polytropic(theta, p, vol, window, exponent=n + settings.level_exponent_std)
        down = peg_polytropic(theta, p, vol, window, exponent=n - settings.level_exponent_std)
    except ValueError:
        return nan, nan
    sel = (theta >= window[0] - 1e-12) & (theta <= window[1] + 1e-12)
    lever = polytropic.offset_lever(vol[sel], n)
    noise = np.array([noise_std(row[sel]) for row in p])
    std = np.hypot(0.5 * np.abs(np.asarray(up) - np.asarray(down)), noise * lever)
    return np.asarray(mid, dtype=float), std

def level_doubt(theta, pressure, spec: EngineSpec, masses, level, *, residual_fraction: float = 0.05, gas=None,
                settings: NumericalSettings = DEFAULT_SETTINGS):
    r"""The error an estimate that takes the measured level as absolute carries where the
    compression's polytropic shape puts that level off, per cycle.

    Where the shape's offset :math:`\Delta p` (:func:`level_offset`, std :math:`\sigma_{\Delta}`)
    exceeds ``settings.level_sigmas`` times the larger of :math:`\sigma_{\Delta}` and the engine
    file's declared pegging uncertainty, the term is :math:`m\,|\Delta p| / p_{IVC}` (the ideal
    gas law inherits a level error one to one); it is counted in the standard error, not applied.

    Parameters
    ----------
    theta : array (n,) [rad]; pressure : array (cycles, n) [Pa]; spec : EngineSpec
    masses : array (cycles,) [kg], the estimates
    level : array (cycles,) [Pa], each cycle's pressure at IVC (:func:`.ivc_pressure.load_pressure`)
    residual_fraction, gas, settings : as for :func:`level_offset`

    Returns
    -------
    (term, offset, offset_std) : arrays (cycles,) [kg], [Pa], [Pa]; term 0 where the level is
    consistent or cannot be checked
    """
    offset, offset_std = level_offset(theta, pressure, spec, residual_fraction=residual_fraction, gas=gas,
                                      settings=settings)
    m = np.asarray(masses, dtype=float)
    pl = np.asarray(level, dtype=float)
    limit = settings.level_sigmas * np.maximum(offset_std, spec.uncertainty.pegging)
    doubt = np.isfinite(offset) & np.isfinite(offset_std) & (pl > 0) & (np.abs(offset) > limit)
    term = np.where(doubt, m * np.abs(offset) / np.where(pl > 0, pl, 1.0), 0.0)
    return term, offset, offset_std


def _budget(mass: float, temperature: float, noise: float, pegging: float, intake_level: float) -> dict:
    """The ``budget_<term>`` diagnostics [kg] of an ideal-gas estimate of ``mass`` [kg] from its
    relative terms [-] (the standard error is their quadrature sum)."""
    return {"budget_temperature_ivc": mass * temperature, "budget_noise": mass * noise,
            "budget_pegging": mass * pegging, "budget_intake_level": mass * intake_level}


def with_level_doubt(estimate: CycleEstimate, term: float, offset: float, offset_std: float) -> CycleEstimate:
    """``estimate`` with the :func:`level_doubt` ``term`` [kg] in its standard error, the note in its
    message and the term as ``level_doubt`` (and ``budget_level_doubt``) in its diagnostics
    (``offset``, ``offset_std`` [Pa]: the shape's offset, for the note)."""
    import dataclasses

    note = (f"{LEVEL_DOUBT_NOTE} {offset * 1e-5:+.3g} bar off "
            f"(+- {offset_std * 1e-5:.2g} bar): unpegged data? counted in the error ({100 * term / estimate.mass:.2g} %), "
            "--pegging intake or a fitting method (mle) corrects it")
    d = estimate.diagnostics
    if isinstance(d, Diagnostics):
        d = dataclasses.replace(d, extras={**d.extras, "level_doubt": term, "budget_level_doubt": term})
    return dataclasses.replace(estimate, standard_error=math.hypot(estimate.standard_error, term), diagnostics=d,
                               message="; ".join(x for x in (estimate.message, note) if x))
