"""What the command line and an estimate run import, and the lazy pieces behind that.

No timing here (benchmarks/ prints it): these tests pin the modules a fresh interpreter
loads, which is what decides the command line's start-up.
"""

import json
import os
import pickle
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

import enclosed_mass.estimators as est
from enclosed_mass.physics import geometry, heat_transfer

SRC = Path(__file__).resolve().parents[1] / "src"

# what `enclosed-mass estimate` loads before its first cycle with the default method
_ESTIMATE_RUN = """
import json, sys
import enclosed_mass.cli, enclosed_mass.batch, enclosed_mass.io, enclosed_mass.io.results_csv, enclosed_mass.models.description
from enclosed_mass.estimators import DEFAULT_METHOD, METHODS
METHODS[DEFAULT_METHOD]
after_cli = json.loads(sys.argv[1])
print(json.dumps({"modules": sorted(sys.modules), "cli_only": after_cli}))
"""


def _fresh_modules(code, *args):
    env = dict(os.environ, PYTHONPATH=str(SRC) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, env=env,
                         timeout=300, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _loaded(modules, prefix):
    return [m for m in modules if m == prefix or m.startswith(prefix + ".")]


def test_cli_import_loads_no_heavy_dependency():
    mods = _fresh_modules("import enclosed_mass.cli, sys, json; print(json.dumps(sorted(sys.modules)))")
    for heavy in ("numpy", "numba", "scipy", "matplotlib", "cantera", "enclosed_mass.estimators"):
        assert not _loaded(mods, heavy), heavy


def test_default_estimate_run_imports_only_its_estimator():
    mods = _fresh_modules(_ESTIMATE_RUN, "[]")["modules"]
    assert est.DEFAULT_METHOD == "mle" and "enclosed_mass.estimators.mle" in mods
    for unused in ("scipy.stats", "scipy.signal", "scipy.interpolate", "matplotlib", "cantera",
                   "enclosed_mass.estimators.hgo", "enclosed_mass.estimators.ekf",
                   "enclosed_mass.estimators.ukf", "enclosed_mass.plots", "enclosed_mass.studies"):
        assert not _loaded(mods, unused), unused


def test_public_estimator_names_resolve_to_their_modules():
    from enclosed_mass.estimators import bound, ekf, hgo, ideal_gas, mle, ukf

    for name in est.__all__:
        assert getattr(est, name) is not None, name
        assert name in dir(est)
    assert est.hgo_estimate is hgo.hgo_estimate and est.lqe is hgo.lqe
    assert est.cramer_rao_bound is bound.cramer_rao_bound and est.INFORMATION_SETS is bound.INFORMATION_SETS
    assert est.METHODS["ekf"] is ekf.ekf_estimate and est.METHODS["ukf"] is ukf.ukf_estimate
    assert est.METHODS["mle"] is mle.mle_estimate
    assert est.METHODS["ideal-gas-ivc"] is ideal_gas.ideal_gas_estimate
    assert sorted(est.METHODS) == ["ekf", "hgo", "ideal-gas-ivc", "mle", "ukf"]
    with pytest.raises(AttributeError, match="no_such_name"):
        est.no_such_name  # noqa: B018
    with pytest.raises(KeyError):
        est.METHODS["no-such-method"]
    assert "no-such-method" not in est.METHODS


def test_method_registry_entry_can_be_replaced_and_restored(monkeypatch):
    original = est.METHODS["ideal-gas-ivc"]
    sentinel = object()
    seen = []

    def fake(theta, pressure, spec, speed_rpm, opts):
        seen.append(pressure.shape)
        return sentinel

    monkeypatch.setitem(est.METHODS, "ideal-gas-ivc", fake)
    theta = np.linspace(-np.pi, 0.0, 5)
    spec = types.SimpleNamespace(calibration=None)
    assert est.estimate((theta, np.full((2, 5), 1e5)), spec, 2000.0, method="ideal-gas-ivc") is sentinel
    assert seen == [(2, 5)]
    monkeypatch.undo()
    assert est.METHODS["ideal-gas-ivc"] is original


def test_laws_are_one_frozen_float64_loop_built_on_first_use():
    theta = np.linspace(-np.pi, np.pi, 7)
    # integers are cast to the one float64 loop, as numba.vectorize([sig]) does, never compiled anew
    v_int = geometry.volume(theta, 0.08, 0.09, 0.15, 10)
    v = geometry.volume(theta, 0.08, 0.09, 0.15, 10.0)
    np.testing.assert_array_equal(v_int, v)
    assert geometry.volume.types == ["ddddd->d"]
    with pytest.raises(TypeError):
        geometry.volume(theta.astype(complex), 0.08, 0.09, 0.15, 10.0)
    assert geometry.volume.types == ["ddddd->d"]
    # the crank-slider law against its closed form
    a, rod, bore = 0.045, 0.15, 0.08
    x = rod + a - a * np.cos(theta) - np.sqrt(rod ** 2 - (a * np.sin(theta)) ** 2)
    vc = 0.25 * np.pi * bore ** 2 * 0.09 / 9.0
    np.testing.assert_allclose(v, vc + 0.25 * np.pi * bore ** 2 * x, rtol=1e-14)
    again = pickle.loads(pickle.dumps(heat_transfer.wall_heat_loss))
    assert again(200.0, 0.01, 900.0, 450.0) == heat_transfer.wall_heat_loss(200.0, 0.01, 900.0, 450.0)
