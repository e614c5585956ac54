r"""Is measured pressure plausible for this engine, in this unit, and absolute?

A reader sees only numbers; with the engine description more can be checked. Three
features of a compression trace do not depend on the operating point much:

- near intake BDC (-180 deg) the cylinder pressure is close to the intake manifold
  pressure (0.15..4 times the engine file's ``intake_pressure_bar`` covers throttled
  idle to boost);
- between intake valve closing and -30 deg the compression is nearly polytropic,
  :math:`p V^n = C` with :math:`n = 1.1..1.45`, whatever the pressure unit (the fit of
  :math:`\ln p` against :math:`\ln V` is scale-free), but not if a constant was
  removed: gauge (relative) pressure rises from near zero, which the fit sees as a
  far too large exponent;
- the peak is 2..300 bar.

A trace with a polytropic shape but a level 10x (100x, ...) off is in another unit than
the one it was read with; one that is not polytropic and starts near zero is gauge
pressure. The bands are wide, so two units can both pass them (psi read as kPa is 0.145x
the true level: a naturally aspirated trace then looks like deep throttling). When the
unit read puts the BDC pressure far from the engine's intake pressure and another unit
puts it much nearer (:data:`UNIT_PREFERENCE_RATIO`), the trace is refused naming that
unit: a unit the check rejects never gives a number.
"""

from __future__ import annotations

import numpy as np

from enclosed_mass.physics import geometry, polytropic
from enclosed_mass.io._common import PLAUSIBLE_PEAK_BAR, PRESSURE_UNITS
from enclosed_mass.io.pressure_data import PressureData, PressureFileError
from enclosed_mass.physics.angles import RAD_PER_DEG

__all__ = [
    "POLYTROPIC_EXPONENT_RANGE",
    "BDC_TO_INTAKE_RANGE",
    "UNPEGGED_RESIDUAL_SHARE",
    "UNPEGGED_NOISE_MULTIPLE",
    "check_pressure_plausibility",
    "compression_exponent",
]

POLYTROPIC_EXPONENT_RANGE = (1.1, 1.45)
"""Plausible polytropic exponent [-] of compression from IVC to -30 deg (wall losses
lower it below the isentropic 1.33..1.4 of air-fuel charges, never near 1)."""

BDC_TO_INTAKE_RANGE = (0.15, 4.0)
"""Plausible ratio [-] of the pressure near intake BDC to the engine file's intake
pressure (throttled idle .. strong boost)."""

UNIT_PREFERENCE_RATIO = 4.0
"""A trace plausible in its unit is still refused when another unit puts its BDC pressure
this many times nearer (ratio of the log distances' exponentials) the engine file's intake
pressure: e.g. as kPa 0.15x the intake pressure, as psi 1.05x."""

_COMPRESSION_END = -30.0 * RAD_PER_DEG
# a unit the file states wins over --pressure-unit (io._common.resolve_unit)
_HEADER_UNIT = " where the file does not state one; where its header does, correct it there"
_BDC_HALF_WIDTH = 10.0 * RAD_PER_DEG


def _wrapped(theta):
    """Angles folded into one cycle -2*pi..2*pi [rad] (records may start at -pi)."""
    return np.mod(theta + 2 * np.pi, 4 * np.pi) - 2 * np.pi


def compression_exponent(theta, pressure, volume, window):
    r"""Polytropic exponent of a trace over a window (:func:`enclosed_mass.physics.polytropic.exponent`).

    Parameters
    ----------
    theta : array [rad], shape (n,)
    pressure : array [Pa], shape (n,)
        One trace (e.g. the median cycle); any unit (the slope is scale-free).
    volume : array [m3], shape (n,)
    window : (float, float) [rad]
        Angles fitted (after folding into -2*pi..2*pi).

    Returns
    -------
    float [-]
        n of :math:`p V^n = C`; NaN when the window holds fewer than 5 samples or a
        pressure <= 0 (which no absolute pressure has).
    """
    w = _wrapped(np.asarray(theta, dtype=float))
    m = (w >= window[0]) & (w <= window[1])
    p = np.asarray(pressure, dtype=float)[m]
    v = np.asarray(volume, dtype=float)[m]
    if m.sum() < 5:
        return float("nan")
    return polytropic.exponent(v, p)


