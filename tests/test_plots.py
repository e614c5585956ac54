"""Every figure renders a PNG from real results (content is checked visually, not here)."""

import math

import numpy as np
import pytest

from enclosed_mass import plots
from enclosed_mass.calibrate.wall_loss import calibrate_reduced_wall_loss
from enclosed_mass.models.virtual_engine import solve_operating_point
from enclosed_mass.estimators import estimate


def _png(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    return True


@pytest.fixture(scope="module")
def case(paper_engine):
    return solve_operating_point(paper_engine, 3000.0, 6e5, resolution=math.radians(0.5))


def test_cycle_and_calibration(case, paper_engine, tmp_path):
    trace, summary = case
    assert _png(plots.plot_cycle(trace, summary, tmp_path / "c.png"))
    cal = calibrate_reduced_wall_loss(paper_engine, speeds=(2000.0, 3000.0), loads=(6e5,), progress=False)
    assert _png(plots.plot_calibration(cal, tmp_path / "k.png"))


def test_estimates_with_a_failed_cycle(case, paper_engine, tmp_path):
    trace, _ = case
    p = np.vstack([trace.pressure, trace.pressure])
    p[1, np.searchsorted(trace.theta, paper_engine.valves.intake.closes) + 1] = np.nan
    res = estimate((trace.theta, p), paper_engine, 3000.0, method="ideal-gas-ivc")
    assert list(res.statuses) == ["ok", "bad_input"]
    assert _png(plots.plot_estimates(res, [1, 2], tmp_path / "e.png"))
    assert _png(plots.plot_estimates(res, None, tmp_path / "n.png"))  # numbered as the result numbers them


def test_importing_the_plots_never_changes_the_users_backend():
    """Figures are made outside pyplot: a notebook's or a GUI's backend stays (the module used to
    switch every process to Agg on import)."""
    import subprocess
    import sys

    code = ("import matplotlib; matplotlib.use('svg'); import enclosed_mass.plots, "
            "enclosed_mass.studies.measured_report, enclosed_mass.studies.figures; print(matplotlib.get_backend())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "svg"
