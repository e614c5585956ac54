r"""Calibrate an engine description to bench reference masses at a few steady points.

What pressure alone cannot resolve varies slowly over the map: the IVC temperature, the
effective compression ratio, the TDC phase, the gas's cv level and, where the reference is
fresh air, the residual gas. A few steady points with a reference
(:mod:`enclosed_mass.reference`) fix them jointly.

The quantities :math:`q` and their model
    * IVC temperature over the map (the estimator's temperature prior)

      .. math:: T_{IVC} = T_{im} + a_0 + a_1 (N - N_0) + a_2 (p_{IVC} - p_0)

      with the mean-cycle pressure at IVC as load proxy; :math:`N_0, p_0` the means over the
      points. The prior of :math:`a_0` is the engine file's default heat-up and residual
      correction (:func:`~enclosed_mass.estimators.ideal_gas.engine_prior_temperature`);
    * the effective compression ratio (``geometry.compression_ratio``);
    * the TDC phase :math:`\delta`: the file's angle of the true firing TDC, so the corrected
      angle is :math:`\theta_{file} - \delta`;
    * the cv scale (``gas.cv`` of a constant-gas engine file is multiplied by it);
    * the residual gas fraction :math:`x_r` of the fresh-air references
      (:func:`~enclosed_mass.reference.trapped_mass_from_fresh_air`), only if a point has one.

The per-point mass :math:`\hat m_i(q)` is the estimator the user will run
(:func:`enclosed_mass.estimators.estimate` on the point's mean cycle, with the engine
description and temperature prior of :math:`q`). Each quantity has a Gaussian prior
:math:`q \sim N(\mu, \sigma^2)` (:func:`prior_uncertainty`). In whitened coordinates
:math:`z = (q - \mu)/\sigma` the fit minimises

.. math:: \sum_i \left(\frac{\hat m_i(q) - m_{ref,i}(q)}{s_i}\right)^2 + |z|^2,
          \qquad s_i^2 = \sigma_{ref,i}^2 + (f\,m_{ref,i})^2

(:math:`f` a model floor, default 0.5 %: the per-point scatter a smooth map model does not
explain) by Gauss-Newton: the Jacobian by forward differences (a fixed physical step per
quantity: 5 K, 5 K per 1000 rpm and per bar, 0.15 compression ratio, 0.15 deg, 0.75 % cv,
0.01 residual), each step capped at 10 of those, up to 8 iterations. The posterior covariance is
:math:`C_z = (J^T J + I)^{-1}`; standard errors are its diagonal in physical units.
Two quantities with :math:`|corr| > 0.9` cannot be separated by the points, and a quantity
whose posterior standard deviation exceeds 0.9 of its prior is prior-dominated: both are
warnings.

Leave-one-point-out: the fit without point :math:`i` (from the prior, as the full fit, up to
3 Gauss-Newton iterations; point :math:`i`'s reference never enters it), then the estimator
run on point :math:`i` with it; its error against the reference, and its standard error
:math:`\sqrt{J_i C_{-i} J_i^T\,s_i^2 + (f m_i)^2}` (against the true mass; add the reference's
own uncertainty to compare with the reference).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .engine_file import EngineSpec, write_engine
from .preprocessing import shift_phase
from .reference import (ReferencePoint, geometric_capacity, plausibility, trapped_mass_from_fresh_air)

__all__ = ["QUANTITIES", "PointResult", "ReferenceCalibration", "prior_uncertainty", "point_engine",
           "temperature_ivc_model", "calibrate_to_reference", "write_calibrated_engine", "read_calibration",
           "estimate_calibrated", "CORRELATION_LIMIT",
           "PRIOR_DOMINATED"]

QUANTITIES = ("temperature_ivc_offset", "temperature_ivc_per_rpm", "temperature_ivc_per_pa", "compression_ratio",
              "tdc_phase", "cv_scale", "residual_fraction")
"""Calibrated quantities, SI: [K], [K/rpm], [K/Pa], [-], [rad], [-], [-]."""
CORRELATION_LIMIT = 0.9
PRIOR_DOMINATED = 0.9
_TEMPERATURE_METHODS = ("mle", "ekf", "ukf", "ideal-gas-ivc")
_DEFAULT_RESIDUAL = 0.05
# finite-difference step of each quantity (SI); a Gauss-Newton step is capped at _MAX_STEP of them
_FD_STEP = {"temperature_ivc_offset": 5.0, "temperature_ivc_per_rpm": 5.0 / 1000.0, "temperature_ivc_per_pa": 5.0 / 1e5,
            "compression_ratio": 0.15, "tdc_phase": math.radians(0.15), "cv_scale": 0.0075,
            "residual_fraction": 0.01}
_MAX_STEP = 10.0


def prior_uncertainty(spec: EngineSpec) -> dict:
    """Prior standard deviation of each calibrated quantity (SI, see :data:`QUANTITIES`).

    The one place the priors come from. Defaults (issue 8's declared sizes): compression
    ratio 0.3, TDC phase 0.3 deg, cv level 1.5 %, IVC temperature 15 K, its slopes 10 K per
    1000 rpm and 10 K per bar, residual fraction 0.03. Once engine files carry an
    ``[uncertainty]`` table, point this function at ``spec.uncertainty``.
    """
    return {"temperature_ivc_offset": 15.0, "temperature_ivc_per_rpm": 10.0 / 1000.0,
            "temperature_ivc_per_pa": 10.0 / 1e5, "compression_ratio": 0.3, "tdc_phase": math.radians(0.3),
            "cv_scale": 0.015, "residual_fraction": 0.03}


def temperature_ivc_model(intake_temperature, speed_rpm, load_pressure, offset, per_rpm, per_pa,
                          speed_center, load_center):
    r"""IVC temperature [K] of the map model :math:`T_{im} + a_0 + a_1 (N - N_0) + a_2 (p_{IVC} - p_0)`.

    Parameters
    ----------
    intake_temperature : float [K]
    speed_rpm : float [rpm]
    load_pressure : float [Pa], the load proxy (mean-cycle pressure at IVC)
    offset : float [K], a0
    per_rpm : float [K/rpm], a1
    per_pa : float [K/Pa], a2
    speed_center : float [rpm], N0
    load_center : float [Pa], p0
    """
    return intake_temperature + offset + per_rpm * (speed_rpm - speed_center) + per_pa * (load_pressure - load_center)


def point_engine(spec: EngineSpec, point: ReferencePoint, compression_ratio=None, cv_scale=1.0) -> EngineSpec:
    """The engine description at a point: its intake state and ignition, and the calibrated
    compression ratio and cv level."""
    b = spec.boundary
    boundary = dataclasses.replace(
        b, intake_pressure=point.intake_pressure if math.isfinite(point.intake_pressure) else b.intake_pressure,
        intake_temperature=point.intake_temperature if math.isfinite(point.intake_temperature)
        else b.intake_temperature)
    combustion = spec.combustion if not math.isfinite(point.ignition) else dataclasses.replace(
        spec.combustion, ignition=point.ignition)
    geometry = spec.geometry if compression_ratio is None else dataclasses.replace(
        spec.geometry, compression_ratio=float(compression_ratio))
    gas = spec.gas if cv_scale == 1.0 else dataclasses.replace(spec.gas, cv=spec.gas.cv * float(cv_scale))
    return spec.replace(boundary=boundary, combustion=combustion, geometry=geometry, gas=gas)


@dataclass(frozen=True)
class PointResult:
    """One point of a calibration (SI).

    Attributes
    ----------
    row : int, POINTS.csv row
    file : str
    speed_rpm : float [rpm]
    load_pressure : float [Pa], mean-cycle pressure at IVC
    reference_trapped : float [kg], reference as trapped mass (at the fitted residual fraction)
    reference_std : float [kg]
    reference_before : float [kg], the reference as trapped mass at the prior residual fraction
    reference_left_out : float [kg], ... at the residual fraction fitted without the point
    mass_before : float [kg], the estimator with the engine file as it is
    mass_after : float [kg], with the calibration of all points
    mass_left_out : float [kg], with the calibration of the other points
    left_out_std : float [kg], predicted standard error of ``mass_left_out``
    temperature_ivc : float [K], calibrated IVC temperature of the point
    """

    row: int
    file: str
    speed_rpm: float
    load_pressure: float
    reference_trapped: float
    reference_std: float
    reference_before: float
    reference_left_out: float
    mass_before: float
    mass_after: float
    mass_left_out: float
    left_out_std: float
    temperature_ivc: float

    @property
    def error_before(self) -> float:
        """Relative error of the engine file as it is [-]."""
        return self.mass_before / self.reference_before - 1.0

    @property
    def error_after(self) -> float:
        """Relative error with the calibration of all points [-]."""
        return self.mass_after / self.reference_trapped - 1.0

    @property
    def error_left_out(self) -> float:
        """Relative error with the calibration of the other points [-]."""
        return self.mass_left_out / self.reference_left_out - 1.0


@dataclass(frozen=True)
class ReferenceCalibration:
    """Result of :func:`calibrate_to_reference`.

    Attributes
    ----------
    names : tuple of str, fitted quantities (subset of :data:`QUANTITIES`)
    values, std, prior_mean, prior_std : dict name -> float (SI)
    correlation : array (q, q)
    spec : EngineSpec, calibrated (compression ratio, cv)
    speed_center : float [rpm], N0
    load_center : float [Pa], p0
    points : tuple of PointResult
    left_out : tuple of (row, file, reason), points not used
    warnings : tuple of str
    method : str, window : str
    """

    names: tuple
    values: dict
    std: dict
    prior_mean: dict
    prior_std: dict
    correlation: np.ndarray
    spec: EngineSpec
    speed_center: float
    load_center: float
    points: tuple
    left_out: tuple
    warnings: tuple
    method: str
    window: str = "compression"
    extra: dict = field(default_factory=dict)

    def temperature_ivc(self, intake_temperature: float, speed_rpm: float, load_pressure: float) -> float:
        """Calibrated IVC temperature [K] at a point (see :func:`temperature_ivc_model`)."""
        v = self.values
        return temperature_ivc_model(intake_temperature, speed_rpm, load_pressure,
                                     v.get("temperature_ivc_offset", self.prior_mean["temperature_ivc_offset"]),
                                     v.get("temperature_ivc_per_rpm", 0.0), v.get("temperature_ivc_per_pa", 0.0),
                                     self.speed_center, self.load_center)

    def left_out_cycles(self, i: int, pressure=None):
        r"""Per-cycle masses of point ``i`` with the calibration of the other points.

        Parameters
        ----------
        i : int, index into ``points``
        pressure : array (cycles, n) [Pa], optional, default the cycles the point was fitted on

        Returns
        -------
        (masses [kg], standard_errors [kg], ok) : arrays per cycle; the standard error is
        :math:`\sqrt{s_{noise}^2 + s_{cal}^2}` with the estimator's pressure-noise part (its
        temperature and pegging uncertainties switched off: the calibration carries them)
        and the point's left-out calibration standard error ``left_out_std``.
        """
        problem = self.extra["problem"]
        q = problem.q(self.extra["left_out_z"][i])
        p = problem.cycles[i][2] if pressure is None else np.atleast_2d(pressure)
        noise_only = {"temperature_std": 0.0, "offset_std": 0.0} if self.method == "ideal-gas-ivc" else {}
        saved = problem.options
        problem.options = {**saved, **noise_only}
        try:
            res = problem.mass(i, q, pressure=p, temperature_std=None if self.method == "ideal-gas-ivc" else 1e-3)
        finally:
            problem.options = saved
        se = np.sqrt(res.standard_errors**2 + self.points[i].left_out_std**2)
        return res.masses, se, res.ok

    def calibration_table(self) -> dict:
        """The ``[calibration]`` table of the calibrated engine file (edge units)."""
        v, s = self.values, self.std
        # compression ratio and cv are in place in [geometry] and [gas]: repeated here for the record only
        out = {"applied_in_place": [n for n in ("compression_ratio", "cv_scale") if n in self.names],
               "method": self.method, "window": self.window, "points": len(self.points),
               "speed_center_rpm": float(self.speed_center), "load_center_bar": float(self.load_center * 1e-5)}
        edge = {"temperature_ivc_offset": ("temperature_ivc_offset_K", 1.0),
                "temperature_ivc_per_rpm": ("temperature_ivc_per_krpm_K", 1000.0),
                "temperature_ivc_per_pa": ("temperature_ivc_per_bar_K", 1e5),
                "compression_ratio": ("compression_ratio", 1.0), "tdc_phase": ("tdc_phase_deg", 180.0 / math.pi),
                "cv_scale": ("cv_scale", 1.0), "residual_fraction": ("residual_fraction", 1.0)}
        for n in self.names:
            key, f = edge[n]
            out[key] = float(f"{v[n] * f:.6g}")
            out[key.replace("_K", "") + "_std" + ("_K" if key.endswith("_K") else "")] = float(f"{s[n] * f:.4g}")
        if "tdc_phase" not in self.names:
            out["tdc_phase_deg"] = 0.0
        return out


# ---------------------------------------------------------------------------- the fit
def _point_cycles(data, per_point, max_cycles):
    """(theta, mean cycle, the cycles the point's mass is estimated on)."""
    theta, pressure = (data.theta, data.pressure) if hasattr(data, "pressure") else data
    p = np.atleast_2d(np.asarray(pressure, dtype=float))
    good = np.all(np.isfinite(p), axis=1)
    if not good.any():
        raise ValueError("no cycle with finite pressure")
    mean_p = p[good].mean(axis=0)
    if per_point == "mean_cycle":
        return np.asarray(theta, dtype=float), mean_p, mean_p[None, :]
    rows = np.flatnonzero(good)
    if rows.size > max_cycles:
        rows = rows[np.round(np.linspace(0, rows.size - 1, max_cycles)).astype(int)]
    return np.asarray(theta, dtype=float), mean_p, p[rows]


def _load(theta, mean_p, spec):
    ivc = spec.valves.intake.closes
    return float(np.interp(ivc, theta, mean_p))


class _NoMass(ValueError):
    """The estimator accepts fewer than half the cycles of a point at some quantities."""


class _Problem:
    """The estimator at each point as a function of the quantities (whitened coordinates)."""

    def __init__(self, spec, points, cycles, loads, names, mu, sigma, method, window, options, speed_center,
                 load_center, floor):
        self.spec, self.points, self.cycles, self.loads = spec, points, cycles, loads
        self.names, self.mu, self.sigma = names, mu, sigma
        self.method, self.window, self.options = method, window, options
        self.speed_center, self.load_center, self.floor = speed_center, load_center, floor
        self.evaluations = 0

    def q(self, z):
        return {n: self.mu[n] + self.sigma[n] * zi for n, zi in zip(self.names, z)}

    def full(self, q):
        out = {n: self.mu[n] for n in self.mu}
        out.update(q)
        return out

    def temperature(self, i, q):
        q = self.full(q)
        pe = point_engine(self.spec, self.points[i])
        return temperature_ivc_model(pe.boundary.intake_temperature, self.points[i].speed_rpm, self.loads[i],
                                     q["temperature_ivc_offset"], q["temperature_ivc_per_rpm"],
                                     q["temperature_ivc_per_pa"], self.speed_center, self.load_center)

    def mass(self, i, q, pressure=None, temperature_std=None):
        """Estimated mass(es) [kg] of point i (mean cycle, or the given cycles) at quantities q."""
        from .estimators import estimate

        q = self.full(q)
        pt = self.points[i]
        spec = point_engine(self.spec, pt, q["compression_ratio"], q["cv_scale"])
        theta, p = self.cycles[i][0], (self.cycles[i][2] if pressure is None else pressure)
        t_ivc = self.temperature(i, q)
        opts = dict(self.options)
        if self.method == "ideal-gas-ivc":
            opts["temperature_ivc"] = t_ivc
            if temperature_std is not None:
                opts["temperature_std"] = temperature_std
        else:
            opts["prior_temperature"] = t_ivc
            if temperature_std is not None:
                opts["prior_temperature_std"] = temperature_std
        if q["tdc_phase"] != 0.0:
            # resample onto the same grid: a shifted grid would move samples across the window edges
            theta, p = shift_phase(theta, p, -q["tdc_phase"], kind="cubic")
        res = estimate((theta, p), spec, pt.speed_rpm, method=self.method, window=self.window, **opts)
        self.evaluations += 1
        if pressure is not None:
            return res
        ok = res.ok
        # the point's mass is the mean over the cycles the estimator accepts (all, for a mean cycle)
        return float(np.mean(res.masses[ok])) if ok.sum() >= 0.5 * ok.size else math.nan

    def reference(self, i, q):
        q = self.full(q)
        pt = self.points[i]
        if pt.reference_kind == "trapped":
            return pt.reference_mass, pt.reference_std
        scale = self._fresh_to_trapped(q["residual_fraction"])
        return pt.reference_mass * scale, pt.reference_std * scale

    def _fresh_to_trapped(self, x_r):
        c = self.spec.combustion
        return trapped_mass_from_fresh_air(1.0, float(np.clip(x_r, 0.0, 0.9)), air_fuel_equivalence=c.air_fuel_equivalence,
                                           afr_stoich=c.afr_stoich, premixed=self.spec.gas.charge == "premixed")

    def scale(self, i):
        ref, std = self.reference(i, {})
        return math.sqrt(std**2 + (self.floor * ref) ** 2)

    def residuals(self, z, idx):
        q = self.q(z)
        out = []
        for i in idx:
            m = self.mass(i, q)
            if not math.isfinite(m):
                raise _NoMass(f"row {self.points[i].row}: the estimator accepts fewer than half the cycles at "
                                 + ", ".join(f"{n} = {v:.4g}" for n, v in q.items()))
            ref, _ = self.reference(i, q)
            out.append((m - ref) / self.scale(i))
        return np.array(out)

    def jacobian(self, z, idx, r0):
        jac = np.empty((len(idx), len(z)))
        for k, n in enumerate(self.names):
            for sign in (1.0, -1.0):  # backward where the estimator refuses the forward step
                step = sign * _FD_STEP[n] / self.sigma[n]
                dz = np.array(z, dtype=float)
                dz[k] += step
                try:
                    jac[:, k] = (self.residuals(dz, idx) - r0) / step
                    break
                except _NoMass:
                    if sign < 0:
                        raise
        return jac

    def limit(self, z_old, z_new):
        """The step z_old -> z_new capped at _MAX_STEP finite-difference steps per quantity,
        and its size in finite-difference steps."""
        fd = np.array([_FD_STEP[n] / self.sigma[n] for n in self.names])
        dz = np.clip(z_new - z_old, -_MAX_STEP * fd, _MAX_STEP * fd)
        return z_old + dz, float(np.max(np.abs(dz) / fd))


def _solve(jac, r0, z0):
    """Gauss-Newton step with the unit prior in whitened coordinates; returns (z, C_z)."""
    a = jac.T @ jac + np.eye(jac.shape[1])
    cov = np.linalg.inv(a)
    z = cov @ (jac.T @ (jac @ z0 - r0))
    return z, cov


def _gauss_newton(problem, idx, z, iterations, first=None, start=None):
    """Gauss-Newton with the unit prior over the points ``idx`` from ``z``.

    ``first`` (dict, dict) is filled with the Jacobian and residuals at the start
    (``start`` gives them instead of evaluating). Returns (z, C_z, J, r at z, note).
    """
    note = ""
    for it in range(max(1, int(iterations))):
        if it == 0 and start is not None:
            jac, r0 = start
        else:
            r0 = problem.residuals(z, idx)
            jac = problem.jacobian(z, idx, r0)
        if it == 0 and first is not None:
            first[0]["jacobian"], first[1]["residuals"] = jac, r0
        z_new, _ = _solve(jac, r0, z)
        z_new, step = problem.limit(z, z_new)
        for _halving in range(4):  # backtrack where the estimator refuses the new quantities
            try:
                problem.residuals(z_new, idx)
                break
            except _NoMass:
                z_new, step = 0.5 * (z + z_new), 0.5 * step
        else:
            note = "Gauss-Newton stopped: the estimator refuses the quantities of the next step"
            break
        z = z_new
        if step < 0.02:  # a fiftieth of a finite-difference step
            break
    else:
        note = (f"Gauss-Newton did not settle in {iterations} iterations (last step {step:.3f} "
                "finite-difference steps)")
    r = problem.residuals(z, idx)
    jac = problem.jacobian(z, idx, r)
    cov = np.linalg.inv(jac.T @ jac + np.eye(jac.shape[1]))
    return z, cov, jac, r, note


def calibrate_to_reference(points, spec: EngineSpec, *, data=None, method: str = "mle", window="compression",
                           estimate_options=None, quantities=None, model_floor: float = 0.005, iterations: int = 8,
                           progress: bool = False, left_out=(), refit_left_out: int = 3,
                           per_point: str = "cycles", max_cycles: int = 20,
                           prior_std_override: dict | None = None) -> ReferenceCalibration:
    """Fit the engine description's uncertain quantities to reference masses at steady points.

    Parameters
    ----------
    points : sequence of ReferencePoint
    spec : EngineSpec, the engine description as the user has it
    data : sequence, optional
        Per point a PressureData or (theta [rad], pressure (cycles, n) [Pa]); default read from
        ``point.file`` with :func:`enclosed_mass.io.read_pressure`.
    method : str, the estimator the user will run: mle, ekf, ukf or ideal-gas-ivc
    window : str or (start, end) [rad], its window
    estimate_options : dict, further options of the estimator
    quantities : sequence of str, optional, subset of :data:`QUANTITIES` to fit (default: all
        that apply; ``cv_scale`` needs a constant-gas engine file, ``residual_fraction`` a
        fresh-air reference)
    model_floor : float [-], relative per-point model scatter added to the reference's
    iterations : int, most Gauss-Newton iterations (it stops when a step moves every quantity
        by less than 0.02 of its finite-difference step; a step is capped at 10 of them)
    progress : bool, tqdm bar over the points
    left_out : sequence of (row, file, reason), points already left out (reported)
    per_point : {"cycles", "mean_cycle"}
        The point's estimated mass: the mean of the per-cycle estimates (the estimator as the
        user runs it; default) or the estimate of the mean cycle (faster, but a nonlinear
        estimator with a prior weighs a mean cycle's lower noise differently)
    max_cycles : int, per_point="cycles": at most this many cycles per point, evenly spaced
    prior_std_override : dict, optional, prior standard deviations (SI) replacing
        :func:`prior_uncertainty`'s, e.g. a huge one to see what the data alone ask for
    refit_left_out : int, Gauss-Newton iterations of each leave-one-point-out fit (from the
        prior, its first step with the full fit's first Jacobian)

    Returns
    -------
    ReferenceCalibration

    Raises
    ------
    ValueError
        Unsupported method, unknown quantity, or no usable point.
    """
    if method not in _TEMPERATURE_METHODS:
        raise ValueError(f"method {method!r} has no temperature prior to calibrate; accepted {list(_TEMPERATURE_METHODS)}")
    if per_point not in ("cycles", "mean_cycle"):
        raise ValueError(f"per_point = {per_point!r}; accepted 'cycles' or 'mean_cycle'")
    from .io import read_pressure

    warnings, dropped = [], list(left_out)
    usable, cycles, loads = [], [], []
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(points), unit="point", desc="reading points")
    for k, pt in enumerate(points):
        try:
            d = data[k] if data is not None else read_pressure(pt.file, convention=pt.angle_convention,
                                                                pressure_unit=pt.pressure_unit, speed_rpm=pt.speed_rpm)
            theta, mean_p, fit_p = _point_cycles(d, per_point, max_cycles)
        except (ValueError, OSError) as exc:
            dropped.append((pt.row, str(pt.file), f"row {pt.row}: pressure file cannot be used: {exc}"))
            continue
        finally:
            if bar is not None:
                bar.update(1)
        pe = point_engine(spec, pt)
        b, g = pe.boundary, pe.geometry
        cap = geometric_capacity(g.bore, g.stroke, g.compression_ratio, b.intake_pressure, b.intake_temperature,
                                 spec.gas.r)
        trapped = pt.reference_mass if pt.reference_kind == "trapped" else trapped_mass_from_fresh_air(
            pt.reference_mass, _DEFAULT_RESIDUAL, air_fuel_equivalence=spec.combustion.air_fuel_equivalence,
            afr_stoich=spec.combustion.afr_stoich, premixed=spec.gas.charge == "premixed")
        why = plausibility(trapped, cap)
        if why:
            dropped.append((pt.row, str(pt.file), f"row {pt.row}: {why}; left out"))
            continue
        usable.append(pt)
        cycles.append((theta, mean_p, fit_p))
        loads.append(_load(theta, mean_p, pe))
    if bar is not None:
        bar.close()
    if not usable:
        raise ValueError("no usable point: " + "; ".join(r for _, _, r in dropped))

    prior_std = prior_uncertainty(spec)
    base = point_engine(spec, usable[0])
    from .estimators.ideal_gas import engine_prior_temperature

    offset0 = engine_prior_temperature(base) - base.boundary.intake_temperature
    mu = {"temperature_ivc_offset": offset0, "temperature_ivc_per_rpm": 0.0, "temperature_ivc_per_pa": 0.0,
          "compression_ratio": spec.geometry.compression_ratio, "tdc_phase": 0.0, "cv_scale": 1.0,
          "residual_fraction": _DEFAULT_RESIDUAL}
    speeds = np.array([p.speed_rpm for p in usable])
    if quantities is None:
        names = ["temperature_ivc_offset", "compression_ratio", "tdc_phase", "cv_scale"]
        if np.ptp(speeds) > 0:
            names.insert(1, "temperature_ivc_per_rpm")
        if np.ptp(loads) > 0.01 * np.mean(loads):
            names.insert(2, "temperature_ivc_per_pa")
        if spec.gas.model != "constant":
            names.remove("cv_scale")
            warnings.append("cv_scale not fitted: the engine file's gas is not 'constant' (no cv level to scale)")
        if any(p.reference_kind == "fresh_air" for p in usable):
            names.append("residual_fraction")
    else:
        names = list(quantities)
        bad = [n for n in names if n not in QUANTITIES]
        if bad:
            raise ValueError(f"unknown quantities {bad}; accepted {list(QUANTITIES)}")
    prior_std = {**prior_std, **(prior_std_override or {})}
    problem = _Problem(spec, usable, cycles, loads, names, mu, prior_std, method, window, dict(estimate_options or {}),
                       float(speeds.mean()), float(np.mean(loads)), model_floor)
    idx = list(range(len(usable)))
    z = np.zeros(len(names))
    before = [problem.mass(i, problem.q(z)) for i in idx]
    if not np.all(np.isfinite(before)):
        bad = [usable[i].row for i in idx if not np.isfinite(before[i])]
        raise ValueError(f"the estimator accepts fewer than half the cycles of row(s) {bad} with the engine file "
                         "as it is")
    jac0, r0 = {}, {}
    z, cov, jac, r_hat, note = _gauss_newton(problem, idx, z, iterations, first=(jac0, r0))
    if note:
        warnings.append(note)
    cov = np.linalg.inv(jac.T @ jac + np.eye(len(names)))
    q_hat = problem.q(z)
    sd = np.sqrt(np.diag(cov))
    corr = cov / np.outer(sd, sd)
    for a in range(len(names)):
        for b in range(a + 1, len(names)):
            if abs(corr[a, b]) > CORRELATION_LIMIT:
                warnings.append(f"the points cannot separate {names[a]} and {names[b]} (correlation "
                                f"{corr[a, b]:+.2f}): only a combination of the two is calibrated")
        if sd[a] > PRIOR_DOMINATED:
            warnings.append(f"{names[a]} is prior-dominated (posterior standard deviation {sd[a]:.2f} of its prior's)")
    if len(usable) < len(names):
        warnings.append(f"{len(usable)} point(s) for {len(names)} quantities: the priors carry the rest")

    results = []
    after = [problem.mass(i, q_hat) for i in idx]
    loo, loo_z = idx, []
    if progress and len(idx) > 1:
        from tqdm.auto import tqdm

        loo = tqdm(idx, unit="point", desc="leave-one-point-out")
    for i in loo:
        keep = [j for j in idx if j != i]
        if keep:
            # the fit without point i, from the prior as the full fit (its first Jacobian rows
            # do not depend on point i's reference)
            zk, ck, _, _, _ = _gauss_newton(problem, keep, np.zeros(len(names)), refit_left_out,
                                            start=(jac0["jacobian"][keep], r0["residuals"][keep]))
        else:
            zk, ck = np.zeros(len(names)), np.eye(len(names))
        loo_z.append(zk)
        q_k = problem.q(zk)
        m_loo = problem.mass(i, q_k)
        ref, ref_std = problem.reference(i, q_hat)
        ref0, _ = problem.reference(i, {})
        ref_k, _ = problem.reference(i, q_k)
        s_i = problem.scale(i)
        r_i = problem.residuals(zk, [i])
        j_i = problem.jacobian(zk, [i], r_i)[0]
        se = math.sqrt(float(j_i @ ck @ j_i) * s_i**2 + (model_floor * ref_k) ** 2)
        results.append(PointResult(usable[i].row, str(usable[i].file), usable[i].speed_rpm, loads[i], ref, ref_std,
                                   ref0, ref_k, before[i], after[i], m_loo, se, problem.temperature(i, q_hat)))
    values = {n: float(q_hat[n]) for n in names}
    std = {n: float(s * prior_std[n]) for n, s in zip(names, sd)}
    cal_spec = spec.replace(
        geometry=dataclasses.replace(spec.geometry, compression_ratio=values.get("compression_ratio",
                                                                                 spec.geometry.compression_ratio)),
        gas=dataclasses.replace(spec.gas, cv=spec.gas.cv * values.get("cv_scale", 1.0)))
    return ReferenceCalibration(tuple(names), values, std, {n: mu[n] for n in names},
                                {n: prior_std[n] for n in names}, corr, cal_spec, problem.speed_center,
                                problem.load_center, tuple(results), tuple(dropped), tuple(warnings), method,
                                window if isinstance(window, str) else "custom",
                                {"evaluations": problem.evaluations, "problem": problem, "z": z, "covariance_z": cov,
                                 "jacobian": jac, "left_out_z": loo_z})


