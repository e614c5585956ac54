"""First run after install against the second (issue 21): wall times, ratio, compile notice.

    python benchmarks/first_run.py                 # fresh venv, pip install of this checkout
    python benchmarks/first_run.py --cache-only    # this interpreter, an empty NUMBA_CACHE_DIR

``--venv`` (default) makes a fresh virtual environment in a temporary folder, runs
``pip install .`` there (the build step precompiles the default path, see setup.py) and
times ``enclosed-mass estimate`` of a simulated 100-cycle bench file twice. ``--cache-only``
runs the same two commands with this interpreter and an empty numba cache folder: the
cost of compiling everything, i.e. a first run where no shipped cache applies.
Prints: install time, first and second wall time, their ratio (target <= 4) and whether
the compile notice appeared on stderr in each run.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
NOTICE_START = "compiling numerical kernels for first use"


def _run(cmd, env):
    t = time.perf_counter()
    p = subprocess.run(cmd, env=env, capture_output=True, text=True)
    dt = time.perf_counter() - t
    if p.returncode not in (0, 1):  # 1: nothing estimated, still a timed run
        raise SystemExit(f"{' '.join(map(str, cmd))} failed ({p.returncode}):\n{p.stderr[-2000:]}")
    return dt, NOTICE_START in p.stderr


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cache-only", action="store_true", help="no venv: this interpreter, an empty numba cache")
    ap.add_argument("--cycles", type=int, default=100)
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "PYTHONPATH")}
        env["XDG_CACHE_HOME"] = str(tmp / "user-cache")  # no per-user cache from earlier runs
        bench = tmp / "bench.csv"
        # the bench file from this checkout's interpreter, so that the timed runs are the first
        subprocess.run([sys.executable, "-m", "enclosed_mass.cli", "simulate", "--speed", "2000", "--imep", "6",
                        "--cycles", str(a.cycles), "--out", str(bench)], check=True, capture_output=True,
                       env=dict(os.environ, PYTHONPATH=str(REPO / "src")))
        install = float("nan")
        if a.cache_only:
            env["NUMBA_CACHE_DIR"] = str(tmp / "numba-cache")
            env["PYTHONPATH"] = str(REPO / "src")
            exe = [sys.executable, "-m", "enclosed_mass.cli"]
        else:
            venv = tmp / "venv"
            subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
            t = time.perf_counter()
            subprocess.run([str(venv / "bin" / "pip"), "install", "-q", str(REPO)], check=True, env=env,
                           capture_output=True)
            install = time.perf_counter() - t
            exe = [str(venv / "bin" / "enclosed-mass")]
        cmd = exe + ["estimate", str(bench), "--speed", "2000", "--out", str(tmp / "results.csv")]
        first, notice1 = _run(cmd, env)
        second, notice2 = _run(cmd, env)
    mode = "cache-only (empty NUMBA_CACHE_DIR)" if a.cache_only else "fresh venv, pip install ."
    print(f"mode: {mode}; {a.cycles}-cycle simulated bench file, default method")
    if not a.cache_only:
        print(f"install: {install:.1f} s")
    print(f"first estimate: {first:.2f} s (compile notice: {'yes' if notice1 else 'no'})")
    print(f"second estimate: {second:.2f} s (compile notice: {'yes' if notice2 else 'no'})")
    print(f"ratio first / second: {first / second:.2f} (target <= 4)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
