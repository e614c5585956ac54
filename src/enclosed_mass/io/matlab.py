"""Format ``"matlab"``: MATLAB ``.mat`` files (v4 to v7.2) through :func:`scipy.io.loadmat`.

MATLAB v7.3 files are HDF5: they are read by :func:`enclosed_mass.io.hdf5.read_hdf5`
(optional dependency h5py), with the same variable rules.

Two top-level numeric variables are used:

- crank angle [deg]: ``angle_variable`` (or ``columns="angle=NAME"``) if given, else
  the first present of :data:`ANGLE_NAMES` (case-insensitive), else the only one whose
  name :mod:`enclosed_mass.io.columns` recognises; a unit in its name (``CA_rad``,
  ``angle [rad]``) or, in HDF5, its ``unit`` attribute states deg or rad;
- pressure: ``channel`` (or ``columns="pressure=NAME"``) if given, else the first
  present of :data:`PRESSURE_NAMES`, else the only recognised one. A unit in its name
  (``_bar``, ``[kPa]``) states the unit.

Layouts: angle (n,) with pressure (n,) or (n, n_cycles) (one column per cycle, the
MATLAB habit) or (n_cycles, n); a square pressure matrix is read as columns = cycles.
Angle and pressure both of length n with angles spanning several cycles are split into
720 deg windows as in ``csv-long``. A 2D angle array must repeat one grid.
"""

from __future__ import annotations

import numpy as np

from enclosed_mass.io import _common as c
from enclosed_mass.io._docstrings import fill_doc
from enclosed_mass.io.columns import (
    ANGLE_KEYS,
    PRESSURE_KEYS,
    angle_factor_of,
    parse_columns,
    pressure_unit_of,
    split_name,
)
from enclosed_mass.io.pressure_data import PressureData, PressureFileError, first_not_increasing

__all__ = ["read_matlab", "pressure_from_variables", "is_hdf5", "ANGLE_NAMES", "PRESSURE_NAMES"]

ANGLE_NAMES = (
    "crank_angle_deg",
    "crank_angle",
    "crankangle",
    "angle_deg",
    "angle",
    "theta_deg",
    "ca",
    "cad",
    "kw",
    "phi",
    "theta",
    "deg",
)
PRESSURE_NAMES = (
    "pressure_bar",
    "pressure_pa",
    "pressure_kpa",
    "pressure_mpa",
    "pressure",
    "cylinder_pressure",
    "p_cyl",
    "pcyl",
    "pcylinder",
    "p",
)
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def _numeric(value) -> bool:
    return isinstance(value, np.ndarray) and value.dtype.kind in "iuf" and value.size > 0


def _pick(source, variables, requested, candidates, what):
    if requested is not None:
        if requested not in variables:
            raise PressureFileError(
                source, f"no numeric variable {requested!r}; numeric variables: {sorted(variables)}"
            )
        return requested
    lower = {k.rsplit("/", 1)[-1].lower(): k for k in variables}
    for name in candidates:
        if name in lower:
            return lower[name]
    keys = ANGLE_KEYS if what == "crank-angle" else PRESSURE_KEYS
    found = []
    for k in variables:
        key, _ = split_name(k.rsplit("/", 1)[-1])
        if key in keys or (what == "pressure" and key.rstrip("0123456789") in keys):
            found.append(k)
    if len(found) == 1:
        return found[0]
    if found:
        raise PressureFileError(
            source,
            f"several {what} variables fit: {sorted(found)}; name one with "
            f"{'angle_variable' if what == 'crank-angle' else 'channel'}= (or columns=)",
        )
    raise PressureFileError(
        source,
        f"no {what} variable found among {sorted(variables)}; expected one of {list(candidates)} "
        f"or pass its name ({'angle_variable' if what == 'crank-angle' else 'channel'}=)",
    )


