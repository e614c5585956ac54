"""Names of the pressure-file formats and the optional extras their readers need.

Kept free of heavy imports so that the command line can list the formats in its help
without loading the readers (:mod:`enclosed_mass.io`).
"""

from __future__ import annotations

__all__ = ["FORMATS", "EXTRAS"]

FORMATS = (
    "csv-long", "wide-text", "indicating-csv", "matlab", "mdf4", "hdf5", "parquet", "tdms",
    "excel",
)
"""Format names accepted by :func:`enclosed_mass.io.read_pressure`."""

EXTRAS = {
    "mdf4": ("asammdf", "asammdf", "mdf"),
    "hdf5": ("h5py", "h5py", "hdf5"),
    "parquet": ("pyarrow.parquet", "pyarrow", "parquet"),
    "tdms": ("nptdms", "npTDMS", "tdms"),
    "excel": ("openpyxl", "openpyxl", "excel"),
}
"""Format -> (module imported, package on PyPI, extra of enclosed-mass) of the formats
read through an optional dependency: ``pip install 'enclosed-mass[EXTRA]'``."""
