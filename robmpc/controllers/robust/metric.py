r"""The contraction metric of the contraction and linearization-error tubes.

:func:`design_metric` is the offline step :class:`ContractionTubeMPC` and :class:`RobustSLMPC`
share: a metric :math:`P`, gain :math:`K` and rate :math:`\rho` from the LMI of
:func:`robmpc.tubes.contraction_metric` at Jacobians of region x input box (sampled, or the
vertices of a certified interval box), and the disturbance bound
:math:`\bar w = \max_{w \in W} \|E w\|_P` (docs/theory.md §1.5). It returns a frozen
:class:`MetricDesign`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc.controllers.robust.common import disturbance_vertices, input_box
from robmpc.exceptions import DimensionError, OptionError, ValidationError
from robmpc.tubes import JacobianPolytope, contraction_metric, disturbance_bound, jacobian_polytope
from robmpc.tubes.estimates import budget_points, region_jacobians

if TYPE_CHECKING:
    from robmpc.ocp import OCP

FloatArray = NDArray[np.float64]

__all__ = [
    "INTERVAL_BOXES",
    "INTERVAL_VERTICES",
    "JACOBIAN_SAMPLES",
    "MetricDesign",
    "bounded_subdivisions",
    "design_metric",
    "jacobian_samples",
    "metric_keywords_given",
    "sampled_jacobians",
]

JACOBIAN_SAMPLES = 1024


def jacobian_samples(
    model: Any,
    box: tuple[FloatArray, FloatArray],
    u_box: tuple[FloatArray, FloatArray],
    grid_points: int,
    budget: int = JACOBIAN_SAMPLES,
    rng: np.random.Generator | None = None,
) -> tuple[FloatArray, FloatArray, str]:
    """Exact Jacobians at at most ``budget`` points of region x input box, and how chosen.

    The ``grid_points`` grid when it fits the budget, else corners, centre and a scrambled
    Sobol' cover (:func:`robmpc.tubes.estimates.budget_points`): the count, and so the
    metric LMI, no longer grows like ``grid_points^(nx + nu)``.
    """
    lo = np.concatenate([box[0], u_box[0]])
    hi = np.concatenate([box[1], u_box[1]])
    Z, how = budget_points(lo, hi, grid_points, budget, rng)
    nx = box[0].size
    A, B = region_jacobians(model, Z[:, :nx], Z[:, nx:], lo, hi, "the contraction metric")
    return A, B, how


def sampled_jacobians(
    model: Any,
    box: tuple[FloatArray, FloatArray],
    u_box: tuple[FloatArray, FloatArray],
    grid_points: int,
    budget: int = JACOBIAN_SAMPLES,
    rng: np.random.Generator | None = None,
) -> tuple[FloatArray, FloatArray]:
    """The Jacobians of :func:`jacobian_samples` (without the description)."""
    A, B, _ = jacobian_samples(model, box, u_box, grid_points, budget, rng)
    return A, B


INTERVAL_BOXES = 4096
INTERVAL_VERTICES = 1 << 14


def bounded_subdivisions(
    subdivisions: Any,
    box: tuple[FloatArray, FloatArray],
    u_box: tuple[FloatArray, FloatArray],
    limit: int = INTERVAL_BOXES,
) -> Any:
    r"""``subdivisions`` with at most ``limit`` sub-boxes of region x input box in all.

    The interval route encloses the Jacobians on every sub-box, :math:`k^{d}` of them for an
    int ``k`` over :math:`d` non-degenerate dimensions: an int is lowered to the largest
    :math:`k' \le k` with :math:`k'^{d} \le` ``limit`` (still certified, only wider
    enclosures); an explicit per-dimension array over the limit is refused.
    """
    lo = np.concatenate([box[0], u_box[0]])
    hi = np.concatenate([box[1], u_box[1]])
    d = int(np.count_nonzero(hi > lo))
    if isinstance(subdivisions, int | np.integer) and not isinstance(subdivisions, bool):
        k = int(subdivisions)
        while k > 1 and k**d > limit:
            k -= 1
        return k
    per = np.asarray(subdivisions)
    if per.ndim == 1 and per.size == lo.size and per.dtype.kind in "iu":
        count = int(np.prod(np.where(hi > lo, per, 1), dtype=float))
        if count > limit:
            raise ValidationError(
                f"subdivisions={per.tolist()} gives {count} sub-boxes of region x input box, "
                f"more than the {limit} the controller computes (their enclosures are "
                "evaluated one by one): split only the dimensions that matter, or pass a "
                "JacobianPolytope computed with robmpc.tubes.estimates.jacobian_polytope"
            )
    return subdivisions


def _metric(
    ocp: OCP,
    box: tuple[FloatArray, FloatArray] | None,
    metric: Any,
    jacobians: Any,
    rho: float | None,
    grid_points: int,
    subdivisions: Any,
    interval_f: Any,
    n_samples: int = JACOBIAN_SAMPLES,
    rng: np.random.Generator | None = None,
) -> tuple[Any, str, Any]:
    r"""Contraction metric, its provenance label and the Jacobian polytope used (or None).

    ``jacobians``: ``None``/``"grid"`` (exact Jacobians at at most ``jacobian_samples``
    points of region x input box, an estimate), ``"interval"`` (certified box of
    :func:`robmpc.tubes.estimates.jacobian_polytope` with ``method="interval"``, at most
    ``INTERVAL_BOXES`` sub-boxes) or a :class:`~robmpc.tubes.estimates.JacobianPolytope`
    (checked to contain the exact Jacobians at those points).
    """
    if metric is not None:
        if jacobians is not None:
            raise ValidationError("pass either metric= or jacobians=, not both")
        return metric, "given by the user", None
    if box is None:
        raise ValidationError(
            "pass a ContractionMetric (metric=), or a region=(lb, ub) to design it over"
        )
    ubox = input_box(ocp)
    if jacobians is None or (isinstance(jacobians, str) and jacobians == "grid"):
        A, B, how = jacobian_samples(ocp.model, box, ubox, grid_points, n_samples, rng)
        m = contraction_metric(A, B, rho=rho)
        return (
            m,
            f"estimate: LMI at the exact Jacobians of region x input box at a {how} (their "
            f"hull need not contain every Jacobian; {m.n_lmis} of the {A.shape[0]} carried "
            f"an LMI block, all checked); rate {m.rate:.4g}",
            None,
        )
    if isinstance(jacobians, str):
        if jacobians != "interval":
            raise OptionError(
                f"jacobians must be 'grid', 'interval' or a JacobianPolytope, got {jacobians!r}"
            )
        jp = jacobian_polytope(
            ocp.model,
            box[0],
            box[1],
            ubox[0],
            ubox[1],
            method="interval",
            subdivisions=bounded_subdivisions(subdivisions, box, ubox),
            interval_f=interval_f,
            max_vertices=INTERVAL_VERTICES,
        )
    elif isinstance(jacobians, JacobianPolytope):
        jp = jacobians
        nx, nu = ocp.nx, ocp.nu
        if jp.A_lb.shape != (nx, nx) or jp.B_lb.shape != (nx, nu):
            raise DimensionError(
                f"jacobians has A {jp.A_lb.shape} and B {jp.B_lb.shape}, the model needs "
                f"({nx}, {nx}) and ({nx}, {nu})"
            )
        A, B = sampled_jacobians(ocp.model, box, ubox, grid_points, n_samples, rng)
        scale = max(1.0, float(np.max(np.abs(A))), float(np.max(np.abs(B))))
        tol = 1e-9 * scale
        out = (
            np.any(A < jp.A_lb - tol, axis=(1, 2))
            | np.any(A > jp.A_ub + tol, axis=(1, 2))
            | np.any(B < jp.B_lb - tol, axis=(1, 2))
            | np.any(B > jp.B_ub + tol, axis=(1, 2))
        )
        if np.any(out):
            raise ValidationError(
                f"jacobians does not contain the exact Jacobians at {int(out.sum())} of "
                f"{out.size} grid points of region x input box: compute it over (at least) "
                "the controller's region and the input set"
            )
    else:
        raise ValidationError(
            "jacobians must be 'grid', 'interval' or a robmpc JacobianPolytope "
            f"(jacobian_polytope(...)), got {type(jacobians).__name__}"
        )
    m = contraction_metric(jp.A_vertices, jp.B_vertices, rho=rho)
    sub = "x".join(map(str, jp.subdivisions)) if jp.subdivisions else "?"
    if jp.certified:
        label = (
            f"certified: the Jacobian box (interval arithmetic, {sub} sub-boxes per dimension "
            "of (x, u)) contains every Jacobian over the region it was computed for; LMI at "
            f"its {jp.n_vertices} vertices solved by SDP and re-verified in floating point "
            f"(max vertex rate {m.rho_certified:.6g} <= rho = {m.rate:.4g})"
        )
    else:
        label = (
            f"estimate: LMI at the {jp.n_vertices} vertices of a sampled Jacobian "
            f"{jp.kind} ({jp.n_samples} samples, inflation {jp.inflation:g}); rate "
            f"{m.rate:.4g}"
        )
    return m, label, jp


@dataclass(frozen=True, eq=False)
class MetricDesign:
    r"""A contraction metric, where it came from, and the disturbance bound in it.

    Attributes
    ----------
    metric : ContractionMetric
        :math:`P`, :math:`K` and the rate :math:`\rho` (:func:`robmpc.tubes.contraction_metric`).
    method : str
        Provenance: ``"estimate: ..."``, ``"certified: ..."`` or ``"given by the user"``.
    jacobians : JacobianPolytope or None
        The polytope of the LMI (None for the sampled grid or a given metric).
    w_bar : float
        :math:`\bar w = \max_{w \in W} \|E w\|_P`.
    region : (lb, ub) or None
        The state box of the design.
    """

    metric: Any
    method: str
    jacobians: Any
    w_bar: float
    region: tuple[FloatArray, FloatArray] | None

    @property
    def certified(self) -> bool:
        """True if the LMI vertices come from a certified Jacobian enclosure."""
        return bool(self.jacobians is not None and self.jacobians.certified)

    @property
    def P(self) -> FloatArray:
        """The metric :math:`P`."""
        return np.asarray(self.metric.P, dtype=float)

    @property
    def K(self) -> FloatArray:
        """The gain :math:`K` (``u = v - K (x - z)``)."""
        return np.asarray(self.metric.K, dtype=float)


def design_metric(
    ocp: OCP,
    disturbance_set: Any,
    box: tuple[FloatArray, FloatArray] | None,
    *,
    metric: Any = None,
    jacobians: Any = None,
    rho: float | None = None,
    grid_points: int = 5,
    subdivisions: int | ArrayLike = 8,
    interval_f: Any = None,
    jacobian_samples: int = JACOBIAN_SAMPLES,
    rng: np.random.Generator | None = None,
) -> MetricDesign:
    r"""Design (or take) the contraction metric over ``box`` x input box and bound ``W`` in it.

    Parameters
    ----------
    ocp : OCP
        Its model, and its input set (the input box of the design).
    disturbance_set : Polytope or (k, nw) vertices
        ``W``; :math:`\bar w` is the largest :math:`\|E w\|_P` over its vertices.
    box : (lb, ub) or None
        The state region (checked, see :func:`robmpc.controllers.robust.common.region_box`);
        needed unless ``metric`` is given.
    metric : ContractionMetric, optional
        Used as given (label ``"given by the user"``).
    jacobians : {"grid", "interval"} or JacobianPolytope, optional
        Vertices of the LMI: ``None``/``"grid"``, the exact Jacobians at at most
        ``jacobian_samples`` points (an estimate); ``"interval"``, the certified box of
        :func:`robmpc.tubes.jacobian_polytope` (at most :data:`INTERVAL_BOXES` sub-boxes);
        a JacobianPolytope, checked to contain the exact Jacobians at those points.
    rho : float, optional
        Solve the LMI at this rate (default: the smallest feasible one).
    grid_points, subdivisions, interval_f, jacobian_samples :
        Sampling grid per dimension, interval sub-boxes, interval replacement of ``model.f``,
        and the bound on the Jacobian samples.
    rng : numpy.random.Generator, optional

    Returns
    -------
    MetricDesign

    Raises
    ------
    ValidationError
        Both ``metric`` and ``jacobians``; no ``metric`` and no region; a polytope that does
        not contain the sampled Jacobians.
    TighteningError
        No contraction metric exists at the requested rate (from the LMI).
    """
    m, method, jp = _metric(
        ocp, box, metric, jacobians, rho, grid_points, subdivisions, interval_f,
        jacobian_samples, rng,
    )  # fmt: skip
    Wv = disturbance_vertices(ocp.model, disturbance_set)
    w_bar = float(disturbance_bound(Wv, np.asarray(m.P, dtype=float)))
    return MetricDesign(metric=m, method=method, jacobians=jp, w_bar=w_bar, region=box)


def metric_keywords_given(
    *,
    metric: Any,
    jacobians: Any,
    rho: float | None,
    grid_points: int,
    subdivisions: Any,
    interval_f: Any,
    jacobian_samples: int,
    rng: Any,
) -> dict[str, bool]:
    """Which keywords of :func:`design_metric` differ from their defaults.

    For the tube controllers that design a metric and refuse these keywords next to a
    precomputed ``design=`` (:func:`robmpc.controllers.robust.common.check_no_design_keywords`).
    The defaults: no ``metric``, ``jacobians``, ``rho``, ``interval_f`` or ``rng``;
    ``grid_points=5``, ``subdivisions=8``, ``jacobian_samples=JACOBIAN_SAMPLES``.
    """
    return {
        "metric": metric is not None,
        "jacobians": jacobians is not None,
        "rho": rho is not None,
        "grid_points": grid_points != 5,
        "subdivisions": not (isinstance(subdivisions, int) and subdivisions == 8),
        "interval_f": interval_f is not None,
        "jacobian_samples": jacobian_samples != JACOBIAN_SAMPLES,
        "rng": rng is not None,
    }
