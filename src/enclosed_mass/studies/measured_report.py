"""Report of one measured (or simulated) pressure file: ``estimate ... --report DIR``.

Writes ``report.md`` and ``report.html`` (the same content, images beside them) with:
mass per cycle with the cycle and the total standard error, the statuses, the error
budget per term (the ``budget_*`` diagnostics), the fit residuals per cycle (residual RMS
against the noise level, chi-square per degree of freedom), p-V and log p - log V of the mean cycle,
IMEP and MFB50 per cycle, and the table of the combustion metrics. A layer above the
library: it reads results, it computes nothing the library does not.
"""

from __future__ import annotations

import html
import math
from pathlib import Path

import numpy as np

from ..output_files import REPORT_MARKER

__all__ = ["write_measured_report", "FIGURES"]

FIGURES = ("mass.png", "statuses.png", "budget.png", "fit.png", "pv.png", "combustion.png")
"""Images of a report (``budget.png`` and ``fit.png`` only when the estimator's diagnostics
give a budget and residuals)."""


def _diag_array(result, key):
    out = np.full(len(result), math.nan)
    for i, c in enumerate(result.cycles):
        v = c.diagnostics.get(key) if c.diagnostics else None
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            out[i] = float(v)
    return out


def _budget(result) -> dict:
    """Mean over the ok cycles that have it of each ``budget_<term>`` standard-error contribution [kg]
    (the reported estimate's: a prior-only cycle carries the ideal gas law's terms)."""
    keys = sorted({k for c in result.cycles if c.ok and c.diagnostics for k in c.diagnostics
                   if isinstance(k, str) and k.startswith("budget_")})
    ok = result.ok
    return {k[len("budget_"):]: float(np.nanmean(_diag_array(result, k)[ok])) for k in keys}


def _fig_mass(result, ids, path):
    from ..plots import new_figure, save_figure

    m, ok = result.masses * 1e6, result.ok
    se_total = result.standard_errors * 1e6
    se_cycle = result.cycle_standard_errors * 1e6  # the part independent between cycles
    fig, ax = new_figure(figsize=(9, 4.2), constrained_layout=True)
    if ok.any():
        ax.errorbar(ids[ok], m[ok], yerr=np.nan_to_num(se_total[ok]), fmt="none", ecolor="tab:orange",
                    elinewidth=3, alpha=0.5, label="standard error (everything not known)")
        ax.errorbar(ids[ok], m[ok], yerr=np.nan_to_num(se_cycle[ok]), fmt="o", ms=3, color="tab:blue",
                    capsize=2, label="cycle standard error (independent between cycles)")
        ax.axhline(np.mean(m[ok]), color="k", lw=0.8, ls="--", label=f"mean {np.mean(m[ok]):.2f} mg")
    ax.set(xlabel="cycle (file numbering)", ylabel="trapped mass [mg]", title=f"trapped mass per cycle ({result.method})")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path, dpi=110)


def _fig_statuses(result, ids, path):
    from ..estimators.base import STATUSES
    from ..plots import new_figure, save_figure

    fig, ax = new_figure(figsize=(9, 2.8), constrained_layout=True)
    codes = {s: k for k, s in enumerate(STATUSES)}
    y = np.array([codes[s] for s in result.statuses])
    for s in sorted(set(result.statuses), key=codes.get):
        sel = result.statuses == s
        ax.plot(ids[sel], y[sel], "o" if s == "ok" else "x", ms=4, label=f"{s} ({sel.sum()})")
    ax.set_yticks(range(len(STATUSES)), STATUSES, fontsize=7)
    ax.set(xlabel="cycle", title="status per cycle")
    ax.legend(fontsize=7, loc="upper right")
    return save_figure(fig, path, dpi=110)


def _fig_budget(budget, path):
    from ..plots import new_figure, save_figure

    names = list(budget)
    fig, ax = new_figure(figsize=(7, 3.2), constrained_layout=True)
    ax.barh(names, [1e6 * budget[n] for n in names], color="tab:orange")
    ax.set(xlabel="standard-error contribution [mg] (mean over ok cycles)", title="error budget per term")
    ax.grid(alpha=0.3, axis="x")
    return save_figure(fig, path, dpi=110)


