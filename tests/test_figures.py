"""The report figures of the studies render PNGs from real results (content is checked visually)."""

from enclosed_mass.studies import figures
from enclosed_mass.studies.accuracy import ESTIMATORS, conditions, metrics, run_condition


def _png(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    return True


def test_study_figures(tmp_path):
    recs = []
    for i, cond in enumerate(conditions(quick=True)[:2]):
        rec = run_condition(cond, i, 2, estimators=ESTIMATORS[1:3])
        rec["metrics"] = metrics(rec)
        recs.append(rec)
    study = {"conditions": recs}
    assert _png(figures.plot_study_noise(study, tmp_path / "n.png"))
    assert _png(figures.plot_study_sensitivity(study, tmp_path / "s.png"))
