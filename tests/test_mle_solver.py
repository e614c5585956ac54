"""The compiled least-squares solver of the MLE against the scipy path, bounds, priors, status."""

import math

import numpy as np
import pytest

from enclosed_mass.models.closed_model import ModelParameters, closed_model
from enclosed_mass.estimators.bound import information_set
from enclosed_mass.estimators.mle import fit_cycle, mle_estimate
from enclosed_mass.estimators.mle_solver import STEP_TOL, solve_least_squares
from enclosed_mass.estimators.pipeline import UNKNOWNS, scaled_start

DEG = math.pi / 180
SIGMA = 0.05e5


@pytest.fixture(scope="module")
def plant(paper_engine):
    """Noisy traces of the closed model (its own truth; fits start elsewhere), 0.5 deg."""
    cb = paper_engine.combustion
    ivc, evo = paper_engine.valves.intake.closes, paper_engine.valves.exhaust.opens
    theta = np.linspace(ivc, evo, int(round((evo - ivc) / (0.5 * DEG))) + 1)
    truth = ModelParameters(mass=1.7e-4, temperature_ivc=335.0, offset=2e3, heat_transfer_scale=1.2,
                            heat_release=cb.lhv * 1.7e-4 / 15.5, ignition=cb.ignition + 2 * DEG,
                            duration=cb.duration * 1.1, wiebe_m=cb.wiebe_m)
    p = closed_model(paper_engine, 3000, theta).pressure(truth)
    rng = np.random.default_rng(11)
    return theta, p[None, :] + SIGMA * rng.standard_normal((6, theta.size)), truth


def _cold_start(spec, model, seg, fired):
    cb = spec.combustion
    m0 = model.mass_from_state(float(np.mean(seg[:5])), 340.0)
    q0 = cb.lhv * m0 * 0.95 / (1 + cb.afr_stoich * cb.air_fuel_equivalence) if fired else 0.0
    return ModelParameters(mass=m0, temperature_ivc=340.0, heat_release=q0, ignition=cb.ignition,
                           duration=cb.duration, wiebe_m=cb.wiebe_m)


def _compression_case(spec, plant, cycle):
    """Model, data and cold start of one cycle's compression window."""
    theta, p, _ = plant
    sel = theta <= spec.combustion.ignition + 1e-9
    model = closed_model(spec, 3000, theta[sel])
    seg = p[cycle, sel]
    return model, seg, _cold_start(spec, model, seg, False), information_set("offset+heat")


@pytest.mark.parametrize("window", ["compression", "closed"])
def test_compiled_solver_agrees_with_scipy(paper_engine, plant, window):
    theta, p, _ = plant
    end = paper_engine.combustion.ignition if window == "compression" else theta[-1]
    sel = theta <= end + 1e-9
    names = information_set("offset+heat" if window == "compression" else "closed-all")
    model = closed_model(paper_engine, 3000, theta[sel])
    for c in range(2):
        seg = p[c, sel]
        start = _cold_start(paper_engine, model, seg, window == "closed")
        kw = dict(prior_temperature=340.0, prior_temperature_std=15.0)
        fast, cov_f, res_f = fit_cycle(model, seg, start, names, SIGMA, **kw)
        ref, cov_r, res_r = fit_cycle(model, seg, start, names, SIGMA, solver="scipy", **kw)
        assert res_f.solver == "compiled" and res_f.status > 0 and res_r.solver == "scipy"
        se = np.sqrt(np.diag(cov_r))
        # the same optimum, to a small fraction of the standard error of every parameter
        assert np.all(np.abs(fast.vector(names) - ref.vector(names)) < 2e-3 * se)
        np.testing.assert_allclose(np.sqrt(np.diag(cov_f)), se, rtol=1e-3)
        # the returned model Jacobian is that of the optimum
        _, jac = model.pressure_and_jacobian(fast, names)
        np.testing.assert_allclose(res_f.model_jacobian, jac, rtol=1e-9, atol=1e-12 * np.abs(jac).max())


