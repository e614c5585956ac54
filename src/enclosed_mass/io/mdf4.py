"""Format ``"mdf4"``: ASAM MDF files (``.mf4``, ``.mdf``; MDF 4.x, also 3.x) through ``asammdf``.

``asammdf`` is an optional dependency (``pip install 'enclosed-mass[mdf]'``); it is imported
only when such a file is read.

Channel
    ``channel`` is an exact channel name (case-insensitive if the exact spelling is
    absent) or a wildcard pattern (``*``, ``?``, ``[...]``, case-insensitive, e.g.
    ``"*Cyl1*Press*"``) that must match exactly one channel. Without ``channel`` the only
    non-master channel of the file is used, else the only one matching
    :data:`PRESSURE_PATTERNS`. A name stored in several channel groups needs ``group``
    (0-based data-group index). The channel's unit (``bar``, ``kPa``, ``Pa``, ``MPa``)
    states the pressure unit; an empty unit means ``pressure_unit`` (default bar).

Master channel of the pressure channel's group
    *Angle master* (MDF4 sync type ANGLE; unit ``deg`` or ``rad``, empty means deg):
    the angle in the file's ``convention``, plus ``angle_offset_deg`` if given (a TDC
    correction, default 0). The record is split into 720 deg cycles as in ``csv-long``
    (angles restarting each cycle or counting on, see
    :func:`enclosed_mass.preprocessing.split_cycles`); a truncated cycle is padded
    with NaN and flagged in ``cycle_problems``. With ``resolution_deg`` each cycle is resampled (linearly) to that uniform
    step on whole multiples of it (e.g. -359.5, -358.5, ... for 1 deg over a record from
    -359.5 deg), otherwise the recorded angles are kept.

    *Time master* (sync type TIME, or any MDF 3 master; unit ``s``, ``ms``, ``us`` or
    ``ns``, empty means s): the crank angle is
    ``angle = angle_offset_deg + 6 * speed_rpm * t`` [deg] with ``t`` the master time
    [s], i.e. the engine runs at the constant ``speed_rpm`` and ``angle_offset_deg`` is
    the crank angle (in the file's ``convention``) at ``t = 0 s`` -- **not** at the
    first sample when the record starts later. Both are required: nothing is guessed.
    The record is cut into the 720 deg cycles of that convention (tdc0: -360..360 deg,
    paper: 0..720 deg, each cycle half-open so consecutive cycles share no sample);
    incomplete cycles at the start and end of the record are dropped and named in
    ``PressureData.notes`` (their angle ranges). Each complete
    cycle is interpolated linearly onto a uniform grid of ``resolution_deg`` (default:
    the record's own angle step ``6 * speed_rpm * dt``, rounded so that a cycle holds a
    whole number of samples) via :func:`enclosed_mass.preprocessing.resample`.

Cycle ids are 1..N in record order. Every error is a
:class:`~enclosed_mass.io.PressureFileError` naming the file, the channel and what was
expected; a corrupt or truncated file never raises anything else.
"""

from __future__ import annotations

import contextlib
import fnmatch
import logging
import math
import sys
from pathlib import Path

import numpy as np

from enclosed_mass.physics.angles import CYCLE_DEG, DEG_PER_RAD
from enclosed_mass.io import _common as c
from enclosed_mass.io._docstrings import fill_doc
from enclosed_mass.io.pressure_data import PressureData, PressureFileError, first_not_increasing
from enclosed_mass.preprocessing import CycleSplitError, resample, split_cycles

__all__ = ["read_mdf4", "PRESSURE_PATTERNS"]

PRESSURE_PATTERNS = ("*pressure*", "*press*", "*pcyl*", "*p_cyl*", "*zyl*druck*", "*druck*")
"""Wildcard patterns (case-insensitive) tried, in order, when no ``channel`` is given."""

