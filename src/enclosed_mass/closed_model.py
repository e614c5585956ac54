r"""The physical closed-valve model that model-based estimators fit: pressure from (m, T_IVC).

Between IVC and EVO the charge mass :math:`m` is constant and the single-zone energy
balance (paper eq. 2 without valve flows) gives the temperature,

.. math::

    m\,s_{c_v} c_v(T, x)\,\frac{dT}{d\theta} = -p\frac{dV}{d\theta}
        - \frac{Q_{th}}{\omega} + Q_{tot}\frac{dx_b}{d\theta}
        - m\,s_{c_v}(u_b - u_f)\frac{dx}{d\theta},
    \qquad p = \frac{m\,r(x)\,T}{V},

with Woschni wall losses (eqs. 3-4, scaled by :math:`s_h`), a Wiebe heat release of
total :math:`Q_{tot}` (eq. 5), burned fraction :math:`x = x_r + (1 - x_r) x_b` and a
cv-level factor :math:`s_{c_v}`. The measured pressure is :math:`p + \Delta p` (pegging
offset). Every quantity the estimators may treat as unknown is one entry of
:class:`ModelParameters`.

The integrator is classical RK4 on the data's own uniform crank-angle grid (the model is
smooth between ignition and EVO, and the step is 0.1-1 deg; the accuracy is checked in
the tests against the LSODA engine model). It is compiled with numba, so one model
evaluation of a 0.1 deg cycle costs tens of microseconds and finite-difference
sensitivities are cheap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numba import njit

from . import geometry as geo
from .combustion import wiebe_fraction, wiebe_rate
from .engine_file import EngineSpec
from .heat_transfer import wall_heat_loss, woschni_coefficient, woschni_gas_velocity
from .thermo import gas_pair, mixture_cp, mixture_gas_constant, u_scalar

__all__ = [
    "ModelParameters",
    "ClosedModel",
    "PARAMETER_NAMES",
    "closed_model",
]

# model parameters that an information set may treat as unknown
PARAMETER_NAMES = (
    "mass",  # [kg]
    "temperature_ivc",  # [K]
    "offset",  # [Pa] pegging offset of the measurement
    "heat_transfer_scale",  # [-] multiplier of Woschni's coefficient
    "cv_scale",  # [-] multiplier of cv (and of the sensible internal energy)
    "heat_release",  # [J] total heat released by the Wiebe law
    "ignition",  # [rad] Wiebe start
    "duration",  # [rad] Wiebe duration
    "wiebe_m",  # [-] Wiebe form factor
)


@dataclass(frozen=True)
class ModelParameters:
    """The closed-phase model's parameters (SI).

    Attributes
    ----------
    mass : float [kg]
    temperature_ivc : float [K], temperature at the first sample of the window
    offset : float [Pa], measured minus true pressure
    heat_transfer_scale : float [-]
    cv_scale : float [-]
    heat_release : float [J], 0 for compression only
    ignition : float [rad]
    duration : float [rad]
    wiebe_m : float [-]
    """

    mass: float
    temperature_ivc: float
    offset: float = 0.0
    heat_transfer_scale: float = 1.0
    cv_scale: float = 1.0
    heat_release: float = 0.0
    ignition: float = 0.0
    duration: float = math.radians(50.0)
    wiebe_m: float = 2.0

    def vector(self, names) -> np.ndarray:
        """Values of the named parameters as an array."""
        return np.array([getattr(self, n) for n in names], dtype=float)

    def with_vector(self, names, values) -> "ModelParameters":
        """Copy with the named parameters set from ``values``."""
        return replace(self, **{n: float(v) for n, v in zip(names, values)})


# flat parameter layout for the kernel
(K_OMEGA, K_BORE, K_PISTON_SPEED, K_DISPLACEMENT, K_C1, K_C2, K_WOSCHNI_COEFFICIENT, K_WALL_TEMPERATURE,
 K_CV_SCALE, K_RESIDUAL_FRACTION, K_Q, K_IGN, K_DUR, K_WIEBE_A, K_WIEBE_M, K_MOTORED_EXPONENT) = range(16)
N_K = 16


@njit(cache=True, inline="always")
def _burned_fraction(theta, k):
    """Burned-gas mass fraction x [-] of the charge and the Wiebe burn rate dx_b/dtheta [1/rad]."""
    xr = k[K_RESIDUAL_FRACTION]
    xb = 0.0
    xb_rate = 0.0
    if k[K_Q] != 0.0:
        xb = wiebe_fraction(theta, k[K_IGN], k[K_DUR], k[K_WIEBE_A], k[K_WIEBE_M])
        xb_rate = wiebe_rate(theta, k[K_IGN], k[K_DUR], k[K_WIEBE_A], k[K_WIEBE_M])
    return xr + (1.0 - xr) * xb, xb_rate


@njit(cache=True)
def _dtdtheta(t, mass, vol, dvol, area, theta, k, gf, gb, p1, t1, v1):
    omega = k[K_OMEGA]
    xr = k[K_RESIDUAL_FRACTION]
    x, xb_rate = _burned_fraction(theta, k)
    r = mixture_gas_constant(gf[0], gb[0], x)
    cv = mixture_cp(gf, gb, x, t) - r
    p = mass * r * t / vol
    # Woschni; the combustion term uses the model's own motored pressure
    burning = k[K_Q] != 0.0 and theta > k[K_IGN]
    c2 = k[K_C2] if burning else 0.0
    p_mot = p1 * (v1 / vol) ** k[K_MOTORED_EXPONENT] if burning else p
    w = woschni_gas_velocity(k[K_C1], k[K_PISTON_SPEED], c2, k[K_DISPLACEMENT], t1, p1, v1, p, p_mot)
    hc = woschni_coefficient(p, t, k[K_BORE], w, k[K_WOSCHNI_COEFFICIENT])
    qw = wall_heat_loss(hc, area, t, k[K_WALL_TEMPERATURE])
    du = u_scalar(gb, t) - u_scalar(gf, t)
    dxdth = (1.0 - xr) * xb_rate
    cvs = k[K_CV_SCALE]
    return (-p * dvol - qw / omega + k[K_Q] * xb_rate - mass * cvs * du * dxdth) / (mass * cvs * cv), p


@njit(cache=True)
def rk4_step(t, mass, i, theta, vol, dvol, area, vol_h, dvol_h, area_h, k, gf, gb, p1, t1, v1):
    """One RK4 step of the temperature from sample ``i`` to ``i + 1``; returns (T_next [K], p_i [Pa])."""
    h = theta[i + 1] - theta[i]
    d1, p = _dtdtheta(t, mass, vol[i], dvol[i], area[i], theta[i], k, gf, gb, p1, t1, v1)
    th_h = theta[i] + 0.5 * h
    d2, _ = _dtdtheta(t + 0.5 * h * d1, mass, vol_h[i], dvol_h[i], area_h[i], th_h, k, gf, gb, p1, t1, v1)
    d3, _ = _dtdtheta(t + 0.5 * h * d2, mass, vol_h[i], dvol_h[i], area_h[i], th_h, k, gf, gb, p1, t1, v1)
    d4, _ = _dtdtheta(t + h * d3, mass, vol[i + 1], dvol[i + 1], area[i + 1], theta[i + 1], k, gf, gb, p1, t1, v1)
    return t + h / 6.0 * (d1 + 2.0 * d2 + 2.0 * d3 + d4), p


@njit(cache=True)
def set_reference(k, mass, t0, vol0, gf, gb):
    """Woschni reference state of the window start: (p1 [Pa], t1 [K], v1 [m3]); sets the motored exponent."""
    xr = k[K_RESIDUAL_FRACTION]
    r0 = mixture_gas_constant(gf[0], gb[0], xr)
    cp0 = mixture_cp(gf, gb, xr, t0)
    k[K_MOTORED_EXPONENT] = cp0 / (cp0 - r0)
    return mass * r0 * t0 / vol0, t0, vol0


@njit(cache=True)
def gas_constant(theta, k, gf, gb):
    """Specific gas constant [J/(kg K)] of the charge at ``theta`` (burned fraction from Wiebe)."""
    x, _ = _burned_fraction(theta, k)
    return mixture_gas_constant(gf[0], gb[0], x)


@njit(cache=True)
def _pressure_kernel(theta, vol, dvol, area, vol_h, dvol_h, area_h, mass, t0, offset, k, gf, gb, p_out, t_out):
    n = theta.size
    t = t0
    p1, t1, v1 = set_reference(k, mass, t0, vol[0], gf, gb)
    for i in range(n - 1):
        t_out[i] = t
        t, p = rk4_step(t, mass, i, theta, vol, dvol, area, vol_h, dvol_h, area_h, k, gf, gb, p1, t1, v1)
        p_out[i] = p + offset
        if not (t > 0.0) or not math.isfinite(t):
            for j in range(i + 1, n):
                p_out[j] = math.nan
                t_out[j] = math.nan
            return
    t_out[n - 1] = t
    p_out[n - 1] = mass * gas_constant(theta[n - 1], k, gf, gb) * t / vol[n - 1] + offset


@dataclass(frozen=True)
class ClosedModel:
    """Closed-phase model of one engine, operating point and crank-angle grid.

    Build with :func:`closed_model`; call :meth:`pressure` with :class:`ModelParameters`.

    Attributes
    ----------
    theta : array [rad], uniform grid of the window
    speed_rpm : float [rpm]
    gas : str, "constant" or "variable"
    residual_fraction : float [-]
    """

    theta: np.ndarray
    speed_rpm: float
    gas: str
    residual_fraction: float
    _geom: tuple
    _k: np.ndarray
    _gf: np.ndarray
    _gb: np.ndarray
    r_ivc: float

    def pressure(self, params: ModelParameters, with_temperature: bool = False):
        """Model pressure (measured, i.e. including the offset) on ``theta``.

        Parameters
        ----------
        params : ModelParameters

        Returns
        -------
        array [Pa] (and temperature [K] if ``with_temperature``); NaN after a
        non-physical temperature.
        """
        theta, *geom, k, gf, gb = self.kernel_arguments(params)
        p = np.empty(self.theta.size)
        t = np.empty(self.theta.size)
        _pressure_kernel(theta, *geom, params.mass, params.temperature_ivc, params.offset, k, gf, gb, p, t)
        return (p, t) if with_temperature else p

    @property
    def volume(self) -> np.ndarray:
        """Cylinder volume on ``theta`` [m3] (read-only view)."""
        v = self._geom[0].view()
        v.flags.writeable = False
        return v

    @property
    def volume_ivc(self) -> float:
        """Cylinder volume at the first sample of the window [m3]."""
        return float(self._geom[0][0])

    def kernel_arguments(self, params: ModelParameters) -> tuple:
        """Arguments of the compiled model functions (:func:`rk4_step`, :func:`gas_constant`,
        :func:`set_reference`) for ``params``, for estimators with their own compiled loop.

        Only the model constants of ``params`` are used (heat-transfer and cv scales, heat
        release, Wiebe start, duration and form factor), not its mass, temperature or offset.

        Returns
        -------
        tuple
            ``(theta, vol, dvol, area, vol_h, dvol_h, area_h, k, gf, gb)``: the grid [rad],
            volume [m3], its rate [m3/rad] and wall area [m2] on the grid and at the half
            steps, a fresh copy of the flat constants ``k`` (the kernels write ``K_Q`` and the
            motored exponent into it) and the flat property arrays of the fresh and burned gas.
        """
        k = self._k.copy()
        k[K_WOSCHNI_COEFFICIENT] *= params.heat_transfer_scale
        k[K_CV_SCALE] = params.cv_scale
        k[K_Q] = params.heat_release
        k[K_IGN] = params.ignition
        k[K_DUR] = params.duration
        k[K_WIEBE_M] = params.wiebe_m
        return (self.theta, *self._geom, k, self._gf, self._gb)

    def mass_from_state(self, pressure_ivc: float, temperature_ivc: float) -> float:
        """Ideal-gas mass [kg] of the charge at the first sample (pressure [Pa], T [K])."""
        return pressure_ivc * self.volume_ivc / (self.r_ivc * temperature_ivc)

    def sensitivities(self, params: ModelParameters, names, rel_step: float = 1e-5) -> np.ndarray:
        """Central-difference pressure sensitivities dp/d(param), (samples x names) [Pa/unit]."""
        base = params.vector(names)
        cols = []
        for j, name in enumerate(names):
            step = _step(name, base[j], rel_step)
            up = params.with_vector([name], [base[j] + step])
            dn = params.with_vector([name], [base[j] - step])
            cols.append((self.pressure(up) - self.pressure(dn)) / (2 * step))
        return np.column_stack(cols)


def _step(name, value, rel):
    scale = {"offset": 1e4, "ignition": 0.1, "duration": 0.5, "heat_release": 100.0}.get(name, abs(value) or 1.0)
    return rel * max(abs(value), scale)


def closed_model(spec: EngineSpec, speed_rpm: float, theta, *, gas: str | None = None,
                 residual_fraction: float = 0.05, air_fuel_equivalence: float | None = None,
                 wiebe_a: float | None = None) -> ClosedModel:
    """Build the closed-phase model for a uniform crank-angle grid.

    Parameters
    ----------
    spec : EngineSpec
    speed_rpm : float [rpm]
    theta : array [rad], uniform and increasing, within IVC..EVO
    gas : {"constant", "variable"}, optional, default the engine file's
    residual_fraction : float [-], burned-gas fraction of the charge (variable gas)
    air_fuel_equivalence : float [-], optional, default the engine file's
    wiebe_a : float [-], optional, default the engine file's

    Returns
    -------
    ClosedModel

    Raises
    ------
    ValueError
        If ``theta`` is not uniform and increasing or leaves the closed phase.
    """
    theta = np.asarray(theta, dtype=float)
    if theta.ndim != 1 or theta.size < 3:
        raise ValueError("theta must be a 1-D array of at least 3 angles")
    d = np.diff(theta)
    if np.any(d <= 0) or np.ptp(d) > 1e-6 * d.mean():
        raise ValueError("theta must be uniform and strictly increasing")
    ivc, evo = spec.valves.intake.closes, spec.valves.exhaust.opens
    if theta[0] < ivc - 1e-9 or theta[-1] > evo + 1e-9:
        raise ValueError(
            f"window {math.degrees(theta[0]):.2f}..{math.degrees(theta[-1]):.2f} deg leaves the closed phase "
            f"IVC {math.degrees(ivc):g} .. EVO {math.degrees(evo):g} deg"
        )
    g = spec.geometry
    gas = gas or spec.gas.model
    lam = spec.combustion.air_fuel_equivalence if air_fuel_equivalence is None else air_fuel_equivalence
    gf, gb = gas_pair(spec.gas, lam, gas)
    omega = geo.angular_speed(speed_rpm)
    th_h = theta[:-1] + 0.5 * d

    def kin(t):
        return (geo.volume(t, g.bore, g.stroke, g.rod, g.compression_ratio),
                geo.volume_derivative(t, g.bore, g.stroke, g.rod),
                geo.wall_area(t, g.bore, g.stroke, g.rod, g.compression_ratio))

    geom = (*kin(theta), *kin(th_h))
    w = spec.heat_transfer.woschni
    k = np.zeros(N_K)
    k[K_OMEGA] = omega
    k[K_BORE] = g.bore
    k[K_PISTON_SPEED] = geo.mean_piston_speed(g.stroke, speed_rpm)
    k[K_DISPLACEMENT] = geo.displacement_volume(g.bore, g.stroke)
    k[K_C1], k[K_C2], k[K_WOSCHNI_COEFFICIENT] = w.c1_closed, w.c2_combustion, w.coefficient * w.scale
    k[K_WALL_TEMPERATURE] = spec.heat_transfer.wall_temperature
    k[K_RESIDUAL_FRACTION] = residual_fraction
    k[K_WIEBE_A] = spec.combustion.wiebe_a if wiebe_a is None else wiebe_a
    fa, fb = gf.as_array(), gb.as_array()
    r0 = float(mixture_gas_constant(fa[0], fb[0], residual_fraction))
    return ClosedModel(theta=theta, speed_rpm=float(speed_rpm), gas=gas, residual_fraction=residual_fraction,
                       _geom=geom, _k=k, _gf=fa, _gb=fb, r_ivc=r0)
