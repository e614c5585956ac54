"""Writing per-cycle estimates in edge units (mg, deg, K) as CSV.

The columns are those of :data:`enclosed_mass.estimators.base.CYCLE_COLUMNS` (SI), converted
here and only here: kg -> mg, rad -> deg (firing TDC at 0). The window angles are left out
of the file (one window per run).
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from .estimators.base import CYCLE_COLUMNS

__all__ = ["RESULT_COLUMNS", "EDGE_UNITS", "estimate_rows", "write_estimates", "spreadsheet_text"]

FORMULA_PREFIXES = ("=", "+", "-", "@", "\t", "\r")
"""First characters that make a spreadsheet read a CSV cell as a formula."""

EDGE_UNITS = {
    "cycle": ("cycle", None),
    "mass_kg": ("mass_mg", 1e6),
    "standard_error_kg": ("standard_error_mg", 1e6),
    "cycle_standard_error_kg": ("cycle_standard_error_mg", 1e6),
    "temperature_ivc_K": ("temperature_ivc_K", 1.0),
    "settled_angle_rad": ("settled_deg", math.degrees(1.0)),
    "status": ("status", None),
    "method": ("method", None),
    "message": ("message", None),
}
"""SI column of :data:`CYCLE_COLUMNS` -> (file column, factor; None: written as is)."""

_TEXT_COLUMNS = ("status", "method", "message")

RESULT_COLUMNS = tuple(EDGE_UNITS[c][0] for c in CYCLE_COLUMNS if c in EDGE_UNITS)
"""Columns of the result file: cycle, mass_mg, standard_error_mg, cycle_standard_error_mg, temperature_ivc_K,
settled_deg, status, method, message."""


def _fmt(x, digits=6):
    return "nan" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}g}"


def spreadsheet_text(value) -> str:
    """A text cell that a spreadsheet shows as text: a leading ``'`` when it would start a
    formula (``=``, ``+``, ``-``, ``@``, tab, carriage return; the usual CSV-injection
    rule). For text columns only (file names, messages): numbers are written as numbers."""
    text = str(value)
    return "'" + text if text.startswith(FORMULA_PREFIXES) else text


def estimate_rows(result, cycle_ids):
    """One dict per cycle in edge units (keys :data:`RESULT_COLUMNS`).

    Parameters
    ----------
    result : EstimateResult
    cycle_ids : sequence of int, the cycle numbers of the input
    """
    rows = []
    for cid, si in zip(cycle_ids, result.to_rows()):
        row = {}
        for col in CYCLE_COLUMNS:
            if col not in EDGE_UNITS:
                continue
            name, factor = EDGE_UNITS[col]
            v = si[col]
            row[name] = _fmt(float(v) * factor) if factor is not None else v
        row["cycle"] = int(cid)
        rows.append(row)
    return rows


def write_estimates(path, result, cycle_ids, source: str = "") -> Path:
    """Write one row per cycle: ``cycle, mass_mg, standard_error_mg, temperature_ivc_K,
    settled_deg, status, method, message`` (angles firing TDC at 0, ``\\n`` line ends).

    The file is written through a temporary file in the same folder and an atomic rename:
    an interrupted write leaves the previous file, never a part of the new one.
    """
    from .output_files import atomic_write_bytes

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=RESULT_COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows({**row, **{k: spreadsheet_text(row[k]) for k in _TEXT_COLUMNS}}
                for row in estimate_rows(result, cycle_ids))
    atomic_write_bytes(path, buf.getvalue().encode("utf-8"))
    return Path(path)
