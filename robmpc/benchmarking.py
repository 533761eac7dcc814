"""Solver comparison on MPC QPs, in the style of qpbenchmark (S. Caron et al.).

Shared by ``robmpc bench``, notebook 02 and ``benchmarks/`` scripts. :func:`compare_solvers`
solves every problem with every solver at one tolerance ``preset``; *success* means a success
status **and** residuals within the preset's tolerances, recomputed from the data by
:class:`robmpc.Solution`'s residual methods (not taken from the solver):

.. math::

   r_p \\le f(\\epsilon_a + \\epsilon_r \\max(\\|Ax\\|_\\infty, \\|(l, u)\\|_{\\infty}))
   ,\\quad
   r_d \\le f(\\epsilon_a + \\epsilon_r \\max(\\|Px\\|_\\infty, \\|A^T y\\|_\\infty,
   \\|q\\|_\\infty)),\\quad
   |gap| \\le f(\\epsilon_a + \\epsilon_r \\max(1, |J|))

with ``f = tolerance_factor`` (default 10: solvers scale their problems internally) and
``(eps_a, eps_r)`` of the preset (``robmpc.backends.PRESETS``); accuracy is measured against a
high-accuracy reference solve (``|J - J_ref| / (1 + |J_ref|)`` and ``||x - x_ref||_inf``).
With ``criterion="qpbenchmark"`` it applies qpbenchmark's own test instead, to compare
verdicts with its published tables: qpbenchmark's settings and solver configurations, and a
solution passes when all three of its residuals, *absolute and unscaled*, are strictly below
the setting's tolerance:

.. math::

   r_p < t,\\quad r_d < t,\\quad r_g < t .

Public names
------------
:class:`BenchmarkProblem`
    A named QP, with its transcription and ``x0`` for MPC problems.
:func:`mpc_problem`, :func:`mpc_problems`
    Random but reproducible linear MPC QPs over ``nx, nu, N`` in sparse (multiple shooting)
    or condensed form, transcribed by :mod:`robmpc.transcription` (mildly unstable plant, box
    constraints on states and inputs, LQR terminal weight); one, or one per size, form, seed.
:func:`load_npz_problems`
    Every qpsolvers/qpbenchmark ``.npz`` problem of a folder.
:func:`compare_solvers`
    One DataFrame row per (problem, solver): status, success, times, residuals, accuracy.
:func:`summarize`
    Per solver, success rate and the shifted geometric mean of the solve time (failures
    counted at a penalty time, as qpbenchmark does), relative to the best.
:func:`parametric_overhead`
    The MPC loop ``x0 -> (q, l, u) -> warm re-solve`` with a persistent
    :class:`robmpc.Solver` versus a rebuilt one: median wall and solver times, i.e. robmpc's
    own overhead.
:func:`success_tolerances`
    ``(eps_abs, eps_rel)`` of a tolerance preset, as :func:`compare_solvers` judges success.
:data:`QPBENCHMARK_TOLERANCES`, :data:`QPBENCHMARK_TIME_LIMIT`
    qpbenchmark's settings (name to absolute tolerance) and its time limit in seconds.
:func:`qpbenchmark_options`
    The native options that configure a solver as a qpbenchmark setting does.
:func:`qpbenchmark_residuals`
    Primal residual, dual residual and duality gap as qpbenchmark measures them.
:func:`markdown_table`
    A GitHub-markdown table of a DataFrame (no ``tabulate`` dependency).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from robmpc.backends import PRESETS, Solver, backend_capabilities, solve
from robmpc.cost import QuadraticCost
from robmpc.exceptions import OptionError, RobMPCError, ValidationError
from robmpc.models import LinearModel
from robmpc.ocp import OCP
from robmpc.programs import QP
from robmpc.sets import Polytope
from robmpc.studies.metrics import shifted_geometric_mean
from robmpc.transcription import transcribe

__all__ = [
    "QPBENCHMARK_TIME_LIMIT",
    "QPBENCHMARK_TOLERANCES",
    "BenchmarkProblem",
    "compare_solvers",
    "load_npz_problems",
    "markdown_table",
    "mpc_problem",
    "mpc_problems",
    "parametric_overhead",
    "qpbenchmark_options",
    "qpbenchmark_residuals",
    "success_tolerances",
    "summarize",
]

#: qpbenchmark's settings and the tolerance each validates the primal residual, dual residual
#: and duality gap at (absolute); ``"default"`` runs every solver with its own defaults.
QPBENCHMARK_TOLERANCES: dict[str, float] = {
    "default": 1.0,
    "low_accuracy": 1e-3,
    "mid_accuracy": 1e-6,
    "high_accuracy": 1e-9,
}

#: qpbenchmark's time limit (seconds), passed to the solvers that have one.
QPBENCHMARK_TIME_LIMIT = 10.0


@dataclass(frozen=True, eq=False)
class BenchmarkProblem:
    """A named QP of a benchmark.

    Attributes
    ----------
    name : str
    qp : robmpc.QP
    transcription : Transcription or None
        For MPC problems: the transcription (for the parametric loop).
    x0 : ndarray or None
        The state the QP was built for (MPC problems).
    info : dict
        ``nx, nu, horizon, form, seed`` for MPC problems; ``path`` for loaded files.
    """

    name: str
    qp: Any
    transcription: Any = None
    x0: Any = None
    info: dict[str, Any] = field(default_factory=dict)


def mpc_problem(
    nx: int,
    nu: int,
    horizon: int,
    form: str = "sparse",
    seed: int = 0,
) -> BenchmarkProblem:
    """A reproducible random linear MPC QP: a mildly unstable plant with box constraints.

    ``A`` is random with spectral radius 1.05 (mildly unstable), ``B`` random normal,
    ``|x_i| <= 5``, ``|u_j| <= 1``, ``Q = I``, ``R = 0.1 I``, LQR terminal weight, no terminal
    set, and ``x0`` random with ``|x0_i| <= 2`` (the initial state is not constrained, so
    the problem is feasible when the inputs can keep the state in the box; the generator
    redraws ``x0`` until the QP is feasible, checked with clarabel).

    Parameters
    ----------
    nx, nu, horizon : int
    form : {"sparse", "condensed"}
    seed : int
        ``numpy.random.default_rng(seed)`` draws ``A, B, x0``.
    """
    if form not in ("sparse", "condensed"):
        raise OptionError(f"form must be 'sparse' or 'condensed', got {form!r}")
    for name, v in (("nx", nx), ("nu", nu), ("horizon", horizon)):
        if int(v) != v or v < 1:
            raise ValidationError(f"{name} must be a positive integer, got {v!r}")
    rng = np.random.default_rng([int(seed), int(nx), int(nu), int(horizon)])
    A = rng.normal(size=(nx, nx))
    A *= 1.05 / max(np.max(np.abs(np.linalg.eigvals(A))), 1e-9)
    B = rng.normal(size=(nx, nu))
    model = LinearModel(A, B)
    cost = QuadraticCost(np.eye(nx), 0.1 * np.eye(nu))
    ocp = OCP(
        model,
        int(horizon),
        cost,
        state_set=Polytope.box(-5 * np.ones(nx), 5 * np.ones(nx)),
        input_set=Polytope.box(-np.ones(nu), np.ones(nu)),
    )
    tr = transcribe(ocp, form)  # type: ignore[arg-type]
    x0 = rng.uniform(-2, 2, size=nx)
    for _ in range(20):
        qp = tr.qp(x0)
        if solve(qp, "clarabel").status.is_success:
            break
        x0 = 0.5 * x0
    name = f"mpc_nx{nx}_nu{nu}_N{horizon}_{form}_s{seed}"
    info = {"nx": nx, "nu": nu, "horizon": horizon, "form": form, "seed": seed}
    return BenchmarkProblem(name, qp, tr, x0, info)


def mpc_problems(
    sizes: Iterable[tuple[int, int, int]],
    forms: Sequence[str] = ("sparse", "condensed"),
    seeds: Sequence[int] = (0,),
) -> list[BenchmarkProblem]:
    """:func:`mpc_problem` for every ``(nx, nu, N)`` in ``sizes``, form and seed."""
    return [mpc_problem(nx, nu, N, f, s) for (nx, nu, N) in sizes for f in forms for s in seeds]


def load_npz_problems(
    folder: str | Path, pattern: str = "*.npz", *, allow_pickle: bool = False
) -> list[BenchmarkProblem]:
    """Every qpsolvers / qpbenchmark ``.npz`` problem in ``folder`` (sorted by name).

    ``allow_pickle`` is passed to :meth:`robmpc.QP.load_npz` (needed for files whose
    matrices were saved as scipy.sparse objects; only for trusted files).

    Raises
    ------
    ValidationError
        If the folder does not exist or holds no matching file.
    """
    p = Path(folder)
    if not p.is_dir():
        raise ValidationError(f"npz folder {str(p)!r} does not exist")
    files = sorted(p.glob(pattern))
    if not files:
        raise ValidationError(f"no {pattern} files in {str(p)!r}")
    return [
        BenchmarkProblem(f.stem, QP.load_npz(f, allow_pickle=allow_pickle), info={"path": str(f)})
        for f in files
    ]


def success_tolerances(preset: str | None) -> tuple[float, float]:
    """``(eps_abs, eps_rel)`` of a tolerance preset (``"native"`` is judged as ``"default"``)."""
    name = "default" if preset in (None, "native") else preset
    if name not in PRESETS:
        raise OptionError(f"unknown preset {preset!r}; choose one of {sorted(PRESETS)}")
    ea, er = PRESETS[name]
    assert ea is not None and er is not None
    return float(ea), float(er)


def qpbenchmark_options(solver: str, settings: str) -> dict[str, Any]:
    """Native options that configure ``solver`` as qpbenchmark's ``settings`` do.

    qpbenchmark asks every solver for an *absolute* tolerance ``t`` with the relative ones
    set to 0 (its settings table): Clarabel ``tol_feas = tol_gap_abs = t``,
    ``tol_gap_rel = 0``; OSQP and SCS ``eps_abs = t``, ``eps_rel = 0``; PIQP and ProxQP
    ``eps_abs = eps_duality_gap_abs = t``, the relative ones 0, ``check_duality_gap``; DAQP
    ``primal_tol = dual_tol = t``; HiGHS ``primal_feasibility_tolerance =
    dual_feasibility_tolerance = t``; CVXOPT and ECOS ``feastol = t``; quadprog nothing. Its
    ``"default"`` sets only the time limits (OSQP, SCS, HiGHS). Pass the result as
    ``robmpc.solve(qp, solver, preset="native", options=...)``.

    Parameters
    ----------
    solver : str
        A native backend (``"clarabel"``, ``"osqp"``, ``"daqp"``, ``"piqp"``, ``"proxqp"``)
        or a ``"qpsolvers:<name>"`` route.
    settings : str
        A key of :data:`QPBENCHMARK_TOLERANCES`.

    Raises
    ------
    OptionError
        Unknown settings, or a solver qpbenchmark has no configuration for.
    """
    if settings not in QPBENCHMARK_TOLERANCES:
        raise OptionError(
            f"unknown qpbenchmark settings {settings!r}; choose one of "
            f"{sorted(QPBENCHMARK_TOLERANCES)}"
        )
    name = solver.split(":", 1)[1] if solver.startswith("qpsolvers:") else solver
    t = QPBENCHMARK_TOLERANCES[settings]
    tl = QPBENCHMARK_TIME_LIMIT
    gap = {"check_duality_gap": True, "eps_duality_gap_abs": t, "eps_duality_gap_rel": 0.0}
    table: dict[str, tuple[dict[str, Any], dict[str, Any]]] = {
        # solver: (options of "default", options of the accuracy settings)
        "clarabel": ({}, {"tol_feas": t, "tol_gap_abs": t, "tol_gap_rel": 0.0}),
        "osqp": ({"time_limit": tl}, {"eps_abs": t, "eps_rel": 0.0, "time_limit": tl}),
        "daqp": ({}, {"primal_tol": t, "dual_tol": t}),
        "piqp": ({}, {"eps_abs": t, "eps_rel": 0.0, **gap}),
        "proxqp": ({}, {"eps_abs": t, "eps_rel": 0.0, **gap}),
        "highs": (
            {"time_limit": tl},
            {"primal_feasibility_tolerance": t, "dual_feasibility_tolerance": t, "time_limit": tl},
        ),
        "scs": ({"time_limit_secs": tl}, {"eps_abs": t, "eps_rel": 0.0, "time_limit_secs": tl}),
        "cvxopt": ({}, {"feastol": t}),
        "ecos": ({}, {"feastol": t}),
        "quadprog": ({}, {}),
    }
    if name not in table or (":" in solver and not solver.startswith("qpsolvers:")):
        raise OptionError(
            f"qpbenchmark has no settings for solver {solver!r} here; use one of "
            f"{sorted(table)} (native backends or 'qpsolvers:<name>')"
        )
    return dict(table[name][0 if settings == "default" else 1])


def qpbenchmark_residuals(sol: Any) -> tuple[float, float, float]:
    """Primal residual, dual residual and duality gap as qpbenchmark measures them.

    qpbenchmark takes them from :class:`qpsolvers.Solution` on the problem
    ``min 1/2 x'Px + q'x, G x <= h, A x = b, lb <= x <= ub``, absolute and unscaled, in the
    inf-norm: ``r_p = max(0, [G x - h]^+, |A x - b|, [lb - x]^+, [x - ub]^+)``,
    ``r_d = ||P x + q + G'z + A'y + z_box||``, and
    ``r_g = |x'Px + q'x + h'z + b'y + lb'z_box^- + ub'z_box^+|``. robmpc's rows
    ``l <= a'x <= u`` hold the same data: a one-sided row is a row of ``G`` (``z = y`` for
    ``a'x <= u``, ``z = -y`` for ``-a'x <= -l``), an equality a row of ``A``, and a two-sided
    row a box (``z_box = y``). So ``r_p`` and ``r_d`` are robmpc's
    :meth:`~robmpc.Solution.primal_residual` / :meth:`~robmpc.Solution.dual_residual`; the
    gap differs from :meth:`~robmpc.Solution.duality_gap` only on one-sided rows whose
    multiplier has the wrong sign (a first-order solver's round-off), which qpbenchmark counts
    as ``h'z`` with ``z < 0`` and robmpc leaves out.
    """
    prog = sol.program
    x = sol.x
    rp = sol.primal_residual()
    if sol.y is None and prog.m:
        return rp, math.inf, math.inf
    rd = sol.dual_residual()
    g = float(x @ (prog.P @ x)) + float(prog.q @ x)
    if prog.m:
        y = sol.y
        fl, fu = np.isfinite(prog.l), np.isfinite(prog.u)
        one_up = fu & ~fl  # G row a'x <= u, z = y
        one_lo = fl & ~fu  # G row -a'x <= -l, z = -y
        two = fl & fu  # equality (z = y) or box (z_box = y)
        eq = two & (prog.l == prog.u)
        box = two & ~eq
        g += float(prog.u[one_up] @ y[one_up]) + float(prog.l[one_lo] @ y[one_lo])
        g += float(prog.u[eq] @ y[eq])
        g += float(prog.u[box] @ np.maximum(y[box], 0.0) + prog.l[box] @ np.minimum(y[box], 0.0))
    return rp, rd, abs(g)


def _finite_inf(*vs: Any) -> float:
    out = 0.0
    for v in vs:
        a = np.asarray(v, dtype=float).ravel()
        a = a[np.isfinite(a)]
        if a.size:
            out = max(out, float(np.max(np.abs(a))))
    return out


def _judge(sol: Any, eps_abs: float, eps_rel: float, factor: float) -> dict[str, Any]:
    prog = sol.program
    x = sol.x
    Ax = prog.A @ x if prog.m else np.zeros(0)
    Px = prog.P @ x
    ATy = prog.A.T @ sol.y if (sol.y is not None and prog.m) else np.zeros(prog.n)
    rp = sol.primal_residual()
    rd = sol.dual_residual() if sol.y is not None else math.inf
    gap = sol.duality_gap() if sol.y is not None else math.inf
    tol_p = factor * (eps_abs + eps_rel * max(_finite_inf(Ax), _finite_inf(prog.l, prog.u)))
    tol_d = factor * (
        eps_abs + eps_rel * max(_finite_inf(Px), _finite_inf(ATy), _finite_inf(prog.q))
    )
    obj = 0.5 * float(x @ Px) + float(prog.q @ x)
    tol_g = factor * (eps_abs + eps_rel * max(1.0, abs(obj)))
    return {
        "primal_residual": rp,
        "dual_residual": rd,
        "duality_gap": gap,
        "objective": obj,
        "within_tolerance": bool(rp <= tol_p and rd <= tol_d and gap <= tol_g),
    }


def _judge_qpbenchmark(sol: Any, tol: float) -> dict[str, Any]:
    rp, rd, gap = qpbenchmark_residuals(sol)
    x = sol.x
    obj = 0.5 * float(x @ (sol.program.P @ x)) + float(sol.program.q @ x)
    return {
        "primal_residual": rp,
        "dual_residual": rd,
        "duality_gap": gap,
        "objective": obj,
        "within_tolerance": bool(rp < tol and rd < tol and gap < tol),
    }


def _solve_limited(
    qp: Any,
    solver: str,
    preset: str | None,
    time_limit: float | None,
    options: dict[str, Any] | None = None,
) -> Any:
    """``robmpc.solve`` with a time limit where the backend has one (some have none)."""
    if options is not None:  # qpbenchmark's configuration: native options, time limits in them
        return solve(qp, solver, preset="native", options=options)
    if time_limit is not None:
        try:
            return solve(qp, solver, preset=preset, time_limit=time_limit)
        except OptionError as exc:
            if "time_limit" not in str(exc):
                raise
    return solve(qp, solver, preset=preset)


def compare_solvers(
    problems: Sequence[BenchmarkProblem],
    solvers: Sequence[str],
    preset: str = "default",
    *,
    time_limit: float | None = 10.0,
    tolerance_factor: float = 10.0,
    reference: str | None = "clarabel",
    repeats: int = 1,
    progress: bool = False,
    criterion: str = "robmpc",
) -> Any:
    """Solve every problem with every solver; one DataFrame row per (problem, solver).

    Parameters
    ----------
    problems : sequence of BenchmarkProblem
    solvers : sequence of str
        Backend names (:func:`robmpc.available_solvers`); unknown names raise
        :class:`robmpc.BackendNotFound` before anything runs.
    preset : str
        Tolerance preset passed to every solver and used to judge success. With
        ``criterion="qpbenchmark"``: one of qpbenchmark's settings
        (:data:`QPBENCHMARK_TOLERANCES`: ``"default"``, ``"low_accuracy"``,
        ``"mid_accuracy"``, ``"high_accuracy"``).
    time_limit : float or None
        Seconds per solve, for the backends that have a time limit (piqp, proxqp, quadprog
        and a few others have none and run without).
    tolerance_factor : float
        ``f`` in the success test (module docstring).
    reference : str or None
        Backend of the accuracy reference, solved with ``preset="high"`` (None: no accuracy
        columns).
    repeats : int
        Solve each pair this many times (fresh setup each) and keep the fastest.
    progress : bool
        tqdm progress bar.
    criterion : {"robmpc", "qpbenchmark"}
        ``"robmpc"``: robmpc's presets and its scaled success test (module docstring);
        ``"qpbenchmark"``: qpbenchmark's solver configuration (:func:`qpbenchmark_options`,
        its time limit instead of ``time_limit``) and its absolute test
        (``tolerance_factor`` is not used).

    Returns
    -------
    pandas.DataFrame
        Columns ``problem, solver, status, success, solve_time, wall_time, setup_time,
        iterations, primal_residual, dual_residual, duality_gap, objective,
        objective_error, x_error, error`` (times in seconds; ``solve_time`` is the solver's
        own time, the wall time when the solver reports none or zero).
    """
    import pandas as pd

    for s in solvers:
        # BackendNotFound with the list of installed solvers, before any work
        backend_capabilities(s)
    if criterion not in ("robmpc", "qpbenchmark"):
        raise OptionError(f"criterion must be 'robmpc' or 'qpbenchmark', got {criterion!r}")
    native: dict[str, dict[str, Any] | None] = {s: None for s in solvers}
    if criterion == "qpbenchmark":
        native = {s: qpbenchmark_options(s, preset) for s in solvers}
        tol_qpb = QPBENCHMARK_TOLERANCES[preset]
    else:
        eps_abs, eps_rel = success_tolerances(preset)
    refs: dict[str, Any] = {}
    if reference is not None:
        for pb in problems:
            try:
                r = _solve_limited(pb.qp, reference, "high", time_limit)
                refs[pb.name] = r if r.status.is_success else None
            except RobMPCError:
                refs[pb.name] = None
    pairs = [(pb, s) for pb in problems for s in solvers]
    it: Iterable[tuple[BenchmarkProblem, str]] = pairs
    if progress:
        from tqdm.auto import tqdm

        it = tqdm(pairs, desc="bench", leave=False)
    rows = []
    for pb, s in it:
        row: dict[str, Any] = {"problem": pb.name, "solver": s, "n": pb.qp.n, "m": pb.qp.m}
        best = None
        err = ""
        for _ in range(max(1, int(repeats))):
            try:
                sol = _solve_limited(pb.qp, s, preset, time_limit, native[s])
            except RobMPCError as exc:
                err = f"{type(exc).__name__}: {exc}"
                continue
            if best is None or sol.wall_time < best.wall_time:
                best = sol
        if best is None:
            row.update(status="error", success=False, error=err[:200])
            rows.append(row)
            continue
        # the solver's own time; the wall time when it reports none (NaN) or a zero
        st = (
            best.solve_time
            if np.isfinite(best.solve_time) and best.solve_time > 0
            else best.wall_time
        )
        row.update(
            status=best.status.value,
            solve_time=float(st),
            wall_time=float(best.wall_time),
            setup_time=float(best.setup_time),
            iterations=int(best.iterations),
            error="",
        )
        if best.status.is_success and best.x is not None:
            judged = (
                _judge_qpbenchmark(best, tol_qpb)
                if criterion == "qpbenchmark"
                else _judge(best, eps_abs, eps_rel, tolerance_factor)
            )
            row["success"] = judged.pop("within_tolerance")
            row.update(judged)
            ref = refs.get(pb.name)
            if ref is not None:
                ro = 0.5 * float(ref.x @ (pb.qp.P @ ref.x)) + float(pb.qp.q @ ref.x)
                row["objective_error"] = abs(judged["objective"] - ro) / (1 + abs(ro))
                row["x_error"] = float(np.max(np.abs(best.x - ref.x), initial=0.0))
        else:
            row["success"] = False
        rows.append(row)
    cols = [
        "problem",
        "solver",
        "n",
        "m",
        "status",
        "success",
        "solve_time",
        "wall_time",
        "setup_time",
        "iterations",
        "primal_residual",
        "dual_residual",
        "duality_gap",
        "objective",
        "objective_error",
        "x_error",
        "error",
    ]
    df = pd.DataFrame(rows)
    for c in cols:
        if c not in df.columns:
            df[c] = np.nan
    return df[cols]


def summarize(
    results: Any,
    *,
    shift: float = 0.01,
    time_unit: str = "ms",
    penalty: float | None = None,
) -> Any:
    """Per-solver summary of :func:`compare_solvers` (qpbenchmark style).

    Parameters
    ----------
    results : pandas.DataFrame
    shift : float
        Shift of the shifted geometric mean, in ``time_unit`` (default 0.01 ms = 10 us: MPC
        QPs take 10 us to a few ms, so qpbenchmark's shift of 10 s would turn the mean into
        an arithmetic one).
    time_unit : {"ms", "s", "us"}
    penalty : float, optional
        Time (seconds) counted for a failed solve; default: 10x the largest successful time.

    Returns
    -------
    pandas.DataFrame
        Index ``solver``; columns ``problems, success_rate`` (percent), ``sgm_time``
        (shifted geometric mean of ``solve_time`` in ``time_unit``, failures at the penalty),
        ``sgm_relative`` (to the best solver), ``median_time`` (successes),
        ``max_objective_error``, ``max_primal_residual``.
    """
    import pandas as pd

    scale = {"s": 1.0, "ms": 1e3, "us": 1e6}.get(time_unit)
    if scale is None:
        raise OptionError(f"time_unit must be 's', 'ms' or 'us', got {time_unit!r}")
    df = results
    ok = df["success"].astype(bool)
    if penalty is None:
        good = df.loc[ok, "solve_time"]
        penalty = 10.0 * float(good.max()) if len(good) else 1.0
    rows = []
    for s, g in df.groupby("solver", sort=False):
        okg = g["success"].astype(bool)
        t = np.where(okg, g["solve_time"].fillna(penalty), penalty) * scale
        rows.append(
            {
                "solver": s,
                "problems": len(g),
                "success_rate": 100.0 * float(okg.mean()),
                "sgm_time": shifted_geometric_mean(t, shift),
                "median_time": float(np.median(g.loc[okg, "solve_time"]) * scale)
                if okg.any()
                else math.nan,
                "max_objective_error": float(g.loc[okg, "objective_error"].max())
                if okg.any()
                else math.nan,
                "max_primal_residual": float(g.loc[okg, "primal_residual"].max())
                if okg.any()
                else math.nan,
            }
        )
    out = pd.DataFrame(rows).set_index("solver")
    out.insert(3, "sgm_relative", out["sgm_time"] / out["sgm_time"].min())
    return out


def parametric_overhead(
    problem: BenchmarkProblem,
    solvers: Sequence[str],
    *,
    steps: int = 50,
    preset: str = "default",
    seed: int = 0,
    rebuild: bool = True,
) -> Any:
    """The MPC re-solve loop: new ``x0`` each step, vectors updated, solver kept alive.

    For each solver: a persistent :class:`robmpc.Solver` set up once and warm re-solved with
    ``(q, l, u)`` from :meth:`Transcription.vectors` for ``steps`` states along a random walk
    around ``problem.x0``; and (``rebuild=True``) a fresh :func:`robmpc.solve` per step.
    ``overhead = wall - solver time`` is robmpc's (and the solver binding's) own share.

    Returns
    -------
    pandas.DataFrame
        Columns ``solver, mode ("persistent"/"rebuild"), median_wall_ms, median_solve_ms,
        median_overhead_ms, success_rate``.
    """
    import pandas as pd

    tr = problem.transcription
    if tr is None or problem.x0 is None:
        raise ValidationError("parametric_overhead needs an MPC problem (mpc_problem(...))")
    rng = np.random.default_rng(seed)
    x = np.asarray(problem.x0, dtype=float)
    xs = [x + 0.05 * rng.normal(size=x.size) * k / max(steps, 1) for k in range(steps)]
    rows = []
    for s in solvers:
        modes = ["persistent", "rebuild"] if rebuild else ["persistent"]
        for mode in modes:
            walls, times, oks = [], [], []
            solver = Solver(tr.qp(xs[0]), s, preset=preset) if mode == "persistent" else None
            for xk in xs:
                t0 = time.perf_counter()
                q, l, u = tr.vectors(xk, check=False)
                if solver is not None:
                    sol = solver.solve(q=q, l=l, u=u, warm_start=True)
                else:
                    sol = solve(QP(tr.P, q, tr.A, l, u, check_convexity=False), s, preset=preset)
                walls.append(time.perf_counter() - t0)
                times.append(
                    sol.solve_time
                    if np.isfinite(sol.solve_time) and sol.solve_time > 0
                    else sol.wall_time
                )
                oks.append(sol.status.is_success)
            w = 1e3 * float(np.median(walls))
            t = 1e3 * float(np.median(times))
            rows.append(
                {
                    "solver": s,
                    "mode": mode,
                    "median_wall_ms": w,
                    "median_solve_ms": t,
                    "median_overhead_ms": w - t,
                    "success_rate": 100.0 * float(np.mean(oks)),
                }
            )
    return pd.DataFrame(rows)


def markdown_table(df: Any, floatfmt: str = ".4g", index: bool = True) -> str:
    """A GitHub-markdown table of a DataFrame (no ``tabulate`` dependency)."""
    d = df.reset_index() if index and df.index.name is not None else df
    header = [str(c) for c in d.columns]

    def fmt(v: Any) -> str:
        if isinstance(v, (float, np.floating)):
            return "nan" if not np.isfinite(v) else format(float(v), floatfmt)
        return str(v)

    body = [[fmt(v) for v in row] for row in d.itertuples(index=False, name=None)]
    widths = [
        max(len(h), *(len(r[i]) for r in body)) if body else len(h) for i, h in enumerate(header)
    ]
    lines = ["| " + " | ".join(h.ljust(w) for h, w in zip(header, widths)) + " |"]
    lines.append("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    lines += ["| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |" for r in body]
    return "\n".join(lines)
