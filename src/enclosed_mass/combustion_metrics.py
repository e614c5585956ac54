r"""Per-cycle indicated and combustion metrics of measured pressure: IMEP, peak pressure,
mass-fraction-burned angles.

- IMEP: :math:`\oint p\,dV / V_d`, gross over the compression and expansion strokes
  (-180..180 deg), net over the whole four-stroke cycle (-360..360 deg); trapezoidal in
  the volume. An offset of the pressure does not change either (a closed loop).
- MFB angles from the single-zone net heat release (apparent heat release) with a constant
  ratio of specific heats :math:`\gamma` of the engine file's gas,

  .. math:: dQ_n = \frac{\gamma}{\gamma - 1} p\,dV + \frac{1}{\gamma - 1} V\,dp,

  accumulated from IVC to EVO and normalised between its minimum before and its maximum
  after combustion (wall losses make it fall before and after the burn). This one needs
  the absolute pressure: an estimator's fitted pegging offset is removed first.

A metric is NaN where the cycle's samples do not cover its span or hold a non-finite value
(the MFB angles also where the pressure, offset removed, is not positive).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .physics import geometry as geo

__all__ = ["CombustionMetrics", "METRIC_COLUMNS", "imep", "net_heat_release", "burn_angles", "cycle_metrics",
           "ratio_of_specific_heats", "wall_heat"]

_TWO_PI = 2.0 * math.pi

METRIC_COLUMNS = ("imep_gross", "imep_net", "pmax", "pmax_angle", "mfb10", "mfb50", "mfb90")
"""Fields of :class:`CombustionMetrics` (SI: Pa, rad)."""


@dataclass(frozen=True)
class CombustionMetrics:
    """Per-cycle metrics, arrays of shape (n_cycles,).

    Attributes
    ----------
    imep_gross, imep_net : ndarray [Pa]
    pmax : ndarray [Pa], peak pressure (pegging offset removed when one was given)
    pmax_angle : ndarray [rad], its crank angle, firing TDC at 0
    mfb10, mfb50, mfb90 : ndarray [rad], angles of 10, 50, 90 % of the net heat release
    """

    imep_gross: np.ndarray
    imep_net: np.ndarray
    pmax: np.ndarray
    pmax_angle: np.ndarray
    mfb10: np.ndarray
    mfb50: np.ndarray
    mfb90: np.ndarray

    def __len__(self) -> int:
        return len(self.imep_net)


def ratio_of_specific_heats(spec) -> float:
    r""":math:`\gamma = 1 + r / c_v` [-] of the engine file's constant gas (``gas.r``, ``gas.cv``)."""
    return 1.0 + spec.gas.r / spec.gas.cv


def imep(theta, pressure, volume, displacement, span):
    """Indicated mean effective pressure [Pa] of one cycle over a crank-angle span.

    Parameters
    ----------
    theta : array [rad], increasing, uniform
    pressure : array [Pa], same shape
    volume : array [m3], same shape
    displacement : float [m3], displaced volume :math:`V_d`
    span : (float, float) [rad], e.g. (-pi, pi) gross, (-2 pi, 2 pi) net. A span of
        720 deg closes the loop over the grid's wrap-around when the data end one step
        short of it.

    Returns
    -------
    float [Pa], NaN when the samples do not cover ``span`` or a value there is not finite
    """
    return float(_imep_rows(np.asarray(theta, dtype=float), np.asarray(pressure, dtype=float)[None, :],
                            np.asarray(volume, dtype=float), displacement, span)[0])


def _imep_rows(theta, pressure, volume, displacement, span):
    """:func:`imep` of every row of ``pressure`` (cycles, n) [Pa] at once: array (cycles,) [Pa]."""
    out = np.full(pressure.shape[0], math.nan)
    step = (theta[-1] - theta[0]) / (theta.size - 1)
    tol = 1e-6 * step
    a, b = span
    full = b - a >= 2 * _TWO_PI - tol
    if full:
        if theta[-1] - theta[0] < 2 * _TWO_PI - step - tol:
            return out
        sel = slice(None)
    else:
        if theta[0] > a + tol or theta[-1] < b - tol:
            return out
        sel = (theta >= a - tol) & (theta <= b + tol)
    p = pressure[:, sel]
    v = volume[sel]
    ok = np.all(np.isfinite(p), axis=1)
    p = p[ok]
    work = np.sum(0.5 * (p[:, 1:] + p[:, :-1]) * np.diff(v), axis=1)
    if full and theta[-1] - theta[0] < 2 * _TWO_PI - tol:
        work += 0.5 * (p[:, -1] + p[:, 0]) * (v[0] - v[-1])  # the last step back to the first sample
    out[ok] = work / displacement
    return out


