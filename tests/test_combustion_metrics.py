import math

import numpy as np
import pytest

from enclosed_mass.physics import geometry as geo
from enclosed_mass.physics.combustion import wiebe_fraction
from enclosed_mass.combustion_metrics import burn_angles, cycle_metrics, imep, net_heat_release
from enclosed_mass.models.virtual_engine import solve_operating_point
from enclosed_mass.virtual_bench import simulate_bench


@pytest.fixture(scope="module")
def steady(paper_engine):
    return solve_operating_point(paper_engine, 2000.0, 6e5, resolution=math.radians(0.5))


def test_imep_matches_the_virtual_engines_own(paper_engine, steady):
    trace, summ = steady
    m = cycle_metrics(trace.theta, trace.pressure, paper_engine)
    assert abs(m.imep_net[0] / summ.imep_net - 1) < 0.005
    assert abs(m.imep_gross[0] / summ.imep_gross - 1) < 0.005
    # without the repeated end sample the loop is closed over the wrap-around
    m2 = cycle_metrics(trace.theta[:-1], trace.pressure[:-1], paper_engine)
    assert abs(m2.imep_net[0] / summ.imep_net - 1) < 0.005
    assert m.pmax[0] == pytest.approx(summ.peak_pressure)
    assert m.pmax_angle[0] == pytest.approx(summ.peak_pressure_angle, abs=math.radians(0.5))


def test_imep_ignores_a_pressure_offset(paper_engine, steady):
    trace, _ = steady
    g = paper_engine.geometry
    v = geo.volume(trace.theta, g.bore, g.stroke, g.rod, g.compression_ratio)
    vd = geo.displacement_volume(g.bore, g.stroke)
    a = imep(trace.theta, trace.pressure, v, vd, (-2 * math.pi, 2 * math.pi))
    b = imep(trace.theta, trace.pressure + 0.4e5, v, vd, (-2 * math.pi, 2 * math.pi))
    assert b == pytest.approx(a, rel=1e-9)


@pytest.mark.slow
def test_mfb50_within_half_a_degree_of_the_wiebe(paper_engine):
    bench = simulate_bench(paper_engine, 2000.0, 6e5, n_cycles=6, seed=3, resolution=math.radians(0.2))
    m = cycle_metrics(bench.data.theta, bench.data.pressure, paper_engine, offset=np.full(6, bench.offset),
                      mass=np.full(6, bench.trapped_mass), speed_rpm=2000.0)
    assert np.all(np.abs(m.mfb50 - bench.mfb50) < math.radians(0.5))
    assert np.all((m.mfb10 < m.mfb50) & (m.mfb50 < m.mfb90))
    # the net release alone lags the burn's end (wall losses): earlier angles
    net = cycle_metrics(bench.data.theta, bench.data.pressure, paper_engine, offset=np.full(6, bench.offset))
    assert np.all(net.mfb50 < m.mfb50)


def test_burn_angles_of_a_wiebe_curve():
    th = np.radians(np.arange(-30.0, 90.0, 0.1))
    ign, dur = math.radians(-10.0), math.radians(50.0)
    q = 400.0 * wiebe_fraction(th, ign, dur, 6.908, 2.0) - 0.01 * (th - th[0])  # a small loss before the burn
    got = burn_angles(th, q)
    want = ign + dur * (-np.log1p(-np.array([0.1, 0.5, 0.9])) / 6.908) ** (1 / 3)
    assert np.all(np.abs(got - want) < math.radians(0.1))
    assert np.all(np.isnan(burn_angles(th, np.full(th.size, np.nan))))
    assert np.all(np.isnan(burn_angles(th, -th)))  # never rises


def test_net_heat_release_of_an_isentrope_is_zero():
    v = np.linspace(400e-6, 50e-6, 200)
    p = 1e5 * (400e-6 / v) ** 1.35
    assert np.max(np.abs(net_heat_release(p, v, 1.35))) < 1e-3 * np.max(p * v)


def test_metrics_nan_where_the_data_do_not_cover(paper_engine, steady):
    trace, _ = steady
    part = (trace.theta >= -math.radians(100)) & (trace.theta <= math.radians(100))
    m = cycle_metrics(trace.theta[part], trace.pressure[part], paper_engine)
    assert np.isnan(m.imep_net[0]) and np.isnan(m.imep_gross[0]) and np.isnan(m.mfb50[0])
    p = np.vstack([trace.pressure, trace.pressure])
    p[1, 100] = np.nan  # inside the gas exchange: net IMEP lost, the closed phase intact
    m = cycle_metrics(trace.theta, p, paper_engine)
    assert np.isfinite(m.imep_net[0]) and np.isnan(m.imep_net[1]) and np.isfinite(m.mfb50[1])


def test_mass_needs_speed(paper_engine, steady):
    trace, summ = steady
    with pytest.raises(ValueError, match="speed_rpm"):
        cycle_metrics(trace.theta, trace.pressure, paper_engine, mass=[summ.trapped_mass])
