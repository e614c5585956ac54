"""Reading and writing measured cylinder pressure.

:func:`read_pressure` reads any supported format into :class:`PressureData` (theta
[rad] in the internal tdc0 convention, pressure [Pa]); every problem with a file is a
:class:`PressureFileError` (a ``ValueError``) naming the file, row/column and what was
expected. Formats, one module each:

- ``"csv-long"`` (:mod:`.csv_long`): header ``crank_angle_deg,pressure_bar[,cycle]``;
- ``"wide-text"`` (:mod:`.wide_text`): angle column then one column per cycle;
- ``"indicating-csv"`` (:mod:`.indicating_csv`): tab/semicolon, units row, decimal comma;
- ``"matlab"`` (:mod:`.matlab`): ``.mat`` files;
- ``"mdf4"`` (:mod:`.mdf4`): ASAM MDF ``.mf4``/``.mdf`` through the optional dependency
  asammdf; angle or time master (time converted to angle with ``speed_rpm`` and
  ``angle_offset_deg``).
"""

from __future__ import annotations

import inspect
import math

from enclosed_mass.io import _common
from enclosed_mass.io.csv_long import read_csv_long, write_long_csv
from enclosed_mass.io.detect import FORMATS, detect_format
from enclosed_mass.io.indicating_csv import read_indicating_csv
from enclosed_mass.io.matlab import read_matlab
from enclosed_mass.io.mdf4 import read_mdf4
from enclosed_mass.io.pressure_data import PressureData, PressureFileError
from enclosed_mass.io.wide_text import read_wide_text

__all__ = [
    "PressureData",
    "PressureFileError",
    "FORMATS",
    "PRESSURE_UNITS",
    "detect_format",
    "read_pressure",
    "read_csv_long",
    "read_wide_text",
    "read_indicating_csv",
    "read_matlab",
    "read_mdf4",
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
}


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
    path : str or Path
    format : str, optional
        One of :data:`FORMATS`; detected by :func:`detect_format` when omitted.
    convention : str
        Angle convention of the file: ``"tdc0"`` (firing TDC at 0 deg) or ``"paper"``
        (firing TDC at 360 deg). Never guessed; angles clearly inconsistent with it are
        an error (see :func:`enclosed_mass.angles.check_convention`).
    pressure_unit : str, optional
        ``"Pa"``, ``"kPa"``, ``"bar"`` or ``"MPa"``. Default: the unit the file states
        (csv-long header, indicating-csv units row, matlab variable suffix), else bar.
        An explicit unit that contradicts the file is an error.
    channel : str, optional
        Pressure column/variable/channel name (csv-long, indicating-csv, matlab, mdf4;
        mdf4 also takes a wildcard pattern); an error for wide-text, which has no names.
    speed_rpm : float, optional [rpm]
        Engine speed, for time-based sources (mdf4 with a time master, where it is
        required); the angle-based formats do not need it. Checked to be positive if given.
    **options
        Format-specific options, e.g. ``repeated_first_row`` (wide-text),
        ``angle_variable`` (matlab), ``angle_offset_deg``, ``resolution_deg``, ``group``
        (mdf4, see :func:`read_mdf4`).

    Returns
    -------
    PressureData
        theta [rad] (tdc0), pressure [Pa] (n_cycles x n_samples), unpegged.

    Raises
    ------
    PressureFileError
        Any problem with the file or the arguments: unknown format/convention/unit,
        unreadable or malformed content, implausible pressure (probably a wrong unit).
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
