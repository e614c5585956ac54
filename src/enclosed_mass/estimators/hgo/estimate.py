r"""Front end of the high-gain observer: :func:`hgo_estimate`, one estimate per cycle.

References
----------
The paper, eqs. (11), (14), (22)-(27); PAPER-NOTES items 1, 2 and 6.
"""

from __future__ import annotations

import numpy as np

from ...physics import geometry as geo
from ..._ufunc import kernel_array
from ..base import CycleEstimate, EstimateResult, as_cycles, resolve_window, uniform_step, window_indices
from ..options import EstimateOptions, resolve_options
from .robust import robust_estimate
from .kernel import ObserverOutput
from .runner import _observe_states, _temperature_mass
from .settling import R_BAD_INPUT, R_DIVERGED, R_NEVER_SETTLED, R_SHORT_SPAN, CycleReduction, reduce_cycles
from .step import default_lambda

__all__ = ["hgo_estimate"]


def hgo_estimate(theta, pressure_2d, spec, speed_rpm, options: EstimateOptions | None = None,
                 **fields) -> EstimateResult:
    r"""Enclosed mass per cycle with the paper's high-gain observer.

    ``configuration="robust"`` (the default) runs :func:`~.robust.robust_estimate`: gain from
    the noise level, weighted mean of the inverse per-sample mass after a burn-in read as an
    IVC temperature with a standard error (noise replicates, the engine file's
    ``[uncertainty]``, drift), fused with the IVC-temperature prior (mean ``T0`` /
    ``prior_temperature``, default the engine file's
    :func:`~..ideal_gas.engine_prior_temperature`; std the ``[uncertainty]`` table's
    ``temperature_ivc``) by their information; the mass is the ideal-gas value at the fused
    temperature; status ``implausible_temperature`` when the fused temperature leaves the
    physical band or its prior by more than 4 sigmas, or the IVC pressure is far from the
    intake pressure; ``method = "hgo"``, per-cycle diagnostics ``observer_weight``,
    ``data_information_share``, ``observer_temperature`` [K], ``observer_temperature_std``
    [K], ``observer_status``, ``birge_ratio``, ``prior_mass`` [kg], ``lam``, ``sigma``,
    ``noise_standard_error``, ``description_standard_error``, ``budget`` (dict of one-sigma
    mass shifts [kg]), ``drift``, ``drift_std``. What follows describes
    ``configuration="paper"``, the paper-faithful observer (what ``reproduce`` runs).

    For each cycle (row of ``pressure_2d``) the observer is enabled at the window start
    (IVC) and runs to the window end; the per-sample mass :math:`\hat m` (eq. 27) is
    reduced to one number per cycle:

    * settled angle :math:`\theta_s`: the first angle after which
      :math:`|\hat m - \hat m_{end}| \le` ``settle_band`` :math:`|\hat m_{end}|`
      (:func:`~.settling.settled_start_index`);
    * mass: the **mean** of :math:`\hat m` over :math:`[\theta_s, \theta_{end}]` (less
      noise-sensitive than the final value, which is in ``diagnostics["final_mass"]``);
    * status ``"ok"`` if the settled span :math:`\theta_{end} - \theta_s \ge`
      ``min_settled``, otherwise ``"not_settled"``; ``"bad_input"`` if the window holds a
      non-finite or non-positive pressure (or non-finite heat-release rate);
      ``"diverged"`` if the observer state left the physical domain (see
      :mod:`.kernel`). A failed cycle gets ``mass = NaN`` and never affects
      the others.

    The standard error is NaN: the observer gives no uncertainty of its own (the
    samples of :math:`\hat m` are strongly correlated); ``diagnostics["settled_std"]`` is
    the spread of :math:`\hat m` over the settled part.

    Parameters
    ----------
    theta : array (n,) [rad]
        Uniform, strictly increasing crank angles of the data, firing TDC at 0 (convert
        the paper's 0..720 convention at the edges).
    pressure_2d : array (cycles, n) or (n,) [Pa]
        Measured cylinder pressure, one cycle per row.
    spec : enclosed_mass.models.description.EngineSpec
        Geometry, gas (``r``, ``cv``), heat transfer (``k1``, ``k0``,
        ``wall_temperature``), valve timing (IVC, EVO) and ignition.
    speed_rpm : float [rpm]
    options : EstimateOptions or None
        Common options used: ``window``, ``prior_temperature`` (the ``T0`` below),
        ``keep_traces`` (default True here); ``sigma``, ``prior_temperature_std``,
        ``residual_fraction`` and ``gas="variable"`` are errors (the options layer rejects
        them for hgo; the robust configuration takes its prior's std from
        ``spec.uncertainty.temperature_ivc``). :class:`HgoOptions` in ``extra``: the
        others below.
    **fields : any field of those two, overriding ``options`` (see :func:`resolve_options`)

    Fields:

    window : "compression", "closed" or (start, end) [rad]
        ``"compression"``: IVC to ignition, no heat release (``heat_release_rate`` must be
        None). ``"closed"``: IVC to EVO, needs ``heat_release_rate``. A tuple: that window,
        with ``heat_release_rate`` optional (zero if None).
    lam : float [1/s] or None
        :math:`\lambda`; default :func:`default_lambda` for the data's resolution and speed.
    T0 : float or array (cycles,) [K] or None
        Initial temperature at IVC; default ``spec.boundary.intake_temperature`` (robust: the
        prior's mean and the observer's start, default the engine file's prior temperature).
    heat_release_rate : array (n,) or (cycles, n) [W] or None
        Known heat-release rate on ``theta``.
    scheme : {"rk4", "euler"}
        ``"euler"`` (fixed ``euler_step``) only to reproduce the paper.
    interpolation : {"cubic", "linear"}
        RK4 half-step interpolation of the measured pressure.
    euler_step : float [s]
    settle_band : float [-]
    min_settled : float [rad]
        Minimum settled span for status ``"ok"``.
    gain : array (2,) [-] or None
        :math:`K_0`; default :func:`default_gain`.
    keep_traces : bool
        Keep per-sample arrays in ``result.traces`` (theta, mass, temperature, flag).
        ``False`` (large batches) skips the per-sample temperature and mass arrays; the
        per-cycle reduction (status, settled index, mean and spread of the settled part)
        is compiled (:func:`~.settling.reduce_cycles`) either way and gives the same numbers.

    Returns
    -------
    EstimateResult
        ``method = "hgo"`` (robust), ``"hgo-rk4"`` or ``"hgo-euler"`` (paper); ``parameters`` holds ``lam`` [1/s],
        ``step_lambda`` [-], ``gain``, ``window`` name and angles [rad].

    Raises
    ------
    ValueError
        A bad grid, a window not covered by ``theta``, :math:`h\lambda > 0.5` (message
        with the resolution, speed, lambda and the limit), inconsistent heat-release input.

    References
    ----------
    The paper, eqs. (11), (14), (22)-(27); PAPER-NOTES items 1, 2 and 6.
    """
    o = resolve_options("hgo", options, fields)
    x = o.extra
    T0 = o.prior_temperature if not isinstance(o.prior_temperature, tuple) else np.array(o.prior_temperature)
    keep_traces = True if o.keep_traces is None else o.keep_traces
    theta = np.asarray(theta, dtype=float)
    if theta.ndim != 1 or theta.size < 5 or not np.all(np.isfinite(theta)):
        raise ValueError("theta [rad] must be a finite 1-D array with at least 5 samples")
    dth = uniform_step(theta)
    p = as_cycles(pressure_2d, theta.size)
    name, sl = _window_slice(theta, dth, spec, o.window, x.heat_release_rate)
    q = _window_heat_release(x.heat_release_rate, p.shape, sl)
    if x.configuration == "robust":  # T0 None: the engine file's IVC-temperature prior
        cycles, params, traces = robust_estimate(
            theta, p, spec, speed_rpm, window=o.window, lam=x.lam, T0=T0, heat_release_rate=x.heat_release_rate,
            gain=x.gain, interpolation=x.interpolation, min_settled=float(x.min_settled), keep_traces=keep_traces,
            settings=o.settings)
        return EstimateResult(tuple(cycles), "hgo", params, traces)
    return _paper_estimate(theta[sl], p[:, sl], q, dth, spec, speed_rpm, name, x,
                           spec.boundary.intake_temperature if T0 is None else T0, keep_traces, o.settings)


