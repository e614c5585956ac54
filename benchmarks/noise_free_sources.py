"""Where the noise-free error of ``simulate`` -> ``estimate`` comes from (issue 19, item 3).

For the six operating points of ``bench_simulate_estimate.py`` (the built-in engine's trace as
``enclosed-mass simulate`` writes it), the default ``mle`` estimate noise-free, then the same
with one thing changed at a time:

- ``true T prior``: the IVC-temperature prior set to the virtual engine's own IVC temperature
  (the one number the compression does not tell; a user never has it);
- ``certain description``: the engine file's ``[uncertainty]`` table set to zero, compression
  and closed windows, the closed window also at a 0.0005 bar noise floor (the default's is
  0.005 bar);
- ``floor 0.00005 bar``: the shipped file at a 0.00005 bar noise floor, the reported estimate
  and the fit's own (fixed-description) mass ``fit_mass`` before the joint posterior's step.

Printed: error [%] and standard error [%] of each (the fit's own mass without one), against the
engine's trapped mass.

Evidence class: shared-code plant (a diagnosis of the estimators on their own engine, not a
validation).

    python benchmarks/noise_free_sources.py
"""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

from enclosed_mass.estimators import estimate
from enclosed_mass.models.description import load_engine

from bench_simulate_estimate import POINTS, trace_point  # noqa: E402 (the same six points and traces)


def _certain(spec):
    """The engine file with every declared one-sigma uncertainty but the IVC-temperature prior's
    set to zero."""
    u = spec.uncertainty
    zero = {f.name: 0.0 for f in dataclasses.fields(u)
            if isinstance(getattr(u, f.name), float) and f.name != "temperature_ivc"}
    return spec.replace(uncertainty=dataclasses.replace(u, **zero))


def main():
    spec = load_engine("paper-si-1.2")
    certain = _certain(spec)
    cols = ["default", "true T prior", "certain, compression", "certain, closed", "certain, closed, floor 0.0005 bar",
            "floor 0.00005 bar", "floor 0.00005 bar, fixed fit"]
    print("| rpm | IMEP bar | true T_IVC K | " + " | ".join(f"{c} error %" + ("" if "fixed" in c else " (SE %)") for c in cols) + " |")
    print("|---|---|---|" + "---|" * len(cols))
    with tempfile.TemporaryDirectory() as tmp:
        for speed, imep in POINTS:
            data, s = trace_point(spec, speed, imep, Path(tmp))
            truth = s["trapped_mass_mg"] * 1e-6
            runs = [(spec, {}), (spec, {"prior_temperature": s["temperature_ivc_K"]}),
                    (certain, {"window": "compression"}), (certain, {"window": "closed"}),
                    (certain, {"window": "closed", "noise_floor": 50.0}), (spec, {"noise_floor": 5.0})]
            cells = []
            for sx, kw in runs:
                c = estimate((data.theta, data.pressure), sx, speed, **kw)[0]
                cells.append(f"{100 * (c.mass / truth - 1):+.2f} ({100 * c.standard_error / truth:.2f})")
            cells.append(f"{100 * (c.diagnostics.extras['fit_mass'] / truth - 1):+.2f}")
            print(f"| {speed:g} | {imep:g} | {s['temperature_ivc_K']:.1f} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