def net_heat_release(pressure, volume, gamma):
    """Cumulative single-zone net heat release [J] (0 at the first sample).

    Parameters
    ----------
    pressure : array (..., n) [Pa], absolute
    volume : array (n,) [m3]
    gamma : float [-], ratio of specific heats

    References
    ----------
    Heywood (1988), Internal Combustion Engine Fundamentals, eq. 9.28.
    """
    p = np.asarray(pressure, dtype=float)
    v = np.asarray(volume, dtype=float)
    dq = (gamma / (gamma - 1.0)) * 0.5 * (p[..., 1:] + p[..., :-1]) * np.diff(v) \
        + (1.0 / (gamma - 1.0)) * 0.5 * (v[1:] + v[:-1]) * np.diff(p)
    return _cumulative(dq)


def _cumulative(increments):
    """Running sum along the last axis with a 0 first: (..., n - 1) -> (..., n)."""
    return np.concatenate((np.zeros(increments.shape[:-1] + (1,)), np.cumsum(increments, axis=-1)), axis=-1)


def burn_angles(theta, heat_release, fractions=(0.1, 0.5, 0.9)):
    """Crank angles [rad] where the normalised heat release reaches ``fractions``.

    The release is normalised between its minimum before its maximum (start of
    combustion) and that maximum (end); each angle is the first crossing after the start,
    linearly interpolated.

    Parameters
    ----------
    theta : array [rad]
    heat_release : array [J], cumulative, same shape
    fractions : sequence of float [-], in (0, 1)

    Returns
    -------
    ndarray [rad], NaN for all if the release is not finite or does not rise
    """
    q = np.asarray(heat_release, dtype=float)
    out = np.full(len(fractions), math.nan)
    if q.size < 3 or not np.all(np.isfinite(q)):
        return out
    i_end = int(np.argmax(q))
    i_start = int(np.argmin(q[:i_end + 1]))
    rise = q[i_end] - q[i_start]
    if not rise > 0:
        return out
    x = (q[i_start:i_end + 1] - q[i_start]) / rise
    th = np.asarray(theta, dtype=float)[i_start:i_end + 1]
    for k, f in enumerate(fractions):
        j = int(np.argmax(x >= f))  # first sample at or past f (x ends at 1)
        if j == 0:
            out[k] = th[0]
        else:
            out[k] = th[j - 1] + (f - x[j - 1]) / (x[j] - x[j - 1]) * (th[j] - th[j - 1])
    return out


def wall_heat(theta, pressure, volume, mass, spec, speed_rpm):
    r"""Cumulative wall heat [J] of Woschni's law over the closed phase (0 at the first sample).

    The engine file's Woschni constants (``c1_closed``; ``c2_combustion`` after its ignition
    angle, against a motored pressure polytropic from the first sample with :math:`\gamma`),
    the gas temperature :math:`T = p V / (m r)` at the cycle's mass: the virtual engine's
    law, evaluated on the measured pressure.

    Parameters
    ----------
    theta : array (n,) [rad], from IVC (the first sample is the reference state)
    pressure : array (..., n) [Pa], absolute (several cycles: one a row)
    volume : array (n,) [m3]
    mass : float or array (...,) [kg], trapped mass (of each cycle)
    spec : EngineSpec, geometry, ``heat_transfer``, gas r and cv, combustion ignition
    speed_rpm : float [rpm]

    References
    ----------
    Woschni (1967), SAE 670931; the paper's eqs. (3)-(4).
    """
    from .physics.heat_transfer import wall_heat_loss, woschni_coefficient, woschni_gas_velocity

    g, ht = spec.geometry, spec.heat_transfer
    w = ht.woschni
    pressure = np.asarray(pressure, dtype=float)
    mass = np.asarray(mass, dtype=float)[..., None]
    temperature = pressure * volume / (mass * spec.gas.r)
    area = geo.wall_area(theta, g.bore, g.stroke, g.rod, g.compression_ratio)
    p1, v1, t1 = pressure[..., :1], volume[0], temperature[..., :1]
    p_mot = p1 * (v1 / volume) ** ratio_of_specific_heats(spec)
    c2 = np.where(theta > spec.combustion.ignition, w.c2_combustion, 0.0)
    vel = woschni_gas_velocity(w.c1_closed, geo.mean_piston_speed(g.stroke, speed_rpm), c2,
                               geo.displacement_volume(g.bore, g.stroke), t1, p1, v1, pressure, p_mot)
    h = woschni_coefficient(pressure, temperature, g.bore, vel, w.coefficient * w.scale)
    rate = wall_heat_loss(h, area, temperature, ht.wall_temperature) / geo.angular_speed(speed_rpm)
    return _cumulative(0.5 * (rate[..., 1:] + rate[..., :-1]) * np.diff(theta))


