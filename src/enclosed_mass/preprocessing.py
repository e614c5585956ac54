"""Conditioning of measured cylinder pressure: cycle splitting, resampling, pegging,
phase correction, filtering and loss-angle estimation.

Pure functions on arrays. Angles are internal crank angles ``theta`` [rad] with firing
TDC at 0 (see :mod:`enclosed_mass.physics.angles`); pressures are [Pa]; volumes [m3] are passed
in by the caller (e.g. from :func:`enclosed_mass.physics.geometry.volume`).

Where a function accepts several cycles, ``pressure`` has shape ``(..., n_samples)``
(typically ``(n_cycles, n_samples)``) on the common grid ``theta`` of shape
``(n_samples,)``, and per-cycle results have shape ``pressure.shape[:-1]``.
"""

from __future__ import annotations

import math

import numpy as np

from .physics import polytropic
from .physics.angles import RAD_PER_DEG

__all__ = [
    "CycleSplitError",
    "split_cycles",
    "resample",
    "peg_to_intake",
    "peg_polytropic",
    "shift_phase",
    "zero_phase_filter",
    "loss_angle_from_motored",
]

_CYCLE = 4.0 * np.pi
# Angle grids of two cycles are the same if they agree to this [rad] (about 6e-5 deg):
# far below any encoder resolution, far above float round-off of deg->rad conversion.
_GRID_ATOL = 1e-6


class CycleSplitError(ValueError):
    """Samples cannot be split into cycles on one common grid.

    Attributes
    ----------
    index : int
        0-based sample index where the problem was found.
    """

    def __init__(self, index: int, message: str):
        self.index = int(index)
        super().__init__(f"sample {index}: {message}")

    def __reduce__(self):
        return (type(self), (self.index, str(self.args[0]).split(": ", 1)[-1]))


def _deg(x) -> str:
    return f"{float(x) / RAD_PER_DEG:.6g} deg"


def _grid(theta, name="theta") -> np.ndarray:
    """1D, finite, strictly increasing angle grid or ValueError."""
    theta = np.asarray(theta, dtype=float)
    if theta.ndim != 1 or theta.size < 2:
        raise ValueError(f"{name} must be 1D with at least 2 samples, got shape {theta.shape}")
    if not np.all(np.isfinite(theta)):
        raise ValueError(
            f"{name} contains NaN or inf at index {int(np.argmax(~np.isfinite(theta)))}"
        )
    d = np.diff(theta)
    if np.any(d <= 0):
        i = int(np.argmax(d <= 0)) + 1
        raise ValueError(
            f"{name} must be strictly increasing; {name}[{i - 1}] = {_deg(theta[i - 1])}, "
            f"{name}[{i}] = {_deg(theta[i])}"
        )
    return theta


def _traces(pressure, n, name="pressure") -> np.ndarray:
    p = np.asarray(pressure, dtype=float)
    if p.ndim < 1 or p.shape[-1] != n:
        raise ValueError(f"{name} must have shape (..., {n}) to match theta, got {p.shape}")
    if not np.all(np.isfinite(p)):
        idx = tuple(int(k) for k in np.argwhere(~np.isfinite(p))[0])
        raise ValueError(f"{name}{list(idx)} is {p[idx]}; expected finite values")
    return p


def _window_mask(theta, window, minimum, what) -> np.ndarray:
    lo, hi = (float(w) for w in window)
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise ValueError(
            f"{what} window must be finite (start, end) with start < end, got {window}"
        )
    mask = (theta >= lo) & (theta <= hi)
    if mask.sum() < minimum:
        raise ValueError(
            f"{what} window {_deg(lo)}..{_deg(hi)} holds {int(mask.sum())} samples, "
            f"need at least {minimum}; data cover {_deg(theta[0])}..{_deg(theta[-1])}"
        )
    return mask


