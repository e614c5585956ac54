"""Detection of a pressure file's format from its extension and first bytes."""

from __future__ import annotations

from pathlib import Path

from enclosed_mass.io.pressure_data import PressureFileError

__all__ = ["FORMATS", "detect_format"]

FORMATS = ("csv-long", "wide-text", "indicating-csv", "matlab", "mdf4")
"""Format names accepted by :func:`enclosed_mass.io.read_pressure`."""

_SNIFF_BYTES = 1 << 20
_EXTENSIONS = {".mat": "matlab", ".mf4": "mdf4", ".mdf": "mdf4"}
# "UnFinMF " starts an MDF4 file its logger did not finalise (asammdf reads it)
_MAGIC = (
    (b"MATLAB", "matlab"),
    (b"\x89HDF", "matlab"),
    (b"MDF     ", "mdf4"),
    (b"UnFinMF ", "mdf4"),
)


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def detect_format(path) -> str:
    """Guess the format of a pressure file; pass ``format=`` to skip this.

    Rules, in order: extension ``.mat`` -> ``"matlab"``, ``.mf4``/``.mdf`` ->
    ``"mdf4"``; MATLAB/HDF5/MDF (also unfinalised ``UnFinMF``) magic bytes; then the
    first non-blank line not starting with ``#``: all numbers separated by whitespace
    -> ``"wide-text"``; contains ``crank_angle_deg`` and a comma -> ``"csv-long"``;
    contains a tab or semicolon -> ``"indicating-csv"``. The angle convention is never
    detected.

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
            head = f.read(_SNIFF_BYTES)
    except FileNotFoundError:
        raise PressureFileError(source, "file not found") from None
    except IsADirectoryError:
        raise PressureFileError(source, "is a directory; expected a pressure file") from None
    except OSError as exc:
        raise PressureFileError(source, f"cannot be read: {exc.strerror or exc}") from None
    for magic, fmt in _MAGIC:
        if head.startswith(magic):
            return fmt
    if not head.strip():
        raise PressureFileError(source, "file is empty; expected crank angle and pressure data")
    hint = f"pass format= (one of {', '.join(FORMATS)})"
    if b"\x00" in head:
        raise PressureFileError(source, f"binary content of unknown format; {hint}")
    text = head.decode("latin-1")
    for row, line in enumerate(text.split("\n"), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        tokens = s.split()
        if len(tokens) >= 2 and all(_is_number(t) for t in tokens):
            return "wide-text"
        if "crank_angle_deg" in s.lower() and "," in s:
            return "csv-long"
        if "\t" in s or ";" in s:
            return "indicating-csv"
        raise PressureFileError(
            source,
            f"first line {s[:60]!r} matches no known layout (numbers only: wide-text; "
            f"header with crank_angle_deg: csv-long; tab/semicolon header: indicating-csv); {hint}",
            row=row,
        )
    raise PressureFileError(source, "holds only comment lines; expected pressure data")
