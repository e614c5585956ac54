r"""Per-cycle reduction of the observer: the settling rule, the settled mean and spread.

One compiled implementation of each rule (:func:`settled_start`, :func:`settled_mean_std`,
:func:`reduce_settled`) serves the batch reduction (:func:`reduce_cycles`), the streaming
observer and the Python helper :func:`settled_start_index`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ...models.reduced_model import observer_temperature_mass
from .kernel import FLAG_BAD_INPUT, FLAG_DIVERGED, FLAG_IMPLAUSIBLE, FLAG_OK

__all__ = ["settled_start_index", "settled_start", "settled_mean_std", "reduce_settled", "reduce_cycles"]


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


@njit(cache=True, parallel=True)
def reduce_cycles(pw, bad_q, z1, z2, flag, z2_scale, volume, r, band, theta, min_settled,
                  code, where, n_implausible, k_settled, final_mass, mean, std):
    """Per row ``c``: status, settled index, mean and spread of the settled part, from the
    observer states, without per-sample temperature/mass arrays or Python work per cycle.
    ``pw`` [Pa] is the window's pressure (bad-input test), ``bad_q`` a non-finite
    heat-release rate per row. Outputs: ``code`` (``R_*``), ``where`` (index of the first
    bad-input / diverged flag), ``n_implausible``, ``k_settled``, ``final_mass`` [kg],
    ``mean`` and ``std`` [kg] of the settled part."""
    nc, n = flag.shape
    for c in prange(nc):
        n_implausible[c] = 0
        k_settled[c] = n
        final_mass[c] = np.nan
        mean[c] = np.nan
        std[c] = np.nan
        bad = bad_q[c]
        if not bad:
            for j in range(n):
                if not (np.isfinite(pw[c, j]) and pw[c, j] > 0.0):
                    bad = True
                    break
        if bad:
            code[c] = R_BAD_INPUT
            where[c] = 0
            for j in range(n):
                if flag[c, j] == FLAG_BAD_INPUT:
                    where[c] = j
                    break
            continue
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
            continue
        n_implausible[c] = ni
        m = np.empty(n)
        for j in range(n):
            if flag[c, j] != FLAG_OK:
                m[j] = np.nan
            else:
                _, m[j] = observer_temperature_mass(z1[c, j], z2[c, j], z2_scale[j], volume[j], r)
        final_mass[c] = m[n - 1]
        code[c], k_settled[c], mean[c], std[c] = reduce_settled(m, theta, band, min_settled)
