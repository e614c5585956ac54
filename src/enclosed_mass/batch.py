"""Batch estimation over many pressure files that loses nothing.

:func:`run_batch` reads every input file (:func:`enclosed_mass.io.read_pressure`),
estimates the enclosed mass of each cycle (:func:`enclosed_mass.estimators.estimate`) and
appends one CSV row per cycle to ``out_path``:

``file, cycle, mass_mg, standard_error_mg, cycle_standard_error_mg, temperature_ivc_K, settled_deg, status,
method, message, imep_gross_bar, imep_net_bar, pmax_bar, pmax_deg, mfb10_deg, mfb50_deg, mfb90_deg``

(the combustion metrics of each cycle as ``estimate`` writes them,
:func:`enclosed_mass.analysis.result_metrics`; NaN where a metric cannot be told)

(edge units as :func:`enclosed_mass.io.results_csv.estimate_rows`; angles firing TDC at 0; ``\\n``
line ends). A file that cannot be read or that the estimator rejects as a whole gives one
row with status ``"file_error"``, an empty cycle and the reason in ``message``; a bad
cycle has its estimator status (``"bad_input"``, ``"not_settled"``, ...). Nothing stops
the batch.

One run per output
    The run holds an exclusive lock on ``<out_path>.lock``
    (:class:`~enclosed_mass.output_files.OutputLock`) from before the first byte until the
    end; a second run on the same output fails at once naming the holder. An output (or
    its progress or lock file) that is, or links to, an input is refused before anything
    is written.

Incremental output and resume
    The rows of a file are written as one block, in cycle order, appended and fsync'ed
    (with its progress record) as soon as that file and all files before it are done, so
    that a kill loses at most the files in flight. A progress file ``<out_path>.progress``
    (JSON lines) records the run settings and, per block, the input's key -- absolute
    path, size [bytes] and BLAKE2b digest of its bytes -- the block's byte range, digest
    and row counts per status (and of the ok rows per source of their estimate), and the file's
    :class:`FileSummary`. With ``resume=True`` a re-run checks every recorded block
    against the output (an output edited since is an error, never silently reused),
    removes a block an interruption left half-written, skips inputs whose content is
    unchanged, re-runs the changed ones and, at the end, puts the blocks in input order
    and removes the blocks of inputs no longer named (a file removed or renamed since:
    its rows would otherwise stay, twice after a rename) -- every rewrite goes through a
    temporary file and ``os.replace``. An interrupted run
    resumed this way ends with the same bytes as an uninterrupted one. Different settings
    (method, window, speed, engine, options) are an error; ``resume=False`` starts anew.

Inputs that are not regular files
    A named pipe, a process substitution (``<(cat f)``), a device or a socket gives a
    ``file_error`` row without being opened: it would hang the run or be consumed by the
    content digest before it is read.

Interruption
    SIGINT (Ctrl-C) and SIGTERM stop the run at once: worker processes are killed, the
    finished results (also those waiting for their turn) are written, and
    :class:`BatchInterrupted` (a ``KeyboardInterrupt``) is raised. Workers also die with
    a parent that is killed outright (``PR_SET_PDEATHSIG`` on Linux, and a watchdog thread).

Parallel and distributed
    ``workers > 1`` runs files in a ``ProcessPoolExecutor`` of ``min(workers, files to
    do)`` processes (one file to do runs here), all started before the output is opened.
    They are forked from this process where that is safe (POSIX but not macOS, no other
    thread running, numba's thread pool not started here: see :func:`_start_method`),
    so that they start in milliseconds with the modules and compiled code already loaded;
    otherwise spawned (each imports the package: seconds). Numba threads per worker =
    usable cores // workers; ``workers`` is capped at the usable cores
    (``os.sched_getaffinity``). ``scheduler="dask://HOST:PORT"`` sends the same per-file
    tasks to a Dask cluster (optional dependency ``dask[distributed]``; the workers need
    ``enclosed_mass`` importable and the files readable at the same paths); each task
    limits numba's threads to the cores of its machine shared among the Dask workers on
    it (:func:`dask_thread_budget`). At most ``2 * workers`` files (or twice the
    cluster's threads) are in flight. Tasks carry file paths, not data; results come back
    as the CSV text of the file's rows. The output's bytes do not depend on any of this.

Memory
    A file's cycles are estimated ``chunk_cycles`` at a time, so the estimator's work
    arrays (per-sample traces) stay bounded by the chunk, not the file; per-sample traces
    are not kept (``keep_traces=False`` where the estimator has it).
"""

from __future__ import annotations

import csv
import glob
import hashlib
import io
import itertools
import json
import math
import os
import re
import signal
import sys
import threading
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from .io.results_csv import METRIC_FILE_COLUMNS, RESULT_COLUMNS, TEXT_COLUMNS, spreadsheet_text
from .output_files import (OutputLock, atomic_writer, check_output_target, file_kind, lock_path_of,
                           nofollow_opener, refuse_inputs_as_output)

__all__ = ["BATCH_COLUMNS", "BatchInterrupted", "BatchSummary", "FileSummary", "file_summary", "expand_inputs", "run_batch",
           "estimate_file_rows", "estimate_chunks", "usable_cores", "dask_thread_budget",
           "progress_path_of"]

BATCH_COLUMNS = ("file",) + RESULT_COLUMNS + METRIC_FILE_COLUMNS
"""Columns of the batch CSV."""

FILE_ERROR = "file_error"
_PROGRESS_SUFFIX = ".progress"
_PROGRESS_VERSION = 5  # 3: the cycle_standard_error_mg column; 4: the metric columns; 5: per-file summaries
_GLOB_CHARS = "*?["
_HASH_CHUNK = 1 << 20
_ESTIMATE_LOCK = threading.Lock()  # numba's workqueue layer is not thread-safe


class BatchInterrupted(KeyboardInterrupt):
    """A batch stopped by SIGINT or SIGTERM after writing every finished result.

    Attributes
    ----------
    signum : int
        The signal.
    out_path : Path or None
        The output, complete up to the files finished.
    """

    def __init__(self, signum, out_path=None):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum
        self.out_path = out_path


@dataclass(frozen=True)
class BatchSummary:
    """What a :func:`run_batch` call did.

    Attributes
    ----------
    out_path : Path
        The results CSV.
    progress_path : Path
        The progress (resume) file.
    files : int
        Input files after expansion.
    processed : int
        Files processed by this call.
    skipped : int
        Files already complete in ``out_path`` (resume).
    file_errors : tuple of (str, str)
        (file, message) of the files that gave a ``"file_error"`` row in this call.
    cycles : int
        Cycle rows written by this call.
    status_counts : dict
        Cycle rows per status written by this call.
    elapsed : float [s]
        Wall-clock time.
    output_counts : dict
        Rows per status (``"file_error"`` included) of the inputs of this call in the
        whole output, i.e. also of the files already complete.
    output_sources : dict
        Of the same rows, the ok ones per source of their estimate
        (:meth:`~enclosed_mass.estimators.base.EstimateResult.source_counts`).
    workers : int
        Worker processes allowed (after the cap at the usable cores).
    executor : str
        Where the files ran: ``"serial"`` (this process: one worker, or one file to
        do), ``"fork"`` or ``"spawn"`` (a process pool started that way; one that replaces
        a pool broken by a dead worker is spawned when threads of the old one still run)
        or ``"dask"``.
    dropped : tuple of str
        Files whose rows a resume removed from the output: no longer among the inputs
        (removed or renamed since).
    file_summaries : tuple of FileSummary
        One per input, in input order, also of the files already complete (from their
        progress records).
    """

    out_path: Path
    progress_path: Path
    files: int
    processed: int
    skipped: int
    file_errors: tuple = ()
    cycles: int = 0
    status_counts: dict = field(default_factory=dict)
    elapsed: float = 0.0
    output_counts: dict = field(default_factory=dict)
    workers: int = 1
    executor: str = "serial"
    dropped: tuple = ()
    output_sources: dict = field(default_factory=dict)
    file_summaries: tuple = ()


