"""Per-cycle cost and accuracy of the MLE, compiled solver against the scipy path (issue 11).

Plant: the virtual engine (enclosed_mass.models.virtual_engine, paper engine with its default constant gas,
3000 rpm, IMEP 6 bar, 0.1 deg, Woschni), one cycle repeated with white noise of 0.05 bar;
the estimator's defaults (engine file's gas, unknowns, 15 K IVC-temperature prior), sigma
given. Both paths run in this process, on one core (numba and BLAS threads 1), on the same
noisy traces:

- before: the scipy path as it was, as options and a set-up (no patching): every-sample RK4
  model (a :class:`FitSetup` of that model and no prebuilt description models, so the
  budget's perturbed models are rebuilt per cycle), scipy ``least_squares`` with
  finite-difference Jacobians (``solver="scipy"``); the budget's sensitivities are the scipy
  fit's model Jacobian at the optimum (the old code took central differences) and its other
  arithmetic is today's, which makes the baseline slightly faster than the old code: the
  ratio is conservative;
- after: ``mle_estimate`` as shipped (1 deg RK4 nodes with dense output on every sample,
  forward-sensitivity Jacobians, the compiled Levenberg-Marquardt loop, warm starts; the
  error budget in one compiled call per cycle, with the fit's Jacobians, the motored window's
  perturbed models at the settings' ``budget_integration_step`` checked against the fit at every
  cycle (``budget_step_tolerance``), the models built once per engine, speed, grid and settings
  and kept across calls). The baseline shares today's budget code (compiled), so its ratio is
  smaller than against the code before; ``--original REV`` gives that one.

Printed per window: CPU ms per cycle (process time, best of 3 interleaved passes; the wall
time too, which on a shared machine includes waiting for a core), the ratio, the
targets (compression <= 1 ms, closed <= 10 ms, >= 50x), the accuracy of both paths (mean
and RMS difference of the masses between them, in mg and in standard errors; RMS error
against the plant's trapped mass), how often the compiled solver fell back to scipy, and
the ``decimate`` options: time per cycle and the Cramer-Rao bound of the mass relative to
every sample.

With ``--original REV`` (e.g. the commit before a speed-up) the same traces also go through
that revision's sources (``git archive``, in a subprocess, one core, run first): the code as it
was, budget arithmetic included; printed: its CPU ms per cycle, the ratio, and the agreement of
the results (largest |mass difference| in standard errors, largest relative standard-error
difference, equal statuses and messages). A first call on a new engine, speed or grid also
builds the models: its extra cost is printed per window.

Run:  python benchmarks/bench_mle.py [cycles, default 20] [--original REV]
"""

from __future__ import annotations

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import json  # noqa: E402
import math  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numba  # noqa: E402
import numpy as np  # noqa: E402

from enclosed_mass.models import virtual_engine as E  # noqa: E402
from enclosed_mass.models.closed_model import closed_model  # noqa: E402
from enclosed_mass.models.description import load_engine  # noqa: E402
from enclosed_mass.estimators import mle  # noqa: E402
from enclosed_mass.estimators import setup as fit_setups  # noqa: E402
from enclosed_mass.estimators.options import resolve_options  # noqa: E402
from enclosed_mass.estimators.base import resolve_window, window_indices  # noqa: E402
from enclosed_mass.models.closed_model import ModelParameters  # noqa: E402
from enclosed_mass.estimators.bound import cramer_rao_bound, information_set  # noqa: E402
from enclosed_mass.estimators.ideal_gas import engine_prior_temperature  # noqa: E402

DEG = math.pi / 180
SPEED = 3000.0
SIGMA = 0.05e5
TARGET_MS = {"compression": 1.0, "closed": 10.0}
#: [ms] per cycle when issue 11 was filed (its table), the reference of its 50x
ISSUE_MS = {"compression": 52.0, "closed": 1420.0}
REPEATS = 3


def baseline_setup(theta, spec, window, kw) -> fit_setups.FitSetup:
    """The set-up of the scipy path as it was before the compiled solver: the every-sample RK4
    model of the window and no prebuilt description models (the budget builds them per cycle)."""
    o = resolve_options("mle", None, dict(window=window, solver="scipy", **kw))
    key = mle.setup_key(theta, spec, SPEED, o)
    th = np.frombuffer(key[3], dtype=float)
    every = closed_model(spec, SPEED, th, gas=o.gas, residual_fraction=o.residual_fraction, integration_step=None)
    return fit_setups.FitSetup(("mle",), key, (every, None))


