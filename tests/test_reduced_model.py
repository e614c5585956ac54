"""Reduced closed-valve model: derivation of the triangular form, conservation, limits."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from enclosed_mass.physics import geometry as geo
from enclosed_mass.models.description import Geometry
from enclosed_mass.estimators.hgo import kernel as hgo_kernel
from enclosed_mass.models.reduced_model import inverse_transform, reduced_coefficients, reduced_vector_field, simulate_reduced, transform, triangular_coefficients, triangular_field, triangular_rates

GEOM = Geometry(bore=0.069, stroke=0.0768, rod=0.128, compression_ratio=9.8, cylinders=4)
R, CV = 287.0, 820.0
GAMMA = 1 + R / CV
K1, K0, TW = 5e-6, 5e-6, 400.0
N = 2000.0
IVC, IGN, EVO = np.radians(-135.0), np.radians(-15.0), np.radians(135.0)


def wiebe_rate(theta, q_total=1000.0, start=IGN, duration=np.radians(50.0), a=5.0, m=2.0,
               speed_rpm=N):
    """Wiebe heat-release rate [W] (independent of the package's combustion module)."""
    x = np.clip((theta - start) / duration, 0.0, None)
    omega = 2 * np.pi * speed_rpm / 60
    return q_total * a * (m + 1) * x**m * np.exp(-a * x ** (m + 1)) * omega / duration


# ----------------------------------------------------------------------------- symbolic
def test_triangular_form_derived_symbolically():
    """dPhi/dx * f(x) + dPhi/dt at x = Phi^-1(z) equals triangular_field (time-varying a_i)."""
    t = sp.symbols("t")
    x1, x2, z1, z2 = sp.symbols("x1 x2 z1 z2", positive=True)
    k1, k0, Tw = sp.symbols("k1 k0 T_w", positive=True)
    a1, a2, a3, a4, Q = (sp.Function(n)(t) for n in ("a1", "a2", "a3", "a4", "Q"))

    f1, f2 = reduced_vector_field(x1, x2, a1, a2, a3, a4, k1, k0, Tw, Q)
    phi = sp.Matrix(transform(x1, x2, a4, k1))
    x = sp.Matrix([x1, x2])
    zdot = phi.jacobian(x) * sp.Matrix([f1, f2]) + sp.diff(phi, t)

    xi1, xi2 = inverse_transform(z1, z2, a4, k1)
    zdot = zdot.subs({x1: xi1, x2: xi2}, simultaneous=True)

    # the compiled functions the observer kernel runs, called through their Python source
    alpha, beta = triangular_coefficients.py_func(a1, a3, a4, sp.diff(a4, t) / a4, k0, Tw)
    g1, g2 = triangular_rates.py_func(z1, z2, alpha, beta, a2 * Q)
    assert hgo_kernel.triangular_rates is triangular_rates  # the one the observer integrates
    coeffs = {"a1": a1, "a2": a2, "a3": a3, "a4": a4, "da4": sp.diff(a4, t)}
    assert [sp.simplify(u - v) for u, v in zip(triangular_field(z1, z2, coeffs, k0, Tw, Q), (g1, g2))] == [0, 0]
    assert sp.simplify(zdot[0] - g1) == 0
    assert sp.simplify(zdot[1] - g2) == 0
    # the paper's printed a3 - a1 (eq. 24) is NOT what the derivation gives
    wrong = g2 - 2 * a1 * z2  # (a3 - a1) in place of (a1 + a3)
    assert sp.simplify(zdot[1] - wrong) != 0
    # triangular structure: phi_1 does not depend on z2 beyond the A0 z term
    assert sp.diff(g1 - z2, z2) == 0


def test_inverse_transform_roundtrip_symbolic():
    x1, x2, a4, k1 = sp.symbols("x1 x2 a4 k1", nonzero=True)
    z1, z2 = transform(x1, x2, a4, k1)
    y1, y2 = inverse_transform(z1, z2, a4, k1)
    assert sp.simplify(y1 - x1) == 0 and sp.simplify(y2 - x2) == 0


def test_mass_conserved_symbolically():
    """With a1..a3 from eq. (9), d/dt ln(x1 V / x2) = 0 for any V(t), Aw(t), Q(t)."""
    t = sp.symbols("t")
    x1, x2 = sp.symbols("x1 x2", positive=True)
    r, cv, k1, k0, Tw, w = sp.symbols("r c_v k1 k0 T_w omega", positive=True)
    V, Aw, Q = sp.Function("V")(t), sp.Function("A_w")(t), sp.Function("Q")(t)
    dV = sp.diff(V, t)
    a1 = -(r / cv + 1) * dV / V
    a2 = -r / (cv * V)
    a3 = -r * dV / (cv * V)
    a4 = -r * Aw * w / (cv * V)
    assert sp.simplify(a1 - a3 + dV / V) == 0
    f1, f2 = reduced_vector_field(x1, x2, a1, a2, a3, a4, k1, k0, Tw, Q)
    dlogm = f1 / x1 - f2 / x2 + dV / V
    assert sp.simplify(dlogm) == 0


# ----------------------------------------------------------------------------- numeric
def test_coefficients_against_finite_differences():
    th = np.radians(np.linspace(-170.0, 170.0, 3401))
    c = reduced_coefficients(th, GEOM, N, R, CV)
    omega = 2 * np.pi * N / 60
    V = geo.volume(th, GEOM.bore, GEOM.stroke, GEOM.rod, GEOM.compression_ratio)
    dVdt = np.gradient(V, th) * omega
    inner = slice(2, -2)
    # a1 - a3 = -V'/V (time units), checked against an independent finite difference
    np.testing.assert_allclose((c.a1 - c.a3)[inner], (-dVdt / V)[inner], rtol=1e-4, atol=1e-3)
    np.testing.assert_allclose(c.a1 - c.a3, c.a1 / GAMMA, rtol=1e-12)  # a1 = -gamma V'/V
    da4_fd = np.gradient(c.a4, th) * omega
    np.testing.assert_allclose(c.da4[inner], da4_fd[inner], rtol=1e-4, atol=1e-4 * np.abs(c.da4).max())
    assert np.all(c.a2 < 0) and np.all(c.a4 < 0)
    # compression (theta < 0): volume falls, a1 > 0 (pressure rises)
    assert np.all(c.a1[(th < -0.1) & (th > -np.pi + 0.1)] > 0)


@pytest.mark.slow
def test_triangular_field_matches_transformed_trajectory():
    """z = Phi(x) along a simulated trajectory: dz/dt (finite diff.) = triangular field."""
    th = np.radians(np.arange(-135.0, 100.0 + 1e-9, 0.05))
    Q = wiebe_rate(th)
    sol = simulate_reduced(th, 1.0e5, 340.0, GEOM, N, R, CV, K1, K0, TW, Q=Q)
    c = reduced_coefficients(th, GEOM, N, R, CV)
    z1, z2 = transform(sol.pressure, sol.temperature, c.a4, K1)
    dz1, dz2 = triangular_field(z1, z2, c, K0, TW, Q)
    omega = c.omega
    fd1 = np.gradient(z1, th) * omega
    fd2 = np.gradient(z2, th) * omega
    inner = slice(5, -5)
    np.testing.assert_allclose(fd1[inner], dz1[inner], rtol=0, atol=2e-3 * np.abs(dz1).max())
    np.testing.assert_allclose(fd2[inner], dz2[inner], rtol=0, atol=2e-3 * np.abs(dz2).max())


@pytest.mark.slow
def test_reduced_model_conserves_mass_with_heat_loss_and_release():
    th = np.radians(np.arange(-135.0, 135.0 + 1e-9, 0.1))
    sol = simulate_reduced(th, 0.9e5, 330.0, GEOM, N, R, CV, K1, K0, TW, Q=wiebe_rate(th))
    p, T, m = sol
    assert np.ptp(m) / m[0] < 1e-8
    assert p.max() > 30e5  # the heat release did happen
    np.testing.assert_allclose(m[0], 0.9e5 * geo.volume(th[0], 0.069, 0.0768, 0.128, 9.8) / (R * 330.0))


def test_isentropic_limit():
    """k1 = k0 = 0, Q = 0: p V^gamma and T V^(gamma-1) constant."""
    th = np.radians(np.arange(-135.0, 135.0 + 1e-9, 0.5))
    p, T, m = simulate_reduced(th, 1.0e5, 320.0, GEOM, 3000.0, R, CV, 0.0, 0.0, TW)
    V = geo.volume(th, GEOM.bore, GEOM.stroke, GEOM.rod, GEOM.compression_ratio)
    pvg = p * V**GAMMA
    tvg = T * V ** (GAMMA - 1)
    assert np.ptp(pvg) / pvg[0] < 1e-8
    assert np.ptp(tvg) / tvg[0] < 1e-8
    vc = geo.clearance_volume(GEOM.bore, GEOM.stroke, GEOM.compression_ratio)
    i_tdc = np.argmin(np.abs(th))
    assert th[i_tdc] == 0.0 and V[i_tdc] == pytest.approx(vc)
    assert p[i_tdc] / p[0] == pytest.approx((V[0] / vc) ** GAMMA, rel=1e-8)


@pytest.mark.slow
def test_first_law_with_heat_release():
    """m cv (T_end - T_0) = -int p dV + int Q dt  (no wall loss)."""
    th = np.radians(np.arange(-135.0, 135.0 + 1e-9, 0.05))
    Q = wiebe_rate(th)
    p, T, m = simulate_reduced(th, 1.0e5, 330.0, GEOM, N, R, CV, 0.0, 0.0, TW, Q=Q)
    V = geo.volume(th, GEOM.bore, GEOM.stroke, GEOM.rod, GEOM.compression_ratio)
    omega = 2 * np.pi * N / 60
    work = np.trapezoid(p, V)
    heat = np.trapezoid(Q, th) / omega
    assert heat == pytest.approx(1000.0, rel=1e-3)
    assert m[0] * CV * (T[-1] - T[0]) == pytest.approx(heat - work, rel=1e-5)


def test_wall_loss_lowers_pressure():
    th = np.radians(np.arange(-135.0, 0.0 + 1e-9, 0.5))
    p_ad = simulate_reduced(th, 1e5, 330.0, GEOM, N, R, CV, 0.0, 0.0, TW).pressure
    p_ht = simulate_reduced(th, 1e5, 330.0, GEOM, N, R, CV, K1, K0, TW).pressure
    # gas hotter than the wall near TDC: heat leaves, pressure below adiabatic
    assert p_ht[-1] < p_ad[-1] * 0.995


def test_simulate_reduced_rejects_bad_input():
    th = np.radians(np.arange(-135.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="increasing"):
        simulate_reduced(th[::-1], 1e5, 330.0, GEOM, N, R, CV, K1, K0, TW)
    bad = th.copy()
    bad[5] = np.nan
    with pytest.raises(ValueError, match="increasing|finite"):
        simulate_reduced(bad, 1e5, 330.0, GEOM, N, R, CV, K1, K0, TW)
    with pytest.raises(ValueError, match="p_ivc"):
        simulate_reduced(th, -1e5, 330.0, GEOM, N, R, CV, K1, K0, TW)
    with pytest.raises(ValueError, match="shape"):
        simulate_reduced(th, 1e5, 330.0, GEOM, N, R, CV, K1, K0, TW, Q=np.zeros(3))
    q = np.zeros_like(th)
    q[3] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        simulate_reduced(th, 1e5, 330.0, GEOM, N, R, CV, K1, K0, TW, Q=q)
    with pytest.raises(ValueError, match="speed_rpm"):
        reduced_coefficients(th, GEOM, 0.0, R, CV)
