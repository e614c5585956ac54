"""The error budget (estimators.uncertainty) and its use in the MLE, on the virtual engine's
closed phase (enclosed_mass.models.virtual_engine.closed_phase, LSODA) with plants that differ from the
estimator's engine file by draws of the declared uncertainties."""

import dataclasses
import math

import numpy as np
import pytest
from helpers import fits_own_diagnostics

from enclosed_mass.models import virtual_engine as E
from enclosed_mass.models.description import Uncertainty
from enclosed_mass.estimators.base import STATUSES, CycleEstimate
from enclosed_mass.estimators.mle import mle_estimate
from enclosed_mass.estimators.noise import assess_noise
from enclosed_mass.estimators.settings import DEFAULT_SETTINGS
from enclosed_mass.estimators.uncertainty import (TEMPERATURE_BAND, data_information_share, inflated_covariance,
                                                  mass_shift, temperature_plausible)

DEG = math.pi / 180
RES = 0.5 * DEG
END = -20 * DEG
T_PRIOR = 340.0
# declared sizes of issue 8 (CR 0.5, TDC 0.5 deg, wall 50 K); cv 3 %; a tight 5 K prior so
# that the description terms dominate the error (a dropped or halved budget then shows)
UNC = Uncertainty(compression_ratio=0.5, tdc_phase=0.5 * DEG, cv_level=0.03, heat_transfer_scale=0.3,
                  wall_temperature=50.0, temperature_ivc=5.0, pegging=0.1e5)


@pytest.fixture(scope="module")
def setup(paper_engine):
    spec = paper_engine.replace(uncertainty=UNC)
    ivc = spec.valves.intake.closes
    v = spec.valves
    # the plant's closed phase starts before the estimator's IVC so that a phase error keeps data at IVC
    wide = spec.replace(valves=dataclasses.replace(v, intake=dataclasses.replace(v.intake, closes=ivc - 3 * DEG)))
    theta_true = np.arange(ivc - 2 * DEG, END + 1e-9, RES)
    grid = np.arange(ivc - 1 * DEG, END + 1e-9, RES)
    return spec, wide, theta_true, grid


def _plant_trace(setup, rng, *, cr=0.0, cv=0.0, wall=0.0, phase=0.0, t_ivc=T_PRIOR, heat_transfer="woschni"):
    spec, wide, theta_true, grid = setup
    plant = wide.replace(
        geometry=dataclasses.replace(spec.geometry, compression_ratio=spec.geometry.compression_ratio + cr),
        gas=dataclasses.replace(spec.gas, cv=spec.gas.cv * (1 + cv)),
        heat_transfer=dataclasses.replace(spec.heat_transfer, wall_temperature=spec.heat_transfer.wall_temperature
                                          + wall))
    out = E.closed_phase(plant, 3000.0, theta_true, 0.9e5, t_ivc, residual_fraction=0.05, gas="constant",
                         heat_transfer=heat_transfer)
    # the data's angle labels are off by the phase error
    return np.interp(grid, theta_true - phase, out["pressure"]), float(out["mass"][0])


def _mle(setup, p, **kw):
    spec, _, _, grid = setup
    kw.setdefault("prior_temperature", T_PRIOR)
    kw.setdefault("prior_temperature_std", UNC.temperature_ivc)
    return mle_estimate(grid, p, spec, 3000.0, window=(spec.valves.intake.closes, END), gas="constant",
                        residual_fraction=0.05, **kw)