def timed(fn, repeats=1):
    """Best (CPU time [s], wall time [s]) of ``repeats`` calls and the last result: on a shared
    machine the process CPU time is the cost on one core, the wall time includes waiting."""
    cpu, wall, out = math.inf, math.inf, None
    for _ in range(repeats):
        c, t = time.process_time(), time.perf_counter()
        out = fn()
        cpu, wall = min(cpu, time.process_time() - c), min(wall, time.perf_counter() - t)
    return cpu, wall, out


def interleaved(before, after, repeats):
    """Best times of both, run alternately so that both see the same machine load."""
    tb, ta = [math.inf, math.inf], [math.inf, math.inf]
    for _ in range(repeats):
        c, w, out_b = timed(before)
        tb = [min(tb[0], c), min(tb[1], w)]
        c, w, out_a = timed(after)
        ta = [min(ta[0], c), min(ta[1], w)]
    return tb, ta, out_b, out_a


def masses(result):
    final = np.array([c.mass for c in result])
    fit = np.array([c.diagnostics.extras.get("mass", math.nan) if hasattr(c.diagnostics, "extras") else math.nan
                    for c in result])
    se = np.array([c.diagnostics.extras.get("mass_std", math.nan) if hasattr(c.diagnostics, "extras") else math.nan
                   for c in result])
    return final, fit, se


_ORIGINAL = """
import json, sys, time, numpy as np
from enclosed_mass.models.description import load_engine
from enclosed_mass.estimators.mle import mle_estimate
d = np.load(sys.argv[1]); spec = load_engine("paper-si-1.2")
out = {}
for window in ("compression", "closed"):
    mle_estimate(d["theta"], d["p"][:2], spec, float(d["speed"]), window=window, sigma=float(d["sigma"]))
    best, res = min((_timed(lambda: mle_estimate(d["theta"], d["p"], spec, float(d["speed"]), window=window,
                                                 sigma=float(d["sigma"]))) for _ in range(int(sys.argv[2]))),
                    key=lambda x: x[0])
    out[window] = {"ms": 1e3 * best / d["p"].shape[0], "mass": [c.mass for c in res],
                   "se": [c.standard_error for c in res], "status": [c.status for c in res],
                   "message": [c.message for c in res]}
print(json.dumps(out))
"""
_TIMED = ("def _timed(f):\n    c = time.process_time(); r = f(); return time.process_time() - c, r\n"
          "")


