r"""Calibrate an engine description to bench reference masses at a few steady points.

What pressure alone cannot resolve varies slowly over the map: the IVC temperature, the
effective compression ratio, the TDC phase, the gas's cv level and, where the reference is
fresh air, the residual gas. A few steady points with a reference
(:mod:`enclosed_mass.calibrate.bench_reference`) fix them jointly.

The quantities :math:`q` and their model
    * IVC temperature over the map (the estimator's temperature prior)

      .. math:: T_{IVC} = T_{im} + a_0 + a_1 (N - N_0) + a_2 (p_{IVC} - p_0)

      with the pressure at IVC as load proxy (:func:`~enclosed_mass.estimators.ivc_pressure.map_load_pressure`,
      of the mean cycle here, of each cycle in ``estimate``); :math:`N_0, p_0` the means over
      the points. The prior of :math:`a_0` is the engine file's default heat-up and residual
      correction (:func:`~enclosed_mass.estimators.ideal_gas.engine_prior_temperature`);
      for mle, ekf and ukf this map (and the residual fraction) is all that is fitted by
      default (see :func:`calibrate_to_reference`);
    * the effective compression ratio (``geometry.compression_ratio``);
    * the TDC phase :math:`\delta`: the file's angle of the true firing TDC, so the corrected
      angle is :math:`\theta_{file} - \delta`;
    * the cv scale (``gas.cv`` of a constant-gas engine file is multiplied by it);
    * the residual gas fraction :math:`x_r` of the fresh-air references
      (:func:`~enclosed_mass.calibrate.bench_reference.trapped_mass_from_fresh_air`), only if a point has one.

The per-point mass :math:`\hat m_i(q)` is the estimator the user will run:
:func:`enclosed_mass.estimators.estimate` on the point's cycles (the mean of the per-cycle
estimates) or its mean cycle, with the engine description of :math:`q` as a calibrated engine
file (:class:`~enclosed_mass.models.description.CalibrationTable`), which ``estimate`` applies itself (TDC
phase, per-cycle IVC-temperature prior of the map, residual fraction): the fit sees exactly
what ``enclosed-mass estimate --engine CALIBRATED.toml`` computes. Each quantity has a Gaussian prior
:math:`q \sim N(\mu, \sigma^2)` (:func:`prior_uncertainty`). In whitened coordinates
:math:`z = (q - \mu)/\sigma` the fit minimises

.. math:: \sum_i \left(\frac{\hat m_i(q) - m_{ref,i}(q)}{s_i}\right)^2 + |z|^2,
          \qquad s_i^2 = \sigma_{ref,i}^2 + (f\,m_{ref,i})^2 + \sigma_{noise,i}^2

(:math:`f` a model floor, default 0.5 %: the per-point scatter a smooth map model does not
explain; :math:`\sigma_{noise,i}` the pressure-noise standard error of the point's mass, the
scatter of its per-cycle estimates over :math:`\sqrt{n}`, with the engine file as it is) by Gauss-Newton: the Jacobian by forward differences (a fixed physical step per
quantity: 5 K, 5 K per 1000 rpm and per bar, 0.15 compression ratio, 0.15 deg, 0.75 % cv,
0.01 residual), each step capped at 10 of those and halved (up to 5 times) until the misfit
falls, up to 8 iterations; it has settled when a step moves every quantity by less than 0.02
of its finite-difference step, the misfit falls by less than 0.01, or no halving lowers it:
the estimator's mass is smooth in :math:`q` only to about that (the MLE's noise reweighting
switches on and off, its optimizer has a tolerance), so a stricter rule only chases that
ripple. The posterior covariance is
:math:`C_z = (J^T J + I)^{-1}`; standard errors are its diagonal in physical units. The
calibrated file's ``[uncertainty] temperature_ivc_K``, the std of every cycle's prior, is
the calibration's standard error at a point it was not fitted on, as a temperature
(:meth:`_Problem.calibrated_spec`): the fitted quantities' covariance propagated to the mass
with the leave-one-out leverage, so a user's cycle between or beside the points is covered.
Two quantities with :math:`|corr| > 0.9` cannot be separated by the points, and a quantity
whose posterior standard deviation exceeds 0.9 of its prior is prior-dominated: both are
warnings.

Leave-one-point-out: the fit without point :math:`i` (from the prior, as the full fit, up to
``refit_left_out`` Gauss-Newton iterations; point :math:`i`'s reference never enters it), then the estimator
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

from ..io.conditions import RunConditions, engine_at
from ..models.description import CalibrationTable, EngineSpec, load_engine, write_engine
from .bench_reference import ReferencePoint, geometric_capacity, plausibility, trapped_mass_from_fresh_air
from ..estimators.ivc_pressure import map_load_pressure
from ..estimators.registry import method_names

__all__ = ["QUANTITIES", "PointResult", "ReferenceCalibration", "prior_uncertainty", "point_engine",
           "temperature_ivc_model", "calibrate_to_reference", "write_calibrated_engine", "read_calibration",
           "estimate_calibrated", "CORRELATION_LIMIT",
           "PRIOR_DOMINATED"]

QUANTITIES = ("temperature_ivc_offset", "temperature_ivc_per_rpm", "temperature_ivc_per_pa", "compression_ratio",
              "tdc_phase", "cv_scale", "residual_fraction", "pegging")
"""Calibrated quantities, SI: [K], [K/rpm], [K/Pa], [-], [rad], [-], [-], [Pa] (``pegging`` only when
asked for: the level error of the pressure, subtracted from the data)."""
CORRELATION_LIMIT = 0.9
PRIOR_DOMINATED = 0.9
_DEFAULT_RESIDUAL = 0.05
_MLE_NOT_FITTED = ("compression_ratio", "tdc_phase", "cv_scale")
# finite-difference step of each quantity (SI); a Gauss-Newton step is capped at _MAX_STEP of them
_FD_STEP = {"temperature_ivc_offset": 5.0, "temperature_ivc_per_rpm": 5.0 / 1000.0, "temperature_ivc_per_pa": 5.0 / 1e5,
            "compression_ratio": 0.15, "tdc_phase": math.radians(0.15), "cv_scale": 0.0075,
            "residual_fraction": 0.01, "pegging": 0.01e5}
_MAX_STEP = 10.0
# accepted ranges of the [calibration] table (description.CalibrationTable), SI
_RANGE = {"temperature_ivc_offset": (-50.0, 300.0), "temperature_ivc_per_rpm": (-0.1, 0.1),
          "temperature_ivc_per_pa": (-1e-3, 1e-3), "compression_ratio": (1.5, 40.0),
          "tdc_phase": (-math.radians(5.0), math.radians(5.0)), "cv_scale": (0.8, 1.2), "residual_fraction": (0.0, 0.5),
          "pegging": (-2e5, 2e5)}


def prior_uncertainty(spec: EngineSpec) -> dict:
    """Prior standard deviation of each calibrated quantity (SI, see :data:`QUANTITIES`).

    The one place the priors come from: the engine file's declared one-sigma values
    (``spec.uncertainty``, its ``[uncertainty]`` table): ``compression_ratio``,
    ``tdc_phase``, ``cv_level`` (of ``cv_scale``) and ``temperature_ivc`` (of the map's
    offset a0). The table has no entry for the map's slopes and the residual fraction:
    20 K per 1000 rpm, 50 K per bar of IVC pressure (either sign: residual gas heats a
    throttled charge, wall heat a loaded one; the IVC temperature of an SI engine moves by
    tens of K between part and full load, whose IVC pressures differ by about 0.5 bar) and
    0.03. A declared 0 means "known": the quantity is not fitted.

    The slopes' priors were 10 K per 1000 rpm and 10 K per bar until the Cantera bench
    (``benchmarks/reference_calibration.py``) showed them pulling the map: that plant's IVC
    temperature rises by 49 K per bar of IVC pressure, the calibrated slope sat 4 prior sigmas
    out, and a point left out at the map's edge was predicted 3-4 % off (ideal-gas-ivc 1.7 %
    RMS, mle 2.3-2.8 %; with these priors 0.4 % for both).
    """
    u = spec.uncertainty
    return {"temperature_ivc_offset": u.temperature_ivc, "temperature_ivc_per_rpm": 20.0 / 1000.0,
            "temperature_ivc_per_pa": 50.0 / 1e5, "compression_ratio": u.compression_ratio,
            "tdc_phase": u.tdc_phase, "cv_scale": u.cv_level, "residual_fraction": 0.03, "pegging": u.pegging}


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
    """The engine description at a point: its conditions (:func:`enclosed_mass.io.conditions.engine_at`:
    intake state, ignition, TDC offset), and the calibrated compression ratio and cv level (the
    user's ``[calibration]`` table, if any, dropped)."""
    spec = engine_at(spec, RunConditions(intake_pressure=point.intake_pressure,
                                         intake_temperature=point.intake_temperature, ignition=point.ignition,
                                         tdc_offset=point.tdc_offset))
    geometry = spec.geometry if compression_ratio is None else dataclasses.replace(
        spec.geometry, compression_ratio=float(compression_ratio))
    gas = spec.gas if cv_scale == 1.0 else dataclasses.replace(spec.gas, cv=spec.gas.cv * float(cv_scale))
    return spec.replace(geometry=geometry, gas=gas, calibration=None)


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

    def left_out_spec(self, i: int) -> EngineSpec:
        """The calibrated engine description of the fit without point ``i`` (as
        :func:`write_calibrated_engine` would write it), at point ``i``'s intake state."""
        problem = self.extra["problem"]
        keep = [j for j in range(len(self.points)) if j != i]
        q = problem.q(self.extra["left_out_z"][i])
        cov = self.extra["left_out_cov"][i]
        return problem.calibrated_spec(q, cov, keep, base=point_engine(problem.spec, problem.points[i]))

    def left_out_cycles(self, i: int, pressure=None, **options):
        """Per-cycle estimates of point ``i`` with the calibrated engine file of the other
        points, through :func:`enclosed_mass.estimators.estimate` as the user runs it.

        Parameters
        ----------
        i : int, index into ``points``
        pressure : array (cycles, n) [Pa], optional, default the cycles the point was fitted on
        **options : estimator option fields (e.g. ``offset_std=0`` for ideal-gas-ivc)

        Returns
        -------
        EstimateResult
        """
        from ..estimators import estimate

        problem = self.extra["problem"]
        theta = problem.cycles[i][0]
        p = problem.cycles[i][2] if pressure is None else np.atleast_2d(pressure)
        return estimate((theta, p), self.left_out_spec(i), self.points[i].speed_rpm, method=self.method,
                        window=self.window, **{**problem.options, **options})

    def calibration_table(self) -> dict:
        """The ``[calibration]`` table of the calibrated engine file (edge units)."""
        from ..models.description import engine_to_dict

        return engine_to_dict(self.spec)["calibration"]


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
    """The load proxy of a point [Pa]: its mean cycle's pressure at IVC, level error removed, as
    ``estimate`` takes it per cycle (:func:`~enclosed_mass.estimators.ivc_pressure.map_load_pressure`)."""
    return float(map_load_pressure(theta, mean_p, spec))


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
        self.fresh_air = any(p.reference_kind == "fresh_air" for p in points)
        self.noise = [0.0] * len(points)  # [kg], pressure-noise standard error of each point's mass
        self.evaluations = 0
        self.notes = set()  # warnings met on the way (finite-difference steps refused)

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

    def point_spec(self, i, q, temperature_std=None):
        """The engine description at point i with the quantities q as a calibrated file."""
        q = self.full(q)
        pe = point_engine(self.spec, self.points[i], q["compression_ratio"], q["cv_scale"])
        return self._with_calibration(pe, q, temperature_std or self.spec.uncertainty.temperature_ivc)

    def _with_calibration(self, spec, q, temperature_std, std=None, cv_scale=None):
        std = std or {}
        q = {n: float(np.clip(v, *_RANGE[n])) for n, v in q.items()}  # the [calibration] table's ranges
        x_r = q["residual_fraction"] if self.fresh_air else None
        cal = CalibrationTable(temperature_ivc_offset=float(q["temperature_ivc_offset"]),
                          temperature_ivc_per_rpm=float(q["temperature_ivc_per_rpm"]),
                          temperature_ivc_per_pa=float(q["temperature_ivc_per_pa"]),
                          speed_center=float(self.speed_center), load_center=float(self.load_center),
                          tdc_phase=float(q["tdc_phase"]), cv_scale=float(q["cv_scale"] if cv_scale is None else cv_scale),
                          residual_fraction=None if x_r is None else float(np.clip(x_r, 0.0, 0.5)),
                          temperature_ivc_offset_std=std.get("temperature_ivc_offset", 0.0),
                          temperature_ivc_per_rpm_std=std.get("temperature_ivc_per_rpm", 0.0),
                          temperature_ivc_per_pa_std=std.get("temperature_ivc_per_pa", 0.0),
                          tdc_phase_std=std.get("tdc_phase", 0.0), cv_scale_std=std.get("cv_scale", 0.0),
                          residual_fraction_std=std.get("residual_fraction", 0.0) if x_r is not None else 0.0,
                          pegging=float(q["pegging"]), pegging_std=std.get("pegging", 0.0),
                          method=self.method, window=self.window if isinstance(self.window, str) else "custom",
                          points=len(self.points))
        u = dataclasses.replace(spec.uncertainty, temperature_ivc=float(np.clip(temperature_std, 1.0, 200.0)))
        return spec.replace(calibration=cal, uncertainty=u)

    def calibrated_spec(self, q, cov, idx, base=None):
        r"""The calibrated engine file of quantities q with whitened covariance ``cov`` fitted
        on points ``idx``: compression ratio and cv in place, the ``[calibration]`` table, and
        in ``[uncertainty]`` the standard errors. The IVC temperature's is the calibration's
        standard error at a point it was not fitted on, as a temperature: the RMS over the
        points of :math:`T_i \sqrt{(s_i/m_i)^2\,h_i/(1-h_i) + f^2}`, :math:`h_i = j_i C_z j_i^T`
        the leverage of point i (:math:`s_i^2 h_i` the variance of the fitted mass at the point,
        :math:`s_i^2 h_i/(1-h_i)` that of its prediction from the other points: the linear
        least-squares leave-one-out identity), :math:`f` the model floor. Every cycle a user
        estimates is at a point the calibration did not see; the fitted-point variance alone
        gave 88 % coverage on the Cantera bench's left-out points."""
        q = self.full(q)
        sd = np.sqrt(np.diag(cov))
        std = {n: float(s * self.sigma[n]) for n, s in zip(self.names, sd)}
        t_se = []
        for i in idx:
            r_i = self.residuals(self.z_of(q), [i])
            j_i = self.jacobian(self.z_of(q), [i], r_i)[0]
            ref, _ = self.reference(i, q)
            h = min(float(j_i @ cov @ j_i), 0.9)  # a point alone fixing a quantity: capped, not infinite
            rel = math.sqrt(h / (1.0 - h) * self.scale(i) ** 2 / ref**2 + self.floor**2)
            t_se.append(self.temperature(i, q) * rel)
        spec = self.spec if base is None else base
        spec = spec.replace(
            geometry=dataclasses.replace(spec.geometry, compression_ratio=float(q["compression_ratio"])),
            gas=dataclasses.replace(spec.gas, cv=self.spec.gas.cv * float(q["cv_scale"])))
        u = spec.uncertainty
        spec = spec.replace(uncertainty=dataclasses.replace(
            u, compression_ratio=std.get("compression_ratio", u.compression_ratio),
            tdc_phase=std.get("tdc_phase", u.tdc_phase), cv_level=std.get("cv_scale", u.cv_level)))
        return self._with_calibration(spec, q, math.sqrt(float(np.mean(np.square(t_se)))), std)

    def z_of(self, q):
        return np.array([(q[n] - self.mu[n]) / self.sigma[n] for n in self.names])

    def mass(self, i, q, pressure=None, temperature_std=None):
        """Estimated mass [kg] of point i at quantities q: the estimator on the point's
        cycles with the engine description of q as a calibrated file (the estimator hook
        applies its TDC phase, temperature prior and residual fraction)."""
        from ..estimators import estimate

        pt = self.points[i]
        theta, p = self.cycles[i][0], (self.cycles[i][2] if pressure is None else pressure)
        res = estimate((theta, p), self.point_spec(i, q, temperature_std), pt.speed_rpm, method=self.method,
                       window=self.window, **self.options)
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
        return math.sqrt(std**2 + (self.floor * ref) ** 2 + self.noise[i] ** 2)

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
                except _NoMass as exc:
                    if sign < 0:
                        # refused both ways: the points say nothing about n here (its prior holds it)
                        jac[:, k] = 0.0
                        self.notes.add(f"{n}: the estimator refuses a finite-difference step either way at some "
                                       f"iterate ({exc}); its prior holds it there")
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
        cost = float(r0 @ r0 + z @ z)
        refused = 0
        for _halving in range(5):  # backtrack where the estimator refuses the step or the cost rises
            try:
                r_new = problem.residuals(z_new, idx)
                if float(r_new @ r_new + z_new @ z_new) <= cost or step < 0.02:
                    break
            except _NoMass:
                refused += 1
            z_new, step = 0.5 * (z + z_new), 0.5 * step
        else:
            if refused == 5:
                note = "Gauss-Newton stopped: the estimator refuses the quantities of the next step"
            # else: no step along the Gauss-Newton direction lowers the misfit: settled at the
            # resolution of the estimator's mass
            break
        decrease = cost - float(r_new @ r_new + z_new @ z_new)
        z = z_new
        # settled: a step under a fiftieth of a finite-difference step, or a misfit that falls by
        # less than 0.01 (in units of a point's variance): the estimator's mass is smooth only to
        # about that (its noise reweighting switches, its optimizer's tolerance)
        if step < 0.02 or decrease < 0.01:
            break
    else:
        note = (f"Gauss-Newton did not settle in {iterations} iterations (last step {step:.3f} "
                "finite-difference steps)")
    r = problem.residuals(z, idx)
    jac = problem.jacobian(z, idx, r)
    cov = np.linalg.inv(jac.T @ jac + np.eye(jac.shape[1]))
    return z, cov, jac, r, note


def _read_point(k, pt, spec, data, per_point, max_cycles):
    """(theta [rad], mean cycle [Pa], cycles to fit [Pa]) of point k, read and checked as
    estimate does when ``data`` does not hold it."""
    from ..io import check_pressure_plausibility, read_pressure

    if data is not None:
        return _point_cycles(data[k], per_point, max_cycles)
    d = read_pressure(pt.file, convention=pt.angle_convention, pressure_unit=pt.pressure_unit,
                      speed_rpm=pt.speed_rpm)
    # as estimate does: a file in a wrong unit never gives a number
    check_pressure_plausibility(d, point_engine(spec, pt), strict=True)
    return _point_cycles(d, per_point, max_cycles)


def _reference_implausible(pt, spec):
    """Why point ``pt``'s reference (as a trapped mass) cannot be the engine's ("" if it can)."""
    pe = point_engine(spec, pt)
    b, g = pe.boundary, pe.geometry
    cap = geometric_capacity(g.bore, g.stroke, g.compression_ratio, b.intake_pressure, b.intake_temperature,
                             spec.gas.r)
    trapped = pt.reference_mass if pt.reference_kind == "trapped" else trapped_mass_from_fresh_air(
        pt.reference_mass, _DEFAULT_RESIDUAL, air_fuel_equivalence=spec.combustion.air_fuel_equivalence,
        afr_stoich=spec.combustion.afr_stoich, premixed=spec.gas.charge == "premixed")
    return plausibility(trapped, cap)


def _read_points(points, spec, data, per_point, max_cycles, progress, dropped):
    """(usable points, their (theta, mean cycle, fit cycles), their loads [Pa]); the others
    appended to ``dropped`` as (row, file, reason)."""
    usable, cycles, loads = [], [], []
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(points), unit="point", desc="reading points")
    for k, pt in enumerate(points):
        try:
            theta, mean_p, fit_p = _read_point(k, pt, spec, data, per_point, max_cycles)
        except (ValueError, OSError) as exc:
            dropped.append((pt.row, str(pt.file), f"row {pt.row}: pressure file cannot be used: {exc}"))
            continue
        finally:
            if bar is not None:
                bar.update(1)
        why = _reference_implausible(pt, spec)
        if why:
            dropped.append((pt.row, str(pt.file), f"row {pt.row}: {why}; left out"))
            continue
        usable.append(pt)
        cycles.append((theta, mean_p, fit_p))
        loads.append(_load(theta, mean_p, point_engine(spec, pt)))
    if bar is not None:
        bar.close()
    return usable, cycles, loads


