"""Report of a calibration to bench reference masses (markdown + PNG).

:func:`write_reference_report` writes ``reference_calibration.md`` and
``reference_calibration.png`` for a :class:`~enclosed_mass.reference_calibration.ReferenceCalibration`:
reference against estimate per point before and after calibration, the leave-one-point-out
errors with their standard errors, the fitted quantities with standard errors, the points
left out and the warnings. Edge units (mg, K, deg, bar) only here.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["write_reference_report", "reference_markdown", "plot_reference_calibration"]

_EDGE = {"temperature_ivc_offset": ("IVC temperature offset a0 (above the intake temperature)", 1.0, "K"),
         "temperature_ivc_per_rpm": ("IVC temperature per 1000 rpm a1", 1000.0, "K"),
         "temperature_ivc_per_pa": ("IVC temperature per bar of IVC pressure a2", 1e5, "K"),
         "compression_ratio": ("effective compression ratio", 1.0, "-"),
         "tdc_phase": ("TDC phase (file angle of the true TDC)", 180.0 / math.pi, "deg"),
         "cv_scale": ("cv scale", 1.0, "-"),
         "residual_fraction": ("residual gas fraction (fresh-air references)", 1.0, "-")}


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
    for p in cal.points:
        lines.append(
            f"| {p.row} | {Path(p.file).name} | {p.speed_rpm:g} | {p.load_pressure * 1e-5:.3f} | "
            f"{p.reference_trapped * 1e6:.2f} ± {p.reference_std * 1e6:.2f} | {p.mass_before * 1e6:.2f} | "
            f"{100 * p.error_before:+.2f} % | {p.mass_after * 1e6:.2f} | {100 * p.error_after:+.2f} % | "
            f"{p.mass_left_out * 1e6:.2f} | {100 * p.error_left_out:+.2f} % | "
            f"{100 * p.left_out_std / p.reference_trapped:.2f} % | {p.temperature_ivc:.1f} |")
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
    lines += ["", "The engine file gets the compression ratio and cv in place; the IVC-temperature model and the "
                  "TDC phase are in its `[calibration]` table (the estimators do not apply them yet: pass the "
                  "point's calibrated T_IVC with `--temperature-ivc` and correct the TDC phase of the data)."]
    return "\n".join(lines) + "\n"


def plot_reference_calibration(cal, path) -> Path:
    """Reference against estimate per point (before, after, left out) and the relative errors."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..plots import _save

    ref = np.array([p.reference_trapped for p in cal.points]) * 1e6
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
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
    return _save(fig, path)


def write_reference_report(cal, folder, title: str = "Calibration to bench reference masses") -> Path:
    """Write ``reference_calibration.md`` and ``.png`` into ``folder``; returns the markdown path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    png = plot_reference_calibration(cal, folder / "reference_calibration.png")
    md = folder / "reference_calibration.md"
    md.write_text(reference_markdown(cal, title) + f"\n![reference vs estimate]({png.name})\n", encoding="utf-8")
    return md
