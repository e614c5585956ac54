"""Independent plants of the mismatch bench: physics, published laws, validation, independence."""

import ast
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cantera")

from enclosed_mass.studies.plants import PlantParameters, burn_fraction, make_charge, orifice_mass_flow, sensor
from enclosed_mass.studies.plants import simulate_closed_cycle
from enclosed_mass.studies.plants import kinematics as kin
from enclosed_mass.studies.plants.charge import REFERENCE_TEMPERATURE
from enclosed_mass.studies.plants.wall_heat import annand_coefficient, hohenberg_coefficient

DEG = math.pi / 180
SRC = Path(__file__).resolve().parents[1] / "src"
FORBIDDEN = ("closed_model", "engine", "estimators", "thermo", "heat_transfer", "combustion", "kernels",
             "reduced_model", "geometry")
COARSE = 0.5 * DEG


@pytest.fixture(scope="module")
def charge():
    return make_charge()


# ----------------------------------------------------------------------------- independence
def _module_file(name):
    parts = name.split(".")
    base = SRC.joinpath(*parts)
    for cand in (base.with_suffix(".py"), base / "__init__.py"):
        if cand.is_file():
            return cand
    return None


def _enclosed_imports(name, path):
    """enclosed_mass modules imported by one module (absolute and relative, packages included)."""
    tree = ast.parse(path.read_text())
    pkg = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module
            found.add(mod)
            found |= {f"{mod}.{a.name}" for a in node.names}  # "from . import kinematics"
    out = set()
    for mod in found:
        if mod and mod.split(".")[0] == "enclosed_mass":
            parts = mod.split(".")
            out |= {".".join(parts[:i]) for i in range(1, len(parts) + 1) if _module_file(".".join(parts[:i]))}
    return out


def test_plants_import_nothing_from_the_estimators_models():
    start = ["enclosed_mass.studies.plants"] + [f"enclosed_mass.studies.plants.{p.stem}"
                                                for p in (SRC / "enclosed_mass/studies/plants").glob("*.py")]
    seen, todo = set(), list(start)
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        todo += sorted(_enclosed_imports(name, _module_file(name)) - seen)
    assert "enclosed_mass.studies.plants.closed_cycle" in seen  # the walk reached the modules
    bad = sorted(n for n in seen if n.split(".")[1:2] and n.split(".")[1] in FORBIDDEN)
    assert bad == [], f"plants import estimator model modules: {bad}"


