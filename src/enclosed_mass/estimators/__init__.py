"""Enclosed-mass estimators; every one returns an :class:`EstimateResult`.

Available: :func:`hgo_estimate` (the paper's high-gain observer).
"""

from .base import STATUSES, CycleEstimate, EstimateResult
from .hgo import default_gain, default_lambda, hgo_estimate, hgo_observe, lqe

__all__ = [
    "STATUSES",
    "CycleEstimate",
    "EstimateResult",
    "hgo_estimate",
    "hgo_observe",
    "default_gain",
    "default_lambda",
    "lqe",
]
