r"""Unscented Kalman filter on the physical closed-phase model (mass as a constant state).

Same model, state, measurement, noise covariances, passes, smoother, error budget and
compression-window restriction as :mod:`enclosed_mass.estimators.ekf` (with the smoother,
the default, EKF and UKF end at the same window MAP: on the mismatch bench their estimates
agree on every cycle; ``smooth=False`` keeps each filter's own estimate);
the nonlinear step and measurement are propagated through 2n+1 scaled sigma points
(:math:`\alpha = 1, \beta = 2, \kappa = 3 - n`) instead of a linearisation. With the smoother
(the default) the first of the passes (the file's heat-transfer law known; it only places
the offset the next pass starts from) is the EKF's, as :mod:`~enclosed_mass.estimators.ekf`
explains; ``passes=1`` or ``smooth=False`` runs the UKF alone.

The measurement update is an iterated posterior linearisation (up to 8 passes, until
:math:`\ln(mT)` moves by less than 1e-4): each pass draws the sigma points of the current
posterior, regresses the exponential part :math:`r m T / V` on :math:`u = \ln T + \ln m`
(the offset enters linearly, exactly) and redoes the linear update of the prior with that
slope, the line through the measurement at the iterate and the regression's residual
variance added to :math:`R`. Early in the window the 0.3 bar offset prior leaves
:math:`\ln(mT)` uncertain by tens of per cent of the IVC pressure; a single unscented
update of the exponential measurement there biased the mass by about -3 %, and iterating
without the residual-variance term gave outliers.

References
----------
Julier, S. J., Uhlmann, J. K., "Unscented filtering and nonlinear estimation", Proc. IEEE 92(3), 2004.
"""

from __future__ import annotations

from ..models.description import EngineSpec
from .base import EstimateResult
from .ekf import _estimate
from .options import EstimateOptions, resolve_options
from .setup import FitSetup

__all__ = ["ukf_estimate"]


def ukf_estimate(theta, pressure_2d, spec: EngineSpec, speed_rpm: float, options: EstimateOptions | None = None, *,
                 setup: FitSetup | None = None, **fields) -> EstimateResult:
    """Per-cycle trapped mass with an unscented Kalman filter.

    Parameters (``options``, ``setup`` or ``**fields``) are those of
    :func:`enclosed_mass.estimators.ekf.ekf_estimate`.

    Returns
    -------
    EstimateResult (method ``"ukf"``)
    """
    return _estimate("ukf", theta, pressure_2d, spec, speed_rpm, resolve_options("ukf", options, fields), setup)
