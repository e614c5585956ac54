"""Two runs of a bench, cycle by cycle: what a change moved (two checkouts, the same command).

    python benchmarks/compare_runs.py BEFORE AFTER

BEFORE and AFTER are the outputs of the same bench from two versions: directories (or their
``results.json``) of ``bench_mismatch.py --out DIR``, or the JSON files of
``bench_kalman.py --out FILE.json`` (or ``snapshot_results.py --out FILE.json``). Prints the status changes, the cycles that gained or lost
a number, the changes of confident wrong numbers and targets, and per cycle with a number in
both: the mass difference in the BEFORE standard errors and the relative change of the standard
error (median, 99th percentile, largest, and the condition of the largest); for the Kalman
bench also the cycles whose settled angle moved. Exit status 0 (a report, not a test).
"""

from __future__ import annotations

import argparse
import json
import math
import os

import numpy as np


def _load(path):
    """The per-(condition, method) records of a bench output: list of (key, record)."""
    if os.path.isdir(path):
        path = os.path.join(path, "results.json")
    with open(path) as f:
        data = json.load(f)
    if isinstance(data, dict):  # bench_mismatch: records with a dict of methods
        return [((str(r["condition"]["name"]), name), m) for r in data["records"] for name, m in r["methods"].items()]
    return [((str(r["condition"]), r["method"]), r) for r in data]  # bench_kalman


def _per_cycle(rec):
    """(mass or relative error, standard error, status, settled angle) per cycle of a record: the
    Kalman bench keeps every cycle; the mismatch bench the ok cycles' errors (statuses counted)."""
    if "cycles" in rec:
        return [(_num(c["mass"]), _num(c["standard_error"]), c["status"], c.get("settled_angle", math.nan))
                for c in rec["cycles"]]
    return [(e, s, "ok", math.nan) for e, s in zip(rec["errors"], rec["standard_errors"])
            if e is not None and s is not None]


def _num(x):
    """A JSON number or null as a float (null: NaN)."""
    return math.nan if x is None else float(x)


def compare(before, after) -> dict:
    a, b = dict(_load(before)), dict(_load(after))
    if a.keys() != b.keys():
        raise SystemExit(f"the runs differ in their conditions or methods: {sorted(set(a) ^ set(b))[:5]}")
    out = dict(records=len(a), status_changes=0, number_changes=0, cwn_before=0, cwn_after=0, targets_before=0,
               targets_after=0, angles_moved=0, angles=0)
    dm, ds, where = [], [], []
    for key in a:
        ra, rb = a[key], b[key]
        out["cwn_before"] += ra.get("confident_wrong", 0)  # snapshot_results.py records have none
        out["cwn_after"] += rb.get("confident_wrong", 0)
        out["targets_before"] += bool(ra.get("target"))
        out["targets_after"] += bool(rb.get("target"))
        ca, cb = _per_cycle(ra), _per_cycle(rb)
        if "cycles" not in ra:  # per-status counts only: the cycles that left a status
            out["status_changes"] += sum(max(0, n - rb["status"].get(s, 0)) for s, n in ra["status"].items())
        if len(ca) != len(cb):
            out["number_changes"] += abs(len(ca) - len(cb))
            continue
        for (ma, sa, sta, ga), (mb, sb, stb, gb) in zip(ca, cb):
            if "cycles" in ra and sta != stb:
                out["status_changes"] += 1
            fa, fb = math.isfinite(ma), math.isfinite(mb)
            if fa != fb:
                out["number_changes"] += 1
            elif fa and sa > 0:
                dm.append(abs(mb - ma) / sa)
                ds.append(abs(sb - sa) / sa)
                where.append(key)
                if math.isfinite(ga) or math.isfinite(gb):
                    out["angles"] += 1
                    out["angles_moved"] += ga != gb
    out["cycles"] = len(dm)
    if dm:
        dm, ds = np.array(dm), np.array(ds)
        out.update(mass_se_median=float(np.median(dm)), mass_se_p99=float(np.percentile(dm, 99)),
                   mass_se_max=float(dm.max()), mass_se_max_at=" / ".join(where[int(dm.argmax())]),
                   se_rel_median=float(np.median(ds)), se_rel_p99=float(np.percentile(ds, 99)),
                   se_rel_max=float(ds.max()))
    return out


def _summary_rows(path):
    """The per-method summary table of a mismatch bench's ``report.md`` beside its results, or None."""
    report = os.path.join(path if os.path.isdir(path) else os.path.dirname(path), "report.md")
    if not os.path.exists(report):
        return None
    lines = open(report).read().splitlines()
    head = next((i for i, line in enumerate(lines) if line.startswith("| method | target met")), None)
    if head is None:
        return None
    rows = []
    for line in lines[head + 2:]:
        if not line.startswith("|"):
            break
        rows.append(line)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before")
    ap.add_argument("after")
    args = ap.parse_args(argv)
    r = compare(args.before, args.after)
    print(f"{r['records']} condition x method records, {r['cycles']} cycles with a number in both")
    targets = (f", targets met {r['targets_before']} -> {r['targets_after']}"
               if r["targets_before"] or r["targets_after"] else "")
    print(f"status changes {r['status_changes']}, cycles that gained or lost a number {r['number_changes']}, "
          f"confident wrong numbers {r['cwn_before']} -> {r['cwn_after']}{targets}")
    rows = _summary_rows(args.before), _summary_rows(args.after)
    if rows[0] is not None and rows[1] is not None:
        same = rows[0] == rows[1]
        print("report summary (targets per method): " + ("identical" if same else "changed"))
        for before, after in zip(*rows):
            if before != after:
                print(f"  before {before}\n  after  {after}")
    if r["cycles"]:
        print(f"mass change [standard errors]: median {r['mass_se_median']:.2g}, p99 {r['mass_se_p99']:.2g}, "
              f"largest {r['mass_se_max']:.2g} ({r['mass_se_max_at']})")
        print(f"standard error, relative change: median {r['se_rel_median']:.2g}, p99 {r['se_rel_p99']:.2g}, "
              f"largest {r['se_rel_max']:.2g}")
    if r["angles"]:
        print(f"settled angle moved on {r['angles_moved']} of {r['angles']} cycles")


if __name__ == "__main__":
    main()
