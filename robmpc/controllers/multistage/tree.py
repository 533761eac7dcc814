r"""The scenario tree of multi-stage MPC (docs/theory.md §8.1).

A *realization* is one value :math:`(\theta_r, w_r)` of the uncertainty: a vertex of the
parameter set, a vertex of the disturbance set, or a pair of both (their Cartesian
product). With :math:`M` realizations and the robust horizon :math:`R` (``1 <= R <= N``) the
tree branches into :math:`M` children at each node of depths :math:`0..R-1`; a node of depth
:math:`k \ge R` has a single child with the realization of its own incoming edge, so each of
the :math:`S = M^R` scenarios keeps its last branch's realization constant until the end of
the horizon (Lucia, Finkler & Engell 2013, §3).

Nodes are numbered breadth-first: the root is node 0, the nodes of depth ``k`` come before
those of depth ``k + 1``, so the ``n_inner`` nodes of depths ``0..N-1`` (those that carry an
input) are the first ones and the leaves (depth ``N``) the last ``S``. The children of a node
are ordered by realization index, so scenario ``s`` (leaf ``n_nodes - S + s``) is the path
whose realizations, read from the root, are the base-``M`` digits of ``s``; scenario 0 takes
realization 0 at every branching.

Public names: :class:`ScenarioTree`, :func:`scenario_tree`, :func:`realizations`,
:func:`set_points`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc._validation import as_vector
from robmpc.exceptions import DimensionError, SetError, ValidationError

__all__ = ["MAX_TREE_NODES", "ScenarioTree", "realizations", "scenario_tree", "set_points"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

#: Largest number of tree nodes :func:`scenario_tree` builds (a guard against ``M^R`` blowing up).
MAX_TREE_NODES = 200_000


@dataclass(frozen=True, eq=False)
class ScenarioTree:
    r"""A scenario tree over ``M`` realizations with horizon ``N`` and robust horizon ``R``.

    Attributes
    ----------
    horizon, robust_horizon : int
        ``N`` and ``R``.
    theta : (M, ntheta) ndarray
        Parameter value of each realization (``ntheta = 0`` without parameters).
    w : (M, nw) ndarray
        Disturbance value of each realization (``nw = 0`` without disturbances).
    parent : (n_nodes,) ndarray of int
        Parent of each node (-1 for the root).
    depth : (n_nodes,) ndarray of int
    realization : (n_nodes,) ndarray of int
        Realization on the edge into each node (-1 for the root).
    paths : (S, N+1) ndarray of int
        The nodes of each scenario, root first.
    weights : (S,) ndarray
        Scenario weights, nonnegative, summing to 1.
    node_weights : (n_nodes,) ndarray
        Sum of the weights of the scenarios through each node (1 at the root).
    """

    horizon: int
    robust_horizon: int
    theta: FloatArray
    w: FloatArray
    parent: IntArray
    depth: IntArray
    realization: IntArray
    paths: IntArray
    weights: FloatArray
    node_weights: FloatArray

    @property
    def n_realizations(self) -> int:
        """``M``, the branching factor at the first ``R`` stages."""
        return int(self.theta.shape[0])

    @property
    def n_scenarios(self) -> int:
        """``S = M^R``."""
        return int(self.paths.shape[0])

    @property
    def n_nodes(self) -> int:
        """All nodes, root and leaves included."""
        return int(self.parent.shape[0])

    @property
    def n_inner(self) -> int:
        """Nodes of depth ``< N`` (one input each); they are nodes ``0..n_inner-1``."""
        return self.n_nodes - self.n_scenarios

    @property
    def edges(self) -> IntArray:
        """The non-root nodes ``1..n_nodes-1`` (each node is the head of its incoming edge)."""
        return np.arange(1, self.n_nodes)

    def scenario_realizations(self) -> IntArray:
        """``(S, N)`` realization index of each scenario at each stage."""
        return np.asarray(self.realization[self.paths[:, 1:]])


def set_points(name: str, value: Any, dim: int | None) -> FloatArray:
    """The points of an uncertainty set: a polytope's vertices, or an ``(k, dim)`` array.

    Parameters
    ----------
    name : str
        Argument name for messages (``"parameter_set"``, ``"disturbance_set"``).
    value : Polytope or array_like
        A bounded :class:`robmpc.Polytope` (its vertices; a box gives its ``2^dim`` corners) or
        explicit points, one per row (a 1-D array is one point).
    dim : int or None
        Required dimension (None: any).

    Returns
    -------
    (k, dim) ndarray

    Raises
    ------
    DimensionError
        Wrong dimension, no points, or non-finite entries.
    SetError
        An unbounded or empty polytope, or a set without vertices (an ellipsoid).
    """
    if hasattr(value, "vertices") and callable(value.vertices):
        try:
            pts = np.asarray(value.vertices(), dtype=float)
        except SetError as exc:
            raise SetError(f"{name}: cannot enumerate its vertices ({exc})") from exc
    elif hasattr(value, "center") and hasattr(value, "shape"):
        raise SetError(
            f"{name} is an ellipsoid, which has no vertices; pass a robmpc.Polytope (e.g. its "
            "bounding box, Polytope.box(lo, hi)) or explicit points (k, dim)"
        )
    else:
        try:
            pts = np.asarray(value, dtype=float)
        except (TypeError, ValueError) as exc:
            raise DimensionError(
                f"{name} must be a robmpc.Polytope or an array of points (k, dim): {exc}"
            ) from exc
        if pts.ndim == 1:
            pts = pts[None, :]
    if pts.ndim != 2 or pts.shape[0] == 0:
        raise DimensionError(
            f"{name} gives no points (shape {pts.shape}); the scenario tree needs at least one "
            "realization: pass a nonempty polytope or an array (k, dim) with k >= 1"
        )
    if dim is not None and pts.shape[1] != dim:
        raise DimensionError(f"{name} has dimension {pts.shape[1]}, expected {dim}")
    if not np.all(np.isfinite(pts)):
        raise DimensionError(f"{name} has NaN or infinite entries")
    return pts


def realizations(
    theta_points: FloatArray | None,
    w_points: FloatArray | None,
    *,
    theta_nominal: FloatArray,
    nw: int,
    include_nominal: bool = False,
) -> tuple[FloatArray, FloatArray]:
    r"""The realizations ``(theta (M, ntheta), w (M, nw))``: the product of the two point sets.

    Parameter points vary slowest (realization ``i * k_w + j`` is ``(theta_i, w_j)``). A missing
    set contributes its nominal value (``theta_nominal``, ``w = 0``). With
    ``include_nominal=True`` the nominal realization ``(theta_nominal, 0)`` is put first (and
    not repeated), so that scenario 0 of the tree is the nominal prediction.
    """
    th = theta_nominal[None, :] if theta_points is None else theta_points
    ww = np.zeros((1, nw)) if w_points is None else w_points
    T = np.repeat(th, ww.shape[0], axis=0)
    W = np.tile(ww, (th.shape[0], 1))
    if include_nominal:
        nominal = np.concatenate([theta_nominal, np.zeros(nw)])
        both = np.hstack([T, W])
        keep = ~np.all(np.isclose(both, nominal[None, :], rtol=0.0, atol=1e-14), axis=1)
        T = np.vstack([theta_nominal[None, :], T[keep]])
        W = np.vstack([np.zeros((1, nw)), W[keep]])
    return np.asarray(T, dtype=float), np.asarray(W, dtype=float)


def scenario_tree(
    theta: FloatArray,
    w: FloatArray,
    horizon: int,
    robust_horizon: int,
    weights: ArrayLike | None = None,
) -> ScenarioTree:
    r"""Build the tree over the realizations ``(theta[r], w[r])`` (module docstring).

    Parameters
    ----------
    theta : (M, ntheta) ndarray
    w : (M, nw) ndarray
    horizon : int
        ``N >= 1``.
    robust_horizon : int
        ``1 <= R <= N``.
    weights : (S,) array_like, optional
        Scenario weights (nonnegative, positive sum; normalized to sum 1). Default equal.

    Returns
    -------
    ScenarioTree

    Raises
    ------
    ValidationError
        ``robust_horizon`` outside ``1..horizon``, bad weights, or a tree with more than
        :data:`MAX_TREE_NODES` nodes.
    DimensionError
        No realization, or ``weights`` of the wrong length.
    """
    N = int(horizon)
    M = int(theta.shape[0])
    if M == 0 or w.shape[0] != M:
        raise DimensionError(
            f"the scenario tree needs at least one realization (got {M} parameter and "
            f"{w.shape[0]} disturbance values); pass a nonempty parameter_set or disturbance_set"
        )
    if isinstance(robust_horizon, bool) or not isinstance(robust_horizon, (int, np.integer)):
        raise ValidationError(
            f"robust_horizon must be an integer in 1..N = 1..{N}, got {robust_horizon!r}"
        )
    R = int(robust_horizon)
    if not 1 <= R <= N:
        raise ValidationError(
            f"robust_horizon must satisfy 1 <= robust_horizon <= N = {N}, got {R}; the tree "
            "branches at the first robust_horizon stages of the horizon"
        )
    n_nodes = sum(M ** min(k, R) for k in range(N + 1))
    if n_nodes > MAX_TREE_NODES:
        raise ValidationError(
            f"the scenario tree with {M} realizations, robust_horizon={R} and N={N} has "
            f"{n_nodes} nodes (more than {MAX_TREE_NODES}); lower robust_horizon or use fewer "
            "vertices (e.g. a parameter_set with fewer uncertain directions)"
        )
    parent = np.empty(n_nodes, dtype=np.intp)
    depth = np.empty(n_nodes, dtype=np.intp)
    real = np.empty(n_nodes, dtype=np.intp)
    parent[0], depth[0], real[0] = -1, 0, -1
    frontier = np.array([0], dtype=np.intp)
    nxt = 1
    for k in range(N):
        if k < R:
            par = np.repeat(frontier, M)
            rr = np.tile(np.arange(M, dtype=np.intp), frontier.size)
        else:
            par = frontier
            rr = real[frontier]
        new = np.arange(nxt, nxt + par.size, dtype=np.intp)
        parent[new], depth[new], real[new] = par, k + 1, rr
        nxt += par.size
        frontier = new
    leaves = frontier
    S = leaves.size
    paths = np.empty((S, N + 1), dtype=np.intp)
    paths[:, N] = leaves
    for k in range(N - 1, -1, -1):
        paths[:, k] = parent[paths[:, k + 1]]
    if weights is None:
        wts = np.full(S, 1.0 / S)
    else:
        wts = as_vector("weights", weights, S)
        if not (np.all(np.isfinite(wts)) and np.all(wts >= 0) and wts.sum() > 0):
            raise ValidationError(
                "weights must be finite and nonnegative with a positive sum (one per scenario, "
                f"S = {S}), got {wts}"
            )
        wts = wts / wts.sum()
    node_w = np.zeros(n_nodes)
    np.add.at(node_w, paths.reshape(-1), np.repeat(wts, N + 1))
    for arr in (parent, depth, real, paths, wts, node_w, theta, w):
        arr.setflags(write=False)
    return ScenarioTree(N, R, theta, w, parent, depth, real, paths, wts, node_w)