def _prior_means(spec, first):
    """Prior mean (SI) of every quantity, the IVC-temperature offset at the first point's engine."""
    from ..estimators.ideal_gas import engine_prior_temperature

    base = point_engine(spec, first)
    return {"temperature_ivc_offset": engine_prior_temperature(base) - base.boundary.intake_temperature,
            "temperature_ivc_per_rpm": 0.0, "temperature_ivc_per_pa": 0.0,
            "compression_ratio": spec.geometry.compression_ratio, "tdc_phase": 0.0, "cv_scale": 1.0,
            "residual_fraction": _DEFAULT_RESIDUAL, "pegging": 0.0}


def _default_names(spec, usable, speeds, loads, method, warnings):
    """The quantities fitted when none are asked for: those the points and the method can inform."""
    names = ["temperature_ivc_offset", "compression_ratio", "tdc_phase", "cv_scale"]
    if np.ptp(speeds) > 0:
        names.insert(1, "temperature_ivc_per_rpm")
    if np.ptp(loads) > 0.01 * np.mean(loads):
        names.insert(2, "temperature_ivc_per_pa")
    if spec.gas.model != "constant":
        names.remove("cv_scale")
        warnings.append("cv_scale not fitted: the engine file's gas is not 'constant' (no cv level to scale)")
    elif method == "ideal-gas-ivc":
        names.remove("cv_scale")
        warnings.append("cv_scale not fitted: ideal-gas-ivc does not use cv (the points cannot inform it)")
    if method in method_names(absolute_level=False) and any(n in names for n in _MLE_NOT_FITTED):
        # the MLE and the filters estimate their own pegging offset and heat-transfer scale,
        # which take up what a compression ratio, TDC phase or cv error does to the compression
        # curve; what is left of them in the (prior-dominated) mass, the map carries. Fitted
        # too, six points are over-fitted: Cantera bench (benchmarks/reference_calibration.py
        # --methods mle-all ekf-all mle ekf), left-out max 2.3 % (mle; 3.0 % as run per cycle)
        # and 2.9 % (ekf, coverage 71 %), against 1.6 % for both with the map alone
        skip = [n for n in names if n in _MLE_NOT_FITTED]
        names = [n for n in names if n not in _MLE_NOT_FITTED]
        warnings.append(f"{', '.join(skip)} not fitted for {method} (its offset and heat-transfer unknowns "
                        "absorb them; the IVC-temperature map carries the rest): pass quantities to fit them")
    if any(p.reference_kind == "fresh_air" for p in usable):
        names.append("residual_fraction")
    return names


