"""Set-based parameter estimation (issue 6, "Estimators").

- :func:`obe_update`, :func:`obe_strip_update`, :func:`obe_fusion_update`: optimal bounding
  ellipsoid updates (Fogel & Huang 1982; docs/theory.md §3.2, 3.4).
- :class:`SetMembershipEstimator`: ellipsoidal set membership with the nested acceptance rule
  (docs/theory.md §4.3; Guay, Adetola & DeHaan 2015, Algorithm 7.2.1).
- :class:`RLSRadiusEstimator`: RLS with the radius bound ``z_theta`` and nested ball resets
  (docs/theory.md §4.4).
- :class:`ProjectedLMS`, :class:`RLSPointEstimator`, :func:`project_onto_ellipsoid`: point
  estimates for the cost, kept separate from the robust set.
"""

from robmpc.estimation.obe import (
    OBEResult,
    min_volume_weight,
    obe_fusion_update,
    obe_strip_update,
    obe_update,
    strip_update_nested,
)
from robmpc.estimation.projection import PointEstimator, ProjectedLMS, project_onto_ellipsoid
from robmpc.estimation.rls import RLSPointEstimator, RLSRadiusEstimator, RLSUpdate
from robmpc.estimation.setmembership import EstimatorUpdate, SetMembershipEstimator

__all__ = [
    "EstimatorUpdate",
    "OBEResult",
    "PointEstimator",
    "ProjectedLMS",
    "RLSPointEstimator",
    "RLSRadiusEstimator",
    "RLSUpdate",
    "SetMembershipEstimator",
    "min_volume_weight",
    "obe_fusion_update",
    "obe_strip_update",
    "obe_update",
    "project_onto_ellipsoid",
    "strip_update_nested",
]
