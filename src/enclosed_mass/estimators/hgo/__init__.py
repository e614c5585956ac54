r"""The paper's high-gain observer of the cylinder temperature, and the mass from it.

Observer (eqs. 14, 25, sign of PAPER-NOTES item 2) on the triangular form (23)/(24,
corrected, see :mod:`enclosed_mass.models.reduced_model`):

.. math::

    \dot{\hat z} = A_0 \hat z + \phi(\hat z, Q) + \Lambda K_0 (y - C_0 \hat z),
    \qquad \Lambda = \mathrm{diag}(\lambda, \lambda^2),

with :math:`y = p` the measured pressure. The temperature and the mass follow from (26),
(27) and (11):

.. math::

    \hat T = \frac{\hat z_2}{a_4 k_1 \hat z_1}, \qquad
    \hat m = \frac{\hat z_1 V}{r \hat T} = \frac{a_4 k_1 \hat z_1^2 V}{r \hat z_2}.

Numerics (PAPER-NOTES, "What the numbers say"):

* The observer runs in the crank-angle domain at the data's own (uniform) resolution
  :math:`\Delta\theta` with classic RK4, i.e. a time step :math:`h = \Delta\theta/\omega`.
  :math:`h\lambda \le 0.5` is enforced (:func:`check_step`); the pressure at the half
  steps is interpolated with a 4-point cubic (default) or linearly
  (see :mod:`.kernel`).
* ``scheme="euler"``: explicit Euler at a fixed time step (the paper's 50 us), the
  pressure linearly interpolated onto that grid -- for reproducing the paper only; it is
  inaccurate (1-16 % mass error).

Choosing :math:`\lambda`
    With the LQE gain of :func:`default_gain` (:math:`K_0 = [\sqrt 2, 1]`) the linear error
    dynamics :math:`\lambda(A_0 - K_0 C_0)` have both poles at radius :math:`\lambda`,
    damping 0.707: the error decays like :math:`e^{-0.707\lambda t}`. Measured in crank
    angle the decay rate is :math:`0.707\lambda/\omega` per rad, so a *fixed angular*
    convergence needs :math:`\lambda \propto \omega`. :func:`default_lambda` takes
    :math:`\lambda = \kappa\,\omega` with :math:`\kappa` = ``default_lambda_per_rad`` of
    :class:`~..settings.NumericalSettings` (60 per rad: settling to 1 % in about 5-10 CAD from
    a 20 % initial temperature error, at any speed), capped at the RK4 limit :math:`0.5/h = 0.5\,\omega/\Delta\theta`. Larger
    :math:`\lambda` converges faster but amplifies pressure noise (the :math:`\hat z_2`
    channel sees :math:`\lambda^2 K_{0,2}` times the noise); with noisy data choose the
    smallest :math:`\lambda` that settles well before the window end. Measured on the
    matched plant (2000 rpm, 0.1 CAD, white noise): at 50 Pa the per-sample mass scatter is
    0.3 % (lambda = 3e3) to 1.5 % (1e4); at 500 Pa (0.005 bar) lambda = 1e4 no longer
    settles to 1 % and lambda ~ 1e3-3e3 is needed; at 5000 Pa the 1 % criterion fails for
    every lambda (status ``"not_settled"`` -- see ``settle_band``).

Two configurations (:class:`~enclosed_mass.estimators.options.HgoOptions` ``configuration``)
    ``"robust"`` (default of :func:`hgo_estimate` and ``estimate(method="hgo")``): the gain
    from the noise level, the weighted mean of the inverse per-sample mass after a burn-in
    read as an IVC temperature, its standard error from noise replicates, the engine file's
    declared uncertainty and the drift, fused with the IVC-temperature prior by their
    information; the mass is the ideal-gas value at the fused temperature, so it is the
    prior-dominated ideal-gas value when the observer adds nothing (``observer_weight``,
    ``data_information_share`` in the diagnostics; :mod:`.robust`).
    ``"paper"``: the paper-faithful observer described above (what ``reproduce`` and the
    :class:`StreamingObserver` run); no standard error.

Enabled at IVC, stopped at the window end, re-initialised every cycle (each row of the
input is an independent cycle): :math:`\hat z_1(IVC) = y(IVC)`,
:math:`\hat z_2(IVC) = a_4 k_1 y(IVC) T_0` with :math:`T_0` the intake-manifold temperature
or a user value.

References
----------
The paper, eqs. (11), (14), (15), (22)-(27); PAPER-NOTES items 1, 2, 6.
"""

from .estimate import hgo_estimate
from .gain import A0, C0, LqeDesign, default_gain, lqe
from .kernel import FLAG_BAD_INPUT, FLAG_DIVERGED, FLAG_IMPLAUSIBLE, FLAG_OK, T_MAX, T_MIN
from .robust import error_variance_factor, fuse_temperature, noise_lambda
from .runner import HgoTrace, ObserverCoefficients, hgo_observe, observer_coefficients
from .settling import settled_start_index
from .step import check_step, default_lambda, max_lambda
from .streaming import StreamingObserver

__all__ = [
    "A0",
    "C0",
    "T_MIN",
    "T_MAX",
    "FLAG_OK",
    "FLAG_BAD_INPUT",
    "FLAG_IMPLAUSIBLE",
    "FLAG_DIVERGED",
    "LqeDesign",
    "lqe",
    "default_gain",
    "max_lambda",
    "default_lambda",
    "check_step",
    "ObserverCoefficients",
    "observer_coefficients",
    "HgoTrace",
    "hgo_observe",
    "settled_start_index",
    "hgo_estimate",
    "StreamingObserver",
    "error_variance_factor",
    "fuse_temperature",
    "noise_lambda",
]
