"""robmpc: robust model predictive control built on convex optimization.

The top level holds what a user builds and calls, in the order data flows through it:

* models: :class:`LinearModel`, :class:`NonlinearModel`, :class:`ParameterAffineModel`,
  :class:`LinearParameterAffineModel`; :func:`dlqr`;
* sets: :class:`Polytope`, :class:`Ellipsoid`, :func:`mrpi_outer`;
* the problem: :class:`OCP`, :class:`QuadraticCost`, :func:`lqr_terminal_ingredients`;
* controllers: :class:`MPC`, :class:`ConstraintTighteningMPC`, :class:`TubeMPC`,
  :class:`SuccessiveLinearizationMPC`, :class:`RobustSLMPC`, :class:`LipschitzTubeMPC`,
  :class:`ContractionTubeMPC`, :class:`AdaptiveTubeMPC`, :class:`AdaptiveSLMPC`, the other
  paradigms :class:`MultiStageMPC`, :class:`StochasticMPC`, :class:`EllipsoidalTubeMPC` and the
  predictive :class:`SafetyFilter`, configured by
  :class:`ControllerOptions`, :class:`SQPSettings`, :class:`RobustSLSettings`,
  :class:`AdaptiveSettings`; a step returns a :class:`ControlStep` with its :class:`Plan`;
* programs and solvers: :class:`QP`, :func:`transcribe`, :func:`solve`, :class:`Solver`,
  :func:`available_solvers`, :class:`Solution`, :class:`Status`;
* closed loop: :func:`simulate` (:class:`Trajectory`), :func:`monte_carlo`
  (:class:`MonteCarloResult`), :class:`VertexDisturbance`;
* estimation: :class:`SetMembershipEstimator`, :class:`RLSRadiusEstimator`, :func:`obe_update`;
* studies: :func:`sweep`;
* errors and warnings: :class:`RobMPCError`, :class:`SolveError`, :class:`InfeasibleError`,
  :class:`TighteningError`, :class:`BackendNotFound`, :class:`RobMPCWarning`,
  :class:`SolverFailureWarning`.

Everything else lives in documented subpackages, each with its own ``__all__``:
:mod:`robmpc.systems` (example plants), :mod:`robmpc.sets`, :mod:`robmpc.tubes` (tubes,
margins and offline tube design), :mod:`robmpc.estimation`, :mod:`robmpc.controllers`,
:mod:`robmpc.backends`, :mod:`robmpc.programs`, :mod:`robmpc.models`, :mod:`robmpc.interval`,
:mod:`robmpc.studies`, :mod:`robmpc.benchmarking`, :mod:`robmpc.exceptions`, ...

The names that left the top level in this release (``robmpc.dual_norm`` is now
``robmpc.tubes.dual_norm``, ...) still resolve for one release through :func:`__getattr__`,
with a :class:`DeprecationWarning` naming the new path; CHANGELOG.md lists them all.
"""

import importlib
import sys
import warnings
from typing import Any

from robmpc import exceptions
from robmpc.exceptions import (
    BackendNotFound,
    InfeasibleError,
    RobMPCError,
    RobMPCWarning,
    SolveError,
    SolverFailureWarning,
    TighteningError,
)
from robmpc.status import Status

# isort: split
# Models, LQR, sets
from robmpc import systems
from robmpc.lqr import dlqr
from robmpc.models import (
    LinearModel,
    LinearParameterAffineModel,
    NonlinearModel,
    ParameterAffineModel,
)
from robmpc.sets import Ellipsoid, Polytope, mrpi_outer

# isort: split
# Programs, solutions and backends
from robmpc import backends, sets
from robmpc.backends import Solver, available_solvers, solve
from robmpc.programs import QP
from robmpc.solution import Solution

# isort: split
# Tubes, OCP, transcription, controllers, simulation
from robmpc import controllers, tubes
from robmpc.controllers import (
    MPC,
    AdaptiveSettings,
    AdaptiveSLMPC,
    AdaptiveTubeMPC,
    ConstraintTighteningMPC,
    ContractionTubeMPC,
    ControllerOptions,
    ControlStep,
    EllipsoidalTubeMPC,
    LipschitzTubeMPC,
    MultiStageMPC,
    Plan,
    RobustSLMPC,
    RobustSLSettings,
    SafetyFilter,
    SQPSettings,
    StochasticMPC,
    SuccessiveLinearizationMPC,
    TubeMPC,
)
from robmpc.cost import QuadraticCost
from robmpc.disturbances import VertexDisturbance
from robmpc.ocp import OCP, lqr_terminal_ingredients
from robmpc.simulate import MonteCarloResult, Trajectory, monte_carlo, simulate
from robmpc.transcription import transcribe

