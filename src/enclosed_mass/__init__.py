"""enclosed-mass: cycle-by-cycle trapped-mass estimation from cylinder pressure.

SI units inside (Pa, K, m, m3, kg, s, rad); crank angle in rad with firing TDC at 0.

The names below load their modules on first use (``import enclosed_mass`` stays light):

- :func:`estimate`: a pressure file to per-cycle masses and combustion metrics;
- :func:`read_pressure`: any supported pressure file to :class:`~enclosed_mass.io.PressureData`;
- :func:`load_engine`: an engine file (TOML) or built-in engine name;
- :func:`read_results`: a result file as a pandas DataFrame.
"""

__version__ = "0.1.0"

__all__ = ["estimate", "read_pressure", "load_engine", "read_results", "__version__"]

_LAZY = {"estimate": ".analysis", "read_pressure": ".io", "load_engine": ".models.description",
         "read_results": ".io.results_csv"}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
