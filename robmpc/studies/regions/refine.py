"""Ray regions with a proven area error: adaptive refinement to a relative tolerance.

docs/theory.md §12. The region ``K`` (in plane coordinates) is assumed **convex** with the ray
center ``c`` in it: the assumption of :mod:`robmpc.studies.regions.rays` (exact for the
linear controllers, whose region is a projection of a polyhedron; an assumption for the
nonlinear ones). Every ray ``c + t d(θ)`` then meets ``K`` in one interval ``[0, r(θ)]``, and
each ray carries a bracket ``lo <= r(θ) <= hi``: ``c + lo d`` is in ``K`` and ``c + hi d`` is
not (or is the cap of the ``bounds`` box).

Bounds per sector between consecutive rays ``a, b`` (angles below π apart), with
``p = c + lo d`` (inside) and ``q = c + hi d`` (outside):

* inner: the triangle ``c, p_a, p_b`` lies in ``K`` (convexity);
* outer: ``K`` ∩ sector lies on ``c``'s side of the line through ``p_{a-1}`` and ``q_a`` (a point
  of ``K`` beyond it would put the segment from ``p_{a-1}`` to it across ray ``a`` beyond
  ``q_a``) and of the line through ``p_{b+1}`` and ``q_b``, and inside the ``bounds`` box.

The error ``Σ (outer - inner)`` is proven under the assumption. Refinement is greedy, one
feasibility check per action: in the sector of largest error, split the angle when the part of
its error that remains with exact brackets (``q = p``) is at least half of it, otherwise bisect
the wider bracket of its two rays. A new ray starts with the bracket that the bounds already
prove (the chord ``p_a p_b`` and the outer polygon), so it costs checks only to narrow it.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from robmpc._geometry import polygon_area, triangle_area
from robmpc.exceptions import SetError

FloatArray = NDArray[np.float64]

_TWO_PI = 2.0 * math.pi


@dataclass
class RefinedRays:
    """Result of :func:`refine_rays`: boundary points, proven area bounds, counts."""

    vertices: FloatArray
    inner: float
    outer: float
    checks: int
    rays: int
    converged: bool
    brackets: FloatArray  # (k, 3): angle, lo, hi


def _direction(theta: float) -> FloatArray:
    return np.array([math.cos(theta), math.sin(theta)])


def _clip(poly: list[FloatArray], n: FloatArray, v: float) -> list[FloatArray]:
    """Sutherland-Hodgman: ``poly ∩ {y : n^T y <= v}``."""
    out: list[FloatArray] = []
    k = len(poly)
    for i in range(k):
        p, q = poly[i], poly[(i + 1) % k]
        fp, fq = float(n @ p) - v, float(n @ q) - v
        if fp <= 0:
            out.append(p)
        if fp * fq < 0:
            out.append(p + (fp / (fp - fq)) * (q - p))
    return out


class _Rays:
    """Sorted rays around ``c`` with brackets, per-sector bounds and the refinement actions."""

    def __init__(
        self,
        feasible: Any,
        c: FloatArray,
        extra: Any,
        scale: float,
        min_width: float,
    ) -> None:
        self.feasible = feasible
        self.c = c
        self.extra = extra
        self.scale = scale
        self.min_width = min_width
        self.checks = 0
        self.th: list[float] = []
        self.lo: list[float] = []
        self.hi: list[float] = []
        self.cap: list[float] = []
        self.err: list[float] = []
        self.ang: list[float] = []
        self.inn: list[float] = []

    # -- feasibility along one ray ---------------------------------------------------------
    def test(self, theta: float, t: float) -> bool:
        self.checks += 1
        return bool(self.feasible(self.c + t * _direction(theta)))

    def t_cap(self, d: FloatArray) -> float:
        if self.extra is None:
            return math.inf
        Hy, hy = self.extra
        rate = Hy @ d
        slack = hy - Hy @ self.c
        pos = rate > 1e-14
        return float(np.min(slack[pos] / rate[pos])) if np.any(pos) else math.inf

    def bracket_from_scratch(self, theta: float, rel: float) -> tuple[float, float, float]:
        """(lo, hi, cap) by doubling from ``scale`` and bisecting to ``hi - lo <= rel * hi``."""
        cap = self.t_cap(_direction(theta))
        lo, hi = 0.0, min(self.scale, cap)
        while self.test(theta, hi):
            lo = hi
            if hi >= cap:
                return cap, cap, cap
            hi = min(2.0 * hi, cap)
            if hi > 1e8 * self.scale:
                raise SetError(
                    f"the feasible region seems unbounded along angle {theta:.3f}; pass bounds="
                )
        while hi - lo > max(rel * hi, self.min_width):
            mid = 0.5 * (lo + hi)
            if self.test(theta, mid):
                lo = mid
            else:
                hi = mid
        return lo, hi, cap

    # -- geometry of one sector ------------------------------------------------------------
    def _point(self, i: int, t: float) -> FloatArray:
        return self.c + t * _direction(self.th[i % len(self.th)])

    def _angle(self, i: int, j: int) -> float:
        """Counter-clockwise angle from ray i to ray j (indices modulo the count)."""
        n = len(self.th)
        a = self.th[j % n] - self.th[i % n]
        return a % _TWO_PI if (j - i) % n else 0.0

    def _outer_constraints(self, i: int, exact: bool) -> list[tuple[FloatArray, float]]:
        """Half-planes ``n^T y <= v`` bounding ``K`` in sector ``(i, i+1)``."""
        n = len(self.th)
        rows: list[tuple[FloatArray, float]] = []
        for ray, nb in ((i, i - 1), (i + 1, i + 2)):
            hi = self.lo[ray % n] if exact else self.hi[ray % n]
            if not math.isfinite(hi):
                continue
            span = self._angle(nb, i + 1) if nb < i else self._angle(i, nb)
            if span >= math.pi - 1e-9:
                continue  # the neighbour is too far round: the argument needs < π
            p = self._point(nb, self.lo[nb % n])
            q = self._point(ray, hi)
            e = q - p
            nrm = np.array([e[1], -e[0]])
            s = float(nrm @ (self.c - p))
            if abs(s) <= 1e-14 * (1.0 + float(np.linalg.norm(e)) * self.scale):
                continue
            if s > 0:
                nrm = -nrm
            rows.append((nrm, float(nrm @ p)))
        if self.extra is not None:
            Hy, hy = self.extra
            rows.extend((Hy[k], float(hy[k])) for k in range(Hy.shape[0]))
        return rows

    def _outer_area(self, i: int, exact: bool) -> float:
        n = len(self.th)
        da, db = _direction(self.th[i % n]), _direction(self.th[(i + 1) % n])
        R = 1e6 * self.scale + 1e3 * max(self.hi[i % n], self.hi[(i + 1) % n], 0.0)
        if not math.isfinite(R):
            return math.inf
        poly = [self.c, self.c + R * da, self.c + R * db]
        for nrm, v in self._outer_constraints(i, exact):
            poly = _clip(poly, nrm, v)
            if not poly:
                return 0.0
        P = np.array(poly)
        if float(np.max(np.linalg.norm(P - self.c, axis=1))) >= 0.5 * R:
            return math.inf
        return polygon_area(P)

    def _inner_area(self, i: int) -> float:
        n = len(self.th)
        pa, pb = self._point(i, self.lo[i % n]), self._point(i + 1, self.lo[(i + 1) % n])
        return max(0.0, triangle_area(self.c, pa, pb))

    def update(self, i: int) -> None:
        n = len(self.th)
        i %= n
        inner = self._inner_area(i)
        self.inn[i] = inner
        outer = self._outer_area(i, exact=False)
        self.err[i] = max(outer - inner, 0.0)
        outer_exact = self._outer_area(i, exact=True)
        self.ang[i] = max(outer_exact - inner, 0.0)

    def rebuild(self) -> None:
        n = len(self.th)
        self.err, self.ang, self.inn = [0.0] * n, [0.0] * n, [0.0] * n
        for i in range(n):
            self.update(i)

    # -- actions ---------------------------------------------------------------------------
    def narrow(self, j: int) -> None:
        """One check at the middle of ray j's bracket (or further out when ``hi`` is unknown)."""
        n = len(self.th)
        j %= n
        lo, hi = self.lo[j], self.hi[j]
        t = 0.5 * (lo + hi) if math.isfinite(hi) else min(2.0 * lo + self.scale, self.cap[j])
        if self.test(self.th[j], t):
            self.lo[j] = t
            if t >= self.cap[j]:
                self.hi[j] = t
        else:
            self.hi[j] = t
        for k in (j - 2, j - 1, j, j + 1):
            self.update(k)

    def split(self, i: int) -> int:
        """Add the ray at the middle angle of sector ``(i, i+1)`` with its proven bracket."""
        n = len(self.th)
        i %= n
        gap = self._angle(i, i + 1) or _TWO_PI
        theta = (self.th[i] + 0.5 * gap) % _TWO_PI
        d = _direction(theta)
        cap = self.t_cap(d)
        # lower bound: the chord p_i p_{i+1} (convexity); upper: the sector's outer polygon
        pa, pb = self._point(i, self.lo[i]), self._point(i + 1, self.lo[(i + 1) % n])
        M = np.column_stack([d, pa - pb])
        try:
            t_lo = float(np.linalg.solve(M, pa - self.c)[0])
        except np.linalg.LinAlgError:
            t_lo = 0.0
        t_lo = min(max(t_lo, 0.0), cap)
        t_hi = cap
        for nrm, v in self._outer_constraints(i, exact=False):
            rate = float(nrm @ d)
            if rate > 1e-14:
                t_hi = min(t_hi, (v - float(nrm @ self.c)) / rate)
        t_hi = max(t_hi, t_lo)
        j = bisect.bisect(self.th, theta)
        for lst, val in (
            (self.th, theta),
            (self.lo, t_lo),
            (self.hi, t_hi),
            (self.cap, cap),
            (self.err, 0.0),
            (self.ang, 0.0),
            (self.inn, 0.0),
        ):
            lst.insert(j, val)
        for k in (j - 2, j - 1, j, j + 1):
            self.update(k)
        return j

    # -- results ---------------------------------------------------------------------------
    def total(self) -> tuple[float, float]:
        inner = float(sum(self.inn))
        return inner, inner + float(sum(self.err))

    def result(self, converged: bool) -> RefinedRays:
        V = np.array([self._point(i, self.lo[i]) for i in range(len(self.th))])
        inner, outer = self.total()
        return RefinedRays(
            vertices=V,
            inner=inner,
            outer=outer,
            checks=self.checks,
            rays=len(self.th),
            converged=converged,
            brackets=np.column_stack([self.th, self.lo, self.hi]),
        )


