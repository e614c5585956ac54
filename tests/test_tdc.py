"""TDC offset of a motored trace: on the independent Cantera plant (loss angle from Hohenberg wall
heat, crevice and blow-by), on the model's own balance, the command and bad input."""

import json
import math

import numpy as np
import pytest

from enclosed_mass.calibrate import tdc
from enclosed_mass.cli import main

DEG = math.pi / 180


def _plant_engine(pr):
    return tdc.MotoredEngine(bore=pr.bore, stroke=pr.stroke, rod=pr.rod, compression_ratio=pr.compression_ratio,
                             compression_ratio_std=0.3, wall_temperature=pr.wall_temperature,
                             temperature_start=pr.temperature_ivc + 10.0)


@pytest.fixture(scope="module")
def plant_traces():
    pytest.importorskip("cantera")
    from enclosed_mass.studies.plants import PlantParameters, simulate_closed_cycle

    out = {}
    for speed in (2000.0, 4000.0):
        pr = PlantParameters(speed_rpm=speed, burn_law="none", pressure_ivc=1.0e5, temperature_ivc=320.0,
                             blowby_area=0.2e-6, crevice_volume=0.5e-6)
        out[speed] = (pr, simulate_closed_cycle(pr, resolution=0.2 * DEG))
    return out


@pytest.mark.parametrize("speed", [2000.0, 4000.0])
@pytest.mark.parametrize("shift_deg", [-2.0, 0.7, 2.0])
def test_finds_the_shift_of_plant_traces(plant_traces, speed, shift_deg):
    from enclosed_mass.studies.plants import sensor

    pr, res = plant_traces[speed]
    # the file's angle of the true TDC is shift_deg: the sample labelled theta is the true theta - shift
    p = sensor.tdc_phase_error(res.theta, res.pressure, -shift_deg * DEG)
    r = tdc.tdc_offset(res.theta, p, _plant_engine(pr), speed, tdc.default_window(pr.ivc, pr.evo))
    err = r.offset - shift_deg * DEG
    assert abs(err) < 0.1 * DEG
    assert abs(err) < 2 * r.standard_error < 0.3 * DEG
    # the pressure peak comes before TDC (the loss angle), and taking it as TDC would be wrong
    assert 0.2 * DEG < r.loss_angle < 1.0 * DEG
    assert not r.warnings and 1.3 < 1 + r.coefficients["gamma"] < 1.4 and r.coefficients["wall_heat"] > 0


def test_noise_is_in_the_standard_error(plant_traces):
    from enclosed_mass.studies.plants import sensor

    pr, res = plant_traces[2000.0]
    rng = np.random.default_rng(3)
    p = sensor.tdc_phase_error(res.theta, res.pressure, -0.7 * DEG)
    noisy = np.stack([sensor.white_noise(p, 0.1e5, rng) for _ in range(40)])
    few = tdc.tdc_offset(res.theta, noisy[:8], _plant_engine(pr), 2000.0, tdc.default_window(pr.ivc, pr.evo))
    many = tdc.tdc_offset(res.theta, noisy, _plant_engine(pr), 2000.0, tdc.default_window(pr.ivc, pr.evo))
    assert few.cycles == 8 and many.cycles == 40
    assert many.statistical_error < few.statistical_error
    for r in (few, many):
        assert abs(r.offset - 0.7 * DEG) < 2 * r.standard_error < 0.4 * DEG