def test_budget_covers_declared_description_errors(setup):
    """100 plants, each off by one draw of every declared uncertainty, 2 noise cycles each:
    the total standard error covers (95 % interval 85-99 %, z RMS 0.7-1.3); the noise-only
    standard error (budget dropped) and a halved budget do not."""
    rng = np.random.default_rng(11)
    z_total, z_noise, z_half, statuses = [], [], [], []
    for _ in range(100):
        p, m = _plant_trace(setup, rng, cr=UNC.compression_ratio * rng.standard_normal(),
                            cv=UNC.cv_level * rng.standard_normal(), wall=UNC.wall_temperature * rng.standard_normal(),
                            phase=UNC.tdc_phase * rng.standard_normal(),
                            t_ivc=T_PRIOR + UNC.temperature_ivc * rng.standard_normal())
        noisy = p[None, :] + 0.05e5 * rng.standard_normal((2, p.size)) + 0.1e5 * rng.standard_normal()
        for c in _mle(setup, noisy):
            d = c.diagnostics
            statuses.append(c.status)
            if "standard_error_total" not in d:
                continue
            # the reported estimate (the fit's joint posterior, or the prior-only one where the
            # fit adds nothing) against its standard error; the fixed-description fit against
            # its noise-only and halved budgets (the mutations)
            if c.ok:
                z_total.append((c.mass - m) / c.standard_error)
                if d["estimate_source"] == "mle":  # an ok fit carries its total standard error
                    assert c.standard_error == pytest.approx(d["standard_error_total"])
            err = d["fit_mass"] - m
            terms = sum(v**2 for k, v in d.items() if k.startswith("budget_"))
            z_noise.append(err / d["standard_error_noise"])
            z_half.append(err / math.sqrt(d["standard_error_noise"] ** 2 + terms / 4))
    z_total, z_noise, z_half = map(np.array, (z_total, z_noise, z_half))
    assert len(z_total) >= 190
    assert statuses.count("ok") >= 150, {s: statuses.count(s) for s in set(statuses)}
    cover = np.mean(np.abs(z_total) < 1.96)
    assert 0.85 <= cover <= 0.99, cover
    assert 0.7 <= np.sqrt(np.mean(z_total**2)) <= 1.3
    assert np.mean(np.abs(z_noise) < 1.96) < 0.7
    assert np.mean(np.abs(z_half) < 1.96) < 0.85


def test_no_confident_wrong_number_on_model_mismatch(setup):
    """Wrong heat-transfer law (the reduced eq. 8 law against Woschni) and blow-by (a leak at
    a rate proportional to the pressure, 3-20 % of the charge by the window end): each cycle
    covers within 3 standard errors or is not ok; the large leaks are seen."""
    rng = np.random.default_rng(5)
    p_red, m = _plant_trace(setup, rng, heat_transfer="reduced")
    p_woschni, _ = _plant_trace(setup, rng)
    traces = [p_red] + [p_woschni * (1 - np.cumsum(p_woschni) / np.sum(p_woschni) * f) for f in (0.03, 0.1, 0.2)]
    counts = {}
    for p in traces:
        for sigma in (0.05e5, 0.005e5):
            noisy = p[None, :] + sigma * rng.standard_normal((3, p.size))
            for c in _mle(setup, noisy):
                counts[c.status] = counts.get(c.status, 0) + 1
                if c.ok:
                    assert abs(c.mass - m) <= 3 * c.standard_error, (c.mass / m - 1, c.standard_error / m)
    assert counts.get("ok", 0) >= 12 and counts.get("ok", 0) < 24, counts


def test_implausible_temperature_for_wrong_pressure_scale_and_prior(setup):
    rng = np.random.default_rng(2)
    p, m = _plant_trace(setup, rng)
    noisy = p[None, :] + 0.05e5 * rng.standard_normal((2, p.size))
    # MPa read as bar: 10x low; the fit alone reads it as a tenth of the mass at a normal temperature
    res = _mle(setup, noisy * 0.1)
    assert list(res.statuses) == ["implausible_temperature"] * 2
    assert "intake pressure" in res[0].message
    assert all(math.isnan(c.mass) for c in res)
    # bar passed as Pa: never a number
    assert not np.any(_mle(setup, noisy * 1e-5).ok)
    res = _mle(setup, noisy, prior_temperature=700.0, prior_temperature_std=15.0)
    assert list(res.statuses) == ["implausible_temperature"] * 2
    assert "outside the physical band" in res[0].message
    ok = _mle(setup, noisy)
    assert list(ok.statuses) == ["ok", "ok"]