def _fitted_names(names, prior_std, warnings):
    """``names`` without the quantities declared known (prior std 0)."""
    bad = [n for n in names if n not in QUANTITIES]
    if bad:
        raise ValueError(f"unknown quantities {bad}; accepted {list(QUANTITIES)}")
    known = [n for n in names if not prior_std[n] > 0]
    if known:
        names = [n for n in names if n not in known]
        warnings.append(f"{', '.join(known)} not fitted: the engine file declares its uncertainty 0 (known)")
    if not names:
        raise ValueError("nothing to fit: every quantity is declared known (uncertainty 0)")
    return names


def _masses_before(problem, idx, per_point):
    """Estimated masses [kg] with the engine file as it is; sets each point's noise (the
    standard error of its per-cycle mean) when run per cycle."""
    z = np.zeros(len(problem.names))
    before = [problem.mass(i, problem.q(z)) for i in idx]
    if per_point == "cycles":
        for i in idx:
            res = problem.mass(i, problem.q(z), pressure=problem.cycles[i][2])
            m = res.masses[res.ok]
            problem.noise[i] = float(np.std(m, ddof=1) / math.sqrt(m.size)) if m.size > 1 else 0.0
    bad = [i for i in idx if not np.isfinite(before[i])]
    if bad:
        res = problem.mass(bad[0], problem.q(z), pressure=problem.cycles[bad[0]][2])
        why = next((f"{c.status}: {c.message}" for c in res.cycles if not c.ok), "")
        raise ValueError(f"the estimator accepts fewer than half the cycles of row(s) "
                         f"{[problem.points[i].row for i in bad]} with the engine file as it is "
                         f"(row {problem.points[bad[0]].row}: {why})")
    return before


