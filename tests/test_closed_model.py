import math

import numpy as np
import pytest

from enclosed_mass.models import virtual_engine as E
from enclosed_mass.models.closed_model import ModelParameters, closed_model


@pytest.fixture(scope="module")
def grid(paper_engine):
    ivc, evo = paper_engine.valves.intake.closes, paper_engine.valves.exhaust.opens
    return np.arange(ivc, evo + 1e-9, math.radians(0.2))


@pytest.mark.parametrize("gas", ["constant", "variable"])
def test_matches_the_lsoda_engine_model(paper_engine, grid, gas):
    ign = math.radians(-5)
    ref = E.closed_phase(paper_engine, 2000, grid, 0.9e5, 340.0, residual_fraction=0.05, combustion=True,
                         ignition=ign, gas=gas)
    cm = closed_model(paper_engine, 2000, grid, gas=gas, residual_fraction=0.05)
    par = ModelParameters(mass=ref["mass"][0], temperature_ivc=340.0,
                          heat_release=paper_engine.combustion.lhv * ref["fuel_mass"], ignition=ign,
                          duration=paper_engine.combustion.duration, wiebe_m=paper_engine.combustion.wiebe_m)
    p, t = cm.pressure(par, with_temperature=True)
    np.testing.assert_allclose(p, ref["pressure"], rtol=2e-6)
    np.testing.assert_allclose(t, ref["temperature"], rtol=2e-6)


def test_rk4_converges_at_fourth_order(paper_engine):
    ivc = paper_engine.valves.intake.closes
    errs = []
    fine = np.linspace(ivc, 0.0, 4 * 2 * 1620 + 1)
    cm_f = closed_model(paper_engine, 3000, fine, gas="variable")
    par = ModelParameters(mass=2e-4, temperature_ivc=340.0)
    p_ref = cm_f.pressure(par)[-1]
    for n in (400, 800, 1600):
        cm = closed_model(paper_engine, 3000, np.linspace(ivc, 0.0, n + 1), gas="variable")
        errs.append(abs(cm.pressure(par)[-1] - p_ref))
    order = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(order > 3.5)


def test_offset_and_mass_scaling(paper_engine, grid):
    cm = closed_model(paper_engine, 2000, grid, gas="constant")
    base = ModelParameters(mass=2e-4, temperature_ivc=340.0)
    p0 = cm.pressure(base)
    p1 = cm.pressure(base.with_vector(["offset"], [5000.0]))
    np.testing.assert_allclose(p1 - p0, 5000.0, rtol=1e-9)
    # adiabatic and unfired, p scales with m at fixed T (ideal gas, same isentrope)
    adia = base.with_vector(["heat_transfer_scale"], [0.0])
    pa = cm.pressure(adia)
    pb = cm.pressure(adia.with_vector(["mass"], [3e-4]))
    np.testing.assert_allclose(pb / pa, 1.5, rtol=1e-9)
    assert cm.mass_from_state(pa[0], 340.0) == pytest.approx(2e-4, rel=1e-9)


def test_rejects_bad_grid(paper_engine):
    with pytest.raises(ValueError, match="uniform"):
        closed_model(paper_engine, 2000, np.array([-2.0, -1.9, -1.7, -1.6]))
    with pytest.raises(ValueError, match="closed phase"):
        closed_model(paper_engine, 2000, np.linspace(-3.5, 0, 50))


