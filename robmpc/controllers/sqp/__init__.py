"""Nonlinear MPC by successive linearization (SQP and the real-time iteration).

Modules, in the order the data flows:

* :mod:`~robmpc.controllers.sqp.settings`: :class:`SQPSettings` and :class:`SQPReport`;
* :mod:`~robmpc.controllers.sqp.scaling`: the variable scaling of the QPs;
* :mod:`~robmpc.controllers.sqp.globalization`: penalty update and elastic weight of the l1
  merit function (docs/theory.md §6.4);
* :mod:`~robmpc.controllers.sqp.iteration`: the SQP iteration over a linearized QP
  (:func:`sqp_iterate`);
* :mod:`~robmpc.controllers.sqp.rti`: the preparation and feedback phases of the real-time
  iteration;
* :mod:`~robmpc.controllers.sqp.controller`: :class:`SuccessiveLinearizationMPC` (converged
  SQP and RTI on an :class:`robmpc.OCP` of a nonlinear model).
"""

from robmpc.controllers.sqp.controller import SuccessiveLinearizationMPC
from robmpc.controllers.sqp.globalization import elastic_weight, update_penalties
from robmpc.controllers.sqp.iteration import (
    Linearization,
    PhaseTimer,
    SQPOutcome,
    SQPSubproblem,
    elastic_step,
    merit,
    sqp_iterate,
)
from robmpc.controllers.sqp.rti import RTIPreparation, rti_feedback, rti_prepare
from robmpc.controllers.sqp.scaling import VariableScaling, box_half_widths, variable_scaling
from robmpc.controllers.sqp.settings import SQPReport, SQPSettings

__all__ = [
    "Linearization",
    "PhaseTimer",
    "RTIPreparation",
    "SQPOutcome",
    "SQPReport",
    "SQPSettings",
    "SQPSubproblem",
    "SuccessiveLinearizationMPC",
    "VariableScaling",
    "box_half_widths",
    "elastic_step",
    "elastic_weight",
    "merit",
    "rti_feedback",
    "rti_prepare",
    "sqp_iterate",
    "update_penalties",
    "variable_scaling",
]
