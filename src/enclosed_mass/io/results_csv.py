"""Per-cycle estimates in edge units (mg, deg, K, bar): the result file (CSV) and tables.

The columns are those of :data:`enclosed_mass.estimators.base.CYCLE_COLUMNS` (SI), converted
here and only here: kg -> mg, rad -> deg (firing TDC at 0). The window angles are left out
of the file (one window per run).
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from ..estimators.base import CYCLE_COLUMNS

__all__ = ["RESULT_COLUMNS", "TEXT_COLUMNS", "EDGE_UNITS", "METRIC_UNITS", "METRIC_FILE_COLUMNS", "edge_rows", "estimate_rows",
           "file_columns", "write_estimates", "results_dataframe", "read_results", "spreadsheet_text",
           "PER_FILE_COLUMNS", "per_file_rows", "write_per_file"]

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

RESULT_COLUMNS = tuple(EDGE_UNITS[c][0] for c in CYCLE_COLUMNS if c in EDGE_UNITS)
"""Columns of the result file: cycle, mass_mg, standard_error_mg, cycle_standard_error_mg, temperature_ivc_K,
settled_deg, status, method, message."""


METRIC_UNITS = {
    "imep_gross": ("imep_gross_bar", 1e-5),
    "imep_net": ("imep_net_bar", 1e-5),
    "pmax": ("pmax_bar", 1e-5),
    "pmax_angle": ("pmax_deg", math.degrees(1.0)),
    "mfb10": ("mfb10_deg", math.degrees(1.0)),
    "mfb50": ("mfb50_deg", math.degrees(1.0)),
    "mfb90": ("mfb90_deg", math.degrees(1.0)),
}
"""Field of :class:`~enclosed_mass.combustion_metrics.CombustionMetrics` -> (file column,
factor): the columns added after :data:`RESULT_COLUMNS` when a result has metrics."""

METRIC_FILE_COLUMNS = tuple(name for name, _ in METRIC_UNITS.values())

TEXT_COLUMNS = ("status", "method", "message")
"""The text columns (written with :func:`spreadsheet_text`)."""


def spreadsheet_text(value) -> str:
    """A text cell that a spreadsheet shows as text: a leading ``'`` when it would start a
    formula (``=``, ``+``, ``-``, ``@``, tab, carriage return; the usual CSV-injection
    rule). For text columns only (file names, messages): numbers are written as numbers.
    :func:`read_results` removes it again."""
    text = str(value)
    return "'" + text if text.startswith(FORMULA_PREFIXES) else text


def _cell_text(text: str) -> str:
    """Inverse of :func:`spreadsheet_text`."""
    return text[1:] if text[:1] == "'" and text[1:].startswith(FORMULA_PREFIXES) else text


def _fmt(x):
    # shortest repr that reads back to the same float: the file round-trips exactly
    return "nan" if x is None or (isinstance(x, float) and math.isnan(x)) else repr(float(x))


def edge_rows(result, cycle_ids=None):
    """One dict per cycle in edge units, numbers as floats: the keys of
    :data:`RESULT_COLUMNS`, then :data:`METRIC_FILE_COLUMNS` when ``result.metrics`` is set.

    Parameters
    ----------
    result : EstimateResult
    cycle_ids : sequence of int, optional, the cycle numbers of the input (default the
        result's own, :attr:`EstimateResult.cycle_numbers`)
    """
    ids = result.cycle_numbers if cycle_ids is None else cycle_ids
    metrics = getattr(result, "metrics", None)
    rows = []
    for k, (cid, si) in enumerate(zip(ids, result.to_rows())):
        row = {}
        for col in CYCLE_COLUMNS:
            if col not in EDGE_UNITS:
                continue
            name, factor = EDGE_UNITS[col]
            row[name] = float(si[col]) * factor if factor is not None else si[col]
        row["cycle"] = int(cid)
        if metrics is not None:
            for field, (name, factor) in METRIC_UNITS.items():
                row[name] = float(getattr(metrics, field)[k]) * factor
        rows.append(row)
    return rows


def estimate_rows(result, cycle_ids=None):
    """One dict per cycle in edge units, numbers formatted as written to the file (keys as
    :func:`edge_rows`)."""
    return [{k: (_fmt(v) if isinstance(v, float) else v) for k, v in row.items()}
            for row in edge_rows(result, cycle_ids)]


def file_columns(result) -> tuple:
    """Columns of ``result``'s file: :data:`RESULT_COLUMNS`, plus the metric columns."""
    return RESULT_COLUMNS + (METRIC_FILE_COLUMNS if getattr(result, "metrics", None) is not None else ())


def write_estimates(path, result, cycle_ids=None, source: str = "") -> Path:
    """Write one row per cycle: ``cycle, mass_mg, standard_error_mg, temperature_ivc_K,
    settled_deg, status, method, message`` (angles firing TDC at 0, ``\\n`` line ends), then
    ``imep_gross_bar, imep_net_bar, pmax_bar, pmax_deg, mfb10_deg, mfb50_deg, mfb90_deg``
    when the result has combustion metrics. Numbers are written to read back exactly.

    The file is written through a temporary file in the same folder and an atomic rename:
    an interrupted write leaves the previous file, never a part of the new one.
    """
    from ..output_files import atomic_write_bytes

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=file_columns(result), lineterminator="\n")
    w.writeheader()
    w.writerows({**row, **{k: spreadsheet_text(row[k]) for k in TEXT_COLUMNS}}
                for row in estimate_rows(result, cycle_ids))
    atomic_write_bytes(path, buf.getvalue().encode("utf-8"))
    return Path(path)


