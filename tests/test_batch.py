"""Batch runs: incremental CSV, resume, bad files, determinism across workers and Dask."""

from __future__ import annotations

import csv
import os
import sys
from pathlib import Path

import numpy as np
import pytest

from enclosed_mass.analysis import with_metrics
from enclosed_mass.batch import BATCH_COLUMNS, dask_thread_budget, expand_inputs, run_batch, usable_cores
from enclosed_mass.models.description import load_engine
from enclosed_mass.estimators import estimate
from enclosed_mass.io import PressureData, read_pressure, write_long_csv
from enclosed_mass.io.results_csv import METRIC_FILE_COLUMNS, estimate_rows

SPEC = load_engine("paper-si-1.2")
G, HT, GAS = SPEC.geometry, SPEC.heat_transfer, SPEC.gas
IVC, EVO = SPEC.valves.intake.closes, SPEC.valves.exhaust.opens
N = 2000.0
RES = 0.5  # [deg]


@pytest.fixture(scope="module")
def base_cycle(reduced_cycle):
    assert N == 2000.0 and RES == 0.5  # the grid and speed of the shared fixture
    return reduced_cycle


def write_cycles(path, th, p, scales, bad=()):
    P = np.outer(scales, p)
    for c in bad:
        P[c, np.argmin(np.abs(th - IVC)) + 3] = -1.0e3  # non-physical sample in the window
    write_long_csv(path, PressureData(th, P, np.arange(1, len(scales) + 1)))
    return path


@pytest.fixture(scope="module")
def inputs(tmp_path_factory, base_cycle):
    """Folder with four files: good, one bad cycle, unreadable, good (sorted a..d)."""
    th, p = base_cycle
    d = tmp_path_factory.mktemp("bench")
    write_cycles(d / "a.csv", th, p, [1.0, 1.02, 0.98])
    write_cycles(d / "b.csv", th, p, [1.01, 0.99], bad=[1])
    (d / "c.csv").write_text("crank_angle_deg,pressure_bar\n0,1\nnot,a number\n")
    write_cycles(d / "d.csv", th, p, [0.97, 1.03, 1.0, 1.01])
    (d / "notes.md").write_text("# not a pressure file\n")  # a file_error row, not skipped
    return d


def read_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def run(inputs, out, **kw):
    kw.setdefault("method", "hgo")
    kw.setdefault("progress", False)
    return run_batch(inputs, SPEC, N, out, **kw)


@pytest.fixture(scope="module")
def serial(inputs, tmp_path_factory):
    out = tmp_path_factory.mktemp("serial") / "out.csv"
    summary = run(inputs, out)
    return out, summary


# ----------------------------------------------------------------------------- content
@pytest.mark.slow
def test_rows_statuses_and_file_errors(inputs, serial):
    out, s = serial
    rows = read_rows(out)
    assert tuple(rows[0].keys()) == BATCH_COLUMNS
    files = [os.path.basename(r["file"]) for r in rows]
    assert files == ["a.csv"] * 3 + ["b.csv"] * 2 + ["c.csv"] + ["d.csv"] * 4 + ["notes.md"]
    assert [r["cycle"] for r in rows] == ["1", "2", "3", "1", "2", "", "1", "2", "3", "4", ""]
    by = {(os.path.basename(r["file"]), r["cycle"]): r for r in rows}
    assert by[("b.csv", "2")]["status"] == "bad_input" and by[("b.csv", "2")]["mass_mg"] == "nan"
    err = by[("c.csv", "")]
    assert err["status"] == "file_error" and err["method"] == "hgo"
    assert "c.csv" in err["message"] and "row 3" in err["message"]
    ok = [r for r in rows if r["status"] == "ok"]
    # ok rows carry the estimator's notes (e.g. "prior-dominated"), never another cycle's problem
    bad_message = by[("b.csv", "2")]["message"]
    assert bad_message and len(ok) == 8
    assert all(float(r["mass_mg"]) > 0 and bad_message not in r["message"] for r in ok)
    assert by[("notes.md", "")]["message"].startswith("read: ")
    assert s.files == 5 and s.processed == 5 and s.skipped == 0
    assert s.cycles == 9 and s.status_counts == {"ok": 8, "bad_input": 1}
    assert s.output_counts == {"ok": 8, "bad_input": 1, "file_error": 2}
    assert [os.path.basename(f) for f, _ in s.file_errors] == ["c.csv", "notes.md"]
    assert s.progress_path.exists()


