"""robmpc's solver comparison against qpbenchmark on two of qpbenchmark's own MPC problems.

The data (``tests/data/mpc_qpbenchmark``, Apache-2.0) are two problems of
qpsolvers/mpc_qpbenchmark and qpbenchmark's published results on them.

* PIQP at ``preset="high"`` meets robmpc's own 1e-9 test (its duality-gap tolerance follows
  the preset) and its cost agrees with DAQP's, an exact active-set solve.
* qpbenchmark's residuals as robmpc computes them equal those of :class:`qpsolvers.Solution`
  (the implementation qpbenchmark uses) for the same primal-dual point.
* With qpbenchmark's settings, Clarabel, OSQP, PIQP and ProxQP through robmpc's native
  backends reproduce the published residuals, and the verdicts equal the published ones; HiGHS,
  whose published version found no solution at all, is checked against qpsolvers' own HiGHS
  route on this machine instead.
"""

from __future__ import annotations

import csv
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
import qpsolvers

import robmpc
from robmpc.benchmarking import (
    QPBENCHMARK_TOLERANCES,
    compare_solvers,
    load_npz_problems,
    qpbenchmark_options,
    qpbenchmark_residuals,
)

DATA = Path(__file__).parent / "data" / "mpc_qpbenchmark"
ROUTES = {
    "clarabel": "clarabel",
    "daqp": "daqp",
    "osqp": "osqp",
    "piqp": "piqp",
    "proxqp": "proxqp",
    "scs": "qpsolvers:scs",
    "quadprog": "qpsolvers:quadprog",
}


@pytest.fixture(scope="module")
def problems():
    return load_npz_problems(DATA)


@pytest.fixture(scope="module")
def published():
    with open(DATA / "published_results.csv") as fh:
        rows = list(csv.DictReader(fh))
    out = {}
    for r in rows:
        tol = QPBENCHMARK_TOLERANCES[r["settings"]]
        res = [float(r[k]) for k in ("primal_residual", "dual_residual", "duality_gap")]
        out[(r["problem"], r["solver"], r["settings"])] = r["found"] == "True" and all(
            v < tol for v in res
        )
    return out