def test_filtered_data_are_flagged_and_covered(setup):
    rng = np.random.default_rng(3)
    smooth = 1e5 * (1 + np.sin(np.linspace(0, 3, 600)))
    white = assess_noise(smooth + 300.0 * rng.standard_normal(600))
    assert not white.filtered
    assert white.sigma == pytest.approx(300.0, rel=0.12)
    assert white.difference_lag1 == pytest.approx(-2 / 3, abs=0.08)
    filtered = assess_noise(smooth + np.convolve(300.0 * rng.standard_normal(604), np.ones(5) / 5, mode="valid"))
    assert filtered.filtered and filtered.correlation_time > 1.6
    # 0.5 deg data interpolated to a finer grid
    fine = np.interp(np.arange(0, 600, 0.4), np.arange(600), smooth + 300.0 * rng.standard_normal(600))
    assert assess_noise(fine).filtered
    # through the MLE: 5-point moving averages of noisy traces are flagged, and never confidently wrong
    p, m = _plant_trace(setup, rng)
    noisy = p[None, :] + 0.1e5 * rng.standard_normal((8, p.size))
    smoothed = noisy.copy()
    smoothed[:, 2:-2] = np.array([np.convolve(x, np.ones(5) / 5, mode="valid") for x in noisy])
    res = _mle(setup, smoothed)
    for c in res:
        assert c.diagnostics["filtered"], c.diagnostics["difference_lag1"]
        if c.ok:
            assert abs(c.mass - m) <= 3 * c.standard_error
            assert c.standard_error > c.diagnostics["standard_error_fisher"]


def test_prior_dominated_fit_is_kept_and_said(setup):
    """When the data add little (huge declared cv and CR uncertainty), the fit (prior and fitted
    pegging offset included) is kept, the message says it is prior-dominated with the share, and
    it covers; the ideal-gas value pegged with the fitted offset is in the diagnostics."""
    rng = np.random.default_rng(4)
    p, m = _plant_trace(setup, rng)
    noisy = p[None, :] + 0.05e5 * rng.standard_normal((2, p.size)) + 0.1e5
    # huge heat-transfer and cv uncertainty: the compression shape says nothing about the mass
    spec = setup[0].replace(uncertainty=dataclasses.replace(UNC, cv_level=0.2, compression_ratio=3.0))
    res = mle_estimate(setup[3], noisy, spec, 3000.0, window=(spec.valves.intake.closes, END), gas="constant",
                       residual_fraction=0.05, prior_temperature=T_PRIOR, prior_temperature_std=5.0)
    for c in res:
        d = c.diagnostics
        # never worse than the prior: where the fit's error reaches the prior-only one, the result
        # is the prior-only estimate, said so, with the fit's figures in the message
        assert c.ok and d["data_information_share"] < 0.2
        if d["estimate_source"] == "prior-only":
            assert c.message.startswith("prior-only: the fit adds nothing") and " mg against " in c.message
            assert c.standard_error <= d["standard_error_total"]
        else:
            assert d["estimate_source"] == "mle" and "prior-dominated" in c.message
            assert "information share" in c.message
        assert abs(c.mass - m) < 3 * c.standard_error
        # the pegged ideal-gas value removes the 0.1 bar offset the fit found (unpegged: +11 %)
        assert abs(d["pegged_ideal_gas_mass"] / m - 1) < 0.05
    normal = _mle(setup, noisy)
    assert all(c.diagnostics["data_information_share"] > 0.2 and "prior-dominated" not in c.message
               for c in normal)


@pytest.mark.slow
def test_mass_shift_matches_a_refit(setup):
    """The linearised shift of a linear least-squares problem equals the refit exactly."""
    rng = np.random.default_rng(0)
    j = rng.standard_normal((200, 3))
    beta = np.array([1.0, -2.0, 0.5])
    dp = rng.standard_normal(200) * 0.01
    y = j @ beta
    shift = mass_shift(j, dp, 0.1)
    refit = np.linalg.lstsq(j, y + dp, rcond=None)[0] - beta
    np.testing.assert_allclose(shift, refit, rtol=1e-8, atol=1e-12)
    # a prior pulls the shift toward zero; the sandwich with f = 1 is the plain inverse
    prior = np.array([1e4, 0, 0])
    assert abs(mass_shift(j, dp, 0.1, prior)[0]) < abs(shift[0])
    f = j.T @ j / 0.01 + np.diag(prior)
    np.testing.assert_allclose(inflated_covariance(j, 0.1, 1.0, prior), np.linalg.inv(f), rtol=1e-8)
    # f = 2 doubles the data's standard error when there is no prior
    np.testing.assert_allclose(inflated_covariance(j, 0.1, 2.0), 4 * np.linalg.inv(j.T @ j / 0.01), rtol=1e-8)


