"""Mismatch bench (issue 8): every estimator on an independent Cantera plant with a user's engine file.

    python benchmarks/bench_mismatch.py [--quick] [--cycles N] [--out DIR] [--group NAME ...] [--method NAME ...]

Writes DIR/report.md and DIR/results.json and prints the report, with the issue's targets
(default RMS <= 5 %, zero confident wrong numbers; 95 % coverage 90-98 % on the drawn-description
conditions, where every declared [uncertainty] quantity is drawn per cycle: 5x the cycles of the
others, 200 by default) checked per method, and the budget terms against the plant (each declared
quantity at +- one sigma on the plant against the `budget_<q>` the estimator reports).
"""

from __future__ import annotations

import argparse
import time

from enclosed_mass.studies.mismatch import run_mismatch_bench


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="reduced condition set, 3 cycles (< 1 min)")
    ap.add_argument("--cycles", type=int, default=None,
                    help="cycles per condition (default 3 quick, 40 full; drawn conditions 5x in a full run)")
    ap.add_argument("--out", default="mismatch-out", help="output directory")
    ap.add_argument("--group", action="append", default=None,
                    help="run only this condition group (repeatable), e.g. 'drawn description'")
    ap.add_argument("--method", action="append", default=None,
                    help="run only this bench method (repeatable), e.g. mle-compression")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    c0 = time.process_time()
    res = run_mismatch_bench(args.out, quick=args.quick, n_cycles=args.cycles, groups=args.group, methods=args.method)
    print((open(f"{args.out}/report.md").read()))
    n_wrong = sum(r["confident_wrong"] for rec in res["records"] for r in rec["methods"].values())
    print(f"confident wrong numbers on the bench: {n_wrong} (target 0)")
    print(f"wall time {time.perf_counter() - t0:.1f} s, CPU time of this process {time.process_time() - c0:.1f} s "
          f"({'quick' if args.quick else 'full'}; quick target < 60 s)")


if __name__ == "__main__":
    main()
