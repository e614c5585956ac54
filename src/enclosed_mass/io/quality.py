"""Per-cycle quality of measured pressure: which cycles cannot be trusted, and why.

One bad cycle must never cost the file: the readers keep every cycle and flag the bad
ones here, in words a user understands (``"NaN at -260 deg"``, ``"spike: 1e+06 bar at
12.3 deg"``, ``"dropout: peak 1.0 bar, median cycle 52 bar"``, ``"short cycle: 3400 of
3600 samples"``). The estimators give such a cycle the status ``bad_input`` with that
message; the other cycles are estimated as usual.
"""

from __future__ import annotations

import warnings

import numpy as np

__all__ = [
    "SPIKE_ABSOLUTE_BAR",
    "SPIKE_RELATIVE",
    "SPIKE_NOISE_MULTIPLE",
    "DROPOUT_RELATIVE",
    "MISSING_SAMPLE_PROBLEMS",
    "find_cycle_problems",
    "missing_samples_only",
]

SPIKE_ABSOLUTE_BAR = 300.0
"""A sample above this [bar] is a spike: no engine cylinder reaches it."""

SPIKE_RELATIVE = 0.25
SPIKE_NOISE_MULTIPLE = 30.0
"""A sample whose second difference exceeds both ``SPIKE_RELATIVE`` x the median cycle
peak and ``SPIKE_NOISE_MULTIPLE`` x the cycle's robust noise scale is a spike: a real
pressure trace does not jump by a quarter of its peak within one sample and back. The
jump also counts only where it is half that far from the median cycle at the same angle
(needs 3 or more cycles; the median cycle is that of up to 31 evenly spaced cycles), so
that a coarse grid's sharp peak is not taken for a spike."""

DROPOUT_RELATIVE = 0.1
"""A cycle whose peak is below this fraction of the median cycle peak is a dropout (a
misfire or motored cycle of a fired file stays well above it: its compression peak is
about a third of the fired peak or more)."""


def _fmt_angle(a: float) -> str:
    return f"{a:.4g} deg"


MISSING_SAMPLE_PROBLEMS = ("short cycle: ", "NaN at ", "inf at ", "-inf at ")
"""How the problems of :func:`find_cycle_problems` that only say samples are missing begin."""


def missing_samples_only(message: str) -> bool:
    """Whether a cycle's problem message (:func:`find_cycle_problems`) names missing samples
    only (a short cycle, non-finite samples): such a cycle can still be estimated where its
    window's samples are all there (the estimators check their window), unlike a spike or a
    dropout, which say the sensor's signal is not to be trusted."""
    parts = message.split("; ") if message else []
    return bool(parts) and all(p.startswith(MISSING_SAMPLE_PROBLEMS) for p in parts)