_SYNC_TIME, _SYNC_ANGLE = 1, 2
_SYNC_NAMES = {0: "NONE", 1: "TIME", 2: "ANGLE", 3: "DISTANCE", 4: "INDEX"}
_ANGLE_UNITS = {"": 1.0, "deg": 1.0, "°": 1.0, "degree": 1.0, "degrees": 1.0, "grad": 1.0,
                "°ca": 1.0, "°crank": 1.0, "cad": 1.0, "°kw": 1.0, "kw": 1.0,
                "rad": DEG_PER_RAD}
_TIME_UNITS = {"": 1.0, "s": 1.0, "sec": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6, "μs": 1e-6,
               "ns": 1e-9}
_TDC_DEG = {"tdc0": 0.0, "paper": 360.0}
_LIST_MAX = 40  # channel names listed in an error message


def _names(names) -> str:
    names = list(names)
    shown = ", ".join(repr(n) for n in names[:_LIST_MAX])
    more = len(names) - _LIST_MAX
    return shown + (f" and {more} more" if more > 0 else "") if names else "none"


@contextlib.contextmanager
def _quiet_asammdf():
    """Silence asammdf's log messages and the ``__del__`` noise of a half-built MDF object
    while a corrupt file is rejected (we raise a clean error instead)."""
    log = logging.getLogger("asammdf")
    level = log.level
    hook = sys.unraisablehook

    def filtered(unraisable):
        if not type(unraisable.object).__module__.startswith("asammdf") and not getattr(
            unraisable.object, "__module__", ""
        ).startswith("asammdf"):
            hook(unraisable)

    log.setLevel(logging.CRITICAL + 1)
    sys.unraisablehook = filtered
    try:
        yield
    except BaseException:
        import gc

        gc.collect()  # finalise a half-built MDF object while the filter is active
        raise
    finally:
        sys.unraisablehook = hook
        log.setLevel(level)


def _check_file(source, path):
    p = Path(path)
    if not p.exists():
        raise PressureFileError(source, "file not found")
    if p.is_dir():
        raise PressureFileError(source, "is a directory; expected a pressure file")
    try:
        with open(p, "rb") as f:
            head = f.read(64)
    except OSError as exc:
        raise PressureFileError(source, f"cannot be read: {exc.strerror or exc}") from None
    if not head:
        raise PressureFileError(source, "file is empty; expected an ASAM MDF (format 'mdf4') file")
    if not (head.startswith(b"MDF") or head.startswith(b"UnFinMF")):
        raise PressureFileError(
            source,
            f"does not start with the MDF file identification ('MDF     ' or 'UnFinMF '), "
            f"found {head[:8]!r}; expected an ASAM MDF (format 'mdf4') file",
        )
    if len(head) < 64:
        raise PressureFileError(
            source,
            f"truncated: {len(head)} bytes; an ASAM MDF (format 'mdf4') file has at least 64",
        )


def _data_channels(mdf):
    """name -> list of (group, index) entries that are not master channels."""
    masters = mdf.masters_db
    out = {}
    for name, entries in mdf.channels_db.items():
        keep = [(int(g), int(i)) for g, i in entries if masters.get(g) != i]
        if keep and name:
            out[name] = keep
    return out


