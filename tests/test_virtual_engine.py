import dataclasses
import math

import numpy as np
import pytest

from enclosed_mass.models import virtual_engine as E
from enclosed_mass.physics import geometry as geo
from enclosed_mass.physics import thermo
from enclosed_mass.physics.combustion import wiebe_fraction


@pytest.fixture(scope="module")
def case1(paper_engine):
    return E.solve_operating_point(paper_engine, 2000.0, 10e5, ignition=math.radians(-5.0))


def _adiabatic(spec):
    ht = dataclasses.replace(spec.heat_transfer, woschni=dataclasses.replace(spec.heat_transfer.woschni, scale=0.0))
    return spec.replace(heat_transfer=ht)


def test_isentrope_when_adiabatic_closed_and_unfired(paper_engine):
    spec = _adiabatic(paper_engine)
    th = np.linspace(spec.valves.intake.closes, spec.valves.exhaust.opens, 2000)
    res = E.closed_phase(spec, 2000.0, th, 0.9e5, 330.0, gas="constant")
    gam = (spec.gas.cv + spec.gas.r) / spec.gas.cv
    pvg = res["pressure"] * res["volume"] ** gam
    tvg = res["temperature"] * res["volume"] ** (gam - 1)
    np.testing.assert_allclose(pvg, pvg[0], rtol=1e-6)
    np.testing.assert_allclose(tvg, tvg[0], rtol=1e-6)
    np.testing.assert_allclose(res["mass"], res["mass"][0], rtol=1e-12)


def test_variable_gas_adiabatic_compression_conserves_entropy(paper_engine):
    spec = _adiabatic(paper_engine)
    th = np.linspace(spec.valves.intake.closes, 0.0, 500)
    res = E.closed_phase(spec, 2000.0, th, 0.9e5, 330.0, gas="variable")
    g = thermo.fresh_charge(1.0)
    # s(T, p) = int cp/T dT - r ln p: integrate cp/T numerically on a fine grid
    tt = np.linspace(300.0, res["temperature"].max() + 1, 20001)
    s_t = np.concatenate([[0.0], np.cumsum(0.5 * (thermo.cp(g, tt[1:]) / tt[1:] + thermo.cp(g, tt[:-1]) / tt[:-1])
                                           * np.diff(tt))])
    s = np.interp(res["temperature"], tt, s_t) - g.r * np.log(res["pressure"])
    np.testing.assert_allclose(s, s[0], atol=1e-4 * g.r)


def test_cycle_converges_and_reports_cycles(case1):
    trace, s = case1
    assert s.converged and 1 <= s.cycles <= 40
    assert s.ivc_change < 1e-3
    assert s.imep_net == pytest.approx(10e5, rel=1e-4)


def test_first_law_closes_over_the_cycle(case1, paper_engine):
    trace, s = case1
    spec = paper_engine
    # independent integrals of the trace
    work = np.trapezoid(trace.pressure, trace.volume)
    q_wall = np.trapezoid(trace.wall_heat_rate, trace.time)
    cb = spec.combustion
    q_comb = cb.lhv * s.fuel_mass * wiebe_fraction(s.evo, s.ignition, cb.duration, cb.wiebe_a, cb.wiebe_m)
    assert work == pytest.approx(trace.work[-1], rel=2e-3)
    assert q_wall == pytest.approx(trace.wall_heat[-1], rel=2e-3)
    assert q_comb == pytest.approx(trace.heat_release[-1], rel=1e-4)
    assert np.trapezoid(trace.heat_release_rate, trace.time) == pytest.approx(q_comb, rel=1e-3)
    # dU = Qc - Qw - W + H_in (constant gas: u = cv T)
    du = spec.gas.cv * (trace.mass[-1] * trace.temperature[-1] - trace.mass[0] * trace.temperature[0])
    h_net = trace.intake_enthalpy[-1] + trace.exhaust_enthalpy[-1]
    balance = q_comb - q_wall - work + h_net
    assert abs(du - balance) / q_comb < 5e-3
    assert s.energy_residual < 5e-3


def test_mass_in_equals_mass_out_at_steady_state(case1):
    trace, s = case1
    dt = np.gradient(trace.time)
    flows = np.concatenate([trace.intake_flow, trace.exhaust_flow])
    dts = np.concatenate([dt, dt])
    m_in = np.sum(np.clip(flows, 0, None) * dts)
    m_out = -np.sum(np.clip(flows, None, 0) * dts)
    assert m_in == pytest.approx(m_out, rel=5e-3)
    assert trace.mass[-1] == pytest.approx(trace.mass[0], rel=5e-3)
    assert s.mass_residual < 5e-3
    # closed phase: the mass is constant
    closed = (trace.theta > s.ivc) & (trace.theta < s.evo)
    np.testing.assert_allclose(trace.mass[closed], s.trapped_mass, rtol=1e-9)



def test_trace_volume_and_gas_law_against_independent_references(case1, paper_engine):
    trace, s = case1
    g, gas = paper_engine.geometry, paper_engine.gas
    assert gas.model == "constant"
    # crank-slider from the rod-crank triangle: pin-to-crank-axis distance by the law of cosines
    a, rod = 0.5 * g.stroke, g.rod
    pin = a * np.cos(trace.theta) + np.sqrt(rod**2 - (a * np.sin(trace.theta)) ** 2)
    area = math.pi * g.bore**2 / 4
    v_ref = area * g.stroke / (g.compression_ratio - 1) + area * (rod + a - pin)
    np.testing.assert_allclose(trace.volume, v_ref, rtol=1e-12)
    # the pressure follows the engine file's gas constant (constant gas: fresh = burned)
    np.testing.assert_allclose(trace.pressure * v_ref, trace.mass * gas.r * trace.temperature, rtol=1e-9)


