import math

import numpy as np
import pytest

from enclosed_mass import engine as E
from enclosed_mass.closed_model import ModelParameters, closed_model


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