def find_cycle_problems(theta_deg, pressure, samples_present=None) -> tuple[str, ...]:
    """Problems of each cycle, as messages for the user (empty string: fine).

    Checks, in this order (all that apply are joined with ``"; "``):

    - short cycle: fewer samples than the common grid (the reader padded it with NaN),
      ``"short cycle: 3400 of 3600 samples"``;
    - non-finite samples (other than the padding), ``"NaN at -260 deg"`` (first one,
      with the count when there are several);
    - spike: a sample above :data:`SPIKE_ABSOLUTE_BAR`, or a one-sample jump far above
      the noise and the pressure scale (see :data:`SPIKE_RELATIVE`),
      ``"spike: 1e+06 bar at 12.3 deg"``;
    - dropout: a peak below :data:`DROPOUT_RELATIVE` x the median cycle peak,
      ``"dropout: peak 1.0 bar, median cycle 52 bar"``.

    Parameters
    ----------
    theta_deg : array [deg], shape (n_samples,)
        Crank angle of each sample as the user knows it (the file's convention).
    pressure : array [Pa], shape (n_cycles, n_samples)
        Pressure; NaN where a sample is missing.
    samples_present : array of int, shape (n_cycles,), optional
        Samples each cycle really has (the rest is NaN padding); default all.

    Returns
    -------
    tuple of str, length n_cycles
    """
    ang = np.asarray(theta_deg, dtype=float)
    p = np.asarray(pressure, dtype=float)
    n_cyc, n = p.shape
    msgs: list[list[str]] = [[] for _ in range(n_cyc)]
    if samples_present is not None:
        present = np.asarray(samples_present, dtype=np.int64)
        for c in np.flatnonzero(present < n):
            msgs[c].append(f"short cycle: {int(present[c])} of {n} samples")
    else:
        present = np.full(n_cyc, n, dtype=np.int64)
    # per-cycle scalars, computed in blocks of cycles so that temporaries stay small
    peak = np.full(n_cyc, np.nan)
    ipeak = np.zeros(n_cyc, dtype=np.int64)
    jump = np.zeros(n_cyc)
    ijump = np.zeros(n_cyc, dtype=np.int64)
    noise = np.zeros(n_cyc)
    med = _median_trace(p) if (n >= 3 and n_cyc >= 3) else None
    for a in range(0, n_cyc, _BLOCK):
        b = min(a + _BLOCK, n_cyc)
        blk = p[a:b]
        finite = np.isfinite(blk)
        for c in np.flatnonzero(~finite.all(axis=1)):
            _non_finite(msgs[a + c], blk[c], finite[c], present[a + c] < n, ang)
        with np.errstate(invalid="ignore", over="ignore"):
            filled = np.where(finite, blk, -np.inf)
            ip = np.argmax(filled, axis=1)
            pk = filled[np.arange(b - a), ip]
            peak[a:b] = np.where(np.isfinite(pk), pk, np.nan)
            ipeak[a:b] = ip
            del filled
            if med is not None:
                # one-sample jumps: far from both neighbours, from the noise and from
                # the median cycle at that angle (a coarse grid alone makes sharp peaks)
                d2 = np.zeros(blk.shape)
                d2[:, 1:-1] = np.abs(blk[:, 1:-1] - 0.5 * (blk[:, :-2] + blk[:, 2:]))
                np.minimum(d2, np.abs(blk - med) / 2, out=d2)
                d2[~np.isfinite(d2)] = 0.0
                d2 /= 1e5
                ij = np.argmax(d2, axis=1)
                jump[a:b] = d2[np.arange(b - a), ij]
                ijump[a:b] = ij
                # robust noise scale from every 4th sample: a median costs more than the rest
                noise[a:b] = 1.4826 * np.median(d2[:, ::4], axis=1)
                del d2
    peak_bar = peak / 1e5
    has = np.isfinite(peak_bar)
    median_peak = float(np.median(peak_bar[has])) if has.any() else np.nan
    for c in np.flatnonzero(has):
        if peak_bar[c] > SPIKE_ABSOLUTE_BAR:
            msgs[c].append(f"spike: {peak_bar[c]:.4g} bar at {_fmt_angle(ang[ipeak[c]])}")
            continue
        if not (np.isfinite(median_peak) and median_peak > 0):
            continue
        lim = max(SPIKE_RELATIVE * median_peak, SPIKE_NOISE_MULTIPLE * noise[c])
        if med is not None and jump[c] > lim:
            j = int(ijump[c])
            msgs[c].append(
                f"spike: {p[c, j] / 1e5:.4g} bar at {_fmt_angle(ang[j])} "
                f"(neighbours {p[c, j - 1] / 1e5:.4g}, {p[c, j + 1] / 1e5:.4g} bar)"
            )
            continue
        if n_cyc >= 2 and peak_bar[c] < DROPOUT_RELATIVE * median_peak:
            msgs[c].append(
                f"dropout: peak {peak_bar[c]:.3g} bar, median cycle {median_peak:.3g} bar"
            )
    return tuple("; ".join(m) for m in msgs)


_BLOCK = 32
_MEDIAN_CYCLES = 31


def cycle_peaks(pressure) -> np.ndarray:
    """Largest finite value of each cycle (NaN if none), in blocks of cycles.

    Parameters
    ----------
    pressure : array [Pa], shape (n_cycles, n_samples)

    Returns
    -------
    ndarray [Pa], shape (n_cycles,)
    """
    p = np.asarray(pressure, dtype=float)
    out = np.full(p.shape[0], np.nan)
    for a in range(0, p.shape[0], _BLOCK):
        blk = p[a : a + _BLOCK]
        with np.errstate(invalid="ignore", over="ignore"):
            filled = np.where(np.isfinite(blk), blk, -np.inf).max(axis=1)
        out[a : a + _BLOCK] = np.where(np.isfinite(filled), filled, np.nan)
    return out


def _median_trace(p):
    """Median over (up to 31 evenly spaced) cycles at each angle [Pa]; NaN ignored."""
    pick = np.unique(np.linspace(0, p.shape[0] - 1, _MEDIAN_CYCLES).round().astype(np.int64))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmedian(p[pick], axis=0)


def _non_finite(out, row, finite, padded, ang):
    bad = ~finite
    if padded:
        # padding is reported as a short cycle; NaN within the recorded part is not padding
        bad = bad & ~np.isnan(row)
        if not bad.any():
            return
    j = int(np.argmax(bad))
    v = row[j]
    what = "NaN" if np.isnan(v) else ("inf" if v > 0 else "-inf")
    k = int(bad.sum())
    more = f" ({k} samples)" if k > 1 else ""
    out.append(f"{what} at {_fmt_angle(ang[j])}{more}")
