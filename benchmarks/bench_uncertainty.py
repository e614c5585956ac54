"""MLE error budget on the virtual engine with one engine-description mismatch at a time.

The plant is enclosed_mass.models.virtual_engine (full cycle, LSODA, paper engine, 3000 rpm, IMEP 6 bar,
ignition -20 deg) with one quantity off by its declared size of issue 8; the estimator keeps
the nominal engine file (default [uncertainty] table). NOTE: the plant shares code with the
estimator's model (same Woschni law, same gas); independent plants are another matter.

Run:  python benchmarks/bench_uncertainty.py [cycles per condition, default 8]
Prints per window: RMS error [%], median standard error before (noise-only Fisher) and
after the budget [%], 95 % coverage before and after, confident wrong numbers (ok, |err| >
10 % and > 3 SE) before and after, and the statuses.
"""

from __future__ import annotations

import dataclasses
import math
import sys

import numpy as np

from enclosed_mass.models import virtual_engine as E
from enclosed_mass.models.description import load_engine
from enclosed_mass.estimators.ideal_gas import engine_prior_temperature
from enclosed_mass.estimators.mle import mle_estimate

DEG = math.pi / 180
IGN = -20 * DEG
SIGMA = 0.05e5


def conditions(spec):
    g, gas, ht = spec.geometry, spec.gas, spec.heat_transfer
    out = [("nominal", spec, {})]
    for s in (+1, -1):
        out += [
            (f"CR {s * 0.5:+g}", spec.replace(geometry=dataclasses.replace(g, compression_ratio=g.compression_ratio
                                                                           + s * 0.5)), {}),
            (f"TDC {s * 0.5:+g} deg", spec, {"phase": s * 0.5 * DEG}),
            (f"cv {s * 2:+g} %", spec.replace(gas=dataclasses.replace(gas, cv=gas.cv * (1 + s * 0.02))), {}),
            (f"wall T {s * 50:+g} K", spec.replace(heat_transfer=dataclasses.replace(
                ht, wall_temperature=ht.wall_temperature + s * 50)), {}),
            (f"prior {s * 15:+g} K", spec, {"prior": s * 15.0}),
            (f"offset {s * 0.1:+g} bar", spec, {"offset": s * 0.1e5}),
        ]
    return out


def main(n_cycles=8):
    nominal = load_engine("paper-si-1.2")
    nominal = nominal.replace(combustion=dataclasses.replace(nominal.combustion, ignition=IGN))
    rng = np.random.default_rng(2024)
    rows = {w: [] for w in ("compression", "closed")}
    for label, plant, extra in conditions(nominal):
        trace, summ = E.solve_operating_point(plant, 3000.0, 6e5, ignition=IGN, resolution=0.2 * DEG, gas="constant")
        m_true = summ.trapped_mass
        theta = trace.theta
        p = trace.pressure
        if "phase" in extra:  # the data's angle labels are off by the phase error
            p = np.interp(theta, theta - extra["phase"], p)
        p = p[None, :] + SIGMA * rng.standard_normal((n_cycles, theta.size)) + extra.get("offset", 0.0)
        prior = engine_prior_temperature(nominal) + extra.get("prior", 0.0)
        if "prior" in extra:  # the prior is off from the plant's true IVC temperature
            prior = summ.temperature_ivc + extra["prior"]
        for window in rows:
            res = mle_estimate(theta, p, nominal, 3000.0, window=window, gas="constant", prior_temperature=prior)
            for c in res:
                d = c.diagnostics
                rows[window].append((label, c.status, c.mass, c.standard_error, d.get("mass", math.nan),
                                     d.get("standard_error_fisher", d.get("mass_std", math.nan)), m_true,
                                     d.get("estimate_source", "")))
    for window, r in rows.items():
        print(f"\n== mle, window {window}: {len(r)} cycles, sigma {SIGMA * 1e-5:g} bar ==")
        status = [x[1] for x in r]
        print("statuses:", {s: status.count(s) for s in sorted(set(status))},
              "| ideal-gas fallback:", sum(x[7] == "ideal-gas-ivc" for x in r))
        fit_m = np.array([x[4] for x in r])
        fisher = np.array([x[5] for x in r])
        truth = np.array([x[6] for x in r])
        # the former "ok": a fit that converged off the bounds (the budget decides the rest now)
        fitted = np.isfinite(fit_m) & np.isfinite(fisher) & np.isin(status, ["ok", "model_misfit",
                                                                              "implausible_temperature"])
        e0 = (fit_m - truth)[fitted]
        se0 = fisher[fitted]
        ok = np.array([x[1] == "ok" for x in r])
        m1 = np.array([x[2] for x in r])[ok]
        se1 = np.array([x[3] for x in r])[ok]
        e1 = m1 - truth[ok]
        t = truth[fitted]
        print(f"before (fit, noise-only SE, every fitted cycle ok): RMS {100 * np.sqrt(np.mean((e0 / t) ** 2)):.2f} %, "
              f"median SE {100 * np.median(se0 / t):.2f} %, coverage {100 * np.mean(np.abs(e0) < 1.96 * se0):.1f} %, "
              f"confident wrong {int(np.sum((np.abs(e0 / t) > 0.1) & (np.abs(e0) > 3 * se0)))}")
        t1 = truth[ok]
        print(f"after (budget, ok cycles):                         RMS {100 * np.sqrt(np.mean((e1 / t1) ** 2)):.2f} %, "
              f"median SE {100 * np.median(se1 / t1):.2f} %, coverage {100 * np.mean(np.abs(e1) < 1.96 * se1):.1f} %, "
              f"confident wrong {int(np.sum((np.abs(e1 / t1) > 0.1) & (np.abs(e1) > 3 * se1)))}")
        print(f"{'condition':16s} {'err before %':>12s} {'SE before %':>11s} {'err after %':>11s} {'SE after %':>10s}  statuses")
        for label in dict.fromkeys(x[0] for x in r):
            sel = [x for x in r if x[0] == label]
            fit_sel = [x for x in sel if x[1] != "diverged"]
            eb = np.mean([(x[4] - x[6]) / x[6] for x in fit_sel]) * 100 if fit_sel else math.nan
            sb = np.median([x[5] / x[6] for x in fit_sel]) * 100 if fit_sel else math.nan
            oks = [x for x in sel if x[1] == "ok"]
            ea = np.mean([(x[2] - x[6]) / x[6] for x in oks]) * 100 if oks else math.nan
            sa = np.median([x[3] / x[6] for x in oks]) * 100 if oks else math.nan
            st = [x[1] for x in sel]
            print(f"{label:16s} {eb:12.2f} {sb:11.2f} {ea:11.2f} {sa:10.2f}  {dict((s, st.count(s)) for s in set(st))}")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 8)
