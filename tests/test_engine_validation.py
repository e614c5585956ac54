"""Validation of the virtual engine against an independent reference and real data.

1. Cantera (independent thermodynamics and ODE solver): a closed, non-reacting
   ``IdealGasReactor`` whose volume follows the crank-slider V(theta) through a moving
   wall, with the same wall-loss law evaluated from the reactor's own state, integrated
   IVC -> EVO and compared with ``engine.closed_phase(..., gas="variable")``. Also the
   NASA-7 species and mixture properties against Cantera's ``nasa_gas.yaml``.
   Skipped when cantera is not installed.
2. Measured motored pressure of a Yanmar L100V (``../shared/data/yanmar-l100v``, read in
   place, never copied). Skipped when the folder is absent.

The Yanmar tests check what ``benchmarks/validate_yanmar.py`` prints (run it for the
figures): the engine file as stated (CR 21.2, Woschni 1) over-predicts the measured
motored peak by more than 10 %; raw and IVC-pegged traces differ by less than 0.15 bar
(pegging is not the cause); the effective compression ratio and TDC phase shift fitted
over IVC..EVO (:func:`enclosed_mass.studies.validation.calibrate_motored_engine`) bring
the peak within 3 %. That is a two-parameter calibration on this same trace, not a
prediction.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from enclosed_mass.models import virtual_engine as engine
from enclosed_mass.physics import thermo
from enclosed_mass.physics import geometry as geo
from enclosed_mass.physics import heat_transfer as ht
from enclosed_mass.models.description import load_engine
from enclosed_mass.studies.validation import (
    calibrate_motored_engine,
    closed_phase_figures,
    mean_cycle,
    motored_cycle_deg,
    peg_offset,
    read_multicycle_text,
    spec_with,
)

AIR_N2_PER_O2 = 0.79 / 0.21  # the project's air: 21 % O2, 79 % N2 by mole
CT_NAMES = {"N2": "N2", "O2": "O2", "CO2": "CO2", "H2O": "H2O", "isooctane": "C8H18,isooctane"}


# ------------------------------------------------------------------------- Cantera
@pytest.fixture(scope="module")
def ct():
    return pytest.importorskip("cantera")


@pytest.fixture(scope="module")
def ct_species(ct):
    wanted = set(CT_NAMES.values())
    return [s for s in ct.Species.list_from_file("nasa_gas.yaml") if s.name in wanted]


def _solution(ct, species):
    return ct.Solution(thermo="ideal-gas", species=species)


def fresh_moles(lam):
    o2 = 12.5 * lam
    return {"C8H18,isooctane": 1.0, "O2": o2, "N2": o2 * AIR_N2_PER_O2}


def burned_moles(lam):
    o2 = 12.5 * lam
    return {"CO2": 8.0, "H2O": 9.0, "O2": o2 - 12.5, "N2": o2 * AIR_N2_PER_O2}


def _phase(reactor):
    return reactor.phase if hasattr(type(reactor), "phase") else reactor.thermo


def _reactor(ct, cls, gas):
    try:
        return cls(gas, clone=False)
    except TypeError:  # Cantera < 3.2 has no clone argument
        return cls(gas)


def cantera_closed_phase(ct, species, spec, speed_rpm, theta, p0, t0, heat_transfer):
    """Pressure [Pa] on ``theta`` of a Cantera closed piston reactor (no chemistry).

    heat_transfer: "woschni", "reduced" or None (adiabatic).
    """
    g, h = spec.geometry, spec.heat_transfer
    omega = geo.angular_speed(speed_rpm)
    sp_mean = geo.mean_piston_speed(g.stroke, speed_rpm)
    gas = _solution(ct, species)
    gas.TPX = t0, p0, fresh_moles(spec.combustion.air_fuel_equivalence)
    r = _reactor(ct, ct.IdealGasReactor, gas)
    r.chemistry_enabled = False
    r.volume = float(geo.volume(theta[0], g.bore, g.stroke, g.rod, g.compression_ratio))
    env = _reactor(ct, ct.Reservoir, _solution(ct, species))
    state = _phase(r)

    def crank(t):
        return theta[0] + omega * t

    def velocity(t):  # wall area 1 m2: velocity = dV/dt [m3/s]
        return float(geo.volume_derivative(crank(t), g.bore, g.stroke, g.rod)) * omega

    def heat_loss(t):  # [W] through 1 m2, positive from the gas to the wall
        area = float(geo.wall_area(crank(t), g.bore, g.stroke, g.rod, g.compression_ratio))
        temp, pres = state.T, state.P  # the reactor's current (integrator) state
        if heat_transfer == "woschni":  # closed phase, motored: c2 term = 0
            w = h.woschni.c1_closed * sp_mean
            hc = ht.woschni_coefficient(pres, temp, g.bore, w, h.woschni.coefficient * h.woschni.scale)
            return float(ht.wall_heat_loss(hc, area, temp, h.wall_temperature))
        return float(ht.reduced_wall_heat_loss(area, omega, pres, temp, h.k1, h.k0, h.wall_temperature))

    kwargs = {"A": 1.0, "velocity": velocity}
    if heat_transfer is not None:
        kwargs["Q"] = heat_loss
    ct.Wall(r, env, **kwargs)
    net = ct.ReactorNet([r])
    net.rtol, net.atol = 1e-10, 1e-20
    out = [state.P]
    for t in (theta[1:] - theta[0]) / omega:
        net.advance(t)
        out.append(state.P)
    return np.array(out)


def cantera_isentrope(ct, species, spec, theta, p0, t0):
    """Pressure [Pa] at constant entropy and mass along V(theta) (Cantera equation of state)."""
    g = spec.geometry
    gas = _solution(ct, species)
    gas.TPX = t0, p0, fresh_moles(spec.combustion.air_fuel_equivalence)
    s0, v0 = gas.s, gas.v
    vol = geo.volume(theta, g.bore, g.stroke, g.rod, g.compression_ratio)
    out = []
    for ratio in vol / vol[0]:
        gas.SV = s0, v0 * ratio
        out.append(gas.P)
    return np.array(out)


PAPER_CASES = [(2000.0, 0.9e5, 330.0), (4000.0, 0.4e5, 330.0)]


@pytest.fixture(scope="module")
def paper():
    return load_engine("paper-si-1.2")


def _closed_grid(spec, n=1331):
    return np.linspace(spec.valves.intake.closes, spec.valves.exhaust.opens, n)


@pytest.mark.parametrize("speed,p_ivc,t_ivc", PAPER_CASES)
@pytest.mark.parametrize("mode", ["woschni", "reduced"])
def test_closed_phase_matches_cantera(ct, ct_species, paper, speed, p_ivc, t_ivc, mode):
    theta = _closed_grid(paper)
    ours = engine.closed_phase(paper, speed, theta, p_ivc, t_ivc, heat_transfer=mode, gas="variable")
    ref = cantera_closed_phase(ct, ct_species, paper, speed, theta, p_ivc, t_ivc, mode)
    dev = np.max(np.abs(ours["pressure"] / ref - 1.0))
    assert dev < 0.01, f"max relative pressure deviation {dev:.2e} (target 1 %)"
    # the comparison is not vacuous: the wall loss changes the peak by more than the target
    adiabatic = cantera_closed_phase(ct, ct_species, paper, speed, theta, p_ivc, t_ivc, None)
    assert abs(ref.max() / adiabatic.max() - 1.0) > 0.01


@pytest.mark.parametrize("speed,p_ivc,t_ivc", PAPER_CASES)
def test_adiabatic_closed_phase_matches_cantera_and_isentrope(ct, ct_species, paper, speed, p_ivc, t_ivc):
    spec = spec_with(paper, woschni_scale=0.0)  # h_c = 0: no wall loss
    theta = _closed_grid(spec)
    ours = engine.closed_phase(spec, speed, theta, p_ivc, t_ivc, heat_transfer="woschni", gas="variable")
    assert np.all(ours["wall_heat_rate"][:-1] == 0.0)
    ref = cantera_closed_phase(ct, ct_species, spec, speed, theta, p_ivc, t_ivc, None)
    ise = cantera_isentrope(ct, ct_species, spec, theta, p_ivc, t_ivc)
    assert np.max(np.abs(ours["pressure"] / ref - 1.0)) < 1e-3
    assert np.max(np.abs(ours["pressure"] / ise - 1.0)) < 1e-3


SPECIES_KEYS = ["N2", "O2", "CO2", "H2O", "isooctane"]
T_GRID = np.linspace(300.0, 3000.0, 271)
T_REF = 298.15


def _assert_gas_matches(ours, cgas, composition):
    """cp, h - h(298.15) and r of a GasProperties vs a Cantera mixture (mole fractions)."""
    r_ct = None
    for temp in T_GRID:
        cgas.TPX = T_REF, 1e5, composition
        h_ref = cgas.enthalpy_mass
        cgas.TPX = temp, 1e5, composition
        r_ct = 8314.46261815324 / cgas.mean_molecular_weight
        cp_ours = float(thermo.cp(ours, temp))
        dh_ours = float(thermo.enthalpy(ours, temp) - thermo.enthalpy(ours, T_REF))
        assert cp_ours == pytest.approx(cgas.cp_mass, rel=1e-6), f"cp at {temp} K"
        assert dh_ours == pytest.approx(cgas.enthalpy_mass - h_ref, rel=1e-6), f"h at {temp} K"
    assert ours.r == pytest.approx(r_ct, rel=1e-6)
    # sensible basis: zero at the reference temperature
    assert abs(float(thermo.enthalpy(ours, T_REF))) < 1e-6 * float(thermo.cp(ours, T_REF)) * T_REF


@pytest.mark.parametrize("key", SPECIES_KEYS)
def test_species_properties_match_cantera(ct, ct_species, key):
    _assert_gas_matches(thermo.species_gas({key: 1.0}), _solution(ct, ct_species), {CT_NAMES[key]: 1.0})


@pytest.mark.parametrize("lam", [1.0, 1.5, 2.0])
def test_mixture_properties_match_cantera(ct, ct_species, lam):
    cgas = _solution(ct, ct_species)
    _assert_gas_matches(thermo.fresh_charge(lam), cgas, fresh_moles(lam))
    _assert_gas_matches(thermo.burned_gas(lam), cgas, burned_moles(lam))


def test_air_matches_cantera(ct, ct_species):
    _assert_gas_matches(thermo.air(), _solution(ct, ct_species), {"O2": 1.0, "N2": AIR_N2_PER_O2})


# --------------------------------------------------------------- Yanmar measured data
DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "yanmar-l100v"
MOTORED = DATA / "motored.txt"
SPEED = 1800.0  # [rpm], "about 1800 rpm" (data README)
INTAKE = 101325.0  # [Pa], stated


@pytest.fixture(scope="module")
def yanmar_measured():
    if not MOTORED.is_file():
        pytest.skip(f"measured data absent: {MOTORED}")
    theta, cycles = read_multicycle_text(MOTORED)
    return theta, cycles, mean_cycle(cycles)


@pytest.fixture(scope="module")
def yanmar():
    return load_engine("yanmar-l100v")


def _simulate(spec, gas="variable"):
    return motored_cycle_deg(spec, SPEED, intake_pressure=INTAKE, gas=gas)  # motored variable gas = air


def _window(spec):
    return math.degrees(spec.valves.intake.closes), math.degrees(spec.valves.exhaust.opens)


def test_measured_file_layout(yanmar_measured):
    theta, cycles, pm = yanmar_measured
    assert cycles.shape == (3599, 60)
    assert theta[0] == pytest.approx(-179.8) and theta[-1] == pytest.approx(539.8)
    assert np.allclose(np.diff(theta), 0.2)
    i = int(np.argmax(pm))
    # the README's own figures: mean peak 51.7 bar at -2.6 deg
    assert pm[i] * 1e-5 == pytest.approx(51.7, abs=0.1)
    assert theta[i] == pytest.approx(-2.6, abs=0.05)


def test_raw_pegging_consistent_at_ivc(yanmar_measured, yanmar):
    """The unknown pegging is not what separates model and data: raw vs IVC-pegged differ by ~0.1 bar."""
    theta, _, pm = yanmar_measured
    th, p = _simulate(yanmar)
    assert abs(peg_offset(theta, pm, th, p)) < 0.15e5


def test_yanmar_calibrated_peak_within_3_percent(yanmar_measured, yanmar):
    """Effective CR + TDC phase shift (Woschni 1, air) fitted over IVC..EVO: peak within 3 %."""
    theta, _, pm = yanmar_measured
    ivc, evo = _window(yanmar)
    cal = calibrate_motored_engine(yanmar, theta, pm, SPEED, intake_pressure=INTAKE, gas="variable")
    # plausible effective values: below the nominal 21.2, a TDC offset of a few degrees
    assert 17.0 < cal.compression_ratio < yanmar.geometry.compression_ratio
    assert 1.0 < cal.shift < 4.0
    assert cal.woschni_scale == 1.0
    th, p = _simulate(spec_with(yanmar, compression_ratio=cal.compression_ratio))
    fig = closed_phase_figures(theta, pm, th, p, ivc, evo, shift=cal.shift)
    assert abs(fig.peak_error) < 0.03
    assert abs(fig.angle_sim - fig.angle_meas) < 1.0
    assert fig.rms < 0.5e5
    assert fig.rms == pytest.approx(cal.rms, rel=1e-6)  # the reported residual is the one of the fitted model
    # for contrast, the engine file as stated over-predicts the peak by more than 10 %
    th0, p0 = _simulate(yanmar)
    stated = closed_phase_figures(theta, pm, th0, p0, ivc, evo)
    assert stated.peak_error > 0.10
    assert stated.rms > 5 * fig.rms