def split_cycles(theta, pressure, cycle_length=_CYCLE, pad_short=False):
    """Split a continuous multi-cycle record into cycles on one common grid.

    Two layouts are recognised, and may be mixed:

    - the angle restarts (decreases) at the start of each cycle;
    - the angle keeps increasing; consecutive windows of ``cycle_length``, starting at
      the first sample, are cycles. A record whose span is at most ``cycle_length``
      (e.g. -360..360 deg inclusive) is one cycle.

    Every cycle must then have the same angles as the first, after removing whole
    multiples of ``cycle_length``: a truncated last cycle is an error, not dropped,
    unless ``pad_short`` is true: then the common grid is that of the most frequent
    cycle length (the longest among equally frequent ones), a shorter cycle whose
    angles all lie on it is padded with NaN, and the samples each cycle really has are
    returned too.

    Parameters
    ----------
    theta : array [rad], shape (n,)
        Crank angle of each sample.
    pressure : array [Pa], shape (n,)
        Pressure of each sample (any unit is carried through unchanged).
    cycle_length : float [rad]
        Cycle length, 4*pi for a four-stroke engine.
    pad_short : bool
        Pad short cycles with NaN instead of raising (see above).

    Returns
    -------
    theta_cycle : ndarray [rad], shape (n_samples,)
        Angles of the first cycle.
    pressure_cycles : ndarray [Pa], shape (n_cycles, n_samples)
    samples_present : ndarray of int, shape (n_cycles,)
        Only with ``pad_short``: samples of each cycle that are not padding.

    Raises
    ------
    CycleSplitError
        Repeated angle, a cycle whose length or angles differ from the first cycle
        (with ``pad_short``: a longer cycle, or one with angles off the grid);
        ``index`` is the 0-based sample where it was found.
    ValueError
        Bad shapes, non-finite angles or non-positive ``cycle_length``. Non-finite
        pressure is carried through (and is an error only without ``pad_short``).
    """
    theta = np.asarray(theta, dtype=float)
    pressure = np.asarray(pressure, dtype=float)
    if theta.ndim != 1 or theta.size < 2 or pressure.shape != theta.shape:
        raise ValueError(
            "theta and pressure must be 1D of equal length >= 2, "
            f"got {theta.shape} and {pressure.shape}"
        )
    cycle_length = float(cycle_length)
    if not (np.isfinite(cycle_length) and cycle_length > 0):
        raise ValueError(f"cycle_length must be positive and finite, got {cycle_length}")
    checked = (("theta", theta),) if pad_short else (("theta", theta), ("pressure", pressure))
    for name, a in checked:
        if not np.all(np.isfinite(a)):
            i = int(np.argmax(~np.isfinite(a)))
            raise CycleSplitError(i, f"{name} is {a[i]}; expected finite values")
    d = np.diff(theta)
    if np.any(d == 0):
        i = int(np.argmax(d == 0)) + 1
        raise CycleSplitError(i, f"angle {_deg(theta[i])} repeats the previous sample's")
    bounds = [0, *(np.flatnonzero(d < 0) + 1).tolist(), theta.size]
    # more windows than samples means garbage angles; refuse before integer overflow
    if float(theta.max() - theta.min()) > cycle_length * theta.size:
        i = int(np.argmax(np.abs(theta - theta[0])))
        raise CycleSplitError(
            i,
            f"angle {_deg(theta[i])} is more cycles away from the first sample "
            "than there are samples",
        )

    starts, stops, turns = [], [], []
    for s, e in zip(bounds[:-1], bounds[1:]):
        seg = theta[s:e]
        if seg[-1] - seg[0] <= cycle_length * (1 + 1e-12):
            k = np.zeros(seg.size, dtype=np.int64)
        else:
            # 1e-9 guards a sample landing exactly on a window boundary after round-off
            k = np.floor((seg - seg[0]) / cycle_length + 1e-9).astype(np.int64)
        cut = np.flatnonzero(np.diff(k)) + 1
        for a, b in zip([0, *cut.tolist()], [*cut.tolist(), seg.size]):
            starts.append(s + a)
            stops.append(s + b)
            turns.append(int(k[a]))

    lengths = np.asarray(stops) - np.asarray(starts)
    r = 0
    if pad_short:
        vals, counts = np.unique(lengths, return_counts=True)
        n_ref = int(vals[counts == counts.max()].max())
        r = int(np.argmax(lengths == n_ref))
    ref = theta[starts[r] : stops[r]] - turns[r] * cycle_length
    n = ref.size
    present = lengths.copy()
    short = []
    for c, (a, b, k) in enumerate(zip(starts, stops, turns)):
        shift = (k - turns[r]) * cycle_length
        if b - a != n:
            if pad_short and b - a < n:
                seg = theta[a:b] - shift
                idx = np.clip(np.searchsorted(ref, seg - _GRID_ATOL), 0, n - 1)
                off = np.abs(ref[idx] - seg) > _GRID_ATOL
                if not off.any():
                    short.append((c, idx))
                    continue
                j = int(np.argmax(off))
                raise CycleSplitError(
                    a + j,
                    f"cycle {c + 1} angle {_deg(theta[a + j])} is not on the grid of the "
                    f"other cycles ({_deg(ref[0])}..{_deg(ref[-1])} in {n} samples)",
                )
            raise CycleSplitError(
                a,
                f"cycle {c + 1} (starting at {_deg(theta[a])}) has {b - a} samples, expected "
                f"{n} like cycle {r + 1} ({_deg(ref[0])}..{_deg(ref[-1])}); "
                "truncated or irregular record?",
            )
        off = np.abs(theta[a:b] - shift - ref) > _GRID_ATOL
        if off.any():
            j = int(np.argmax(off))
            raise CycleSplitError(
                a + j,
                f"cycle {c + 1} angle {_deg(theta[a + j])} does not match cycle {r + 1}'s "
                f"{_deg(ref[j] + shift)}; expected the same angle grid in every cycle",
            )
    if not short and pressure.size == n * len(starts):
        p = pressure.reshape(len(starts), n).copy()  # contiguous cycles: one copy, no stack
    else:
        p = np.full((len(starts), n), np.nan)
        for c, (a, b) in enumerate(zip(starts, stops)):
            if b - a == n:
                p[c] = pressure[a:b]
        for c, idx in short:
            p[c, idx] = pressure[starts[c] : stops[c]]
    if pad_short:
        return ref.copy(), p, present
    return ref.copy(), p


