"""Observer throughput, chunked batch memory and streaming step cost, in one run.

Prints

(a) observer samples/s per core (one sample = one RK4 step of one cycle): the numba
    kernel (``enclosed_mass.estimators.hgo.kernel.observe_batch_rk4``: 8 cycles per lane group in lock-step, SIMD
    across the lanes, lane groups over the threads) on 1 thread, against the previous
    production path (one cycle per row, ``enclosed_mass.estimators.hgo.kernel.observe_cycle_rk4`` in a ``prange``; its
    serial chain of divisions and multiply-adds makes it latency bound) and the plain
    vectorised-numpy version of ``bench_observer.py``; the 2-thread speed-up
    (``numba.set_num_threads(1)`` vs 2) next to what a trivially parallel loop gets on the
    machine at that moment. Targets: >= 5e7 samples/s per core, >= 1.8x on 2 cores. The
    flag-free lock-step prototype that motivated the lane kernel is kept for reference;
(b) ``--cycles`` (default 1e6) synthetic cycles estimated chunked by the observer through
    :func:`enclosed_mass.batch.estimate_chunks` (``chunk_cycles`` per call, rows written to
    a CSV), with the peak resident memory (``ru_maxrss``; target < 1 GB);
(c) the streaming observer's cost per sample [ns]: a Python-level ``step()`` call and the
    compiled ``step_many`` loop.

The machine's load average is printed first: other processes on the cores distort (a).

Run: ``PYTHONPATH=src python benchmarks/bench_batch.py [--cycles N] [--chunk-cycles K]``
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

import numba
import numpy as np
from numba import njit, prange

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_observer as bo  # noqa: E402

from enclosed_mass.batch import estimate_chunks  # noqa: E402
from enclosed_mass.models.description import load_engine  # noqa: E402
from enclosed_mass.estimators.hgo import StreamingObserver  # noqa: E402
from enclosed_mass.estimators.hgo import kernel as kernels  # noqa: E402
from enclosed_mass.models.reduced_model import simulate_reduced  # noqa: E402

LANES = 8


# ----------------------------------------------------------------- (a) reference kernels
@njit(cache=True, parallel=True)
def row_by_row_rk4(y, q, field, settings, z10, z20, out):
    """The previous ``observe_batch_rk4``: the single-cycle kernel row by row (before)."""
    for c in prange(y.shape[0]):
        kernels.observe_cycle_rk4(y[c], q[c], field, settings, z10[c], z20[c],
                                  kernels.ObserverOutput(out.z1[c], out.z2[c], out.flag[c]))


def run_row_by_row(Y, cg, cm, h, z10, z20):
    out = [np.empty_like(Y), np.empty_like(Y), np.empty(Y.shape, np.int8)]
    row_by_row_rk4(Y, np.zeros((Y.shape[0], 0)),
                   kernels.ObserverField(cg.alpha, cm.alpha, cg.beta, cm.beta, cg.a2, cm.a2, cg.z2_scale, h),
                   kernels.ObserverSettings(bo.LAM * math.sqrt(2), bo.LAM**2, True, 150.0, 4000.0, 1e5),
                   z10, z20, kernels.ObserverOutput(*out))
    return out


@njit(cache=True, parallel=True)
def lockstep_rk4(Y, alpha, alpha_m, beta, beta_m, h, l1, l2, z10, z20, out_z1, out_z2):
    """Prototype only (not a replacement): the kernel's RK4 (cubic half steps, no heat
    release, no flags) with LANES cycles advanced together so that their independent
    dependency chains overlap in the CPU pipeline."""
    nc, n = Y.shape
    for blk in prange((nc + LANES - 1) // LANES):
        c0 = blk * LANES
        m = min(LANES, nc - c0)
        z1 = np.empty(LANES)
        z2 = np.empty(LANES)
        for k in range(m):
            z1[k] = z10[c0 + k]
            z2[k] = z20[c0 + k]
        for i in range(n):
            for k in range(m):
                out_z1[c0 + k, i] = z1[k]
                out_z2[c0 + k, i] = z2[k]
            if i == n - 1:
                break
            hh = 0.5 * h
            for k in range(m):
                y = Y[c0 + k]
                if i == 0:
                    ym = (5.0 * y[0] + 15.0 * y[1] - 5.0 * y[2] + y[3]) * 0.0625
                elif i == n - 2:
                    ym = (y[n - 4] - 5.0 * y[n - 3] + 15.0 * y[n - 2] + 5.0 * y[n - 1]) * 0.0625
                else:
                    ym = (9.0 * (y[i] + y[i + 1]) - y[i - 1] - y[i + 2]) * 0.0625
                a, b = z1[k], z2[k]
                e = y[i] - a
                k11 = b + alpha[i] * a + l1 * e
                k12 = beta[i] * b + 2.0 * b * b / a + l2 * e
                u, v = a + hh * k11, b + hh * k12
                e = ym - u
                k21 = v + alpha_m[i] * u + l1 * e
                k22 = beta_m[i] * v + 2.0 * v * v / u + l2 * e
                u, v = a + hh * k21, b + hh * k22
                e = ym - u
                k31 = v + alpha_m[i] * u + l1 * e
                k32 = beta_m[i] * v + 2.0 * v * v / u + l2 * e
                u, v = a + h * k31, b + h * k32
                e = y[i + 1] - u
                k41 = v + alpha[i + 1] * u + l1 * e
                k42 = beta[i + 1] * v + 2.0 * v * v / u + l2 * e
                s = h / 6.0
                z1[k] = a + s * (k11 + 2.0 * (k21 + k31) + k41)
                z2[k] = b + s * (k12 + 2.0 * (k22 + k32) + k42)


@njit(cache=True, parallel=True)
def _spin(n_tasks, n_iter):
    """Independent scalar work per task: the 2-thread speed-up the machine itself allows."""
    out = np.empty(n_tasks)
    for t in prange(n_tasks):
        x = 1.0 + t
        for _ in range(n_iter):
            x = x * 0.999999 + 1e-6
        out[t] = x
    return out


def machine_speedup(n_iter=20_000_000):
    best = {}
    for k in (1, 2):
        numba.set_num_threads(k)
        _spin(2, 10)
        t = time.perf_counter()
        _spin(2, n_iter)
        best[k] = time.perf_counter() - t
    return best[1] / best[2]


def run_lockstep(Y, cg, cm, h, z10, z20):
    o1, o2 = np.empty_like(Y), np.empty_like(Y)
    lockstep_rk4(Y, cg.alpha, cm.alpha, cg.beta, cm.beta, h, bo.LAM * math.sqrt(2), bo.LAM**2,
                 z10, z20, o1, o2)
    return o1, o2


def part_a():
    n_threads = numba.config.NUMBA_NUM_THREADS
    many = bo.setup(1000)
    n = many[0].shape[1]
    print(f"(a) observer RK4 (cubic half steps), {bo.RES_DEG} CAD, {bo.N_RPM:g} rpm, "
          f"{n} samples/cycle, 1000 cycles")
    numba.set_num_threads(1)
    r1, t1 = bo.rate(bo.run_numba, many, repeat=7)
    rr1, tr1 = bo.rate(run_row_by_row, many, repeat=7)
    rl1, _ = bo.rate(run_lockstep, many, repeat=7)
    numba.set_num_threads(min(2, n_threads))
    spin = machine_speedup() if n_threads >= 2 else 1.0
    numba.set_num_threads(min(2, n_threads))
    r2, t2 = bo.rate(bo.run_numba, many, repeat=7)
    rr2, _ = bo.rate(run_row_by_row, many, repeat=7)
    rl2, _ = bo.rate(run_lockstep, many, repeat=7)
    numba.set_num_threads(n_threads)
    load = os.getloadavg()[0]
    rnp, tnp = bo.rate(bo.run_numpy, many, repeat=2)
    z_nb = bo.run_numba(*many)[1]
    z_np = bo.run_numpy(*many)[1]
    z_ls = run_lockstep(*many)[1]
    o_new, o_old = bo.run_numba(*many), run_row_by_row(*many)
    same = all(np.array_equal(a, b, equal_nan=True) for a, b in zip(o_new, o_old))
    print(f"    numba kernel, 1 thread : {r1:10.3e} samples/s per core ({t1 * 1e3:.1f} ms; "
          f"{1e6 * t1 / 1000:.0f} us per {n}-sample window, "
          f"{1e6 * t1 / 1000 * 3000 / n:.0f} us per 3000-sample closed phase at 0.1 deg)"
          f"  target 5e7: {'met' if r1 >= 5e7 else 'NOT met'} ({r1 / 5e7:.2f}x)")
    print(f"    numba kernel, 2 threads: {r2:10.3e} samples/s, speed-up {r2 / r1:.2f}x"
          f"  target 1.8x: {'met' if r2 / r1 >= 1.8 else 'NOT met'} (a trivially parallel "
          f"loop gets {spin:.2f}x on this machine now; load average {load:.2f})")
    print(f"    before (row by row)    : {rr1:10.3e} samples/s on 1 thread "
          f"({1e6 * tr1 / 1000:.0f} us per window), {rr2:10.3e} on 2 ({rr2 / rr1:.2f}x); "
          f"lane kernel / row by row = {r1 / rr1:.2f}x; outputs identical: {same}")
    print(f"    numpy vectorised       : {rnp:10.3e} samples/s ({tnp * 1e3:.1f} ms); "
          f"numba(1 thread)/numpy = {r1 / rnp:.1f}x")
    print(f"    max relative deviation numba vs numpy zhat2: "
          f"{np.max(np.abs(z_nb / z_np - 1)):.1e}")
    print(f"    reference: {LANES} cycles in lock-step (prototype, no flags): "
          f"{rl1:10.3e} samples/s on 1 thread ({rl1 / r1:.1f}x the kernel), "
          f"{rl2:10.3e} on 2 ({rl2 / rl1:.2f}x); max rel. deviation "
          f"{np.max(np.abs(z_ls / z_nb - 1)):.1e}")
    return r1, r2


# ----------------------------------------------------------------- (b) chunked memory
def part_b(n_cycles, chunk):
    spec = load_engine()
    g, ht, gas = spec.geometry, spec.heat_transfer, spec.gas
    ivc, ign = spec.valves.intake.closes, spec.combustion.ignition
    d = math.radians(bo.RES_DEG)
    # grid of the compression window plus 1 deg either side (what a reader would keep)
    th = (ivc - math.radians(1.0)) + d * np.arange(int((ign - ivc + math.radians(2.0)) / d) + 1)
    closed = th >= ivc - 1e-12
    base = np.full(th.size, 1.0e5)
    base[closed] = simulate_reduced(th[closed], 1e5, 330.0, g, bo.N_RPM, gas.r, gas.cv, ht.k1,
                                    ht.k0, ht.wall_temperature).pressure
    rng = np.random.default_rng(0)

    def chunks():
        for a in range(0, n_cycles, chunk):
            k = min(chunk, n_cycles - a)
            scale = 1.0 + 0.02 * rng.standard_normal(k)  # cycle-to-cycle mass variation
            yield np.arange(a + 1, a + k + 1), scale[:, None] * base[None, :]

    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    with tempfile.TemporaryDirectory() as tmp:
        out_csv = Path(tmp) / "rows.csv"
        t = time.perf_counter()
        with open(out_csv, "w", newline="") as out:
            counts = estimate_chunks(th, chunks(), spec, bo.N_RPM, out, method="hgo",
                                     estimate_options={"keep_traces": False},
                                     file_label="synthetic")
        dt = time.perf_counter() - t
        size = out_csv.stat().st_size
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"(b) {n_cycles:.3g} synthetic cycles x {th.size} samples, hgo, chunks of {chunk}: "
          f"{dt:.1f} s ({n_cycles * th.size / dt:.3e} samples/s overall, "
          f"{1e6 * dt / n_cycles:.1f} us/cycle), {size / 1e6:.0f} MB of CSV rows, status {counts}")
    print(f"    peak resident memory {peak:.0f} MB (before: {rss0:.0f} MB; one chunk's pressure "
          f"{chunk * th.size * 8 / 1e6:.0f} MB)  target < 1024 MB: "
          f"{'met' if peak < 1024 else 'NOT met'}")
    return peak


# ----------------------------------------------------------------- (c) streaming
def part_c():
    spec = load_engine()
    th = np.radians(-360.0 + bo.RES_DEG * np.arange(int(720 / bo.RES_DEG)))
    ivc, evo = spec.valves.intake.closes, spec.valves.exhaust.opens
    g, ht, gas = spec.geometry, spec.heat_transfer, spec.gas
    closed = (th >= ivc - 1e-12) & (th <= evo + 1e-12)
    p = np.full(th.size, 1e5)
    p[closed] = simulate_reduced(th[closed], 1e5, 330.0, g, bo.N_RPM, gas.r, gas.cv, ht.k1,
                                 ht.k0, ht.wall_temperature).pressure
    for interp in ("linear", "cubic"):
        obs = StreamingObserver(th, spec, bo.N_RPM, interpolation=interp)
        n_win = obs.window_theta.size
        i0 = int(np.searchsorted(th, obs.window_theta[0] - 1e-12))
        samples = [float(x) for x in p]
        step = obs.step
        out = np.empty(p.size)
        obs.step_many(p, out)
        best_py = best_win = best_all = math.inf
        win = np.ascontiguousarray(p[: i0 + n_win - 1])  # up to, not including, the window end
        pre = np.ascontiguousarray(p[:i0])
        for _ in range(20):
            obs.reset()
            t = time.perf_counter()
            for x in samples:
                step(x)
            best_py = min(best_py, time.perf_counter() - t)
            obs.reset()
            t = time.perf_counter()
            obs.step_many(p, out)
            best_all = min(best_all, time.perf_counter() - t)
            obs.reset()
            t = time.perf_counter()
            obs.step_many(win, out[: win.size])
            t_win = time.perf_counter() - t
            obs.reset()
            t = time.perf_counter()
            obs.step_many(pre, out[: pre.size])
            best_win = min(best_win, (t_win - (time.perf_counter() - t)) / (n_win - 1))
        print(f"(c) streaming ({interp}, latency {obs.latency} sample): Python step() "
              f"{1e9 * best_py / p.size:.0f} ns/sample; compiled step_many "
              f"{1e9 * best_all / p.size:.0f} ns/sample over the cycle, "
              f"{1e9 * best_win:.0f} ns per in-window RK4 step ({n_win} window samples)")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cycles", type=float, default=1e6, help="cycles of part (b)")
    ap.add_argument("--chunk-cycles", type=int, default=10000, help="cycles per chunk in (b)")
    ap.add_argument("--skip", default="", help="parts to skip, e.g. 'b'")
    a = ap.parse_args(argv)
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs "
          f"(numba threads {numba.config.NUMBA_NUM_THREADS}, layer "
          f"{numba.config.THREADING_LAYER})")
    if "a" not in a.skip:
        part_a()
    if "c" not in a.skip:
        part_c()
    if "b" not in a.skip:  # last: its peak memory is the process's
        part_b(int(a.cycles), a.chunk_cycles)


if __name__ == "__main__":
    main()
