"""analysis.estimate: the package-level entry takes files, PressureData or (theta, pressure) arrays."""

import math

import numpy as np
import pytest

from enclosed_mass import analysis
from enclosed_mass.estimators import estimate as run
from enclosed_mass.models import virtual_engine as E


@pytest.fixture(scope="module")
def trace(paper_engine):
    tr, _ = E.solve_operating_point(paper_engine, 2500.0, 5e5, resolution=math.radians(0.5))
    rng = np.random.default_rng(4)
    return paper_engine, tr.theta, tr.pressure[None, :] + 0.03e5 * rng.standard_normal((3, tr.theta.size))


def test_arrays_give_the_estimators_result_with_metrics_and_cycles_from_1(trace):
    spec, theta, p = trace
    res = analysis.estimate((theta, p), spec, 2500.0)
    ref = run((theta, p), spec, 2500.0)
    np.testing.assert_allclose(res.masses, ref.masses, rtol=1e-12)
    assert list(res.cycle_numbers) == [1, 2, 3] and res.metrics is not None
    one = analysis.estimate((theta, p[0]), spec, 2500.0)  # one trace (n,)
    assert len(one) == 1 and one[0].mass == pytest.approx(res[0].mass, rel=1e-9)


def test_an_unreadable_argument_is_a_clear_type_error(trace):
    spec, theta, p = trace
    with pytest.raises(TypeError, match="expected a file path, PressureData"):
        analysis.estimate(p, spec, 2500.0)
    with pytest.raises(TypeError, match="list"):
        analysis.estimate([theta, p], spec, 2500.0)
