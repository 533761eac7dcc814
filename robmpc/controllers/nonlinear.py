"""Deprecated alias of robmpc.controllers.sqp and .robust; removed in the next release.

The successive-linearization controller and its settings are in :mod:`robmpc.controllers.sqp`,
the robust controllers in :mod:`robmpc.controllers.robust`, the problem statement in
:class:`robmpc.OCP` (``NonlinearOCP`` is its deprecated alias).
"""

import warnings

from robmpc.controllers.robust import (
    ContractionTubeMPC,
    LipschitzTubeMPC,
    RobustSLMPC,
    RobustSLSettings,
    TerminalDesign,
)
from robmpc.controllers.sqp import SQPReport, SQPSettings, SuccessiveLinearizationMPC
from robmpc.ocp import NonlinearOCP

warnings.warn(
    "robmpc.controllers.nonlinear is deprecated and will be removed in the next release; "
    "import from robmpc.controllers.sqp (SuccessiveLinearizationMPC, SQPSettings, SQPReport), "
    "robmpc.controllers.robust (the robust controllers) or robmpc (OCP)",
    DeprecationWarning,
    stacklevel=2,
)

__all__ = [
    "ContractionTubeMPC",
    "LipschitzTubeMPC",
    "NonlinearOCP",
    "RobustSLMPC",
    "RobustSLSettings",
    "SQPReport",
    "SQPSettings",
    "SuccessiveLinearizationMPC",
    "TerminalDesign",
]