def test_small_pieces():
    assert temperature_plausible(340.0, 340.0, 15.0)[0]
    assert not temperature_plausible(TEMPERATURE_BAND[1] + 1)[0]
    assert not temperature_plausible(420.0, 340.0, 15.0)[0]
    assert not temperature_plausible(340.0, pressure_ivc=0.05e5, intake_pressure=1e5)[0]
    assert data_information_share(1.0, 2.0) == pytest.approx(0.75)
    assert data_information_share(3.0, 2.0) == 0.0
    assert {"model_misfit", "implausible_temperature"} <= set(STATUSES)
    CycleEstimate(math.nan, math.nan, "model_misfit", math.nan, math.nan, (0.0, 1.0), "mle")
    with pytest.raises(ValueError):
        CycleEstimate(1.0, 0.1, "model_misfit", 300.0, 0.0, (0.0, 1.0), "mle")


def _reference_terms(spec, grid, fit, names, sigma, prior_std, unc):
    """The description terms [kg] of a fit computed the straightforward way, independently of the
    budget's code: every-sample models built here, half differences of the perturbed models'
    pressures (compression ratio, TDC phase, wall temperature: at the heat-transfer scale
    clipped to the declared 1 +- its uncertainty), sigma_q times a central
    difference for the model's own parameters (cv, heat transfer, offset), a central-difference
    Jacobian and a plain linear solve of the normal equations, taken at the fitted IVC
    temperature +- its standard error at the same pressure level (m T fixed)."""
    from enclosed_mass.models.closed_model import closed_model

    def model(s, th=grid):
        return closed_model(s, 3000.0, th, gas="constant", residual_fraction=0.05)

    g, ht, v = spec.geometry, spec.heat_transfer, spec.valves
    nominal = model(spec)
    wide = spec.replace(valves=dataclasses.replace(v, intake=dataclasses.replace(v.intake, closes=v.intake.closes - 0.05),
                                                   exhaust=dataclasses.replace(v.exhaust, opens=v.exhaust.opens + 0.05)))
    pairs = {
        "compression_ratio": [model(spec.replace(geometry=dataclasses.replace(
            g, compression_ratio=g.compression_ratio + s * unc.compression_ratio))) for s in (1, -1)],
        "tdc_phase": [model(wide, grid + s * unc.tdc_phase) for s in (1, -1)],
        "wall_temperature": [model(spec.replace(heat_transfer=dataclasses.replace(
            ht, wall_temperature=ht.wall_temperature + s * unc.wall_temperature))) for s in (1, -1)],
    }
    steps = {"cv_level": ("cv_scale", unc.cv_level, True), "heat_transfer_scale":
             ("heat_transfer_scale", unc.heat_transfer_scale, True), "pegging": ("offset", unc.pegging, False)}

    def at(point):
        def pressure(**change):
            return nominal.pressure(dataclasses.replace(point, **change))
        cols = []
        for n in names:  # central differences, relative step 1e-6 (offset 1 Pa)
            x = getattr(point, n)
            h = 1.0 if n == "offset" else 1e-6 * abs(x)
            cols.append((pressure(**{n: x + h}) - pressure(**{n: x - h})) / (2 * h))
        j = np.column_stack(cols)
        f = j.T @ j / sigma**2
        f[1, 1] += prior_std**-2
        out = {}
        for key, (up, down) in pairs.items():
            where = point
            if key == "wall_temperature":  # h A dT_w at the declared heat-transfer level 1 +- its uncertainty
                where = dataclasses.replace(point, heat_transfer_scale=float(np.clip(
                    point.heat_transfer_scale, max(0.05, 1 - unc.heat_transfer_scale), 1 + unc.heat_transfer_scale)))
            dp = 0.5 * (up.pressure(where) - down.pressure(where))
            out[key] = abs(np.linalg.solve(f, j.T @ dp / sigma**2)[0])
        for key, (attr, s, rel) in steps.items():
            if attr in names:
                out[key] = 0.0
                continue
            x = getattr(point, attr)
            step = s * x if rel else s
            h = 1.0 if attr == "offset" else 1e-6 * abs(x)  # sigma_q dp/dq, the linearised change
            dp = step * (pressure(**{attr: x + h}) - pressure(**{attr: x - h})) / (2 * h)
            out[key] = abs(np.linalg.solve(f, j.T @ dp / sigma**2)[0])
        return out

    return at, fit.temperature_ivc


