"""TDC offset from a motored trace (``enclosed_mass.calibrate.tdc``, issue 20 item 4): figures.

1. The independent Cantera plant (``enclosed_mass.studies.plants``: Hohenberg wall heat, crevice
   0.5 cm3, blow-by 0.2 mm2, Cantera propane-air; no code shared with the balance) motored at 2000
   and 4000 rpm, its trace shifted so that the file's angle of the true TDC is -2, +0.7 and +2 deg:
   the offset found, its error and standard error, clean and with 0.1 bar white noise on 20 cycles.
2. The shared Yanmar L100V motored file (engine ``yanmar-l100v``, speed about 1800 rpm): its
   offset; then the fired file's net IMEP (full 720 deg loop, mean cycle) with the file's angles
   as they are and with that offset applied (the correction ``estimate`` applies,
   :func:`enclosed_mass.io.conditions.prepare_pressure`), against the BMEP of 18 N m brake torque on
   the displacement (:math:`4\\pi T / V_d`). The net IMEP must exceed the BMEP by the friction mean
   effective pressure; it is printed as it comes.

    PYTHONPATH=src python benchmarks/tdc_offset.py [--data DIR]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from enclosed_mass.physics import geometry as geo
from enclosed_mass.io.conditions import prepare_pressure
from enclosed_mass.models.description import Indicating, load_engine
from enclosed_mass.physics.angles import RAD_PER_DEG as DEG
from enclosed_mass.calibrate.tdc import MotoredEngine, default_window, tdc_offset, tdc_offset_of_engine

SHIFTS = (-2.0, 0.7, 2.0)
SPEEDS = (2000.0, 4000.0)
BRAKE_TORQUE = 18.0  # [N m], fired-18nm-dme.txt
YANMAR_SPEED = 1800.0  # [rpm], "about 1800 rpm" (data README)


def plant_rows(noise=0.0, cycles=1, seed=0):
    from enclosed_mass.studies.plants import PlantParameters, sensor, simulate_closed_cycle

    rows = []
    rng = np.random.default_rng(seed)
    for speed in SPEEDS:
        pr = PlantParameters(speed_rpm=speed, burn_law="none", pressure_ivc=1.0e5, temperature_ivc=320.0,
                             blowby_area=0.2e-6, crevice_volume=0.5e-6)
        res = simulate_closed_cycle(pr, resolution=0.2 * DEG)
        engine = MotoredEngine(bore=pr.bore, stroke=pr.stroke, rod=pr.rod, compression_ratio=pr.compression_ratio,
                               compression_ratio_std=0.3, wall_temperature=pr.wall_temperature,
                               temperature_start=pr.temperature_ivc + 10.0)
        for shift in SHIFTS:
            p = sensor.tdc_phase_error(res.theta, res.pressure, -shift * DEG)
            p = np.stack([sensor.white_noise(p, noise, rng) for _ in range(cycles)])
            t0 = time.perf_counter()
            r = tdc_offset(res.theta, p, engine, speed, default_window(pr.ivc, pr.evo))
            rows.append((speed, shift, r, time.perf_counter() - t0))
    return rows


def net_imep(theta, pressure, spec):
    """Net IMEP [Pa] of a mean cycle over its whole 720 deg loop (closed from the last sample to the first)."""
    g = spec.geometry
    v = geo.volume(theta, g.bore, g.stroke, g.rod, g.compression_ratio)
    vv, pp = np.append(v, v[0]), np.append(pressure, pressure[0])
    return float(np.sum(0.5 * (pp[1:] + pp[:-1]) * np.diff(vv))) / geo.displacement_volume(g.bore, g.stroke)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", help="folder of the Yanmar files (default ../shared/data/yanmar-l100v)")
    a = ap.parse_args(argv)

    print("## Independent plant: offset found vs the shift (file's angle of the true TDC)")
    print("| speed rpm | shift deg | noise | found deg | error deg | SE deg | |error|/SE | loss angle deg | s |")
    print("|---|---|---|---|---|---|---|---|---|")
    worst = 0.0
    covered = 0
    total = 0
    for noise, cycles in ((0.0, 1), (0.1e5, 20)):
        for speed, shift, r, dt in plant_rows(noise, cycles):
            err = math.degrees(r.offset) - shift
            se = math.degrees(r.standard_error)
            worst = max(worst, abs(err))
            covered += abs(err) <= 2 * se
            total += 1
            label = "none" if noise == 0 else f"{noise * 1e-5:g} bar x {cycles}"
            print(f"| {speed:g} | {shift:+.1f} | {label} | {math.degrees(r.offset):+.3f} | {err:+.3f} | {se:.3f} | "
                  f"{abs(err) / se:.2f} | {math.degrees(r.loss_angle):.2f} | {dt:.2f} |")
    print(f"\nworst |error| {worst:.3f} deg (target 0.1); |error| <= 2 SE in {covered} of {total}\n")

    data = Path(a.data) if a.data else Path(__file__).resolve().parents[2] / "shared" / "data" / "yanmar-l100v"
    motored, fired = data / "motored.txt", data / "fired-18nm-dme.txt"
    if not (motored.is_file() and fired.is_file()):
        print(f"Yanmar files not found in {data}: skipped")
        return 0
    from enclosed_mass.io import read_pressure

    spec = load_engine("yanmar-l100v")
    m = read_pressure(motored, speed_rpm=YANMAR_SPEED)
    r = tdc_offset_of_engine(m.theta, m.pressure, spec, YANMAR_SPEED)
    d = r.to_json_dict()
    print("## Yanmar L100V motored file")
    print(f"tdc offset: {d['tdc_offset_deg']:+.2f} deg +- {d['standard_error_deg']:.2f} deg "
          f"(noise {d['statistical_error_deg']:.3f}, compression ratio {d['compression_ratio_error_deg']:.3f}, "
          f"loss model {d['model_error_deg']:.3f}); loss angle {d['loss_angle_deg']:.2f} deg; gamma {d['gamma']:.3f}")
    for w in r.warnings:
        print(f"warning: {w}")

    f = read_pressure(fired, speed_rpm=YANMAR_SPEED)
    mean = np.nanmean(f.pressure, axis=0)
    g = spec.geometry
    bmep = 4 * math.pi * BRAKE_TORQUE / geo.displacement_volume(g.bore, g.stroke)
    print("\n## Yanmar fired file: net IMEP of the mean cycle vs BMEP "
          f"{bmep * 1e-5:.3f} bar (18 N m on {geo.displacement_volume(g.bore, g.stroke) * 1e6:.1f} cm3)")
    print("| TDC offset applied deg | net IMEP bar | IMEP / BMEP - 1 |")
    print("|---|---|---|")
    for label, off in (("0 (file as is)", 0.0), (f"{d['tdc_offset_deg']:+.2f} (tdc)", r.offset),
                       (f"{d['tdc_offset_deg'] - d['standard_error_deg']:+.2f} (tdc - SE)", r.offset - r.standard_error),
                       (f"{d['tdc_offset_deg'] + d['standard_error_deg']:+.2f} (tdc + SE)", r.offset + r.standard_error)):
        th, p = prepare_pressure(f.theta, mean[None, :], spec.replace(indicating=Indicating(tdc_offset=off)))
        imep = net_imep(th, p[0], spec)
        print(f"| {label} | {imep * 1e-5:.3f} | {100 * (imep / bmep - 1):+.1f} % |")
    print("\nsensitivity: d(net IMEP)/d(offset) on this file, about "
          f"{_slope(f.theta, mean, spec) * 1e-5:.3f} bar per deg")
    return 0


def _slope(theta, mean, spec):
    vals = []
    for off in (-0.5 * DEG, 0.5 * DEG):
        th, p = prepare_pressure(theta, mean[None, :], spec.replace(indicating=Indicating(tdc_offset=off)))
        vals.append(net_imep(th, p[0], spec))
    return (vals[1] - vals[0]) / 1.0


if __name__ == "__main__":
    sys.exit(main())