@pytest.mark.parametrize("route", ["piqp", "qpsolvers:piqp", "cvxpy:PIQP"])
@pytest.mark.parametrize("name", ["LIPMWALK7", "LIPMWALK21"])
def test_piqp_high_preset_meets_the_high_tolerances(problems, name, route):
    pb = next(p for p in problems if p.name == name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sol = robmpc.solve(pb.qp, route, preset="high")
    assert sol.status.is_success
    J = sol.program.objective(sol.x)
    assert sol.duality_gap() <= 1e-9 * (1.0 + abs(J))
    if route == "piqp":
        df = compare_solvers([pb], ["piqp"], "high", tolerance_factor=1.0, reference=None)
        assert bool(df["success"].iloc[0])
    exact = robmpc.solve(pb.qp, "daqp", preset="high")  # active set: exact up to round-off
    assert J == pytest.approx(exact.program.objective(exact.x), rel=1e-9, abs=1e-12)


@pytest.mark.parametrize(("solver", "settings"), [("osqp", "low_accuracy"), ("scs", "default")])
def test_qpbenchmark_residuals_are_qpsolvers_residuals(problems, solver, settings):
    # first-order solvers at loose tolerances: wrong-sign multipliers do occur
    for pb in problems:
        route = ROUTES[solver]
        sol = robmpc.solve(
            pb.qp, route, preset="native", options=qpbenchmark_options(route, settings)
        )
        assert sol.status.is_success
        problem = qpsolvers.Problem.load(pb.info["path"])
        assert problem.A is None and problem.lb is None and problem.ub is None
        # robmpc's rows of G x <= h are in G's order: z = y
        ref = qpsolvers.Solution(problem)
        ref.found, ref.x, ref.z = True, sol.x, np.asarray(sol.y)
        mine = qpbenchmark_residuals(sol)
        theirs = (ref.primal_residual(), ref.dual_residual(), ref.duality_gap())
        for a, b in zip(mine, theirs):
            assert a == pytest.approx(b, rel=1e-9, abs=1e-15)


@pytest.mark.parametrize("settings", list(QPBENCHMARK_TOLERANCES))
def test_verdicts_equal_the_published_ones(problems, published, settings):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        df = compare_solvers(
            problems, list(ROUTES.values()), settings, criterion="qpbenchmark", reference=None
        )
    by_route = {v: k for k, v in ROUTES.items()}
    checked = 0
    for rec in df.to_dict("records"):
        expected = published[(rec["problem"], by_route[rec["solver"]], settings)]
        assert bool(rec["success"]) == expected, (rec["problem"], rec["solver"], settings)
        checked += 1
    assert checked == len(problems) * len(ROUTES)


@pytest.fixture(scope="module")
def published_rows():
    with open(DATA / "published_results.csv") as fh:
        return {(r["problem"], r["solver"], r["settings"]): r for r in csv.DictReader(fh)}


@pytest.mark.parametrize("solver", ["clarabel", "osqp", "piqp", "proxqp"])
def test_residuals_equal_the_published_ones(problems, published_rows, solver):
    # same algorithms and settings as qpbenchmark's run: the same iterates, so the same
    # residuals (round-off aside); each value read from the published table
    keys = ("primal_residual", "dual_residual", "duality_gap")
    for pb in problems:
        for settings, tol in QPBENCHMARK_TOLERANCES.items():
            opts = qpbenchmark_options(solver, settings)
            sol = robmpc.solve(pb.qp, solver, preset="native", options=opts)
            row = published_rows[(pb.name, solver, settings)]
            for got, key in zip(qpbenchmark_residuals(sol), keys):
                want = float(row[key])
                floor = max(1e-13, 1e-4 * min(tol, 1e-6))
                assert abs(got - want) <= 0.02 * want + floor, (pb.name, settings, key)


def _qpsolvers_verdict(path, solver, settings):
    """qpbenchmark's test on qpsolvers' own solve (no robmpc code involved)."""
    problem = qpsolvers.Problem.load(str(path))
    opts = qpbenchmark_options(f"qpsolvers:{solver}", settings)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sol = qpsolvers.solve_problem(problem, solver, **opts)
    tol = QPBENCHMARK_TOLERANCES[settings]
    if not sol.found:
        return False, (math.inf, math.inf, math.inf)
    res = (sol.primal_residual(), sol.dual_residual(), sol.duality_gap())
    return all(v < tol for v in res), res


@pytest.mark.parametrize("settings", ["mid_accuracy", "high_accuracy", "default"])
def test_highs_verdicts_equal_qpsolvers_highs(problems, settings):
    df = compare_solvers(
        problems, ["qpsolvers:highs"], settings, criterion="qpbenchmark", reference=None
    )
    for rec in df.to_dict("records"):
        pb = next(p for p in problems if p.name == rec["problem"])
        expected, res = _qpsolvers_verdict(pb.info["path"], "highs", settings)
        assert bool(rec["success"]) == expected
        if math.isfinite(res[2]):
            got = (rec["primal_residual"], rec["dual_residual"], rec["duality_gap"])
            for a, b in zip(got, res):
                assert a == pytest.approx(b, rel=1e-6, abs=1e-12)
    if settings != "default":  # qpbenchmark publishes 0 % for HiGHS at these settings
        assert not df["success"].any()


def test_qpbenchmark_settings_errors():
    with pytest.raises(robmpc.exceptions.OptionError, match="mid_accuracy"):
        qpbenchmark_options("osqp", "mid")
    with pytest.raises(robmpc.exceptions.OptionError, match="no settings for solver"):
        qpbenchmark_options("cvxpy:OSQP", "mid_accuracy")
    with pytest.raises(robmpc.exceptions.OptionError, match="criterion"):
        compare_solvers([], ["osqp"], "default", criterion="nope")


def _singular_qp(trial: int = 8):
    """A QP with a rank-6 Hessian (n = 20), 8 equalities and |x| <= 1: DAQP's proximal mode."""
    rng = np.random.default_rng(0)
    for _ in range(trial + 1):
        n, me = 20, 8
        M = rng.normal(size=(n, 6))
        q = 1e-3 * rng.normal(size=n)
        P = 1e-3 * (M @ M.T)
        Ae = rng.normal(size=(me, n))
        b = Ae @ rng.uniform(-1, 1, n)
    A = np.vstack([Ae, np.eye(n)])
    return robmpc.QP(P, q, A, np.concatenate([b, -np.ones(n)]), np.concatenate([b, np.ones(n)]))


def test_daqp_high_preset_meets_the_dual_tolerance():
    # DAQP's termination has a primal and a dual tolerance; the preset sets both, as
    # qpbenchmark does (with primal_tol alone the dual residual here stayed at 1e-6)
    qp = _singular_qp()
    sol = robmpc.solve(qp, "daqp", preset="high")
    ref = robmpc.solve(qp, "clarabel", preset="high")
    assert sol.status.is_success and ref.status.is_success
    scale = max(np.abs(qp.P @ sol.x).max(), np.abs(qp.A.T @ sol.y).max(), np.abs(qp.q).max())
    assert sol.dual_residual() <= 1e-9 * (1.0 + scale)
    assert qp.objective(sol.x) == pytest.approx(qp.objective(ref.x), abs=1e-11)


def test_benchmark_script_runs_qpbenchmark_settings(tmp_path, published):
    from benchmarks import solver_comparison

    args = ["--npz-dir", str(DATA), "--npz-only", "--solvers", "clarabel,piqp,osqp"]
    args += ["--repeats", "1", "--out", str(tmp_path), "--quiet", "--criterion", "qpbenchmark"]
    res = solver_comparison.main(args)
    rows = res["rows"]
    assert {r["preset"] for r in rows} == set(QPBENCHMARK_TOLERANCES)
    assert len(rows) == 2 * 3 * len(QPBENCHMARK_TOLERANCES)
    for r in rows:
        assert r["success"] == published[(r["problem"], r["solver"], r["preset"])]
    assert "qpbenchmark's settings and test" in (tmp_path / "solver_comparison.md").read_text()
    with pytest.raises(SystemExit, match="for --criterion qpbenchmark"):
        solver_comparison.main([*args, "--presets", "high"])
