import pytest

from enclosed_mass.calibrate.wall_loss import calibrate_reduced_wall_loss
from enclosed_mass.models.description import load_engine, write_engine
from enclosed_mass.physics.heat_transfer import fig2b_error


def test_calibration_fits_and_writes(paper_engine, tmp_path):
    cal = calibrate_reduced_wall_loss(paper_engine, speeds=(2000.0, 4000.0), loads=(6e5,), progress=False)
    assert cal.k1 > 0
    assert len(cal.points) == 2 and not cal.skipped
    assert cal.max_error < 0.25
    # least squares: the fitted law beats itself scaled by 0.8 or 1.25 (a direction in (k1, k0))
    def objective(scale):
        return sum(pt.theta.size * fig2b_error(pt.q_woschni, scale * pt.q_reduced) ** 2 for pt in cal.points)

    assert objective(1.0) < objective(0.8) and objective(1.0) < objective(1.25)
    path = write_engine(cal.spec, tmp_path / "cal.toml")
    again = load_engine(path)
    assert again.heat_transfer.k1 == pytest.approx(cal.k1, rel=1e-9)
    assert again.heat_transfer.k0 == pytest.approx(cal.k0, rel=1e-9)


def test_unreachable_points_are_skipped_not_fatal(paper_engine):
    cal = calibrate_reduced_wall_loss(paper_engine, speeds=(3000.0,), loads=(6e5, 80e5), progress=False)
    assert len(cal.points) == 1
    assert len(cal.skipped) == 1 and "outside the reachable range" in cal.skipped[0][2]


def test_compression_phase_fit_is_physical(paper_engine):
    closed = calibrate_reduced_wall_loss(paper_engine, speeds=(2000.0, 4000.0), loads=(6e5,), progress=False)
    comp = calibrate_reduced_wall_loss(paper_engine, speeds=(2000.0, 4000.0), loads=(6e5,), phase="compression",
                                       progress=False)
    assert comp.phase == "compression" and closed.phase == "closed"
    # fitted on compression only, the law has (nearly) no loss at the wall temperature
    assert 0.8 < comp.k0 / comp.k1 < 1.2
    assert comp.max_error < 0.15
    with pytest.raises(ValueError, match="phase"):
        calibrate_reduced_wall_loss(paper_engine, speeds=(2000.0,), loads=(6e5,), phase="exhaust", progress=False)
