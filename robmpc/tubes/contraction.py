r"""Contraction tubes (Köhler, Soloperto, Müller, Allgöwer, IEEE TAC 2021; Bayer, Bürger,
Allgöwer, ECC 2013) and the LMI that designs their metric (docs/theory.md §1.5).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from robmpc._validation import as_square, check_pd
from robmpc.exceptions import DimensionError, TighteningError, ValidationError
from robmpc.lqr import is_stabilizable
from robmpc.tubes.base import (
    FloatArray,
    _as_gain,
    _check_horizon,
    _check_positive,
    _check_rate,
    _geometric_sums,
    _rows,
    _TubeBase,
)
from robmpc.tubes.estimates.disturbance import set_vertices
from robmpc.tubes.norms import _sqrt_and_inv_sqrt, inv_sqrt_apply

__all__ = [
    "ContractionMetric",
    "ContractionTube",
    "contraction_metric",
]


class ContractionTube(_TubeBase):
    r"""Scalar tube in a contraction metric :math:`\|\cdot\|_P` (incremental stability).

    Köhler, Soloperto, Müller, Allgöwer, "A computationally efficient robust model predictive
    control framework for uncertain nonlinear systems", IEEE TAC 66(2):794–801, 2021;
    Bayer, Bürger, Allgöwer, "Discrete-time incremental ISS: a framework for robust NMPC",
    ECC 2013 (docs/theory.md §1.5). With the feedback :math:`u = v - K (x - z)` and the contraction
    :math:`\|f(x, v - K(x-z)) - f(z, v)\|_P \le \rho \|x - z\|_P`, :math:`\rho \in [0, 1)`, and
    :math:`\bar w \ge \max_{w \in W} \|w\|_P`, the error obeys
    :math:`\|x_k - z_k\|_P \le s_k` with

    .. math::

        s_{k+1} = \rho s_k + \bar w,\ s_0 = 0 \;\Rightarrow\;
        s_k = \bar w \frac{1 - \rho^k}{1 - \rho} \to \frac{\bar w}{1-\rho},

    and the :math:`P`-ball has support :math:`s \|P^{-1/2} c\|_2`, so

    .. math::

        m^x_{k,j} = \|P^{-1/2} F_j^T\|_2\, s_k, \qquad
        m^u_{k,j} = \|P^{-1/2} K^T G_j^T\|_2\, s_k.

    Rigid variant (``rigid=True``, as in ``ampyc``'s NonlinearRMPC): :math:`s_k \equiv \delta =
    \bar w/(1-\rho)` at every stage, with :math:`z_0` a decision variable and the initial
    constraint :math:`\|x_0 - z_0\|_P \le \delta` (the controller's job).

    Parameters
    ----------
    P : array_like, shape (nx, nx)
        Contraction metric (PD), e.g. from :func:`contraction_metric`.
    K : array_like, shape (nu, nx)
        Incrementally stabilizing gain (``u = v - K (x - z)``).
    rho : float
        Contraction rate in [0, 1).
    w_bar : float
        Disturbance bound in the metric (>= 0), e.g. :func:`disturbance_bound_P`.
    rigid : bool
        Constant tube :math:`\delta` instead of the growing :math:`s_k`.

    Notes
    -----
    ``input_parametrization = "feedback"``: margins apply to ``v_k``; real input
    ``u_k = v_k - K (x_k - z_k)``.
    """

    input_parametrization = "feedback"

    def __init__(
        self, P: ArrayLike, K: ArrayLike, rho: float, w_bar: float, *, rigid: bool = False
    ) -> None:
        self.P = check_pd("P", as_square("P", P))
        self.nx = self.P.shape[0]
        K_ = _as_gain(K, self.nx)
        assert K_ is not None
        self.K = K_
        self.rho = _check_rate("rho", rho)
        self.w_bar = _check_positive("w_bar", w_bar, strict=False)
        self.rigid = bool(rigid)

    @classmethod
    def from_metric(
        cls, metric: ContractionMetric, w_bar: float, *, rigid: bool = False
    ) -> ContractionTube:
        """Tube from a :class:`ContractionMetric`, using its certified rate ``metric.rate``."""
        return cls(metric.P, metric.K, metric.rate, w_bar, rigid=rigid)

    def __repr__(self) -> str:
        return (
            f"ContractionTube(nx={self.nx}, rho={self.rho:.4g}, w_bar={self.w_bar:.4g}, "
            f"rigid={self.rigid})"
        )

    @property
    def delta(self) -> float:
        r"""Limit (rigid) tube size :math:`\delta = \bar w / (1 - \rho)`."""
        return self.w_bar / (1.0 - self.rho)

    def radii(self, horizon: int) -> FloatArray:
        r"""Tube sizes :math:`s_0, ..., s_N` (all :math:`\delta` if rigid), shape (N+1,)."""
        N = _check_horizon(horizon)
        if self.rigid:
            return np.full(N + 1, self.delta)
        return self.w_bar * _geometric_sums(self.rho, N)

    def state_margins(self, F: ArrayLike, horizon: int) -> FloatArray:
        """Margins ``||P^{-1/2} F_j^T||_2 s_k``, ``k = 0..N``; shape ``(N+1, m_x)``."""
        F = _rows("F", F, self.nx)
        return np.outer(self.radii(horizon), inv_sqrt_apply(self.P, F))

    def input_margins(self, G: ArrayLike, horizon: int) -> FloatArray:
        """Margins ``||P^{-1/2} K^T G_j^T||_2 s_k``, ``k = 0..N-1``; shape ``(N, m_u)``."""
        G = _rows("G", G, self.K.shape[0])
        return np.outer(self.radii(horizon)[:-1], inv_sqrt_apply(self.P, G @ self.K))


@dataclass(frozen=True, eq=False)
class ContractionMetric:
    r"""Result of :func:`contraction_metric`: metric :math:`P`, gain :math:`K`, rate :math:`\rho`.

    Attributes
    ----------
    P : ndarray (nx, nx)
        Contraction metric :math:`P = E^{-1}` (so :math:`\|e\|_P = (e^T P e)^{1/2}`).
    K : ndarray (nu, nx)
        Gain in robmpc's sign (``u = v - K (x - z)``): :math:`K = -Y E^{-1}`.
    rho : float
        The rate the LMI was solved for.
    rho_certified : float
        :math:`\max_i \|P^{1/2}(A_i - B_i K) P^{-1/2}\|_2` over the given vertices, recomputed
        with numpy from ``P`` and ``K``.
    E, Y : ndarray
        The SDP variables.
    objective : str
        Shape objective used.
    condition_number : float
        :math:`\kappa(P)`.
    n_vertices : int
        Number of vertex pairs the metric was designed for (every one satisfies the rate,
        checked in floating point).
    solves : int
        Number of SDPs solved (bisection steps and working-set rounds).
    solver : str
        The cvxpy solver.
    n_lmis : int
        Number of vertices that carried an LMI block in the last SDP (the working set; equal
        to ``n_vertices`` when there were at most ``max_lmis`` of them).
    """

    P: FloatArray
    K: FloatArray
    rho: float
    rho_certified: float
    E: FloatArray
    Y: FloatArray
    objective: str
    condition_number: float
    n_vertices: int
    solves: int
    solver: str
    n_lmis: int = 0

    @property
    def rate(self) -> float:
        """``max(rho, rho_certified)``: the rate a tube should use."""
        return max(self.rho, self.rho_certified)

    def tube(self, w_bar: float, *, rigid: bool = False) -> ContractionTube:
        """The :class:`ContractionTube` of this metric with disturbance bound ``w_bar``."""
        return ContractionTube(self.P, self.K, self.rate, w_bar, rigid=rigid)


def _vertex_pairs(A_vertices: ArrayLike, B: ArrayLike) -> tuple[FloatArray, FloatArray]:
    A = np.asarray(A_vertices, dtype=float)
    if A.ndim == 2:
        A = A[None]
    if A.ndim != 3 or A.shape[1] != A.shape[2]:
        raise DimensionError(
            f"jacobian_vertices_A must have shape (V, nx, nx) or (nx, nx), got {A.shape}"
        )
    nx = A.shape[1]
    Bm = np.asarray(B, dtype=float)
    if Bm.ndim == 1 and Bm.shape[0] == nx:
        Bm = Bm.reshape(nx, 1)
    if Bm.ndim == 2:
        Bm = Bm[None]
    if Bm.ndim != 3 or Bm.shape[1] != nx:
        raise DimensionError(
            f"B must have shape (nx, nu) or (V, nx, nu) with nx = {nx}, got {np.shape(B)}"
        )
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(Bm))):
        raise DimensionError("jacobian vertices contain NaN or inf")
    if Bm.shape[0] == A.shape[0]:
        return A, Bm
    if Bm.shape[0] == 1:
        return A, np.repeat(Bm, A.shape[0], axis=0)
    if A.shape[0] == 1:
        return np.repeat(A, Bm.shape[0], axis=0), Bm
    # product of two vertex sets
    ia, ib = np.meshgrid(np.arange(A.shape[0]), np.arange(Bm.shape[0]), indexing="ij")
    return A[ia.ravel()], Bm[ib.ravel()]


def _spread_subset(A: FloatArray, B: FloatArray, size: int) -> NDArray[np.intp]:
    """Indices of ``size`` vertex pairs spread over the cloud (greedy farthest-point order).

    Entries are scaled by their spread so that no unit dominates; the first pair is the one
    farthest from the mean. Farthest-point sampling is a 2-approximation of the k-centre
    problem (Gonzalez, Theor. Comput. Sci. 38, 1985), so every other pair lies close to one
    of the chosen ones and few of them violate the LMI of the subset.
    """
    J = np.concatenate([A, B], axis=2).reshape(A.shape[0], -1)
    spread = J.max(axis=0) - J.min(axis=0)
    J = (J - J.mean(axis=0)) / np.where(spread > 0, spread, 1.0)
    first = int(np.argmax(np.einsum("ij,ij->i", J, J)))
    chosen = [first]
    dist = np.einsum("ij,ij->i", J - J[first], J - J[first])
    for _ in range(min(size, J.shape[0]) - 1):
        nxt = int(np.argmax(dist))
        if dist[nxt] <= 0.0:
            break  # the rest are duplicates of chosen pairs
        chosen.append(nxt)
        dist = np.minimum(dist, np.einsum("ij,ij->i", J - J[nxt], J - J[nxt]))
    return np.sort(np.asarray(chosen, dtype=int))


def _svec_index(n: int) -> tuple[NDArray[np.intp], NDArray[np.intp], FloatArray]:
    r"""Rows, columns and weights of Clarabel's ``svec``: upper triangle, column-major,
    off-diagonal entries times :math:`\sqrt 2` (so that ``svec(X) . svec(Y) = tr(XY)``)."""
    r, c = np.tril_indices(n)
    rows, cols = c, r  # the transposed lower triangle is the column-major upper triangle
    w = np.where(rows == cols, 1.0, np.sqrt(2.0))
    return rows, cols, w


def _condition_sdp_direct(
    Ah: FloatArray, Bh: FloatArray, r: float
) -> tuple[str, FloatArray | None, FloatArray | None]:
    r"""The ``"condition"`` SDP, written for Clarabel directly (no modelling layer).

    Variables :math:`x = (\operatorname{svec} E, \operatorname{vec} Y, t)`; minimize
    :math:`t` s.t. :math:`\begin{bmatrix} r^2 E & M_i^T \\ M_i & E\end{bmatrix} \succeq 0`,
    :math:`M_i = A_i E + B_i Y`, for every given pair, :math:`E \succeq I` and
    :math:`t I - E \succeq 0`, as Clarabel's :math:`A x + s = b`, :math:`s \in` PSD
    triangle cones. Every block is linear in :math:`x`, so its coefficient matrix is built
    column by column from the basis of :math:`(E, Y)`. This is the problem cvxpy would
    build, without cvxpy's canonicalization, whose cost grows with the number of blocks
    and dominated the design with hundreds of vertices. Returns the status name and
    :math:`(E, Y)` (None unless solved).
    """
    import clarabel  # lazy: imported only by the designs that pose the LMI directly

    V, nx, nu = Ah.shape[0], Ah.shape[1], Bh.shape[2]
    er, ec = np.triu_indices(nx)
    ne, ny = er.size, nu * nx
    nvar = ne + ny + 1
    # basis matrices of E (symmetric) and Y
    Eb = np.zeros((ne, nx, nx))
    Eb[np.arange(ne), er, ec] = 1.0
    Eb[np.arange(ne), ec, er] = 1.0
    Yb = np.eye(ny).reshape(ny, nu, nx)
    r2, c2, w2 = _svec_index(2 * nx)
    r1, c1, w1 = _svec_index(nx)
    blocks = []
    for i in range(V):
        S = np.zeros((nvar, 2 * nx, 2 * nx))
        ME = Ah[i] @ Eb  # (ne, nx, nx)
        S[:ne, :nx, :nx] = r * r * Eb
        S[:ne, nx:, nx:] = Eb
        S[:ne, nx:, :nx] = ME
        S[:ne, :nx, nx:] = np.swapaxes(ME, 1, 2)
        MY = Bh[i] @ Yb  # (ny, nx, nx)
        S[ne : ne + ny, nx:, :nx] = MY
        S[ne : ne + ny, :nx, nx:] = np.swapaxes(MY, 1, 2)
        blocks.append(-(S[:, r2, c2] * w2).T)
    # E - I >= 0 and t I - E >= 0
    SE = Eb[:, r1, c1] * w1  # (ne, m1)
    eye = np.eye(nx)[r1, c1] * w1
    lo_blk = np.zeros((r1.size, nvar))
    lo_blk[:, :ne] = -SE.T
    up_blk = np.zeros((r1.size, nvar))
    up_blk[:, :ne] = SE.T
    up_blk[:, -1] = -eye
    A = sp.csc_matrix(np.vstack([*blocks, lo_blk, up_blk]))
    b = np.concatenate([np.zeros(V * r2.size), -eye, np.zeros(r1.size)])
    q = np.zeros(nvar)
    q[-1] = 1.0
    cones = [clarabel.PSDTriangleConeT(2 * nx)] * V + [clarabel.PSDTriangleConeT(nx)] * 2
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    sol = clarabel.DefaultSolver(sp.csc_matrix((nvar, nvar)), q, A, b, cones, settings).solve()
    status = str(sol.status).split(".")[-1]
    if status not in ("Solved", "AlmostSolved"):
        return status, None, None
    x = np.asarray(sol.x)
    E = np.zeros((nx, nx))
    E[er, ec] = x[:ne]
    E[ec, er] = x[:ne]
    return status, E, x[ne : ne + ny].reshape(nu, nx)


def _contraction_rates(A: FloatArray, B: FloatArray, P: FloatArray, K: FloatArray) -> FloatArray:
    S, Si = _sqrt_and_inv_sqrt(P)
    return np.linalg.norm(S @ (A - B @ K) @ Si, ord=2, axis=(1, 2))


def contraction_metric(
    jacobian_vertices_A: ArrayLike,
    jacobian_vertices_B: ArrayLike,
    *,
    rho: float | None = None,
    objective: str = "condition",
    solver: str = "CLARABEL",
    rho_tol: float = 1e-3,
    rho_max: float = 0.9999,
    W: Any = None,
    F: ArrayLike | None = None,
    G: ArrayLike | None = None,
    solver_options: dict[str, Any] | None = None,
    max_lmis: int = 16,
) -> ContractionMetric:
    r"""Contraction metric and gain from an LMI at Jacobian vertices (cvxpy SDP).

    Bayer, Bürger, Allgöwer, "Discrete-time incremental ISS: a framework for robust NMPC",
    ECC 2013 (as implemented in ``ampyc``'s NonlinearRMPC); Köhler, Soloperto, Müller,
    Allgöwer, IEEE TAC 66(2), 2021. If every Jacobian of the loop lies in the convex hull of
    :math:`(A_i, B_i)` and

    .. math::

        \begin{bmatrix} \rho^2 E & (A_i E + B_i Y)^T \\ A_i E + B_i Y & E \end{bmatrix}
        \succeq 0 \quad \forall i,

    then with :math:`P = E^{-1}` and :math:`K = -Y E^{-1}` (robmpc sign, ``u = v - K(x-z)``,
    so :math:`A_i E + B_i Y = (A_i - B_i K) E`) every vertex satisfies
    :math:`\|P^{1/2}(A_i - B_i K) P^{-1/2}\|_2 \le \rho` (Schur complement of
    :math:`A_K^T P A_K \preceq \rho^2 P`), hence
    :math:`\|f(x, v - K(x-z)) - f(z, v)\|_P \le \rho \|x - z\|_P` on the region (convexity of
    the induced norm along the segment). The LMI is homogeneous in :math:`(E, Y)`, so a
    normalization fixes the shape of the tube:

    * ``"condition"`` (default): :math:`I \preceq E \preceq t I`, minimize :math:`t` (the
      roundest metric: smallest :math:`\kappa(P)`);
    * ``"logdet"``: :math:`E \preceq I`, maximize :math:`\log\det E`;
    * ``"trace"``: :math:`E \preceq I`, maximize :math:`\operatorname{tr} E`;
    * ``"tightening"`` (needs ``W`` and ``F`` and/or ``G``; in the spirit of ``ampyc``'s
      offline SDP): :math:`\|w\|_P \le 1` at the vertices of ``W``
      (:math:`\begin{bmatrix} 1 & w^T \\ w & E \end{bmatrix} \succeq 0`), and minimize
      :math:`t` with :math:`F_j E F_j^T \le t` and
      :math:`\begin{bmatrix} t & G_j Y \\ Y^T G_j^T & E \end{bmatrix} \succeq 0`, i.e. the
      largest squared tightening coefficient :math:`\|P^{-1/2}F_j^T\|_2^2`,
      :math:`\|P^{-1/2}K^T G_j^T\|_2^2` per unit of :math:`\bar w`. Scale the rows (e.g. by
      :math:`1/f_j`) to weigh them.

    Without ``rho`` the smallest feasible rate is found by bisection on :math:`[0,
    \rho_{max}]` to ``rho_tol`` (feasibility is monotone in :math:`\rho`). A rate counts as
    feasible only when the solver succeeds *and* the numpy check of the returned
    :math:`(P, K)` confirms it (up to 1e-6). The returned metric is the one of the smallest
    feasible rate; near that rate the metric is ill-conditioned, so pass a slightly larger
    ``rho`` for a better-shaped tube.

    Parameters
    ----------
    jacobian_vertices_A : array_like (V, nx, nx) or (nx, nx)
        Vertices :math:`A_i` (e.g. ``jacobian_polytope(...).A_vertices``).
    jacobian_vertices_B : array_like (V, nx, nu), (nx, nu)
        Vertices :math:`B_i` paired with :math:`A_i`, or one constant ``B``. Stacks of
        different lengths are combined as a product.
    rho : float, optional
        Solve at this rate (in [0, 1)) instead of bisecting.
    objective : {"condition", "logdet", "trace", "tightening"}
    solver : {"CLARABEL", "SCS"}
        cvxpy SDP solver.
    rho_tol : float
        Bisection tolerance.
    rho_max : float
        Upper end of the bisection (< 1).
    W : set or array_like (k, nx), optional
        Disturbance set (vertices, a box Polytope, ...) for ``objective="tightening"``.
    F, G : array_like, optional
        State rows ``(m_x, nx)`` and input rows ``(m_u, nu)`` for ``objective="tightening"``.
    solver_options : dict, optional
        Passed to ``cvxpy.Problem.solve``.
    max_lmis : int
        With more vertex pairs than this, the LMI is imposed on a working set (see the Notes)
        that starts with ``max_lmis`` pairs.

    Returns
    -------
    ContractionMetric

    Notes
    -----
    Many vertices (e.g. thousands of sampled Jacobians) would make one SDP with one LMI block
    each. With more than ``max_lmis`` pairs, the SDP at each rate is solved on a working set
    instead (constraint generation, as in the cutting-plane methods for semi-infinite
    programs, Hettich & Kortanek, SIAM Review 35(3), 1993): ``max_lmis`` pairs spread over
    the cloud (farthest-point order), then, after each solve, every pair is checked in
    floating point, :math:`\|P^{1/2}(A_i - B_i K)P^{-1/2}\|_2 \le \rho`, and the worst
    violators join the set until none is left. An SDP infeasible on a subset is infeasible
    on all pairs, and a solution of the subset that passes the check on all pairs is a
    solution for all of them, so the feasible rates, and the bisection's result, are those of
    the full LMI; only the shape objective is optimized over the subset. The SDP never has
    more blocks than there are pairs, and usually far fewer (``n_lmis``).

    The contraction of the nonlinear loop follows only where the Jacobians at every point of
    the segment between :math:`(z, v)` and :math:`(x, v - K(x - z))` lie in the vertex
    polytope: the region used for the vertices (:func:`jacobian_polytope`) must contain the
    states of the tube and the inputs the feedback applies, not only the nominal ones.

    Raises
    ------
    TighteningError
        If no metric with :math:`\rho \le \rho_{max}` (or the given ``rho``) exists for these
        vertices (the region is too large or the loop cannot be made contractive).
    """
    A, B = _vertex_pairs(jacobian_vertices_A, jacobian_vertices_B)
    V, nx, nu = A.shape[0], A.shape[1], B.shape[2]
    if objective not in ("condition", "logdet", "trace", "tightening"):
        raise ValidationError(
            f"objective must be 'condition', 'logdet', 'trace' or 'tightening', got {objective!r}"
        )
    if objective == "tightening":
        if W is None or (F is None and G is None):
            raise ValidationError("objective='tightening' needs W and at least one of F, G")
        Wv = set_vertices("W", W, nx)
        if Wv is None or Wv.size == 0:
            raise ValidationError("W must provide vertices (array, box Polytope, vertices())")
        Fm = _rows("F", np.zeros((0, nx)) if F is None else F, nx)
        Gm = _rows("G", np.zeros((0, nu)) if G is None else G, nu)
    elif W is not None or F is not None or G is not None:
        raise ValidationError("W, F and G are used only with objective='tightening'")
    solver_name = str(solver).upper()
    # The default design (round metric by Clarabel) is posed to Clarabel directly; the
    # other objectives, solvers and solver options go through cvxpy.
    direct = objective == "condition" and solver_name == "CLARABEL" and not solver_options
    if direct:
        try:
            import clarabel  # noqa: F401
        except ImportError:
            direct = False
    import cvxpy as cp  # lazy: the direct Clarabel path does not import cvxpy

    if not direct and solver_name not in cp.installed_solvers():
        raise ValidationError(
            f"solver {solver!r} is not an installed cvxpy solver; installed: "
            f"{cp.installed_solvers()} (use an SDP solver such as 'CLARABEL' or 'SCS')"
        )
    if rho is not None:
        rho = _check_rate("rho", rho)
    rho_max = _check_rate("rho_max", rho_max)
    rho_tol = _check_positive("rho_tol", rho_tol, strict=True)
    if isinstance(max_lmis, bool) or not isinstance(max_lmis, int | np.integer) or max_lmis < 1:
        raise ValidationError(f"max_lmis must be a positive integer, got {max_lmis!r}")

    # Scaled coordinates x = D xh for the "tightening" LMI: with w of size 1e-3 the optimal E
    # is of size 1e-6, below the SDP solvers' absolute tolerances. Congruence with diag(D, D)
    # maps every LMI onto the same LMI in (Ah, Bh, Eh, Yh) = (D^-1 A D, D^-1 B, D^-1 E D^-1,
    # Y D^-1), so the feasible rates are unchanged; one common factor c on the rows of F and
    # G rescales t by c^2 and leaves the minimizer unchanged.
    Dv = np.ones(nx)
    if objective == "tightening":
        assert Wv is not None
        Dv = np.max(np.abs(Wv), axis=0)
        big = float(np.max(Dv))
        if not big > 0.0:
            raise ValidationError("W must not be {0}: the tightening objective needs a nonzero W")
        Dv = np.where(Dv > 1e-6 * big, Dv, big)  # coordinates W does not move
    Ah = A / Dv[None, :, None] * Dv[None, None, :]
    Bh = B / Dv[None, :, None]
    rho2 = cp.Parameter(nonneg=True)
    I = np.eye(nx)
    # Working set of vertices that carry an LMI (see the Notes): all of them when there are
    # few, otherwise a spread-out subset that grows only by the vertices that violate.
    batch = int(max_lmis)
    working = np.arange(V) if V <= batch else _spread_subset(A, B, batch)
    built: dict[str, Any] = {}

    def build(idx: NDArray[np.intp]) -> None:
        if direct:
            return
        E = cp.Variable((nx, nx), symmetric=True)
        Y = cp.Variable((nu, nx))
        cons = []
        for i in idx:
            M = Ah[i] @ E + Bh[i] @ Y
            S = cp.bmat([[rho2 * E, M.T], [M, E]])
            cons.append(0.5 * (S + S.T) >> 0)
        if objective == "condition":
            t = cp.Variable()
            cons += [E >> I, E << t * I]
            prob = cp.Problem(cp.Minimize(t), cons)
        elif objective == "logdet":
            cons += [E << I]
            prob = cp.Problem(cp.Maximize(cp.log_det(E)), cons)
        elif objective == "trace":
            cons += [E << I, E >> 1e-6 * I]
            prob = cp.Problem(cp.Maximize(cp.trace(E)), cons)
        else:
            t = cp.Variable()
            assert Wv is not None
            Fh = Fm * Dv[None, :]
            # Row scale: F rows in the scaled coordinates, G rows through a typical gain
            # ||pinv(Bh) Ah|| (K maps scaled states to inputs).
            gain = float(np.linalg.norm(np.linalg.pinv(Bh[0]) @ Ah[0], 2))
            scales = [np.linalg.norm(Fh, axis=1), np.linalg.norm(Gm, axis=1) * max(gain, 1e-12)]
            c = float(np.max(np.concatenate(scales))) if Fh.size + Gm.size else 1.0
            c = c if c > 0.0 else 1.0
            for w in Wv / Dv[None, :]:
                wc = w.reshape(-1, 1)
                Sw = cp.bmat([[np.ones((1, 1)), wc.T], [wc, E]])
                cons.append(0.5 * (Sw + Sw.T) >> 0)
            for row in Fh / c:
                cons.append(row @ E @ row <= t)
            for row in Gm / c:
                gy = cp.reshape(row @ Y, (1, nx), order="C")
                Sg = cp.bmat([[cp.reshape(t, (1, 1), order="C"), gy], [gy.T, E]])
                cons.append(0.5 * (Sg + Sg.T) >> 0)
            prob = cp.Problem(cp.Minimize(t), cons)
        built.update(prob=prob, E=E, Y=Y)

    build(working)
    opts = dict(solver_options or {})
    solves = 0
    # Why the last attempt failed: (kind, detail) for the error message.
    failure: list[tuple[str, str]] = []
    last_status = ["unsolved"]

    def solve_working(
        r: float,
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray] | None:
        """One SDP on the working set at rate ``r``: (P, K, E, Y) in original coordinates."""
        nonlocal solves
        solves += 1
        failure.clear()
        if direct:
            status, Eh, Yh = _condition_sdp_direct(Ah[working], Bh[working], r)
            last_status[0] = status
            if Eh is None or Yh is None:
                failure.append(("status", "infeasible" if "Infeasible" in status else status))
                return None
        else:
            prob, E, Y = built["prob"], built["E"], built["Y"]
            rho2.value = r * r
            try:
                prob.solve(solver=solver_name, **opts)
            except cp.error.SolverError as exc:
                failure.append(("solver", f"{solver_name} raised: {exc}"))
                return None
            last_status[0] = str(prob.status)
            if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or E.value is None:
                failure.append(("status", str(prob.status)))
                return None
            Eh, Yh = np.asarray(E.value), np.asarray(Y.value)
        # Back to the original coordinates: E = D Eh D, Y = Yh D.
        Ev = 0.5 * (Eh + Eh.T) * Dv[:, None] * Dv[None, :]
        Yv = Yh * Dv[None, :]
        lam_min = float(np.linalg.eigvalsh(Ev)[0])
        if lam_min <= 0:
            failure.append(("numeric", f"the returned E is not positive definite ({lam_min:.3g})"))
            return None
        Pm = np.linalg.inv(Ev)
        Pm = 0.5 * (Pm + Pm.T)
        return Pm, -Yv @ Pm, Ev, Yv

    def attempt(r: float) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, float] | None:
        nonlocal working
        while True:
            got = solve_working(r)
            if got is None:
                # infeasible on a subset of the vertices: infeasible on all of them
                return None
            Pm, Km, Ev, Yv = got
            rates = _contraction_rates(A, B, Pm, Km)
            bad = np.flatnonzero(rates > r + 1e-6)
            fresh = np.setdiff1d(bad, working)
            if fresh.size == 0:
                break
            # The worst violators join the working set; the SDP is rebuilt with them.
            add = fresh[np.argsort(-rates[fresh])[: max(8, batch // 2)]]
            working = np.union1d(working, add)
            build(working)
        cert = float(np.max(rates))
        if cert > r + 1e-6:
            failure.append(
                (
                    "numeric",
                    f"the returned (P, K) contracts only at rate {cert:.6g} > {r:.6g} when "
                    "checked with numpy",
                )
            )
            return None
        return Pm, Km, Ev, Yv, cert

    def reason(r: float) -> str:
        kind, detail = failure[0] if failure else ("status", last_status[0])
        what = "the linear plant (A, B)" if V == 1 else f"these {V} Jacobian vertex pairs"
        if kind == "numeric":
            return (
                f"the SDP solver {solver_name} reports {last_status[0]}, but {detail}: the LMI "
                "is solved inaccurately (badly scaled or nearly infeasible data, even after "
                "rescaling the state coordinates to the size of W); try solver='SCS' or "
                f"tighter solver_options, or a slightly larger rho than {r:.4g}"
            )
        if kind == "solver":
            return f"{detail}; try another SDP solver (solver='SCS')"
        if V == 1 and not is_stabilizable(A[0], B[0]):
            hint = (
                "(A, B) is not stabilizable (an eigenvalue of A with modulus >= 1 is not "
                "controllable from B), so no linear K makes it contract at any rate < 1"
            )
        elif V == 1:
            hint = (
                "a linear plant admits a metric for every rho above the smallest closed-loop "
                "spectral radius that a linear K achieves: try a larger rho"
            )
        else:
            hint = (
                "no single linear feedback makes every vertex contract at this rate: try a "
                "larger rho, a smaller region for the Jacobian vertices, or a LipschitzTube"
            )
        return f"the LMI for {what} is {detail} at rho = {r:.4g}: {hint}"

    if rho is not None:
        found = attempt(rho)
        if found is None:
            raise TighteningError(f"no contraction metric with rate rho = {rho:.4g}: {reason(rho)}")
        best_rho = rho
    else:
        found = attempt(rho_max)
        if found is None:
            raise TighteningError(
                f"no contraction metric with rate rho <= {rho_max:.4g}: {reason(rho_max)}"
            )
        lo, hi = 0.0, rho_max
        while hi - lo > rho_tol:
            mid = 0.5 * (lo + hi)
            res = attempt(mid)
            if res is None:
                lo = mid
            else:
                hi, found = mid, res
        best_rho = hi
    Pm, Km, Ev, Yv, cert = found
    lam = np.linalg.eigvalsh(Pm)
    return ContractionMetric(
        P=Pm,
        K=Km,
        rho=float(best_rho),
        rho_certified=cert,
        E=Ev,
        Y=Yv,
        objective=objective,
        condition_number=float(lam[-1] / lam[0]),
        n_vertices=V,
        solves=solves,
        solver=solver_name,
        n_lmis=int(working.size),
    )