def test_plants_runtime_imports_stay_clean():
    code = ("import sys; import enclosed_mass.studies.plants as P; "
            "P.simulate_closed_cycle(P.PlantParameters(), resolution=0.02); "
            f"print([m for m in sys.modules if m.split('.')[0] == 'enclosed_mass' and m.split('.')[1:2] "
            f"and m.split('.')[1] in {FORBIDDEN!r}])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={"PYTHONPATH": str(SRC), "PATH": "/usr/bin:/bin"})
    assert out.stdout.strip() == "[]"


# ----------------------------------------------------------------------------- kinematics and laws
def test_crank_slider_limits_and_derivative():
    b, s, l, cr = 0.069, 0.0768, 0.128, 9.8
    vd = math.pi / 4 * b**2 * s
    assert kin.cylinder_volume(0.0, b, s, l, cr) == pytest.approx(vd / (cr - 1), rel=1e-12)
    assert kin.cylinder_volume(math.pi, b, s, l, cr) == pytest.approx(vd / (cr - 1) + vd, rel=1e-12)
    th = np.linspace(-3, 3, 41)
    h = 1e-6
    fd = (kin.cylinder_volume(th + h, b, s, l, cr) - kin.cylinder_volume(th - h, b, s, l, cr)) / (2 * h)
    assert np.allclose(kin.cylinder_volume_rate(th, b, s, l), fd, rtol=1e-6, atol=1e-12)
    # area at TDC: two discs plus the clearance-height liner, 4 Vc / B
    assert kin.heat_transfer_area(0.0, b, s, l, cr) == pytest.approx(math.pi * b**2 / 2 + 4 * vd / (cr - 1) / b)


def test_hohenberg_hand_value():
    # 130 * (1e-4)^-0.06 * 20^0.8 * 800^-0.4 * (7.68 + 1.4)^0.8
    # = 130 * 1.73780 * 10.9856 * 0.068975 * 5.84095 = 1000.0 W/(m2 K)
    assert hohenberg_coefficient(20e5, 800.0, 1e-4, 7.68) == pytest.approx(1000.0, rel=2e-4)


def test_annand_hand_value():
    # Re = 10 * 7.68 * 0.069 / 3.5e-5 = 151 406; Re^0.7 = 4227.7; 0.49 * 0.05 / 0.069 = 0.355072
    assert annand_coefficient(10.0, 0.05, 3.5e-5, 0.069, 7.68) == pytest.approx(0.355072 * 4227.7, rel=2e-4)


def test_orifice_choked_and_subsonic():
    # choked: A p / sqrt(R T) sqrt(g) (2/(g+1))^((g+1)/(2(g-1))) = 6.59966e-3 * 1.183216 * 0.578704
    assert orifice_mass_flow(1e-6, 50e5, 2000.0, 1e5, 287.0, 1.4) == pytest.approx(4.5189e-3, rel=1e-4)
    # subsonic, incompressible limit: A sqrt(2 rho dp)
    p, dp, t = 1e5, 10.0, 300.0
    rho = p / (287.0 * t)
    assert orifice_mass_flow(1e-6, p + dp, t, p, 287.0, 1.4) == pytest.approx(1e-6 * math.sqrt(2 * rho * dp), rel=1e-3)
    assert orifice_mass_flow(1e-6, p, t, p + 1, 287.0, 1.4) == 0.0


def test_burn_laws_reach_efficiency_and_integrate():
    for law in ("double-wiebe", "cosine"):
        pr = PlantParameters(burn_law=law, combustion_efficiency=0.95)
        th = np.linspace(pr.ivc, pr.evo, 20001)
        x, dx = burn_fraction(th, pr)
        assert x[0] == 0.0 and x[-1] == pytest.approx(0.95, rel=1e-3)
        assert np.trapezoid(dx, th) == pytest.approx(x[-1], rel=1e-5)
        assert np.all(np.diff(x) >= -1e-15)


def test_charge_is_cantera_propane_air(charge):
    assert charge.fuel == "C3H8"
    # stoichiometric propane-air: heating value about LHV 46.35 MJ/kg * fuel fraction 0.0602
    assert charge.heating_value == pytest.approx(2.79e6, rel=0.02)
    assert 1.34 < charge.gamma(400.0, 0.08) < 1.37
    assert charge.gamma(2500.0, 1.0) < 1.27


# ----------------------------------------------------------------------------- plant physics
def test_adiabatic_motored_is_isentropic(charge):
    pr = PlantParameters(heat_law="adiabatic", burn_law="none", blowby_area=0.0, crevice_volume=0.0)
    res = simulate_closed_cycle(pr, resolution=COARSE)
    b = pr.residual_fraction
    s = np.array([charge.entropy(t, p, b) for t, p in zip(res.temperature[::30], res.pressure[::30])])
    assert np.ptp(s) < 1e-6 * abs(s).max() + 1e-3  # J/(kg K)
    # p V^gamma with the local Cantera gamma: d ln p = -gamma d ln V
    lp, lv = np.log(res.pressure), np.log(res.volume)
    g_mid = np.array([charge.gamma(t, b) for t in 0.5 * (res.temperature[1:] + res.temperature[:-1])])
    assert np.allclose(np.diff(lp), -g_mid * np.diff(lv), atol=2e-5)
    assert np.allclose(res.mass, res.trapped_mass, rtol=1e-9)


def test_energy_balance_fired(charge):
    pr = PlantParameters(blowby_area=0.0, crevice_volume=0.0)
    res = simulate_closed_cycle(pr, resolution=0.1 * DEG)
    m = res.trapped_mass
    b0, b1 = res.burned_fraction[0], res.burned_fraction[-1]

    def u_s(t, b):
        return charge.internal_energy(t, b) - charge.internal_energy(REFERENCE_TEMPERATURE, b)

    du = m * (u_s(res.temperature[-1], b1) - u_s(res.temperature[0], b0))
    work = np.trapezoid(res.pressure, res.volume)
    wall = np.trapezoid(res.wall_heat_rate, res.theta)
    release = np.trapezoid(res.heat_release_rate, res.theta)
    assert wall > 0.02 * release  # the wall heat is not negligible here
    # first law from independent trace integrals; the target is 0.5 %, the plant holds 1e-5 (a 1 %
    # error in cv would leave about 0.4 %: the tighter bound catches it)
    assert release == pytest.approx(du + work + wall, rel=1e-4)
    # and the release is the burned charge's heating value
    expected = m * (1 - pr.residual_fraction) * pr.combustion_efficiency * charge.heating_value
    assert release == pytest.approx(expected, rel=1e-3)


def test_cv_scale_scales_the_sensible_energy_only(charge):
    """cv_scale s: the adiabatic compression follows gamma = 1 + R / (s cv_Cantera), and the fired
    first law holds with the sensible energy s (u(T) - u(T_ref)) and the unscaled heating value."""
    s = 1.05
    pr = PlantParameters(heat_law="adiabatic", burn_law="none", cv_scale=s)
    res = simulate_closed_cycle(pr, resolution=COARSE)
    b = pr.residual_fraction
    lp, lv = np.log(res.pressure), np.log(res.volume)
    t_mid = 0.5 * (res.temperature[1:] + res.temperature[:-1])
    cv = np.array([charge.properties(t, b)[1] for t in t_mid])
    g_scaled = 1.0 + charge.gas_constant(b) / (s * cv)
    assert np.allclose(np.diff(lp), -g_scaled * np.diff(lv), atol=2e-5)
    assert not np.allclose(np.diff(lp), -(1.0 + charge.gas_constant(b) / cv) * np.diff(lv), atol=2e-4)
    fired = simulate_closed_cycle(PlantParameters(blowby_area=0.0, crevice_volume=0.0, cv_scale=s),
                                  resolution=0.1 * DEG)
    m, b0, b1 = fired.trapped_mass, fired.burned_fraction[0], fired.burned_fraction[-1]

    def u_s(t, bb):
        return s * (charge.internal_energy(t, bb) - charge.internal_energy(REFERENCE_TEMPERATURE, bb))

    du = m * (u_s(fired.temperature[-1], b1) - u_s(fired.temperature[0], b0))
    work = np.trapezoid(fired.pressure, fired.volume)
    wall = np.trapezoid(fired.wall_heat_rate, fired.theta)
    release = np.trapezoid(fired.heat_release_rate, fired.theta)
    assert release == pytest.approx(du + work + wall, rel=1e-4)
    assert release == pytest.approx(m * (1 - b) * pr.combustion_efficiency * charge.heating_value, rel=1e-3)
    with pytest.raises(ValueError, match="cv_scale"):
        PlantParameters(cv_scale=0.0)


def test_mass_conservation_with_blowby_and_crevice(charge):
    pr = PlantParameters(blowby_area=1e-6, crevice_volume=1e-6)
    res = simulate_closed_cycle(pr, resolution=0.1 * DEG)
    r = np.array([charge.gas_constant(b) for b in res.burned_fraction])
    m_cyl = res.pressure * res.volume / (r * res.temperature)
    m_cr = res.pressure * pr.crevice_volume / (r * pr.wall_temperature)
    # the leakage integrated independently from the orifice law along the trace
    rate = []
    for p, t, rr, b in zip(res.pressure, res.temperature, r, res.burned_fraction):
        g = charge.gamma(t, b)
        if p >= pr.crankcase_pressure:
            rate.append(orifice_mass_flow(pr.blowby_area, p, t, pr.crankcase_pressure, rr, g))
        else:
            rate.append(-orifice_mass_flow(pr.blowby_area, pr.crankcase_pressure, pr.crankcase_temperature, p, rr, g))
    leaked = np.concatenate([[0.0], np.cumsum(0.5 * (np.array(rate[1:]) + rate[:-1]) * np.diff(res.theta))])
    leaked /= pr.angular_speed
    assert leaked[-1] > 0.02 * res.trapped_mass  # a sizeable leak
    assert np.allclose(m_cyl + m_cr + leaked, res.trapped_mass, rtol=2e-4)
    assert np.allclose(res.leaked_mass, leaked, atol=2e-4 * res.trapped_mass)
    assert res.trapped_mass == pytest.approx(m_cyl[0] + m_cr[0], rel=1e-12)


def test_heat_laws_cool_and_differ():
    base = simulate_closed_cycle(PlantParameters(heat_law="adiabatic"), resolution=COARSE)
    hoh = simulate_closed_cycle(PlantParameters(heat_law="hohenberg"), resolution=COARSE)
    ann = simulate_closed_cycle(PlantParameters(heat_law="annand"), resolution=COARSE)
    assert hoh.pressure.max() < base.pressure.max() and ann.pressure.max() < base.pressure.max()
    q_h, q_a = (np.trapezoid(r.wall_heat_rate, r.theta) for r in (hoh, ann))
    assert q_h > 0 and q_a > 0 and abs(q_a / q_h - 1) > 0.1


# ----------------------------------------------------------------------------- validation
@pytest.mark.parametrize("change", [dict(bore=-0.07), dict(compression_ratio=1.0), dict(ivc=0.5),
                                    dict(heat_law="woschni"), dict(burn_law="wiebe"), dict(residual_fraction=1.2),
                                    dict(blowby_area=-1e-7), dict(rod=0.03), dict(temperature_ivc=float("nan")),
                                    dict(combustion_efficiency=1.5), dict(speed_rpm=0.0)])
def test_parameters_reject_bad_input(change):
    with pytest.raises(ValueError):
        PlantParameters(**change)


def test_simulate_rejects_angles_outside_closed_phase():
    pr = PlantParameters()
    with pytest.raises(ValueError, match="IVC..EVO"):
        simulate_closed_cycle(pr, theta=np.linspace(pr.ivc - 0.1, pr.evo, 50))


# ----------------------------------------------------------------------------- sensor
def test_sensor_functions():
    rng = np.random.default_rng(1)
    th = np.radians(np.arange(-180.0, 180.0, 0.1))
    p = 1e5 + 1e5 * np.cos(th)
    noisy = sensor.white_noise(np.broadcast_to(p, (400, p.size)), 500.0, rng)
    assert np.std(noisy - p) == pytest.approx(500.0, rel=0.01)
    assert np.allclose(sensor.pegging_offset(p, 1e4) - p, 1e4)
    shifted = sensor.tdc_phase_error(th, p, math.radians(0.5))
    inner = slice(20, -20)
    assert np.allclose(shifted[inner], 1e5 + 1e5 * np.cos(th[inner] + math.radians(0.5)), rtol=1e-8)
    t1, p1 = sensor.resample(th, p, math.radians(1.0))
    assert np.allclose(np.diff(t1), math.radians(1.0)) and np.allclose(p1, 1e5 + 1e5 * np.cos(t1), rtol=1e-7)
    t2, p2 = sensor.start_at(t1, p1, math.radians(-135.0))
    assert t2[0] == pytest.approx(math.radians(-135.0)) and p2.size == t2.size
    assert np.allclose(sensor.mean_cycle(noisy), p, atol=4 * 500 / math.sqrt(400))
    assert np.allclose(sensor.moving_average(np.arange(10.0), 3)[1:-1], np.arange(1.0, 9.0))
    q = sensor.quantise(p, 381.0)
    assert np.max(np.abs(q - p)) <= 190.5 + 1e-9
    step = np.r_[np.zeros(50), np.ones(2000)]
    y = sensor.butterworth_lowpass(step, 1000.0, 36000.0)
    assert y[0] == 0.0 and y[-1] == pytest.approx(1.0, abs=1e-6) and y[51] < 0.1  # causal, lagging
    with pytest.raises(ValueError):
        sensor.moving_average(p, 4)
    with pytest.raises(ValueError):
        sensor.butterworth_lowpass(p, 20000.0, 36000.0)
