"""The streaming observer lives in :mod:`enclosed_mass.estimators.hgo.streaming`; this
name stays importable for existing code."""

from .hgo.streaming import StreamingObserver

__all__ = ["StreamingObserver"]
