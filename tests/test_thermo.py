import numpy as np
import pytest

from enclosed_mass.physics import thermo


def test_constant_gas_is_the_papers():
    g = thermo.constant_gas(287.0, 820.0)
    t = np.array([300.0, 1200.0, 2500.0])
    np.testing.assert_allclose(thermo.internal_energy(g, t), 820.0 * t)
    np.testing.assert_allclose(thermo.cv(g, t), 820.0)
    np.testing.assert_allclose(thermo.gamma(g, t), (820 + 287) / 820)


def test_air_reference_values():
    a = thermo.air()
    assert a.r == pytest.approx(288.2, rel=2e-3)  # 21/79 O2/N2, argon lumped in N2
    assert thermo.cp(a, 300.0) == pytest.approx(1007.0, rel=5e-3)  # tables: 1005-1007 J/(kg K)
    assert thermo.gamma(a, 300.0) == pytest.approx(1.400, abs=2e-3)
    assert thermo.cp(a, 1500.0) == pytest.approx(1216.0, rel=1e-2)
    assert thermo.enthalpy(a, thermo.T_REF) == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("gas", [thermo.air(), thermo.fresh_charge(1.0), thermo.burned_gas(1.2)])
def test_enthalpy_derivative_is_cp_and_continuous(gas):
    t = np.linspace(250, 2900, 60)
    h = 1e-3
    fd = (thermo.enthalpy(gas, t + h) - thermo.enthalpy(gas, t - h)) / (2 * h)
    np.testing.assert_allclose(fd, thermo.cp(gas, t), rtol=1e-6)
    below, above = thermo.enthalpy(gas, np.array([999.999999, 1000.000001]))
    assert above - below == pytest.approx(0.0, abs=1e-2)


def test_composition_consistency():
    fresh, burned = thermo.fresh_charge(1.0), thermo.burned_gas(1.0)
    # mass is conserved by the reaction; moles go from 1 + 59.5 to 64 per mole of fuel
    n_fresh, n_burned = 1 + 12.5 * (1 + 0.79 / 0.21), 8 + 9 + 12.5 * 0.79 / 0.21
    assert burned.r / fresh.r == pytest.approx(n_burned / n_fresh, rel=1e-9)
    # lean mixtures: lambda = 2 has excess O2 in the products and a larger r than stoichiometric
    assert thermo.burned_gas(2.0).r < burned.r
    # burned gas has the lower gamma at combustion temperatures
    assert thermo.gamma(burned, 2500.0) < thermo.gamma(thermo.air(), 2500.0)


def test_mix_is_linear():
    a, b = thermo.fresh_charge(1.0), thermo.burned_gas(1.0)
    m = thermo.mix(a, b, 0.3)
    t = np.array([400.0, 1800.0])
    np.testing.assert_allclose(thermo.cp(m, t), 0.7 * thermo.cp(a, t) + 0.3 * thermo.cp(b, t))
    assert m.r == pytest.approx(0.7 * a.r + 0.3 * b.r)


def test_scalar_kernels_match_vector_functions():
    g = thermo.burned_gas(1.0)
    arr = g.as_array()
    assert arr.size == thermo.PROPS_LEN
    for t in (300.0, 999.0, 1001.0, 2600.0):
        assert thermo.cp_scalar(arr, t) == pytest.approx(float(thermo.cp(g, t)), rel=1e-13)
        assert thermo.h_scalar(arr, t) == pytest.approx(float(thermo.enthalpy(g, t)), rel=1e-12, abs=1e-9)
        assert thermo.u_scalar(arr, t) == pytest.approx(float(thermo.internal_energy(g, t)), rel=1e-12, abs=1e-9)


def test_rejects_bad_input():
    with pytest.raises(ValueError, match="lambda >= 1"):
        thermo.burned_gas(0.9)
    with pytest.raises(ValueError, match="unknown species"):
        thermo.species_gas({"XE": 1.0})
    with pytest.raises(ValueError, match="fuel"):
        thermo.fresh_charge(1.0, fuel="methanol")


def test_direct_injection_charge_is_air(paper_engine):
    import dataclasses

    di = dataclasses.replace(paper_engine.gas, charge="air")
    fresh, burned = thermo.gas_pair(di, 2.0, "variable")
    assert fresh.r == pytest.approx(thermo.air().r)
    assert burned.r == pytest.approx(thermo.burned_gas(2.0).r)
    pf, _ = thermo.gas_pair(paper_engine.gas, 1.0, "variable")
    assert pf.r < thermo.air().r  # fuel vapour lowers r
