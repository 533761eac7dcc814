"""Set-based parameter estimation (issue 6, "Estimators").

The measurement model is ``y = G(x, u) theta + w`` with ``theta`` constant and ``w`` bounded
(a box: one strip per output; or an ellipsoid). The set estimators keep an ellipsoid that
contains ``theta`` whenever the bound holds; the point estimators only serve the cost.

Public names
------------
:func:`obe_strip_update`, :class:`OBEResult`
    Optimal bounding ellipsoid (Fogel & Huang 1982) of an ellipsoid intersected with one
    strip ``|y - phi^T theta| <= gamma``, with its weight and consistency flags
    (docs/theory.md §3.2).
:func:`obe_update`
    Raw OBE update with one strip or several strips in sequence (box noise, docs/theory.md
    §3.4a); returns the ellipsoid only.
:func:`obe_fusion_update`
    Outer ellipsoid of an ellipsoid intersected with ``{theta : y - Phi theta in E(0, R)}``
    (ellipsoidal noise, docs/theory.md §3.4b).
:func:`min_volume_weight`
    Closed-form minimum-volume weight ``q*`` of the Fogel-Huang strip update (§3.2).
:func:`strip_update_nested`
    Exact closed-form test whether a strip update is nested in the previous set (docs/theory.md
    §4.3): it never is when a strip boundary crosses the set, hence the reset rule below.
:class:`SetMembershipEstimator`, :class:`EstimatorUpdate`
    Ellipsoidal set membership with the nested acceptance rule (docs/theory.md §4.3; Guay,
    Adetola & DeHaan 2015, Algorithm 7.2.1), and the outcome of one update.
:class:`RLSRadiusEstimator`, :class:`RLSUpdate`
    RLS with the radius bound ``z_theta`` and nested ball resets (docs/theory.md §4.4; valid
    without disturbance), and the outcome of one update.
:class:`PointEstimator`
    Protocol of the point estimators for the cost: ``theta`` and ``update(G, y)``.
:class:`ProjectedLMS`, :class:`RLSPointEstimator`
    LMS projected onto the current parameter set (docs/theory.md §5.1), and plain RLS with
    optional forgetting: point estimates for the cost, kept separate from the robust set.
:func:`project_onto_ellipsoid`
    Exact Euclidean projection of a point onto an ellipsoid (secular equation).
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
