"""Convex programs handed to the solver backends: :class:`QP`, :class:`SOCP` and :class:`Layout`.

A QP is

.. math::

    \\min_x \\tfrac12 x^\\top P x + q^\\top x \\quad \\text{s.t.} \\quad l \\le A x \\le u,

with rows ``l_i = u_i`` being equalities and ``l_i = -inf`` / ``u_i = +inf`` one-sided or free
rows. An SOCP adds second-order-cone blocks

.. math::

    \\| G_{1:} x + g_{1:} \\|_2 \\le G_0 x + g_0 .

Matrices are stored as ``scipy.sparse`` CSC with sorted indices; ``P`` is stored *full
symmetric* (both triangles). The CSC data arrays ``program.P.data`` and ``program.A.data`` define
the order of the raw value updates ``Px`` / ``Ax`` accepted by :class:`robmpc.Solver`. Explicit
zeros of sparse input are kept, so a sparsity pattern (e.g. of Jacobians that are zero at the
linearization point) survives construction.

Public names
------------
* :mod:`~robmpc.programs.qp`: :class:`QP`, :class:`SOCP`, and :class:`ConeValuesSOCP` (the
  program of a solve whose cone values were updated, built on first access).
* :mod:`~robmpc.programs.cones`: the cone blocks :class:`SecondOrderCone` and
  :class:`RotatedSecondOrderCone`, and :func:`cones_with_values` (the same patterns with new
  values).
* :mod:`~robmpc.programs.layout`: :class:`Layout` (names for blocks of the decision vector).
* :mod:`~robmpc.programs.matrices`: :func:`as_csc` (checked CSC conversion) and
  :func:`check_psd_sparse` (the PSD test of ``P``).
"""

from robmpc.programs.cones import RotatedSecondOrderCone, SecondOrderCone, cones_with_values
from robmpc.programs.layout import Layout
from robmpc.programs.matrices import as_csc, check_psd_sparse
from robmpc.programs.qp import QP, SOCP, ConeValuesSOCP

# the names robmpc.backends imported before they were public
_as_csc = as_csc
_ConeValuesSOCP = ConeValuesSOCP

__all__ = [
    "QP",
    "SOCP",
    "ConeValuesSOCP",
    "Layout",
    "RotatedSecondOrderCone",
    "SecondOrderCone",
    "as_csc",
    "check_psd_sparse",
    "cones_with_values",
]
