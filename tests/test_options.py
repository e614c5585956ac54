"""The one options object: validated once, unknown names and ignored options rejected,
and the command line's range checks at the edge (one line naming the flag)."""

import math

import numpy as np
import pytest

from enclosed_mass.cli import main
from enclosed_mass.models.description import load_engine
from enclosed_mass.estimators import (METHODS, EstimateOptions, HgoOptions, KalmanOptions, MleOptions, OptionError,
                                      estimate, resolve_options, valid_fields)

SPEC = load_engine()


@pytest.mark.parametrize("field,value", [
    ("prior_temperature", -300.0), ("prior_temperature", 0.0), ("prior_temperature", 1500.0),
    ("prior_temperature", math.nan), ("prior_temperature_std", -5.0), ("prior_temperature_std", 0.0),
    ("prior_temperature_std", math.inf), ("sigma", 0.0), ("sigma", -1.0), ("sigma", math.nan),
    ("residual_fraction", 0.5), ("residual_fraction", -0.01), ("gas", "ideal"), ("window", "bogus"),
    ("window", (1.0, 0.5)), ("window", (0.0, math.nan)), ("keep_traces", "yes"),
])
def test_out_of_range_options_name_field_value_and_range(field, value):
    with pytest.raises(OptionError, match=field) as exc:
        EstimateOptions(**{field: value})
    assert exc.value.field == field and "accepted" in str(exc.value)


@pytest.mark.parametrize("kind,field,value", [
    (MleOptions, "decimate", 0), (MleOptions, "max_nfev", 1.5), (MleOptions, "unknowns", "everything"),
    (MleOptions, "prior_mass", 1e-4), (MleOptions, "solver", "lm"), (HgoOptions, "lam", -1.0), (HgoOptions, "scheme", "rk45"),
    (HgoOptions, "settle_band", 1.0), (KalmanOptions, "q_temperature", -0.1), (KalmanOptions, "offset_std", math.nan),
])
def test_method_extras_are_checked(kind, field, value):
    with pytest.raises(OptionError, match=field):
        kind(**{field: value})


def test_defaults_and_frozen():
    o = resolve_options("mle")
    assert o.window == "compression" and o.prior_temperature_std == 15.0 and isinstance(o.extra, MleOptions)
    with pytest.raises(AttributeError):
        o.sigma = 1.0
    assert resolve_options("mle", o, {"window": [-1.0, -0.5]}).window == (-1.0, -0.5)


@pytest.fixture(scope="module")
def data():
    from enclosed_mass.models import virtual_engine as E

    trace, _ = E.solve_operating_point(SPEC, 3000.0, 6e5, resolution=math.radians(0.5))
    return trace.theta, trace.pressure[None, :]


def test_unknown_names_listed(data):
    with pytest.raises(ValueError, match="unknown option") as exc:
        estimate(data, SPEC, 3000.0, method="mle", prior_temp=330.0)
    assert "prior_temperature" in str(exc.value) and "unknowns" in str(exc.value)
    # one method's extra is not another's
    with pytest.raises(ValueError, match="unknown option.*lam"):
        estimate(data, SPEC, 3000.0, method="mle", lam=1e4)
    assert set(valid_fields("hgo")) >= {"window", "prior_temperature", "lam", "scheme"}


def test_bogus_window_and_ignored_options_raise(data):
    with pytest.raises(ValueError, match="window"):
        estimate(data, SPEC, 3000.0, method="ekf", window="bogus")
    with pytest.raises(ValueError, match="ideal-gas-ivc.*window"):
        estimate(data, SPEC, 3000.0, method="ideal-gas-ivc", window="closed")
    for field, value in (("sigma", 100.0), ("prior_temperature_std", 5.0), ("residual_fraction", 0.1)):
        with pytest.raises(ValueError, match=f"'hgo' does not use {field}"):
            estimate(data, SPEC, 3000.0, method="hgo", **{field: value})
    with pytest.raises(ValueError, match="extra"):
        estimate(data, SPEC, 3000.0, method="hgo", options=EstimateOptions(extra=MleOptions()))


@pytest.mark.parametrize("method", ["ekf", "ukf", "ideal-gas-ivc"])
def test_no_prior_means_the_same_everywhere(data, method):
    """prior_temperature_std=None means no prior: the MLE runs without; the others say they cannot."""
    with pytest.raises(ValueError, match="needs a temperature prior"):
        estimate(data, SPEC, 3000.0, method=method, prior_temperature_std=None)