def write_calibrated_engine(calibration: ReferenceCalibration, path, header: str = "") -> Path:
    """Write the calibrated engine file: the fields that exist (compression ratio, cv) in
    place, the rest in a ``[calibration]`` table (edge units, with standard errors)."""
    import tomli_w

    path = Path(path)
    write_engine(calibration.spec, path, header=header)
    with path.open("a", encoding="utf-8") as fh:
        fh.write("\n" + tomli_w.dumps({"calibration": calibration.calibration_table()}))
    return path


def read_calibration(path) -> dict:
    """The ``[calibration]`` table of a calibrated engine file, in SI.

    Returns
    -------
    dict with ``temperature_ivc_offset`` [K], ``temperature_ivc_per_rpm`` [K/rpm],
    ``temperature_ivc_per_pa`` [K/Pa], ``speed_center`` [rpm], ``load_center`` [Pa],
    ``tdc_phase`` [rad], ``method``, ``window``

    Raises
    ------
    ValueError
        The file has no ``[calibration]`` table, or it lacks the IVC-temperature offset.
    """
    import tomllib

    path = Path(path)
    doc = tomllib.loads(path.read_text(encoding="utf-8"))
    table = doc.get("calibration")
    if not isinstance(table, dict) or "temperature_ivc_offset_K" not in table:
        raise ValueError(f"{path}: no [calibration] table with temperature_ivc_offset_K "
                         "(write one with 'enclosed-mass calibrate-reference')")
    return {"temperature_ivc_offset": float(table["temperature_ivc_offset_K"]),
            "temperature_ivc_per_rpm": float(table.get("temperature_ivc_per_krpm_K", 0.0)) / 1000.0,
            "temperature_ivc_per_pa": float(table.get("temperature_ivc_per_bar_K", 0.0)) / 1e5,
            "speed_center": float(table.get("speed_center_rpm", 0.0)),
            "load_center": float(table.get("load_center_bar", 0.0)) * 1e5,
            "tdc_phase": math.radians(float(table.get("tdc_phase_deg", 0.0))),
            "method": table.get("method", "mle"), "window": table.get("window", "compression")}


