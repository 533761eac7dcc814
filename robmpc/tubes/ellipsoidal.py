r"""Ellipsoidal tubes designed by LMIs (docs/theory.md §10).

For the error :math:`e = x - z` of :math:`x^+ = A x + B u + E w`, :math:`w \in W`, under the
tube law :math:`u = v - K (x - z)` (robmpc's sign), :math:`e^+ = A_K e + E w` with
:math:`A_K = A - B K`. The tube cross-section is the ellipsoid

.. math:: Z = \{e : e^\top P e \le \delta^2\} = \mathcal E(0, Q), \qquad Q = \delta^2 P^{-1},

and :func:`design_ellipsoidal_tube` finds :math:`Q \succ 0` and :math:`Y = -K Q` from the LMI
(Kothare, Balakrishnan, Morari, *Automatica* 32(10):1361-1379, 1996; Boyd, El Ghaoui, Feron,
Balakrishnan, *Linear Matrix Inequalities in System and Control Theory*, SIAM 1994),
for a given contraction rate :math:`\lambda \in (0, 1)` and every vertex :math:`w_i` of a
polytope :math:`W`,

.. math::

    \begin{bmatrix} \lambda^2 Q & 0 & (A Q + B Y)^\top \\ 0 & 1 - \lambda^2 & (E w_i)^\top \\
    A Q + B Y & E w_i & Q \end{bmatrix} \succeq 0,

(for an ellipsoid :math:`W = \mathcal E(0, \Sigma)` the middle block is
:math:`(1 - \lambda^2) I` and :math:`E w_i` is :math:`E \Sigma^{1/2}`). By the Schur complement
and the S-procedure it gives, for every :math:`e` and every :math:`w \in W`,

.. math:: \|A_K e + E w\|_{Q^{-1}}^2 \le \lambda^2 \|e\|_{Q^{-1}}^2 + 1 - \lambda^2,

so :math:`A_K Z \oplus E W \subseteq Z` (robust positive invariance) and
:math:`\|A_K e\|_{Q^{-1}} \le \lambda \|e\|_{Q^{-1}}` (contraction at rate :math:`\lambda`).
The tightening of a row is the support function
:math:`h_Z(F_j^\top) = \delta \|P^{-1/2} F_j^\top\|_2 = (F_j Q F_j^\top)^{1/2}`.

After the SDP the invariance is verified with numpy, independently of the solver
(:func:`ellipsoid_rpi_margin`: per vertex an exact S-lemma test, a one-dimensional concave
maximization), and :math:`\delta` is raised to the smallest value that passes, so the
returned tube is RPI whatever the SDP accuracy.

Public names: :func:`design_ellipsoidal_tube`, :class:`EllipsoidalTubeDesign`,
:func:`ellipsoid_rpi_margin`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize_scalar

from robmpc._validation import as_matrix, as_square
from robmpc.exceptions import DimensionError, SetError, TighteningError, ValidationError
from robmpc.lqr import is_stabilizable
from robmpc.sets import Ellipsoid, Polytope
from robmpc.tubes.linear import RigidTube

__all__ = ["EllipsoidalTubeDesign", "design_ellipsoidal_tube", "ellipsoid_rpi_margin"]

FloatArray = NDArray[np.float64]

#: Objectives of :func:`design_ellipsoidal_tube`.
OBJECTIVES = ("tightening", "trace")


def _sym_sqrt(M: FloatArray, inverse: bool = False) -> FloatArray:
    lam, V = np.linalg.eigh(0.5 * (M + M.T))
    s = lam ** (-0.5 if inverse else 0.5)
    return np.asarray((V * s) @ V.T, dtype=float)


def disturbance_generators(W: Any, E: FloatArray) -> tuple[str, FloatArray]:
    """``("vertices", E w_i (k, nx))`` for a polytope, ``("ellipsoid", E Sigma^{1/2})``.

    Raises :class:`SetError` naming ``disturbance_set`` for other sets, an unbounded polytope
    or an ellipsoid that is not centred at the origin.
    """
    nw = E.shape[1]
    if isinstance(W, Ellipsoid):
        if W.dim != nw:
            raise DimensionError(f"disturbance_set has dimension {W.dim}, expected nw = {nw}")
        if np.any(W.center != 0.0):
            raise SetError(
                "disturbance_set: an ellipsoidal W must be centred at 0; move its centre c_w "
                "into the model's offset (LinearModel(A, B, E, c=E @ c_w)) and pass "
                "Ellipsoid(0, shape)"
            )
        return "ellipsoid", E @ W.sqrt_shape
    if isinstance(W, Polytope):
        if W.dim != nw:
            raise DimensionError(f"disturbance_set has dimension {W.dim}, expected nw = {nw}")
        try:
            V = np.asarray(W.vertices(), dtype=float)
        except SetError as exc:
            raise SetError(f"disturbance_set needs vertices (a bounded polytope): {exc}") from exc
        return "vertices", V @ E.T
    raise SetError(
        "disturbance_set must be a robmpc.Polytope (its vertices enter the LMI) or a centred "
        f"robmpc.Ellipsoid, got {type(W).__name__}"
    )


def _sprocedure_value(M: FloatArray, N: FloatArray) -> float:
    r"""``max_{tau in [0,1]} lambda_min(diag(tau I, (1 - tau) I) - [M N]^T [M N])``.

    Nonnegative iff :math:`\|M u + N v\| \le 1` for all :math:`\|u\|, \|v\| \le 1` is
    certified by the S-procedure (exact when ``N`` has one column: the S-lemma). The function
    of ``tau`` is concave (the smallest eigenvalue of an affine matrix function).
    """
    n, m = M.shape[1], N.shape[1]
    C = np.hstack([M, N])
    CtC = C.T @ C
    d = np.concatenate([np.ones(n), -np.ones(m)])
    base = np.concatenate([np.zeros(n), np.ones(m)])

    def neg(tau: float) -> float:
        return -float(np.linalg.eigvalsh(np.diag(base + tau * d) - CtC)[0])

    res = minimize_scalar(neg, bounds=(0.0, 1.0), method="bounded", options={"xatol": 1e-12})
    best = -float(res.fun)
    for tau in (0.0, 1.0):
        best = max(best, -neg(tau))
    return best


def ellipsoid_rpi_margin(
    A_K: ArrayLike, P: ArrayLike, delta: float, W: Any, E: ArrayLike | None = None
) -> float:
    r"""Certify :math:`A_K Z \oplus E W \subseteq Z` for :math:`Z = \{e^\top P e \le \delta^2\}`.

    In the coordinates :math:`u = P^{1/2} e / \delta` the condition reads
    :math:`\|M u + b\| \le 1` for :math:`\|u\| \le 1`, with :math:`M = P^{1/2} A_K P^{-1/2}`
    and :math:`b = P^{1/2} E w / \delta`. Per vertex :math:`w_i` of a polytope this holds iff
    (S-lemma) some :math:`\tau \in [0, 1]` makes
    :math:`\operatorname{diag}(\tau I, 1 - \tau) - [M\ b]^\top [M\ b] \succeq 0`; for an
    ellipsoid :math:`W = \mathcal E(0, \Sigma)`, ``b`` is replaced by
    :math:`N = P^{1/2} E \Sigma^{1/2} / \delta` (a sufficient condition).

    Returns
    -------
    float
        The worst (over the vertices) largest smallest eigenvalue: ``>= 0`` certifies
        invariance (up to rounding), ``< 0`` refutes it for a polytope.
    """
    AK = as_square("A_K", A_K)
    nx = AK.shape[0]
    Pm = as_square("P", P, nx)
    Em = np.eye(nx) if E is None else as_matrix("E", E, (nx, None))
    M, blocks = _rpi_blocks(AK, Pm, W, Em)
    return _rpi_value(M, blocks, float(delta))


def _rpi_blocks(
    A_K: FloatArray, P: FloatArray, W: Any, E: FloatArray
) -> tuple[FloatArray, list[FloatArray]]:
    """``M = P^{1/2} A_K P^{-1/2}`` and the blocks ``P^{1/2} E w_i`` (one per ``+-`` pair).

    The test of a vertex ``b`` and of ``-b`` is the same (``u -> -u``), so symmetric
    polytopes need half the vertices.
    """
    kind, D = disturbance_generators(W, E)
    Ph, Pih = _sym_sqrt(P), _sym_sqrt(P, inverse=True)
    M = Ph @ A_K @ Pih
    if kind == "ellipsoid":
        return M, [Ph @ D]
    blocks: list[FloatArray] = []
    scale = max(1.0, float(np.max(np.abs(D)))) if D.size else 1.0
    for w in D:
        b = Ph @ w
        if not any(np.max(np.abs(b + c[:, 0])) <= 1e-12 * scale for c in blocks):
            blocks.append(b[:, None])
    return M, blocks


def _rpi_value(
    M: FloatArray, blocks: list[FloatArray], delta: float, stop_below: float | None = None
) -> float:
    """``min_i`` of :func:`_sprocedure_value` over the blocks ``/ delta`` (early exit below
    ``stop_below``)."""
    worst = float("inf")
    for Nb in blocks:
        worst = min(worst, _sprocedure_value(M, Nb / delta))
        if stop_below is not None and worst < stop_below:
            break
    return worst


@dataclass(frozen=True, eq=False)
class EllipsoidalTubeDesign:
    r"""Result of :func:`design_ellipsoidal_tube`: metric, gain and size of an ellipsoidal tube.

    The tube is :math:`Z = \{e : e^\top P e \le \delta^2\}`; ``P`` is normalized so that the
    largest disturbance has unit size, :math:`\max_{w \in W} \|E w\|_P = 1`, hence
    :math:`1 \le \delta` and, by the contraction, :math:`\delta \le 1 / (1 - \lambda)`.

    Attributes
    ----------
    P : (nx, nx) ndarray
        Metric (positive definite).
    K : (nu, nx) ndarray
        Tube feedback, ``u = v - K (x - z)``; :math:`K = -Y Q^{-1}`.
    delta : float
        Tube size: the smallest :math:`\delta` for which :func:`ellipsoid_rpi_margin` certifies
        invariance with this ``P`` and ``K`` (bisection; at most ``delta_lmi`` up to the
        SDP's rounding).
    delta_lmi : float
        The size the LMI certifies: :math:`Q = \\delta_{lmi}^2 P^{-1}`, :math:`Y = -K Q`
        satisfy the LMI of the module docstring at ``rate``.
    rate : float
        Contraction rate :math:`\lambda` of the LMI.
    contraction : float
        :math:`\|P^{1/2} A_K P^{-1/2}\|_2` recomputed with numpy (``<= rate`` up to rounding).
    margin : float
        :func:`ellipsoid_rpi_margin` at the returned ``delta`` (``>= 0``).
    Z : Ellipsoid
        :math:`\mathcal E(0, \delta^2 P^{-1})`.
    A, B, E : ndarray
        The model the tube was designed for.
    objective : str
        ``"tightening"`` or ``"trace"``.
    objective_value : float
        Optimal value of the SDP.
    solver : str
        The cvxpy solver used.
    status : str
        cvxpy's status of the SDP.
    """

    P: FloatArray
    K: FloatArray
    delta: float
    delta_lmi: float
    rate: float
    contraction: float
    margin: float
    Z: Ellipsoid
    A: FloatArray
    B: FloatArray
    E: FloatArray
    objective: str
    objective_value: float
    solver: str
    status: str

    @property
    def A_K(self) -> FloatArray:
        """Closed-loop error dynamics ``A - B K``."""
        return np.asarray(self.A - self.B @ self.K, dtype=float)

    @property
    def shape(self) -> FloatArray:
        """``Q = delta^2 P^{-1}`` (the shape matrix of ``Z``)."""
        return np.asarray(self.Z.shape, dtype=float)

    def state_margins(self, F: ArrayLike) -> FloatArray:
        """``delta ||P^{-1/2} F_j^T||_2`` for the rows of ``F`` (m,)."""
        Fm = as_matrix("F", F, (None, self.P.shape[0]))
        return np.asarray(self.Z.support(Fm), dtype=float).reshape(-1)

    def input_margins(self, G: ArrayLike) -> FloatArray:
        """``delta ||P^{-1/2} K^T G_j^T||_2`` for the rows of ``G`` (m,)."""
        Gm = as_matrix("G", G, (None, self.K.shape[0]))
        return np.asarray(self.Z.support(-Gm @ self.K), dtype=float).reshape(-1)

    def tube(self) -> RigidTube:
        """The constant tube ``Z`` as a :class:`RigidTube` (support-function margins)."""
        return RigidTube.from_set(self.Z, self.K, nx=self.P.shape[0])


def _check_rate(rate: Any) -> float:
    try:
        v = float(rate)
    except (TypeError, ValueError) as exc:
        raise ValidationError(f"rate must be a real number in (0, 1), got {rate!r}") from exc
    if not (0.0 < v < 1.0):
        raise ValidationError(
            f"rate must lie in (0, 1) (the contraction rate lambda of the tube, "
            f"||A_K e||_P <= lambda ||e||_P), got {rate!r}; a typical choice is 0.8-0.95"
        )
    return v


def _rows_of(name: str, S: Any, n: int) -> tuple[FloatArray, FloatArray] | None:
    if S is None:
        return None
    if not isinstance(S, Polytope):
        raise SetError(f"{name} must be a robmpc.Polytope, got {type(S).__name__}")
    if S.dim != n:
        raise DimensionError(f"{name} has dimension {S.dim}, expected {n}")
    return np.asarray(S.H, dtype=float), np.asarray(S.h, dtype=float)


def design_ellipsoidal_tube(
    A: ArrayLike,
    B: ArrayLike,
    W: Any,
    *,
    rate: float | None = 0.9,
    E: ArrayLike | None = None,
    K: ArrayLike | None = None,
    state_set: Any = None,
    input_set: Any = None,
    objective: str = "auto",
    solver: str = "CLARABEL",
    solver_options: dict[str, Any] | None = None,
) -> EllipsoidalTubeDesign:
    r"""LMI design of an ellipsoidal RPI tube: metric ``P``, gain ``K``, size ``delta``.

    Solves, with cvxpy, the SDP of the module docstring (docs/theory.md §10.1) in
    :math:`Q = \delta^2 P^{-1}` and :math:`Y = -K Q` for the rate :math:`\lambda` = ``rate``,

    * ``objective="tightening"`` (the default when a constraint set is given): minimize
      :math:`\sum_j s_j` with :math:`F_j Q F_j^\top \le s_j f_j^2` and
      :math:`\begin{bmatrix} s_j g_j^2 & G_j Y \\ (G_j Y)^\top & Q\end{bmatrix} \succeq 0`,
      i.e. the sum of the squared relative tightenings
      :math:`(h_Z(F_j^\top)/f_j)^2 + (h_{-KZ}(G_j^\top)/g_j)^2` (rows with
      :math:`f_j \le 0` count absolutely);
    * ``objective="trace"``: minimize :math:`\operatorname{tr} Q` (the sum of the squared
      semi-axes of ``Z``).

    Parameters
    ----------
    A, B : array_like
        The model ``x+ = A x + B u + E w``.
    W : Polytope or Ellipsoid
        Disturbance set (its vertices enter the LMI; an ellipsoid must be centred at 0).
    rate : float or None
        Contraction rate :math:`\lambda \in (0, 1)`. Small rates ask for a strong gain (large
        input tightening), rates near 1 for a large tube. None: the rate with the smallest
        SDP objective, by a grid of 8 rates in [0.05, 0.995] and a golden-section search
        around the best (a heuristic; about 15 SDPs, one cvxpy problem with the rate as a
        parameter).
    E : array_like, optional
        Disturbance input (default: the identity).
    K : array_like, optional
        A fixed gain (``u = -K x``): then only ``P`` and ``delta`` are designed.
    state_set, input_set : Polytope, optional
        Constraint sets for the ``"tightening"`` objective.
    objective : {"auto", "tightening", "trace"}
    solver : str
        cvxpy SDP solver (``"CLARABEL"``, ``"SCS"``).
    solver_options : dict, optional
        Passed to ``cvxpy.Problem.solve``.

    Returns
    -------
    EllipsoidalTubeDesign

    Raises
    ------
    ValidationError
        ``rate`` outside (0, 1), an unknown objective or solver, a ``K`` that does not
        contract at ``rate``.
    TighteningError
        The LMI is infeasible at this ``rate`` (the message says what to change).
    """
    import cvxpy as cp  # optional dependency

    lam = 0.9 if rate is None else _check_rate(rate)
    Am = as_square("A", A)
    nx = Am.shape[0]
    Bm = as_matrix("B", B, (nx, None))
    nu = Bm.shape[1]
    Em = np.eye(nx) if E is None else as_matrix("E", E, (nx, None))
    Kfix = None if K is None else as_matrix("K", K, (nu, nx))
    kind, D = disturbance_generators(W, Em)
    Xr = _rows_of("state_set", state_set, nx)
    Ur = _rows_of("input_set", input_set, nu)
    if objective == "auto":
        objective = "tightening" if (Xr is not None or Ur is not None) else "trace"
    if objective not in OBJECTIVES:
        raise ValidationError(
            f"objective must be 'auto', 'tightening' or 'trace', got {objective!r}"
        )
    if objective == "tightening" and Xr is None and Ur is None:
        raise ValidationError("objective='tightening' needs a state_set or an input_set")
    solver_name = str(solver).upper()
    if solver_name not in cp.installed_solvers():
        raise ValidationError(
            f"solver {solver!r} is not an installed cvxpy solver; installed: "
            f"{cp.installed_solvers()} (use an SDP solver such as 'CLARABEL' or 'SCS')"
        )
    # scale: w -> w / s keeps the LMI with Q -> Q / s^2, Y -> Y / s^2 (a congruence)
    s = float(np.max(np.abs(D))) if D.size else 1.0
    if not s > 0:
        raise SetError("disturbance_set is {0}: no tube is needed (use robmpc.MPC)")
    Dn = D / s
    l2 = cp.Parameter(nonneg=True, value=0.81)  # rate^2: one problem for every rate
    Q = cp.Variable((nx, nx), symmetric=True)
    Y = -Kfix @ Q if Kfix is not None else cp.Variable((nu, nx))
    AQBY = Am @ Q + Bm @ Y
    cons: list[Any] = [Q >> 1e-9 * np.eye(nx)]
    blocks = [Dn[:, None] for Dn in Dn] if kind == "vertices" else [Dn]
    for Dg in blocks:
        m = Dg.shape[1]
        Mb = cp.bmat(
            [
                [l2 * Q, np.zeros((nx, m)), AQBY.T],
                [np.zeros((m, nx)), (1 - l2) * np.eye(m), Dg.T],
                [AQBY, Dg, Q],
            ]
        )
        cons.append(0.5 * (Mb + Mb.T) >> 0)
    terms: list[Any] = [cp.trace(Q)] if objective == "trace" else []
    if objective == "tightening":
        for rows, M in ((Xr, None), (Ur, Y)):
            if rows is None or not np.any(np.isfinite(rows[1])):
                continue
            fin = np.isfinite(rows[1])
            C, c = rows[0][fin], rows[1][fin]
            wC = (np.where(c > 0, c, 1.0) / s) ** 2
            sc = cp.Variable(C.shape[0])
            for j in range(C.shape[0]):
                if M is None:  # F_j Q F_j^T <= s_j f_j^2
                    cons.append(C[j] @ Q @ C[j] <= sc[j] * wC[j])
                    continue
                GY = cp.reshape(C[j] @ M, (1, nx), order="C")  # G_j K Q K^T G_j^T <= s_j g_j^2
                Mj = cp.bmat([[cp.reshape(sc[j] * wC[j], (1, 1), order="C"), GY], [GY.T, Q]])
                cons.append(0.5 * (Mj + Mj.T) >> 0)
            terms.append(cp.sum(sc))
        if not terms:
            raise ValidationError("objective='tightening' needs a finite constraint row")
    prob = cp.Problem(cp.Minimize(cp.sum(cp.hstack(terms))), cons)

    def solve_at(lam: float) -> tuple[FloatArray, FloatArray, float, str]:
        l2.value = lam * lam
        try:
            prob.solve(solver=solver_name, **(solver_options or {}))
        except cp.error.SolverError as exc:
            raise TighteningError(
                f"the SDP solver {solver_name} failed on the ellipsoidal tube LMI ({exc}); "
                "try solver='SCS' or another rate"
            ) from exc
        if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or Q.value is None:
            raise TighteningError(_infeasible_message(Am, Bm, lam, Kfix, str(prob.status)))
        Qv = 0.5 * (Q.value + Q.value.T) * s * s
        if float(np.linalg.eigvalsh(Qv)[0]) <= 0:
            raise TighteningError(
                f"the SDP solver {solver_name} returned a Q that is not positive definite at "
                f"rate={lam}; try solver='SCS' or a rate closer to 1"
            )
        Kv = Kfix if Kfix is not None else -(np.asarray(Y.value) * s * s) @ np.linalg.inv(Qv)
        return Qv, Kv, float(prob.value), str(prob.status)

    if rate is None:
        lam = _search_rate(solve_at)
    Qv, Km, value, status = solve_at(lam)
    return _finish(Am, Bm, Em, Km, Qv, lam, W, objective, value, solver_name, status)


def _search_rate(solve_at: Any) -> float:
    """The rate in [0.05, 0.995] with the smallest SDP objective (a golden-section search).

    A heuristic: the objective need not be unimodal in the rate; infeasible rates count as
    ``1e30``. Raises :class:`TighteningError` when no rate on a coarse grid is feasible.
    """

    def score(lam: float) -> float:
        try:
            with warnings.catch_warnings():  # cvxpy's "may be inaccurate" at extreme rates
                warnings.simplefilter("ignore", UserWarning)
                return solve_at(float(lam))[2]
        except TighteningError:
            return 1e30

    grid = np.linspace(0.05, 0.995, 8)
    vals = np.array([score(r) for r in grid])
    k = int(np.argmin(vals))
    if vals[k] >= 1e30:
        raise TighteningError(
            "rate=None: the ellipsoidal tube LMI is infeasible at every rate in [0.05, 0.995]; "
            "check that (A, B) is stabilizable"
        )
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    res = minimize_scalar(score, bounds=(lo, hi), method="bounded", options={"xatol": 2e-3})
    return float(res.x) if res.fun <= vals[k] else float(grid[k])


def _infeasible_message(A: FloatArray, B: FloatArray, lam: float, K: Any, status: str) -> str:
    if K is not None:
        rho = float(max(abs(np.linalg.eigvals(A - B @ K))))
        return (
            f"the ellipsoidal tube LMI is {status} at rate={lam}: the given K makes A - B K "
            f"contract no faster than its spectral radius {rho:.4g}; pass rate > {rho:.4g} "
            "or K=None (designed jointly)"
        )
    unc = ""
    if not is_stabilizable(A, B):
        unc = " (A, B) is not stabilizable, so no rate < 1 is feasible."
    return (
        f"the ellipsoidal tube LMI is {status} at rate={lam}: no K and P make A - B K "
        f"contract at rate {lam} with an invariant ellipsoid; increase rate towards 1 (it "
        f"must exceed the modulus of every uncontrollable eigenvalue of A).{unc}"
    )


def _finish(
    A: FloatArray,
    B: FloatArray,
    E: FloatArray,
    K: FloatArray,
    Q: FloatArray,
    lam: float,
    W: Any,
    objective: str,
    value: float,
    solver: str,
    status: str,
) -> EllipsoidalTubeDesign:
    """Normalize ``P`` (unit disturbance), verify invariance with numpy, raise ``delta``."""
    Pq = np.linalg.inv(Q)
    Pq = 0.5 * (Pq + Pq.T)
    kind, D = disturbance_generators(W, E)
    Ph = _sym_sqrt(Pq)
    if kind == "vertices":
        wbar = float(np.max(np.linalg.norm(D @ Ph, axis=1)))
    else:
        wbar = float(np.linalg.norm(Ph @ D, 2))
    P = Pq / (wbar * wbar)  # max_w ||E w||_P = 1
    delta = 1.0 / wbar  # Z = {e' Q^{-1} e <= 1} = {e' P e <= delta^2}
    A_K = A - B @ K
    delta_lmi = delta
    M, blocks = _rpi_blocks(A_K, P, W, E)
    # worst vertex first, so that a failing test stops at once
    order = np.argsort([_sprocedure_value(M, Nb / delta) for Nb in blocks])
    blocks = [blocks[int(i)] for i in order]
    margin = _rpi_value(M, blocks, delta)
    step = 1e-9
    while margin < 0.0 and step < 1e-2:  # the SDP's rounding: raise delta until it passes
        delta *= 1.0 + step
        margin = _rpi_value(M, blocks, delta)
        step *= 4.0
    if margin < 0.0:
        raise TighteningError(
            f"the SDP solver {solver} reports {status} at rate={lam}, but the returned tube "
            f"is not invariant when checked with numpy (margin {margin:.3g}); try "
            "solver='SCS' or a rate closer to 1"
        )
    # the certificate is monotone in delta (a smaller W / delta is a convex combination of
    # {0} and the larger one), and delta >= max ||E w||_P = 1: bisect for the smallest
    lo, hi = 1.0, delta
    for _ in range(40):
        if hi - lo <= 1e-7 * hi:
            break
        mid = 0.5 * (lo + hi)
        m_mid = _rpi_value(M, blocks, mid, stop_below=0.0)
        if m_mid >= 0.0:
            hi, margin = mid, m_mid
        else:
            lo = mid
    delta = hi
    Ph = _sym_sqrt(P)
    contraction = float(np.linalg.norm(Ph @ A_K @ np.linalg.inv(Ph), 2))
    Z = Ellipsoid(np.zeros(A.shape[0]), delta * delta * np.linalg.inv(P))
    return EllipsoidalTubeDesign(
        P=P,
        K=np.asarray(K, dtype=float),
        delta=float(delta),
        delta_lmi=float(delta_lmi),
        rate=lam,
        contraction=contraction,
        margin=float(margin),
        Z=Z,
        A=A,
        B=B,
        E=E,
        objective=objective,
        objective_value=value,
        solver=solver,
        status=status,
    )
