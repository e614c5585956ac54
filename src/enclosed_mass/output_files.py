"""Result files that no run can destroy or tear: exclusive locks, atomic writes, input guards.

Every file the package writes goes through here, so the rules hold for every command:

- :class:`OutputLock`: an exclusive lock (``filelock.lock_descriptor``: ``flock`` on POSIX,
  ``LockFileEx`` on Windows) on ``<output>.lock`` beside the output, held for the whole
  run; a second run on the same output fails at once with :class:`OutputLockedError`
  naming the holder (pid, host, start time). The system drops the lock when its process
  dies, however it dies, so a stale lock file never blocks. The lock file is opened
  without following a symbolic link, and a file there that is not a lock file of ours
  (a link, a hard link, a device, a file with other contents) is refused, untouched.
- :func:`refuse_inputs_as_output`: an output that is an input, a link to it or a hard
  link of it is an error before anything is written.
- :func:`check_output_target`: an output that exists and is not a regular file (a
  device such as ``/dev/null``, a named pipe, a socket, a folder) is an error: writing
  it would replace it.
- :func:`check_output_folder`: a folder to write into (a report) exists as a folder or
  can be made one: never a file, nor a path through a file.
- :func:`refuse_foreign_file`: a file the run would replace that holds no line of ours
  (a user's own ``report.md``) is an error, the file untouched.
- :func:`atomic_writer`, :func:`atomic_write_bytes`: a new temporary file (``O_EXCL``,
  never through a link) in the output's own folder, fsync'ed, then ``os.replace``:
  readers see the old file or the new one, never a part.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import socket
import stat
import tempfile
import time
from pathlib import Path

__all__ = ["LOCK_SUFFIX", "lock_path_of", "OutputLock", "OutputLockedError", "atomic_write_bytes",
           "atomic_writer", "check_output_target", "refuse_inputs_as_output", "fsync_dir",
           "file_kind", "nofollow_opener", "atomic_write_text", "check_output_folder", "refuse_foreign_file", "REPORT_MARKER"]

LOCK_SUFFIX = ".lock"
REPORT_MARKER = "<!-- written by enclosed-mass: a later run into this folder replaces this file -->"
"""The first line of every ``report.md`` :mod:`enclosed_mass.studies.measured_report` writes: the
command line replaces a report.md only where it finds it (:func:`refuse_foreign_file`), never a
user's own file."""
_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)  # POSIX; Windows has no symbolic-link opens to refuse
_NONBLOCK = getattr(os, "O_NONBLOCK", 0)  # a FIFO at the lock's name must not hang the open
_UMASK = os.umask(0o022)
os.umask(_UMASK)  # read once, at import (changing it later would race other threads)


def file_kind(mode: int) -> str:
    """What a file of this ``st_mode`` is, in words (``"a named pipe (FIFO)"``)."""
    for test, what in ((stat.S_ISREG, "a regular file"), (stat.S_ISDIR, "a folder"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISFIFO, "a named pipe (FIFO)"), (stat.S_ISSOCK, "a socket"),
                       (stat.S_ISLNK, "a symbolic link")):
        if test(mode):
            return what
    return "not a regular file"


def check_output_target(path, flag="output") -> None:
    """Raise ValueError if ``path`` exists (through links) and is not a regular file.

    Parameters
    ----------
    path : str or Path
        A file about to be written (missing is fine).
    flag : str
        Name of the output in the message (e.g. ``"--out"``).
    """
    try:
        st = os.stat(path)
    except OSError:  # missing (or unreachable: the write itself then says why)
        return
    if not stat.S_ISREG(st.st_mode):
        raise ValueError(f"{flag} {path} is {file_kind(st.st_mode)}, not a regular file; writing it would "
                         "replace it: choose a file to write")