@pytest.mark.slow
def test_rows_equal_the_single_file_estimate(inputs, serial):
    out, _ = serial
    data = read_pressure(inputs / "d.csv")
    ref = estimate_rows(with_metrics(estimate(data, SPEC, N, method="hgo"), data, SPEC, N), data.cycle_ids)
    got = [r for r in read_rows(out) if r["file"].endswith("d.csv")]
    assert len(got) == len(ref) == 4
    for g, r in zip(got, ref):
        assert set(METRIC_FILE_COLUMNS) <= set(r)  # the combustion metrics too, as `estimate` writes them
        assert {k: g[k] for k in r} == {k: str(v) for k, v in r.items()}
    assert float(got[0]["mass_mg"]) > 100  # a real mass, mg
    assert np.isfinite(float(got[0]["imep_net_bar"])) and float(got[0]["pmax_bar"]) > 5.0  # numbers, in bar
    errors = [r for r in read_rows(out) if r["status"] == "file_error"]
    assert errors and all(r[c] == "nan" for r in errors for c in METRIC_FILE_COLUMNS)


@pytest.mark.slow
def test_chunked_equals_unchunked(inputs, serial, tmp_path):
    out, _ = serial
    chunked = tmp_path / "chunked.csv"
    run(inputs, chunked, chunk_cycles=1)
    assert chunked.read_bytes() == out.read_bytes()


# ----------------------------------------------------------------------------- resume
@pytest.mark.slow
def test_interrupted_run_resumes_to_identical_bytes(inputs, serial, tmp_path):
    out, _ = serial
    part = tmp_path / "part.csv"
    files = expand_inputs(inputs)
    s1 = run(files[:2], part)  # "interrupted" after two files
    assert s1.processed == 2
    with open(part, "ab") as f:  # and half-way through writing the third block
        f.write(b"/x/c.csv,1,12.3,nan")
    with open(s1.progress_path, "a") as f:  # with a cut progress line
        f.write('{"kind": "file", "fi')
    s2 = run(inputs, part)
    assert (s2.skipped, s2.processed) == (2, 3)
    assert part.read_bytes() == out.read_bytes()
    s3 = run(inputs, part)  # complete: nothing to do
    assert (s3.skipped, s3.processed) == (5, 0)
    assert part.read_bytes() == out.read_bytes()


@pytest.mark.slow
def test_changed_file_is_rerun_in_input_order_and_its_old_rows_dropped(inputs, base_cycle,
                                                                       tmp_path):
    th, p = base_cycle
    src = tmp_path / "in"
    src.mkdir()
    for name in ("a.csv", "d.csv"):
        (src / name).write_bytes((inputs / name).read_bytes())
    out = tmp_path / "o.csv"
    run(src, out)
    write_cycles(src / "a.csv", th, p, [1.0])  # now one cycle
    os.utime(src / "a.csv", ns=(1, 10**18))  # a different mtime whatever the clock
    s = run(src, out)
    assert (s.skipped, s.processed) == (1, 1)
    rows = read_rows(out)
    assert [os.path.basename(r["file"]) for r in rows] == ["a.csv"] + ["d.csv"] * 4
    fresh = tmp_path / "fresh.csv"
    run(src, fresh)
    assert out.read_bytes() == fresh.read_bytes()  # as if never interrupted


