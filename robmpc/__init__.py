"""robmpc: robust model predictive control built on convex optimization.

The public API, in the order data flows through it: models and sets, tubes and tightening,
programs (QP/SOCP) and solver backends, OCPs and controllers, estimation, closed-loop
simulation and studies. Everything listed in ``__all__`` is stable public API.
"""

from robmpc import exceptions
from robmpc.exceptions import (
    BackendError,
    BackendNotFound,
    DimensionError,
    EstimationError,
    InfeasibleError,
    IntervalError,
    ModelError,
    OptionError,
    RobMPCError,
    RobMPCWarning,
    SetError,
    SolveError,
    SolverFailureWarning,
    TighteningError,
    ValidationError,
)
from robmpc.status import Status

# isort: split
# Interval arithmetic (certified enclosures for tube constants)
from robmpc.interval import Interval, Jet

# isort: split
# Models and LQR
from robmpc import systems
from robmpc.lqr import dlqr, is_stabilizable
from robmpc.models import (
    LinearModel,
    LinearParameterAffineModel,
    NonlinearModel,
    ParameterAffineModel,
    rk4_step,
)

# isort: split
# Sets and invariant sets
from robmpc.sets import (
    ConvexSet,
    Ellipsoid,
    OuterMRPI,
    Polytope,
    max_positively_invariant,
    max_robust_positively_invariant,
    mrpi_outer,
)

# isort: split
# Programs, solutions and backends
from robmpc.backends import (
    BackendCapabilities,
    Settings,
    Solver,
    available_solvers,
    backend_capabilities,
    solve,
)
from robmpc.programs import QP, SOCP, Layout, RotatedSecondOrderCone, SecondOrderCone
from robmpc.solution import Solution

# isort: split
# Tightening and tubes
from robmpc.tightening import (
    ContractionMetric,
    ContractionTube,
    JacobianPolytope,
    LinearizationErrorEstimate,
    LipschitzEstimate,
    LipschitzTube,
    PrestabilizedLipschitzTube,
    ReachableSetTube,
    RigidTube,
    SupportSet,
    TerminalCertificate,
    Tube,
    certify_terminal,
    check_nonempty,
    contraction_metric,
    disturbance_bound,
    disturbance_bound_P,
    dual_norm,
    jacobian_polytope,
    linearization_error_bound,
    lipschitz_constant,
    lipschitz_horizon_bounds,
    lipschitz_max_horizon,
    lipschitz_terminal_condition,
    terminal_level,
    terminal_norm_lipschitz,
)

# isort: split
# OCP, transcription, controllers, simulation
from robmpc.controllers import (
    MPC,
    ConstraintTighteningMPC,
    Controller,
    ControllerOptions,
    ControlStep,
    Plan,
    TubeMPC,
)
from robmpc.controllers.adaptive import (
    AdaptiveSettings,
    AdaptiveSLMPC,
    AdaptiveTubeMPC,
    StageModel,
    TubeDesign,
)
from robmpc.controllers.nonlinear import (
    NonlinearOCP,
    SQPReport,
    SQPSettings,
    SuccessiveLinearizationMPC,
)
from robmpc.controllers.robust import (
    ContractionTubeMPC,
    LipschitzTubeMPC,
    RobustSLMPC,
    RobustSLSettings,
    TerminalDesign,
)
from robmpc.cost import QuadraticCost
from robmpc.cvxpy_export import CvxpyOCP, to_cvxpy
from robmpc.disturbances import (
    DisturbanceSampler,
    FixedDisturbance,
    UniformDisturbance,
    VertexDisturbance,
    ZeroDisturbance,
)
from robmpc.ocp import (
    OCP,
    LiftedSet,
    SoftConstraints,
    TerminalIngredients,
    lqr_terminal_ingredients,
)
from robmpc.simulate import MonteCarloResult, Trajectory, Violations, monte_carlo, simulate
from robmpc.transcribe import Transcription, transcribe

# isort: split
# Estimation
from robmpc.estimation import (
    EstimatorUpdate,
    OBEResult,
    PointEstimator,
    ProjectedLMS,
    RLSPointEstimator,
    RLSRadiusEstimator,
    RLSUpdate,
    SetMembershipEstimator,
    min_volume_weight,
    obe_fusion_update,
    obe_strip_update,
    obe_update,
    project_onto_ellipsoid,
    strip_update_nested,
)

