"""Where the noise-free error of ``simulate`` -> ``estimate`` comes from (issue 19, item 3).

For the six operating points of ``bench_simulate_estimate.py`` (the built-in engine's trace as
``enclosed-mass simulate`` writes it), the default ``mle`` estimate noise-free, then the same
with one thing changed at a time:

- ``true T prior``: the IVC-temperature prior set to the virtual engine's own IVC temperature
  (the one number the compression does not tell; a user never has it);
- ``certain description``: the engine file's ``[uncertainty]`` table set to zero, compression
  and closed windows.

Printed: error [%] and standard error [%] of each, against the engine's trapped mass.

Evidence class: shared-code plant (a diagnosis of the estimators on their own engine, not a
validation).

    python benchmarks/noise_free_sources.py
"""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

from enclosed_mass.estimators import estimate
from enclosed_mass.io import read_pressure
from enclosed_mass.models.description import load_engine
from enclosed_mass.models.virtual_engine import simulate

POINTS = [(1000.0, 11.0), (2000.0, 10.0), (3000.0, 6.0), (4000.0, 3.0), (2000.0, 2.0), (5000.0, 4.0)]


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
    cols = ["default", "true T prior", "certain, compression", "certain, closed"]
    print("| rpm | IMEP bar | true T_IVC K | " + " | ".join(f"{c} error % (SE %)" for c in cols) + " |")
    print("|---|---|---|" + "---|" * len(cols))
    with tempfile.TemporaryDirectory() as tmp:
        for speed, imep in POINTS:
            trace, summary = simulate(spec, speed, imep=imep * 1e5)
            s = summary.to_json_dict()
            path = Path(tmp) / "trace.csv"
            trace.to_csv(path)
            data = read_pressure(path)
            truth = s["trapped_mass_mg"] * 1e-6
            runs = [(spec, {}), (spec, {"prior_temperature": s["temperature_ivc_K"]}),
                    (certain, {"window": "compression"}), (certain, {"window": "closed"})]
            cells = []
            for sx, kw in runs:
                c = estimate((data.theta, data.pressure), sx, speed, **kw)[0]
                cells.append(f"{100 * (c.mass / truth - 1):+.2f} ({100 * c.standard_error / truth:.2f})")
            print(f"| {speed:g} | {imep:g} | {s['temperature_ivc_K']:.1f} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