@fill_doc
def read_matlab(
    path, *, convention="tdc0", pressure_unit=None, channel=None, angle_variable=None,
    columns=None, angle_offset_deg=None,
) -> PressureData:
    """Read crank angle and cylinder pressure from a MATLAB ``.mat`` file.

    Parameters
    ----------
    %(file_parameters)s
    channel : str, optional
        Name of the pressure variable.
    angle_variable : str, optional
        Name of the crank-angle variable [deg].
    columns : dict or str, optional
        ``"angle=NAME,pressure=NAME"``: the same as ``angle_variable`` and ``channel``.
    %(angle_offset)s

    %(returns)s
        Cycle ids 1..N.

    %(raises)s
        Unreadable file (a v7.3 file without h5py: naming the pip install), variables
        not found (listing those present), shapes that do not match, non-finite angles,
        non-increasing angles, implausible median peak pressure (wrong unit).
        %(cycle_problems)s
    """
    import scipy.io

    source, head = c.read_head(path)
    c.check_convention_arg(source, convention)
    if is_hdf5(head):
        from enclosed_mass.io.hdf5 import read_hdf5

        return read_hdf5(path, convention=convention, pressure_unit=pressure_unit,
                         channel=channel, angle_variable=angle_variable, columns=columns,
                         angle_offset_deg=angle_offset_deg)
    del head
    try:
        raw_vars = scipy.io.loadmat(str(path), squeeze_me=False)
    except NotImplementedError:
        raise PressureFileError(
            source, "MATLAB v7.3 (HDF5) file without the HDF5 signature; save with -v7"
        ) from None
    except Exception as exc:  # scipy raises many types for corrupt input
        raise PressureFileError(
            source, f"not a readable MATLAB .mat file ({type(exc).__name__}: {exc})"
        ) from None
    variables = {k: v for k, v in raw_vars.items() if not k.startswith("__")}
    return pressure_from_variables(source, variables, convention=convention,
                                   pressure_unit=pressure_unit, channel=channel,
                                   angle_variable=angle_variable, columns=columns,
                                   angle_offset_deg=angle_offset_deg)


def is_hdf5(head: bytes) -> bool:
    """True when bytes of a file's start hold the HDF5 signature (at 0, 512, 1024, ...:
    a MATLAB v7.3 file has a 512-byte header before it)."""
    off = 0
    while off + 8 <= len(head):
        if head[off : off + 8] == HDF5_SIGNATURE:
            return True
        off = 512 if off == 0 else 2 * off
    return False