def test_output_resolution_does_not_change_the_integration(paper_engine):
    """Issue 10: 0.01, 0.02, 0.04 deg failed; every resolution must give the same cycle."""
    pt = E.default_point(paper_engine, 2000.0, intake_pressure=0.6e5)
    ref = None
    for res_deg in (1.0, 0.5, 0.1, 0.04, 0.025, 0.02, 0.01):
        trace, s = E.simulate_cycle(paper_engine, pt, resolution=math.radians(res_deg))
        assert trace.theta.size == round(720 / res_deg) + 1
        assert np.all(trace.mass > 0) and np.all(trace.temperature > 0)
        if ref is None:
            ref = s
            continue
        assert s.trapped_mass == pytest.approx(ref.trapped_mass, rel=1e-6), res_deg
        assert s.imep_net == pytest.approx(ref.imep_net, rel=1e-6), res_deg
        assert s.fuel_mass == pytest.approx(ref.fuel_mass, rel=1e-6), res_deg


def test_summary_is_plausible(case1):
    trace, s = case1
    assert 0.02 < s.residual_fraction < 0.2
    assert 25e5 < s.peak_pressure < 80e5
    assert 0 < s.peak_pressure_angle < math.radians(40)
    assert 0 < s.pmep < 1e5  # throttled
    assert s.imep_gross > s.imep_net
    assert s.fuel_mass == pytest.approx(s.trapped_mass * (1 - s.residual_fraction) / (1 + 14.7), rel=1e-9)
    d = s.to_json_dict()
    for key in ("imep_net_bar", "imep_gross_bar", "trapped_mass_mg", "speed_rpm", "ivc_deg", "evo_deg",
                "ignition_deg", "residual_gas_fraction", "peak_pressure_bar", "cycles_to_converge"):
        assert key in d
    assert d["ignition_deg"] == pytest.approx(-5.0)


def test_motored_has_no_combustion(paper_engine):
    trace, s = E.motored_operating_point(paper_engine, 1500.0, 1.0e5, resolution=math.radians(1.0))
    assert s.fuel_mass == 0.0
    assert np.all(trace.heat_release_rate == 0.0)
    assert s.imep_net < 0  # pumping and wall losses
    # motored peak slightly before TDC (heat losses), below the adiabatic value
    assert math.radians(-3) < s.peak_pressure_angle <= 0
    ivc = paper_engine.valves.intake.closes
    v_ivc = geo.volume(ivc, 0.069, 0.0768, 0.128, 9.8)
    v_tdc = geo.volume(0.0, 0.069, 0.0768, 0.128, 9.8)
    assert s.peak_pressure < s.pressure_ivc * (v_ivc / v_tdc) ** 1.35


def test_models_are_selectable(paper_engine):
    pt = E.default_point(paper_engine, 3000.0, intake_pressure=0.7e5)
    res = math.radians(1.0)
    base = E.simulate_cycle(paper_engine, pt, resolution=res)[1]
    red = E.simulate_cycle(paper_engine, pt, heat_transfer="reduced", resolution=res)[1]
    var = E.simulate_cycle(paper_engine, pt, gas="variable", resolution=res)[1]
    assert red.heat_transfer == "reduced" and var.gas == "variable"
    assert red.imep_net != pytest.approx(base.imep_net, rel=1e-4)
    # variable properties: lower gamma of burned gas -> lower peak than gamma = 1.35 constant
    assert var.peak_pressure != pytest.approx(base.peak_pressure, rel=1e-3)
    assert var.energy_residual < 5e-3


def test_unreachable_target_is_a_clear_error(paper_engine):
    with pytest.raises(E.EngineModelError, match="outside the reachable range"):
        E.solve_operating_point(paper_engine, 2000.0, 60e5, resolution=math.radians(1.0))


def test_bad_input_rejected(paper_engine):
    with pytest.raises(ValueError, match="heat_transfer"):
        E.simulate(paper_engine, 2000.0, heat_transfer="annand")
    with pytest.raises(ValueError, match="ignition"):
        E.simulate(paper_engine, 2000.0, ignition=math.radians(170.0))
    with pytest.raises(ValueError, match="resolution"):
        E.simulate(paper_engine, 2000.0, resolution=math.radians(0.7))
    with pytest.raises(ValueError, match="speed"):
        E.simulate(paper_engine, 1e6)
    with pytest.raises(ValueError, match="closed phase"):
        E.closed_phase(paper_engine, 2000.0, np.linspace(-3.0, 0.0, 10), 1e5, 300.0)


def test_trace_csv_header(case1, tmp_path):
    trace, _ = case1
    p = tmp_path / "t.csv"
    trace.to_csv(p)
    header = p.read_text().splitlines()[0].split(",")
    assert header[:5] == ["crank_angle_deg", "time_ms", "pressure_bar", "temperature_K", "mass_mg"]
    data = np.loadtxt(p, delimiter=",", skiprows=1)
    assert data.shape == (trace.theta.size, len(header))
    np.testing.assert_allclose(data[:, 2], trace.pressure * 1e-5, rtol=1e-8)
