"""Study tools: feasible regions, tightening margins, closed-loop metrics and sweeps.

Public names
------------
* :mod:`robmpc.studies.regions`: the feasible region of a controller in 2-D,
  :func:`feasible_region` -> :class:`FeasibleRegion` (exact projection or ray bisection; the
  ray tests by the controller's own step with :func:`controller_feasibility`); its
  ``(x, z)`` constraint set :func:`feasibility_set` -> :class:`FeasibilitySet`, the exact test
  :func:`is_feasible`, the sampled volume in higher dimensions :func:`feasible_volume` ->
  :class:`VolumeEstimate`; :func:`polygon_area`.
* :mod:`robmpc.studies.metrics`: tightening margins per stage (:func:`tightening_margins`,
  :func:`margin_table`), the closed-loop cost over Monte Carlo runs
  (:func:`closed_loop_cost` -> :class:`ClosedLoopCost`), solve-time statistics
  (:func:`solve_time_stats`, :func:`shifted_geometric_mean`).
* :mod:`robmpc.studies.sweeps`: :func:`sweep` over a parameter grid (:func:`grid_points`)
  with any ``concurrent.futures``-style executor (process pool, dask), resumable on disk
  (:func:`point_key`, :func:`load_results`).
* :mod:`robmpc.studies.conservatism`: the conservatism-vs-horizon study used by
  ``robmpc study horizon`` and the notebooks: controllers built by name
  (:func:`build_controller` from :data:`CONTROLLERS` on the plants :data:`LINEAR_SYSTEMS` of
  :func:`example_system`; :func:`build_cstr_controller` from :data:`NONLINEAR_CONTROLLERS` on
  :func:`cstr_system`, tubes estimated over :data:`CSTR_REGION`) and one grid point per call
  (:func:`horizon_point`, :func:`cstr_horizon_point`).
* :mod:`robmpc.studies.paradigms`: the conservatism study over the robust paradigms,
  :func:`paradigm_study` (one row per horizon and paradigm: area with its proven error, cost,
  violation rate, solve time) over the registry :data:`PARADIGMS` of :class:`Paradigm`
  builders (:func:`register_paradigm`).
"""

from robmpc.studies.conservatism import (
    CONTROLLERS,
    CSTR_REGION,
    LINEAR_SYSTEMS,
    NONLINEAR_CONTROLLERS,
    build_controller,
    build_cstr_controller,
    cstr_horizon_point,
    cstr_system,
    example_system,
    horizon_point,
)
from robmpc.studies.metrics import (
    ClosedLoopCost,
    closed_loop_cost,
    margin_table,
    shifted_geometric_mean,
    solve_time_stats,
    tightening_margins,
)
from robmpc.studies.paradigms import PARADIGMS, Paradigm, paradigm_study, register_paradigm
from robmpc.studies.regions import (
    FeasibilitySet,
    FeasibleRegion,
    VolumeEstimate,
    controller_feasibility,
    feasibility_set,
    feasible_region,
    feasible_volume,
    is_feasible,
    polygon_area,
)
from robmpc.studies.sweeps import grid_points, load_results, point_key, sweep

__all__ = [
    "CONTROLLERS",
    "CSTR_REGION",
    "LINEAR_SYSTEMS",
    "NONLINEAR_CONTROLLERS",
    "PARADIGMS",
    "ClosedLoopCost",
    "FeasibilitySet",
    "FeasibleRegion",
    "Paradigm",
    "VolumeEstimate",
    "build_controller",
    "build_cstr_controller",
    "closed_loop_cost",
    "controller_feasibility",
    "cstr_horizon_point",
    "cstr_system",
    "example_system",
    "feasibility_set",
    "feasible_region",
    "feasible_volume",
    "grid_points",
    "horizon_point",
    "is_feasible",
    "load_results",
    "margin_table",
    "paradigm_study",
    "point_key",
    "polygon_area",
    "register_paradigm",
    "shifted_geometric_mean",
    "solve_time_stats",
    "sweep",
    "tightening_margins",
]
