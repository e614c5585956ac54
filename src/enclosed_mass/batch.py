"""Batch estimation over many pressure files that loses nothing.

:func:`run_batch` reads every input file (:func:`enclosed_mass.io.read_pressure`),
estimates the enclosed mass of each cycle (:func:`enclosed_mass.estimators.estimate`) and
appends one CSV row per cycle to ``out_path``:

``file, cycle, mass_mg, standard_error_mg, temperature_ivc_K, settled_deg, status, method, message``

(edge units as :func:`enclosed_mass.results.estimate_rows`; angles firing TDC at 0). A
file that cannot be read or that the estimator rejects as a whole gives one row with
status ``"file_error"``, an empty cycle and the reason in ``message``; a bad cycle has
its estimator status (``"bad_input"``, ``"not_settled"``, ...). Nothing stops the batch.

Incremental output and resume
    The rows of a file are written as one block, in cycle order, and flushed as soon as
    that file and all files before it are done; files are written in input order
    (out-of-order completions are buffered), so the output is the same byte for byte
    whatever ``workers`` or ``scheduler``. A progress file ``<out_path>.progress``
    (JSON lines) records the run settings and, after each block, the file's key --
    absolute path, size [bytes] and modification time [ns] -- and the block's byte range.
    With ``resume=True`` a re-run skips files whose key is unchanged, truncates a block
    an interruption left half-written, drops (and re-runs) the blocks of files that
    changed since, and appends; an interrupted run resumed this way ends with the same
    bytes as an uninterrupted one. Different settings (method, window, speed, engine,
    options) are an error. ``resume=False`` starts a new file. Data are flushed, not
    fsync'ed: a killed process loses nothing, a power cut may lose the last blocks.

Parallel and distributed
    ``workers > 1`` runs files in a ``ProcessPoolExecutor`` ("spawn" start method; numba
    threads per worker = cores // workers); ``scheduler="dask://HOST:PORT"`` sends the
    same per-file tasks to a Dask cluster (optional dependency ``dask[distributed]``;
    the workers need ``enclosed_mass`` importable and the files readable at the same
    paths). At most ``2 * workers`` files (or twice the cluster's threads) are in flight.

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
import json
import math
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["BATCH_COLUMNS", "BatchSummary", "expand_inputs", "run_batch", "estimate_file_rows",
           "estimate_chunks"]

BATCH_COLUMNS = ("file", "cycle", "mass_mg", "standard_error_mg", "temperature_ivc_K",
                 "settled_deg", "status", "method", "message")
"""Columns of the batch CSV."""

FILE_ERROR = "file_error"
_PROGRESS_SUFFIX = ".progress"
_PROGRESS_VERSION = 1
_GLOB_CHARS = "*?["
_ESTIMATE_LOCK = threading.Lock()  # numba's workqueue layer is not thread-safe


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


# ------------------------------------------------------------------------ inputs
def _is_candidate(path: Path) -> bool:
    from .io import detect_format
    from .io.pressure_data import PressureFileError

    if path.name.startswith(".") or not path.is_file():
        return False
    try:
        detect_format(path)
    except PressureFileError:
        return False
    return True


def expand_inputs(inputs, exclude=()) -> list[str]:
    """Files named by ``inputs``, in order, without duplicates.

    Parameters
    ----------
    inputs : str, Path or sequence of them
        Files (taken as given, even if unreadable: they then give a ``"file_error"``
        row), folders (their non-hidden files whose format
        :func:`~enclosed_mass.io.detect_format` recognises, sorted by name, not
        recursive) and glob patterns (``*``, ``?``, ``[``; ``**`` recursive; matches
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
        found = [str(Path(d) / f.name) for f in sorted(Path(d).iterdir(), key=lambda f: f.name)
                 if _is_candidate(f)]
        return [f for f in found if os.path.realpath(f) not in skip]

    for item in inputs:
        s = os.fspath(item)
        if os.path.isdir(s):
            files = folder(s)
            if not files:
                raise ValueError(f"folder {s} holds no pressure file of a recognised format")
            for f in files:
                add(f, False)
        elif any(ch in s for ch in _GLOB_CHARS) and not os.path.exists(s):
            matches = sorted(glob.glob(s, recursive=True))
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


def _file_key(path) -> list:
    """[absolute path, size [bytes], mtime [ns]] or [absolute path, None, None] if missing."""
    a = os.path.abspath(path)
    try:
        st = os.stat(a)
    except OSError:
        return [a, None, None]
    return [a, int(st.st_size), int(st.st_mtime_ns)]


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
    w.writerow([file, row["cycle"], row["mass_mg"], row["standard_error_mg"],
                row["temperature_ivc_K"], row["settled_deg"], row["status"], row["method"], row["message"]])


def estimate_file_rows(path, spec, speed_rpm, *, method="mle", window="compression",
                       read_options=None, estimate_options=None, chunk_cycles=10000,
                       file_label=None):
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

    Returns
    -------
    text : str
        CSV rows (no header), ``\\n`` line ends.
    counts : dict
        Rows per status.
    error : str or None
        Message of a ``"file_error"``.
    """
    from .io import read_pressure

    label = str(path) if file_label is None else file_label
    buf = io.StringIO()
    ropts = {"speed_rpm": speed_rpm, **(read_options or {})}
    eopts = _batch_options(method, window, estimate_options)

    def fail(msg):
        return _error_block(label, method, msg)

    try:
        data = read_pressure(path, **ropts)
    except ValueError as exc:  # PressureFileError and argument errors
        return fail(f"read: {exc}")
    except Exception as exc:  # a reader bug must not stop the batch either
        return fail(f"read: internal error {type(exc).__name__}: {exc}")
    try:
        n, step = data.n_cycles, max(1, int(chunk_cycles))
        chunks = ((data.cycle_ids[a : a + step], data.pressure[a : a + step])
                  for a in range(0, n, step))
        counts = estimate_chunks(data.theta, chunks, spec, speed_rpm, buf, method=method,
                                 window=window, estimate_options=eopts, file_label=label)
    except (ValueError, TypeError) as exc:  # the estimator rejects the whole input
        return fail(f"estimate: {exc}")
    except Exception as exc:
        return fail(f"estimate: internal error {type(exc).__name__}: {exc}")
    return buf.getvalue(), counts, None


def estimate_chunks(theta, chunks, spec, speed_rpm, out, *, method="mle", window="compression",
                    estimate_options=None, file_label=""):
    """Estimate cycles chunk by chunk and write their CSV rows to ``out``.

    Memory is bounded by one chunk (its pressure and the estimator's work arrays): the
    chunks may come from a generator, e.g. a reader of a huge record.

    Parameters
    ----------
    theta : array (n,) [rad]
        Uniform crank-angle grid of every chunk, firing TDC at 0.
    chunks : iterable of (cycle_ids, pressure)
        ``cycle_ids`` (k,) int and ``pressure`` (k, n) [Pa] per chunk, in order.
    spec : EngineSpec
    speed_rpm : float [rpm]
    out : text stream
        Receives the rows (columns :data:`BATCH_COLUMNS`, no header, ``\\n`` line ends).
    method, window, estimate_options : see :func:`enclosed_mass.estimators.estimate`
    file_label : str
        Value of the ``file`` column.

    Returns
    -------
    dict
        Rows per status.

    Raises
    ------
    ValueError
        The estimator rejects a chunk as a whole (grid, window).
    """
    from .estimators import estimate
    from .results import estimate_rows

    w = csv.writer(out, lineterminator="\n")
    opts = _batch_options(method, window, estimate_options)
    counts = {}
    for ids, pressure in chunks:
        if threading.current_thread() is threading.main_thread():
            res = estimate((theta, pressure), spec, speed_rpm, method=method, options=opts)
        else:  # e.g. a Dask worker thread
            with _ESTIMATE_LOCK:
                res = estimate((theta, pressure), spec, speed_rpm, method=method, options=opts)
        for row in estimate_rows(res, ids):
            _fmt_row(w, file_label, row)
            counts[row["status"]] = counts.get(row["status"], 0) + 1
        del res
    return counts


def _error_block(label, method, msg):
    """(text, counts, message) of the one ``file_error`` row of a file."""
    out = io.StringIO()
    csv.writer(out, lineterminator="\n").writerow(
        [label, "", "nan", "nan", "nan", "nan", FILE_ERROR, method, msg])
    return out.getvalue(), {FILE_ERROR: 1}, msg


def _task(args):
    """Picklable per-file task: (index, text, counts, error)."""
    index, path, spec, speed_rpm, method, window, ropts, eopts, chunk = args
    text, counts, err = estimate_file_rows(path, spec, speed_rpm, method=method, window=window,
                                           read_options=ropts, estimate_options=eopts,
                                           chunk_cycles=chunk)
    return index, text, counts, err


def _init_worker(threads):
    try:
        import numba

        numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))
    except Exception:  # noqa: BLE001 - best effort only
        pass


# ------------------------------------------------------------------------ progress file
def _settings(spec, speed_rpm, method, window, read_options, estimate_options):
    return {
        "method": method,
        "window": repr(window),
        "speed_rpm": repr(float(speed_rpm)),
        "engine": hashlib.sha256(repr(spec).encode()).hexdigest(),
        "read_options": repr(sorted((read_options or {}).items())),
        "estimate_options": repr(estimate_options),
    }


def _header_text():
    out = io.StringIO()
    csv.writer(out, lineterminator="\n").writerow(BATCH_COLUMNS)
    return out.getvalue()


def _load_progress(out_path, progress_path, settings):
    """(entries in file order, header end offset) of an existing run; truncates the CSV
    to the last complete block. Raises ValueError when resuming is impossible."""
    lines = progress_path.read_text(encoding="utf-8").split("\n")
    records = []
    for k, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            if k >= len(lines) - 2:  # a line cut by an interruption
                break
            raise ValueError(f"{progress_path}: line {k + 1} is not valid JSON; pass resume=False")
    if not records or records[0].get("kind") != "settings":
        raise ValueError(f"{progress_path}: no settings record; pass resume=False to start anew")
    head = records[0]
    if head.get("version") != _PROGRESS_VERSION:
        raise ValueError(f"{progress_path}: unknown progress-file version; pass resume=False")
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
    if size > end:  # an interrupted block
        with open(out_path, "r+b") as f:
            f.truncate(end)
    return head, entries


def _write_progress(progress_path, head, entries):
    tmp = progress_path.with_name(progress_path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        for r in [head, *entries]:
            f.write(json.dumps(r) + "\n")
    os.replace(tmp, progress_path)


def _drop_blocks(out_path, head, entries, drop):
    """Rewrite the CSV without the blocks of entries whose index is in ``drop``."""
    data = out_path.read_bytes()
    parts = [data[: head["header_end"]]]
    kept = []
    pos = head["header_end"]
    for k, e in enumerate(entries):
        if k in drop:
            continue
        block = data[e["start"] : e["end"]]
        parts.append(block)
        kept.append({**e, "start": pos, "end": pos + len(block)})
        pos += len(block)
    tmp = out_path.with_name(out_path.name + ".tmp")
    tmp.write_bytes(b"".join(parts))
    os.replace(tmp, out_path)
    return kept


# ------------------------------------------------------------------------ executors
class _Serial:
    """In this process, one file at a time (run_batch calls the task directly)."""

    capacity = 1
    generation = 0

    def close(self, cancel=False):
        pass


class _Pool:
    def __init__(self, workers):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        threads = max(1, (os.cpu_count() or 1) // workers)
        self._make = lambda: ProcessPoolExecutor(
            max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
            initializer=_init_worker, initargs=(threads,))
        self.ex = self._make()
        self.generation = 0
        self.capacity = 2 * workers

    def recover(self, exc, generation):
        """Replace a pool broken by a dead worker (once per pool); True if retrying helps."""
        from concurrent.futures.process import BrokenProcessPool

        if not isinstance(exc, BrokenProcessPool):
            return False
        if generation == self.generation:
            self.ex.shutdown(wait=False, cancel_futures=True)
            self.ex = self._make()
            self.generation += 1
        return True

    def submit(self, fn, arg):
        return self.ex.submit(fn, arg)

    def wait(self, pending):
        from concurrent.futures import FIRST_COMPLETED, wait

        done, _ = wait(pending, return_when=FIRST_COMPLETED)
        return list(done)

    def result(self, fut):
        return fut.result()

    def close(self, cancel=False):
        self.ex.shutdown(wait=True, cancel_futures=cancel)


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


def _executor(workers, scheduler):
    if scheduler is not None:
        s = str(scheduler)
        if not (s.startswith("dask://") or s.startswith("tcp://")):
            raise ValueError(
                f"scheduler must be 'dask://HOST:PORT' (or tcp://HOST:PORT), got {s!r}"
            )
        return _Dask(s)
    if workers == 1:
        return _Serial()
    return _Pool(workers)


# ------------------------------------------------------------------------ the batch
def run_batch(inputs, spec, speed_rpm, out_path, *, method="mle", window="compression",
              workers=1, scheduler=None, resume=True, progress=True, read_options=None,
              estimate_options=None, chunk_cycles=10000) -> BatchSummary:
    """Estimate every cycle of many files into one CSV, incrementally and resumably.

    Parameters
    ----------
    inputs : str, Path or sequence
        Files, folders and glob patterns (see :func:`expand_inputs`).
    spec : EngineSpec
        Engine description (frozen dataclass, sent to the workers).
    speed_rpm : float [rpm]
        Engine speed of every file (also passed to the reader, for MDF time masters).
    out_path : str or Path
        Results CSV (see the module docstring); its folder is created.
    method : str
        Estimator, one of :data:`enclosed_mass.estimators.METHODS`.
    window : "compression", "closed" or (start, end) [rad]
    workers : int
        Processes; 1 runs in this process, serially.
    scheduler : str or None
        ``"dask://HOST:PORT"`` to run on a Dask cluster instead (``workers`` unused).
    resume : bool
        Skip files already complete in ``out_path`` (same settings), append the rest.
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

    Returns
    -------
    BatchSummary

    Raises
    ------
    ValueError
        Bad arguments (no input, empty folder/glob, unknown method, a bad option, workers < 1,
        chunk_cycles < 1), or ``resume=True`` on an output written with other settings
        or edited since. Problems of single files never raise: they are rows.
    RuntimeError
        ``scheduler`` given but dask.distributed is not installed.
    ConnectionError
        The Dask scheduler cannot be reached.
    """
    from .estimators import METHODS

    t_start = time.perf_counter()
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; accepted {sorted(METHODS)}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if isinstance(chunk_cycles, bool) or not isinstance(chunk_cycles, int) or chunk_cycles < 1:
        raise ValueError(f"chunk_cycles must be an integer >= 1, got {chunk_cycles!r}")
    speed = float(speed_rpm)
    if not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"speed_rpm must be a positive number [rpm], got {speed_rpm!r}")
    from .estimators.options import check_speed

    check_speed(speed)
    estimate_options = _batch_options(method, window, estimate_options)
    out_path = Path(out_path)
    progress_path = out_path.with_name(out_path.name + _PROGRESS_SUFFIX)
    files = expand_inputs(inputs, exclude=[out_path, progress_path])
    settings = _settings(spec, speed, method, window, read_options, estimate_options)

    # ---- open or resume the output
    out_path.parent.mkdir(parents=True, exist_ok=True)
    entries = []
    if resume and out_path.exists():
        if not progress_path.exists():
            raise ValueError(
                f"{out_path} exists but has no progress file {progress_path.name}; it was not "
                "written by run_batch or the progress file was removed: pass resume=False "
                "to overwrite, or another out_path"
            )
        head, entries = _load_progress(out_path, progress_path, settings)
        keys = {tuple(_file_key(f)) for f in files}
        by_path = {os.path.abspath(f): tuple(_file_key(f)) for f in files}
        stale = {k for k, e in enumerate(entries)
                 if e["key"][0] in by_path and tuple(e["key"]) not in keys}
        if stale:
            entries = _drop_blocks(out_path, head, entries, stale)
        _write_progress(progress_path, head, entries)
    else:
        header = _header_text()
        out_path.write_text(header, encoding="utf-8", newline="")
        head = {"kind": "settings", "version": _PROGRESS_VERSION, "settings": settings,
                "header_end": len(header.encode("utf-8"))}
        _write_progress(progress_path, head, [])
    done_keys = {tuple(e["key"]) for e in entries}
    todo = [f for f in files if tuple(_file_key(f)) not in done_keys]
    skipped = len(files) - len(todo)

    # ---- run, writing blocks in input order
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(files), initial=skipped, unit="file", desc="enclosed-mass",
                   disable=not progress)
    counts, errors, n_rows = {}, [], 0
    ex = _executor(workers, scheduler)

    def args_of(idx):
        return (idx, todo[idx], spec, speed, method, window, read_options, estimate_options,
                chunk_cycles)

    ok = False
    try:
        with open(out_path, "ab") as out, open(progress_path, "a", encoding="utf-8") as prog:
            pos = out.tell()
            ready = {}  # index -> (index, text, counts, error), waiting for their turn
            in_flight = {}  # future -> (index, executor generation)
            tries = {}
            nxt_submit = nxt_write = 0
            while nxt_write < len(todo):
                while nxt_submit < len(todo) and len(in_flight) + len(ready) < ex.capacity:
                    if isinstance(ex, _Serial):
                        ready[nxt_submit] = _task(args_of(nxt_submit))
                    else:
                        in_flight[ex.submit(_task, args_of(nxt_submit))] = (nxt_submit,
                                                                           ex.generation)
                    nxt_submit += 1
                if nxt_write not in ready:
                    for fut in ex.wait(list(in_flight)):
                        idx, gen = in_flight.pop(fut)
                        try:
                            ready[idx] = ex.result(fut)
                        except Exception as exc:  # a worker died or the task failed there
                            tries[idx] = tries.get(idx, 0) + 1
                            if tries[idx] < 2 and ex.recover(exc, gen):
                                in_flight[ex.submit(_task, args_of(idx))] = (idx, ex.generation)
                            else:
                                ready[idx] = (idx, *_error_block(
                                    todo[idx], method,
                                    f"worker failed ({type(exc).__name__}: {exc}); "
                                    "out of memory or a crash?"))
                while nxt_write in ready:
                    idx, text, c, err = ready.pop(nxt_write)
                    f = todo[idx]
                    data = text.encode("utf-8")
                    out.write(data)
                    out.flush()
                    entry = {"kind": "file", "file": f, "key": _file_key(f), "start": pos,
                             "end": pos + len(data), "status": FILE_ERROR if err else "ok"}
                    pos += len(data)
                    prog.write(json.dumps(entry) + "\n")
                    prog.flush()
                    for k, v in c.items():
                        counts[k] = counts.get(k, 0) + v
                    if err:
                        errors.append((f, err))
                    else:
                        n_rows += sum(c.values())
                    if bar is not None:
                        bar.update(1)
                    nxt_write += 1
        ok = True
    finally:
        ex.close(cancel=not ok)
        if bar is not None:
            bar.close()
    counts.pop(FILE_ERROR, None)
    return BatchSummary(out_path, progress_path, len(files), len(todo), skipped, tuple(errors),
                        n_rows, counts, time.perf_counter() - t_start)