def check_pressure_plausibility(data: PressureData, spec, *, intake_pressure=None, strict=False):
    """Check that pressure data fit the engine: unit, absolute level, compression.

    Uses the median of the cycles without problems (see ``data.cycle_problems``), or
    of all complete cycles when most have problems.

    Parameters
    ----------
    data : PressureData
        Pressure [Pa] as read (``data.source_unit`` names the unit it was read in, for
        the advice; Pa when unknown).
    spec : EngineSpec
        Geometry (volume), intake valve closing (start of the compression fit) and
        ``boundary.intake_pressure`` [Pa].
    intake_pressure : float [Pa], optional
        Intake manifold pressure of this operating point, if known (default the
        engine file's).
    strict : bool
        Raise instead of returning messages.

    Returns
    -------
    tuple of str
        Problems in user words, empty when the data are plausible, e.g.
        ``"pressures look like MPa (peak 4.1 'bar', BDC 0.01 'bar'); use
        --pressure-unit MPa"`` or ``"pressure looks relative (gauge): ..."``.

    Raises
    ------
    PressureFileError
        With ``strict``, when there is a problem (all messages joined).
    """
    msgs = _check(data, spec, intake_pressure)
    if strict and msgs:
        raise PressureFileError(data.source, "; ".join(msgs))
    return msgs


