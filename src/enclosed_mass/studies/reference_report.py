"""Report of a calibration to bench reference masses (markdown + PNG).

:func:`write_reference_report` writes ``reference_calibration.md`` and
``reference_calibration.png`` for a :class:`~enclosed_mass.calibrate.reference.ReferenceCalibration`:
reference against estimate per point before and after calibration, the leave-one-point-out
errors with their standard errors, the fitted quantities with standard errors, the points
left out and the warnings. Edge units (mg, K, deg, bar) only here.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..physics.angles import DEG_PER_RAD

__all__ = ["write_reference_report", "reference_markdown", "plot_reference_calibration", "plot_mass_smoothness",
           "virtual_engine_points",
           "cantera_plant_points", "cantera_file_spec", "MAP_POINTS", "CANTERA_MAP"]

MAP_POINTS = ((1500, 0.5e5), (1500, 0.9e5), (2500, 0.6e5), (2500, 1.0e5), (3500, 0.7e5), (3500, 0.95e5))
"""(speed [rpm], intake pressure [Pa]) of the six steady points of :func:`virtual_engine_points`."""


def virtual_engine_points(spec, *, compression_ratio_error=0.5, cv_error=0.02, wall_varies=True, sigma=0.03e5,
                          cycles=12, resolution_deg=1.0, seed=12, map_points=MAP_POINTS, reference_error=True):
    """Steady points of the project's virtual engine as a plant that the engine file gets wrong.

    The plant has the compression ratio ``compression_ratio_error`` above the file's, cv
    ``cv_error`` (relative) above it, and, with ``wall_varies``, a wall temperature
    400 K + 40 K per 1000 rpm above 1500 rpm + 100 K per 0.5 bar above 0.5 bar intake, so its
    IVC temperature rises over the map. The plant shares code with the estimators. With
    ``reference_error`` each reference carries a drawn error of its 0.5 % std (as
    :func:`cantera_plant_points`).

    Returns
    -------
    (points, data, truth)
        ReferencePoint per point (trapped reference: the plant's trapped mass, with its error
        when ``reference_error``; 0.5 % std),
        (theta [rad], pressure (cycles, n) [Pa] with white noise ``sigma``) per point,
        (trapped mass [kg], IVC temperature [K]) per point.
    """
    import dataclasses

    from ..models.virtual_engine import default_point, simulate_cycle
    from ..calibrate.bench_reference import ReferencePoint

    plant = spec.replace(
        geometry=dataclasses.replace(spec.geometry, compression_ratio=spec.geometry.compression_ratio
                                     + compression_ratio_error),
        gas=dataclasses.replace(spec.gas, cv=spec.gas.cv * (1.0 + cv_error)))
    rng = np.random.default_rng(seed)
    points, data, truth = [], [], []
    for row, (n, p_im) in enumerate(map_points, start=1):
        wall = 400.0 + (40.0 * (n - 1500) / 1000 + 100.0 * (p_im - 0.5e5) / 0.5e5 if wall_varies else 0.0)
        pl = plant.replace(heat_transfer=dataclasses.replace(plant.heat_transfer, wall_temperature=wall))
        trace, summary = simulate_cycle(pl, default_point(pl, n, intake_pressure=p_im),
                                        resolution=math.radians(resolution_deg))
        pressure = trace.pressure[None, :] + rng.normal(0.0, sigma, (cycles, trace.theta.size))
        error = rng.normal(0.0, 0.005) if reference_error else 0.0
        points.append(ReferencePoint(file=Path(f"plant-{n}rpm-{p_im * 1e-5:g}bar"), speed_rpm=float(n),
                                     reference_mass=summary.trapped_mass * (1.0 + error), reference_kind="trapped",
                                     reference_std=0.005 * summary.trapped_mass, row=row))
        data.append((trace.theta, pressure))
        truth.append((summary.trapped_mass, summary.temperature_ivc))
    return points, data, truth

CANTERA_MAP = ((1500.0, 3e5), (1500.0, 7e5), (2500.0, 4e5), (2500.0, 8e5), (3500.0, 3.5e5), (3500.0, 6.5e5))
"""(speed [rpm], closed-phase IMEP [Pa]) of the six steady points of :func:`cantera_plant_points`."""


def cantera_plant_state(speed_rpm, imep):
    """IVC temperature [K] and wall temperature [K] of the Cantera plant over the map: both
    rise with speed and load (12 K per 1000 rpm and 5 K per bar IMEP above 1500 rpm, 3 bar;
    wall 400 K + 25 K per 1000 rpm + 12 K per bar)."""
    dn, dl = (speed_rpm - 1500.0) / 1000.0, (imep - 3e5) / 1e5
    return 320.0 + 12.0 * dn + 5.0 * dl, 400.0 + 25.0 * dn + 12.0 * dl


def cantera_file_spec(compression_ratio_error=-0.5, cv_error=0.02, speed_rpm=2500.0, imep=5.5e5):
    """The engine file the estimators get against the Cantera plant: ``paper-si-1.2`` with the
    plant's geometry and timing but a compression ratio ``compression_ratio_error`` off the
    plant's (the plant runs 10.3, the file says 9.8) and a constant gas whose r is the plant's
    and whose cv is ``cv_error`` (relative) above the plant's mean compression cv at the map
    centre (:func:`~enclosed_mass.studies.mismatch.matched_gas`)."""
    import dataclasses

    from .mismatch import ENGINE, matched_gas, nominal_plant
    from ..models.description import load_engine

    spec = load_engine(ENGINE)
    nominal = nominal_plant(float(speed_rpm), float(imep))
    r, cv = matched_gas(dataclasses.replace(nominal, compression_ratio=spec.geometry.compression_ratio
                                            - compression_ratio_error))
    return spec.replace(gas=dataclasses.replace(spec.gas, model="constant", r=r, cv=cv * (1.0 + cv_error)))


def cantera_plant_points(*, compression_ratio_error=-0.5, cycles=12, seed=20261215, map_points=CANTERA_MAP,
                         resolution_deg=0.5, reference_rel_std=0.005, reference_error=True):
    """Steady points of the INDEPENDENT Cantera plant (:mod:`enclosed_mass.studies.plants`,
    through :func:`enclosed_mass.studies.mismatch.condition_traces`: propane-air with residual
    gas, Hohenberg wall heat, crevice, double Wiebe; 0.05 bar noise, 16-bit, ``resolution_deg``).

    The plant's compression ratio is the file's 9.8 minus ``compression_ratio_error`` (10.3)
    and its IVC and wall temperatures rise over the map (:func:`cantera_plant_state`); the
    file's cv is 2 % off (:func:`cantera_file_spec`).

    With ``reference_error`` each reference is the plant's trapped mass with a Gaussian error of
    its stated std drawn (seeded), as a bench's meter has: the calibration's standard error
    counts the references' stated uncertainty, so exact references would make any coverage
    against the plant's mass look better than it is.

    Returns
    -------
    (points, data, truth, spec)
        ReferencePoint per point (trapped reference: the plant's trapped mass, with its error
        when ``reference_error``; ``reference_rel_std`` std), (theta [rad], pressure (cycles, n) [Pa]) per point,
        (trapped mass [kg], IVC temperature [K]) per point, the engine file (EngineSpec).
    """
    from ..calibrate.bench_reference import ReferencePoint
    from .mismatch import MismatchCondition, condition_traces

    spec = cantera_file_spec(compression_ratio_error)
    cr = spec.geometry.compression_ratio - compression_ratio_error
    points, data, truth = [], [], []
    for row, (n, imep) in enumerate(map_points, start=1):
        t_ivc, wall = cantera_plant_state(n, imep)
        cond = MismatchCondition(f"{n:g} rpm {imep * 1e-5:g} bar", "reference", speed_rpm=float(n), imep=float(imep),
                                 plant=(("compression_ratio", cr), ("temperature_ivc", t_ivc),
                                        ("wall_temperature", wall)),
                                 resolution=math.radians(resolution_deg))
        tr = condition_traces(cond, cycles, seed + 7919 * row)
        error = np.random.default_rng(seed + row).normal(0.0, reference_rel_std) if reference_error else 0.0
        points.append(ReferencePoint(file=Path(f"cantera-{n:g}rpm-{imep * 1e-5:g}bar"), speed_rpm=float(n),
                                     reference_mass=float(tr["truth"]) * (1.0 + error), reference_kind="trapped",
                                     reference_std=reference_rel_std * float(tr["truth"]), row=row))
        data.append((tr["theta"], tr["pressure"]))
        truth.append((float(tr["truth"]), float(tr["temperature_ivc"])))
    return points, data, truth, spec


_EDGE = {"temperature_ivc_offset": ("IVC temperature offset a0 (above the intake temperature)", 1.0, "K"),
         "temperature_ivc_per_rpm": ("IVC temperature per 1000 rpm a1", 1000.0, "K"),
         "temperature_ivc_per_pa": ("IVC temperature per bar of IVC pressure a2", 1e5, "K"),
         "compression_ratio": ("effective compression ratio", 1.0, "-"),
         "tdc_phase": ("TDC phase (file angle of the true TDC)", DEG_PER_RAD, "deg"),
         "cv_scale": ("cv scale", 1.0, "-"),
         "residual_fraction": ("residual gas fraction (fresh-air references)", 1.0, "-"),
         "pegging": ("pressure level error (pegging), subtracted from the data", 1e-5, "bar")}


def reference_markdown(cal, title: str = "Calibration to bench reference masses") -> str:
    """Markdown text of the report."""
    lines = [f"# {title}", "",
             f"Estimator `{cal.method}`, {cal.window} window, {len(cal.points)} point(s) used, "
             f"{len(cal.left_out)} left out; map centre N0 = {cal.speed_center:.0f} rpm, "
             f"p0 = {cal.load_center * 1e-5:.3f} bar (mean-cycle pressure at IVC).", "",
             "## Fitted quantities", "",
             "| quantity | prior | prior std | fitted | standard error | posterior / prior std |",
             "|---|---|---|---|---|---|"]
    for n in cal.names:
        label, f, unit = _EDGE[n]
        lines.append(f"| {label} [{unit}] | {cal.prior_mean[n] * f:.4g} | {cal.prior_std[n] * f:.3g} | "
                     f"{cal.values[n] * f:.4g} | {cal.std[n] * f:.3g} | {cal.std[n] / cal.prior_std[n]:.2f} |")
    lines += ["", "## Points", "",
              "| row | file | speed [rpm] | p_IVC [bar] | reference trapped [mg] | before [mg] | error before | "
              "after [mg] | error after | left out [mg] | left-out error | left-out SE | T_IVC [K] |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    single = len(cal.points) == 1
    for p in cal.points:
        left = ("- | - | -" if single else f"{p.mass_left_out * 1e6:.2f} | {100 * p.error_left_out:+.2f} % | "
                f"{100 * p.left_out_std / p.reference_trapped:.2f} %")
        lines.append(
            f"| {p.row} | {Path(p.file).name} | {p.speed_rpm:g} | {p.load_pressure * 1e-5:.3f} | "
            f"{p.reference_trapped * 1e6:.2f} ± {p.reference_std * 1e6:.2f} | {p.mass_before * 1e6:.2f} | "
            f"{100 * p.error_before:+.2f} % | {p.mass_after * 1e6:.2f} | {100 * p.error_after:+.2f} % | "
            f"{left} | {p.temperature_ivc:.1f} |")
    if len(cal.points) > 1:
        e_b = np.array([p.error_before for p in cal.points])
        e_l = np.array([p.error_left_out for p in cal.points])
        z = np.array([(p.mass_left_out - p.reference_left_out) / math.hypot(p.left_out_std, p.reference_std)
                      for p in cal.points])
        lines += ["", f"RMS error before {100 * np.sqrt(np.mean(e_b ** 2)):.2f} %, leave-one-point-out "
                      f"{100 * np.sqrt(np.mean(e_l ** 2)):.2f} % (max |.| {100 * np.max(np.abs(e_l)):.2f} %); "
                      f"left-out |error| <= 1.96 x (left-out SE (+) reference std) on {int(np.sum(np.abs(z) <= 1.96))} of {z.size} points."]
    else:
        lines += ["", "One point: the calibrated estimate reproduces the reference by construction; no "
                      "leave-one-point-out error exists. Read what the calibration had to change."]
    if cal.left_out:
        lines += ["", "## Left out", ""] + [f"- {why}" for _, _, why in cal.left_out]
    lines += ["", "## Warnings", ""] + ([f"- {w}" for w in cal.warnings] or ["- none"])
    lines += ["", "The engine file gets the compression ratio and cv in place; the IVC-temperature model, the TDC "
                  "phase and pegging are in its `[calibration]` table, which `estimate --engine` applies itself. "
                  f"Its `[uncertainty] temperature_ivc_K` ({cal.spec.uncertainty.temperature_ivc:.2f} K) is the "
                  "calibration's standard error at a point it was not fitted on, as a temperature (the fitted "
                  "quantities' covariance propagated); mle, ekf and ukf do not count the compression ratio, TDC "
                  "phase, cv level and wall temperature again."]
    return "\n".join(lines) + "\n"


def plot_reference_calibration(cal, path) -> Path:
    """Reference against estimate per point (before, after, left out) and the relative errors."""
    from ..plots import new_figure, save_figure

    ref = np.array([p.reference_trapped for p in cal.points]) * 1e6
    fig, (ax1, ax2) = new_figure(1, 2, figsize=(10, 4))
    for key, label, mk in (("mass_before", "engine file as it is", "o"), ("mass_after", "calibrated (all points)", "s"),
                           ("mass_left_out", "calibrated without the point", "^")):
        ax1.plot(ref, [getattr(p, key) * 1e6 for p in cal.points], mk, mfc="none", label=label)
    lo, hi = ref.min() * 0.9, ref.max() * 1.1
    ax1.plot([lo, hi], [lo, hi], "k-", lw=0.8)
    ax1.set_xlabel("reference trapped mass [mg]")
    ax1.set_ylabel("estimated mass [mg]")
    ax1.legend(fontsize=8)
    x = np.arange(len(cal.points))
    ax2.bar(x - 0.2, [100 * p.error_before for p in cal.points], 0.4, label="before")
    ax2.errorbar(x + 0.2, [100 * p.error_left_out for p in cal.points],
                 yerr=[196 * p.left_out_std / p.reference_trapped for p in cal.points], fmt="^", color="tab:green",
                 label="left out (95 % interval)")
    ax2.axhline(0, color="k", lw=0.8)
    ax2.set_xticks(x, [f"{p.speed_rpm:g} rpm\n{p.load_pressure * 1e-5:.2f} bar" for p in cal.points], fontsize=7)
    ax2.set_ylabel("error against the reference [%]")
    ax2.legend(fontsize=8)
    fig.suptitle(f"calibration to reference masses ({cal.method})")
    fig.tight_layout()
    return save_figure(fig, path)


def write_reference_report(cal, folder, title: str = "Calibration to bench reference masses") -> Path:
    """Write ``reference_calibration.md`` and ``.png`` into ``folder``; returns the markdown path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    png = plot_reference_calibration(cal, folder / "reference_calibration.png")
    md = folder / "reference_calibration.md"
    from ..output_files import atomic_write_text

    atomic_write_text(md, reference_markdown(cal, title) + f"\n![reference vs estimate]({png.name})\n")
    return md


def plot_mass_smoothness(scans, path, title="the estimator's mass of one point against each calibrated quantity") -> Path:
    """The point's estimated mass against each quantity near the prior (one panel per quantity),
    with the calibration's finite-difference step marked: where the curve has steps or kinks
    finer than that step (the MLE's noise reweighting switching, a nuisance on its bound), a
    Gauss-Newton on forward differences cannot settle.

    Parameters
    ----------
    scans : dict name -> (offsets (k,) in edge units, masses (k,) [kg], step in edge units, unit str)
    path : output PNG
    """
    from ..plots import new_figure, save_figure

    fig, axes = new_figure(1, len(scans), figsize=(3.4 * len(scans), 3.2), squeeze=False)
    for ax, (name, (x, m, step, unit)) in zip(axes[0], scans.items()):
        m = np.asarray(m, dtype=float) * 1e6
        ax.plot(x, m, ".-", lw=0.8)
        ax.axvspan(0.0, step, color="tab:orange", alpha=0.2, label="finite-difference step")
        ax.set_xlabel(f"{name} - prior [{unit}]")
        ax.set_ylabel("mass [mg]")
    axes[0][0].legend(fontsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)
