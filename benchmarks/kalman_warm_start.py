"""The Kalman filters' warm-started smoother against a cold start per cycle, on the mismatch bench's plant.

    python benchmarks/kalman_warm_start.py [--cycles N]

In one call over several cycles, ``ekf`` and ``ukf`` start the smoother of each cycle after the
first from the last ok cycle's smoothed fit (as ``mle`` does); one call per cycle starts it from
that cycle's filtered state. Over every fixed (not drawn) condition of the bench
(:mod:`enclosed_mass.studies.mismatch`: independent Cantera plant, the user's engine file), N
cycles each (default 20), one IVC-temperature prior per condition (the cycles' mean, so both
runs solve the same problem), this prints the status changes and, per cycle ok in both, the
smoothed mass difference in the fit's standard error and the reported mass and standard error
differences (the optimum does not depend on the start beyond the solver's tolerance,
``mle_solver.STEP_TOL`` = 1e-3 standard errors, per run). The time it saves:
``bench_kalman.py --timing-only`` (one call over 20 cycles).
"""

from __future__ import annotations

import argparse

import numpy as np

from enclosed_mass.estimators import estimate
from enclosed_mass.studies import mismatch as mm


def run(n_cycles: int = 20) -> dict:
    rows, statuses, total = [], [], 0
    for k, cond in enumerate(mm.conditions(False)):
        if cond.drawn:
            continue
        tr = mm.condition_traces(cond, n_cycles, mm.SEED + 7919 * k)
        p = np.vstack(tr["pressure"])
        for method in ("ekf", "ukf"):
            kw = dict(method=method, prior_temperature=float(np.mean(tr["priors"])),
                      prior_temperature_std=mm.PRIOR_TEMPERATURE_STD)
            one = list(estimate((tr["theta"], p), tr["spec"], cond.speed_rpm, **kw))
            each = [estimate((tr["theta"], p[i][None]), tr["spec"], cond.speed_rpm, **kw)[0] for i in range(n_cycles)]
            for a, b in zip(one, each):
                total += 1
                if a.status != b.status:
                    statuses.append((cond.name, method, a.status, b.status))
                elif a.ok:
                    ea, eb = a.diagnostics.extras, b.diagnostics.extras
                    rows.append((abs(ea["smoothed_mass"] - eb["smoothed_mass"]) / eb["smoothed_mass_std"],
                                 abs(a.mass - b.mass) / b.standard_error,
                                 abs(a.standard_error - b.standard_error) / b.standard_error, cond.name, method))
    return dict(total=total, statuses=statuses, rows=rows)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=20, help="cycles per condition (default 20)")
    r = run(ap.parse_args(argv).cycles)
    rows = r["rows"]
    print(f"{r['total']} cycles (ekf and ukf), status changes {len(r['statuses'])}, ok in both {len(rows)}")
    for s in r["statuses"]:
        print("  status", *s)
    if rows:
        fit = np.array([x[0] for x in rows])
        worst = max(rows, key=lambda x: x[1])
        print(f"smoothed mass, warm - cold [fit standard errors]: median {np.median(fit):.2g}, "
              f"p99 {np.percentile(fit, 99):.2g}, largest {fit.max():.2g}")
        print(f"reported mass [standard errors]: largest {worst[1]:.2g} ({worst[3]} / {worst[4]}); "
              f"standard error, relative: largest {max(x[2] for x in rows):.2g}")


if __name__ == "__main__":
    main()