@pytest.mark.parametrize("unknowns", ["offset+heat", ("offset",), ("heat_transfer_scale",)])
def test_budget_terms_equal_a_straightforward_reference(setup, unknowns):
    """The compiled budget (coarser motored models checked at each fit, the parameters' terms
    from the exact sensitivities, everything in one call) gives the terms of the plain
    computation to 1e-3 relative: through the MLE, through apply_error_budget without prebuilt
    models (as the Kalman filters call it), and with a budget step so coarse that the per-fit
    check must refine it."""
    from enclosed_mass.models.closed_model import ModelParameters
    from enclosed_mass.estimators import mle
    from enclosed_mass.estimators.base import MleDiagnostics
    from enclosed_mass.estimators.uncertainty import apply_error_budget

    spec, _, _, grid = setup
    rng = np.random.default_rng(21)
    p, _ = _plant_trace(setup, rng, cr=0.2, wall=20.0)
    noisy = p[None, :] + 0.05e5 * rng.standard_normal((1, p.size))
    names = list(mle.information_set(unknowns))
    c = _mle(setup, noisy, sigma=0.05e5, unknowns=unknowns)[0]
    d = fits_own_diagnostics(c.diagnostics)
    assert "budget_compression_ratio" in d, c.message
    fit = ModelParameters(mass=d["mass"], temperature_ivc=d["temperature_ivc"], offset=d.get("offset", 0.0),
                          heat_transfer_scale=d.get("heat_transfer_scale", 1.0))
    window = (spec.valves.intake.closes, END)  # the fit's (a prior-only result has the ideal gas law's)
    inside = (grid >= window[0] - 1e-9) & (grid <= window[1] + 1e-9)  # the fitted samples
    th, seg = grid[inside], noisy[0, inside]
    at, t = _reference_terms(spec, th, fit, names, 0.05e5, UNC.temperature_ivc, UNC)
    reference = at(fit)
    t_se = d["temperature_ivc_std"]
    for dt in (-t_se, t_se):
        alt = dataclasses.replace(fit, temperature_ivc=t + dt, mass=fit.mass * t / (t + dt))
        for k, v in at(alt).items():
            reference[k] = max(reference[k], v * fit.mass / alt.mass)
    counted = [k for k, v in reference.items() if v > 0]
    assert {"compression_ratio", "tdc_phase", "wall_temperature"} <= set(counted)
    assert ("cv_level" in counted) and (("pegging" in counted) == ("offset" not in names))

    def check(diag):
        for k, v in reference.items():
            assert diag[f"budget_{k}"] == pytest.approx(v, rel=1e-4, abs=1e-9 * fit.mass), (k, diag[f"budget_{k}"] / v - 1)
        assert diag["standard_error_consider"] == pytest.approx(math.sqrt(
            diag["standard_error_noise"] ** 2 + sum(diag[f"budget_{k}"] ** 2 for k in reference)))
        # the joint posterior never reports more than the fixed-description (consider) error, and
        # where it is rejected it adds the two estimates' disagreement to it
        extra = (diag["model_error_disagreement"] ** 2 + diag["budget_intake_level"] ** 2
                 + diag["model_error_window"] ** 2)
        assert diag["standard_error_total"] <= math.sqrt(diag["standard_error_consider"] ** 2 + extra) * (1 + 1e-9)

    check(d)
    # without prebuilt models, at the fit's own (every-sample here) model and Jacobian
    from enclosed_mass.models.closed_model import closed_model
    model = closed_model(spec, 3000.0, th, gas="constant", residual_fraction=0.05)
    est = apply_error_budget(
        spec=spec, speed_rpm=3000.0, theta=th, pressure=seg, model=model, fit=fit, names=names,
        sigma=0.05e5, mass_standard_error=d["standard_error_fisher"], diagnostics=MleDiagnostics(
            sigma=0.05e5, residual_rms=0.0, nfev=1, optimizer_status=1, extras=dict(d.items())), window=window,
        method="mle", prior_temperature=T_PRIOR, prior_temperature_std=UNC.temperature_ivc, prior_mass_std=None,
        noise_pressure=seg)
    check(est.diagnostics)
    # a budget step of 40 deg fails the check at every fit and is halved until it passes
    coarse = dataclasses.replace(DEFAULT_SETTINGS, budget_integration_step=math.radians(40.0))
    check(fits_own_diagnostics(_mle(setup, noisy, sigma=0.05e5, unknowns=unknowns, settings=coarse)[0].diagnostics))




