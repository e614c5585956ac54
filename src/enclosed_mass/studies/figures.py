"""Report figures of the studies: the paper reproduction (Figs. 1, 3-8) and the accuracy study.

Every function takes results (SI) and writes a PNG through :func:`enclosed_mass.plots.save_figure`;
edge units on the axes. The library's own figures (a simulated cycle, the calibration, the
per-cycle estimates of the ``estimate`` command) stay in :mod:`enclosed_mass.plots`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..physics.angles import DEG_PER_RAD
from ..plots import new_figure, save_figure

__all__ = ["plot_observer_quantity", "plot_mass_estimate", "plot_mass_error", "plot_pressure_cases",
           "plot_study_noise", "plot_study_sensitivity", "plot_study_map"]


# --------------------------------------------------------------------------- paper reproduction
# Figures of `enclosed_mass.studies.reproduce` (the paper's Figs. 1, 3-8). Inputs are plain SI arrays;
# events is a mapping label -> angle [rad] (e.g. {"IVC": ..., "IT": ..., "EVO": ...}).

_EVENT_STYLE = {"IVC": "tab:green", "IT": "tab:red", "EVO": "tab:purple"}


def _mark_angles(ax, events):
    """Vertical dotted lines with labels at the top of the axes (axes-fraction y)."""
    for label, ang in events.items():
        x = ang * DEG_PER_RAD
        lo, hi = ax.get_xlim()
        if not (lo <= x <= hi):
            continue
        color = _EVENT_STYLE.get(label, "0.4")
        ax.axvline(x, color=color, lw=0.9, ls=":")
        ax.text(x, 0.985, label, transform=ax.get_xaxis_transform(), ha="center", va="top",
                fontsize=8, color=color,
                bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.85})


def _paper_axis(ax):
    """Secondary top axis in the paper's convention (0..720 CA, firing TDC at 360)."""
    sec = ax.secondary_xaxis("top", functions=(lambda x: x + 360.0, lambda x: x - 360.0))
    sec.set_xlabel("crank angle [CA, paper convention: firing TDC = 360]", fontsize=8)
    sec.tick_params(labelsize=7)
    return sec


def plot_observer_quantity(theta, true, est_theta, est, events, path, *, quantity,
                           title=None, xlim=(-360.0, 360.0)) -> Path:
    """Paper Figs. 3, 4, 6, 7: a virtual-engine quantity (solid) and its estimate (dashed).

    Parameters
    ----------
    theta : array [rad]
        Crank angle of the virtual-engine trace, firing TDC at 0.
    true : array
        Virtual-engine quantity on ``theta`` (SI: Pa, K or kg).
    est_theta : array [rad]
        Crank angles of the estimate (the observer window, IVC..EVO).
    est : array
        Estimate on ``est_theta`` (SI, NaN where the observer flagged the sample).
    events : dict of str -> float [rad]
        Angles to mark (IVC, IT, EVO).
    path : str or Path, PNG to write
    quantity : {"pressure", "temperature", "mass"}
    title : str, optional
    xlim : (float, float) [deg]

    Returns
    -------
    Path
    """
    scale, ylabel = {
        "pressure": (1e-5, "cylinder pressure [bar]"),
        "temperature": (1.0, "cylinder temperature [K]"),
        "mass": (1e6, "in-cylinder mass [mg]"),
    }[quantity]
    fig, ax = new_figure(figsize=(8, 4.6), constrained_layout=True)
    ax.plot(np.asarray(theta) * DEG_PER_RAD, np.asarray(true) * scale, color="k", lw=1.4,
            label="virtual engine")
    ax.plot(np.asarray(est_theta) * DEG_PER_RAD, np.asarray(est) * scale, color="tab:blue", lw=1.6,
            ls="--", label="high-gain observer estimate")
    ax.set(xlabel="crank angle [CAD, firing TDC = 0]", ylabel=ylabel, xlim=xlim)
    if quantity == "mass":
        ok = np.isfinite(est)
        vals = np.concatenate([np.asarray(true) * scale, np.asarray(est)[ok] * scale])
        top = np.nanmax(vals)
        ax.set_ylim(0.0, 1.15 * top)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower center" if quantity == "mass" else "upper right", fontsize=8)
    _paper_axis(ax)
    _mark_angles(ax, events)
    if title:
        ax.set_title(title, fontsize=10)
    return save_figure(fig, path)