def check_output_folder(path, flag="output folder") -> None:
    """Raise ValueError unless ``path`` is a folder or can be made one.

    Parameters
    ----------
    path : str or Path
        A folder about to be written into (missing is fine: it is created).
    flag : str
        Name of the folder in the message (e.g. ``"--report"``).

    Notes
    -----
    Walks up to the nearest existing path (through links): it must be a folder, else
    the folder could never be created (an existing file, or a path through one).
    """
    p = Path(os.path.abspath(path))
    for q in (p, *p.parents):
        try:
            st = os.stat(q)
        except (FileNotFoundError, NotADirectoryError):  # missing, or below a file: look further up
            continue
        except OSError:  # unreachable: the write itself then says why
            return
        if stat.S_ISDIR(st.st_mode):
            return
        if q == p:
            raise ValueError(f"{flag} {path} is {file_kind(st.st_mode)}, not a folder: {flag} names a folder "
                             "to write into; choose a folder or a new name")
        raise ValueError(f"{flag} {path} cannot be made a folder: {q} is {file_kind(st.st_mode)}")


def refuse_foreign_file(path, marker: re.Pattern, flag="output") -> None:
    """Raise ValueError if ``path`` exists and no line of it matches ``marker``.

    Parameters
    ----------
    path : str or Path
        A file a run would replace (missing is fine).
    marker : re.Pattern
        A line only the writer of ``path`` writes (compiled with ``re.MULTILINE``).
    flag : str
        Name of the output in the message (e.g. ``"--report"``).

    Notes
    -----
    Reads at most the first 1 MiB (bytes that are not UTF-8 match nothing).
    """
    try:
        fd = os.open(path, os.O_RDONLY | _NONBLOCK)  # a FIFO there must not hang the check
    except OSError:  # missing, or unreadable: the write itself then says why
        return
    with os.fdopen(fd, "rb") as f:
        if not stat.S_ISREG(os.fstat(fd).st_mode):  # refused by the write (check_output_target)
            return
        head = f.read(1 << 20)
    if not marker.search(head.decode("utf-8", errors="replace")):
        raise ValueError(f"{flag}: {path} exists and was not written by enclosed-mass; it is never replaced: "
                         "move it or choose another folder")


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
    Advisory (``filelock.lock_descriptor``: ``flock`` on POSIX, a one-byte ``LockFileEx``
    at offset 0 on Windows, so the holder record starts at offset 1): it excludes other
    enclosed-mass runs, not other programs. The lock descriptor is not inherited by
    spawned processes (Python opens files non-inheritable); a forked child gets a copy,
    which the batch's workers close at once (:meth:`fileno`), and the release unlocks
    explicitly, so a copy never prolongs the lock of a finished run.

    Raises (on acquire) ValueError, leaving the file as it is, when the lock path is a
    symbolic link, not a regular file, has other links (a hard link of another file) or
    holds anything but a lock record: it is then not ours to truncate or remove.
    """

    def __init__(self, out_path):
        self.out_path = Path(out_path)
        self.path = lock_path_of(out_path)
        self._fd = None

    def acquire(self):
        from filelock import lock_descriptor

        self.path.parent.mkdir(parents=True, exist_ok=True)
        while True:
            fd = self._open()
            if not lock_descriptor(fd, blocking=False):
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
        try:
            self._refuse_foreign(fd)
        except BaseException:
            _unlock_close(fd)
            raise
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, b"\n" + json.dumps({
            "pid": os.getpid(), "host": socket.gethostname(),
            "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }).encode())
        self._fd = fd
        return self

    def _open(self) -> int:
        """The lock file's descriptor, opened without following a link at its name."""
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | _NOFOLLOW | _NONBLOCK, 0o644)
        except OSError as exc:
            if os.path.islink(self.path):
                raise ValueError(f"lock file {self.path} is a symbolic link; it is not followed (a run "
                                 "would write where it points): remove it") from None
            raise ValueError(f"lock file {self.path} cannot be opened: {exc.strerror or exc}") from None
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or st.st_nlink > 1:
            os.close(fd)
            what = file_kind(st.st_mode) if not stat.S_ISREG(st.st_mode) else "a file with other hard links"
            raise ValueError(f"lock file {self.path} is {what}, not a lock file of enclosed-mass; it was "
                             "left as it is: remove it or choose another output")
        return fd

    def _refuse_foreign(self, fd) -> None:
        """ValueError if the (locked) file holds anything but a record of ours: an input
        or another program's file of that name is never truncated or removed."""
        os.lseek(fd, 0, os.SEEK_SET)
        data = os.read(fd, 4097).strip()
        if not data or data.startswith(b'{"pid": '):  # ours, or cut by a kill while written
            return
        raise ValueError(f"{self.path} exists and is not a lock file of enclosed-mass; it was left as it "
                         "is: rename it or choose another output")

    def fileno(self):
        """The lock file's descriptor while held, else None."""
        return self._fd

    def release(self):
        if self._fd is None:
            return
        try:
            os.unlink(self.path)  # while still locked, so nobody locks a file about to vanish
        except OSError:  # Windows cannot remove an open file: a stale record of ours stays
            pass
        _unlock_close(self._fd)
        self._fd = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()
        return False


