r"""Valve lift profiles and compressible (isentropic orifice) mass flow.

Lift: :math:`L(\theta) = L_{max} \sin^2(\pi \phi / \phi_{open})` over the open interval
(:math:`\phi` = angle since opening, 720-deg periodic). Effective area: discharge
coefficient times the smaller of the curtain area :math:`\pi D L` and the port area
:math:`\pi D^2/4`, times the number of valves. Flow: one-dimensional isentropic
orifice flow with choking, in either direction (back flow included).

Numba ufuncs: the same code serves Python arrays and the compiled engine model.
"""

from __future__ import annotations

import math

from numba import vectorize

__all__ = ["valve_lift", "flow_area", "orifice_mass_flow", "valve_mass_flow"]

_CYCLE = 4.0 * math.pi


@vectorize(["float64(float64, float64, float64, float64)"], cache=True)
def valve_lift(theta, opens, closes, max_lift):
    r"""Valve lift, sine-squared profile, periodic over 720 deg.

    Parameters
    ----------
    theta : float [rad]
    opens, closes : float [rad], lift leaves and returns to zero
    max_lift : float [m]

    Returns
    -------
    float [m]
    """
    span = closes - opens
    phi = (theta - opens) % _CYCLE
    if phi >= span:
        return 0.0
    s = math.sin(math.pi * phi / span)
    return max_lift * s * s


@vectorize(["float64(float64, float64, float64, float64)"], cache=True)
def flow_area(lift, diameter, count, discharge_coefficient):
    r"""Effective flow area :math:`C_d\, n\, \min(\pi D L, \pi D^2/4)`.

    Parameters
    ----------
    lift : float [m]
    diameter : float [m]
    count : float [-], valves of the group
    discharge_coefficient : float [-]

    Returns
    -------
    float [m2]

    References
    ----------
    Heywood (1988) sec. 6.3.
    """
    return discharge_coefficient * count * min(math.pi * diameter * lift, 0.25 * math.pi * diameter * diameter)


@vectorize(["float64(float64, float64, float64, float64, float64, float64)"], cache=True)
def orifice_mass_flow(area, p_up, t_up, p_down, r, gamma):
    r"""Isentropic compressible orifice flow from upstream to downstream (>= 0).

    .. math::

        \dot m = \frac{A\, p_u}{\sqrt{r T_u}} \Psi(\pi), \quad
        \Psi = \sqrt{\frac{2\gamma}{\gamma-1}\left(\pi^{2/\gamma} - \pi^{(\gamma+1)/\gamma}\right)},
        \quad \pi = \max\left(\frac{p_d}{p_u}, \left(\frac{2}{\gamma+1}\right)^{\gamma/(\gamma-1)}\right)

    The lower bound of :math:`\pi` is the critical ratio: below it the flow is choked.

    Parameters
    ----------
    area : float [m2], effective area (discharge coefficient included)
    p_up, p_down : float [Pa]
    t_up : float [K]
    r : float [J/(kg K)] of the upstream gas
    gamma : float [-] of the upstream gas

    Returns
    -------
    float [kg/s]; 0 when p_down >= p_up

    References
    ----------
    Heywood (1988) eqs. C.8-C.9.
    """
    if p_down >= p_up or area <= 0.0:
        return 0.0
    crit = (2.0 / (gamma + 1.0)) ** (gamma / (gamma - 1.0))
    pr = max(p_down / p_up, crit)
    psi = math.sqrt(2.0 * gamma / (gamma - 1.0) * (pr ** (2.0 / gamma) - pr ** ((gamma + 1.0) / gamma)))
    return area * p_up / math.sqrt(r * t_up) * psi


@vectorize(
    ["float64(float64, float64, float64, float64, float64, float64, float64, float64, float64)"], cache=True
)
def valve_mass_flow(area, p_cyl, t_cyl, r_cyl, gamma_cyl, p_port, t_port, r_port, gamma_port):
    """Signed valve mass flow, positive into the cylinder (back flow negative).

    Parameters
    ----------
    area : float [m2], effective area
    p_cyl, p_port : float [Pa]
    t_cyl, t_port : float [K]
    r_cyl, r_port : float [J/(kg K)]
    gamma_cyl, gamma_port : float [-]

    Returns
    -------
    float [kg/s]
    """
    if p_port >= p_cyl:
        return orifice_mass_flow(area, p_port, t_port, p_cyl, r_port, gamma_port)
    return -orifice_mass_flow(area, p_cyl, t_cyl, p_port, r_cyl, gamma_cyl)