@dataclass(frozen=True)
class FileSummary:
    """One input file of a run: its point mean and cycle-to-cycle variation.

    Attributes
    ----------
    file : str, the file as its rows name it
    cycles : int [-], cycle rows (0 for a file_error)
    ok : int [-], ok rows
    mean : float [kg], mean of the ok cycles, as the run summary and the report give it (NaN
        without ok cycles)
    standard_error : float [kg], of that mean: the error common to the cycles (mean over the ok
        cycles of ``sqrt(standard_error^2 - cycle_standard_error^2)``) does not average down, the
        independent one does (RMS ``cycle_standard_error / sqrt(ok)``), in quadrature
    cov : float [-], cycle-to-cycle CoV of trapped mass, the estimates' own noise removed (NaN
        for fewer than 3 ok cycles)
    cov_standard_error : float [-]
    prior_only : int [-], ok cycles whose estimate is the prior only
    speed_rpm : float [rpm], the speed the file was estimated at (NaN: not recorded)
    """

    file: str
    cycles: int
    ok: int
    mean: float
    standard_error: float
    cov: float
    cov_standard_error: float
    prior_only: int = 0
    speed_rpm: float = math.nan


def file_summary(file, statuses, masses, standard_errors, cycle_standard_errors, prior_only=0,
                 speed_rpm=math.nan) -> FileSummary:
    """The :class:`FileSummary` of one file's cycles.

    Parameters
    ----------
    file : str
    statuses : sequence of str, per cycle
    masses, standard_errors, cycle_standard_errors : arrays (cycles,) [kg] (NaN independent part:
        taken as 0, the whole error common)
    prior_only : int [-]
    speed_rpm : float [rpm]
    """
    from .cyclic_variation import mass_variation

    ok = np.asarray(statuses, dtype=object) == "ok"
    m, se, cse = (np.asarray(x, dtype=float)[ok] for x in (masses, standard_errors, cycle_standard_errors))
    n = int(ok.sum())
    if n == 0:
        return FileSummary(str(file), len(ok), 0, math.nan, math.nan, math.nan, math.nan, int(prior_only),
                           float(speed_rpm))
    var = mass_variation(m, cse)
    cse = np.where(np.isfinite(cse), cse, 0.0)
    common = float(np.mean(np.sqrt(np.maximum(se**2 - cse**2, 0.0))))
    independent = math.sqrt(float(np.mean(cse**2)) / n)
    return FileSummary(str(file), len(ok), n, float(m.mean()), math.hypot(common, independent), var.cov,
                       var.cov_standard_error, int(prior_only), float(speed_rpm))


def progress_path_of(out_path) -> Path:
    """The progress (resume) record of a batch output: ``<out_path>.progress``."""
    out_path = Path(out_path)
    return out_path.with_name(out_path.name + _PROGRESS_SUFFIX)


