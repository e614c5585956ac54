"""Reader speed and memory: long CSV and wide text against baselines in the same process.

Generates the files in a temporary folder (or --dir), then for each file runs, each in
a fresh subprocess so that peak memory is that run's own (twice: timed, and with
tracemalloc for the allocation peak):

- ``read_pressure`` (the project's reader),
- ``iter_pressure_chunks`` with 100 cycles per chunk (csv-long streams),
- a plain Python ``csv`` loop over the same file (rows to floats, nothing else),
- ``numpy.loadtxt``.

Prints MB/s (wall clock and per CPU second: the CPU figure is what a loaded shared
machine does not distort), the ratio of each run's CPU time to the reader's (> 1: the
reader is faster), the peak of traced Python allocations (tracemalloc, all numpy arrays included)
and the growth of the resident set (getrusage maxrss minus the value after imports),
both against the float payload (8 bytes per number in the file). Targets (issue 11):
>= 100 MB/s, peak <= 3x the float payload; a 2000-cycle 54 MB wide file under 300 MB.

``--memory`` prints only the peak resident set (VmHWM of a fresh process, imports
included) of ``read_pressure`` on a 54 MB long CSV (830 cycles of 3600 samples
with a cycle column); target (issue 22): <= 300 MB.

    python benchmarks/bench_readers.py [--quick] [--memory] [--dir DIR]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

STEP_DEG = 0.2  # 3600 samples per 720 deg cycle


def _pressure(n_cycles, seed=0):
    """Motored-like traces [bar], (n_cycles, 3600): polytropic compression plus noise."""
    ang = np.arange(-360.0, 360.0, STEP_DEG)
    th = np.deg2rad(ang)
    cr, lam = 10.0, 0.3
    x = 0.5 * ((1 - np.cos(th)) + (1 - np.sqrt(1 - (lam * np.sin(th)) ** 2)) / lam)
    v = 1 / (cr - 1) + x
    base = (v.max() / v) ** 1.32
    rng = np.random.default_rng(seed)
    return ang, base[None, :] * (1 + 0.005 * rng.standard_normal((n_cycles, ang.size)))


def write_long(path, n_cycles):
    ang, p = _pressure(n_cycles)
    with open(path, "w") as f:
        f.write("cycle,crank_angle_deg,pressure_bar\n")
        for k in range(n_cycles):
            f.write(
                "".join(
                    f"{k + 1},{a:.1f},{x:.5f}\n" for a, x in zip(ang.tolist(), p[k].tolist())
                )
            )
    return 3 * n_cycles * ang.size  # numbers in the file


def write_wide(path, n_cycles):
    ang, p = _pressure(n_cycles)
    with open(path, "w") as f:
        for j in range(ang.size):
            f.write(f"{ang[j]:.1f}\t" + "\t".join(f"{x:.4f}" for x in p[:, j].tolist()) + "\n")
    return (n_cycles + 1) * ang.size


_CHILD = r"""
import json, resource, sys, time, tracemalloc
import numpy as np
kind, path, fmt, mode = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4]
if kind in ("reader", "chunks"):
    from enclosed_mass.io import iter_pressure_chunks, read_pressure
    import enclosed_mass.io._parse as _p
    _p.parse_numeric("warm-up", b"1 2\n", delimiter=None, ncols=2, keep=[0, 1])  # compiled code
import csv
rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
if mode == "memory":
    tracemalloc.start()
t0 = time.perf_counter()
c0 = time.process_time()
if kind == "reader":
    d = read_pressure(path, format=fmt)
    n = d.pressure.size
elif kind == "chunks":
    n = 0
    for d in iter_pressure_chunks(path, 100, format=fmt):
        n += d.pressure.size
        del d
elif kind == "csv":
    rows = []
    with open(path, newline="") as f:
        r = csv.reader(f, delimiter="," if fmt == "csv-long" else "\t")
        if fmt == "csv-long":
            next(r)
        for row in r:
            rows.append([float(x) for x in row])
    n = len(rows)
elif kind == "loadtxt":
    a = np.loadtxt(path, delimiter="," if fmt == "csv-long" else None,
                   skiprows=1 if fmt == "csv-long" else 0)
    n = a.size