def test_sensitivities_against_analytic_references(paper_engine, grid):
    # adiabatic, unfired, constant gas: T/T_ivc depends on V only, so p = m r T / V is
    # linear in m and in T_ivc: dp/dm = p/m, dp/dT_ivc = p/T_ivc, dp/d(offset) = 1 exactly
    cm = closed_model(paper_engine, 2000, grid, gas="constant")
    par = ModelParameters(mass=2e-4, temperature_ivc=340.0, heat_transfer_scale=0.0)
    p = cm.pressure(par)
    jac = cm.sensitivities(par, ("mass", "temperature_ivc", "offset"))
    np.testing.assert_allclose(jac[:, 0], p / 2e-4, rtol=1e-7)
    np.testing.assert_allclose(jac[:, 1], p / 340.0, rtol=1e-7)
    np.testing.assert_allclose(jac[:, 2], 1.0, rtol=1e-9)
    # with Woschni and cv(T): at the first sample p = m r T / V whatever the wall loss
    cm = closed_model(paper_engine, 2000, grid, gas="variable")
    par = ModelParameters(mass=2e-4, temperature_ivc=340.0)
    jac = cm.sensitivities(par, ("mass", "temperature_ivc"))
    v0 = cm.volume_ivc
    assert jac[0, 0] == pytest.approx(cm.r_ivc * 340.0 / v0, rel=1e-8)
    assert jac[0, 1] == pytest.approx(2e-4 * cm.r_ivc / v0, rel=1e-8)


def test_public_kernel_interface(paper_engine, grid):
    cm = closed_model(paper_engine, 2000, grid, gas="variable")
    par = ModelParameters(mass=2e-4, temperature_ivc=340.0, heat_transfer_scale=2.0)
    theta, vol, dvol, area, vol_h, dvol_h, area_h, k, gf, gb = cm.kernel_arguments(par)
    assert theta is cm.theta and vol.size == area.size == grid.size and vol_h.size == grid.size - 1
    assert cm.volume_ivc == vol[0]
    assert k is not cm.kernel_arguments(par)[7]  # a fresh copy each time: the kernels write into it
    with pytest.raises(ValueError):
        cm.volume[0] = 1.0


JACOBIAN_PARAMETERS = ("mass", "temperature_ivc", "offset", "heat_transfer_scale", "cv_scale", "heat_release",
                       "ignition", "duration", "wiebe_m")


def _fired(spec, **kw):
    cb = spec.combustion
    base = dict(mass=1.7e-4, temperature_ivc=340.0, heat_transfer_scale=1.3, cv_scale=1.02,
                heat_release=cb.lhv * 1.7e-4 / 15.5, ignition=math.radians(-15), duration=cb.duration,
                wiebe_m=cb.wiebe_m)
    base.update(kw)
    return ModelParameters(**base)


@pytest.mark.parametrize("gas", ["constant", "variable"])
@pytest.mark.parametrize("step_deg", [None, 1.0])
def test_jacobian_matches_central_differences(paper_engine, grid, gas, step_deg):
    # the forward sensitivities are the derivative of the computed (discrete) pressure, so they
    # meet central differences of pressure() to the differences' own truncation error
    cm = closed_model(paper_engine, 3000, grid, gas=gas,
                      integration_step=None if step_deg is None else math.radians(step_deg))
    par = _fired(paper_engine)
    p, jac = cm.pressure_and_jacobian(par, JACOBIAN_PARAMETERS)
    np.testing.assert_allclose(p, cm.pressure(par), rtol=1e-13)
    fd = cm.sensitivities(par, JACOBIAN_PARAMETERS, rel_step=1e-5)
    for c, name in enumerate(JACOBIAN_PARAMETERS):
        scale = np.max(np.abs(fd[:, c]))
        assert scale > 0, name
        # ignition: the Woschni combustion term switches on at ignition (a kink differences see)
        tol = 1e-5 if name == "ignition" else 1e-7
        assert np.max(np.abs(jac[:, c] - fd[:, c])) < tol * scale, name


