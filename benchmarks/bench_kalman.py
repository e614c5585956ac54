"""The Kalman filters (ekf, ukf) on the independent mismatch bench, and their time per cycle.

    python benchmarks/bench_kalman.py [--quick] [--cycles N] [--out FILE.json] [--timing-only]

Runs :func:`enclosed_mass.studies.mismatch.run_condition` with the ekf and ukf entries of
the bench only (same traces, seed and metrics as ``bench_mismatch.py``) and prints per
condition: bias, RMS, bound, median standard error, coverage, confident wrong numbers
(status ok, |error| > 10 % and > 3 SE), statuses; then a summary per method (``--out``: the
records with every cycle's mass, standard error [kg], status, settled angle and message, to compare two
versions cycle by cycle). Last, the CPU time
(``time.process_time``, this process only) per cycle of each filter on a 0.1 deg and a 0.5 deg
compression window, in one call (best of 5) and with one call per cycle, and its ratio to the
baseline run in the same process, the default ``mle`` on the same window and traces (issue 11's
target at 0.1 deg: <= 1 ms).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

import numpy as np

from enclosed_mass.studies import mismatch as mm


def _f(x, scale=100.0, digits=1):
    return "-" if x is None or not math.isfinite(x) else f"{x * scale:.{digits}f}"


def _per_cycle(cycles):
    """Each cycle's mass and standard error [kg], status, settled angle [rad] and message (or the
    call's error)."""
    return [dict(mass=c.mass, standard_error=c.standard_error, status=c.status, settled_angle=c.settled_angle,
                 message=c.message) if c is not None
            else dict(mass=math.nan, standard_error=math.nan, status="error", settled_angle=math.nan, message=err)
            for c, err in cycles]


def run_bench(quick: bool, n_cycles: int | None):
    methods = tuple(m for m in mm.METHODS if m.method in ("ekf", "ukf"))
    n = n_cycles or (3 if quick else 40)
    rows = []
    metrics = mm.metrics

    def metrics_and_cycles(truth, cycles):
        # the per-cycle results go into the JSON too (to compare two versions cycle by cycle)
        return {**metrics(truth, cycles), "cycles": _per_cycle(cycles)}

    for cond in mm.conditions(quick):
        mm.metrics = metrics_and_cycles
        try:
            rec = mm.run_condition(cond, n, mm.SEED, methods=methods)
        finally:
            mm.metrics = metrics
        for name, r in rec["methods"].items():
            r["target"] = mm.meets_target(r)
            rows.append((cond.name, name, r))
            print(f"{cond.name[:44]:44s} {name:4s} bias {_f(r['bias']):>6s} RMS {_f(r['rms']):>5s} "
                  f"CRB {_f(r['bound']):>4s} SE {_f(r['median_se'], digits=2):>5s} cov {_f(r['coverage'], 100, 0):>3s} "
                  f"CWN {r['confident_wrong']:2d} {'met' if r['target'] else 'no ':3s} "
                  f"{' '.join(f'{k}:{v}' for k, v in sorted(r['status'].items()))}  {r['seconds']:.1f} s",
                  flush=True)
    print()
    for name in sorted({m for _, m, _ in rows}):
        rs = [r for _, m, r in rows if m == name]
        cov = [r["coverage"] for r in rs if math.isfinite(r["coverage"])]
        n_ok = sum(r["n_ok"] for r in rs)
        print(f"{name}: target met {sum(r['target'] for r in rs)}/{len(rs)}, RMS <= 5 % "
              f"{sum(1 for r in rs if math.isfinite(r['rms']) and r['rms'] <= 0.05)}/{len(rs)}, "
              f"coverage 90-98 % {sum(1 for c in cov if 0.90 <= c <= 0.98)}/{len(cov)} "
              f"(median {np.median(cov) * 100 if cov else math.nan:.0f} %), median RMS "
              f"{np.nanmedian([r['rms'] for r in rs]) * 100 if n_ok else math.nan:.1f} %, confident wrong "
              f"{sum(r['confident_wrong'] for r in rs)}, numbers {n_ok}/{sum(r['n'] for r in rs)}")
    return rows


class _BudgetClock:
    """CPU time spent in the error budget (``uncertainty.apply_error_budget``, not the filters'
    code) while installed in :mod:`enclosed_mass.estimators.ekf`."""

    def __init__(self):
        from enclosed_mass.estimators import ekf as ekf_module
        self.module, self.original, self.seconds = ekf_module, ekf_module.apply_error_budget, 0.0

    def __enter__(self):
        def timed(*args, **kwargs):
            c = time.process_time()
            try:
                return self.original(*args, **kwargs)
            finally:
                self.seconds += time.process_time() - c
        self.module.apply_error_budget = timed
        return self

    def __exit__(self, *exc):
        self.module.apply_error_budget = self.original


