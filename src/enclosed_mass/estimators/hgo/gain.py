r"""Gain design of the high-gain observer: the LQE gain :math:`K_0` of :math:`(A_0, C_0)`.

References
----------
The paper, Section V and eq. (25); python-control ``lqe``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_continuous_are

__all__ = ["A0", "C0", "LqeDesign", "lqe", "default_gain"]

A0 = np.array([[0.0, 1.0], [0.0, 0.0]])
C0 = np.array([[1.0, 0.0]])


@dataclass(frozen=True)
class LqeDesign:
    """Kalman (LQE) observer design, like python-control's ``lqe``.

    Attributes
    ----------
    gain : array (n,) [-]
        :math:`K_0` (for one output).
    riccati : array (n, n) [-]
        Stabilising solution :math:`P` of the filter Riccati equation.
    poles : array (n,) [-]
        Eigenvalues of :math:`A_0 - K_0 C_0` (all with negative real part).
    process_noise : float [-]
        Intensity :math:`q` of the process noise entering the last state.
    measurement_noise : float [-]
        Intensity :math:`r` of the measurement noise.
    """

    gain: np.ndarray
    riccati: np.ndarray
    poles: np.ndarray
    process_noise: float
    measurement_noise: float


def lqe(A, G, C, QN, RN):
    r"""Continuous-time Kalman gain (linear quadratic estimator).

    Solves :math:`A P + P A^T - P C^T R_N^{-1} C P + G Q_N G^T = 0` for the stabilising
    :math:`P` and returns :math:`L = P C^T R_N^{-1}`.

    Parameters
    ----------
    A : array (n, n); G : array (n, k); C : array (p, n)
    QN : array (k, k), process-noise intensity; RN : array (p, p), measurement-noise
        intensity (positive definite).

    Returns
    -------
    L : array (n, p)
    P : array (n, n)
    E : array (n,), eigenvalues of :math:`A - L C`

    References
    ----------
    Naidu, *Optimal Control Systems*, 2003 (the paper's ref. [18]);
    python-control ``lqe``.
    """
    A = np.atleast_2d(np.asarray(A, float))
    G = np.atleast_2d(np.asarray(G, float))
    C = np.atleast_2d(np.asarray(C, float))
    QN = np.atleast_2d(np.asarray(QN, float))
    RN = np.atleast_2d(np.asarray(RN, float))
    P = solve_continuous_are(A.T, C.T, G @ QN @ G.T, RN)
    L = P @ C.T @ np.linalg.inv(RN)
    E = np.linalg.eigvals(A - L @ C)
    return L, P, E


def default_gain(process_noise=1.0, measurement_noise=1.0) -> LqeDesign:
    r"""LQE gain :math:`K_0` for :math:`(A_0, C_0)` with noise on the second state.

    With :math:`G = [0, 1]^T`, process-noise intensity :math:`q` and measurement-noise
    intensity :math:`r` the solution is analytic:
    :math:`K_0 = [\sqrt 2\,s,\; s^2]`, :math:`s = (q/r)^{1/4}`, poles
    :math:`s(-1 \pm j)/\sqrt 2`. Because :math:`\Lambda K_0` with :math:`\lambda` equals the
    unit-weight design with :math:`s\lambda`, the weights only rescale :math:`\lambda`; the
    defaults :math:`q = r = 1` leave the bandwidth to :math:`\lambda` alone
    (:math:`K_0 = [\sqrt 2, 1]`, damping 0.707, pole radius 1).

    Parameters
    ----------
    process_noise : float [-], > 0
    measurement_noise : float [-], > 0

    Returns
    -------
    LqeDesign

    References
    ----------
    The paper, Section V ("K0 deduced from a Kalman filter"), eq. (25).
    """
    if not (process_noise > 0 and measurement_noise > 0):
        raise ValueError("noise intensities must be > 0")
    L, P, E = lqe(A0, [[0.0], [1.0]], C0, [[process_noise]], [[measurement_noise]])
    return LqeDesign(L[:, 0].copy(), P, E, float(process_noise), float(measurement_noise))
