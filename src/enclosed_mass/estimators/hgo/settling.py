r"""Per-cycle reduction of the observer: the settling rule, the settled mean and spread.

One compiled implementation of each rule (:func:`settled_start`, :func:`settled_mean_std`,
:func:`reduce_settled`) serves the batch reduction (:func:`reduce_cycles`), the streaming
observer and the Python helper :func:`settled_start_index`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit, prange

from ...models.reduced_model import observer_temperature_mass
from .kernel import FLAG_BAD_INPUT, FLAG_DIVERGED, FLAG_IMPLAUSIBLE, FLAG_OK

__all__ = ["settled_start_index", "settled_start", "settled_mean_std", "reduce_settled", "CycleReduction",
           "reduce_cycles"]


@njit(cache=True)
def settled_start(mass, band):
    r"""The settling rule: first index from which the per-sample mass stays valid (finite)
    and within ``band`` of its own final value.

    .. math:: k = \min\{k : |\hat m_j - \hat m_{n-1}| \le \text{band}\,|\hat m_{n-1}|
              \text{ and } \hat m_j \text{ finite } \forall j \ge k\}

    Parameters
    ----------
    mass : float64[n] [kg]
        Per-sample estimate over the window, NaN where a sample is not usable.
    band : float [-]
        Relative settling band (0.01 = 1 %).

    Returns
    -------
    int
        Index into ``mass``; ``n`` when the last sample is not valid (never settled).
    """
    n = mass.shape[0]
    if n == 0 or not np.isfinite(mass[n - 1]):
        return n
    final = mass[n - 1]
    tol = band * abs(final)
    for j in range(n - 1, -1, -1):
        if not np.isfinite(mass[j]) or abs(mass[j] - final) > tol:
            return j + 1
    return 0


def settled_start_index(mass, band=0.01, valid=None):
    r"""Python entry to :func:`settled_start`: the index from which ``mass`` stays within
    ``band`` of its own final value (not of a true value).

    Parameters
    ----------
    mass : array (n,) [kg]
        Per-sample estimate over the window.
    band : float [-]
        Relative settling band (0.01 = 1 %).
    valid : array (n,) of bool or None
        Usable samples (default: finite ``mass``).

    Returns
    -------
    int
        Index into ``mass``; ``n`` when the last sample is not valid (never settled).
    """
    mass = np.array(mass, dtype=float)
    if valid is not None:
        mass[~np.asarray(valid, bool)] = np.nan
    return int(settled_start(mass, float(band)))


@njit(cache=True)
def settled_mean_std(mass, start):
    """Mean and standard deviation [kg] of ``mass[start:]`` (two passes, no allocation)."""
    n = mass.shape[0]
    cnt = n - start
    total = 0.0
    for j in range(start, n):
        total += mass[j]
    mean = total / cnt
    ss = 0.0
    for j in range(start, n):
        d = mass[j] - mean
        ss += d * d
    return mean, math.sqrt(ss / cnt)


# Codes of the per-cycle reduction
R_OK, R_BAD_INPUT, R_DIVERGED, R_NEVER_SETTLED, R_SHORT_SPAN = 0, 1, 2, 3, 4


@njit(cache=True)
def reduce_settled(mass, theta, band, min_settled):
    """Per-cycle estimate from the per-sample mass (NaN where unusable) of a cycle that did
    not stop: (code R_OK / R_NEVER_SETTLED / R_SHORT_SPAN, settled index, mean [kg],
    spread [kg]); mean and spread are NaN unless R_OK. ``theta`` [rad], ``min_settled`` [rad]."""
    n = mass.shape[0]
    k = settled_start(mass, band)
    if k >= n:
        return R_NEVER_SETTLED, k, np.nan, np.nan
    if theta[n - 1] - theta[k] < min_settled - 1e-12:
        return R_SHORT_SPAN, k, np.nan, np.nan
    mean, std = settled_mean_std(mass, k)
    return R_OK, k, mean, std


class CycleReduction(NamedTuple):
    """Per-cycle output of :func:`reduce_cycles`, arrays (cycles,) written in place.

    Attributes
    ----------
    code : int8, ``R_*``
    where : int64, index of the first bad-input / diverged flag
    n_implausible : int64, implausible samples
    k_settled : int64, settled index
    final_mass : float64 [kg]
    mean, std : float64 [kg], of the settled part
    """

    code: np.ndarray
    where: np.ndarray
    n_implausible: np.ndarray
    k_settled: np.ndarray
    final_mass: np.ndarray
    mean: np.ndarray
    std: np.ndarray


@njit(cache=True)
def _has_bad_pressure(pw_c):
    """Whether a window pressure is non-finite or non-positive."""
    for j in range(pw_c.shape[0]):
        if not (np.isfinite(pw_c[j]) and pw_c[j] > 0.0):
            return True
    return False


@njit(cache=True)
def _reduce_cycle(c, pw, bad_q, states, z2_scale, volume, r, band, theta, min_settled, out):
    """Row ``c`` of :func:`reduce_cycles`."""
    z1, z2, flag = states
    code, where, n_implausible, k_settled, final_mass, mean, std = out
    n = flag.shape[1]
    n_implausible[c] = 0
    k_settled[c] = n
    final_mass[c] = np.nan
    mean[c] = np.nan
    std[c] = np.nan
    if bad_q[c] or _has_bad_pressure(pw[c]):
        code[c] = R_BAD_INPUT
        where[c] = 0
        for j in range(n):
            if flag[c, j] == FLAG_BAD_INPUT:
                where[c] = j
                break
        return
    kd = -1
    ni = 0
    for j in range(n):
        f = flag[c, j]
        if f == FLAG_DIVERGED:
            kd = j
            break
        ni += f == FLAG_IMPLAUSIBLE
    if kd >= 0:
        code[c] = R_DIVERGED
        where[c] = kd
        return
    n_implausible[c] = ni
    m = np.empty(n)
    for j in range(n):
        if flag[c, j] != FLAG_OK:
            m[j] = np.nan
        else:
            _, m[j] = observer_temperature_mass(z1[c, j], z2[c, j], z2_scale[j], volume[j], r)
    final_mass[c] = m[n - 1]
    code[c], k_settled[c], mean[c], std[c] = reduce_settled(m, theta, band, min_settled)


@njit(cache=True, parallel=True)
def reduce_cycles(pw, bad_q, states, z2_scale, volume, r, band, theta, min_settled, out):
    """Per row ``c``: status, settled index, mean and spread of the settled part, from the
    observer states (:class:`~.kernel.ObserverOutput` [cycles, n]) into ``out``
    (:class:`CycleReduction`), without per-sample temperature/mass arrays or Python work per
    cycle. ``pw`` [Pa] is the window's pressure (bad-input test), ``bad_q`` a non-finite
    heat-release rate per row; ``z2_scale`` [1/(s K)] and ``volume`` [m3] on the window,
    ``r`` [J/(kg K)], ``band`` [-], ``theta`` and ``min_settled`` [rad]."""
    # each row written by a serial function: numba 0.68 drops a parfor's own writes to the
    # arrays of a tuple argument
    for c in prange(pw.shape[0]):
        _reduce_cycle(c, pw, bad_q, states, z2_scale, volume, r, band, theta, min_settled, out)
