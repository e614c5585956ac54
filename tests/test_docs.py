"""The documentation: the site builds without a warning, the generated references follow the
code, the README stays a short entry point."""

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"

QUICK_START = (
    "python3 -m venv .venv && . .venv/bin/activate && pip install . && enclosed-mass demo --out demo-out",
    'python3 -m venv .venv && . .venv/bin/activate && pip install ".[test]" && python -m pytest -q',
)


def _generate():
    sys.path.insert(0, str(DOCS))
    try:
        import _generate
    finally:
        sys.path.remove(str(DOCS))
    return _generate


def test_generated_cli_reference_has_every_command_and_option():
    from enclosed_mass.cli import build_parser

    text = _generate()._cli_markdown()
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name, p in sub.choices.items():
        assert f"## `{name}`" in text
        for act in p._actions:
            for flag in act.option_strings:
                if flag not in ("-h", "--help"):
                    assert f"`{flag}`" in text, (name, flag)


def test_generated_engine_reference_lists_the_schema():
    from enclosed_mass.models import description as ef

    text = _generate()._engine_markdown()
    for table, fields in ef._SCHEMA.items():
        assert f"## `[{table}]`" in text
        for f in fields:
            assert f"`{f.key}`" in text
    assert "| `bore_mm` | mm | 20 .. 500 | yes |" in text


def test_readme_is_short_and_keeps_the_quick_start():
    text = (REPO / "README.md").read_text()
    assert len(text.splitlines()) <= 200
    for cmd in QUICK_START:
        assert cmd in text
    assert "## How good is the estimate?" in text


@pytest.mark.slow
def test_site_builds_without_warnings(tmp_path):
    for mod in ("sphinx", "numpydoc", "pydata_sphinx_theme", "myst_parser"):
        if importlib.util.find_spec(mod) is None:
            pytest.skip(f"{mod} not installed (pip install \".[docs]\")")
    env = dict(os.environ, PYTHONPATH=str(REPO / "src"))
    p = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", str(DOCS),
                        str(tmp_path / "html")], capture_output=True, text=True, env=env, timeout=900)
    assert p.returncode == 0, p.stderr[-3000:]
    for page in ("index", "guide/first-bench-file", "reference/cli", "reference/engine-file", "reference/api",
                 "validation", "paper-notes", "changelog"):
        assert (tmp_path / "html" / f"{page}.html").exists(), page
    assert "enclosed_mass.analysis.estimate" in (tmp_path / "html" / "reference" / "api.html").read_text()