def resample(theta, pressure, new_theta, kind="linear"):
    """Interpolate pressure traces onto a new crank-angle grid.

    Parameters
    ----------
    theta : array [rad], shape (n,)
        Strictly increasing grid of the data.
    pressure : array [Pa], shape (..., n)
    new_theta : array [rad], shape (m,)
        Target angles, all within ``theta[0]..theta[-1]`` (no extrapolation).
    kind : {"linear", "cubic"}
        Piecewise-linear interpolation (no overshoot) or a not-a-knot cubic spline.

    Returns
    -------
    ndarray [Pa], shape (..., m)

    Raises
    ------
    ValueError
        Grid not increasing, shape mismatch, non-finite values, target angles outside
        the data, unknown ``kind``.
    """
    theta = _grid(theta)
    p = _traces(pressure, theta.size)
    new = np.asarray(new_theta, dtype=float)
    if new.ndim != 1 or new.size < 1 or not np.all(np.isfinite(new)):
        raise ValueError(f"new_theta must be a finite 1D array, got shape {new.shape}")
    tol = 1e-9 * max(1.0, abs(theta[0]), abs(theta[-1]))
    if new.min() < theta[0] - tol or new.max() > theta[-1] + tol:
        raise ValueError(
            f"new_theta spans {_deg(new.min())}..{_deg(new.max())}, outside the data "
            f"{_deg(theta[0])}..{_deg(theta[-1])}; extrapolation is not done"
        )
    new = np.clip(new, theta[0], theta[-1])
    if kind == "linear":
        flat = p.reshape(-1, theta.size)
        out = np.stack([np.interp(new, theta, row) for row in flat])
        return out.reshape(p.shape[:-1] + (new.size,))
    if kind == "cubic":
        if theta.size < 4:
            raise ValueError("cubic resampling needs at least 4 samples")
        from scipy.interpolate import CubicSpline  # here: scipy.interpolate costs every import ~0.5 s

        return CubicSpline(theta, p, axis=-1)(new)
    raise ValueError(f"unknown kind {kind!r}; expected 'linear' or 'cubic'")


INTAKE_BDC_WINDOW = (-190.0 * RAD_PER_DEG, -170.0 * RAD_PER_DEG)
"""Angles [rad] around intake BDC (+- 10 deg) whose mean pressure :func:`peg_to_intake` pegs to
the intake pressure by default."""