def original_results(revision, theta, p):
    """CPU ms per cycle of ``mle_estimate`` at ``revision`` (its own sources) and its per-cycle
    masses, standard errors, statuses and messages, per window."""
    repo = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        archive = subprocess.run(["git", "-C", str(repo), "archive", revision, "src"], check=True,
                                 capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        np.savez(Path(tmp) / "traces.npz", theta=theta, p=p, speed=SPEED, sigma=SIGMA)
        env = dict(os.environ, PYTHONPATH=str(Path(tmp) / "src"))
        code = "import time\n" + _TIMED + _ORIGINAL
        out = subprocess.run([sys.executable, "-c", code, str(Path(tmp) / "traces.npz"), str(REPEATS)], env=env,
                             check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def agreement(result, reference):
    """Largest |mass difference| / standard error and relative SE difference over the cycles
    ok in both, and the counts of equal statuses and messages, against ``reference``
    (:func:`original_results` of one window)."""
    dm, ds = [], []
    for c, m, s, st in zip(result, reference["mass"], reference["se"], reference["status"]):
        if c.ok and st == "ok":
            dm.append(abs(c.mass - m) / s)
            ds.append(abs(c.standard_error / s - 1))
    same_status = sum(c.status == st for c, st in zip(result, reference["status"]))
    same_message = sum(c.message == msg for c, msg in zip(result, reference["message"]))
    return (max(dm, default=math.nan), max(ds, default=math.nan), same_status, same_message)


def main(n_cycles=20, original=None):
    numba.set_num_threads(1)
    spec = load_engine("paper-si-1.2")
    t = time.perf_counter()
    trace, summ = E.solve_operating_point(spec, SPEED, 6e5, resolution=0.1 * DEG)
    print(f"plant: {SPEED:g} rpm, IMEP 6 bar, 0.1 deg, trapped mass {summ.trapped_mass * 1e6:.2f} mg "
          f"({time.perf_counter() - t:.1f} s); {n_cycles} cycles, noise {SIGMA * 1e-5:g} bar; "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (shared machine: times vary)")
    truth = summ.trapped_mass
    theta = trace.theta
    rng = np.random.default_rng(20261215)
    p = trace.pressure[None, :] + SIGMA * rng.standard_normal((n_cycles, theta.size))
    kw = dict(sigma=SIGMA)
    cycle_ms_6000 = 2 * 60e3 / 6000.0
    orig = original_results(original, theta, p) if original else {}
    if orig:
        print(f"revision {original} (its own sources, same traces): CPU ms per cycle "
              + ", ".join(f"{k} {v['ms']:.2f}" for k, v in orig.items()))
    for window in ("compression", "closed"):
        mle.mle_estimate(theta, p[:2], spec, SPEED, window=window, **kw)  # compile
        before = baseline_setup(theta, spec, window, kw)

        def run_before(window=window, before=before):
            return mle.mle_estimate(theta, p, spec, SPEED, window=window, solver="scipy", setup=before, **kw)

        (cpu_old, wall_old), (cpu_new, wall_new), old, new = interleaved(
            run_before, lambda window=window: mle.mle_estimate(theta, p, spec, SPEED, window=window, **kw), REPEATS)
        cpu_fit, wall_fit, _ = timed(lambda window=window: _fits_only(theta, p, spec, window, kw), repeats=REPEATS)
        ms_old, ms_new, ms_fit = (1e3 * x / n_cycles for x in (cpu_old, cpu_new, cpu_fit))
        wall_ms = [1e3 * x / n_cycles for x in (wall_old, wall_new, wall_fit)]
        f_old, fit_old, se = masses(old)
        f_new, fit_new, _ = masses(new)
        fallback = sum(c.diagnostics.extras.get("scipy_fallback", 0.0) for c in new if hasattr(c.diagnostics, "extras"))
        d_fit = fit_new - fit_old
        d_final = f_new - f_old
        print(f"\n== mle, window {window} ==")
        print(f"CPU time per cycle (best of {REPEATS}): before {ms_old:.1f} ms, after {ms_new:.2f} ms (the fits "
              f"alone {ms_fit:.2f} ms): ratio {ms_old / ms_new:.0f}x (target <= {TARGET_MS[window]:g} ms: "
              f"{'met' if ms_new <= TARGET_MS[window] else 'NOT met'}; the issue's 50x was against its "
              f"{ISSUE_MS[window]:g} ms: {ISSUE_MS[window] / ms_new:.0f}x); a cycle at 6000 rpm lasts "
              f"{cycle_ms_6000:.0f} ms")
        print(f"wall time per cycle: before {wall_ms[0]:.1f} ms, after {wall_ms[1]:.2f} ms (fits {wall_ms[2]:.2f} ms)")
        if window in orig:
            ref = orig[window]
            dm, ds, same_status, same_message = agreement(new, ref)
            print(f"against revision {original}: {ref['ms']:.2f} ms -> {ms_new:.2f} ms CPU per cycle, ratio "
                  f"{ref['ms'] / ms_new:.1f}x (its own process, run before these); results: |mass difference| <= "
                  f"{dm:.1e} standard errors, standard errors within {ds:.1e} relative, statuses equal "
                  f"{same_status}/{n_cycles}, messages equal {same_message}/{n_cycles}")
        fit_setups.clear_cache()  # a first call on a new engine, speed or grid builds its models
        cpu_cold, _, _ = timed(lambda window=window: mle.mle_estimate(theta, p, spec, SPEED, window=window, **kw))
        print(f"first call (models built): {1e3 * (cpu_cold - cpu_new):.1f} ms more per call, i.e. "
              f"{1e3 * cpu_cold / n_cycles:.2f} ms per cycle over these {n_cycles} cycles")
        print(f"statuses before {_count(old)}, after {_count(new)}; compiled solver fell back to scipy in "
              f"{fallback:.0f} of {n_cycles} cycles")
        print(f"fitted mass, after - before: mean {np.nanmean(d_fit) * 1e6:+.2e} mg, RMS "
              f"{_rms(d_fit) * 1e6:.2e} mg = {_rms(d_fit / se):.1e} standard errors (median SE "
              f"{np.nanmedian(se) * 1e6:.2f} mg)")
        print(f"reported mass, after - before: mean {np.nanmean(d_final) * 1e6:+.2e} mg, "
              f"RMS {_rms(d_final) * 1e6:.2e} mg")
        print(f"RMS error against the plant: before {_rms(f_old - truth) / truth * 100:.2f} %, after "
              f"{_rms(f_new - truth) / truth * 100:.2f} % (fitted masses {_rms(fit_old - truth) / truth * 100:.2f} % / "
              f"{_rms(fit_new - truth) / truth * 100:.2f} %)")
        _decimation(theta, p, spec, window, kw, new, truth)


def _fits_only(theta, p, spec, window, kw):
    """The per-cycle fits of mle_estimate without the post-fit budget (cold starts)."""
    name, a, b = resolve_window(spec, window)
    i0, i1 = window_indices(theta, a, b, theta[1] - theta[0])
    th = theta[i0:i1 + 1]
    model = mle.fitted_model(spec, SPEED, th, residual_fraction=0.05, motored=name != "closed")
    names = information_set(mle.DEFAULT_UNKNOWNS[name])
    cb = spec.combustion
    t_prior = engine_prior_temperature(spec, 0.05)
    for c in range(p.shape[0]):
        seg = p[c, i0:i1 + 1]
        m0 = model.mass_from_state(float(np.mean(seg[:5])), t_prior)
        q0 = cb.lhv * m0 * 0.95 / (1 + cb.afr_stoich * cb.air_fuel_equivalence) if name == "closed" else 0.0
        start = ModelParameters(mass=m0, temperature_ivc=t_prior, heat_release=q0, ignition=cb.ignition,
                                    duration=cb.duration, wiebe_m=cb.wiebe_m)
        mle.fit_cycle(model, seg, start, names, kw["sigma"], prior_temperature=t_prior, prior_temperature_std=15.0)


def _decimation(theta, p, spec, window, kw, reference, truth):
    """decimate = 1, 2, 4, 8: time per cycle and the Cramer-Rao bound relative to every sample."""
    ok = [c for c in reference if c.ok and hasattr(c.diagnostics, "extras")]
    if not ok:
        return
    name, a, b = resolve_window(spec, window)
    i0, i1 = window_indices(theta, a, b, theta[1] - theta[0])
    names = information_set(mle.DEFAULT_UNKNOWNS[name])
    # closed-window cycles that fell back to the compression window carry no Wiebe parameters
    ok = [c for c in ok if all(n in c.diagnostics.extras for n in names)]
    if not ok:
        print(f"decimate: no {name}-window cycle kept its own fit (all fell back): bound table skipped")
        return
    d0 = ok[0].diagnostics.extras
    start = ModelParameters(mass=d0["mass"], temperature_ivc=d0["temperature_ivc"])
    at = start.with_vector(names, [float(np.median([c.diagnostics.extras[n] for c in ok])) for n in names])
    bounds = {}
    print("decimate | CPU ms per cycle | Cramer-Rao bound of the mass [%] (x every sample) | RMS error of the fitted "
          "masses against the plant [%]")
    for dec in (1, 2, 4, 8):
        th = theta[i0:i1 + 1:dec]
        model = closed_model(spec, SPEED, th)
        bound = cramer_rao_bound(model, at, names[2:], SIGMA, prior_temperature_std=15.0).relative
        bounds[dec] = bound
        t, _, res = timed(lambda dec=dec: mle.mle_estimate(theta, p, spec, SPEED, window=window, decimate=dec, **kw),
                          repeats=REPEATS)
        fits = np.array([c.diagnostics.extras["mass"] for c in res if hasattr(c.diagnostics, "extras")
                         and "mass" in c.diagnostics.extras])
        print(f"{dec:8d} | {1e3 * t / p.shape[0]:16.2f} | {bound * 100:8.2f} ({bound / bounds[1]:.2f}x) | "
              f"{_rms(fits - truth) / truth * 100:.2f}")


def _count(result):
    s = [c.status for c in result]
    return {k: s.count(k) for k in sorted(set(s))}


def _rms(x):
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x**2))) if x.size else math.nan


if __name__ == "__main__":
    argv = sys.argv[1:]
    rev = None
    if "--original" in argv:
        i = argv.index("--original")
        rev = argv[i + 1]
        del argv[i:i + 2]
    main(int(argv[0]) if argv else 20, rev)