def test_bounds_are_respected_and_reported(paper_engine, plant):
    model, seg, start, names = _compression_case(paper_engine, plant, 0)
    x0 = start.vector(names)
    scale, lo, hi, _ = scaled_start(x0, tuple(names))
    # a box that excludes the optimum's heat-transfer scale (about 1.2): the fit ends on its edge
    hi[3] = 0.8 / scale[3]
    res = solve_least_squares(model, seg, x0 / scale, names, scale, lo, hi, SIGMA,
                              priors=[("temperature_ivc", 340.0, 15.0)], fixed=start)
    assert res.status > 0
    assert np.all(res.x >= lo) and np.all(res.x <= hi)
    assert res.x[3] == hi[3]


@pytest.mark.parametrize("cycle", [0, 1, 2])
def test_step_tolerance_stops_within_its_standard_errors(paper_engine, plant, cycle):
    """The default stop (the next Gauss-Newton step shorter than STEP_TOL standard errors) ends
    within STEP_TOL standard errors of every unknown of the fully converged fit (step_tol 0),
    in no more model evaluations."""
    model, seg, start, names = _compression_case(paper_engine, plant, cycle)
    x0 = start.vector(names)
    scale = np.array([max(abs(v), UNKNOWNS[n].typical) for v, n in zip(x0, names)])
    lo, hi = np.full(len(names), -np.inf), np.full(len(names), np.inf)
    kw = dict(priors=[("temperature_ivc", 340.0, 15.0)], fixed=start)
    fast = solve_least_squares(model, seg, x0 / scale, names, scale, lo, hi, SIGMA, **kw)
    full = solve_least_squares(model, seg, x0 / scale, names, scale, lo, hi, SIGMA, step_tol=0.0, **kw)
    assert fast.status > 0 and full.status > 0
    assert fast.nfev <= full.nfev
    se = np.sqrt(np.diag(np.linalg.inv(full.information())))  # scaled units
    assert np.all(np.abs(fast.x - full.x) < STEP_TOL * se)


def test_priors_enter_as_residual_rows(paper_engine, plant):
    model, seg, start, names = _compression_case(paper_engine, plant, 1)
    # a tight prior holds its parameter; a loose one leaves it to the data
    tight, cov_t, _ = fit_cycle(model, seg, start, names, SIGMA, prior_temperature=360.0, prior_temperature_std=0.01)
    assert tight.temperature_ivc == pytest.approx(360.0, abs=0.05)
    assert math.sqrt(cov_t[1, 1]) < 0.011
    fixed_mass, cov_m, _ = fit_cycle(model, seg, start, names, SIGMA, prior_temperature=340.0,
                                     prior_temperature_std=15.0, prior_mass=1.6e-4, prior_mass_std=1e-9)
    assert fixed_mass.mass == pytest.approx(1.6e-4, rel=1e-4)
    assert math.sqrt(cov_m[0, 0]) < 1.01e-9
    # each prior's information is on its own diagonal entry: the covariance shrinks
    loose, cov_l, _ = fit_cycle(model, seg, start, names, SIGMA, prior_temperature=340.0, prior_temperature_std=15.0)
    free, cov_0, _ = fit_cycle(model, seg, start, names, SIGMA)
    assert cov_l[0, 0] < cov_0[0, 0] and cov_l[1, 1] < cov_0[1, 1]