def test_jacobian_analytic_limits(paper_engine, grid):
    # adiabatic, unfired, constant gas: T = T_ivc (V_ivc/V)^(r / (s cv)), p = m r T / V, so
    # dp/dm = p/m, dp/dT_ivc = p/T_ivc, dp/ds = -p ln(V_ivc/V) r / (cv s^2), dp/d(offset) = 1
    cm = closed_model(paper_engine, 2000, grid, gas="constant")
    par = ModelParameters(mass=2e-4, temperature_ivc=340.0, heat_transfer_scale=0.0, cv_scale=1.1)
    p, jac = cm.pressure_and_jacobian(par, ("mass", "temperature_ivc", "offset", "cv_scale", "heat_release"))
    r, cv = paper_engine.gas.r, paper_engine.gas.cv
    v = cm.volume
    np.testing.assert_allclose(jac[:, 0], p / 2e-4, rtol=1e-12)
    np.testing.assert_allclose(jac[:, 1], p / 340.0, rtol=1e-12)
    np.testing.assert_array_equal(jac[:, 2], 1.0)
    np.testing.assert_allclose(jac[:, 3], -p * np.log(v[0] / v) * r / (cv * 1.1**2), rtol=1e-6, atol=1e-9 * p.max())
    # unfired (Q = 0): the Wiebe law is off, the heat release adds nothing before ignition
    assert np.all(jac[grid <= par.ignition, 4] == 0.0)
    # the heat-transfer column at zero scale (its own branch): central differences through zero
    _, jh = cm.pressure_and_jacobian(par, ("heat_transfer_scale",))
    fd = cm.sensitivities(par, ("heat_transfer_scale",), rel_step=1e-5)
    assert jh[0, 0] == 0.0 and np.max(np.abs(jh - fd)) < 1e-7 * np.max(np.abs(fd))


def test_dense_output_matches_every_sample_integration(paper_engine):
    ivc, evo = paper_engine.valves.intake.closes, paper_engine.valves.exhaust.opens
    fine = np.arange(ivc, evo, math.radians(0.1))
    par = _fired(paper_engine)
    every = closed_model(paper_engine, 3000, fine, gas="variable")
    coarse = closed_model(paper_engine, 3000, fine, gas="variable", integration_step=math.radians(1.0))
    assert coarse.integration_step == pytest.approx(math.radians(1.0), rel=1e-6)
    p_every, j_every = every.pressure_and_jacobian(par, ("mass", "temperature_ivc", "duration"))
    p_coarse, j_coarse = coarse.pressure_and_jacobian(par, ("mass", "temperature_ivc", "duration"))
    assert np.max(np.abs(p_coarse - p_every)) < 1.0  # [Pa], against 0.05 bar noise
    rel = np.max(np.abs(j_coarse - j_every), axis=0) / np.max(np.abs(j_every), axis=0)
    assert np.all(rel < 1e-4)
    with pytest.raises(ValueError, match="integration_step"):
        closed_model(paper_engine, 3000, fine, integration_step=0.0)


def test_non_physical_parameters_give_nan_not_numbers(paper_engine, grid):
    cm = closed_model(paper_engine, 3000, grid, gas="variable", integration_step=math.radians(1.0))
    # heat taken out of a tiny charge: the temperature leaves the physical domain
    par = _fired(paper_engine, mass=1e-6, heat_release=-1e3)
    p, jac = cm.pressure_and_jacobian(par, ("mass", "heat_release"))
    assert np.isnan(p[-1]) and np.all(np.isnan(jac[-1]))
    assert np.all(np.isfinite(p[:5]))
    with pytest.raises(ValueError, match="unknown parameter"):
        cm.pressure_and_jacobian(par, ("mass", "speed"))


def test_wiebe_partials_follow_the_combustion_law(paper_engine, grid):
    # the sensitivity kernel's burned fraction and burn rate are the combustion module's law
    from enclosed_mass.models.closed_model import K_DUR, K_IGN, K_Q, K_WIEBE_A, K_WIEBE_M, _wiebe_partials
    from enclosed_mass.physics.combustion import wiebe_fraction, wiebe_rate

    cm = closed_model(paper_engine, 3000, grid)
    k = cm.kernel_arguments(_fired(paper_engine))[7]
    assert k[K_Q] > 0
    out = np.empty(8)
    xr = cm.residual_fraction
    for th in grid[::7]:
        _wiebe_partials(th, k, out)
        xb = wiebe_fraction(th, k[K_IGN], k[K_DUR], k[K_WIEBE_A], k[K_WIEBE_M])
        rate = wiebe_rate(th, k[K_IGN], k[K_DUR], k[K_WIEBE_A], k[K_WIEBE_M])
        assert out[0] == pytest.approx(xr + (1 - xr) * xb, rel=1e-13, abs=1e-15)
        assert out[4] == pytest.approx(rate, rel=1e-12, abs=1e-15)
