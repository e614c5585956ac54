"""Format ``"wide-text"``: one row per crank angle, one column per cycle, no header.

Whitespace (tab or space) separated; column 1 is crank angle [deg], columns 2..N+1 the
pressure of cycles 1..N (ids 1..N). Lines starting with ``#`` and blank lines are
ignored; trailing tabs and CRLF line ends are accepted. The angles of the single
720 deg window are kept as given, e.g. -180..539.8 deg for the Yanmar L100V files.

Some exporters (e.g. the Yanmar L100V bench files) write a placeholder first row with
the same value in every cycle. ``repeated_first_row="auto"`` (the default) drops the
first row when it holds two or more cycles that are all bit-identical there, which a
measured sample with sensor noise never is; ``"drop"`` and ``"keep"`` force the choice.
An export pegged by forcing its first sample to one value in every cycle also loses
that sample under ``"auto"`` (one sample of the window; pass ``"keep"`` to retain it).
"""

from __future__ import annotations

import numpy as np

from enclosed_mass.io import _common as c
from enclosed_mass.io import _parse
from enclosed_mass.io._docstrings import fill_doc
from enclosed_mass.io.pressure_data import PressureData, PressureFileError

__all__ = ["read_wide_text", "REPEATED_FIRST_ROW"]

REPEATED_FIRST_ROW = ("auto", "drop", "keep")


@fill_doc
def read_wide_text(
    path, *, convention="tdc0", pressure_unit=None, repeated_first_row="auto"
) -> PressureData:
    """Read a wide (angle x cycles) whitespace-separated pressure file.

    Parameters
    ----------
    %(file_parameters)s
    repeated_first_row : {"auto", "drop", "keep"}
        Handling of a placeholder first row, see the module docstring.

    %(returns)s
        Cycle ids 1..N.

    %(raises)s
        Empty file, fewer than two columns, rows of unequal length, non-numeric cells,
        non-finite angles, non-increasing angles, window longer than 720 deg,
        implausible median peak pressure (wrong unit).
        %(cycle_problems)s
    """
    source, data = c.read_numeric_bytes(path)
    c.check_convention_arg(source, convention)
    if repeated_first_row not in REPEATED_FIRST_ROW:
        raise PressureFileError(
            source,
            f"repeated_first_row must be one of {REPEATED_FIRST_ROW}, got {repeated_first_row!r}",
        )
    unit = c.resolve_unit(source, None, pressure_unit)
    first, first_row, _ = c.first_line(data)
    if first is None:
        raise PressureFileError(source, "no data rows; expected crank angle and pressure columns")
    ncols = len(first.split())
    if ncols < 2:
        raise PressureFileError(
            source,
            f"has {ncols} column(s); expected at least 2 (crank angle [deg], then one "
            "pressure column per cycle)",
            row=first_row,
        )
    names = ["crank angle"] + [f"cycle {k}" for k in range(1, ncols)]
    values, rows = _parse.parse_numeric(
        source,
        data,
        delimiter=None,
        ncols=ncols,
        keep=range(ncols),
        names=names,
        expected="a finite number (wide-text files have no header)",
    )
    del data
    c.check_finite(
        source, values, rows, list(range(1, ncols + 1)), names,
        "a finite number (wide-text files have no header)", nonfinite_ok=range(1, ncols),
    )
    first = values[0, 1:]
    drop = repeated_first_row == "drop" or (
        repeated_first_row == "auto" and first.size >= 2 and np.all(first == first[0])
    )
    if drop:
        values, rows = values[1:], rows[1:]
    if values.shape[0] < 2:
        raise PressureFileError(
            source,
            f"has {values.shape[0]} data row(s)"
            f"{' after the placeholder first row' if drop else ''}; "
            "expected at least 2 crank angles",
        )
    angle = values[:, 0].copy()
    acol = "1 (crank angle)"
    c.check_increasing(source, angle, rows, acol)
    c.check_angles(source, angle, convention, acol)
    raw = np.ascontiguousarray(values[:, 1:].T)
    del values, first
    ids = np.arange(1, raw.shape[0] + 1)
    return c.finish(source, angle, raw, unit, ids, convention, acol)
