r"""Robust adaptive tube MPC with an ellipsoidal parameter set (one SOCP per step).

Controllers
-----------
:class:`AdaptiveTubeMPC`
    Linear parameter-affine plants :math:`x^+ = A(\theta) x + B(\theta) u + E w`,
    :math:`A(\theta) = A_0 + \sum_i \theta_i A_i`, :math:`B(\theta) = B_0 + \sum_i \theta_i B_i`
    (:class:`robmpc.LinearParameterAffineModel`), :math:`\theta \in \Theta_t = E(c_t,
    \Sigma_t)`, :math:`w \in W` (a box).
:class:`AdaptiveSLMPC`
    Nonlinear parameter-affine plants :math:`x^+ = f_0(x,u) + G(x,u)\theta + E w`
    (:class:`robmpc.ParameterAffineModel`, e.g. the CSTR of docs/theory.md §4.5), by successive
    linearization along the previous point-estimate prediction (real-time iteration, Diehl,
    Bock, Schlöder 2005; docs/theory.md §5.6): the linearized model is again parameter-affine,
    with stage-dependent matrices, and the same SOCP is solved.

Both take the problem as an :class:`robmpc.OCP` plus the prior parameter set and the
disturbance bound, ``AdaptiveTubeMPC(ocp, parameter_set, disturbance_set)``.

The statement
-------------
With a contraction metric :math:`P` (gain :math:`K`, rate :math:`\rho` on a box containing the
prior), the SOCP plans a nominal trajectory :math:`(z_k, v_k)` and tube sizes :math:`s_k` such
that :math:`X_k = \{x : \|x - z_k\|_P \le s_k\}` contains every state reachable at stage
:math:`k` for every parameter of the current set :math:`E(c, \Sigma)` and every disturbance,
the tightened constraints hold on every :math:`X_k`, and the plan ends in the terminal set
:math:`\{z : \|z - x_r\|_P \le \alpha\}` with :math:`s_N \le \bar s`. The cost is the
certainty-equivalent prediction with the point estimate :math:`\hat\theta`. If every set update
is nested (:class:`robmpc.SetMembershipEstimator`, docs/theory.md §4.3), the shifted plan stays
feasible, so the closed loop is recursively feasible and satisfies the constraints. The
problem, the tube, the terminal set and the proof are docs/theory.md §5.5 (the formulation of
§5.3, with the next nominal state free so the mismatch after a move of the set centre is paid
in the tube).

References: Lorenzen, Cannon, Allgöwer, "Robust MPC with recursive model update",
*Automatica* 103:461-471, 2019; Köhler, Andina, Soloperto, Müller, Allgöwer, "Linear robust
adaptive model predictive control: computational complexity and conservatism", IEEE CDC 2019;
Köhler, Soloperto, Müller, Allgöwer, IEEE TAC 66(2), 2021 (contraction tubes); Guay, Adetola,
DeHaan, *Robust and Adaptive Model Predictive Control of Nonlinear Systems*, IET 2015
(Algorithm 7.2.1, nested set updates; the CSTR study).

Modules
-------
``settings``
    :class:`AdaptiveSettings`, :data:`CLARABEL_DEFAULT_OPTIONS`.
``design``
    :class:`TubeDesign` and :func:`design_tube` (the offline design).
``socp``
    :class:`StageModel` and :class:`TubeSOCP` (the SOCP with its fixed pattern).
``base``
    Estimation, step and reset shared by the controllers.
``linear``, ``nonlinear``
    :class:`AdaptiveTubeMPC`, :class:`AdaptiveSLMPC`.
"""

from __future__ import annotations

from robmpc.controllers.adaptive.design import TubeDesign, design_tube
from robmpc.controllers.adaptive.linear import AdaptiveTubeMPC
from robmpc.controllers.adaptive.nonlinear import AdaptiveSLMPC
from robmpc.controllers.adaptive.settings import CLARABEL_DEFAULT_OPTIONS, AdaptiveSettings
from robmpc.controllers.adaptive.socp import StageModel, TubeSOCP

__all__ = [
    "CLARABEL_DEFAULT_OPTIONS",
    "AdaptiveSLMPC",
    "AdaptiveSettings",
    "AdaptiveTubeMPC",
    "StageModel",
    "TubeDesign",
    "TubeSOCP",
    "design_tube",
]
