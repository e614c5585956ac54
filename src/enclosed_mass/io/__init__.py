"""Reading and writing measured cylinder pressure.

:func:`read_pressure` reads any supported format into :class:`PressureData` (theta
[rad] in the internal tdc0 convention, pressure [Pa]); every problem with a file is a
:class:`PressureFileError` (a ``ValueError``) naming the file, row/column and what was
expected. Formats, one module each:

- ``"csv-long"`` (:mod:`.csv_long`): one sample per row, columns found by name
  (:mod:`.columns`: ``crank_angle_deg``, ``CAD``, ``Crank Angle [deg]``; ``pressure_bar``,
  ``PCYL1 [bar]``, ``mean``; ``cycle``), a metadata block above the header skipped;
- ``"wide-text"`` (:mod:`.wide_text`): angle column then one column per cycle, without a
  header or with one (``CAD,Cycle 1,Cycle 2``; comma, semicolon or tab, decimal comma);
- ``"indicating-csv"`` (:mod:`.indicating_csv`): tab/semicolon, units row, decimal comma;
- ``"matlab"`` (:mod:`.matlab`): ``.mat`` files v4 to v7.2 (v7.3 is read as ``"hdf5"``);
- ``"mdf4"`` (:mod:`.mdf4`): ASAM MDF ``.mf4``/``.mdf`` through the optional dependency
  asammdf; angle or time master (time converted to angle with ``speed_rpm`` and
  ``angle_offset_deg``);
- ``"hdf5"`` (:mod:`.hdf5`, h5py): HDF5 and MATLAB v7.3 files;
- ``"parquet"`` (:mod:`.parquet`, pyarrow), ``"tdms"`` (:mod:`.tdms`, npTDMS) and
  ``"excel"`` (:mod:`.excel`, openpyxl): long tables as in ``csv-long`` (Excel also wide
  tables as in ``wide-text``).

Every tabular format takes ``columns="angle=NAME,pressure=NAME[,cycle=NAME]"``. A
missing optional dependency is a one-line error naming the ``pip install`` to run.

A file is rejected only when it cannot be read at all. A bad cycle (NaN or inf, a
spike, a dropout, too few samples) is kept, NaN-padded if short, and named in
``PressureData.cycle_problems`` (:mod:`.quality`). :func:`iter_pressure_chunks` reads
big files chunk by chunk (csv-long streams: memory bounded by the chunk).
:func:`check_pressure_plausibility` checks the data against an engine description
(unit, absolute or gauge, polytropic compression; :mod:`.plausibility`).
"""

from __future__ import annotations

import inspect
import math

import numpy as np

from enclosed_mass.io import _common
from enclosed_mass.io._docstrings import fill_doc
from enclosed_mass.io.csv_long import iter_csv_long_chunks, read_csv_long, write_long_csv
from enclosed_mass.io.detect import FORMATS, detect_format
from enclosed_mass.io.excel import read_excel
from enclosed_mass.io.hdf5 import read_hdf5
from enclosed_mass.io.indicating_csv import read_indicating_csv
from enclosed_mass.io.matlab import read_matlab
from enclosed_mass.io.mdf4 import read_mdf4
from enclosed_mass.io.parquet import read_parquet
from enclosed_mass.io.plausibility import check_pressure_plausibility
from enclosed_mass.io.pressure_data import PressureData, PressureFileError
from enclosed_mass.io.quality import find_cycle_problems
from enclosed_mass.io.tdms import read_tdms
from enclosed_mass.io.wide_text import read_wide_text

__all__ = [
    "PressureData",
    "PressureFileError",
    "FORMATS",
    "PRESSURE_UNITS",
    "detect_format",
    "read_pressure",
    "iter_pressure_chunks",
    "check_pressure_plausibility",
    "find_cycle_problems",
    "read_csv_long",
    "read_wide_text",
    "read_indicating_csv",
    "read_matlab",
    "read_mdf4",
    "read_hdf5",
    "read_parquet",
    "read_tdms",
    "read_excel",
    "write_long_csv",
]

PRESSURE_UNITS = tuple(_common.PRESSURE_UNITS)
"""Accepted values of ``pressure_unit`` (case-insensitive)."""

_READERS = {
    "csv-long": read_csv_long,
    "wide-text": read_wide_text,
    "indicating-csv": read_indicating_csv,
    "matlab": read_matlab,
    "mdf4": read_mdf4,
    "hdf5": read_hdf5,
    "parquet": read_parquet,
    "tdms": read_tdms,
    "excel": read_excel,
}


