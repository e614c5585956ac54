"""End to end: ``enclosed-mass estimate FOLDER`` against a plain Python read of the same files.

Generates, in a temporary folder (or ``--dir``), a folder of pressure files like a user's:
``--files`` files (default 4) of ``--cycles`` cycles (default 250) at ``--resolution`` deg
(default 0.2, 3600 samples per cycle), alternately long CSV (``cycle,crank_angle_deg,
pressure_bar``) and wide text (angle, then one tab-separated column per cycle). Every cycle is
the virtual engine's cycle (:func:`enclosed_mass.models.virtual_engine.solve_operating_point`, full Woschni
engine, 3000 rpm, IMEP 8 bar) scaled by 1 + N(0, 2 %) (cycle-to-cycle mass variation: at the
same temperatures p is proportional to m) plus white noise of 0.02 bar.

Then, in this process, prints wall-clock and CPU figures of

(fixed cost) a batch of two 1-cycle files with 2 workers: the pool's start, i.e. what
    every ``estimate --workers 2`` pays before its first cycle, with the workers forked
    from this process (the default where safe: modules and compiled code inherited) and,
    for comparison, spawned (each worker imports the package anew); and the same batch
    through the command line in a subprocess (interpreter start and imports included);
(a) the baseline of issue 11: a plain Python ``csv`` loop over the same files building a
    list of floats per row (best of ``--repeat``);
(b) ``run_batch(FOLDER, ..., workers=2)`` (the Python API behind ``estimate``) and the
    command line itself in a subprocess (``python -m enclosed_mass.cli estimate FOLDER
    --speed 3000 --workers 2 --out X.csv``: interpreter start, imports and worker start
    included), with the default method; cycles/s and the ratio (b)/(a) of their times
    (target <= 1.0), and whether both outputs have the same bytes;
(c) the same (API) for ``--method ideal-gas-ivc`` on the same folder and for
    ``--method mle --window closed`` on a smaller folder (``--closed-files`` x
    ``--closed-cycles``), each against the plain read of its own folder;
(d) the reader alone (:func:`enclosed_mass.io.read_pressure`) in MB/s per format, against
    the plain ``csv`` loop.

Accuracy is printed next to the speed: the error of the estimated masses against the
generator's mass (trapped mass at IVC x the cycle's scale; the estimators never see it).
CPU seconds are given for this process and for its children (the workers, or the command
line's process with its workers; ``getrusage(RUSAGE_CHILDREN)``): on a loaded shared
machine they are steadier than wall-clock times. The load average is printed first and
last; the target is about wall-clock time on an otherwise idle machine.

Run: ``PYTHONPATH=src python benchmarks/bench_end_to_end.py [--files 4] [--cycles 250]
[--skip cli,ideal,closed,readers]``
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from enclosed_mass.batch import run_batch
from enclosed_mass.models.virtual_engine import solve_operating_point
from enclosed_mass.models.description import load_engine
from enclosed_mass.io import read_pressure

REPO = Path(__file__).resolve().parents[1]
SPEED = 3000.0  # [rpm]
IMEP = 8.0e5  # [Pa]
NOISE_BAR = 0.02  # [bar], sensor noise
SCALE_STD = 0.02  # [-], cycle-to-cycle mass variation


# ----------------------------------------------------------------------- the user's folder
def engine_cycle(spec, speed_rpm=SPEED, resolution_deg=0.2):
    """(angle [deg] (n,), pressure [bar] (n,), trapped mass [kg]) of one virtual-engine cycle,
    -360 <= angle < 360 (the endpoint is the next cycle's first sample)."""
    trace, summary = solve_operating_point(spec, speed_rpm, IMEP,
                                           resolution=math.radians(resolution_deg))
    ang = np.degrees(trace.theta[:-1])
    return np.round(ang, 6), trace.pressure[:-1] / 1e5, summary.trapped_mass


def _write_long(path, ang, p_bar, ids):
    with open(path, "w") as f:
        f.write("cycle,crank_angle_deg,pressure_bar\n")
        a_txt = [f"{a:.1f}" for a in ang.tolist()]
        for k, row in zip(ids, p_bar):
            f.write("".join(f"{k},{a},{x:.5f}\n" for a, x in zip(a_txt, row.tolist())))


def _write_wide(path, ang, p_bar):
    with open(path, "w") as f:
        cols = p_bar.T
        for j, a in enumerate(ang.tolist()):
            f.write(f"{a:.1f}\t" + "\t".join(f"{x:.5f}" for x in cols[j].tolist()) + "\n")


def write_folder(folder, cycle, n_files, n_cycles, seed=0):
    """Write the files; return (paths, truth {(file name, cycle id): mass [kg]})."""
    ang, p_bar, m_trapped = cycle
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    paths, truth = [], {}
    for i in range(n_files):
        scale = 1.0 + SCALE_STD * rng.standard_normal(n_cycles)
        P = scale[:, None] * p_bar[None, :] + NOISE_BAR * rng.standard_normal((n_cycles, ang.size))
        ids = np.arange(1, n_cycles + 1)
        if i % 2 == 0:
            path = folder / f"run{i + 1:03d}.csv"
            _write_long(path, ang, P, ids.tolist())
        else:
            path = folder / f"run{i + 1:03d}.txt"
            _write_wide(path, ang, P)
        paths.append(path)
        truth.update({(path.name, int(k)): m_trapped * s for k, s in zip(ids, scale)})
    return paths, truth


# ----------------------------------------------------------------------- measurements
class Clock:
    """Wall clock and CPU seconds of this process and of its waited-for children."""

    def __enter__(self):
        self.t = time.perf_counter()
        self.s = resource.getrusage(resource.RUSAGE_SELF)
        self.c = resource.getrusage(resource.RUSAGE_CHILDREN)
        return self

    def __exit__(self, *exc):
        s = resource.getrusage(resource.RUSAGE_SELF)
        c = resource.getrusage(resource.RUSAGE_CHILDREN)
        self.wall = time.perf_counter() - self.t
        self.cpu_self = s.ru_utime + s.ru_stime - self.s.ru_utime - self.s.ru_stime
        self.cpu_children = c.ru_utime + c.ru_stime - self.c.ru_utime - self.c.ru_stime
        self.cpu = self.cpu_self + self.cpu_children
        return False

    def cpu_text(self, children="workers"):
        return (f"{self.cpu:.1f} CPU s: this process {self.cpu_self:.1f}, "
                f"{children} {self.cpu_children:.1f}")


def plain_read(paths):
    """The issue's baseline: the ``csv`` module, one list of floats per row; returns numbers."""
    n = 0
    for path in paths:
        rows = []
        with open(path, newline="") as f:
            r = csv.reader(f, delimiter="," if path.suffix == ".csv" else "\t")
            if path.suffix == ".csv":
                next(r)
            for row in r:
                rows.append([float(x) for x in row])
        n += sum(len(r) for r in rows)
    return n


def best_of(fn, repeat):
    best = None
    for _ in range(repeat):
        with Clock() as c:
            fn()
        if best is None or c.wall < best.wall:
            best = c
    return best


def accuracy(out_csv, truth):
    """(ok cycles, mean error [%], RMS error [%], mean standard error [%], notes) against the
    truth; notes: (count, first message) of the ok rows that carry a message (a fallback)."""
    err, se, notes = [], [], []
    with open(out_csv, newline="") as f:
        for row in csv.DictReader(f):
            if row["status"] != "ok":
                continue
            m = truth[(Path(row["file"]).name, int(row["cycle"]))] * 1e6  # [mg]
            err.append(float(row["mass_mg"]) / m - 1.0)
            se.append(float(row["standard_error_mg"]) / m)
            if row["message"]:
                notes.append(row["message"])
    if not err:
        return 0, math.nan, math.nan, math.nan, (0, "")
    e = 100 * np.asarray(err)
    return (e.size, e.mean(), math.sqrt(np.mean(e**2)), 100 * float(np.mean(se)),
            (len(notes), notes[0] if notes else ""))


def cli_env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO / "src") + (os.pathsep + env["PYTHONPATH"]
                                              if env.get("PYTHONPATH") else "")
    return env