def _window_slice(theta, dth, spec, window, heat_release_rate):
    """(window name, its slice of ``theta``), the heat-release input checked against the window."""
    name, start, end = resolve_window(spec, window)
    if name == "compression" and heat_release_rate is not None:
        raise ValueError(
            "window='compression' runs without heat release (IVC to ignition); pass "
            "window='closed' to use heat_release_rate"
        )
    if name == "closed" and heat_release_rate is None:
        raise ValueError("window='closed' (IVC to EVO) needs heat_release_rate [W]")
    i0, i1 = window_indices(theta, start, end, dth)
    return name, slice(i0, i1 + 1)


def _window_heat_release(heat_release_rate, shape, sl):
    """The heat-release rate [W] on the window (None without one); ``shape`` (cycles, n) of the data."""
    if heat_release_rate is None:
        return None
    q = np.asarray(heat_release_rate, dtype=float)
    ncyc, n = shape
    if q.shape not in ((n,), (ncyc, n)):
        raise ValueError(f"heat_release_rate [W] must have shape ({n},) or ({ncyc}, {n}), got {q.shape}")
    return q[..., sl]


def _paper_estimate(th, pw, q, dth, spec, speed_rpm, name, x, T0, keep_traces, settings):
    """``configuration="paper"`` on the window (``th`` [rad], ``pw`` [Pa], ``q`` [W] or None):
    the observer run, its compiled per-cycle reduction, the EstimateResult."""
    method = x.scheme
    lam = x.lam
    if lam is None:
        lam = default_lambda(dth, speed_rpm, settings.default_lambda_per_rad,
                             step=None if method == "rk4" else x.euler_step, max_step_lambda=settings.max_step_lambda)
    g, ht, gas = spec.geometry, spec.heat_transfer, spec.gas
    st = _observe_states(
        th, pw, g, speed_rpm, gas.r, gas.cv, ht.k1, ht.k0, ht.wall_temperature, T0,
        lam=lam, heat_release_rate=q, gain=x.gain, method=method, interpolation=x.interpolation,
        euler_step=x.euler_step, settings=settings,
    )
    ncyc = pw.shape[0]
    bad_q = np.zeros(ncyc, dtype=np.bool_)
    if q is not None:
        bad_q |= ~np.all(np.isfinite(np.broadcast_to(q, pw.shape)), axis=1)
    red = CycleReduction(np.empty(ncyc, np.int8), *(np.empty(ncyc, np.int64) for _ in range(3)),
                         *(np.empty(ncyc) for _ in range(3)))
    cg = st.coefficients
    # contiguous and writeable (as the runner's copy): a strided or read-only window would compile
    # the reduction once more
    reduce_cycles(kernel_array(pw), bad_q, ObserverOutput(st.z1, st.z2, st.flag), cg.z2_scale, cg.volume,
                  float(gas.r), float(x.settle_band), th, float(x.min_settled), red)
    mname = f"hgo-{method}"
    cycles = _paper_cycles(red, st, th, pw, spec, speed_rpm, mname)
    params = {
        "lam": st.lam, "step_lambda": st.step_lambda, "gain": st.gain, "window": name,
        "window_angles": (float(th[0]), float(th[-1])), "interpolation": x.interpolation,
        "settle_band": x.settle_band, "min_settled": x.min_settled,
    }
    traces = None
    if keep_traces:
        T, m = _temperature_mass(st, gas.r)
        traces = {"theta": th, "mass": m, "temperature": T, "flag": st.flag}
    return EstimateResult(tuple(cycles), mname, params, traces)


