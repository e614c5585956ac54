"""The engine-file template: it loads as written, per kind, and never overwrites a file."""

import pytest

from enclosed_mass.cli import main
from enclosed_mass.models.description import ASSUMED_DEFAULTS, load_engine
from enclosed_mass.models.engine_template import TEMPLATE_KINDS, engine_template, write_engine_template


@pytest.mark.parametrize("kind", sorted(TEMPLATE_KINDS))
def test_template_loads_with_the_kinds_values(tmp_path, kind):
    path = write_engine_template(tmp_path / f"{kind}.toml", kind)
    spec = load_engine(path)
    k = TEMPLATE_KINDS[kind]
    assert spec.name == kind and spec.geometry.compression_ratio == k["cr"]
    assert spec.gas.charge == k["charge"]
    # the ignition is given; every other assumed default is commented out, so it defaults
    assert set(spec.defaulted) == (set(ASSUMED_DEFAULTS) - {"combustion.ignition_deg"}) | {
        "heat_transfer.k1_m_per_K", "heat_transfer.k0_m_per_K"}
    text = path.read_text()
    for key in ASSUMED_DEFAULTS:
        assert key.split(".")[-1] in text  # each one shown with its default


def test_template_command_and_refusals(tmp_path, capsys):
    out = tmp_path / "mine.toml"
    assert main(["engine-template", "--kind", "ci", "--out", str(out)]) == 0
    assert "loads as written" in capsys.readouterr().out
    before = out.read_bytes()
    assert main(["engine-template", "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err and out.read_bytes() == before
    with pytest.raises(ValueError, match="kind"):
        engine_template("rotary")
