"""Throughput of the high-gain observer kernel (RK4, cubic half steps).

Prints samples/s (one sample = one RK4 step of one cycle) for

* one cycle on one core (``numba.set_num_threads(1)``; a lone cycle runs the single-cycle
  kernel, latency bound),
* 1000 cycles at once on one core and on all cores (``enclosed_mass.estimators.hgo.kernel.observe_batch_rk4``: lane
  groups of 8 cycles in lock-step; targets >= 5e7 samples/s per core, >= 1e7 overall),
* a plain vectorised-numpy version (loop over samples, vectorised over cycles) and the
  numba / numpy ratio.

Run: ``PYTHONPATH=src python benchmarks/bench_observer.py``
"""

from __future__ import annotations

import math
import os
import time

import numba
import numpy as np

from enclosed_mass.estimators.hgo import kernel as kernels
from enclosed_mass.models.description import load_engine
from enclosed_mass.estimators.hgo import observer_coefficients
from enclosed_mass.models.reduced_model import simulate_reduced

N_RPM = 2000.0
RES_DEG = 0.1
LAM = 2e4


def setup(n_cycles):
    spec = load_engine()
    g, ht, gas = spec.geometry, spec.heat_transfer, spec.gas
    ivc, ign = spec.valves.intake.closes, spec.combustion.ignition
    d = math.radians(RES_DEG)
    th = ivc + d * np.arange(int((ign - ivc) / d) + 1)
    sol = simulate_reduced(th, 1e5, 340.0, g, N_RPM, gas.r, gas.cv, ht.k1, ht.k0,
                           ht.wall_temperature)
    rng = np.random.default_rng(0)
    Y = sol.pressure * (1 + 1e-5 * rng.standard_normal((n_cycles, th.size)))
    args = (g, N_RPM, gas.r, gas.cv, ht.k1, ht.k0, ht.wall_temperature)
    cg = observer_coefficients(th, *args)
    cm = observer_coefficients(th[:-1] + 0.5 * d, *args)
    h = d / cg.omega
    z10 = Y[:, 0].copy()
    z20 = cg.z2_scale[0] * Y[:, 0] * 300.0
    return Y, cg, cm, h, z10, z20


def run_numba(Y, cg, cm, h, z10, z20):
    out = [np.empty_like(Y), np.empty_like(Y), np.empty(Y.shape, np.int8)]
    kernels.observe_batch_rk4(Y, np.zeros((Y.shape[0], 0)),
                              kernels.ObserverField(cg.alpha, cm.alpha, cg.beta, cm.beta, cg.a2, cm.a2, cg.z2_scale, h),
                              kernels.ObserverSettings(LAM * math.sqrt(2), LAM**2, True, 150.0, 4000.0, 1e5),
                              z10, z20, kernels.ObserverOutput(*out))
    return out


def run_numpy(Y, cg, cm, h, z10, z20):
    """Same RK4 (no heat release), vectorised over cycles with numpy."""
    l1, l2 = LAM * math.sqrt(2), LAM**2
    n = Y.shape[1]
    Ym = np.empty((Y.shape[0], n - 1))
    Ym[:, 1:-1] = (9 * (Y[:, 1:-2] + Y[:, 2:-1]) - Y[:, :-3] - Y[:, 3:]) / 16
    Ym[:, 0] = (5 * Y[:, 0] + 15 * Y[:, 1] - 5 * Y[:, 2] + Y[:, 3]) / 16
    Ym[:, -1] = (Y[:, -4] - 5 * Y[:, -3] + 15 * Y[:, -2] + 5 * Y[:, -1]) / 16
    z1 = np.empty_like(Y)
    z2 = np.empty_like(Y)
    a, b = z10.copy(), z20.copy()

    def f(u, v, al, be, y):
        e = y - u
        return v + al * u + l1 * e, be * v + 2 * v * v / u + l2 * e

    for i in range(n):
        z1[:, i], z2[:, i] = a, b
        if i == n - 1:
            break
        k11, k12 = f(a, b, cg.alpha[i], cg.beta[i], Y[:, i])
        k21, k22 = f(a + 0.5 * h * k11, b + 0.5 * h * k12, cm.alpha[i], cm.beta[i], Ym[:, i])
        k31, k32 = f(a + 0.5 * h * k21, b + 0.5 * h * k22, cm.alpha[i], cm.beta[i], Ym[:, i])
        k41, k42 = f(a + h * k31, b + h * k32, cg.alpha[i + 1], cg.beta[i + 1], Y[:, i + 1])
        a = a + h / 6 * (k11 + 2 * (k21 + k31) + k41)
        b = b + h / 6 * (k12 + 2 * (k22 + k32) + k42)
    return z1, z2


def rate(fn, data, repeat=5):
    fn(*data)  # warm-up / compile
    best = math.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn(*data)
        best = min(best, time.perf_counter() - t)
    return data[0].size / best, best


def main():
    n_threads = numba.config.NUMBA_NUM_THREADS
    one = setup(1)
    many = setup(1000)
    print(f"observer RK4 (cubic half steps), {RES_DEG} CAD, {N_RPM:g} rpm, "
          f"window {one[0].shape[1]} samples/cycle; load average {os.getloadavg()[0]:.2f} "
          f"on {os.cpu_count()} CPUs")
    numba.set_num_threads(1)
    r1, _ = rate(run_numba, one, repeat=50)
    rb1, tb1 = rate(run_numba, many, repeat=9)
    numba.set_num_threads(n_threads)
    rbn, tbn = rate(run_numba, many, repeat=9)
    rnp1, _ = rate(run_numpy, one, repeat=3)
    rnp, tnp = rate(run_numpy, many, repeat=2)
    z_nb = run_numba(*many)
    z_np = run_numpy(*many)
    dev = np.max(np.abs(z_nb[1] / z_np[1] - 1))
    print(f"  numba, 1 cycle,    1 thread : {r1:10.3e} samples/s")
    print(f"  numba, 1000 cycles, 1 thread : {rb1:10.3e} samples/s ({tb1 * 1e3:.1f} ms)"
          f"  target 5e7 per core: {'met' if rb1 >= 5e7 else 'NOT met'}")
    print(f"  numba, 1000 cycles, {n_threads} threads: {rbn:10.3e} samples/s ({tbn * 1e3:.1f} ms)"
          f"  target 1e7: {'met' if rbn >= 1e7 else 'NOT met'}; speed-up {rbn / rb1:.2f}x")
    print(f"  numpy, 1 cycle               : {rnp1:10.3e} samples/s")
    print(f"  numpy, 1000 cycles           : {rnp:10.3e} samples/s ({tnp * 1e3:.1f} ms)")
    print(f"  ratio numba(1 thread)/numpy, 1000 cycles: {rb1 / rnp:.1f}x; 1 cycle: {r1 / rnp1:.0f}x")
    print(f"  max relative deviation numba vs numpy zhat2: {dev:.1e}")


if __name__ == "__main__":
    main()
