"""Where the compiled numerical kernels are kept, and the one notice while they compile.

Every kernel is a numba function with ``cache=True``: the first run that needs it compiles
it (tens of seconds for the default method) and writes numba's cache; later runs load it
in milliseconds. Three things make the first run after an install fast or at least told:

- The wheel built by ``pip install .`` carries the cache of the default path (the
  ``setup.py`` build step runs :func:`enclosed_mass.studies.demo.warm_up` on the build machine, i.e. the machine that
  installs). numba keys its cache on the source's content hash, the bytecode, the numba
  version and the CPU, so a shipped cache loads only where it is valid; elsewhere numba
  compiles as usual.
- Where the installed package's ``__pycache__`` is not writable (a system-wide install),
  numba's own fallback is a user cache that starts empty; the locator of :func:`install`
  uses a per-user folder seeded with the shipped files instead.
- A compilation that happens anyway prints :data:`NOTICE` once per process on stderr.

``NUMBA_CACHE_DIR``, when set, is numba's and is left alone.
"""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

__all__ = ["NOTICE", "install", "notice", "user_cache_dir"]

PACKAGE_DIR = Path(__file__).resolve().parent

NOTICE = ("enclosed-mass: compiling numerical kernels for first use, once: this run takes up to a minute "
          "longer; later runs load them from numba's cache")

_state = {"locator": None, "noticed": False}


def user_cache_dir() -> Path:
    """Per-user folder for the compiled kernels of this version:
    ``$XDG_CACHE_HOME/enclosed-mass/<version>`` (default ``~/.cache``)."""
    from . import __version__

    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "enclosed-mass" / __version__


def install() -> None:
    """Register the compile notice and the seeded user-cache locator with numba (once).

    Must run before the kernel modules are imported for the locator to apply to them
    (numba chooses a function's cache location when it is decorated); the command line
    and the top-level functions of :mod:`enclosed_mass` call it first.
    """
    if _state["locator"] is not None:
        return
    from numba.core import caching, event

    locator = _state["locator"] = _seeded_locator_class()
    classes = caching.CacheImpl._locator_classes
    # after numba's in-tree locator (the installed __pycache__, when writable), before its
    # user-wide one, which would start empty
    at = classes.index(caching.InTreeCacheLocator) + 1 if caching.InTreeCacheLocator in classes else 0
    classes.insert(at, locator)
    event.register("numba:compile", _notice_listener())


def notice() -> None:
    """Print :data:`NOTICE` on stderr, the first time only."""
    if not _state["noticed"]:
        _state["noticed"] = True
        print(NOTICE, file=sys.stderr, flush=True)


def _notice_listener():
    from numba.core import event

    class CompileNotice(event.Listener):
        """:func:`notice` at the start of a compilation of an enclosed-mass kernel (numba
        sends no event for a cache load)."""

        def on_start(self, ev):
            disp = ev.data.get("dispatcher") if isinstance(ev.data, dict) else None
            module = getattr(getattr(disp, "py_func", None), "__module__", None) or ""
            if module.split(".")[0] == __package__:
                notice()

        def on_end(self, ev):
            pass

    return CompileNotice()


def _seeded_locator_class():
    from numba.core import caching

    class SeededUserCacheLocator(caching.UserWideCacheLocator):
        """numba's user-wide cache for this package's files, in :func:`user_cache_dir`,
        seeded with the cache files shipped in the package's ``__pycache__`` folders."""

        def __init__(self, py_func, py_file):
            super().__init__(py_func, py_file)
            here = Path(py_file).resolve().parent
            self._cache_path = str(user_cache_dir() / here.relative_to(PACKAGE_DIR))
            self._shipped = here / "__pycache__"
            self._stem = Path(py_file).stem + "."

        def ensure_cache_path(self):
            super().ensure_cache_path()
            if not self._shipped.is_dir():
                return
            dest = Path(self._cache_path)
            for f in self._shipped.iterdir():
                if f.name.startswith(self._stem) and f.suffix in (".nbi", ".nbc") and not (dest / f.name).exists():
                    try:
                        shutil.copyfile(f, dest / f.name)
                    except OSError:
                        pass  # a missing seed only costs a compilation

        @classmethod
        def from_function(cls, py_func, py_file):
            try:
                Path(py_file).resolve().parent.relative_to(PACKAGE_DIR)
            except ValueError:
                return None  # not this package's
            return super().from_function(py_func, py_file)

    return SeededUserCacheLocator
