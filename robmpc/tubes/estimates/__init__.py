r"""Offline bounds: Lipschitz constants, Jacobian boxes, disturbance bounds and
linearization-error (Hessian) bounds (docs/theory.md §1.3, §1.5, §6.2).

Two methods for the suprema over a box :math:`C = X \times U`:

* ``method="sampled"`` (default): the model's exact Jacobians at grid and random points.
  The result is an *estimate* (a lower estimate of a supremum) and says so
  (``is_estimate=True``, ``certified=False``, ``method`` starting with ``"estimate"``);
  inflate with ``safety_factor`` where needed.
* ``method="interval"``: interval arithmetic with outward rounding (:mod:`robmpc.interval`)
  on the model's discrete map (RK4 as the model builds it), with forward-mode interval
  derivatives, over a grid of ``subdivisions`` sub-boxes of :math:`C`; the bound is the
  maximum over the sub-boxes. The result is a **certified** upper bound (``certified=True``,
  ``is_estimate=False``, ``method`` starting with ``"certified"``), at the price of the
  overestimation of interval arithmetic, which shrinks as the sub-boxes shrink (roughly
  linearly in their width).

Modules: :mod:`~robmpc.tubes.estimates.lipschitz` (Lipschitz constants),
:mod:`~robmpc.tubes.estimates.jacobian` (Jacobian polytopes),
:mod:`~robmpc.tubes.estimates.disturbance` (disturbance bounds),
:mod:`~robmpc.tubes.estimates.linearization` (Hessian bounds), on top of
:mod:`~robmpc.tubes.estimates.sampling` and :mod:`~robmpc.tubes.estimates.certified`.
"""

from __future__ import annotations

from robmpc.tubes.estimates.disturbance import disturbance_bound, disturbance_bound_P, set_vertices
from robmpc.tubes.estimates.jacobian import JacobianPolytope, jacobian_polytope
from robmpc.tubes.estimates.linearization import (
    LinearizationErrorEstimate,
    linearization_error_bound,
)
from robmpc.tubes.estimates.lipschitz import LipschitzEstimate, lipschitz_constant
from robmpc.tubes.estimates.sampling import budget_points, region_jacobians

__all__ = [
    "JacobianPolytope",
    "LinearizationErrorEstimate",
    "LipschitzEstimate",
    "budget_points",
    "disturbance_bound",
    "disturbance_bound_P",
    "jacobian_polytope",
    "linearization_error_bound",
    "lipschitz_constant",
    "region_jacobians",
    "set_vertices",
]
