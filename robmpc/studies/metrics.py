"""Study metrics: tightening margins per stage, closed-loop cost over Monte Carlo runs, solve times.

These read what the controllers and tubes already expose (``controller.ocp`` with its margins,
``tube.state_margins(F, N)``, :func:`robmpc.monte_carlo`) and return plain numbers or pandas
DataFrames (pandas is imported lazily: ``pip install robmpc[studies]``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from robmpc._validation import as_vector
from robmpc.exceptions import ValidationError
from robmpc.simulate import monte_carlo
from robmpc.solution import CONSTRAINT_TOL

__all__ = [
    "ClosedLoopCost",
    "closed_loop_cost",
    "margin_table",
    "shifted_geometric_mean",
    "solve_time_stats",
    "tightening_margins",
]

FloatArray = NDArray[np.float64]


def _pandas() -> Any:
    try:
        import pandas as pd
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("study tables need pandas: pip install 'robmpc[studies]'") from exc
    return pd


def _rows_frame(
    kind: str, H: FloatArray, h: FloatArray, margins: FloatArray, first_stage: int = 0
) -> list[dict[str, Any]]:
    rows = []
    for k in range(margins.shape[0]):
        for j in range(H.shape[0]):
            bound = float(h[j])
            m = float(margins[k, j])
            rows.append(
                {
                    "set": kind,
                    "stage": k + first_stage,
                    "row": j,
                    "H_row": np.array2string(H[j], precision=3),
                    "bound": bound,
                    "margin": m,
                    "tightened": bound - m,
                    "relative": m / abs(bound) if bound != 0 else math.inf,
                }
            )
    return rows


def margin_table(
    tube: Any,
    horizon: int,
    state_set: Any = None,
    input_set: Any = None,
) -> Any:
    """Per-stage margins of a tube (:mod:`robmpc.tubes`) for the rows of the given sets.

    Parameters
    ----------
    tube : Tube
        Anything with ``state_margins(F, N)`` -> (N+1, m) and ``input_margins(G, N)`` -> (N, m).
    horizon : int
    state_set, input_set : Polytope, optional
        ``{x : F x <= f}``, ``{u : G u <= g}``.

    Returns
    -------
    pandas.DataFrame
        One row per (set, stage, constraint row): ``set, stage, row, H_row, bound, margin,
        tightened, relative`` (``relative = margin / |bound|``, docs/theory.md §5.4 metric (i)).
    """
    pd = _pandas()
    rows: list[dict[str, Any]] = []
    if state_set is not None:
        F, f = np.asarray(state_set.H, float), np.asarray(state_set.h, float)
        rows += _rows_frame("state", F, f, np.asarray(tube.state_margins(F, horizon)))
    if input_set is not None:
        G, g = np.asarray(input_set.H, float), np.asarray(input_set.h, float)
        rows += _rows_frame("input", G, g, np.asarray(tube.input_margins(G, horizon)))
    return pd.DataFrame(rows)


def tightening_margins(controller: Any) -> Any:
    """Per-stage margins of the problem a controller solves (zeros for nominal MPC).

    Reads ``controller.ocp`` (``F, f, state_margins`` and ``G, g, input_margins``); works
    for every controller whose tightened problem is an :class:`robmpc.OCP`.

    Returns
    -------
    pandas.DataFrame
        As :func:`margin_table`.
    """
    pd = _pandas()
    ocp = getattr(controller, "ocp", None)
    if ocp is None or not hasattr(ocp, "tightened_state_bounds"):
        raise ValidationError(
            f"{type(controller).__name__} has no OCP (controller.ocp); use margin_table(tube, ...)"
        )
    rows: list[dict[str, Any]] = []
    N = ocp.horizon
    if ocp.F is not None:
        mu = ocp.state_margins if ocp.state_margins is not None else np.zeros((N + 1, len(ocp.f)))
        rows += _rows_frame("state", ocp.F, ocp.f, np.asarray(mu))
    if ocp.G is not None:
        nu = ocp.input_margins if ocp.input_margins is not None else np.zeros((N, len(ocp.g)))
        rows += _rows_frame("input", ocp.G, ocp.g, np.asarray(nu))
    return pd.DataFrame(rows)


def shifted_geometric_mean(values: ArrayLike, shift: float = 10.0) -> float:
    """Shifted geometric mean ``exp(mean(log(v + shift))) - shift``.

    The summary statistic of solver benchmarks (Mittelmann; qpbenchmark by S. Caron): less
    sensitive than the arithmetic mean to a few outliers and than the geometric mean to tiny
    values. ``values`` must be ``>= 0`` (e.g. times in milliseconds; failures replaced by a
    penalty time by the caller).
    """
    v = np.asarray(values, dtype=float).ravel()
    if v.size == 0:
        return math.nan
    if np.any(v < 0) or not np.all(np.isfinite(v)):
        raise ValidationError("shifted_geometric_mean needs finite values >= 0")
    if shift <= 0:
        raise ValidationError(f"shift must be positive, got {shift}")
    return float(np.exp(np.mean(np.log(v + shift))) - shift)


def solve_time_stats(times: ArrayLike) -> dict[str, float]:
    """Summary of solve times (seconds): ``n, mean, median, p90, p99, max, min`` (NaNs dropped)."""
    t = np.asarray(times, dtype=float).ravel()
    t = t[np.isfinite(t)]
    if t.size == 0:
        return dict.fromkeys(("n", "mean", "median", "p90", "p99", "max", "min"), math.nan)
    return {
        "n": float(t.size),
        "mean": float(np.mean(t)),
        "median": float(np.median(t)),
        "p90": float(np.percentile(t, 90)),
        "p99": float(np.percentile(t, 99)),
        "max": float(np.max(t)),
        "min": float(np.min(t)),
    }


@dataclass(frozen=True, eq=False)
class ClosedLoopCost:
    """Closed-loop cost over Monte Carlo runs (docs/theory.md §5.4 metric (iii)).

    Attributes
    ----------
    costs : (runs,) ndarray
        ``sum_t x_t' Q x_t + u_t' R u_t`` per run.
    mean, std : float
    feasible : (runs,) bool ndarray
        Every solve of the run succeeded (no fallback).
    violations : int
        Number of (run, step) state/input constraint violations.
    solve_times : dict
        :func:`solve_time_stats` of all solves.
    result : MonteCarloResult
    """

    costs: FloatArray
    mean: float
    std: float
    feasible: NDArray[np.bool_]
    violations: int
    solve_times: dict[str, float] = field(default_factory=dict)
    result: Any = None


def closed_loop_cost(
    plant: Any,
    controller: Any,
    x0: ArrayLike,
    steps: int,
    *,
    runs: int = 10,
    disturbance: Any = None,
    rng: np.random.Generator | None = None,
    Q: ArrayLike | None = None,
    R: ArrayLike | None = None,
    state_set: Any = None,
    input_set: Any = None,
    tol: float = CONSTRAINT_TOL,
    state_reference: ArrayLike | None = None,
    input_reference: ArrayLike | None = None,
) -> ClosedLoopCost:
    """Monte Carlo closed-loop cost of ``controller`` on ``plant`` from ``x0``.

    Parameters
    ----------
    plant, controller, x0, steps, runs, disturbance, rng :
        As for :func:`robmpc.monte_carlo` (``disturbance`` a sampler such as
        :class:`robmpc.disturbances.UniformDisturbance`, drawn with ``rng``).
    Q, R : array_like, optional
        Weights of the cost (default: ``controller.ocp.cost``).
    state_set, input_set : Polytope, optional
        Sets whose violations are counted.
    tol : float
        A violation is counted when a constraint is exceeded by more than ``tol`` (default
        :data:`robmpc.solution.CONSTRAINT_TOL`, 1e-6, the solvers' default tolerance: smaller
        excesses are solver accuracy; the same default as :meth:`robmpc.Trajectory.violations`).
    state_reference, input_reference : (nx,), (nu,) array_like, optional
        Constant set point: the cost is then of ``x - x_ref`` and ``u - u_ref``.
    """
    if Q is None or R is None:
        ocp = getattr(controller, "ocp", None)
        if ocp is None:
            raise ValidationError("pass Q and R (the controller has no ocp.cost)")
        Q = ocp.cost.Q if Q is None else Q
        R = ocp.cost.R if R is None else R
    Qm = np.asarray(Q, dtype=float)
    Rm = np.asarray(R, dtype=float)
    as_vector("x0", x0, int(plant.nx))
    res = monte_carlo(
        plant, controller, x0, int(steps), runs=int(runs), disturbance=disturbance, rng=rng
    )
    Xs = res.states[:, :-1]
    Us = res.inputs
    if state_reference is not None:
        Xs = Xs - as_vector("state_reference", state_reference, Xs.shape[-1])
    if input_reference is not None:
        Us = Us - as_vector("input_reference", input_reference, Us.shape[-1])
    costs = np.einsum("rti,ij,rtj->r", Xs, Qm, Xs) + np.einsum("rti,ij,rtj->r", Us, Rm, Us)
    viol = 0
    if state_set is not None or input_set is not None:
        viol = int(res.violations(state_set, input_set, tol).count)
    return ClosedLoopCost(
        costs=np.asarray(costs, dtype=float),
        mean=float(np.mean(costs)),
        std=float(np.std(costs)),
        feasible=res.recursively_feasible & ~np.any(res.fallbacks, axis=1),
        violations=viol,
        solve_times=solve_time_stats(res.solve_times),
        result=res,
    )