def _check(data, spec, intake_pressure):
    good = data.good_cycles
    if good.sum() < 0.5 * data.n_cycles:
        # most cycles flagged (e.g. every peak a "spike" in the wrong unit): use all
        # complete cycles, the level check is what tells
        good = np.isfinite(data.pressure).all(axis=1)
    if not good.any():
        return ("no complete cycle; nothing to check the pressure level on",)
    unit = data.source_unit or "Pa"
    per_unit = PRESSURE_UNITS.get(unit, 1.0)
    p_med = np.median(data.pressure[good], axis=0)  # [Pa] as read
    try:  # checked as the estimators will see it: the run's TDC offset and intake pegging applied
        theta, p_med = _prepared(data.theta, p_med, spec)
    except ValueError as exc:
        return (str(exc),)
    g = spec.geometry
    vol = geometry.volume(theta, g.bore, g.stroke, g.rod, g.compression_ratio)
    p_in = float(spec.boundary.intake_pressure if intake_pressure is None else intake_pressure)
    lo_pk, hi_pk = PLAUSIBLE_PEAK_BAR
    lo_n, hi_n = POLYTROPIC_EXPONENT_RANGE
    lo_b, hi_b = BDC_TO_INTAKE_RANGE

    w = _wrapped(theta)
    bdc_mask = np.abs(w + np.pi) <= _BDC_HALF_WIDTH
    bdc = float(p_med[bdc_mask].mean()) if bdc_mask.sum() >= 2 else None
    peak = float(p_med.max())
    ivc = float(_wrapped(np.asarray(spec.valves.intake.closes)))
    n = compression_exponent(theta, p_med, vol, (ivc, _COMPRESSION_END))
    shape_ok = np.isfinite(n) and lo_n <= n <= hi_n
    # the offset only where the shape is off (the unpegged reading here, the gauge advice below)
    n_off, dp, positive = ((np.nan, np.nan, False) if shape_ok else
                           _unpegged_shape(p_med, vol, (w >= ivc) & (w <= _COMPRESSION_END)))
    # unpegged (a level error the fits' offset takes): polytropic with an offset, the level
    # plausible as read and once it is added (below the band as read, the fits do not find
    # the offset: the gauge advice below, with the offset's figure)
    if (np.isfinite(n_off) and positive and bdc is not None
            and lo_b <= bdc / p_in and lo_b <= (bdc + dp) / p_in <= hi_b
            and lo_pk <= (peak + dp) / 1e5 <= hi_pk):  # the unit read is plausible once the level error is added
        return ()

    def as_read(pa):  # value as the file had it, in its unit
        return f"{pa / per_unit:.3g} '{unit}'"

    def level_ok(scale):
        pk = peak * scale / 1e5
        ok = lo_pk <= pk <= hi_pk
        if bdc is not None:
            ok = ok and lo_b <= bdc * scale / p_in <= hi_b
        return ok

    def distance(scale):  # of the BDC pressure from the intake pressure [-], log
        return 0.0 if bdc is None or bdc <= 0 else abs(float(np.log(bdc * scale / p_in)))

    # the other units that make the level plausible, nearest the intake pressure first
    fits = sorted((u for u in PRESSURE_UNITS if u != unit and level_ok(PRESSURE_UNITS[u] / per_unit)),
                  key=lambda u: distance(PRESSURE_UNITS[u] / per_unit))

    where = f"peak {as_read(peak)}" + ("" if bdc is None else f", BDC {as_read(bdc)}")
    intake = f"the engine's intake pressure {p_in / 1e5:.3g} bar"
    # a removed constant: low start, not polytropic, but a peak of cylinder size
    gauge_like = (
        bdc is not None and bdc < lo_b * p_in and not shape_ok and lo_pk <= peak / 1e5 <= hi_pk
    )
    if gauge_like:
        n_txt = "not defined (pressure <= 0)" if not np.isfinite(n) else f"{n:.2f}"
        add = (f"about {dp / 1e5:.3g} bar: the offset that makes the compression polytropic, n {n_off:.2f}"
               if np.isfinite(n_off) and dp > 0 else f"about {p_in / 1e5:.3g} bar")
        return (
            f"pressure looks relative (gauge) or unpegged, not absolute: BDC {bdc / 1e5:.3g} bar against "
            f"{intake}, peak {peak / 1e5:.3g} bar, compression exponent from IVC to -30 deg "
            f"{n_txt} (absolute pressure gives {lo_n:g}..{hi_n:g}); add the ambient or intake "
            f"pressure ({add}) to the data, or peg each cycle (--pegging intake with the run's "
            "--intake-pressure; enclosed_mass.preprocessing.peg_to_intake or peg_polytropic)",
        )
    msgs = []
    if level_ok(1.0) and fits and (shape_ok or not np.isfinite(n)):
        u = fits[0]
        alt = PRESSURE_UNITS[u] / per_unit
        if distance(1.0) - distance(alt) > np.log(UNIT_PREFERENCE_RATIO):
            msgs.append(
                f"the pressure unit is probably wrong: read as {unit} the BDC pressure is "
                f"{bdc / p_in:.3g} x {intake}, read as {u} {bdc * alt / p_in:.3g} x; use "
                f"--pressure-unit {u} (pressure_unit='{u}'){_HEADER_UNIT}, or, if the engine did run at an "
                f"intake pressure near {bdc / 1e5:.3g} bar, state it in the engine file "
                "([boundary] intake_pressure_bar)"
            )
    if not level_ok(1.0):
        if fits and (shape_ok or not np.isfinite(n)):
            u = fits[0]
            msgs.append(
                f"pressures look like {u} ({where}, against {intake}); use "
                f"--pressure-unit {u} (pressure_unit='{u}'){_HEADER_UNIT}"
            )
        else:
            bdc_txt = "" if bdc is None else f", BDC {bdc / 1e5:.3g} bar against {intake}"
            msgs.append(
                f"pressure level implausible: peak {peak / 1e5:.3g} bar{bdc_txt}; expected a "
                f"peak of {lo_pk:g}..{hi_pk:g} bar and a BDC pressure of {lo_b:g}..{hi_b:g} "
                "times the intake pressure; check the unit, the sensor scaling and the pegging"
            )
    if np.isfinite(n) and not shape_ok and not msgs and np.isfinite(n_off) and bdc is not None:
        # polytropic once the level is corrected, but that level does not fit the intake pressure
        msgs.append(
            f"compression from IVC to -30 deg is polytropic (n {n_off:.2f}) with a level error of "
            f"{-dp / 1e5:+.3g} bar, but without it BDC is {(bdc + dp) / 1e5:.3g} bar, "
            f"{(bdc + dp) / p_in:.3g} x {intake} (accepted {lo_b:g}..{hi_b:g} x): check the intake "
            "pressure (--intake-pressure, a conditions table's intake_pressure_bar), the unit and the pegging"
        )
    if np.isfinite(n) and not shape_ok and not msgs:
        cr = _implied_compression_ratio(theta, p_med, spec, ivc)
        cr_txt = "" if cr is None else (
            f"; with n = 1.3 the trace implies a compression ratio of {cr:.3g} "
            f"(engine file {g.compression_ratio:g})"
        )
        msgs.append(
            f"compression from IVC ({np.rad2deg(ivc):.4g} deg) to -30 deg has the polytropic "
            f"exponent {n:.3f}, expected {lo_n:g}..{hi_n:g}{cr_txt}; check the compression "
            "ratio, the TDC phasing (angle offset) and the pegging"
        )
    return tuple(msgs)


