r"""The Yanmar L100V fired file against its stated air flow (issue 8, item 7).

The data README states, for the fired test ``fired-18nm-dme.txt``, an air flow of
0.005814897 kg/s at 1799.9 rpm and 0.065004 g/s of fumigated DME. Every estimator gives
far more than that on the file. Every pressure-based estimate before combustion rests on
the ideal gas law at IVC,

.. math:: m = \frac{p_{IVC} V_{IVC}}{r\, T_{IVC}},

so a gap between the estimate and the reference must come from one of its factors:
the pressure level at IVC (pegging), the volume at IVC (effective compression ratio,
TDC phase, IVC angle), the IVC temperature (heat-up, residual gas), the gas constant
(DME, residual), or from the reference itself (arithmetic, what it counts: the meter
sees the blow-by air too, not the residual). Each function here measures one of these
on the files, at run time; nothing found is stored as a constant. :func:`fired_study`
runs all of them and :func:`evidence_table` turns the result into the table of
``benchmarks/yanmar_fired.py``.

All estimator calls go through :func:`run_estimator` (one place to adapt when the
estimators' options change).

SI inside: Pa, K, m3, kg, rad; ``*_deg``, ``*_bar``, ``*_mg`` copies at the edges.

References
----------
Data: depcik/heat-release (commit 036d71c), HR2022.m and combreact.m: the source computes
its own IVC temperature as ``TIVC = PIVC*VIVC/(mint*Rint)`` from the air flow and the raw
(unpegged) pressure at IVC, i.e. the relation :func:`implied_ivc_temperature` evaluates.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..physics import geometry as geo
from ..physics import polytropic, thermo
from ..calibrate.bench_reference import cycles_per_second
from ..estimators.ideal_gas import ideal_gas_temperature
from ..preprocessing import peg_polytropic, peg_to_intake, shift_phase
from .realdata import (
    AIR_FLOW,
    DME_FLOW,
    FILES,
    FIRED_SPEED,
    INTAKE_PRESSURE,
    MOTORED_SPEED,
    PEG_WINDOW,
    default_data_dir,
)
from .validation import spec_with

__all__ = [
    "DIESEL_FLOW",
    "EXHAUST_PRESSURE",
    "load_files",
    "reference_mass",
    "displaced_mass",
    "cycle_levels",
    "local_exponent",
    "polytropic_fit",
    "dme_gas_constant",
    "charge_gas_constant",
    "implied_ivc_temperature",
    "required_heat_up",
    "required_residual_fraction",
    "residual_gas",
    "motored_blowby",
    "ivc_angle_sensitivity",
    "model_exponent",
    "valve_closing_signature",
    "spec_with_ivc",
    "run_estimator",
    "estimate_cases",
    "fired_study",
    "evidence_table",
    "estimate_table",
    "table_markdown",
]

DIESEL_FLOW = 0.193256e-3  # [kg/s], data README: injected at -9.6 deg (after the compression window)
EXHAUST_PRESSURE = 101325.0  # [Pa], stated exhaust pressure
DME_MOLAR_MASS = 46.07e-3  # [kg/mol], CH3OCH3
DME_AFR_STOICH = 9.0  # [-], CH3OCH3 + 3 O2: 3 * 137.3 / 46.07
R_UNIVERSAL = 8.314462618  # [J/(mol K)]
IVC_SPAN = math.radians(4.0)  # [rad], the span averaged after IVC (ideal-gas-ivc's default)
EVO_HALF_SPAN = math.radians(1.0)  # [rad]
EXHAUST_TDC_SPAN = (math.radians(350.0), math.radians(370.0))  # [rad], residual at exhaust TDC
EXHAUST_STROKE = (math.radians(200.0), math.radians(340.0))  # [rad]
INTAKE_STROKE = (math.radians(400.0), math.radians(520.0))  # [rad]
#: plausible IVC temperature of a naturally aspirated DI diesel at moderate speed [K]:
#: intake + 10-40 K wall heat-up, mixed with a few % of residual
PLAUSIBLE_HEAT_UP = (10.0, 40.0)  # [K]
#: polytropic fit windows [deg]: before the stated injection and before the DME heat release
FIT_WINDOWS_DEG = ((-100.0, -40.0), (-110.0, -50.0), (-90.0, -35.0))
EXPONENT_ANGLES_DEG = tuple(range(-115, -4, 10))


# ----------------------------------------------------------------------------- data
def load_files(data_dir=None, cycles=None):
    """Read both measured files with :func:`enclosed_mass.io.read_pressure`.

    Parameters
    ----------
    data_dir : str or Path, optional, default :func:`realdata.default_data_dir`
    cycles : int, optional, keep the first ``cycles`` cycles of each file

    Returns
    -------
    dict ``{"motored": PressureData, "fired": PressureData}``

    Raises
    ------
    FileNotFoundError
        When a file is absent.
    """
    from ..io import read_pressure

    data_dir = Path(data_dir) if data_dir is not None else default_data_dir()
    out = {}
    for key, (fname, _speed) in FILES.items():
        path = data_dir / fname
        if not path.is_file():
            raise FileNotFoundError(f"measured data not found: {path}")
        d = read_pressure(path)
        if cycles is not None:
            import dataclasses

            d = dataclasses.replace(d, pressure=d.pressure[:cycles], cycle_ids=d.cycle_ids[:cycles])
        out[key] = d
    return out


def _corrected(data, spec, compression_ratio, shift_deg):
    """(theta [rad], pressure [Pa], spec) with the TDC phase shift and CR applied."""
    if shift_deg:
        th, p = shift_phase(data.theta, data.pressure, math.radians(shift_deg))
    else:
        th, p = data.theta, data.pressure
    sp = spec if compression_ratio == spec.geometry.compression_ratio else spec_with(
        spec, compression_ratio=compression_ratio)
    return th, p, sp


def _volume(theta, spec, compression_ratio=None):
    g = spec.geometry
    cr = g.compression_ratio if compression_ratio is None else compression_ratio
    return geo.volume(np.asarray(theta, dtype=float), g.bore, g.stroke, g.rod, cr)


def _mask(theta, lo, hi):
    m = (theta >= lo - 1e-9) & (theta <= hi + 1e-9)
    if m.sum() < 2:
        raise ValueError(f"window {math.degrees(lo):.1f}..{math.degrees(hi):.1f} deg holds fewer than 2 samples")
    return m


# ------------------------------------------------------------------------ reference
def reference_mass(air_flow=AIR_FLOW, speed_rpm=FIRED_SPEED, *, dme_flow=DME_FLOW, diesel_flow=DIESEL_FLOW,
                   strokes=4):
    """Mass per cycle of the stated flows of a single-cylinder engine.

    .. math:: m = \\dot m / f_{cycle}, \\qquad f_{cycle} = \\frac{N}{60} \\frac{2}{n_{strokes}}

    Parameters
    ----------
    air_flow, dme_flow, diesel_flow : float [kg/s]
    speed_rpm : float [rpm]
    strokes : int, 4 (a cycle every two revolutions) or 2

    Returns
    -------
    dict: ``cycles_per_s`` [1/s], ``air_kg``, ``dme_kg``, ``diesel_kg`` (per cycle) and mg copies
    """
    f = cycles_per_second(speed_rpm, strokes)
    if not (speed_rpm > 0 and air_flow > 0):
        raise ValueError("speed_rpm and air_flow must be positive")
    out = {"cycles_per_s": f, "air_kg": air_flow / f, "dme_kg": dme_flow / f, "diesel_kg": diesel_flow / f}
    out.update({k.replace("_kg", "_mg"): v * 1e6 for k, v in list(out.items()) if k.endswith("_kg")})
    return out


def displaced_mass(spec, pressure=INTAKE_PRESSURE, temperature=None, r=None):
    """Mass of air the displaced volume (and the cylinder at BDC) holds at intake conditions.

    Parameters
    ----------
    spec : EngineSpec
    pressure : float [Pa], default the stated intake pressure
    temperature : float [K], default the engine file's intake temperature
    r : float [J/(kg K)], default air

    Returns
    -------
    dict: ``density_kg_per_m3``, ``displaced_kg`` (rho V_d), ``bdc_kg`` (rho V(BDC)), ``ivc_kg`` (rho V(IVC))
    """
    t = spec.boundary.intake_temperature if temperature is None else temperature
    r = thermo.air().r if r is None else r
    rho = pressure / (r * t)
    g = spec.geometry
    vd = geo.displacement_volume(g.bore, g.stroke)
    return {"density_kg_per_m3": rho, "displaced_kg": rho * vd,
            "bdc_kg": rho * float(_volume(-math.pi, spec)),
            "ivc_kg": rho * float(_volume(spec.valves.intake.closes, spec)),
            "pressure_Pa": pressure, "temperature_K": t}


# --------------------------------------------------------------------- pressure level
def cycle_levels(theta, pressure, spec, compression_ratio=None):
    """Absolute pressure level per cycle at the points that fix the mass.

    Parameters
    ----------
    theta : array (n,) [rad], firing TDC at 0, -180..540 deg
    pressure : array (cycles, n) [Pa]
    spec : EngineSpec (IVC, EVO)
    compression_ratio : float, optional, for the volume-weighted IVC pressure

    Returns
    -------
    dict of per-cycle arrays [Pa] and their mean / cycle-to-cycle std: ``bdc`` (intake BDC,
    :data:`realdata.PEG_WINDOW`), ``ivc`` (p V averaged over IVC..IVC+4 deg, divided by the
    mean V, as ``ideal-gas-ivc``), ``evo`` (+-1 deg), ``exhaust_stroke`` (200..340 deg),
    ``exhaust_tdc`` (350..370 deg), ``intake_stroke`` (400..520 deg); ``bdc_to_ivc_exponent``
    [-], ln(p_IVC/p_BDC) / ln(V_BDC/V_IVC) of the mean levels (a closed charge compressed
    from BDC gives about 1.35; more means the pressure rises faster than any compression
    of a fixed charge).
    """
    theta = np.asarray(theta, dtype=float)
    p = np.atleast_2d(np.asarray(pressure, dtype=float))
    ivc, evo = spec.valves.intake.closes, spec.valves.exhaust.opens
    mi = _mask(theta, ivc, ivc + IVC_SPAN)
    v = _volume(theta[mi], spec, compression_ratio)
    spans = {"bdc": PEG_WINDOW, "evo": (evo - EVO_HALF_SPAN, evo + EVO_HALF_SPAN),
             "exhaust_stroke": EXHAUST_STROKE, "exhaust_tdc": EXHAUST_TDC_SPAN, "intake_stroke": INTAKE_STROKE}
    per = {k: p[:, _mask(theta, *w)].mean(axis=1) for k, w in spans.items()}
    per["ivc"] = (p[:, mi] * v).mean(axis=1) / v.mean()
    out = {"per_cycle_Pa": per}
    for k, a in per.items():
        out[f"{k}_mean_Pa"] = float(a.mean())
        out[f"{k}_std_Pa"] = float(a.std(ddof=1)) if a.size > 1 else math.nan
    v_bdc = float(_volume(-math.pi, spec, compression_ratio))
    v_ivc = float(v.mean())
    out["volume_ivc_m3"] = v_ivc
    out["volume_ratio_bdc_ivc"] = v_bdc / v_ivc
    out["bdc_to_ivc_exponent"] = math.log(out["ivc_mean_Pa"] / out["bdc_mean_Pa"]) / math.log(v_bdc / v_ivc)
    out["ivc_minus_bdc_Pa"] = out["ivc_mean_Pa"] - out["bdc_mean_Pa"]
    # per-cycle drift of the level while the peak barely moves
    out["bdc_ivc_correlation"] = float(np.corrcoef(per["bdc"], per["ivc"])[0, 1]) if p.shape[0] > 2 else math.nan
    return out


def local_exponent(theta, pressure_mean, volume, angles_deg=EXPONENT_ANGLES_DEG, half_width_deg=5.0):
    """Local polytropic exponent :math:`n = -d\\ln p / d\\ln V` (straight-line fit, +-half width).

    Parameters
    ----------
    theta : array (n,) [rad]
    pressure_mean : array (n,) [Pa], e.g. the mean cycle
    volume : array (n,) [m3]
    angles_deg : sequence of float [deg], centres
    half_width_deg : float [deg]

    Returns
    -------
    dict ``{angle_deg: n}`` (NaN where the window is too short or the pressure not positive)
    """
    deg = np.degrees(np.asarray(theta, dtype=float))
    out = {}
    for a in angles_deg:
        m = (deg > a - half_width_deg) & (deg < a + half_width_deg)
        out[float(a)] = polytropic.exponent(volume[m], pressure_mean[m]) if m.sum() >= 3 else math.nan
    return out


def polytropic_fit(theta, pressure_mean, volume, window, exponent=None):
    """Pegging error of a compression trace from its shape: :math:`p = C V^{-n} + e`.

    With ``exponent=None`` the three unknowns (C, n, e) are fitted by least squares; else n
    is fixed and e follows in closed form (:func:`preprocessing.peg_polytropic`).

    Parameters
    ----------
    theta : array (n,) [rad]
    pressure_mean : array (n,) [Pa]
    volume : array (n,) [m3]
    window : (float, float) [rad], within IVC..start of combustion
    exponent : float [-], optional

    Returns
    -------
    dict: ``exponent`` [-], ``exponent_std``, ``error_Pa`` (e = measured minus polytropic
    pressure, i.e. the pegging error: positive means the file reads too high),
    ``error_std_Pa``, ``rms_Pa``
    """
    from scipy.optimize import least_squares

    theta = np.asarray(theta, dtype=float)
    if exponent is not None:
        e = -float(peg_polytropic(theta, pressure_mean, volume, window, exponent=exponent))
        return {"exponent": float(exponent), "exponent_std": 0.0, "error_Pa": e, "error_std_Pa": math.nan,
                "rms_Pa": math.nan}
    m = _mask(theta, *window)
    pw, vw = pressure_mean[m], volume[m] / volume[m].mean()

    def res(x):
        return (pw - (x[0] * vw ** -x[1] + x[2])) * 1e-5

    r = least_squares(res, [float(pw.mean()), 1.35, 0.0], x_scale=[1e5, 0.1, 1e4])
    rms = float(np.sqrt(np.mean(r.fun ** 2)))
    cov = np.linalg.pinv(r.jac.T @ r.jac) * rms ** 2
    return {"exponent": float(r.x[1]), "exponent_std": float(math.sqrt(cov[1, 1])), "error_Pa": float(r.x[2]),
            "error_std_Pa": float(math.sqrt(cov[2, 2])), "rms_Pa": rms * 1e5}


# ----------------------------------------------------------------- gas and temperature
def dme_gas_constant():
    """Specific gas constant of dimethyl ether [J/(kg K)]."""
    return R_UNIVERSAL / DME_MOLAR_MASS


def charge_gas_constant(air_kg, dme_kg=0.0, residual_kg=0.0, residual_r=None):
    """Mass-weighted gas constant of air + DME + residual [J/(kg K)].

    Parameters
    ----------
    air_kg, dme_kg, residual_kg : float [kg]
    residual_r : float [J/(kg K)], default air's
    """
    ra = thermo.air().r
    rr = ra if residual_r is None else residual_r
    m = air_kg + dme_kg + residual_kg
    return (air_kg * ra + dme_kg * dme_gas_constant() + residual_kg * rr) / m


def implied_ivc_temperature(mass, pressure_ivc, volume_ivc, r):
    """IVC temperature a given trapped mass implies: :math:`T = p V / (m r)` [K].

    Parameters
    ----------
    mass : float [kg]
    pressure_ivc : float [Pa]
    volume_ivc : float [m3]
    r : float [J/(kg K)]
    """
    return pressure_ivc * volume_ivc / (mass * r)


def required_heat_up(temperature_ivc, intake_temperature, residual_fraction, residual_temperature):
    """Heat-up [K] of the fresh charge that gives ``temperature_ivc`` with the given residual
    (inverse of :func:`estimators.ideal_gas.ideal_gas_temperature`)."""
    x = residual_fraction
    return (temperature_ivc - x * residual_temperature) / (1.0 - x) - intake_temperature


def required_residual_fraction(temperature_ivc, intake_temperature, heat_up, residual_temperature):
    """Residual mass fraction [-] that gives ``temperature_ivc`` with the given heat-up
    (inverse of :func:`estimators.ideal_gas.ideal_gas_temperature`)."""
    fresh = intake_temperature + heat_up
    return (temperature_ivc - fresh) / (residual_temperature - fresh)


def residual_gas(pressure_evo, volume_evo, volume_exhaust_tdc, air_kg, dme_kg, diesel_kg, *,
                 exhaust_pressure=EXHAUST_PRESSURE, afr_stoich=14.5, iterations=20):
    r"""Residual gas from the exhaust conditions: blowdown from EVO to the exhaust pressure.

    .. math::

        T_{EVO} = \frac{p_{EVO} V_{EVO}}{(m_a + m_{DME} + m_f + m_r) r_b}, \quad
        T_r = T_{EVO} \left(\frac{p_{exh}}{p_{EVO}}\right)^{(\gamma-1)/\gamma}, \quad
        m_r = \frac{p_{exh} V_{TDC}}{r_b T_r}

    iterated on :math:`m_r` (burned-gas properties of :func:`thermo.burned_gas` at the
    overall lambda, gamma at the mean blowdown temperature). The isentropic blowdown gives the
    hottest residual (least mass); wall losses in the exhaust stroke make it cooler and
    heavier, by tens of percent at most.

    Parameters
    ----------
    pressure_evo : float [Pa], measured
    volume_evo, volume_exhaust_tdc : float [m3]
    air_kg, dme_kg, diesel_kg : float [kg] per cycle
    exhaust_pressure : float [Pa]
    afr_stoich : float [-], of the liquid fuel (DME: :data:`DME_AFR_STOICH`)
    iterations : int

    Returns
    -------
    dict: ``residual_kg``, ``residual_fraction`` (of air + DME + residual), ``temperature_evo_K``,
    ``temperature_residual_K``, ``air_fuel_equivalence``, ``r_burned``, ``gamma``
    """
    if not (pressure_evo > exhaust_pressure > 0):
        raise ValueError(f"pressure at EVO ({pressure_evo:.0f} Pa) must exceed the exhaust pressure "
                         f"({exhaust_pressure:.0f} Pa) for a blowdown")
    lam = air_kg / (afr_stoich * diesel_kg + DME_AFR_STOICH * dme_kg)
    gb = thermo.burned_gas(max(lam, 1.0))
    m_r, t_evo, t_r, g = 0.0, math.nan, math.nan, 1.33
    for _ in range(iterations):
        t_evo = pressure_evo * volume_evo / ((air_kg + dme_kg + diesel_kg + m_r) * gb.r)
        g = float(thermo.gamma(gb, np.array([0.5 * (t_evo + (t_r if math.isfinite(t_r) else t_evo))]))[0])
        t_r = t_evo * (exhaust_pressure / pressure_evo) ** ((g - 1.0) / g)
        m_r = exhaust_pressure * volume_exhaust_tdc / (gb.r * t_r)
    return {"residual_kg": m_r, "residual_mg": m_r * 1e6, "residual_fraction": m_r / (air_kg + dme_kg + m_r),
            "temperature_evo_K": t_evo, "temperature_residual_K": t_r, "air_fuel_equivalence": lam,
            "r_burned": gb.r, "gamma": g, "exhaust_pressure_Pa": exhaust_pressure}


def motored_blowby(motored, spec, *, gas="variable"):
    """Measured motored pressure at EVO against the calibrated closed-phase model without leakage.

    The model (:func:`engine.motored_operating_point`, Woschni) is calibrated on the motored
    mean cycle for an effective CR and TDC shift (:func:`validation.calibrate_motored`,
    as ``benchmarks/validate_yanmar.py``); at EVO the charge has been through compression
    and expansion, so a leak shows there as a pressure deficit (a Woschni scale error too,
    so the deficit bounds the leak from above).

    Parameters
    ----------
    motored : PressureData
    spec : EngineSpec
    gas : str, model gas

    Returns
    -------
    dict: ``compression_ratio``, ``shift_deg``, ``rms_Pa``, ``p_evo_measured_Pa``,
    ``p_evo_model_Pa``, ``mass_loss_bound`` (1 - measured/model at EVO, as if all of it were
    leakage at the model's temperature), and the model's own charge at IVC
    (``model_p_ivc_Pa``, ``model_t_ivc_K``, ``model_trapped_kg``, with the engine file's
    assumed valves)
    """
    from ..models import virtual_engine as engine
    from .validation import calibrate_motored, unwrap_cycle_deg

    ivc = math.degrees(spec.valves.intake.closes)
    evo = math.degrees(spec.valves.exhaust.opens)
    th_m = np.degrees(motored.theta)
    pm = motored.pressure.mean(axis=0)

    def sim(cr, sc=1.0):
        tr, s = engine.motored_operating_point(spec_with(spec, compression_ratio=cr, woschni_scale=sc),
                                               MOTORED_SPEED, intake_pressure=INTAKE_PRESSURE, gas=gas)
        th, p = unwrap_cycle_deg(tr.theta, tr.pressure)
        return th, p, s

    cal = calibrate_motored(lambda cr, sc: sim(cr, sc)[:2], th_m, pm, ivc, evo, woschni_scale=1.0)
    cr, shift, rms = cal.compression_ratio, cal.shift, cal.rms
    th, p, s = sim(cr)
    p_model = float(np.interp(evo, th, p))
    p_meas = float(np.interp(evo - shift, th_m, pm))
    return {"compression_ratio": float(cr), "shift_deg": float(shift), "rms_Pa": float(rms),
            "p_evo_measured_Pa": p_meas, "p_evo_model_Pa": p_model, "mass_loss_bound": 1.0 - p_meas / p_model,
            "model_p_ivc_Pa": float(s.pressure_ivc), "model_t_ivc_K": float(s.temperature_ivc),
            "model_trapped_kg": float(s.trapped_mass), "gas": gas}


def ivc_angle_sensitivity(theta, pressure_mean, spec, temperature, r, compression_ratio=None,
                          offsets_deg=(-10.0, -5.0, 0.0, 5.0, 10.0)):
    """Ideal-gas mass ``p V / (r T)`` if the engine file's IVC were moved by ``offsets_deg``.

    Parameters
    ----------
    theta : array (n,) [rad]
    pressure_mean : array (n,) [Pa]
    spec : EngineSpec (stated IVC)
    temperature : float [K], same assumed IVC temperature at every angle
    r : float [J/(kg K)]
    compression_ratio : float, optional
    offsets_deg : sequence of float [deg]

    Returns
    -------
    dict ``{offset_deg: mass_kg}`` (p V averaged over the 4 deg after the angle)
    """
    out = {}
    for d in offsets_deg:
        a = spec.valves.intake.closes + math.radians(d)
        m = _mask(theta, a, a + IVC_SPAN)
        v = _volume(theta[m], spec, compression_ratio)
        out[float(d)] = float(np.mean(pressure_mean[m] * v)) / (r * temperature)
    return out


def valve_closing_signature(theta, pressure_mean, *, search=(math.radians(-175.0), math.radians(-100.0)),
                            bin_width=math.radians(4.0), smooth_samples=15, factor=3.0):
    """Crank angle of the intake-valve seating, from the ringing it leaves on the pressure.

    A valve seating shakes the sensor: the mean cycle's high-pass part (the trace minus
    its ``smooth_samples`` moving average) jumps in a few-degree burst. The onset is the
    first bin whose high-pass standard deviation exceeds ``factor`` times the median over
    the search span.

    Parameters
    ----------
    theta : array (n,) [rad]
    pressure_mean : array (n,) [Pa]
    search : (float, float) [rad]
    bin_width : float [rad]
    smooth_samples : int
    factor : float [-]

    Returns
    -------
    dict: ``onset_rad`` (NaN if no burst), ``onset_deg``, ``bins_deg`` (bin starts),
    ``ringing_Pa`` (per bin), ``median_ringing_Pa``
    """
    theta = np.asarray(theta, dtype=float)
    k = int(smooth_samples)
    ma = np.convolve(pressure_mean, np.ones(k) / k, mode="valid")
    hp = np.full(theta.size, np.nan)  # no moving average at the record's ends
    hp[k // 2:k // 2 + ma.size] = pressure_mean[k // 2:k // 2 + ma.size] - ma
    starts = np.arange(search[0], search[1], bin_width)
    ring = []
    for a in starts:
        seg = hp[(theta >= a) & (theta < a + bin_width)]
        seg = seg[np.isfinite(seg)]
        ring.append(float(seg.std()) if seg.size >= 3 else np.nan)
    ring = np.array(ring)
    med = float(np.nanmedian(ring))
    hit = np.flatnonzero(np.nan_to_num(ring) > factor * med)
    onset = float(starts[hit[0]]) if hit.size else math.nan
    return {"onset_rad": onset, "onset_deg": math.degrees(onset), "bins_deg": np.degrees(starts).tolist(),
            "ringing_Pa": ring.tolist(), "median_ringing_Pa": med}


def spec_with_ivc(spec, closes):
    """The engine description with the intake valve closing at ``closes`` [rad]."""
    import dataclasses

    v = spec.valves
    return dataclasses.replace(spec, valves=dataclasses.replace(v, intake=dataclasses.replace(v.intake,
                                                                                              closes=closes)))


def model_exponent(spec, temperature_ivc, *, compression_ratio=None, woschni_scale=1.0, pressure_ivc=1.4e5,
                   window=(math.radians(-100.0), math.radians(-40.0)), gas="variable", speed_rpm=FIRED_SPEED,
                   step=math.radians(0.2)):
    """Polytropic exponent the closed-phase model gives for a charge at ``temperature_ivc``.

    Answers whether a lower measured exponent means a pegging error or a hotter charge:
    with temperature-dependent gas properties and Woschni losses to the engine file's wall,
    a hotter charge compresses with a lower exponent. Fitted with :func:`polytropic_fit`
    (n free) on the model pressure of :func:`closed_model.closed_model` from IVC.

    Parameters
    ----------
    spec : EngineSpec
    temperature_ivc : float [K]
    compression_ratio : float, optional
    woschni_scale : float [-]
    pressure_ivc : float [Pa]
    window : (float, float) [rad]
    gas : "constant" or "variable"
    speed_rpm : float [rpm]
    step : float [rad], grid

    Returns
    -------
    dict: ``exponent`` [-], ``error_Pa`` (the apparent pegging error of a model trace that has
    none), ``temperature_ivc_K``, ``woschni_scale``
    """
    from ..models.closed_model import ModelParameters, closed_model

    sp = spec_with(spec, compression_ratio=compression_ratio, woschni_scale=woschni_scale)
    th = np.arange(sp.valves.intake.closes, window[1] + 0.5 * step, step)
    model = closed_model(sp, speed_rpm, th, gas=gas)
    p = model.pressure(ModelParameters(mass=model.mass_from_state(pressure_ivc, temperature_ivc),
                                       temperature_ivc=temperature_ivc))
    f = polytropic_fit(th, p, _volume(th, sp), window)
    return {"exponent": f["exponent"], "error_Pa": f["error_Pa"], "temperature_ivc_K": float(temperature_ivc),
            "woschni_scale": float(woschni_scale), "gas": gas}


# ------------------------------------------------------------------------ estimators
def run_estimator(theta, pressure, spec, speed_rpm, method="mle", window="compression", **options):
    """The one place this study calls the estimators (:func:`enclosed_mass.estimators.estimate`).

    Parameters
    ----------
    theta : array (n,) [rad]; pressure : array (cycles, n) [Pa]; spec : EngineSpec
    speed_rpm : float [rpm]; method : str; window : "compression", "closed" or (start, end) [rad]
    **options : estimator options (``prior_temperature`` [K], ``residual_fraction`` [-], ...)

    Returns
    -------
    dict: ``mean_mass_kg`` (ok cycles), ``std_mass_kg`` (cycle to cycle), ``mean_se_kg`` (mean
    reported per-cycle standard error), ``n_ok``, ``n_cycles``, ``mean_temperature_ivc_K``,
    ``mean_offset_Pa`` (fitted pegging error, measured minus true, where the method fits it),
    ``masses_kg`` (per cycle, NaN where not ok), ``statuses``
    """
    from ..estimators import estimate

    kw = {} if method == "ideal-gas-ivc" else {"window": window}
    res = estimate((theta, pressure), spec, speed_rpm, method=method, **kw, **options)
    ok = [c for c in res.cycles if c.status == "ok" and np.isfinite(c.mass)]
    m = np.array([c.mass for c in ok])
    offs = [c.diagnostics.get("offset") for c in ok]
    offs = [o for o in offs if o is not None]
    nan = math.nan
    return {"method": method, "n_cycles": len(res.cycles), "n_ok": len(ok),
            "mean_mass_kg": float(m.mean()) if m.size else nan,
            "std_mass_kg": float(m.std(ddof=1)) if m.size > 1 else nan,
            "mean_se_kg": float(np.mean([c.standard_error for c in ok])) if ok else nan,
            "mean_temperature_ivc_K": float(np.mean([c.temperature_ivc for c in ok])) if ok else nan,
            "mean_offset_Pa": float(np.mean(offs)) if offs else nan,
            "masses_kg": [float(c.mass) for c in res.cycles], "statuses": [c.status for c in res.cycles]}


def estimate_cases(fired, spec, corrections, temperature_ivc, residual_fraction, reference_kg,
                   implied_temperature=None, effective_ivc=None):
    """Default estimator (``mle``, compression window) on the fired file, stated and corrected.

    Cases: ``stated`` (engine file as given), ``CR+TDC`` (effective CR and TDC shift of the
    motored calibration), ``CR+TDC+T_IVC`` (plus the IVC-temperature prior and residual
    fraction this study derives), the same pegged per cycle at intake BDC
    (:func:`preprocessing.peg_to_intake`), the same with the window ending at -60 and -35 deg (before
    the DME heat release), ``ideal-gas-ivc`` with the derived temperature and, as a
    sensitivity only (it feeds the estimator a temperature derived from the reference), the
    ``mle`` with its prior at ``implied_temperature``.

    Parameters
    ----------
    fired : PressureData
    spec : EngineSpec
    corrections : dict ``compression_ratio`` [-], ``shift_deg`` [deg]
    temperature_ivc : float [K]; residual_fraction : float [-]
    reference_kg : float [kg], trapped reference (air + DME + residual)
    implied_temperature : float [K], optional, the IVC temperature the reference implies
    effective_ivc : float [rad], optional, an intake closing measured on the data (adds the
        ``mle`` case with the engine file's IVC moved there)

    Returns
    -------
    dict ``{case: run_estimator result + error_vs_reference [-], z (error / mean SE)}``
    """
    cr, sh = corrections["compression_ratio"], corrections["shift_deg"]
    th0, p0, sp0 = _corrected(fired, spec, spec.geometry.compression_ratio, 0.0)
    th1, p1, sp1 = _corrected(fired, spec, cr, sh)
    t_opts = {"prior_temperature": temperature_ivc, "residual_fraction": residual_fraction}
    ivc = sp1.valves.intake.closes
    cases = {
        "stated": (th0, p0, sp0, "mle", "compression", {}),
        "CR+TDC": (th1, p1, sp1, "mle", "compression", {}),
        "CR+TDC+T_IVC": (th1, p1, sp1, "mle", "compression", t_opts),
        "CR+TDC+T_IVC, window to -60 deg": (th1, p1, sp1, "mle", (ivc, math.radians(-60.0)), t_opts),
        "CR+TDC+T_IVC, window to -35 deg": (th1, p1, sp1, "mle", (ivc, math.radians(-35.0)), t_opts),
        "ideal-gas-ivc, CR+TDC+T_IVC": (th1, p1, sp1, "ideal-gas-ivc", None,
                                        {"prior_temperature": temperature_ivc,
                                         "residual_fraction": residual_fraction}),
    }
    p1p, _ = peg_to_intake(th1, p1, INTAKE_PRESSURE, window=PEG_WINDOW)
    cases["CR+TDC+T_IVC, pegged per cycle at BDC"] = (th1, p1p, sp1, "mle", "compression", t_opts)
    cases["ideal-gas-ivc, CR+TDC+T_IVC, pegged per cycle at BDC"] = (
        th1, p1p, sp1, "ideal-gas-ivc", None, {"prior_temperature": temperature_ivc,
                                                "residual_fraction": residual_fraction})
    if effective_ivc is not None and math.isfinite(effective_ivc):
        cases[f"CR+TDC+T_IVC, IVC at {math.degrees(effective_ivc):.0f} deg (valve seating)"] = (
            th1, p1, spec_with_ivc(sp1, effective_ivc), "mle", "compression", t_opts)
    if implied_temperature is not None:
        cases["sensitivity: CR+TDC, prior at the reference-implied T_IVC"] = (
            th1, p1, sp1, "mle", "compression",
            {"prior_temperature": implied_temperature, "residual_fraction": residual_fraction})
    out = {}
    for name, (th, p, sp, method, window, opts) in cases.items():
        r = run_estimator(th, p, sp, FIRED_SPEED, method=method, window=window, **opts)
        r["error_vs_reference"] = r["mean_mass_kg"] / reference_kg - 1.0
        r["z"] = (r["mean_mass_kg"] - reference_kg) / r["mean_se_kg"] if r["mean_se_kg"] > 0 else math.nan
        r["compression_ratio"] = sp.geometry.compression_ratio
        r["shift_deg"] = sh if th is th1 else 0.0
        out[name] = r
    return out


# ------------------------------------------------------------------------------ study
def fired_study(data_dir=None, *, cycles=None, estimators=True):
    """Every piece of evidence on the fired file against its stated air flow.

    Parameters
    ----------
    data_dir : str or Path, optional, folder of both files
    cycles : int, optional, first cycles of each file only (faster; the levels are means)
    estimators : bool, run :func:`estimate_cases`

    Returns
    -------
    dict (SI) with ``reference``, ``displaced``, ``levels`` (per file), ``exponents``,
    ``polytropic_fits``, ``residual``, ``blowby``, ``temperature``, ``ivc_angle``,
    ``corrections``, ``estimates`` and ``mean_cycles`` (for figures)
    """
    from ..models.description import load_engine

    files = load_files(data_dir, cycles)
    spec = load_engine("yanmar-l100v")
    cr0 = spec.geometry.compression_ratio
    ref = reference_mass()
    disp = displaced_mass(spec)

    blow = motored_blowby(files["motored"], spec)
    corr = {"compression_ratio": blow["compression_ratio"], "shift_deg": blow["shift_deg"]}

    levels, exps, fits, means = {}, {}, {}, {}
    for key, d in files.items():
        th1, p1, _ = _corrected(d, spec, corr["compression_ratio"], corr["shift_deg"])
        levels[key] = {"stated": cycle_levels(d.theta, d.pressure, spec),
                       "corrected": cycle_levels(th1, p1, spec, corr["compression_ratio"])}
        pm0, pm1 = d.pressure.mean(axis=0), p1.mean(axis=0)
        means[key] = {"stated": (d.theta, pm0), "corrected": (th1, pm1)}
        v0, v1 = _volume(d.theta, spec), _volume(th1, spec, corr["compression_ratio"])
        exps[key] = {"stated": local_exponent(d.theta, pm0, v0), "corrected": local_exponent(th1, pm1, v1)}
        fits[key] = {f"{lo:g}..{hi:g}": polytropic_fit(th1, pm1, v1, (math.radians(lo), math.radians(hi)))
                     for lo, hi in FIT_WINDOWS_DEG}
    # the fired charge compressed with the motored file's exponent (same engine, same speed)
    lo, hi = FIT_WINDOWS_DEG[0]
    n_motored = fits["motored"][f"{lo:g}..{hi:g}"]["exponent"]
    th1, pm1 = means["fired"]["corrected"]
    v1 = _volume(th1, spec, corr["compression_ratio"])
    fits["fired"]["motored exponent"] = polytropic_fit(th1, pm1, v1, (math.radians(lo), math.radians(hi)),
                                                       exponent=n_motored)

    lf = levels["fired"]["corrected"]
    v_ivc = lf["volume_ivc_m3"]
    v_ivc_stated = levels["fired"]["stated"]["volume_ivc_m3"]
    v_evo = float(_volume(spec.valves.exhaust.opens, spec, corr["compression_ratio"]))
    v_tdc = float(_volume(0.0, spec, corr["compression_ratio"]))
    res = residual_gas(lf["evo_mean_Pa"], v_evo, v_tdc, ref["air_kg"], ref["dme_kg"], ref["diesel_kg"],
                       afr_stoich=spec.combustion.afr_stoich)
    trapped = ref["air_kg"] + ref["dme_kg"] + res["residual_kg"]
    r_charge = charge_gas_constant(ref["air_kg"], ref["dme_kg"], res["residual_kg"], res["r_burned"])
    t_in = spec.boundary.intake_temperature
    t_mix = {h: ideal_gas_temperature(t_in, heat_up=h, residual_fraction=res["residual_fraction"],
                                      residual_temperature=res["temperature_residual_K"]) for h in PLAUSIBLE_HEAT_UP}
    t_evidence = t_mix[PLAUSIBLE_HEAT_UP[0]]
    t_req = implied_ivc_temperature(trapped, lf["ivc_mean_Pa"], v_ivc, r_charge)
    temp = {"intake_K": t_in, "plausible_K": [t_mix[h] for h in PLAUSIBLE_HEAT_UP],
            "heat_up_band_K": list(PLAUSIBLE_HEAT_UP), "evidence_K": t_evidence,
            "implied_by_reference_K": t_req,
            "required_heat_up_K": required_heat_up(t_req, t_in, res["residual_fraction"],
                                                   res["temperature_residual_K"]),
            "required_residual_fraction": required_residual_fraction(t_req, t_in, PLAUSIBLE_HEAT_UP[0],
                                                                     res["temperature_residual_K"]),
            "engine_prior_K": _engine_prior(spec), "r_charge": r_charge, "volume_ivc_m3": v_ivc,
            "volume_ivc_stated_m3": v_ivc_stated}
    # temperature the reference implies once the pressure is corrected for the fitted pegging error
    for f in fits["fired"].values():
        f["implied_temperature_K"] = implied_ivc_temperature(trapped, lf["ivc_mean_Pa"] - f["error_Pa"], v_ivc,
                                                             r_charge)
    model_n = [model_exponent(spec, t, compression_ratio=corr["compression_ratio"], woschni_scale=sc,
                              pressure_ivc=lf["ivc_mean_Pa"], window=(math.radians(lo), math.radians(hi)))
               for t, sc in ((t_evidence, 1.0), (t_req, 1.0), (t_req, 3.0))]
    seat = {k: valve_closing_signature(*means[k]["corrected"]) for k in means}
    d_seat = seat["fired"]["onset_deg"] - math.degrees(spec.valves.intake.closes)
    offsets = (-10.0, -5.0, 0.0, 5.0, 10.0) + ((round(d_seat, 1),) if math.isfinite(d_seat) else ())
    ivc_sens = ivc_angle_sensitivity(th1, pm1, spec, t_evidence, r_charge, corr["compression_ratio"],
                                     offsets_deg=offsets)

    out = {"reference": {**ref, "residual_kg": res["residual_kg"], "trapped_kg": trapped,
                         "trapped_mg": trapped * 1e6},
           "displaced": disp, "volumetric_efficiency": ref["air_kg"] / disp["displaced_kg"],
           "levels": levels, "exponents": exps, "polytropic_fits": fits, "residual": res, "blowby": blow,
           "temperature": temp, "ivc_angle": ivc_sens, "model_exponents": model_n, "valve_seating": seat,
           "corrections": corr, "mean_cycles": means, "stated_compression_ratio": cr0,
           "ivc_stated_rad": spec.valves.intake.closes,
           "n_cycles": {k: int(d.pressure.shape[0]) for k, d in files.items()}}
    # pressure-based mass: ideal gas at IVC on the measured pressure with a plausible temperature
    out["pressure_based_kg"] = lf["ivc_mean_Pa"] * v_ivc / (r_charge * t_evidence)
    out["pressure_based_volumetric_efficiency"] = out["pressure_based_kg"] / disp["displaced_kg"]
    # the motored file at the same speed: fresh air only, cold residual (air), same heat-up
    lm = levels["motored"]["corrected"]
    t_mot = t_in + PLAUSIBLE_HEAT_UP[0]
    out["motored_pressure_based_kg"] = lm["ivc_mean_Pa"] * lm["volume_ivc_m3"] / (thermo.air().r * t_mot)
    out["motored_pressure_based_volumetric_efficiency"] = out["motored_pressure_based_kg"] / disp["displaced_kg"]
    out["motored_temperature_K"] = t_mot
    if estimators:
        out["estimates"] = estimate_cases(files["fired"], spec, corr, t_evidence, res["residual_fraction"], trapped,
                                          implied_temperature=t_req,
                                          effective_ivc=out["valve_seating"]["fired"]["onset_rad"])
    return out


def _engine_prior(spec):
    from ..estimators.ideal_gas import engine_prior_temperature

    return engine_prior_temperature(spec)


# ------------------------------------------------------------------------------ table
def evidence_table(result):
    """Rows (cause, measured size, mass change it explains [-]) from :func:`fired_study`.

    "Mass change it explains" is the relative change of the pressure-based mass when that
    cause is corrected as measured (negative: towards the reference); ``gap`` is the
    pressure-based mass over the trapped reference minus 1, with the plausible temperature.
    """
    ref, temp, res = result["reference"], result["temperature"], result["residual"]
    lv = result["levels"]
    f_st, f_co = lv["fired"]["stated"], lv["fired"]["corrected"]
    m_st = lv["motored"]["stated"]
    fits = result["polytropic_fits"]["fired"]
    mfits = result["polytropic_fits"]["motored"]
    blow = result["blowby"]
    c = result["corrections"]
    rows = []

    def row(cause, size, change, note=""):
        rows.append({"cause": cause, "size": size, "mass_change": change, "note": note})

    air_check = ref["air_kg"] * ref["cycles_per_s"]
    row("reference arithmetic", f"{AIR_FLOW:.6g} kg/s / ({FIRED_SPEED:g}/120 cycles/s) = {ref['air_mg']:.1f} mg "
        f"air (x f back: {air_check:.6g} kg/s)", 0.0, "the 0.388 g holds")
    row("reference: DME + residual the meter does not count as air",
        f"DME {ref['dme_mg']:.2f} mg, residual {res['residual_mg']:.1f} mg ({res['residual_fraction'] * 100:.1f} %, "
        f"T_res {res['temperature_residual_K']:.0f} K from p_EVO {f_co['evo_mean_Pa'] * 1e-5:.2f} bar)",
        -(ref["trapped_kg"] / ref["air_kg"] - 1.0), "raises the reference to the trapped mass")
    row("volumetric efficiency of the reference",
        f"{ref['air_mg']:.0f} mg / {result['displaced']['displaced_kg'] * 1e6:.0f} mg (V_d at "
        f"{INTAKE_PRESSURE * 1e-5:.3f} bar, {result['displaced']['temperature_K']:.1f} K) = "
        f"{result['volumetric_efficiency']:.3f}; pressure-based mass implies "
        f"{result['pressure_based_volumetric_efficiency']:.2f} (motored file, air at "
        f"{result['motored_temperature_K']:.0f} K: {result['motored_pressure_based_volumetric_efficiency']:.2f})", 0.0,
        "the reference is plausible for a NA diesel; the pressure-based mass is not")
    row("pegging at intake BDC",
        f"p_BDC {f_st['bdc_mean_Pa'] * 1e-5:.3f} bar vs manifold {INTAKE_PRESSURE * 1e-5:.3f} "
        f"(per-cycle drift +-{f_st['bdc_std_Pa'] * 1e-5:.2f} bar; motored {m_st['bdc_mean_Pa'] * 1e-5:.3f})",
        (INTAKE_PRESSURE - f_st["bdc_mean_Pa"]) / f_st["ivc_mean_Pa"], "mean level already right at BDC")
    row("pressure rise BDC -> IVC (valve open)",
        f"p_IVC {f_st['ivc_mean_Pa'] * 1e-5:.3f} bar = p_BDC x {f_st['ivc_mean_Pa'] / f_st['bdc_mean_Pa']:.2f} for "
        f"V ratio {f_st['volume_ratio_bdc_ivc']:.3f}: exponent {f_st['bdc_to_ivc_exponent']:.2f} "
        f"(motored {m_st['bdc_to_ivc_exponent']:.2f}; closed charge ~1.35)",
        INTAKE_PRESSURE / f_st["ivc_mean_Pa"] - 1.0, "if p_IVC were the manifold pressure")
    key = next(iter(k for k in fits if k != "motored exponent"))
    f_free, f_mot = fits[key], fits["motored exponent"]
    row("pegging error from the compression shape (p = C V^-n + e)",
        f"n free: n {f_free['exponent']:.3f}, e {f_free['error_Pa'] * 1e-5:+.3f} +- "
        f"{f_free['error_std_Pa'] * 1e-5:.3f} bar; n of motored {f_mot['exponent']:.3f}: e "
        f"{f_mot['error_Pa'] * 1e-5:+.3f} bar (motored n free: e {mfits[key]['error_Pa'] * 1e-5:+.3f})",
        -f_mot["error_Pa"] / f_co["ivc_mean_Pa"], f"window {key} deg; change shown for the motored exponent")
    est = result.get("estimates", {})
    if "CR+TDC+T_IVC" in est and math.isfinite(est["CR+TDC+T_IVC"]["mean_offset_Pa"]):
        e = est["CR+TDC+T_IVC"]["mean_offset_Pa"]
        row("pegging error fitted by mle (offset nuisance)", f"{e * 1e-5:+.3f} bar (measured minus true)",
            -e / f_co["ivc_mean_Pa"], "already inside the mle's mass")
    v_ratio = temp["volume_ivc_m3"] / temp["volume_ivc_stated_m3"]
    p_ratio = f_co["ivc_mean_Pa"] / f_st["ivc_mean_Pa"]
    row("effective CR and TDC phase (motored calibration)",
        f"CR {c['compression_ratio']:.2f} (stated {result['stated_compression_ratio']:g}), TDC shift "
        f"{c['shift_deg']:+.2f} deg: V_IVC x{v_ratio:.4f}, p_IVC x{p_ratio:.4f}", v_ratio * p_ratio - 1.0,
        "moves V_IVC and p_IVC little")
    row("IVC temperature",
        f"reference implies {temp['implied_by_reference_K']:.0f} K at p_IVC {f_co['ivc_mean_Pa'] * 1e-5:.3f} bar; "
        f"plausible {temp['plausible_K'][0]:.0f}-{temp['plausible_K'][1]:.0f} K (heat-up "
        f"{temp['heat_up_band_K'][0]:g}-{temp['heat_up_band_K'][1]:g} K, residual above); needs heat-up "
        f"{temp['required_heat_up_K']:.0f} K or residual {temp['required_residual_fraction'] * 100:.0f} %",
        temp["evidence_K"] / temp["implied_by_reference_K"] - 1.0, "if T_IVC were what the reference needs")
    mn = result["model_exponents"]
    row("exponent: pegging error or hot charge? (closed model, variable gas)",
        f"fired n {f_free['exponent']:.3f}, motored {mfits[key]['exponent']:.3f}; model n "
        f"{mn[0]['exponent']:.3f} at {mn[0]['temperature_ivc_K']:.0f} K / Woschni x{mn[0]['woschni_scale']:g}, "
        f"{mn[1]['exponent']:.3f} at {mn[1]['temperature_ivc_K']:.0f} K / x{mn[1]['woschni_scale']:g}, "
        f"{mn[2]['exponent']:.3f} at {mn[2]['temperature_ivc_K']:.0f} K / x{mn[2]['woschni_scale']:g}", 0.0,
        "a hot charge lowers n as an offset does: the shape does not decide")
    row("absolute level over the gas exchange",
        f"fired: exhaust stroke {f_st['exhaust_stroke_mean_Pa'] * 1e-5:.3f} bar, intake stroke "
        f"{f_st['intake_stroke_mean_Pa'] * 1e-5:.3f} bar; motored {m_st['exhaust_stroke_mean_Pa'] * 1e-5:.3f} / "
        f"{m_st['intake_stroke_mean_Pa'] * 1e-5:.3f} bar (manifolds {INTAKE_PRESSURE * 1e-5:.3f}); per-cycle "
        f"BDC-IVC level correlation {f_st['bdc_ivc_correlation']:.2f}", 0.0,
        "level not trustworthy as an absolute (fired exhaust stroke below the back pressure)")
    row("blow-by (motored, EVO)",
        f"p_EVO {blow['p_evo_measured_Pa'] * 1e-5:.3f} bar measured vs {blow['p_evo_model_Pa'] * 1e-5:.3f} model: "
        f"<= {blow['mass_loss_bound'] * 100:.0f} % lost IVC..EVO", 0.0,
        "the meter sees blow-by air: no gap at IVC; lowers late compression only")
    ia = result["ivc_angle"]
    row("IVC angle +-5 deg", f"pV/(rT) at IVC-5 / IVC+5: x{ia[-5.0] / ia[0.0]:.3f} / x{ia[5.0] / ia[0.0]:.3f}",
        ia[-5.0] / ia[0.0] - 1.0, "change shown for an IVC 5 deg earlier")
    vs = result["valve_seating"]
    extra = [k for k in ia if k not in (-10.0, -5.0, 0.0, 5.0, 10.0)]
    if extra and math.isfinite(vs["fired"]["onset_deg"]):
        k = extra[0]
        row("IVC at the valve-seating ringing",
            f"ringing burst from {vs['fired']['onset_deg']:.0f} deg (fired) / {vs['motored']['onset_deg']:.0f} deg "
            f"(motored), {max(vs['fired']['ringing_Pa']) * 1e-5:.2f} bar vs median "
            f"{vs['fired']['median_ringing_Pa'] * 1e-5:.3f}; stated IVC {math.degrees(result['ivc_stated_rad']):.0f}",
            ia[k] / ia[0.0] - 1.0, "pV/(rT) at the seating, same T")
    return rows


def estimate_table(result):
    """Rows of the estimator runs of :func:`estimate_cases` against the trapped reference."""
    ref = result["reference"]["trapped_kg"]
    rows = []
    for name, e in result.get("estimates", {}).items():
        rows.append({"case": name, "method": e["method"], "compression_ratio": e["compression_ratio"],
                     "shift_deg": e["shift_deg"], "mass_mg": e["mean_mass_kg"] * 1e6,
                     "se_mg": e["mean_se_kg"] * 1e6, "scatter_mg": e["std_mass_kg"] * 1e6,
                     "temperature_ivc_K": e["mean_temperature_ivc_K"], "offset_bar": e["mean_offset_Pa"] * 1e-5,
                     "n_ok": e["n_ok"], "n_cycles": e["n_cycles"], "error": e["error_vs_reference"],
                     "error_vs_air": e["mean_mass_kg"] / result["reference"]["air_kg"] - 1.0, "z": e["z"],
                     "reference_mg": ref * 1e6})
    return rows


def table_markdown(result):
    """The evidence table as Markdown (edge units)."""
    gap = result["pressure_based_kg"] / result["reference"]["trapped_kg"] - 1.0
    head = (f"Pressure-based mass (ideal gas at IVC, measured p_IVC, T {result['temperature']['evidence_K']:.0f} K): "
            f"{result['pressure_based_kg'] * 1e6:.0f} mg against the trapped reference "
            f"{result['reference']['trapped_mg']:.0f} mg (air {result['reference']['air_mg']:.1f} mg): "
            f"{gap * 100:+.0f} %.\n\n")
    lines = ["| cause | measured | mass change it explains | note |", "|---|---|---|---|"]
    for r in evidence_table(result):
        lines.append(f"| {r['cause']} | {r['size']} | {r['mass_change'] * 100:+.1f} % | {r['note']} |")
    est = estimate_table(result)
    if est:
        lines += ["", "| estimate (fired, 1799.9 rpm) | CR | TDC shift [deg] | mass [mg] | SE [mg] | "
                  "cycle scatter [mg] | T_IVC [K] | offset [bar] | ok | error vs trapped ref | vs air | z |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in est:
            lines.append(f"| {r['case']} ({r['method']}) | {r['compression_ratio']:.2f} | {r['shift_deg']:.2f} | "
                         f"{r['mass_mg']:.0f} | {r['se_mg']:.1f} | {r['scatter_mg']:.1f} | "
                         f"{r['temperature_ivc_K']:.0f} | {r['offset_bar']:+.3f} | {r['n_ok']}/{r['n_cycles']} | "
                         f"{r['error'] * 100:+.1f} % | {r['error_vs_air'] * 100:+.1f} % | {r['z']:.1f} |")
    return head + "\n".join(lines)