def usable_cores() -> int:
    """Cores this process may run on (``os.sched_getaffinity``, else ``os.cpu_count``)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


# ------------------------------------------------------------------------ inputs
def _glob_regex(pattern: str):
    """Regex of a glob pattern over '/'-separated relative paths (``**`` = any folders)."""
    parts = []
    tokens = pattern.split("/")
    for k, tok in enumerate(tokens):
        last = k == len(tokens) - 1
        if tok == "**":
            parts.append(".*" if last else "(?:[^/]+/)*")
            continue
        parts.append(_segment(tok) + ("" if last else "/"))
    return re.compile("".join(parts) + r"\Z")


def _segment(tok: str) -> str:
    """Regex of one path segment of a glob (``*``, ``?``, ``[...]``; never matching '/')."""
    out, i = [], 0
    while i < len(tok):
        c = tok[i]
        if c == "*":
            out.append("[^/]*")
        elif c == "?":
            out.append("[^/]")
        elif c == "[":
            j = tok.find("]", i + 2 if tok[i + 1 : i + 2] in ("!", "]") else i + 1)
            if j < 0:
                out.append(re.escape(c))
            else:
                body = tok[i + 1 : j]
                if body.startswith("!"):
                    body = "^" + body[1:]
                out.append("[" + body.replace("\\", "\\\\") + "]")
                i = j
        else:
            out.append(re.escape(c))
        i += 1
    return "".join(out)


def _recursive_glob(pattern: str) -> list[str]:
    """Matches of a pattern with ``**``, walking folders without following folder links.

    ``glob.glob(recursive=True)`` follows links to folders, so a link to a parent folder
    loops (until the path length limit). Here a linked folder can be matched (and is then
    expanded one level, like any folder), never descended. Hidden names are skipped.
    """
    norm = pattern.replace(os.sep, "/")
    parts = norm.split("/")
    k = next(i for i, t in enumerate(parts) if any(ch in t for ch in _GLOB_CHARS))
    prefix = "/".join(parts[:k])
    root = prefix if prefix else "."
    if norm.startswith("/") and not prefix:
        root = "/"
    rx = _glob_regex("/".join(parts[k:]))
    found = []
    for dirpath, dirnames, filenames in os.walk(root, followlinks=False):
        dirnames[:] = [d for d in dirnames if not d.startswith(".")]
        rel_dir = os.path.relpath(dirpath, root).replace(os.sep, "/")
        rel_dir = "" if rel_dir == "." else rel_dir + "/"
        for name in dirnames + filenames:
            if name.startswith("."):
                continue
            if rx.match(rel_dir + name):
                found.append(os.path.join(prefix, rel_dir + name) if prefix else rel_dir + name)
    return sorted(found)


def expand_inputs(inputs, exclude=()) -> list[str]:
    """Files named by ``inputs``, in order, without duplicates.

    Parameters
    ----------
    inputs : str, Path or sequence of them
        Files (taken as given, even if unreadable: they then give a ``"file_error"``
        row), folders (every non-hidden entry that is not a folder, sorted by name, not
        recursive: unreadable, empty, dangling-link and unrecognised files are taken too
        and give a ``"file_error"`` row with the reason) and glob patterns (``*``, ``?``,
        ``[``; ``**`` any depth of folders, never following links to folders; matches
        sorted; folders matched are expanded as folders).
    exclude : sequence of str or Path
        Files never taken from folders or globs (e.g. the output itself).

    Returns
    -------
    list of str
        Paths as given or found (relative stays relative).

    Raises
    ------
    ValueError
        No input, or a folder or glob that yields no file.
    """
    if isinstance(inputs, (str, os.PathLike)):
        inputs = [inputs]
    inputs = list(inputs)
    if not inputs:
        raise ValueError("no inputs given; expected files, folders or glob patterns")
    skip = {os.path.realpath(os.fspath(p)) for p in exclude}
    out, seen = [], set()

    def add(p, explicit):
        real = os.path.realpath(p)
        if real in seen or (not explicit and real in skip):
            return
        seen.add(real)
        out.append(str(p))

    def folder(d):
        found = []
        for f in sorted(Path(d).iterdir(), key=lambda f: f.name):
            if f.name.startswith(".") or f.is_dir():  # sub-folders: not recursive
                continue
            if os.path.realpath(f) not in skip:
                found.append(str(Path(d) / f.name))
        return found

    for item in inputs:
        s = os.fspath(item)
        if os.path.isdir(s):
            files = folder(s)
            if not files:
                raise ValueError(f"folder {s} holds no file")
            for f in files:
                add(f, False)
        elif any(ch in s for ch in _GLOB_CHARS) and not os.path.lexists(s):
            if "**" in s:
                matches = _recursive_glob(s)
            else:
                matches = sorted(glob.glob(s))
            n0 = len(out)
            for m in matches:
                if os.path.isdir(m):
                    for f in folder(m):
                        add(f, False)
                elif os.path.realpath(m) not in skip and not Path(m).name.startswith("."):
                    add(m, False)
            if len(out) == n0 and not any(os.path.realpath(m) in seen for m in matches):
                raise ValueError(f"glob pattern {s!r} matches no file")
        else:
            add(s, True)  # a named file: missing or unreadable gives a file_error row
    return out


def _content_key(path) -> list:
    """[absolute path, size [bytes], BLAKE2b-128 hex digest of the bytes]; the last two
    are None when the file cannot be read (it then gives a file_error row)."""
    a = os.path.abspath(path)
    h = hashlib.blake2b(digest_size=16)
    if _not_regular(a):  # a pipe would hang here, or be consumed before it is read
        return [a, None, None]
    try:
        with open(a, "rb") as f:
            size = 0
            while True:
                chunk = f.read(_HASH_CHUNK)
                if not chunk:
                    break
                size += len(chunk)
                h.update(chunk)
    except OSError:
        return [a, None, None]
    return [a, size, h.hexdigest()]


def _not_regular(path):
    """What ``path`` is in words when it exists and is not a regular file, else None."""
    import stat

    try:
        mode = os.stat(path).st_mode
    except OSError:
        return None
    return None if stat.S_ISREG(mode) else file_kind(mode)


# ------------------------------------------------------------------------ per file
def _batch_options(method, window, estimate_options):
    """The one validated :class:`EstimateOptions` of a batch (no per-sample traces);
    an option error raises here, before any file is read."""
    from .estimators.options import EstimateOptions, resolve_options

    if isinstance(estimate_options, EstimateOptions):
        base, fields = estimate_options, ({} if window == "compression" else {"window": window})
    else:
        base, fields = None, {"window": window, **(estimate_options or {})}
    opts = resolve_options(method, base, fields)
    return resolve_options(method, opts, {"keep_traces": False})


def _fmt_row(w, file, row):
    w.writerow([spreadsheet_text(file),
                *(spreadsheet_text(row[c]) if c in TEXT_COLUMNS else row[c] for c in RESULT_COLUMNS),
                *(row.get(name, "nan") for name in METRIC_FILE_COLUMNS)])


def estimate_file_rows(path, spec, speed_rpm, *, method="mle", window="compression",
                       read_options=None, estimate_options=None, chunk_cycles=10000,
                       file_label=None, conditions=None):
    """Estimate one file and return its CSV block (never raises for a bad file).

    Parameters
    ----------
    path : str or Path
    spec : EngineSpec
    speed_rpm : float [rpm]
    method, window : see :func:`enclosed_mass.estimators.estimate`
    read_options : dict or None
        Keyword arguments of :func:`enclosed_mass.io.read_pressure` (``speed_rpm``
        defaults to ``speed_rpm``).
    estimate_options : EstimateOptions, dict of option fields, or None
    chunk_cycles : int [-]
        Cycles estimated per call.
    file_label : str or None
        Value of the ``file`` column; default ``str(path)``.
    conditions : RunConditions or None
        This file's conditions (:mod:`enclosed_mass.io.conditions`): its speed (else ``speed_rpm``),
        intake state, ignition, TDC offset, pegging, angle convention and pressure unit over
        ``spec`` and ``read_options``; conditions that do not fit the engine are a ``file_error``.

    Returns
    -------
    text : str
        CSV rows (no header), ``\\n`` line ends.
    counts : dict
        Rows per status.
    error : str or None
        Message of a ``"file_error"``.
    sources : dict
        Ok rows per source of their estimate
        (:meth:`~enclosed_mass.estimators.base.EstimateResult.source_counts`).
    summary : FileSummary
        Of the rows (``speed_rpm`` NaN: the caller's to set).
    """
    from .io import PressureFileError, check_pressure_plausibility, iter_pressure_chunks

    label = str(path) if file_label is None else file_label
    buf = io.StringIO()

    def fail(msg):
        return _error_block(label, method, msg)

    if conditions is not None:
        try:
            spec, speed_rpm, read_options = conditions.apply(spec, speed_rpm, read_options)
        except ValueError as exc:
            return fail(f"conditions: {exc}")
    ropts = {"speed_rpm": speed_rpm, **(read_options or {})}
    eopts = _batch_options(method, window, estimate_options)

    if os.path.islink(path) and not os.path.exists(path):
        return fail(f"read: {path}: dangling link to {os.readlink(path)} (no such file)")
    kind = _not_regular(path)
    if kind is not None:
        return fail(f"read: {path}: is {kind}, not a regular file; save the data to a file and "
                    "estimate that")
    try:
        # streamed where the format allows: memory bounded by one chunk, not the file
        chunks = iter_pressure_chunks(path, max(1, int(chunk_cycles)), **ropts)
        first = next(chunks)
        check_pressure_plausibility(first, spec, strict=True)
    except StopIteration:
        return fail(f"read: {path}: no cycle in the file")
    except ValueError as exc:  # PressureFileError and argument errors
        return fail(f"read: {exc}")
    except Exception as exc:  # a reader bug must not stop the batch either
        return fail(f"read: internal error {type(exc).__name__}: {exc}")
    sources, values = {}, []
    try:
        counts = estimate_chunks(first.theta, itertools.chain([first], chunks), spec, speed_rpm, buf,
                                 method=method, window=window, estimate_options=eopts, file_label=label,
                                 sources=sources, values=values)
    except PressureFileError as exc:  # a streamed file can fail after its first chunks: drop the block
        return fail(f"read: {exc}")
    except (ValueError, TypeError) as exc:  # the estimator rejects the whole input
        return fail(f"estimate: {exc}")
    except Exception as exc:
        return fail(f"estimate: internal error {type(exc).__name__}: {exc}")
    statuses, *kg = (np.concatenate(v) for v in zip(*values))
    return buf.getvalue(), counts, None, sources, file_summary(label, statuses, *kg,
                                                              prior_only=sources.get("prior-only", 0))


def estimate_chunks(theta, chunks, spec, speed_rpm, out, *, method="mle", window="compression",
                    estimate_options=None, file_label="", sources=None, values=None):
    """Estimate cycles chunk by chunk and write their CSV rows to ``out``.

    Memory is bounded by one chunk (its pressure and the estimator's work arrays): the
    chunks may come from a generator, e.g. a reader of a huge record.

    Parameters
    ----------
    theta : array (n,) [rad]
        Uniform crank-angle grid of every chunk, firing TDC at 0.
    chunks : iterable of PressureData or of (cycle_ids, pressure)
        Per chunk, in order: a :class:`~enclosed_mass.io.PressureData` on ``theta`` (its
        ``cycle_problems`` as :func:`enclosed_mass.estimators.estimate` takes them), or ``cycle_ids`` (k,) int and
        ``pressure`` (k, n) [Pa].
    spec : EngineSpec
    speed_rpm : float [rpm]
    out : text stream
        Receives the rows (columns :data:`BATCH_COLUMNS`, no header, ``\\n`` line ends).
    method, window, estimate_options : see :func:`enclosed_mass.estimators.estimate`
    file_label : str
        Value of the ``file`` column.
    sources : dict, optional
        Filled with the ok rows per source of their estimate
        (:meth:`~enclosed_mass.estimators.base.EstimateResult.source_counts`).
    values : list, optional
        Appended per chunk (statuses, masses, standard_errors, cycle_standard_errors) [kg], the
        masses as the rows give them (to mg and back).

    Returns
    -------
    dict
        Rows per status.

    Raises
    ------
    ValueError
        The estimator rejects a chunk as a whole (grid, window).
    """
    from .analysis import result_metrics
    from .estimators import estimate
    from .io.results_csv import estimate_rows

    w = csv.writer(out, lineterminator="\n")
    opts = _batch_options(method, window, estimate_options)
    counts = {}
    for chunk in chunks:
        if isinstance(chunk, tuple):
            ids, data = chunk[0], (theta, chunk[1])
        else:
            ids, data = chunk.cycle_ids, chunk
        if threading.current_thread() is threading.main_thread():
            res = estimate(data, spec, speed_rpm, method=method, options=opts)
        else:  # e.g. a Dask worker thread
            with _ESTIMATE_LOCK:
                res = estimate(data, spec, speed_rpm, method=method, options=opts)
        th, p = (data.theta, data.pressure) if not isinstance(data, tuple) else data
        try:
            res = replace(res, metrics=result_metrics(res, th, np.atleast_2d(p), spec, speed_rpm))
        except (ValueError, FloatingPointError):  # the masses stand without their metrics (NaN columns)
            pass
        for row in estimate_rows(res, ids):
            _fmt_row(w, file_label, row)
            counts[row["status"]] = counts.get(row["status"], 0) + 1
        if sources is not None:
            for k, v in res.source_counts().items():
                sources[k] = sources.get(k, 0) + v
        if values is not None:
            values.append((np.asarray(res.statuses, dtype=object),
                           *(np.asarray(x, dtype=float) * 1e6 * 1e-6
                             for x in (res.masses, res.standard_errors, res.cycle_standard_errors))))
        del res
    return counts


def _error_block(label, method, msg):
    """(text, counts, message, sources, summary) of the one ``file_error`` row of a file."""
    out = io.StringIO()
    _fmt_row(csv.writer(out, lineterminator="\n"), label,
             {"cycle": "", "mass_mg": "nan", "standard_error_mg": "nan", "cycle_standard_error_mg": "nan",
              "temperature_ivc_K": "nan", "settled_deg": "nan", "status": FILE_ERROR, "method": method,
              "message": msg})
    return out.getvalue(), {FILE_ERROR: 1}, msg, {}, file_summary(label, (), (), (), ())


def _task(args):
    """Picklable per-file task: (index, key, text, counts, error, sources, summary).

    The key is taken before the file is read: a file edited during the run then has a
    key that does not match its content, and a resume runs it again. ``threads`` (Dask
    only; the pool sets it once per worker) is the numba thread budget of the thread that
    runs the task (numba's setting is per thread).
    """
    index, path, spec, speed_rpm, method, window, ropts, eopts, chunk, threads, cond, label = args
    if threads is not None:
        _set_numba_threads(threads)
    key = _content_key(path)
    return (index, key, *estimate_file_rows(path, spec, speed_rpm, method=method, window=window,
                                            read_options=ropts, estimate_options=eopts,
                                            chunk_cycles=chunk, conditions=cond, file_label=label))


def _die_with_parent(parent_pid):
    """End this worker when its parent dies, even by SIGKILL."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG = 1
        except Exception:  # noqa: BLE001 - the watchdog below still works
            pass
    if os.getppid() != parent_pid:  # the parent died before the prctl
        os._exit(1)

    def watchdog():
        while True:
            time.sleep(0.5)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watchdog, name="enclosed-mass-parent-watchdog", daemon=True).start()


START_METHODS = ("fork", "spawn")


def _start_method() -> str:
    """Start method of the pool's workers: ``"fork"`` where that is safe, else ``"spawn"``.

    Safe means: a POSIX system other than macOS (whose system libraries do not survive a
    fork), no other thread in this process (a fork copies the locks other threads hold,
    not the threads), and numba's thread pool never started here (GNU OpenMP, numba's
    threading layer where it is installed, hangs in a child forked after it started).
    """
    import multiprocessing

    if sys.platform == "darwin" or "fork" not in multiprocessing.get_all_start_methods():
        return "spawn"
    if threading.active_count() > 1:
        return "spawn"
    parallel = sys.modules.get("numba.np.ufunc.parallel")
    if parallel is not None and getattr(parallel, "_is_initialized", True):
        return "spawn"
    return "fork"


def _preload_task_modules():
    """Import here what a task runs, so that forked workers start with it loaded."""
    from . import io  # noqa: F401
    from .io import results_csv  # noqa: F401
    from .estimators import estimate  # noqa: F401


def _set_numba_threads(threads):
    """Numba threads of the calling thread: ``threads``, at most numba's maximum."""
    try:
        import numba

        numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))
    except Exception:  # noqa: BLE001 - best effort only
        pass


def _init_worker(threads, parent_pid=None, inherited_fds=()):
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and kills us
    if hasattr(signal, "pthread_sigmask"):  # started inside submit, with SIGINT blocked (see there)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a forked worker has the parent's handler
    for fd in inherited_fds:  # forked: the output lock and files are the parent's alone
        try:
            os.close(fd)
        except OSError:
            pass
    if parent_pid is not None:
        _die_with_parent(parent_pid)
    _set_numba_threads(threads)


def _noop():
    return None


# ------------------------------------------------------------------------ progress file
def _settings(spec, speed_rpm, method, window, read_options, estimate_options, conditions=None, labels=None):
    out = {
        "method": method,
        "window": repr(window),
        "speed_rpm": repr(None if speed_rpm is None else float(speed_rpm)),
        "engine": hashlib.sha256(repr(spec).encode()).hexdigest(),
        "read_options": repr(sorted((read_options or {}).items())),
        "estimate_options": repr(estimate_options),
    }
    if conditions:
        out["conditions"] = repr(sorted((str(k), repr(v)) for k, v in conditions.items()))
    if labels:  # the rows' file column
        out["labels"] = repr(sorted(labels.items()))
    return out


def _header_text():
    out = io.StringIO()
    csv.writer(out, lineterminator="\n").writerow(BATCH_COLUMNS)
    return out.getvalue()


def _digest(data: bytes) -> str:
    return hashlib.blake2b(data, digest_size=16).hexdigest()


def _load_progress(out_path, progress_path, settings):
    """(settings record, entries in output order) of an existing run, every block checked
    against the output; a half-written tail is removed (through a temporary file).
    Raises ValueError when resuming is impossible."""
    lines = progress_path.read_text(encoding="utf-8").split("\n")
    records = []
    for k, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError as err:
            if k >= len(lines) - 2:  # a line cut by an interruption
                break
            raise ValueError(f"{progress_path}: line {k + 1} is not valid JSON; pass resume=False") from err
    if not records or records[0].get("kind") != "settings":
        raise ValueError(f"{progress_path}: no settings record; pass resume=False to start anew")
    head = records[0]
    if head.get("version") != _PROGRESS_VERSION:
        raise ValueError(f"{progress_path}: written by another version of enclosed-mass "
                         f"(progress-file version {head.get('version')!r}); pass resume=False")
    diff = [k for k in settings if head["settings"].get(k) != settings[k]]
    if diff:
        raise ValueError(
            f"{out_path} was written with other settings ({', '.join(diff)} differ); "
            "resume=True needs the same method, window, speed, engine and options -- pass "
            "resume=False to overwrite, or another out_path"
        )
    entries = [r for r in records[1:] if r.get("kind") == "file"]
    end = entries[-1]["end"] if entries else head["header_end"]
    size = out_path.stat().st_size
    if size < end:
        raise ValueError(
            f"{out_path} is shorter ({size} bytes) than its progress file records ({end}); "
            "it was edited or replaced: pass resume=False"
        )
    changed = f"{out_path} was changed after it was written (%s); pass resume=False to start anew"
    with open(out_path, "rb") as f:
        if f.read(head["header_end"]) != _header_text().encode("utf-8"):
            raise ValueError(changed % "header")
        pos = head["header_end"]
        for e in entries:
            if e["start"] != pos or _digest(f.read(e["end"] - e["start"])) != e["hash"]:
                raise ValueError(changed % f"rows of {e['file']}")
            pos = e["end"]
    if size > end:  # a block an interruption left half-written
        _rewrite_blocks(out_path, head, entries, entries, progress_path)
    return head, entries


def _write_progress(progress_path, head, entries):
    with atomic_writer(progress_path, "progress file", follow_links=False) as f:
        f.write("".join(json.dumps(r) + "\n" for r in [head, *entries]).encode("utf-8"))


def _rewrite_blocks(out_path, head, entries, keep, progress_path):
    """Rewrite the CSV with the blocks of ``keep`` (entries of ``entries``) in that order.

    Through a temporary file and ``os.replace``, then the progress file: a kill between
    the two leaves an output whose blocks the old progress file does not describe, which
    a resume reports (it never reuses such an output silently).
    """
    kept, pos = [], head["header_end"]
    with atomic_writer(out_path, "out_path") as dst:  # the source closed before the rename (Windows)
        with open(out_path, "rb") as src:
            dst.write(src.read(head["header_end"]))
            for e in keep:
                src.seek(e["start"])
                block = src.read(e["end"] - e["start"])
                dst.write(block)
                kept.append({**e, "start": pos, "end": pos + len(block)})
                pos += len(block)
    _write_progress(progress_path, head, kept)
    return kept


# ------------------------------------------------------------------------ executors
class _Serial:
    """In this process, one file at a time (run_batch calls the task directly)."""

    capacity = 1
    generation = 0
    task_threads = None  # numba threads: the caller's
    start_method = "serial"

    def close(self, cancel=False):
        pass

    def abort(self):
        pass


class _Pool:
    """A process pool whose workers are all started at once, forked when that is safe.

    Forked from this process (:func:`_start_method`), a worker starts in milliseconds
    with the modules and compiled code the parent has loaded; spawned, each imports
    them anew (seconds). The output's descriptors (``inherited_fds``) are closed in
    forked workers.
    """

    def __init__(self, workers, inherited_fds=(), start_method=None):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        threads = max(1, usable_cores() // workers)
        self.task_threads = None  # set once per worker, by _init_worker
        self.workers = workers
        self.inherited_fds = list(inherited_fds)

        def make():
            method = start_method or _start_method()
            if method == "fork":
                _preload_task_modules()
            if not hasattr(self, "start_method"):  # the first pool's (a replacement may spawn)
                self.start_method = method
            return ProcessPoolExecutor(
                max_workers=workers, mp_context=multiprocessing.get_context(method),
                initializer=_init_worker,
                initargs=(threads, os.getpid(), tuple(self.inherited_fds) if method == "fork"
                          else ()))

        self._make = make
        self.ex = self._make()
        self.generation = 0
        self.capacity = 2 * workers
        self._start_workers()

    def _start_workers(self):
        """Start every worker now (forked: all at the first submit; spawned: one per
        task waiting), so that they start while the parent prepares the run."""
        for _ in range(self.workers):
            self.submit(_noop, None, bare=True)

    def recover(self, exc, generation):
        """Replace a pool broken by a dead worker (once per pool); True if retrying helps."""
        from concurrent.futures.process import BrokenProcessPool

        if not isinstance(exc, BrokenProcessPool):
            return False
        if generation == self.generation:
            self.ex.shutdown(wait=False, cancel_futures=True)
            self.ex = self._make()
            self.generation += 1
            self._start_workers()
        return True

    def submit(self, fn, arg, bare=False):
        # workers start on submit: started with SIGINT ignored, a Ctrl-C in the terminal
        # reaches the parent only (it then kills them) instead of printing tracebacks
        # SIGINT is also blocked meanwhile, so that one arriving in this window stays pending
        # (Linux keeps a blocked signal even while ignored) and reaches the parent's handler
        # when it is restored, instead of being lost while the batch waits for ever
        main = threading.current_thread() is threading.main_thread()
        mask = main and hasattr(signal, "pthread_sigmask")
        if mask:
            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        old = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
        try:
            return self.ex.submit(fn) if bare else self.ex.submit(fn, arg)
        finally:
            if main:
                signal.signal(signal.SIGINT, old)
            if mask:
                signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})

    def wait(self, pending):
        from concurrent.futures import FIRST_COMPLETED, wait

        done, _ = wait(pending, return_when=FIRST_COMPLETED)
        return list(done)

    def result(self, fut):
        return fut.result()

    def close(self, cancel=False):
        self.ex.shutdown(wait=True, cancel_futures=cancel)

    def abort(self):
        """Kill the workers now (their running files are lost, nothing else)."""
        procs = list((getattr(self.ex, "_processes", None) or {}).values())
        for p in procs:
            try:
                p.kill()
            except Exception:  # noqa: BLE001 - already gone
                pass
        for p in procs:
            p.join(1.0)
        self.ex.shutdown(wait=False, cancel_futures=True)