def _select(source, channels, channel, group):
    """(name, group, index) of the pressure channel."""
    available = sorted(channels)
    if channel is None:
        if len(available) == 1:
            name = available[0]
        else:
            name = None
            for pat in PRESSURE_PATTERNS:
                hits = [n for n in available if fnmatch.fnmatchcase(n.lower(), pat)]
                if len(hits) == 1:
                    name = hits[0]
                    break
                if len(hits) > 1:
                    raise PressureFileError(
                        source,
                        f"several channels look like cylinder pressure ({_names(hits)}); "
                        "pass channel= (a name or a wildcard pattern matching exactly one)",
                    )
            if name is None:
                raise PressureFileError(
                    source,
                    f"no pressure channel found (tried {', '.join(PRESSURE_PATTERNS)}); "
                    f"available channels: {_names(available)}; pass channel=",
                )
    elif any(ch in str(channel) for ch in "*?["):
        pat = str(channel).lower()
        hits = [n for n in available if fnmatch.fnmatchcase(n.lower(), pat)]
        if not hits:
            raise PressureFileError(
                source,
                f"channel pattern {channel!r} matches no channel; available channels: "
                f"{_names(available)}",
            )
        if len(hits) > 1:
            raise PressureFileError(
                source,
                f"channel pattern {channel!r} matches {len(hits)} channels ({_names(hits)}); "
                "expected exactly one, give a narrower pattern or the full name",
            )
        name = hits[0]
    else:
        name = str(channel)
        if name not in channels:
            folded = [n for n in available if n.lower() == name.lower()]
            if len(folded) != 1:
                raise PressureFileError(
                    source, f"no channel {name!r}; available channels: {_names(available)}"
                )
            name = folded[0]
    entries = channels[name]
    if group is not None:
        entries = [e for e in entries if e[0] == group]
        if not entries:
            raise PressureFileError(
                source,
                f"channel {name!r} is not in group {group!r}; it is in group(s) "
                f"{sorted({g for g, _ in channels[name]})}",
            )
    if len(entries) > 1:
        raise PressureFileError(
            source,
            f"channel {name!r} occurs in groups {sorted({g for g, _ in entries})}; "
            "pass group= (0-based data-group index) to choose one",
        )
    return name, entries[0][0], entries[0][1]


def _corrupt(source, exc):
    return PressureFileError(
        source,
        f"not a readable ASAM MDF (format 'mdf4') file ({type(exc).__name__}: {str(exc)[:200]})",
    )


def _open_and_get(MDF, source, path, channel, group):
    """(error or None, (name, master name, sync type, master unit, samples, master, unit))."""
    err = None
    try:
        mdf = MDF(str(path))
    except (Exception, MemoryError) as exc:  # asammdf raises many types for corrupt input
        err = _corrupt(source, exc)
    if err is not None:
        return err, None
    try:
        with mdf:
            name, gp, idx = _select(source, _data_channels(mdf), channel, group)
            master_name, sync, master_unit = _master(source, mdf, name, gp)
            try:
                sig = mdf.get(name, group=gp, index=idx)
                out = (name, master_name, sync, master_unit, np.asarray(sig.samples),
                       np.asarray(sig.timestamps), str(sig.unit or "").strip())
            except (Exception, MemoryError) as exc:
                err = PressureFileError(
                    source,
                    f"channel {name!r} cannot be read ({type(exc).__name__}: "
                    f"{str(exc)[:200]}); the file is probably corrupt or truncated",
                )
    except PressureFileError as exc:
        err = exc.with_traceback(None)
    except (Exception, MemoryError) as exc:
        err = _corrupt(source, exc)
    return (err, None) if err is not None else (None, out)


def _master(source, mdf, name, gp):
    """(master name, sync type, unit) of group ``gp``."""
    idx = mdf.masters_db.get(gp)
    if idx is None:
        raise PressureFileError(
            source,
            f"channel {name!r}: its channel group {gp} has no master channel; expected a time "
            "or crank-angle master",
        )
    ch = mdf.groups[gp].channels[idx]
    version = str(getattr(mdf, "version", "4"))
    sync = int(getattr(ch, "sync_type", _SYNC_TIME)) if version >= "4" else _SYNC_TIME
    return str(ch.name), sync, str(getattr(ch, "unit", "") or "").strip()


def _finite_increasing(source, name, what, values):
    bad = ~np.isfinite(values)
    if bad.any():
        i = int(np.argmax(bad))
        raise PressureFileError(
            source, f"channel {name!r}: {what} sample {i} is {values[i]}; expected finite values"
        )
    i = first_not_increasing(values)
    if i is not None:
        raise PressureFileError(
            source,
            f"channel {name!r}: {what} {values[i]:.10g} at sample {i} does not increase from "
            f"{values[i - 1]:.10g}; expected a strictly increasing {what}",
        )


