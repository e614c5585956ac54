"""Reliability of estimate runs: no run destroys an input, corrupts an output or hides a failure.

Each test asserts the data that must survive (rows present, once, in input order; inputs
unchanged byte for byte), not only the exit status. Small inputs; ``ideal-gas-ivc`` where
the estimator does not matter, ``mle`` where a batch must still be running when killed.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import enclosed_mass
from enclosed_mass.batch import expand_inputs
from enclosed_mass.cli import main
from enclosed_mass.io import PressureData, write_long_csv
from enclosed_mass.output_files import OutputLock

SRC = str(Path(enclosed_mass.__file__).resolve().parents[1])
FAST = ["--speed", "2000", "--method", "ideal-gas-ivc", "--no-progress"]


def make_inputs(folder, cycle, n_files, cycles=3, seed=0):
    """``n_files`` long-CSV files f00.csv... of ``cycles`` noisy copies of ``cycle``."""
    th, p = cycle
    rng = np.random.default_rng(seed)
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(n_files):
        P = np.outer(1 + 0.02 * rng.standard_normal(cycles), p)
        P += 2000.0 * rng.standard_normal(P.shape)  # 0.02 bar noise
        write_long_csv(folder / f"f{i:02d}.csv", PressureData(th, P, np.arange(1, cycles + 1)))
    return sorted(folder.iterdir())


@pytest.fixture(scope="module")
def bench(tmp_path_factory, reduced_cycle):
    d = tmp_path_factory.mktemp("rel") / "in"
    make_inputs(d, reduced_cycle, 4)
    return d


def snapshot(folder):
    return {f.name: f.read_bytes() for f in sorted(Path(folder).iterdir()) if f.is_file()}


def rows_of(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def assert_complete_once_in_order(out, files, cycles=3):
    """Every (file, cycle) exactly once, files in input order, cycles in order."""
    rows = rows_of(out)
    got = [(os.path.basename(r["file"]), r["cycle"]) for r in rows]
    want = [(os.path.basename(str(f)), str(c)) for f in files for c in range(1, cycles + 1)]
    assert got == want
    return rows


def cli(log, *args):
    """Start ``enclosed-mass estimate ARGS``; stdout and stderr go to the file ``log``
    (not a pipe: leftover workers would hold a pipe open and a read would never end)."""
    env = {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}
    with open(log, "w") as f:
        # as started from a terminal: a suite run in the background (``cmd &``) has SIGINT
        # ignored, which the CLI would inherit and rightly keep (no handler over SIG_IGN)
        return subprocess.Popen([sys.executable, "-m", "enclosed_mass.cli", "estimate",
                                 *map(str, args)], stdout=f, stderr=subprocess.STDOUT, env=env,
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


# ----------------------------------------------------------------------------- processes
def descendants(pid):
    """Live descendants of ``pid`` (psutil when installed, else /proc)."""
    try:
        import psutil

        try:
            return {p.pid for p in psutil.Process(pid).children(recursive=True)}
        except psutil.NoSuchProcess:
            return set()
    except ImportError:
        parent = {}
        for d in os.listdir("/proc"):
            if d.isdigit():
                try:
                    stat = open(f"/proc/{d}/stat").read()
                    parent[int(d)] = int(stat.rsplit(")", 1)[1].split()[1])
                except (OSError, IndexError, ValueError):
                    pass
        out, todo = set(), [pid]
        while todo:
            p = todo.pop()
            kids = [c for c, pp in parent.items() if pp == p]
            out.update(kids)
            todo += kids
        return out


def alive(pid):
    """Running and not a zombie (a zombie has exited; only its parent must reap it)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def recorded_files(progress):
    try:
        lines = Path(progress).read_text().splitlines()
    except FileNotFoundError:
        return 0
    return sum('"kind": "file"' in line for line in lines)