class _Dask:
    def __init__(self, scheduler):
        try:
            from distributed import Client
        except ImportError:
            raise RuntimeError(
                f"scheduler={scheduler!r} needs the optional dependency dask[distributed] "
                "(pip install 'enclosed-mass[distributed]')"
            ) from None
        address = scheduler
        if scheduler.startswith("dask://"):
            address = "tcp://" + scheduler[len("dask://"):]
        try:
            self.client = Client(address, timeout="20s", set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise ConnectionError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
        threads = sum(self.client.nthreads().values()) or 1
        self.capacity = 2 * threads
        self.generation = 0
        self.start_method = "dask"
        try:
            hosts = {a: w.get("host") for a, w in self.client.scheduler_info()["workers"].items()}
            cores = self.client.run(usable_cores)
        except Exception:  # noqa: BLE001 - e.g. no worker yet: one thread each, no oversubscription
            hosts, cores = {}, {}
        self.task_threads = dask_thread_budget(hosts, cores)

    def recover(self, exc, generation):
        return True  # e.g. KilledWorker: the cluster replaces workers itself

    def submit(self, fn, arg):
        return self.client.submit(fn, arg, pure=False)

    def wait(self, pending):
        from distributed import wait

        with self.client.as_current():
            done, _ = wait(list(pending), return_when="FIRST_COMPLETED")
        return list(done)

    def result(self, fut):
        return fut.result()

    def close(self, cancel=False):
        self.client.close()

    def abort(self):
        self.client.close()


def _check_scheduler(scheduler):
    s = str(scheduler)
    if not (s.startswith("dask://") or s.startswith("tcp://")):
        raise ValueError(f"scheduler must be 'dask://HOST:PORT' (or tcp://HOST:PORT), got {s!r}")
    return s


def dask_thread_budget(hosts, cores) -> int:
    """Numba threads per task on a Dask cluster: the usable cores of a worker's machine
    shared among the worker processes on it, the smallest over the machines.

    Parameters
    ----------
    hosts : dict
        Worker address -> host name or address.
    cores : dict
        Worker address -> usable cores of its process (:func:`usable_cores`).

    Returns
    -------
    int
        >= 1; 1 when nothing is known. A worker runs one estimate at a time (numba's
        default threading layer is not thread-safe), so its threads are not divided further.
    """
    per_host = {}
    for h in hosts.values():
        per_host[h] = per_host.get(h, 0) + 1
    budgets = [max(1, int(cores[a]) // per_host[h]) for a, h in hosts.items() if a in cores]
    return min(budgets) if budgets else 1


def _executor(workers, scheduler, n_files, inherited_fds=(), start_method=None):
    """The executor of ``n_files`` files: Dask, a pool of at most ``n_files`` workers (started
    by ``start_method``, None: :func:`_start_method`), or this process."""
    if scheduler is not None:
        return _Dask(_check_scheduler(scheduler))
    workers = min(workers, n_files)
    if workers <= 1:
        return _Serial()
    return _Pool(workers, inherited_fds, start_method)


class _Signals:
    """SIGINT/SIGTERM -> :class:`BatchInterrupted`, deferred while a block is written.

    Installed only in the main thread, and for SIGTERM only over the default action.
    """

    def __init__(self, out_path):
        self.out_path = out_path
        self.critical = 0
        self.pending = None
        self.old = {}

    def __enter__(self):
        if threading.current_thread() is not threading.main_thread():
            return self
        for s in (signal.SIGINT, signal.SIGTERM):
            cur = signal.getsignal(s)
            if (s == signal.SIGINT and cur is signal.default_int_handler) or cur == signal.SIG_DFL:
                self.old[s] = cur
                signal.signal(s, self._handler)
        return self

    def __exit__(self, *exc):
        for s, h in self.old.items():
            signal.signal(s, h)
        return False

    def _handler(self, signum, frame):
        if self.critical:
            self.pending = signum
            return
        raise BatchInterrupted(signum, self.out_path)

    def enter(self):
        self.critical += 1

    def leave(self):
        self.critical -= 1
        if not self.critical and self.pending is not None:
            signum, self.pending = self.pending, None
            raise BatchInterrupted(signum, self.out_path)


# ------------------------------------------------------------------------ the batch
def run_batch(inputs, spec, speed_rpm, out_path, *, method="mle", window="compression",
              workers=1, scheduler=None, resume=True, progress=True, read_options=None,
              estimate_options=None, chunk_cycles=10000, reword=None, conditions=None,
              start_method=None, exclude=(), labels=None) -> BatchSummary:
    """Estimate every cycle of many files into one CSV, incrementally and resumably.

    Parameters
    ----------
    inputs : str, Path or sequence
        Files, folders and glob patterns (see :func:`expand_inputs`).
    spec : EngineSpec
        Engine description (frozen dataclass, sent to the workers).
    speed_rpm : float [rpm] or None
        Engine speed of every file (also passed to the reader, for MDF time masters); None when
        ``conditions`` state every file's.
    out_path : str or Path
        Results CSV (see the module docstring); its folder is created. Locked for the run.
    method : str
        Estimator, one of :data:`enclosed_mass.estimators.METHODS`.
    window : "compression", "closed" or (start, end) [rad]
    workers : int
        Processes, capped at :func:`usable_cores` and at the files to do; 1 runs in
        this process, serially.
    scheduler : str or None
        ``"dask://HOST:PORT"`` to run on a Dask cluster instead (``workers`` unused).
    resume : bool
        Skip files already complete in ``out_path`` (same settings, same content), run
        the rest; blocks end in input order.
    progress : bool
        Show a tqdm progress bar (files) on stderr.
    read_options : dict or None
        Keyword arguments of :func:`enclosed_mass.io.read_pressure` (format, convention,
        pressure_unit, channel, angle_offset_deg, ...).
    estimate_options : EstimateOptions, dict of option fields, or None
        Estimator options (e.g. ``lam`` [1/s] for ``"hgo"``), validated once: a bad
        option raises before any file is read.
    chunk_cycles : int [-]
        Cycles per estimator call (bounds the memory of huge files).
    reword : callable or None
        ``str -> str`` applied to the message of every ``file_error`` row (the command
        line passes one that names its flags instead of these keyword arguments).
    conditions : mapping or None
        {pressure file (resolved Path): :class:`~enclosed_mass.io.conditions.RunConditions`}, e.g.
        :func:`~enclosed_mass.io.conditions.read_conditions`: each file's speed, intake state,
        ignition, TDC offset, pegging, angle convention and pressure unit over the arguments.
        Every input must have its row (a file without one is an error, as is a row of no input).
    start_method : "fork", "spawn" or None
        How the pool's workers start; None: forked where that is safe, else spawned
        (:func:`_start_method`). The results are the same either way.
    exclude : sequence of str or Path
        Files never taken from folders or globs, as ``out_path`` and its progress file are not:
        the run's other files (the conditions table, a per-file summary).
    labels : mapping or None
        {input as given: its ``file`` column}, for inputs whose rows name them otherwise than
        by their path (e.g. as a conditions table writes them); default the input as given.

    Returns
    -------
    BatchSummary

    Raises
    ------
    ValueError
        Bad arguments (no input, empty folder/glob, unknown method, a bad option, workers < 1,
        chunk_cycles < 1), an output that is an input, ``resume=True`` on an output
        written with other settings or edited since;
        :class:`~enclosed_mass.output_files.OutputLockedError` (a ValueError) when
        another run holds the output. Problems of single files never raise: they are rows.
    BatchInterrupted
        SIGINT or SIGTERM; every finished result is in the output, a re-run resumes.
    RuntimeError
        ``scheduler`` given but dask.distributed is not installed.
    ConnectionError
        The Dask scheduler cannot be reached.
    """
    from .estimators import METHODS

    t_start = time.perf_counter()
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; accepted {sorted(METHODS)}")
    if start_method is not None and start_method not in START_METHODS:
        raise ValueError(f"start_method = {start_method!r}; accepted {START_METHODS} or None")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    workers = min(workers, usable_cores())
    if isinstance(chunk_cycles, bool) or not isinstance(chunk_cycles, int) or chunk_cycles < 1:
        raise ValueError(f"chunk_cycles must be an integer >= 1, got {chunk_cycles!r}")
    from .estimators.options import check_speed

    speed = None
    if speed_rpm is not None or not conditions:
        speed = float(speed_rpm) if speed_rpm is not None else math.nan
        if not (math.isfinite(speed) and speed > 0):
            raise ValueError(f"speed_rpm must be a positive number [rpm], got {speed_rpm!r}")
        check_speed(speed)
    estimate_options = _batch_options(method, window, estimate_options)
    _check_read_options(read_options)
    out_path = Path(out_path)
    progress_path = progress_path_of(out_path)
    lock_path = lock_path_of(out_path)
    check_output_target(out_path, "out_path")
    check_output_target(progress_path, "out_path's progress file")
    # a folder holding the output lists it: skip it there when it is a batch output of
    # ours (it has its progress file), otherwise it is an input and refused below
    ours = [out_path] if progress_path.exists() else []
    files = expand_inputs(inputs, exclude=[*ours, progress_path, lock_path, *exclude])
    refuse_inputs_as_output([out_path, progress_path, lock_path], files, flag="out_path")
    if scheduler is not None:
        _check_scheduler(scheduler)
    if conditions is not None:
        conditions = _conditions_of(files, conditions, speed)
    if labels is not None:
        labels = {f: str(labels[f]) for f in files if f in labels}
    settings = _settings(spec, speed, method, window, read_options, estimate_options, conditions, labels)
    with OutputLock(out_path) as lock, _Signals(out_path) as sig:
        return _run_locked(files, spec, speed, out_path, progress_path, settings, sig, lock,
                           method=method, window=window, workers=workers, scheduler=scheduler,
                           resume=resume, progress=progress, read_options=read_options,
                           estimate_options=estimate_options, chunk_cycles=chunk_cycles,
                           t_start=t_start, reword=reword, conditions=conditions, start_method=start_method,
                           labels=labels)


def _conditions_of(files, conditions, speed):
    """{input as given: its RunConditions}; every input has a row, every row an input, and a
    speed (its own or ``speed``)."""
    by_path = {Path(k).resolve(): v for k, v in conditions.items()}
    out, missing = {}, []
    for f in files:
        c = by_path.pop(Path(f).resolve(), None)
        if c is None:
            missing.append(f)
        else:
            out[f] = c
    if missing:
        raise ValueError(f"conditions: no row for the input(s) {missing[:5]}{' ...' if len(missing) > 5 else ''}")
    if by_path:
        extra = [str(p) for p in by_path]
        raise ValueError(f"conditions: row(s) for file(s) that are not among the inputs: {extra[:5]}")
    if speed is None:
        slow = [f for f, c in out.items() if not math.isfinite(c.speed_rpm)]
        if slow:
            raise ValueError(f"speed_rpm: not given and not in the conditions of {slow[:5]}")
    return out


def _check_read_options(read_options):
    """The reader options every file shares, checked before any file is read (an error
    here is the caller's, not a file's: it must not become one file_error row per file)."""
    from .io import FORMATS
    from .io._common import canonical_unit, check_convention_arg

    ropts = read_options or {}
    fmt = ropts.get("format")
    if fmt is not None and fmt not in FORMATS:
        raise ValueError(f"format={fmt!r} is unknown: accepted {', '.join(FORMATS)} (or omit it to detect)")
    if ropts.get("convention") is not None:
        check_convention_arg("read_options", ropts["convention"])
    if ropts.get("pressure_unit") is not None:
        canonical_unit(ropts["pressure_unit"], "read_options")


@dataclass(frozen=True)
class _Job:
    """The files to do and what every one of them is estimated with."""

    todo: list
    spec: object
    speed: float | None  # [rpm]
    method: str
    window: object
    read_options: dict | None
    estimate_options: object
    chunk_cycles: int
    conditions: dict | None
    reword: object
    labels: dict | None = None

    def speed_of(self, idx) -> float:
        """The speed [rpm] file ``idx`` of ``todo`` is estimated at (its conditions', else the run's)."""
        c = None if self.conditions is None else self.conditions[self.todo[idx]]
        speed = self.speed if c is None else c.speed_or(self.speed)
        return math.nan if speed is None else float(speed)

    def label(self, idx) -> str:
        """The ``file`` column of file ``idx`` of ``todo``."""
        f = self.todo[idx]
        return f if self.labels is None else self.labels.get(f, f)

    def args(self, idx, threads):
        """The arguments of :func:`_task` for file ``idx`` of ``todo``."""
        f = self.todo[idx]
        return (idx, f, self.spec, self.speed, self.method, self.window, self.read_options, self.estimate_options,
                self.chunk_cycles, threads, None if self.conditions is None else self.conditions[f], self.label(idx))


@dataclass
class _Tally:
    """What this call wrote: progress records, rows per status, file errors, cycle rows."""

    entries: list
    counts: dict = field(default_factory=dict)
    errors: list = field(default_factory=list)
    rows: int = 0

    def add(self, entry, file, err):
        self.entries.append(entry)
        for k, v in entry["counts"].items():
            self.counts[k] = self.counts.get(k, 0) + v
        if err:
            self.errors.append((file, err))
        else:
            self.rows += sum(entry["counts"].values())


class _BlockWriter:
    """Appends a file's block to the output and its record to the progress file, both on disk
    before a signal is handled."""

    def __init__(self, job, out, prog, sig, tally, bar):
        self.job, self.out, self.prog, self.sig, self.tally, self.bar = job, out, prog, sig, tally, bar
        self.pos = out.tell()

    def write(self, result):
        idx, key, text, c, err, sources, summary = result
        file = self.job.label(idx)
        if err and self.job.reword is not None:
            text, c, err, sources, summary = _error_block(file, self.job.method, self.job.reword(err))
        data = text.encode("utf-8")
        entry = {"kind": "file", "file": file, "key": key, "start": self.pos, "end": self.pos + len(data),
                 "hash": _digest(data), "counts": c, "status": FILE_ERROR if err else "ok"}
        if sources:
            entry["sources"] = sources
        # what the record's file, counts and sources do not give (:func:`_summary_of`)
        entry["summary"] = {k: v for k, v in asdict(replace(summary, speed_rpm=self.job.speed_of(idx))).items()
                            if k not in _SUMMARY_DERIVED}
        self.sig.enter()  # a signal now waits until the block and its record are on disk
        try:
            for fh, payload in ((self.out, data), (self.prog, json.dumps(entry) + "\n")):
                fh.write(payload)
                fh.flush()
                os.fsync(fh.fileno())
            self.pos += len(data)
            self.tally.add(entry, file, err)
            if self.bar is not None:
                self.bar.update(1)
        finally:
            self.sig.leave()


def _open_output(files, abs_files, out_path, progress_path, settings, resume):
    """(progress head, its file records, absolute inputs already done): the output resumed
    (the blocks of changed inputs removed) or started afresh."""
    if not (resume and out_path.exists()):
        header = _header_text()
        head = {"kind": "settings", "version": _PROGRESS_VERSION, "settings": settings,
                "header_end": len(header.encode("utf-8"))}
        _write_progress(progress_path, head, [])  # first: an output always has its log
        from .output_files import atomic_write_bytes

        atomic_write_bytes(out_path, header.encode("utf-8"))
        return head, [], set()
    if not progress_path.exists():
        raise ValueError(
            f"{out_path} exists but has no progress file {progress_path.name}; it was not "
            "written by run_batch or the progress file was removed: pass resume=False "
            "to overwrite, or another out_path"
        )
    head, entries = _load_progress(out_path, progress_path, settings)
    recorded = {e["key"][0]: e for e in entries}
    # hash only what a block exists for
    done = {a for f, a in zip(files, abs_files) if a in recorded and recorded[a]["key"] == _content_key(f)}
    current = set(abs_files)
    stale = [e for e in entries if e["key"][0] in current and e["key"][0] not in done]
    if stale:
        entries = _rewrite_blocks(out_path, head, entries, [e for e in entries if e not in stale], progress_path)
    return head, entries, done


def _submit(ex, job, idx, ready, in_flight):
    """Run file ``idx`` here (serial: into ``ready``) or submit it (into ``in_flight``)."""
    if isinstance(ex, _Serial):
        ready[idx] = _task(job.args(idx, ex.task_threads))
    else:
        in_flight[ex.submit(_task, job.args(idx, ex.task_threads))] = (idx, ex.generation)


def _collect(ex, job, ready, in_flight, tries):
    """Move the finished futures into ``ready``; a failed one is retried once on a recovered
    executor, then becomes its file's error block."""
    for fut in ex.wait(list(in_flight)):
        idx, gen = in_flight.pop(fut)
        try:
            ready[idx] = ex.result(fut)
        except Exception as exc:  # a worker died or the task failed there
            tries[idx] = tries.get(idx, 0) + 1
            if tries[idx] < 2 and ex.recover(exc, gen):
                in_flight[ex.submit(_task, job.args(idx, ex.task_threads))] = (idx, ex.generation)
            else:
                ready[idx] = (idx, _content_key(job.todo[idx]), *_error_block(
                    job.label(idx), job.method,
                    f"worker failed ({type(exc).__name__}: {exc}); out of memory or a crash?"))


def _drive(ex, job, write, sig):
    """Keep the executor full and write the blocks in input order; on an exception or a
    signal stop it and write what finished."""
    n = len(job.todo)
    ready = {}  # index -> (index, key, text, counts, error, sources, summary), waiting for their turn
    in_flight = {}  # future -> (index, executor generation)
    tries = {}
    nxt_submit = nxt_write = 0
    try:
        while nxt_write < n:
            while nxt_submit < n and len(in_flight) + len(ready) < ex.capacity:
                _submit(ex, job, nxt_submit, ready, in_flight)
                nxt_submit += 1
            if nxt_write not in ready:
                _collect(ex, job, ready, in_flight, tries)
            while nxt_write in ready:
                write(ready.pop(nxt_write))
                nxt_write += 1
    except BaseException:
        ex.abort()  # stop within a second: running files are lost, finished ones kept
        sig.enter()
        try:
            for idx in sorted(ready):  # out of input order; a resume reorders
                write(ready.pop(idx))
        finally:
            sig.critical = 0
            sig.pending = None
        raise


def _run_todo(job, tally, paths, sig, lock, *, workers, scheduler, progress, n_files, start_method=None):
    """Estimate ``job.todo`` into the output (``paths``: output, progress file); the
    executor's start method."""
    out_path, progress_path = paths
    bar = ex = None
    ok = False
    try:
        # the workers first: forked before this process opens the output or starts a thread
        ex = _executor(workers, scheduler, len(job.todo), [fd for fd in (lock.fileno(),) if fd is not None],
                       start_method)
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=n_files, initial=n_files - len(job.todo), unit="file", desc="enclosed-mass")
        with open(out_path, "ab") as out, open(progress_path, "a", encoding="utf-8", newline="\n",
                                                opener=nofollow_opener) as prog:
            if isinstance(ex, _Pool):  # a replacement pool (a worker died) may fork now
                ex.inherited_fds += [out.fileno(), prog.fileno()]
            _drive(ex, job, _BlockWriter(job, out, prog, sig, tally, bar).write, sig)
        ok = True
    finally:
        if ex is not None:
            ex.close(cancel=not ok)
        if bar is not None:
            bar.close()
    return ex.start_method


def _in_input_order(entries, abs_files, out_path, head, progress_path, sig):
    """(rows per status of the inputs, their ok rows per source, dropped files, their
    :class:`FileSummary` s): the blocks put in input order (a resume
    after a change appended at the end), and only of the inputs named now (a removed or
    renamed file's rows would stay, or come twice)."""
    rank = {a: k for k, a in enumerate(abs_files)}
    dropped = tuple(e["file"] for e in entries if e["key"][0] not in rank)
    mine = sorted((e for e in entries if e["key"][0] in rank), key=lambda e: rank[e["key"][0]])
    if mine != entries:
        sig.enter()
        try:
            _rewrite_blocks(out_path, head, entries, mine, progress_path)
        finally:
            sig.leave()
    output_counts, output_sources = {}, {}
    for e in mine:
        for total, part in ((output_counts, e["counts"]), (output_sources, e.get("sources", {}))):
            for k, v in part.items():
                total[k] = total.get(k, 0) + v
    return output_counts, output_sources, dropped, tuple(_summary_of(e) for e in mine)


_SUMMARY_DERIVED = ("file", "cycles", "ok", "prior_only")  # FileSummary fields a record gives otherwise


def _summary_of(entry) -> FileSummary:
    """The :class:`FileSummary` of a file's progress record."""
    c = entry["counts"]
    return FileSummary(entry["file"], sum(c.values()) - c.get(FILE_ERROR, 0), c.get("ok", 0),
                       prior_only=entry.get("sources", {}).get("prior-only", 0), **entry["summary"])


def _run_locked(files, spec, speed, out_path, progress_path, settings, sig, lock, *, method, window,
                workers, scheduler, resume, progress, read_options, estimate_options,
                chunk_cycles, t_start, reword, conditions=None, start_method=None, labels=None):
    """:func:`run_batch` with its arguments checked and the output locked: open or resume the
    output, estimate the files to do, put the blocks in input order."""
    out_path.parent.mkdir(parents=True, exist_ok=True)
    abs_files = [os.path.abspath(f) for f in files]
    head, entries, done = _open_output(files, abs_files, out_path, progress_path, settings, resume)
    todo = [f for f, a in zip(files, abs_files) if a not in done]
    job = _Job(todo, spec, speed, method, window, read_options, estimate_options, chunk_cycles, conditions, reword,
               labels)
    tally = _Tally(entries)
    start_method = _run_todo(job, tally, (out_path, progress_path), sig, lock, workers=workers,
                             scheduler=scheduler, progress=progress, n_files=len(files),
                             start_method=start_method)
    output_counts, output_sources, dropped, summaries = _in_input_order(tally.entries, abs_files, out_path, head, progress_path, sig)
    tally.counts.pop(FILE_ERROR, None)
    return BatchSummary(out_path, progress_path, len(files), len(todo), len(files) - len(todo), tuple(tally.errors),
                        tally.rows, tally.counts, time.perf_counter() - t_start, output_counts, workers,
                        start_method, dropped, output_sources, summaries)
