"""The tube contract and what every tube shares: protocols, argument checks, emptiness check.

:class:`SupportSet` and :class:`Tube` are the protocols the controllers rely on;
:func:`check_nonempty` proves (or refutes, with the conflicting rows) that the tightened sets
are nonempty. The underscored helpers are shared by the tube modules of :mod:`robmpc.tubes`.
"""

from __future__ import annotations

import math
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linprog

from robmpc._validation import as_matrix, as_vector
from robmpc.exceptions import TighteningError, ValidationError

FloatArray = NDArray[np.float64]


@runtime_checkable
class SupportSet(Protocol):
    """Anything with a support function ``support(d)``: ``(n,) -> float``, ``(k, n) -> (k,)``."""

    def support(self, d: Any) -> Any:  # pragma: no cover - protocol
        """Return :math:`h_S(d) = \\sup_{s \\in S} d^T s` (row-wise for a 2-D ``d``)."""
        ...


@runtime_checkable
class Tube(Protocol):
    """The contract every tube satisfies (what controllers rely on).

    Attributes
    ----------
    input_parametrization : str
        ``"feedback"``: real input ``u = ū - K (x - z)``; ``"open_loop"``: ``u = ū``.
    """

    input_parametrization: str

    def state_margins(self, F: ArrayLike, horizon: int) -> FloatArray:  # pragma: no cover
        """Margins ``(N+1, m_x)`` of the rows of ``F`` at stages ``0..N``."""
        ...

    def input_margins(self, G: ArrayLike, horizon: int) -> FloatArray:  # pragma: no cover
        """Margins ``(N, m_u)`` of the rows of ``G`` at stages ``0..N-1``."""
        ...


class _VertexSet:
    """A finite point set (its convex hull) given by vertices ``(k, n)``, as a support set."""

    def __init__(self, vertices: FloatArray) -> None:
        self.vertices_ = vertices
        self.dim = vertices.shape[1]

    def support(self, d: ArrayLike) -> Any:
        d = np.asarray(d, dtype=float)
        vals = np.max(np.atleast_2d(d) @ self.vertices_.T, axis=1)
        return float(vals[0]) if d.ndim == 1 else vals

    def vertices(self) -> FloatArray:
        return self.vertices_