def _posterior_warnings(names, cov, n_points):
    """(correlation, posterior std in prior sigmas, warnings) of the fit's covariance."""
    sd = np.sqrt(np.diag(cov))
    corr = cov / np.outer(sd, sd)
    warnings = []
    for a in range(len(names)):
        for b in range(a + 1, len(names)):
            if abs(corr[a, b]) > CORRELATION_LIMIT:
                warnings.append(f"the points cannot separate {names[a]} and {names[b]} (correlation "
                                f"{corr[a, b]:+.2f}): only a combination of the two is calibrated")
        if sd[a] > PRIOR_DOMINATED:
            warnings.append(f"{names[a]} is prior-dominated (posterior standard deviation {sd[a]:.2f} of its prior's)")
    if n_points < len(names):
        warnings.append(f"{n_points} point(s) for {len(names)} quantities: the priors carry the rest")
    return corr, sd, warnings


def _left_out_fit(problem, i, idx, first, refit_left_out):
    """(z, covariance) of the fit without point i, from the prior as the full fit (its first
    Jacobian rows do not depend on point i's reference)."""
    keep = [j for j in idx if j != i]
    n = len(problem.names)
    if not keep:
        return np.zeros(n), np.eye(n)
    jac0, r0 = first
    zk, ck, _, _, _ = _gauss_newton(problem, keep, np.zeros(n), refit_left_out,
                                    start=(jac0["jacobian"][keep], r0["residuals"][keep]))
    return zk, ck


