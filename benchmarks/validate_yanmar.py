"""Virtual engine vs measured motored pressure of the Yanmar L100V (shared/data/yanmar-l100v).

Prints, for several model configurations, the closed-phase (IVC -122 .. EVO 144 deg)
peak pressure, its angle and the RMS pressure error against the measured mean of 60
motored cycles, with the measured trace raw, pegged at IVC, and phase-corrected; then
a sensitivity table and the calibrated (effective CR, TDC phase) configurations. Saves a
p-theta overlay PNG.

    PYTHONPATH=src python benchmarks/validate_yanmar.py [--out out/yanmar_motored.png] [--data DIR]

The data is read in place (never copied into the project); the script exits with a
message when it is absent.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from enclosed_mass.models import virtual_engine as engine
from enclosed_mass.models.description import load_engine
from enclosed_mass.studies.validation import (
    calibrate_motored_engine,
    closed_phase_figures,
    mean_cycle,
    motored_cycle_deg,
    peg_offset,
    read_multicycle_text,
    spec_with,
    unwrap_cycle_deg,
)

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data" / "yanmar-l100v"
SPEED = 1800.0  # [rpm] motored file: "about 1800 rpm" (README)
INTAKE = 101325.0  # [Pa] stated intake pressure
TLA = 0.4  # [deg] thermodynamic loss angle shift of the source (HR2022.m inp(66))


def simulate(spec, gas, intake=INTAKE):
    """One motored cycle [deg], [Pa] and its summary (a motored ``variable`` charge is air)."""
    tr, s = engine.motored_operating_point(spec, SPEED, intake_pressure=intake, gas=gas)
    th, p = unwrap_cycle_deg(tr.theta, tr.pressure)
    return th, p, s


def row(label, th_m, p_m, th_s, p_s, ivc, evo, shift=0.0, offset=0.0):
    f = closed_phase_figures(th_m, p_m, th_s, p_s, ivc, evo, shift=shift, offset=offset)
    print(f"{label:58s} {f.peak_sim * 1e-5:7.2f} {f.angle_sim:6.1f} {f.peak_meas * 1e-5:7.2f} {f.angle_meas:6.1f}"
          f" {f.peak_error * 100:+7.2f} {f.rms * 1e-5:7.3f} {shift:5.2f} {offset * 1e-5:+6.3f}")
    return f


def header(title):
    print(f"\n{title}")
    print(f"{'configuration':58s} {'p_sim':>7s} {'@deg':>6s} {'p_meas':>7s} {'@deg':>6s} {'err%':>7s}"
          f" {'RMS':>7s} {'shift':>5s} {'peg':>6s}")
    print(f"{'':58s} {'[bar]':>7s} {'':>6s} {'[bar]':>7s} {'':>6s} {'':>7s} {'[bar]':>7s} {'[deg]':>5s} {'[bar]':>6s}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/yanmar_motored.png", help="PNG overlay path")
    ap.add_argument("--data", default=str(DATA), help="folder holding motored.txt")
    args = ap.parse_args(argv)
    path = Path(args.data) / "motored.txt"
    if not path.is_file():
        print(f"measured data not found: {path} (skipped)")
        return 0

    theta, cycles = read_multicycle_text(path)
    pm = mean_cycle(cycles)
    base = load_engine("yanmar-l100v")
    ivc = math.degrees(base.valves.intake.closes)
    evo = math.degrees(base.valves.exhaust.opens)
    closed = (theta >= ivc) & (theta <= evo)
    i = int(np.argmax(np.where(closed, pm, 0)))
    peaks = cycles[closed].max(axis=0)
    print(f"measured: {cycles.shape[1]} cycles, mean-cycle peak {pm[i] * 1e-5:.2f} bar at {theta[i]:.1f} deg; "
          f"cycle peaks {peaks.mean() * 1e-5:.2f} +- {peaks.std() * 1e-5:.2f} bar; "
          f"p(IVC) {np.interp(ivc, theta, pm) * 1e-5:.3f} bar, p(EVO) {np.interp(evo, theta, pm) * 1e-5:.3f} bar")

    cr = base.geometry.compression_ratio
    configs = [
        (f"file: constant gas (gamma 1.4), CR {cr:g}", base, "constant"),
        (f"file: variable gas (air, NASA-7), CR {cr:g}", base, "variable"),
    ]
    sims = {}
    header("as stated (engine file), measured trace raw / pegged at IVC / TLA 0.4 deg")
    for label, spec, gas in configs:
        th, p, s = simulate(spec, gas)
        sims[label] = (th, p)
        row(label + " | raw", theta, pm, th, p, ivc, evo)
        dp = peg_offset(theta, pm, th, p)
        row(label + " | pegged IVC", theta, pm, th, p, ivc, evo, offset=dp)
        row(label + " | TLA 0.4", theta, pm, th, p, ivc, evo, shift=TLA)
        print(f"{'':58s} (p_IVC {s.pressure_ivc * 1e-5:.3f} bar, T_IVC {s.temperature_ivc:.1f} K, "
              f"trapped {s.trapped_mass * 1e6:.0f} mg)")

    header("sensitivity (variable gas = air, raw measured trace, no shift)")
    for label, spec, pin in [
        ("Woschni scale 0 (adiabatic)", spec_with(base, woschni_scale=0.0), INTAKE),
        ("Woschni scale 2", spec_with(base, woschni_scale=2.0), INTAKE),
        ("Woschni scale 4", spec_with(base, woschni_scale=4.0), INTAKE),
        ("wall 350 K", spec_with(base, wall_temperature=350.0), INTAKE),
        ("wall 450 K", spec_with(base, wall_temperature=450.0), INTAKE),
        ("intake 0.95 atm", base, 0.95 * INTAKE),
        ("CR 20", spec_with(base, compression_ratio=20.0), INTAKE),
        ("CR 19", spec_with(base, compression_ratio=19.0), INTAKE),
        ("CR 18", spec_with(base, compression_ratio=18.0), INTAKE),
    ]:
        th, p, _ = simulate(spec, "variable", pin)
        row(label, theta, pm, th, p, ivc, evo)

    header("calibrated: least squares over IVC..EVO (effective CR, TDC phase shift [, Woschni scale, peg])")
    calibrated = {}
    for label, gas, scale, fit_offset in [
        ("variable gas (air), Woschni 1: CR + shift", "variable", 1.0, False),
        ("variable gas (air): CR + shift + Woschni scale", "variable", None, False),
        ("variable gas (air), Woschni 1: CR + shift + peg", "variable", 1.0, True),
        ("constant gas, Woschni 1: CR + shift", "constant", 1.0, False),
    ]:
        cal = calibrate_motored_engine(base, theta, pm, SPEED, intake_pressure=INTAKE, gas=gas,
                                       woschni_scale=scale, fit_offset=fit_offset)
        th, p = motored_cycle_deg(spec_with(base, compression_ratio=cal.compression_ratio,
                                            woschni_scale=cal.woschni_scale), SPEED, intake_pressure=INTAKE, gas=gas)
        f = row(label, theta, pm, th, p, ivc, evo, shift=cal.shift, offset=cal.offset)
        print(f"{'':58s} -> CR {cal.compression_ratio:.2f}, shift {cal.shift:.2f} deg, Woschni scale "
              f"{cal.woschni_scale:.2f}, peg {cal.offset * 1e-5:+.3f} bar ({cal.evaluations} runs); "
              f"p(EVO) sim {np.interp(evo, th, p) * 1e-5:.3f} vs meas "
              f"{(np.interp(evo - cal.shift, theta, pm) + cal.offset) * 1e-5:.3f} bar")
        calibrated[label] = (th, p, cal, f)

    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(13, 5))
    for ax, xlim in zip(axes, [(ivc - 20, evo + 20), (-40, 40)]):
        ax.plot(theta, pm * 1e-5, "k", lw=1.5, label="measured mean (raw angle)")
        for label, (th, p) in sims.items():
            ax.plot(th, p * 1e-5, lw=1, label=label)
        th, p, cal, _ = calibrated["variable gas (air), Woschni 1: CR + shift"]
        ax.plot(theta + cal.shift, pm * 1e-5, "k--", lw=1, label=f"measured, shifted {cal.shift:.2f} deg")
        ax.plot(th, p * 1e-5, "r", lw=1, label=f"air, CR {cal.compression_ratio:.2f} (calibrated)")
        ax.set_xlim(*xlim)
        ax.set_xlabel("crank angle [deg], firing TDC at 0")
        ax.set_ylabel("cylinder pressure [bar]")
        ax.grid(True, alpha=0.3)
    axes[0].axvline(ivc, color="grey", ls=":")
    axes[0].axvline(evo, color="grey", ls=":")
    axes[1].legend(fontsize=7)
    fig.suptitle(f"Yanmar L100V motored, {SPEED:g} rpm: measured vs virtual engine")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"\nsaved {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