def test_balance_is_exact_for_a_polytropic_trace():
    """No loss and a constant gamma: the misfit vanishes at the true offset and grows either side."""
    eng = tdc.MotoredEngine(bore=0.08, stroke=0.09, rod=0.15, compression_ratio=12.0)
    from enclosed_mass.physics import geometry as geo

    theta = np.arange(-120, 120.01, 0.2) * DEG
    v = geo.volume(theta - 0.8 * DEG, eng.bore, eng.stroke, eng.rod, eng.compression_ratio)
    p = 1e5 * (v[0] / v) ** 1.35
    r = tdc.tdc_offset(theta, p, eng, 2000.0, (-100 * DEG, 100 * DEG))
    assert r.offset == pytest.approx(0.8 * DEG, abs=0.005 * DEG)
    assert 1 + r.coefficients["gamma"] == pytest.approx(1.35, abs=0.01)
    at = [tdc.energy_balance_misfit(theta[50:-50], p[50:-50], d, eng, 2000.0)[0] for d in (0.3 * DEG, 0.8 * DEG,
                                                                                           1.3 * DEG)]
    assert at[1] < 1e-6 * min(at[0], at[2])


def test_rejects_what_is_not_a_motored_compression():
    eng = tdc.MotoredEngine(bore=0.08, stroke=0.09, rod=0.15, compression_ratio=12.0)
    theta = np.arange(-120, 120.01, 0.2) * DEG
    with pytest.raises(ValueError, match="window"):
        tdc.tdc_offset(theta, np.ones_like(theta) * 1e5, eng, 2000.0, (-10 * DEG, 10 * DEG))
    with pytest.raises(ValueError, match="not a compression|peak inside"):
        tdc.tdc_offset(theta, np.full_like(theta, 1e5) + theta, eng, 2000.0, (-100 * DEG, 100 * DEG))
    with pytest.raises(ValueError, match="speed"):
        tdc.tdc_offset(theta, np.ones_like(theta), eng, 0.0, (-100 * DEG, 100 * DEG))
    with pytest.raises(ValueError, match="theta"):
        tdc.tdc_offset(theta, np.ones(5), eng, 2000.0, (-100 * DEG, 100 * DEG))


def test_tdc_command_prints_writes_and_estimate_applies(plant_traces, tmp_path, capsys):
    """The command on a file of a shifted plant trace; --out writes [indicating] that loads."""
    from enclosed_mass.models.description import Indicating, load_engine, write_engine
    from enclosed_mass.studies.plants import sensor

    pr, res = plant_traces[4000.0]
    spec = load_engine()
    g = spec.geometry
    import dataclasses

    spec = spec.replace(geometry=dataclasses.replace(g, bore=pr.bore, stroke=pr.stroke, rod=pr.rod,
                                                     compression_ratio=pr.compression_ratio),
                        valves=dataclasses.replace(
                            spec.valves, intake=dataclasses.replace(spec.valves.intake, closes=pr.ivc),
                            exhaust=dataclasses.replace(spec.valves.exhaust, opens=pr.evo)),
                        boundary=dataclasses.replace(spec.boundary, intake_temperature=pr.temperature_ivc))
    engine = write_engine(spec, tmp_path / "plant.toml")
    p = sensor.tdc_phase_error(res.theta, res.pressure, -2.0 * DEG)
    f = tmp_path / "motored.csv"
    f.write_text("crank_angle_deg,pressure_bar\n" + "".join(f"{a:.4f},{v:.6f}\n" for a, v in
                                                           zip(np.degrees(res.theta), p * 1e-5)))
    out = tmp_path / "with_tdc.toml"
    assert main(["tdc", str(f), "--engine", str(engine), "--speed", "4000", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    line = text.splitlines()[0]
    assert line.startswith("tdc offset: +") and line.endswith(" deg") and " deg +- " in line
    assert abs(float(line.split()[2]) - 2.0) < 0.1
    written = load_engine(out)
    assert abs(written.indicating.tdc_offset - 2.0 * DEG) < 0.1 * DEG and written.indicating.tdc_offset_std > 0
    assert written.replace(indicating=Indicating()) == spec
    assert main(["tdc", str(f), "--engine", str(engine), "--speed", "4000", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert abs(d["tdc_offset_deg"] - 2.0) < 0.1 and d["standard_error_deg"] > 0
    assert main(["tdc", str(f), "--engine", str(engine), "--speed", "4000", "--out", str(f)]) == 2
    assert f.read_text().startswith("crank_angle_deg")  # the input is never overwritten