def estimate_calibrated(data, engine_path, speed_rpm: float, *, intake_temperature: float | None = None,
                        method: str | None = None, window=None, temperature_std: float | None = None, **options):
    """Per-cycle masses with a calibrated engine file: its compression ratio and cv, the TDC
    phase of its ``[calibration]`` table applied to the data, and per cycle the IVC-temperature
    prior of its map model at this speed and the cycle's own pressure at IVC.

    This is the estimator hook the engine file cannot yet express (until the estimators read
    the ``[calibration]`` table themselves).

    Parameters
    ----------
    data : PressureData or (theta [rad], pressure (cycles, n) [Pa])
    engine_path : str or Path, written by :func:`write_calibrated_engine`
    speed_rpm : float [rpm]
    intake_temperature : float [K], optional, default the engine file's
    method, window : default the ones the file was calibrated for
    temperature_std : float [K], optional, the prior's (or ideal-gas-ivc's) temperature
        uncertainty; default the estimator's
    **options : passed to :func:`enclosed_mass.estimators.estimate`

    Returns
    -------
    EstimateResult
    """
    from .engine_file import load_engine
    from .estimators import estimate
    from .estimators.base import EstimateResult

    spec = load_engine(engine_path)
    cal = read_calibration(engine_path)
    method = method or cal["method"]
    window = window or cal["window"]
    if method not in _TEMPERATURE_METHODS:
        raise ValueError(f"method {method!r} has no temperature prior; accepted {list(_TEMPERATURE_METHODS)}")
    theta, pressure = (data.theta, data.pressure) if hasattr(data, "pressure") else data
    theta = np.asarray(theta, dtype=float)
    pressure = np.atleast_2d(np.asarray(pressure, dtype=float))
    if cal["tdc_phase"] != 0.0:
        theta, pressure = shift_phase(theta, pressure, -cal["tdc_phase"], kind="cubic")
    t_in = spec.boundary.intake_temperature if intake_temperature is None else float(intake_temperature)
    key = "temperature_ivc" if method == "ideal-gas-ivc" else "prior_temperature"
    std_key = "temperature_std" if method == "ideal-gas-ivc" else "prior_temperature_std"
    cycles = []
    info = {}
    for c in range(pressure.shape[0]):
        p_ivc = float(np.interp(spec.valves.intake.closes, theta, pressure[c]))
        t_ivc = temperature_ivc_model(t_in, speed_rpm, p_ivc if math.isfinite(p_ivc) else cal["load_center"],
                                      cal["temperature_ivc_offset"], cal["temperature_ivc_per_rpm"],
                                      cal["temperature_ivc_per_pa"], cal["speed_center"], cal["load_center"])
        opts = {**options, key: t_ivc}
        if temperature_std is not None:
            opts[std_key] = temperature_std
        res = estimate((theta, pressure[c:c + 1]), spec, speed_rpm, method=method, window=window, **opts)
        cycles.append(res.cycles[0])
        info = res.parameters
    return EstimateResult(tuple(cycles), method, {**info, "calibration": cal, "temperature_per_cycle": True})
