"""Feasible regions by bisection along rays from an interior point.

Each test is a feasibility problem: the controller's own QP data with the new ``x`` solved by
a backend of :mod:`robmpc.backends` (the status decides), or, for controllers without a QP
transcription, the controller's own ``step(x)``. Rays are refined adaptively where the
boundary turns. The polygon through the boundary points is inside the region (convexity), so
its area is a lower bound; the remaining error is bounded by the area that a convex set can
have between consecutive rays (:func:`robmpc._geometry.wedge_excess`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robmpc._geometry import polygon_area, triangle_area, wedge_excess
from robmpc.backends import Solver
from robmpc.exceptions import RobMPCError, SetError, SolveError, ValidationError
from robmpc.studies.regions.feasibility import FeasibilitySet

__all__ = ["controller_feasibility"]

FloatArray = NDArray[np.float64]


_STEP_FAILURES = (RobMPCError, ArithmeticError, np.linalg.LinAlgError)
"""Exceptions a feasibility test counts as "no answer" (robmpc's own and numerical ones)."""


def _record_failure(oracle: Any, x: FloatArray, exc: BaseException) -> None:
    """Count a test that gave no answer; keep the first few as ``(x, message)``."""
    oracle.uncertain += 1
    if len(oracle.failures) < 5:
        oracle.failures.append((np.array(x, dtype=float), f"{type(exc).__name__}: {exc}"))


class _FeasibilityOracle:
    """Feasibility of ``x`` by solving the controller's QP with a robmpc backend."""

    def __init__(self, fs: FeasibilitySet, solver: str, preset: str | None) -> None:
        tr = fs.transcription
        if tr is None:
            raise ValidationError("method='rays' needs a FeasibilitySet built from a transcription")
        self.tr = tr
        nx = fs.nx
        self.solver = Solver(tr.qp(np.zeros(nx)), solver, preset=preset)
        self.name = solver
        self.count = 0
        self.uncertain = 0
        self.failures: list[tuple[FloatArray, str]] = []

    def __call__(self, x: FloatArray) -> bool:
        self.count += 1
        try:
            q, l, u = self.tr.vectors(x, check=False)
            sol = self.solver.solve(q=q, l=l, u=u, warm_start=False)
        except _STEP_FAILURES as exc:  # a backend that raised: not a proof of infeasibility
            _record_failure(self, x, exc)
            return False
        if sol.status.is_success:
            return True
        if not sol.status.is_infeasible:
            self.uncertain += 1
        return False


def _center_message(c: FloatArray, feas: Any) -> str:
    """Why the ray center was rejected (with the failure, when the test raised)."""
    msg = f"the ray center {c} is not feasible; pass center= inside the region"
    if feas.failures:
        msg += f" (the feasibility test at the center failed: {feas.failures[-1][1]})"
    return msg


def _ray_boundary(
    feasible: Any,
    c: FloatArray,
    d: FloatArray,
    t_cap: float,
    t0: float,
    tol: float,
) -> float:
    """Largest ``t`` (within ``tol``) with ``c + t d`` feasible, ``t <= t_cap``."""
    lo, hi = 0.0, min(t0, t_cap)
    while feasible(c + hi * d):
        lo = hi
        if hi >= t_cap:
            return t_cap
        hi = min(2.0 * hi, t_cap)
        if hi > 1e8:
            raise SetError(
                f"the feasible region seems unbounded along {np.round(d, 3)}; pass bounds="
            )
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if feasible(c + mid * d):
            lo = mid
        else:
            hi = mid
    return lo


def _rays(
    feasible: Any,
    center: FloatArray,
    to_x: Any,
    extra: Any,
    rays: int,
    max_rays: int,
    rtol: float,
    scale: float,
    ray_tol: float = 1e-7,
) -> tuple[FloatArray, tuple[float, float], dict[str, Any]]:
    def t_cap_of(d: FloatArray) -> float:
        if extra is None:
            return math.inf
        Hy, hy = extra
        rate = Hy @ d
        slack = hy - Hy @ center
        pos = rate > 1e-14
        return float(np.min(slack[pos] / rate[pos])) if np.any(pos) else math.inf

    tol_t = ray_tol * scale

    def point(theta: float) -> FloatArray:
        d = np.array([math.cos(theta), math.sin(theta)])
        t = _ray_boundary(lambda y: feasible(to_x(y)), center, d, t_cap_of(d), scale, tol_t)
        return center + t * d

    thetas = [float(t) for t in np.linspace(0.0, 2 * np.pi, rays, endpoint=False)]
    found = {t: point(t) for t in thetas}
    area0 = polygon_area(np.array([found[t] for t in thetas]))
    threshold = 0.25 * rtol * area0 / max(rays, 1)
    # adaptive refinement: an interval whose mid ray adds area above the threshold is split
    todo = [(thetas[i], thetas[i + 1] if i + 1 < rays else 2 * np.pi) for i in range(rays)]
    while todo and len(found) < max_rays:
        ta, tb = todo.pop()
        tm = 0.5 * (ta + tb)
        pm = point(tm)
        found[tm] = pm
        pa, pb = found[ta], found[tb % (2 * np.pi)]
        if abs(triangle_area(pa, pm, pb)) > threshold:
            todo += [(ta, tm), (tm, tb)]
    order = sorted(found)
    pts = [found[t] for t in order]
    thetas = order
    V = np.array(pts)
    area = polygon_area(V)
    # upper bound: between two consecutive rays the region lies in the sector of the circle
    # of radius max(|pa - c|, |pb - c|) ... capped by convexity, use the outer triangle of the
    # supporting wedge: a convex region whose boundary crosses the rays at pa, pb cannot
    # reach beyond the lines (pprev, pa) and (pb, pnext) extended; bound by that triangle.
    upper = area + sum(
        wedge_excess(V[i - 1], V[i], V[(i + 1) % len(V)], V[(i + 2) % len(V)], center)
        for i in range(len(V))
    )
    return V, (area, upper), {"rays": len(thetas)}


class _StepFeasibility:
    """``x -> controller.step(x).success`` after a reset (counts calls and odd statuses).

    A step that raises (a robmpc error or a numerical one, for example from a diverging
    initial-guess simulation) proves nothing about the state: it is treated as infeasible and
    counted in ``uncertain``, with the first messages kept in ``failures``.
    """

    def __init__(self, controller: Any) -> None:
        self.controller = controller
        self.nx = int(controller.nx)
        self.count = 0
        self.uncertain = 0
        self.failures: list[tuple[FloatArray, str]] = []

    def __call__(self, x: FloatArray) -> bool:
        self.count += 1
        try:
            self.controller.reset()
            step = self.controller.step(x)
        except SolveError as exc:  # on_failure="raise"
            if not getattr(getattr(exc, "status", None), "is_infeasible", False):
                _record_failure(self, x, exc)
            return False
        except _STEP_FAILURES as exc:  # the step itself failed (e.g. a diverging guess)
            _record_failure(self, x, exc)
            return False
        if step.success:
            return True
        if not step.status.is_infeasible:
            self.uncertain += 1
        return False


class _CallableFeasibility:
    """A user's ``feasible(x) -> bool``; a :func:`controller_feasibility` test reports its own
    ``uncertain`` count and ``failures``."""

    def __init__(self, func: Any, nx: int) -> None:
        self.func, self.nx, self._count = func, nx, 0
        self._own: list[tuple[FloatArray, str]] = []

    @property
    def count(self) -> int:
        return int(getattr(self.func, "count", self._count))

    @property
    def uncertain(self) -> int:
        return int(getattr(self.func, "uncertain", 0))

    @property
    def failures(self) -> list[tuple[FloatArray, str]]:
        return list(getattr(self.func, "failures", self._own))

    def __call__(self, x: FloatArray) -> bool:
        self._count += 1
        return bool(self.func(x))


def controller_feasibility(controller: Any) -> Any:
    """A feasibility test ``f(x) -> bool`` by the controller's own solve.

    ``f(x)`` resets the controller and returns ``controller.step(x).success`` (a success
    status, no fallback). For nonlinear controllers this runs their SQP / RTI iteration from
    their default initial guess. ``f.count`` counts the calls; ``f.uncertain`` the failures
    whose status was not an infeasibility (iteration limits, numerical errors) and the steps
    that raised (counted as infeasible); ``f.failures`` keeps the first few messages.
    """
    if not hasattr(controller, "step") or not hasattr(controller, "nx"):
        raise ValidationError(
            f"expected a robmpc controller (step, nx), got {type(controller).__name__}"
        )
    return _StepFeasibility(controller)
