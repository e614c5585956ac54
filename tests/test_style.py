"""Style: ruff with the rules of pyproject.toml ([tool.ruff.lint]: F pyflakes, B bugbear, E9
syntax errors) finds nothing in the package, tests, benchmarks and examples. Skips when ruff
is not installed (it is in the ``test`` extra)."""

import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CHECKED = ("src", "tests", "benchmarks", "examples")


@pytest.fixture(scope="module")
def ruff():
    try:
        from ruff import find_ruff_bin

        return find_ruff_bin()
    except (ImportError, FileNotFoundError):
        path = shutil.which("ruff")
        if path is None:
            pytest.skip("ruff is not installed: pip install ruff")
        return path


def _check(ruff, *args, stdin=None):
    return subprocess.run([ruff, "check", "--no-cache", "--output-format", "concise", *args],
                          cwd=REPO, input=stdin, capture_output=True, text=True, timeout=120)


def test_ruff_finds_nothing(ruff):
    dirs = [d for d in CHECKED if (REPO / d).is_dir()]
    res = _check(ruff, *dirs)
    assert res.returncode == 0, f"ruff check {' '.join(dirs)}:\n{res.stdout}{res.stderr}"


@pytest.mark.parametrize("code,rule", [
    ("import os\n", "F401"),
    ("def f(x=[]):\n    return x\n", "B006"),
    ("def f(:\n", "invalid-syntax"),
], ids=["unused import", "mutable default", "syntax error"])
def test_the_configured_rules_are_active(ruff, code, rule):
    """The project's configuration (read from pyproject.toml) flags each rule family."""
    res = _check(ruff, "--stdin-filename", "src/enclosed_mass/_style_probe.py", "-", stdin=code)
    assert res.returncode == 1 and rule in res.stdout + res.stderr, res.stdout + res.stderr
