r"""Step limits of the fixed-step observer integration and the default gain :math:`\lambda`.

:math:`h\lambda \le 0.5` (``max_step_lambda`` of :class:`~..settings.NumericalSettings`) for
the RK4 and Euler steps; the default :math:`\lambda = \kappa\omega` (``default_lambda_per_rad``;
see "Choosing lambda" in :mod:`.hgo`).
"""

from __future__ import annotations

import math

import numpy as np

from ...physics import geometry as geo
from ..settings import DEFAULT_SETTINGS

__all__ = ["max_lambda", "default_lambda", "check_step"]


def max_lambda(resolution, speed_rpm, *, step=None, max_step_lambda=DEFAULT_SETTINGS.max_step_lambda):
    r"""Largest :math:`\lambda` allowed by :math:`h\lambda \le` ``max_step_lambda``.

    Parameters
    ----------
    resolution : float [rad]
        Crank-angle step of the data.
    speed_rpm : float [rpm]
    step : float [s] or None
        Time step, if fixed (Euler); otherwise :math:`h = \Delta\theta/\omega`.
    max_step_lambda : float [-]
        Largest :math:`h\lambda` (default the settings' ``max_step_lambda``, 0.5).

    Returns
    -------
    float [1/s]
    """
    h = step if step is not None else resolution / geo.angular_speed(speed_rpm)
    return max_step_lambda / h


def default_lambda(resolution, speed_rpm, per_rad=DEFAULT_SETTINGS.default_lambda_per_rad, *, step=None,
                   max_step_lambda=DEFAULT_SETTINGS.max_step_lambda):
    r"""Default observer gain :math:`\lambda = \min(\kappa\,\omega,\; 0.5/h)`, :math:`h = \Delta\theta/\omega`
    or the fixed (Euler) step.

    Parameters
    ----------
    resolution : float [rad]
        Crank-angle step of the data.
    speed_rpm : float [rpm]
    per_rad : float [1/rad]
        :math:`\kappa`, the error decay per crank angle (default the settings'
        ``default_lambda_per_rad``, 60; see module docstring).
    step : float [s] or None
        Time step, if fixed (Euler), as for :func:`max_lambda`.
    max_step_lambda : float [-]
        Largest :math:`h\lambda` (the settings' ``max_step_lambda``, 0.5).

    Returns
    -------
    float [1/s]
        E.g. 1.26e4 at 2000 rpm, 2.5e4 at 4000 rpm (0.1 CAD data).
    """
    omega = geo.angular_speed(speed_rpm)
    return float(min(per_rad * omega, max_lambda(resolution, speed_rpm, step=step, max_step_lambda=max_step_lambda)))


def check_step(resolution, speed_rpm, lam, *, step=None, max_step_lambda=DEFAULT_SETTINGS.max_step_lambda):
    r"""Raise if the fixed-step integration violates :math:`h\lambda \le` ``max_step_lambda``.

    Parameters
    ----------
    resolution, speed_rpm, step, max_step_lambda : as for :func:`max_lambda`
        (crank-angle step of the data [rad], speed [rpm], fixed Euler step [s] or None,
        largest :math:`h\lambda` [-])
    lam : float [1/s]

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
    if not np.isfinite(hl) or hl > max_step_lambda * (1 + 1e-12):
        if step is None:
            res_max = max_step_lambda * omega / lam
            raise ValueError(
                f"h*lambda = {hl:.3g} exceeds {max_step_lambda}: resolution "
                f"{math.degrees(resolution):.4g} deg at {speed_rpm:g} rpm is a step "
                f"h = {h * 1e6:.4g} us, with lambda = {lam:.4g} 1/s; the coarsest resolution "
                f"allowed at this speed and lambda is {math.degrees(res_max):.4g} deg "
                f"(or use lambda <= {max_step_lambda / h:.4g} 1/s)"
            )
        raise ValueError(
            f"h*lambda = {hl:.3g} exceeds {max_step_lambda}: Euler step h = {h * 1e6:.4g} us "
            f"with lambda = {lam:.4g} 1/s at {speed_rpm:g} rpm; the largest step allowed is "
            f"{max_step_lambda / lam * 1e6:.4g} us (or use lambda <= {max_step_lambda / h:.4g} 1/s)"
        )
    return hl
