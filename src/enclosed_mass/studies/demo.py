"""The demo: the main job on an example bench file of the virtual engine.

:func:`run_demo` simulates a bench file (:func:`enclosed_mass.virtual_bench.simulate_bench`:
cycle-to-cycle combustion variation, sensor noise, a pegging offset), writes it as a
long CSV, reads it back like any measured file, estimates it with the default method,
and writes the results CSV and the report of the file
(:func:`enclosed_mass.studies.measured_report.write_measured_report`), with the truth
beside them. :func:`warm_up` runs the same path on a few cycles to fill numba's cache.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

__all__ = ["DEMO_POINT", "run_demo", "warm_up"]

DEMO_POINT = {"engine": "paper-si-1.2", "speed_rpm": 2000.0, "imep_bar": 6.0, "cycles": 100, "noise_bar": 0.05,
              "cycle_variation_pct": 5.0, "offset_bar": 0.3, "resolution_deg": 0.1, "seed": 1}
"""The example bench file: operating point and sensor of the demo."""


def run_demo(out, *, n_cycles: int = DEMO_POINT["cycles"], report: bool = True, seed: int = DEMO_POINT["seed"]) -> dict:
    """Simulate, estimate and report the example bench file into ``out``.

    Parameters
    ----------
    out : str or Path, folder (created): ``bench.csv``, ``results.csv``, ``truth.json``,
        and with ``report`` the folder ``report/`` (report.md, report.html, PNGs)
    n_cycles : int
    report : bool
    seed : int

    Returns
    -------
    dict with ``files`` (paths written), ``status_counts``, ``source_counts``
    (:meth:`~enclosed_mass.estimators.base.EstimateResult.source_counts`), ``mean_mass_mg``,
    ``mean_standard_error_mg``, ``true_mass_mg``, ``mean_imep_net_bar``, ``true_imep_net_bar``
    """
    from .. import analysis
    from ..models.description import load_engine
    from ..estimators import DEFAULT_METHOD
    from ..io import read_pressure
    from ..io.csv_long import write_long_csv
    from ..io.results_csv import write_estimates
    from ..virtual_bench import simulate_bench

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    d = DEMO_POINT
    spec = load_engine(d["engine"])
    bench = simulate_bench(spec, d["speed_rpm"], d["imep_bar"] * 1e5, n_cycles=n_cycles, noise=d["noise_bar"] * 1e5,
                           cycle_variation=d["cycle_variation_pct"] / 100, offset=d["offset_bar"] * 1e5,
                           resolution=math.radians(d["resolution_deg"]), seed=seed)
    bench_csv = write_long_csv(out / "bench.csv", bench.data)
    data = read_pressure(bench_csv, speed_rpm=d["speed_rpm"])
    result = analysis.estimate(data, spec, d["speed_rpm"], method=DEFAULT_METHOD)
    results_csv = write_estimates(out / "results.csv", result, source=str(bench_csv))
    truth = {"trapped_mass_mg": float(bench.trapped_mass * 1e6), "imep_net_bar": float(bench.summary.imep_net * 1e-5),
             "mfb50_deg": [round(math.degrees(x), 4) for x in bench.mfb50], **{k: d[k] for k in d if k != "cycles"},
             "cycles": n_cycles}
    truth_json = out / "truth.json"
    from ..output_files import atomic_write_text

    atomic_write_text(truth_json, json.dumps(truth, indent=1))
    files = [bench_csv, results_csv, truth_json]
    if report:
        from .measured_report import write_measured_report

        md = write_measured_report(result, data, spec, d["speed_rpm"], out / "report",
                                   title=f"Demo: virtual engine, {d['speed_rpm']:g} rpm, {d['imep_bar']:g} bar, "
                                         f"{n_cycles} cycles")
        files += [md, md.with_suffix(".html")]
    ok = result.ok
    return {"files": [str(f) for f in files], "status_counts": {k: v for k, v in result.status_counts().items() if v},
            "mean_mass_mg": float(np.mean(result.masses[ok]) * 1e6) if ok.any() else math.nan,
            "mean_standard_error_mg": float(np.mean(result.standard_errors[ok]) * 1e6) if ok.any() else math.nan,
            "source_counts": result.source_counts(), "true_mass_mg": truth["trapped_mass_mg"],
            "mean_imep_net_bar": float(np.nanmean(result.metrics.imep_net) * 1e-5),
            "true_imep_net_bar": truth["imep_net_bar"]}


def warm_up(n_cycles: int = 2) -> None:
    """Compile (or load) every kernel of the demo's path: the virtual engine, the reader,
    the default estimator with its budget, the metrics. Run by the build step (setup.py)
    so that the installed package carries numba's cache; writes only into a temporary
    folder and the cache."""
    import tempfile

    from .. import _kernel_cache

    _kernel_cache.install()
    with tempfile.TemporaryDirectory() as tmp:
        run_demo(tmp, n_cycles=n_cycles, report=False)
