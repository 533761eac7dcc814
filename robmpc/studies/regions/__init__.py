"""Feasible regions of MPC controllers: the initial states from which their problem is feasible.

Every linear robmpc controller transcribes its (tightened) OCP into a QP whose constraints are
affine in the measured state ``x`` (:mod:`robmpc.transcription`):

.. math:: l_0 + L_x x \\le A z \\le u_0 + L_x x ,

so the feasible region is the projection onto ``x`` of the polyhedron

.. math:: \\mathcal P = \\{(x, z) : l_0 \\le A z - L_x x \\le u_0\\},
   \\qquad \\mathcal X_N = \\{x : \\exists z,\\ (x, z) \\in \\mathcal P\\}.

It is convex. Two independent ways to compute it in a 2-D plane ``x = c + S y``
(``S`` (nx, 2); the whole state space when ``nx = 2``):

``method="projection"`` (exact, :mod:`~robmpc.studies.regions.projection`)
    Support LPs over ``(y, z)`` and the convex-hull method of projection; the inner and outer
    polygons bound the true area (``area_bounds``).

``method="rays"`` (:mod:`~robmpc.studies.regions.rays`)
    Bisection along rays from an interior point, each test a feasibility problem solved by a
    backend of :mod:`robmpc.backends` (or the controller's own ``step``). The polygon through
    the boundary points is inside the region, so its area is a lower bound; the remaining
    error is reported as ``error_bound``. With ``area_tol=`` the rays are refined adaptively
    until the proven error (inner and outer polygons that also count the radial brackets, for
    a convex region: docs/theory.md §12) is at most that fraction of the area
    (:mod:`~robmpc.studies.regions.refine`).

Higher dimensions: :func:`feasible_region` on a 2-D slice (``plane=``), or
:func:`feasible_volume`, a Monte Carlo estimate of the volume fraction of a box (with its
standard error) (:mod:`~robmpc.studies.regions.feasibility`).

Modules: :mod:`~robmpc.studies.regions.feasibility` (the ``(x, z)`` constraint set, exact
tests, sampled volume), :mod:`~robmpc.studies.regions.projection`,
:mod:`~robmpc.studies.regions.rays`, :mod:`~robmpc.studies.regions.refine`,
:mod:`~robmpc.studies.regions.region` (the result and
:func:`feasible_region`).
"""

from robmpc._geometry import polygon_area
from robmpc.studies.regions.feasibility import (
    FeasibilitySet,
    VolumeEstimate,
    feasibility_set,
    feasible_volume,
    is_feasible,
)
from robmpc.studies.regions.rays import controller_feasibility
from robmpc.studies.regions.region import FeasibleRegion, feasible_region

__all__ = [
    "FeasibilitySet",
    "FeasibleRegion",
    "VolumeEstimate",
    "controller_feasibility",
    "feasibility_set",
    "feasible_region",
    "feasible_volume",
    "is_feasible",
    "polygon_area",
]