@pytest.mark.slow
def test_resume_refuses_other_settings_and_foreign_output(inputs, serial, tmp_path):
    out, _ = serial
    with pytest.raises(ValueError, match="other settings.*method"):
        run(inputs, out, method="ideal-gas-ivc")
    foreign = tmp_path / "foreign.csv"
    foreign.write_text("x,y\n1,2\n")
    with pytest.raises(ValueError, match="no progress file"):
        run(inputs, foreign)
    s = run(inputs / "a.csv", foreign, resume=False)  # overwrite on request
    assert s.processed == 1 and len(read_rows(foreign)) == 3


# ----------------------------------------------------------------------------- parallel
@pytest.mark.slow
def test_process_pool_gives_identical_bytes(inputs, serial, tmp_path):
    out, _ = serial
    par = tmp_path / "par.csv"
    s = run(inputs, par, workers=2)
    assert s.processed == 5
    assert par.read_bytes() == out.read_bytes()


@pytest.mark.slow
def test_dask_local_cluster_gives_identical_bytes(inputs, serial, tmp_path):
    distributed = pytest.importorskip("distributed")
    out, _ = serial
    # loopback only; in-process workers (threads) speaking TCP like a remote cluster
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  protocol="tcp://", host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        addr = cluster.scheduler_address
        assert addr.startswith("tcp://127.0.0.1:")
        res = tmp_path / "dask.csv"
        s = run(inputs, res, scheduler="dask://" + addr[len("tcp://"):])
    assert s.processed == 5
    assert res.read_bytes() == out.read_bytes()


def test_dask_missing_is_a_clear_error(inputs, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import fails
    with pytest.raises(RuntimeError, match=r"dask\[distributed\]"):
        run(inputs, tmp_path / "x.csv", scheduler="dask://127.0.0.1:1")
    with pytest.raises(ValueError, match="dask://HOST:PORT"):
        run(inputs, tmp_path / "y.csv", scheduler="spark://x")


# ----------------------------------------------------------------------------- inputs, args
def test_expand_inputs_folders_globs_and_duplicates(inputs, tmp_path):
    names = lambda fs: [os.path.basename(f) for f in fs]  # noqa: E731
    assert names(expand_inputs(inputs)) == ["a.csv", "b.csv", "c.csv", "d.csv", "notes.md"]
    assert names(expand_inputs([str(inputs / "d.csv"), str(inputs / "*.csv")])) == [
        "d.csv", "a.csv", "b.csv", "c.csv"]
    assert names(expand_inputs(inputs, exclude=[inputs / "b.csv"])) == [
        "a.csv", "c.csv", "d.csv", "notes.md"]
    deep = tmp_path / "tree" / "x" / "y"
    deep.mkdir(parents=True)
    (deep.parent / "a.csv").write_bytes((inputs / "a.csv").read_bytes())
    (deep / "b.csv").write_bytes((inputs / "b.csv").read_bytes())
    (deep / "c.csv").write_bytes((inputs / "c.csv").read_bytes())
    found = expand_inputs(str(tmp_path / "tree" / "**" / "[ab].csv"))
    assert [os.path.relpath(f, tmp_path / "tree") for f in found] == ["x/a.csv", "x/y/b.csv"]
    assert names(expand_inputs([inputs / "missing.csv"])) == ["missing.csv"]  # -> file_error
    with pytest.raises(ValueError, match="matches no file"):
        expand_inputs(str(inputs / "*.mf4"))
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="holds no file"):
        expand_inputs(tmp_path / "empty")
    with pytest.raises(ValueError, match="no inputs"):
        expand_inputs([])


def test_bad_start_method_is_refused_before_anything_is_written(inputs, tmp_path):
    out = tmp_path / "out.csv"
    with pytest.raises(ValueError, match="start_method = 'forkserver'"):
        run(inputs, out, workers=2, start_method="forkserver")
    assert not out.exists()


def test_missing_named_file_and_bad_arguments(tmp_path):
    out = tmp_path / "m.csv"
    s = run([tmp_path / "nope.csv"], out)
    (row,) = read_rows(out)
    assert row["status"] == "file_error" and "file not found" in row["message"]
    assert s.cycles == 0 and len(s.file_errors) == 1
    for kw, match in [(dict(method="magic"), "unknown method"), (dict(workers=0), "workers"),
                      (dict(chunk_cycles=0), "chunk_cycles")]:
        with pytest.raises(ValueError, match=match):
            run([tmp_path / "nope.csv"], tmp_path / "z.csv", **kw)