UNPEGGED_RESIDUAL_SHARE = 0.01
"""Largest RMS residual [-], as a share of the pressure rise from IVC to -30 deg, of the
polytropic-with-offset fit that reads a trace as unpegged rather than of another shape (or
:data:`UNPEGGED_NOISE_MULTIPLE` times the trace's white noise, where that is larger)."""

UNPEGGED_NOISE_MULTIPLE = 1.5
"""The RMS residual of that fit [x the white noise] still read as noise: one cycle of 0.05 bar
noise at 2000 rpm 5 bar leaves 1.1 % of its rise, and was refused as another shape."""


def _prepared(theta, p_med, spec):
    """The median trace with the engine file's ``[indicating]`` TDC offset and intake pegging
    (:func:`enclosed_mass.io.conditions.prepare_pressure`), as the estimators see it."""
    from enclosed_mass.io.conditions import prepare_pressure

    theta, p = prepare_pressure(theta, p_med[None, :], spec)
    return np.asarray(theta, dtype=float), np.asarray(p, dtype=float)[0]


def _unpegged_shape(p_med, volume, m):
    """(n [-], offset to add [Pa], every sample positive) of the polytropic-with-offset fit
    (:func:`~enclosed_mass.physics.polytropic.exponent_and_offset`) over the samples ``m`` (IVC
    to -30 deg); NaNs where the exponent leaves :data:`POLYTROPIC_EXPONENT_RANGE` or the fit's
    residual passes :data:`UNPEGGED_RESIDUAL_SHARE` of the rise (a shape no level error explains)."""
    if m.sum() < 5:
        return np.nan, np.nan, False
    p = p_med[m]
    n, dp, rms = polytropic.exponent_and_offset(volume[m], p)
    lo_n, hi_n = POLYTROPIC_EXPONENT_RANGE
    rise = float(p.max() - p.min())
    # the white noise (second differences) is no shape error: a single noisy cycle's residual is its noise
    noise = float(np.std(np.diff(p, 2)) / np.sqrt(6.0)) if p.size > 3 else 0.0
    limit = max(UNPEGGED_RESIDUAL_SHARE * rise, UNPEGGED_NOISE_MULTIPLE * noise)
    if not (np.isfinite(n) and lo_n <= n <= hi_n and rise > 0 and rms <= limit):
        return np.nan, np.nan, False
    # no estimator takes a non-positive sample (gauge pressure near IVC): the offset is advice then
    return float(n), float(dp), bool(np.all(p > 0))


def _implied_compression_ratio(theta, p_med, spec, ivc, n=1.3):
    """Compression ratio [-] that makes p(-30 deg)/p(IVC) polytropic with exponent ``n``."""
    g = spec.geometry
    w = _wrapped(theta)
    i0 = int(np.argmin(np.abs(w - ivc)))
    i1 = int(np.argmin(np.abs(w - _COMPRESSION_END)))
    if p_med[i0] <= 0 or p_med[i1] <= p_med[i0]:
        return None
    ratio = (p_med[i1] / p_med[i0]) ** (1.0 / n)  # V(IVC) / V(-30)
    vd = geometry.displacement_volume(g.bore, g.stroke)
    x0 = (geometry.volume(theta[i0], g.bore, g.stroke, g.rod, 2.0) - vd) / vd  # swept part
    x1 = (geometry.volume(theta[i1], g.bore, g.stroke, g.rod, 2.0) - vd) / vd
    # V = Vd (c + x), c = 1/(CR - 1): (c + x0) = ratio (c + x1)
    if ratio <= 1:
        return None
    c = (x0 - ratio * x1) / (ratio - 1)
    return None if c <= 0 else float(1 + 1 / c)