def plot_mass_estimate(theta, true_mass, est_theta, est_mass, events, path, *, title=None,
                       zoom_deg=40.0, zoom_band=0.1) -> Path:
    """Paper Figs. 5, 8: the mass estimate over the cycle and an augmented view.

    Left: in-cylinder mass of the virtual engine (solid) and the estimate (dashed,
    IVC..EVO only) over the cycle. Right: the first ``zoom_deg`` after IVC, y range
    ``true mass * (1 +- zoom_band)`` with a +-1 % band, to show the transient.

    Parameters
    ----------
    theta : array [rad]
    true_mass : array [kg], on ``theta``
    est_theta : array [rad]
    est_mass : array [kg], on ``est_theta``
    events : dict of str -> float [rad], must hold "IVC"
    path : str or Path, PNG to write
    title : str, optional
    zoom_deg : float [deg], length of the zoomed span after IVC
    zoom_band : float [-], half height of the zoomed y range relative to the trapped mass

    Returns
    -------
    Path
    """
    theta = np.asarray(theta)
    est_theta = np.asarray(est_theta)
    true_mass = np.asarray(true_mass)
    est_mass = np.asarray(est_mass)
    ivc = events["IVC"]
    m_trapped = float(np.interp(ivc, theta, true_mass))
    fig, (ax1, ax2) = new_figure(1, 2, figsize=(12, 4.6), constrained_layout=True,
                                   gridspec_kw={"width_ratios": [1.5, 1.0]})
    for ax in (ax1, ax2):
        ax.plot(theta * DEG_PER_RAD, true_mass * 1e6, color="k", lw=1.4, label="virtual engine")
        ax.plot(est_theta * DEG_PER_RAD, est_mass * 1e6, color="tab:blue", lw=1.6, ls="--",
                label="high-gain observer estimate")
        ax.grid(alpha=0.3)
    ok = np.isfinite(est_mass)
    top = np.nanmax(np.concatenate([true_mass, est_mass[ok]])) * 1e6
    ax1.set(xlabel="crank angle [CAD, firing TDC = 0]", ylabel="in-cylinder mass [mg]",
            xlim=(-360.0, 360.0), ylim=(0.0, 1.15 * top))
    ax1.legend(loc="lower center", fontsize=8)
    _paper_axis(ax1)
    _mark_angles(ax1, events)
    # y range: the transient inside the zoomed span, at least +-zoom_band, at most +-30 %
    span = (est_theta >= ivc) & (est_theta <= ivc + zoom_deg / DEG_PER_RAD) & ok
    rel = est_mass[span] / m_trapped - 1.0 if np.any(span) else np.zeros(1)
    up = min(max(zoom_band, 1.05 * float(np.max(rel))), 0.3)
    down = min(max(zoom_band, -1.05 * float(np.min(rel))), 0.3)
    lo, hi = m_trapped * (1 - down) * 1e6, m_trapped * (1 + up) * 1e6
    ax2.axhspan(m_trapped * 0.99e6, m_trapped * 1.01e6, color="tab:green", alpha=0.15,
                label="trapped mass +- 1 %")
    ax2.set(xlabel="crank angle [CAD, firing TDC = 0]", ylabel="in-cylinder mass [mg]",
            xlim=(ivc * DEG_PER_RAD - 2.0, ivc * DEG_PER_RAD + zoom_deg), ylim=(lo, hi),
            title="augmented view after IVC")
    ax2.legend(loc="upper right", fontsize=8)
    _mark_angles(ax2, events)
    if title:
        fig.suptitle(title, fontsize=10)
    return save_figure(fig, path)


