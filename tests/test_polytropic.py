"""physics/polytropic: the exponent and the offset of p V^n = C, recovered from exact traces."""

import math

import numpy as np
import pytest

from enclosed_mass.physics import polytropic

V = np.linspace(4e-4, 1.5e-4, 40)  # a compression [m3]


def test_exponent_recovers_the_law():
    assert polytropic.exponent(V, 1e5 * (V[0] / V) ** 1.33) == pytest.approx(1.33, abs=1e-12)


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan])
def test_exponent_is_nan_for_a_non_positive_or_missing_pressure(bad):
    p = 1e5 * (V[0] / V) ** 1.3
    p[3] = bad
    assert math.isnan(polytropic.exponent(V, p))


def test_exponent_is_nan_at_constant_volume():
    assert math.isnan(polytropic.exponent(np.full(5, 1e-4), np.linspace(1e5, 2e5, 5)))


def test_offset_recovers_each_traces_level_error():
    true = 1e5 * (V[0] / V) ** 1.32
    errors = np.array([-0.3e5, 0.0, 0.2e5])
    dp = polytropic.offset(true[None, :] + errors[:, None], V, 1.32)
    np.testing.assert_allclose(dp, -errors, atol=1e-6)


@pytest.mark.parametrize("error", [-0.3e5, 0.0, 0.2e5])
def test_exponent_and_offset_recover_both_from_a_noisy_unpegged_trace(error):
    rng = np.random.default_rng(3)
    v = np.linspace(4e-4, 0.6e-4, 400)
    p = 1e5 * (v[0] / v) ** 1.33 + error + 300.0 * rng.standard_normal(v.size)
    n, dp, rms = polytropic.exponent_and_offset(v, p)
    assert n == pytest.approx(1.33, abs=0.005) and dp == pytest.approx(-error, abs=0.01e5)
    assert rms == pytest.approx(300.0, rel=0.1)  # the noise: the law explains the rest
    # the plain slope reads the level error as another exponent
    assert abs(polytropic.exponent(v, p) - 1.33) > 0.02 or error == 0.0


def test_exponent_and_offset_is_nan_for_a_missing_pressure():
    p = 1e5 * (V[0] / V) ** 1.3
    p[2] = math.nan
    assert all(math.isnan(x) for x in polytropic.exponent_and_offset(V, p))


def test_offset_refuses_a_constant_volume():
    with pytest.raises(ValueError, match="constant"):
        polytropic.offset(np.linspace(1e5, 2e5, 5), np.full(5, 1e-4), 1.3)


def test_offset_lever_is_the_offsets_noise_standard_error():
    rng = np.random.default_rng(3)
    true = 1e5 * (V[0] / V) ** 1.3
    sigma = 1e3
    dp = polytropic.offset(true + sigma * rng.standard_normal((4000, V.size)), V, 1.3)
    assert dp.std() == pytest.approx(sigma * polytropic.offset_lever(V, 1.3), rel=0.05)
