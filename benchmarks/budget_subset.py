"""The error budget on a sample subset against every sample, on 0.1 deg data of the mismatch bench.

    python benchmarks/budget_subset.py [--cycles N]

On finer data the budget's coarser-step (motored) models run on samples up to
``NumericalSettings.budget_sample_step`` apart, their sums over the samples taken with cubic
quadrature weights (``uncertainty.quadrature_subset``). For every condition of the independent
mismatch bench (Cantera plant; the start-at-IVC one keeps its 1 deg), resampled at 0.1 deg, this
runs ``mle`` and ``ekf`` (compression window, one call per cycle with that cycle's drawn
prior) with the default settings and with every sample (the option ``settings`` with
``budget_sample_step`` 0) and prints the largest change of the standard error (relative) and of
the mass (in standard errors), the status changes, and the CPU time per cycle of both in the
same process (the baseline: every sample).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

import numpy as np

from enclosed_mass.estimators import estimate
from enclosed_mass.estimators.settings import DEFAULT_SETTINGS
from enclosed_mass.studies import mismatch as mm

EVERY_SAMPLE = dataclasses.replace(DEFAULT_SETTINGS, budget_sample_step=0.0)


def _run(tr, cond, method, settings):
    p = np.vstack(tr["pressure"])
    out, cpu = [], 0.0
    for c in range(p.shape[0]):
        kw = dict(method=method, window="compression", prior_temperature=float(tr["priors"][c]),
                  prior_temperature_std=mm.PRIOR_TEMPERATURE_STD, settings=settings)
        if c == 0:  # models built and compiled outside the clock
            estimate((tr["theta"], p[:1]), tr["spec"], cond.speed_rpm, **kw)
        t0 = time.process_time()
        out.append(estimate((tr["theta"], p[c:c + 1]), tr["spec"], cond.speed_rpm, **kw)[0])
        cpu += time.process_time() - t0
    return out, cpu


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=6, help="cycles per condition (default 6)")
    args = ap.parse_args(argv)
    worst_se, worst_mass, changed, n = {}, {}, 0, 0
    cpu = {}
    for cond in mm.conditions(False):
        if not cond.start_at_ivc:
            cond = dataclasses.replace(cond, resolution=math.radians(0.1))
        tr = mm.condition_traces(cond, args.cycles, mm.SEED)
        for method in ("mle", "ekf"):
            every, t_every = _run(tr, cond, method, EVERY_SAMPLE)
            subset, t_subset = _run(tr, cond, method, DEFAULT_SETTINGS)
            a, b = cpu.get(method, (0.0, 0.0))
            cpu[method] = (a + t_every, b + t_subset)
            for e, s in zip(every, subset):
                n += 1
                if e.status != s.status:
                    changed += 1
                    print(f"status changed: {cond.name}, {method}: {e.status} -> {s.status}")
                elif e.ok:
                    worst_se[method] = max(worst_se.get(method, 0.0), abs(s.standard_error / e.standard_error - 1))
                    worst_mass[method] = max(worst_mass.get(method, 0.0), abs(s.mass - e.mass) / e.standard_error)
    print(f"{n} cycles (mle and ekf), status changes {changed}")
    for method in sorted(worst_se):
        every, subset = cpu[method]
        print(f"{method}: standard error within {worst_se[method]:.1e} relative, mass within "
              f"{worst_mass[method]:.1e} SE of the every-sample budget; CPU {subset / every:.2f}x the every-sample "
              f"run ({subset * 1e3 / (n / 2):.2f} against {every * 1e3 / (n / 2):.2f} ms per cycle)")


if __name__ == "__main__":
    main()
