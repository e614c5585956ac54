"""Format ``"hdf5"``: HDF5 files and MATLAB v7.3 ``.mat`` files through the optional dependency h5py.

``pip install 'enclosed-mass[hdf5]'``. Two layouts:

- **arrays** (MATLAB v7.3, and HDF5 written like it): numeric datasets anywhere in the
  file, named by their path (``run1/pcyl``), picked and laid out by the rules of the
  ``matlab`` format (:func:`enclosed_mass.io.matlab.pressure_from_variables`): an angle
  vector [deg] with a pressure vector or matrix (one column or row per cycle).
  MATLAB v7.3 stores arrays transposed; they are read back in MATLAB's orientation. A
  ``unit``/``units`` attribute of the pressure dataset states its unit. A 1D dataset
  recognised as the cycle number, of the angle's length, makes the three a long table
  (as ``csv-long``);
- **table**: a compound dataset (named fields, e.g. written from a NumPy record array)
  is a long table as in ``csv-long``, its fields the columns; with several such
  datasets, ``channel="PATH:COLUMN"`` picks one.
"""

from __future__ import annotations

import numpy as np

from enclosed_mass.io import _common as c
from enclosed_mass.io._docstrings import fill_doc
from enclosed_mass.io.columns import CYCLE_KEYS, parse_columns, split_name
from enclosed_mass.io.long_table import pick_table, read_table
from enclosed_mass.io.matlab import pressure_from_variables
from enclosed_mass.io.pressure_data import PressureData, PressureFileError

__all__ = ["read_hdf5"]


def _attr_text(v):
    if isinstance(v, bytes):
        return v.decode("utf-8", "replace")
    if isinstance(v, np.ndarray) and v.dtype.kind in "US" and v.size == 1:
        return _attr_text(v.ravel()[0])
    if isinstance(v, np.ndarray) and v.dtype.kind in "iu" and v.ndim <= 2:
        return "".join(chr(int(x)) for x in v.ravel())  # MATLAB char array
    return str(v)


@fill_doc
def read_hdf5(path, *, convention="tdc0", pressure_unit=None, channel=None,
              angle_variable=None, columns=None, angle_offset_deg=None) -> PressureData:
    """Read crank angle and cylinder pressure from an HDF5 or MATLAB v7.3 file.

    Parameters
    ----------
    %(file_parameters)s
    channel : str, optional
        Pressure dataset path (arrays), or ``"TABLE:COLUMN"`` / a column name (tables).
    angle_variable : str, optional
        Crank-angle dataset path [deg] (arrays).
    %(columns)s
    %(angle_offset)s

    %(returns)s

    %(raises)s
        h5py missing (naming the pip install), unreadable file, datasets not found
        (listing those present), and everything the ``matlab`` or ``csv-long`` rules
        refuse.
        %(cycle_problems)s
    """
    source, head = c.read_head(path)
    h5py = c.optional_import("hdf5", source)
    c.check_convention_arg(source, convention)
    matlab = head.startswith(b"MATLAB")
    del head
    arrays, tables, units = {}, {}, {}
    try:
        with h5py.File(str(path), "r") as f:
            matlab = matlab or any(
                "MATLAB_class" in obj.attrs for obj in f.values() if isinstance(obj, h5py.Dataset)
            )

            def visit(name, obj):
                if not isinstance(obj, h5py.Dataset) or name.startswith("#"):
                    return
                if obj.dtype.names:
                    tables[name] = obj[()]
                elif obj.dtype.kind in "iuf" and obj.size > 0:
                    a = obj[()]
                    arrays[name] = np.asarray(a.T if matlab else a)
                    for key in ("unit", "units"):
                        if key in obj.attrs:
                            units[name] = _attr_text(obj.attrs[key]).strip()

            f.visititems(visit)
    except PressureFileError:
        raise
    except Exception as exc:  # h5py raises many types for corrupt input
        raise PressureFileError(
            source, f"not a readable HDF5 file ({type(exc).__name__}: {exc})"
        ) from None
    if tables and (not arrays or "cycle" in parse_columns(columns, source)):
        return _read_compound(source, tables, channel, columns, pressure_unit, convention,
                              angle_offset_deg)
    cyc = [k for k, v in arrays.items()
           if v.squeeze().ndim == 1 and split_name(k.rsplit("/", 1)[-1])[0] in CYCLE_KEYS]
    if len(cyc) == 1 and angle_variable is None:
        return _read_long_arrays(source, arrays, units, cyc[0], channel, columns,
                                 pressure_unit, convention, angle_offset_deg)
    return pressure_from_variables(source, arrays, convention=convention,
                                   pressure_unit=pressure_unit, channel=channel,
                                   angle_variable=angle_variable, columns=columns, units=units,
                                   angle_offset_deg=angle_offset_deg)


def _read_compound(source, tables, channel, columns, pressure_unit, convention,
                   angle_offset_deg):
    specs = {name: (list(t.dtype.names), None) for name, t in tables.items()}
    name, col = pick_table(source, specs, "table", channel, columns)
    t = tables[name]
    names = specs[name][0]
    return read_table(source, names, lambda j: t[names[j]], columns=columns, channel=col,
                      pressure_unit=pressure_unit, convention=convention,
                      notes=(f"read table {name!r}",), angle_offset_deg=angle_offset_deg)


def _read_long_arrays(source, arrays, units, cycle_name, channel, columns, pressure_unit,
                      convention, angle_offset_deg):
    """1D datasets of one length, one of them the cycle number: a long table."""
    n = arrays[cycle_name].size
    keys = [k for k, v in arrays.items() if v.squeeze().ndim == 1 and v.size == n]
    base = [k.rsplit("/", 1)[-1] for k in keys]
    names = base if len(set(base)) == len(base) else keys
    return read_table(source, names, lambda j: arrays[keys[j]].ravel(),
                      units=[units.get(k) for k in keys], columns=columns, channel=channel,
                      pressure_unit=pressure_unit, convention=convention,
                      angle_offset_deg=angle_offset_deg)