def _paper_cycles(red, st, th, pw, spec, speed_rpm, mname):
    """One CycleEstimate per cycle (the API) from the compiled reduction's numbers."""
    g = spec.geometry
    V0 = geo.volume(th[0], g.bore, g.stroke, g.rod, g.compression_ratio)
    omega = geo.angular_speed(speed_rpm)
    win = (float(th[0]), float(th[-1]))
    nan = float("nan")
    lam_, hl_ = st.lam, st.step_lambda
    th_l = th.tolist()
    p0 = pw[:, 0].tolist()
    r_gas = spec.gas.r
    cycles = []
    append = cycles.append
    for c, cd, wh, ni, k, fm, mu, sd in zip(range(pw.shape[0]), *(a.tolist() for a in red)):
        if cd == R_BAD_INPUT:
            diag = {"lam": lam_, "step_lambda": hl_, "first_bad_angle": th_l[wh]}
            append(CycleEstimate(nan, nan, "bad_input", nan, nan, win, mname, diag))
            continue
        if cd == R_DIVERGED:
            diag = {"lam": lam_, "step_lambda": hl_, "diverged_angle": th_l[wh]}
            append(CycleEstimate(nan, nan, "diverged", nan, nan, win, mname, diag))
            continue
        diag = {"lam": lam_, "step_lambda": hl_, "implausible_samples": ni, "final_mass": fm}
        if cd == R_NEVER_SETTLED:
            diag["settled_span"] = 0.0
            append(CycleEstimate(nan, nan, "not_settled", nan, nan, win, mname, diag))
            continue
        diag["settled_span"] = float(th[-1] - th[k])
        diag["settling_time"] = float((th[k] - th[0]) / omega)
        if cd == R_SHORT_SPAN:
            append(CycleEstimate(nan, nan, "not_settled", nan, nan, win, mname, diag))
            continue
        diag["settled_std"] = sd
        t_ivc = float(p0[c] * V0 / (r_gas * mu))
        append(CycleEstimate(mu, nan, "ok", t_ivc, th_l[k], win, mname, diag))
    return cycles