#: best of this many timed calls (a shared machine's CPU time per call varies by up to 2x)
REPEATS = 5


def _best_cpu(fn, repeats=REPEATS):
    """Best CPU time [s] (``time.process_time``) of ``repeats`` calls of ``fn`` and its last result."""
    best, out = math.inf, None
    for _ in range(repeats):
        c = time.process_time()
        out = fn()
        best = min(best, time.process_time() - c)
    return best, out


def timing(n_cycles: int = 20, resolution_deg: float = 0.1):
    """CPU time per cycle [ms] of ekf and ukf on a compression-window trace of the plant, best
    of :data:`REPEATS` calls, and its ratio to the baseline run in the same process: the
    default ``mle`` over the same window and traces (the same information; its own target
    there is the same 1 ms)."""
    from enclosed_mass.estimators import estimate

    cond = mm.MismatchCondition(f"nominal, gas matched, {resolution_deg:g} deg", "nominal",
                                resolution=resolution_deg * math.pi / 180)
    tr = mm.condition_traces(cond, n_cycles, mm.SEED)
    data = (tr["theta"], np.vstack(tr["pressure"]))
    out = {}
    kw0 = dict(window="compression", prior_temperature=float(tr["priors"][0]),
               prior_temperature_std=mm.PRIOR_TEMPERATURE_STD)
    estimate((tr["theta"], tr["pressure"][0][None, :]), tr["spec"], cond.speed_rpm, method="mle", **kw0)  # compile
    base, _ = _best_cpu(lambda: estimate(data, tr["spec"], cond.speed_rpm, method="mle", **kw0))
    base = base / n_cycles * 1e3
    print(f"baseline: mle, compression window, {base:.2f} ms CPU per cycle at {resolution_deg:g} deg "
          f"(best of {REPEATS}; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    for method in ("ekf", "ukf"):
        kw = dict(method=method, **kw0)
        estimate((tr["theta"], tr["pressure"][0][None, :]), tr["spec"], cond.speed_rpm, **kw)  # compile
        t0 = time.perf_counter()
        cpu, res = _best_cpu(lambda kw=kw: estimate(data, tr["spec"], cond.speed_rpm, **kw))
        dt = (time.perf_counter() - t0) / REPEATS / n_cycles * 1e3
        cpu = cpu / n_cycles * 1e3
        with _BudgetClock() as clock:
            estimate(data, tr["spec"], cond.speed_rpm, **kw)
        budget = clock.seconds / n_cycles * 1e3
        # one call per cycle (a prior per cycle, as the bench): the models are cached across calls
        cpu_single, _ = _best_cpu(lambda kw=kw: [estimate((tr["theta"], p[None, :]), tr["spec"], cond.speed_rpm, **kw)
                                           for p in tr["pressure"]], repeats=2)
        cpu_single = cpu_single / n_cycles * 1e3
        out[method] = cpu
        st = {}
        for c in res:
            st[c.status] = st.get(c.status, 0) + 1
        print(f"{method}: {cpu:.2f} ms CPU per cycle, {cpu / base:.2f}x the baseline (best of {REPEATS}; the error "
              f"budget about {budget:.2f} ms of it; {dt:.2f} ms wall on average; {cpu_single:.2f} ms CPU with one "
              f"call per cycle) at {resolution_deg:g} deg over the compression window ({tr['theta'].size} samples "
              f"per trace; statuses {st}; target <= 1 ms: {'met' if cpu <= 1.0 else 'NOT met'})")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the bench's quick condition set, 3 cycles")
    ap.add_argument("--cycles", type=int, default=None, help="cycles per condition (default 3 quick, 40 full)")
    ap.add_argument("--out", default=None, help="write the per-condition records as JSON")
    ap.add_argument("--timing-only", action="store_true")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    if not args.timing_only:
        rows = run_bench(args.quick, args.cycles)
        if args.out:
            with open(args.out, "w") as fh:
                json.dump([{"condition": c, "method": m, **{k: v for k, v in r.items()}} for c, m, r in rows], fh,
                          default=str, indent=1)
    timing(resolution_deg=0.1)
    timing(resolution_deg=0.5)
    print(f"wall time {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
