"""High-gain observer: matched-plant accuracy, numerics, gain design, bad input."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from enclosed_mass.estimators.hgo import kernel as kernels
from enclosed_mass.models.description import load_engine
from enclosed_mass.estimators import CycleEstimate, EstimateResult
from enclosed_mass.estimators import hgo_estimate as hgo_any_configuration
from enclosed_mass.estimators.hgo import (
    A0,
    C0,
    check_step,
    default_gain,
    default_lambda,
    hgo_observe,
    lqe,
    max_lambda,
    observer_coefficients,
    settled_start_index,
)
from enclosed_mass.models.reduced_model import simulate_reduced



def hgo_estimate(*args, **fields):
    """The paper-faithful configuration (what ``reproduce`` runs); these tests pin it."""
    fields.setdefault("configuration", "paper")
    return hgo_any_configuration(*args, **fields)


SPEC = load_engine("paper-si-1.2")
G, HT, GAS = SPEC.geometry, SPEC.heat_transfer, SPEC.gas
IVC, IGN, EVO = SPEC.valves.intake.closes, SPEC.combustion.ignition, SPEC.valves.exhaust.opens
N = 2000.0
T_IVC = 340.0  # plant; the observer starts from the intake temperature (300 K): 12 % off
RES = 0.1  # [deg]


def wiebe_rate(theta, q_total=900.0, start=IGN, duration=np.radians(50.0), a=5.0, m=2.0):
    x = np.clip((theta - start) / duration, 0.0, None)
    omega = 2 * np.pi * N / 60
    return q_total * a * (m + 1) * x**m * np.exp(-a * x ** (m + 1)) * omega / duration


def plant(res_deg=RES, q=False, lo=-180.0, hi=180.0):
    """Matched plant: the reduced model itself, on a full grid (constant 1 bar outside)."""
    th = np.radians(lo + res_deg * np.arange(int(round((hi - lo) / res_deg)) + 1))
    closed = (th >= IVC - 1e-12) & (th <= EVO + 1e-12)
    Q = wiebe_rate(th) if q else np.zeros_like(th)
    sol = simulate_reduced(th[closed], 1.0e5, T_IVC, G, N, GAS.r, GAS.cv, HT.k1, HT.k0,
                           HT.wall_temperature, Q=Q[closed] if q else None)
    p = np.full(th.size, 1.0e5)
    p[closed] = sol.pressure
    return th, p, Q, sol.mass[0]


@pytest.fixture(scope="module")
def motored():
    return plant()


# ----------------------------------------------------------------------------- gain design
def test_lqe_gain_is_hurwitz_and_solves_riccati():
    d = default_gain()
    np.testing.assert_allclose(d.gain, [math.sqrt(2.0), 1.0], rtol=1e-10)
    assert np.all(d.poles.real < 0)
    closed = A0 - d.gain[:, None] @ C0
    assert np.all(np.linalg.eigvals(closed).real < 0)
    P = d.riccati
    np.testing.assert_allclose(P, P.T, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(P) > 0)
    G_ = np.array([[0.0], [1.0]])
    resid = A0 @ P + P @ A0.T - P @ C0.T @ C0 @ P + G_ @ G_.T
    np.testing.assert_allclose(resid, 0.0, atol=1e-10)


def test_lqe_weights_only_rescale_bandwidth():
    q, r = 16.0, 1.0
    s = (q / r) ** 0.25
    d = default_gain(q, r)
    np.testing.assert_allclose(d.gain, [math.sqrt(2) * s, s**2], rtol=1e-10)
    np.testing.assert_allclose(np.sort(np.abs(d.poles)), [s, s], rtol=1e-10)
    L, P, E = lqe(A0, [[0.0], [1.0]], C0, [[q]], [[r]])
    np.testing.assert_allclose(L[:, 0], d.gain)


# ----------------------------------------------------------------------------- matched plant
@pytest.mark.parametrize("lam", [1e4, 2e4, 3e4])
def test_matched_plant_mass_within_1pct_after_15deg(motored, lam):
    th, p, _, m_true = motored
    res = hgo_estimate(th, p, SPEC, N, lam=lam)
    c = res[0]
    assert c.status == "ok"
    assert abs(c.mass / m_true - 1) < 1e-3
    assert c.settled_angle - IVC < np.radians(15.0)
    tt, mt = res.traces["theta"], res.traces["mass"][0]
    after = tt >= IVC + np.radians(15.0)
    assert np.all(np.abs(mt[after] / m_true - 1) < 0.01)
    # the initial guess really was off: the transient is not trivially small
    assert abs(mt[0] / m_true - 1) > 0.1
    assert c.temperature_ivc == pytest.approx(T_IVC, rel=1e-3)
    assert c.window[0] == pytest.approx(IVC) and c.window[1] == pytest.approx(IGN)


@pytest.mark.slow
def test_matched_plant_closed_window_with_heat_release():
    th, p, Q, m_true = plant(q=True)
    with pytest.raises(ValueError, match="heat_release_rate"):
        hgo_estimate(th, p, SPEC, N, window="closed")
    with pytest.raises(ValueError, match="without heat release"):
        hgo_estimate(th, p, SPEC, N, window="compression", heat_release_rate=Q)
    res = hgo_estimate(th, p, SPEC, N, window="closed", heat_release_rate=Q, lam=2e4)
    c = res[0]
    assert c.status == "ok" and abs(c.mass / m_true - 1) < 1e-3
    tt, mt = res.traces["theta"], res.traces["mass"][0]
    assert tt[-1] == pytest.approx(EVO)
    after = tt >= IVC + np.radians(15.0)
    assert np.all(np.abs(mt[after] / m_true - 1) < 0.01)
    # ignoring the heat release must visibly fail during combustion (physics, not luck);
    # the observer re-converges once the burn is over, so look inside the burn
    res0 = hgo_estimate(th, p, SPEC, N, window=(IVC, EVO), lam=2e4)
    burn = (tt > IGN) & (tt < IGN + np.radians(50.0))
    m0 = res0.traces["mass"][0]
    assert np.nanmax(np.abs(m0[burn] / m_true - 1)) > 0.05
    assert res0[0].settled_angle > IGN + np.radians(30.0)


def test_default_lambda_scales_with_speed_and_respects_limit():
    res = np.radians(0.1)
    l2, l4 = default_lambda(res, 2000.0), default_lambda(res, 4000.0)
    assert l4 == pytest.approx(2 * l2)
    assert 1e4 <= l2 <= 3e4
    coarse = np.radians(1.0)
    assert default_lambda(coarse, 2000.0) == pytest.approx(max_lambda(coarse, 2000.0))
    assert check_step(coarse, 2000.0, default_lambda(coarse, 2000.0)) <= 0.5


# ----------------------------------------------------------------------------- numerics
def _z2_errors(interp, steps, fine=0.0125, span=30.0, lam=1e4):
    th = np.radians(-135.0 + fine * np.arange(int(round(span / fine)) + 1))
    sol = simulate_reduced(th, 1e5, T_IVC, G, N, GAS.r, GAS.cv, HT.k1, HT.k0, HT.wall_temperature)
    args = (G, N, GAS.r, GAS.cv, HT.k1, HT.k0, HT.wall_temperature, 300.0)
    ref = hgo_observe(th, sol.pressure, *args, lam=lam, interpolation=interp).z2[0]
    every = int(round(2.0 / fine))
    idx = np.arange(0, th.size, every)
    errs = []
    for s in steps:
        k = int(round(s / fine))
        z2 = hgo_observe(th[::k], sol.pressure[::k], *args, lam=lam, interpolation=interp).z2[0]
        errs.append(np.max(np.abs(z2[idx // k] / ref[idx] - 1)))
    return np.array(errs)


def test_rk4_convergence_order():
    steps = [0.4, 0.2, 0.1]
    e_cubic = _z2_errors("cubic", steps)
    order_cubic = np.log2(e_cubic[:-1] / e_cubic[1:])
    assert np.all((order_cubic > 3.5) & (order_cubic < 4.6)), order_cubic
    e_lin = _z2_errors("linear", steps)
    order_lin = np.log2(e_lin[:-1] / e_lin[1:])
    assert np.all((order_lin > 1.7) & (order_lin < 2.5)), order_lin
    assert e_cubic[-1] < 1e-5 < e_lin[-1]


def test_step_limit_rejected_with_clear_message(motored):
    th, p, _, _ = motored
    h = np.radians(RES) / (2 * np.pi * N / 60)
    lam_bad = 0.6 / h
    with pytest.raises(ValueError) as err:
        hgo_estimate(th, p, SPEC, N, lam=lam_bad)
    msg = str(err.value)
    assert "0.5" in msg and "0.1 deg" in msg and "2000 rpm" in msg and "coarsest resolution" in msg
    assert f"{0.5 / h:.4g}" in msg
    # exactly at the limit is accepted
    assert check_step(np.radians(RES), N, 0.5 / h) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="Euler step"):
        hgo_estimate(th, p, SPEC, N, lam=2e4, scheme="euler", euler_step=50e-6)


@pytest.mark.slow
def test_euler_reproduction_is_less_accurate_than_rk4(motored):
    th, p, _, m_true = motored
    rk = hgo_estimate(th, p, SPEC, N, lam=1e4)
    eu = hgo_estimate(th, p, SPEC, N, lam=1e4, scheme="euler", euler_step=50e-6)
    assert eu.method == "hgo-euler"
    e_eu = abs(eu[0].diagnostics["final_mass"] / m_true - 1)
    e_rk = abs(rk[0].diagnostics["final_mass"] / m_true - 1)
    assert e_eu > 0.005 and e_rk < 1e-5


# ----------------------------------------------------------------------------- bad input
def test_nan_cycle_is_bad_input_others_unaffected(motored):
    th, p, _, m_true = motored
    P = np.tile(p, (4, 1))
    P[1, np.argmin(np.abs(th - np.radians(-60.0)))] = np.nan
    P[2, np.argmin(np.abs(th - np.radians(-90.0)))] = -5.0
    res = hgo_estimate(th, P, SPEC, N, lam=2e4)
    assert list(res.statuses) == ["ok", "bad_input", "bad_input", "ok"]
    assert np.isnan(res.masses[1]) and np.isnan(res.masses[2])
    assert res[1].diagnostics["first_bad_angle"] == pytest.approx(np.radians(-60.0))
    single = hgo_estimate(th, p, SPEC, N, lam=2e4)
    assert res.masses[0] == single.masses[0] and res.masses[3] == single.masses[0]
    assert abs(res.masses[0] / m_true - 1) < 1e-3
    # NaN outside the window does not matter
    P2 = p.copy()
    P2[np.argmin(np.abs(th - np.radians(-170.0)))] = np.nan
    assert hgo_estimate(th, P2, SPEC, N, lam=2e4)[0].status == "ok"


def test_diverging_cycle_flagged_not_reported(motored):
    th, p, _, _ = motored
    P = np.tile(p, (3, 1))
    # a sensor dropout to 1 Pa: z1 follows y to ~0 and the 2 z2^2/z1 term escapes
    drop = (th > np.radians(-80.0)) & (th < np.radians(-70.0))
    P[1, drop] = 1.0
    res = hgo_estimate(th, P, SPEC, N, lam=2e4)
    assert res.statuses[1] == "diverged" and np.isnan(res.masses[1])
    assert res.statuses[0] == "ok" and res.statuses[2] == "ok"
    fl = res.traces["flag"][1]
    k = int(np.argmax(fl == kernels.FLAG_DIVERGED))
    assert k > 0 and np.all(fl[k:] == kernels.FLAG_DIVERGED)
    assert np.all(np.isnan(res.traces["mass"][1][k:]))


def test_huge_noise_never_yields_a_number(motored):
    th, p, _, _ = motored
    rng = np.random.default_rng(1)
    P = p + 0.3e5 * rng.standard_normal((6, p.size))
    P = np.abs(P) + 1.0  # keep the input valid: only the estimator may fail
    res = hgo_estimate(th, P, SPEC, N, lam=3e4)
    assert not np.any(res.ok)
    assert set(res.statuses) <= {"diverged", "not_settled"}
    assert np.all(np.isnan(res.masses))


def test_implausible_samples_are_masked():
    # a finite trajectory that visits z2 >= 0 is flagged per sample, not stopped
    y = np.full(8, 1e5)
    one = np.ones(8)
    z1, z2, fl = np.empty(8), np.empty(8), np.empty(8, np.int8)
    field = kernels.ObserverField(0 * one, 0 * one[:-1], 0 * one, 0 * one[:-1], 0 * one, 0 * one[:-1], -one, 1e-6)
    kernels.observe_cycle_rk4(y, np.zeros(0), field, kernels.ObserverSettings(0.0, 0.0, True, 150.0, 4000.0, 1e5),
                              1e5, 1e3, kernels.ObserverOutput(z1, z2, fl))
    assert np.all(fl == kernels.FLAG_IMPLAUSIBLE) and np.all(np.isfinite(z2))


def test_bad_grids_and_windows_rejected(motored):
    th, p, _, _ = motored
    with pytest.raises(ValueError, match="increasing"):
        hgo_estimate(th[::-1], p[::-1], SPEC, N)
    th2 = th.copy()
    th2[100] += 1e-4
    with pytest.raises(ValueError, match="uniformly"):
        hgo_estimate(th2, p, SPEC, N)
    short = th < np.radians(-60.0)
    with pytest.raises(ValueError, match="window not covered"):
        hgo_estimate(th[short], p[short], SPEC, N)
    late = th > np.radians(-120.0)
    with pytest.raises(ValueError, match="window not covered"):
        hgo_estimate(th[late], p[late], SPEC, N)
    with pytest.raises(ValueError, match="shape"):
        hgo_estimate(th, p[:-1], SPEC, N)
    with pytest.raises(ValueError, match="prior_temperature"):
        hgo_estimate(th, p, SPEC, N, prior_temperature=20.0)
    with pytest.raises(ValueError, match="window"):
        hgo_estimate(th, p, SPEC, N, window="intake")


# ----------------------------------------------------------------------------- kernels
def test_batch_kernel_equals_single_cycle_bit_for_bit(motored):
    th, p, _, _ = motored
    sl = (th >= IVC - 1e-12) & (th <= IGN + 1e-12)
    thw = th[sl]
    rng = np.random.default_rng(3)
    Y = np.ascontiguousarray(p[sl] * (1 + 1e-3 * rng.standard_normal((8, thw.size))))
    Y[5, 300] = np.nan
    d = np.radians(RES)
    args = (G, N, GAS.r, GAS.cv, HT.k1, HT.k0, HT.wall_temperature)
    cg = observer_coefficients(thw, *args)
    cm = observer_coefficients(thw[:-1] + 0.5 * d, *args)
    h = d / cg.omega
    lam = 2e4
    l1, l2 = lam * math.sqrt(2), lam**2
    T0 = 300.0 + 10 * np.arange(8)
    z10 = Y[:, 0].copy()
    z20 = cg.z2_scale[0] * Y[:, 0] * T0
    q = np.zeros((8, 0))
    out = [np.empty_like(Y), np.empty_like(Y), np.empty(Y.shape, np.int8)]
    field = kernels.ObserverField(cg.alpha, cm.alpha, cg.beta, cm.beta, cg.a2, cm.a2, cg.z2_scale, h)
    settings = kernels.ObserverSettings(l1, l2, True, 150.0, 4000.0, 1e5)
    kernels.observe_batch_rk4(Y, q, field, settings, z10, z20, kernels.ObserverOutput(*out))
    for c in range(8):
        o = [np.empty(thw.size), np.empty(thw.size), np.empty(thw.size, np.int8)]
        kernels.observe_cycle_rk4(Y[c], q[c], field, settings, z10[c], z20[c], kernels.ObserverOutput(*o))
        assert np.array_equal(o[0], out[0][c], equal_nan=True)
        assert np.array_equal(o[1], out[1][c], equal_nan=True)
        assert np.array_equal(o[2], out[2][c])
    assert np.all(out[2][5, 300:] == kernels.FLAG_BAD_INPUT)
    assert not np.any(out[2][5, :300] == kernels.FLAG_BAD_INPUT)


# ----------------------------------------------------------------------------- results
def test_settled_start_index():
    m = np.array([2.0, 1.5, 1.0, 1.02, 0.995, 1.0])
    assert settled_start_index(m, 0.01) == 4
    assert settled_start_index(m, 0.5) == 1
    valid = np.ones(6, bool)
    valid[4] = False
    assert settled_start_index(m, 0.01, valid) == 5
    valid[-1] = False
    assert settled_start_index(m, 0.01, valid) == 6


def test_result_types(motored):
    th, p, _, _ = motored
    P = np.tile(p, (2, 1))
    P[0, 500] = np.nan
    res = hgo_estimate(th, P, SPEC, N)
    assert isinstance(res, EstimateResult) and len(res) == 2
    rows = res.to_rows()
    assert rows[0]["status"] == "bad_input" and math.isnan(rows[0]["mass_kg"])
    assert rows[1]["status"] == "ok" and rows[1]["mass_kg"] == res.masses[1]
    assert res.status_counts()["ok"] == 1
    with pytest.raises(ValueError, match="NaN"):
        CycleEstimate(1e-4, math.nan, "diverged", math.nan, math.nan, (0.0, 1.0), "x")
    with pytest.raises(ValueError, match="status"):
        CycleEstimate(math.nan, math.nan, "fine", math.nan, math.nan, (0.0, 1.0), "x")


# ----------------------------------------------------------------------------- lane kernel
def _window_coefficients(thw, lam=2e4):
    d = np.radians(RES)
    args = (G, N, GAS.r, GAS.cv, HT.k1, HT.k0, HT.wall_temperature)
    cg = observer_coefficients(thw, *args)
    cm = observer_coefficients(thw[:-1] + 0.5 * d, *args)
    return cg, cm, d / cg.omega, lam * math.sqrt(2), lam**2


def _batch_vs_single(Y, q, T0, cg, cm, h, l1, l2, cubic):
    z10 = Y[:, 0].copy()
    z20 = cg.z2_scale[0] * np.where(np.isfinite(Y[:, 0]), Y[:, 0], 1e5) * T0
    field = kernels.ObserverField(cg.alpha, cm.alpha, cg.beta, cm.beta, cg.a2, cm.a2, cg.z2_scale, h)
    settings = kernels.ObserverSettings(l1, l2, cubic, 150.0, 4000.0, 1e5)
    out = [np.empty_like(Y), np.empty_like(Y), np.empty(Y.shape, np.int8)]
    kernels.observe_batch_rk4(Y, q, field, settings, z10, z20, kernels.ObserverOutput(*out))
    n = Y.shape[1]
    for c in range(Y.shape[0]):
        o = [np.empty(n), np.empty(n), np.empty(n, np.int8)]
        kernels.observe_cycle_rk4(Y[c], q[c], field, settings, z10[c], z20[c], kernels.ObserverOutput(*o))
        assert np.array_equal(o[0], out[0][c], equal_nan=True), c
        assert np.array_equal(o[1], out[1][c], equal_nan=True), c
        assert np.array_equal(o[2], out[2][c]), c
    return out[2]


@pytest.mark.parametrize("cubic", [True, False])
@pytest.mark.parametrize("with_q", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_lane_kernel_stops_and_divergence_per_lane(cubic, with_q):
    """observe_batch_rk4 advances 8 cycles per lane group: every lane must stop (bad
    input) and diverge at its own sample, bit for bit like the single-cycle kernel; 29
    cycles = 3 full groups and a partial one."""
    th, p, Q, _ = plant(q=with_q)
    end = EVO if with_q else IGN
    sl = (th >= IVC - 1e-12) & (th <= end + 1e-12)
    thw = th[sl]
    n = thw.size
    nc = 29
    rng = np.random.default_rng(11)
    Y = np.ascontiguousarray(p[sl] * (1 + 1e-4 * rng.standard_normal((nc, n))))
    # group 0: bad input at the first, second, ..., last samples (lanes stop at different i)
    for c, k in enumerate([0, 1, 2, 3, n // 2, n - 3, n - 2, n - 1]):
        Y[c, k] = np.nan if c % 2 else -1.0
    # group 1: divergence (1 Pa dropout) at a different angle in each lane, two lanes ok
    for c, a0 in zip(range(8, 14), [-120.0, -112.0, -104.0, -96.0, -88.0, -80.0]):
        Y[c, (thw > np.radians(a0)) & (thw < np.radians(a0 + 8.0))] = 1.0
    # group 2: a divergence then a bad input in the same lane, a bad input then a dropout
    Y[16, (thw > np.radians(-110.0)) & (thw < np.radians(-100.0))] = 1.0
    Y[16, n - 50] = np.nan
    Y[17, 200] = np.inf
    Y[17, (thw > np.radians(-90.0)) & (thw < np.radians(-80.0))] = 1.0
    # partial group (5 lanes): one stop, one divergence
    Y[25, 40] = 0.0
    Y[27, (thw > np.radians(-100.0)) & (thw < np.radians(-95.0))] = 1.0
    if with_q:
        q = np.ascontiguousarray(np.tile(Q[sl], (nc, 1)) * (1 + 0.05 * rng.random((nc, 1))))
        q[20, 900] = np.nan  # a non-finite heat-release rate stops that lane too
    else:
        q = np.zeros((nc, 0))
    T0 = 300.0 + 2.0 * np.arange(nc)
    cg, cm, h, l1, l2 = _window_coefficients(thw)
    flag = _batch_vs_single(Y, q, T0, cg, cm, h, l1, l2, cubic)
    first_div = [int(np.argmax(flag[c] == kernels.FLAG_DIVERGED)) for c in range(8, 14)]
    assert all(k > 0 for k in first_div) and len(set(first_div)) == 6  # diverged, each at its own sample
    assert flag[14, -1] == flag[15, -1] == kernels.FLAG_OK
    assert flag[16, -1] == kernels.FLAG_DIVERGED and flag[17, -1] == kernels.FLAG_BAD_INPUT
    assert np.all(flag[0] == kernels.FLAG_BAD_INPUT) and flag[7, -2] != kernels.FLAG_BAD_INPUT
    assert flag[25, 40] == kernels.FLAG_BAD_INPUT and flag[27, -1] == kernels.FLAG_DIVERGED
    if with_q:
        assert flag[20, 900] == kernels.FLAG_BAD_INPUT and flag[20, 899] != kernels.FLAG_BAD_INPUT


@pytest.mark.parametrize("nc", [1, 3, 8, 9])
def test_lane_kernel_small_batches(motored, nc):
    th, p, _, _ = motored
    thw = th[(th >= IVC - 1e-12) & (th <= IGN + 1e-12)]
    rng = np.random.default_rng(nc)
    P = p[(th >= IVC - 1e-12) & (th <= IGN + 1e-12)]
    Y = np.ascontiguousarray(P * (1 + 1e-3 * rng.standard_normal((nc, thw.size))))
    cg, cm, h, l1, l2 = _window_coefficients(thw)
    _batch_vs_single(Y, np.zeros((nc, 0)), np.full(nc, 330.0), cg, cm, h, l1, l2, True)
    # a window shorter than the cubic stencil (linear half steps), lanes of 2 and 3 samples
    Y3 = np.ascontiguousarray(Y[:, :3])
    Y3[0, 2] = np.nan
    cg3, cm3, h3, _, _ = _window_coefficients(thw[:3])
    _batch_vs_single(Y3, np.zeros((nc, 0)), np.full(nc, 330.0), cg3, cm3, h3, l1, l2, True)


# ----------------------------------------------------------------------------- reduction
def _reference_reduction(mass, band):
    """The settling rule and the settled mean/spread written with numpy, independently."""
    final = mass[-1]
    if not np.isfinite(final):
        return mass.size, math.nan, math.nan
    out = ~np.isfinite(mass) | (np.abs(mass - final) > band * abs(final))
    k = int(np.flatnonzero(out)[-1] + 1) if out.any() else 0
    return k, float(np.mean(mass[k:])), float(np.std(mass[k:]))


def test_compiled_reduction_equals_numpy_reduction_of_the_traces(motored):
    """The compiled per-cycle reduction (status, settled angle, mean, spread) agrees with a
    numpy reduction of the per-sample traces to 1e-12; keep_traces=False changes nothing."""
    th, p, _, _ = motored
    rng = np.random.default_rng(2)
    nc = 21
    P = p * (1 + 1e-5 * rng.standard_normal((nc, p.size)))
    P[3:6] = p * (1 + 3e-3 * rng.standard_normal((3, p.size)))  # not settled / diverged
    P[7, 1000] = np.nan
    P[9, (th > np.radians(-80.0)) & (th < np.radians(-72.0))] = 1.0
    expected = {
        "default": {"ok", "not_settled", "diverged", "bad_input"},
        "linear": {"ok", "bad_input"},
        "euler": {"not_settled", "diverged", "bad_input"},  # inaccurate (reproduction only)
        "long_span": {"not_settled", "bad_input"},
    }
    cases = {"default": {}, "linear": {"interpolation": "linear", "lam": 1e4}, "euler": {"scheme": "euler"},
             "long_span": {"min_settled": np.radians(120.0)}}
    for name, kw in cases.items():
        full = hgo_estimate(th, P, SPEC, N, keep_traces=True, **kw)
        lean = hgo_estimate(th, P, SPEC, N, keep_traces=False, **kw)
        assert lean.traces is None
        np.testing.assert_array_equal(full.masses, lean.masses)
        mass, thw = full.traces["mass"], full.traces["theta"]
        n_ok = 0
        for c, a in enumerate(full.cycles):
            if a.status not in ("ok", "not_settled"):
                assert math.isnan(a.mass)
                continue
            k, mu, sd = _reference_reduction(mass[c], 0.01)
            span_ok = k < thw.size and thw[-1] - thw[k] >= full.parameters["min_settled"] - 1e-12
            assert (a.status == "ok") == span_ok, (name, c)
            if a.status == "ok":
                n_ok += 1
                assert a.settled_angle == thw[k]
                assert a.mass == pytest.approx(mu, rel=1e-12, abs=0)
                assert a.diagnostics["settled_std"] == pytest.approx(sd, rel=1e-9, abs=1e-12 * mu)
        assert expected[name] <= set(full.statuses), (name, set(full.statuses))
        assert ("ok" in expected[name]) == (n_ok > 0), name


# ----------------------------------------------------------------------------- robust configuration
from enclosed_mass.models.description import Uncertainty  # noqa: E402
from enclosed_mass.estimators import OptionError, estimate, ideal_gas_estimate  # noqa: E402
from enclosed_mass.estimators.hgo import StreamingObserver  # noqa: E402
from enclosed_mass.estimators.hgo.robust import error_variance_factor, fuse_temperature, noise_lambda  # noqa: E402

EXACT = SPEC.replace(uncertainty=Uncertainty(compression_ratio=0.0, tdc_phase=0.0, cv_level=0.0,
                                             heat_transfer_scale=0.0, wall_temperature=0.0, pegging=0.0))
ROBUST_CYCLES = 60
ROBUST_SIGMA = 0.02e5  # [Pa]
PRIOR_STD = SPEC.uncertainty.temperature_ivc  # [K], the prior's std the robust observer uses


def robust(*args, **fields):
    return hgo_any_configuration(*args, configuration="robust", **fields)


@pytest.fixture(scope="module")
def noisy():
    """60 cycles of the observer's own model, 0.02 bar white noise, 0.2 deg, and per cycle an
    IVC-temperature prior drawn as truth + N(0, 15 K) (what the prior's std states)."""
    th, p, _, m_true = plant(res_deg=0.2)
    rng = np.random.default_rng(20261215)
    P = p[None, :] + ROBUST_SIGMA * rng.standard_normal((ROBUST_CYCLES, th.size))
    priors = T_IVC + PRIOR_STD * rng.standard_normal(ROBUST_CYCLES)
    return th, P, m_true, priors


@pytest.fixture(scope="module")
def noisy_result(noisy):
    th, P, _, priors = noisy
    return robust(th, P, EXACT, N, prior_temperature=priors)


def _bias_and_spread(rel, z):
    """Bias within 1.5 % and the median |z| of a normal (0.674) within 0.45..1.0: a 5 % bias or
    a standard error 2x too small (median |z| 1.35) or 2x too large (0.34) fails."""
    assert abs(np.mean(rel)) < 0.015, np.mean(rel)
    assert 0.45 < np.median(np.abs(z)) < 1.0, np.median(np.abs(z))


def test_error_variance_factor_solves_the_lyapunov_equation():
    # K0 = [sqrt 2, 1]: p12 = 1/2, p11 = 3/(2 sqrt 2), p22 = 1/(2 sqrt 2) (solved by hand)
    assert error_variance_factor() == pytest.approx(1 / (2 * math.sqrt(2)), rel=1e-10)
    with pytest.raises(ValueError, match="Hurwitz"):
        error_variance_factor([-1.0, 1.0])


def test_noise_lambda_follows_the_error_variance_and_its_limits():
    h, dur, res = np.radians(0.2) / (2 * np.pi * N / 60), 0.01, np.radians(0.2)
    lo = noise_lambda(1e9, 1e7, h, dur, N, res)  # huge noise: the settling limit
    assert lo == pytest.approx(5.0 * math.sqrt(2) / (0.5 * dur), rel=0.1)
    hi = noise_lambda(1e-6, 1e7, h, dur, N, res)  # no noise: the paper's default (within the quantisation)
    assert hi == pytest.approx(default_lambda(res, N), rel=0.1)
    # in between: relative scatter sqrt(lam^3 sigma^2 h P22)/z2 = 0.1, within the grid step (8 per octave)
    lam = noise_lambda(200.0, 1e6, h, dur, N, res)
    scatter = math.sqrt(lam**3 * 200.0**2 * h * error_variance_factor()) / 1e6
    assert 0.1 * 2 ** (-1.5 / 8) <= scatter <= 0.1 + 1e-9


def test_fuse_temperature_is_the_inverse_variance_mean():
    # equal errors: the midpoint, weight 1/2, Birge ratio |d| / sqrt(2) sigma
    t, w, s = fuse_temperature(360.0, 15.0, 330.0, 15.0)
    assert (t, w) == pytest.approx((345.0, 0.5)) and s == pytest.approx(30.0 / (15.0 * math.sqrt(2)))
    # errors 30 and 15 K: weight 15^2 / (15^2 + 30^2) = 0.2 on the observer
    t, w, _ = fuse_temperature(400.0, 30.0, 330.0, 15.0)
    assert w == pytest.approx(0.2) and t == pytest.approx(344.0)
    # an observer with nothing to say, or an exact prior: the prior, weight 0
    for args in ((math.nan, 10.0, 330.0, 15.0), (400.0, math.inf, 330.0, 15.0), (400.0, 5.0, 330.0, 0.0)):
        t, w, s = fuse_temperature(*args)
        assert t == 330.0 and w == 0.0 and math.isnan(s)


@pytest.mark.slow
def test_robust_on_its_own_model_honest_errors_where_the_paper_gives_none(noisy, noisy_result):
    th, P, m_true, _ = noisy
    assert not any(hgo_estimate(th, P[:5], EXACT, N).ok)  # the paper's configuration: no number
    res = noisy_result
    assert res.method == "hgo"
    assert np.all(res.ok), res.status_counts()
    rel = res.masses / m_true - 1
    z = (res.masses - m_true) / res.standard_errors
    _bias_and_spread(rel, z)
    assert not np.any((np.abs(rel) > 0.1) & (np.abs(z) > 3))  # no confident wrong number
    # on its own model with the description exact the observer carries most of the information
    w = np.array([c.diagnostics["observer_weight"] for c in res])
    share = np.array([c.diagnostics["data_information_share"] for c in res])
    assert np.median(w) > 0.5 and np.median(share) > 0.4
    c = res[0]
    assert c.diagnostics["sigma"] == pytest.approx(ROBUST_SIGMA, rel=0.15)
    assert c.settled_angle > IVC and c.temperature_ivc == pytest.approx(T_IVC, rel=0.05)
    # the observer's own temperature error is honest too (its z against the plant's temperature)
    t_obs = np.array([c.diagnostics["observer_temperature"] for c in res])
    s_obs = np.array([c.diagnostics["observer_temperature_std"] for c in res])
    assert 0.45 < np.median(np.abs(t_obs - T_IVC) / s_obs) < 1.0


@pytest.mark.slow
@pytest.mark.parametrize("se_factor,mass_factor", [(2.0, 1.0), (0.5, 1.0), (1.0, 1.05)])
def test_robust_check_catches_a_wrong_error_or_bias(noisy, noisy_result, se_factor, mass_factor):
    m_true = noisy[2]
    res = noisy_result
    m = res.masses * mass_factor
    with pytest.raises(AssertionError):
        _bias_and_spread(m / m_true - 1, (m - m_true) / (res.standard_errors * se_factor))


def _cr_plant(delta_cr, n, seed, sigma=0.01e5):
    g = dataclasses.replace(G, compression_ratio=G.compression_ratio + delta_cr)
    th = np.radians(-180.0 + 0.2 * np.arange(1801))
    closed = (th >= IVC - 1e-12) & (th <= EVO + 1e-12)
    sol = simulate_reduced(th[closed], 1.0e5, T_IVC, g, N, GAS.r, GAS.cv, HT.k1, HT.k0, HT.wall_temperature)
    p = np.full(th.size, 1.0e5)
    p[closed] = sol.pressure
    rng = np.random.default_rng(seed)
    return th, p[None, :] + sigma * rng.standard_normal((n, th.size)), sol.mass[0]


@pytest.mark.slow
def test_robust_without_observer_information_is_the_ideal_gas_value_at_the_prior():
    # plant CR 0.1 above the file's (a third of the declared 0.3): the observer alone reads an
    # implausible temperature, and with the declared uncertainty its weight is tiny, so the mass
    # is the ideal-gas value at the prior with the prior's error (the ideal-gas-ivc estimator,
    # an independent implementation, with the same prior, level uncertainty and gas constant)
    th, P, m_true = _cr_plant(0.1, 4, 3)
    res = robust(th, P, SPEC, N, prior_temperature=T_IVC)
    ig = ideal_gas_estimate(th, P, SPEC, N, prior_temperature=T_IVC, prior_temperature_std=PRIOR_STD,
                            residual_fraction=0.0, offset_std=SPEC.uncertainty.pegging)
    for c, g in zip(res, ig):
        d = c.diagnostics
        assert c.ok and not (250.0 <= d["observer_temperature"] <= 600.0)
        assert d["observer_weight"] < 0.01 and d["data_information_share"] < 0.05
        assert "prior-dominated" in c.message
        assert c.mass == pytest.approx(g.mass, rel=0.01)
        assert c.standard_error == pytest.approx(g.standard_error, rel=0.15)
        assert abs(c.mass - m_true) < 2.0 * c.standard_error
    # a declared-exact description makes the same observer precise, and its reading is the
    # wrong one: the fused temperature leaves the prior by more than 4 sigmas (a status), or the
    # disagreement widens the error; never a confident wrong number
    exact = robust(th, P, EXACT, N, prior_temperature=T_IVC)
    assert "implausible_temperature" in set(exact.statuses)
    for c in exact:
        if c.ok:
            assert abs(c.mass - m_true) < 3.0 * c.standard_error
        else:
            assert c.status == "implausible_temperature" and "observer reads" in c.message


def test_robust_prior_far_off_gives_a_status_or_flags_the_disagreement():
    # the prior 100 K (6.7 of its sigmas) too hot on the observer's own model, description exact:
    # where the observer is more precise than the prior the fused temperature leaves the prior by
    # more than 4 sigmas (a status); where it is not, it cannot overrule the prior, and the
    # disagreement is flagged and inflates the error (the Birge ratio)
    th, P, m_true = _cr_plant(0.0, 8, 11, sigma=0.02e5)
    res = robust(th, P, EXACT, N, prior_temperature=T_IVC + 100.0)
    assert set(res.statuses) <= {"ok", "implausible_temperature"}
    for c in res:
        d = c.diagnostics
        if d["observer_temperature_std"] < PRIOR_STD:
            assert c.status == "implausible_temperature" and "prior sigmas" in c.message, c
            assert "observer reads" in c.message
        if c.ok:
            assert d["birge_ratio"] > 1 and "disagree" in c.message
            # at least the prior's share of the temperature error, widened by the disagreement
            w = d["observer_weight"]
            assert c.standard_error >= d["birge_ratio"] * (1 - w) * PRIOR_STD / c.temperature_ivc * c.mass
    assert sum(not c.ok for c in res) >= len(res) // 2


@pytest.mark.slow
def test_robust_statuses_for_a_wrong_unit_and_bad_input(noisy):
    th, P, _, priors = noisy
    bad = P[:3].copy()
    bad[1, np.searchsorted(th, IVC) + 40] = np.nan
    res = robust(th, bad, EXACT, N, prior_temperature=priors[:3])
    assert list(res.statuses) == ["ok", "bad_input", "ok"]
    assert res[1].message and math.isnan(res[1].mass)
    one = robust(th, bad[:1], EXACT, N, prior_temperature=priors[:1])  # the other cycles are unaffected by the bad one
    assert one[0].mass == res[0].mass and one[0].standard_error == res[0].standard_error
    # bar read as 1/10 of the truth (a wrong unit): no number, a reason
    wrong = robust(th, P[:2] * 10.0, EXACT, N)
    assert all(c.status == "implausible_temperature" for c in wrong), wrong.statuses
    assert all("intake pressure" in c.message for c in wrong)


@pytest.mark.slow
def test_robust_drifting_mass_drops_the_observer_not_the_cycle():
    # the plant loses mass (a leak the observer's model does not have): its per-sample mass drifts,
    # its reading is not used, and the cycle gets the prior-only ideal-gas value, saying why
    th, p, _, m_true = plant(res_deg=0.2)
    closed = (th >= IVC - 1e-12) & (th <= EVO + 1e-12)
    leak = np.ones_like(p)
    leak[closed] = np.linspace(1.0, 0.95, closed.sum())  # 5 % of the pressure lost over the closed phase
    rng = np.random.default_rng(5)
    P = (p * leak)[None, :] + 0.005e5 * rng.standard_normal((4, th.size))
    res = robust(th, P, EXACT, N, prior_temperature=T_IVC)
    ig = ideal_gas_estimate(th, P, EXACT, N, prior_temperature=T_IVC, prior_temperature_std=PRIOR_STD,
                            residual_fraction=0.0, offset_std=0.0)
    for c, g in zip(res, ig):
        d = c.diagnostics
        assert c.ok and d["observer_weight"] == 0.0 and math.isnan(d["observer_temperature"])
        assert abs(d["drift"]) > 5 * d["drift_std"] and "drifts" in c.message and "prior-only" in c.message
        assert c.mass == pytest.approx(g.mass, rel=1e-3) and d["data_information_share"] == pytest.approx(0.0, abs=1e-9)
        assert abs(c.mass - m_true) < 2.0 * c.standard_error


@pytest.mark.slow
def test_robust_options_and_streaming_refusal(noisy):
    th, P = noisy[:2]
    with pytest.raises(OptionError, match="configuration"):
        hgo_any_configuration(th, P[:1], SPEC, N, configuration="fast")
    with pytest.raises(OptionError, match="scheme"):
        robust(th, P[:1], SPEC, N, scheme="euler")
    with pytest.raises(ValueError, match=r"unknown option.*'method'"):  # the integration is 'scheme' only
        hgo_any_configuration(th, P[:1], SPEC, N, configuration="paper", method="euler")
    with pytest.raises(ValueError, match="h\\*lambda"):
        robust(th, P[:1], SPEC, N, lam=1e7)
    with pytest.raises(ValueError, match="only configuration='paper'"):
        StreamingObserver(th, SPEC, N, configuration="robust")
    # the default of estimate(method="hgo") is the robust configuration; "paper" is one field away
    assert estimate((th, P[:2]), EXACT, N, method="hgo").method == "hgo"
    assert estimate((th, P[:2]), EXACT, N, method="hgo", configuration="paper").method == "hgo-rk4"


def test_paper_configuration_unchanged_in_reproduce():
    # reproduce runs the paper configuration: matched-plant error at IT ~0 (the paper's Fig. 3)
    from enclosed_mass.studies import reproduce as rp

    case = rp._CASE_BY_KEY["case1"]
    conf = next(c for c in rp.CONFIGURATIONS if c.key == rp.MATCHED)
    row, _ = rp._run_point(SPEC, case, conf, math.radians(0.5), None)
    assert abs(row["error_at_it_pct"]) < 0.5  # 0.16 % at 0.5 deg (0.1 deg: see test_reproduce)
    assert row["estimator"]["compression"]["status"] == "ok"
    assert row["h_lambda"] <= 0.5


# ----------------------------------------------------------------------------- numerical settings
from enclosed_mass.estimators.settings import DEFAULT_SETTINGS  # noqa: E402


def _settings(**fields):
    return dataclasses.replace(DEFAULT_SETTINGS, **fields)


@pytest.fixture(scope="module")
def two_noisy_cycles():
    th, p, _, _ = plant(res_deg=0.2)
    rng = np.random.default_rng(23)
    return th, p[None, :] + 0.02e5 * rng.standard_normal((2, th.size))


def test_robust_reads_its_tunables_from_the_options_settings(two_noisy_cycles):
    th, P = two_noisy_cycles

    def run(**fields):
        return robust(th, P, EXACT, N, prior_temperature=T_IVC, settings=_settings(**fields))

    # the defaults give the numbers of the module constants they replace (issue 23)
    base = run()
    np.testing.assert_allclose(base.masses, [2.927345596837724e-04, 2.9533972902605555e-04], rtol=1e-12)
    np.testing.assert_allclose(base.standard_errors, [5.857132764629274e-06, 1.176698234175303e-05], rtol=1e-9)
    assert base.parameters["lam"] == pytest.approx([1414.213562373095] * 2, rel=1e-12)  # the settling limit
    assert base.parameters["noise_replicates"] == 32 and "prior-dominated" in base[1].message
    # fewer replicates: another noise spread, hence another error and weight
    few = run(noise_replicates=8)
    assert few.parameters["noise_replicates"] == 8
    assert np.all(np.abs(few.standard_errors / base.standard_errors - 1) > 1e-4)
    # twice the burn-in doubles the smallest gain, here the one in use
    assert run(burn_in_time_constants=10.0).parameters["lam"] == pytest.approx([2828.42712474619] * 2, rel=1e-12)
    # the message's threshold and the drift rule
    assert not run(min_information_share=0.1)[1].message
    strict = run(misfit_drift=0.0, misfit_drift_sigmas=0.0)
    assert all(c.ok and c.diagnostics["observer_weight"] == 0.0 and "drifts" in c.message for c in strict)


def test_noise_lambda_and_the_step_limits_follow_the_settings():
    h, dur, res = np.radians(0.2) / (2 * np.pi * N / 60), 0.01, np.radians(0.2)
    base = noise_lambda(200.0, 1e6, h, dur, N, res)
    assert noise_lambda(200.0, 1e6, h, dur, N, res, settings=DEFAULT_SETTINGS) == base
    # lambda ~ target^(2/3): twice the scatter, 2^(2/3) the gain (within the quantisation step)
    wide = noise_lambda(200.0, 1e6, h, dur, N, res, settings=_settings(target_scatter=0.2))
    assert wide / base == pytest.approx(2 ** (2 / 3), rel=2 ** (1 / 8) - 1)
    fine = noise_lambda(200.0, 1e6, h, dur, N, res, settings=_settings(lambda_steps_per_octave=1000))
    assert base <= fine <= base * 2 ** (1 / 8) and math.log2(fine) * 1000 == pytest.approx(
        round(math.log2(fine) * 1000), abs=1e-6)
    # the default gain and the step limit: kappa omega, capped at max_step_lambda / h
    assert noise_lambda(1e-6, 1e7, h, dur, N, res, settings=_settings(default_lambda_per_rad=10.0)) <= (
        10.0 * 2 * np.pi * N / 60)
    th = np.radians(-180.0 + RES * np.arange(3601))
    default = StreamingObserver(th, SPEC, N)
    assert default.lam == pytest.approx(60.0 * 2 * np.pi * N / 60)
    assert StreamingObserver(th, SPEC, N, settings=_settings(default_lambda_per_rad=30.0)).lam == pytest.approx(
        default.lam / 2)
    capped = StreamingObserver(th, SPEC, N, settings=_settings(max_step_lambda=0.05))
    assert capped.step_lambda == pytest.approx(0.05)
    with pytest.raises(ValueError, match="exceeds 0.05"):
        StreamingObserver(th, SPEC, N, lam=default.lam, settings=_settings(max_step_lambda=0.05))


def test_the_divergence_bound_is_the_settings_diverged_temperature():
    # a burning cycle's observer reaches about 3400 K: within the default 1e5 K, beyond a 1000 K bound
    th, p, q, _ = plant(q=True)
    closed = (th >= IVC - 1e-12) & (th <= EVO + 1e-12)
    args = (G, N, GAS.r, GAS.cv, HT.k1, HT.k0, HT.wall_temperature, 300.0)
    lam = default_lambda(np.radians(RES), N)
    free = hgo_observe(th[closed], p[closed], *args, lam=lam, heat_release_rate=q[closed])
    assert np.nanmax(free.temperature) > 3000.0 and not np.any(free.flag == kernels.FLAG_DIVERGED)
    bounded = hgo_observe(th[closed], p[closed], *args, lam=lam, heat_release_rate=q[closed],
                          settings=_settings(diverged_temperature=1000.0))
    stop = int(np.argmax(bounded.flag[0] == kernels.FLAG_DIVERGED))
    assert stop > 0 and np.all(bounded.flag[0, stop:] == kernels.FLAG_DIVERGED)
    assert np.nanmax(bounded.temperature) <= 1000.0
