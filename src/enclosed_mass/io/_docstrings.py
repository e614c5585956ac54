"""Docstring paragraphs shared by the pressure-file readers, and the decorator that fills them in.

A reader's docstring names a shared paragraph by a line of its own, ``%(name)s``; :func:`fill_doc`
puts the paragraph of :data:`READER_DOCS` there, indented like the placeholder, when the module is
imported (the way ``scipy._lib.doccer`` does), so that ``help()`` and Sphinx autodoc show the
complete numpydoc text while the source writes each paragraph once.
"""

from __future__ import annotations

import re

_FILE_PARAMETERS = """\
path : str or Path
    The pressure file.
convention : str
    Angle convention of the stored angles: ``"tdc0"`` (firing TDC at 0 deg) or
    ``"paper"`` (firing TDC at 360 deg).
pressure_unit : str, optional
    ``"Pa"``, ``"kPa"``, ``"bar"``, ``"MPa"``, ``"psi"`` or ``"mbar"``: the unit of the pressure
    values when the file does not state it (default then bar). An explicit unit that
    contradicts the file is an error."""

READER_DOCS = {
    "file_parameters": _FILE_PARAMETERS,
    "angle_offset": """\
angle_offset_deg : float, optional [deg]
    Added to the file's crank angles before they are checked against ``convention``
    (e.g. -720 for a 0..720 deg record with firing TDC at 0, read as tdc0); named in
    ``notes``.""",
    "columns": """\
columns : dict or str, optional
    ``"angle=NAME,pressure=NAME[,cycle=NAME]"``: the columns by name, when their
    names do not tell (see :mod:`enclosed_mass.io.columns`).""",
    "returns": """\
Returns
-------
PressureData
    theta [rad] (tdc0), pressure [Pa] (n_cycles x n_samples).""",
    "raises": """\
Raises
------
PressureFileError""",
    "cycle_problems": """\
A NaN/inf pressure, a spike or a dropout is not an error but a problem of its
cycle, named in ``cycle_problems`` (as is a short cycle, NaN-padded, where the
format allows one).""",
}
"""Shared reader paragraphs by name, each unindented (numpydoc; units in brackets)."""

_PLACEHOLDER = re.compile(r"^(?P<indent>[ \t]*)%\((?P<name>\w+)\)s[ \t]*$", re.MULTILINE)


def fill(doc: str, fragments: dict[str, str]) -> str:
    """``doc`` with each placeholder line ``%(name)s`` replaced by ``fragments[name]``.

    Every line of the fragment takes the placeholder's indentation. An unknown name is a
    KeyError, so that no docstring is left with an unfilled placeholder.
    """

    def put(match):
        indent = match["indent"]
        return "\n".join(indent + line if line else line
                         for line in fragments[match["name"]].splitlines())

    return _PLACEHOLDER.sub(put, doc)


def fill_doc(func):
    """Decorator: fill ``func.__doc__`` from :data:`READER_DOCS` (no-op without docstrings)."""
    if func.__doc__ is not None:  # python -OO strips docstrings
        func.__doc__ = fill(func.__doc__, READER_DOCS)
    return func
