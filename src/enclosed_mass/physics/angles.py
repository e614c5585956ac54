"""Crank-angle conventions: conversion between file angles [deg] and internal theta [rad].

Internal convention (``"tdc0"``): crank angle ``theta`` [rad] with firing top dead centre
(TDC) at 0, one four-stroke cycle spanning -2*pi..2*pi (-360..360 deg, the indicating
convention). Gas-exchange TDC is at +-2*pi, intake BDC at -pi, expansion BDC at +pi.
A measured 720 deg window need not be centred: a file recorded from -180 to 540 deg keeps
those angles (theta = -pi..3*pi); nothing is wrapped.

The paper convention (``"paper"``) counts 0..720 deg with firing TDC at 360 deg, so
``theta_tdc0 = angle_paper - 360 deg``.

Conventions are never guessed. :func:`check_convention` only rejects angles that are
clearly inconsistent with the stated convention.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "CONVENTIONS",
    "CYCLE_DEG",
    "RAD_PER_DEG",
    "DEG_PER_RAD",
    "to_internal",
    "from_internal",
    "check_convention",
]

CONVENTIONS = ("tdc0", "paper")

CYCLE_DEG = 720.0
"""Length of one four-stroke cycle [deg]."""

RAD_PER_DEG = math.pi / 180.0
"""Radians per degree: ``angle_deg * RAD_PER_DEG`` is the angle in rad."""
DEG_PER_RAD = 180.0 / math.pi
"""Degrees per radian: ``theta * DEG_PER_RAD`` is the angle in deg."""

# Firing-TDC position [deg] in each convention.
_TDC_DEG = {"tdc0": 0.0, "paper": 360.0}

# Slack [deg] on the plausibility limits of check_convention: encoders and exports
# often start a little before their nominal first angle.
_SLACK_DEG = 1.0
_TDC0_MAX_NONNEGATIVE_DEG = 365.0


def _tdc_deg(convention: str) -> float:
    try:
        return _TDC_DEG[convention]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown angle convention {convention!r}; expected one of {CONVENTIONS}: "
            "'tdc0' (firing TDC at 0 deg, cycle -360..360) or "
            "'paper' (firing TDC at 360 deg, cycle 0..720)"
        ) from None


def to_internal(angle_deg, convention: str):
    """Convert crank angles from a file convention to the internal theta.

    Parameters
    ----------
    angle_deg : float or array [deg]
        Crank angle in ``convention``.
    convention : str
        One of :data:`CONVENTIONS`.

    Returns
    -------
    float or ndarray [rad]
        theta with firing TDC at 0 (``"tdc0"``).

    Raises
    ------
    ValueError
        Unknown convention.
    """
    tdc = _tdc_deg(convention)
    return np.deg2rad(np.asarray(angle_deg, dtype=float) - tdc)


def from_internal(theta_rad, convention: str):
    """Convert internal theta to crank angles in a file convention.

    Parameters
    ----------
    theta_rad : float or array [rad]
        Crank angle with firing TDC at 0.
    convention : str
        One of :data:`CONVENTIONS`.

    Returns
    -------
    float or ndarray [deg]
        Crank angle in ``convention``.

    Raises
    ------
    ValueError
        Unknown convention.
    """
    tdc = _tdc_deg(convention)
    return np.rad2deg(np.asarray(theta_rad, dtype=float)) + tdc


def check_convention(angle_deg, convention: str) -> None:
    """Reject crank angles that clearly contradict the stated convention.

    The check is deliberately simple; it catches the usual mistake of reading a
    0..720 file as ``"tdc0"`` or a -360..360 file as ``"paper"``:

    - ``"paper"``: any angle below -1 deg is inconsistent (paper angles are
      non-negative; consecutive cycles continue past 720).
    - ``"tdc0"``: all angles at or above -1 deg *and* some angle above 365 deg is
      inconsistent (that is what a 0..720 paper window looks like). A tdc0 window that
      is merely shifted (e.g. -180..540) or consecutive cycles (-360..1080) contain
      negative angles and pass.

    A tdc0 window that starts at or after firing TDC and extends beyond 365 deg
    (e.g. 0..720 with TDC at 0) is therefore rejected; shift such data before reading.
    Angles consistent with both conventions (e.g. 100..300) pass silently: the
    convention must still be stated correctly by the caller.

    Parameters
    ----------
    angle_deg : array [deg]
        Crank angles as found in the file, any number of cycles.
    convention : str
        One of :data:`CONVENTIONS`.

    Raises
    ------
    ValueError
        Unknown convention, non-finite or empty angles, or angles inconsistent with
        ``convention``; the message says which convention would fit.
    """
    _tdc_deg(convention)
    a = np.asarray(angle_deg, dtype=float).ravel()
    if a.size == 0:
        raise ValueError("no crank angles to check")
    if not np.all(np.isfinite(a)):
        raise ValueError("crank angles contain NaN or inf")
    lo, hi = float(a.min()), float(a.max())
    if convention == "paper" and lo < -_SLACK_DEG:
        raise ValueError(
            f"crank angles reach {lo:g} deg, impossible in the 'paper' convention "
            "(0..720 deg, firing TDC at 360); negative angles suggest 'tdc0' "
            "(firing TDC at 0)"
        )
    if convention == "tdc0" and lo >= -_SLACK_DEG and hi > _TDC0_MAX_NONNEGATIVE_DEG:
        raise ValueError(
            f"crank angles span {lo:g}..{hi:g} deg with none negative, which looks like "
            "the 'paper' convention (0..720 deg, firing TDC at 360), not 'tdc0' "
            "(firing TDC at 0, cycle -360..360); pass convention='paper' if so"
        )
