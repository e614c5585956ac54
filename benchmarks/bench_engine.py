"""Speed of the virtual engine: one cycle at 0.1 deg, one converged point, a 100-point map.

Targets (issue 2): one cycle in under 20 ms on one core; a 100-point operating map of
5 cycles each in under 10 s. Prints the figures and their ratio to the targets.

    python benchmarks/bench_engine.py
"""

import math
import time

import numpy as np

from enclosed_mass.models import virtual_engine as E
from enclosed_mass.models.description import load_engine


def best_of(fn, n=5):
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main():
    spec = load_engine()
    pt = E.default_point(spec, 2000.0, intake_pressure=0.8e5)
    E.simulate_cycle(spec, pt)  # compile / load the numba cache
    model = E._build_model(spec, pt, "woschni", "constant")
    y, *_ = E._converge(model, None, 1e-3, 40)
    grid = E._grid(math.radians(0.1))
    t_cycle = best_of(lambda: E._run_cycle(model, y, grid))
    t_cycle_coarse = best_of(lambda: E._run_cycle(model, y))
    t_point = best_of(lambda: E.simulate_cycle(spec, pt))
    t_imep = best_of(lambda: E.solve_operating_point(spec, 2000.0, 10e5, ignition=math.radians(-5.0)), n=3)

    speeds = np.linspace(1000, 6000, 10)
    pressures = np.linspace(0.3e5, 1.0e5, 10)
    t0 = time.perf_counter()
    for n in speeds:
        state = None
        for p in pressures:
            m = E._build_model(spec, E.default_point(spec, n, intake_pressure=p), "woschni", "constant")
            state = state if state is not None else E._initial_state(m)
            for _ in range(5):
                state, _, _ = E._run_cycle(m, state)
    t_map = time.perf_counter() - t0

    print("virtual engine speed (one core)")
    print(f"  one cycle, 0.1 deg output (7201 samples): {1e3 * t_cycle:7.2f} ms   target 20 ms  ratio {t_cycle / 0.020:.2f}")
    print(f"  one cycle, no dense output:              {1e3 * t_cycle_coarse:7.2f} ms")
    print(f"  converged point incl. 0.1 deg trace:     {1e3 * t_point:7.2f} ms")
    print(f"  IMEP target solved (Case 1):             {1e3 * t_imep:7.2f} ms")
    print(f"  100-point map x 5 cycles:                {t_map:7.2f} s    target 10 s   ratio {t_map / 10:.2f}")


if __name__ == "__main__":
    main()