def test_noise_term_taken_at_the_colder_end_with_the_fits_priors(setup):
    """With ``fit_prior_information`` the noise-and-prior term is the larger of the fit's and
    the Fisher standard error at T - SE (m T fixed) with those priors: an independent numpy
    reference at that point (every-sample model, its exact Jacobian, pinv of the information)
    gives it to 1e-3 (the budget's Jacobian there is its coarser nominal's); without the
    argument the fit's own term is kept."""
    from enclosed_mass.models.closed_model import ModelParameters, closed_model
    from enclosed_mass.estimators.base import MleDiagnostics
    from enclosed_mass.estimators.uncertainty import apply_error_budget

    spec, _, _, grid = setup
    rng = np.random.default_rng(8)
    p, _ = _plant_trace(setup, rng)
    noisy = p + 0.05e5 * rng.standard_normal(p.size)
    c = _mle(setup, noisy[None, :], sigma=0.05e5, unknowns="offset+heat")[0]
    d = c.diagnostics
    names = ["mass", "temperature_ivc", "offset", "heat_transfer_scale"]
    fit = ModelParameters(mass=d["mass"], temperature_ivc=d["temperature_ivc"], offset=d["offset"],
                          heat_transfer_scale=d["heat_transfer_scale"])
    inside = (grid >= c.window[0] - 1e-9) & (grid <= c.window[1] + 1e-9)
    th, seg = grid[inside], noisy[inside]
    model = closed_model(spec, 3000.0, th, gas="constant", residual_fraction=0.05)
    prior = np.array([0.0, UNC.temperature_ivc**-2, (0.3e5) ** -2, 0.0])
    t_se = d["temperature_ivc_std"]
    cold = ModelParameters(mass=fit.mass * fit.temperature_ivc / (fit.temperature_ivc - t_se),
                           temperature_ivc=fit.temperature_ivc - t_se, offset=fit.offset,
                           heat_transfer_scale=fit.heat_transfer_scale)
    _, jac = model.pressure_and_jacobian(cold, names)
    scale = np.array([cold.mass, cold.temperature_ivc, 1e4, 1.0])  # unknowns of order 1
    js = jac * scale
    info = js.T @ js / 0.05e5**2 + np.diag(prior * scale**2)
    reference = math.sqrt(np.linalg.inv(info)[0, 0]) * scale[0]
    tiny = 1e-3 * reference  # a fit's own term below the cold end's: the cold end's is taken

    def budget(**kw):
        return apply_error_budget(
            spec=spec, speed_rpm=3000.0, theta=th, pressure=seg, model=model, fit=fit, names=names, sigma=0.05e5,
            mass_standard_error=tiny, diagnostics=MleDiagnostics(sigma=0.05e5, residual_rms=0.0, nfev=1,
                                                                 optimizer_status=1, extras=dict(d.items())),
            window=c.window, method="mle", prior_temperature=T_PRIOR, prior_temperature_std=UNC.temperature_ivc,
            prior_mass_std=None, noise_pressure=seg, **kw).diagnostics

    assert budget(fit_prior_information=prior)["standard_error_fisher"] == pytest.approx(reference, rel=1e-3)
    assert budget()["standard_error_fisher"] == tiny
    # a fit's own term above the cold end's is kept
    big = apply_error_budget(
        spec=spec, speed_rpm=3000.0, theta=th, pressure=seg, model=model, fit=fit, names=names, sigma=0.05e5,
        mass_standard_error=2 * reference, diagnostics=MleDiagnostics(sigma=0.05e5, residual_rms=0.0, nfev=1,
                                                                      optimizer_status=1, extras=dict(d.items())),
        window=c.window, method="mle", prior_temperature=T_PRIOR, prior_temperature_std=UNC.temperature_ivc,
        prior_mass_std=None, noise_pressure=seg, fit_prior_information=prior).diagnostics
    assert big["standard_error_fisher"] == 2 * reference