def test_status_and_fallback_when_not_converged(paper_engine, plant):
    theta, p, _ = plant
    model, seg, start, names = _compression_case(paper_engine, plant, 2)
    x0 = start.vector(names)
    scale = np.abs(x0) + 1.0
    res = solve_least_squares(model, seg, x0 / scale, names, scale, np.full(4, -1e9), np.full(4, 1e9), SIGMA,
                              max_nfev=2, fixed=start)
    assert res.status == 0 and res.nfev == 2 and "maximum" in res.message
    # a start where the model is not finite (negative temperature): status -1, no number
    bad = start.with_vector(["temperature_ivc"], [-50.0])
    res = solve_least_squares(model, seg, bad.vector(names) / scale, names, scale, np.full(4, -1e9),
                              np.full(4, 1e9), SIGMA, fixed=bad)
    assert res.status == -1 and not res.success
    # fit_cycle falls back to scipy when the compiled loop stops early, and says so
    _, _, res = fit_cycle(model, seg, start, names, SIGMA, prior_temperature=340.0, prior_temperature_std=15.0,
                          max_nfev=2)
    assert res.solver == "scipy" and res.status <= 0
    # mle_estimate turns a non-converged cycle into a status with a message, not a number
    out = mle_estimate(theta, p[:1], paper_engine, 3000.0, window="compression", max_nfev=2)
    assert out[0].status == "diverged" and "without converging" in out[0].message and math.isnan(out[0].mass)


def test_bad_input_is_refused(paper_engine, plant):
    model, seg, start, names = _compression_case(paper_engine, plant, 0)
    with pytest.raises(ValueError, match="shape"):
        fit_cycle(model, seg[:-1], start, names, SIGMA)
    nan = seg.copy()
    nan[10] = np.nan
    with pytest.raises(ValueError, match="finite"):
        fit_cycle(model, nan, start, names, SIGMA)
    with pytest.raises(ValueError, match="sigma"):
        fit_cycle(model, seg, start, names, 0.0)
    with pytest.raises(ValueError, match="names"):
        fit_cycle(model, seg, start, ("temperature_ivc", "mass"), SIGMA)
    with pytest.raises(ValueError, match="solver"):
        fit_cycle(model, seg, start, names, SIGMA, solver="newton")


@pytest.mark.parametrize("window", ["compression", "closed"])
def test_warm_starts_do_not_make_results_depend_on_cycle_order(paper_engine, plant, window):
    theta, p, _ = plant
    forward = mle_estimate(theta, p, paper_engine, 3000.0, window=window, sigma=SIGMA)
    backward = mle_estimate(theta, p[::-1], paper_engine, 3000.0, window=window, sigma=SIGMA)
    fits_f = [c.diagnostics.extras["mass"] for c in forward]
    fits_b = [c.diagnostics.extras["mass"] for c in backward][::-1]
    se = [c.diagnostics.extras["mass_std"] for c in forward]
    assert [c.status for c in forward] == [c.status for c in backward][::-1]
    # the same optimum to the solver's tolerance (a step of STEP_TOL standard errors), each order
    # within it of the converged one
    assert np.all(np.abs(np.array(fits_f) - fits_b) < 2 * STEP_TOL * np.array(se))
    assert all(c.diagnostics.extras["scipy_fallback"] == 0.0 for c in forward)


@pytest.mark.parametrize("names", [("mass", "temperature_ivc", "offset", "heat_transfer_scale"),
                                   ("mass", "temperature_ivc", "cv_scale"), ("temperature_ivc", "offset", "mass")])
