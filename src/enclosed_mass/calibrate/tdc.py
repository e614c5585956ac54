r"""Top dead centre of a motored pressure trace, by its energy balance (the loss angle included).

The pressure peak of a motored cycle comes *before* TDC, by the thermodynamic loss angle
(0.3..1 deg): heat flows to the walls and gas leaks past the rings around TDC, so the
expansion runs below the compression. Taking the peak as TDC is therefore wrong by that angle;
the method here finds the offset :math:`\delta` (the file's angle of the true firing TDC, so
that the corrected angle is :math:`\theta - \delta`) for which the trace obeys the first law
of a closed charge that loses heat and mass, with the losses fitted from the trace itself.

The balance. For the cylinder gas (ideal, :math:`pV = mRT`) that loses heat
:math:`dQ_w` to the walls, mass :math:`dm_{bb} < 0` by blow-by and :math:`dm_{cr}` into the
crevices (both at the gas enthalpy :math:`c_p T`),

.. math:: d(pV) = -(\gamma - 1)\,p\,dV - (\gamma - 1)\,dQ_w + \gamma R T\,(dm_{bb} - dm_{cr}).

Each term has a known *shape* and an unknown *level*, so with the true angle
:math:`\theta = \theta_{file} - \delta`

.. math:: \frac{d(pV)}{d\theta} = a_1 (-p V') + a_2 (-p V') \left(\tfrac{T}{T_1} - 1\right)
          + a_3 (-\dot q_w) + a_4 (-p \sqrt{T}) + a_5 \left(-\tfrac{pV}{p_1 V_1}\,p'\right)
          + a_6\,V'

with :math:`V' = dV/d\theta`; :math:`a_1 = \gamma - 1` and :math:`a_2` its fall with
temperature (:math:`T = T_1\,pV/(p_1 V_1)` from the window start); :math:`\dot q_w =
h\,A_w (T - T_w)/\omega` the wall heat with Woschni's motored coefficient
(:func:`~enclosed_mass.physics.heat_transfer.woschni_coefficient`, :math:`w = C_1 \bar S_p`) whose level
:math:`a_3` is fitted; :math:`a_4` a choked blow-by orifice (:math:`\dot m \propto p/\sqrt{T}`);
:math:`a_5` crevice storage at the wall temperature (:math:`dm_{cr} \propto dp/T_w`); :math:`a_6`
a pegging offset :math:`\Delta p` (it enters as :math:`\gamma\,\Delta p\,dV`). Integrated from
the window start (so the pressure noise is not differentiated), the balance is linear in
:math:`a`: for each :math:`\delta` an ordinary least-squares fit, and :math:`\delta` minimises
its residual sum of squares :math:`S(\delta)` (a profile least squares: a coarse scan, then
Brent's method).

A phase error and the losses are told apart by their shapes: the wall heat follows
:math:`p^{0.8} T^{0.47} A_w (1 - T_w/T)` (it changes sign early in the compression), a phase
error :math:`\delta\,p\,V''` and :math:`\delta\,V' p'`. This is the heat-release formulation of the
thermodynamic TDC methods (Staś 1996; Tazerout et al. 1999; Pipitone & Beccari 2010), with the
losses fitted instead of assumed from a correlation of the loss angle (Hohenberg 1982).

Standard error. Three parts, added in quadrature:

* statistical: from the curvature of the profile, :math:`\sigma_\delta^2 = 2 s^2 / S''(\delta)`
  with :math:`s^2 = S/(n-k)`, inflated by :math:`(1+\rho)/(1-\rho)` for the residuals' lag-one
  autocorrelation :math:`\rho` (they are not independent samples); with four cycles or more, at
  least the standard error of the mean of the offsets of six cycle groups (the noise and the
  cycle-to-cycle variation as they are);
* compression ratio: half the change of :math:`\delta` between the engine file's compression
  ratio plus and minus its declared one-sigma uncertainty (``[uncertainty] compression_ratio``);
  a clearance-volume error shifts :math:`pV` most at TDC;
* model: the root-mean-square change of :math:`\delta` when the blow-by or the crevice term is
  left out (how much the answer depends on the loss model).

References
----------
Hohenberg, G., "Experimentelle Erfassung der Wandwärme in Kolbenmotoren", Habilitation, TU Graz,
1980; loss-angle estimates in Hohenberg, SAE 790825, 1979.
Staś, M. J., "Thermodynamic determination of T.D.C. in piston combustion engines", SAE 960610,
1996.
Tazerout, M., Le Corre, O., Rousseau, S., "TDC determination in IC engines based on the
thermodynamic analysis of the temperature-entropy diagram", SAE 1999-01-1489, 1999.
Pipitone, E., Beccari, A., "Determination of TDC in internal combustion engines by a newly
developed thermodynamic approach", Applied Thermal Engineering 30 (2010) 1914-1926.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..physics import geometry as geo
from ..physics.heat_transfer import woschni_coefficient
from ..physics.angles import RAD_PER_DEG

__all__ = ["TdcResult", "MotoredEngine", "LOSS_TERMS", "SEARCH_RANGE", "energy_balance_misfit",
           "tdc_offset", "tdc_offset_of_engine", "default_window"]

LOSS_TERMS = ("gamma", "gamma_slope", "wall_heat", "blowby", "crevice", "pegging")
"""The terms of the balance (module docstring), in the order of :math:`a_1..a_6`."""
SEARCH_RANGE = 5.0 * RAD_PER_DEG
"""Offsets searched [rad]: +-5 deg (also the range of an engine file's ``tdc_offset_deg``)."""
_SCAN_STEP = 0.1 * RAD_PER_DEG
_MODEL_VARIANTS = (("blowby",), ("crevice",))  # terms left out for the model part of the error
_GROUPS, _MIN_GROUPS = 6, 4  # cycle groups of the statistical error (with at least 4 cycles)


@dataclass(frozen=True)
class MotoredEngine:
    """What the balance needs of the engine (SI).

    Attributes
    ----------
    bore, stroke, rod : float [m]
    compression_ratio : float [-]
    compression_ratio_std : float [-], its one-sigma uncertainty (0: not propagated)
    wall_temperature : float [K]
    temperature_start : float [K], gas temperature at the window start (only the shape of
        the wall heat depends on it)
    woschni_c1 : float [-], Woschni's closed-phase velocity constant (2.28)
    """

    bore: float
    stroke: float
    rod: float
    compression_ratio: float
    compression_ratio_std: float = 0.0
    wall_temperature: float = 400.0
    temperature_start: float = 330.0
    woschni_c1: float = 2.28

    def with_compression_ratio(self, cr: float) -> "MotoredEngine":
        return dataclasses.replace(self, compression_ratio=cr)


@dataclass(frozen=True)
class TdcResult:
    """The TDC offset of a motored trace (SI).

    Attributes
    ----------
    offset : float [rad], the file's angle of the true firing TDC (corrected angle = file
        angle - offset)
    standard_error : float [rad], the three parts below in quadrature
    statistical_error, compression_ratio_error, model_error : float [rad]
    loss_angle : float [rad], true TDC minus the angle of the pressure peak (positive: peak
        before TDC)
    window : (float, float) [rad], file angles fitted
    coefficients : dict, the fitted levels :math:`a` by :data:`LOSS_TERMS` (``gamma`` is
        :math:`\\gamma - 1` [-])
    residual_rms : float [Pa m3], of the integrated balance
    cycles : int, traces averaged
    warnings : tuple of str, fitted levels that are not physical (a wall-heat or blow-by gain):
        the trace does not follow the loss model and the offset is less certain than its
        standard error says
    """

    offset: float
    standard_error: float
    statistical_error: float
    compression_ratio_error: float
    model_error: float
    loss_angle: float
    window: tuple
    coefficients: dict
    residual_rms: float
    cycles: int
    warnings: tuple = ()

    def to_json_dict(self) -> dict:
        """Edge units: ``tdc_offset_deg``, ``standard_error_deg`` and the parts [deg]."""
        return {"tdc_offset_deg": math.degrees(self.offset),
                "standard_error_deg": math.degrees(self.standard_error),
                "statistical_error_deg": math.degrees(self.statistical_error),
                "compression_ratio_error_deg": math.degrees(self.compression_ratio_error),
                "model_error_deg": math.degrees(self.model_error),
                "loss_angle_deg": math.degrees(self.loss_angle),
                "window_deg": [math.degrees(w) for w in self.window],
                "gamma": 1.0 + self.coefficients["gamma"],
                "cycles": self.cycles, "warnings": list(self.warnings)}


def _cumulative(y, theta):
    """Trapezoidal running integral along the last axis, 0 at the first sample."""
    inc = 0.5 * (y[..., 1:] + y[..., :-1]) * np.diff(theta)
    return np.concatenate([np.zeros(y.shape[:-1] + (1,)), np.cumsum(inc, axis=-1)], axis=-1)


def _smooth(theta, p):
    """The pressure for the regressors: a cubic Savitzky-Golay fit over 3 deg, so the noise of the
    left-hand side pV is not in the regressors too (it would be explained by them: a bias)."""
    from scipy.signal import savgol_filter

    n = int(round(3.0 * RAD_PER_DEG / float(np.mean(np.diff(theta))))) | 1
    return savgol_filter(p, n, 3) if n >= 5 and p.size > n else p


def _design(theta, pressure, delta, engine: MotoredEngine, speed_rpm, omit=(), smoothed=None):
    """Integrated regressors (columns: the kept :data:`LOSS_TERMS` and a constant) and pV
    (``smoothed``: :func:`_smooth` of the pressure, when the caller has it: it does not depend
    on ``delta``)."""
    t = theta - delta
    e = engine
    v = geo.volume(t, e.bore, e.stroke, e.rod, e.compression_ratio)
    dv = geo.volume_derivative(t, e.bore, e.stroke, e.rod)
    area = geo.wall_area(t, e.bore, e.stroke, e.rod, e.compression_ratio)
    p = _smooth(theta, pressure) if smoothed is None else smoothed
    pv = p * v
    ratio = pv / pv[0]
    temperature = e.temperature_start * np.clip(ratio, 0.05, None)
    w = e.woschni_c1 * geo.mean_piston_speed(e.stroke, speed_rpm)
    h = woschni_coefficient(np.clip(p, 1.0, None), temperature, e.bore, w, 130.0)
    dp = np.gradient(p, theta)
    scale_p = float(np.max(p))
    terms = {
        "gamma": -p * dv,
        "gamma_slope": -p * dv * (temperature / e.temperature_start - 1.0),
        "wall_heat": -h * area * (temperature - e.wall_temperature) / geo.angular_speed(speed_rpm),
        "blowby": -p * np.sqrt(temperature) * v[0] / math.sqrt(e.temperature_start),
        "crevice": -ratio * dp * v[0],
        "pegging": dv * scale_p,
    }
    names = [n for n in LOSS_TERMS if n not in omit]
    cols = [_cumulative(terms[n], theta) for n in names]
    x = np.column_stack(cols + [np.full(theta.size, pv[0])])
    return x, pressure * v, names


def energy_balance_misfit(theta, pressure, delta, engine: MotoredEngine, speed_rpm: float, omit=(), smoothed=None):
    """Least-squares fit of the integrated balance at one offset.

    Parameters
    ----------
    theta : array (n,) [rad], file angles of the window, increasing
    pressure : array (n,) [Pa], mean motored cycle on ``theta``
    delta : float [rad], trial offset
    engine : MotoredEngine
    speed_rpm : float [rpm]
    omit : tuple of str, terms of :data:`LOSS_TERMS` left out
    smoothed : array (n,) [Pa] or None, the regressors' smoothed pressure (:func:`_smooth` of
        ``pressure``; computed here when None: pass it when scanning many offsets)

    Returns
    -------
    (rss [Pa2 m6], coefficients dict, residuals array (n,) [Pa m3])
    """
    x, y, names = _design(theta, pressure, delta, engine, speed_rpm, omit, smoothed)
    norm = np.linalg.norm(x, axis=0)
    norm[norm == 0] = 1.0
    coef, *_ = np.linalg.lstsq(x / norm, y, rcond=None)
    r = y - (x / norm) @ coef
    coef = coef / norm
    return float(r @ r), dict(zip(names, coef[:-1])), r


def _minimise(theta, pressure, engine, speed_rpm, omit=(), around=None, half=SEARCH_RANGE, smoothed=None):
    from scipy.optimize import minimize_scalar

    if smoothed is None:
        smoothed = _smooth(theta, pressure)  # once for every trial offset

    def rss(d):
        return energy_balance_misfit(theta, pressure, d, engine, speed_rpm, omit, smoothed)[0]

    centre = 0.0 if around is None else around
    grid = centre + np.arange(-half, half + 0.5 * _SCAN_STEP, _SCAN_STEP)
    values = np.array([rss(d) for d in grid])
    i = int(np.argmin(values))
    if i in (0, grid.size - 1):
        raise ValueError(f"the energy balance has no minimum within {math.degrees(centre):+.1f} +- "
                         f"{math.degrees(half):g} deg: a TDC offset outside that range, or not a motored trace")
    res = minimize_scalar(rss, bracket=(grid[i - 1], grid[i], grid[i + 1]), method="brent",
                          options={"xtol": 1e-6})
    return float(res.x), float(res.fun)


def default_window(ivc: float, evo: float) -> tuple[float, float]:
    """Fitted file angles [rad]: IVC + 5 deg to EVO - 5 deg, within +-100 deg of TDC (near BDC
    the pressure carries little of the balance and the valves may still leak)."""
    return max(ivc + 5 * RAD_PER_DEG, -100 * RAD_PER_DEG), min(evo - 5 * RAD_PER_DEG, 100 * RAD_PER_DEG)


def tdc_offset(theta, pressure, engine: MotoredEngine, speed_rpm: float, window) -> TdcResult:
    """TDC offset of a motored trace by the energy balance with fitted losses (module docstring).

    Parameters
    ----------
    theta : array (n,) [rad], file angles (firing TDC near 0), uniform and increasing
    pressure : array (n,) or (cycles, n) [Pa], motored; several cycles are averaged
    engine : MotoredEngine
    speed_rpm : float [rpm], > 0
    window : (float, float) [rad], file angles fitted (e.g. :func:`default_window`), around TDC

    Returns
    -------
    TdcResult

    Raises
    ------
    ValueError
        Bad arrays, a window with fewer than 50 samples or not around TDC, a trace that does
        not peak inside the window, no minimum within :data:`SEARCH_RANGE`.
    """
    theta = np.asarray(theta, dtype=float)
    p = np.atleast_2d(np.asarray(pressure, dtype=float))
    if theta.ndim != 1 or p.shape[-1] != theta.size or theta.size < 3 or np.any(np.diff(theta) <= 0):
        raise ValueError("theta must be increasing (n,) [rad] and pressure (n,) or (cycles, n) [Pa]")
    if not (math.isfinite(speed_rpm) and speed_rpm > 0):
        raise ValueError(f"speed_rpm must be > 0, got {speed_rpm!r}")
    finite = np.all(np.isfinite(p), axis=1)
    if not finite.any():
        raise ValueError("no cycle with finite pressure")
    mean = p[finite].mean(axis=0)
    lo, hi = float(window[0]), float(window[1])
    sel = (theta >= lo) & (theta <= hi)
    if sel.sum() < 50 or not (lo < -20 * RAD_PER_DEG and hi > 20 * RAD_PER_DEG):
        raise ValueError(f"window {math.degrees(lo):g}..{math.degrees(hi):g} deg must hold TDC with at least 20 deg "
                         f"either side and 50 samples (it holds {int(sel.sum())})")
    th, pw = theta[sel], mean[sel]
    ip = int(np.argmax(pw))
    if ip in (0, pw.size - 1) or np.min(pw) <= 0:
        raise ValueError("the mean pressure must be positive and peak inside the window: not a motored trace "
                         "(or not in Pa)")
    if pw[ip] < 3.0 * min(pw[0], pw[-1]):
        raise ValueError(f"the peak ({pw[ip]:.4g} Pa) is not 3 times the window-edge pressure: not a compression "
                         "around TDC in this window")
    smoothed = _smooth(th, pw)  # once for every fit of the mean trace
    delta, s_min = _minimise(th, pw, engine, speed_rpm, smoothed=smoothed)
    _, coef, r = energy_balance_misfit(th, pw, delta, engine, speed_rpm, smoothed=smoothed)
    n, k = th.size, len(LOSS_TERMS) + 1
    h = 0.05 * RAD_PER_DEG
    s_plus = energy_balance_misfit(th, pw, delta + h, engine, speed_rpm, smoothed=smoothed)[0]
    s_minus = energy_balance_misfit(th, pw, delta - h, engine, speed_rpm, smoothed=smoothed)[0]
    curvature = (s_plus - 2.0 * s_min + s_minus) / h**2
    rho = float(np.clip(np.corrcoef(r[1:], r[:-1])[0, 1], 0.0, 0.999)) if n > 3 else 0.0
    s2 = s_min / (n - k)
    stat = math.sqrt(max(2.0 * s2 / curvature, 0.0) * (1.0 + rho) / (1.0 - rho)) if curvature > 0 else math.inf
    good = p[finite][:, sel]
    if good.shape[0] >= _MIN_GROUPS:
        # several cycles: the scatter of the offsets of cycle groups (noise and cycle-to-cycle
        # variation as they are), if larger than the residuals' estimate
        groups = np.array_split(np.arange(good.shape[0]), min(_GROUPS, good.shape[0]))
        per = [_minimise(th, good[g].mean(axis=0), engine, speed_rpm, around=delta, half=2 * RAD_PER_DEG)[0]
               for g in groups]
        stat = max(stat, float(np.std(per, ddof=1)) / math.sqrt(len(per)))
    cr_err = 0.0
    if engine.compression_ratio_std > 0:
        sd = engine.compression_ratio_std
        d_hi = _minimise(th, pw, engine.with_compression_ratio(engine.compression_ratio + sd), speed_rpm,
                         around=delta, half=2 * RAD_PER_DEG, smoothed=smoothed)[0]
        d_lo = _minimise(th, pw, engine.with_compression_ratio(engine.compression_ratio - sd), speed_rpm,
                         around=delta, half=2 * RAD_PER_DEG, smoothed=smoothed)[0]
        cr_err = 0.5 * abs(d_hi - d_lo)
    variants = [_minimise(th, pw, engine, speed_rpm, omit=o, around=delta, half=2 * RAD_PER_DEG, smoothed=smoothed)[0]
                for o in _MODEL_VARIANTS]
    model_err = math.sqrt(float(np.mean([(d - delta) ** 2 for d in variants])))
    peak = _peak_angle(th, pw, ip)
    warnings = tuple(f"the fitted {what} is negative (a {what} gain): the trace does not follow the loss model"
                     for what, key in (("wall heat", "wall_heat"), ("blow-by", "blowby")) if coef[key] < 0)
    return TdcResult(offset=delta, standard_error=math.sqrt(stat**2 + cr_err**2 + model_err**2),
                     statistical_error=stat, compression_ratio_error=cr_err, model_error=model_err,
                     loss_angle=delta - peak, window=(lo, hi), coefficients=coef,
                     residual_rms=math.sqrt(s_min / n), cycles=int(finite.sum()), warnings=warnings)


def _peak_angle(theta, p, i):
    """Pressure peak [rad]: vertex of the parabola through the samples within 2 deg of the top sample."""
    near = np.abs(theta - theta[i]) <= 2 * RAD_PER_DEG
    c = np.polyfit(theta[near] - theta[i], p[near], 2)
    return float(theta[i] - c[1] / (2 * c[0])) if c[0] < 0 else float(theta[i])


def tdc_offset_of_engine(theta, pressure, spec, speed_rpm: float, window=None) -> TdcResult:
    """:func:`tdc_offset` with the engine description of an engine file.

    Parameters
    ----------
    theta : array (n,) [rad], file angles, firing TDC near 0
    pressure : array (n,) or (cycles, n) [Pa]
    spec : EngineSpec, geometry, IVC/EVO, wall temperature, intake temperature (+ 10 K at the
        window start), ``[uncertainty] compression_ratio`` and Woschni's ``c1_closed``
    speed_rpm : float [rpm]
    window : (float, float) [rad] or None, default :func:`default_window` of the file's IVC, EVO
    """
    g = spec.geometry
    engine = MotoredEngine(bore=g.bore, stroke=g.stroke, rod=g.rod, compression_ratio=g.compression_ratio,
                           compression_ratio_std=spec.uncertainty.compression_ratio,
                           wall_temperature=spec.heat_transfer.wall_temperature,
                           temperature_start=spec.boundary.intake_temperature + 10.0,
                           woschni_c1=spec.heat_transfer.woschni.c1_closed)
    if window is None:
        window = default_window(spec.valves.intake.closes, spec.valves.exhaust.opens)
    return tdc_offset(theta, pressure, engine, speed_rpm, window)