def _cycles_per_grid(source, name, resolution_deg, default_step):
    step = default_step if resolution_deg is None else float(resolution_deg)
    if not (math.isfinite(step) and 0 < step <= CYCLE_DEG / 2):
        raise PressureFileError(
            source,
            f"channel {name!r}: crank-angle resolution {step!r} deg is not usable; expected "
            f"0 < resolution_deg <= {CYCLE_DEG / 2:g}",
        )
    n = max(2, int(round(CYCLE_DEG / step)))
    if resolution_deg is not None and abs(n * step - CYCLE_DEG) > 1e-9 * CYCLE_DEG:
        raise PressureFileError(
            source,
            f"resolution_deg = {resolution_deg!r} does not divide the {CYCLE_DEG:g} deg cycle; "
            "expected e.g. 0.1, 0.2, 0.5 or 1 deg",
        )
    return n


def _resample_keep_nan(theta, p, new):
    """Linear resampling in which a target touched by a non-finite sample is NaN."""
    finite = np.isfinite(p)
    if finite.all():
        return resample(theta, p, new)
    out = resample(theta, np.where(finite, p, 0.0), new)
    touched = resample(theta, (~finite).astype(float), new) > 0
    out[touched] = np.nan
    return out


def _from_time(source, name, t, p, convention, speed_rpm, angle_offset_deg, resolution_deg,
               master_name):
    """Cycles [deg file convention grid, pressure 2D] of a time-master record."""
    if speed_rpm is None or angle_offset_deg is None:
        missing = [k for k, v in (("speed_rpm", speed_rpm), ("angle_offset_deg", angle_offset_deg))
                   if v is None]
        raise PressureFileError(
            source,
            f"channel {name!r} has a time master ({master_name!r}, t = {t[0]:.6g}..{t[-1]:.6g} s); "
            f"converting time to crank angle needs speed_rpm [rpm] (constant engine speed) and "
            f"angle_offset_deg (crank angle [deg, {convention} convention] at t = 0 s); "
            f"missing: {', '.join(missing)}",
        )
    off = c.angle_offset(source, angle_offset_deg)
    try:
        rate = 6.0 * float(speed_rpm)  # [deg/s]
    except (TypeError, ValueError):
        rate = math.nan
    if not (math.isfinite(rate) and rate > 0):
        raise PressureFileError(source, f"speed_rpm must be a positive number [rpm], got {speed_rpm!r}")
    angle = off + rate * t
    step_raw = rate * float(np.median(np.diff(t)))
    n = _cycles_per_grid(source, name, resolution_deg, step_raw)
    d = CYCLE_DEG / n
    first = _TDC_DEG[convention] - CYCLE_DEG / 2  # start of the cycle containing angle 0
    tol = 1e-9 * max(1.0, abs(angle[0]), abs(angle[-1]))
    k0 = math.ceil((angle[0] - first - tol) / CYCLE_DEG)
    k1 = math.floor((angle[-1] - first - (CYCLE_DEG - d) + tol) / CYCLE_DEG)
    if k1 < k0:
        raise PressureFileError(
            source,
            f"channel {name!r}: the record covers crank angles {angle[0]:.6g}..{angle[-1]:.6g} deg "
            f"(t = {t[0]:.6g}..{t[-1]:.6g} s at {float(speed_rpm):g} rpm, angle {off:g} deg at "
            f"t = 0); expected at least one complete {CYCLE_DEG:g} deg cycle "
            f"({first:g}..{first + CYCLE_DEG:g} deg + k*{CYCLE_DEG:g})",
        )
    grid = first + d * np.arange(n)
    n_cyc = k1 - k0 + 1
    if n_cyc * n > 2e9:
        raise PressureFileError(
            source, f"channel {name!r}: {n_cyc} cycles of {n} samples are too many"
        )
    ks = np.arange(k0, k1 + 1, dtype=float)
    targets = (grid[None, :] + CYCLE_DEG * ks[:, None]).ravel()
    targets = np.clip(targets, angle[0], angle[-1])  # round-off at the record ends
    rad = np.deg2rad
    p_all = _resample_keep_nan(rad(angle), p, rad(targets))
    # contiguous half-open windows of 720 deg: split_cycles cuts them at the cycle starts
    _, p2, _ = split_cycles(rad(targets), p_all, cycle_length=rad(CYCLE_DEG), pad_short=True)
    # the incomplete cycles at the ends are dropped, not NaN-padded as csv-long keeps them
    # (a time record starts anywhere in a cycle): say so, with what was left out
    start, stop = first + CYCLE_DEG * k0, first + CYCLE_DEG * (k1 + 1)
    cut = [f"{angle[0]:.6g}..{start:.6g} deg before cycle 1"] if angle[0] < start - tol else []
    if angle[-1] > stop + tol:
        cut.append(f"{stop:.6g}..{angle[-1]:.6g} deg after cycle {n_cyc}")
    notes = (f"channel {name!r}: dropped the incomplete cycle(s) at the ends of the time "
             f"record: {'; '.join(cut)} (the record is cut into whole {CYCLE_DEG:g} deg "
             "cycles)",) if cut else ()
    return grid, p2, None, notes


