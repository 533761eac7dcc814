r"""Discrete-time LQR.

Sign convention (used throughout robmpc): the feedback is :math:`u = -K x`, as in
:func:`scipy.linalg.solve_discrete_are` and python-control's ``dlqr``. The closed loop is
:math:`x^+ = (A - B K) x`.

Public names
------------
:func:`dlqr`
    Infinite-horizon LQR with optional cross weight: gain ``K``, stabilizing DARE solution
    ``P`` (the cost-to-go :math:`x^T P x`) and the closed-loop poles ``eig(A - B K)``.
:func:`is_stabilizable`
    The PBH test: :math:`\operatorname{rank}[A - \lambda I,\ B] = n` for every eigenvalue
    :math:`|\lambda| \ge 1` of ``A``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike, NDArray

from robmpc._validation import as_matrix, as_square, check_pd, check_psd
from robmpc.exceptions import DimensionError, ModelError

__all__ = ["dlqr", "is_stabilizable"]

FloatArray = NDArray[np.float64]


def is_stabilizable(A: ArrayLike, B: ArrayLike, tol: float = 1e-9) -> bool:
    r"""PBH test: (A, B) is stabilizable iff :math:`\operatorname{rank}[A - \lambda I,\ B] = n`
    for every eigenvalue :math:`|\lambda| \ge 1` of A."""
    Am = as_square("A", A)
    n = Am.shape[0]
    Bm = as_matrix("B", B, (n, 1) if np.ndim(B) == 1 else (n, None))
    scale = max(1.0, float(np.linalg.norm(np.hstack([Am, Bm]), 2)))
    for lam in np.linalg.eigvals(Am):
        if abs(lam) >= 1.0 - tol:
            M = np.hstack([Am - lam * np.eye(n), Bm.astype(complex)])
            s = np.linalg.svd(M, compute_uv=False)
            if s[-1] <= tol * scale:
                return False
    return True


def dlqr(
    A: ArrayLike,
    B: ArrayLike,
    Q: ArrayLike,
    R: ArrayLike,
    S: ArrayLike | None = None,
) -> tuple[FloatArray, FloatArray, NDArray[Any]]:
    r"""Infinite-horizon discrete-time LQR.

    Minimizes :math:`\sum_k x_k^T Q x_k + u_k^T R u_k + 2 x_k^T S u_k` subject to
    :math:`x_{k+1} = A x_k + B u_k`. ``P`` solves the discrete algebraic Riccati equation

    .. math::

        P = A^T P A - (A^T P B + S)(R + B^T P B)^{-1}(B^T P A + S^T) + Q,

    and the optimal feedback is :math:`u = -K x` with
    :math:`K = (R + B^T P B)^{-1}(B^T P A + S^T)`.

    Parameters
    ----------
    A : array_like, shape (nx, nx)
    B : array_like, shape (nx, nu)
    Q : array_like, shape (nx, nx), symmetric positive semidefinite (a scalar if nx = 1)
    R : array_like, shape (nu, nu), symmetric positive definite (a scalar, 0-d or one-element
        array if nu = 1, as python-control's ``dlqr`` accepts)
    S : array_like, shape (nx, nu), optional
        Cross weight; ``[[Q, S], [S^T, R]]`` must be positive semidefinite.

    Returns
    -------
    K : ndarray, shape (nu, nx)
        Gain, ``u = -K x``.
    P : ndarray, shape (nx, nx)
        Stabilizing solution of the DARE (the cost-to-go is :math:`x^T P x`).
    poles : ndarray, shape (nx,)
        Closed-loop eigenvalues, ``eig(A - B K)``.

    Raises
    ------
    DimensionError
        On shape mismatches or NaN/inf.
    ValidationError
        If Q is not PSD or R not PD (or the joint weight with S is not PSD).
    ModelError
        If (A, B) is not stabilizable, or no stabilizing solution exists (e.g. an unstable
        mode on the unit circle that Q does not observe).
    """
    Am = as_square("A", A)
    nx = Am.shape[0]
    Bm = as_matrix("B", B, (nx, 1) if np.ndim(B) == 1 else (nx, None))
    nu = Bm.shape[1]
    Qm = check_psd("Q", as_square("Q", Q, nx))
    Rm = check_pd("R", as_square("R", R, nu))
    if S is None:
        Sm = np.zeros((nx, nu))
    else:
        Sm = as_matrix("S", S, (nx, 1) if np.ndim(S) == 1 else (nx, nu))
        check_psd("[[Q, S], [S^T, R]]", np.block([[Qm, Sm], [Sm.T, Rm]]))
    if not is_stabilizable(Am, Bm):
        raise ModelError(
            "(A, B) is not stabilizable: an eigenvalue of A with |lambda| >= 1 is "
            "not controllable from B, so no stabilizing LQR gain exists"
        )
    try:
        P = scipy.linalg.solve_discrete_are(Am, Bm, Qm, Rm, s=None if S is None else Sm)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ModelError(
            f"the discrete Riccati equation has no stabilizing solution ({exc}); "
            "check that (Q, A) has no unobservable modes on the unit circle"
        ) from exc
    if not np.all(np.isfinite(P)):
        raise ModelError("the discrete Riccati equation returned NaN or inf")
    P = 0.5 * (P + P.T)
    K = np.linalg.solve(Rm + Bm.T @ P @ Bm, Bm.T @ P @ Am + Sm.T)
    poles = np.linalg.eigvals(Am - Bm @ K)
    if np.max(np.abs(poles)) >= 1.0:
        raise ModelError(
            f"the LQR closed loop is not stable (spectral radius "
            f"{np.max(np.abs(poles)):.6g}); (Q, A) may be undetectable"
        )
    if K.shape != (nu, nx):  # pragma: no cover - defensive
        raise DimensionError(f"internal error: K has shape {K.shape}")
    return np.asarray(K, dtype=float), P, poles
