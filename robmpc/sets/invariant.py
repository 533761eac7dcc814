"""Invariant sets of linear systems.

* :func:`mrpi_outer`: an RPI outer approximation of the minimal robust positively invariant
  set of :math:`x^+ = A x + w`, :math:`w \\in W` (Raković, Kerrigan, Kouramas, Mayne, IEEE TAC
  50(3):406-410, 2005; docs/theory.md §2.2).
* :func:`max_positively_invariant`: the maximal constraint-admissible positively invariant set
  of :math:`x^+ = A x` inside a polytope :math:`X` (Gilbert and Tan, IEEE TAC 36(9), 1991).
* :func:`max_robust_positively_invariant`: its robust version for :math:`x^+ = A x + w`
  (Kolmanovsky and Gilbert 1998), used for terminal sets of constraint-tightening MPC.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linprog

from robmpc._validation import as_matrix, as_square, as_vector
from robmpc.exceptions import DimensionError, SetError, ValidationError
from robmpc.sets.base import ConvexSet
from robmpc.sets.polytope import _LP_OPTIONS, Polytope, _hull_vertices

__all__ = [
    "OuterMRPI",
    "max_positively_invariant",
    "max_robust_positively_invariant",
    "mrpi_outer",
]

FloatArray = NDArray[np.float64]


def _check_schur(name: str, A: FloatArray) -> float:
    rho = float(np.max(np.abs(np.linalg.eigvals(A)))) if A.size else 0.0
    if not rho < 1.0:
        raise ValidationError(
            f"{name} must be Schur stable (spectral radius < 1), its spectral radius is "
            f"{rho:.6g}; use a stabilizing feedback, e.g. A_cl = A - B K with K from dlqr"
        )
    return rho


def _check_set(name: str, S: object, n: int) -> None:
    if not isinstance(S, ConvexSet):
        raise SetError(f"{name} must be a ConvexSet (e.g. a Polytope), got {type(S).__name__}")
    if S.dim != n:
        raise DimensionError(f"{name} has dimension {S.dim}, expected {n} (the size of A_cl)")


class OuterMRPI(ConvexSet):
    """RPI outer approximation :math:`F(\\alpha, s) = (1 - \\alpha)^{-1} F_s` of the mRPI set.

    For :math:`x^+ = A x + E w`, :math:`w \\in W`: :math:`F_s = \\bigoplus_{i=0}^{s-1} A^i E W`
    and :math:`A^s E W \\subseteq \\alpha\\, D` for a set :math:`D \\subseteq E W`, so that
    :math:`F_\\infty \\subseteq F(\\alpha, s) \\subseteq F_\\infty \\oplus B_\\infty(\\varepsilon)`
    and :math:`A F(\\alpha, s) \\oplus E W \\subseteq F(\\alpha, s)` (RKKM05). Built by
    :func:`mrpi_outer`; affine images :math:`M F(\\alpha, s) + t` keep the same lifted
    representation :math:`\\{t + (1-\\alpha)^{-1} \\sum_{i<s} M A^i E w_i : w_i \\in W\\}`.

    Attributes
    ----------
    s : int
        Number of terms of the Minkowski sum.
    alpha : float
        The :math:`\\alpha` at termination.
    eps : float
        The requested accuracy :math:`\\varepsilon`.
    alpha_history : ndarray, shape (s,)
        :math:`\\alpha(1), \\dots, \\alpha(s)`.
    A_cl : ndarray, shape (n, n)
    W : Polytope
        The disturbance set of the recursion, in ``R^p``.
    E : ndarray, shape (n, p), or None
        Its input matrix (None: the identity, ``W`` is in state coordinates).
    inflation : float
        The :math:`\\delta \\ge 0` of an inflated disturbance set (see :func:`mrpi_outer`):
        then ``W = W_0 x [-1, 1]^n`` and ``E = [E_0, delta I]``. Zero otherwise.
    """

    def __init__(
        self,
        A_cl: FloatArray,
        W: Polytope,
        s: int,
        alpha: float,
        eps: float,
        alpha_history: FloatArray,
        M: FloatArray | None = None,
        t: FloatArray | None = None,
        *,
        E: FloatArray | None = None,
        inflation: float = 0.0,
    ) -> None:
        self.A_cl = A_cl
        self.W = W
        self.E = E
        self.inflation = float(inflation)
        self.s = int(s)
        self.alpha = float(alpha)
        self.eps = float(eps)
        self.alpha_history = alpha_history
        n = A_cl.shape[0]
        self._M = np.eye(n) if M is None else M
        self._t = np.zeros(self._M.shape[0]) if t is None else t
        powers = [np.eye(n) if E is None else E]
        for _ in range(1, self.s):
            powers.append(A_cl @ powers[-1])
        # Generators M A^i E, i < s, shape (s, dim, p).
        self._G = np.array([self._M @ Ai for Ai in powers])

    @property
    def dim(self) -> int:
        return int(self._M.shape[0])

    @property
    def generators(self) -> FloatArray:
        """:math:`G_i = (1-\\alpha)^{-1} M A^i E`, shape ``(s, dim, p)``: the set is
        :math:`\\{t + \\sum_i G_i w_i : w_i \\in W\\}` (the lifted form, any dimension)."""
        return self._G / (1.0 - self.alpha)

    @property
    def offset(self) -> FloatArray:
        """The translation :math:`t` of the set (zero unless built by :meth:`affine_map`)."""
        return self._t.copy()

    def __repr__(self) -> str:
        return f"OuterMRPI(dim={self.dim}, s={self.s}, alpha={self.alpha:.3g})"

    def support(self, d: ArrayLike) -> Any:
        """:math:`h(d) = t^\\top d + (1 - \\alpha)^{-1} \\sum_{i<s} h_W((M A^i E)^\\top d)`.

        No vertex enumeration: one batched call to ``W.support`` with ``s k`` directions.
        """
        D, single = self._directions("d", d)
        k = D.shape[0]
        dirs = np.einsum("kp,spq->skq", D, self._G).reshape(-1, self._G.shape[2])
        hw = np.asarray(self.W.support(dirs)).reshape(self.s, k)
        vals = D @ self._t + hw.sum(axis=0) / (1.0 - self.alpha)
        return float(vals[0]) if single else vals

    def contains(self, x: ArrayLike, tol: float = 1e-9) -> Any:
        """Membership by a feasibility LP in the lifted form.

        :math:`x` belongs to the set iff there are :math:`w_0, \\dots, w_{s-1}` with
        :math:`H_W w_i \\le h_W + tol` and :math:`\\sum_i M A^i E w_i = (1 - \\alpha)(x - t)`.
        """
        X, single = self._points("x", x)
        p = self._G.shape[2]
        HW, hW = np.asarray(self.W.H), np.asarray(self.W.h)
        A_ub = sp.block_diag([sp.csr_matrix(HW)] * self.s, format="csr")
        b_ub = np.tile(hW + tol, self.s)
        A_eq = np.hstack(list(self._G))
        out = np.empty(X.shape[0], dtype=bool)
        for j, xj in enumerate(X):
            res = linprog(
                np.zeros(self.s * p),
                A_ub=A_ub,
                b_ub=b_ub,
                A_eq=A_eq,
                b_eq=(1.0 - self.alpha) * (xj - self._t),
                bounds=(None, None),
                method="highs",
                options=_LP_OPTIONS,
            )
            if res.status not in (0, 2):  # pragma: no cover
                raise SetError(f"OuterMRPI.contains: LP failed ({res.message})")
            out[j] = res.status == 0
        return bool(out[0]) if single else out

    def affine_map(self, M: ArrayLike, t: ArrayLike | None = None) -> OuterMRPI:
        """Image :math:`M Z + t`, kept in the lifted form (exact, any ``M``)."""
        Mm = as_matrix("M", M, (None, self.dim))
        tv = np.zeros(Mm.shape[0]) if t is None else as_vector("t", t, Mm.shape[0])
        return OuterMRPI(
            self.A_cl,
            self.W,
            self.s,
            self.alpha,
            self.eps,
            self.alpha_history,
            M=Mm @ self._M,
            t=Mm @ self._t + tv,
            E=self.E,
            inflation=self.inflation,
        )

    def is_empty(self) -> bool:
        """Always False (it contains :math:`t`)."""
        return False

    def to_polytope(self, max_dim: int = 4, max_vertices: int = 5000) -> Polytope:
        """H-representation (with vertices) of the set, for low dimensions.

        Vertices of :math:`F_s` are built term by term, :math:`V \\leftarrow
        \\operatorname{vert}(V \\oplus A^i \\operatorname{vert}(E W))`, pruning with qhull after
        each step; then scaled by :math:`(1 - \\alpha)^{-1}` and mapped. Each step handles at
        most ``max_vertices`` times the vertex count of :math:`E W` points, so the work is
        bounded by ``s`` such hulls.

        Raises
        ------
        SetError
            If the state dimension exceeds ``max_dim``, or if the partial sum gets more than
            ``max_vertices`` vertices (the vertex count of a sum of ``s`` polytopes grows
            like a power of ``s``): use :meth:`support`, :meth:`contains` or the lifted form
            :attr:`generators` instead.
        """
        n = self.A_cl.shape[0]
        if n > max_dim:
            raise SetError(
                f"to_polytope: dimension {n} > max_dim = {max_dim}; vertex enumeration of the "
                "Minkowski sum is too expensive, use support() or contains() instead"
            )
        if int(max_vertices) != max_vertices or max_vertices < 1:
            raise ValidationError(f"max_vertices must be a positive integer, got {max_vertices!r}")
        VD = self.W.vertices() if self.E is None else self.W.vertices() @ self.E.T
        VD = _hull_vertices(VD)
        V = np.zeros((1, n))
        Ai = np.eye(n)
        for i in range(self.s):
            S = (V[:, None, :] + (VD @ Ai.T)[None, :, :]).reshape(-1, n)
            V = _hull_vertices(S)
            if V.shape[0] > max_vertices:
                raise SetError(
                    f"to_polytope: the Minkowski sum has {V.shape[0]} vertices after {i + 1} "
                    f"of its s = {self.s} terms, more than max_vertices = {max_vertices}; "
                    "use support(), contains() or the lifted form (generators, W) instead "
                    "(TubeMPC: initial_constraint='lifted'), or raise max_vertices"
                )
            Ai = self.A_cl @ Ai
        V = V / (1.0 - self.alpha)
        return Polytope.from_vertices(V @ self._M.T + self._t)

    def plot(self, ax: Any = None, **kwargs: Any) -> Any:
        """Draw the (2-D) set via :meth:`to_polytope`."""
        return self.to_polytope().plot(ax=ax, **kwargs)


def _origin_in_interior(W: Polytope) -> bool:
    """True if ``0`` is an interior point of ``W`` (every irredundant ``h_i > 0``)."""
    Wr = W.remove_redundant()
    g = np.asarray(Wr.h)
    return bool(g.size and np.all(g > 1e-12 * max(1.0, float(np.max(np.abs(g))))))


def _power_sum_bound(A: FloatArray, max_terms: int) -> float | None:
    """An upper bound on :math:`\\sum_{i \\ge 0} \\|A^i\\|_\\infty`, or None.

    With :math:`T` the first power where :math:`q = \\|A^T\\|_\\infty \\le 1/2`,
    :math:`\\sum_{i \\ge 0} \\|A^i\\| \\le (1 - q)^{-1} \\sum_{i<T} \\|A^i\\|`
    (submultiplicativity of the induced norm).
    None if no :math:`T \\le` ``max_terms`` exists (a slow pole).
    """
    n = A.shape[0]
    Ai = np.eye(n)
    partial = 0.0
    for _ in range(int(max_terms)):
        q = float(np.max(np.abs(Ai).sum(axis=1)))
        if partial > 0.0 and q <= 0.5:
            return partial / (1.0 - q)
        partial += q
        Ai = A @ Ai
    return None


def _slow_pole_message(
    A: FloatArray, alpha: float, M: float, increment: float, eps: float, max_s: int
) -> str:
    """Why ``s`` exceeded ``max_s``: the slowest pole, the ``s`` it needs, what to change.

    The needed ``s`` is extrapolated with the slowest modulus :math:`r`: :math:`\alpha`
    decays like :math:`r^s` and :math:`M(s)` tends to about :math:`M + m \\, r / (1 - r)`,
    :math:`m` its last increment.
    """
    lam = np.linalg.eigvals(A)
    k = int(np.argmax(np.abs(lam)))
    r = float(np.abs(lam[k]))
    pole = f"{lam[k].real:.6g}" if abs(lam[k].imag) < 1e-12 else f"{lam[k]:.6g}"
    need = "more terms are"
    if 0.0 < r < 1.0 and np.isfinite(alpha) and alpha > 0.0:
        target = eps / (eps + M + increment * r / (1.0 - r))
        if alpha > target:
            need = f"about s = {max_s + int(np.ceil(np.log(target / alpha) / np.log(r)))} is"
    return (
        f"mrpi_outer: no s <= max_s = {max_s} satisfies the stopping test (last alpha = "
        f"{alpha:.3g}, needed <= {eps / (eps + M):.3g}). The slowest closed-loop pole {pole} "
        f"(modulus {r:.6g}) makes s large: the terms A_cl^s W shrink like {r:.4g}^s, so "
        f"{need} needed. A faster feedback K helps (e.g. a larger Q or a smaller R in the "
        "LQR design moves this pole towards the origin); otherwise increase max_s (an "
        "argument of TubeMPC and RigidTube too) or eps"
    )


def mrpi_outer(
    A_cl: ArrayLike,
    W: Polytope,
    eps: float = 5e-5,
    max_s: int = 200,
    *,
    E: ArrayLike | None = None,
) -> OuterMRPI:
    """Outer :math:`\\varepsilon`-approximation of the minimal RPI set (RKKM05).

    For :math:`x^+ = A x + E w`, :math:`w \\in W` (``E`` the identity by default), with
    :math:`D = E W` and :math:`F_s = \\bigoplus_{i<s} A^i D`: for :math:`s = 1, 2, \\dots`
    compute an :math:`\\alpha(s)` with :math:`A^s D \\subseteq \\alpha(s) D` and

    .. math::

        M(s) = \\max_j \\max\\Big\\{\\sum_{i<s} h_D((A^i)^\\top e_j),
        \\sum_{i<s} h_D(-(A^i)^\\top e_j)\\Big\\},

    and stop at the first :math:`s` with :math:`\\alpha(s) \\le \\varepsilon /
    (\\varepsilon + M(s))`. Then :math:`F(\\alpha, s) = (1 - \\alpha)^{-1} F_s` is RPI and
    :math:`F_\\infty \\subseteq F(\\alpha, s) \\subseteq F_\\infty \\oplus
    B_\\infty(\\varepsilon)` (Raković, Kerrigan, Kouramas, Mayne, "Invariant approximations
    of the minimal robust positively invariant set", IEEE TAC 50(3):406-410, 2005).

    * If :math:`D = \\{x : f_i^\\top x \\le g_i\\}` has the origin in its interior (``E``
      None or square invertible): RKKM05's :math:`\\alpha^o(s) = \\max_i
      h_D((A^s)^\\top f_i) / g_i`, the smallest such :math:`\\alpha`.
    * Otherwise (a flat :math:`E W`, e.g. ``E`` of shape ``(n, 1)``, or the origin on the
      boundary of :math:`W`) no :math:`\\alpha` with :math:`A^s D \\subseteq \\alpha D` need
      exist. Then :math:`D` is inflated to :math:`D_\\delta = E W \\oplus \\delta
      B_\\infty`, which has the origin in its interior, and the recursion runs on
      :math:`D_\\delta` with :math:`\\alpha(s) = \\max_j h_{D_\\delta}(\\pm (A^s)^\\top e_j) /
      \\delta` (then :math:`A^s D_\\delta \\subseteq \\alpha \\delta B_\\infty \\subseteq
      \\alpha D_\\delta`) and accuracy :math:`\\varepsilon / 2`. The result is RPI for
      :math:`D_\\delta \\supseteq E W`, hence for :math:`E W`; with :math:`\\delta =
      \\varepsilon / (2 \\sum_i \\|A^i\\|_\\infty)` the inflation adds at most
      :math:`\\delta F_\\infty(B_\\infty) \\subseteq B_\\infty(\\varepsilon/2)`, so the
      bound :math:`F(\\alpha, s) \\subseteq F_\\infty \\oplus B_\\infty(\\varepsilon)` still
      holds, whatever the dimension of the true mRPI set.

    Parameters
    ----------
    A_cl : array_like, shape (n, n)
        Closed-loop matrix, Schur stable (else :class:`ValidationError`).
    W : Polytope
        Compact disturbance set containing the origin (else :class:`SetError`), in ``R^p``.
    eps : float
        Accuracy :math:`\\varepsilon > 0` in the infinity norm.
    max_s : int
        Upper bound on :math:`s` (:class:`SetError` if reached; the message names the
        closed-loop pole that makes :math:`s` large).
    E : array_like, shape (n, p), optional
        Disturbance input matrix (default: the identity, ``p = n``).

    Returns
    -------
    OuterMRPI
        The set, with its ``s``, ``alpha`` and ``alpha_history``.
    """
    A = as_square("A_cl", A_cl)
    n = A.shape[0]
    if not isinstance(W, Polytope):
        raise SetError(f"W must be a Polytope, got {type(W).__name__}")
    Em = None if E is None else as_matrix("E", E, (n, None))
    if Em is None:
        _check_set("W", W, n)
    elif W.dim != Em.shape[1]:
        raise DimensionError(
            f"W has dimension {W.dim}, but E has {Em.shape[1]} columns (x+ = A x + E w)"
        )
    eps = float(eps)
    if not np.isfinite(eps) or eps <= 0:
        raise ValidationError(f"eps must be a finite positive number, got {eps!r}")
    if int(max_s) != max_s or max_s < 1:
        raise ValidationError(f"max_s must be a positive integer, got {max_s!r}")
    _check_schur("A_cl", A)
    if W.is_empty():
        raise SetError("W is empty")
    if not W.is_bounded():
        raise SetError("W must be bounded (compact disturbance set)")
    if Em is not None and Em.shape[1] == n and np.linalg.cond(Em) < 1e12:
        W, Em = W.affine_map(Em), None  # exact by substitution: E W = {x : H E^{-1} x <= h}
    if not W.contains(np.zeros(W.dim), tol=1e-12 * max(1.0, float(np.max(np.abs(W.h))))):
        raise SetError(
            "W must contain the origin (the mRPI set of RKKM05 is the limit of sums of sets "
            "that contain it); shift the disturbance set or model its mean separately"
        )
    if Em is None and _origin_in_interior(W):
        return _rkkm(A, W, None, eps, int(max_s), None, eps)
    return _rkkm_inflated(A, W, Em, eps, int(max_s))


def _rkkm(
    A: FloatArray,
    W: Polytope,
    E: FloatArray | None,
    eps: float,
    max_s: int,
    delta: float | None,
    eps_requested: float,
) -> OuterMRPI:
    """The RKKM05 recursion on :math:`D = E W`.

    ``delta`` None: :math:`\\alpha(s) = \\max_i h_D((A^s)^\\top f_i) / g_i` over the rows of
    ``W`` (``E`` is None and ``0 in int W``). Else :math:`D \\supseteq \\delta B_\\infty` and
    :math:`\\alpha(s) = \\max_j h_D(\\pm (A^s)^\\top e_j) / \\delta`.
    """
    n = A.shape[0]

    def h_D(dirs: FloatArray) -> FloatArray:  # rows d^T -> h_W(E^T d)
        return np.asarray(W.support(dirs if E is None else dirs @ E))

    I = np.eye(n)
    Epm = np.vstack([I, -I])
    if delta is None:
        Wr = W.remove_redundant()
        f, g = np.asarray(Wr.H), np.asarray(Wr.h)
    Ai = np.eye(n)  # A^{s-1} at the top of the loop
    sums = np.zeros(2 * n)
    history: list[float] = []
    Ms = increment = 0.0
    for s in range(1, max_s + 1):
        sums += h_D(Epm @ Ai)  # adds h_D(±(A^{s-1})^T e_j)
        As = A @ Ai
        if delta is None:
            alpha = float(np.max(h_D(f @ As) / g))
        else:
            alpha = float(np.max(h_D(Epm @ As)) / delta)
        history.append(alpha)
        increment = float(np.max(sums)) - Ms
        Ms = float(np.max(sums))
        if alpha <= eps / (eps + Ms):
            history_arr = np.array(history)
            inflation = 0.0 if delta is None else delta
            return OuterMRPI(A, W, s, alpha, eps_requested, history_arr, E=E, inflation=inflation)
        Ai = As
    raise SetError(_slow_pole_message(A, history[-1], Ms, increment, eps, max_s))


def _rkkm_inflated(
    A: FloatArray, W: Polytope, E: FloatArray | None, eps: float, max_s: int
) -> OuterMRPI:
    """RKKM05 on :math:`E W \\oplus \\delta B_\\infty` at accuracy :math:`\\varepsilon/2`,
    written as :math:`[E, \\delta I]\\,(W \\times [-1, 1]^n)`."""
    n = A.shape[0]
    bound = _power_sum_bound(A, 10 * max_s)
    if bound is None:
        raise SetError(_slow_pole_message(A, np.inf, 0.0, 0.0, eps, max_s))
    delta = 0.5 * eps / bound
    E0 = np.eye(n) if E is None else E
    Et = np.hstack([E0, delta * np.eye(n)])
    Wt = Polytope.product(W, Polytope.box(-np.ones(n), np.ones(n)))
    return _rkkm(A, Wt, Et, 0.5 * eps, max_s, delta, eps)


def _max_invariant(
    A: FloatArray,
    X: Polytope,
    W: ConvexSet | None,
    max_iter: int,
    tol: float,
    who: str,
) -> Polytope:
    n = A.shape[0]
    if int(max_iter) != max_iter or max_iter < 1:
        raise ValidationError(f"max_iter must be a positive integer, got {max_iter!r}")
    if X.is_empty():
        raise SetError("X is empty")
    H0 = np.asarray(X.H)
    h0 = np.asarray(X.h)
    if H0.shape[0] == 0:
        return Polytope(H0, h0)
    Hk = H0.copy()  # rows of H A^k
    hk = h0.copy()  # h - sum_{i<k} h_W((A^i)^T H_j^T)
    Hi_for_w = H0.copy()  # rows H A^i for the disturbance sums
    O = Polytope(H0, h0)
    for _ in range(int(max_iter)):
        if W is not None:
            hk = hk - np.asarray(W.support(Hi_for_w))
            Hi_for_w = Hi_for_w @ A
        Hk = Hk @ A
        if O.is_empty():
            break
        vals = np.asarray(O.support(Hk))
        viol = vals > hk + tol * np.maximum(1.0, np.abs(hk))
        if not np.any(viol):
            return O.remove_redundant()
        O = Polytope(np.vstack([O.H, Hk[viol]]), np.concatenate([O.h, hk[viol]]))
        if O.n_constraints > 20 * H0.shape[0] + 20 * n:
            O = O.remove_redundant() if not O.is_empty() else O
    if O.is_empty():
        raise SetError(
            f"{who}: the invariant set is empty"
            + (" (the disturbance set W is too large for X)" if W is not None else "")
        )
    raise SetError(
        f"{who}: not finitely determined within max_iter = {max_iter} iterations; increase "
        "max_iter, or check that A_cl is stable and X is bounded"
    )


def max_positively_invariant(
    A_cl: ArrayLike, X: Polytope, max_iter: int = 200, tol: float = 1e-9
) -> Polytope:
    """Maximal positively invariant set of :math:`x^+ = A x` in :math:`X` (Gilbert-Tan 1991).

    .. math::

        O_\\infty = \\{x : A^k x \\in X \\ \\forall k \\ge 0\\}
                  = \\{x : H A^k x \\le h,\\ k = 0, \\dots, k^*\\}.

    :math:`O_{k+1} = O_k \\cap \\{x : H A^{k+1} x \\le h\\}`; the recursion stops when all the
    new rows are redundant, :math:`h_{O_k}((H_j A^{k+1})^\\top) \\le h_j`, and then
    :math:`O_\\infty = O_k` (finite determination). Only violated rows are added; the result
    has its redundant rows removed.

    Raises
    ------
    SetError
        If ``X`` or the result is empty, or if the recursion has not stopped after
        ``max_iter`` steps (not finitely determined: e.g. ``A_cl`` not stable or ``X``
        unbounded in unobservable directions).
    """
    A = as_square("A_cl", A_cl)
    if not isinstance(X, Polytope):
        raise SetError(f"X must be a Polytope, got {type(X).__name__}")
    _check_set("X", X, A.shape[0])
    return _max_invariant(A, X, None, max_iter, tol, "max_positively_invariant")


def max_robust_positively_invariant(
    A_cl: ArrayLike, X: Polytope, W: ConvexSet, max_iter: int = 200, tol: float = 1e-9
) -> Polytope:
    """Maximal robust positively invariant set of :math:`x^+ = A x + w`, :math:`w \\in W`.

    .. math::

        O_\\infty = \\{x : A^k x \\in X \\ominus F_k \\ \\forall k \\ge 0\\}, \\qquad
        F_k = \\bigoplus_{i<k} A^i W,

    i.e. rows :math:`H_j A^k x \\le h_j - \\sum_{i<k} h_W((A^i)^\\top H_j^\\top)`; the
    tightening uses only support functions of ``W`` (any :class:`ConvexSet`). Stops, as in
    :func:`max_positively_invariant`, when the new rows are redundant; the set found then
    satisfies :math:`A O \\oplus W \\subseteq O \\subseteq X` and contains every RPI subset
    of ``X``.

    Raises
    ------
    SetError
        If the result is empty (``W`` too large), or not finitely determined in ``max_iter``.
    """
    A = as_square("A_cl", A_cl)
    if not isinstance(X, Polytope):
        raise SetError(f"X must be a Polytope, got {type(X).__name__}")
    _check_set("X", X, A.shape[0])
    _check_set("W", W, A.shape[0])
    if W.is_empty():
        raise SetError("W is empty")
    return _max_invariant(A, X, W, max_iter, tol, "max_robust_positively_invariant")