def cycle_metrics(theta, pressure, spec, offset=None, mass=None, speed_rpm=None) -> CombustionMetrics:
    """IMEP, peak pressure and MFB angles of every cycle.

    Parameters
    ----------
    theta : array [rad], shape (n,), uniform, firing TDC at 0
    pressure : array [Pa], shape (n_cycles, n) or (n,)
    spec : EngineSpec, geometry, valve timing (IVC..EVO for the heat release) and gas
    offset : array [Pa], shape (n_cycles,), optional
        Pegging offset of each cycle's pressure (e.g. the estimator's fitted offset),
        removed for the peak pressure and the heat release; NaN or None: none removed.
    mass : array [kg], shape (n_cycles,), optional
        Trapped mass of each cycle (the estimate): the MFB angles then come from the net
        heat release plus the wall heat of the engine file's Woschni law
        (:func:`wall_heat`, needs ``speed_rpm``), which removes the early bias of the net
        release (wall losses during the burn, about 1.4 deg in MFB50 on the virtual
        engine); a NaN entry takes the median of the finite ones. None: from the net heat
        release alone.
    speed_rpm : float [rpm], with ``mass``

    Returns
    -------
    CombustionMetrics
    """
    theta = np.asarray(theta, dtype=float)
    p_all = np.atleast_2d(np.asarray(pressure, dtype=float))
    n = p_all.shape[0]
    off = np.zeros(n) if offset is None else np.nan_to_num(np.asarray(offset, dtype=float), nan=0.0)
    g = spec.geometry
    vol = geo.volume(theta, g.bore, g.stroke, g.rod, g.compression_ratio)
    vd = geo.displacement_volume(g.bore, g.stroke)
    gamma = ratio_of_specific_heats(spec)
    ivc, evo = spec.valves.intake.closes, spec.valves.exhaust.opens
    step = (theta[-1] - theta[0]) / (theta.size - 1)
    closed = (theta >= ivc - 1e-9) & (theta <= evo + 1e-9)
    covers_closed = theta[0] <= ivc + step and theta[-1] >= evo - step
    masses = None
    if mass is not None:
        if speed_rpm is None:
            raise ValueError("cycle_metrics: mass needs speed_rpm (the wall heat of Woschni's law)")
        masses = np.asarray(mass, dtype=float)
        finite = masses[np.isfinite(masses) & (masses > 0)]
        masses = np.where(np.isfinite(masses) & (masses > 0), masses, np.median(finite) if finite.size else np.nan)
    cols = {c: np.full(n, math.nan) for c in METRIC_COLUMNS}
    cols["imep_gross"] = _imep_rows(theta, p_all, vol, vd, (-math.pi, math.pi))
    cols["imep_net"] = _imep_rows(theta, p_all, vol, vd, (-_TWO_PI, _TWO_PI))
    if not covers_closed:
        return CombustionMetrics(**cols)
    theta_c, vol_c = theta[closed], vol[closed]
    pc = p_all[:, closed] - off[:, None]
    finite = np.flatnonzero(np.all(np.isfinite(pc), axis=1))
    j = np.argmax(pc[finite], axis=1)
    cols["pmax"][finite], cols["pmax_angle"][finite] = pc[finite, j], theta_c[j]
    burned = finite[np.all(pc[finite] > 0, axis=1)]  # an absolute pressure: its heat release
    q = net_heat_release(pc[burned], vol_c, gamma)
    if masses is not None:
        heat = np.isfinite(masses[burned])
        q[heat] += wall_heat(theta_c, pc[burned[heat]], vol_c, masses[burned[heat]], spec, speed_rpm)
    for i, qi in zip(burned, q):
        cols["mfb10"][i], cols["mfb50"][i], cols["mfb90"][i] = burn_angles(theta_c, qi)
    return CombustionMetrics(**cols)