PER_FILE_COLUMNS = ("file", "speed_rpm", "cycles", "ok", "mean_mass_mg", "mean_standard_error_mg", "cov_pct",
                    "cov_standard_error_pct", "prior_only")
"""Columns of ``estimate --per-file`` (``speed_rpm`` in a batch only): one row per input file, from
:class:`~enclosed_mass.batch.FileSummary`."""


def per_file_rows(summaries) -> list[dict]:
    """One dict per :class:`~enclosed_mass.batch.FileSummary` in edge units (mg, %), numbers as
    written (the keys of :data:`PER_FILE_COLUMNS`)."""
    return [dict(zip(PER_FILE_COLUMNS, (s.file, _fmt(s.speed_rpm), s.cycles, s.ok, _fmt(s.mean * 1e6),
                                        _fmt(s.standard_error * 1e6), _fmt(s.cov * 100),
                                        _fmt(s.cov_standard_error * 100), s.prior_only)))
            for s in summaries]


def write_per_file(path, summaries, speed=True) -> Path:
    """Write the per-file summary CSV (:data:`PER_FILE_COLUMNS`, ``speed``: with ``speed_rpm``;
    ``\n`` line ends), atomically (:func:`~enclosed_mass.output_files.atomic_write_bytes`)."""
    from ..output_files import atomic_write_bytes

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=[c for c in PER_FILE_COLUMNS if speed or c != "speed_rpm"],
                       extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    w.writerows({**row, "file": spreadsheet_text(row["file"])} for row in per_file_rows(summaries))
    return atomic_write_bytes(path, buf.getvalue().encode("utf-8"), "--per-file")


def _pandas():
    try:
        import pandas as pd
    except ImportError:
        raise ImportError("results as tables need pandas: pip install pandas "
                          "(or pip install \"enclosed-mass[tables]\")") from None
    return pd


def _typed(df):
    """The file's column types: cycle int, text columns str, the others float."""
    for c in df.columns:
        if c == "cycle":
            df[c] = df[c].astype("int64")
        elif c in TEXT_COLUMNS or c == "file":
            df[c] = df[c].astype(str)
        else:
            df[c] = df[c].astype("float64")
    return df


def results_dataframe(result):
    """The rows of :func:`edge_rows` as a pandas DataFrame (see
    :meth:`EstimateResult.to_dataframe`)."""
    pd = _pandas()
    return _typed(pd.DataFrame(edge_rows(result), columns=list(file_columns(result))))


def read_results(path):
    """Read a result file written by ``enclosed-mass estimate`` (or :func:`write_estimates`)
    as a pandas DataFrame, one row per cycle, columns and units as in the file.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    pandas.DataFrame
        ``cycle`` int, ``status``, ``method``, ``message`` (and a batch's ``file``) str
        (an empty message stays ""), every other column float (``nan`` read as NaN).

    Raises
    ------
    ValueError
        The file lacks a column of :data:`RESULT_COLUMNS`.
    """
    pd = _pandas()
    with open(path, newline="") as f:
        header = next(csv.reader(f), [])
    missing = [c for c in RESULT_COLUMNS if c not in header]
    if missing:
        raise ValueError(f"{path} is not a result file: missing column(s) {', '.join(missing)}")
    text = {c: str for c in header if c in TEXT_COLUMNS or c == "file"}
    numeric = {c: ["nan", "NaN", ""] for c in header if c not in text}
    df = pd.read_csv(path, dtype=text, keep_default_na=False, na_values=numeric)
    for c in text:  # the cells as they were before spreadsheet_text
        df[c] = df[c].map(_cell_text)
    return _typed(df)