def plot_mass_error(est_theta, errors, events, path, *, title=None, ylim=(-60.0, 60.0)) -> Path:
    """Relative mass error of the observer over the closed phase, one line per configuration.

    Parameters
    ----------
    est_theta : array [rad]
        Observer window (IVC..EVO).
    errors : dict of str -> array [-]
        Label -> relative error :math:`\\hat m / m - 1` on ``est_theta`` (NaN = flagged).
    events : dict of str -> float [rad]
    path : str or Path, PNG to write
    title : str, optional
    ylim : (float, float) [%]

    Returns
    -------
    Path
    """
    deg = np.asarray(est_theta) * DEG_PER_RAD
    fig, ax = new_figure(figsize=(8.5, 4.6), constrained_layout=True)
    ax.axhspan(-1.0, 1.0, color="tab:green", alpha=0.15, label="+- 1 %")
    for label, err in errors.items():
        ax.plot(deg, 100.0 * np.asarray(err), lw=1.3, label=label)
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set(xlabel="crank angle [CAD, firing TDC = 0]", ylabel="mass error [%]",
           xlim=(deg[0] - 5.0, deg[-1] + 5.0), ylim=ylim)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    _mark_angles(ax, events)
    if title:
        ax.set_title(title, fontsize=10)
    return save_figure(fig, path)


def plot_pressure_cases(cases, path, *, title=None) -> Path:
    """Paper Fig. 1-like p-theta of the virtual engine, one panel per operating point.

    Parameters
    ----------
    cases : list of dict
        Each with ``"label"`` (panel title), ``"events"`` (dict of str -> rad) and
        ``"lines"``: list of (label, theta [rad], pressure [Pa], linestyle); optional
        ``"legend_title"``.
    path : str or Path, PNG to write
    title : str, optional

    Returns
    -------
    Path
    """
    fig, axes = new_figure(1, len(cases), figsize=(6.0 * len(cases), 4.6),
                             constrained_layout=True, squeeze=False)
    for ax, case in zip(axes[0], cases):
        for label, theta, p, ls in case["lines"]:
            ax.plot(np.asarray(theta) * DEG_PER_RAD, np.asarray(p) * 1e-5, ls=ls, lw=1.4, label=label)
        ax.set(xlabel="crank angle [CAD, firing TDC = 0]", ylabel="cylinder pressure [bar]",
               xlim=(-360.0, 360.0))
        ax.set_ylim(bottom=0.0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="center left", title=case.get("legend_title"),
                  title_fontsize=8)
        _paper_axis(ax)
        _mark_angles(ax, case["events"])
        ax.set_title(case["label"], fontsize=10)
    if title:
        fig.suptitle(title, fontsize=11)
    return save_figure(fig, path)


def _study_metric(records, estimator, key):
    return [rec["metrics"][estimator][key] if "metrics" in rec else np.nan for rec in records]


