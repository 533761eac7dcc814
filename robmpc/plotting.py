"""Matplotlib helpers for 2-D sets and the study plots (matplotlib, an optional dependency,
is imported inside the functions).

Install the ``plot`` extra (``pip install robmpc[plot]``) to use them.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from robmpc._geometry import polygon_area, sort_ccw
from robmpc.exceptions import DimensionError
from robmpc.sets.ellipsoid import Ellipsoid
from robmpc.sets.polytope import Polytope

__all__ = [
    "get_axes",
    "plot_ellipsoid",
    "plot_polygon",
    "plot_polytope",
    "plot_set",
    "support_polygon",
]

FloatArray = NDArray[np.float64]


def get_axes(ax: Any = None) -> Any:
    """``ax`` itself, or the axes of a new figure (``plt.subplots()``) when ``ax`` is None.

    Raises
    ------
    ImportError
        matplotlib is not installed (with the install hint).
    """
    if ax is None:
        try:
            import matplotlib.pyplot as plt
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise ImportError("plotting needs matplotlib: pip install 'robmpc[plot]'") from exc
        _, ax = plt.subplots()
    return ax


def plot_polygon(
    vertices: FloatArray,
    ax: Any = None,
    *,
    fill: bool = True,
    alpha: float = 0.3,
    color: Any = None,
    label: str | None = None,
    **kwargs: Any,
) -> Any:
    """Draw a closed polygon with the given vertices (``(k, 2)``, in boundary order).

    One vertex draws a point, two draw a segment. Returns the axes; the patch (or line) is
    the last artist added to it.
    """
    from matplotlib.patches import Polygon as MplPolygon

    ax = get_axes(ax)
    V = np.asarray(vertices, dtype=float)
    if V.ndim != 2 or V.shape[1] != 2:
        raise DimensionError(f"vertices must have shape (k, 2), got {V.shape}")
    if V.shape[0] <= 2:
        ax.plot(V[:, 0], V[:, 1], marker="o", color=color, label=label, **kwargs)
    else:
        edge = kwargs.pop("edgecolor", color)
        face = kwargs.pop("facecolor", color)
        patch = MplPolygon(
            V,
            closed=True,
            fill=fill,
            alpha=alpha if fill else None,
            facecolor=face,
            edgecolor=edge,
            label=label,
            **kwargs,
        )
        ax.add_patch(patch)
    ax.update_datalim(V)
    ax.autoscale_view()
    return ax


def plot_polytope(P: Any, ax: Any = None, **kwargs: Any) -> Any:
    """Draw a bounded 2-D :class:`~robmpc.sets.Polytope` (vertices in counter-clockwise order)."""
    if P.dim != 2:
        raise DimensionError(f"plot_polytope needs a 2-D polytope, got dim {P.dim}")
    V = sort_ccw(P.vertices())
    return plot_polygon(V, ax=ax, **kwargs)


def plot_ellipsoid(E: Any, ax: Any = None, k: int = 200, **kwargs: Any) -> Any:
    """Draw a 2-D :class:`~robmpc.sets.Ellipsoid` from ``k`` boundary points."""
    if E.dim != 2:
        raise DimensionError(f"plot_ellipsoid needs a 2-D ellipsoid, got dim {E.dim}")
    return plot_polygon(E.boundary_points(k), ax=ax, **kwargs)


def support_polygon(S: Any, k: int = 128) -> FloatArray:
    """Vertices of the outer polygon :math:`\\bigcap_j \\{x : d_j^\\top x \\le h_S(d_j)\\}`.

    ``k`` unit directions :math:`d_j` evenly spread on the circle; the polygon contains the
    2-D set ``S`` and converges to it as ``k`` grows. Works for any set with ``support``.
    """
    if S.dim != 2:
        raise DimensionError(f"support_polygon needs a 2-D set, got dim {S.dim}")
    t = np.linspace(0.0, 2.0 * np.pi, int(k), endpoint=False)
    D = np.column_stack([np.cos(t), np.sin(t)])
    return Polytope(D, np.asarray(S.support(D))).vertices()


def plot_set(S: Any, ax: Any = None, k: int = 128, **kwargs: Any) -> Any:
    """Draw any 2-D convex set: exactly for polytopes and ellipsoids, otherwise through
    :func:`support_polygon` with ``k`` directions."""
    if isinstance(S, Polytope):
        return plot_polytope(S, ax=ax, **kwargs)
    if isinstance(S, Ellipsoid):
        return plot_ellipsoid(S, ax=ax, k=max(int(k), 3), **kwargs)
    if hasattr(S, "to_polytope"):
        return plot_polytope(S.to_polytope(), ax=ax, **kwargs)
    return plot_polygon(support_polygon(S, k), ax=ax, **kwargs)


# --- study plots (robmpc.studies, robmpc.benchmarking) ---------------------------------------
__all__ += ["plot_area_vs_horizon", "plot_regions", "plot_solver_summary"]


def plot_regions(
    regions: Any,
    ax: Any = None,
    *,
    colors: Any = None,
    alpha: float = 0.25,
    xlabel: str = "x1",
    ylabel: str = "x2",
) -> Any:
    """Draw feasible regions on one axes, largest first, with a legend.

    Parameters
    ----------
    regions : mapping label -> FeasibleRegion or (k, 2) vertices
        E.g. ``{"mpc": feasible_region(mpc), "tube": feasible_region(tube)}``.
    """
    ax = get_axes(ax)
    items = []
    for label, r in dict(regions).items():
        V = np.asarray(getattr(r, "vertices", r), dtype=float).reshape(-1, 2)
        items.append((label, V))
    items.sort(key=lambda it: -polygon_area(it[1]) if it[1].shape[0] >= 3 else 0.0)
    for i, (label, V) in enumerate(items):
        color = (colors or {}).get(label, f"C{i}") if isinstance(colors, dict) else f"C{i}"
        if V.shape[0] == 0:
            ax.plot([], [], color=color, label=f"{label} (empty)")
            continue
        plot_polygon(V, ax=ax, alpha=alpha, color=color, label=label)
        ax.plot(*np.vstack([V, V[:1]]).T, color=color, lw=1.0)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend(loc="best", fontsize="small")
    return ax


def plot_area_vs_horizon(
    table: Any,
    ax: Any = None,
    *,
    value: str = "area",
    by: str = "controller",
    horizon: str = "horizon",
    logy: bool = False,
) -> Any:
    """Line plot of ``value`` against the horizon, one line per ``by`` group (a DataFrame
    from :func:`robmpc.sweep` / ``horizon_point``); missing or NaN values are skipped."""
    ax = get_axes(ax)
    for i, (name, g) in enumerate(table.groupby(by, sort=False)):
        g = g.sort_values(horizon)
        y = np.asarray(g[value], dtype=float)
        ax.plot(np.asarray(g[horizon]), y, "o-", color=f"C{i}", label=str(name), ms=4)
    ax.set_xlabel("horizon N")
    ax.set_ylabel(value.replace("_", " "))
    if logy:
        ax.set_yscale("log")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    return ax


def plot_solver_summary(summary: Any, ax: Any = None, *, value: str = "sgm_time") -> Any:
    """Horizontal bars of a solver summary (:func:`robmpc.benchmarking.summarize`), log scale,
    labelled with the success rate."""
    ax = get_axes(ax)
    s = summary.sort_values(value)
    y = np.arange(len(s))
    ax.barh(y, np.asarray(s[value], dtype=float), color="C0", alpha=0.8)
    ax.set_yticks(y, [str(i) for i in s.index])
    for yi, (v, rate) in enumerate(zip(s[value], s["success_rate"])):
        ax.text(float(v), yi, f"  {rate:.0f}% ok", va="center", fontsize="small")
    ax.set_xscale("log")
    ax.set_xlabel(f"{value.replace('_', ' ')} (shifted geometric mean, ms)")
    ax.invert_yaxis()
    return ax