def run_cli(folder, out, method=None, window=None, workers=2):
    cmd = [sys.executable, "-m", "enclosed_mass.cli", "estimate", str(folder), "--speed",
           f"{SPEED:g}", "--workers", str(workers), "--out", str(out), "--no-progress",
           "--no-resume"]
    if method:
        cmd += ["--method", method]
    if window:
        cmd += ["--window", window]
    res = subprocess.run(cmd, capture_output=True, text=True, env=cli_env(), timeout=3600)
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited {res.returncode}: {res.stderr[-2000:]}")


def report_batch(label, clock, summary, base, truth, out_csv, children="workers"):
    n = summary.cycles
    ok, bias, rms, se, (n_notes, note) = accuracy(out_csv, truth)
    print(f"  {label:<40}{clock.wall:8.2f} s {n / clock.wall:8.1f} cycles/s  "
          f"(b)/(a) {clock.wall / base.wall:6.2f} wall, {clock.cpu / base.cpu:6.2f} CPU "
          f"({clock.cpu_text(children)})  target <= 1.0: "
          f"{'met' if clock.wall / base.wall <= 1.0 else 'NOT met'}")
    print(f"  {'':<40}status {summary.status_counts}; error vs generator mass over {ok} ok "
          f"cycles: mean {bias:+.2f} %, RMS {rms:.2f} %, mean standard error {se:.2f} %")
    if n_notes:
        print(f"  {'':<40}{n_notes} ok rows with a message, e.g. {note[:150]!r}")