def peg_to_intake(theta, pressure, intake_pressure, window=INTAKE_BDC_WINDOW):
    """Peg (absolute-reference) pressure to the intake manifold pressure near intake BDC.

    The offset makes the mean pressure over ``window`` equal ``intake_pressure``; it
    assumes the cylinder pressure equals the manifold pressure near intake BDC, which
    holds at low to moderate speed. The window is applied to ``theta`` as given (no
    wrapping): for a record from -180 deg only the samples -180..-170 deg are used.

    Parameters
    ----------
    theta : array [rad], shape (n,)
        Strictly increasing grid; intake BDC is at -pi.
    pressure : array [Pa], shape (..., n)
    intake_pressure : float or array [Pa], broadcastable to ``pressure.shape[:-1]``
        Intake manifold pressure per cycle (mean over the window time).
    window : (float, float) [rad]
        Angles averaged, inclusive; default intake BDC +-10 deg.

    Returns
    -------
    pegged : ndarray [Pa], shape (..., n)
        ``pressure + offset``.
    offset : ndarray [Pa], shape pressure.shape[:-1]
        Added offset per cycle.

    Raises
    ------
    ValueError
        Fewer than 2 samples in the window, bad shapes, non-finite values.
    """
    theta = _grid(theta)
    p = _traces(pressure, theta.size)
    mask = _window_mask(theta, window, 2, "pegging")
    p_in = np.asarray(intake_pressure, dtype=float)
    if not np.all(np.isfinite(p_in)) or np.any(p_in <= 0):
        raise ValueError(f"intake_pressure must be positive and finite [Pa], got {intake_pressure}")
    offset = p_in - p[..., mask].mean(axis=-1)
    try:
        offset = np.broadcast_to(offset, p.shape[:-1]).copy()
    except ValueError:
        raise ValueError(
            f"intake_pressure of shape {p_in.shape} does not broadcast to the "
            f"{p.shape[:-1]} cycles of pressure"
        ) from None
    return p + offset[..., None], offset


def peg_polytropic(theta, pressure, volume, window, exponent=polytropic.TYPICAL_EXPONENT):
    r"""Thermodynamic pegging: offset that makes compression polytropic.

    Finds ``dp`` such that :math:`(p_i + dp) V_i^n = C` best holds over the samples in
    ``window`` (:func:`enclosed_mass.physics.polytropic.offset`, closed-form least squares).

    Choose a window between intake valve closing and start of combustion, e.g.
    -100..-60 deg; the result depends on ``exponent`` (an error of 0.01 in n shifts
    the offset by a few kPa).

    Parameters
    ----------
    theta : array [rad], shape (n,)
    pressure : array [Pa], shape (..., n)
    volume : array [m3], shape (n,)
        Cylinder volume at ``theta``.
    window : (float, float) [rad]
        Compression window, inclusive; needs at least 3 samples.
    exponent : float [-]
        Polytropic exponent n.

    Returns
    -------
    ndarray [Pa], shape pressure.shape[:-1]
        Offset to *add* to each cycle's pressure.

    Raises
    ------
    ValueError
        Bad shapes, non-finite or non-positive volume, window with fewer than 3
        samples or constant volume, non-positive exponent.
    """
    theta = _grid(theta)
    p = _traces(pressure, theta.size)
    v = np.asarray(volume, dtype=float)
    if v.shape != theta.shape or not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise ValueError(f"volume must be positive, finite and of shape {theta.shape} [m3]")
    n = float(exponent)
    if not (np.isfinite(n) and n > 0):
        raise ValueError(f"exponent must be positive, got {exponent}")
    mask = _window_mask(theta, window, 3, "polytropic pegging")
    return polytropic.offset(p[..., mask], v[mask], n)


