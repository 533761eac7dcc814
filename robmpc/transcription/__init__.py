"""Transcriptions of an optimal control problem into the QP of the backend layer.

* :mod:`~robmpc.transcription.linear`: :func:`transcribe`, the QP of a linear
  :class:`robmpc.OCP` (sparse multiple shooting or condensed single shooting), returned as a
  :class:`Transcription` with the affine maps of its state- and reference-dependent vectors;
  :func:`merge_opposite_rows` (two-sided rows from opposite row pairs).
* :mod:`~robmpc.transcription.linearized`: :class:`LinearizedQP`, the QP of a nonlinear OCP
  linearized along a trajectory (successive linearization), with one fixed sparsity pattern
  (:class:`PatternBuilder`) whose values are updated in place.
* :mod:`~robmpc.transcription.condensed`: :class:`CondensedLinearizedQP`, the same QP with the
  states eliminated.
* :mod:`~robmpc.transcription.cvxpy_export`: :func:`to_cvxpy`, the same problem as a
  parametrized cvxpy Problem (:class:`CvxpyOCP`).

The package only needs the OCP for type hints (duck-typed), so :mod:`robmpc.ocp` may import it.
"""

from robmpc.transcription.condensed import CondensedLinearizedQP
from robmpc.transcription.cvxpy_export import CvxpyOCP, to_cvxpy
from robmpc.transcription.linear import Transcription, merge_opposite_rows, transcribe
from robmpc.transcription.linearized import LinearizedQP, PatternBuilder

__all__ = [
    "CondensedLinearizedQP",
    "CvxpyOCP",
    "LinearizedQP",
    "PatternBuilder",
    "Transcription",
    "merge_opposite_rows",
    "to_cvxpy",
    "transcribe",
]