def _initial(state: _Rays, rays: int, rel: float) -> None:
    for theta in np.linspace(0.0, _TWO_PI, max(int(rays), 8), endpoint=False):
        lo, hi, cap = state.bracket_from_scratch(float(theta), rel)
        state.th.append(float(theta))
        state.lo.append(lo)
        state.hi.append(hi)
        state.cap.append(cap)
    state.rebuild()


def refine_rays(
    feasible: Any,
    center: FloatArray,
    extra: Any,
    *,
    area_tol: float,
    rays: int,
    max_rays: int,
    max_checks: int,
    scale: float,
    min_width: float,
) -> RefinedRays:
    """Adaptive refinement until ``outer - inner <= area_tol * inner`` (docs/theory.md §12).

    Parameters
    ----------
    feasible : callable
        ``feasible(y) -> bool`` in plane coordinates.
    center : (2,) ndarray
        A feasible point of the (assumed convex) region.
    extra : (Hy, hy) or None
        The ``bounds`` rows in plane coordinates (the region is intersected with them).
    area_tol : float
        Relative tolerance on the proven area error.
    rays : int
        Initial uniform rays (at least 8, so that neighbouring rays are less than π apart).
    max_rays, max_checks : int
        Caps on the number of rays and of feasibility checks.
    scale : float
        Length scale of the region (first step along each ray).
    min_width : float
        Brackets are not narrowed below this width.
    """
    state = _Rays(feasible, center, extra, scale, min_width)
    _initial(state, rays, 0.125)
    while True:
        inner, outer = state.total()
        if outer - inner <= area_tol * inner:
            return state.result(True)
        if state.checks >= max_checks:
            return state.result(False)
        err = np.asarray(state.err)
        ang = np.asarray(state.ang)
        n = len(state.th)
        width = np.array(
            [h - lo if math.isfinite(h) else math.inf for lo, h in zip(state.lo, state.hi)]
        )
        narrowable = width > state.min_width
        can_split = n < max_rays
        acted = False
        for i in np.argsort(-err, kind="stable")[: min(n, 8)]:
            i = int(i)
            if err[i] <= 0.0:
                break
            split_first = ang[i] >= 0.5 * err[i] or not (narrowable[i] or narrowable[(i + 1) % n])
            if split_first and can_split and state._angle(i, i + 1) > 1e-9:
                state.split(i)
                acted = True
                break
            cands = [j for j in (i, (i + 1) % n) if narrowable[j]]
            if cands:
                j = max(cands, key=lambda k: width[k] * max(state.lo[k], state.scale))
                state.narrow(j)
                acted = True
                break
        if not acted:
            return state.result(False)


