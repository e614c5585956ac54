"""The compiled Kalman-filter loops (estimators.kalman_kernels) on their own model.

On pressure the filters' own closed model produces (plus white noise, the IVC-temperature
prior drawn around the truth with its stated std), a filter whose covariance describes its
errors has normalised innovations of mean square 1 and end-of-window mass errors of
standard normal z: enough cycles that a 2x wrong standard deviation fails. The hand-written
Cholesky of the sigma points is checked against numpy's.
"""

import math

import numpy as np
import pytest

from enclosed_mass.models.closed_model import ModelParameters
from enclosed_mass.models.description import load_engine
from enclosed_mass.estimators import kalman_kernels as kk
from enclosed_mass.estimators.ekf import filter_model, filter_priors, kalman_setup, run_filter

SPEC = load_engine()
SPEED = 3000.0
THETA = np.arange(math.radians(-180.0), math.radians(180.0) + 1e-9, math.radians(0.5))
TRUTH = ModelParameters(mass=1.9e-4, temperature_ivc=330.0)
SIGMA = 5e3  # [Pa]
T_STD = 15.0  # [K]
N_CYCLES = 40


@pytest.fixture(scope="module")
def matched():
    _, _, _, model, k = kalman_setup(THETA, SPEC, SPEED, "compression")
    return model, k, model.pressure(TRUTH)


def run_cycles(kind, matched, seed=0):
    """z of the filtered end mass [-] and the normalised innovations of every cycle."""
    model, k, clean = matched
    rng = np.random.default_rng(seed)
    z, innov = [], []
    for _ in range(N_CYCLES):
        seg = clean + SIGMA * rng.standard_normal(clean.size)
        t_prior = TRUTH.temperature_ivc + T_STD * rng.standard_normal()
        code, xs, sd, e = run_filter(kind, seg, model, k.copy(), t_prior=t_prior, t_std=T_STD, sigma=SIGMA,
                                     offset_std=0.3e5, heat_std=0.0, q_temperature=0.02)
        assert code == 0
        z.append((xs[-1, kk.I_M] - TRUTH.mass) / sd[-1, kk.I_M])
        innov.append(e)
    return np.array(z), np.concatenate(innov)


def check_consistent(z, innov):
    """Raises AssertionError unless mean z^2 of the end mass is within 0.4-2.0 (40 cycles: a
    2x too small std gives about 4, a 2x too large 0.25), |mean z| < 0.6 and the innovations'
    mean square within 0.8-1.25."""
    assert 0.4 <= np.mean(z**2) <= 2.0, f"mean z^2 {np.mean(z**2):.3f}"
    assert abs(np.mean(z)) < 0.6, f"mean z {np.mean(z):.3f}"
    assert 0.8 <= np.mean(innov**2) <= 1.25, f"innovation mean square {np.mean(innov**2):.3f}"


@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_filter_covariance_is_consistent_on_its_own_model(kind, matched):
    z, innov = run_cycles(kind, matched)
    check_consistent(z, innov)
    for factor in (0.5, 2.0):  # a 2x wrong standard deviation fails the same check
        with pytest.raises(AssertionError):
            check_consistent(z / factor, innov)


