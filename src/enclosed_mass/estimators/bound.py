r"""Cramer-Rao lower bound of the trapped mass from cylinder pressure.

With white Gaussian pressure noise of standard deviation :math:`\sigma` on N samples and
the closed-phase model :math:`p(\theta_i; \beta)` of :mod:`enclosed_mass.models.closed_model`
(:math:`\beta` = mass, IVC temperature and the unknown nuisance parameters of an
*information set*), the Fisher information is

.. math:: F = \frac{1}{\sigma^2} J^T J + F_{prior}, \qquad
          J_{ij} = \frac{\partial p(\theta_i)}{\partial \beta_j},

and no unbiased estimator has a mass variance below :math:`(F^{-1})_{mm}`. A Gaussian
prior on the IVC temperature (from the intake manifold temperature) or on the mass adds
:math:`1/\sigma_{prior}^2` on its diagonal entry.

The state at IVC has two unknowns, mass and temperature: the pressure level fixes
their product (ideal gas law), and only the temperature-dependent terms (wall losses,
:math:`c_v(T)`, the burned gas's :math:`\gamma(T)`) separate them. This is why the bound
is large and why it grows so fast with every nuisance unknown.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..models.closed_model import PARAMETER_NAMES, ClosedModel, ModelParameters

__all__ = ["INFORMATION_SETS", "BoundResult", "cramer_rao_bound", "information_set"]

# named sets of nuisance unknowns (mass and IVC temperature are always unknown)
INFORMATION_SETS = {
    "state": (),
    "offset": ("offset",),
    "offset+heat": ("offset", "heat_transfer_scale"),
    "offset+heat+cv": ("offset", "heat_transfer_scale", "cv_scale"),
    "closed-all": ("offset", "heat_transfer_scale", "heat_release", "ignition", "duration", "wiebe_m"),
}


def information_set(name_or_names) -> tuple[str, ...]:
    """Resolve an information-set name or a sequence of parameter names.

    Returns the full unknown list, starting with ``("mass", "temperature_ivc")``.

    Raises
    ------
    ValueError
        For an unknown set name or parameter name.
    """
    if isinstance(name_or_names, str):
        if name_or_names not in INFORMATION_SETS:
            raise ValueError(f"unknown information set {name_or_names!r}; known: {list(INFORMATION_SETS)}")
        extra = INFORMATION_SETS[name_or_names]
    else:
        extra = tuple(name_or_names)
    for n in extra:
        if n not in PARAMETER_NAMES or n in ("mass", "temperature_ivc"):
            raise ValueError(f"unknown nuisance parameter {n!r}; accepted {PARAMETER_NAMES[2:]}")
    return ("mass", "temperature_ivc", *extra)


@dataclass(frozen=True)
class BoundResult:
    """Cramer-Rao bound of one configuration.

    Attributes
    ----------
    mass_std : float [kg], lower bound of the mass standard deviation
    relative : float [-], ``mass_std / mass``
    names : tuple of str, the unknowns (Fisher matrix order)
    fisher : array, Fisher information (SI units of the parameters)
    covariance : array, its inverse
    """

    mass_std: float
    relative: float
    names: tuple
    fisher: np.ndarray
    covariance: np.ndarray

    def std(self, name: str) -> float:
        """Bound of the standard deviation of one parameter (its SI unit)."""
        i = self.names.index(name)
        return float(np.sqrt(self.covariance[i, i]))


def cramer_rao_bound(model: ClosedModel, params: ModelParameters, unknowns, sigma: float, *,
                     prior_temperature_std: float | None = None, prior_mass_std: float | None = None,
                     prior_offset_std: float | None = None, mask: np.ndarray | None = None) -> BoundResult:
    """Cramer-Rao lower bound of the mass for one operating point and information set.

    Parameters
    ----------
    model : ClosedModel, on the sampling grid and window of interest
    params : ModelParameters, the true values
    unknowns : str or sequence of str
        An information-set name (:data:`INFORMATION_SETS`) or nuisance parameter names.
    sigma : float [Pa], white pressure-noise standard deviation per sample
    prior_temperature_std : float [K], optional, Gaussian prior on the IVC temperature (the
        ``prior_temperature_std`` of :class:`EstimateOptions`; None: no prior)
    prior_mass_std : float [kg], optional, Gaussian prior on the mass
    prior_offset_std : float [Pa], optional, Gaussian prior on the offset (if unknown)
    mask : bool array, optional, samples used (default all)

    Returns
    -------
    BoundResult
    """
    if not (np.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma = {sigma} Pa must be finite and > 0")
    for name, value in (("prior_temperature_std", prior_temperature_std), ("prior_mass_std", prior_mass_std),
                        ("prior_offset_std", prior_offset_std)):
        if value is not None and not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} = {value!r} must be finite and > 0, or None (no prior)")
    names = information_set(unknowns)
    jac = model.sensitivities(params, names)
    if mask is not None:
        jac = jac[mask]
    if not np.all(np.isfinite(jac)):
        raise ValueError("model sensitivities are not finite (non-physical parameters?)")
    # scale columns for a well-conditioned inverse
    scale = np.abs(params.vector(names))
    scale[scale == 0] = 1.0
    js = jac * scale
    fisher_s = js.T @ js / sigma**2
    if prior_temperature_std is not None:
        i = names.index("temperature_ivc")
        fisher_s[i, i] += (scale[i] / prior_temperature_std) ** 2
    if prior_mass_std is not None:
        fisher_s[0, 0] += (scale[0] / prior_mass_std) ** 2
    if prior_offset_std is not None and "offset" in names:
        i = names.index("offset")
        fisher_s[i, i] += (scale[i] / prior_offset_std) ** 2
    cov_s = np.linalg.pinv(fisher_s, rcond=1e-15, hermitian=True)
    cov = cov_s * np.outer(scale, scale)
    fisher = fisher_s / np.outer(scale, scale)
    mass_std = float(np.sqrt(max(cov[0, 0], 0.0)))
    return BoundResult(mass_std=mass_std, relative=mass_std / params.mass, names=names, fisher=fisher,
                       covariance=cov)