def test_mle_runs_without_a_prior(data):
    res = estimate(data, SPEC, 3000.0, method="mle", prior_temperature_std=None, unknowns="offset")
    assert res.parameters["prior_temperature_std"] is None and len(res) == 1


def test_one_name_for_the_prior(data):
    a = estimate(data, SPEC, 3000.0, method="ideal-gas-ivc", prior_temperature=330.0, prior_temperature_std=10.0)
    opts = EstimateOptions(prior_temperature=330.0, prior_temperature_std=10.0)
    c = estimate(data, SPEC, 3000.0, method="ideal-gas-ivc", options=opts)
    assert a.masses[0] == c.masses[0] and a.standard_errors[0] == c.standard_errors[0]
    assert a[0].temperature_ivc == 330.0


@pytest.mark.parametrize("method,old,new", [
    ("hgo", "T0", "prior_temperature"), ("ideal-gas-ivc", "temperature_ivc", "prior_temperature"),
    ("mle", "temperature_std", "prior_temperature_std"), ("hgo", "method", "scheme")])
def test_a_removed_name_raises_naming_the_current_option(data, method, old, new):
    with pytest.raises(ValueError, match=rf"unknown option\(s\) \['{old}'\].*\({old} is now {new}\)"):
        resolve_options(method, None, {old: 300.0 if new != "scheme" else "euler"})
    if old != "method":  # estimate()'s own argument
        with pytest.raises(ValueError, match=rf"{old} is now {new}"):
            estimate(data, SPEC, 3000.0, method=method, **{old: 300.0})


def test_scheme_is_no_renamed_name_of_a_method_without_it():
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['method'\] for method 'mle'; valid"):
        resolve_options("mle", None, {"method": "euler"})


@pytest.mark.parametrize("speed", [0.0, -3000.0, 50.0, 1e6, math.nan])
def test_speed_range(data, speed):
    with pytest.raises(OptionError, match="speed_rpm"):
        estimate(data, SPEC, speed, method="ideal-gas-ivc")


def test_every_estimator_takes_the_options_object(data):
    for method, fn in METHODS.items():
        res = fn(*data, SPEC, 3000.0, resolve_options(method))
        assert len(res) == 1


# ------------------------------------------------------------------------------ command line
@pytest.fixture(scope="module")
def pressure_file(tmp_path_factory, data):
    th, p = data
    path = tmp_path_factory.mktemp("opt") / "p.csv"
    rows = ["crank_angle_deg,pressure_bar"] + [f"{a:.4f},{v:.6f}" for a, v in zip(np.degrees(th[:-1]),
                                                                                 p[0, :-1] * 1e-5)]
    path.write_text("\n".join(rows) + "\n")
    return path