def _as_support_set(name: str, S: Any) -> Any:
    """Accept a set with ``.support`` or an array of vertices ``(k, n)``."""
    if hasattr(S, "support") and callable(S.support):
        return S
    try:
        V = np.asarray(S, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValidationError(
            f"{name} must be a set with a support(d) method (robmpc.Polytope, Ellipsoid, ...) "
            f"or an array of vertices (k, n); got {type(S).__name__}"
        ) from exc
    V = as_matrix(name, V)
    return _VertexSet(V)


def _support_rows(name: str, S: Any, D: FloatArray) -> FloatArray:
    """Support function of ``S`` at every row of ``D`` ``(k, n)`` -> ``(k,)``."""
    if D.shape[0] == 0:
        return np.zeros(0)
    vals = np.asarray(S.support(D), dtype=float)
    if vals.shape != (D.shape[0],):  # a set that only supports one direction at a time
        vals = np.array([float(S.support(d)) for d in D])
    if np.any(np.isnan(vals)):
        raise ValidationError(f"the support function of {name} returned NaN")
    if np.any(np.isposinf(vals)):
        raise ValidationError(
            f"{name} is unbounded in a constraint direction (support = +inf); "
            "use a compact disturbance set"
        )
    return vals


def _check_horizon(horizon: int) -> int:
    if isinstance(horizon, bool) or not isinstance(horizon, int | np.integer):
        raise ValidationError(f"horizon must be an integer >= 1, got {horizon!r}")
    if horizon < 1:
        raise ValidationError(f"horizon must be >= 1, got {horizon}")
    return int(horizon)


def _rows(name: str, M: ArrayLike, n: int | None) -> FloatArray:
    """Constraint rows ``(m, n)``; a 1-D array is one row."""
    arr = np.asarray(M, dtype=float)
    if arr.ndim == 1 and n is not None and arr.shape[0] == n:
        arr = arr.reshape(1, -1)
    if arr.ndim == 2 and arr.shape[0] == 0 and n is not None:
        arr = arr.reshape(0, n)
    return as_matrix(name, arr, (None, n))


def _geometric_sums(rate: float, horizon: int) -> FloatArray:
    r"""Return :math:`(\sum_{i<k} \text{rate}^i)_{k=0..N}` (exact for rate = 1)."""
    powers = rate ** np.arange(horizon, dtype=float)
    return np.concatenate([[0.0], np.cumsum(powers)])


def _matrix_powers(A: FloatArray, count: int) -> FloatArray:
    """Stack ``(count, n, n)`` of ``A^0, ..., A^{count-1}``."""
    n = A.shape[0]
    out = np.empty((count, n, n))
    M = np.eye(n)
    for i in range(count):
        out[i] = M
        M = A @ M
    return out


def _check_positive(name: str, value: float, *, strict: bool) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ValidationError(f"{name} must be a real number, got {value!r}") from exc
    if not math.isfinite(v) or (v <= 0 if strict else v < 0):
        rel = "> 0" if strict else ">= 0"
        raise ValidationError(f"{name} must be finite and {rel}, got {value!r}")
    return v


def _check_rate(name: str, rho: float) -> float:
    try:
        v = float(rho)
    except (TypeError, ValueError) as exc:
        raise ValidationError(f"{name} must be a real number in [0, 1), got {rho!r}") from exc
    if not (0.0 <= v < 1.0):
        raise ValidationError(
            f"{name} must lie in [0, 1) (a contraction rate), got {rho!r}; for rates >= 1 "
            "use a LipschitzTube"
        )
    return v


def _fmt(values: ArrayLike, limit: int = 8) -> str:
    arr = np.atleast_1d(np.asarray(values, dtype=float))
    if arr.size > limit:
        head = ", ".join(f"{v:.4g}" for v in arr[:limit])
        return f"[{head}, ... ({arr.size} values)]"
    return "[" + ", ".join(f"{v:.4g}" for v in arr) + "]"


def check_nonempty(
    F: ArrayLike,
    f: ArrayLike,
    margins: ArrayLike,
    *,
    name: str = "state",
    tol: float = 1e-9,
) -> FloatArray:
    r"""Check that every tightened set :math:`\{z : F z \le f - m_k\}` is nonempty.

    For each stage ``k`` (each row of ``margins``) solve the Chebyshev-ball LP

    .. math::

        r_k = \max_{z, r}\; r \quad \text{s.t.}\quad F_j z + \|F_j\|_2\, r \le f_j - m_{k,j},

    with :math:`r` free. The tightened set is nonempty iff :math:`r_k \ge 0`; then :math:`r_k`
    is the radius of the largest Euclidean ball inside it (``inf`` if unbounded). When
    :math:`r_k < 0` the LP duals :math:`\lambda \ge 0` are a Farkas certificate
    (:math:`\lambda^T F = 0`, :math:`\lambda^T (f - m_k) < 0`); the rows with
    :math:`\lambda_j > 0` are the conflicting constraints named in the error. Solved with
    scipy's HiGHS.

    Parameters
    ----------
    F : array_like, shape (m, n)
        Constraint rows.
    f : array_like, shape (m,)
        Right-hand sides (``+inf`` allowed: no constraint).
    margins : array_like, shape (K, m) or (m,)
        Margins per stage (e.g. ``tube.state_margins(F, N)``).
    name : str
        What the constraints are (``"state"``, ``"input"``, ``"terminal"``), for the message.
    tol : float
        A radius ``>= -tol`` counts as nonempty (a degenerate set, e.g. a single point).

    Returns
    -------
    ndarray, shape (K,)
        Chebyshev radius of each tightened set.

    Raises
    ------
    TighteningError
        If a tightened set is empty; the message names the stage, the conflicting rows,
        their bounds and margins.
    """
    F = np.asarray(F, dtype=float)
    F = as_matrix("F", F.reshape(1, -1) if F.ndim == 1 else F)
    m, n = F.shape
    f = as_vector("f", f, m, allow_inf=True)
    M = np.asarray(margins, dtype=float)
    if M.ndim == 1:
        M = M.reshape(1, -1)
    M = as_matrix("margins", M, (None, m))
    norms = np.linalg.norm(F, axis=1)
    radii = np.empty(M.shape[0])
    cache: dict[bytes, float] = {}
    for k in range(M.shape[0]):
        b = f - M[k]
        key = b.tobytes()
        if key in cache:
            radii[k] = cache[key]
            continue
        finite = np.isfinite(b)
        zero = norms <= 1e-14 * max(1.0, float(np.max(norms, initial=0.0)))
        bad_zero = np.flatnonzero(zero & finite & (b < -tol))
        if bad_zero.size:
            j = int(bad_zero[0])
            raise TighteningError(
                f"tightened {name} constraints at stage {k} are empty: row {j} reads "
                f"0 <= {f[j]:.4g} - {M[k, j]:.4g} = {b[j]:.4g} < 0; margins at stage {k}: "
                f"{_fmt(M[k])}"
            )
        rows = np.flatnonzero(finite & ~zero)
        if rows.size == 0:
            radii[k] = cache[key] = math.inf
            continue
        A_ub = np.hstack([F[rows], norms[rows, None]])
        c = np.zeros(n + 1)
        c[-1] = -1.0
        res = linprog(c, A_ub=A_ub, b_ub=b[rows], bounds=[(None, None)] * (n + 1), method="highs")
        if res.status == 3:  # unbounded: arbitrarily large balls fit
            radii[k] = cache[key] = math.inf
            continue
        if res.status != 0:
            raise TighteningError(
                f"the Chebyshev LP for the tightened {name} set at stage {k} failed "
                f"({res.message}); margins at stage {k}: {_fmt(M[k])}"
            )
        r = float(-res.fun)
        radii[k] = cache[key] = r
        if r < -tol:
            lam = -np.asarray(res.ineqlin.marginals, dtype=float)
            active = rows[lam > 1e-9 * max(1.0, float(np.max(lam)))]
            parts = ", ".join(
                f"row {j}: {f[j]:.4g} - margin {M[k, j]:.4g} = {b[j]:.4g}" for j in active[:6]
            )
            raise TighteningError(
                f"tightened {name} constraints at stage {k} are empty (Chebyshev radius "
                f"{r:.4g} < 0): the conflicting rows are {[int(j) for j in active]} ({parts}). "
                f"Margins at stage {k}: {_fmt(M[k])}. The disturbance set is too large for "
                "these constraints (or the tube grows too fast: shorten the horizon, use "
                "feedback or a smaller disturbance bound)."
            )
    return radii


class _TubeBase:
    """Shared helpers: tightened right-hand sides with an emptiness check."""

    input_parametrization: str = "feedback"

    def state_margins(self, F: ArrayLike, horizon: int) -> FloatArray:  # pragma: no cover
        raise NotImplementedError

    def input_margins(self, G: ArrayLike, horizon: int) -> FloatArray:  # pragma: no cover
        raise NotImplementedError

    def tighten_states(
        self, F: ArrayLike, f: ArrayLike, horizon: int, *, check: bool = True
    ) -> FloatArray:
        """Tightened right-hand sides ``f - state_margins(F, horizon)``, shape ``(N+1, m_x)``.

        With ``check=True`` (default) :func:`check_nonempty` raises :class:`TighteningError`
        when a tightened set is empty.
        """
        margins = self.state_margins(F, horizon)
        f = as_vector("f", f, margins.shape[1], allow_inf=True)
        if check:
            check_nonempty(F, f, margins, name="state")
        return f[None, :] - margins

    def tighten_inputs(
        self, G: ArrayLike, g: ArrayLike, horizon: int, *, check: bool = True
    ) -> FloatArray:
        """Tightened right-hand sides ``g - input_margins(G, horizon)``, shape ``(N, m_u)``.

        The rows apply to the nominal input ``ū_k`` (see :attr:`input_parametrization`).
        """
        margins = self.input_margins(G, horizon)
        g = as_vector("g", g, margins.shape[1], allow_inf=True)
        if check:
            check_nonempty(G, g, margins, name="input")
        return g[None, :] - margins


def _as_gain(K: ArrayLike | None, nx: int | None) -> FloatArray | None:
    if K is None:
        return None
    arr = np.asarray(K, dtype=float)
    if arr.ndim == 1:
        arr = arr.reshape(1, -1)
    return as_matrix("K", arr, (None, nx))
