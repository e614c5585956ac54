r"""Wiebe combustion: burned fraction, burn rate and heat-release rate (paper eq. 5).

Corrected as in PAPER-NOTES item 4: the angle is measured from the start of combustion,
:math:`(\theta - \theta_{IT})/\Delta\theta`, and :math:`d\theta/dt = 2\pi N/60` with N in
rpm. Numba ufuncs: one implementation for Python arrays and the compiled engine model.
"""

from __future__ import annotations

import math

from .._ufunc import law

__all__ = ["wiebe_fraction", "wiebe_rate", "heat_release_rate"]


@law("float64(float64, float64, float64, float64, float64)")
def wiebe_fraction(theta, theta_start, duration, a, m):
    r"""Burned mass fraction of Wiebe's law.

    .. math:: x_b = 1 - \exp\left[-a \left(\frac{\theta - \theta_{IT}}{\Delta\theta}\right)^{m+1}\right],
              \quad \theta > \theta_{IT}

    Parameters
    ----------
    theta : float [rad]
    theta_start : float [rad], start of combustion (ignition timing)
    duration : float [rad], burn duration :math:`\Delta\theta`
    a : float [-], efficiency parameter
    m : float [-], form factor

    Returns
    -------
    float [-], 0 before ``theta_start``

    References
    ----------
    Paper eq. (5); Heywood (1988) eq. 9.23.
    """
    if theta <= theta_start:
        return 0.0
    return 1.0 - math.exp(-a * ((theta - theta_start) / duration) ** (m + 1.0))


@law("float64(float64, float64, float64, float64, float64)")
def wiebe_rate(theta, theta_start, duration, a, m):
    r"""Burn rate per crank angle :math:`dx_b/d\theta`.

    .. math:: \frac{dx_b}{d\theta} = \frac{a (m+1)}{\Delta\theta}
              \left(\frac{\theta-\theta_{IT}}{\Delta\theta}\right)^{m}
              \exp\left[-a\left(\frac{\theta-\theta_{IT}}{\Delta\theta}\right)^{m+1}\right]

    Parameters
    ----------
    theta, theta_start, duration : float [rad]
    a, m : float [-]

    Returns
    -------
    float [1/rad]

    References
    ----------
    Paper eq. (5) divided by the fuel mass and the angular speed.
    """
    if theta <= theta_start:
        return 0.0
    s = (theta - theta_start) / duration
    return a * (m + 1.0) / duration * s**m * math.exp(-a * s ** (m + 1.0))


@law("float64(float64, float64, float64, float64, float64, float64, float64, float64)")
def heat_release_rate(theta, theta_start, duration, a, m, fuel_mass, lhv, omega):
    r"""Heat-release rate of the combustion :math:`LHV\, Q_{m_{comb}}` (paper eq. 5).

    .. math:: LHV\,Q_{m_{comb}} = LHV\, m_o\, \omega\, \frac{dx_b}{d\theta}

    Parameters
    ----------
    theta, theta_start, duration : float [rad]
    a, m : float [-]
    fuel_mass : float [kg], fuel per cycle :math:`m_o`
    lhv : float [J/kg]
    omega : float [rad/s], :math:`2\pi N/60`

    Returns
    -------
    float [W]

    References
    ----------
    Paper eq. (5), corrected (PAPER-NOTES item 4).
    """
    return lhv * fuel_mass * omega * wiebe_rate(theta, theta_start, duration, a, m)
