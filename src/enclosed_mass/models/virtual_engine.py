r"""The virtual engine: a single-zone 0D full-cycle model of one cylinder (paper Sec. II).

State per crank angle: gas mass :math:`m`, temperature :math:`T`, burned-gas mass
:math:`m_b` (residual and combustion products), plus running integrals used for balances
(heat release, wall loss, work, enthalpy and mass through each valve). Pressure follows
from the ideal gas law :math:`p = m r T / V`, which is the paper's eq. (1) in integrated
form. The energy balance is the paper's eq. (2),

.. math::

    m c_v \dot T = -p\dot V - Q_{th} + \dot H_{in} - \dot H_{out} + LHV\,Q_{m_{comb}}
                   - u\,\dot m - m (u_b - u_f)\,\dot x,

where the last term vanishes for the paper's constant properties (:math:`u = c_v T`,
fresh and burned gas alike), and :math:`x = m_b/m`. Valve flows are compressible orifice
flows with back flow (:mod:`enclosed_mass.physics.valves`), wall losses Woschni (eqs. 3-4) or the
reduced law (eq. 8) over the closed phase, combustion Wiebe (eq. 5, corrected).

Integration is in the crank-angle domain with ``scipy.integrate.odeint`` (LSODA) around a
compiled right-hand side; cycles are repeated until the state at IVC changes by less
than a tolerance (cyclic steady state). One cycle spans -360..360 deg (firing TDC at 0).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from scipy.integrate import odeint
from scipy.optimize import brentq

from ..physics import geometry as geo
from ..physics.angles import DEG_PER_RAD
from ..physics.combustion import heat_release_rate, wiebe_rate
from .description import ASSUMED_DEFAULTS, EngineSpec, require_described
from ..physics.heat_transfer import reduced_wall_heat_loss, wall_heat_loss, woschni_coefficient, woschni_gas_velocity
from ..physics.thermo import air, cp_scalar, gas_pair, h_scalar, mixture_cp, mixture_gas_constant, u_scalar
from ..physics.valves import flow_area, valve_lift, valve_mass_flow

__all__ = [
    "EngineModelError",
    "OperatingPoint",
    "Trace",
    "Summary",
    "simulate",
    "simulate_cycle",
    "solve_operating_point",
    "closed_phase",
    "motored_operating_point",
]

CYCLE = 4.0 * math.pi  # [rad] one four-stroke cycle
CYCLE_START = -2.0 * math.pi  # [rad] gas-exchange TDC before firing TDC

# ------------------------------------------------------------------ parameter layout
(P_BORE, P_STROKE, P_ROD, P_CR, P_OMEGA, P_SP, P_VD,
 P_IO, P_IC, P_IL, P_ID, P_IN, P_ICD,
 P_EO, P_EC, P_EL, P_ED, P_EN, P_ECD,
 P_PIM, P_TIM, P_PEM, P_TEM,
 P_TW, P_WOSCHNI_COEFFICIENT, P_C1GE, P_C1CL, P_C2,
 P_K1, P_K0, P_HTMODE,
 P_IGN, P_DUR, P_WA, P_WM, P_MFUEL, P_LHV, P_MFRESH, P_COMB,
 P_PRESSURE_IVC, P_TEMPERATURE_IVC, P_VOLUME_IVC, P_MOTORED_EXPONENT, P_IVC, P_EVO) = range(45)
N_PAR = 45
N_STATE = 10  # m, T, mb, Qc, Qw, W, Hint, Hexh, mint, mexh
N_AUX = 5  # p, heat-release rate, wall-loss rate, intake flow, exhaust flow

HEAT_TRANSFER_MODES = ("woschni", "reduced")
GAS_MODELS = ("constant", "variable")


class EngineModelError(RuntimeError):
    """The virtual engine cannot produce the requested result (unreachable target, ...)."""


@njit(cache=True)
def _port_flow(lift, diameter, count, discharge_coefficient, p, t, r, gam, h, p_port, t_port, g_port):
    """Mass flow [kg/s] through one valve group (positive into the cylinder) and its enthalpy [J/kg].

    Inflow carries the port gas (``g_port`` at ``t_port``), outflow the cylinder's ``h``.
    """
    area = flow_area(lift, diameter, count, discharge_coefficient)
    cp_port = cp_scalar(g_port, t_port)
    mdot = valve_mass_flow(area, p, t, r, gam, p_port, t_port, g_port[0], cp_port / (cp_port - g_port[0]))
    return mdot, (h_scalar(g_port, t_port) if mdot > 0.0 else h)


@njit(cache=True)
def _evaluate(theta, y, par, gf, gb, out):
    """Right-hand side d/dtheta of the state, and auxiliary outputs, into ``out``."""
    omega = par[P_OMEGA]
    m = y[0]
    t = y[1]
    x = min(max(y[2] / m, 0.0), 1.0)
    bore, stroke, rod, cr = par[P_BORE], par[P_STROKE], par[P_ROD], par[P_CR]
    vol = geo.volume(theta, bore, stroke, rod, cr)
    dvol = geo.volume_derivative(theta, bore, stroke, rod) * omega  # [m3/s]
    area = geo.wall_area(theta, bore, stroke, rod, cr)

    r = mixture_gas_constant(gf[0], gb[0], x)
    cp = mixture_cp(gf, gb, x, t)
    cvm = cp - r
    uf = u_scalar(gf, t)
    ub = u_scalar(gb, t)
    u = (1.0 - x) * uf + x * ub
    h = u + r * t
    gam = cp / cvm
    p = m * r * t / vol

    # valve flows, positive into the cylinder
    li = valve_lift(theta, par[P_IO], par[P_IC], par[P_IL])
    le = valve_lift(theta, par[P_EO], par[P_EC], par[P_EL])
    mi = 0.0
    me = 0.0
    hi = 0.0
    he = 0.0
    dmb = 0.0
    if li > 0.0:
        mi, hi = _port_flow(li, par[P_ID], par[P_IN], par[P_ICD], p, t, r, gam, h, par[P_PIM], par[P_TIM], gf)
        if mi <= 0.0:
            dmb += x * mi
    if le > 0.0:
        me, he = _port_flow(le, par[P_ED], par[P_EN], par[P_ECD], p, t, r, gam, h, par[P_PEM], par[P_TEM], gb)
        dmb += me if me > 0.0 else x * me
    closed = li == 0.0 and le == 0.0 and theta > par[P_IVC] and theta < par[P_EVO]

    # wall losses
    if closed and par[P_HTMODE] == 1.0:
        qw = reduced_wall_heat_loss(area, omega, p, t, par[P_K1], par[P_K0], par[P_TW])
    else:
        c1 = par[P_C1CL] if closed else par[P_C1GE]
        burning = closed and par[P_COMB] > 0.0 and theta > par[P_IGN]
        c2 = par[P_C2] if burning else 0.0
        p_mot = par[P_PRESSURE_IVC] * (par[P_VOLUME_IVC] / vol) ** par[P_MOTORED_EXPONENT] if closed else p
        w = woschni_gas_velocity(c1, par[P_SP], c2, par[P_VD], par[P_TEMPERATURE_IVC], par[P_PRESSURE_IVC], par[P_VOLUME_IVC], p, p_mot)
        hc = woschni_coefficient(p, t, par[P_BORE], w, par[P_WOSCHNI_COEFFICIENT])
        qw = wall_heat_loss(hc, area, t, par[P_TW])

    # combustion, closed phase only
    qc = 0.0
    if closed and par[P_COMB] > 0.0 and theta > par[P_IGN]:
        qc = heat_release_rate(theta, par[P_IGN], par[P_DUR], par[P_WA], par[P_WM], par[P_MFUEL], par[P_LHV], omega)
        dmb += par[P_MFRESH] * omega * wiebe_rate(theta, par[P_IGN], par[P_DUR], par[P_WA], par[P_WM])

    dm = mi + me
    dxdt = (dmb - x * dm) / m
    du_total = -p * dvol - qw + qc + hi * mi + he * me
    dt = (du_total - u * dm - m * (ub - uf) * dxdt) / (m * cvm)

    inv = 1.0 / omega
    out[0] = dm * inv
    out[1] = dt * inv
    out[2] = dmb * inv
    out[3] = qc * inv
    out[4] = qw * inv
    out[5] = p * dvol * inv
    out[6] = hi * mi * inv
    out[7] = he * me * inv
    out[8] = mi * inv
    out[9] = me * inv
    out[10] = p
    out[11] = qc
    out[12] = qw
    out[13] = mi
    out[14] = me


@njit(cache=True)
def _rhs(theta, y, par, gf, gb):
    out = np.empty(N_STATE + N_AUX)
    _evaluate(theta, y, par, gf, gb, out)
    return out[:N_STATE]


@njit(cache=True)
def _auxiliary(theta, ys, par, gf, gb):
    res = np.empty((theta.size, N_AUX))
    out = np.empty(N_STATE + N_AUX)
    for i in range(theta.size):
        _evaluate(theta[i], ys[i], par, gf, gb, out)
        res[i] = out[N_STATE:]
    return res


# ---------------------------------------------------------------------- data types
@dataclass(frozen=True)
class OperatingPoint:
    """Boundary conditions and settings of one operating point.

    Attributes
    ----------
    speed_rpm : float [rpm]
    intake_pressure : float [Pa], intake manifold (throttle sets it)
    intake_temperature : float [K]
    exhaust_pressure : float [Pa]
    exhaust_temperature : float [K]
    ignition : float [rad], start of combustion, firing TDC at 0
    air_fuel_equivalence : float [-]
    combustion : bool, False for a motored engine (with the variable gas, the charge is then air)
    """

    speed_rpm: float
    intake_pressure: float
    intake_temperature: float
    exhaust_pressure: float
    exhaust_temperature: float
    ignition: float
    air_fuel_equivalence: float = 1.0
    combustion: bool = True


@dataclass(frozen=True)
class Trace:
    """One simulated cycle on a uniform crank-angle grid (-360..360 deg, firing TDC at 0).

    Attributes
    ----------
    theta : array [rad]
    time : array [s], from the start of the cycle
    pressure : array [Pa]
    temperature : array [K]
    mass : array [kg]
    volume : array [m3]
    burned_fraction : array [-], burned-gas mass fraction x = m_b/m
    heat_release_rate : array [W]
    heat_release : array [J], cumulative from the start of the cycle
    wall_heat_rate : array [W], positive when the gas loses heat
    wall_heat : array [J], cumulative
    work : array [J], cumulative p dV
    intake_flow : array [kg/s], positive into the cylinder
    exhaust_flow : array [kg/s], positive into the cylinder
    intake_mass : array [kg], cumulative net mass through the intake valves
    exhaust_mass : array [kg], cumulative net mass through the exhaust valves
    intake_enthalpy : array [J], cumulative enthalpy through the intake valves
    exhaust_enthalpy : array [J], cumulative enthalpy through the exhaust valves
    """

    theta: np.ndarray
    time: np.ndarray
    pressure: np.ndarray
    temperature: np.ndarray
    mass: np.ndarray
    volume: np.ndarray
    burned_fraction: np.ndarray
    heat_release_rate: np.ndarray
    heat_release: np.ndarray
    wall_heat_rate: np.ndarray
    wall_heat: np.ndarray
    work: np.ndarray
    intake_flow: np.ndarray
    exhaust_flow: np.ndarray
    intake_mass: np.ndarray
    exhaust_mass: np.ndarray
    intake_enthalpy: np.ndarray
    exhaust_enthalpy: np.ndarray

    # (column name, attribute, factor from SI to the column unit)
    COLUMNS = (
        ("crank_angle_deg", "theta", DEG_PER_RAD),
        ("time_ms", "time", 1e3),
        ("pressure_bar", "pressure", 1e-5),
        ("temperature_K", "temperature", 1.0),
        ("mass_mg", "mass", 1e6),
        ("volume_cm3", "volume", 1e6),
        ("burned_fraction", "burned_fraction", 1.0),
        ("heat_release_rate_kW", "heat_release_rate", 1e-3),
        ("heat_release_J", "heat_release", 1.0),
        ("wall_heat_rate_kW", "wall_heat_rate", 1e-3),
        ("wall_heat_J", "wall_heat", 1.0),
        ("work_J", "work", 1.0),
        ("intake_flow_g_per_s", "intake_flow", 1e3),
        ("exhaust_flow_g_per_s", "exhaust_flow", 1e3),
        ("intake_mass_mg", "intake_mass", 1e6),
        ("exhaust_mass_mg", "exhaust_mass", 1e6),
    )

    def to_csv(self, path) -> None:
        """Write the trace as CSV with a header naming quantity and unit (edge units)."""
        from ..output_files import atomic_writer

        names = [c[0] for c in self.COLUMNS]
        data = np.column_stack([getattr(self, a) * f for _, a, f in self.COLUMNS])
        with atomic_writer(path, "trace") as f:
            np.savetxt(f, data, delimiter=",", header=",".join(names), comments="", fmt="%.9g")


@dataclass(frozen=True)
class Summary:
    """Figures of one converged operating point (SI; ``to_json_dict`` gives edge units).

    Attributes
    ----------
    speed_rpm : float [rpm]
    intake_pressure : float [Pa]
    imep_net, imep_gross, pmep : float [Pa]; pmep = gross - net (> 0 when throttled)
    trapped_mass : float [kg], in-cylinder mass at IVC
    fuel_mass : float [kg] per cycle
    residual_fraction : float [-], burned-gas mass fraction at IVC
    peak_pressure : float [Pa]
    peak_pressure_angle : float [rad]
    ivc, evo, ignition : float [rad]
    cycles : int, cycles simulated to reach the cyclic steady state
    converged : bool
    ivc_change : float [-], relative change of the IVC state over the last cycle
    heat_transfer : str
    gas : str
    k1, k0 : float [m/K], reduced-law constants of the engine file
    energy_residual : float [-], first-law balance error over the cycle, relative to the
        heat released (or to the wall loss when motored)
    mass_residual : float [-], (mass in - mass out) / mass in over the cycle
    combustion : bool
    """

    speed_rpm: float
    intake_pressure: float
    imep_net: float
    imep_gross: float
    pmep: float
    trapped_mass: float
    fuel_mass: float
    residual_fraction: float
    peak_pressure: float
    peak_pressure_angle: float
    ivc: float
    evo: float
    ignition: float
    cycles: int
    converged: bool
    ivc_change: float
    heat_transfer: str
    gas: str
    k1: float
    k0: float
    energy_residual: float
    mass_residual: float
    combustion: bool
    temperature_ivc: float = float("nan")
    pressure_ivc: float = float("nan")

    def to_json_dict(self) -> dict:
        """Summary in edge units (bar, deg, mg) with unit-suffixed keys."""
        deg = DEG_PER_RAD
        return {
            "speed_rpm": self.speed_rpm,
            "intake_pressure_bar": self.intake_pressure * 1e-5,
            "imep_net_bar": self.imep_net * 1e-5,
            "imep_gross_bar": self.imep_gross * 1e-5,
            "pmep_bar": self.pmep * 1e-5,
            "trapped_mass_mg": self.trapped_mass * 1e6,
            "fuel_mass_mg": self.fuel_mass * 1e6,
            "residual_gas_fraction": self.residual_fraction,
            "peak_pressure_bar": self.peak_pressure * 1e-5,
            "peak_pressure_deg": self.peak_pressure_angle * deg,
            "pressure_ivc_bar": self.pressure_ivc * 1e-5,
            "temperature_ivc_K": self.temperature_ivc,
            "ivc_deg": self.ivc * deg,
            "evo_deg": self.evo * deg,
            "ignition_deg": self.ignition * deg,
            "combustion": self.combustion,
            "cycles_to_converge": self.cycles,
            "converged": self.converged,
            "ivc_state_change": self.ivc_change,
            "heat_transfer": self.heat_transfer,
            "gas": self.gas,
            "k1_m_per_K": self.k1,
            "k0_m_per_K": self.k0,
            "energy_balance_residual": self.energy_residual,
            "mass_balance_residual": self.mass_residual,
            "angle_convention": "tdc0 (firing TDC at 0 deg)",
        }


@dataclass
class _Model:
    """Compiled-model inputs of one engine and operating point (internal)."""

    par: np.ndarray
    gf: np.ndarray
    gb: np.ndarray
    spec: EngineSpec
    point: OperatingPoint
    heat_transfer: str
    gas: str
    afr: float = field(default=0.0)


def _build_model(spec: EngineSpec, point: OperatingPoint, heat_transfer: str, gas: str,
                 fuelled: bool | None = None) -> _Model:
    if heat_transfer not in HEAT_TRANSFER_MODES:
        raise ValueError(f"heat_transfer = {heat_transfer!r}; accepted {HEAT_TRANSFER_MODES}")
    if gas not in GAS_MODELS:
        raise ValueError(f"gas = {gas!r}; accepted {GAS_MODELS}")
    reduced = ("heat_transfer.k1_m_per_K", "heat_transfer.k0_m_per_K") if heat_transfer == "reduced" else ()
    require_described(spec, "the virtual engine", ASSUMED_DEFAULTS + reduced)
    if not (50.0 <= point.speed_rpm <= 20000.0):
        raise ValueError(f"speed = {point.speed_rpm} rpm; accepted 50 to 20000 rpm")
    if not (0.05e5 <= point.intake_pressure <= 10e5):
        raise ValueError(f"intake pressure = {point.intake_pressure * 1e-5:g} bar; accepted 0.05 to 10 bar")
    g = spec.geometry
    iv, ev = spec.valves.intake, spec.valves.exhaust
    ht = spec.heat_transfer
    cb = spec.combustion
    if not (iv.closes < point.ignition < ev.opens):
        raise ValueError(
            f"ignition = {math.degrees(point.ignition):g} deg must lie between IVC "
            f"({math.degrees(iv.closes):g}) and EVO ({math.degrees(ev.opens):g}) deg"
        )
    gf, gb = gas_pair(spec.gas, point.air_fuel_equivalence, gas)
    if gas == "variable" and not (point.combustion if fuelled is None else fuelled):
        # a motored engine breathes air, and its residual is air too
        gf = gb = air()
    par = np.zeros(N_PAR)
    par[P_BORE], par[P_STROKE], par[P_ROD] = g.bore, g.stroke, g.rod
    par[P_CR] = g.compression_ratio
    par[P_OMEGA] = geo.angular_speed(point.speed_rpm)
    par[P_SP] = geo.mean_piston_speed(g.stroke, point.speed_rpm)
    par[P_VD] = geo.displacement_volume(g.bore, g.stroke)
    par[P_IO:P_ICD + 1] = iv.opens, iv.closes, iv.max_lift, iv.diameter, iv.count, iv.discharge_coefficient
    par[P_EO:P_ECD + 1] = ev.opens, ev.closes, ev.max_lift, ev.diameter, ev.count, ev.discharge_coefficient
    par[P_PIM], par[P_TIM] = point.intake_pressure, point.intake_temperature
    par[P_PEM], par[P_TEM] = point.exhaust_pressure, point.exhaust_temperature
    par[P_TW] = ht.wall_temperature
    par[P_WOSCHNI_COEFFICIENT] = ht.woschni.coefficient * ht.woschni.scale
    par[P_C1GE], par[P_C1CL], par[P_C2] = ht.woschni.c1_gas_exchange, ht.woschni.c1_closed, ht.woschni.c2_combustion
    par[P_K1], par[P_K0] = ht.k1, ht.k0
    par[P_HTMODE] = 1.0 if heat_transfer == "reduced" else 0.0
    par[P_IGN], par[P_DUR], par[P_WA], par[P_WM] = point.ignition, cb.duration, cb.wiebe_a, cb.wiebe_m
    par[P_LHV] = cb.lhv
    par[P_COMB] = 1.0 if point.combustion else 0.0
    par[P_IVC], par[P_EVO] = iv.closes, ev.opens
    # placeholders until the first IVC sets them
    par[P_PRESSURE_IVC], par[P_TEMPERATURE_IVC], par[P_MOTORED_EXPONENT] = point.intake_pressure, point.intake_temperature, 1.35
    par[P_VOLUME_IVC] = geo.volume(iv.closes, g.bore, g.stroke, g.rod, g.compression_ratio)
    model = _Model(par=par, gf=gf.as_array(), gb=gb.as_array(), spec=spec, point=point,
                   heat_transfer=heat_transfer, gas=gas)
    model.afr = cb.afr_stoich * point.air_fuel_equivalence
    return model


def _set_ivc_state(model: _Model, y_ivc: np.ndarray) -> None:
    """Per-cycle quantities fixed at IVC: Woschni reference state, fuel, fresh charge."""
    par = model.par
    g = model.spec.geometry
    m, t, mb = y_ivc[0], y_ivc[1], y_ivc[2]
    x = min(max(mb / m, 0.0), 1.0)
    v = geo.volume(par[P_IVC], g.bore, g.stroke, g.rod, g.compression_ratio)
    r = mixture_gas_constant(model.gf[0], model.gb[0], x)
    cp = mixture_cp(model.gf, model.gb, x, t)
    par[P_PRESSURE_IVC] = m * r * t / v
    par[P_TEMPERATURE_IVC] = t
    par[P_VOLUME_IVC] = v
    par[P_MOTORED_EXPONENT] = cp / (cp - r)
    fresh = m - mb
    par[P_MFRESH] = fresh
    par[P_MFUEL] = fresh / (1.0 + model.afr)


_ODE_OPTS = dict(rtol=1e-8, atol=1e-12, mxstep=20000, tfirst=True)


def _atol(y0):
    scale = np.abs(np.asarray(y0, dtype=float))
    scale[3:] = 0.0
    base = np.array([1e-11, 1e-6, 1e-11, 1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-11, 1e-11])
    return np.maximum(base, 1e-9 * scale)


def _integrate(model: _Model, y0: np.ndarray, grid: np.ndarray, breaks=None) -> np.ndarray:
    """States on ``grid`` (first point = start); the solver restarts at each break angle.

    Valve opening/closing and ignition make the right-hand side non-smooth; restarting
    LSODA there keeps its error control honest instead of stepping across the kink.
    """
    opts = dict(_ODE_OPTS)
    opts["atol"] = _atol(y0)
    inner = [] if breaks is None else [b for b in np.atleast_1d(breaks) if grid[0] < b < grid[-1]]
    edges = [grid[0], *sorted(inner), grid[-1]]
    out = np.full((grid.size, y0.size), np.nan)
    out[0] = y0
    y = np.asarray(y0, dtype=float)
    for a, b in zip(edges[:-1], edges[1:]):
        # a grid point within 1e-9 rad of a break belongs to the segment ending there
        sel = np.nonzero((grid > a + 1e-9) & (grid <= b + 1e-9))[0]
        sub = np.concatenate([[a], grid[sel]])
        if sub[-1] < b - 1e-9:
            sub = np.append(sub, b)
        ys, info = odeint(_rhs, y, sub, args=(model.par, model.gf, model.gb), full_output=True,
                          tcrit=np.array([sub[-1]]), **opts)
        if info["message"].strip() != "Integration successful." or not np.all(np.isfinite(ys)):
            raise EngineModelError(
                f"engine integration failed between {math.degrees(a):.2f} and {math.degrees(b):.2f} deg: "
                f"{info['message'].strip()}"
            )
        out[sel] = ys[1 : 1 + sel.size]
        y = ys[-1]
    if not np.all(np.isfinite(out)):
        raise EngineModelError("engine integration left output angles without a state")
    if np.any(out[:, 0] <= 0) or np.any(out[:, 1] <= 0):
        raise EngineModelError("engine integration gave a non-positive mass or temperature")
    return out


def _events(model: _Model) -> np.ndarray:
    par = model.par
    pts = []
    for ang in (par[P_IO], par[P_IC], par[P_EO], par[P_EC], par[P_IGN]):
        for k in (-1, 0, 1):
            a = ang + k * CYCLE
            if CYCLE_START < a < CYCLE_START + CYCLE:
                pts.append(a)
    return np.array(sorted(pts))


def _run_cycle(model: _Model, y_start: np.ndarray, grid: np.ndarray | None = None):
    """One cycle from -360 deg; returns (state at end, state at IVC, trace states or None)."""
    ivc = model.par[P_IVC]
    tcrit = _events(model)
    y0 = y_start.copy()
    y0[3:] = 0.0
    if grid is None:
        grid = np.array([CYCLE_START, CYCLE_START + CYCLE])
        keep = False
    else:
        keep = True
    # The cycle is integrated in two parts split at IVC whatever the output grid: a grid
    # point within 1e-9 rad of IVC (rounding of a fine grid) is the IVC state itself, so
    # the output resolution never changes the integration.
    before = grid < ivc - 1e-9
    after = grid > ivc + 1e-9
    ys1 = _integrate(model, y0, np.concatenate([grid[before], [ivc]]), tcrit[tcrit < ivc])
    y_ivc = ys1[-1].copy()
    _set_ivc_state(model, y_ivc)
    ys2 = _integrate(model, y_ivc, np.concatenate([[ivc], grid[after]]), tcrit[tcrit > ivc])
    states = None
    if keep:
        states = np.empty((grid.size, y0.size))
        states[before] = ys1[:-1]
        states[~(before | after)] = y_ivc
        states[after] = ys2[1:]
    return ys2[-1].copy(), y_ivc, states


def _initial_state(model: _Model) -> np.ndarray:
    g = model.spec.geometry
    v0 = geo.volume(CYCLE_START, g.bore, g.stroke, g.rod, g.compression_ratio)
    p, t = model.point.exhaust_pressure, model.point.exhaust_temperature
    m = p * v0 / (model.gb[0] * t)
    y = np.zeros(N_STATE)
    y[0], y[1], y[2] = m, t, m
    return y


def _converge(model: _Model, y_start: np.ndarray | None, tol: float, max_cycles: int):
    y = _initial_state(model) if y_start is None else y_start.copy()
    prev = None
    change = math.inf
    for n in range(1, max_cycles + 1):
        y_end, y_ivc, _ = _run_cycle(model, y)
        if prev is not None:
            x_now = y_ivc[2] / y_ivc[0]
            x_prev = prev[2] / prev[0]
            change = max(abs(y_ivc[0] / prev[0] - 1), abs(y_ivc[1] / prev[1] - 1), abs(x_now - x_prev))
            if change < tol:
                return y, n, True, change
        prev = y_ivc
        y = y_end
    return y, max_cycles, False, change


def _trace_and_summary(model: _Model, y_start, grid, cycles, converged, change) -> tuple[Trace, Summary]:
    spec = model.spec
    g = spec.geometry
    _, y_ivc, ys = _run_cycle(model, y_start, grid)
    aux = _auxiliary(grid, ys, model.par, model.gf, model.gb)
    omega = model.par[P_OMEGA]
    vol = geo.volume(grid, g.bore, g.stroke, g.rod, g.compression_ratio)
    p = aux[:, 0]
    trace = Trace(
        theta=grid, time=(grid - grid[0]) / omega, pressure=p, temperature=ys[:, 1], mass=ys[:, 0],
        volume=vol, burned_fraction=np.clip(ys[:, 2] / ys[:, 0], 0, 1),
        heat_release_rate=aux[:, 1], heat_release=ys[:, 3], wall_heat_rate=aux[:, 2], wall_heat=ys[:, 4],
        work=ys[:, 5], intake_flow=aux[:, 3], exhaust_flow=aux[:, 4], intake_mass=ys[:, 8],
        exhaust_mass=ys[:, 9], intake_enthalpy=ys[:, 6], exhaust_enthalpy=ys[:, 7],
    )
    vd = geo.displacement_volume(g.bore, g.stroke)
    imep_net = trace.work[-1] / vd
    w_gross = np.interp(math.pi, grid, trace.work) - np.interp(-math.pi, grid, trace.work)
    imep_gross = w_gross / vd
    # first law over the cycle: dU = Qc - Qw - W + H_in
    x0, x1 = trace.burned_fraction[0], trace.burned_fraction[-1]
    gf, gb = model.gf, model.gb
    u0 = (1 - x0) * u_scalar(gf, ys[0, 1]) + x0 * u_scalar(gb, ys[0, 1])
    u1 = (1 - x1) * u_scalar(gf, ys[-1, 1]) + x1 * u_scalar(gb, ys[-1, 1])
    du = ys[-1, 0] * u1 - ys[0, 0] * u0
    rhs = ys[-1, 3] - ys[-1, 4] - ys[-1, 5] + ys[-1, 6] + ys[-1, 7]
    ref = ys[-1, 3] if model.point.combustion else max(abs(ys[-1, 4]), abs(ys[-1, 5]))
    energy_residual = abs(du - rhs) / ref if ref > 0 else float("nan")
    m_in = np.sum(np.clip(trace.intake_flow, 0, None)) + np.sum(np.clip(trace.exhaust_flow, 0, None))
    m_out = -np.sum(np.clip(trace.intake_flow, None, 0)) - np.sum(np.clip(trace.exhaust_flow, None, 0))
    mass_residual = abs(m_in - m_out) / m_in if m_in > 0 else float("nan")
    ipk = int(np.argmax(p))
    ht = spec.heat_transfer
    summary = Summary(
        speed_rpm=model.point.speed_rpm, intake_pressure=model.point.intake_pressure,
        imep_net=imep_net, imep_gross=imep_gross, pmep=imep_gross - imep_net,
        trapped_mass=y_ivc[0], fuel_mass=model.par[P_MFUEL] if model.point.combustion else 0.0,
        residual_fraction=y_ivc[2] / y_ivc[0], peak_pressure=p[ipk], peak_pressure_angle=grid[ipk],
        ivc=model.par[P_IVC], evo=model.par[P_EVO], ignition=model.point.ignition,
        cycles=cycles, converged=converged, ivc_change=change,
        heat_transfer=model.heat_transfer, gas=model.gas, k1=ht.k1, k0=ht.k0,
        energy_residual=energy_residual, mass_residual=mass_residual, combustion=model.point.combustion,
        temperature_ivc=y_ivc[1], pressure_ivc=model.par[P_PRESSURE_IVC],
    )
    return trace, summary


def _grid(resolution: float) -> np.ndarray:
    # a finite lower end: 1e-9 deg would ask for a 5 TiB grid
    if not (math.radians(1e-3) <= resolution <= math.radians(5.0)):
        raise ValueError(f"resolution = {math.degrees(resolution):g} deg; accepted 0.001 to 5 deg")
    n = int(round(CYCLE / resolution))
    if abs(n * resolution - CYCLE) > 1e-9:
        raise ValueError(f"resolution = {math.degrees(resolution):g} deg must divide 720 deg")
    return CYCLE_START + resolution * np.arange(n + 1)


def default_point(spec: EngineSpec, speed_rpm: float, *, intake_pressure: float | None = None,
                  ignition: float | None = None, combustion: bool = True) -> OperatingPoint:
    """An operating point with the engine file's boundary conditions.

    Parameters
    ----------
    spec : EngineSpec
    speed_rpm : float [rpm]
    intake_pressure : float [Pa], optional, default the engine file's
    ignition : float [rad], optional, default the engine file's
    combustion : bool
    """
    b = spec.boundary
    return OperatingPoint(
        speed_rpm=float(speed_rpm),
        intake_pressure=b.intake_pressure if intake_pressure is None else float(intake_pressure),
        intake_temperature=b.intake_temperature, exhaust_pressure=b.exhaust_pressure,
        exhaust_temperature=b.exhaust_temperature,
        ignition=spec.combustion.ignition if ignition is None else float(ignition),
        air_fuel_equivalence=spec.combustion.air_fuel_equivalence, combustion=combustion,
    )


def simulate_cycle(spec: EngineSpec, point: OperatingPoint, *, heat_transfer: str = "woschni",
                   gas: str | None = None, resolution: float = math.radians(0.1), tol: float = 1e-3,
                   max_cycles: int = 40, initial_state: np.ndarray | None = None) -> tuple[Trace, Summary]:
    """Run cycles of one operating point to the cyclic steady state and return the last.

    Parameters
    ----------
    spec : EngineSpec
    point : OperatingPoint
    heat_transfer : {"woschni", "reduced"}
        Wall-loss law: Woschni over the whole cycle (paper eqs. 3-4), or the reduced law
        (eq. 8, the engine file's k1, k0) over the closed phase with Woschni during gas
        exchange.
    gas : {"constant", "variable"}, optional
        Default: the engine file's ``gas.model``.
    resolution : float [rad]
        Output grid step; must divide 720 deg. Default 0.1 deg.
    tol : float [-]
        Cyclic steady state: relative change of the IVC state (m, T, residual fraction)
        between two cycles below ``tol`` (default 1e-3, i.e. 0.1 %).
    max_cycles : int
    initial_state : array, optional
        State at -360 deg to start from (e.g. a neighbouring point's).

    Returns
    -------
    (Trace, Summary)
        ``Summary.cycles`` says how many cycles it took; ``converged`` is False (and a
        warning is issued) if ``max_cycles`` was reached first.
    """
    grid = _grid(resolution)
    model = _build_model(spec, point, heat_transfer, gas or spec.gas.model)
    y, n, ok, change = _converge(model, initial_state, tol, max_cycles)
    if not ok:
        warnings.warn(f"no cyclic steady state after {n} cycles (IVC change {change:.2e})", RuntimeWarning, stacklevel=2)
    return _trace_and_summary(model, y, grid, n, ok, change)


def _imep_of(spec, point, heat_transfer, gas, tol, cache):
    model = _build_model(spec, point, heat_transfer, gas)
    y, n, ok, change = _converge(model, cache.get("y"), tol, 40)
    cache["y"] = y
    cache["cycles"] = cache.get("cycles", 0) + n
    grid = np.array([CYCLE_START, CYCLE_START + CYCLE])
    y_end, _, ys = _run_cycle(model, y, grid)
    vd = geo.displacement_volume(spec.geometry.bore, spec.geometry.stroke)
    return ys[-1, 5] / vd


def solve_operating_point(spec: EngineSpec, speed_rpm: float, imep: float, *, ignition: float | None = None,
                          heat_transfer: str = "woschni", gas: str | None = None,
                          resolution: float = math.radians(0.1), tol: float = 1e-3,
                          pressure_range: tuple[float, float] = (0.15e5, 2.5e5)) -> tuple[Trace, Summary]:
    """Find the intake manifold pressure (throttle) that gives a net IMEP, and simulate it.

    Parameters
    ----------
    spec : EngineSpec
    speed_rpm : float [rpm]
    imep : float [Pa], target net indicated mean effective pressure
    ignition : float [rad], optional, default the engine file's
    heat_transfer, gas, resolution, tol : see :func:`simulate_cycle`
    pressure_range : (float, float) [Pa]
        Intake pressures searched (throttled to boosted).

    Returns
    -------
    (Trace, Summary)

    Raises
    ------
    EngineModelError
        If the target lies outside the IMEP reachable over ``pressure_range``; the message
        gives that range.
    """
    gas = gas or spec.gas.model
    cache: dict = {}

    def f(p_im):
        pt = default_point(spec, speed_rpm, intake_pressure=p_im, ignition=ignition)
        return _imep_of(spec, pt, heat_transfer, gas, tol * 0.1, cache) - imep

    lo, hi = pressure_range
    f_lo = f(lo)
    f_hi = f(hi)
    if f_lo > 0 or f_hi < 0:
        raise EngineModelError(
            f"IMEP target {imep * 1e-5:g} bar at {speed_rpm:g} rpm is outside the reachable range "
            f"{(f_lo + imep) * 1e-5:.3f} to {(f_hi + imep) * 1e-5:.3f} bar "
            f"(intake pressure {lo * 1e-5:g} to {hi * 1e-5:g} bar)"
        )
    p_im = brentq(f, lo, hi, xtol=1.0, rtol=1e-6)
    pt = default_point(spec, speed_rpm, intake_pressure=p_im, ignition=ignition)
    return simulate_cycle(spec, pt, heat_transfer=heat_transfer, gas=gas, resolution=resolution,
                          tol=tol, initial_state=cache.get("y"))


def motored_operating_point(spec: EngineSpec, speed_rpm: float, intake_pressure: float | None = None,
                            **kwargs) -> tuple[Trace, Summary]:
    """Simulate the engine motored (no combustion) at a given intake pressure.

    Parameters
    ----------
    spec : EngineSpec
    speed_rpm : float [rpm]
    intake_pressure : float [Pa], optional, default the engine file's
    **kwargs : passed to :func:`simulate_cycle`
    """
    pt = default_point(spec, speed_rpm, intake_pressure=intake_pressure, combustion=False)
    return simulate_cycle(spec, pt, **kwargs)


def simulate(spec: EngineSpec, speed_rpm: float, *, imep: float | None = None,
             intake_pressure: float | None = None, motored: bool = False, ignition: float | None = None,
             heat_transfer: str = "woschni", gas: str | None = None,
             resolution: float = math.radians(0.1)) -> tuple[Trace, Summary]:
    """Simulate an operating point given by an IMEP target, an intake pressure, or motored.

    Parameters
    ----------
    spec : EngineSpec
    speed_rpm : float [rpm]
    imep : float [Pa], optional, net IMEP target (throttle found by root finding)
    intake_pressure : float [Pa], optional, instead of ``imep``
    motored : bool, no combustion (needs ``intake_pressure`` or the file's default)
    ignition : float [rad], optional
    heat_transfer, gas, resolution : see :func:`simulate_cycle`
    """
    if motored:
        if imep is not None:
            raise ValueError("a motored run takes an intake pressure, not an IMEP target")
        return motored_operating_point(spec, speed_rpm, intake_pressure, heat_transfer=heat_transfer,
                                       gas=gas, resolution=resolution)
    if imep is not None:
        if intake_pressure is not None:
            raise ValueError("give either an IMEP target or an intake pressure, not both")
        return solve_operating_point(spec, speed_rpm, imep, ignition=ignition, heat_transfer=heat_transfer,
                                     gas=gas, resolution=resolution)
    pt = default_point(spec, speed_rpm, intake_pressure=intake_pressure, ignition=ignition)
    return simulate_cycle(spec, pt, heat_transfer=heat_transfer, gas=gas, resolution=resolution)


def closed_phase(spec: EngineSpec, speed_rpm: float, theta: np.ndarray, p_ivc: float, t_ivc: float, *,
                 residual_fraction: float = 0.0, combustion: bool = False, ignition: float | None = None,
                 heat_transfer: str = "woschni", gas: str | None = None,
                 air_fuel_equivalence: float | None = None) -> dict:
    """Integrate the closed-valve phase only, from a given state at ``theta[0]``.

    For studies and reference comparisons: no valve flows, the same wall-loss, gas and
    combustion models as the full cycle. Fuel mass follows from the fresh charge and the
    air-fuel ratio, as in the full cycle.

    Parameters
    ----------
    spec : EngineSpec
    speed_rpm : float [rpm]
    theta : array [rad], increasing, within [IVC, EVO]
    p_ivc : float [Pa], pressure at ``theta[0]``
    t_ivc : float [K], temperature at ``theta[0]``
    residual_fraction : float [-], burned-gas mass fraction of the charge
    combustion : bool
    ignition : float [rad], optional
    heat_transfer, gas : see :func:`simulate_cycle`
    air_fuel_equivalence : float [-], optional

    Returns
    -------
    dict of arrays: ``theta`` [rad], ``pressure`` [Pa], ``temperature`` [K], ``mass`` [kg],
    ``volume`` [m3], ``heat_release_rate`` [W], ``wall_heat_rate`` [W],
    ``burned_fraction`` [-], and scalar ``fuel_mass`` [kg].
    """
    theta = np.asarray(theta, dtype=float)
    ivc, evo = spec.valves.intake.closes, spec.valves.exhaust.opens
    if theta.ndim != 1 or theta.size < 2 or np.any(np.diff(theta) <= 0):
        raise ValueError("theta must be a 1-D strictly increasing array of at least two angles")
    if theta[0] < ivc - 1e-12 or theta[-1] > evo + 1e-12:
        raise ValueError(
            f"theta spans {math.degrees(theta[0]):g}..{math.degrees(theta[-1]):g} deg; the closed phase is "
            f"{math.degrees(ivc):g}..{math.degrees(evo):g} deg"
        )
    point = default_point(spec, speed_rpm, ignition=ignition, combustion=combustion)
    if air_fuel_equivalence is not None:
        point = OperatingPoint(**{**point.__dict__, "air_fuel_equivalence": air_fuel_equivalence})
    # the charge holds fuel vapour even when the closed phase is simulated unfired
    model = _build_model(spec, point, heat_transfer, gas or spec.gas.model, fuelled=True)
    g = spec.geometry
    v0 = geo.volume(theta[0], g.bore, g.stroke, g.rod, g.compression_ratio)
    x = residual_fraction
    r = mixture_gas_constant(model.gf[0], model.gb[0], x)
    m0 = p_ivc * v0 / (r * t_ivc)
    y0 = np.zeros(N_STATE)
    y0[0], y0[1], y0[2] = m0, t_ivc, x * m0
    # the Woschni reference and fuel are set at theta[0] (IVC or later)
    saved = model.par[P_IVC]
    model.par[P_IVC] = theta[0]
    _set_ivc_state(model, y0)
    model.par[P_IVC] = min(saved, theta[0] - 1e-9)
    # the closed-phase laws also hold at the last sample, even when it is EVO itself
    model.par[P_EVO] = max(model.par[P_EVO], theta[-1] + 1e-9)
    tcrit = np.array([a for a in (point.ignition,) if theta[0] < a < theta[-1]])
    ys = _integrate(model, y0, theta, tcrit if tcrit.size else None)
    aux = _auxiliary(theta, ys, model.par, model.gf, model.gb)
    return {
        "theta": theta, "pressure": aux[:, 0], "temperature": ys[:, 1], "mass": ys[:, 0],
        "volume": geo.volume(theta, g.bore, g.stroke, g.rod, g.compression_ratio),
        "heat_release_rate": aux[:, 1], "wall_heat_rate": aux[:, 2],
        "burned_fraction": np.clip(ys[:, 2] / ys[:, 0], 0, 1), "fuel_mass": model.par[P_MFUEL] if combustion else 0.0,
    }