# ----------------------------------------------------------------------------- locking
def test_a_second_run_on_a_locked_output_fails_at_once_naming_the_holder(bench, tmp_path, capsys):
    out = tmp_path / "all.csv"
    with OutputLock(out):
        assert main(["estimate", str(bench), *FAST, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert f"pid {os.getpid()}" in err and "started" in err
        assert not out.exists()  # nothing written
        assert main(["estimate", str(bench / "f00.csv"), *FAST, "--out", str(out)]) == 2  # single file
        assert f"pid {os.getpid()}" in capsys.readouterr().err and not out.exists()
    assert not (tmp_path / "all.csv.lock").exists()  # released and removed
    assert main(["estimate", str(bench), *FAST, "--out", str(out)]) == 0
    assert_complete_once_in_order(out, sorted(bench.iterdir()))


@pytest.mark.slow
def test_concurrent_runs_on_one_output_never_duplicate_or_tear_rows(tmp_path, reduced_cycle):
    files = make_inputs(tmp_path / "in", reduced_cycle, 12, seed=3)
    before = snapshot(tmp_path / "in")
    out = tmp_path / "all.csv"
    logs = [tmp_path / f"run{k}.log" for k in range(2)]
    procs = [cli(log, tmp_path / "in", *FAST, "--out", out) for log in logs]
    res = [(p.wait(timeout=300), log.read_text()) for p, log in zip(procs, logs)]
    assert sorted(rc for rc, _ in res) in ([0, 0], [0, 2])  # the second waits for nobody
    for rc, err in res:
        if rc == 2:
            assert "being written by another run (pid" in err
    rows = assert_complete_once_in_order(out, files)
    assert all(r["status"] == "ok" for r in rows)
    assert snapshot(tmp_path / "in") == before
    # and a resume afterwards keeps every row (it once truncated and doubled blocks)
    data = out.read_bytes()
    assert main(["estimate", str(tmp_path / "in"), *FAST, "--out", str(out)]) == 0
    assert out.read_bytes() == data


# ----------------------------------------------------------------------------- out == input
def test_an_output_that_is_an_input_is_refused_and_the_input_kept(bench, tmp_path, capsys):
    work = tmp_path / "w"
    work.mkdir()
    for f in bench.iterdir():
        (work / f.name).write_bytes(f.read_bytes())
    target = work / "f01.csv"
    (work / "link.csv").symlink_to(target)
    os.link(target, tmp_path / "hard.csv")
    before = snapshot(work)
    cases = [
        [str(target), "--out", str(target)],  # single file, itself
        [str(target), "--out", str(work / "link.csv")],  # single file, a link to it
        [str(target), "--out", str(tmp_path / "hard.csv")],  # single file, a hard link
        [str(target), "--out", str(tmp_path / "o.csv"), "--plot", str(target)],
        [str(work), "--out", str(target), "--no-resume"],  # batch, an input in the folder
        [str(work / "f00.csv"), str(target), "--out", str(work / "link.csv"), "--no-resume"],
    ]
    for args in cases:
        assert main(["estimate", *args, *FAST]) == 2, args
        err = capsys.readouterr().err
        assert "is the input" in err and "f01.csv" in err, args
        assert snapshot(work) == before, args
    assert not (tmp_path / "o.csv").exists()


def test_single_file_output_is_atomic_and_lf(bench, tmp_path):
    out = tmp_path / "one.csv"
    out.write_bytes(b"old contents\r\n")
    assert main(["estimate", str(bench / "f00.csv"), *FAST, "--out", str(out)]) == 0
    data = out.read_bytes()
    assert b"\r" not in data and data.count(b"\n") == 4  # header + 3 cycles
    assert [p.name for p in tmp_path.iterdir()] == ["one.csv"]  # no temporary or lock left
    # through a link the target is replaced, the link kept
    link = tmp_path / "link.csv"
    link.symlink_to(out)
    assert main(["estimate", str(bench / "f01.csv"), *FAST, "--out", str(link)]) == 0
    assert link.is_symlink() and out.read_bytes() != data
    batch = tmp_path / "b.csv"
    assert main(["estimate", str(bench), *FAST, "--out", str(batch)]) == 0
    assert b"\r" not in batch.read_bytes()


# ----------------------------------------------------------------------------- killing
def _start_and_kill(tmp_path, cycle, signum, n_files=12):
    """Start a 2-worker batch, kill it with ``signum`` while files are finished, waiting
    for their turn and running; check that no process is left and the inputs are intact.

    Among the inputs, sorted after f04.csv, a named pipe that nobody writes: its worker
    waits for ever, so the batch is still running when it is killed however fast the
    other files are, with the files after the pipe finished but not yet written (in flight
    plus waiting is bounded by 2 x workers). The pipe is removed before returning.
    """
    files = make_inputs(tmp_path / "in", cycle, n_files, seed=7)
    pipe = tmp_path / "in" / "f05-pipe.csv"
    os.mkfifo(pipe)
    before = snapshot(tmp_path / "in")
    out = tmp_path / "all.csv"
    log = tmp_path / "run.log"
    p = cli(log, tmp_path / "in", "--speed", "2000", "--method", "mle", "--workers", "2",
            "--no-progress", "--out", out)
    seen = set()
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and p.poll() is None:
        seen |= descendants(p.pid)
        # both workers (forked; spawned ones come with a resource tracker) and f00..f04 written
        if recorded_files(str(out) + ".progress") >= 5 and len(seen) >= 2:
            break
        time.sleep(0.05)
    assert p.poll() is None, f"the batch ended before it could be interrupted: {log.read_text()}"
    seen |= descendants(p.pid)
    done_before = out.read_bytes()
    os.kill(p.pid, signum)
    rc = p.wait(timeout=60)
    err = log.read_text()
    deadline = time.monotonic() + 20  # workers notice the dead parent within ~0.5 s
    while time.monotonic() < deadline and any(alive(q) for q in seen):
        time.sleep(0.1)
    left = [q for q in seen if alive(q)]
    for q in left:  # do not leave them behind for the rest of the suite
        os.kill(q, signal.SIGKILL)
    assert not left, f"processes left running after {signal.Signals(signum).name}: {left}"
    assert snapshot(tmp_path / "in") == before
    pipe.unlink()  # a resume would wait on it too
    return files, out, rc, err, done_before


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGKILL, signal.SIGTERM])
def test_killing_a_parallel_batch_leaves_no_process_and_loses_no_finished_file(tmp_path, signum,
                                                                              reduced_cycle):
    files, out, rc, err, done_before = _start_and_kill(tmp_path, reduced_cycle, signum)
    if signum == signal.SIGTERM:
        assert rc == 143
        assert err.strip().splitlines() == [
            "enclosed-mass estimate: interrupted by SIGTERM; finished results are kept, "
            "the same command resumes"]
    else:
        assert rc == -signal.SIGKILL
    after_kill = out.read_bytes()
    assert after_kill.startswith(done_before)  # what was written stays
    progress = [json.loads(x) for x in (tmp_path / "all.csv.progress").read_text().splitlines()]
    recorded = [e["file"] for e in progress[1:]]
    assert len(recorded) >= 1 and len(set(recorded)) == len(recorded)
    # the resume completes the batch: every row once, in input order, the old rows intact
    assert main(["estimate", str(tmp_path / "in"), "--speed", "2000", "--method", "mle",
                 "--no-progress", "--out", str(out)]) == 0
    assert_complete_once_in_order(out, files)
    # rows finished before the kill are kept byte for byte (an interrupt may have written a later
    # file's block before an earlier one: the resume then puts the blocks back in input order)
    kept = progress[-1]["end"]
    final_rows = set(out.read_bytes().splitlines())
    assert all(row in final_rows for row in after_kill[:kept].splitlines())


