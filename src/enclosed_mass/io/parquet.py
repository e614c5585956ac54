"""Format ``"parquet"``: Apache Parquet tables through the optional dependency pyarrow.

``pip install 'enclosed-mass[parquet]'``. A long table, one sample per row, as in
``csv-long``: the angle, pressure and (optional) cycle columns are found by name
(:mod:`enclosed_mass.io.columns`; ``columns=`` or ``channel=`` name them), the pressure
unit from the name or from a ``unit`` entry of the column's field metadata, else
``pressure_unit`` (default bar). Only the three columns are read from the file. A null
pressure is a NaN sample (a problem of its cycle); a null angle or cycle is an error.
"""

from __future__ import annotations

from enclosed_mass.io import _common as c
from enclosed_mass.io._docstrings import fill_doc
from enclosed_mass.io.long_table import read_table
from enclosed_mass.io.pressure_data import PressureData, PressureFileError

__all__ = ["read_parquet"]


def _field_unit(field):
    meta = field.metadata or {}
    for key in (b"unit", b"units"):
        if key in meta:
            return meta[key].decode("utf-8", "replace")
    return None


@fill_doc
def read_parquet(path, *, convention="tdc0", pressure_unit=None, channel=None,
                 columns=None, angle_offset_deg=None) -> PressureData:
    """Read a long-format Parquet table of crank angle and cylinder pressure.

    Parameters
    ----------
    %(file_parameters)s
    channel : str, optional
        Name of the pressure column.
    %(columns)s
    %(angle_offset)s

    %(returns)s

    %(raises)s
        pyarrow missing (naming the pip install), unreadable file, columns not found or
        ambiguous (listing those present), a non-numeric column, and everything
        ``csv-long`` refuses.
        %(cycle_problems)s
    """
    source, _ = c.read_head(path)
    pq = c.optional_import("parquet", source)
    import pyarrow as pa

    try:
        pf = pq.ParquetFile(str(path))
        schema = pf.schema_arrow
    except Exception as exc:  # pyarrow raises several types for corrupt input
        raise PressureFileError(
            source, f"not a readable Parquet file ({type(exc).__name__}: {exc})"
        ) from None
    names = list(schema.names)
    units = [_field_unit(schema.field(j)) for j in range(len(names))]

    def get(j):
        try:
            col = pf.read(columns=[names[j]]).column(0)
            return col.cast(pa.float64()).to_numpy()
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError, pa.ArrowTypeError) as exc:
            raise PressureFileError(
                source, f"column {names[j]!r} is not numeric ({exc})", column=names[j]
            ) from None
        except Exception as exc:  # damaged pages
            raise PressureFileError(
                source, f"not a readable Parquet file ({type(exc).__name__}: {exc})",
                column=names[j],
            ) from None

    return read_table(source, names, get, units=units, columns=columns, channel=channel,
                      pressure_unit=pressure_unit, convention=convention,
                      angle_offset_deg=angle_offset_deg)
