r"""The filter QP of a linear plant: a tightened tube OCP with the proposal distance as cost.

The tightened OCP of :class:`robmpc.TubeMPC` (rigid tube, ``z_0`` free, ``x - z_0 \in Z``) or of
:class:`robmpc.ConstraintTighteningMPC` (reachable-set tube, ``z_0 = x``) is transcribed as
usual (:func:`robmpc.transcription.transcribe`): with the decision vector ``y``,
``X = T y + T_p x + t`` and ``U = T_u y``. The first applied input of the tube law is affine
in ``y`` and the measured state,

.. math::

    u_0 = v_0 - K (x - z_0) = a\, y + b_x x + b_0, \qquad
    a = T_{u,0} + K T_0,\quad b_x = K (T_{p,0} - I),\quad b_0 = K t_0 ,

(index 0: the rows of stage 0), so the proposal distance :math:`\|u_0 - u_L\|_R^2` is the QP
objective :math:`\tfrac12 y^\top (2 a^\top R a) y + (2 a^\top R (b_x x + b_0 - u_L))^\top y`
plus a constant (docs/theory.md §11.1). The constraint rows are those of the tube OCP; only
``q`` (the proposal and the state) and ``l, u`` (the state) change per step. The Hessian has
rank ``nu``: the rest of the plan is any feasible continuation.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from robmpc.exceptions import ValidationError
from robmpc.ocp import OCP
from robmpc.programs import QP
from robmpc.transcription import Transcription, transcribe

__all__ = ["LinearFilterQP"]

FloatArray = NDArray[np.float64]


class LinearFilterQP:
    r"""The filter QP of a tightened linear tube OCP (module docstring).

    Parameters
    ----------
    ocp : OCP
        The tightened OCP of a linear tube controller (``controller.ocp``), hard constraints.
    K : (nu, nx) ndarray
        The tube gain (``u = v - K (x - z)``).
    weight : (nu, nu) ndarray
        ``R`` of the proposal distance, symmetric positive definite.
    form : {"sparse", "condensed"}
        Transcription.

    Attributes
    ----------
    transcription : Transcription
    qp : robmpc.QP
        The program at ``x = 0``, ``u_L = 0``.
    a : scipy.sparse.csr_matrix (nu, n)
    b_x : (nu, nx) ndarray
    b_0 : (nu,) ndarray
    """

    def __init__(self, ocp: OCP, K: FloatArray, weight: FloatArray, form: str) -> None:
        if ocp.soft_state is not None:
            raise ValidationError(
                "ocp: a safety filter needs hard state constraints (soft_state=None); a "
                "softened constraint may be violated, which is what the filter is to prevent"
            )
        nx, nu = ocp.nx, ocp.nu
        tr: Transcription = transcribe(ocp, form)  # type: ignore[arg-type]
        n = tr.n
        Ks = sp.csr_matrix(K)
        a_core = tr.T_u[:nu] + Ks @ tr.T[:nx]  # (nu, n_core)
        a = sp.hstack([a_core, sp.csr_matrix((nu, n - a_core.shape[1]))], format="csr")
        self.transcription = tr
        self.weight = weight
        self.a = a
        self.b_x = np.asarray(K @ (tr.T_p[:nx].toarray() - np.eye(nx)), dtype=float)
        self.b_0 = np.asarray(K @ tr.t[:nx], dtype=float)
        self._aTR2 = np.asarray((2.0 * (a.T @ sp.csr_matrix(weight))).toarray(), dtype=float)
        P = (2.0 * (a.T @ sp.csr_matrix(weight) @ a)).tocsc()
        P = 0.5 * (P + P.T)
        P.sort_indices()
        self.P = sp.csc_matrix(P)
        _, l, u = tr.vectors(np.zeros(nx))
        self.qp = QP(self.P, np.zeros(n), tr.A, l, u, check_convexity=False)

    @property
    def n(self) -> int:
        """Number of decision variables."""
        return int(self.P.shape[0])

    def first_input_offset(self, x: FloatArray) -> FloatArray:
        """``b_x x + b_0``: the part of ``u_0`` that does not depend on the decision vector."""
        return np.asarray(self.b_x @ x + self.b_0, dtype=float)

    def vectors(self, x: FloatArray, u_L: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """``(q, l, u)`` for the measured state ``x`` and the proposal ``u_L``."""
        _, lo, up = self.transcription.vectors(x, check=False)
        q = self._aTR2 @ (self.first_input_offset(x) - u_L)
        return np.asarray(q, dtype=float), lo, up

    def first_input(self, y: FloatArray, x: FloatArray) -> FloatArray:
        """``u_0 = a y + b_x x + b_0`` at the decision vector ``y``."""
        return np.asarray(self.a @ y + self.first_input_offset(x), dtype=float)

    def unpack(self, y: FloatArray, x: FloatArray) -> tuple[FloatArray, FloatArray, Any]:
        """Plan states, inputs and slacks (:meth:`Transcription.unpack`)."""
        return self.transcription.unpack(y, x)
