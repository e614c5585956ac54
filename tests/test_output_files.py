"""The file rules every write goes through (issue 22): non-regular targets refused, no
link followed for lock and temporary files, foreign lock files left alone, modes kept.

Everything happens in tmp_path: the only special files are a FIFO and a Unix socket made
there by the test.
"""

from __future__ import annotations

import os
import socket
import stat

import pytest

from enclosed_mass.output_files import (OutputLock, atomic_write_bytes, atomic_writer, check_output_target,
                                        lock_path_of)


@pytest.fixture
def fifo(tmp_path):
    path = tmp_path / "pipe"
    os.mkfifo(path)
    return path


@pytest.fixture
def unix_socket(tmp_path):
    path = tmp_path / "sock"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.bind(str(path))
    yield path
    s.close()


@pytest.mark.parametrize("kind", ["fifo", "unix_socket", "folder", "link_to_fifo"])
def test_a_target_that_is_not_a_regular_file_is_refused_and_kept(tmp_path, request, kind):
    if kind == "folder":
        target = tmp_path / "d"
        target.mkdir()
    elif kind == "link_to_fifo":
        target = tmp_path / "link"
        target.symlink_to(request.getfixturevalue("fifo"))
    else:
        target = request.getfixturevalue(kind)
    mode = os.stat(target).st_mode
    with pytest.raises(ValueError, match="not a regular file"):
        check_output_target(target)
    with pytest.raises(ValueError, match="not a regular file"):
        atomic_write_bytes(target, b"x")
    assert os.stat(target).st_mode == mode  # still the pipe, socket or folder
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []  # no temporary left


def test_the_temporary_file_never_follows_a_planted_link(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_bytes(b"precious")
    out = tmp_path / "out.csv"
    for pid in range(os.getpid() - 2, os.getpid() + 3):  # the names an older version used
        (tmp_path / f".out.csv.{pid}.tmp").symlink_to(victim)
    (tmp_path / "out.csv.progress.tmp").symlink_to(victim)
    atomic_write_bytes(out, b"new\n")
    assert out.read_bytes() == b"new\n" and not out.is_symlink()
    assert victim.read_bytes() == b"precious"


def test_a_replaced_file_keeps_its_mode_and_a_failed_write_keeps_the_file(tmp_path):
    out = tmp_path / "o.csv"
    out.write_bytes(b"old")
    out.chmod(0o640)
    atomic_write_bytes(out, b"new")
    assert stat.S_IMODE(out.stat().st_mode) == 0o640 and out.read_bytes() == b"new"
    with pytest.raises(RuntimeError):
        with atomic_writer(out) as f:
            f.write(b"half")
            raise RuntimeError("interrupted")
    assert out.read_bytes() == b"new"
    assert [p.name for p in tmp_path.iterdir()] == ["o.csv"]


def test_a_link_is_replaced_not_followed_when_asked(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_bytes(b"precious")
    planted = tmp_path / "out.csv.progress"
    planted.symlink_to(victim)
    with atomic_writer(planted, follow_links=False) as f:
        f.write(b"record\n")
    assert not planted.is_symlink() and planted.read_bytes() == b"record\n"
    assert victim.read_bytes() == b"precious"


def test_the_lock_never_follows_a_link_nor_touches_a_foreign_file(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_bytes(b"precious")
    out = tmp_path / "out.csv"
    lock = lock_path_of(out)
    lock.symlink_to(victim)
    with pytest.raises(ValueError, match="symbolic link"):
        OutputLock(out).acquire()
    assert lock.is_symlink() and victim.read_bytes() == b"precious"
    lock.unlink()
    os.link(victim, lock)  # a hard link of another file
    with pytest.raises(ValueError, match="hard links"):
        OutputLock(out).acquire()
    lock.unlink()
    lock.write_bytes(b"cycle,crank_angle_deg,pressure_bar\n1,0,1.0\n")  # e.g. an input of that name
    with pytest.raises(ValueError, match="not a lock file"):
        OutputLock(out).acquire()
    assert lock.read_bytes().startswith(b"cycle,")
    assert victim.read_bytes() == b"precious"


def test_a_stale_lock_of_a_killed_run_is_taken_over(tmp_path):
    out = tmp_path / "out.csv"
    lock = lock_path_of(out)
    for stale in (b"", b'\n{"pid": 12', b'{"pid": 1, "host": "h", "started": "2026-01-01T00:00:00Z"}'):
        lock.write_bytes(stale)  # left by a run killed while writing its record, or an older version
        with OutputLock(out) as held:
            assert held.fileno() is not None
            assert b'"pid": %d' % os.getpid() in lock.read_bytes()
        assert not lock.exists()


def test_a_fifo_at_the_lock_name_is_refused_without_hanging(tmp_path):
    out = tmp_path / "out.csv"
    os.mkfifo(lock_path_of(out))
    with pytest.raises(ValueError, match="named pipe"):
        OutputLock(out).acquire()
    assert stat.S_ISFIFO(os.stat(lock_path_of(out)).st_mode)


def test_output_folder_and_foreign_file(tmp_path):
    import re

    from enclosed_mass.output_files import check_output_folder, refuse_foreign_file

    f = tmp_path / "f.csv"
    f.write_text("x\n")
    check_output_folder(tmp_path, "--report")
    check_output_folder(tmp_path / "new" / "deeper", "--report")
    for bad in (f, f / "sub"):
        with pytest.raises(ValueError, match="--report"):
            check_output_folder(bad, "--report")
    marker = re.compile(r"^written by us$", re.MULTILINE)
    refuse_foreign_file(tmp_path / "missing.md", marker, "--report")
    (tmp_path / "ours.md").write_text("# t\nwritten by us\n")
    refuse_foreign_file(tmp_path / "ours.md", marker, "--report")
    with pytest.raises(ValueError, match="not written by enclosed-mass"):
        refuse_foreign_file(f, marker, "--report")