def shift_phase(theta, pressure, delta_theta, kind="linear", edge: float = 0.0):
    """Correct the TDC phasing of pressure traces by resampling.

    ``delta_theta`` is the angle to *add* to the recorded angles: a sample recorded at
    ``theta_i`` truly belongs to ``theta_i + delta_theta``. The corrected trace is
    returned on the original grid, trimmed to the angles still covered by data (no
    extrapolation).

    Parameters
    ----------
    theta : array [rad], shape (n,)
    pressure : array [Pa], shape (..., n)
    delta_theta : float [rad]
        Phase correction; e.g. if the encoder's TDC mark is 0.5 deg late, the
        recorded angles are 0.5 deg too small and ``delta_theta = +0.5 deg``.
    kind : {"linear", "cubic"}
        Interpolation, see :func:`resample`.
    edge : float [rad], >= 0
        Samples up to this far outside the shifted data are kept, extrapolated linearly from
        the two nearest samples (e.g. one sample step: a file that starts exactly at IVC keeps
        its first sample after a shift of less than a step).

    Returns
    -------
    theta_out : ndarray [rad], shape (m,)
        Subset of ``theta`` covered by the shifted data (``edge`` beyond it).
    pressure_out : ndarray [Pa], shape (..., m)
        Pressure at ``theta_out``.

    Raises
    ------
    ValueError
        Non-finite shift, a shift leaving fewer than 2 samples, bad input arrays.
    """
    theta = _grid(theta)
    d = float(delta_theta)
    if not np.isfinite(d):
        raise ValueError(f"delta_theta must be finite, got {delta_theta}")
    e = float(edge)
    if not (math.isfinite(e) and e >= 0):
        raise ValueError(f"edge must be finite and >= 0, got {edge}")
    tol = 1e-12 * max(1.0, abs(theta[0]), abs(theta[-1])) + e
    keep = (theta - d >= theta[0] - tol) & (theta - d <= theta[-1] + tol)
    if keep.sum() < 2:
        raise ValueError(f"shift of {_deg(d)} leaves fewer than 2 samples of the data")
    out_theta = theta[keep]
    at = out_theta - d
    out = resample(theta, pressure, np.clip(at, theta[0], theta[-1]), kind=kind)
    if e > 0 and theta.size > 1:
        p = np.asarray(pressure, dtype=float)
        low, high = at < theta[0], at > theta[-1]
        if low.any():
            slope = (p[..., 1] - p[..., 0]) / (theta[1] - theta[0])
            out[..., low] = p[..., :1] + slope[..., None] * (at[low] - theta[0])
        if high.any():
            slope = (p[..., -1] - p[..., -2]) / (theta[-1] - theta[-2])
            out[..., high] = p[..., -1:] + slope[..., None] * (at[high] - theta[-1])
    return out_theta, out


def zero_phase_filter(pressure, theta, cutoff_per_rad, order=4):
    """Low-pass filter pressure traces without phase shift (Butterworth, forward-backward).

    Uses ``scipy.signal.butter`` in second-order sections and ``sosfiltfilt`` (the
    numerically robust form of ``filtfilt``), so the effective order is ``2*order``
    and the phase is zero. The cutoff is a crank-angle frequency in cycles per radian;
    multiply by the angular speed [rad/s] to get Hz. For example 0.1 cycles/deg is
    ``0.1 * 180/pi = 5.73`` cycles/rad, i.e. about 1.08 kHz at 1800 rpm.

    Parameters
    ----------
    pressure : array [Pa], shape (..., n)
    theta : array [rad], shape (n,)
        Uniform, strictly increasing grid.
    cutoff_per_rad : float [1/rad]
        -3 dB cutoff, strictly between 0 and the Nyquist frequency ``0.5 / dtheta``.
    order : int [-]
        Butterworth order of the single pass.

    Returns
    -------
    ndarray [Pa], shape (..., n)

    Raises
    ------
    ValueError
        Non-uniform grid, cutoff outside (0, Nyquist), too few samples for the filter
        padding, bad input arrays.
    """
    theta = _grid(theta)
    p = _traces(pressure, theta.size)
    d = np.diff(theta)
    step = float(d.mean())
    if np.max(np.abs(d - step)) > 1e-6 * step + 1e-12:
        raise ValueError("zero_phase_filter needs a uniform angle grid; resample first")
    order = int(order)
    if order < 1:
        raise ValueError(f"order must be >= 1, got {order}")
    nyquist = 0.5 / step
    fc = float(cutoff_per_rad)
    if not (np.isfinite(fc) and 0 < fc < nyquist):
        raise ValueError(
            f"cutoff_per_rad must be in (0, {nyquist:.6g}) cycles/rad (Nyquist of the "
            f"{_deg(step)} grid), got {cutoff_per_rad}"
        )
    from scipy.signal import butter, sosfiltfilt  # here: scipy.signal costs every import ~0.5 s

    sos = butter(order, fc / nyquist, btype="low", output="sos")
    padlen = 3 * (2 * sos.shape[0] + 1)
    if theta.size <= padlen:
        raise ValueError(f"zero_phase_filter needs more than {padlen} samples, got {theta.size}")
    return sosfiltfilt(sos, p, axis=-1, padlen=padlen)


def _parabola_vertex(x, y, i):
    """Sub-sample vertex [rad] of the parabola through samples i-1, i, i+1."""
    x0, x1, x2 = x[i - 1], x[i], x[i + 1]
    y0, y1, y2 = y[i - 1], y[i], y[i + 1]
    num = (x1 - x0) ** 2 * (y1 - y2) - (x1 - x2) ** 2 * (y1 - y0)
    den = (x1 - x0) * (y1 - y2) - (x1 - x2) * (y1 - y0)
    if den == 0:  # three collinear samples: no better estimate than the sample
        return float(x1)
    return float(np.clip(x1 - 0.5 * num / den, x0, x2))