dt = time.perf_counter() - t0
cpu = time.process_time() - c0
peak = tracemalloc.get_traced_memory()[1] if mode == "memory" else 0
rss_peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
try:  # VmHWM: this process's own peak (maxrss may keep the parent's across fork and exec)
    with open("/proc/self/status") as f:
        rss_peak = next(int(line.split()[1]) for line in f if line.startswith("VmHWM:"))
except OSError:
    pass
print(json.dumps({"cpu": cpu, "seconds": dt, "traced_peak": peak, "rss_growth": (rss_peak - rss0) * 1024,
                  "rss_peak": rss_peak * 1024, "rss_imports": rss0 * 1024, "n": n}))
"""


def run(kind, path, fmt, mode):
    src = str(Path(__file__).resolve().parents[1] / "src")
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, kind, str(path), fmt, mode],
        capture_output=True,
        text=True,
        env={**__import__("os").environ, "PYTHONPATH": src},
    )
    if out.returncode != 0:
        raise RuntimeError(out.stderr)
    return json.loads(out.stdout.strip().splitlines()[-1])


def memory_target(folder):
    """Peak RSS of reading a 54 MB long CSV whole (issue 22: <= 300 MB)."""
    path = Path(folder) / "long-830.csv"
    write_long(path, 830)
    mb = path.stat().st_size / 1e6
    r = run("reader", path, "csv-long", "time")
    print(f"read_pressure of a {mb:.1f} MB long CSV (830 cycles x 3600 samples, cycle column): "
          f"peak RSS {r['rss_peak'] / 1e6:.0f} MB (after imports {r['rss_imports'] / 1e6:.0f} MB, "
          f"growth {r['rss_growth'] / 1e6:.0f} MB), {r['seconds']:.2f} s; target <= 300 MB")
    path.unlink()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small files (a few MB)")
    ap.add_argument("--memory", action="store_true",
                    help="only the peak memory of reading a 54 MB long CSV (issue 22)")
    ap.add_argument("--dir", help="folder for the generated files (default: a temp folder)")
    args = ap.parse_args(argv)
    if args.memory:
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(args.dir or tmp)
            folder.mkdir(parents=True, exist_ok=True)
            memory_target(folder)
        return
    cases = (
        [("csv-long", 50), ("wide-text", 200)]
        if args.quick
        else [("csv-long", 500), ("wide-text", 500), ("wide-text", 2000)]
    )
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(args.dir or tmp)
        folder.mkdir(parents=True, exist_ok=True)
        print(f"{'file':<22}{'MB':>6} {'run':<8}{'s':>6}{'MB/s':>6}{'cpu s':>7}{'MB/cpu s':>9}"
              f"{'x':>6}"
              f"{'traced MB':>11}{'/payload':>9}{'RSS+ MB':>9}{'/payload':>9}")
        for fmt, n_cycles in cases:
            path = folder / f"{fmt}-{n_cycles}.{'csv' if fmt == 'csv-long' else 'txt'}"
            t = time.perf_counter()
            numbers = (write_long if fmt == "csv-long" else write_wide)(path, n_cycles)
            gen = time.perf_counter() - t
            mb = path.stat().st_size / 1e6
            payload = 8 * numbers / 1e6
            kinds = ["reader", "chunks", "csv", "loadtxt"]
            if n_cycles >= 2000:
                kinds = ["reader", "chunks", "csv"]  # loadtxt: minutes
            # timing without tracemalloc (it slows allocation-heavy code many times)
            res = {k: run(k, path, fmt, "time") for k in kinds}
            for k in kinds:
                res[k]["traced_peak"] = run(k, path, fmt, "memory")["traced_peak"]
            base = res["reader"]["cpu"]
            for k in kinds:
                r = res[k]
                print(
                    f"{path.name:<22}{mb:6.1f} {k:<8}{r['seconds']:6.2f}{mb / r['seconds']:6.0f}"
                    f"{r['cpu']:7.2f}{mb / r['cpu']:9.0f}{r['cpu'] / base:6.1f}"
                    f"{r['traced_peak'] / 1e6:11.0f}{r['traced_peak'] / 1e6 / payload:9.2f}"
                    f"{r['rss_growth'] / 1e6:9.0f}{r['rss_growth'] / 1e6 / payload:9.2f}"
                )
            print(f"  ({n_cycles} cycles, float payload {payload:.0f} MB, written in {gen:.0f} s; "
                  "x = CPU time / reader CPU time; wall-clock figures depend on the machine's load)")
            path.unlink()


if __name__ == "__main__":
    main()
