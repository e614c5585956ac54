"""How the per-sample physical laws are compiled: numba ufuncs built on first use.

``numba.vectorize([signature], cache=True)`` compiles, or loads from numba's cache, every
law at import and builds its ufunc loop (about 45 ms a law: the 15 laws cost the command
line ~0.7 s before its first cycle, and an mle run calls 4 of them from Python; the
compiled kernels that use the others are loaded from numba's cache with the law inside). A
:func:`law` is the same numba ufunc with the same single signature, built when it is first
called from Python or typed inside a kernel being compiled, and frozen to that signature as
``vectorize`` freezes it (other inputs are cast by numpy, not compiled anew).
"""

from __future__ import annotations

import numpy as np
from numba.core.compiler_lock import global_compiler_lock
from numba.core.registry import cpu_target
from numba.np.ufunc.dufunc import DUFunc

__all__ = ["law", "kernel_array"]

# numba's CPU target set-up (its lowering registries, ~0.4 s), which loading any compiled
# function from numba's cache starts with: done here, at import, so that batch workers
# forked after the import inherit it instead of each doing it again
cpu_target.target_context.refresh()


class _Law(DUFunc):
    """A :class:`numba.np.ufunc.dufunc.DUFunc` compiled for ``signature`` on first use."""

    def __init__(self, py_func, signature: str):
        super().__init__(py_func, cache=True)
        self._signature = signature

    @global_compiler_lock  # one build when threads call it first together
    def _ready(self):
        if not self._frozen:
            self.add(self._signature)  # numba's cache, or a compilation
            self.disable_compile()

    def _compile_for_args(self, *args, **kws):
        # a Python call found no loop: build the declared one; the call is then retried
        # on the frozen ufunc, which casts the inputs or raises numpy's TypeError
        self._ready()
        return True

    def _type_me(self, argtys, kwtys):
        self._ready()  # typed inside a kernel being compiled
        return super()._type_me(argtys, kwtys)

    def find_ewise_function(self, ewise_types):
        self._ready()
        return super().find_ewise_function(ewise_types)

    @property
    def types(self):
        self._ready()
        return self.ufunc.types

    @property
    def ntypes(self):
        self._ready()
        return self.ufunc.ntypes

    def _reduce_states(self):
        return dict(super()._reduce_states(), signature=self._signature)

    @classmethod
    def _rebuild(cls, dispatcher, identity, frozen, siglist, signature):
        self = super()._rebuild.__func__(cls, dispatcher, identity, frozen, siglist)
        self._signature = signature
        return self


def law(signature: str):
    """Decorator: ``numba.vectorize([signature], cache=True)`` built on first use.

    Parameters
    ----------
    signature : str, e.g. ``"float64(float64, float64)"``
    """

    def wrap(py_func):
        return _Law(py_func, signature)

    return wrap


def kernel_array(a):
    """``a`` as a C-contiguous, writeable float64 array for a compiled kernel (a copy only if
    it is not one already).

    numba compiles a function once per argument type, and a read-only array (the readers'
    :class:`~enclosed_mass.io.PressureData` holds its samples read-only) or a strided view
    is a type of its own: 10-20 s of compilation per kernel chain on a cold cache, paid again
    in every fresh installation. The same holds for literal constants passed between compiled
    functions, which therefore pass ``np.bool_`` and ``np.int64`` values.

    Parameters
    ----------
    a : array_like [any unit]

    Returns
    -------
    ndarray of float64
    """
    if type(a) is np.ndarray and a.dtype == np.float64:
        flags = a.flags
        if flags.c_contiguous and flags.writeable:  # the common case, without np.require's 2 us
            return a
    return np.require(a, dtype=np.float64, requirements=("C", "W"))
