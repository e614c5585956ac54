import math

import numpy as np
import pytest
from scipy.integrate import quad

from enclosed_mass.physics import combustion as cb

A, M, D, T0 = 5.0, 2.0, math.radians(50), math.radians(-5)


def test_fraction_limits():
    assert cb.wiebe_fraction(T0 - 0.1, T0, D, A, M) == 0.0
    assert cb.wiebe_fraction(T0 + D, T0, D, A, M) == pytest.approx(1 - math.exp(-A))
    assert cb.wiebe_fraction(T0 + 5 * D, T0, D, A, M) == pytest.approx(1.0)


def test_rate_integrates_to_fraction():
    for end in (T0 + 0.2, T0 + D, T0 + 2 * D):
        val, _ = quad(lambda t: cb.wiebe_rate(t, T0, D, A, M), T0, end, epsabs=1e-13)
        assert val == pytest.approx(cb.wiebe_fraction(end, T0, D, A, M), rel=1e-9)


def test_heat_release_totals_lhv_times_fuel():
    omega = 2 * math.pi * 2000 / 60
    mf, lhv = 16e-6, 41.5e6
    t = np.linspace(T0, T0 + 3 * D, 20001)
    q = cb.heat_release_rate(t, T0, D, A, M, mf, lhv, omega)
    total = np.trapezoid(q, t / omega)
    assert total == pytest.approx(lhv * mf * cb.wiebe_fraction(t[-1], T0, D, A, M), rel=1e-6)
