"""Controllers: ``step(x) -> ControlStep`` with a shared plan/fallback/timing machinery.

Public names
------------
Linear family: :class:`MPC` (nominal), :class:`ConstraintTighteningMPC` (Chisci, Rossiter,
Zappa 2001), :class:`TubeMPC` (Mayne, Seron, Raković 2005), their base :class:`LinearMPCBase`.

Nonlinear family: :class:`SuccessiveLinearizationMPC` (SQP / real-time iteration) with
:class:`SQPSettings` and the per-step :class:`SQPReport`; the robust controllers
:class:`RobustSLMPC` (:class:`RobustSLSettings`), :class:`LipschitzTubeMPC`,
:class:`ContractionTubeMPC` and their :class:`TerminalDesign`.

Multi-stage (scenario-tree) MPC: :class:`MultiStageMPC` (:mod:`robmpc.controllers.multistage`).

Robust adaptive family: :class:`AdaptiveTubeMPC`, :class:`AdaptiveSLMPC`,
:class:`AdaptiveSettings`, :class:`TubeDesign`, :class:`StageModel`.

Shared machinery: :class:`Controller` (base class), :class:`ControllerOptions`,
:class:`ControlStep`, :class:`Plan` (:mod:`robmpc.controllers.base`).
"""

from robmpc.controllers.adaptive import (
    AdaptiveSettings,
    AdaptiveSLMPC,
    AdaptiveTubeMPC,
    StageModel,
    TubeDesign,
)
from robmpc.controllers.base import Controller, ControllerOptions, ControlStep, Plan
from robmpc.controllers.linear import MPC, ConstraintTighteningMPC, LinearMPCBase, TubeMPC
from robmpc.controllers.multistage import MultiStageMPC
from robmpc.controllers.robust import (
    ContractionTubeMPC,
    LipschitzTubeMPC,
    RobustSLMPC,
    RobustSLSettings,
    TerminalDesign,
)
from robmpc.controllers.sqp import SQPReport, SQPSettings, SuccessiveLinearizationMPC

__all__ = [
    "MPC",
    "AdaptiveSLMPC",
    "AdaptiveSettings",
    "AdaptiveTubeMPC",
    "ConstraintTighteningMPC",
    "ContractionTubeMPC",
    "ControlStep",
    "Controller",
    "ControllerOptions",
    "LinearMPCBase",
    "LipschitzTubeMPC",
    "MultiStageMPC",
    "Plan",
    "RobustSLMPC",
    "RobustSLSettings",
    "SQPReport",
    "SQPSettings",
    "StageModel",
    "SuccessiveLinearizationMPC",
    "TerminalDesign",
    "TubeDesign",
    "TubeMPC",
]