def _fig_fit(result, ids, path):
    """Residual RMS of each cycle's fit against its noise level, and chi-square per degree
    of freedom: the residuals the diagnostics keep (``residual_rms``, ``sigma``,
    ``chi2_per_dof``)."""
    from ..plots import new_figure, save_figure

    rms, sigma = _diag_array(result, "residual_rms"), _diag_array(result, "sigma")
    chi2 = _diag_array(result, "chi2_per_dof")
    fig, (a1, a2) = new_figure(1, 2, figsize=(10, 3.6), constrained_layout=True)
    a1.plot(ids, rms * 1e-5, ".", label="residual RMS")
    a1.plot(ids, sigma * 1e-5, "-", color="k", lw=0.8, label="noise level used")
    a1.set(xlabel="cycle", ylabel="pressure [bar]", title="fit residuals per cycle")
    a1.legend(fontsize=8)
    a2.plot(ids, chi2, ".", color="tab:purple")
    a2.axhline(1.0, color="k", lw=0.8, ls="--")
    a2.set(xlabel="cycle", ylabel="chi-square per degree of freedom", title="fit quality (1: residuals = noise)")
    for a in (a1, a2):
        a.grid(alpha=0.3)
    return save_figure(fig, path, dpi=110)


def _mean_cycle(data, result):
    """Mean pressure [Pa] of the ok cycles (all cycles if none is ok), offset removed when
    the estimator fitted one."""
    sel = result.ok if result.ok.any() else np.ones(len(result), bool)
    off = np.nan_to_num(_diag_array(result, "offset"))
    return np.nanmean(data.pressure[sel] - off[sel, None], axis=0)


def _fig_pv(theta, p, spec, path):
    from ..physics import geometry as geo
    from ..plots import new_figure, save_figure

    g = spec.geometry
    v = geo.volume(theta, g.bore, g.stroke, g.rod, g.compression_ratio) * 1e6
    fig, (a1, a2) = new_figure(1, 2, figsize=(10, 4), constrained_layout=True)
    a1.plot(v, p * 1e-5, lw=1)
    a1.set(xlabel="volume [cm3]", ylabel="pressure [bar]", title="p-V, mean cycle")
    pos = p > 0
    a2.loglog(v[pos], p[pos] * 1e-5, lw=1)
    a2.set(xlabel="volume [cm3]", ylabel="pressure [bar]", title="log p - log V, mean cycle")
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    for axis in (a2.xaxis, a2.yaxis):
        axis.set_major_formatter(ScalarFormatter())
        axis.set_minor_formatter(NullFormatter())
    for a in (a1, a2):
        a.grid(alpha=0.3, which="both")
    return save_figure(fig, path, dpi=110)


def _fig_combustion(result, ids, path):
    from ..plots import new_figure, save_figure

    mt = result.metrics
    fig, (a1, a2) = new_figure(1, 2, figsize=(10, 3.6), constrained_layout=True)
    a1.plot(ids, mt.imep_net * 1e-5, ".", label="net")
    a1.plot(ids, mt.imep_gross * 1e-5, ".", label="gross")
    a1.set(xlabel="cycle", ylabel="IMEP [bar]", title="IMEP per cycle")
    a1.legend(fontsize=8)
    a2.plot(ids, np.degrees(mt.mfb50), ".", color="tab:green")
    a2.set(xlabel="cycle", ylabel="MFB50 [deg]", title="50 % mass fraction burned")
    for a in (a1, a2):
        a.grid(alpha=0.3)
    return save_figure(fig, path, dpi=110)


def _stat(x, scale=1.0, digits=2):
    x = np.asarray(x, dtype=float) * scale
    x = x[np.isfinite(x)]
    if not x.size:
        return "n/a"
    return f"{x.mean():.{digits}f} (std {x.std(ddof=1) if x.size > 1 else 0.0:.{digits}f})"