# isort: split
# Estimation and studies
from robmpc import benchmarking, estimation, studies
from robmpc.estimation import RLSRadiusEstimator, SetMembershipEstimator, obe_update
from robmpc.studies import sweep

__version__ = "0.1.0"

__all__ = [
    "MPC",
    "OCP",
    "QP",
    "AdaptiveSLMPC",
    "AdaptiveSettings",
    "AdaptiveTubeMPC",
    "BackendNotFound",
    "ConstraintTighteningMPC",
    "ContractionTubeMPC",
    "ControlStep",
    "ControllerOptions",
    "Ellipsoid",
    "EllipsoidalTubeMPC",
    "InfeasibleError",
    "LinearModel",
    "LinearParameterAffineModel",
    "LipschitzTubeMPC",
    "MonteCarloResult",
    "MultiStageMPC",
    "NonlinearModel",
    "ParameterAffineModel",
    "Plan",
    "Polytope",
    "QuadraticCost",
    "RLSRadiusEstimator",
    "RobMPCError",
    "RobMPCWarning",
    "RobustSLMPC",
    "RobustSLSettings",
    "SQPSettings",
    "SafetyFilter",
    "SetMembershipEstimator",
    "Solution",
    "SolveError",
    "Solver",
    "SolverFailureWarning",
    "Status",
    "StochasticMPC",
    "SuccessiveLinearizationMPC",
    "TighteningError",
    "Trajectory",
    "TubeMPC",
    "VertexDisturbance",
    "available_solvers",
    "backends",
    "benchmarking",
    "controllers",
    "dlqr",
    "estimation",
    "exceptions",
    "lqr_terminal_ingredients",
    "monte_carlo",
    "mrpi_outer",
    "obe_update",
    "sets",
    "simulate",
    "solve",
    "studies",
    "sweep",
    "systems",
    "transcribe",
    "tubes",
]

