"""Shared fixtures. Measured data lives outside the project (../shared), tests skip without it."""

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def paper_engine():
    from enclosed_mass.engine_file import load_engine

    return load_engine("paper-si-1.2")


@pytest.fixture(scope="session")
def yanmar_dir():
    d = SHARED_DATA / "yanmar-l100v"
    if not d.is_dir():
        pytest.skip(f"measured data folder {d} is absent")
    return d