def write_measured_report(result, data, spec, speed_rpm: float, folder, title: str = "") -> Path:
    """Write ``report.md``, ``report.html`` and their PNGs into ``folder``.

    Parameters
    ----------
    result : EstimateResult, with ``metrics`` (see :func:`enclosed_mass.analysis.with_metrics`)
    data : PressureData, the estimated data
    spec : EngineSpec
    speed_rpm : float [rpm]
    folder : str or Path, created if missing
    title : str, optional

    Returns
    -------
    Path, of ``report.md``
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    ids = result.cycle_numbers
    counts = {k: v for k, v in result.status_counts().items() if v}
    figs = [("Trapped mass per cycle", _fig_mass(result, ids, folder / "mass.png")),
            ("Statuses", _fig_statuses(result, ids, folder / "statuses.png"))]
    budget = _budget(result)
    if budget:
        figs.append(("Error budget", _fig_budget(budget, folder / "budget.png")))
    if np.isfinite(_diag_array(result, "residual_rms")).any():
        figs.append(("Fit residuals", _fig_fit(result, ids, folder / "fit.png")))
    figs.append(("p-V and log p - log V of the mean cycle",
                 _fig_pv(data.theta, _mean_cycle(data, result), spec, folder / "pv.png")))
    if result.metrics is not None:
        figs.append(("IMEP and MFB50 per cycle", _fig_combustion(result, ids, folder / "combustion.png")))
    ok = result.ok
    mt = result.metrics
    lines = [REPORT_MARKER, f"# {title or 'Enclosed-mass report: ' + str(data.source)}", "",
             f"Source `{data.source}`, engine {spec.name}, {speed_rpm:g} rpm, method {result.method}, "
             f"{len(result)} cycles.", "",
             "| quantity | mean (cycle-to-cycle std) |", "|---|---|",
             f"| trapped mass [mg] | {_stat(result.masses[ok], 1e6)} |",
             f"| standard error [mg] | {_stat(result.standard_errors[ok], 1e6)} |"]
    if mt is not None:
        lines += [f"| net IMEP [bar] | {_stat(mt.imep_net, 1e-5, 3)} |",
                  f"| gross IMEP [bar] | {_stat(mt.imep_gross, 1e-5, 3)} |",
                  f"| peak pressure [bar] | {_stat(mt.pmax, 1e-5)} |",
                  f"| peak pressure angle [deg] | {_stat(mt.pmax_angle, math.degrees(1.0))} |",
                  f"| MFB10 / 50 / 90 [deg] | {_stat(mt.mfb10, math.degrees(1.0))} / "
                  f"{_stat(mt.mfb50, math.degrees(1.0))} / {_stat(mt.mfb90, math.degrees(1.0))} |"]
    lines += ["", "Statuses: " + ", ".join(f"{k} {v}" for k, v in counts.items()), ""]
    sources = result.source_counts()
    if sources:
        lines += ["What the ok cycles' estimates rest on: " + ", ".join(f"{k} {v}" for k, v in sources.items())
                  + (" (prior-only: the pegged ideal-gas estimate at the IVC-temperature prior, where the fit "
                     "added nothing to it; each cycle's message says why)" if "prior-only" in sources else ""), ""]
    if budget:
        lines += ["Error budget of the reported estimates, standard-error contribution per term (mean over the ok "
                  "cycles that have it; a prior-only cycle's terms are the ideal gas law's): "
                  + ", ".join(f"{k} {1e6 * v:.3g} mg" for k, v in budget.items()), ""]
    bad = [(int(i), c.status, c.message) for i, c in zip(ids, result.cycles) if not c.ok]
    if bad:
        lines += ["| cycle | status | message |", "|---|---|---|"]
        lines += [f"| {i} | {s} | {m} |" for i, s, m in bad[:50]]
        if len(bad) > 50:
            lines.append(f"| ... | {len(bad) - 50} more | |")
        lines.append("")
    for caption, path in figs:
        lines += [f"## {caption}", "", f"![{caption}]({path.name})", ""]
    md = folder / "report.md"
    from ..output_files import atomic_write_text

    atomic_write_text(md, "\n".join(lines))
    atomic_write_text(folder / "report.html", _html(lines))
    return md


def _html(lines) -> str:
    """The Markdown of :func:`write_measured_report` as a plain HTML page (its marker comment,
    headings, tables, images, paragraphs: the only constructs it uses)."""
    out, table = [], False
    for line in lines:
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            if set("".join(cells)) <= set("-"):
                continue
            if not table:
                out.append("<table border='1' cellpadding='4' style='border-collapse:collapse'>")
                table = True
            out.append("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in cells) + "</tr>")
            continue
        if table:
            out.append("</table>")
            table = False
        if line == REPORT_MARKER:
            out.append(line)  # an HTML comment in both files
        elif line.startswith("# "):
            out.append(f"<h1>{html.escape(line[2:])}</h1>")
        elif line.startswith("## "):
            out.append(f"<h2>{html.escape(line[3:])}</h2>")
        elif line.startswith("!["):
            alt, src = line[2:].split("](")
            out.append(f"<p><img src='{html.escape(src.rstrip(')'))}' alt='{html.escape(alt)}'></p>")
        elif line:
            out.append(f"<p>{html.escape(line).replace('`', '')}</p>")
    if table:
        out.append("</table>")
    return ("<!DOCTYPE html><html><head><meta charset='utf-8'><title>enclosed-mass report</title></head>"
            "<body style='font-family:sans-serif;max-width:1000px;margin:auto'>\n" + "\n".join(out) + "\n</body></html>\n")
