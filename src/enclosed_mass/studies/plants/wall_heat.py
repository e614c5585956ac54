r"""Wall heat-transfer laws of the independent plants (no estimator uses them).

* Hohenberg (1979), SAE 790825:

  .. math:: h = C_H\, V^{-0.06}\, p^{0.8}\, T^{-0.4}\, (\bar c_m + 1.4)^{0.8}
     \quad [\mathrm{W/(m^2 K)}],\ C_H = 130,

  with V [m3], p [bar], T [K], mean piston speed :math:`\bar c_m` [m/s] (the law's own units).

* Annand (1963), Proc. IMechE 177, convective part (radiation omitted):

  .. math:: h = a\,\frac{k}{B}\,\mathrm{Re}^{b}, \qquad \mathrm{Re} = \frac{\rho\,\bar c_m B}{\mu},
     \quad a = 0.49,\ b = 0.7 \ \text{(four-stroke values)},

  with the gas conductivity k [W/(m K)] and viscosity :math:`\mu` [Pa s] (from Cantera).

The heat flow to the wall is :math:`\dot Q_w = h A (T - T_w)` [W].
"""

from __future__ import annotations

import numpy as np

__all__ = ["hohenberg_coefficient", "annand_coefficient", "wall_heat_flow"]


def hohenberg_coefficient(pressure, temperature, volume, mean_piston_speed, coefficient=130.0):
    """Hohenberg (1979) heat-transfer coefficient [W/(m2 K)].

    Parameters
    ----------
    pressure : array [Pa] (converted to bar inside: the law's unit)
    temperature : array [K]
    volume : array [m3]
    mean_piston_speed : float [m/s]
    coefficient : float, :math:`C_H` (130 in the published law)
    """
    p_bar = np.asarray(pressure) / 1e5
    return coefficient * np.asarray(volume) ** -0.06 * p_bar**0.8 * np.asarray(temperature) ** -0.4 * (
        mean_piston_speed + 1.4) ** 0.8


def annand_coefficient(density, conductivity, viscosity, bore, mean_piston_speed, a=0.49, b=0.7):
    """Annand (1963) convective heat-transfer coefficient [W/(m2 K)].

    Parameters
    ----------
    density : array [kg/m3]
    conductivity : array [W/(m K)]
    viscosity : array [Pa s]
    bore : float [m]
    mean_piston_speed : float [m/s]
    a, b : float [-], the law's constants (0.49, 0.7 for four-stroke engines)
    """
    reynolds = np.asarray(density) * mean_piston_speed * bore / np.asarray(viscosity)
    return a * np.asarray(conductivity) / bore * reynolds**b


def wall_heat_flow(coefficient, area, temperature, wall_temperature):
    """Heat flow from the gas to the wall [W]: :math:`h A (T - T_w)`.

    Parameters
    ----------
    coefficient : array [W/(m2 K)]; area : array [m2]; temperature, wall_temperature : [K]
    """
    return coefficient * area * (temperature - wall_temperature)
