import math

import numpy as np
import pytest

from enclosed_mass.physics import geometry as geo

B, S, L, CR = 0.069, 0.0768, 0.128, 9.8


def test_volume_at_dead_centres():
    vd = geo.displacement_volume(B, S)
    vc = geo.clearance_volume(B, S, CR)
    assert vd == pytest.approx(math.pi / 4 * B**2 * S)
    assert geo.volume(0.0, B, S, L, CR) == pytest.approx(vc, rel=1e-12)
    assert geo.volume(math.pi, B, S, L, CR) == pytest.approx(vc + vd, rel=1e-12)
    assert geo.volume(math.pi, B, S, L, CR) / geo.volume(0.0, B, S, L, CR) == pytest.approx(CR)
    # four cylinders of the paper engine: 1.149 l
    assert 4 * vd == pytest.approx(1.149e-3, rel=2e-3)


def test_volume_periodic_and_symmetric():
    th = np.linspace(-2 * np.pi, 2 * np.pi, 721)
    v = geo.volume(th, B, S, L, CR)
    np.testing.assert_allclose(v, v[::-1], rtol=1e-12)
    np.testing.assert_allclose(geo.volume(th + 2 * np.pi, B, S, L, CR), v, rtol=1e-12)


@pytest.mark.parametrize("fun,dfun", [
    (lambda t: geo.volume(t, B, S, L, CR), lambda t: geo.volume_derivative(t, B, S, L)),
    (lambda t: geo.wall_area(t, B, S, L, CR), lambda t: geo.wall_area_derivative(t, B, S, L)),
])
def test_derivatives_match_finite_differences(fun, dfun):
    th = np.linspace(-6, 6, 97)
    h = 1e-6
    fd = (fun(th + h) - fun(th - h)) / (2 * h)
    np.testing.assert_allclose(dfun(th), fd, rtol=1e-6, atol=1e-12 * np.abs(fd).max())


def test_long_rod_limit_is_harmonic():
    th = np.linspace(0, 2 * np.pi, 50)
    x = geo.piston_position(th, S, 1e4)
    np.testing.assert_allclose(x, S / 2 * (1 - np.cos(th)), atol=1e-7)


def test_wall_area_at_tdc():
    vc = geo.clearance_volume(B, S, CR)
    expected = math.pi * B**2 / 2 + math.pi * B * vc / (math.pi * B**2 / 4)
    assert geo.wall_area(0.0, B, S, L, CR) == pytest.approx(expected)


def test_speeds():
    assert geo.mean_piston_speed(S, 2000) == pytest.approx(2 * S * 2000 / 60)
    assert geo.angular_speed(60) == pytest.approx(2 * math.pi)


def test_bad_compression_ratio():
    with pytest.raises(ValueError, match="compression_ratio"):
        geo.clearance_volume(B, S, 1.0)
