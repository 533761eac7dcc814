"""Convex sets for robust MPC: polytopes, ellipsoids and invariant sets.

Every set implements the :class:`ConvexSet` protocol (``dim``, ``support``, ``contains``,
``affine_map``, ``is_empty``, ``plot``); the support function is what tightening uses.

Public names
------------
:class:`ConvexSet`
    The protocol every set implements.
:class:`Polytope`, :class:`Ellipsoid`
    H-/V-polytopes and ellipsoids ``{x : (x - c)^T P^{-1} (x - c) <= 1}``.
:func:`mrpi_outer`, :class:`OuterMRPI`
    Outer approximation of the minimal robust positively invariant set (Rakovic, Kerrigan,
    Kouramas, Mayne 2005).
:func:`max_positively_invariant`, :func:`max_robust_positively_invariant`
    Maximal (robust) positively invariant sets inside constraints (Gilbert & Tan 1991).
"""

from robmpc.sets.base import ConvexSet
from robmpc.sets.ellipsoid import Ellipsoid
from robmpc.sets.invariant import (
    OuterMRPI,
    max_positively_invariant,
    max_robust_positively_invariant,
    mrpi_outer,
)
from robmpc.sets.polytope import Polytope

__all__ = [
    "ConvexSet",
    "Ellipsoid",
    "OuterMRPI",
    "Polytope",
    "max_positively_invariant",
    "max_robust_positively_invariant",
    "mrpi_outer",
]
