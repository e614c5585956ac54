"""Why a heat-transfer scale pinned on its upper bound is ``model_misfit`` (the default mle).

On the mismatch bench's drawn-description conditions (every ``[uncertainty]`` quantity drawn per
cycle, studies.mismatch), the default's cycles are split by whether the fit's heat-transfer
scale ended on its upper bound; for each group the fit's own mass (kept in the diagnostics
when the status is ``model_misfit``) is compared with the cycle's true mass, against the total
standard error the budget computed. Prints bias, RMS z and 95 % coverage per group.

    python benchmarks/heat_scale_bound.py [--cycles 200]
"""
import argparse
import math

import numpy as np

from enclosed_mass.studies import mismatch as mm
from enclosed_mass.studies.harness import run_cycles


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=200, help="cycles per drawn condition (the bench's 200)")
    a = ap.parse_args()
    conds = mm.conditions()
    m = mm.METHODS[0]
    for k, cond in enumerate(conds):
        if not cond.drawn:
            continue
        tr = mm.condition_traces(cond, a.cycles, mm.SEED + 7919 * k)  # the bench's seeds
        groups = {"upper bound (model_misfit)": [], "inside or lower bound (ok)": []}
        cycles, _ = run_cycles(m.method, m.window, tr["theta"], tr["pressure"][:a.cycles], tr["priors"][:a.cycles],
                               tr["spec"], cond.speed_rpm, **m.options)
        for i, (c, _msg) in enumerate(cycles):
            d = c.diagnostics if c is not None else {}
            if c is None or "standard_error_total" not in d:
                continue
            err = d["mass"] / tr["truths"][i] - 1
            z = (d["mass"] - tr["truths"][i]) / d["standard_error_total"]
            at = d["heat_transfer_scale"] >= 9.99
            groups["upper bound (model_misfit)" if at else "inside or lower bound (ok)"].append((err, z, c.status))
        print(f"{cond.name} ({a.cycles} cycles):")
        for name, rows in groups.items():
            if not rows:
                print(f"  {name}: none")
                continue
            e, z = np.array([r[0] for r in rows]), np.array([r[1] for r in rows])
            statuses = {s: sum(1 for r in rows if r[2] == s) for s in {r[2] for r in rows}}
            print(f"  {name}: {len(rows)} cycles {statuses}; bias {100 * e.mean():+.1f} %, RMS z "
                  f"{math.sqrt(np.mean(z**2)):.2f}, 95 % coverage {100 * np.mean(np.abs(z) < 1.96):.0f} %")


if __name__ == "__main__":
    main()
