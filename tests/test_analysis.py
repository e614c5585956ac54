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


def test_metrics_are_those_of_the_corrected_data(trace):
    """The engine file's [indicating] TDC offset and intake pegging (--tdc-offset, --pegging intake)
    apply to IMEP, peak pressure and MFB as to the mass: a trace recorded 2 deg late and 0.3 bar
    high gives the metrics of the true trace (IMEP was 8.36 against 7.00 bar at a 5 deg offset)."""
    import dataclasses

    spec, theta, p = trace
    ref = analysis.estimate((theta, p), spec, 2500.0).metrics
    late = spec.replace(indicating=dataclasses.replace(spec.indicating, tdc_offset=math.radians(2.0)))
    got = analysis.estimate((theta + math.radians(2.0), p), late, 2500.0).metrics
    np.testing.assert_allclose(got.imep_net, ref.imep_net, rtol=1e-9)
    np.testing.assert_allclose(got.pmax_angle, ref.pmax_angle, atol=1e-12)
    np.testing.assert_allclose(got.mfb50, ref.mfb50, atol=math.radians(0.05))
    # pegged to the intake pressure: the peak of the pegged trace, whatever the sensor's offset
    i0 = (theta >= math.radians(-190)) & (theta <= math.radians(-170))
    p_in = float(np.mean(p[:, i0]))
    pegged = spec.replace(indicating=dataclasses.replace(spec.indicating, pegging="intake"),
                          boundary=dataclasses.replace(spec.boundary, intake_pressure=p_in))
    high = analysis.estimate((theta, p + 0.3e5), pegged, 2500.0).metrics
    low = analysis.estimate((theta, p - 0.3e5), pegged, 2500.0).metrics
    np.testing.assert_allclose(high.pmax, low.pmax, rtol=1e-9)
    np.testing.assert_allclose(high.mfb50, low.mfb50, atol=1e-9)


def test_a_corrupt_cycle_has_no_combustion_figures(trace):
    """A cycle the reader flags (a 500 bar spike) is bad_input with NaN IMEP, peak and MFB, not
    the figures of the corrupt trace (a 10 x cycle's IMEP read 59.85 bar); the others keep theirs."""
    from enclosed_mass.io import PressureData

    spec, theta, p = trace
    q = p.copy()
    q[1, theta.size // 2] = 500e5
    res = analysis.estimate(PressureData(theta, q, np.arange(1, 4)), spec, 2500.0)
    assert res.statuses[1] == "bad_input"
    mt = res.metrics
    for name in ("imep_gross", "imep_net", "pmax", "pmax_angle", "mfb10", "mfb50", "mfb90"):
        assert np.isnan(getattr(mt, name)[1]) and np.isfinite(getattr(mt, name)[[0, 2]]).all(), name


def test_a_noise_std_in_bar_is_refused_naming_the_unit(trace):
    spec, theta, p = trace
    with pytest.raises(ValueError, match=r"sigma = 0.05 is not accepted: a noise std in Pa"):
        analysis.estimate((theta, p), spec, 2500.0, sigma=0.05)
