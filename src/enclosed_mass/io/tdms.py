"""Format ``"tdms"``: NI TDMS files (LabVIEW, VeriStand) through the optional dependency npTDMS.

``pip install 'enclosed-mass[tdms]'``. One group of the file holds a long table: its
channels are the columns (one value per sample), found by name as in ``csv-long``
(:mod:`enclosed_mass.io.columns`) or named by ``columns="angle=NAME,pressure=NAME
[,cycle=NAME]"``; the pressure unit is the channel's ``unit_string`` property, else a
unit in its name, else ``pressure_unit`` (default bar). The group is
``channel="GROUP:CHANNEL"`` (``--channel``), else the only group, else the only one
whose channels include an angle and a pressure. A crank-angle channel is required: a
record sampled in time only is refused (listing its channels).
"""

from __future__ import annotations

import contextlib
import logging

import numpy as np

from enclosed_mass.io import _common as c
from enclosed_mass.io._docstrings import fill_doc
from enclosed_mass.io.long_table import pick_table, read_table
from enclosed_mass.io.pressure_data import PressureData, PressureFileError

__all__ = ["read_tdms"]


@contextlib.contextmanager
def _warnings_kept():
    """npTDMS's log warnings (a truncated last segment, ...) collected, not printed."""
    kept = []

    class Keep(logging.Handler):
        def emit(self, record):
            kept.append(record.getMessage())

    keep = Keep(logging.WARNING)
    # npTDMS gives each of its module loggers a handler of its own: swap them all
    names = ["nptdms"] + [n for n in logging.Logger.manager.loggerDict if n.startswith("nptdms.")]
    saved = []
    for name in names:
        log = logging.getLogger(name)
        saved.append((log, log.handlers[:], log.propagate))
        log.handlers[:] = [keep]
        log.propagate = False
    try:
        yield kept
    finally:
        for log, handlers, propagate in saved:
            log.handlers[:] = handlers
            log.propagate = propagate


@fill_doc
def read_tdms(path, *, convention="tdc0", pressure_unit=None, channel=None,
              columns=None, angle_offset_deg=None) -> PressureData:
    """Read crank angle and cylinder pressure from a group of a TDMS file.

    Parameters
    ----------
    %(file_parameters)s
    channel : str, optional
        ``"GROUP:CHANNEL"``, ``"GROUP:"`` (the group) or ``"CHANNEL"`` (the pressure
        channel).
    %(columns)s
    %(angle_offset)s

    %(returns)s
        ``notes`` names the group read and what npTDMS warned about (e.g. a truncated
        last segment, whose cycle is then short).

    %(raises)s
        npTDMS missing (naming the pip install), unreadable file, no or several groups
        that fit, channels not found or ambiguous (listing those present), channels of
        different lengths, and everything ``csv-long`` refuses.
        %(cycle_problems)s
    """
    source, _ = c.read_head(path)
    nptdms = c.optional_import("tdms", source)
    with _warnings_kept() as warned:
        try:
            f = nptdms.TdmsFile.read(str(path))
            groups = {g.name: g.channels() for g in f.groups()}
        except Exception as exc:  # npTDMS raises many types for corrupt input
            raise PressureFileError(
                source, f"not a readable TDMS file ({type(exc).__name__}: {exc})"
            ) from None
    tables = {
        name: ([ch.name for ch in chans],
               [str(ch.properties.get("unit_string", "") or "") for ch in chans])
        for name, chans in groups.items() if chans
    }
    if not tables:
        raise PressureFileError(source, "holds no channel data (an empty or damaged TDMS file)")
    group, col = pick_table(source, tables, "group", channel, columns)
    chans = groups[group]
    names, units = tables[group]

    def get(j):
        data = np.asarray(chans[j][:])
        if data.dtype.kind not in "iuf":
            raise PressureFileError(
                source, f"channel {names[j]!r} of group {group!r} is not numeric "
                f"({data.dtype})", column=names[j],
            )
        return data

    return read_table(source, names, get, units=units, columns=columns, channel=col,
                      pressure_unit=pressure_unit, convention=convention,
                      angle_offset_deg=angle_offset_deg, notes=(f"read group {group!r}",) + tuple(
                          f"npTDMS: {w}" for w in dict.fromkeys(warned)))
