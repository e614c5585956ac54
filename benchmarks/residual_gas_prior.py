"""A residual-gas IVC-temperature prior from the trace's own gas exchange: tried, not kept.

For the six operating points of ``bench_simulate_estimate.py`` (the built-in engine's noise-free
trace as ``enclosed-mass simulate`` writes it), the IVC temperature from the trace after the
idea of Mladek and Onder (2000), by fixed-point iteration on the trapped mass m:

    T_EVO = p_EVO V_EVO / (m R),   T_EVC = T_EVO (p_EVC / p_EVO)^((gamma - 1) / gamma)  (blowdown)
    m_res = p_EVC V_EVC / (R T_EVC),   x_r = m_res / m
    T_IVC = (1 - x_r) (T_intake + 10 K) + x_r T_r,   m = p_IVC V_IVC / (R T_IVC)

with three choices of the residual's temperature at mixing T_r: T_EVC, T_EVC expanded to the
IVC pressure, and the engine file's exhaust temperature (then m_res from it too). Printed per
point: the engine's IVC temperature and residual fraction, each variant's, and its mass error
[%]; the library's constant prior (intake + 10 K, 5 % residual at the exhaust temperature) is in
``bench_simulate_estimate.py`` (ideal-gas-ivc column). The residual fraction comes out within
0.01; the residual's temperature at mixing does not, at part load.

Evidence class: shared-code plant (a scratch study; nothing of it is in the library).

    python benchmarks/residual_gas_prior.py
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from enclosed_mass.models.description import load_engine
from enclosed_mass.physics import geometry as geo

from bench_simulate_estimate import POINTS, trace_point  # noqa: E402 (the same six points and traces)
HEAT_UP = 10.0  # [K] fresh-charge heating, as the library's constant prior


def residual_prior(theta, p, spec, t_r_choice, iterations=30):
    """(T_IVC [K], residual fraction [-], mass [kg]) of one full-cycle trace (theta [rad], p [Pa])."""
    g, gas = spec.geometry, spec.gas
    r, gam = gas.r, 1.0 + gas.r / gas.cv

    def vol(a):
        return float(geo.volume(a, g.bore, g.stroke, g.rod, g.compression_ratio))

    ivc, evo = spec.valves.intake.closes, spec.valves.exhaust.opens
    evc = spec.valves.exhaust.closes - 4 * np.pi  # the residual of this cycle sits at its start
    p_ivc, p_evo, p_evc = (float(np.interp(a, theta, p)) for a in (ivc, evo, evc))
    t_in = spec.boundary.intake_temperature
    t = t_in + HEAT_UP
    for _ in range(iterations):
        m = p_ivc * vol(ivc) / (r * t)
        t_evc = p_evo * vol(evo) / (m * r) * (p_evc / p_evo) ** ((gam - 1) / gam)
        if t_r_choice == "exhaust temperature":
            t_evc = spec.boundary.exhaust_temperature
        x_r = p_evc * vol(evc) / (r * t_evc) / m
        t_r = t_evc * (p_ivc / p_evc) ** ((gam - 1) / gam) if t_r_choice == "expanded to p_IVC" else t_evc
        t = (1 - x_r) * (t_in + HEAT_UP) + x_r * t_r
    return t, x_r, p_ivc * vol(ivc) / (r * t)


def main():
    spec = load_engine("paper-si-1.2")
    choices = ["at EVC", "expanded to p_IVC", "exhaust temperature"]
    print("| rpm | IMEP bar | engine T_IVC K, x_r | " + " | ".join(f"T_r {c}: T K, x_r, error %" for c in choices) + " |")
    print("|---|---|---|" + "---|" * len(choices))
    with tempfile.TemporaryDirectory() as tmp:
        for speed, imep in POINTS:
            data, s = trace_point(spec, speed, imep, Path(tmp))
            cells = []
            for c in choices:
                t, x_r, m = residual_prior(data.theta, data.pressure[0], spec, c)
                cells.append(f"{t:.1f}, {x_r:.3f}, {100 * (m * 1e6 / s['trapped_mass_mg'] - 1):+.2f}")
            print(f"| {speed:g} | {imep:g} | {s['temperature_ivc_K']:.1f}, {s['residual_gas_fraction']:.3f} | "
                  + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