def _left_out_std(problem, i, zk, ck, ref_k):
    """Predicted standard error [kg] of point i's left-out mass; :class:`_NoMass` without one."""
    s_i = problem.scale(i)
    r_i = problem.residuals(zk, [i])
    j_i = problem.jacobian(zk, [i], r_i)[0]
    return math.sqrt(float(j_i @ ck @ j_i) * s_i**2 + (problem.floor * ref_k) ** 2)


def _left_out_points(problem, idx, q_hat, before, first, refit_left_out, progress, warnings):
    """(PointResult per point, left-out z, left-out covariances): each point estimated with the
    calibration of the others."""
    after = [problem.mass(i, q_hat) for i in idx]
    loo = idx
    if progress and len(idx) > 1:
        from tqdm.auto import tqdm

        loo = tqdm(idx, unit="point", desc="leave-one-point-out")
    results, loo_z, loo_cov = [], [], []
    for i in loo:
        zk, ck = _left_out_fit(problem, i, idx, first, refit_left_out)
        loo_z.append(zk)
        loo_cov.append(ck)
        q_k = problem.q(zk)
        m_loo = problem.mass(i, q_k)
        ref, ref_std = problem.reference(i, q_hat)
        ref0, _ = problem.reference(i, {})
        ref_k, _ = problem.reference(i, q_k)
        pt = problem.points[i]
        try:
            se = _left_out_std(problem, i, zk, ck, ref_k)
        except _NoMass:
            se = math.nan
            warnings.append(f"row {pt.row}: the estimator accepts fewer than half its cycles with the "
                            "calibration of the other points (no left-out error)")
        results.append(PointResult(pt.row, str(pt.file), pt.speed_rpm, problem.loads[i], ref, ref_std, ref0, ref_k,
                                   before[i], after[i], m_loo, se, problem.temperature(i, q_hat)))
    return results, loo_z, loo_cov


