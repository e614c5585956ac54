"""Measured cylinder pressure on a common crank-angle grid, and the reader error type."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from enclosed_mass.physics.angles import CONVENTIONS, CYCLE_DEG, from_internal
from enclosed_mass.io.quality import find_cycle_problems

__all__ = ["PressureData", "PressureFileError", "MIN_PLAUSIBLE_MAX_PA"]

MIN_PLAUSIBLE_MAX_PA = 1000.0
"""Pressure data whose largest magnitude is below this [Pa] cannot be Pa (1000 Pa =
0.01 bar): such numbers are bar or MPa passed where Pa are expected."""

_CYCLE_RAD = np.deg2rad(CYCLE_DEG)


def first_not_increasing(values) -> int | None:
    """Index of the first sample that does not exceed the one before it; None when strictly increasing."""
    d = np.diff(values)
    return int(np.argmax(d <= 0)) + 1 if np.any(d <= 0) else None


class PressureFileError(ValueError):
    """A pressure file (or pressure data) cannot be read or is not valid.

    The message names the file, the row (1-based line number in the file) and/or
    the column (1-based, with its name where known), and what was expected.

    Parameters
    ----------
    source : str
        File name (or other description of the data's origin).
    problem : str
        What is wrong and what was expected.
    row : int, optional
        1-based line number in the file.
    column : int or str, optional
        1-based column number or column/variable name.
    """

    def __init__(self, source, problem, *, row=None, column=None):
        self.source = str(source)
        self.problem = str(problem)
        self.row = row
        self.column = column
        where = [self.source]
        if row is not None:
            where.append(f"row {row}")
        if column is not None:
            where.append(f"column {column}")
        super().__init__(", ".join(where) + ": " + self.problem)

    def __reduce__(self):
        # keyword-only arguments would break default exception pickling
        return (_rebuild_error, (self.source, self.problem, self.row, self.column))


def _rebuild_error(source, problem, row, column):
    return PressureFileError(source, problem, row=row, column=column)


def _max_finite_magnitude(p, block=64):
    """Largest finite |p| (None if none), in blocks of cycles: no payload-sized copy."""
    top = None
    for a in range(0, p.shape[0], block):
        blk = np.abs(p[a : a + block])
        blk[~np.isfinite(blk)] = np.nan
        if np.isnan(blk).all():
            continue
        m = float(np.nanmax(blk))
        top = m if top is None else max(top, m)
    return top


def _readonly(a: np.ndarray) -> np.ndarray:
    # an array nobody can write to already (a reader's own) is kept: no copy of the payload
    if isinstance(a, np.ndarray) and not a.flags.writeable and a.base is None:
        return a
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class PressureData:
    """Cylinder pressure of several cycles on one common crank-angle grid.

    Arrays are copied and made read-only on construction; equality is identity
    (compare arrays explicitly).

    Attributes
    ----------
    theta : ndarray [rad], shape (n_samples,)
        Crank angle, internal convention (firing TDC at 0), strictly increasing,
        spanning at most one 720 deg cycle. A shifted window (e.g. -pi..3*pi) is
        kept as recorded.
    pressure : ndarray [Pa], shape (n_cycles, n_samples)
        Absolute or relative cylinder pressure as read (not pegged). May hold NaN or
        inf in bad cycles (see ``cycle_problems``); a short cycle is NaN-padded.
    cycle_ids : ndarray [-], int, shape (n_cycles,)
        Cycle numbers as given by the source (unique).
    source : str
        File name the data came from.
    convention : str
        Angle convention of the source file, one of :data:`~enclosed_mass.physics.angles.CONVENTIONS`
        (``theta`` is always internal).
    cycle_problems : tuple of str, length n_cycles
        Per cycle, what is wrong with it in user words, or ``""`` if nothing is:
        ``"NaN at -260 deg"``, ``"spike: 1e+06 bar at 12.3 deg"``, ``"dropout: peak
        1.0 bar, median cycle 52 bar"``, ``"short cycle: 3400 of 3600 samples"`` (see
        :func:`enclosed_mass.io.quality.find_cycle_problems`). Computed on construction
        when not given or not of length n_cycles (a copy with other cycles; use
        :meth:`subset` to keep the reader's messages); angles in the messages are in
        ``convention``. A cycle with a
        problem must not be estimated (status ``bad_input`` with this message); the
        others are unaffected.
    source_unit : str or None
        Pressure unit the source stated or was read with (``"bar"``, ...), for
        messages; None when unknown (data built in memory).
    notes : tuple of str
        What the reader skipped or took from the file besides the data, in user words
        (e.g. ``"skipped 3 metadata lines above the header: 'Date: ...'"``).

    Raises
    ------
    PressureFileError
        Shape mismatch, theta not finite, not strictly increasing or longer than one
        cycle, duplicate cycle ids, unknown convention, pressure whose magnitude never
        reaches 1000 Pa (bar or MPa passed as Pa). Non-finite pressure is not an error: it is a problem of its cycle.
    """

    theta: np.ndarray
    pressure: np.ndarray
    cycle_ids: np.ndarray
    source: str = "<memory>"
    convention: str = "tdc0"
    cycle_problems: tuple | None = None
    source_unit: str | None = None
    notes: tuple = ()

    def __post_init__(self):
        src = self.source
        theta = np.asarray(self.theta, dtype=float)
        pressure = np.asarray(self.pressure, dtype=float)
        ids = np.asarray(self.cycle_ids)
        if self.convention not in CONVENTIONS:
            raise PressureFileError(
                src, f"unknown angle convention {self.convention!r}; expected one of {CONVENTIONS}"
            )
        if theta.ndim != 1 or theta.size < 2:
            raise PressureFileError(
                src, f"theta must be 1D with at least 2 samples, got shape {theta.shape}"
            )
        if pressure.ndim != 2 or pressure.shape[1] != theta.size or pressure.shape[0] < 1:
            raise PressureFileError(
                src,
                f"pressure must have shape (n_cycles, {theta.size}) to match theta, "
                f"got {pressure.shape}",
            )
        if ids.shape != (pressure.shape[0],):
            raise PressureFileError(
                src, f"cycle_ids must have shape ({pressure.shape[0]},), got {ids.shape}"
            )
        if ids.dtype.kind not in "iu":
            if (
                ids.dtype.kind != "f"
                or not np.all(np.isfinite(ids))
                or np.any(ids != np.round(ids))
            ):
                raise PressureFileError(src, f"cycle_ids must be integers, got {ids.dtype}")
        ids = ids.astype(np.int64)
        if np.unique(ids).size != ids.size:
            raise PressureFileError(
                src, "cycle_ids contain duplicates; expected unique cycle numbers"
            )
        bad = ~np.isfinite(theta)
        if bad.any():
            i = int(np.argmax(bad))
            raise PressureFileError(src, f"theta[{i}] is {theta[i]}; expected finite angles")
        i = first_not_increasing(theta)
        if i is not None:
            raise PressureFileError(
                src,
                f"theta not strictly increasing at sample {i}: "
                f"{np.rad2deg(theta[i - 1]):.6g} deg then {np.rad2deg(theta[i]):.6g} deg",
            )
        if theta[-1] - theta[0] > _CYCLE_RAD * (1 + 1e-9):
            raise PressureFileError(
                src,
                f"theta spans {np.rad2deg(theta[-1] - theta[0]):.6g} deg; expected at most "
                f"one {CYCLE_DEG:g} deg cycle (split multi-cycle data first)",
            )
        problems = self.cycle_problems
        if problems is not None:
            problems = tuple(str(m) for m in problems)
        if problems is None or len(problems) != pressure.shape[0]:
            # not given, or stale (a copy with other cycles): found again from the data
            problems = find_cycle_problems(from_internal(theta, self.convention), pressure)
        top = _max_finite_magnitude(pressure)
        if top is not None:
            if top < MIN_PLAUSIBLE_MAX_PA:
                raise PressureFileError(
                    src,
                    f"pressure never exceeds {top:.4g} Pa in magnitude, far below any cylinder "
                    f"pressure; pressure must be in Pa (a value of {top:.4g} looks like bar or "
                    "MPa: multiply by 1e5 or 1e6)",
                )
        object.__setattr__(self, "cycle_problems", problems)
        object.__setattr__(self, "theta", _readonly(theta))
        object.__setattr__(self, "pressure", _readonly(pressure))
        object.__setattr__(self, "cycle_ids", _readonly(ids))
        object.__setattr__(self, "source", str(src))
        object.__setattr__(self, "notes", tuple(str(n) for n in self.notes))

    @property
    def n_cycles(self) -> int:
        """Number of cycles [-]."""
        return int(self.pressure.shape[0])

    @property
    def n_samples(self) -> int:
        """Number of crank-angle samples per cycle [-]."""
        return int(self.theta.size)

    @property
    def good_cycles(self) -> np.ndarray:
        """Boolean mask [-], shape (n_cycles,): cycles without a problem."""
        return np.array([not m for m in self.cycle_problems], dtype=bool)

    @property
    def resolution(self) -> float:
        """Median crank-angle step [rad] (equal to the step on a uniform grid)."""
        return float(np.median(np.diff(self.theta)))

    def subset(self, index) -> "PressureData":
        """The same data with only some cycles, their ids and problems kept.

        Parameters
        ----------
        index : slice, int array or bool mask
            Positions of the cycles to keep.

        Returns
        -------
        PressureData
        """
        pos = np.arange(self.n_cycles)[index]
        pos = np.atleast_1d(pos)
        return PressureData(
            theta=self.theta,
            pressure=self.pressure[pos],
            cycle_ids=self.cycle_ids[pos],
            source=self.source,
            convention=self.convention,
            cycle_problems=tuple(self.cycle_problems[int(k)] for k in pos),
            source_unit=self.source_unit,
            notes=self.notes,
        )

    def cycle(self, i: int) -> np.ndarray:
        """Pressure trace of the ``i``-th cycle (position, not cycle id).

        Parameters
        ----------
        i : int
            Position 0..n_cycles-1 (negative counts from the end).

        Returns
        -------
        ndarray [Pa], shape (n_samples,)
            Read-only view on ``pressure[i]``.

        Raises
        ------
        IndexError
            ``i`` out of range.
        """
        if not -self.n_cycles <= i < self.n_cycles:
            raise IndexError(f"cycle index {i} out of range for {self.n_cycles} cycles")
        return self.pressure[i]
