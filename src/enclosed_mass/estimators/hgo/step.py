r"""Step limits of the fixed-step observer integration and the default gain :math:`\lambda`.

:math:`h\lambda \le 0.5` (:data:`MAX_STEP_LAMBDA`) for the RK4 and Euler steps; the
default :math:`\lambda = \kappa\omega` (see "Choosing lambda" in :mod:`.hgo`).
"""

from __future__ import annotations

import math

import numpy as np

from ...physics import geometry as geo

__all__ = ["DEFAULT_LAMBDA_PER_RAD", "MAX_STEP_LAMBDA", "max_lambda", "default_lambda", "check_step"]

#: Default :math:`\lambda/\omega` [1/rad] (see "Choosing lambda" in :mod:`enclosed_mass.estimators.hgo`).
DEFAULT_LAMBDA_PER_RAD = 60.0
#: Largest allowed :math:`h \lambda` [-] for the fixed-step integrators.
MAX_STEP_LAMBDA = 0.5


def max_lambda(resolution, speed_rpm, *, step=None):
    r"""Largest :math:`\lambda` allowed by :math:`h\lambda \le 0.5`.

    Parameters
    ----------
    resolution : float [rad]
        Crank-angle step of the data.
    speed_rpm : float [rpm]
    step : float [s] or None
        Time step, if fixed (Euler); otherwise :math:`h = \Delta\theta/\omega`.

    Returns
    -------
    float [1/s]
    """
    h = step if step is not None else resolution / geo.angular_speed(speed_rpm)
    return MAX_STEP_LAMBDA / h


def default_lambda(resolution, speed_rpm, per_rad=DEFAULT_LAMBDA_PER_RAD):
    r"""Default observer gain :math:`\lambda = \min(\kappa\,\omega,\; 0.5\,\omega/\Delta\theta)`.

    Parameters
    ----------
    resolution : float [rad]
        Crank-angle step of the data.
    speed_rpm : float [rpm]
    per_rad : float [1/rad]
        :math:`\kappa`, the error decay per crank angle (see module docstring).

    Returns
    -------
    float [1/s]
        E.g. 1.26e4 at 2000 rpm, 2.5e4 at 4000 rpm (0.1 CAD data).
    """
    omega = geo.angular_speed(speed_rpm)
    return float(min(per_rad * omega, max_lambda(resolution, speed_rpm)))


def check_step(resolution, speed_rpm, lam, *, step=None):
    r"""Raise if the fixed-step integration violates :math:`h\lambda \le 0.5`.

    Parameters
    ----------
    resolution : float [rad]
        Crank-angle step of the data.
    speed_rpm : float [rpm]
    lam : float [1/s]
    step : float [s] or None
        Fixed time step (Euler); default :math:`h = \Delta\theta/\omega`.

    Returns
    -------
    float [-]
        :math:`h\lambda`.

    Raises
    ------
    ValueError
        Naming the resolution, the speed, lambda, and the largest resolution (or step)
        and lambda allowed.
    """
    omega = geo.angular_speed(speed_rpm)
    h = step if step is not None else resolution / omega
    hl = h * lam
    if not np.isfinite(hl) or hl > MAX_STEP_LAMBDA * (1 + 1e-12):
        if step is None:
            res_max = MAX_STEP_LAMBDA * omega / lam
            raise ValueError(
                f"h*lambda = {hl:.3g} exceeds {MAX_STEP_LAMBDA}: resolution "
                f"{math.degrees(resolution):.4g} deg at {speed_rpm:g} rpm is a step "
                f"h = {h * 1e6:.4g} us, with lambda = {lam:.4g} 1/s; the coarsest resolution "
                f"allowed at this speed and lambda is {math.degrees(res_max):.4g} deg "
                f"(or use lambda <= {MAX_STEP_LAMBDA / h:.4g} 1/s)"
            )
        raise ValueError(
            f"h*lambda = {hl:.3g} exceeds {MAX_STEP_LAMBDA}: Euler step h = {h * 1e6:.4g} us "
            f"with lambda = {lam:.4g} 1/s at {speed_rpm:g} rpm; the largest step allowed is "
            f"{MAX_STEP_LAMBDA / lam * 1e6:.4g} us (or use lambda <= {MAX_STEP_LAMBDA / h:.4g} 1/s)"
        )
    return hl
