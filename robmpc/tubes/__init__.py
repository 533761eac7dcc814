"""Implementation of :mod:`robmpc.tightening` (tubes, margins and offline tube design).

Import the public names from :mod:`robmpc.tightening` or :mod:`robmpc`.
"""

from __future__ import annotations

from robmpc.tubes._common import (
    SupportSet,
    Tube,
    check_nonempty,
    dual_norm,
)
from robmpc.tubes.contraction import (
    ContractionMetric,
    ContractionTube,
    contraction_metric,
)
from robmpc.tubes.estimates import (
    JacobianPolytope,
    LinearizationErrorEstimate,
    LipschitzEstimate,
    disturbance_bound,
    disturbance_bound_P,
    jacobian_polytope,
    linearization_error_bound,
    lipschitz_constant,
)
from robmpc.tubes.linear import (
    ReachableSetTube,
    RigidTube,
)
from robmpc.tubes.lipschitz import (
    LipschitzTube,
    PrestabilizedLipschitzTube,
    lipschitz_horizon_bounds,
    lipschitz_max_horizon,
    lipschitz_terminal_condition,
    terminal_level,
    terminal_norm_lipschitz,
)
from robmpc.tubes.terminal import (
    TerminalCertificate,
    certify_terminal,
)

__all__ = [
    "ContractionMetric",
    "ContractionTube",
    "JacobianPolytope",
    "LinearizationErrorEstimate",
    "LipschitzEstimate",
    "LipschitzTube",
    "PrestabilizedLipschitzTube",
    "ReachableSetTube",
    "RigidTube",
    "SupportSet",
    "TerminalCertificate",
    "Tube",
    "certify_terminal",
    "check_nonempty",
    "contraction_metric",
    "disturbance_bound",
    "disturbance_bound_P",
    "dual_norm",
    "jacobian_polytope",
    "linearization_error_bound",
    "lipschitz_constant",
    "lipschitz_horizon_bounds",
    "lipschitz_max_horizon",
    "lipschitz_terminal_condition",
    "terminal_level",
    "terminal_norm_lipschitz",
]