# isort: split
# Studies
from robmpc import benchmarking, studies
from robmpc.studies import (
    ClosedLoopCost,
    FeasibleRegion,
    VolumeEstimate,
    closed_loop_cost,
    feasible_region,
    feasible_volume,
    is_feasible,
    margin_table,
    shifted_geometric_mean,
    solve_time_stats,
    sweep,
    tightening_margins,
)

__version__ = "0.1.0"

__all__ = [
    "MPC",
    "OCP",
    "QP",
    "SOCP",
    "AdaptiveSLMPC",
    "AdaptiveSettings",
    "AdaptiveTubeMPC",
    "BackendCapabilities",
    "BackendError",
    "BackendNotFound",
    "ClosedLoopCost",
    "ConstraintTighteningMPC",
    "ContractionMetric",
    "ContractionTube",
    "ContractionTubeMPC",
    "ControlStep",
    "Controller",
    "ControllerOptions",
    "ConvexSet",
    "CvxpyOCP",
    "DimensionError",
    "DisturbanceSampler",
    "Ellipsoid",
    "EstimationError",
    "EstimatorUpdate",
    "FeasibleRegion",
    "FixedDisturbance",
    "InfeasibleError",
    "Interval",
    "IntervalError",
    "JacobianPolytope",
    "Jet",
    "Layout",
    "LiftedSet",
    "LinearModel",
    "LinearParameterAffineModel",
    "LinearizationErrorEstimate",
    "LipschitzEstimate",
    "LipschitzTube",
    "LipschitzTubeMPC",
    "ModelError",
    "MonteCarloResult",
    "NonlinearModel",
    "NonlinearOCP",
    "OBEResult",
    "OptionError",
    "OuterMRPI",
    "ParameterAffineModel",
    "Plan",
    "PointEstimator",
    "Polytope",
    "PrestabilizedLipschitzTube",
    "ProjectedLMS",
    "QuadraticCost",
    "RLSPointEstimator",
    "RLSRadiusEstimator",
    "RLSUpdate",
    "ReachableSetTube",
    "RigidTube",
    "RobMPCError",
    "RobMPCWarning",
    "RobustSLMPC",
    "RobustSLSettings",
    "RotatedSecondOrderCone",
    "SQPReport",
    "SQPSettings",
    "SecondOrderCone",
    "SetError",
    "SetMembershipEstimator",
    "Settings",
    "SoftConstraints",
    "Solution",
    "SolveError",
    "Solver",
    "SolverFailureWarning",
    "StageModel",
    "Status",
    "SuccessiveLinearizationMPC",
    "SupportSet",
    "TerminalCertificate",
    "TerminalDesign",
    "TerminalIngredients",
    "TighteningError",
    "Trajectory",
    "Transcription",
    "Tube",
    "TubeDesign",
    "TubeMPC",
    "UniformDisturbance",
    "ValidationError",
    "VertexDisturbance",
    "Violations",
    "VolumeEstimate",
    "ZeroDisturbance",
    "available_solvers",
    "backend_capabilities",
    "benchmarking",
    "certify_terminal",
    "check_nonempty",
    "closed_loop_cost",
    "contraction_metric",
    "disturbance_bound",
    "disturbance_bound_P",
    "dlqr",
    "dual_norm",
    "exceptions",
    "feasible_region",
    "feasible_volume",
    "is_feasible",
    "is_stabilizable",
    "jacobian_polytope",
    "linearization_error_bound",
    "lipschitz_constant",
    "lipschitz_horizon_bounds",
    "lipschitz_max_horizon",
    "lipschitz_terminal_condition",
    "lqr_terminal_ingredients",
    "margin_table",
    "max_positively_invariant",
    "max_robust_positively_invariant",
    "min_volume_weight",
    "monte_carlo",
    "mrpi_outer",
    "obe_fusion_update",
    "obe_strip_update",
    "obe_update",
    "project_onto_ellipsoid",
    "rk4_step",
    "shifted_geometric_mean",
    "simulate",
    "solve",
    "solve_time_stats",
    "strip_update_nested",
    "studies",
    "sweep",
    "systems",
    "terminal_level",
    "terminal_norm_lipschitz",
    "tightening_margins",
    "to_cvxpy",
    "transcribe",
]