#: Names that left the top level, each mapped to ``"package:name"``, its public home. Each
#: still resolves (with a DeprecationWarning) for one release; CHANGELOG.md lists them.
_MOVED: dict[str, str] = {
    # exceptions
    "BackendError": "robmpc.exceptions:BackendError",
    "DimensionError": "robmpc.exceptions:DimensionError",
    "EstimationError": "robmpc.exceptions:EstimationError",
    "IntervalError": "robmpc.exceptions:IntervalError",
    "ModelError": "robmpc.exceptions:ModelError",
    "OptionError": "robmpc.exceptions:OptionError",
    "SetError": "robmpc.exceptions:SetError",
    "ValidationError": "robmpc.exceptions:ValidationError",
    # interval arithmetic, models, LQR
    "Interval": "robmpc.interval:Interval",
    "Jet": "robmpc.interval:Jet",
    "rk4_step": "robmpc.models:rk4_step",
    "is_stabilizable": "robmpc.lqr:is_stabilizable",
    # sets
    "ConvexSet": "robmpc.sets:ConvexSet",
    "OuterMRPI": "robmpc.sets:OuterMRPI",
    "max_positively_invariant": "robmpc.sets:max_positively_invariant",
    "max_robust_positively_invariant": "robmpc.sets:max_robust_positively_invariant",
    # programs and backends
    "SOCP": "robmpc.programs:SOCP",
    "Layout": "robmpc.programs:Layout",
    "RotatedSecondOrderCone": "robmpc.programs:RotatedSecondOrderCone",
    "SecondOrderCone": "robmpc.programs:SecondOrderCone",
    "BackendCapabilities": "robmpc.backends:BackendCapabilities",
    "Settings": "robmpc.backends:Settings",
    "backend_capabilities": "robmpc.backends:backend_capabilities",
    # tubes and tightening
    "ContractionMetric": "robmpc.tubes:ContractionMetric",
    "ContractionTube": "robmpc.tubes:ContractionTube",
    "JacobianPolytope": "robmpc.tubes:JacobianPolytope",
    "LinearizationErrorEstimate": "robmpc.tubes:LinearizationErrorEstimate",
    "LipschitzEstimate": "robmpc.tubes:LipschitzEstimate",
    "LipschitzTube": "robmpc.tubes:LipschitzTube",
    "PrestabilizedLipschitzTube": "robmpc.tubes:PrestabilizedLipschitzTube",
    "ReachableSetTube": "robmpc.tubes:ReachableSetTube",
    "RigidTube": "robmpc.tubes:RigidTube",
    "SupportSet": "robmpc.tubes:SupportSet",
    "TerminalCertificate": "robmpc.tubes:TerminalCertificate",
    "Tube": "robmpc.tubes:Tube",
    "certify_terminal": "robmpc.tubes:certify_terminal",
    "check_nonempty": "robmpc.tubes:check_nonempty",
    "contraction_metric": "robmpc.tubes:contraction_metric",
    "disturbance_bound": "robmpc.tubes:disturbance_bound",
    "disturbance_bound_P": "robmpc.tubes:disturbance_bound_P",
    "dual_norm": "robmpc.tubes:dual_norm",
    "jacobian_polytope": "robmpc.tubes:jacobian_polytope",
    "linearization_error_bound": "robmpc.tubes:linearization_error_bound",
    "lipschitz_constant": "robmpc.tubes:lipschitz_constant",
    "lipschitz_horizon_bounds": "robmpc.tubes:lipschitz_horizon_bounds",
    "lipschitz_max_horizon": "robmpc.tubes:lipschitz_max_horizon",
    "lipschitz_terminal_condition": "robmpc.tubes:lipschitz_terminal_condition",
    "terminal_level": "robmpc.tubes:terminal_level",
    "terminal_norm_lipschitz": "robmpc.tubes:terminal_norm_lipschitz",
    # controllers
    "Controller": "robmpc.controllers:Controller",
    "SQPReport": "robmpc.controllers:SQPReport",
    "StageModel": "robmpc.controllers:StageModel",
    "TerminalDesign": "robmpc.controllers:TerminalDesign",
    "TubeDesign": "robmpc.controllers:TubeDesign",
    # OCP and transcription
    "NonlinearOCP": "robmpc.ocp:NonlinearOCP",
    "LiftedSet": "robmpc.ocp:LiftedSet",
    "SoftConstraints": "robmpc.ocp:SoftConstraints",
    "TerminalIngredients": "robmpc.ocp:TerminalIngredients",
    "Transcription": "robmpc.transcription:Transcription",
    "CvxpyOCP": "robmpc.transcription:CvxpyOCP",
    "to_cvxpy": "robmpc.transcription:to_cvxpy",
    # disturbances and simulation
    "DisturbanceSampler": "robmpc.disturbances:DisturbanceSampler",
    "FixedDisturbance": "robmpc.disturbances:FixedDisturbance",
    "UniformDisturbance": "robmpc.disturbances:UniformDisturbance",
    "ZeroDisturbance": "robmpc.disturbances:ZeroDisturbance",
    "Violations": "robmpc.simulate:Violations",
    # estimation
    "EstimatorUpdate": "robmpc.estimation:EstimatorUpdate",
    "OBEResult": "robmpc.estimation:OBEResult",
    "PointEstimator": "robmpc.estimation:PointEstimator",
    "ProjectedLMS": "robmpc.estimation:ProjectedLMS",
    "RLSPointEstimator": "robmpc.estimation:RLSPointEstimator",
    "RLSUpdate": "robmpc.estimation:RLSUpdate",
    "min_volume_weight": "robmpc.estimation:min_volume_weight",
    "obe_fusion_update": "robmpc.estimation:obe_fusion_update",
    "obe_strip_update": "robmpc.estimation:obe_strip_update",
    "project_onto_ellipsoid": "robmpc.estimation:project_onto_ellipsoid",
    "strip_update_nested": "robmpc.estimation:strip_update_nested",
    # studies
    "ClosedLoopCost": "robmpc.studies:ClosedLoopCost",
    "FeasibleRegion": "robmpc.studies:FeasibleRegion",
    "VolumeEstimate": "robmpc.studies:VolumeEstimate",
    "closed_loop_cost": "robmpc.studies:closed_loop_cost",
    "feasible_region": "robmpc.studies:feasible_region",
    "feasible_volume": "robmpc.studies:feasible_volume",
    "is_feasible": "robmpc.studies:is_feasible",
    "margin_table": "robmpc.studies:margin_table",
    "shifted_geometric_mean": "robmpc.studies:shifted_geometric_mean",
    "solve_time_stats": "robmpc.studies:solve_time_stats",
    "tightening_margins": "robmpc.studies:tightening_margins",
}


def __getattr__(name: str) -> Any:
    """Resolve a name that left the top level, with a DeprecationWarning naming its new path."""
    target = _MOVED.get(name)
    if target is None:
        raise AttributeError(f"module 'robmpc' has no attribute {name!r}")
    module_name, _, attr = target.partition(":")
    value = getattr(importlib.import_module(module_name), attr)
    if sys._getframe(1).f_code.co_name == "_handle_fromlist":
        # ``from robmpc import X`` probes hasattr(robmpc, X) first: warn once, on the import
        return value
    warnings.warn(
        f"robmpc.{name} moved to {module_name}.{attr}; the alias is removed in the next release",
        DeprecationWarning,
        stacklevel=2,
    )
    return value


def __dir__() -> list[str]:
    """The curated public names (the deprecated aliases are hidden)."""
    return sorted([*__all__, "__version__"])
