"""Result files that no run can destroy or tear: exclusive locks, atomic writes, input guards.

- :class:`OutputLock`: an exclusive ``fcntl.flock`` on ``<output>.lock`` beside the output,
  held for the whole run; a second run on the same output fails at once with
  :class:`OutputLockedError` naming the holder (pid, host, start time). The kernel drops
  the lock when its process dies, however it dies, so a stale lock file never blocks.
- :func:`refuse_inputs_as_output`: an output that is an input, a link to it or a hard
  link of it is an error before anything is written.
- :func:`atomic_write_bytes`: a temporary file in the output's folder, fsync'ed, then
  ``os.replace``: readers see the old file or the new one, never a part.
"""

from __future__ import annotations

import json
import os
import socket
import time
from pathlib import Path

__all__ = ["LOCK_SUFFIX", "lock_path_of", "OutputLock", "OutputLockedError", "atomic_write_bytes",
           "refuse_inputs_as_output", "fsync_dir"]

LOCK_SUFFIX = ".lock"


def lock_path_of(out_path) -> Path:
    """The lock file of an output: ``<output>.lock`` beside the file a link points to, so
    that runs naming the output through different links exclude each other."""
    real = Path(os.path.realpath(out_path))
    return real.with_name(real.name + LOCK_SUFFIX)


class OutputLockedError(ValueError):
    """Another run holds the lock of this output."""


class OutputLock:
    """Exclusive lock of one output file, as a context manager.

    Parameters
    ----------
    out_path : str or Path
        The output; the lock file is ``<out_path>.lock`` in the same folder (that of the
        link's target if it is a link; created, and removed on release).

    Notes
    -----
    Advisory (``fcntl.flock``): it excludes other enclosed-mass runs, not other programs.
    Where ``fcntl`` is missing (Windows) no lock is taken. The lock descriptor is not
    inherited by spawned processes (Python opens files non-inheritable); a forked child
    gets a copy, which the batch's workers close at once (:meth:`fileno`), and the
    release unlocks explicitly, so a copy never prolongs the lock of a finished run.
    """

    def __init__(self, out_path):
        self.out_path = Path(out_path)
        self.path = lock_path_of(out_path)
        self._fd = None

    def acquire(self):
        try:
            import fcntl
        except ImportError:  # no flock on this platform
            return self
        self.path.parent.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                holder = _read_holder(fd)
                os.close(fd)
                raise OutputLockedError(
                    f"{self.out_path} is being written by another run ({holder}); wait for it "
                    f"to finish or choose another output (lock file {self.path.name})"
                ) from None
            # a holder that released meanwhile unlinks the file: lock the one on disk
            try:
                st = os.stat(self.path)
            except FileNotFoundError:
                os.close(fd)
                continue
            fst = os.fstat(fd)
            if (st.st_dev, st.st_ino) != (fst.st_dev, fst.st_ino):
                os.close(fd)
                continue
            break
        os.ftruncate(fd, 0)
        os.write(fd, json.dumps({
            "pid": os.getpid(), "host": socket.gethostname(),
            "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }).encode())
        self._fd = fd
        return self

    def fileno(self):
        """The lock file's descriptor while held, else None."""
        return self._fd

    def release(self):
        if self._fd is None:
            return
        import fcntl

        try:
            os.unlink(self.path)  # while still locked, so nobody locks a file about to vanish
        except OSError:
            pass
        fcntl.flock(self._fd, fcntl.LOCK_UN)
        os.close(self._fd)
        self._fd = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()
        return False


def _read_holder(fd, wait: float = 1.0) -> str:
    """Who holds the lock of ``fd``: the holder writes its record just after locking, so a
    run that arrives in between (empty or partial file) rereads for up to ``wait`` [s]."""
    deadline = time.monotonic() + wait
    while True:
        try:
            d = json.loads(os.pread(fd, 4096, 0).decode() or "{}")
            return f"pid {d['pid']} on {d['host']}, started {d['started']}"
        except (OSError, ValueError, KeyError, TypeError):
            if time.monotonic() >= deadline:
                return "holder unknown"
            time.sleep(0.01)


def refuse_inputs_as_output(outputs, inputs, flag="output"):
    """Raise ValueError if an output path is, or links to, one of the inputs.

    Parameters
    ----------
    outputs : sequence of str or Path
        Files about to be written (missing ones are fine).
    inputs : sequence of str or Path
        Files about to be read.
    flag : str
        Name of the output in the message (e.g. ``"--out"``).

    Notes
    -----
    Compares resolved paths (symbolic links) and, for existing files, device and inode
    (hard links, bind mounts).
    """
    outs = []
    for o in outputs:
        try:
            st = os.stat(o)
            ident = (st.st_dev, st.st_ino)
        except OSError:
            ident = None
        outs.append((os.fspath(o), os.path.realpath(o), ident))
    for f in inputs:
        real = os.path.realpath(f)
        try:
            st = os.stat(f)
            ident = (st.st_dev, st.st_ino)
        except OSError:
            ident = None
        for o, oreal, oident in outs:
            if real == oreal or (ident is not None and ident == oident):
                how = "" if os.path.abspath(o) == os.path.abspath(f) else " (the same file through a link)"
                raise ValueError(f"{flag} {o} is the input {f}{how}; writing it would destroy the "
                                 "input: choose another output")


def fsync_dir(folder) -> None:
    """fsync a folder so that a rename in it survives a power cut (best effort)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file and ``os.replace``.

    A symbolic link at ``path`` is followed (its target is replaced, the link kept).

    Returns
    -------
    Path
        The file written (the link's target if ``path`` is a link).
    """
    target = Path(os.path.realpath(path))
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    fsync_dir(target.parent)
    return target
