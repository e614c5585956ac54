"""The house: folders are layers, each importing only those below it; the studies' plants stand alone.

From the bottom: ``physics/`` (laws), ``models/`` (engine description, virtual engine, closed and
reduced models), ``estimators/`` with ``io/`` (the two know each other: the estimators read
:class:`~enclosed_mass.io.PressureData`, the result CSV writes their columns), ``calibrate/``,
the top-level commands, ``studies/``.

Imports are read from the source with ``ast``, so an import inside a function counts too.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "enclosed_mass"
STUDIES = PACKAGE / "studies"
PLANTS = STUDIES / "plants"
#: what the studies' plants (the simulated truth) must not use: the estimators and their models
PLANT_FORBIDDEN = ("enclosed_mass.models", "enclosed_mass.estimators")
#: the package's modules above the models and estimators (the commands, the calibrations, the studies)
_ABOVE_ESTIMATORS = ("enclosed_mass.calibrate", "enclosed_mass.studies", "enclosed_mass.analysis",
                     "enclosed_mass.batch", "enclosed_mass.cli", "enclosed_mass.plots", "enclosed_mass.virtual_bench",
                     "enclosed_mass.combustion_metrics", "enclosed_mass.cyclic_variation")
#: what each room may import of the package (itself included); anything else of ``enclosed_mass`` is an offence
ROOM_ALLOWED = {
    # laws only: besides each other, the compiled-ufunc helper
    "physics": ("enclosed_mass.physics", "enclosed_mass._ufunc"),
    # the description's and the virtual engine's safe file writes (output_files imports nothing of the package)
    "models": ("enclosed_mass.physics", "enclosed_mass._ufunc", "enclosed_mass.models", "enclosed_mass.output_files"),
}
#: what each room must not import: the rooms above it
ROOM_FORBIDDEN = {
    "estimators": _ABOVE_ESTIMATORS,
    "io": _ABOVE_ESTIMATORS,
    "calibrate": ("enclosed_mass.studies", "enclosed_mass.analysis", "enclosed_mass.batch", "enclosed_mass.cli",
                  "enclosed_mass.plots", "enclosed_mass.virtual_bench"),
}


def imported_modules(path: Path, root: Path) -> set[str]:
    """Absolute names of the modules a source file imports, relative imports resolved.

    ``root`` is the folder holding the top-level package. ``from X import y`` counts as
    importing ``X`` and ``X.y`` (``y`` may be a module).
    """
    parts = list(path.relative_to(root).with_suffix("").parts)
    package = parts[:-1]  # a module's package; an __init__'s package is its own folder
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = ".".join(package[: len(package) - node.level + 1] + ([node.module] if node.module else []))
            else:
                base = node.module
            out.add(base)
            out.update(f"{base}.{alias.name}" for alias in node.names)
    return out


def offending_imports(path: Path, forbidden, root: Path = PACKAGE.parent) -> list[str]:
    """The imports of ``path`` that are one of ``forbidden`` or inside one of them."""
    return sorted(m for m in imported_modules(path, root)
                  if any(m == f or m.startswith(f + ".") for f in forbidden))


def test_the_scanner_finds_relative_absolute_and_lazy_imports(tmp_path):
    pkg = tmp_path / "enclosed_mass"
    (pkg / "studies" / "plants").mkdir(parents=True)
    probe = pkg / "probe.py"
    probe.write_text("import numpy\nfrom .models.description import load_engine\n\ndef f():\n"
                     "    from .studies import accuracy\n    import enclosed_mass.studies.realdata\n")
    assert offending_imports(probe, ("enclosed_mass.studies",), tmp_path) == [
        "enclosed_mass.studies", "enclosed_mass.studies.accuracy", "enclosed_mass.studies.realdata"]
    plant = pkg / "studies" / "plants" / "probe.py"
    plant.write_text("from ...physics import geometry\nfrom ...models import virtual_engine\n"
                     "from ...estimators.mle import x\n")
    assert offending_imports(plant, PLANT_FORBIDDEN, tmp_path) == [
        "enclosed_mass.estimators.mle", "enclosed_mass.estimators.mle.x", "enclosed_mass.models",
        "enclosed_mass.models.virtual_engine"]


def test_library_never_imports_the_studies():
    modules = [p for p in PACKAGE.rglob("*.py") if STUDIES not in p.parents and p != PACKAGE / "cli.py"]
    assert len(modules) > 20  # the library with its subpackages, not an empty scan
    offenders = {str(p.relative_to(PACKAGE)): found for p in modules
                 if (found := offending_imports(p, ("enclosed_mass.studies",)))}
    assert not offenders, f"library modules importing the studies layer: {offenders}"


def test_plants_use_neither_engine_nor_estimators():
    """Checked once studies/plants/ exists (it has no module yet on some branches)."""
    files = sorted(PLANTS.rglob("*.py")) if PLANTS.is_dir() else []
    offenders = {str(p.relative_to(PACKAGE)): found for p in files
                 if (found := offending_imports(p, PLANT_FORBIDDEN))}
    assert not offenders, f"plants importing {PLANT_FORBIDDEN}: {offenders}"


def _room_files(room: str) -> list[Path]:
    files = sorted((PACKAGE / room).rglob("*.py"))
    assert files, f"no module in {room}/"
    return files


def test_rooms_import_only_what_they_may():
    """physics imports only physics (and the ufunc helper); models only physics and models."""
    offenders = {}
    for room, allowed in ROOM_ALLOWED.items():
        for p in _room_files(room):
            found = [m for m in imported_modules(p, PACKAGE.parent)
                     if (m == "enclosed_mass" or m.startswith("enclosed_mass."))
                     and not any(m == a or m.startswith(a + ".") for a in allowed)]
            if found:
                offenders[str(p.relative_to(PACKAGE))] = sorted(found)
    assert not offenders, f"rooms importing beyond what they may: {offenders}"


def test_lower_rooms_never_import_upper_ones():
    offenders = {str(p.relative_to(PACKAGE)): found for room, forbidden in ROOM_FORBIDDEN.items()
                 for p in _room_files(room) if (found := offending_imports(p, forbidden))}
    assert not offenders, f"lower rooms importing upper ones: {offenders}"
