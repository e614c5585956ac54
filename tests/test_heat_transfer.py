import numpy as np
import pytest

from enclosed_mass.physics import heat_transfer as ht


def test_woschni_reference_value():
    # hand-computed: 130 * 0.069^-0.2 * 10^0.8 * 800^-0.53 * 10^0.8
    h = ht.woschni_coefficient(10e5, 800.0, 0.069, 10.0, 130.0)
    expected = 130 * 0.069**-0.2 * 10**0.8 * 800**-0.53 * 10**0.8
    assert h == pytest.approx(expected, rel=1e-12)
    assert 100 < h < 3000  # W/(m2 K), the usual range in the closed phase


def test_gas_velocity_combustion_term():
    w0 = ht.woschni_gas_velocity(2.28, 5.0, 0.0, 3e-4, 330.0, 1e5, 3e-4, 40e5, 20e5)
    assert w0 == pytest.approx(2.28 * 5.0)
    w = ht.woschni_gas_velocity(2.28, 5.0, 3.24e-3, 3e-4, 330.0, 1e5, 3e-4, 40e5, 20e5)
    assert w == pytest.approx(2.28 * 5 + 3.24e-3 * 330 / 1e5 * 20e5)
    # motored reference above the pressure: no negative contribution
    assert ht.woschni_gas_velocity(2.28, 5.0, 3.24e-3, 3e-4, 330.0, 1e5, 3e-4, 10e5, 20e5) == pytest.approx(11.4)


def test_reduced_law_sign_and_zero():
    assert ht.reduced_wall_heat_loss(0.01, 200.0, 1e6, 400.0, 1e-6, 1e-6, 400.0) == pytest.approx(0.0)
    assert ht.reduced_wall_heat_loss(0.01, 200.0, 1e6, 800.0, 1e-6, 1e-6, 400.0) > 0
    assert ht.wall_heat_loss(500.0, 0.01, 300.0, 400.0) == pytest.approx(-500.0)


def test_fit_recovers_known_constants_exactly():
    rng = np.random.default_rng(0)
    pts = []
    for omega in (100.0, 300.0, 600.0):
        n = 200
        area = 0.01 + 0.005 * rng.random(n)
        p = 1e5 + 4e6 * rng.random(n)
        t = 350 + 2000 * rng.random(n)
        q = ht.reduced_wall_heat_loss(area, omega, p, t, 2.3e-6, 1.1e-6, 420.0)
        pts.append(dict(area=area, pressure=p, temperature=t, q_ref=q, omega=omega, wall_temperature=420.0))
    fit = ht.fit_reduced_wall_loss(pts)
    assert fit.k1 == pytest.approx(2.3e-6, rel=1e-9)
    assert fit.k0 == pytest.approx(1.1e-6, rel=1e-9)
    assert max(fit.errors) < 1e-9


def test_fig2b_error():
    ref = np.array([0.0, 1.0, 2.0, 1.0])
    assert ht.fig2b_error(ref, ref) == 0.0
    assert ht.fig2b_error(ref, ref + 0.2) == pytest.approx(0.1)
