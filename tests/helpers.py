"""Helpers shared by several test modules (test modules never import each other).

The mutation wrappers break an estimator's results after the fact, so that a test can prove
its check fails on a biased mass or a wrong standard error. The plant checks are the Kalman
filters' coverage checks on the independent plant (studies.mismatch); the plant needs
Cantera, imported only when a plant helper is called: the modules that use them skip
themselves without it.
"""

import dataclasses
import functools

import numpy as np


def mutate_cycles(cycles, mass_factor, se_factor):
    """The cycle estimates with every mass scaled by ``mass_factor`` and every standard error by
    ``se_factor`` [-]."""
    return tuple(dataclasses.replace(c, mass=c.mass * mass_factor, standard_error=c.standard_error * se_factor)
                 for c in cycles)


def mutated(fn, mass_factor, se_factor):
    """An estimator (a ``METHODS`` entry) whose results :func:`mutate_cycles` breaks."""
    def wrapper(*args, **kwargs):
        res = fn(*args, **kwargs)
        return dataclasses.replace(res, cycles=mutate_cycles(res.cycles, mass_factor, se_factor))
    return wrapper


# --- the Kalman filters' checks on the independent plant (studies.mismatch, Cantera) ---

N_CYCLES = 60
SEED = 3  # not the bench's seed: the tests draw their own cycles
NOT_OK = {"model_misfit", "implausible_temperature", "diverged"}
PLANT_CONDITIONS = ("nominal, gas matched", "heat law Annand (plant)")
N_MISMATCH = 40


def condition(name):
    """The bench condition called ``name``."""
    from enclosed_mass.studies import mismatch as mm

    return next(c for c in mm.conditions() if c.name == name)


def drawn_condition_name():
    """The condition where every declared description quantity is drawn per cycle: where an
    honest error bar has z ~ N(0, 1)."""
    from enclosed_mass.studies import mismatch as mm

    return next(c.name for c in mm.conditions() if c.drawn and not c.plant)


@functools.lru_cache(maxsize=None)
def _plant_cycles(method, name, n, seed, options):
    """Every cycle's estimate of ``method`` on ``n`` drawn traces of a bench condition, and the
    truths [kg]; cached: the mutation tests rescale these same estimates."""
    from enclosed_mass import estimators as est_mod
    from enclosed_mass.studies import mismatch as mm

    cond = condition(name)
    tr = mm.condition_traces(cond, n, seed)
    run = est_mod.METHODS[method]
    cycles = tuple(run(tr["theta"], tr["pressure"][i][None], tr["spec"], cond.speed_rpm,
                       prior_temperature=float(tr["priors"][i]), prior_temperature_std=mm.PRIOR_TEMPERATURE_STD,
                       **dict(options))[0] for i in range(n))
    return cycles, tuple(tr["truths"])


def plant_errors(method, name, n=N_CYCLES, seed=SEED, mutation=None, **options):
    """Relative errors and standard errors [-] of the ok cycles, and every cycle's estimate;
    ``mutation`` (mass factor, standard-error factor) breaks the estimates after the fact
    (as :func:`mutated` breaks an estimator)."""
    cycles, truths = _plant_cycles(method, name, n, seed, tuple(sorted(options.items())))
    if mutation is not None:
        cycles = mutate_cycles(cycles, *mutation)
    ok = [(c, t) for c, t in zip(cycles, truths) if c.ok]
    err = np.array([c.mass / t - 1 for c, t in ok])
    se = np.array([c.standard_error / t for c, t in ok])
    return err, se, list(cycles)


def check_drawn_honesty(err, se, n):
    """Raises AssertionError unless the standard error is honest where every declared quantity
    is drawn per cycle: numbers on >= 75 % of the cycles (the others ``model_misfit`` with a
    reason), RMS of z = err/se within 0.7-1.3 (2x too small an SE gives ~1.8, 2x too large
    ~0.45), 95 % coverage >= 0.85. Not "no confident wrong number": with an SE of 4-7 % an exact
    Gaussian error bar gives one in about 400 cycles here (seed 3 has one: TDC -2.2, cv +1.8 and
    the prior +1.6 of their sigmas at once, -17 % at z -3.8, the MLE the same); the bench reports
    the count against that expectation."""
    assert err.size >= 0.75 * n, f"numbers on {err.size} of {n} cycles"
    z = err / se
    assert 0.7 <= np.sqrt(np.mean(z**2)) <= 1.3, f"RMS z {np.sqrt(np.mean(z**2)):.3f}"
    assert np.mean(np.abs(z) <= 1.96) >= 0.85, f"95 % coverage {np.mean(np.abs(z) <= 1.96):.3f}"


