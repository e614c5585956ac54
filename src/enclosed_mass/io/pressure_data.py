"""Measured cylinder pressure on a common crank-angle grid, and the reader error type."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from enclosed_mass.angles import CONVENTIONS, CYCLE_DEG

__all__ = ["PressureData", "PressureFileError"]

_CYCLE_RAD = np.deg2rad(CYCLE_DEG)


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


def _readonly(a: np.ndarray) -> np.ndarray:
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
        Absolute or relative cylinder pressure as read (not pegged).
    cycle_ids : ndarray [-], int, shape (n_cycles,)
        Cycle numbers as given by the source (unique).
    source : str
        File name the data came from.
    convention : str
        Angle convention of the source file, one of :data:`~enclosed_mass.angles.CONVENTIONS`
        (``theta`` is always internal).

    Raises
    ------
    PressureFileError
        Shape mismatch, non-finite values (naming cycle and angle), theta not
        strictly increasing or longer than one cycle, duplicate cycle ids, unknown
        convention.
    """

    theta: np.ndarray
    pressure: np.ndarray
    cycle_ids: np.ndarray
    source: str = "<memory>"
    convention: str = "tdc0"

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
        d = np.diff(theta)
        if np.any(d <= 0):
            i = int(np.argmax(d <= 0)) + 1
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
        bad = ~np.isfinite(pressure)
        if bad.any():
            c, j = (int(k) for k in np.argwhere(bad)[0])
            raise PressureFileError(
                src,
                f"pressure of cycle {ids[c]} at {np.rad2deg(theta[j]):.6g} deg (internal "
                f"tdc0 angle) is {pressure[c, j]}; expected finite values",
            )
        object.__setattr__(self, "theta", _readonly(theta))
        object.__setattr__(self, "pressure", _readonly(pressure))
        object.__setattr__(self, "cycle_ids", _readonly(ids))
        object.__setattr__(self, "source", str(src))

    @property
    def n_cycles(self) -> int:
        """Number of cycles [-]."""
        return int(self.pressure.shape[0])

    @property
    def n_samples(self) -> int:
        """Number of crank-angle samples per cycle [-]."""
        return int(self.theta.size)

    @property
    def resolution(self) -> float:
        """Median crank-angle step [rad] (equal to the step on a uniform grid)."""
        return float(np.median(np.diff(self.theta)))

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