def test_moment_normal_equations_equal_the_per_sample_sums(paper_engine, plant, names):
    """A motored fit's J^T J and J^T r from the node values (Hermite moments over 1/V) equal
    the sums over every sample of the dense Jacobian, and the Jacobian rebuilt from the node
    values is the dense one, on 0.1 deg data with RK4 nodes 3 deg apart (the MLE's set-up)."""
    from enclosed_mass.models.closed_model import NO_NODES, NODE_SHAPE, N_J, PARAMETER_NAMES, evaluate, node_jacobian
    from enclosed_mass.estimators import mle_solver as S
    ivc, ign = paper_engine.valves.intake.closes, paper_engine.combustion.ignition
    theta = np.linspace(ivc, ign, int(round((ign - ivc) / (0.1 * DEG))) + 1)
    model = closed_model(paper_engine, 3000, theta, integration_step=3 * DEG)
    at = ModelParameters(mass=1.65e-4, temperature_ivc=342.0, offset=-1.5e3, heat_transfer_scale=1.7, cv_scale=1.02)
    y = model.pressure(ModelParameters(mass=1.7e-4, temperature_ivc=335.0, offset=2e3)) + SIGMA * np.random.default_rng(
        5).standard_normal(theta.size)
    args = model.solver_arguments()
    x = at.vector(PARAMETER_NAMES)
    n, nn = theta.size, args[2].size
    p, t, jac = np.empty(n), np.empty(n), np.empty((n, N_J))
    evaluate(x, *args, True, p, t, jac, NO_NODES)
    p2, t2, node = np.empty(n), np.empty(n), np.empty((nn, *NODE_SHAPE))
    evaluate(x, *args, True, p2, t2, np.empty((1, N_J)), node)
    assert np.array_equal(p, p2) and np.array_equal(t, t2)
    rebuilt = np.empty((n, N_J))
    node_jacobian(args[0], args[1], args[2], node, t2, at.mass, args[9], args[10], args[11], rebuilt)
    assert np.array_equal(rebuilt, jac)
    cols = np.array([PARAMETER_NAMES.index(m) for m in names], dtype=np.int64)
    scale = np.array([max(abs(v), 1.0) for v in at.vector(names)])
    u = at.vector(names) / scale
    jm = np.empty((n, len(names)))
    S._names_jacobian(cols, jac, jm)
    pr_idx, pr_mean, pr_std = np.array([names.index("temperature_ivc")]), np.array([340.0]), np.array([15.0])
    a_ref, g_ref, a, g = (np.empty((len(names), len(names))), np.empty(len(names)),
                          np.empty((len(names), len(names))), np.empty(len(names)))
    S._normal_equations(u, scale, y, SIGMA, p, jm, pr_idx, pr_mean, pr_std, a_ref, g_ref)
    r_gas = model.r_ivc
    setup = S._moment_setup(args[0], args[1], args[2], True)
    S._moment_normal_equations(u, scale, cols, x.copy(), y, SIGMA, p2, node, args[0], args[2], r_gas, setup, pr_idx,
                               pr_mean, pr_std, a, g)
    np.testing.assert_allclose(a, a_ref, rtol=1e-10, atol=1e-12 * np.abs(a_ref).max())
    np.testing.assert_allclose(g, g_ref, rtol=1e-9, atol=1e-10 * np.abs(g_ref).max())
    assert not np.allclose(g, 0.0)  # away from the optimum: the gradient is not trivial


def test_motored_fit_equals_the_per_sample_fit(paper_engine, plant, monkeypatch):
    """The MLE's compression fit with the moment normal equations ends where the same fit with
    the per-sample Jacobian ends (to rounding), with the same outputs."""
    from enclosed_mass.estimators import mle_solver as S
    model, seg, start, names = _compression_case(paper_engine, plant, 0)
    assert S._motored(model, names, start)
    scale = np.array([max(abs(v), 1.0) for v in start.vector(names)])
    kw = dict(priors=[("temperature_ivc", 340.0, 15.0)], fixed=start)
    lo, hi = np.full(len(names), -np.inf), np.full(len(names), np.inf)
    fast = solve_least_squares(model, seg, start.vector(names) / scale, names, scale, lo, hi, SIGMA, **kw)
    monkeypatch.setattr(S, "_motored", lambda *a: False)
    ref = solve_least_squares(model, seg, start.vector(names) / scale, names, scale, lo, hi, SIGMA, **kw)
    assert fast.status > 0 and ref.status > 0
    np.testing.assert_allclose(fast.x, ref.x, rtol=1e-9)
    for f in ("jac", "model_jacobian", "model_pressure", "parameter_jacobian"):
        np.testing.assert_allclose(getattr(fast, f), getattr(ref, f), rtol=1e-7, atol=1e-9 * np.abs(getattr(ref, f)).max())