@pytest.mark.parametrize("n, stride", [(1201, 5), (1203, 5), (241, 4), (40, 10)])
def test_quadrature_subset_sums_cubics_exactly(n, stride):
    """The budget's sample subset: every stride-th sample, weights summing to n that give the
    sum over all samples of any cubic exactly (and of a smooth function to ~1e-10 at 1201
    samples); with stride 1, or too few samples for a cubic, every sample once."""
    from enclosed_mass.estimators.uncertainty import quadrature_subset

    kept, w = quadrature_subset(n, stride)
    np.testing.assert_array_equal(kept, np.arange(0, n, stride))
    x = np.linspace(-1.0, 2.0, n)
    for f in (np.ones_like, lambda x: x, lambda x: 3 * x**3 - x**2 + 0.5):
        assert w @ f(x[kept]) == pytest.approx(f(x).sum(), rel=1e-12, abs=1e-9)
    if n > 1000:
        assert w @ np.exp(x[kept]) == pytest.approx(np.exp(x).sum(), rel=1e-9)
    for n1, s1 in ((50, 1), (10, 4)):
        kept, w = quadrature_subset(n1, s1)
        np.testing.assert_array_equal(kept, np.arange(n1))
        np.testing.assert_array_equal(w, 1.0)


def test_budget_on_a_sample_subset_equals_every_sample(paper_engine):
    """On 0.1 deg data the motored budget's models run on the 1-deg subset with quadrature
    weights: at the MLE's fits, each term within 1e-4, the standard error within 1e-2 and the mass
    within 1e-2 standard errors of the same budget on every sample (``budget_sample_step`` 0)."""
    from enclosed_mass.models.closed_model import ModelParameters, closed_model
    from enclosed_mass.estimators import mle
    from enclosed_mass.estimators.base import MleDiagnostics
    from enclosed_mass.estimators.setup import fit_setup
    from enclosed_mass.estimators.uncertainty import apply_error_budget, description_models

    spec = paper_engine.replace(uncertainty=UNC)
    th = np.arange(spec.valves.intake.closes, 0.0, 0.1 * DEG)
    truth = ModelParameters(mass=1.8e-4, temperature_ivc=T_PRIOR, heat_transfer_scale=2.0)
    clean = closed_model(spec, 3000.0, th, gas="constant", residual_fraction=0.05).pressure(truth)
    p = clean + 0.05e5 * np.random.default_rng(4).standard_normal((3, th.size))
    kw = dict(window="compression", gas="constant", residual_fraction=0.05)
    fits = mle_estimate(th, p, spec, 3000.0, prior_temperature=T_PRIOR, prior_temperature_std=UNC.temperature_ivc, **kw)
    inside = (th >= fits[0].window[0] - 1e-9) & (th <= fits[0].window[1] + 1e-9)
    model, subset = fit_setup("mle", th, spec, 3000.0, **kw).models
    assert subset.samples is not None and subset.samples.size < subset.weights.sum() / 4
    every = description_models(spec, 3000.0, th[inside], model,
                               integration_step=DEFAULT_SETTINGS.budget_integration_step,
                               settings=dataclasses.replace(DEFAULT_SETTINGS, budget_sample_step=0.0))
    assert every.samples is None
    names = list(mle.information_set("offset+heat"))
    for c, cycle in zip(fits, p):
        d = c.diagnostics
        fit = ModelParameters(mass=d["mass"], temperature_ivc=d["temperature_ivc"], offset=d["offset"],
                              heat_transfer_scale=d["heat_transfer_scale"])

        def budget(description, seg=cycle[inside], d=d, fit=fit, window=c.window):
            return apply_error_budget(
                spec=spec, speed_rpm=3000.0, theta=th[inside], pressure=seg, model=model, fit=fit, names=names,
                sigma=d["sigma_weight"] / d["misfit_inflation"], mass_standard_error=d["standard_error_fisher"],
                diagnostics=MleDiagnostics(sigma=0.05e5, residual_rms=0.0, nfev=1, optimizer_status=1,
                                           extras=dict(d.items())),
                window=window, method="mle", prior_temperature=T_PRIOR, prior_temperature_std=UNC.temperature_ivc,
                prior_mass_std=None, noise_pressure=seg, description=description)

        a, b = budget(subset), budget(every)
        # the joint posterior's step projects every sample's residual on the subset's columns
        # interpolated: the masses agree to a small share of the standard error
        assert a.ok and b.ok and abs(a.mass - b.mass) < 1e-2 * a.standard_error
        assert a.standard_error == pytest.approx(b.standard_error, rel=1e-2)
        for k in ("compression_ratio", "tdc_phase", "cv_level", "wall_temperature"):
            assert a.diagnostics[f"budget_{k}"] == pytest.approx(b.diagnostics[f"budget_{k}"], rel=1e-4), k


