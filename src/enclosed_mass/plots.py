"""The library's figures (a simulated cycle, the calibration, per-cycle estimates); report
figures of the studies are in :mod:`enclosed_mass.studies.figures`. Every function takes
results (SI) and writes a PNG; edge units on the axes.

Figures are made without pyplot (:func:`new_figure`), so they render on machines without a
display and importing this module never changes the user's matplotlib backend.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from .physics.angles import DEG_PER_RAD

__all__ = ["plot_cycle", "plot_calibration", "plot_estimates", "save_figure", "new_figure"]


def new_figure(nrows: int = 1, ncols: int = 1, *, figsize=None, constrained_layout: bool = False, **subplots):
    """A figure and its axes, as ``matplotlib.pyplot.subplots`` makes them, but outside pyplot:
    no window, no backend switch, freed when unreferenced (:func:`save_figure` writes it).

    Parameters
    ----------
    nrows, ncols : int
    figsize : (float, float) [in], optional
    constrained_layout : bool
    **subplots : further arguments of :meth:`matplotlib.figure.Figure.subplots` (``squeeze``,
        ``sharex``, ``gridspec_kw``, ...)

    Returns
    -------
    (Figure, Axes or array of Axes)
    """
    fig = Figure(figsize=figsize, layout="constrained" if constrained_layout else None)
    return fig, fig.subplots(nrows, ncols, **subplots)


def _mark_events(ax, summary):
    for ang, label in ((summary.ivc, "IVC"), (summary.evo, "EVO")):
        ax.axvline(ang * DEG_PER_RAD, color="0.6", lw=0.8, ls=":")
        ax.text(ang * DEG_PER_RAD, ax.get_ylim()[1], label, ha="center", va="bottom", fontsize=7, color="0.4")
    if summary.combustion:
        ax.axvline(summary.ignition * DEG_PER_RAD, color="tab:red", lw=0.8, ls=":")


def plot_cycle(trace, summary, path, title: str | None = None) -> Path:
    """Four panels of one simulated cycle: p-theta, log p - log V, T-theta, m-theta.

    Parameters
    ----------
    trace : virtual_engine.Trace
    summary : virtual_engine.Summary
    path : str or Path, PNG to write
    title : str, optional

    Returns
    -------
    Path
    """
    deg = trace.theta * DEG_PER_RAD
    fig, axes = new_figure(2, 2, figsize=(10, 7), constrained_layout=True)
    ax = axes[0, 0]
    ax.plot(deg, trace.pressure * 1e-5, color="k")
    ax.set(xlabel="crank angle [deg, firing TDC = 0]", ylabel="pressure [bar]", xlim=(-360, 360))
    _mark_events(ax, summary)
    ax = axes[0, 1]
    ax.loglog(trace.volume * 1e6, trace.pressure * 1e-5, color="k")
    ax.set(xlabel="volume [cm3]", ylabel="pressure [bar]", title="log p - log V")
    ax = axes[1, 0]
    ax.plot(deg, trace.temperature, color="tab:red")
    ax.set(xlabel="crank angle [deg]", ylabel="temperature [K]", xlim=(-360, 360))
    _mark_events(ax, summary)
    ax = axes[1, 1]
    ax.plot(deg, trace.mass * 1e6, color="tab:blue")
    ax.set(xlabel="crank angle [deg]", ylabel="in-cylinder mass [mg]", xlim=(-360, 360))
    _mark_events(ax, summary)
    for a in axes.flat:
        a.grid(alpha=0.3)
    fig.suptitle(
        title
        or f"{summary.speed_rpm:g} rpm, IMEP {summary.imep_net * 1e-5:.2f} bar, "
        f"trapped mass {summary.trapped_mass * 1e6:.1f} mg ({summary.heat_transfer}, {summary.gas} gas)"
    )
    return save_figure(fig, path, dpi=120)


def plot_calibration(calibration, path) -> Path:
    """Fig. 2-like picture: Woschni vs the reduced law (a), error per operating point (b).

    Parameters
    ----------
    calibration : WallLossCalibration (:mod:`enclosed_mass.calibrate.wall_loss`)
    path : str or Path, PNG to write

    Returns
    -------
    Path
    """
    pts = calibration.points
    fig, (ax1, ax2) = new_figure(1, 2, figsize=(11, 4.5), constrained_layout=True)
    # (a) the extreme points of the map: lowest and highest error
    order = sorted(pts, key=lambda p: p.error)
    for p, color in ((order[0], "tab:blue"), (order[-1], "tab:red")):
        deg = p.theta * DEG_PER_RAD
        lab = f"{p.speed_rpm:g} rpm, {p.imep * 1e-5:g} bar"
        ax1.plot(deg, p.q_woschni * 1e-3, color=color, label=f"Woschni, {lab}")
        ax1.plot(deg, p.q_reduced * 1e-3, color=color, ls="--", label=f"reduced (eq. 8), {lab}")
    ax1.set(xlabel="crank angle [deg]", ylabel="wall loss [kW]", title=f"(a) wall losses, {calibration.phase} phase")
    ax1.legend(fontsize=7)
    ax1.grid(alpha=0.3)
    speeds = sorted({p.speed_rpm for p in pts})
    loads = sorted({p.imep for p in pts})
    for load in loads:
        sel = [p for p in pts if p.imep == load]
        ax2.plot([p.speed_rpm for p in sel], [100 * p.error for p in sel], "o-", label=f"IMEP {load * 1e-5:g} bar")
    ax2.set(xlabel="engine speed [rpm]", ylabel="error [%] (RMS diff / max Woschni)",
            title=f"(b) k1 = {calibration.k1:.3e} m/K, k0 = {calibration.k0:.3e} m/K", xticks=speeds)
    ax2.legend(fontsize=8)
    ax2.grid(alpha=0.3)
    return save_figure(fig, path, dpi=120)


def save_figure(fig, path, dpi=130) -> Path:
    """Write a figure as PNG and close it (every figure of the package saves through here).

    Written to exactly ``path`` (PNG unless its suffix names another format matplotlib
    writes, e.g. ``.pdf``, ``.svg``), atomically (:func:`~enclosed_mass.output_files.atomic_writer`).

    Parameters
    ----------
    fig : matplotlib Figure
    path : str or Path
    dpi : int

    Returns
    -------
    Path
    """
    from .output_files import atomic_writer

    path = Path(path)
    # the format from the name's suffix, PNG without one: the file named is the file
    # written (matplotlib would add ".png" to a bare name, over whatever has that name)
    fmt = path.suffix[1:].lower()
    if fmt not in fig.canvas.get_supported_filetypes():
        fmt = "png"
    with atomic_writer(path, "figure") as f:
        fig.savefig(f, dpi=dpi, format=fmt)
    return path


def plot_estimates(result, cycle_ids, path, title: str | None = None) -> Path:
    """Per-cycle masses with 95 % error bars; cycles without an estimate marked by status.

    Parameters
    ----------
    result : estimators.EstimateResult
    cycle_ids : sequence of int, or None for ``result.cycle_numbers``
    path : str or Path, PNG to write
    title : str, optional

    Returns
    -------
    Path
    """
    ids = np.asarray(result.cycle_numbers if cycle_ids is None else cycle_ids)
    m = result.masses * 1e6
    se = result.standard_errors * 1e6
    ok = result.ok
    fig, ax = new_figure(figsize=(9, 4.5), constrained_layout=True)
    yerr = np.where(np.isfinite(se), 1.96 * se, 0.0)
    ax.errorbar(ids[ok], m[ok], yerr=yerr[ok], fmt="o", ms=3, capsize=2, color="tab:blue",
                label="estimate, 95 % interval" if np.isfinite(se[ok]).any() else "estimate")
    if ok.any():
        mean = np.mean(m[ok])
        ax.axhline(mean, color="k", lw=0.8, ls="--", label=f"mean {mean:.2f} mg")
    bad = ~ok
    if bad.any():
        # on the axis' floor, below every estimate, with a status of their own: no mass
        for status in sorted(set(result.statuses[bad])):
            sel = bad & (result.statuses == status)
            ax.plot(ids[sel], np.zeros(sel.sum()), "x", color="tab:red", clip_on=False,
                    transform=ax.get_xaxis_transform(), label=f"{status} ({sel.sum()}, no mass)")
    ax.set(xlabel="cycle", ylabel="trapped mass [mg]", title=title or f"trapped mass per cycle ({result.method})")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path, dpi=120)

