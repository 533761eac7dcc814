r"""Plant models: linear, nonlinear (discrete or continuous with RK4) and parameter-affine.

All models share the discrete-time view the controllers use,

.. math::

    x_{k+1} = F(x_k, u_k) + E w_k ,

with states ``x`` of length ``nx``, inputs ``u`` of length ``nu`` and additive disturbances ``w``
of length ``nw``. Every ``step`` accepts a single point (``x`` of shape ``(nx,)``) or a batch
(``x`` of shape ``(k, nx)``, ``u`` of shape ``(k, nu)``) and returns the same leading shape.

Jacobians are those of the *discrete-time* map ``F``: ``jacobians(X, U)`` returns
``A_k = dF/dx (x_k, u_k)`` and ``B_k = dF/du (x_k, u_k)`` stacked over the first axis. For
:class:`NonlinearModel` they are exact to rounding error: either propagated from a user Jacobian
of ``f`` through the Runge-Kutta map by the chain rule, or computed by the complex-step method
through that map,

.. math::

    \frac{\partial F}{\partial z_j}(z) = \frac{\operatorname{Im} F(z + i h e_j)}{h} + O(h^2),
    \qquad h = 10^{-20},

which has no subtractive cancellation, so the result is exact to machine precision for model
code built from analytic numpy operations (Squire & Trapp 1998; Martins et al. 2003), or, with
``jacobian="finite-difference"``, by central differences (accurate to about 1e-10, for any
model code). All ``k (nx + nu)`` perturbed points of a horizon are evaluated in one batched
call of ``f`` (per Runge-Kutta stage). Complex-step and user Jacobians are checked against
central differences at construction, since non-analytic code (``np.abs``) makes the complex
step silently wrong (:mod:`robmpc.derivatives`).

Public names
------------
:class:`LinearModel`
    Discrete-time affine model :math:`x^+ = A x + B u + E w + c` (``from_continuous``:
    exact zero-order-hold discretization).
:class:`NonlinearModel`
    :math:`x^+ = F(x, u) + E w` with ``F`` a discrete map or ``substeps`` RK4 steps of a
    vector field; batched Jacobians and stage linearizations, a Jacobian check, and the
    counter ``evaluations`` of batched map evaluations. ``NonlinearModel.from_casadi``
    builds one from CasADi (:mod:`robmpc.models.casadi`, optional dependency).
:class:`ParameterAffineModel`
    :math:`x^+ = f_0(x, u) + G(x, u)\,\theta + E w` with unknown parameters
    :math:`\theta` (forward Euler for continuous models, which keeps it affine).
:class:`LinearParameterAffineModel`
    :math:`x^+ = A(\theta) x + B(\theta) u + E w` with :math:`A, B` affine in
    :math:`\theta`.
:func:`rk4_step`
    ``substeps`` classical RK4 steps of ``dx/dt = f(x, u)`` with ``u`` held constant.
"""

from __future__ import annotations

from robmpc.models.integrators import rk4_step
from robmpc.models.linear import LinearModel
from robmpc.models.nonlinear import NonlinearModel
from robmpc.models.parameter_affine import LinearParameterAffineModel, ParameterAffineModel

__all__ = [
    "LinearModel",
    "LinearParameterAffineModel",
    "NonlinearModel",
    "ParameterAffineModel",
    "rk4_step",
]
