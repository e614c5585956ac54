"""The maximum-likelihood estimate (estimators.mle) on the INDEPENDENT plant (studies.plants:
Cantera propane-air, Hohenberg wall heat, crevice, double Wiebe) with the bench's engine file,
and on the measured Yanmar fired file against its stated air flow."""

import dataclasses
import math

import numpy as np
import pytest

pytest.importorskip("cantera")

from enclosed_mass.estimators import estimate
from enclosed_mass.estimators.settings import DEFAULT_SETTINGS
from enclosed_mass.estimators.noise import noise_std
from enclosed_mass.studies import mismatch as mm
from enclosed_mass.studies.plants import sensor

CONDS = {c.name: c for c in mm.conditions()}


def _traces(name, n, seed=3):
    return mm.condition_traces(CONDS[name], n, seed)


def _mle(tr, p, **kw):
    return estimate((tr["theta"], np.atleast_2d(p)), tr["spec"], 3000.0, method="mle", **kw)


def test_filtered_data_weighted_by_their_low_frequency_noise():
    """A 5-point moving average keeps the low-frequency noise but hides it from second
    differences: the fit is reweighted, so it stays close to the fit of the same noisy cycle
    unfiltered (within a fraction of its standard error), with a comparable standard error."""
    tr = _traces("nominal, gas matched", 12)
    raw = tr["pressure"]
    smooth = sensor.moving_average(raw, 5)
    diffs, ratios = [], []
    for i in range(raw.shape[0]):
        a = _mle(tr, raw[i], prior_temperature=float(tr["priors"][i]))[0]
        b = _mle(tr, smooth[i], prior_temperature=float(tr["priors"][i]))[0]
        assert a.ok and b.ok, (a.message, b.message)
        assert b.diagnostics["filtered"] and "filtered" in b.message
        assert b.diagnostics["sigma"] > DEFAULT_SETTINGS.reweight_ratio * noise_std(smooth[i])
        diffs.append((b.mass - a.mass) / a.standard_error)
        ratios.append(b.standard_error / a.standard_error)
    assert np.sqrt(np.mean(np.square(diffs))) < 0.5, diffs
    assert 0.7 < np.median(ratios) < 1.5, ratios


def test_closed_window_misfit_falls_back_to_the_compression_window():
    """The single-Wiebe closed model cannot follow the plant's double-Wiebe burn with crevice:
    the closed window says so and returns the compression-window estimate of the same cycle."""
    tr = _traces("nominal, gas matched", 3)
    closed = _mle(tr, tr["pressure"], window="closed", prior_temperature=330.0)
    comp = _mle(tr, tr["pressure"], prior_temperature=330.0)
    for c, k in zip(closed, comp):
        assert c.ok and "closed window: the model does not follow the data" in c.message
        assert c.mass == pytest.approx(k.mass) and c.window == k.window


def test_nuisance_on_its_bound_is_named():
    """An engine file whose Woschni coefficient is 100x too large makes the heat-transfer scale end
    on its lower bound: never a silent ok (the message names the bound, or the fit is refused)."""
    tr = _traces("nominal, gas matched", 2)
    ht = tr["spec"].heat_transfer
    spec = tr["spec"].replace(heat_transfer=dataclasses.replace(ht, woschni=dataclasses.replace(ht.woschni,
                                                                                                scale=100.0)))
    res = estimate((tr["theta"], tr["pressure"]), spec, 3000.0, method="mle", prior_temperature=330.0)
    for c in res:
        assert c.ok, (c.status, c.message)
        if c.diagnostics["estimate_source"] == "prior-only":  # never worse than the prior, with the fit's figures
            assert c.message.startswith("prior-only: ") and " mg against " in c.message, c.message
        elif c.diagnostics.get("nuisance_at_bound"):
            assert "heat_transfer_scale ended on its bound" in c.message, c.message
        else:  # the refit at the residuals' level left the bound: the model error is said and counted
            assert "model error counted" in c.message, c.message


