"""The Yanmar L100V fired file against its stated air flow (issue 8, item 7).

Runs :func:`enclosed_mass.studies.yanmar_fired.fired_study` on the measured files, prints
the evidence table (each candidate cause, its measured size, the mass change it explains)
and the estimator runs against the trapped reference, and writes PNG figures and
``yanmar_fired.md`` / ``yanmar_fired.json`` to ``--out``.

    PYTHONPATH=src python benchmarks/yanmar_fired.py --out out/yanmar-fired [--data DIR] [--cycles N]

The data is read in place (never copied); the script exits with a message when it is absent.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from enclosed_mass.studies.realdata import INTAKE_PRESSURE, default_data_dir
from enclosed_mass.studies.yanmar_fired import (
    PLAUSIBLE_HEAT_UP,
    estimate_table,
    evidence_table,
    fired_study,
    table_markdown,
)


def _plain(x):
    """JSON-able copy (arrays to lists, NaN to None, tuple keys dropped)."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items() if k != "mean_cycles"}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return _plain(x.tolist())
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def figures(result, out: Path):
    """Write the study's PNG figures; returns their paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    spec_ivc = math.degrees(result["ivc_stated_rad"])
    # 1. mean cycles from intake BDC into the compression, with the manifold pressure
    fig, ax = plt.subplots(1, 2, figsize=(12, 4.5))
    for key, col in (("motored", "tab:blue"), ("fired", "tab:red")):
        th, pm = result["mean_cycles"][key]["stated"]
        deg = np.degrees(th)
        ax[0].plot(deg, pm * 1e-5, color=col, lw=1, label=f"{key}, mean of {result['n_cycles'][key]} cycles")
        lv = result["levels"][key]["stated"]
        ax[1].plot(lv["per_cycle_Pa"]["bdc"] * 1e-5, lv["per_cycle_Pa"]["ivc"] * 1e-5, "o", color=col, ms=3,
                   label=f"{key} (corr. {lv['bdc_ivc_correlation']:.2f})")
    ax[0].axhline(INTAKE_PRESSURE * 1e-5, color="k", ls="--", lw=1, label="intake manifold (stated)")
    lf = result["levels"]["fired"]["corrected"]
    t = result["temperature"]
    p_needed = result["reference"]["trapped_kg"] * t["r_charge"] * t["evidence_K"] / lf["volume_ivc_m3"]
    ax[0].plot([spec_ivc], [p_needed * 1e-5], "k*", ms=12,
               label=f"p_IVC the reference needs at {t['evidence_K']:.0f} K")
    ax[0].axvline(spec_ivc, color="grey", ls=":", label=f"stated IVC {spec_ivc:g} deg")
    seat = result["valve_seating"]["fired"]["onset_deg"]
    if math.isfinite(seat):
        ax[0].axvline(seat, color="tab:green", ls="-.",
                      label=f"valve-seating ringing {seat:.0f} deg (corrected angles)")
    ax[0].set_xlim(-180, -60)
    ax[0].set_ylim(0.6, 3.5)
    ax[0].set_xlabel("crank angle [deg], firing TDC at 0")
    ax[0].set_ylabel("cylinder pressure [bar]")
    ax[0].legend(fontsize=7)
    ax[0].grid(alpha=0.3)
    ax[1].set_xlabel("p at intake BDC, per cycle [bar]")
    ax[1].set_ylabel("p at IVC (+4 deg), per cycle [bar]")
    ax[1].set_title("per-cycle level drift", fontsize=9)
    ax[1].legend(fontsize=7)
    ax[1].grid(alpha=0.3)
    fig.suptitle("Yanmar L100V: pressure from intake BDC to IVC against the manifold pressure")
    fig.tight_layout()
    paths.append(out / "yanmar_fired_levels.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    # 2. local polytropic exponent vs angle, stated and corrected engine file
    fig, ax = plt.subplots(figsize=(7, 4.5))
    c = result["corrections"]
    for key, col in (("motored", "tab:blue"), ("fired", "tab:red")):
        for var, ls in (("stated", ":"), ("corrected", "-")):
            e = result["exponents"][key][var]
            lab = (f"{key}, CR {result['stated_compression_ratio']:g}" if var == "stated" else
                   f"{key}, CR {c['compression_ratio']:.2f}, TDC {c['shift_deg']:+.2f} deg")
            ax.plot(list(e), list(e.values()), ls, color=col, marker="o", ms=3, label=lab)
    for m in result["model_exponents"]:
        ax.axhline(m["exponent"], color="grey", lw=0.8, ls="--")
        ax.text(-118, m["exponent"] + 0.004, f"model {m['temperature_ivc_K']:.0f} K, Woschni x{m['woschni_scale']:g}",
                fontsize=6, color="grey")
    ax.set_ylim(1.1, 1.6)
    ax.set_xlabel("crank angle [deg]")
    ax.set_ylabel("local exponent -dln p / dln V [-]")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    ax.set_title("compression exponent (10 deg windows); dashed: closed model, variable gas", fontsize=9)
    fig.tight_layout()
    paths.append(out / "yanmar_fired_exponent.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    # 3. estimates against the reference
    est = estimate_table(result)
    if est:
        fig, ax = plt.subplots(figsize=(9, 4.5))
        y = np.arange(len(est))
        ax.errorbar([r["mass_mg"] for r in est], y, xerr=[1.96 * r["se_mg"] for r in est], fmt="o", capsize=3)
        ref = result["reference"]
        ax.axvline(ref["trapped_mg"], color="k", label=f"trapped reference {ref['trapped_mg']:.0f} mg")
        ax.axvline(ref["air_mg"], color="k", ls=":", label=f"air flow {ref['air_mg']:.0f} mg")
        ax.axvline(result["displaced"]["displaced_kg"] * 1e6, color="grey", ls="--",
                   label="displaced volume at intake conditions")
        ax.set_yticks(y)
        ax.set_yticklabels([r["case"] for r in est], fontsize=7)
        ax.invert_yaxis()
        ax.set_xlabel("trapped mass per cycle [mg] (mean over ok cycles, +-1.96 mean SE)")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
        fig.tight_layout()
        paths.append(out / "yanmar_fired_estimates.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    return paths


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/yanmar-fired", help="folder for the figures and the report")
    ap.add_argument("--data", default=None, help="folder holding motored.txt and fired-18nm-dme.txt")
    ap.add_argument("--cycles", type=int, default=None, help="first N cycles of each file (default all)")
    args = ap.parse_args(argv)
    data = Path(args.data) if args.data else default_data_dir()
    if not (data / "fired-18nm-dme.txt").is_file():
        print(f"measured data not found: {data} (skipped)")
        return 0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    result = fired_study(data, cycles=args.cycles)
    md = table_markdown(result)
    print(md)
    print(f"\nplausible heat-up band {PLAUSIBLE_HEAT_UP[0]:g}-{PLAUSIBLE_HEAT_UP[1]:g} K; "
          f"runtime {time.perf_counter() - t0:.1f} s")
    for p in figures(result, out):
        print(f"saved {p}")
    (out / "yanmar_fired.md").write_text(md + "\n")
    (out / "yanmar_fired.json").write_text(json.dumps(_plain({**result, "table": evidence_table(result),
                                                               "estimate_table": estimate_table(result)}),
                                                      indent=1))
    print(f"saved {out / 'yanmar_fired.md'}, {out / 'yanmar_fired.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
