r"""Joint linearised posterior of a fitted cycle: the fit's unknowns and the engine description's
declared quantities at once, the model's measured error in the data weight.

A fit holds the description (compression ratio, TDC phase, cv level, wall temperature, ...) at its
nominal values. Propagating each declared one-sigma :math:`\sigma_q` through the fixed-description
estimator (the "consider" terms of :func:`uncertainty.apply_error_budget`) gives the error of that
estimator; where the data are precise it follows every description error (about 50 e of mass for
a relative error e in what sets dp/dt: PAPER-NOTES) and can be far worse than the prior alone. The
estimator here treats the declared quantities as unknowns with their declared Gaussian priors,
linearised at the fit, so the data inform them where they can and the priors hold where they
cannot: with :math:`A = [J\;D]` (the fit's Jacobian and the quantities' one-sigma pressure changes),
:math:`W = \mathrm{diag}(w)/\sigma_w^2` and :math:`P = \mathrm{diag}(P_\beta, I)`,

.. math::

    F = A^T W A + P, \qquad C = F^{-1}, \qquad
    \Delta = C\,g, \quad g = \begin{bmatrix} J^T r\,(\sigma_w^{-2} - \sigma_{fit}^{-2}) \\
    D^T r\,\sigma_w^{-2}\end{bmatrix}

(:math:`r` the fit's residuals: the fit's own gradient vanishes at its optimum, so the unknowns'
part of :math:`g` is what the changed data weight adds). The mass is the fit's plus
:math:`\Delta_m` and its variance :math:`C_{mm}`, never above what the priors alone give (a
linear-Gaussian posterior). Of that variance, the part independent between the cycles of one file
is the white noise's, :math:`(\sigma_n/\sigma_w)^2\,(C\,A^T W A\,C)_{mm}`; the rest (priors,
description, model error) is common to the cycles of a steady file.

Model error. Real cycles never follow a 0D model to the noise level; the residuals then are
larger and correlated (:func:`uncertainty.misfit`). The data weight :math:`\sigma_w` is the
residuals' low-frequency level, :math:`\sigma_w = \sigma\,f` with the misfit inflation
:math:`f = \sqrt{\max(1, \tau_r \chi^2_{fit})}` (the variance of a mean of residuals correlated
over :math:`\tau_r` samples, the Kennedy-O'Hagan discrepancy seen by a smooth sensitivity):
the error the model makes is counted in the error bar instead of refused.

References
----------
M. C. Kennedy and A. O'Hagan, "Bayesian calibration of computer models", J. R. Stat. Soc. B 63
(2001) 425-464 (model discrepancy as a correlated error term).
S. F. Schmidt, "Application of state-space methods to navigation problems", Adv. Control Syst. 3
(1966) 293-340 (consider parameters against estimated ones).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["JointPosterior", "joint_posterior", "window_spread"]


@dataclass(frozen=True)
class JointPosterior:
    """The linearised joint posterior of one cycle.

    Attributes
    ----------
    step : array (k + q,), the change of the fitted unknowns [SI] and of the quantities [sigmas]
        from the fit to the joint optimum (zeros without residuals)
    covariance : array (k + q, k + q), posterior covariance [SI, sigmas]
    cycle_variance : float [unit^2], the mass entry's part from the white noise alone
    quantities : tuple of int, the rows of the description quantities used (of the columns given)
    """

    step: np.ndarray
    covariance: np.ndarray
    cycle_variance: float
    quantities: tuple

    @property
    def mass_variance(self) -> float:
        """[kg^2], the first unknown's posterior variance."""
        return float(self.covariance[0, 0])