def uniform_rays(
    feasible: Any,
    center: FloatArray,
    extra: Any,
    *,
    area_tol: float,
    rays: int,
    max_rays: int,
    max_checks: int,
    scale: float,
    min_width: float,
) -> RefinedRays:
    """The baseline: uniform rays, each found from scratch by doubling and bisection to a
    relative bracket ``area_tol / 4``, doubled in number until the same proven bound
    (:func:`refine_rays`) is within ``area_tol``; for comparing check counts."""
    state = _Rays(feasible, center, extra, scale, min_width)
    rel = 0.25 * area_tol
    _initial(state, rays, rel)
    while True:
        inner, outer = state.total()
        if outer - inner <= area_tol * inner:
            return state.result(True)
        n = len(state.th)
        if 2 * n > max_rays or state.checks >= max_checks:
            return state.result(False)
        gaps = [state._angle(i, i + 1) or _TWO_PI for i in range(n)]
        for theta in [(state.th[i] + 0.5 * gaps[i]) % _TWO_PI for i in range(n)]:
            lo, hi, cap = state.bracket_from_scratch(theta, rel)
            j = bisect.bisect(state.th, theta)
            state.th.insert(j, theta)
            state.lo.insert(j, lo)
            state.hi.insert(j, hi)
            state.cap.insert(j, cap)
        state.rebuild()