def loss_angle_from_motored(theta, pressure, volume, method="peak"):
    """Thermodynamic loss angle of a motored cycle: how far peak pressure precedes TDC.

    TDC is the location of minimum ``volume`` within 90 deg of the pressure peak
    (sub-sample, parabola through the three samples around it). The pressure location is

    - ``"peak"``: the location of maximum pressure, refined by a parabola through the
      three samples around the maximum sample (sensitive to noise at the peak; filter
      first or pass a mean cycle);
    - ``"symmetric"``: the mean over pressure levels of 60..95 % between the window
      minimum and the peak of the mid-points of the compression- and expansion-side
      angles where the trace crosses that level (linear interpolation). It uses the
      flanks, so it is less noise sensitive, but it is biased by asymmetric heat loss
      in a different way than the peak.

    The loss angle is ``theta_TDC - theta_pressure``, positive when the pressure
    feature comes before TDC (typically 0.3..1 deg for a motored engine). A measured
    value far from that suggests a TDC phasing error, which :func:`shift_phase` can
    correct with ``delta_theta = measured - expected`` loss angle.

    Parameters
    ----------
    theta : array [rad], shape (n,)
        Grid containing firing TDC with at least one sample on either side.
    pressure : array [Pa], shape (..., n)
        Motored pressure (one cycle, several cycles or a mean cycle).
    volume : array [m3], shape (n,)
    method : {"peak", "symmetric"}

    Returns
    -------
    ndarray [rad], shape pressure.shape[:-1]
        Loss angle per trace (a 0-d array for a single trace).

    Raises
    ------
    ValueError
        Volume minimum or pressure peak on the grid edge, no crossing of a level on
        both flanks, bad input arrays, unknown method.
    """
    theta = _grid(theta)
    p = _traces(pressure, theta.size)
    v = np.asarray(volume, dtype=float)
    if v.shape != theta.shape or not np.all(np.isfinite(v)) or np.any(v <= 0):
        raise ValueError(f"volume must be positive, finite and of shape {theta.shape} [m3]")
    flat = p.reshape(-1, theta.size)
    out = np.empty(flat.shape[0])
    for c, row in enumerate(flat):
        ip = int(np.argmax(row))
        if ip == 0 or ip == theta.size - 1:
            raise ValueError(
                f"pressure peak of trace {c} is at the edge of the grid; not a motored cycle?"
            )
        # firing TDC: the volume minimum near the peak (a 720 deg grid also holds gas-exchange TDC)
        near = np.flatnonzero(np.abs(theta - theta[ip]) <= 0.5 * np.pi)
        iv = int(near[np.argmin(v[near])])
        if iv == 0 or iv == theta.size - 1:
            raise ValueError(
                "volume minimum (TDC) is at the edge of the grid; include samples around TDC"
            )
        theta_tdc = _parabola_vertex(theta, v, iv)
        if method == "peak":
            out[c] = theta_tdc - _parabola_vertex(theta, row, ip)
        elif method == "symmetric":
            out[c] = theta_tdc - _symmetry_axis(theta, row, ip, c)
        else:
            raise ValueError(f"unknown method {method!r}; expected 'peak' or 'symmetric'")
    return out.reshape(p.shape[:-1])


def _symmetry_axis(theta, p, ip, c):
    lo = float(p.min())
    peak = float(p[ip])
    mids = []
    for frac in np.linspace(0.60, 0.95, 8):
        level = lo + frac * (peak - lo)
        # last crossing before the peak and first after it
        left = np.flatnonzero(p[: ip + 1] < level)
        right = np.flatnonzero(p[ip:] < level)
        if left.size == 0 or right.size == 0:
            raise ValueError(
                f"trace {c} does not fall below {frac:.0%} of its peak on both sides of it; "
                "the symmetric method needs both flanks"
            )
        i = int(left[-1])
        j = ip + int(right[0])
        ta = theta[i] + (level - p[i]) / (p[i + 1] - p[i]) * (theta[i + 1] - theta[i])
        tb = theta[j - 1] + (level - p[j - 1]) / (p[j] - p[j - 1]) * (theta[j] - theta[j - 1])
        mids.append(0.5 * (ta + tb))
    return float(np.mean(mids))
