"""The studies' Monte Carlo harness: one call per cycle, each with its own prior; failures are records."""

import numpy as np

from enclosed_mass.models.description import load_engine
from enclosed_mass.studies import harness


def test_run_cycles_passes_each_cycle_its_prior_and_records_a_failure(monkeypatch):
    seen = []

    def fake(method, window, theta, pressure, spec, speed_rpm, *, prior_temperature=None, **fields):
        seen.append((method, window, float(pressure[0]), prior_temperature, fields))
        return [("cycle", "")]

    monkeypatch.setattr(harness, "run_estimator", fake)
    theta = np.linspace(-2.0, -0.5, 5)
    cycles, seconds = harness.run_cycles("mle", "closed", theta, [np.full(5, 1e5), np.full(5, 2e5)],
                                         [330.0, 340.0], None, 2000.0, unknowns="closed-all")
    assert cycles == [("cycle", ""), ("cycle", "")] and seconds >= 0.0
    assert seen == [("mle", "closed", 1e5, 330.0, {"unknowns": "closed-all"}),
                    ("mle", "closed", 2e5, 340.0, {"unknowns": "closed-all"})]


def test_run_estimator_turns_an_exception_into_one_record_per_cycle():
    spec = load_engine("paper-si-1.2")
    theta = np.linspace(-2.0, -0.5, 5)
    bad = harness.run_estimator("mle", "compression", theta, np.full((2, 5), np.nan), spec, 2000.0,
                                prior_temperature=330.0)
    assert [(c.status, msg) for c, msg in bad] == [("bad_input", "")] * 2  # a status, not an exception
    out = harness.run_estimator("mle", "compression", theta, np.full((2, 5), 1e5), spec, 2000.0,
                                prior_temperature=330.0, no_such_option=1)
    assert len(out) == 2
    for c, msg in out:
        assert c is None and msg.startswith("TypeError:") and "no_such_option" in msg
