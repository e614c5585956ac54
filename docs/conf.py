"""Sphinx configuration of the enclosed-mass documentation.

Build: ``python -m sphinx -W -b html docs docs/_build/html`` (the ``docs`` extra). Two
reference pages are generated here at every build, so that they cannot drift from the
code: the command line from the argparse parser (``reference/cli.md``) and the engine
file from the loader's schema (``reference/engine-file.md``).
"""

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "src"))
sys.path.insert(0, str(HERE))

import _generate  # noqa: E402

_generate.write_all(HERE / "reference")

project = "enclosed-mass"
author = "the enclosed-mass developers"
copyright = "the enclosed-mass developers, MIT licence"
release = __import__("enclosed_mass").__version__

extensions = ["myst_parser", "sphinx.ext.autodoc", "sphinx.ext.mathjax", "numpydoc"]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
exclude_patterns = ["_build", "Thumbs.db", ".DS_Store"]
myst_enable_extensions = ["dollarmath"]
myst_heading_anchors = 3
suppress_warnings = ["myst.header"]  # pages written by several people start at various levels

autodoc_member_order = "bysource"
autodoc_typehints = "none"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_validation_checks = set()
numpydoc_xref_param_type = False

html_theme = "pydata_sphinx_theme"
html_title = "enclosed-mass"
html_theme_options = {"navigation_depth": 2, "show_toc_level": 2}
html_static_path = []
