"""Nonlinear MPC by successive linearization (SQP and the real-time iteration).

Public names, in the order the data flows:

* :mod:`~robmpc.controllers.sqp.settings`: :class:`SQPSettings` (mode, tolerances,
  globalization, QP form, scaling) and the per-step :class:`SQPReport`;
* :mod:`~robmpc.controllers.sqp.scaling`: the variable scaling of the QPs,
  :class:`VariableScaling` from :func:`variable_scaling` (bounding boxes by
  :func:`box_half_widths`);
* :mod:`~robmpc.controllers.sqp.globalization`: the per-row penalties of the l1 merit
  function (:func:`update_penalties`) and the weight of the elastic QP (:func:`elastic_weight`),
  docs/theory.md §6.4;
* :mod:`~robmpc.controllers.sqp.iteration`: the SQP iteration over a linearized QP,
  :func:`sqp_iterate` on an :class:`SQPSubproblem` (the problem-specific pieces), returning an
  :class:`SQPOutcome`; its :func:`merit` function and :func:`elastic_step`, the
  :data:`Linearization` of a batch of stages and the :class:`PhaseTimer`;
* :mod:`~robmpc.controllers.sqp.rti`: the two phases of the real-time iteration,
  :func:`rti_prepare` (an :class:`RTIPreparation`) and :func:`rti_feedback`;
* :mod:`~robmpc.controllers.sqp.controller`: :class:`SuccessiveLinearizationMPC` (converged
  SQP and RTI on an :class:`robmpc.OCP` of a nonlinear model), docs/theory.md §6.1.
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