def _from_angle(source, name, a, p, convention, angle_offset_deg, resolution_deg, master_name):
    """Cycles [deg file convention grid, pressure 2D] of an angle-master record."""
    a, notes = c.file_angles(source, a, convention,
                             f"{master_name} (angle master of channel {name!r})", angle_offset_deg)
    try:
        grid, p2, present = split_cycles(
            np.deg2rad(a), p, cycle_length=np.deg2rad(CYCLE_DEG), pad_short=True
        )
    except CycleSplitError as exc:
        msg = str(exc).split(": ", 1)[-1]
        raise PressureFileError(
            source, f"channel {name!r}, angle master {master_name!r}, sample {exc.index}: {msg}"
        ) from None
    grid = np.rad2deg(grid)
    if resolution_deg is not None:
        n = _cycles_per_grid(source, name, resolution_deg, None)
        d = CYCLE_DEG / n
        start = math.ceil(grid[0] / d - 1e-9) * d  # grid aligned to whole steps
        m = int(math.floor((grid[-1] - start) / d + 1e-9)) + 1
        if m < 2:
            raise PressureFileError(
                source,
                f"channel {name!r}: a cycle spans {grid[-1] - grid[0]:.6g} deg, less than one "
                f"step of resolution_deg = {resolution_deg!r}",
            )
        new = start + d * np.arange(m)
        p2 = _resample_keep_nan(np.deg2rad(grid), p2, np.deg2rad(np.clip(new, grid[0], grid[-1])))
        short = present < grid.size if present is not None else None
        grid = new
        if short is not None:
            present = np.where(short, (~np.isnan(p2)).sum(axis=1), m)
    return grid, p2, present, notes