def test_estimator_rejecting_a_file_is_a_file_error(inputs, tmp_path):
    out = tmp_path / "w.csv"
    run(inputs / "a.csv", out, window=(-3.0, -2.99))  # a window of 1 sample
    (row,) = read_rows(out)
    assert row["status"] == "file_error" and row["message"].startswith("estimate:")


def test_progress_bar_writes_to_stderr(inputs, tmp_path, capsys):
    run(inputs / "a.csv", tmp_path / "p.csv", progress=True, method="ideal-gas-ivc")
    err = capsys.readouterr().err
    assert "1/1" in err
    rows = read_rows(tmp_path / "p.csv")
    assert len(rows) == 3 and all(r["method"].startswith("ideal-gas") for r in rows)



@pytest.fixture(scope="module")
def noisy_inputs(tmp_path_factory, base_cycle):
    """Three files of the base cycle plus 0.02 bar noise (noise-free traces are not what the
    likelihood fit is for), one with a bad cycle, and an unreadable one."""
    th, p = base_cycle
    rng = np.random.default_rng(7)
    d = tmp_path_factory.mktemp("noisy")
    for name, scales, bad in (("a.csv", [1.0, 1.02, 0.98], ()), ("b.csv", [1.01, 0.99], [0]),
                              ("c.csv", [0.97, 1.03], ())):
        P = np.outer(scales, p) + 2.0e3 * rng.standard_normal((len(scales), th.size))
        for c in bad:
            P[c, np.argmin(np.abs(th - IVC)) + 3] = -1.0e3
        write_long_csv(d / name, PressureData(th, P, np.arange(1, len(scales) + 1)))
    (d / "d.csv").write_text("crank_angle_deg,pressure_bar\n0,1\nnot,a number\n")
    return d


@pytest.fixture(scope="module")
def default_serial(noisy_inputs, tmp_path_factory):
    """The default estimator's batch output of ``noisy_inputs``, in this process."""
    from enclosed_mass.estimators import DEFAULT_METHOD

    out = tmp_path_factory.mktemp("default") / "serial.csv"
    s = run(noisy_inputs, out, method=DEFAULT_METHOD)
    assert s.status_counts == {"ok": 6, "bad_input": 1}  # masses estimated, not only errors
    assert s.output_counts["file_error"] == 1 and s.executor == "serial"
    rows = [r for r in read_rows(out) if r["status"] == "ok"]
    assert all(r["method"] == DEFAULT_METHOD and float(r["mass_mg"]) > 100 for r in rows)
    return out


