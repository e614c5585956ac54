import math

import numpy as np
import pytest

from enclosed_mass.physics import valves as vl


def test_lift_profile():
    o, c = math.radians(-370), math.radians(-135)
    assert vl.valve_lift(o - 0.01, o, c, 0.008) == 0.0
    assert vl.valve_lift(0.5 * (o + c), o, c, 0.008) == pytest.approx(0.008)
    assert vl.valve_lift(c + 0.01, o, c, 0.008) == 0.0
    # 720-deg periodic: the opening before -360 also shows one cycle later
    assert vl.valve_lift(0.5 * (o + c) + 4 * math.pi, o, c, 0.008) == pytest.approx(0.008)


def test_flow_area_limits():
    assert vl.flow_area(0.001, 0.027, 2, 0.7) == pytest.approx(0.7 * 2 * math.pi * 0.027 * 0.001)
    assert vl.flow_area(0.02, 0.027, 2, 0.7) == pytest.approx(0.7 * 2 * math.pi * 0.027**2 / 4)


def test_choked_flow_reference():
    g, r, a, p, t = 1.4, 287.0, 1e-4, 5e5, 300.0
    expected = a * p / math.sqrt(r * t) * math.sqrt(g) * (2 / (g + 1)) ** ((g + 1) / (2 * (g - 1)))
    assert vl.orifice_mass_flow(a, p, t, 1e5, r, g) == pytest.approx(expected, rel=1e-12)
    # below the critical ratio the flow no longer depends on the downstream pressure
    assert vl.orifice_mass_flow(a, p, t, 0.5e5, r, g) == pytest.approx(expected, rel=1e-12)


def test_subsonic_flow_monotone_and_zero_at_equal_pressure():
    pd = np.linspace(0.53e5, 1e5, 50)
    f = vl.orifice_mass_flow(1e-4, 1e5, 300.0, pd, 287.0, 1.4)
    assert np.all(np.diff(f) < 0)
    assert f[-1] == 0.0


def test_signed_flow_direction():
    into = vl.valve_mass_flow(1e-4, 0.8e5, 350.0, 287.0, 1.35, 1e5, 300.0, 287.0, 1.4)
    out = vl.valve_mass_flow(1e-4, 1.2e5, 350.0, 287.0, 1.35, 1e5, 300.0, 287.0, 1.4)
    assert into > 0 > out