@pytest.mark.slow
def test_ctrl_c_stops_a_parallel_batch_with_one_line(tmp_path, reduced_cycle):
    files, out, rc, err, _ = _start_and_kill(tmp_path, reduced_cycle, signal.SIGINT)
    assert rc == 130
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert "interrupted by SIGINT" in err
    rows = rows_of(out)
    names = [os.path.basename(r["file"]) for r in rows]
    assert len(names) % 3 == 0 and len(set(names)) * 3 == len(names)  # whole blocks, once


# ----------------------------------------------------------------------------- resume
def test_resume_notices_a_same_size_edit_with_the_mtime_kept(bench, tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    for f in sorted(bench.iterdir()):
        (src / f.name).write_bytes(f.read_bytes())
    out = tmp_path / "all.csv"
    assert main(["estimate", str(src), *FAST, "--out", str(out)]) == 0
    old = {r["cycle"]: r["mass_mg"] for r in rows_of(out) if r["file"].endswith("f01.csv")}
    victim = src / "f01.csv"
    st = victim.stat()
    text = victim.read_text()
    edited = text.replace(",1.0", ",1.1")  # same length: pressures near 1 bar raised 0.1 bar
    assert len(edited) == len(text) and edited != text
    victim.write_text(edited)
    os.utime(victim, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert victim.stat().st_size == st.st_size and victim.stat().st_mtime_ns == st.st_mtime_ns
    assert main(["estimate", str(src), *FAST, "--out", str(out)]) == 0
    rows = assert_complete_once_in_order(out, sorted(src.iterdir()))
    new_masses = {r["cycle"]: r["mass_mg"] for r in rows if r["file"].endswith("f01.csv")}
    assert new_masses != old  # re-estimated from the new content
    fresh = tmp_path / "fresh.csv"
    assert main(["estimate", str(src), *FAST, "--out", str(fresh)]) == 0
    assert out.read_bytes() == fresh.read_bytes()  # in input order, as if run anew


def test_resume_removes_a_torn_tail_and_refuses_an_edited_output(bench, tmp_path, capsys):
    out = tmp_path / "all.csv"
    files = sorted(bench.iterdir())
    assert main(["estimate", *map(str, files[:2]), *FAST, "--out", str(out)]) == 0
    with open(out, "ab") as f:
        f.write(b"/x/f02.csv,1,29")  # a kill in the middle of a block
    assert main(["estimate", str(bench), *FAST, "--out", str(out)]) == 0
    assert_complete_once_in_order(out, files)
    good = out.read_bytes()
    edited = good.replace(b",ok,", b",OK,", 1)  # same size, rows changed by hand
    out.write_bytes(edited)
    assert main(["estimate", str(bench), *FAST, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "was changed after it was written" in err and "--no-resume" in err
    assert "resume=False" not in err
    assert out.read_bytes() == edited  # not "repaired" by truncation


# ----------------------------------------------------------------------------- exit codes
def test_a_missing_named_input_is_an_error(bench, tmp_path, capsys):
    out = tmp_path / "o.csv"
    for args in ([tmp_path / "nope.csv"], [bench / "f00.csv", tmp_path / "nope.csv"]):
        assert main(["estimate", *map(str, args), *FAST, "--out", str(out)]) == 2
        assert "nope.csv not found" in capsys.readouterr().err
        assert not out.exists()


def test_a_batch_where_every_file_fails_exits_1_with_a_summary(tmp_path, capsys):
    d = tmp_path / "bad"
    d.mkdir()
    (d / "a.csv").write_text("crank_angle_deg,pressure_bar\n0,1\nnot,a number\n")
    (d / "b.txt").write_text("hello\n")
    out = tmp_path / "o.csv"
    assert main(["estimate", str(d), *FAST, "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "2 files" in err and "file_error 2" in err and "nothing estimated" in err
    assert [r["status"] for r in rows_of(out)] == ["file_error"] * 2
    assert main(["estimate", str(d), *FAST, "--out", str(out)]) == 1  # resumed: still nothing


def test_a_folder_reports_every_bad_entry(bench, tmp_path, capsys):
    d = tmp_path / "mixed"
    d.mkdir()
    (d / "good.csv").write_bytes((bench / "f00.csv").read_bytes())
    (d / "empty.csv").write_bytes(b"")
    (d / "dangling.csv").symlink_to(tmp_path / "gone.csv")
    (d / "notes.txt").write_text("measured on the test bench, see the log book\n")
    (d / "locked.csv").write_bytes((bench / "f01.csv").read_bytes())
    (d / "locked.csv").chmod(0)
    (d / "sub").mkdir()  # not recursive: a sub-folder is no file
    unreadable = not os.access(d / "locked.csv", os.R_OK)  # root reads anyway
    try:
        out = tmp_path / "o.csv"
        assert main(["estimate", str(d), *FAST, "--out", str(out)]) == 0
        err = capsys.readouterr().err
        rows = {os.path.basename(r["file"]): r for r in rows_of(out)}
    finally:
        (d / "locked.csv").chmod(0o644)
    assert set(rows) == {"good.csv", "empty.csv", "dangling.csv", "notes.txt", "locked.csv"}
    assert rows["good.csv"]["status"] == "ok"
    for name, why in [("empty.csv", "empty"), ("dangling.csv", "dangling link"),
                      ("notes.txt", "--format")]:
        assert rows[name]["status"] == "file_error" and why in rows[name]["message"], name
    assert "format=" not in rows["notes.txt"]["message"]  # the command line's words
    if unreadable:
        assert rows["locked.csv"]["status"] == "file_error"
        assert "cannot be read" in rows["locked.csv"]["message"]
    assert "file_error" in err and "ok" in err  # the summary line counts them


def test_a_recursive_glob_does_not_follow_a_folder_link_loop(tmp_path):
    (tmp_path / "t" / "a").mkdir(parents=True)
    (tmp_path / "t" / "a" / "x.csv").write_text("x\n")
    (tmp_path / "t" / "a" / "loop").symlink_to(tmp_path / "t", target_is_directory=True)
    (tmp_path / "t" / "y.csv").write_text("y\n")
    found = expand_inputs(str(tmp_path / "t" / "**" / "*.csv"))
    assert [os.path.relpath(f, tmp_path / "t") for f in found] == ["a/x.csv", "y.csv"]


@pytest.mark.slow
def test_workers_are_capped_at_the_usable_cores(bench, tmp_path, capsys):
    from enclosed_mass.batch import usable_cores

    out, ref = tmp_path / "w.csv", tmp_path / "ref.csv"
    assert main(["estimate", str(bench), *FAST, "--workers", "100", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert f"--workers 100 capped at the {usable_cores()} usable cores" in err
    assert main(["estimate", str(bench), *FAST, "--out", str(ref)]) == 0
    assert out.read_bytes() == ref.read_bytes()


@pytest.mark.slow
def test_a_worker_that_dies_is_replaced_and_its_file_run_again(bench, tmp_path):
    """A worker killed in the middle of a file (out of memory, a crash) breaks the pool: a
    new pool runs the files that were in flight again, and the output has the same bytes
    as a run where nothing died. In a fresh process, as the command line runs it."""
    marker = tmp_path / "died-once"
    code = f"""
import os, sys
import enclosed_mass.batch as batch
from enclosed_mass.engine_file import load_engine

rows = batch.estimate_file_rows

def dies_once(path, *args, **kw):  # in the worker (forked: it has this function)
    if path.endswith("f01.csv") and not os.path.exists({str(marker)!r}):
        open({str(marker)!r}, "w").close()
        os._exit(1)
    return rows(path, *args, **kw)

batch.estimate_file_rows = dies_once
s = batch.run_batch(sys.argv[1], load_engine("paper-si-1.2"), 2000.0, sys.argv[2],
                    method="ideal-gas-ivc", workers=2, progress=False)
print(s.executor, s.processed, len(s.file_errors))
"""
    env = {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}
    out = tmp_path / "o.csv"
    res = subprocess.run([sys.executable, "-c", code, str(bench), str(out)], capture_output=True,
                         text=True, env=env, timeout=600)
    assert res.returncode == 0, res.stderr
    executor, processed, n_errors = res.stdout.split()
    if not sys.platform.startswith("linux"):  # spawned workers import the module anew
        pytest.skip("workers are forked on Linux only")
    assert executor == "fork"
    assert marker.exists()  # a worker did die
    assert (processed, n_errors) == ("4", "0")
    ref = tmp_path / "ref.csv"
    assert main(["estimate", str(bench), *FAST, "--out", str(ref)]) == 0
    assert out.read_bytes() == ref.read_bytes()
