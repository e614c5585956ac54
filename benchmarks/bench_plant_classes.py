"""Plant classes bench (issue 19, item 6): every estimator on the independent plant's classes of data.

    python benchmarks/bench_plant_classes.py [--quick] [--methods mle,ekf,ukf,hgo,ideal-gas-ivc]
        [--classes mean-1deg,...] [--items N] [--json OUT] [--no-cache] [--no-yanmar] [--data DIR]

Classes (studies/plant_classes.py): ensemble-mean cycles at 1 and 0.25 deg, closed-cycle-only
exports, a large-bore boosted CI engine (4-point boost sweep, mean cycles at 1 deg starting at
IVC), HCCI with 30-49 % burned gas, an unpegged single cycle (-0.2 bar), data in MPa through the
reader, and a per-cycle mass spread (CoV 2 %); then the shared Yanmar files. Prints per class and
method: items, share with a number, mean and RMS error, RMS z, median SE against the prior-only
one, confident wrong numbers, statuses; and issue 19's targets as PASS/FAIL lines. Plant traces
are cached in the system's temporary directory (a second run re-uses them).
"""

from __future__ import annotations

import argparse
import time

from enclosed_mass.studies import plant_classes as pc


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="few items per class (under ~3 min)")
    ap.add_argument("--methods", default=",".join(pc.METHODS),
                    help=f"comma list of estimator methods (default {','.join(pc.METHODS)}; "
                         f"{pc.PRIOR_ONLY} always runs as the prior-only reference)")
    ap.add_argument("--classes", default=None, help=f"comma list of classes (default all: {','.join(pc.CLASSES)})")
    ap.add_argument("--items", type=int, default=None,
                    help="items per class (ci-boost: per boost point; mass-spread: files of 100 cycles)")
    ap.add_argument("--json", default=None, metavar="OUT", help="write the results to this JSON file")
    ap.add_argument("--no-cache", action="store_true", help="rebuild the plant traces (no .npz cache)")
    ap.add_argument("--no-yanmar", action="store_true", help="skip the shared Yanmar files")
    ap.add_argument("--data", default=None, help="directory of the Yanmar files (default ../shared/data/yanmar-l100v)")
    a = ap.parse_args(argv)
    t0, c0 = time.perf_counter(), time.process_time()
    res = pc.run_bench(quick=a.quick, methods=[m.strip() for m in a.methods.split(",") if m.strip()],
                       classes=None if a.classes is None else [c.strip() for c in a.classes.split(",")],
                       items=a.items, yanmar=not a.no_yanmar, data_dir=a.data, cache=not a.no_cache)
    print(pc.report_text(res))
    if a.json:
        print(f"results written to {pc.write_json(res, a.json)}")
    print(f"wall time {time.perf_counter() - t0:.1f} s, CPU time {time.process_time() - c0:.1f} s "
          f"({'quick' if a.quick else 'full'}; plant cache {pc.cache_dir()})")


if __name__ == "__main__":
    main()