def plot_study_noise(study, path) -> Path:
    """RMSE against pressure noise per estimator, with each estimator's Cramer-Rao bound.

    Parameters
    ----------
    study : dict from :func:`enclosed_mass.studies.accuracy.run_study`
    path : str or Path, PNG to write
    """
    recs = [r for r in study["conditions"] if r["condition"]["group"] in ("noise", "base") and "metrics" in r]
    recs.sort(key=lambda r: r["condition"]["sigma"])
    sig = np.array([r["condition"]["sigma"] for r in recs]) * 1e-5
    fig, ax = new_figure(figsize=(7.5, 5), constrained_layout=True)
    names = list(recs[0]["metrics"]) if recs else []
    for i, name in enumerate(names):
        color = f"C{i}"
        rmse = 100 * np.array(_study_metric(recs, name, "rmse"), dtype=float)
        bound = 100 * np.array(_study_metric(recs, name, "bound"), dtype=float)
        ax.plot(sig, rmse, "o-", color=color, label=f"{name} RMSE")
        ax.plot(sig, bound, "--", color=color, lw=1, label=f"{name} bound")
    ax.set(xscale="log", yscale="log", xlabel="pressure noise sigma [bar]", ylabel="mass error [% of true mass]",
           title="RMSE (solid) and Cramer-Rao bound of each information set (dashed)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=2)
    return save_figure(fig, path, dpi=120)


def plot_study_sensitivity(study, path) -> Path:
    """RMSE per error source (condition) and estimator, as grouped bars.

    Parameters
    ----------
    study : dict from :func:`enclosed_mass.studies.accuracy.run_study`
    path : str or Path, PNG to write
    """
    groups = ("base", "offset", "phase", "heat", "wall", "gas", "burn", "combined")
    recs = [r for r in study["conditions"] if r["condition"]["group"] in groups and "metrics" in r]
    names = list(recs[0]["metrics"]) if recs else []
    x = np.arange(len(recs))
    width = 0.8 / max(len(names), 1)
    fig, ax = new_figure(figsize=(12, 5), constrained_layout=True)
    for i, name in enumerate(names):
        rmse = 100 * np.array(_study_metric(recs, name, "rmse"), dtype=float)
        ax.bar(x + (i - len(names) / 2 + 0.5) * width, np.nan_to_num(rmse, nan=0.0), width, label=name)
    ax.set_xticks(x, [r["condition"]["name"] for r in recs], rotation=45, ha="right", fontsize=8)
    ax.set(ylabel="RMSE [% of true mass]", yscale="log", title="Sensitivity: RMSE per error source (missing bar: no estimate)")
    ax.grid(alpha=0.3, axis="y", which="both")
    ax.legend(fontsize=8, ncol=3)
    return save_figure(fig, path, dpi=120)


def plot_study_map(study, path) -> Path:
    """RMSE over the operating map (speed x IMEP), one panel per estimator.

    Parameters
    ----------
    study : dict from :func:`enclosed_mass.studies.accuracy.run_study`
    path : str or Path, PNG to write
    """
    recs = [r for r in study["conditions"] if r["condition"]["group"] == "map"]
    speeds = sorted({r["condition"]["speed_rpm"] for r in recs})
    loads = sorted({r["condition"]["imep"] for r in recs})
    names = [n for n in (next((r["metrics"] for r in recs if "metrics" in r), {}) or {})]
    empty = [n for n in names if not any("metrics" in r and r["metrics"][n]["n_ok"] for r in recs)]
    names = [n for n in names if n not in empty]
    fig, axes = new_figure(1, max(len(names), 1), figsize=(3.2 * max(len(names), 1), 3.6), constrained_layout=True,
                             squeeze=False)
    for ax, name in zip(axes[0], names):
        grid = np.full((len(loads), len(speeds)), np.nan)
        for r in recs:
            if "metrics" in r:
                i = loads.index(r["condition"]["imep"])
                j = speeds.index(r["condition"]["speed_rpm"])
                grid[i, j] = 100 * r["metrics"][name]["rmse"]
        im = ax.imshow(np.log10(grid), origin="lower", cmap="viridis", vmin=-0.5, vmax=2.0, aspect="auto")
        for i in range(len(loads)):
            for j in range(len(speeds)):
                txt = "-" if not np.isfinite(grid[i, j]) else f"{grid[i, j]:.1f}"
                ax.text(j, i, txt, ha="center", va="center", fontsize=7, color="w")
        ax.set_xticks(range(len(speeds)), [f"{s:g}" for s in speeds], fontsize=7)
        ax.set_yticks(range(len(loads)), [f"{l * 1e-5:g}" for l in loads], fontsize=7)
        ax.set(title=name, xlabel="speed [rpm]", ylabel="IMEP [bar]")
    fig.suptitle("RMSE [% of true mass] over the operating map (0.05 bar noise)"
                 + (f"; no estimate anywhere: {', '.join(empty)}" if empty else ""))
    if names:
        fig.colorbar(im, ax=axes[0].tolist(), shrink=0.8, label="log10 RMSE [%]")
    return save_figure(fig, path, dpi=120)

