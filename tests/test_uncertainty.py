"""The error budget (estimators.uncertainty) and its use in the MLE, on the virtual engine's
closed phase (enclosed_mass.engine.closed_phase, LSODA) with plants that differ from the
estimator's engine file by draws of the declared uncertainties."""

import dataclasses
import math

import numpy as np
import pytest

from enclosed_mass import engine as E
from enclosed_mass.engine_file import Uncertainty
from enclosed_mass.estimators.base import STATUSES, CycleEstimate
from enclosed_mass.estimators.mle import mle_estimate
from enclosed_mass.estimators.uncertainty import (TEMPERATURE_BAND, assess_noise, correlation_time,
                                                  data_information_share, inflated_covariance, mass_shift,
                                                  temperature_plausible)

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
            err = d["mass"] - m
            terms = sum(v**2 for k, v in d.items() if k.startswith("budget_"))
            z_total.append(err / d["standard_error_total"])
            z_noise.append(err / d["standard_error_noise"])
            z_half.append(err / math.sqrt(d["standard_error_noise"] ** 2 + terms / 4))
            if c.ok:  # an ok cycle carries the total standard error
                assert c.standard_error == pytest.approx(d["standard_error_total"])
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
        assert c.ok and d["estimate_source"] == "mle" and c.mass == d["mass"]
        assert d["data_information_share"] < 0.2 and "prior-dominated" in c.message
        assert "information share" in c.message
        assert abs(c.mass - m) < 3 * c.standard_error
        # the pegged ideal-gas value removes the 0.1 bar offset the fit found (unpegged: +11 %)
        assert abs(d["pegged_ideal_gas_mass"] / m - 1) < 0.05
    normal = _mle(setup, noisy)
    assert all(c.diagnostics["data_information_share"] > 0.2 and "prior-dominated" not in c.message
               for c in normal)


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
    rng = np.random.default_rng(1)
    assert correlation_time(rng.standard_normal(4000)) < 1.15
    ar = np.zeros(4000)
    e = rng.standard_normal(4000)
    for i in range(1, 4000):
        ar[i] = 0.8 * ar[i - 1] + e[i]
    assert correlation_time(ar, 200) == pytest.approx((1 + 0.8) / (1 - 0.8), rel=0.25)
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
