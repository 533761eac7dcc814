r"""Linear tubes: rigid tube (Mayne, Seron, Raković 2005) and reachable-set tightening
(Chisci, Rossiter, Zappa 2001). Margins from support functions only; see
:mod:`robmpc.tubes` for the margin convention.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from robmpc._validation import as_matrix, as_square
from robmpc.exceptions import ValidationError
from robmpc.sets import Polytope, mrpi_outer
from robmpc.tubes.base import (
    FloatArray,
    _as_gain,
    _as_support_set,
    _check_horizon,
    _matrix_powers,
    _rows,
    _support_rows,
    _TubeBase,
)

__all__ = [
    "ReachableSetTube",
    "RigidTube",
]


class RigidTube(_TubeBase):
    r"""Rigid (constant) tube of tube MPC with an RPI set :math:`Z`.

    Mayne, Seron, Raković, "Robust model predictive control of constrained linear systems with
    bounded disturbances", *Automatica* 41(2):219–224, 2005. With the error
    :math:`e = x - z` of :math:`x^+ = A x + B u + w`, :math:`w \in W`, and the tube law
    :math:`u = v - K (x - z)`, the error obeys :math:`e^+ = A_K e + w`, :math:`A_K = A - B K`.
    If :math:`Z` is robust positively invariant (:math:`A_K Z \oplus W \subseteq Z`) and
    :math:`x_0 - z_0 \in Z`, then :math:`x_k \in z_k \oplus Z` for all :math:`k`, so

    .. math::

        m^x_{k,j} = h_Z(F_j^T)\ (k = 0..N), \qquad
        m^u_{k,j} = h_{-KZ}(G_j^T) = h_Z(-K^T G_j^T)\ (k = 0..N-1).

    (docs/theory.md §2.1 writes :math:`u = v + K e` and :math:`h_Z(K^T G_j)`; with robmpc's sign the
    direction is :math:`-K^T G_j`, which is the same number for symmetric :math:`Z`.)
    The initial nominal state :math:`z_0` is a decision variable with :math:`x_0 \in z_0 \oplus Z`.

    By default :math:`Z = (1-\alpha)^{-1} \bigoplus_{i<s} A_K^i W` from
    :func:`robmpc.mrpi_outer` (Raković, Kerrigan, Kouramas, Mayne, IEEE TAC 50(3), 2005), whose
    support function is :math:`(1-\alpha)^{-1}\sum_{i<s} h_W((A_K^i)^T d)`.

    Parameters
    ----------
    A_K : array_like, shape (nx, nx)
        Closed-loop matrix ``A - B K`` (Schur).
    K : array_like, shape (nu, nx) or None
        Tube feedback gain (``u = v - K (x - z)``); None: no input tightening.
    W : Polytope or array of vertices (k, nw)
        Disturbance set: the error obeys :math:`e^+ = A_K e + E w`, :math:`w \in W`.
    eps : float
        Accuracy of the mRPI outer approximation (``mrpi_outer(A_K, W, eps, E=E)``).
    max_s : int
        Iteration limit passed to ``mrpi_outer``.
    E : array_like, shape (nx, nw), optional
        Disturbance input matrix (default: the identity, ``W`` in state coordinates). A
        low-rank ``E`` (flat ``E W``) is handled by :func:`robmpc.mrpi_outer`.

    Attributes
    ----------
    Z : set
        The RPI set used (anything with ``support``).
    K, A_K, W, E :
        As given (``A_K``/``W``/``E`` are None when built by :meth:`from_set`).

    Notes
    -----
    ``input_parametrization = "feedback"``: margins apply to ``v_k``, real input
    ``u_k = v_k - K (x_k - z_k)``.
    """

    input_parametrization = "feedback"

    def __init__(
        self,
        A_K: ArrayLike,
        K: ArrayLike | None,
        W: Any,
        eps: float = 5e-5,
        *,
        max_s: int = 200,
        E: ArrayLike | None = None,
    ) -> None:
        A = as_square("A_K", A_K)
        if not (eps > 0):
            raise ValidationError(f"eps must be > 0, got {eps!r}")
        if not isinstance(W, Polytope):
            if hasattr(W, "support"):
                raise ValidationError(
                    "W must be a robmpc.Polytope (or an array of vertices) to compute the mRPI "
                    f"outer approximation, got {type(W).__name__}; for other sets build Z "
                    "yourself and use RigidTube.from_set(Z, K)"
                )
            nw = A.shape[0] if E is None else np.shape(E)[-1]
            W = Polytope.from_vertices(as_matrix("W", W, (None, nw)))
        Z = mrpi_outer(A, W, eps=eps, max_s=max_s, E=E)
        self._init(Z, _as_gain(K, A.shape[0]), A, W, float(eps), A.shape[0])
        self.E = None if E is None else as_matrix("E", E, (A.shape[0], W.dim))

    def _init(
        self,
        Z: Any,
        K: FloatArray | None,
        A_K: FloatArray | None,
        W: Any,
        eps: float | None,
        nx: int | None,
    ) -> None:
        self.Z = Z
        self.K = K
        self.A_K = A_K
        self.W = W
        self.eps = eps
        self.nx = nx
        self.E = None

    @classmethod
    def from_set(cls, Z: Any, K: ArrayLike | None = None, *, nx: int | None = None) -> RigidTube:
        """Rigid tube from a given RPI set ``Z`` (anything with ``support``).

        ``nx`` is taken from ``Z.dim``, then ``K``, if not given.
        """
        Zset = _as_support_set("Z", Z)
        if nx is None:
            nx = getattr(Zset, "dim", None)
        Kmat = _as_gain(K, nx)
        if nx is None and Kmat is not None:
            nx = Kmat.shape[1]
        obj = cls.__new__(cls)
        obj._init(Zset, Kmat, None, None, None, nx)
        return obj

    def __repr__(self) -> str:
        return f"RigidTube(nx={self.nx}, Z={type(self.Z).__name__}, K={self.K is not None})"

    def state_margins(self, F: ArrayLike, horizon: int) -> FloatArray:
        """Constant margins ``h_Z(F_j^T)`` at stages ``0..N``; shape ``(N+1, m_x)``."""
        N = _check_horizon(horizon)
        F = _rows("F", F, self.nx)
        return np.tile(_support_rows("Z", self.Z, F), (N + 1, 1))

    def input_margins(self, G: ArrayLike, horizon: int) -> FloatArray:
        """Constant margins ``h_Z(-K^T G_j^T)`` at stages ``0..N-1``; shape ``(N, m_u)``."""
        N = _check_horizon(horizon)
        nu = self.K.shape[0] if self.K is not None else None
        G = _rows("G", G, nu)
        if self.K is None:
            return np.zeros((N, G.shape[0]))
        return np.tile(_support_rows("Z", self.Z, -G @ self.K), (N, 1))


class ReachableSetTube(_TubeBase):
    r"""Tightening with the exact reachable error sets (stage-dependent margins).

    Chisci, Rossiter, Zappa, "Systems with persistent disturbances: predictive control with
    restricted constraints", *Automatica* 37(7):1019–1028, 2001. With :math:`z_0 = x_0` and the
    tube law :math:`u = v - K (x - z)` the error at stage :math:`k` lies in

    .. math::

        \mathcal F_k = \bigoplus_{i=0}^{k-1} A_K^i W, \qquad \mathcal F_0 = \{0\},

    so the exact margins are support-function sums (no set algebra):

    .. math::

        m^x_{k,j} = \sum_{i<k} h_W((A_K^i)^T F_j^T), \qquad
        m^u_{k,j} = \sum_{i<k} h_W(-(K A_K^i)^T G_j^T).

    :math:`\mathcal F_k \subseteq \mathcal F_\infty \subseteq Z` for every RPI set containing
    the mRPI set, so these margins never exceed those of :class:`RigidTube`.

    Parameters
    ----------
    A_K : array_like, shape (nx, nx)
        Closed-loop matrix ``A - B K``.
    K : array_like, shape (nu, nx) or None
        Feedback gain of ``u = v - K (x - z)``; None: open loop (``u = v``, :math:`A_K = A`).
    W : set with ``support`` or array of vertices (k, nx)
        Disturbance set in state coordinates.

    Notes
    -----
    ``input_parametrization = "feedback"`` (``"open_loop"`` when ``K`` is None).
    """

    def __init__(self, A_K: ArrayLike, K: ArrayLike | None, W: Any) -> None:
        self.A_K = as_square("A_K", A_K)
        self.nx = self.A_K.shape[0]
        self.K = _as_gain(K, self.nx)
        self.W = _as_support_set("W", W)
        self.input_parametrization = "feedback" if self.K is not None else "open_loop"

    def __repr__(self) -> str:
        return f"ReachableSetTube(nx={self.nx}, K={self.K is not None})"

    def _cumulative(self, C: FloatArray, count: int) -> FloatArray:
        """``out[k, j] = sum_{i<k} h_W((C A_K^i)_j)`` for ``k = 0..count``."""
        m = C.shape[0]
        if m == 0:
            return np.zeros((count + 1, 0))
        powers = _matrix_powers(self.A_K, count)  # (count, nx, nx)
        D = np.einsum("jn,inm->ijm", C, powers).reshape(count * m, self.nx)
        vals = _support_rows("W", self.W, D).reshape(count, m)
        return np.vstack([np.zeros((1, m)), np.cumsum(vals, axis=0)])

    def state_margins(self, F: ArrayLike, horizon: int) -> FloatArray:
        """Margins ``sum_{i<k} h_W((A_K^i)^T F_j^T)``, ``k = 0..N``; shape ``(N+1, m_x)``."""
        N = _check_horizon(horizon)
        F = _rows("F", F, self.nx)
        return self._cumulative(F, N)

    def input_margins(self, G: ArrayLike, horizon: int) -> FloatArray:
        """Margins ``sum_{i<k} h_W(-(K A_K^i)^T G_j^T)``, ``k = 0..N-1``; shape ``(N, m_u)``."""
        N = _check_horizon(horizon)
        nu = self.K.shape[0] if self.K is not None else None
        G = _rows("G", G, nu)
        if self.K is None:
            return np.zeros((N, G.shape[0]))
        return self._cumulative(-G @ self.K, N)[:N]
