import math

import numpy as np
import pytest

pd = pytest.importorskip("pandas")

import enclosed_mass as em  # noqa: E402
from enclosed_mass.io.csv_long import write_long_csv  # noqa: E402
from enclosed_mass.io.pressure_data import PressureData  # noqa: E402
from enclosed_mass.io.results_csv import METRIC_FILE_COLUMNS, RESULT_COLUMNS, read_results, write_estimates  # noqa: E402
from enclosed_mass.virtual_bench import simulate_bench  # noqa: E402


@pytest.fixture(scope="module")
def bench_file(paper_engine, tmp_path_factory):
    b = simulate_bench(paper_engine, 2000.0, 6e5, n_cycles=3, resolution=math.radians(0.5), seed=2)
    # the file numbers its cycles from 41, and one cycle is broken inside the compression window
    p = b.data.pressure.copy()
    p[1, 520] = np.nan  # -100 deg
    data = PressureData(theta=b.data.theta, pressure=p, cycle_ids=np.array([41, 42, 43]))
    return write_long_csv(tmp_path_factory.mktemp("bench") / "bench.csv", data)


@pytest.fixture(scope="module")
def result(bench_file):
    return em.estimate(bench_file, "paper-si-1.2", speed_rpm=2000.0)


def test_top_level_estimate_keeps_the_files_cycle_numbers(result):
    assert list(result.cycle_numbers) == [41, 42, 43]
    assert [r["cycle"] for r in result.to_rows()] == [41, 42, 43]
    assert result.statuses[1] == "bad_input" and math.isnan(result.masses[1])
    df = result.to_dataframe()
    assert list(df["cycle"]) == [41, 42, 43]
    assert tuple(df.columns) == RESULT_COLUMNS + METRIC_FILE_COLUMNS
    assert df["mass_mg"].iloc[0] == pytest.approx(result.masses[0] * 1e6)
    assert df["imep_net_bar"].iloc[0] == pytest.approx(result.metrics.imep_net[0] * 1e-5)


def test_results_file_round_trips_exactly(result, tmp_path):
    path = write_estimates(tmp_path / "r.csv", result)
    back = read_results(path)
    pd.testing.assert_frame_equal(back, result.to_dataframe(), check_exact=True)
    assert back["message"].iloc[1] != ""  # the bad cycle says why
    # written again from the table's own values: the same bytes
    assert path.read_text().splitlines()[0].split(",") == list(back.columns)


def test_read_results_rejects_other_files(bench_file):
    with pytest.raises(ValueError, match="not a result file"):
        read_results(bench_file)


def test_top_level_names():
    assert em.read_pressure.__module__ == "enclosed_mass.io"
    assert em.load_engine("paper-si-1.2").geometry.bore > 0
    assert set(em.__all__) <= set(dir(em))
    with pytest.raises(AttributeError):
        em.no_such_name  # noqa: B018
    with pytest.raises(ValueError, match="speed_rpm"):
        em.estimate("x.csv")
