"""Shared fixtures. Measured data lives outside the project (../shared), tests skip without it."""

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def paper_engine():
    from enclosed_mass.models.description import load_engine

    return load_engine("paper-si-1.2")


@pytest.fixture(scope="session")
def yanmar_dir():
    d = SHARED_DATA / "yanmar-l100v"
    if not d.is_dir():
        pytest.skip(f"measured data folder {d} is absent")
    return d


@pytest.fixture(scope="session")
def reduced_cycle(paper_engine):
    """(theta [rad], pressure [Pa]) of one 720 deg cycle at 0.5 deg, 2000 rpm: the reduced
    closed-valve model from 1 bar, 330 K at IVC, 1 bar outside the closed phase."""
    import numpy as np

    from enclosed_mass.models.reduced_model import simulate_reduced

    spec = paper_engine
    g, ht, gas = spec.geometry, spec.heat_transfer, spec.gas
    ivc, evo = spec.valves.intake.closes, spec.valves.exhaust.opens
    th = np.radians(-360.0 + 0.5 * np.arange(1440))
    closed = (th >= ivc - 1e-12) & (th <= evo + 1e-12)
    sol = simulate_reduced(th[closed], 1.0e5, 330.0, g, 2000.0, gas.r, gas.cv, ht.k1, ht.k0,
                           ht.wall_temperature)
    p = np.full(th.size, 1.0e5)
    p[closed] = sol.pressure
    return th, p


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The readers' data set (tests/helpers.py) as the canonical long CSV gives it, and its masses."""
    import numpy as np

    from enclosed_mass.io import PressureData, read_pressure, write_long_csv
    from helpers import ANG, P, reader_masses

    f = tmp_path_factory.mktemp("ref") / "canonical.csv"
    write_long_csv(f, PressureData(np.deg2rad(ANG), P * 1e5, [1, 2, 3]))
    d = read_pressure(f)
    return d, reader_masses(d)