def _range_warnings(names, q_hat):
    """A warning per fitted value outside the engine file's accepted range."""
    out = []
    for n in names:
        lo, hi = _RANGE[n]
        if not lo <= q_hat[n] <= hi:
            out.append(f"{n} = {q_hat[n]:.4g} is outside the engine file's accepted {lo:g}..{hi:g}: the "
                       "calibrated file holds the range's end")
    return out


def calibrate_to_reference(points, spec: EngineSpec, *, data=None, method: str = "mle", window="compression",
                           estimate_options=None, quantities=None, model_floor: float = 0.005, iterations: int = 8,
                           progress: bool = False, left_out=(), refit_left_out: int = 6,
                           per_point: str = "cycles", max_cycles: int = 50,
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
        fresh-air reference; for mle, ekf and ukf the IVC-temperature map (and the residual
        fraction) only: their own offset and heat-transfer unknowns absorb the compression
        ratio, TDC phase and cv, and fitting them too over-fits a few points)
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
    if method not in method_names(calibrated=True):
        raise ValueError(f"method {method!r} has no temperature prior to calibrate; "
                         f"accepted {list(method_names(calibrated=True))}")
    if per_point not in ("cycles", "mean_cycle"):
        raise ValueError(f"per_point = {per_point!r}; accepted 'cycles' or 'mean_cycle'")
    warnings, dropped = [], list(left_out)
    usable, cycles, loads = _read_points(points, spec, data, per_point, max_cycles, progress, dropped)
    if not usable:
        raise ValueError("no usable point: " + "; ".join(r for _, _, r in dropped))
    mu = _prior_means(spec, usable[0])
    speeds = np.array([p.speed_rpm for p in usable])
    names = list(quantities) if quantities is not None else _default_names(spec, usable, speeds, loads, method,
                                                                           warnings)
    prior_std = {**prior_uncertainty(spec), **(prior_std_override or {})}
    names = _fitted_names(names, prior_std, warnings)
    problem = _Problem(spec, usable, cycles, loads, names, mu, prior_std, method, window, dict(estimate_options or {}),
                       float(speeds.mean()), float(np.mean(loads)), model_floor)
    idx = list(range(len(usable)))
    before = _masses_before(problem, idx, per_point)
    first = ({}, {})  # the full fit's first Jacobian and residuals, the left-out fits' first step
    z, cov, jac, _, note = _gauss_newton(problem, idx, np.zeros(len(names)), iterations, first=first)
    if note:
        warnings.append(note)
    q_hat = problem.q(z)
    corr, sd, posterior_notes = _posterior_warnings(names, cov, len(usable))
    warnings.extend(posterior_notes)
    results, loo_z, loo_cov = _left_out_points(problem, idx, q_hat, before, first, refit_left_out, progress, warnings)
    cal_spec = problem.calibrated_spec(q_hat, cov, idx)
    warnings.extend(sorted(problem.notes))
    warnings.extend(_range_warnings(names, q_hat))
    return ReferenceCalibration(tuple(names), {n: float(q_hat[n]) for n in names},
                                {n: float(s * prior_std[n]) for n, s in zip(names, sd)}, {n: mu[n] for n in names},
                                {n: prior_std[n] for n in names}, corr, cal_spec, problem.speed_center,
                                problem.load_center, tuple(results), tuple(dropped), tuple(warnings), method,
                                window if isinstance(window, str) else "custom",
                                {"evaluations": problem.evaluations, "problem": problem, "z": z, "covariance_z": cov,
                                 "jacobian": jac, "left_out_z": loo_z, "left_out_cov": loo_cov})


