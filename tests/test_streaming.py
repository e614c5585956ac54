"""Streaming observer: sample-by-sample equals the batch observer, O(1) steps, statuses."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from enclosed_mass.models.description import load_engine
from enclosed_mass.estimators import hgo_estimate as hgo_any_configuration
from enclosed_mass.estimators.hgo import StreamingObserver
from enclosed_mass.models.reduced_model import simulate_reduced



def hgo_estimate(*args, **fields):
    """The batch observer in the paper configuration, the one the streaming observer runs."""
    fields.setdefault("configuration", "paper")
    return hgo_any_configuration(*args, **fields)


SPEC = load_engine("paper-si-1.2")
G, HT, GAS = SPEC.geometry, SPEC.heat_transfer, SPEC.gas
IVC, EVO = SPEC.valves.intake.closes, SPEC.valves.exhaust.opens
N = 2000.0
RES = 0.2  # [deg]


def plant(res_deg=RES, t_ivc=340.0, lo=-180.0, hi=180.0):
    """Matched plant (the reduced model) on a full grid, 1 bar outside the closed phase."""
    th = np.radians(lo + res_deg * np.arange(int(round((hi - lo) / res_deg)) + 1))
    closed = (th >= IVC - 1e-12) & (th <= EVO + 1e-12)
    sol = simulate_reduced(th[closed], 1.0e5, t_ivc, G, N, GAS.r, GAS.cv, HT.k1, HT.k0,
                           HT.wall_temperature)
    p = np.full(th.size, 1.0e5)
    p[closed] = sol.pressure
    return th, p, sol.mass[0]


@pytest.fixture(scope="module")
def cycles():
    """Three cycles of different trapped mass (IVC temperature), 2 Pa noise."""
    rng = np.random.default_rng(1)
    runs = [plant(t_ivc=t) for t in (320.0, 340.0, 360.0)]
    th = runs[0][0]
    P = np.stack([r[1] for r in runs]) + 2.0 * rng.standard_normal((3, th.size))
    return th, P, np.array([r[2] for r in runs])


def feed(obs, p, T0=None):
    obs.reset(T0)
    return np.array([obs.step(x) for x in p])


@pytest.mark.parametrize("interp", ["linear", "cubic"])
def test_sample_by_sample_equals_batch(cycles, interp):
    th, P, m_true = cycles
    batch = hgo_estimate(th, P, SPEC, N, interpolation=interp)
    obs = StreamingObserver(th, SPEC, N, interpolation=interp)
    i0 = int(np.searchsorted(th, IVC - 1e-9))
    n = batch.traces["mass"].shape[1]
    assert obs.window_theta.size == n and obs.latency == (1 if interp == "cubic" else 0)
    for c in range(P.shape[0]):
        out = feed(obs, P[c])
        assert np.all(np.isnan(out[:i0]))  # before IVC
        ref = batch.traces["mass"][c]
        # per-sample trace of the streaming observer equals the batch trace
        np.testing.assert_allclose(obs.mass_trace, ref, rtol=1e-12)
        np.testing.assert_array_equal(obs.flag_trace, batch.traces["flag"][c])
        # what step() returned inside the window: the latest state, `latency` samples back
        lat = obs.latency
        got = out[i0 + 3 : i0 + n - 1]
        want = ref[3 - lat : n - 1 - lat]
        np.testing.assert_allclose(got, want, rtol=1e-12)
        # at and after the window end: the per-cycle estimate, as hgo_estimate
        est, ref_c = obs.estimate(), batch.cycles[c]
        assert est.status == ref_c.status == "ok"
        assert est.mass == pytest.approx(ref_c.mass, rel=1e-12)
        assert est.settled_angle == ref_c.settled_angle
        assert est.temperature_ivc == pytest.approx(ref_c.temperature_ivc, rel=1e-12)
        assert np.all(out[i0 + n - 1 :] == est.mass) and obs.mass == est.mass
        assert est.mass == pytest.approx(m_true[c], rel=0.01)


@pytest.mark.slow
def test_step_many_equals_step(cycles):
    th, P, _ = cycles
    obs = StreamingObserver(th, SPEC, N, interpolation="cubic")
    a = feed(obs, P[0])
    obs.reset()
    out = np.empty(P.shape[1])
    b = obs.step_many(P[0], out=out)
    assert b is out
    np.testing.assert_array_equal(a, b)


def test_reset_between_cycles_and_T0(cycles):
    th, P, _ = cycles
    obs = StreamingObserver(th, SPEC, N)
    feed(obs, P[0])
    first = obs.mass
    feed(obs, P[1], T0=320.0)
    ref = hgo_estimate(th, P[1], SPEC, N, interpolation="linear", prior_temperature=320.0)
    assert obs.mass == pytest.approx(ref.cycles[0].mass, rel=1e-12)
    feed(obs, P[0])
    assert obs.mass == first
    with pytest.raises(ValueError, match="T0"):
        obs.reset(10.0)


@pytest.mark.parametrize("interp", ["linear", "cubic"])
@pytest.mark.parametrize("where", [2, 3, 40, -1])
def test_bad_sample_gives_bad_input_like_batch(cycles, interp, where):
    th, P, _ = cycles
    obs = StreamingObserver(th, SPEC, N, interpolation=interp)
    p = P[0].copy()
    i0 = int(np.searchsorted(th, IVC - 1e-9))
    n = obs.window_theta.size
    k = i0 + (where if where >= 0 else n - 1)
    p[k] = -5.0 if where == 3 else np.nan
    out = feed(obs, p)
    ref = hgo_estimate(th, p, SPEC, N, interpolation=interp)
    assert obs.status == ref.cycles[0].status == "bad_input"
    assert math.isnan(obs.mass) and math.isnan(out[-1])
    np.testing.assert_allclose(obs.mass_trace, ref.traces["mass"][0], rtol=1e-12)
    np.testing.assert_array_equal(obs.flag_trace, ref.traces["flag"][0])
    assert obs.estimate().diagnostics["first_bad_angle"] == pytest.approx(th[k])


def test_not_settled_and_diverged_like_batch(cycles):
    th, P, _ = cycles
    # a settled span longer than the window is never reached
    obs = StreamingObserver(th, SPEC, N, min_settled=math.radians(200.0))
    feed(obs, P[0])
    ref = hgo_estimate(th, P[0], SPEC, N, min_settled=math.radians(200.0), interpolation="linear")
    assert obs.status == ref.cycles[0].status == "not_settled"
    # a pressure jump drives the state out of the domain
    p = P[0].copy()
    i0 = int(np.searchsorted(th, IVC - 1e-9))
    p[i0 + 50 :] *= 1e6
    obs.reset()
    for x in p:
        obs.step(x)
    ref = hgo_estimate(th, p, SPEC, N, interpolation="linear")
    assert obs.status == ref.cycles[0].status == "diverged"
    np.testing.assert_array_equal(obs.flag_trace, ref.traces["flag"][0])
    assert obs.estimate().diagnostics["diverged_angle"] >= th[i0 + 50]


def test_step_is_allocation_free(cycles):
    th, P, _ = cycles
    obs = StreamingObserver(th, SPEC, N, interpolation="cubic")
    feed(obs, P[0])  # compile and warm up
    obs.reset()
    samples = [float(x) for x in P[1]]
    step = obs.step
    tracemalloc.start()
    snap0 = tracemalloc.take_snapshot()
    for x in samples[:-1]:
        step(x)
    snap1 = tracemalloc.take_snapshot()
    tracemalloc.stop()
    grown = sum(s.size_diff for s in snap1.compare_to(snap0, "filename") if s.size_diff > 0)
    assert grown < 4096, f"{grown} bytes allocated over {len(samples)} steps"


@pytest.mark.slow
def test_compiled_step_makes_no_heap_allocation():
    """Numba's allocator statistics (NUMBA_NRT_STATS must be set before numba is imported,
    hence a subprocess): the compiled update allocates nothing -- ``step_many`` over a
    whole cycle makes as many allocations as over 10 samples -- and a Python-level
    ``step`` only makes the one MemInfo wrapper of its buffer argument, freed on return."""
    code = textwrap.dedent("""
        import numpy as np
        from numba.core.runtime import rtsys
        from enclosed_mass.models.description import load_engine
        from enclosed_mass.estimators.hgo import StreamingObserver
        spec = load_engine("paper-si-1.2")
        th = np.radians(-180.0 + 0.2 * np.arange(1801))
        p = 1e5 * (1.0 + 20.0 * np.exp(-th**2))
        obs = StreamingObserver(th, spec, 2000.0, interpolation="cubic")
        out = np.empty(p.size)
        obs.step_many(p, out)
        def count(fn):
            obs.reset()
            s0 = rtsys.get_allocation_stats()
            fn()
            s1 = rtsys.get_allocation_stats()
            return s1.alloc - s0.alloc, (s1.alloc - s1.free) - (s0.alloc - s0.free)
        few = count(lambda: obs.step_many(p[:10], out[:10]))
        cycle = count(lambda: obs.step_many(p, out))
        calls = count(lambda: [obs.step(x) for x in p])
        print(few[0], cycle[0], cycle[1], calls[0], calls[1], obs.done)
    """)
    env = dict(os.environ, NUMBA_NRT_STATS="1")
    src = str(Path(__file__).resolve().parents[1] / "src")
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    few, cycle, cycle_net, calls, calls_net, done = out.stdout.split()
    assert done == "True"
    assert cycle == few and int(cycle) <= 4  # independent of the number of samples
    assert cycle_net == "0" and calls_net == "0"  # nothing kept
    assert int(calls) == 1801  # one boundary wrapper per Python call, nothing inside


def test_constructor_errors(cycles):
    th, _, _ = cycles
    with pytest.raises(ValueError, match="heat-release"):
        StreamingObserver(th, SPEC, N, window="closed")
    with pytest.raises(ValueError, match="interpolation"):
        StreamingObserver(th, SPEC, N, interpolation="spline")
    with pytest.raises(ValueError, match="window not covered"):
        StreamingObserver(th[th > 0], SPEC, N)
    with pytest.raises(ValueError, match="exceeds"):
        StreamingObserver(th, SPEC, N, lam=1e7)
    with pytest.raises(RuntimeError, match="window end"):
        StreamingObserver(th, SPEC, N).estimate()
