import math

import numpy as np
import pytest

from enclosed_mass.models.closed_model import ModelParameters, closed_model
from enclosed_mass.estimators.bound import INFORMATION_SETS, cramer_rao_bound, information_set


@pytest.fixture(scope="module")
def setup(paper_engine):
    ivc = paper_engine.valves.intake.closes
    ign = math.radians(-20)
    th = np.arange(ivc, ign + 1e-9, math.radians(0.2))
    cm = closed_model(paper_engine, 3000, th, gas="constant")
    par = ModelParameters(mass=cm.mass_from_state(0.6e5, 340.0), temperature_ivc=340.0)
    return cm, par


def test_more_unknowns_never_lower_the_bound(setup):
    cm, par = setup
    rel = [cramer_rao_bound(cm, par, s, 0.05e5).relative for s in ("state", "offset", "offset+heat")]
    assert rel[0] < rel[1] < rel[2]


def test_prior_caps_the_bound(setup):
    cm, par = setup
    b = cramer_rao_bound(cm, par, "offset+heat", 0.05e5, prior_temperature_std=15.0)
    # with an uninformative trace the prior alone: sigma_m/m ~ sigma_T/T
    assert b.relative < 15.0 / 340.0 * 1.05
    assert b.relative < cramer_rao_bound(cm, par, "offset+heat", 0.05e5).relative


def test_bound_scales_linearly_with_noise(setup):
    cm, par = setup
    a = cramer_rao_bound(cm, par, "offset", 0.01e5).mass_std
    b = cramer_rao_bound(cm, par, "offset", 0.05e5).mass_std
    assert b / a == pytest.approx(5.0, rel=1e-6)


def test_fisher_matches_analytic_offset_only():
    # a model whose only unknown enters linearly: fisher of the offset = n / sigma^2
    from enclosed_mass.models.description import load_engine

    spec = load_engine()
    th = np.linspace(spec.valves.intake.closes, -0.5, 300)
    cm = closed_model(spec, 2000, th)
    par = ModelParameters(mass=2e-4, temperature_ivc=340.0)
    b = cramer_rao_bound(cm, par, "offset", 1000.0)
    i = b.names.index("offset")
    assert b.fisher[i, i] == pytest.approx(th.size / 1000.0**2, rel=1e-6)


def test_information_sets_validated():
    assert information_set("state") == ("mass", "temperature_ivc")
    assert set(INFORMATION_SETS) >= {"state", "offset", "offset+heat", "closed-all"}
    with pytest.raises(ValueError, match="unknown information set"):
        information_set("everything")
    with pytest.raises(ValueError, match="unknown nuisance"):
        information_set(["mass_flow"])


@pytest.mark.parametrize("kw", [dict(sigma=0.0), dict(sigma=float("nan")), dict(prior_temperature_std=0.0),
                                dict(prior_temperature_std=-15.0), dict(prior_mass_std=float("inf"))])
def test_bad_noise_or_prior_rejected(setup, kw):
    cm, par = setup
    args = {"sigma": 0.05e5, **kw}
    with pytest.raises(ValueError, match=next(iter(kw))):
        cramer_rao_bound(cm, par, "offset", args.pop("sigma"), **args)
