"""The 2-D feasible region of a controller: the result object and :func:`feasible_region`.

The region is computed in a plane ``x = c + S y`` (``S`` (nx, 2); the whole state space when
``nx = 2``) by one of two independent methods: the exact projection by support LPs
(:mod:`robmpc.studies.regions.projection`) or bisection along rays
(:mod:`robmpc.studies.regions.rays`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc._geometry import in_convex_polygon, polygon_area
from robmpc._validation import as_matrix, as_vector
from robmpc.backends import available_solvers
from robmpc.exceptions import DimensionError, OptionError, SetError, ValidationError
from robmpc.sets import Polytope
from robmpc.studies.regions.feasibility import FeasibilitySet, _has_qp, feasibility_set
from robmpc.studies.regions.projection import _project, _SupportOracle
from robmpc.studies.regions.rays import (
    _CallableFeasibility,
    _center_message,
    _FeasibilityOracle,
    _rays,
    controller_feasibility,
)
from robmpc.studies.regions.refine import refine_rays, uniform_rays

__all__ = ["FeasibleRegion", "feasible_region"]

FloatArray = NDArray[np.float64]
Method = Literal["projection", "rays"]
Refine = Literal["adaptive", "uniform"]


@dataclass(frozen=True, eq=False)
class FeasibleRegion:
    """A 2-D feasible region (or a 2-D slice ``x = origin + basis @ y`` of one).

    Attributes
    ----------
    vertices : (k, 2) ndarray
        Boundary polygon in plane coordinates ``y``, counter-clockwise (the exact vertices for
        ``method="projection"``, the ray boundary points for ``method="rays"``).
    area : float
        Area of the polygon (in ``y`` coordinates).
    method : str
        ``"projection"`` or ``"rays"``.
    area_bounds : (float, float)
        Proven ``(lower, upper)`` bounds on the true area (projection: inner and outer
        polygon; rays: polygon area and polygon plus the sectors between rays; with
        ``area_tol``: the inner and outer polygons of docs/theory.md §12, which also count the
        radial brackets, proven when the region is convex).
    error_bound : float
        ``area_bounds[1] - area_bounds[0]`` (see :attr:`relative_error`).
    n_problems : int
        LPs (projection) or feasibility problems (rays) solved.
    origin : (nx,) ndarray
    basis : (nx, 2) ndarray
    info : dict
        Method details: ``"rays"``, ``"center"``, ``"uncertain"`` (tests that gave no
        answer: a status that was neither success nor infeasibility, or a solve or controller
        step that raised; each counts as infeasible), ``"failures"`` (the first few of those
        that raised, as ``(x, message)``), ``"solver"``; with ``area_tol`` also
        ``"area_tol"``, ``"refine"``, ``"converged"`` (the tolerance was met within the
        budget), ``"assumption"`` (``"convex"``: what the bounds rest on), ``"proven"``
        (every test gave an answer: an uncertain test counts as infeasible and can make the
        outer bound too small) and ``"brackets"``
        (``(k, 3)``: angle, proven inside radius, proven outside radius of each ray).
    """

    vertices: FloatArray
    area: float
    method: str
    area_bounds: tuple[float, float]
    error_bound: float
    n_problems: int
    origin: FloatArray
    basis: FloatArray
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def is_empty(self) -> bool:
        """True when no initial state in the plane is feasible."""
        return self.vertices.shape[0] == 0

    @property
    def relative_error(self) -> float:
        """``error_bound / area_bounds[0]`` (0 for an empty region, inf for a zero lower bound
        with a positive error)."""
        lo = self.area_bounds[0]
        if self.error_bound <= 0.0:
            return 0.0
        return self.error_bound / lo if lo > 0 else math.inf

    @property
    def states(self) -> FloatArray:
        """Boundary vertices as states ``origin + basis @ y``, shape ``(k, nx)``."""
        return self.origin[None, :] + self.vertices @ self.basis.T

    def contains(self, y: ArrayLike, tol: float = 1e-9) -> Any:
        """Are point(s) ``y`` (plane coordinates) in the polygon? (2,) -> bool, (k, 2) -> array."""
        out = in_convex_polygon(self.vertices, np.asarray(y, dtype=float), tol)
        return bool(out[0]) if np.ndim(y) == 1 else out

    def to_polytope(self) -> Any:
        """The polygon as a :class:`robmpc.Polytope` (plane coordinates)."""
        return Polytope.from_vertices(self.vertices)

    def plot(self, ax: Any = None, **kwargs: Any) -> Any:
        """Draw the polygon (:func:`robmpc.plotting.plot_polygon`); returns the axes."""
        # robmpc.plotting sits above the studies and needs matplotlib (an optional
        # dependency): it is imported when a region is drawn, not with the studies.
        from robmpc.plotting import get_axes, plot_polygon

        if self.is_empty:
            return get_axes(ax)
        return plot_polygon(self.vertices, ax=ax, **kwargs)

    def __repr__(self) -> str:
        return (
            f"FeasibleRegion(method={self.method!r}, area={self.area:.6g}, "
            f"vertices={self.vertices.shape[0]}, error_bound={self.error_bound:.2g}, "
            f"n_problems={self.n_problems})"
        )


def _plane(nx: int, plane: tuple[ArrayLike, ArrayLike] | None) -> tuple[FloatArray, FloatArray]:
    if plane is None:
        if nx != 2:
            raise DimensionError(
                f"the state has dimension {nx}; pass plane=(origin (nx,), basis (nx, 2)) for a "
                "2-D slice, or use feasible_volume() for a sampled volume estimate"
            )
        return np.zeros(2), np.eye(2)
    origin, basis = plane
    c = as_vector("plane origin", origin, nx)
    S = as_matrix("plane basis", basis, (nx, 2))
    if np.linalg.matrix_rank(S) < 2:
        raise ValidationError("plane basis must have two linearly independent columns")
    return c, S


def _bounds_rows(
    bounds: Any, origin: FloatArray, basis: FloatArray, nx: int
) -> tuple[FloatArray, FloatArray] | None:
    """Rows ``Hb (origin + S y) <= hb`` of an optional state box/polytope, in y."""
    if bounds is None:
        return None
    if hasattr(bounds, "H") and hasattr(bounds, "h"):
        H = as_matrix("bounds.H", bounds.H, (None, nx))
        h = as_vector("bounds.h", bounds.h, H.shape[0], allow_inf=True)
    else:
        try:
            lb, ub = bounds
        except (TypeError, ValueError) as exc:
            raise DimensionError(
                "bounds must be a Polytope or a pair (lb, ub) of (nx,) vectors or scalars, "
                f"got {type(bounds).__name__}"
                + (f" of shape {np.shape(bounds)}" if hasattr(bounds, "shape") else "")
            ) from exc
        lo = as_vector("bounds lower", lb, nx, allow_inf=True, allow_scalar=True)
        hi = as_vector("bounds upper", ub, nx, allow_inf=True, allow_scalar=True)
        H = np.vstack([np.eye(nx), -np.eye(nx)])
        h = np.concatenate([hi, -lo])
    keep = np.isfinite(h)
    H, h = H[keep], h[keep]
    return H @ basis, h - H @ origin


def _ray_region(
    feas: Any,
    c: FloatArray,
    to_x: Any,
    extra: Any,
    rays: int,
    max_rays: int,
    rtol: float,
    scale: float,
    ray_tol: float,
    origin: FloatArray,
    basis: FloatArray,
    solver: str,
    area_tol: float | None = None,
    max_checks: int = 4000,
    refine: str = "adaptive",
) -> FeasibleRegion:
    """The ray-method :class:`FeasibleRegion` around ``c`` (the rays of
    :mod:`robmpc.studies.regions.rays`; with ``area_tol``, the refinement of
    :mod:`robmpc.studies.regions.refine`)."""
    if area_tol is not None:
        run = refine_rays if refine == "adaptive" else uniform_rays
        start = feas.count
        res = run(
            lambda y: feas(to_x(y)),
            c,
            extra,
            area_tol=area_tol,
            rays=int(rays),
            max_rays=int(max_rays),
            max_checks=int(max_checks),
            scale=scale,
            min_width=ray_tol * scale,
        )
        return FeasibleRegion(
            vertices=res.vertices,
            area=res.inner,
            method="rays",
            area_bounds=(res.inner, res.outer),
            error_bound=res.outer - res.inner,
            n_problems=feas.count,
            origin=origin,
            basis=basis,
            info={
                "rays": res.rays,
                "center": c,
                "uncertain": feas.uncertain,
                "failures": feas.failures,
                "solver": solver,
                "area_tol": area_tol,
                "refine": refine,
                "converged": res.converged,
                "assumption": "convex",
                "proven": feas.uncertain == 0,
                "checks": feas.count - start,
                "brackets": res.brackets,
            },
        )
    V, (lo, hi), info = _rays(feas, c, to_x, extra, int(rays), int(max_rays), rtol, scale, ray_tol)
    info.update(
        {"center": c, "uncertain": feas.uncertain, "failures": feas.failures, "solver": solver}
    )
    return FeasibleRegion(
        vertices=V,
        area=lo,
        method="rays",
        area_bounds=(lo, hi),
        error_bound=hi - lo,
        n_problems=feas.count,
        origin=origin,
        basis=basis,
        info=info,
    )


def feasible_region(
    controller: Any,
    *,
    method: Method = "projection",
    plane: tuple[ArrayLike, ArrayLike] | None = None,
    bounds: Any = None,
    tol: float = 1e-9,
    max_lps: int = 2000,
    solver: str | None = None,
    preset: str | None = None,
    rays: int = 32,
    max_rays: int = 1024,
    rtol: float = 1e-4,
    center: ArrayLike | None = None,
    ray_tol: float = 1e-7,
    area_tol: float | None = None,
    max_checks: int = 4000,
    refine: Refine = "adaptive",
) -> FeasibleRegion:
    """Feasible region of a controller in 2-D (see the module docstring for the methods).

    Parameters
    ----------
    controller : controller, Transcription, OCP or callable
        Whose problem (the tightened problem for robust controllers). Controllers without a
        QP transcription (the successive-linearization controllers, whose QP depends on the
        linearization) and callables ``feasible(x) -> bool`` support ``method="rays"`` only:
        a state is feasible when the controller's own ``step(x)`` succeeds
        (:func:`controller_feasibility`: converged SQP for nonlinear controllers, so the
        region is that of the discretized nonlinear problem as far as the SQP finds it);
        ``bounds`` and ``center`` are then required.
    method : {"projection", "rays"}
        Exact projection by support LPs, or bisection along rays with backend feasibility
        problems.
    plane : (origin (nx,), basis (nx, 2)), optional
        The slice ``x = origin + basis @ y``; required when ``nx != 2``.
    bounds : Polytope or (lb, ub), optional
        Intersect with this state set (needed when the region is unbounded).
    tol : float
        Projection: a support value within ``tol * scale`` of an edge proves the edge.
    max_lps : int
        Projection: limit on the number of support LPs.
    solver, preset : str
        Rays: backend and tolerance preset of the feasibility problems (default ``"daqp"``,
        an exact active-set method with fast re-solves, when installed, else ``"clarabel"``;
        both certify infeasibility reliably, first-order methods such as OSQP do not near
        the boundary).
    rays, max_rays : int
        Rays: initial number of rays and the cap after adaptive refinement.
    rtol : float
        Rays: refine until each interval misses less than about ``rtol * area / rays``.
    center : (2,) array_like, optional
        Rays: start point in plane coordinates (default: the mean of the support points in
        ``±e1, ±e2``, inside the region by convexity).
    ray_tol : float
        Rays: bisection tolerance along a ray, relative to the region's size (with
        ``area_tol``: the width below which a bracket is not narrowed).
    area_tol : float, optional
        Rays: refine until the proven area error ``error_bound`` is at most ``area_tol``
        times the lower area bound (docs/theory.md §12; e.g. ``0.01`` for 1 %). The bounds
        count the radial brackets as well as the gaps between rays and rest on the region
        being convex (``info["assumption"]``). ``None`` (the default): the fixed rule of
        ``rtol`` above, as before.
    max_checks : int
        Rays with ``area_tol``: budget of feasibility checks (``info["converged"]`` is False
        when it ran out before the tolerance was met; ``max_rays`` caps the rays).
    refine : {"adaptive", "uniform"}
        Rays with ``area_tol``: the greedy refinement of §12, or the baseline of uniform rays
        (each bisected from scratch, doubled in number until the tolerance is met), for
        comparisons.

    Returns
    -------
    FeasibleRegion
    """
    if method not in ("projection", "rays"):
        raise OptionError(f"method must be 'projection' or 'rays', got {method!r}")
    refined = _refinement(area_tol, max_checks, refine, rays)
    if not isinstance(controller, FeasibilitySet) and not _has_qp(controller):
        return _region_by_steps(
            controller, method, plane, bounds, rays, max_rays, rtol, center, ray_tol, refined
        )
    fs = controller if isinstance(controller, FeasibilitySet) else feasibility_set(controller)
    origin, basis = _plane(fs.nx, plane)
    extra = _bounds_rows(bounds, origin, basis, fs.nx)
    oracle = _SupportOracle(fs, origin, basis, extra)
    if method == "projection":
        V, (lo, hi), count = _project(oracle, tol, max_lps)
        return FeasibleRegion(
            vertices=V,
            area=polygon_area(V),
            method="projection",
            area_bounds=(lo, hi),
            error_bound=hi - lo,
            n_problems=count,
            origin=origin,
            basis=basis,
            info={"lps": count},
        )
    # rays
    if center is None:
        pts = []
        for d in (np.array([1.0, 0]), np.array([-1.0, 0]), np.array([0, 1.0]), np.array([0, -1.0])):
            st, p = oracle(d)
            if st == 2:
                return FeasibleRegion(
                    np.zeros((0, 2)), 0.0, "rays", (0.0, 0.0), 0.0, oracle.count, origin, basis
                )
            if st == 3:
                raise SetError("the feasible region is unbounded; pass bounds=")
            assert p is not None
            pts.append(p)
        P = np.array(pts)
        c = P.mean(axis=0)
        scale = 0.25 * float(np.max(np.linalg.norm(P - c, axis=1))) or 1.0
    else:
        c = as_vector("center", center, 2)
        scale = 1.0
    if solver is None:
        solver = "daqp" if "daqp" in available_solvers(qpsolvers=False, cvxpy=False) else "clarabel"
    feas = _FeasibilityOracle(fs, solver, preset)

    def to_x(y: FloatArray) -> FloatArray:
        return np.asarray(origin + basis @ y, dtype=float)

    if not feas(to_x(c)):
        raise SetError(_center_message(c, feas))
    return _ray_region(
        feas, c, to_x, extra, rays, max_rays, rtol, scale, ray_tol, origin, basis, solver, *refined
    )


def _refinement(
    area_tol: float | None, max_checks: int, refine: str, rays: int
) -> tuple[float | None, int, str]:
    """Checked ``(area_tol, max_checks, refine)`` for :func:`_ray_region`."""
    if refine not in ("adaptive", "uniform"):
        raise OptionError(f"refine must be 'adaptive' or 'uniform', got {refine!r}")
    if area_tol is None:
        return None, int(max_checks), refine
    tol = float(area_tol)
    if not (math.isfinite(tol) and tol > 0.0):
        raise ValidationError(
            f"area_tol must be a positive relative tolerance (e.g. 0.01 for 1 %), got {area_tol!r}"
        )
    if int(max_checks) < 1:
        raise ValidationError(f"max_checks must be a positive integer, got {max_checks!r}")
    if int(rays) < 8:
        raise ValidationError(
            f"rays must be at least 8 with area_tol= (neighbouring rays less than π apart), "
            f"got {rays}"
        )
    return tol, int(max_checks), refine


def _region_by_steps(
    controller: Any,
    method: str,
    plane: Any,
    bounds: Any,
    rays: int,
    max_rays: int,
    rtol: float,
    center: Any,
    ray_tol: float,
    refined: tuple[float | None, int, str] = (None, 4000, "adaptive"),
) -> FeasibleRegion:
    if method != "rays":
        raise OptionError(
            f"{type(controller).__name__} has no QP transcription (its QP depends on the "
            "linearization): use method='rays' with bounds= and center="
        )
    if hasattr(controller, "step"):
        feas: Any = controller_feasibility(controller)
    elif callable(controller):
        if plane is None:
            raise ValidationError("a feasibility callable needs plane=(origin, basis)")
        feas = _CallableFeasibility(controller, int(np.asarray(plane[0]).size))
    else:
        raise ValidationError(
            "expected a controller, Transcription, OCP or callable, got "
            f"{type(controller).__name__}"
        )
    if bounds is None or center is None:
        raise ValidationError(
            "a region by controller steps needs bounds= (a state box or polytope) and center= "
            "(a feasible point in plane coordinates)"
        )
    origin, basis = _plane(feas.nx, plane)
    extra = _bounds_rows(bounds, origin, basis, feas.nx)
    c = as_vector("center", center, 2)

    def to_x(y: FloatArray) -> FloatArray:
        return np.asarray(origin + basis @ y, dtype=float)

    if not feas(to_x(c)):
        raise SetError(_center_message(c, feas))
    assert extra is not None
    Hy, hy = extra
    # size scale: distance from the center to the bounds along the axes
    # (rows of a slice that do not involve the plane, Hy = 0, do not bound it)
    norms = np.linalg.norm(Hy, axis=1)
    live = norms > 0
    scale = 0.25 * float(np.min([v for v in np.abs((hy - Hy @ c)[live] / norms[live]) if v > 0]))
    return _ray_region(
        feas,
        c,
        to_x,
        extra,
        rays,
        max_rays,
        rtol,
        scale or 1.0,
        ray_tol,
        origin,
        basis,
        "controller.step",
        *refined,
    )
