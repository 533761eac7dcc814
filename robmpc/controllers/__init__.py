"""Controllers: ``step(x) -> ControlStep`` with a shared plan/fallback/timing machinery.

Public names
------------
Linear family: :class:`MPC` (nominal), :class:`ConstraintTighteningMPC` (Chisci, Rossiter,
Zappa 2001), :class:`TubeMPC` (Mayne, Seron, Raković 2005), their base :class:`LinearMPCBase`;
:class:`EllipsoidalTubeMPC` (an LMI-designed ellipsoidal tube, Kothare et al. 1996; an SOCP).

Nonlinear family: :class:`SuccessiveLinearizationMPC` (SQP / real-time iteration) with
:class:`SQPSettings` and the per-step :class:`SQPReport`; the robust controllers
:class:`RobustSLMPC` (:class:`RobustSLSettings`), :class:`LipschitzTubeMPC`,
:class:`ContractionTubeMPC` and their :class:`TerminalDesign`.

Multi-stage (scenario-tree) MPC: :class:`MultiStageMPC` (:mod:`robmpc.controllers.multistage`).

Robust adaptive family: :class:`AdaptiveTubeMPC`, :class:`AdaptiveSLMPC`,
:class:`AdaptiveSettings`, :class:`TubeDesign`, :class:`StageModel`.

Stochastic: :class:`StochasticMPC` (chance constraints by probabilistic reachable sets,
indirect feedback; Hewing, Wabersich & Zeilinger 2020).

Safety filter: :class:`SafetyFilter` (Wabersich & Zeilinger 2018, 2021).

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
from robmpc.controllers.ellipsoidal import EllipsoidalTubeMPC
from robmpc.controllers.linear import MPC, ConstraintTighteningMPC, LinearMPCBase, TubeMPC
from robmpc.controllers.multistage import MultiStageMPC
from robmpc.controllers.robust import (
    ContractionTubeMPC,
    LipschitzTubeMPC,
    RobustSLMPC,
    RobustSLSettings,
    TerminalDesign,
)
from robmpc.controllers.safety import SafetyFilter
from robmpc.controllers.sqp import SQPReport, SQPSettings, SuccessiveLinearizationMPC
from robmpc.controllers.stochastic import StochasticMPC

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
    "EllipsoidalTubeMPC",
    "LinearMPCBase",
    "LipschitzTubeMPC",
    "MultiStageMPC",
    "Plan",
    "RobustSLMPC",
    "RobustSLSettings",
    "SQPReport",
    "SQPSettings",
    "SafetyFilter",
    "StageModel",
    "StochasticMPC",
    "SuccessiveLinearizationMPC",
    "TerminalDesign",
    "TubeDesign",
    "TubeMPC",
]
