"""Detection of a pressure file's format from its content (and a few extensions)."""

from __future__ import annotations

import zipfile
from pathlib import Path

from enclosed_mass.file_formats import FORMATS
from enclosed_mass.io._common import HEAD_BYTES, decode_text, unreadable
from enclosed_mass.io.columns import LAYOUTS
from enclosed_mass.io.csv_long import csv_fields, find_header, is_number, is_numeric_row
from enclosed_mass.io.indicating_csv import table_fields
from enclosed_mass.io.matlab import is_hdf5
from enclosed_mass.io.pressure_data import PressureFileError
from enclosed_mass.io.wide_text import header_layout

__all__ = ["FORMATS", "detect_format"]


_SCAN_LINES = 1000
_EXTENSIONS = {".mf4": "mdf4", ".mdf": "mdf4"}
# "UnFinMF " starts an MDF4 file its logger did not finalise (asammdf reads it)
_MAGIC = (
    (b"MDF     ", "mdf4"),
    (b"UnFinMF ", "mdf4"),
    (b"PAR1", "parquet"),
    (b"TDSm", "tdms"),
)


def _binary_format(source, p, head):
    """Format of a binary file by its signature, or None."""
    if is_hdf5(head):
        return "hdf5"  # plain HDF5, or MATLAB v7.3 (HDF5 after a 512-byte header)
    if head.startswith(b"MATLAB"):
        return "matlab"
    for magic, fmt in _MAGIC:
        if head.startswith(magic):
            return fmt
    if head.startswith(b"PK\x03\x04"):
        try:
            with zipfile.ZipFile(p) as z:
                names = set(z.namelist())
        except Exception:  # a damaged archive: no workbook either
            names = set()
        if "xl/workbook.xml" in names:
            return "excel"
        raise PressureFileError(
            source, "a ZIP archive that is not an Excel .xlsx workbook; unpack it first"
        )
    if head.startswith(b"\xd0\xcf\x11\xe0"):
        raise PressureFileError(
            source, "an old binary Office file (.xls); save the workbook as .xlsx"
        )
    return None


def _long_csv(lines) -> bool:
    """A row of comma-separated numbers under a line of comma-separated names."""
    named = False
    for s in lines:
        fields = csv_fields(s)
        if is_numeric_row(fields):
            return named
        if len(fields) >= 2 and not any(is_number(t) for t in fields if t):
            named = True
    return False


def detect_format(path) -> str:
    """Guess the format of a pressure file; pass ``format=`` to skip this.

    Rules, in order: extension ``.mf4``/``.mdf`` -> ``"mdf4"``; signatures: HDF5 (also
    after MATLAB v7.3's 512-byte header) -> ``"hdf5"``, ``MATLAB`` -> ``"matlab"``,
    MDF (also unfinalised ``UnFinMF``) -> ``"mdf4"``, ``PAR1`` -> ``"parquet"``,
    ``TDSm`` -> ``"tdms"``, a ZIP with ``xl/workbook.xml`` -> ``"excel"``; a ``.mat``
    file without a signature (v4) -> ``"matlab"``. Then text, ignoring blank lines and
    lines starting with ``#``: a first line of numbers separated by whitespace, or a
    header (tab, semicolon or comma separated) of one angle column and one pressure
    column per cycle (:func:`enclosed_mass.io.columns.wide_columns`: ``CAD,Cycle 1,Cycle
    2``; never a header a long table reads) -> ``"wide-text"``; a row of comma-separated numbers below a row of comma-separated
    names (with possibly a metadata block above) or a line with ``crank_angle_deg`` and a
    comma -> ``"csv-long"``; a first line with a tab or semicolon, or such a header under a
    metadata block -> ``"indicating-csv"``. The angle convention is never detected.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    str
        One of :data:`FORMATS`.

    Raises
    ------
    PressureFileError
        File missing, empty, binary of unknown kind, or text matching no rule.
    """
    source = str(path)
    p = Path(path)
    ext = p.suffix.lower()
    if ext in _EXTENSIONS and p.is_file():
        return _EXTENSIONS[ext]
    try:
        with open(p, "rb") as f:
            head = f.read(HEAD_BYTES)
    except OSError as exc:
        raise unreadable(source, exc) from None
    fmt = _binary_format(source, p, head)
    if fmt is not None:
        return fmt
    if ext == ".mat":
        return "matlab"  # v4 files have no signature
    if not head.strip():
        raise PressureFileError(source, "file is empty; expected crank angle and pressure data")
    hint = f"pass format= (one of {', '.join(FORMATS)})"
    if b"\x00" in head:
        raise PressureFileError(source, f"binary content of unknown format; {hint}")
    text = decode_text(head)  # a unit such as °KW, as the readers decode it
    lines = []
    first_row = None
    for row, line in enumerate(text.split("\n"), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        if first_row is None:
            first_row = row
        lines.append(s)
        if len(lines) >= _SCAN_LINES:
            break
    if not lines:
        raise PressureFileError(source, "holds only comment lines; expected pressure data")
    tokens = lines[0].split()
    if len(tokens) >= 2 and all(is_number(t) for t in tokens):
        return "wide-text"
    # before csv-long and indicating-csv: a header they read is never taken as wide
    if header_layout(source, lines[0], lines[1] if len(lines) > 1 else None, first_row):
        return "wide-text"
    if _long_csv(lines) or ("crank_angle_deg" in lines[0].lower() and "," in lines[0]):
        return "csv-long"
    if "\t" in lines[0] or ";" in lines[0]:
        return "indicating-csv"
    # a metadata block above a tab/semicolon table (an IndiCom or KiBox export)
    found = find_header(head, final=True, fields=table_fields)
    if found is not None and found[0] is not None and ("\t" in found[0] or ";" in found[0]):
        return "indicating-csv"
    raise PressureFileError(
        source,
        f"first line {lines[0][:60]!r} matches no known layout (numbers only, or a header "
        "of an angle and one column per cycle: wide-text; comma-separated column names "
        f"above rows of numbers: csv-long; tab/semicolon header: indicating-csv); {LAYOUTS}; "
        f"{hint}",
        row=first_row,
    )
