r"""Closed-valve single-zone plant (IVC..EVO) with its own equations and Cantera's thermodynamics.

The cylinder gas (control volume V, uniform T, p, burned mass fraction b) exchanges mass with a
crevice (volume :math:`V_{cr}`, gas at the wall temperature and cylinder pressure; Gatowski et
al. 1984, SAE 840359) and with the crankcase through a blow-by orifice (isentropic compressible
flow, effective area :math:`C_d A`). With :math:`q = p/R(b)`, the total mass
:math:`m = m_c + m_{cr} = q\,(V/T + V_{cr}/T_w)` fixes the pressure. Energy of the cylinder gas
(absolute Cantera energies, so burning releases :math:`u_f - u_p`):

.. math:: m_c c_v \frac{dT}{d\theta} = -p\frac{dV}{d\theta} - \frac{dQ_w}{d\theta}
          - (h_{bb} - u)\frac{dm_{bb}}{d\theta} - (h' - u)\frac{dm_{cr}}{d\theta}
          - m_c\,(u_p - u_f)(T)\,\frac{db}{d\theta},

with :math:`h' = h(T)` into the crevice and :math:`h(T_w)` out of it, :math:`h_{bb} = h(T)` out
to the crankcase (reverse flow: crankcase gas at its own temperature). Approximation: the
crevice and crankcase gas take the cylinder's composition (R, u, h at their own temperature). The burned fraction is
:math:`b = x_r + (1 - x_r)\,x_b(\theta)` with residual fraction :math:`x_r` and a burn law of this
module (double Wiebe or cosine, **not** the project's single Wiebe). The gross heat release is
:math:`dQ = m_c\,(u_f - u_p)(T_{ref})\,db`, so that
:math:`\int dQ = \Delta U_s + W + Q_w` (+ flow terms) with sensible :math:`U_s = m_c\,(u(T) - u(T_{ref}))`.

Integrated in crank angle with scipy's ``solve_ivp`` (LSODA), split at the burn start.
Nothing here imports the estimators' model modules.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

from . import kinematics as kin
from .charge import REFERENCE_TEMPERATURE, Charge, make_charge
from .wall_heat import annand_coefficient, hohenberg_coefficient
from ...physics.angles import RAD_PER_DEG

__all__ = ["PlantParameters", "PlantResult", "burn_fraction", "orifice_mass_flow", "simulate_closed_cycle",
           "HEAT_LAWS", "BURN_LAWS"]

HEAT_LAWS = ("hohenberg", "annand", "adiabatic")
BURN_LAWS = ("double-wiebe", "cosine", "none")


@dataclass(frozen=True)
class PlantParameters:
    """Parameters of the closed-valve plant (SI; angles [rad], firing TDC at 0).

    Attributes
    ----------
    bore, stroke, rod : float [m]
    compression_ratio : float [-]
    ivc, evo : float [rad], intake closing and exhaust opening
    speed_rpm : float [rpm]
    pressure_ivc : float [Pa], cylinder pressure at IVC
    temperature_ivc : float [K], cylinder gas temperature at IVC
    residual_fraction : float [-], burned-gas mass fraction of the charge at IVC
    wall_temperature : float [K]
    heat_law : "hohenberg", "annand" or "adiabatic"
    heat_scale : float [-], multiplies the heat-transfer coefficient
    cv_scale : float [-], multiplies the charge's sensible internal energy
        :math:`u(T) - u(T_{ref})` and so its :math:`c_v` (a gas-property level different from
        Cantera's; :math:`\\gamma - 1` scales as :math:`1/s`); the chemical energy at
        :math:`T_{ref}` is unchanged
    blowby_area : float [m2], effective orifice area :math:`C_d A` to the crankcase (0: none)
    crankcase_pressure : float [Pa]; crankcase_temperature : float [K]
    crevice_volume : float [m3] (0: none)
    burn_law : "double-wiebe", "cosine" or "none" (motored)
    burn_start : float [rad]; burn_duration : float [rad] (cosine; the main Wiebe's duration)
    combustion_efficiency : float [-], fraction of the fresh charge burned by EVO
    wiebe_first_fraction, wiebe_first_duration [rad], wiebe_first_m, wiebe_main_m, wiebe_a :
        double-Wiebe shape: two Wiebe functions from the same start
    fuel, mechanism, equivalence_ratio : the charge (see :func:`charge.make_charge`)
    """

    bore: float = 0.069
    stroke: float = 0.0768
    rod: float = 0.128
    compression_ratio: float = 9.8
    ivc: float = -135.0 * RAD_PER_DEG
    evo: float = 135.0 * RAD_PER_DEG
    speed_rpm: float = 3000.0
    pressure_ivc: float = 0.55e5
    temperature_ivc: float = 330.0
    residual_fraction: float = 0.08
    wall_temperature: float = 400.0
    heat_law: str = "hohenberg"
    heat_scale: float = 1.0
    cv_scale: float = 1.0
    blowby_area: float = 0.0
    crankcase_pressure: float = 1.0e5
    crankcase_temperature: float = 350.0
    crevice_volume: float = 0.0
    burn_law: str = "double-wiebe"
    burn_start: float = -15.0 * RAD_PER_DEG
    burn_duration: float = 60.0 * RAD_PER_DEG
    combustion_efficiency: float = 0.97
    wiebe_first_fraction: float = 0.25
    wiebe_first_duration: float = 30.0 * RAD_PER_DEG
    wiebe_first_m: float = 1.0
    wiebe_main_m: float = 2.5
    wiebe_a: float = 6.9
    fuel: str = "C3H8"
    mechanism: str = "gri30.yaml"
    equivalence_ratio: float = 1.0

    def __post_init__(self):
        positive = ("bore", "stroke", "rod", "speed_rpm", "pressure_ivc", "temperature_ivc", "wall_temperature",
                    "crankcase_pressure", "crankcase_temperature", "equivalence_ratio", "wiebe_a",
                    "burn_duration", "wiebe_first_duration", "cv_scale")
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} = {v!r} must be a finite number > 0")
        for name in ("blowby_area", "crevice_volume", "heat_scale", "wiebe_first_m", "wiebe_main_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} = {v!r} must be a finite number >= 0")
        if not (1.5 < self.compression_ratio < 40):
            raise ValueError(f"compression_ratio = {self.compression_ratio} must be in (1.5, 40)")
        if not (self.rod > 0.5 * self.stroke):
            raise ValueError(f"rod = {self.rod} m must exceed the crank radius {0.5 * self.stroke} m")
        if not (-math.pi * 1.01 < self.ivc < self.burn_start < self.evo < math.pi * 1.01):
            raise ValueError("angles must satisfy -180 deg < ivc < burn_start < evo < 180 deg "
                             f"(got {self.ivc / RAD_PER_DEG:g}, {self.burn_start / RAD_PER_DEG:g}, {self.evo / RAD_PER_DEG:g} deg)")
        for name in ("residual_fraction", "combustion_efficiency", "wiebe_first_fraction"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0 <= v <= 1):
                raise ValueError(f"{name} = {v!r} must be in [0, 1]")
        if self.residual_fraction >= 1:
            raise ValueError("residual_fraction must be < 1")
        if self.heat_law not in HEAT_LAWS:
            raise ValueError(f"heat_law {self.heat_law!r} not in {HEAT_LAWS}")
        if self.burn_law not in BURN_LAWS:
            raise ValueError(f"burn_law {self.burn_law!r} not in {BURN_LAWS}")

    @property
    def mean_piston_speed(self) -> float:
        """[m/s]: 2 S N / 60."""
        return 2.0 * self.stroke * self.speed_rpm / 60.0

    @property
    def angular_speed(self) -> float:
        """[rad/s]."""
        return 2.0 * math.pi * self.speed_rpm / 60.0

    def volume(self, theta):
        """Cylinder volume [m3] at theta [rad]."""
        return kin.cylinder_volume(theta, self.bore, self.stroke, self.rod, self.compression_ratio)


@dataclass(frozen=True)
class PlantResult:
    """Trace of one closed-valve cycle (arrays on the requested grid, SI).

    Attributes
    ----------
    theta : [rad]; pressure : [Pa]; temperature : [K]; volume : [m3]
    mass : [kg], gas in the cylinder volume; crevice_mass : [kg]; leaked_mass : [kg], net blow-by so far
    burned_fraction : [-], b (residual included)
    heat_release_rate, wall_heat_rate : [J/rad]
    trapped_mass : float [kg], the TRUE trapped mass at IVC (cylinder + crevice)
    mass_ivc : float [kg], gas in the cylinder volume at IVC (p V / R T)
    temperature_ivc, pressure_ivc : float [K], [Pa]
    heat_release_total : float [J]; imep_closed : float [Pa], closed-phase work / displacement
    params : PlantParameters
    """

    theta: np.ndarray
    pressure: np.ndarray
    temperature: np.ndarray
    volume: np.ndarray
    mass: np.ndarray
    crevice_mass: np.ndarray
    leaked_mass: np.ndarray
    burned_fraction: np.ndarray
    heat_release_rate: np.ndarray
    wall_heat_rate: np.ndarray
    trapped_mass: float
    mass_ivc: float
    temperature_ivc: float
    pressure_ivc: float
    heat_release_total: float
    imep_closed: float
    params: PlantParameters = field(repr=False)


def _wiebe(z, a, m):
    z = np.clip(z, 0.0, None)
    return 1.0 - np.exp(-a * z ** (m + 1.0)), a * (m + 1.0) * z**m * np.exp(-a * z ** (m + 1.0))


def burn_fraction(theta, params: PlantParameters):
    """Fresh-charge mass fraction burned :math:`x_b` [-] and its rate [1/rad] at theta [rad].

    ``double-wiebe``: :math:`\\eta[\\beta W_1 + (1-\\beta) W_2]`,
    :math:`W_i = 1 - \\exp(-a z_i^{m_i+1})`, :math:`z_i = (\\theta-\\theta_s)/\\Delta\\theta_i`;
    ``cosine``: :math:`\\eta\\,(1 - \\cos(\\pi z))/2` for :math:`0 \\le z \\le 1`.
    """
    th = np.asarray(theta, dtype=float)
    pr = params
    eta = pr.combustion_efficiency
    if pr.burn_law == "none":
        return np.zeros_like(th), np.zeros_like(th)
    if pr.burn_law == "cosine":
        z = np.clip((th - pr.burn_start) / pr.burn_duration, 0.0, 1.0)
        x = 0.5 * eta * (1.0 - np.cos(np.pi * z))
        dx = np.where((z > 0) & (z < 1), 0.5 * eta * np.pi / pr.burn_duration * np.sin(np.pi * z), 0.0)
        return x, dx
    beta = pr.wiebe_first_fraction
    w1, d1 = _wiebe((th - pr.burn_start) / pr.wiebe_first_duration, pr.wiebe_a, pr.wiebe_first_m)
    w2, d2 = _wiebe((th - pr.burn_start) / pr.burn_duration, pr.wiebe_a, pr.wiebe_main_m)
    x = eta * (beta * w1 + (1 - beta) * w2)
    dx = eta * (beta * d1 / pr.wiebe_first_duration + (1 - beta) * d2 / pr.burn_duration)
    return np.where(th > pr.burn_start, x, 0.0), np.where(th > pr.burn_start, dx, 0.0)


def orifice_mass_flow(effective_area, p_up, t_up, p_down, r, gamma):
    r"""Isentropic compressible orifice flow [kg/s], upstream to downstream (>= 0).

    .. math:: \dot m = C_dA\,\frac{p_u}{\sqrt{R T_u}}\,\sqrt{\frac{2\gamma}{\gamma-1}
              \big(\pi^{2/\gamma} - \pi^{(\gamma+1)/\gamma}\big)}, \quad
              \pi = \max\!\big(p_d/p_u,\ (2/(\gamma+1))^{\gamma/(\gamma-1)}\big)

    Parameters
    ----------
    effective_area : float [m2]; p_up, p_down : [Pa]; t_up : [K]; r : [J/(kg K)]; gamma : [-]
    """
    if effective_area <= 0 or p_up <= p_down:
        return 0.0
    crit = (2.0 / (gamma + 1.0)) ** (gamma / (gamma - 1.0))
    pi = max(p_down / p_up, crit)
    psi = math.sqrt(max(2.0 * gamma / (gamma - 1.0) * (pi ** (2.0 / gamma) - pi ** ((gamma + 1.0) / gamma)), 0.0))
    return effective_area * p_up / math.sqrt(r * t_up) * psi


class _Rhs:
    """Right-hand side d/dtheta of (T, m_total, m_leaked) and the rates it derives."""

    def __init__(self, pr: PlantParameters, charge: Charge):
        self.pr, self.ch = pr, charge
        self.omega = pr.angular_speed
        self.cm = pr.mean_piston_speed
        self.u_ref_f, self.u_ref_p = charge.internal_energy(REFERENCE_TEMPERATURE, 0.0), charge.internal_energy(
            REFERENCE_TEMPERATURE, 1.0)
        self.hv = charge.heating_value

    def properties(self, temperature, b):
        """(u [J/kg], cv [J/(kg K)], u_p - u_f [J/kg]) with the sensible part scaled by ``cv_scale``."""
        u, cv, du_burn = self.ch.properties(temperature, b)
        s = self.pr.cv_scale
        if s == 1.0:
            return u, cv, du_burn
        u_ref = (1.0 - b) * self.u_ref_f + b * self.u_ref_p
        du_ref = self.u_ref_p - self.u_ref_f
        return u_ref + s * (u - u_ref), s * cv, du_ref + s * (du_burn - du_ref)

    def enthalpy(self, temperature, b):
        """h = u + R T [J/kg] of the (scaled) charge at T [K], b [-]."""
        return self.properties(temperature, b)[0] + self.ch.gas_constant(b) * temperature

    def burned(self, theta):
        pr = self.pr
        x, dx = burn_fraction(theta, pr)
        xr = pr.residual_fraction
        return float(xr + (1 - xr) * x), float((1 - xr) * dx)

    def state(self, theta, temperature, m_total):
        """(p [Pa], m_c [kg], m_cr [kg], b [-], R) from the state."""
        pr = self.pr
        b, _ = self.burned(theta)
        r = self.ch.gas_constant(b)
        vol = float(pr.volume(theta))
        q = m_total / (vol / temperature + pr.crevice_volume / pr.wall_temperature)
        return q * r, q * vol / temperature, q * pr.crevice_volume / pr.wall_temperature, b, r

    def wall_coefficient(self, p, temperature, vol, m_c, b):
        pr = self.pr
        if pr.heat_law == "hohenberg":
            h = hohenberg_coefficient(p, temperature, vol, self.cm)
        elif pr.heat_law == "annand":
            k, mu = self.ch.transport(temperature, b)
            h = annand_coefficient(m_c / vol, k, mu, pr.bore, self.cm)
        else:
            h = 0.0
        return float(h) * pr.heat_scale

    def rates(self, theta, y):
        pr, ch, w = self.pr, self.ch, self.omega
        temperature, m_total = float(y[0]), float(y[1])
        b, db = self.burned(theta)
        r = ch.gas_constant(b)
        dr = (ch.r_products - ch.r_fresh) * db
        vol = float(pr.volume(theta))
        dvol = float(kin.cylinder_volume_rate(theta, pr.bore, pr.stroke, pr.rod))
        vcr, tw = pr.crevice_volume, pr.wall_temperature
        den = vol / temperature + vcr / tw
        q = m_total / den
        p = q * r
        m_c = q * vol / temperature
        u, cv, du_burn = self.properties(temperature, b)
        area = float(kin.heat_transfer_area(theta, pr.bore, pr.stroke, pr.rod, pr.compression_ratio))
        h = self.wall_coefficient(p, temperature, vol, m_c, b)
        dq_wall = h * area * (temperature - tw) / w
        # blow-by (per rad); reverse flow is crankcase gas at its temperature, cylinder composition
        gamma = 1.0 + r / cv
        if pr.blowby_area > 0 and p > pr.crankcase_pressure:
            dm_bb = orifice_mass_flow(pr.blowby_area, p, temperature, pr.crankcase_pressure, r, gamma) / w
            h_bb_minus_u = r * temperature
        elif pr.blowby_area > 0 and p < pr.crankcase_pressure:
            dm_bb = -orifice_mass_flow(pr.blowby_area, pr.crankcase_pressure, pr.crankcase_temperature, p, r,
                                       gamma) / w
            h_bb_minus_u = self.enthalpy(pr.crankcase_temperature, b) - u
        else:
            dm_bb, h_bb_minus_u = 0.0, 0.0
        dm_total = -dm_bb
        # m_cr = q Vcr / Tw with q = p / R; from m_total = q (V/T + Vcr/Tw):
        # dq = (dm_total - q dV/T + q V dT/T^2) / den, so dm_cr = c0 + c1 dT
        c0 = (vcr / tw) * (dm_total - q * dvol / temperature) / den
        c1 = (vcr / tw) * q * vol / temperature**2 / den
        rhs0 = -p * dvol - dq_wall - h_bb_minus_u * dm_bb - m_c * du_burn * db
        hp_minus_u = r * temperature  # into the crevice: cylinder enthalpy
        dT = (rhs0 - hp_minus_u * c0) / (m_c * cv + hp_minus_u * c1)
        dm_cr = c0 + c1 * dT
        if dm_cr < 0 and vcr > 0:  # out of the crevice: gas at the wall temperature
            hp_minus_u = self.enthalpy(tw, b) - u
            dT = (rhs0 - hp_minus_u * c0) / (m_c * cv + hp_minus_u * c1)
            dm_cr = c0 + c1 * dT
        dq_release = m_c * (self.u_ref_f - self.u_ref_p) * db
        dp = r * (dm_total - q * dvol / temperature + q * vol * dT / temperature**2) / den + q * dr
        return dict(dT=dT, dm_total=dm_total, dm_bb=dm_bb, p=p, m_c=m_c, m_cr=q * vcr / tw, b=b, vol=vol,
                    dvol=dvol, dq_wall=dq_wall, dq_release=dq_release, dp=dp)

    def __call__(self, theta, y):
        d = self.rates(theta, y)
        return [d["dT"], d["dm_total"], d["dm_bb"]]


def simulate_closed_cycle(params: PlantParameters, theta=None, *, resolution: float = 0.1 * RAD_PER_DEG,
                          rtol: float = 1e-8) -> PlantResult:
    """Integrate the closed-valve cycle IVC..EVO of :class:`PlantParameters`.

    Parameters
    ----------
    params : PlantParameters
    theta : array [rad], optional, output angles within [ivc, evo] (default a uniform grid of
        ``resolution`` from IVC to EVO)
    resolution : float [rad]
    rtol : float, relative tolerance of LSODA

    Returns
    -------
    PlantResult

    Raises
    ------
    ValueError
        Output angles outside IVC..EVO, or an integration failure.
    """
    pr = params
    if theta is None:
        n = int(round((pr.evo - pr.ivc) / resolution)) + 1
        theta = np.linspace(pr.ivc, pr.evo, n)
    theta = np.asarray(theta, dtype=float)
    if theta.ndim != 1 or theta.size < 2 or np.any(np.diff(theta) <= 0):
        raise ValueError("theta must be a strictly increasing 1-D array")
    if theta[0] < pr.ivc - 1e-12 or theta[-1] > pr.evo + 1e-12:
        raise ValueError("theta must lie within IVC..EVO")
    charge = make_charge(pr.fuel, pr.equivalence_ratio, pr.mechanism)
    rhs = _Rhs(pr, charge)
    b0 = pr.residual_fraction
    vol0 = float(pr.volume(pr.ivc))
    q0 = pr.pressure_ivc / charge.gas_constant(b0)
    m_total0 = q0 * (vol0 / pr.temperature_ivc + pr.crevice_volume / pr.wall_temperature)
    y0 = np.array([pr.temperature_ivc, m_total0, 0.0])
    # split at the burn start (derivative kink of the burn law)
    breaks = [pr.ivc, pr.evo]
    if pr.burn_law != "none" and pr.ivc < pr.burn_start < pr.evo:
        breaks = [pr.ivc, pr.burn_start, pr.evo]
    if pr.burn_law == "cosine" and pr.burn_start + pr.burn_duration < pr.evo:
        breaks.insert(-1, pr.burn_start + pr.burn_duration)
    ys = np.empty((theta.size, 3))
    y = y0
    atol = np.array([1e-6, 1e-14 * max(m_total0, 1e-9) * 1e3, 1e-15])
    for a, b in zip(breaks[:-1], breaks[1:]):
        last = b == breaks[-1]
        sel = (theta >= a) & ((theta <= b) if last else (theta < b))
        t_eval = theta[sel]
        sol = solve_ivp(rhs, (a, b), y, method="LSODA", t_eval=np.unique(np.r_[t_eval, b]), rtol=rtol, atol=atol,
                        max_step=1.0 * RAD_PER_DEG)
        if not sol.success:
            raise ValueError(f"plant integration failed between {a / RAD_PER_DEG:g} and {b / RAD_PER_DEG:g} deg: {sol.message}")
        keep = np.isin(sol.t, t_eval)
        ys[sel] = sol.y.T[keep]
        y = sol.y[:, -1]
    out = {k: np.empty(theta.size) for k in ("p", "m_c", "m_cr", "b", "vol", "dq_wall", "dq_release")}
    for i, th in enumerate(theta):
        d = rhs.rates(th, ys[i])
        for k in out:
            out[k][i] = d[k]
    vd = kin.swept_volume(pr.bore, pr.stroke)
    imep = float(np.trapezoid(out["p"], out["vol"]) / vd) if theta.size > 2 else math.nan
    return PlantResult(theta=theta, pressure=out["p"], temperature=ys[:, 0].copy(), volume=out["vol"],
                       mass=out["m_c"], crevice_mass=out["m_cr"], leaked_mass=ys[:, 2].copy(),
                       burned_fraction=out["b"], heat_release_rate=out["dq_release"], wall_heat_rate=out["dq_wall"],
                       trapped_mass=float(m_total0), mass_ivc=float(q0 * vol0 / pr.temperature_ivc),
                       temperature_ivc=pr.temperature_ivc, pressure_ivc=pr.pressure_ivc,
                       heat_release_total=float(np.trapezoid(out["dq_release"], theta)), imep_closed=imep, params=pr)