def pressure_from_variables(source, variables, *, convention="tdc0", pressure_unit=None,
                            channel=None, angle_variable=None, columns=None, units=None,
                            angle_offset_deg=None):
    """Crank angle and pressure arrays of named variables (the MATLAB layouts) as data.

    ``variables``: name -> array; ``units``: name -> unit stated by the file (e.g. an
    HDF5 attribute); ``angle_offset_deg`` [deg] is added to the angles. See the module
    docstring for the rules.
    """
    given = parse_columns(columns, source)
    if "cycle" in given:
        raise PressureFileError(
            source, "columns= names a cycle column, but these variables are arrays "
            "(one column or row per cycle); give angle= and pressure= only",
        )
    for role, current, flag in (("angle", angle_variable, "angle_variable"),
                                ("pressure", channel, "channel")):
        if role in given and current is not None and current != given[role]:
            raise PressureFileError(source, f"{flag}= and columns= name different {role} variables")
    angle_variable = given.get("angle", angle_variable)
    channel = given.get("pressure", channel)
    numeric = {k: v for k, v in variables.items() if _numeric(v)}
    if not numeric:
        raise PressureFileError(
            source, f"no numeric variables; variables present: {sorted(variables)}"
        )
    ka = _pick(source, numeric, angle_variable, ANGLE_NAMES, "crank-angle")
    kp = _pick(source, numeric, channel, PRESSURE_NAMES, "pressure")
    if ka == kp:
        raise PressureFileError(source, f"variable {ka!r} chosen as both crank angle and pressure")
    stated = (units or {}).get(kp) or split_name(kp.rsplit("/", 1)[-1])[1]
    if stated is not None:
        stated_unit = pressure_unit_of(str(stated))
        if stated_unit is None:
            raise PressureFileError(
                source, f"unit {stated!r} of pressure variable {kp!r} is not a pressure unit; "
                f"expected one of {', '.join(c.PRESSURE_UNITS)}", column=kp,
            )
        stated = stated_unit
    unit = c.resolve_unit(source, stated, pressure_unit, kp)
    # the angle's unit as the pressure's: a unit attribute, else the name (CA_rad)
    angle_unit = (units or {}).get(ka) or split_name(ka.rsplit("/", 1)[-1])[1]
    factor = 1.0 if angle_unit is None else angle_factor_of(angle_unit)
    if factor is None:
        raise PressureFileError(
            source, f"unit {angle_unit!r} of crank-angle variable {ka!r} is not an angle unit "
            "(deg or rad)", column=ka,
        )

    a = np.asarray(numeric[ka], dtype=float) * factor
    p = np.asarray(numeric[kp], dtype=float)
    for k, v in ((ka, a),):  # non-finite pressure is a problem of its cycle only
        bad = ~np.isfinite(v)
        if bad.any():
            idx = tuple(int(i) + 1 for i in np.argwhere(bad)[0])
            raise PressureFileError(
                source,
                f"element {idx} (1-based) is {v[tuple(i - 1 for i in idx)]}; "
                "expected finite values",
                column=k,
            )
    if a.ndim == 2 and 1 not in a.shape:
        # per-cycle angle matrix: accepted only if it repeats one grid
        if a.shape != p.shape:
            raise PressureFileError(
                source,
                f"2D angle variable of shape {a.shape} does not match pressure {p.shape}",
                column=ka,
            )
        if np.allclose(a, a[:, :1], rtol=0, atol=1e-9):
            a = a[:, 0]
        elif np.allclose(a, a[:1, :], rtol=0, atol=1e-9):
            a = a[0, :]
        else:
            raise PressureFileError(
                source, "2D angle variable does not repeat one grid in every cycle", column=ka
            )
    elif a.ndim <= 2:
        a = a.ravel()
    else:
        raise PressureFileError(
            source, f"angle variable has shape {a.shape}; expected a vector", column=ka
        )
    n = a.size
    if p.ndim == 2 and 1 in p.shape:
        p = p.ravel()
    acol = ka
    if p.ndim == 1:
        if p.size != n:
            raise PressureFileError(
                source, f"pressure has {p.size} samples but angle {ka!r} has {n}", column=kp
            )
        a, shifted = c.file_angles(source, a, convention, acol, angle_offset_deg)
        rows = list(range(1, n + 1))
        try:
            grid, cycles, present = c.split_continuous(source, a, p, rows, acol)
        except PressureFileError as exc:
            # rows are element numbers here
            raise PressureFileError(
                source, f"element {exc.row}: {exc.problem}", column=acol
            ) from None
    elif p.ndim == 2:
        if p.shape[0] == n:
            cycles = p.T
        elif p.shape[1] == n:
            cycles = p
        else:
            raise PressureFileError(
                source,
                f"pressure has shape {p.shape}, neither dimension matches the {n} angles of {ka!r}",
                column=kp,
            )
        grid = a
        present = None
        i = first_not_increasing(grid)
        if i is not None:
            raise PressureFileError(
                source,
                f"element {i + 1}: crank angle {grid[i]:.10g} deg does not increase from "
                f"{grid[i - 1]:.10g} deg; expected strictly increasing angles",
                column=acol,
            )
        grid, shifted = c.file_angles(source, grid, convention, acol, angle_offset_deg)
    else:
        raise PressureFileError(
            source, f"pressure has shape {p.shape}; expected 1D or 2D", column=kp
        )
    ids = np.arange(1, cycles.shape[0] + 1)
    return c.finish(
        source, grid, np.ascontiguousarray(cycles), unit, ids, convention, acol, kp,
        present=present, notes=shifted,
    )