def batch_case(label, folder, paths, truth, spec, out_dir, repeat, method="mle",
               window="compression", cli=False):
    n_bytes = sum(p.stat().st_size for p in paths)
    base = best_of(lambda: plain_read(paths), repeat)
    n_cycles = len(truth)
    print(f"{label}: {len(paths)} files, {n_cycles} cycles, {n_bytes / 1e6:.1f} MB")
    print(f"  {'(a) plain Python csv read':<40}{base.wall:8.2f} s {n_cycles / base.wall:8.1f} "
          f"cycles/s  ({base.cpu:.2f} CPU s, {n_bytes / 1e6 / base.wall:.0f} MB/s; "
          f"best of {repeat})")
    out = out_dir / f"{label}-api.csv"
    with Clock() as c:
        s = run_batch(folder, spec, SPEED, out, method=method, window=window, workers=2,
                      progress=False, resume=False)
    report_batch(f"(b) run_batch, {method} {window}, 2 w", c, s, base, truth, out)
    print(f"  {'':<40}workers {s.workers}, {s.executor}")
    if cli:
        out_cli = out_dir / f"{label}-cli.csv"
        with Clock() as c2:
            run_cli(folder, out_cli)
        report_batch("(b) CLI subprocess, default, 2 w", c2, s, base, truth, out_cli,
                     children="CLI and its workers")
        print(f"  {'':<40}API and CLI outputs byte-identical: "
              f"{out.read_bytes() == out_cli.read_bytes()}")


