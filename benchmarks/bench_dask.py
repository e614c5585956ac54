"""Where users outgrow one machine: a Dask cluster against the local process pool.

Generates (temporary folder, or ``--dir``) ``--files`` files (default 10) holding ``--cycles``
cycles in all (default 10,000) at ``--resolution`` deg (default 1), alternately long CSV and
wide text, from the virtual engine plus noise (the generator of ``bench_end_to_end.py``).
Then estimates the folder with the real default estimator (``mle``, compression window),
both through :func:`enclosed_mass.batch.run_batch`:

(a) ``workers=2``: the local process pool (what ``enclosed-mass estimate --workers 2`` does);
(b) ``scheduler="dask://127.0.0.1:PORT"``: a ``distributed.LocalCluster`` of 2 worker
    processes with 1 thread each, listening on loopback only (no dashboard), started with
    the environment as it is: the batch's tasks limit numba's threads themselves
    (:func:`enclosed_mass.batch.dask_thread_budget`: the machine's cores shared among its
    Dask workers, like the pool's workers); the threads a task thread had are printed.

Prints cycles/s of each, the ratio (b)/(a), CPU seconds (pool: ``RUSAGE_CHILDREN``;
Dask: ``getrusage`` of each worker process before and after, via ``Client.run``), the
cluster's start and close times, the error against the generator's mass, and whether the two
outputs have the same bytes (exit status 1 if not). (a) includes the start of its worker
processes (forked from this process where that is safe: milliseconds; spawned: a few CPU
seconds of imports each); (b) does not include the cluster's start nor the first import of
the package in its workers (a cluster is started once and serves many batches; both times
are printed apart). The cluster is closed in every case; ``--timeout`` (default 1800 s)
bounds the whole run.

Run: ``PYTHONPATH=src python benchmarks/bench_dask.py [--cycles 10000] [--files 10]``
(``pip install ".[distributed]"``).
"""

from __future__ import annotations

import argparse
import logging
import os
import resource
import signal
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_end_to_end as e2e  # noqa: E402

from enclosed_mass.batch import run_batch  # noqa: E402
from enclosed_mass.models.description import load_engine  # noqa: E402


def _cpu_seconds():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _import_task_modules():
    """In a Dask worker: what the batch's first task would import (timed apart)."""
    t = time.perf_counter()
    from enclosed_mass.batch import _preload_task_modules

    _preload_task_modules()
    return time.perf_counter() - t


def _numba_threads():
    import numba

    return numba.get_num_threads()


def _timeout(signum, frame):
    raise TimeoutError("bench_dask: --timeout reached")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=10_000, help="cycles in all")
    ap.add_argument("--files", type=int, default=10)
    ap.add_argument("--resolution", type=float, default=1.0, help="[deg]")
    ap.add_argument("--timeout", type=float, default=1800.0, help="bound of the whole run [s]")
    ap.add_argument("--dir", help="folder for the generated files (default: a temporary one)")
    a = ap.parse_args(argv)
    try:
        import distributed
    except ImportError:
        sys.exit("bench_dask needs dask[distributed]: pip install '.[distributed]'")
    signal.signal(signal.SIGALRM, _timeout)
    signal.alarm(max(1, int(a.timeout)))
    per_file = max(1, a.cycles // a.files)
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} "
          f"CPUs; dask.distributed {distributed.__version__}")
    spec = load_engine()
    t = time.perf_counter()
    cycle = e2e.engine_cycle(spec, e2e.SPEED, a.resolution)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(a.dir or tmp)
        paths, truth = e2e.write_folder(root / "in", cycle, a.files, per_file)
        n = len(truth)
        mb = sum(p.stat().st_size for p in paths) / 1e6
        print(f"generated {a.files} files x {per_file} cycles = {n} cycles at {a.resolution:g} "
              f"deg ({mb:.0f} MB) in {time.perf_counter() - t:.0f} s; default method mle, "
              f"compression window, {e2e.SPEED:g} rpm")
        out_pool, out_dask = root / "pool.csv", root / "dask.csv"

        with e2e.Clock() as cp:
            sp = run_batch(root / "in", spec, e2e.SPEED, out_pool, workers=2, progress=False,
                           resume=False)
        print(f"(a) local process pool, 2 workers : {cp.wall:7.1f} s {n / cp.wall:7.1f} cycles/s "
              f"({cp.cpu:.0f} CPU s, {1e3 * cp.cpu / n:.1f} CPU ms/cycle); status "
              f"{sp.status_counts}")

        env = {"PYTHONPATH": os.pathsep.join([str(e2e.REPO / "src"),
                                              os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)}
        t0 = time.perf_counter()
        cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                           host="127.0.0.1", protocol="tcp://",
                                           dashboard_address=None, silence_logs=logging.ERROR,
                                           env=env)
        try:
            t_start = time.perf_counter() - t0
            addr = cluster.scheduler_address
            assert addr.startswith("tcp://127.0.0.1:"), addr
            with distributed.Client(cluster, set_as_default=False) as client:
                client.wait_for_workers(2, timeout=120)
                t_import = client.run(_import_task_modules)
                before = client.run(_cpu_seconds)
                with e2e.Clock() as cd:
                    sd = run_batch(root / "in", spec, e2e.SPEED, out_dask, progress=False,
                                   resume=False, scheduler="dask://" + addr[len("tcp://"):])
                after = client.run(_cpu_seconds)
                # the task threads keep numba's setting of the batch's last task
                threads = {w: client.submit(_numba_threads, pure=False, workers=[w]).result()
                           for w in after}
            cpu_dask = sum(after[w] - before[w] for w in after) + cd.cpu
        finally:
            t1 = time.perf_counter()
            cluster.close(timeout=60)
            t_close = time.perf_counter() - t1
        print(f"(b) Dask LocalCluster, 2 x 1 thread: {cd.wall:7.1f} s {n / cd.wall:7.1f} cycles/s "
              f"({cpu_dask:.0f} CPU s, {1e3 * cpu_dask / n:.1f} CPU ms/cycle); status "
              f"{sd.status_counts}; cluster start {t_start:.1f} s, package import in the "
              f"workers {max(t_import.values()):.1f} s, close {t_close:.1f} s (not in (b)); "
              f"scheduler {addr}")
        print(f"    numba threads of the Dask task threads: {sorted(threads.values())} "
              f"({os.cpu_count()} CPUs, 2 workers)")
        print(f"    (b)/(a) cycles/s: {cp.wall / cd.wall:.2f} wall, CPU per cycle "
              f"{cpu_dask / cp.cpu:.2f}x the pool's")
        ok, bias, rms, se, (n_notes, note) = e2e.accuracy(out_dask, truth)
        print(f"    error vs generator mass over {ok} ok cycles: mean {bias:+.2f} %, "
              f"RMS {rms:.2f} %, mean standard error {se:.2f} %"
              + (f"; {n_notes} with a message, e.g. {note[:120]!r}" if n_notes else ""))
        same = out_pool.read_bytes() == out_dask.read_bytes()
        print(f"    outputs byte-identical: {same} ({out_pool.stat().st_size} bytes)")
    signal.alarm(0)
    print(f"load average at the end {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