def test_compiled_information_equals_numpy():
    """The compiled pseudo-inverse is numpy's hermitian pinv, and a non-finite matrix has none."""
    from enclosed_mass.estimators.uncertainty import pinv_symmetric

    rng = np.random.default_rng(8)
    a = rng.standard_normal((50, 4))
    f = a.T @ a
    np.testing.assert_allclose(pinv_symmetric(f, 1e-13), np.linalg.pinv(f, rcond=1e-13, hermitian=True), rtol=1e-10)
    f[1, 1] = math.nan
    assert not np.any(pinv_symmetric(f, 1e-13))


def test_under_model_form_error_the_mass_is_the_fits_level_at_the_prior_temperature(setup):
    """Plants with a heat-transfer law the estimator does not have (eq. 8's against its Woschni),
    each off by one draw of every declared uncertainty and of the IVC temperature (15 K, the
    stated prior), 0.005 bar noise: where the residuals' level passes ``joint_misfit_limit`` x the
    noise, the IVC temperature is held at its prior and the mass is the fit's level there; over the
    100 cycles the error bar is right (RMS z 0.7-1.3, the joint posterior's step gave 1.37)."""
    rng = np.random.default_rng(7)
    z, held = [], 0
    for _ in range(100):
        t_ivc = T_PRIOR + 15.0 * rng.standard_normal()
        p, m = _plant_trace(setup, rng, cr=UNC.compression_ratio * rng.standard_normal(),
                            cv=UNC.cv_level * rng.standard_normal(), wall=UNC.wall_temperature * rng.standard_normal(),
                            phase=UNC.tdc_phase * rng.standard_normal(), t_ivc=t_ivc, heat_transfer="reduced")
        noisy = p[None, :] + 0.005e5 * rng.standard_normal((1, p.size)) + 0.02e5 * rng.standard_normal()
        c, = _mle(setup, noisy, prior_temperature_std=15.0)
        if not c.ok:
            continue
        d = c.diagnostics
        z.append((c.mass - m) / c.standard_error)
        if d["estimate_source"] == "mle" and d["sigma_weight"] > DEFAULT_SETTINGS.joint_misfit_limit * d["sigma_white"]:
            held += 1
            assert c.temperature_ivc == pytest.approx(T_PRIOR, rel=1e-12)
            assert c.mass == pytest.approx(d["fit_mass"] * d["temperature_ivc"] / T_PRIOR, rel=1e-12)
            assert "held at its prior" in c.message
    z = np.array(z)
    assert z.size >= 90 and held >= 30, (z.size, held)
    assert 0.7 <= np.sqrt(np.mean(z**2)) <= 1.3