def startup(root, cycle, spec, cli=True):
    """The fixed cost in (b): a batch of two 1-cycle files, ideal-gas-ivc, 2 workers."""
    write_folder(root / "two", cycle, 2, 1, seed=2)
    out = root / "out" / "two.csv"
    print("(fixed cost) two 1-cycle files, ideal-gas-ivc, 2 workers:")
    for label, forced in (("run_batch, workers started the default way", None),
                          ("run_batch, workers spawned (for comparison)", "spawn")):
        with Clock() as c:
            s = run_batch(root / "two", spec, SPEED, out, method="ideal-gas-ivc",
                          workers=2, progress=False, resume=False, start_method=forced)
        print(f"  {label:<46}{c.wall:6.2f} s ({c.cpu_text()}; {s.executor})")
    if cli:
        with Clock() as c:
            run_cli(root / "two", out, method="ideal-gas-ivc")
        print(f"  {'CLI subprocess (interpreter, imports, workers)':<46}{c.wall:6.2f} s "
              f"({c.cpu_text('CLI and its workers')})")


def readers(paths, repeat):
    print("(d) readers alone (read_pressure, format detected) against the plain csv loop:")
    read_pressure(paths[0])  # loads the compiled parser (numba cache) once
    for suffix, fmt in ((".csv", "csv-long"), (".txt", "wide-text")):
        ps = [p for p in paths if p.suffix == suffix]
        if not ps:
            continue
        mb = sum(p.stat().st_size for p in ps) / 1e6
        r = best_of(lambda ps=ps: [read_pressure(p) for p in ps], repeat)
        b = best_of(lambda ps=ps: plain_read(ps), repeat)
        print(f"  {fmt:<10} {len(ps)} files {mb:6.1f} MB: read_pressure {mb / r.wall:6.0f} MB/s "
              f"({mb / r.cpu:.0f} MB per CPU s), csv loop {mb / b.wall:5.0f} MB/s; "
              f"reader is {b.wall / r.wall:.1f}x faster  target >= 100 MB/s: "
              f"{'met' if mb / r.wall >= 100 else 'NOT met'}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--files", type=int, default=4)
    ap.add_argument("--cycles", type=int, default=250, help="cycles per file")
    ap.add_argument("--resolution", type=float, default=0.2, help="[deg]")
    ap.add_argument("--closed-files", type=int, default=2)
    ap.add_argument("--closed-cycles", type=int, default=10, help="cycles per file, mle closed")
    ap.add_argument("--repeat", type=int, default=2, help="repeats of the plain read (best)")
    ap.add_argument("--skip", default="", help="comma list of: cli, ideal, closed, readers")
    ap.add_argument("--dir", help="folder for the generated files (default: a temporary one)")
    a = ap.parse_args(argv)
    skip = set(filter(None, a.skip.split(",")))
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} on "
          f"{os.cpu_count()} CPUs; {SPEED:g} rpm, IMEP {IMEP / 1e5:g} bar, "
          f"{a.resolution:g} deg, noise {NOISE_BAR} bar")
    spec = load_engine()
    t = time.perf_counter()
    cycle = engine_cycle(spec, SPEED, a.resolution)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(a.dir or tmp)
        paths, truth = write_folder(root / "main", cycle, a.files, a.cycles)
        print(f"generated {a.files} x {a.cycles} cycles in {time.perf_counter() - t:.0f} s "
              f"(trapped mass {cycle[2] * 1e6:.1f} mg)")
        out_dir = root / "out"
        out_dir.mkdir(exist_ok=True)
        startup(root, cycle, spec, cli="cli" not in skip)
        batch_case("default", root / "main", paths, truth, spec, out_dir, a.repeat,
                   cli="cli" not in skip)
        if "ideal" not in skip:
            batch_case("ideal-gas-ivc", root / "main", paths, truth, spec, out_dir, a.repeat,
                       method="ideal-gas-ivc")
        if "closed" not in skip:
            cp, ct = write_folder(root / "closed", cycle, a.closed_files, a.closed_cycles, seed=1)
            batch_case("mle-closed", root / "closed", cp, ct, spec, out_dir, a.repeat,
                       window="closed")
        if "readers" not in skip:
            readers(paths, a.repeat)
    print(f"load average at the end {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
