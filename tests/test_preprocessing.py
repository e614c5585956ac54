"""Pressure conditioning: splitting, resampling, pegging, phasing, filtering, loss angle."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from enclosed_mass.physics import geometry
from enclosed_mass import preprocessing as pp

DEG = np.pi / 180
BORE, STROKE, ROD, CR = 0.086, 0.075, 0.118, 21.2  # Yanmar L100V


def _theta(step_deg=0.5, start=-360.0, stop=360.0):
    return np.deg2rad(np.arange(start, stop, step_deg))


def _volume(theta):
    return geometry.volume(theta, BORE, STROKE, ROD, CR)


def _polytropic(theta, c=1.0e5, n=1.32, shift=0.0):
    """p = c (V_bdc / V(theta + shift))^n [Pa]; peak at theta = -shift."""
    v = _volume(theta + shift)
    return c * (_volume(np.pi) / v) ** n


# --- split_cycles --------------------------------------------------------------------


def test_split_continuous_angles():
    one = _theta(1.0)
    theta = np.concatenate([one + k * 4 * np.pi for k in range(3)])
    p = np.arange(theta.size, dtype=float)
    grid, cycles = pp.split_cycles(theta, p)
    np.testing.assert_allclose(grid, one)
    assert cycles.shape == (3, one.size)
    np.testing.assert_array_equal(cycles[2], p[2 * one.size :])


def test_split_restarting_angles():
    one = _theta(1.0, -180, 540)
    theta = np.tile(one, 4)
    p = np.repeat(np.arange(4.0), one.size)
    grid, cycles = pp.split_cycles(theta, p)
    np.testing.assert_allclose(grid, one)
    np.testing.assert_array_equal(cycles[:, 0], [0, 1, 2, 3])


def test_split_inclusive_single_cycle_is_one_cycle():
    theta = np.deg2rad(np.arange(-360, 360.5, 1.0))  # both ends included
    grid, cycles = pp.split_cycles(theta, np.ones_like(theta))
    assert cycles.shape == (1, theta.size)


def test_split_pads_short_cycles_on_the_common_grid():
    one = _theta(1.0, -180, 540)
    # restart layout: cycle 1 starts late (recording began mid-cycle), cycle 3 misses
    # three samples in the middle, cycle 4 is cut short
    c1 = one[50:]
    c3 = np.delete(one, [10, 11, 12])
    c4 = one[:300]
    theta = np.concatenate([c1, one, c3, c4, one])
    p = np.concatenate([np.full(c.size, float(k)) for k, c in enumerate([c1, one, c3, c4, one])])
    grid, cycles, present = pp.split_cycles(theta, p, pad_short=True)
    np.testing.assert_allclose(grid, one)
    np.testing.assert_array_equal(present, [one.size - 50, one.size, one.size - 3, 300, one.size])
    assert np.all(np.isnan(cycles[0, :50])) and np.all(cycles[0, 50:] == 0)
    assert np.all(np.isnan(cycles[2, 10:13])) and np.sum(np.isnan(cycles[2])) == 3
    assert np.all(np.isnan(cycles[3, 300:])) and np.all(cycles[3, :300] == 3)
    # angles off the grid (a 0.5 deg shift) cannot be padded
    with pytest.raises(pp.CycleSplitError, match="not on the grid"):
        pp.split_cycles(np.concatenate([one, one[:100] + 0.5 * DEG]), np.ones(one.size + 100),
                        pad_short=True)
    # a NaN pressure is carried through when padding (the cycle's problem, not the split's)
    q = p.copy()
    q[5] = np.nan
    assert np.isnan(pp.split_cycles(theta, q, pad_short=True)[1][0, 55])


def test_split_truncated_last_cycle_is_an_error():
    one = _theta(1.0)
    theta = np.concatenate([one, one[:100] + 4 * np.pi])
    with pytest.raises(pp.CycleSplitError, match="has 100 samples, expected 720") as info:
        pp.split_cycles(theta, np.ones_like(theta))
    assert info.value.index == one.size


def test_split_repeated_angle_is_an_error():
    theta = np.deg2rad([0.0, 1.0, 1.0, 2.0])
    with pytest.raises(pp.CycleSplitError, match="repeats") as info:
        pp.split_cycles(theta, np.ones(4))
    assert info.value.index == 2


def test_split_different_grid_is_an_error():
    one = _theta(1.0)
    other = one.copy()
    other[10] += 0.5 * DEG
    with pytest.raises(pp.CycleSplitError, match="does not match") as info:
        pp.split_cycles(np.concatenate([one, other]), np.ones(2 * one.size))
    assert info.value.index == one.size + 10


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_split_rejects_non_finite(bad):
    theta = _theta(1.0)
    p = np.ones_like(theta)
    p[5] = bad
    with pytest.raises(pp.CycleSplitError) as info:
        pp.split_cycles(theta, p)
    assert info.value.index == 5


def test_split_rejects_bad_shapes_and_length():
    with pytest.raises(ValueError):
        pp.split_cycles(np.zeros(5), np.zeros(4))
    with pytest.raises(ValueError):
        pp.split_cycles(np.arange(5.0), np.zeros(5), cycle_length=0.0)


@settings(max_examples=50, deadline=None)
@given(
    n_cycles=st.integers(1, 6),
    n_samples=st.integers(2, 60),
    start_deg=st.floats(-720, 360),
    restart=st.booleans(),
)
def test_split_recovers_any_layout(n_cycles, n_samples, start_deg, restart):
    one = np.deg2rad(start_deg + np.arange(n_samples) * (719.0 / n_samples))
    theta = np.concatenate([one + (0 if restart else k * 4 * np.pi) for k in range(n_cycles)])
    rng = np.random.default_rng(n_samples)
    p = rng.normal(size=theta.size)
    grid, cycles = pp.split_cycles(theta, p)
    np.testing.assert_allclose(grid, one)
    np.testing.assert_array_equal(cycles.ravel(), p)


# --- resample ------------------------------------------------------------------------


def test_resample_linear_is_exact_for_linear_data():
    theta = _theta(1.0)
    p = np.stack([3.0 * theta + 1.0, -theta])
    new = np.linspace(theta[0], theta[-1], 37)
    np.testing.assert_allclose(
        pp.resample(theta, p, new), np.stack([3 * new + 1, -new]), atol=1e-12
    )


def test_resample_cubic_is_exact_for_cubic_data():
    theta = np.linspace(-1.0, 1.0, 21)
    new = np.linspace(-0.95, 0.95, 13)
    out = pp.resample(theta, theta**3 - theta, new, kind="cubic")
    np.testing.assert_allclose(out, new**3 - new, atol=1e-12)


@pytest.mark.parametrize("new", [np.array([-10.0, 0.0]), np.array([0.0, 10.0])])
def test_resample_refuses_extrapolation(new):
    theta = np.linspace(-1, 1, 11)
    with pytest.raises(ValueError, match="outside the data"):
        pp.resample(theta, np.ones(11), new)


def test_resample_rejects_bad_grid_and_kind():
    with pytest.raises(ValueError, match="strictly increasing"):
        pp.resample(np.array([0.0, 2.0, 1.0]), np.ones(3), np.array([0.5]))
    with pytest.raises(ValueError, match="unknown kind"):
        pp.resample(np.linspace(0, 1, 5), np.ones(5), np.array([0.5]), kind="spline")
    with pytest.raises(ValueError, match="shape"):
        pp.resample(np.linspace(0, 1, 5), np.ones(4), np.array([0.5]))


# --- pegging -------------------------------------------------------------------------


def test_peg_to_intake_recovers_offset():
    theta = _theta(0.5)
    true = _polytropic(theta)
    offsets = np.array([-0.3e5, 0.0, 0.7e5])
    measured = true[None, :] - offsets[:, None]
    p_bdc = true[(theta >= -190 * DEG) & (theta <= -170 * DEG)].mean()
    pegged, off = pp.peg_to_intake(theta, measured, p_bdc)
    np.testing.assert_allclose(off, offsets, rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(pegged, np.broadcast_to(true, measured.shape), rtol=1e-12)


def test_peg_to_intake_per_cycle_intake_pressure_and_1d():
    theta = _theta(1.0)
    p = np.ones((2, theta.size)) * 0.5e5
    _, off = pp.peg_to_intake(theta, p, np.array([1.0e5, 1.2e5]))
    np.testing.assert_allclose(off, [0.5e5, 0.7e5])
    pegged, off1 = pp.peg_to_intake(theta, p[0], 1.0e5)
    assert pegged.shape == theta.shape and off1.shape == ()


def test_peg_to_intake_rejects_empty_window_and_bad_intake():
    theta = _theta(1.0, -90, 90)
    with pytest.raises(ValueError, match="holds 0 samples"):
        pp.peg_to_intake(theta, np.ones(theta.size), 1e5)
    theta = _theta(1.0)
    with pytest.raises(ValueError, match="intake_pressure"):
        pp.peg_to_intake(theta, np.ones(theta.size), -1e5)
    with pytest.raises(ValueError, match="broadcast"):
        pp.peg_to_intake(theta, np.ones((3, theta.size)), np.array([1e5, 1e5]))


@settings(max_examples=50, deadline=None)
@given(
    offset=st.floats(-2e5, 2e5),
    exponent=st.floats(1.2, 1.4),
    c=st.floats(0.5e5, 3e5),
)
def test_peg_polytropic_recovers_known_offset(offset, exponent, c):
    theta = _theta(0.2)
    v = _volume(theta)
    true = _polytropic(theta, c=c, n=exponent)
    window = (-100 * DEG, -60 * DEG)
    dp = pp.peg_polytropic(theta, true - offset, v, window, exponent=exponent)
    assert dp == pytest.approx(offset, rel=1e-6, abs=1e-6 * c)


def test_peg_polytropic_per_cycle():
    theta = _theta(0.5)
    v = _volume(theta)
    offsets = np.array([0.2e5, -0.1e5, 0.05e5, 0.0])
    p = _polytropic(theta)[None, :] - offsets[:, None]
    dp = pp.peg_polytropic(theta, p, v, (-110 * DEG, -50 * DEG))
    np.testing.assert_allclose(dp, offsets, rtol=1e-6, atol=1e-3)


def test_peg_polytropic_wrong_exponent_biases_offset():
    theta = _theta(0.5)
    v = _volume(theta)
    p = _polytropic(theta, n=1.32)
    dp = pp.peg_polytropic(theta, p, v, (-100 * DEG, -60 * DEG), exponent=1.36)
    assert abs(dp) > 100.0  # the method is sensitive to n, not silently exact


def test_peg_polytropic_rejects_bad_input():
    theta = _theta(0.5)
    v = _volume(theta)
    p = _polytropic(theta)
    with pytest.raises(ValueError, match="at least 3"):
        pp.peg_polytropic(theta, p, v, (-100.1 * DEG, -100.0 * DEG))
    with pytest.raises(ValueError, match="constant"):
        pp.peg_polytropic(theta, p, np.full_like(v, 1e-4), (-100 * DEG, -60 * DEG))
    with pytest.raises(ValueError, match="volume"):
        pp.peg_polytropic(theta, p, -v, (-100 * DEG, -60 * DEG))
    with pytest.raises(ValueError, match="exponent"):
        pp.peg_polytropic(theta, p, v, (-100 * DEG, -60 * DEG), exponent=0.0)
    with pytest.raises(ValueError, match="window"):
        pp.peg_polytropic(theta, p, v, (-60 * DEG, -100 * DEG))


# --- phase shift ---------------------------------------------------------------------


def test_shift_phase_moves_the_peak():
    theta = _theta(0.1)
    p = _polytropic(theta, shift=2.0 * DEG)  # peak recorded at -2 deg
    out_theta, out = pp.shift_phase(theta, p, 2.0 * DEG, kind="cubic")
    assert out_theta[np.argmax(out)] == pytest.approx(0.0, abs=0.05 * DEG)
    np.testing.assert_allclose(out, _polytropic(out_theta), rtol=1e-5)
    assert out_theta[0] >= theta[0] + 2.0 * DEG - 1e-12  # trimmed, not extrapolated


def test_shift_phase_zero_is_identity_and_large_shift_fails():
    theta = _theta(1.0)
    p = np.sin(theta)
    t, q = pp.shift_phase(theta, p, 0.0)
    np.testing.assert_array_equal(t, theta)
    np.testing.assert_allclose(q, p, atol=1e-15)
    with pytest.raises(ValueError, match="fewer than 2"):
        pp.shift_phase(theta, p, 800 * DEG)
    with pytest.raises(ValueError, match="finite"):
        pp.shift_phase(theta, p, np.nan)


# --- filter --------------------------------------------------------------------------


def test_zero_phase_filter_keeps_slow_removes_fast_without_shift():
    theta = _theta(0.2)
    slow = _polytropic(theta)
    fast = 0.5e5 * np.sin(2 * np.pi * 1.5 / DEG * theta)  # 1.5 cycles/deg, near Nyquist 2.5
    out = pp.zero_phase_filter(slow + fast, theta, cutoff_per_rad=0.1 / DEG)
    inner = slice(200, -200)
    np.testing.assert_allclose(out[inner], slow[inner], rtol=5e-3)
    assert theta[np.argmax(out)] == pytest.approx(theta[np.argmax(slow)], abs=0.2 * DEG)


def test_zero_phase_filter_rejects_bad_input():
    theta = _theta(0.5)
    p = _polytropic(theta)
    with pytest.raises(ValueError, match="Nyquist"):
        pp.zero_phase_filter(p, theta, cutoff_per_rad=1.0 / DEG)
    with pytest.raises(ValueError, match="Nyquist"):
        pp.zero_phase_filter(p, theta, cutoff_per_rad=0.0)
    uneven = np.sort(np.concatenate([theta[:-1], [theta[-2] + 1e-3]]))
    with pytest.raises(ValueError, match="uniform"):
        pp.zero_phase_filter(np.ones(uneven.size), uneven, cutoff_per_rad=1.0)
    with pytest.raises(ValueError, match="more than"):
        pp.zero_phase_filter(np.ones(10), theta[:10], cutoff_per_rad=0.1 / DEG)


# --- loss angle ----------------------------------------------------------------------


@pytest.mark.parametrize("method, tol_deg", [("peak", 0.01), ("symmetric", 0.01)])
@pytest.mark.parametrize("loss_deg", [0.0, 0.4, 1.3, -0.7])
def test_loss_angle_of_shifted_polytropic(method, tol_deg, loss_deg):
    theta = _theta(0.2, -180, 180)  # closed part: a polytropic trace peaks at both TDCs
    v = _volume(theta)
    p = _polytropic(theta, shift=loss_deg * DEG)
    got = pp.loss_angle_from_motored(theta, p, v, method=method)
    assert got.shape == ()
    assert float(got) / DEG == pytest.approx(loss_deg, abs=tol_deg)


def test_loss_angle_per_cycle_and_errors():
    theta = _theta(0.2, -180, 180)
    v = _volume(theta)
    p = np.stack([_polytropic(theta, shift=s * DEG) for s in (0.2, 0.6)])
    np.testing.assert_allclose(pp.loss_angle_from_motored(theta, p, v) / DEG, [0.2, 0.6], atol=0.01)
    with pytest.raises(ValueError, match="unknown method"):
        pp.loss_angle_from_motored(theta, p, v, method="fit")
    with pytest.raises(ValueError, match="edge"):
        pp.loss_angle_from_motored(theta, theta.copy(), v)  # rising trace: peak at the edge
    half = theta < 0
    with pytest.raises(ValueError, match="TDC"):
        pp.loss_angle_from_motored(theta[half], p[0][half], v[half])


def test_loss_angle_and_shift_phase_agree_on_sign():
    theta = _theta(0.1, -180, 180)
    v = _volume(theta)
    recorded = _polytropic(theta, shift=2.6 * DEG)  # true loss 0.4 deg, encoder 2.2 deg off
    measured = float(pp.loss_angle_from_motored(theta, recorded, v))
    assert measured / DEG == pytest.approx(2.6, abs=0.01)
    t, corrected = pp.shift_phase(theta, recorded, measured - 0.4 * DEG, kind="cubic")
    after = float(pp.loss_angle_from_motored(t, corrected, _volume(t)))
    assert after / DEG == pytest.approx(0.4, abs=0.01)
