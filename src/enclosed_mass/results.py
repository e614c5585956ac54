"""Writing per-cycle estimates (edge units: mg, deg, K) as CSV."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

__all__ = ["RESULT_COLUMNS", "estimate_rows", "write_estimates"]

RESULT_COLUMNS = ("cycle", "mass_mg", "standard_error_mg", "temperature_ivc_K", "settled_deg", "status", "method")


def _fmt(x, digits=6):
    return "nan" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}g}"


def estimate_rows(result, cycle_ids):
    """One dict per cycle in edge units (see :data:`RESULT_COLUMNS`).

    Parameters
    ----------
    result : EstimateResult
    cycle_ids : sequence of int, the cycle numbers of the input
    """
    rows = []
    for cid, c in zip(cycle_ids, result.cycles):
        rows.append({
            "cycle": int(cid),
            "mass_mg": _fmt(c.mass * 1e6),
            "standard_error_mg": _fmt(c.standard_error * 1e6),
            "temperature_ivc_K": _fmt(c.temperature_ivc),
            "settled_deg": _fmt(math.degrees(c.settled_angle) if not math.isnan(c.settled_angle) else math.nan),
            "status": c.status,
            "method": c.method,
        })
    return rows


def write_estimates(path, result, cycle_ids, source: str = "") -> Path:
    """Write one row per cycle: ``cycle, mass_mg, standard_error_mg, temperature_ivc_K,
    settled_deg, status, method`` (angles firing TDC at 0, ``\\n`` line ends).

    The file is written through a temporary file in the same folder and an atomic rename:
    an interrupted write leaves the previous file, never a part of the new one.
    """
    from .output_files import atomic_write_bytes

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=RESULT_COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(estimate_rows(result, cycle_ids))
    atomic_write_bytes(path, buf.getvalue().encode("utf-8"))
    return Path(path)