@fill_doc
def read_pressure(
    path,
    *,
    format=None,
    convention="tdc0",
    pressure_unit=None,
    channel=None,
    speed_rpm=None,
    **options,
) -> PressureData:
    """Read a cylinder-pressure file of any supported format.

    Parameters
    ----------
    %(file_parameters)s
        The file states it in a csv-long header, an indicating-csv units row, a matlab
        variable suffix.
    format : str, optional
        One of :data:`FORMATS`; detected by :func:`detect_format` when omitted.
    channel : str, optional
        Pressure column/variable/channel name (mdf4 also takes a wildcard pattern; excel
        ``"SHEET:COLUMN"``, tdms ``"GROUP:CHANNEL"``; wide-text the cylinder of a table of
        several cylinders' cycles, ``"PCYL3"``).
    speed_rpm : float, optional [rpm]
        Engine speed, for time-based sources (mdf4 with a time master, where it is
        required); the angle-based formats do not need it. Checked to be positive if given.
    **options
        Format-specific options, e.g. ``columns`` (every tabular format:
        ``"angle=NAME,pressure=NAME[,cycle=NAME]"``), ``repeated_first_row``
        (wide-text), ``angle_variable`` (matlab, hdf5), ``angle_offset_deg`` [deg]
        (every format: added to the file's angles before the convention check, e.g. -720
        for 0..720 deg with firing TDC at 0; mdf4 with a time master: the angle at t = 0),
        ``resolution_deg``, ``group`` (mdf4, see :func:`read_mdf4`).

    %(returns)s
        Unpegged.

    %(raises)s
        Any problem with the file or the arguments: unknown format/convention/unit,
        unreadable or malformed content, implausible pressure (probably a wrong unit).
        %(cycle_problems)s

    Notes
    -----
    The angle convention is never guessed; angles clearly inconsistent with it are an
    error (see :func:`enclosed_mass.physics.angles.check_convention`).
    """
    source = str(path)
    _common.check_convention_arg(source, convention)
    if pressure_unit is not None:
        _common.canonical_unit(pressure_unit, source)
    if speed_rpm is not None:
        try:
            ok = math.isfinite(float(speed_rpm)) and float(speed_rpm) > 0
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise PressureFileError(
                source, f"speed_rpm must be a positive number [rpm], got {speed_rpm!r}"
            )
    fmt = detect_format(path) if format is None else format
    if fmt not in FORMATS:
        raise PressureFileError(
            source, f"unknown format {fmt!r}; expected one of {', '.join(FORMATS)}"
        )
    reader = _READERS[fmt]
    accepted = set(inspect.signature(reader).parameters) - {"path"}
    kwargs = dict(convention=convention, pressure_unit=pressure_unit, **options)
    if "speed_rpm" in accepted:
        kwargs["speed_rpm"] = None if speed_rpm is None else float(speed_rpm)
    if channel is not None:
        kwargs["channel"] = channel
    unknown = sorted(set(kwargs) - accepted)
    if unknown:
        extra = sorted(accepted - {"convention", "pressure_unit"})
        raise PressureFileError(
            source,
            f"format {fmt!r} does not take {unknown}; its options are {extra or 'none'}",
        )
    return reader(path, **kwargs)


def iter_pressure_chunks(path, cycles_per_chunk, *, format=None, **options):
    """Read a pressure file as consecutive :class:`PressureData` chunks of whole cycles.

    ``"csv-long"`` files are streamed (read block by block): peak memory is bounded by
    one chunk, whatever the file's length. The other formats hold every cycle in each
    row or in one binary object: they are read whole (peak memory a small multiple of
    the file's float payload) and sliced.

    Parameters
    ----------
    path : str or Path
    cycles_per_chunk : int
        Cycles per chunk (the last chunk may have fewer).
    format : str, optional
        As :func:`read_pressure`.
    **options
        Keyword arguments of :func:`read_pressure` (``convention``, ``pressure_unit``,
        ``channel``, ``speed_rpm``, format options).

    Yields
    ------
    PressureData
        Same grid in every chunk; cycle ids and ``cycle_problems`` as the whole-file
        reader gives them (the dropout test compares a cycle with its chunk's median).

    %(raises)s
        As :func:`read_pressure`; for a streamed file possibly after earlier chunks
        were yielded.
    """
    source = str(path)
    if (
        isinstance(cycles_per_chunk, bool)
        or not isinstance(cycles_per_chunk, (int, np.integer))
        or cycles_per_chunk < 1
    ):
        raise PressureFileError(
            source, f"cycles_per_chunk must be an integer >= 1, got {cycles_per_chunk!r}"
        )
    fmt = detect_format(path) if format is None else format
    if fmt == "csv-long":
        opts = dict(options)
        opts.pop("speed_rpm", None)  # angle-based: not needed, as in read_pressure
        _common.check_convention_arg(source, opts.get("convention", "tdc0"))
        # the streaming reader's own keywords, as read_pressure takes its reader's
        accepted = set(inspect.signature(iter_csv_long_chunks).parameters) - {
            "path", "cycles_per_chunk"}
        unknown = sorted(set(opts) - accepted)
        if unknown:
            extra = sorted(accepted - {"convention", "pressure_unit", "block_bytes"})
            raise PressureFileError(
                source, f"format 'csv-long' does not take {unknown}; its options are {extra}",
            )
        yield from iter_csv_long_chunks(path, int(cycles_per_chunk), **opts)
        return
    data = read_pressure(path, format=fmt, **options)
    k = int(cycles_per_chunk)
    for a in range(0, data.n_cycles, k):
        yield data.subset(slice(a, a + k))