@fill_doc
def read_mdf4(path, *, convention="tdc0", pressure_unit=None, channel=None, speed_rpm=None,
              angle_offset_deg=None, resolution_deg=None, group=None) -> PressureData:
    """Read cylinder pressure from an ASAM MDF file (angle or time master).

    Parameters
    ----------
    %(file_parameters)s
    channel : str, optional
        Pressure channel name or wildcard pattern (see the module docstring).
    speed_rpm : float, optional [rpm]
        Constant engine speed; required for a time master, ignored for an angle master.
    angle_offset_deg : float, optional [deg]
        Time master (required): crank angle at t = 0 s, in ``convention``. Angle
        master: added to the master angle (TDC correction), default 0.
    resolution_deg : float, optional [deg]
        Uniform output step; must divide 720 deg. Default: time master, the record's
        own step; angle master, the recorded angles unchanged.
    group : int, optional
        0-based data-group index, when the channel name occurs in several groups.

    %(returns)s
        Cycle ids 1..N.

    %(raises)s
        asammdf missing; file missing, empty, corrupt or truncated; channel not found
        (listing the available channels) or ambiguous; no usable master; non-numeric,
        non-finite or non-increasing master samples; time master without ``speed_rpm``
        or ``angle_offset_deg``; no complete cycle; implausible median peak pressure
        (wrong unit).
        %(cycle_problems)s
    """
    source = str(path)
    c.check_convention_arg(source, convention)
    MDF = c.optional_import("mdf4", source).MDF
    if group is not None and (isinstance(group, bool) or not isinstance(group, (int, np.integer))):
        raise PressureFileError(source, f"group must be a 0-based integer index, got {group!r}")
    _check_file(source, path)
    with _quiet_asammdf():
        # errors are raised outside the except blocks so that they do not keep asammdf's
        # exception (and its half-built objects) alive as their __context__
        err, out = _open_and_get(MDF, source, path, channel, group)
        if err is not None:
            raise err
    name, master_name, sync, master_unit, samples, master, unit_text = out

    if samples.ndim != 1 or samples.dtype.kind not in "iuf":
        raise PressureFileError(
            source,
            f"channel {name!r} holds {samples.dtype} samples of shape {samples.shape}; "
            "expected a 1D numeric pressure channel",
        )
    if master.shape != samples.shape or master.dtype.kind not in "iuf":
        raise PressureFileError(
            source,
            f"channel {name!r}: master {master_name!r} has shape {master.shape} "
            f"({master.dtype}); expected numeric values, one per pressure sample",
        )
    if samples.size < 2:
        raise PressureFileError(
            source, f"channel {name!r} has {samples.size} sample(s); expected at least 2"
        )
    p = samples.astype(float)  # non-finite samples are problems of their cycles
    stated = None
    if unit_text:
        try:
            stated = c.canonical_unit(unit_text, source)
        except PressureFileError:
            raise PressureFileError(
                source,
                f"channel {name!r} has unit {unit_text!r}; expected a pressure unit "
                f"({', '.join(c.PRESSURE_UNITS)})",
            ) from None
    unit = c.resolve_unit(source, stated, pressure_unit, f"channel {name!r}")

    m = master.astype(float)
    ukey = master_unit.lower()
    if sync == _SYNC_ANGLE:
        if ukey not in _ANGLE_UNITS:
            raise PressureFileError(
                source,
                f"channel {name!r}: angle master {master_name!r} has unit {master_unit!r}; "
                "expected deg or rad",
            )
        a = m * _ANGLE_UNITS[ukey]
        bad = ~np.isfinite(a)
        if bad.any():
            i = int(np.argmax(bad))
            raise PressureFileError(
                source, f"channel {name!r}: angle master {master_name!r} sample {i} is {a[i]}; "
                "expected finite angles",
            )
        grid, p2, present, notes = _from_angle(source, name, a, p, convention, angle_offset_deg,
                                               resolution_deg, master_name)
    elif sync == _SYNC_TIME:
        if ukey not in _TIME_UNITS:
            raise PressureFileError(
                source,
                f"channel {name!r}: time master {master_name!r} has unit {master_unit!r}; "
                "expected s, ms, us or ns",
            )
        t = m * _TIME_UNITS[ukey]
        _finite_increasing(source, name, f"time (master {master_name!r})", t)
        grid, p2, present, notes = _from_time(source, name, t, p, convention, speed_rpm,
                                              angle_offset_deg, resolution_deg, master_name)
    else:
        raise PressureFileError(
            source,
            f"channel {name!r}: master {master_name!r} has sync type "
            f"{_SYNC_NAMES.get(sync, sync)}; expected a TIME or ANGLE master",
        )
    ids = np.arange(1, p2.shape[0] + 1, dtype=np.int64)
    try:
        return c.finish(source, grid, p2, unit, ids, convention, master_name,
                        f"channel {name!r}", present=present, notes=notes)
    except PressureFileError as exc:
        if exc.column is None:
            raise PressureFileError(exc.source, f"channel {name!r}: {exc.problem}") from None
        raise