def joint_posterior(jacobian, columns, weights, sigma_weight: float, prior_information, *,
                    noise_sigma: float | None = None, residuals=None, full_jacobian=None, full_columns=None,
                    sigma_fit: float | None = None, keep=None, full_keep=None) -> JointPosterior:
    r"""The linearised joint posterior of a fit's unknowns and the description's quantities.

    Parameters
    ----------
    jacobian : array (n, k) [Pa / unit], dp/d(unknowns) on the samples of the sums (the first
        unknown is the mass)
    columns : array (q, n) [Pa], each declared quantity's pressure change at one sigma on the same
        samples (rows with a non-finite value are left out)
    weights : array (n,) [-], quadrature weights of those samples in sums over the fitted samples
    sigma_weight : float [Pa], the data weight :math:`\sigma_w` (noise with the model error)
    prior_information : array (k,) [1/unit^2], the fit's diagonal prior information (0: none)
    noise_sigma : float [Pa], optional, the white noise level (default ``sigma_weight``) of the
        cycle part
    residuals : array (N,) [Pa], optional, data minus the fit's model on every fitted sample;
        with ``full_jacobian`` (N, k) and ``full_columns`` (q, N) on the same samples and the
        fit's weight ``sigma_fit`` [Pa], the step to the joint optimum is computed
    keep, full_keep : bool arrays (n,) and (N,), optional, the samples of a sub-window (of the
        sums and of every fitted sample): the joint estimate from those samples alone, linearised
        at the whole window's fit (whose gradient vanishes over the whole window, not over these)

    Returns
    -------
    JointPosterior

    Raises
    ------
    ValueError
        For inconsistent shapes or a weight that is not finite and > 0.
    """
    j = np.asarray(jacobian, dtype=float)
    d = np.asarray(columns, dtype=float).reshape(-1, j.shape[0])
    w = np.asarray(weights, dtype=float)
    if keep is not None:
        w = np.where(np.asarray(keep, dtype=bool), w, 0.0)
    if w.shape != (j.shape[0],):
        raise ValueError(f"weights {w.shape} do not match the Jacobian's {j.shape[0]} samples")
    if not (math.isfinite(sigma_weight) and sigma_weight > 0):
        raise ValueError(f"sigma_weight = {sigma_weight!r} Pa must be finite and > 0")
    use = tuple(int(i) for i in np.flatnonzero(np.all(np.isfinite(d), axis=1) & np.any(d != 0, axis=1)))
    k, q = j.shape[1], len(use)
    a = np.concatenate([j, d[list(use)].T], axis=1) if q else j
    f_data = (a.T * w) @ a / sigma_weight**2
    prior = np.concatenate([np.asarray(prior_information, dtype=float), np.ones(q)])
    f = f_data + np.diag(prior)
    scale = np.sqrt(np.where(np.diag(f) > 0, np.diag(f), 1.0))
    fs = f / np.outer(scale, scale)
    from .uncertainty import pinv_symmetric  # here: uncertainty imports this module

    # non-finite information: a NaN covariance (numpy's pinv), not pinv_symmetric's zero inverse
    c = (pinv_symmetric(fs, 1e-13) if np.all(np.isfinite(fs)) else np.full_like(fs, math.nan)) / np.outer(scale, scale)
    sn = sigma_weight if noise_sigma is None else float(noise_sigma)
    cycle = float((c[0] @ f_data @ c[0]) * (sn / sigma_weight) ** 2)
    step = np.zeros(k + q)
    if residuals is not None and full_jacobian is not None and sigma_fit is not None:
        r = np.asarray(residuals, dtype=float)
        jf = np.asarray(full_jacobian, dtype=float)
        g = np.empty(k + q)
        if full_keep is None:
            g[:k] = (jf.T @ r) * (sigma_weight**-2 - float(sigma_fit) ** -2)
        else:  # the sub-window's data gradient less the whole window's (the priors' part)
            rk = np.where(np.asarray(full_keep, dtype=bool), r, 0.0)
            g[:k] = (jf.T @ rk) / sigma_weight**2 - (jf.T @ r) / float(sigma_fit) ** 2
            r = rk
        if q:
            g[k:] = (np.asarray(full_columns, dtype=float)[list(use)] @ r) / sigma_weight**2
        step = c @ g
    return JointPosterior(step, c, cycle, use)


def window_spread(full: JointPosterior, sub: JointPosterior) -> float:
    r"""Model error [unit] the mass shows when the window is shortened, beyond what the noise explains.

    Under the model the estimate of a sub-window differs from the whole window's by noise alone,
    with the variance :math:`C_{sub} - C_{full}` (nested estimators, Hausman); what the model gets
    wrong moves it more (a heat-transfer law, a gas property or blow-by act differently near TDC
    than near IVC). The excess is the model error's size:

    .. math:: e = \sqrt{\max\left(0,\ (\hat m_{sub} - \hat m)^2 - (C_{sub} - C)_{mm}\right)}

    Parameters
    ----------
    full, sub : JointPosterior of the whole window and of the sub-window (both with their steps)

    Returns
    -------
    float [unit of the mass], 0 when the difference is within the noise
    """
    d = float(sub.step[0] - full.step[0])
    spread = max(0.0, float(sub.covariance[0, 0] - full.covariance[0, 0]))
    return math.sqrt(max(0.0, d * d - spread)) if math.isfinite(d) else math.nan
