r"""Streaming (sample-by-sample) high-gain observer for real-time use.

:class:`StreamingObserver` runs the same observer as :func:`~.hgo_estimate` (RK4 in
the triangular coordinates, gains :math:`\Lambda K_0`, the paper's eqs. 14, 22-27; the
same compiled step, :func:`~.kernel.observer_rk4_step`, and the same settling rule,
:func:`~.settling.reduce_settled`) but takes one pressure sample per call:

* everything that depends only on the crank-angle grid, the engine and the speed
  (coefficients :math:`\alpha, \beta` at the samples and half steps, :math:`a_4 k_1`,
  :math:`V`, the gains) is computed once at construction for the estimation window;
* :meth:`StreamingObserver.step` performs an O(1), allocation-free update in a
  numba-compiled function that works on preallocated arrays (state, window buffers);
* at the window end the per-cycle estimate is formed exactly as
  :func:`~.hgo_estimate` does (settled angle, mean of the settled part, status) --
  this last step costs O(window samples) once per cycle -- and is held until
  :meth:`StreamingObserver.reset`.

Latency (RK4 needs the pressure half-way to the next sample):

``interpolation="linear"`` (default)
    :math:`y_{i+1/2} = (y_i + y_{i+1})/2`: the step from sample *i* to *i+1* needs only
    sample *i+1*, so after feeding sample *k* the estimate **at sample k** is returned:
    no latency. Equals ``hgo_estimate(..., interpolation="linear")`` sample for sample.
``interpolation="cubic"``
    the 4-point half step of the batch default needs sample *i+2*: after feeding sample
    *k* the estimate at sample *k-1* is returned (**one-sample latency**; at the window
    start the first step waits for the 4th sample, at the window end the last two
    states are produced together). Equals ``hgo_estimate(...)`` (cubic) sample for sample.

Only windows without heat release are supported (``"compression"``, IVC to ignition, or
an explicit (start, end) [rad] with zero heat release), and only the paper configuration
(``configuration="paper"`` of :func:`~.hgo_estimate`): the noise-tolerant
``"robust"`` configuration needs the whole window (noise level, replicates, description
runs) and is refused with a ValueError.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ...models.reduced_model import observer_temperature_mass
from ..base import STATUSES, CycleEstimate, resolve_window, uniform_step, window_indices
from .gain import default_gain
from ..settings import DEFAULT_SETTINGS, NumericalSettings
from .kernel import FLAG_BAD_INPUT, FLAG_DIVERGED, FLAG_OK, T_MAX, T_MIN, _mid, observer_rk4_step, state_flag
from .runner import observer_coefficients
from .settling import R_OK, reduce_settled
from .step import check_step, default_lambda

__all__ = ["StreamingObserver"]

# One flat float64 buffer holds everything; a single array crosses the Python/numba
# boundary and is passed to the (inlined) helpers, so a step costs no reference-count
# traffic on several arrays.  Layout:
#   [0, _NPAR)                parameters
#   [_S0, _S0 + _NSTATE)      state
#   [_C0, _C0 + 7 n)          coefficients, row r at _C0 + r n (half-step rows padded)
#   [_C0 + 7 n, _C0 + 10 n)   work rows: pressure y, per-sample mass [kg], flag
# parameters
(_H, _L1, _L2, _TMIN, _TMAX, _TDIV, _T_INITIAL, _BAND, _MINSET, _R, _I0, _N, _CUBIC) = range(13)
_NPAR = 13
# state
(_FED, _NEMIT, _Z1, _Z2, _STOP, _PHASE, _OUT, _FLAG, _CMASS, _STATUS, _SETTLED, _TIVC,
 _SSTD, _FINAL, _STOPIDX, _BADIDX) = range(_NPAR, _NPAR + 16)
_NSTATE = 16
_S0 = _NPAR
_C0 = _NPAR + _NSTATE
# coefficient rows
_ALPHA, _BETA, _Z2_SCALE, _VOL, _ALPHA_M, _BETA_M, _THETA = range(7)
# work rows (after the 7 coefficient rows)
_WY, _WM, _WF = 7, 8, 9
# status codes -> names
_ST_RUNNING, _ST_OK, _ST_NOT_SETTLED, _ST_DIVERGED, _ST_BAD = -1, 0, 1, 2, 3
_STATUS_NAMES = {_ST_OK: "ok", _ST_NOT_SETTLED: "not_settled", _ST_DIVERGED: "diverged",
                 _ST_BAD: "bad_input"}
assert set(_STATUS_NAMES.values()) <= set(STATUSES)


def _buffer_size(n):
    return _C0 + 10 * n


# ------------------------------------------------------------------ compiled per-step work
@njit(cache=True, inline="always")
def _at(row, i, n):
    """Index of element i of coefficient/work row ``row`` in the buffer."""
    return _C0 + row * n + i


@njit(cache=True)
def _fill(buf, start, n, code):
    for j in range(start, n):
        buf[_at(_WM, j, n)] = np.nan
        buf[_at(_WF, j, n)] = code


@njit(cache=True, inline="always")
def _mid_pressure(buf, i, nn, n, cubic):
    """Pressure half-way between window samples i and i+1 (:func:`~.kernel._mid` on a window
    of ``nn`` samples)."""
    y = _C0 + _WY * n
    return _mid(buf[y:y + n], i, nn, cubic)


@njit(cache=True, inline="always")
def _emit(buf, i, n):
    """Classify state i (in the state slots) and store its mass [kg] and flag."""
    z1 = buf[_Z1]
    z2 = buf[_Z2]
    z2_scale = buf[_at(_Z2_SCALE, i, n)]
    f = state_flag(z1, z2, z2_scale, buf[_TMIN], buf[_TMAX], buf[_TDIV])
    if f == FLAG_DIVERGED:
        buf[_STOP] = FLAG_DIVERGED
        buf[_STOPIDX] = i
        _fill(buf, i, n, FLAG_DIVERGED)
        buf[_FLAG] = FLAG_DIVERGED
        buf[_NEMIT] = n
        return
    _, m = observer_temperature_mass(z1, z2, z2_scale, buf[_at(_VOL, i, n)], buf[_R])
    buf[_at(_WM, i, n)] = m if f == FLAG_OK else np.nan
    buf[_at(_WF, i, n)] = f
    buf[_FLAG] = f
    buf[_NEMIT] = i + 1


@njit(cache=True, inline="always")
def _rk4(buf, i, ym, n):
    """RK4 from state i to i+1 (no heat release): :func:`~.kernel.observer_rk4_step`."""
    buf[_Z1], buf[_Z2] = observer_rk4_step(
        buf[_Z1], buf[_Z2], buf[_H], buf[_at(_ALPHA, i, n)], buf[_at(_ALPHA_M, i, n)], buf[_at(_ALPHA, i + 1, n)],
        buf[_at(_BETA, i, n)], buf[_at(_BETA_M, i, n)], buf[_at(_BETA, i + 1, n)], 0.0, 0.0, 0.0,
        buf[_at(_WY, i, n)], ym, buf[_at(_WY, i + 1, n)], buf[_L1], buf[_L2])
    _emit(buf, i + 1, n)


@njit(cache=True)
def _finalize(buf, n):
    """Per-cycle estimate of the window, as hgo_estimate does for one cycle."""
    buf[_PHASE] = 2
    buf[_CMASS] = np.nan
    buf[_SETTLED] = np.nan
    buf[_TIVC] = np.nan
    buf[_SSTD] = np.nan
    buf[_FINAL] = np.nan
    if buf[_BADIDX] >= 0:
        buf[_STATUS] = _ST_BAD
        return
    if buf[_STOP] == FLAG_DIVERGED:
        buf[_STATUS] = _ST_DIVERGED
        return
    m = buf[_at(_WM, 0, n) : _at(_WM, n, n)]
    th = buf[_at(_THETA, 0, n) : _at(_THETA, n, n)]
    buf[_FINAL] = m[n - 1]
    code, k, mass, spread = reduce_settled(m, th, buf[_BAND], buf[_MINSET])
    if code != R_OK:
        buf[_STATUS] = _ST_NOT_SETTLED
        return
    buf[_CMASS] = mass
    buf[_SSTD] = spread
    buf[_SETTLED] = th[k]
    buf[_TIVC] = buf[_at(_WY, 0, n)] * buf[_at(_VOL, 0, n)] / (buf[_R] * mass)
    buf[_STATUS] = _ST_OK


@njit(cache=True, inline="always")
def _step_inline(buf, p):
    j = int(buf[_FED])
    buf[_FED] = j + 1
    if buf[_PHASE] == 2:
        return buf[_OUT]
    i0 = int(buf[_I0])
    if j < i0:
        return np.nan
    n = int(buf[_N])
    w = j - i0
    buf[_PHASE] = 1
    buf[_at(_WY, w, n)] = p
    cubic = buf[_CUBIC] != 0.0 and n >= 4
    good = np.isfinite(p) and p > 0.0
    if not good and buf[_BADIDX] < 0:
        buf[_BADIDX] = w
    if buf[_STOP] == 0:
        if not good:
            # like the batch kernel: the window ends before the first bad sample
            b = w
            i = int(buf[_NEMIT]) - 1
            while i < b - 1 and buf[_STOP] == 0:
                _rk4(buf, i, _mid_pressure(buf, i, b, n, cubic), n)
                i += 1
            if buf[_STOP] == 0:
                buf[_STOP] = FLAG_BAD_INPUT
                buf[_STOPIDX] = b
                _fill(buf, b, n, FLAG_BAD_INPUT)
                buf[_FLAG] = FLAG_BAD_INPUT
        elif w == 0:
            buf[_Z1] = p
            buf[_Z2] = buf[_at(_Z2_SCALE, 0, n)] * p * buf[_T_INITIAL]  # eq. (22)
            _emit(buf, 0, n)
        else:
            i = int(buf[_NEMIT]) - 1
            while i < n - 1 and buf[_STOP] == 0:
                # sample needed by the step i -> i+1 (its half-step interpolation)
                if not cubic:
                    need = i + 1
                elif i == 0:
                    need = 3
                elif i == n - 2:
                    need = n - 1
                else:
                    need = i + 2
                if need > w:
                    break
                _rk4(buf, i, _mid_pressure(buf, i, n, n, cubic), n)
                i += 1
    if w >= n - 1:
        _finalize(buf, n)
        buf[_OUT] = buf[_CMASS]
        return buf[_OUT]
    k = int(buf[_NEMIT]) - 1
    buf[_OUT] = buf[_at(_WM, k, n)] if (k >= 0 and buf[_STOP] == 0) else np.nan
    return buf[_OUT]


@njit(cache=True)
def _step(buf, p):
    """Feed one pressure sample [Pa]; return the current mass estimate [kg] (NaN if none)."""
    return _step_inline(buf, p)


@njit(cache=True)
def _step_many(buf, samples, out):
    for k in range(samples.shape[0]):
        out[k] = _step_inline(buf, samples[k])


@njit(cache=True)
def _reset(buf, t0):
    n = int(buf[_N])
    buf[_S0 : _S0 + _NSTATE] = 0.0
    buf[_OUT] = np.nan
    buf[_CMASS] = np.nan
    buf[_STATUS] = _ST_RUNNING
    buf[_BADIDX] = -1.0
    buf[_STOPIDX] = -1.0
    buf[_at(_WM, 0, n) : _at(_WM, n, n)] = np.nan
    buf[_at(_WF, 0, n) : _at(_WF, n, n)] = FLAG_OK
    buf[_T_INITIAL] = t0


# ------------------------------------------------------------------------- public class
class StreamingObserver:
    r"""The paper's high-gain observer, one pressure sample at a time.

    Feed every sample of a cycle on the grid ``theta`` (samples before the window start
    are ignored, the observer is enabled at the first grid sample at or after IVC, as in
    :func:`~.hgo_estimate`); call :meth:`reset` before each cycle.

    Parameters
    ----------
    theta : array (n,) [rad]
        Uniform, strictly increasing crank angles of the samples that will be fed in one
        cycle (firing TDC at 0); it must cover the window.
    spec : enclosed_mass.models.description.EngineSpec
        Geometry, gas (``r``, ``cv``), reduced wall-loss constants (``k1``, ``k0``, wall
        temperature), IVC and ignition.
    speed_rpm : float [rpm]
        Constant engine speed of the cycle.
    window : "compression" or (start, end) [rad]
        Estimation window without heat release.
    lam : float [1/s] or None
        :math:`\lambda`; default :func:`~.default_lambda` for the grid and speed.
    T0 : float [K] or None
        Initial temperature at IVC of the first cycle; default the intake temperature.
    gain : array (2,) [-] or None
        :math:`K_0`; default :func:`~.default_gain`.
    interpolation : {"linear", "cubic"}
        RK4 half-step pressure; see the module docstring for the latency of each.
    settle_band : float [-]
        Relative settling band of the per-cycle estimate (as ``hgo_estimate``).
    min_settled : float [rad]
        Minimum settled span for status ``"ok"``.
    t_min, t_max : float [K]
        Plausible temperature range (see :mod:`.kernel`).
    settings : NumericalSettings
        Its ``diverged_temperature`` [K] (divergence bound), ``default_lambda_per_rad`` (the
        default ``lam``) and ``max_step_lambda`` (largest :math:`h\lambda`).
    configuration : "paper"
        The only one supported: per sample identical to ``hgo_estimate(...,
        configuration="paper")``; ``"robust"`` raises (it is a whole-window computation).

    Raises
    ------
    ValueError
        ``configuration`` other than ``"paper"``, bad grid, window not covered, window ``"closed"`` (needs heat release),
        :math:`h\lambda > 0.5`, bad ``T0`` or ``interpolation``.

    Examples
    --------
    >>> obs = StreamingObserver(theta, spec, 2000.0)        # doctest: +SKIP
    >>> for p in cycle_pressure:                             # doctest: +SKIP
    ...     m = obs.step(p)                                  # [kg], NaN while invalid
    >>> obs.status, obs.mass                                 # doctest: +SKIP
    """

    def __init__(self, theta, spec, speed_rpm, *, window="compression", lam=None, T0=None,
                 gain=None, interpolation="linear", settle_band=0.01,
                 min_settled=math.radians(10.0), t_min=T_MIN, t_max=T_MAX,
                 settings: NumericalSettings = DEFAULT_SETTINGS, configuration="paper"):
        if configuration != "paper":
            raise ValueError(
                f"the streaming observer runs only configuration='paper' (got {configuration!r}): the robust "
                "configuration needs the whole window (noise level, noise replicates, engine-description runs); "
                "use hgo_estimate(..., configuration='robust') on the completed cycle"
            )
        theta = np.asarray(theta, dtype=float)
        if theta.ndim != 1 or theta.size < 5 or not np.all(np.isfinite(theta)):
            raise ValueError("theta [rad] must be a finite 1-D array with at least 5 samples")
        if interpolation not in ("linear", "cubic"):
            raise ValueError(f"interpolation must be 'linear' or 'cubic', got {interpolation!r}")
        dth = uniform_step(theta)
        name, start, end = resolve_window(spec, window)
        if name == "closed":
            raise ValueError(
                "window='closed' needs a heat-release rate; the streaming observer runs "
                "without heat release ('compression' or an explicit (start, end) [rad])"
            )
        i0, i1 = window_indices(theta, start, end, dth)
        th = theta[i0 : i1 + 1]
        n = th.size
        if lam is None:
            lam = default_lambda(dth, speed_rpm, settings.default_lambda_per_rad,
                                 max_step_lambda=settings.max_step_lambda)
        lam = float(lam)
        if not (math.isfinite(lam) and lam > 0):
            raise ValueError(f"lam [1/s] must be finite and > 0, got {lam!r}")
        hl = check_step(dth, speed_rpm, lam, max_step_lambda=settings.max_step_lambda)
        g, ht, gas = spec.geometry, spec.heat_transfer, spec.gas
        if not (ht.k1 > 0):
            raise ValueError(f"k1 [m/K] must be > 0, got {ht.k1!r}")
        K0 = default_gain().gain if gain is None else np.asarray(gain, dtype=float)
        args = (g, speed_rpm, gas.r, gas.cv, ht.k1, ht.k0, ht.wall_temperature)
        cg = observer_coefficients(th, *args)
        cm = observer_coefficients(th[:-1] + 0.5 * dth, *args)
        buf = np.zeros(_buffer_size(n))  # parameters, state, coefficients, work: one array
        par = buf[:_NPAR]
        coef = buf[_C0 : _C0 + 7 * n].reshape(7, n)
        coef[_ALPHA], coef[_BETA], coef[_Z2_SCALE], coef[_VOL] = cg.alpha, cg.beta, cg.z2_scale, cg.volume
        coef[_ALPHA_M, :-1], coef[_BETA_M, :-1] = cm.alpha, cm.beta
        coef[_THETA] = th
        par[_H] = dth / cg.omega
        par[_L1], par[_L2] = lam * K0[0], lam**2 * K0[1]
        par[_TMIN], par[_TMAX], par[_TDIV] = t_min, t_max, settings.diverged_temperature
        par[_BAND], par[_MINSET], par[_R] = settle_band, min_settled, gas.r
        par[_I0], par[_N], par[_CUBIC] = i0, n, 1.0 if interpolation == "cubic" else 0.0
        self._buf = buf
        self._work = buf[_C0 + 7 * n :].reshape(3, n)  # rows: pressure, mass, flag
        self._t_range = (float(t_min), float(t_max))
        self._default_T0 = float(spec.boundary.intake_temperature)
        self.theta = theta.copy()
        self.window_theta = th.copy()
        self.lam = lam
        self.step_lambda = float(hl)
        self.gain = K0.copy()
        self.interpolation = interpolation
        self.method = "hgo-rk4"
        self.reset(T0)

    # ----------------------------------------------------------------------- stepping
    def reset(self, T0=None):
        """Start a new cycle: forget the state, set the initial temperature.

        Parameters
        ----------
        T0 : float [K] or None
            Temperature guess at IVC; default the engine's intake temperature.

        Raises
        ------
        ValueError
            ``T0`` non-finite or outside the plausible range.
        """
        t0 = self._default_T0 if T0 is None else float(T0)
        lo, hi = self._t_range
        if not (math.isfinite(t0) and lo <= t0 <= hi):
            raise ValueError(f"T0 [K] must be finite and within {lo:g}..{hi:g} K, got {T0!r}")
        _reset(self._buf, t0)

    def step(self, pressure_sample) -> float:
        """Feed the next pressure sample of the cycle.

        O(1) and allocation-free (one compiled call on preallocated arrays), except the
        last window sample, which also forms the per-cycle estimate (O(window)).

        Parameters
        ----------
        pressure_sample : float [Pa]

        Returns
        -------
        float [kg]
            Before the window: NaN. In the window: the per-sample mass estimate of the
            latest state (sample *k*, or *k-1* with cubic interpolation), NaN where the
            state is flagged. From the window end on: the per-cycle estimate (NaN unless
            :attr:`status` is ``"ok"``), held until :meth:`reset`.
        """
        return _step(self._buf, float(pressure_sample))

    def step_many(self, samples, out=None):
        """Feed several consecutive samples in one compiled call.

        Parameters
        ----------
        samples : array (k,) [Pa]
        out : array (k,) float64 or None
            Preallocated output (avoids the allocation).

        Returns
        -------
        array (k,) [kg]
            What :meth:`step` would have returned for each sample.
        """
        samples = np.ascontiguousarray(samples, dtype=float)
        if out is None:
            out = np.empty(samples.shape[0])
        _step_many(self._buf, samples, out)
        return out

    # ----------------------------------------------------------------------- state
    @property
    def mass(self) -> float:
        """Current estimate [kg]: per-sample in the window, per-cycle after it (NaN if invalid)."""
        return float(self._buf[_OUT])

    @property
    def flag(self) -> int:
        """Flag of the latest state, see :mod:`.kernel` (0 ok, 1 bad input,
        2 implausible, 3 diverged) [-]."""
        return int(self._buf[_FLAG])

    @property
    def latency(self) -> int:
        """Samples between the last sample fed and the state reported (0 linear, 1 cubic) [-]."""
        return 1 if self._buf[_CUBIC] else 0

    @property
    def index(self) -> int:
        """Window-local index of the latest state (-1 before the window) [-]."""
        return int(self._buf[_NEMIT]) - 1

    @property
    def done(self) -> bool:
        """True once the window end has been reached (the per-cycle estimate is held)."""
        return self._buf[_PHASE] == 2

    @property
    def status(self) -> str | None:
        """Per-cycle status (one of :data:`~.base.STATUSES`) after the window end, else None."""
        return _STATUS_NAMES.get(int(self._buf[_STATUS])) if self.done else None

    @property
    def mass_trace(self) -> np.ndarray:
        """Per-sample mass [kg] over the window so far (copy; NaN where flagged or not yet)."""
        return self._work[1].copy()

    @property
    def flag_trace(self) -> np.ndarray:
        """Per-sample flags [-] over the window so far (copy, int8)."""
        return self._work[2].astype(np.int8)

    def estimate(self) -> CycleEstimate:
        """The per-cycle estimate, as :func:`~.hgo_estimate` gives it.

        Returns
        -------
        CycleEstimate
            mass [kg], standard error NaN, temperature at IVC [K], settled angle [rad].

        Raises
        ------
        RuntimeError
            Before the window end.
        """
        if not self.done:
            raise RuntimeError("the window end has not been reached; feed the whole window first")
        st = self._buf
        th = self.window_theta
        win = (float(th[0]), float(th[-1]))
        diag = {"lam": self.lam, "step_lambda": self.step_lambda}
        if st[_BADIDX] >= 0:
            diag["first_bad_angle"] = float(th[int(st[_BADIDX])])
        elif st[_STOP] == FLAG_DIVERGED:
            diag["diverged_angle"] = float(th[int(st[_STOPIDX])])
        else:
            diag["final_mass"] = float(st[_FINAL])
            diag["implausible_samples"] = int(np.count_nonzero(self._work[2] == 2))
            if st[_STATUS] == _ST_OK:
                diag["settled_std"] = float(st[_SSTD])
        return CycleEstimate(float(st[_CMASS]), float("nan"), self.status, float(st[_TIVC]),
                             float(st[_SETTLED]), win, self.method, diag)