@pytest.mark.parametrize("args,flag", [
    (["--temperature-ivc", "-300"], "--temperature-ivc"), (["--temperature-ivc", "0"], "--temperature-ivc"),
    (["--temperature-std", "-5"], "--temperature-std"), (["--temperature-std", "0"], "--temperature-std"),
    (["--sigma", "0"], "--sigma"), (["--sigma", "-1"], "--sigma"), (["--sigma", "nan"], "--sigma"),
    (["--speed", "1e6"], "--speed"), (["--speed", "0"], "--speed"),
    (["--method", "hgo", "--lambda", "-1"], "--lambda"), (["--ivc", "100"], "--ivc"),
    (["--ignition", "400"], "--ignition"), (["--resolution", "0"], "--resolution"),
    (["--workers", "0"], "--workers"), (["--method", "ideal-gas-ivc", "--window", "closed"], "--window"),
    (["--method", "hgo", "--sigma", "0.01"], "--sigma"),
])
def test_cli_range_checks_name_the_flag(pressure_file, tmp_path, capsys, args, flag):
    base = ["estimate", str(pressure_file), "--out", str(tmp_path / "r.csv")]
    if "--speed" not in args:
        base += ["--speed", "3000"]
    assert main(base + args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and flag in err[0], err
    assert not (tmp_path / "r.csv").exists()


def test_cli_option_error_stops_a_batch(pressure_file, tmp_path, capsys):
    out = tmp_path / "all.csv"
    rc = main(["estimate", str(pressure_file), str(pressure_file.parent), "--speed", "3000", "--temperature-std",
               "-1", "--out", str(out), "--no-progress"])
    assert rc == 2 and "--temperature-std" in capsys.readouterr().err
    assert not out.exists()


def test_batch_option_error_raises_before_any_file(pressure_file, tmp_path):
    from enclosed_mass.batch import run_batch

    with pytest.raises(OptionError, match="prior_temperature_std"):
        run_batch([pressure_file], SPEC, 3000.0, tmp_path / "b.csv", method="mle", progress=False,
                  estimate_options={"prior_temperature_std": -1.0})
    assert not (tmp_path / "b.csv").exists()


# ------------------------------------------------------------------------------ method registry
def _method_action(parser, command):
    sub = parser._subparsers._group_actions[0].choices[command]
    return next(a for a in sub._actions if a.dest == "method")


def test_a_new_registry_record_reaches_the_dispatcher_the_options_check_the_cli_and_the_docs(
        monkeypatch, data, pressure_file, tmp_path, capsys):
    import dataclasses
    import sys
    from pathlib import Path

    from enclosed_mass.cli import build_parser
    from enclosed_mass.estimators import registry

    toy = dataclasses.replace(registry.METHOD_RECORDS["ideal-gas-ivc"], name="toy", description="a toy record",
                              refuses={"sigma": "the toy hears no noise"}, calibrated=False)
    monkeypatch.setitem(registry.METHOD_RECORDS, "toy", toy)
    # the dispatcher runs the record's runner and the options check reads its refusals
    assert "toy" in METHODS and valid_fields("toy") == valid_fields("ideal-gas-ivc")
    assert estimate(data, SPEC, 3000.0, method="toy").masses[0] == \
        estimate(data, SPEC, 3000.0, method="ideal-gas-ivc").masses[0]
    with pytest.raises(ValueError, match="does not use sigma = 1000.0: the toy hears no noise"):
        resolve_options("toy", None, {"sigma": 1e3})
    with pytest.raises(ValueError, match="does not use window = 'closed'"):
        resolve_options("toy", None, {"window": "closed"})
    # the command line: a --method choice with its description; calibrate-reference only for calibrated ones
    parser = build_parser()
    action = _method_action(parser, "estimate")
    assert "toy" in action.choices and "toy, a toy record" in action.help
    assert "toy" not in _method_action(parser, "calibrate-reference").choices
    assert main(["estimate", str(pressure_file), "--speed", "3000", "--method", "toy", "--sigma", "0.01",
                 "--out", str(tmp_path / "r.csv")]) == 2
    assert "--sigma does not apply to --method toy" in capsys.readouterr().err
    # the generated documentation page
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "docs"))
    try:
        import _generate
    finally:
        sys.path.pop(0)
    page = _generate._methods_markdown()
    assert "| `toy` | a toy record |" in page and "`sigma` (the toy hears no noise)" in page


def test_the_cli_offers_exactly_the_registry_methods():
    from enclosed_mass.cli import build_parser
    from enclosed_mass.estimators import DEFAULT_METHOD, registry

    parser = build_parser()
    estimate_method = _method_action(parser, "estimate")
    assert tuple(estimate_method.choices) == tuple(registry.METHOD_RECORDS) and estimate_method.default == DEFAULT_METHOD
    assert tuple(_method_action(parser, "calibrate-reference").choices) == registry.method_names(calibrated=True)
    with pytest.raises(SystemExit):
        parser.parse_args(["estimate", "f.csv", "--speed", "3000", "--out", "o.csv", "--method", "bogus"])
    with pytest.raises(ValueError, match="unknown method 'bogus'; accepted"):
        resolve_options("bogus")


def test_registry_records_match_their_options_types():
    """Each record's extra is the options type its runner resolves, and what it refuses is a common option."""
    import dataclasses

    from enclosed_mass.estimators import registry
    from enclosed_mass.estimators.options import WINDOWS

    common = {f.name for f in dataclasses.fields(EstimateOptions)} - {"extra"}
    for name, rec in registry.METHOD_RECORDS.items():
        assert isinstance(resolve_options(name).extra, rec.extra)
        assert set(rec.refuses) <= common and set(rec.windows) <= set(WINDOWS)


def test_the_mle_solver_option(data):
    compiled = estimate(data, SPEC, 3000.0, method="mle")[0]
    scipy = estimate(data, SPEC, 3000.0, method="mle", solver="scipy")[0]
    assert compiled.diagnostics["scipy_fallback"] == 0.0 and scipy.diagnostics["scipy_fallback"] == 1.0
    assert scipy.mass == pytest.approx(compiled.mass, rel=1e-4)