def test_default_gives_a_number_on_data_that_start_at_ivc_at_1_deg():
    tr = _traces("starts at IVC, 1 deg", 6)
    assert tr["theta"][0] == pytest.approx(tr["plant"].ivc)
    res = estimate((tr["theta"], tr["pressure"]), tr["spec"], 3000.0, prior_temperature=330.0)
    assert list(res.statuses) == ["ok"] * 6
    err = np.array([c.mass / tr["truth"] - 1 for c in res])
    se = np.array([c.standard_error / tr["truth"] for c in res])
    assert np.all(np.abs(err) < 3 * se)


def test_yanmar_fired_default_is_not_a_confident_wrong_number(yanmar_dir):
    """Real data: the fired file's stated air flow (plus DME) against the default estimate. Its
    IVC level is above the manifold pressure, which the compression shape cannot tell from a hot
    charge: every ok cycle must cover the reference within 3 standard errors."""
    from enclosed_mass.models.description import load_engine
    from enclosed_mass.studies.yanmar_fired import FIRED_SPEED, load_files, reference_mass

    fired = load_files(yanmar_dir, 12)["fired"]
    ref = reference_mass()
    metered = ref["air_kg"] + ref["dme_kg"]
    res = estimate(fired, load_engine("yanmar-l100v"), FIRED_SPEED)
    ok = [c for c in res if c.ok]
    assert ok, [c.message for c in res]
    for c in res:
        assert c.ok or c.message
    for c in ok:
        assert abs(c.mass - metered) < 3 * c.standard_error, (c.mass * 1e6, c.standard_error * 1e6)
        assert "above the intake pressure" in c.message, c.message


@pytest.mark.parametrize("engine", ["paper-si-1.2", "yanmar-l100v"])
def test_motored_fitted_model_within_its_tolerance_of_every_sample_integration(engine):
    """A compression window's fitted model takes the motored RK4 step where it is accurate:
    against the every-sample integration (not the check's 0.5 deg reference) at states away
    from the nominal one (T 300-380 K, 0.3-5x the file's wall heat) within 1.5x
    motored_step_tolerance of the peak, Jacobian within 2e-5; a fired window keeps
    integration_step, and a tolerance no step meets brings the motored one back to it."""
    from enclosed_mass.models.closed_model import ModelParameters, closed_model
    from enclosed_mass.models.description import load_engine
    from enclosed_mass.estimators import mle
    from enclosed_mass.estimators.base import resolve_window

    spec = load_engine(engine)
    _, a, b = resolve_window(spec, "compression")
    th = np.arange(a, b, math.radians(0.1))
    model = mle.fitted_model(spec, 3000.0, th, motored=True)
    s = DEFAULT_SETTINGS
    assert model.integration_step <= s.motored_integration_step * (1 + 1e-9)
    assert model.integration_step > 1.5 * s.integration_step
    every = closed_model(spec, 3000.0, th)
    names = ("mass", "temperature_ivc", "heat_transfer_scale", "cv_scale")
    for t, h in ((300.0, 0.3), (340.0, 1.0), (380.0, 5.0)):
        prm = ModelParameters(mass=every.mass_from_state(spec.boundary.intake_pressure, t), temperature_ivc=t,
                              heat_transfer_scale=h)
        p, jac = model.pressure_and_jacobian(prm, names)
        p_ref, jac_ref = every.pressure_and_jacobian(prm, names)
        assert np.max(np.abs(p - p_ref)) <= 1.5 * s.motored_step_tolerance * np.max(p_ref)
        assert np.all(np.max(np.abs(jac - jac_ref), axis=0) <= 2e-5 * np.max(np.abs(jac_ref), axis=0))
    assert mle.fitted_model(spec, 3000.0, th, motored=False).integration_step == pytest.approx(s.integration_step)
    strict = dataclasses.replace(s, motored_step_tolerance=1e-15)
    assert mle.fitted_model(spec, 3000.0, th, motored=True, settings=strict).integration_step == pytest.approx(
        s.integration_step)