def check_plant_coverage(err, se, n):
    """Raises AssertionError unless the estimate is honest on the plant: numbers on >= 90 %
    of the cycles, 95 % coverage >= 0.9, spread of z = err/se below 1 (the declared
    description uncertainty over-covers a condition that has none of it), |bias| < 3 %,
    no confident wrong number."""
    assert err.size >= 0.9 * n, f"numbers on {err.size} of {n} cycles"
    z = err / se
    assert np.mean(np.abs(z) <= 1.96) >= 0.9, f"95 % coverage {np.mean(np.abs(z) <= 1.96):.3f}"
    assert np.std(z) < 1.0, f"std of z {np.std(z):.3f}"
    assert abs(np.mean(err)) < 0.03, f"bias {np.mean(err):+.4f}"
    assert not np.any((np.abs(err) > 0.10) & (np.abs(z) > 3)), "a confident wrong number"


def check_mismatch_coverage(err, se, n):
    """Raises AssertionError unless the standard error covers a declared-size mismatch:
    numbers on >= 90 % of the cycles, 95 % coverage >= 0.85, RMS of z = err/se <= 1.5, no
    confident wrong number (|error| > 10 % and > 3 standard errors). The bias is not bounded
    (it is the mismatch); the error bar has to say so."""
    assert err.size >= 0.9 * n, f"numbers on {err.size} of {n} cycles"
    z = err / se
    assert np.mean(np.abs(z) <= 1.96) >= 0.85, f"95 % coverage {np.mean(np.abs(z) <= 1.96):.3f}"
    assert np.sqrt(np.mean(z**2)) <= 1.5, f"RMS z {np.sqrt(np.mean(z**2)):.3f}"
    assert not np.any((np.abs(err) > 0.10) & (np.abs(z) > 3)), "a confident wrong number"


# ------------------------------------------------------------------ the readers' data set
#: [deg] the angles of the readers' data set (one per degree over a 720 deg cycle)
ANG = np.arange(-360.0, 360.0, 1.0)
#: the engine file the readers' masses are estimated with
READER_ENGINE = "yanmar-l100v"


def motored_bar(n_cycles=3, seed=1):
    """Motored-like absolute pressure [bar] (n_cycles, n) of the Yanmar geometry."""
    from enclosed_mass.physics import geometry

    v = geometry.volume(np.deg2rad(ANG), 0.086, 0.075, 0.118, 21.2)
    base = 0.98 * (v.max() / v) ** 1.35
    rng = np.random.default_rng(seed)
    return base[None, :] * (1 + 0.002 * rng.standard_normal((3, ANG.size)))[:n_cycles]


#: [bar] the readers' data set: three motored-like cycles
P = motored_bar()


def reader_masses(data):
    """The ideal-gas-ivc masses [kg] of read pressure data (the readers' common yardstick)."""
    from enclosed_mass.models.description import load_engine
    from enclosed_mass.estimators import estimate

    return estimate(data, load_engine(READER_ENGINE), 1800.0, method="ideal-gas-ivc").masses


def same_as_reference(d, reference):
    """Assert that read data ``d`` equal the canonical long CSV's (``reference`` fixture):
    angles, pressures, cycle numbers and masses."""
    ref, masses = reference
    np.testing.assert_allclose(d.theta, ref.theta, rtol=0, atol=1e-12)
    np.testing.assert_allclose(d.pressure, ref.pressure, rtol=1e-9)
    np.testing.assert_array_equal(d.cycle_ids, ref.cycle_ids)
    assert np.all(np.isfinite(masses))
    np.testing.assert_allclose(reader_masses(d), masses, rtol=1e-9)


def fits_own_diagnostics(diag) -> dict:
    """The fit's diagnostics with its own budget: a prior-only result keeps it as ``fit_budget_*``
    (its ``budget_*`` are the ideal gas law's)."""
    d = diag.as_dict()
    if d.get("estimate_source") == "prior-only":
        d = {k: v for k, v in d.items() if not k.startswith("budget_")}
        d.update({k[len("fit_"):]: v for k, v in list(d.items()) if k.startswith("fit_budget_")})
    return d
