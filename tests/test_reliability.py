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


_HANGING_CLI = """
import sys, time
import enclosed_mass.batch as batch
from enclosed_mass.cli import main

rows = batch.estimate_file_rows

def hangs(path, *args, **kw):  # in the worker (forked: it has this function)
    if str(path).endswith(sys.argv[1]):
        time.sleep(3600)
    return rows(path, *args, **kw)

batch.estimate_file_rows = hangs
sys.exit(main(["estimate", *sys.argv[2:]]))
"""


def cli(log, *args, hang_on=None):
    """Start ``enclosed-mass estimate ARGS``; stdout and stderr go to the file ``log``
    (not a pipe: leftover workers would hold a pipe open and a read would never end).
    ``hang_on``: the file whose estimate never ends (its name's end)."""
    env = {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}
    cmd = ["-m", "enclosed_mass.cli", "estimate"] if hang_on is None else ["-c", _HANGING_CLI, hang_on]
    with open(log, "w") as f:
        # as started from a terminal: a suite run in the background (``cmd &``) has SIGINT
        # ignored, which the CLI would inherit and rightly keep (no handler over SIG_IGN)
        return subprocess.Popen([sys.executable, *cmd, *map(str, args)], stdout=f,
                                stderr=subprocess.STDOUT, env=env,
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

    Among the inputs, sorted after f04.csv, a file whose estimate never ends (its worker
    sleeps: forked workers have the patched function), so the batch is still running when
    it is killed however fast the other files are, with the files after it finished but
    not yet written (in flight plus waiting is bounded by 2 x workers). It is removed
    before returning. (A named pipe no longer hangs a run: it is refused unopened.)
    """
    files = make_inputs(tmp_path / "in", cycle, n_files, seed=7)
    pipe = tmp_path / "in" / "f05-hangs.csv"
    pipe.write_bytes(files[0].read_bytes())
    before = snapshot(tmp_path / "in")
    out = tmp_path / "all.csv"
    log = tmp_path / "run.log"
    p = cli(log, tmp_path / "in", "--speed", "2000", "--method", "mle", "--workers", "2",
            "--no-progress", "--out", out, hang_on="f05-hangs.csv")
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
    pipe.unlink()  # not among the inputs of the resume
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
from enclosed_mass.models.description import load_engine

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


# ----------------------------------------------------------------------------- issue 22
# Each case of the probe as it was found; the special files are a FIFO or a socket made in
# tmp_path, never a device node.
def _pipe(path):
    os.mkfifo(path)
    return path


def _run_bounded(tmp_path, *args, timeout=120):
    """``enclosed-mass estimate ARGS`` in a subprocess that may not hang: (rc, output)."""
    log = tmp_path / "bounded.log"
    p = cli(log, *args)
    try:
        rc = p.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        p.wait()
        pytest.fail(f"estimate {args} still running after {timeout} s: it hangs")
    return rc, log.read_text()


def test_psi_read_as_kpa_never_gives_a_number_and_the_hint_names_psi(tmp_path, reduced_cycle, capsys):
    """Case 1: pressure in psi labelled bar; the old hint (kPa) then gave ok at -85 %."""
    from enclosed_mass.io._common import PSI

    th, p = reduced_cycle
    rows = ["crank_angle_deg,pressure,cycle"]
    for c, scale in enumerate((1.0, 1.01, 0.99), start=1):
        rows += [f"{np.degrees(t):.3f},{scale * x / PSI:.6f},{c}" for t, x in zip(th, p)]
    f = tmp_path / "psi.csv"
    f.write_text("\n".join(rows) + "\n")
    out = tmp_path / "o.csv"
    assert main(["estimate", str(f), *FAST, "--out", str(out)]) == 2  # read as bar
    err = capsys.readouterr().err
    assert "--pressure-unit psi" in err
    assert main(["estimate", str(f), *FAST, "--pressure-unit", "kPa", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--pressure-unit psi" in err
    assert not out.exists()
    assert main(["estimate", str(f), *FAST, "--pressure-unit", "psi", "--out", str(out)]) == 0
    ref = tmp_path / "bar.csv"
    write_long_csv(ref, PressureData(th, np.outer([1.0, 1.01, 0.99], p), np.arange(1, 4)))
    assert main(["estimate", str(ref), *FAST, "--out", str(tmp_path / "r.csv")]) == 0
    got = [float(r["mass_mg"]) for r in rows_of(out)]
    want = [float(r["mass_mg"]) for r in rows_of(tmp_path / "r.csv")]
    np.testing.assert_allclose(got, want, rtol=1e-5)  # the mass of the same data in bar


def test_psi_read_as_kpa_on_the_measured_yanmar_file(yanmar_dir, tmp_path, capsys):
    """Case 1 as the probe ran it: five fired cycles x 14.5038 (bar -> psi), --pressure-unit kPa."""
    a = np.loadtxt(yanmar_dir / "fired-18nm-dme.txt", max_rows=3600)[:, :6]
    a[:, 1:] *= 14.5038
    f = tmp_path / "y_psi.txt"
    np.savetxt(f, a, fmt="%.6f", delimiter="\t")
    common = ["--engine", "yanmar-l100v", "--speed", "1800", "--method", "ideal-gas-ivc"]
    assert main(["estimate", str(f), *common, "--out", str(tmp_path / "b.csv")]) == 2
    assert "--pressure-unit psi" in capsys.readouterr().err
    assert main(["estimate", str(f), *common, "--pressure-unit", "kPa", "--out", str(tmp_path / "b.csv")]) == 2
    assert "--pressure-unit psi" in capsys.readouterr().err and not (tmp_path / "b.csv").exists()
    assert main(["estimate", str(f), *common, "--pressure-unit", "psi", "--out", str(tmp_path / "b.csv")]) == 0


@pytest.mark.parametrize("batch", [False, True])
def test_an_output_that_is_a_pipe_or_socket_is_refused_and_kept(bench, tmp_path, capsys, batch):
    """Case 2: ``--out /dev/null`` as root replaced the device with a regular file."""
    import socket as sk

    pipe = _pipe(tmp_path / "pipe")
    sock_path = tmp_path / "sock"
    sock = sk.socket(sk.AF_UNIX, sk.SOCK_STREAM)
    sock.bind(str(sock_path))
    link = tmp_path / "link.csv"
    link.symlink_to(pipe)
    inputs = [str(bench)] if batch else [str(bench / "f00.csv")]
    try:
        for target in (pipe, sock_path, link):
            for extra in ([], ["--no-resume"]):
                assert main(["estimate", *inputs, *FAST, *extra, "--out", str(target)]) == 2
                assert "not a regular file" in capsys.readouterr().err
        assert main(["estimate", str(bench / "f00.csv"), *FAST, "--out", str(tmp_path / "o.csv"),
                     "--plot", str(pipe)]) == 2
        assert main(["simulate", "--speed", "2000", "--imep", "5", "--out", str(tmp_path / "t.csv"),
                     "--summary", str(pipe)]) == 2
    finally:
        sock.close()
    assert stat_kind(pipe) == "fifo" and stat_kind(sock_path) == "socket" and link.is_symlink()
    assert not (tmp_path / "o.csv").exists() and not (tmp_path / "t.csv").exists()


def stat_kind(path):
    import stat as st

    mode = os.stat(path).st_mode
    return "fifo" if st.S_ISFIFO(mode) else "socket" if st.S_ISSOCK(mode) else "regular" \
        if st.S_ISREG(mode) else "other"


def test_an_input_named_like_the_lock_file_is_refused_and_kept(bench, tmp_path, capsys):
    """Case 3: an input ``<out>.lock`` was truncated, overwritten and deleted."""
    d = tmp_path / "d"
    d.mkdir()
    for f in sorted(bench.iterdir()):
        (d / f.name).write_bytes(f.read_bytes())
    victim = d / "all.csv.lock"
    victim.write_bytes((bench / "f01.csv").read_bytes())
    before = snapshot(d)
    assert main(["estimate", str(victim), *FAST, "--out", str(d / "all.csv")]) == 2  # single file
    assert "lock file" in capsys.readouterr().err
    assert main(["estimate", str(d), *FAST, "--out", str(d / "all.csv")]) == 2  # the folder holding it
    assert "not a lock file" in capsys.readouterr().err
    assert snapshot(d) == before


def test_resume_drops_the_rows_of_a_renamed_or_removed_input(bench, tmp_path, capsys):
    """Case 4: a rename gave the cycles twice and a row count unlike the summary's."""
    d = tmp_path / "d"
    d.mkdir()
    for f in sorted(bench.iterdir()):
        (d / f.name).write_bytes(f.read_bytes())
    out = tmp_path / "all.csv"
    assert main(["estimate", str(d), *FAST, "--out", str(out)]) == 0
    (d / "f01.csv").rename(d / "g01.csv")
    (d / "f03.csv").unlink()
    capsys.readouterr()
    assert main(["estimate", str(d), *FAST, "--out", str(out)]) == 0
    outerr = capsys.readouterr()
    rows = assert_complete_once_in_order(out, sorted(d.iterdir()))
    assert "9 rows" in outerr.err and len(rows) == 9
    assert "f01.csv" in outerr.out and "f03.csv" in outerr.out  # named as removed
    fresh = tmp_path / "fresh.csv"
    assert main(["estimate", str(d), *FAST, "--out", str(fresh)]) == 0
    assert out.read_bytes() == fresh.read_bytes()


def test_no_command_writes_over_its_own_input_or_engine_file(bench, tmp_path, capsys):
    """Case 5: ``calibrate-reference POINTS.csv --out POINTS.csv`` overwrote its points;
    ``calibrate --engine mine.toml --out mine.toml`` dropped its comments."""
    from enclosed_mass.models.description import load_engine, write_engine

    points = tmp_path / "points.csv"
    (tmp_path / "f00.csv").write_bytes((bench / "f00.csv").read_bytes())
    points.write_text("file,speed_rpm,reference_mass_mg,reference_kind\nf00.csv,2000,300,trapped\n")
    mine = tmp_path / "mine.toml"
    write_engine(load_engine("paper-si-1.2"), mine, header="my comments")
    before = snapshot(tmp_path)
    for args in (["calibrate-reference", str(points), "--out", str(points)],
                 ["calibrate-reference", str(points), "--out", str(tmp_path / "f00.csv")],
                 ["calibrate-reference", str(points), "--engine", str(mine), "--out", str(mine)],
                 ["calibrate", "--engine", str(mine), "--out", str(mine)],
                 ["calibrate", "--engine", str(mine), "--out", str(tmp_path / "cal.toml"),
                  "--plot", str(mine)],
                 ["simulate", "--speed", "2000", "--imep", "5", "--engine", str(mine), "--out", str(mine)]):
        assert main(args) == 2, args
        assert "is the input" in capsys.readouterr().err, args
        assert snapshot(tmp_path) == before, args


def test_a_single_file_run_does_not_replace_a_batch_result(bench, tmp_path, capsys):
    """Case 7: the batch output was replaced, its progress record left stale."""
    out = tmp_path / "all.csv"
    assert main(["estimate", str(bench), *FAST, "--out", str(out)]) == 0
    before = snapshot(tmp_path)
    assert main(["estimate", str(bench / "f00.csv"), *FAST, "--out", str(out)]) == 2
    assert "result of a batch run" in capsys.readouterr().err and snapshot(tmp_path) == before
    assert main(["estimate", str(bench), *FAST, "--out", str(out)]) == 0  # still resumes
    assert snapshot(tmp_path) == before
    assert main(["estimate", str(bench / "f00.csv"), *FAST, "--no-resume", "--out", str(out)]) == 0
    assert len(rows_of(out)) == 3 and not (tmp_path / "all.csv.progress").exists()


def test_a_plot_name_without_extension_is_the_file_written(bench, tmp_path):
    """Case 8: ``--plot NAME`` wrote NAME.png over an input of that name."""
    data = tmp_path / "masses.png"  # a pressure file, oddly named
    data.write_bytes((bench / "f00.csv").read_bytes())
    before = data.read_bytes()
    assert main(["estimate", str(data), *FAST, "--format", "csv-long", "--out", str(tmp_path / "o.csv"),
                 "--plot", str(tmp_path / "masses")]) == 0
    assert data.read_bytes() == before
    assert (tmp_path / "masses").read_bytes().startswith(b"\x89PNG")


@pytest.mark.parametrize("batch", [False, True])
def test_lock_and_temporary_files_never_follow_a_link(bench, tmp_path, capsys, batch):
    """Case 9: ``ln -s victim out.csv.lock`` made a (root) run overwrite the victim."""
    victim = tmp_path / "victim.txt"
    victim.write_bytes(b"precious")
    out = tmp_path / "out.csv"
    inputs = [str(bench)] if batch else [str(bench / "f00.csv")]
    (tmp_path / "out.csv.lock").symlink_to(victim)
    assert main(["estimate", *inputs, *FAST, "--out", str(out)]) == 2
    assert "symbolic link" in capsys.readouterr().err
    (tmp_path / "out.csv.lock").unlink()
    for name in (f".out.csv.{os.getpid()}.tmp", "out.csv.progress.tmp", "out.csv.progress"):
        (tmp_path / name).symlink_to(victim)  # the temporary names of earlier versions
    assert main(["estimate", *inputs, *FAST, "--no-resume", "--out", str(out)]) == 0
    assert victim.read_bytes() == b"precious"
    assert len(rows_of(out)) == (12 if batch else 3)


def test_a_file_name_never_becomes_a_spreadsheet_formula(bench, tmp_path, monkeypatch):
    """Case 10: a file named ``=1+2.csv`` (given relative) gave the cell ``=1+2.csv``."""
    d = tmp_path / "d"
    d.mkdir()
    names = ["=HYPERLINK(1).csv", "+1.csv", "-1.csv", "@SUM.csv", "plain.csv"]
    for name in names:
        (d / name).write_bytes((bench / "f00.csv").read_bytes())
    (d / "@bad.csv").write_text("not a pressure file\n")  # a file_error row too
    out = tmp_path / "o.csv"
    monkeypatch.chdir(d)
    assert main(["estimate", ".", *FAST, "--out", str(out)]) == 0
    cells = [r["file"] for r in rows_of(out)]
    assert len(cells) == 5 * 3 + 1
    assert not any(c.startswith(("=", "+", "-", "@")) for c in cells)
    assert {c[1:] if c[:2] in ("'=", "'+", "'-", "'@") else c for c in cells} == {*names, "@bad.csv"}


def test_a_named_pipe_input_is_refused_without_hanging(tmp_path):
    """Case 11: a FIFO input hung for ever (and ``<(cat f)`` read as empty)."""
    pipe = _pipe(tmp_path / "p.csv")
    out = tmp_path / "o.csv"
    rc, log = _run_bounded(tmp_path, pipe, *FAST, "--out", out)
    assert rc == 1, log
    (row,) = rows_of(out)
    assert row["status"] == "file_error" and "named pipe" in row["message"]


def test_a_bad_format_is_an_option_error_before_any_file_is_read(bench, tmp_path, capsys):
    """Case 12: one file_error row per file and exit 1."""
    from enclosed_mass.batch import run_batch
    from enclosed_mass.models.description import load_engine

    out = tmp_path / "o.csv"
    try:  # argparse (choices) or the batch's own check: exit 2 either way
        rc = main(["estimate", str(bench), *FAST, "--format", "nope", "--out", str(out)])
    except SystemExit as exc:
        rc = exc.code
    assert rc == 2 and "nope" in capsys.readouterr().err
    with pytest.raises(ValueError, match="format='nope' is unknown"):  # the library's one place
        run_batch(bench, load_engine("paper-si-1.2"), 2000.0, out, method="ideal-gas-ivc", progress=False,
                  read_options={"format": "nope"})
    assert not out.exists() and not (tmp_path / "o.csv.progress").exists()


def test_an_engine_file_that_is_a_pipe_or_too_large_is_refused(tmp_path, capsys, bench):
    """Case 13: ``--engine /dev/zero`` read without end (a MemoryError traceback)."""
    pipe = _pipe(tmp_path / "engine.toml")
    rc, log = _run_bounded(tmp_path, bench / "f00.csv", *FAST, "--engine", pipe, "--out", tmp_path / "o.csv")
    assert rc == 2 and "not a regular file" in log and "Traceback" not in log
    big = tmp_path / "big.toml"
    big.write_text("# padding\n" * 200_000)  # 2 MB of comments: valid TOML, not an engine
    assert main(["estimate", str(bench / "f00.csv"), *FAST, "--engine", str(big), "--out",
                 str(tmp_path / "o.csv")]) == 2
    assert "larger than 1 MiB" in capsys.readouterr().err


@pytest.mark.parametrize("args", [["--temperature-std", "1e308"], ["--method", "hgo", "--lambda", "1e308"],
                                  ["--sigma", "1e308"], ["--method", "ekf", "--temperature-std", "inf"]])
def test_huge_option_values_are_option_errors(bench, tmp_path, capsys, args):
    """Case 14: OverflowError tracebacks."""
    fast = [a for a in FAST if a not in ("--method", "ideal-gas-ivc")]
    argv = ["estimate", str(bench / "f00.csv"), *fast, *args, "--out", str(tmp_path / "o.csv")]
    if "--method" not in args:
        argv += ["--method", "mle"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "out of range" in err and "<=" in err
    assert not (tmp_path / "o.csv").exists()


@pytest.mark.parametrize("argv", [["simulate", "--speed", "2000", "--imep", "5", "--resolution", "1e-9"],
                                  ["reproduce", "--resolution", "1e-9"],
                                  ["estimate", "f.mf4", "--speed", "2000", "--resolution", "1e-300"],
                                  ["estimate", "f.mf4", "--speed", "2000", "--angle-offset", "1e308"]])
def test_every_float_option_has_a_finite_range(tmp_path, capsys, argv):
    """The same class as case 14, found elsewhere: a 5 TiB grid (MemoryError traceback)."""
    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    assert "accepted" in capsys.readouterr().err
    assert not (tmp_path / "o").is_file()  # (reproduce makes its folder first)
