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
the tests against the LSODA engine model). It is compiled with numba.

Exact sensitivities (:meth:`ClosedModel.pressure_and_jacobian`) come from the forward
sensitivity equations of the discrete scheme: with :math:`f(T, \theta; \beta)` the
right-hand side above and :math:`S = \partial T/\partial\beta`,

.. math:: \frac{dS}{d\theta} = \frac{\partial f}{\partial T} S + \frac{\partial f}{\partial \beta},
          \qquad S(\theta_{IVC}) = \frac{\partial T_{IVC}}{\partial\beta},

integrated by the same RK4 stages as :math:`T` (so :math:`S` is the exact derivative of the
computed temperature, not of the continuous one), and
:math:`\partial p/\partial\beta = m r S/V + \partial(m r/V)/\partial\beta\, T`
(+1 for the offset). One pass gives the pressure and every column of the Jacobian.

Optionally (``integration_step``) the RK4 nodes are every few samples and the
temperature (and its sensitivities) between nodes is the cubic Hermite interpolant of the
node values and slopes (fourth-order dense output, the same order as RK4): every sample
still enters the fit, at a fraction of the cost. At 1 deg steps on 0.1 deg data the
pressure differs from the every-sample integration by well under 1 Pa (tests).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from ..physics import geometry as geo
from ..physics.combustion import wiebe_fraction, wiebe_rate
from .description import EngineSpec
from ..physics.heat_transfer import wall_heat_loss, woschni_bore_factor, woschni_gas_velocity, woschni_state_coefficient
from ..physics.thermo import cp_scalar, gas_pair, mixture_cp, mixture_gas_constant, u_scalar