@pytest.mark.slow
def test_default_method_same_bytes_serial_pool_and_dask(noisy_inputs, default_serial, tmp_path):
    """What bench_end_to_end/bench_dask rely on, with the default estimator (not hgo): the
    bytes do not depend on the number of workers or the scheduler."""
    from enclosed_mass.batch import _Dask
    from enclosed_mass.estimators import DEFAULT_METHOD

    pool_out = tmp_path / "pool.csv"
    run(noisy_inputs, pool_out, method=DEFAULT_METHOD, workers=2)
    assert pool_out.read_bytes() == default_serial.read_bytes()
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  protocol="tcp://", host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        addr = cluster.scheduler_address
        dask_out = tmp_path / "dask.csv"
        s = run(noisy_inputs, dask_out, method=DEFAULT_METHOD,
                scheduler="dask://" + addr[len("tcp://"):])
        ex = _Dask(addr)
        try:  # two workers on this machine share its cores
            assert ex.task_threads == max(1, usable_cores() // 2)
        finally:
            ex.close()
    assert s.executor == "dask"
    assert dask_out.read_bytes() == default_serial.read_bytes()


@pytest.mark.slow
def test_forked_and_spawned_workers_give_identical_bytes(noisy_inputs, default_serial, tmp_path):
    """A fresh process (the command line's case) forks its workers, a process that cannot
    fork safely spawns them: the same bytes as in this process."""
    import subprocess

    import enclosed_mass
    import enclosed_mass.batch as batch
    from enclosed_mass.estimators import DEFAULT_METHOD

    src = str(Path(enclosed_mass.__file__).resolve().parents[1])
    code = ("import sys; from enclosed_mass.batch import run_batch; "
            "from enclosed_mass.models.description import load_engine; "
            "s = run_batch(sys.argv[1], load_engine('paper-si-1.2'), 2000.0, sys.argv[2], "
            "method=sys.argv[3], workers=2, progress=False); print(s.executor, s.workers)")
    forked = tmp_path / "forked.csv"
    env = {**os.environ, "PYTHONPATH": src + os.pathsep + os.environ.get("PYTHONPATH", "")}
    res = subprocess.run([sys.executable, "-c", code, str(noisy_inputs), str(forked), DEFAULT_METHOD],
                         capture_output=True, text=True, env=env, timeout=600)
    assert res.returncode == 0, res.stderr
    want = "fork 2" if sys.platform.startswith("linux") else f"{batch._start_method()} 2"
    assert res.stdout.split() == want.split()
    assert forked.read_bytes() == default_serial.read_bytes()
    spawned = tmp_path / "spawned.csv"
    s = run(noisy_inputs, spawned, method=DEFAULT_METHOD, workers=2, start_method="spawn")
    assert s.executor == "spawn"
    assert spawned.read_bytes() == default_serial.read_bytes()


def test_fork_only_where_safe(monkeypatch):
    """Another thread (it may hold a lock the child would need) or a started numba thread
    pool (GNU OpenMP breaks in a forked child) means spawn."""
    import threading
    import types

    import enclosed_mass.batch as batch

    fake = types.SimpleNamespace(_is_initialized=False)
    monkeypatch.setitem(sys.modules, "numba.np.ufunc.parallel", fake)
    monkeypatch.setattr(threading, "active_count", lambda: 1)
    if not sys.platform.startswith("linux"):
        assert batch._start_method() == "spawn"
        return
    assert batch._start_method() == "fork"
    fake._is_initialized = True
    assert batch._start_method() == "spawn"
    fake._is_initialized = False
    monkeypatch.setattr(threading, "active_count", lambda: 2)
    assert batch._start_method() == "spawn"
    monkeypatch.setitem(sys.modules, "numba.np.ufunc.parallel", types.SimpleNamespace())
    monkeypatch.setattr(threading, "active_count", lambda: 1)
    assert batch._start_method() == "spawn"  # numba's state unknown


@pytest.mark.slow
def test_one_file_to_do_runs_here(inputs, serial, tmp_path):
    """No pool for one file (nor for a resume with one file left)."""
    out, _ = serial
    one = tmp_path / "one.csv"
    s = run(inputs / "a.csv", one, workers=2)
    assert s.executor == "serial" and s.processed == 1
    a_rows = [r for r in read_rows(out) if r["file"].endswith("a.csv")]
    assert read_rows(one) == a_rows


def test_dask_thread_budget():
    """Cores of a machine shared among its worker processes; the smallest machine counts."""
    assert dask_thread_budget({}, {}) == 1
    assert dask_thread_budget({"a": "h1", "b": "h1"}, {"a": 2, "b": 2}) == 1
    assert dask_thread_budget({"a": "h1", "b": "h1"}, {"a": 8, "b": 8}) == 4
    assert dask_thread_budget({"a": "h1", "b": "h2"}, {"a": 8, "b": 3}) == 3
    assert dask_thread_budget({"a": "h1", "b": "h1", "c": "h1"}, {"a": 2, "b": 2, "c": 2}) == 1
    assert dask_thread_budget({"a": "h1", "b": "h2"}, {"a": 4}) == 4  # b did not answer