def _unlock_close(fd) -> None:
    from filelock import unlock_descriptor

    try:
        unlock_descriptor(fd)
    finally:
        os.close(fd)


def _read_holder(fd, wait: float = 1.0) -> str:
    """Who holds the lock of ``fd``: the holder writes its record just after locking, so a
    run that arrives in between (empty or partial file) rereads for up to ``wait`` [s].
    Read from offset 1 (Windows locks byte 0)."""
    deadline = time.monotonic() + wait
    while True:
        try:
            os.lseek(fd, 1, os.SEEK_SET)
            d = json.loads(os.read(fd, 4096).decode() or "{}")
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


def nofollow_opener(path, flags):
    """``opener`` of :func:`open` that never follows a symbolic link at the name itself
    (for files beside an output that nobody named, e.g. a progress record)."""
    return os.open(path, flags | _NOFOLLOW, 0o666)


@contextlib.contextmanager
def atomic_writer(path, flag="output", follow_links=True):
    """A binary file whose bytes replace ``path`` when the ``with`` block ends without error.

    The temporary file is new (``O_CREAT | O_EXCL``, never through a link: ``tempfile.
    mkstemp``) in the folder of the file written, fsync'ed, given the mode of the file it
    replaces (new files: 0666 less the umask), then renamed over it (``os.replace``) and
    the folder fsync'ed. On an error or interruption it is removed and ``path`` is as
    before. A symbolic link at ``path`` is followed (its target is replaced, the link
    kept). An existing target that is not a regular file is refused
    (:func:`check_output_target`), also just before the rename.

    Parameters
    ----------
    path : str or Path
    flag : str
        Name of the output in messages.
    follow_links : bool
        False: a link at ``path`` is itself replaced (for files nobody named, whose link
        could only have been planted: its target is never written).

    Yields
    ------
    file object (binary), with ``.target`` the Path written
    """
    target = Path(os.path.realpath(path) if follow_links else os.path.abspath(path))
    check_output_target(target, flag)
    target.parent.mkdir(parents=True, exist_ok=True)
    mode = 0o666 & ~_UMASK
    with contextlib.suppress(OSError):
        st = os.stat(target, follow_symlinks=follow_links)
        if stat.S_ISREG(st.st_mode):
            mode = stat.S_IMODE(st.st_mode)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        if hasattr(os, "fchmod"):
            os.fchmod(fd, mode)
        with os.fdopen(fd, "wb") as f:
            f.target = target
            yield f
            f.flush()
            os.fsync(f.fileno())
        check_output_target(target, flag)  # replaced by a device meanwhile: never rename over it
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    fsync_dir(target.parent)


def atomic_write_bytes(path, data: bytes, flag="output") -> Path:
    """Write ``data`` to ``path`` through :func:`atomic_writer`.

    Returns
    -------
    Path
        The file written (the link's target if ``path`` is a link).
    """
    with atomic_writer(path, flag) as f:
        f.write(data)
    return f.target


def atomic_write_text(path, text: str, flag="output") -> Path:
    """Write ``text`` (UTF-8) to ``path`` through :func:`atomic_writer`; the Path written."""
    return atomic_write_bytes(path, text.encode("utf-8"), flag)