__all__ = [
    "ModelParameters",
    "ClosedModel",
    "PARAMETER_NAMES",
    "JACOBIAN_NAMES",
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

# columns of the compiled Jacobian kernel: every parameter but the offset (whose column is 1)
JACOBIAN_NAMES = ("mass", "temperature_ivc", "heat_transfer_scale", "cv_scale", "heat_release", "ignition",
                  "duration", "wiebe_m")
(J_MASS, J_T0, J_HS, J_CV, J_Q, J_IGN, J_DUR, J_WM) = range(8)
N_J = 8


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
        fields = dict(self.__dict__)  # as dataclasses.replace, at a third of its cost (per iterate)
        fields.update((n, float(v)) for n, v in zip(names, values))
        return ModelParameters(**fields)


# flat parameter layout for the kernel; K_WOSCHNI_COEFFICIENT holds the file's Woschni
# coefficient times its scale and B^-0.2 (heat_transfer.woschni_state_coefficient's C_B)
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


@njit(cache=True, inline="always")
def _woschni_loss(p, t, vol, area, theta, k, p1, t1, v1):
    """Woschni wall loss [W]; the combustion term uses the model's own motored pressure.
    Returns (burning, C2, p_mot [Pa], w [m/s], h [W/(m2 K)], Q_w [W])."""
    burning = k[K_Q] != 0.0 and theta > k[K_IGN]
    c2 = k[K_C2] if burning else 0.0
    p_mot = p1 * (v1 / vol) ** k[K_MOTORED_EXPONENT] if burning else p
    w = woschni_gas_velocity(k[K_C1], k[K_PISTON_SPEED], c2, k[K_DISPLACEMENT], t1, p1, v1, p, p_mot)
    hc = woschni_state_coefficient(p, t, w, k[K_WOSCHNI_COEFFICIENT])
    return burning, c2, p_mot, w, hc, wall_heat_loss(hc, area, t, k[K_WALL_TEMPERATURE])


@njit(cache=True)
def _dtdtheta(t, mass, vol, dvol, area, theta, k, gf, gb, p1, t1, v1):
    omega = k[K_OMEGA]
    xr = k[K_RESIDUAL_FRACTION]
    x, xb_rate = _burned_fraction(theta, k)
    r = mixture_gas_constant(gf[0], gb[0], x)
    cv = mixture_cp(gf, gb, x, t) - r
    p = mass * r * t / vol
    burning, c2, p_mot, w, hc, qw = _woschni_loss(p, t, vol, area, theta, k, p1, t1, v1)
    dxdth = (1.0 - xr) * xb_rate
    du = u_scalar(gb, t) - u_scalar(gf, t) if dxdth != 0.0 else 0.0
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


@njit(cache=True, inline="always")
def _cp_slope(props, t):
    """d(cp)/dT [J/(kg K^2)] of a flat property array at t [K] (derivative of :func:`thermo.cp_scalar`)."""
    o = 2 if t <= props[1] else 8
    return props[o + 1] + t * (2.0 * props[o + 2] + t * (3.0 * props[o + 3] + 4.0 * t * props[o + 4]))


@njit(cache=True)
def _wiebe_partials(theta, k, out):
    """Burned fraction x and burn rate dx_b/dtheta with their derivatives by (ignition,
    duration, wiebe_m): out = [x, dx/dign, dx/ddur, dx/dm, xb', dxb'/dign, dxb'/ddur, dxb'/dm]."""
    xr = k[K_RESIDUAL_FRACTION]
    for j in range(8):
        out[j] = 0.0
    out[0] = xr
    ign = k[K_IGN]
    if k[K_Q] == 0.0 or not (theta > ign):
        return
    dur, a, wm = k[K_DUR], k[K_WIEBE_A], k[K_WIEBE_M]
    # combustion.wiebe_fraction and wiebe_rate from three transcendentals (equal to rounding, tests)
    s = (theta - ign) / dur
    ls = math.log(s)
    g = math.exp((wm + 1.0) * ls)  # s^(m+1)
    e = math.exp(-a * g)  # 1 - x_b
    xb = 1.0 - e
    xbr = a * (wm + 1.0) / dur * (g / s) * e
    c = 1.0 - xr
    out[0] = xr + c * xb
    out[1] = -c * xbr
    out[2] = -c * s * xbr
    out[3] = c * a * g * ls * e
    dr_ds = xbr * (wm / s - a * (wm + 1.0) * g / s)
    out[4] = xbr
    out[5] = -dr_ds / dur
    out[6] = -xbr / dur - s / dur * dr_ds
    out[7] = xbr * (1.0 / (wm + 1.0) + ls - a * g * ls)


@njit(cache=True)
def _dtdtheta_partials(t, mass, t0, vol, dvol, area, theta, k, gf, gb, p1, t1, v1, dn_dt0, hs, coef_base, wb, out):
    """dT/dtheta [K/rad] (the value of :func:`_dtdtheta`, to rounding) and its partial derivatives:
    out[0] = df/dT, out[1 + j] = df/d(JACOBIAN_NAMES[j]) at fixed T. ``wb`` is scratch (8)."""
    omega = k[K_OMEGA]
    xr = k[K_RESIDUAL_FRACTION]
    _wiebe_partials(theta, k, wb)
    x = wb[0]
    xb_rate = wb[4]
    rf, rb = gf[0], gb[0]
    r = mixture_gas_constant(rf, rb, x)
    dr_dx = rb - rf
    cv = mixture_cp(gf, gb, x, t) - r
    cpf, cpb = cp_scalar(gf, t), cp_scalar(gb, t)
    dcv_dt = (1.0 - x) * _cp_slope(gf, t) + x * _cp_slope(gb, t)
    dcv_dx = cpb - cpf - dr_dx
    p = mass * r * t / vol
    dp_dt = mass * r / vol
    dp_dm = r * t / vol
    dp_dx = mass * t * dr_dx / vol
    burning, c2, p_mot, w, hc, qw = _woschni_loss(p, t, vol, area, theta, k, p1, t1, v1)
    # Woschni velocity: w = C1 Sp + K max(p - p_mot, 0), K = C2 Vd T1/(p1 V1); p1 = m r0 T0/V0, T1 = T0
    dw_dp = 0.0
    dw_dm = 0.0
    dw_dt0 = 0.0
    if burning:
        kk = c2 * k[K_DISPLACEMENT] * t1 / (p1 * v1)
        delta = p - p_mot
        if delta > 0.0:
            dw_dp = kk
            dpmot_dm = p_mot / mass
            dpmot_dt0 = p_mot / t0 + p_mot * math.log(v1 / vol) * dn_dt0
            dk_dm = -kk / mass
            dk_dt0 = kk / t1 - kk / t0
            dw_dm = dk_dm * delta - kk * dpmot_dm
            dw_dt0 = dk_dt0 * delta - kk * dpmot_dt0
    # Woschni coefficient: h ~ scale p^0.8 w^0.8 T^-0.53 (heat_transfer.woschni_coefficient)
    a_dt = area * (t - k[K_WALL_TEMPERATURE])
    dlnh_dp = 0.8 / p
    dlnh_dw = 0.8 / w
    dqw_dt = hc * area + a_dt * hc * (dlnh_dp * dp_dt + dlnh_dw * dw_dp * dp_dt - 0.53 / t)
    dqw_dm = a_dt * hc * (dlnh_dp * dp_dm + dlnh_dw * (dw_dp * dp_dm + dw_dm))
    dqw_dt0 = a_dt * hc * dlnh_dw * dw_dt0
    dqw_dhs = a_dt * (hc / hs if hs != 0.0 else woschni_state_coefficient(p, t, w, coef_base))
    dqw_dx = a_dt * hc * (dlnh_dp + dlnh_dw * dw_dp) * dp_dx
    dxdth = (1.0 - xr) * xb_rate
    du = u_scalar(gb, t) - u_scalar(gf, t) if dxdth != 0.0 else 0.0
    ddu_dt = (cpb - rb) - (cpf - rf)
    cvs = k[K_CV_SCALE]
    q = k[K_Q]
    num = -p * dvol - qw / omega + q * xb_rate - mass * cvs * du * dxdth
    den = mass * cvs * cv
    f = num / den
    out[0] = (-dp_dt * dvol - dqw_dt / omega - mass * cvs * ddu_dt * dxdth - f * mass * cvs * dcv_dt) / den
    out[1 + J_MASS] = (-dp_dm * dvol - dqw_dm / omega - cvs * du * dxdth - f * cvs * cv) / den
    out[1 + J_T0] = (-dqw_dt0 / omega) / den
    out[1 + J_HS] = (-dqw_dhs / omega) / den
    out[1 + J_CV] = (-mass * du * dxdth - f * mass * cv) / den
    out[1 + J_Q] = xb_rate / den
    for j in range(3):  # ignition, duration, wiebe_m: through x and the burn rate
        dx = wb[1 + j]
        dxr = wb[5 + j]
        dnum = -dp_dx * dx * dvol - dqw_dx * dx / omega + q * dxr - mass * cvs * du * (1.0 - xr) * dxr
        out[1 + J_IGN + j] = (dnum - f * mass * cvs * dcv_dx * dx) / den
    return f


@njit(cache=True, inline="always")
def _sensitivity_stage(t, mass, t0, vol, dvol, area, theta, k, gf, gb, p1, t1, v1, dn_dt0, hs, coef_base, wb, g,
                       sa, s_stage, acc, weight, h_next):
    """One RK4 stage of T and of its sensitivities: f at (t, theta) with the stage's
    sensitivities ``s_stage``; ``acc += weight dS/dtheta``; ``s_stage = sa + h_next dS/dtheta``."""
    f = _dtdtheta_partials(t, mass, t0, vol, dvol, area, theta, k, gf, gb, p1, t1, v1, dn_dt0, hs, coef_base, wb, g)
    for j in range(N_J):
        ds = g[0] * s_stage[j] + g[1 + j]
        acc[j] += weight * ds
        s_stage[j] = sa[j] + h_next * ds
    return f


#: shape of the node values of :func:`evaluate`'s ``node_out`` per node: [value, slope] x
#: [the N_J temperature sensitivities dT/d(JACOBIAN_NAMES), the temperature T]
NODE_SHAPE = (2, N_J + 1)
#: the ``node_out`` of an :func:`evaluate` that writes its dense Jacobian (or none)
NO_NODES = np.empty((0, *NODE_SHAPE))


@njit(cache=True, inline="always")
def _hermite_basis(tau):
    """Cubic Hermite basis (h00, h10, h01, h11) at the fraction ``tau`` [-] of a step."""
    return ((1.0 + 2.0 * tau) * (1.0 - tau) ** 2, tau * (1.0 - tau) ** 2, tau * tau * (3.0 - 2.0 * tau),
            tau * tau * (tau - 1.0))


@njit(cache=True, inline="always")
def _store_node(node_out, q, sa, dsa, t, f):
    for j in range(N_J):
        node_out[q, 0, j] = sa[j]
        node_out[q, 1, j] = dsa[j]
    node_out[q, 0, N_J] = t
    node_out[q, 1, N_J] = f


@njit(cache=True)
def node_jacobian(theta, vol, nodes, node_values, t_out, mass, k, gf, gb, jac_out):
    """dp/d(JACOBIAN_NAMES) [Pa / unit] on every sample into ``jac_out`` (n, N_J) from the node
    values of a motored :func:`evaluate` with ``node_out`` (the same numbers as its dense
    Jacobian: the same Hermite interpolation and conversion, done once, where wanted)."""
    n = theta.size
    nn = nodes.size
    r = mixture_gas_constant(gf[0], gb[0], k[K_RESIDUAL_FRACTION])
    for q in range(nn - 1):
        ia, ib = nodes[q], nodes[q + 1]
        h = theta[ib] - theta[ia]
        for j in range(N_J):
            jac_out[ia, j] = node_values[q, 0, j]
        for i in range(ia + 1, ib):
            h00, h10, h01, h11 = _hermite_basis((theta[i] - theta[ia]) / h)
            for j in range(J_Q):
                jac_out[i, j] = (h00 * node_values[q, 0, j] + h10 * h * node_values[q, 1, j]
                                 + h01 * node_values[q + 1, 0, j] + h11 * h * node_values[q + 1, 1, j])
            for j in range(J_Q, N_J):
                jac_out[i, j] = 0.0
    for j in range(N_J):
        jac_out[n - 1, j] = node_values[nn - 1, 0, j]
    for i in range(n):
        c = mass / vol[i]
        for j in range(J_Q):
            jac_out[i, j] *= c * r
        jac_out[i, J_MASS] += r * t_out[i] / vol[i]


@njit(cache=True)
def _dense_kernel(theta, vol, nodes, nvol, ndvol, narea, mvol, mdvol, marea, mass, t0, offset, k, gf, gb,
                  hs, coef_base, want_jacobian, p_out, t_out, jac_out, node_out):
    """RK4 on the nodes ``nodes`` (indices into ``theta``) with cubic Hermite dense output on
    every sample; with ``want_jacobian`` also the forward sensitivities (jac_out (n, N_J)), or,
    if ``node_out`` has a row per node (motored models only), instead the node values and slopes
    of the temperature sensitivities and of the temperature (:data:`NODE_SHAPE`; the per-sample
    Jacobian is then :func:`node_jacobian`'s, not written here)."""
    n = theta.size
    nn = nodes.size
    store = want_jacobian and node_out.shape[0] == nn
    dense = want_jacobian and not store
    # without heat release the combustion columns (Q, Wiebe start, duration, form) are zero
    # everywhere: the per-sample work on them is skipped
    nj = N_J if k[K_Q] != 0.0 else J_Q
    p1, t1, v1 = set_reference(k, mass, t0, vol[0], gf, gb)
    xr = k[K_RESIDUAL_FRACTION]
    r0 = mixture_gas_constant(gf[0], gb[0], xr)
    cp0 = mixture_cp(gf, gb, xr, t0)
    dcp0 = (1.0 - xr) * _cp_slope(gf, t0) + xr * _cp_slope(gb, t0)
    dn_dt0 = -r0 * dcp0 / (cp0 - r0) ** 2
    g = np.zeros(1 + N_J)
    wb = np.zeros(8)
    sa = np.zeros(N_J)  # sensitivities at the node
    s_stage = np.zeros(N_J)
    dsa = np.zeros(N_J)  # their slopes at the node
    acc = np.zeros(N_J)
    sb = np.zeros(N_J)
    dsb = np.zeros(N_J)
    sa[J_T0] = 1.0
    t = t0
    ia = nodes[0]
    if want_jacobian:
        fa = _dtdtheta_partials(t, mass, t0, nvol[0], ndvol[0], narea[0], theta[ia], k, gf, gb, p1, t1, v1,
                                dn_dt0, hs, coef_base, wb, g)
        for j in range(N_J):
            dsa[j] = g[0] * sa[j] + g[1 + j]
    else:
        fa, _ = _dtdtheta(t, mass, nvol[0], ndvol[0], narea[0], theta[ia], k, gf, gb, p1, t1, v1)
    failed = False
    for q in range(nn - 1):
        ia, ib = nodes[q], nodes[q + 1]
        h = theta[ib] - theta[ia]
        th_h = theta[ia] + 0.5 * h
        t_out[ia] = t
        # RK4 stages, with the same stages for the sensitivities
        d1 = fa
        if want_jacobian:
            for j in range(N_J):
                acc[j] = dsa[j]
                s_stage[j] = sa[j] + 0.5 * h * dsa[j]
            d2 = _sensitivity_stage(t + 0.5 * h * d1, mass, t0, mvol[q], mdvol[q], marea[q], th_h, k, gf, gb, p1, t1,
                                    v1, dn_dt0, hs, coef_base, wb, g, sa, s_stage, acc, 2.0, 0.5 * h)
            d3 = _sensitivity_stage(t + 0.5 * h * d2, mass, t0, mvol[q], mdvol[q], marea[q], th_h, k, gf, gb, p1, t1,
                                    v1, dn_dt0, hs, coef_base, wb, g, sa, s_stage, acc, 2.0, h)
            d4 = _sensitivity_stage(t + h * d3, mass, t0, nvol[q + 1], ndvol[q + 1], narea[q + 1], theta[ib], k, gf,
                                    gb, p1, t1, v1, dn_dt0, hs, coef_base, wb, g, sa, s_stage, acc, 1.0, 0.0)
            for j in range(N_J):
                sb[j] = sa[j] + h / 6.0 * acc[j]
        else:
            d2, _ = _dtdtheta(t + 0.5 * h * d1, mass, mvol[q], mdvol[q], marea[q], th_h, k, gf, gb, p1, t1, v1)
            d3, _ = _dtdtheta(t + 0.5 * h * d2, mass, mvol[q], mdvol[q], marea[q], th_h, k, gf, gb, p1, t1, v1)
            d4, _ = _dtdtheta(t + h * d3, mass, nvol[q + 1], ndvol[q + 1], narea[q + 1], theta[ib], k, gf, gb,
                              p1, t1, v1)
        tb = t + h / 6.0 * (d1 + 2.0 * d2 + 2.0 * d3 + d4)
        if not (tb > 0.0) or not math.isfinite(tb):
            failed = True
            if dense:
                for j in range(N_J):
                    jac_out[ia, j] = sa[j]
            break
        # slope at the new node: the next step's first stage
        if want_jacobian:
            fb = _dtdtheta_partials(tb, mass, t0, nvol[q + 1], ndvol[q + 1], narea[q + 1], theta[ib], k, gf, gb,
                                    p1, t1, v1, dn_dt0, hs, coef_base, wb, g)
            for j in range(N_J):
                dsb[j] = g[0] * sb[j] + g[1 + j]
        else:
            fb, _ = _dtdtheta(tb, mass, nvol[q + 1], ndvol[q + 1], narea[q + 1], theta[ib], k, gf, gb, p1, t1, v1)
        # cubic Hermite between the nodes (fourth-order dense output)
        for i in range(ia + 1, ib):
            h00, h10, h01, h11 = _hermite_basis((theta[i] - theta[ia]) / h)
            t_out[i] = h00 * t + h10 * h * fa + h01 * tb + h11 * h * fb
            if dense:
                for j in range(nj):
                    jac_out[i, j] = h00 * sa[j] + h10 * h * dsa[j] + h01 * sb[j] + h11 * h * dsb[j]
                for j in range(nj, N_J):
                    jac_out[i, j] = 0.0
        if store:
            _store_node(node_out, q, sa, dsa, t, fa)
        if want_jacobian:
            for j in range(N_J):
                if dense:
                    jac_out[ia, j] = sa[j]
                sa[j] = sb[j]
                dsa[j] = dsb[j]
        t = tb
        fa = fb
    if failed:
        for j in range(ia + 1, n):
            t_out[j] = math.nan
    else:
        t_out[n - 1] = t
        if store:
            _store_node(node_out, nn - 1, sa, dsa, t, fa)
        elif want_jacobian:
            for j in range(N_J):
                jac_out[n - 1, j] = sa[j]
    # pressure p = m r(x) T / V at every sample (+ offset) and its derivatives
    for i in range(n):
        ti = t_out[i]
        if not math.isfinite(ti):
            p_out[i] = math.nan
            if dense:
                for j in range(N_J):
                    jac_out[i, j] = math.nan
            continue
        if dense:
            _wiebe_partials(theta[i], k, wb)
            r = mixture_gas_constant(gf[0], gb[0], wb[0])
        else:  # the burned fraction alone (no burn rate): x = x_r + (1 - x_r) x_b
            x = k[K_RESIDUAL_FRACTION]
            if k[K_Q] != 0.0:
                x += (1.0 - x) * wiebe_fraction(theta[i], k[K_IGN], k[K_DUR], k[K_WIEBE_A], k[K_WIEBE_M])
            r = mixture_gas_constant(gf[0], gb[0], x)
        c = mass / vol[i]
        p_out[i] = mass * r * ti / vol[i] + offset
        if dense:
            # jac_out holds dT/dbeta here; turn it into dp/dbeta
            for j in range(nj):
                jac_out[i, j] *= c * r
            jac_out[i, J_MASS] += r * ti / vol[i]
            if nj == N_J:
                dr_dx = gb[0] - gf[0]
                for j in range(3):
                    jac_out[i, J_IGN + j] += c * ti * dr_dx * wb[1 + j]


@njit(cache=True)
def apply_parameters(k, coefficient, heat_transfer_scale, cv_scale, heat_release, ignition, duration, wiebe_m):
    """Write the model constants of the parameters into the flat constants ``k`` (in place);
    ``coefficient`` is the engine file's Woschni coefficient times B^-0.2, unscaled
    (:func:`~enclosed_mass.physics.heat_transfer.woschni_state_coefficient`'s :math:`C_B`)."""
    k[K_WOSCHNI_COEFFICIENT] = coefficient * heat_transfer_scale
    k[K_CV_SCALE] = cv_scale
    k[K_Q] = heat_release
    k[K_IGN] = ignition
    k[K_DUR] = duration
    k[K_WIEBE_M] = wiebe_m


@njit(cache=True)
def evaluate(x, theta, vol, nodes, nvol, ndvol, narea, mvol, mdvol, marea, k, gf, gb, coefficient, want_jacobian,
             p_out, t_out, jac_out, node_out):
    """Pressure [Pa] (and with ``want_jacobian`` dp/d(JACOBIAN_NAMES) into ``jac_out``) for the
    full parameter vector ``x`` in :data:`PARAMETER_NAMES` order, for compiled solvers
    (arguments from :meth:`ClosedModel.solver_arguments`; ``k`` is overwritten). A
    ``node_out`` of shape (nodes, *NODE_SHAPE) takes the node values instead of ``jac_out``
    (motored models, ``x`` without heat release; :func:`node_jacobian`); else pass an empty
    (0, *NODE_SHAPE) array."""
    apply_parameters(k, coefficient, x[3], x[4], x[5], x[6], x[7], x[8])
    _dense_kernel(theta, vol, nodes, nvol, ndvol, narea, mvol, mdvol, marea, x[0], x[1], x[2], k, gf, gb,
                  x[3], coefficient, want_jacobian, p_out, t_out, jac_out, node_out)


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
    r_ivc : float [J/(kg K)], gas constant of the charge at the window start
    integration_step : float [rad], RK4 step between the nodes (the last one may be shorter)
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
    _nodes: tuple = ()
    integration_step: float = math.nan
    # constants a solver derives from the grid once per model (mle_solver's moment set-up)
    _derived: dict = field(default_factory=dict, compare=False, repr=False)

    def _run(self, params: ModelParameters, want_jacobian: bool):
        n = self.theta.size
        p = np.empty(n)
        t = np.empty(n)
        jac = np.empty((n, N_J) if want_jacobian else (1, N_J))
        evaluate(params.vector(PARAMETER_NAMES), *self.solver_arguments(), want_jacobian, p, t, jac, NO_NODES)
        return p, t, jac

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
        p, t, _ = self._run(params, False)
        return (p, t) if with_temperature else p

    def pressure_and_jacobian(self, params: ModelParameters, names=PARAMETER_NAMES):
        """Model pressure and its exact derivatives by the named parameters, in one pass.

        The forward sensitivity equations (module docstring) run in the same compiled RK4
        loop as the temperature; the Jacobian is that of the computed pressure (the discrete
        scheme), so it equals the limit of finite differences of :meth:`pressure`.

        Parameters
        ----------
        params : ModelParameters
        names : sequence of str, of :data:`PARAMETER_NAMES`

        Returns
        -------
        (array (n,) [Pa], array (n, len(names)) [Pa / parameter unit])
            NaN after a non-physical temperature.
        """
        p, _, jac = self._run(params, True)
        out = np.empty((p.size, len(names)))
        for c, name in enumerate(names):
            if name == "offset":
                out[:, c] = np.where(np.isfinite(p), 1.0, math.nan)
            elif name in JACOBIAN_NAMES:
                out[:, c] = jac[:, JACOBIAN_NAMES.index(name)]
            else:
                raise ValueError(f"unknown parameter {name!r}; accepted {PARAMETER_NAMES}")
        return p, out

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
        apply_parameters(k, float(self._k[K_WOSCHNI_COEFFICIENT]), float(params.heat_transfer_scale),
                         float(params.cv_scale), float(params.heat_release), float(params.ignition),
                         float(params.duration), float(params.wiebe_m))
        return (self.theta, *self._geom, k, self._gf, self._gb)

    def solver_arguments(self) -> tuple:
        """Arguments of the compiled :func:`evaluate` after ``x``, up to ``want_jacobian``:
        ``(theta, vol, nodes, node geometry (3), mid-step geometry (3), k, gf, gb, coefficient)``
        (``k`` a fresh copy, the solver's scratch)."""
        return (self.theta, self._geom[0], *self._nodes, self._k.copy(), self._gf, self._gb,
                float(self._k[K_WOSCHNI_COEFFICIENT]))

    def mass_from_state(self, pressure_ivc: float, temperature_ivc: float) -> float:
        """Ideal-gas mass [kg] of the charge at the first sample (pressure [Pa], T [K])."""
        return pressure_ivc * self.volume_ivc / (self.r_ivc * temperature_ivc)

    def sensitivities(self, params: ModelParameters, names, rel_step: float | None = None) -> np.ndarray:
        """Pressure sensitivities dp/d(param), (samples x names) [Pa/unit].

        Exact (forward sensitivity equations, :meth:`pressure_and_jacobian`) by default;
        with ``rel_step`` [-] central differences of relative step ``rel_step`` instead
        (the reference the exact ones are tested against).
        """
        if rel_step is None:
            return self.pressure_and_jacobian(params, names)[1]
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
                 wiebe_a: float | None = None, integration_step: float | None = None) -> ClosedModel:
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
    integration_step : float [rad], optional, largest RK4 step: the nodes are every
        ``max(1, floor(integration_step / dtheta))`` samples (and the last one), the samples
        between them come from the fourth-order dense output. Default: every sample.

    Returns
    -------
    ClosedModel

    Raises
    ------
    ValueError
        If ``theta`` is not uniform and increasing or leaves the closed phase.
    """
    theta = np.array(theta, dtype=float)  # the model's own: contiguous and writeable (_ufunc.kernel_array)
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
    k[K_C1], k[K_C2] = w.c1_closed, w.c2_combustion
    k[K_WOSCHNI_COEFFICIENT] = w.coefficient * w.scale * float(woschni_bore_factor(g.bore))
    k[K_WALL_TEMPERATURE] = spec.heat_transfer.wall_temperature
    k[K_RESIDUAL_FRACTION] = residual_fraction
    k[K_WIEBE_A] = spec.combustion.wiebe_a if wiebe_a is None else wiebe_a
    fa, fb = gf.as_array(), gb.as_array()
    r0 = float(mixture_gas_constant(fa[0], fb[0], residual_fraction))
    dth = float(d.mean())
    if integration_step is None:
        stride = 1
    elif not (math.isfinite(integration_step) and integration_step > 0):
        raise ValueError(f"integration_step = {integration_step!r} rad must be finite and > 0")
    else:
        stride = max(1, int(math.floor(integration_step / dth * (1 + 1e-9))))
    if stride == 1:
        nodes = (np.arange(theta.size), *geom)
    else:
        idx = np.unique(np.r_[np.arange(0, theta.size, stride), theta.size - 1])
        mid = 0.5 * (theta[idx[:-1]] + theta[idx[1:]])
        nodes = (idx, *(a[idx] for a in geom[:3]), *kin(mid))
    return ClosedModel(theta=theta, speed_rpm=float(speed_rpm), gas=gas, residual_fraction=residual_fraction,
                       _geom=geom, _k=k, _gf=fa, _gb=fb, r_ivc=r0, _nodes=nodes, integration_step=stride * dth)
