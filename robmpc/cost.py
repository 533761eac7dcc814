"""Quadratic stage and terminal costs of the MPC problems (linear and nonlinear).

The cost of a predicted trajectory ``x_0..x_N``, ``u_0..u_{N-1}`` with references
``r_0..r_N`` (states) and ``s_0..s_{N-1}`` (inputs) is

.. math::

    J = \\sum_{k=0}^{N-1} \\begin{bmatrix} x_k - r_k \\\\ u_k - s_k \\end{bmatrix}^\\top
        \\begin{bmatrix} Q & S \\\\ S^\\top & R \\end{bmatrix}
        \\begin{bmatrix} x_k - r_k \\\\ u_k - s_k \\end{bmatrix}
        + (x_N - r_N)^\\top P (x_N - r_N).

No factor 1/2: with ``P`` the solution of the discrete algebraic Riccati equation (``dlqr``),
``x^T P x`` is the infinite-horizon LQR cost-to-go of the same stage cost.

Public names: :class:`QuadraticCost` and :func:`riccati_terminal_weight` (the LQR gain and
cost-to-go used as the default terminal weight).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc._validation import as_matrix, as_square, check_pd, check_psd, check_symmetric
from robmpc.exceptions import ValidationError
from robmpc.lqr import dlqr

__all__ = ["QuadraticCost", "riccati_terminal_weight"]

FloatArray = NDArray[np.float64]


def riccati_terminal_weight(
    A: ArrayLike, B: ArrayLike, Q: ArrayLike, R: ArrayLike, S: ArrayLike | None = None
) -> tuple[FloatArray, FloatArray]:
    """LQR gain and cost-to-go ``(K, P)`` with ``u = -K x`` (:func:`robmpc.lqr.dlqr`).

    ``P = A^T P A - (A^T P B + S)(R + B^T P B)^{-1}(B^T P A + S^T) + Q``,
    ``K = (R + B^T P B)^{-1}(B^T P A + S^T)``.
    """
    try:
        K, P, _ = dlqr(A, B, Q, R, S)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ValidationError(
            "cannot compute the LQR terminal weight (is (A, B) stabilizable and (Q, A) "
            f"detectable?): {exc}; pass the terminal weight P explicitly"
        ) from exc
    return np.asarray(K, dtype=float), np.asarray(P, dtype=float)


@dataclass(frozen=True, eq=False)
class QuadraticCost:
    """Quadratic tracking cost (see the module docstring for the formula).

    Parameters
    ----------
    Q : (nx, nx) array_like
        State weight, symmetric positive semidefinite.
    R : (nu, nu) array_like
        Input weight, symmetric positive definite. A scalar (or 0-d / one-element array) is the
        ``(1, 1)`` weight of a single input, as in python-control's ``dlqr``; likewise ``Q``
        for a single state.
    P : (nx, nx) array_like, optional
        Terminal weight, symmetric PSD. ``None`` (default): the LQR cost-to-go of ``(Q, R, S)``
        for the model, filled in by :class:`robmpc.OCP`.
    S : (nx, nu) array_like, optional
        Cross weight; ``[[Q, S], [S^T, R]]`` must be PSD.
    """

    Q: FloatArray
    R: FloatArray
    P: FloatArray | None = None
    S: FloatArray | None = None
    nx: int = field(init=False)
    nu: int = field(init=False)

    def __post_init__(self) -> None:
        Q = check_psd("Q", as_square("Q", self.Q))
        R = check_pd("R", as_square("R", self.R))
        nx, nu = Q.shape[0], R.shape[0]
        P = None if self.P is None else check_psd("P", as_square("P", self.P, nx))
        S = None if self.S is None else as_matrix("S", self.S, (nx, nu))
        if S is not None:
            big = check_symmetric("[[Q, S], [S^T, R]]", np.block([[Q, S], [S.T, R]]))
            check_psd("[[Q, S], [S^T, R]]", big)
        object.__setattr__(self, "Q", Q)
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "P", P)
        object.__setattr__(self, "S", S)
        object.__setattr__(self, "nx", nx)
        object.__setattr__(self, "nu", nu)
        for arr in (Q, R, P, S):
            if arr is not None:
                arr.setflags(write=False)

    def with_terminal_weight(self, P: ArrayLike) -> QuadraticCost:
        """Return a copy with terminal weight ``P``."""
        return QuadraticCost(self.Q, self.R, np.asarray(P, dtype=float), self.S)

    def stage(self, x: ArrayLike, u: ArrayLike) -> FloatArray:
        """Stage costs ``[x;u]^T [[Q,S],[S^T,R]] [x;u]`` of rows of ``x`` (k, nx), ``u`` (k, nu)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        u = np.atleast_2d(np.asarray(u, dtype=float))
        val = np.einsum("ki,ij,kj->k", x, self.Q, x) + np.einsum("ki,ij,kj->k", u, self.R, u)
        if self.S is not None:
            val = val + 2.0 * np.einsum("ki,ij,kj->k", x, self.S, u)
        return np.asarray(val, dtype=float)

    def terminal(self, x: ArrayLike) -> float:
        """Terminal cost ``x^T P x`` (``P`` must have been resolved)."""
        if self.P is None:
            raise ValidationError("the terminal weight P is not set; build the OCP first")
        xv = np.asarray(x, dtype=float)
        return float(xv @ self.P @ xv)

    def trajectory_cost(
        self,
        states: ArrayLike,
        inputs: ArrayLike,
        state_reference: ArrayLike | None = None,
        input_reference: ArrayLike | None = None,
    ) -> float:
        """Cost ``J`` of a trajectory ``states`` (N+1, nx), ``inputs`` (N, nu) (module formula)."""
        X = np.asarray(states, dtype=float)
        U = np.asarray(inputs, dtype=float)
        if state_reference is not None:
            X = X - np.asarray(state_reference, dtype=float)
        if input_reference is not None:
            U = U - np.asarray(input_reference, dtype=float)
        N = U.shape[0]
        total = float(np.sum(self.stage(X[:N], U))) if N else 0.0
        return total + self.terminal(X[N])
