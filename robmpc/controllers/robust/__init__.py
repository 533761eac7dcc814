"""Robust nonlinear MPC by successive linearization: tubes around the nominal prediction.

Each controller has an offline design function returning a frozen design object, and the
controller runs the nominal :class:`~robmpc.controllers.sqp.SuccessiveLinearizationMPC`
(or, for :class:`RobustSLMPC`, one SOCP per step) on the problem the design tightened:

============================  ==============================  ==========================
controller                    design function                 design object
============================  ==============================  ==========================
:class:`LipschitzTubeMPC`     :func:`design_lipschitz_tube`   :class:`LipschitzTubeDesign`
:class:`ContractionTubeMPC`   :func:`design_contraction_tube` :class:`ContractionTubeDesign`
:class:`RobustSLMPC`          :func:`design_robust_sl`        :class:`RobustSLDesign`
============================  ==============================  ==========================

Shared steps: :func:`design_metric` (the contraction metric of the last two,
:class:`MetricDesign`) and :func:`design_terminal` (the polytopic terminal set,
:class:`TerminalDesign`). Theory: docs/theory.md §1.2-1.5 (Lipschitz and contraction tubes)
and §6.2-6.3 (the linearization-error tube).

Sign convention: ``u = -K x``; tube law ``u = v - K (x - z)``. All tubes here start at the
measured state (``z_0 = x``), so the applied input is ``u = v_0``; ``K`` acts in the
recursive-feasibility candidate and in the fallback (shifted plan with tube feedback).
"""

from robmpc.controllers.robust.contraction import (
    ContractionTubeDesign,
    ContractionTubeMPC,
    design_contraction_tube,
)
from robmpc.controllers.robust.lipschitz import (
    LipschitzTubeDesign,
    LipschitzTubeMPC,
    design_lipschitz_tube,
)
from robmpc.controllers.robust.metric import MetricDesign, design_metric
from robmpc.controllers.robust.robust_sl import (
    RobustSLDesign,
    RobustSLMPC,
    RobustSLSettings,
    design_robust_sl,
)
from robmpc.controllers.robust.socp import RobustSOCP
from robmpc.controllers.robust.terminal import (
    TerminalDesign,
    certify_terminal_design,
    design_terminal,
)

__all__ = [
    "ContractionTubeDesign",
    "ContractionTubeMPC",
    "LipschitzTubeDesign",
    "LipschitzTubeMPC",
    "MetricDesign",
    "RobustSLDesign",
    "RobustSLMPC",
    "RobustSLSettings",
    "RobustSOCP",
    "TerminalDesign",
    "certify_terminal_design",
    "design_contraction_tube",
    "design_lipschitz_tube",
    "design_metric",
    "design_robust_sl",
    "design_terminal",
]