def write_calibrated_engine(calibration: ReferenceCalibration, path, header: str = "") -> Path:
    """Write the calibrated engine file (:func:`~enclosed_mass.models.description.write_engine` of
    ``calibration.spec``): compression ratio and cv in place, the standard errors in
    ``[uncertainty]``, the rest in ``[calibration]`` (edge units, with standard errors).
    ``enclosed-mass estimate --engine`` uses it as it is."""
    return write_engine(calibration.spec, path, header=header)


def read_calibration(path):
    """The :class:`~enclosed_mass.models.description.CalibrationTable` of a calibrated engine file (SI).

    Raises
    ------
    ValueError
        The file has no ``[calibration]`` table (or is not a valid engine file).
    """
    spec = load_engine(path)
    if spec.calibration is None:
        raise ValueError(f"{path}: no [calibration] table (write one with 'enclosed-mass calibrate-reference')")
    return spec.calibration


def estimate_calibrated(data, engine_path, speed_rpm: float, **options):
    """Per-cycle masses with a calibrated engine file: a thin wrapper of
    :func:`enclosed_mass.estimators.estimate`, which applies the ``[calibration]`` table
    itself, with the method and window it was calibrated for unless ``options`` give them.

    Parameters
    ----------
    data : PressureData or (theta [rad], pressure (cycles, n) [Pa])
    engine_path : str or Path, written by :func:`write_calibrated_engine`
    speed_rpm : float [rpm]
    **options : passed to :func:`enclosed_mass.estimators.estimate` (``method``, ``window``,
        option fields)

    Returns
    -------
    EstimateResult
    """
    from ..estimators import estimate

    cal = read_calibration(engine_path)
    method = options.pop("method", None) or cal.method
    window = options.pop("window", None) or (cal.window if cal.window != "custom" else "compression")
    if method != "ideal-gas-ivc":
        options["window"] = window
    return estimate(data, load_engine(engine_path), speed_rpm, method=method, **options)
