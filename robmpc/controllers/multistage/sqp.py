r"""Gauss-Newton SQP over a scenario tree (docs/theory.md §8.3).

All edges of the tree are linearized in one batch at the iterate
:math:`\bar y = (\bar x_n, \bar u_n)_n`, the values go into the fixed pattern of the tree QP
(:class:`~robmpc.controllers.multistage.transcription.TreeQP`), and the QP's solution
:math:`y_{QP}` gives the step :math:`d = y_{QP} - \bar y`. The globalization is that of
:func:`robmpc.controllers.sqp.iteration.sqp_iterate` (docs/theory.md §6.4): backtracking on the
l1 merit :math:`\phi_\nu(y) = J(y) + \sum_i \nu_i v_i(y)` with one penalty per row,
:math:`\nu_i \ge \kappa |\lambda_i|`
(:func:`robmpc.controllers.sqp.globalization.update_penalties`),
and the Armijo test :math:`\phi(\bar y + t d) \le \phi(\bar y) + \eta t D` with
:math:`D = \nabla J^\top d - \sum_i \nu_i v_i(\bar y)`. The iteration stops when
:math:`\|d\|_\infty \le` ``step_tol`` with violation below ``feasibility_tol``.

:func:`sqp_iterate` itself is not reused: it works on one trajectory ``(N+1, nx)``,
``(N, nu)`` through :class:`robmpc.transcription.LinearizedQP`, while the tree has one state
per node and one input per inner node. Not carried over: the variable scaling, the
elastic mode (an infeasible linearization ends the step with the QP's status, and the
controller falls back) and the contraction-rate stop.

Public names: :class:`TreeSQPResult`, :func:`tree_sqp`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robmpc.controllers.multistage.dynamics import EdgeDynamics
from robmpc.controllers.multistage.transcription import TreeQP
from robmpc.controllers.sqp import SQPSettings
from robmpc.controllers.sqp.globalization import update_penalties
from robmpc.exceptions import ModelError
from robmpc.status import Status

__all__ = ["TreeSQPResult", "tree_sqp"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class TreeSQPResult:
    """What :func:`tree_sqp` returns.

    Attributes
    ----------
    status : Status
    X, U : ndarray
        Node states ``(n_nodes, nx)`` and inner-node inputs ``(n_inner, nu)`` of the last
        iterate.
    iterations : int
        QPs solved.
    qp_iterations : int
        Solver iterations summed over the QPs.
    step_norms : tuple of float
    violation : float
        l1 violation of the nonlinear problem at the end.
    penalty : (m,) ndarray
    solution : robmpc.Solution or None
        The last QP's solution.
    solve_time : float
        Solver time summed over the QPs (s).
    message : str
    """

    status: Status
    X: FloatArray
    U: FloatArray
    iterations: int
    qp_iterations: int
    step_norms: tuple[float, ...]
    violation: float
    penalty: FloatArray
    solution: Any
    solve_time: float
    message: str


def violations(
    tq: TreeQP, dyn: EdgeDynamics, y: FloatArray, x0: FloatArray, F: FloatArray | None = None
) -> FloatArray | None:
    """Violation of every QP row at ``y`` for the nonlinear tree (None when F fails)."""
    X, U = tq.unpack(y)
    par = tq.parent[1:]
    if F is None:
        try:
            F = dyn.values(X[par], U[par])
        except ModelError:
            return None
    v = np.concatenate(
        [np.abs(X[0] - x0), np.abs(X[1:] - F).reshape(-1), tq.inequality_violation(y)]
    )
    return v if np.all(np.isfinite(v)) else None


def tree_sqp(
    tq: TreeQP,
    solver: Any,
    dyn: EdgeDynamics,
    settings: SQPSettings,
    x0: FloatArray,
    q: FloatArray,
    X: FloatArray,
    U: FloatArray,
    *,
    penalty: FloatArray | float = 0.0,
    max_iterations: int | None = None,
    warm_start: bool = True,
) -> TreeSQPResult:
    """SQP on the tree from the guess ``(X, U)`` (module docstring).

    Parameters
    ----------
    tq : TreeQP
    solver : robmpc.Solver
        Set up on ``tq.program``; values are updated in place.
    dyn : EdgeDynamics
    settings : SQPSettings
    x0 : (nx,) ndarray
    q : (n,) ndarray
        Linear cost term (references).
    X, U : ndarray
        Guess ``(n_nodes, nx)``, ``(n_inner, nu)``.
    penalty : float or (m,) ndarray
        Starting merit penalties.
    max_iterations : int, optional
        Override of ``settings.max_iterations`` (1 for a real-time iteration).
    warm_start : bool
        Warm-start each QP from the previous solution.

    Returns
    -------
    TreeSQPResult
    """
    st = settings
    limit = st.max_iterations if max_iterations is None else int(max_iterations)
    X = np.array(X, dtype=float)
    X[0] = x0
    y = tq.pack(X, U)
    par = tq.parent[1:]
    nu = np.zeros(tq.m) + penalty
    monotone = st.penalty_update == "monotone"
    norms: list[float] = []
    status, message = Status.MAX_ITER, f"iteration limit {limit} reached"
    sol: Any = None
    qp_its = 0
    t_solve = 0.0
    h = math.nan
    lin: tuple[FloatArray, FloatArray, FloatArray, FloatArray] | None = None
    it = 0
    stalled = 0  # consecutive tiny steps that leave the violation above feasibility_tol
    for it in range(limit):
        if it == st.max_iterations // 2:
            monotone = True
        Xc, Uc = tq.unpack(y)
        try:
            if lin is None:
                lin = dyn.linearize(Xc[par], Uc[par])
        except ModelError as exc:
            status, message = Status.NUMERICAL_ERROR, f"model evaluation failed: {exc}"
            break
        A, B, c, Fv = lin
        lo, up = tq.bounds(x0, c)
        sol = solver.solve(q=q, l=lo, u=up, Ax=tq.matrix_values(A, B), warm_start=warm_start)
        qp_its += int(sol.iterations or 0)
        st_ = sol.solve_time
        t_solve += float(st_) if st_ is not None and math.isfinite(st_) else 0.0
        if not sol.status.is_success or sol.x is None:
            status, message = sol.status, f"QP {it + 1} ended with status {sol.status.value}"
            break
        d = np.asarray(sol.x) - y
        dn = float(np.abs(d).max()) if d.size else 0.0
        norms.append(dn)
        lam = None if sol.y is None else np.asarray(sol.y)
        if dn <= st.step_tol:
            y = y + d
            lin = None
            v = violations(tq, dyn, y, x0)
            h = math.inf if v is None else float(v.sum())
            if h <= st.feasibility_tol:
                status, message = Status.OPTIMAL, "converged"
                break
            stalled += 1
            if stalled >= 3:
                status = Status.MAX_ITER
                message = (
                    f"stalled: steps below step_tol, violation {h:.3g} above feasibility_tol "
                    f"{st.feasibility_tol:g}; the QP solver's accuracy is too low for it "
                    "(pass preset='high' or a larger SQPSettings.feasibility_tol)"
                )
                break
            continue
        stalled = 0
        if st.globalization == "none":
            y = y + d
            lin = None
            continue
        nu = update_penalties(nu, lam, st.penalty_factor, monotone)
        v0 = violations(tq, dyn, y, x0, Fv)
        assert v0 is not None
        J0, grad = tq.objective(y, q)
        pen0 = float(nu @ v0)
        phi0 = J0 + pen0
        D = float(grad @ d) - pen0
        noise = 1e-10 * (1.0 + abs(phi0))
        excess = D + float(d @ (tq.P @ d))
        if excess > 0.0:
            noise += 2.0 * excess
        t = 1.0
        ok = False
        while t >= st.min_step:
            yt = y + t * d
            Xt, Ut = tq.unpack(yt)
            try:
                lin_t = dyn.linearize(Xt[par], Ut[par])
            except ModelError:
                t *= st.backtrack
                continue
            vt = violations(tq, dyn, yt, x0, lin_t[3])
            if vt is not None:
                Jt = tq.objective(yt, q)[0]
                if Jt + float(nu @ vt) <= phi0 + st.armijo * t * min(D, 0.0) + noise:
                    ok = True
                    break
            t *= st.backtrack
        if not ok:
            status = Status.NUMERICAL_ERROR
            message = f"line search failed at iteration {it + 1} (step {dn:.3g}, D {D:.3g})"
            break
        assert vt is not None
        y, lin = yt, lin_t
        h = float(vt.sum())
    Xf, Uf = tq.unpack(y)
    if math.isnan(h):
        v = violations(tq, dyn, y, x0)
        h = math.inf if v is None else float(v.sum())
    return TreeSQPResult(
        status,
        Xf.copy(),
        Uf.copy(),
        len(norms) if status.is_success else it + 1,
        qp_its,
        tuple(norms),
        h,
        nu,
        sol,
        t_solve,
        message,
    )
