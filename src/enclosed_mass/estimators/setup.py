"""The reusable set-up of a fit: the models of one engine, speed, window grid and settings.

Building a method's models (the fitted closed model, the error budget's perturbed models, the
Kalman filters' coarser model) costs more than fitting many cycles. A caller that estimates many
files of one engine, speed and grid builds a :class:`FitSetup` once (:func:`fit_setup`) and
passes it as ``estimate(..., setup=setup)``. Without one, the estimators take theirs from
:func:`cached_setup`: an explicit cache of the last :data:`CACHE_SIZE` set-ups, keyed on
everything the models depend on (engine, speed, grid, window, gas, residual fraction, numerical
settings), so a changed setting never reuses a model built with another.
"""

from __future__ import annotations

import importlib
import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from .options import EstimateOptions, check_speed, resolve_options

__all__ = ["FitSetup", "fit_setup", "cached_setup", "checked_setup", "clear_cache", "CACHE_SIZE"]

#: set-ups kept by :func:`cached_setup` (least recently used dropped): a caller that estimates
#: one cycle per call (one prior per cycle) over a few engines builds each once
CACHE_SIZE = 8

#: the module that builds each method's models (ekf and ukf share theirs)
_BUILDERS = {"mle": ".mle", "ekf": ".ekf", "ukf": ".ekf"}

_cache: OrderedDict = OrderedDict()
_lock = threading.Lock()


@dataclass(frozen=True, eq=False)
class FitSetup:
    """The models one method family builds for an engine, speed, window grid and settings.

    Attributes
    ----------
    methods : tuple of str, the methods that take it (``("mle",)`` or ``("ekf", "ukf")``)
    key : tuple, what the models were built from; a call whose own key differs refuses it
    models : tuple, the family's models (:func:`.mle.build_models`, :func:`.ekf.build_models`)
    """

    methods: tuple
    key: tuple
    models: tuple


def _builder(method: str):
    if method not in _BUILDERS:
        raise ValueError(f"method {method!r} has no set-up; methods with one: {sorted(_BUILDERS)}")
    return importlib.import_module(_BUILDERS[method], __package__)


def _methods(method: str) -> tuple:
    return tuple(m for m, b in _BUILDERS.items() if b == _BUILDERS[method])


def fit_setup(method: str, theta, spec, speed_rpm: float, options: EstimateOptions | None = None,
              **fields) -> FitSetup:
    """The set-up of ``method`` for the grid ``theta`` [rad], engine ``spec`` and speed [rpm],
    built now (not cached) from the options (``options`` and/or ``**fields``, as for
    :func:`.estimate`: the window, gas, residual fraction, settings and the method's own
    options that choose its models).

    Raises
    ------
    ValueError
        A method without a set-up (mle, ekf and ukf have one), or what the
        method's options check raises.
    """
    module = _builder(method)
    o = resolve_options(method, options, fields)
    key = module.setup_key(np.asarray(theta, dtype=float), spec, check_speed(speed_rpm), o)
    return FitSetup(_methods(method), key, module.build_models(key))


def cached_setup(method: str, key: tuple, build) -> FitSetup:
    """The set-up of ``key`` from the cache, else built (``build(key)``: the models) and kept;
    a key that cannot be hashed (an engine description with a mutable part) is built for this
    call only."""
    try:
        hash(key)
    except TypeError:
        return FitSetup(_methods(method), key, build(key))
    with _lock:
        if key in _cache:
            _cache.move_to_end(key)
            return _cache[key]
    setup = FitSetup(_methods(method), key, build(key))
    with _lock:
        _cache[key] = setup
        while len(_cache) > CACHE_SIZE:
            _cache.popitem(last=False)
    return setup


def clear_cache() -> None:
    """Drop every cached set-up (a benchmark's first call then builds its models)."""
    with _lock:
        _cache.clear()


def checked_setup(method: str, setup: FitSetup | None, key: tuple, build) -> FitSetup:
    """A call's set-up: the caller's, which must have been built for the call's key, or the
    cached one (:func:`cached_setup`)."""
    if setup is None:
        return cached_setup(method, key, build)
    if method not in setup.methods or not (setup.key is key or setup.key == key):
        raise ValueError(f"the set-up was built for another method, engine, speed, grid, window or settings "
                         f"than this {method} call's: build it with fit_setup({method!r}, theta, spec, speed_rpm, "
                         "options) of the same arguments")
    return setup