def test_sigma_points_match_numpy_cholesky():
    rng = np.random.default_rng(1)
    a = rng.standard_normal((kk.NX, kk.NX))
    p = a @ a.T + 0.1 * np.eye(kk.NX)
    x = rng.standard_normal(kk.NX)
    spread = 3.0
    sig = np.empty((2 * kk.NX + 1, kk.NX))
    kk._sigma_points(x, p, spread, sig, np.empty((kk.NX, kk.NX)))
    # numpy's Cholesky factor of the permuted covariance, back in the state's order
    perm = np.array(kk._PIVOTS)
    low = np.zeros((kk.NX, kk.NX))
    low[perm] = np.linalg.cholesky(spread * p[np.ix_(perm, perm)])
    np.testing.assert_allclose(low @ low.T, spread * p, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(sig[0], x)
    np.testing.assert_allclose(sig[1:1 + kk.NX], x + low.T, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(sig[1 + kk.NX:], x - low.T, rtol=1e-12, atol=1e-12)
    # the last pair moves the offset alone (the UKF predicts it as the mean)
    for row in (kk.NX, 2 * kk.NX):
        moved = np.flatnonzero(sig[row] != x)
        assert moved.tolist() == [kk.I_OFFSET]
    # the sample covariance of the points is spread * P (weights 1/2 per pair)
    d = sig[1:] - x
    np.testing.assert_allclose(d.T @ d / 2, spread * p, rtol=1e-12, atol=1e-12)


def test_sigma_points_refuse_a_covariance_that_is_not_positive():
    p = np.diag([1.0, -1.0, 1.0, 1.0])
    with pytest.raises(np.linalg.LinAlgError):
        kk._sigma_points(np.zeros(kk.NX), p, 3.0, np.empty((2 * kk.NX + 1, kk.NX)), np.empty((kk.NX, kk.NX)))


@pytest.mark.parametrize("heat", [1.0, 3.5, 0.0])
def test_prediction_jacobian_matches_central_differences(matched, heat):
    # the EKF's transition row (tangent of the RK4 step) against central differences of the
    # RK4 step itself, along the compression window (early, mid and late samples)
    model, k, _ = matched
    woschni = float(k[kk.K_WOSCHNI_COEFFICIENT])
    fm = filter_model(model, k.copy())  # its k written
    lt, lm = math.log(TRUTH.temperature_ivc), math.log(TRUTH.mass)
    ref = kk.set_reference(fm.k, TRUTH.mass, TRUTH.temperature_ivc, fm.vol[0], fm.gf, fm.gb)
    F0 = np.zeros(kk.NX)
    for i in (0, fm.theta.size // 2, fm.theta.size - 2):
        args = (i, fm, ref, woschni)
        ln = kk._predict_log_temperature_jacobian(lt, lm, heat, *args, np.zeros(8), np.zeros(9), np.zeros((5, 3)), F0)
        assert ln == pytest.approx(kk._predict_log_temperature(lt, lm, heat, *args), abs=1e-13)
        for col, x in ((0, (lt, lm, heat)), (1, (lt, lm, heat)), (3, (lt, lm, heat))):
            j = {0: 0, 1: 1, 3: 2}[col]
            h = 1e-5
            up, down = list(x), list(x)
            up[j] += h
            down[j] -= h
            fd = (kk._predict_log_temperature(*up, *args) - kk._predict_log_temperature(*down, *args)) / (2 * h)
            assert F0[col] == pytest.approx(fd, rel=1e-6, abs=1e-9), (i, col)
        lt = ln  # the next sample's temperature along the window


def test_initial_state_is_the_ideal_gas_map(matched):
    """The compiled initial state: ln T, ln m from the ideal gas law at the first five
    samples, and P0 = J diag(sigma_T^2, sigma^2/5, sigma_dp^2, sigma_h^2) J^T with J the map's
    Jacobian (written out here with numpy); a known state has the vanishing std KNOWN_STD."""
    model, _, clean = matched
    x0, p0 = np.empty(kk.NX), np.empty((kk.NX, kk.NX))
    t0, dp = 335.0, 2e3
    kk.initial_state(clean, model.volume_ivc, model.r_ivc, filter_priors(t0, T_STD, SIGMA, 0.3e5, 0.0, 0.02), dp, 1.2,
                     x0, p0)
    pbar = float(np.mean(clean[:5]))
    m0 = (pbar - dp) * model.volume_ivc / (model.r_ivc * t0)
    np.testing.assert_allclose(x0, [math.log(t0), math.log(m0), dp, 1.2], rtol=1e-14)
    jac = np.eye(4)
    jac[0, 0], jac[1, 0], jac[1, 1], jac[1, 2] = 1 / t0, -1 / t0, 1 / (pbar - dp), -1 / (pbar - dp)
    ref = jac @ np.diag([T_STD**2, SIGMA**2 / 5, 0.3e5**2, kk.KNOWN_STD**2]) @ jac.T
    np.testing.assert_allclose(p0, ref, rtol=1e-12, atol=1e-30)
    # an offset start above the level: the mass from the level alone, the offset start dropped
    kk.initial_state(clean, model.volume_ivc, model.r_ivc, filter_priors(t0, T_STD, SIGMA, 0.3e5, 3.0, 0.02),
                     2 * pbar, 1.0, x0, p0)
    assert x0[kk.I_OFFSET] == 0.0 and x0[kk.I_M] == pytest.approx(math.log(pbar * model.volume_ivc /
                                                                         (model.r_ivc * t0)), rel=1e-14)


@pytest.mark.parametrize("kind", ["ekf", "ukf"])
@pytest.mark.parametrize("ekf_start", [False, True])
def test_compiled_passes_equal_the_passes_one_by_one(matched, kind, ekf_start):
    """filter_passes (one compiled call) gives exactly what its rule says, pass by pass: pass
    1 with the heat-transfer scale known at 1 (by the EKF with ``ekf_start``, the smoothed
    filters' rule, else by the filter itself), pass 2 by the filter itself with the scale free
    (std 3), started at pass 1's end offset and scale; the first pass's arrays are kept. A
    single pass is the filter's own."""
    from enclosed_mass.estimators.ekf import _filter_passes

    model, k, clean = matched
    seg = clean + SIGMA * np.random.default_rng(5).standard_normal(clean.size)
    common = dict(t_prior=320.0, t_std=T_STD, offset_std=0.3e5, q_temperature=0.02)
    fm, priors = filter_model(model, k), filter_priors(sigma=SIGMA, heat_std=3.0, **common)
    code, xs, sd, e, first = _filter_passes(kind, seg, fm, priors, 2, ekf_start=ekf_start)
    c1, x1, s1, e1 = run_filter("ekf" if ekf_start else kind, seg, model, k, sigma=SIGMA, heat_std=0.0, **common)
    c2, x2, s2, e2 = run_filter(kind, seg, model, k, sigma=SIGMA, heat_std=3.0, offset_start=x1[-1, kk.I_OFFSET],
                                heat_start=x1[-1, kk.I_HEAT], **common)
    assert code == c1 == c2 == 0
    for a, b in ((xs, x2), (sd, s2), (e, e2), (first[0], x1), (first[1], s1), (first[2], e1)):
        np.testing.assert_array_equal(a, b)
    assert x1[-1, kk.I_HEAT] == pytest.approx(1.0, abs=1e-5) and abs(x2[-1, kk.I_HEAT] - 1.0) > 1e-3
    code, xs, sd, e, first = _filter_passes(kind, seg, fm, priors, 1, ekf_start=ekf_start)
    c1, x1, s1, e1 = run_filter(kind, seg, model, k, sigma=SIGMA, heat_std=0.0, **common)
    assert code == c1 == 0
    for a, b in ((xs, x1), (sd, s1), (e, e1), (first[0], x1)):
        np.testing.assert_array_equal(a, b)
    # a bad sample ends the passes at once, with no first pass
    bad = seg.copy()
    bad[20] = math.nan
    code, *_, first = _filter_passes(kind, bad, fm, priors, 2)
    assert code == 1 and first is None


def test_innovation_statistics_equal_numpy():
    """The compiled innovation sums: the finite entries' count, mean square and
    uncertainty.correlation_time, as numpy gives them; none finite: count 0."""
    from enclosed_mass.estimators.noise import correlation_time

    rng = np.random.default_rng(3)
    for e in (rng.standard_normal(16), np.convolve(rng.standard_normal(400), np.ones(9), mode="same")):
        e[[2, 7]] = [math.nan, math.inf]
        n, ms, tau = kk.innovation_statistics(e)
        f = e[np.isfinite(e)]
        assert n == f.size
        assert ms == pytest.approx(float(f @ f) / f.size, rel=1e-14)
        assert tau == correlation_time(f)
    assert kk.innovation_statistics(np.full(5, math.nan))[0] == 0
