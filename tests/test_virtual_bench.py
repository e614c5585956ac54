import math

import numpy as np
import pytest

from enclosed_mass.physics.combustion import wiebe_fraction
from enclosed_mass.virtual_bench import simulate_bench, wiebe_burn_angle


@pytest.fixture(scope="module")
def bench(paper_engine):
    return simulate_bench(paper_engine, 2000.0, 6e5, n_cycles=4, noise=0.05e5, cycle_variation=0.05,
                          offset=0.3e5, resolution=math.radians(0.5), seed=7)


def test_bench_file_has_noise_offset_and_varying_burns(bench):
    d = bench.data
    assert d.pressure.shape == (4, 1440) and list(d.cycle_ids) == [1, 2, 3, 4]
    resid = d.pressure - bench.true_pressure
    assert abs(resid.mean() - 0.3e5) < 0.01e5
    assert abs(resid.std() - 0.05e5) < 0.005e5
    burn_spread = (np.ptp(bench.duration), np.ptp(bench.ignition))  # burn duration [rad], not a timing
    assert min(burn_spread) > 0
    assert np.ptp(bench.true_pressure.max(axis=1)) > 0.1e5  # the peaks differ cycle to cycle


def test_same_seed_same_file(paper_engine, bench):
    again = simulate_bench(paper_engine, 2000.0, 6e5, n_cycles=4, resolution=math.radians(0.5), seed=7)
    assert np.array_equal(again.data.pressure, bench.data.pressure)


def test_wiebe_burn_angle_inverts_the_fraction():
    ign, dur = -0.1, 0.9
    for f in (0.1, 0.5, 0.9):
        assert wiebe_fraction(wiebe_burn_angle(f, ign, dur, 6.908, 2.0), ign, dur, 6.908, 2.0) == pytest.approx(f)


@pytest.mark.parametrize("kw", [{"n_cycles": 0}, {"noise": -1.0}, {"cycle_variation": math.nan},
                                {"offset": math.inf}])
def test_bad_arguments_rejected(paper_engine, kw):
    with pytest.raises(ValueError, match="out of range"):
        simulate_bench(paper_engine, 2000.0, 6e5, **kw)
