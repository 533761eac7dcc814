"""Per-step time of the linear MPC controllers: robmpc fast path vs the same controller in cvxpy.

Two tables, measured in one run on this machine:

1. Each controller (nominal MPC, constraint-tightening MPC (Chisci 2001), rigid tube MPC
   (Mayne 2005)) on the Mayne-Seron-Rakovic double integrator (N = 9), closed loop with random
   vertex disturbances, through robmpc (persistent ``robmpc.Solver``, vectors updated, warm
   start) and written directly in cvxpy with Parameters for the state (as a user of a
   cvxpy-based tool would: per-stage loop, ``cp.quad_form``, ``problem.solve(warm_start=True)``),
   same tightened sets, same solver, matched tolerances (1e-6).
2. Nominal MPC on the oscillating masses (nx = 8, nu = 2) versus the horizon
   N = 10, 20, 50, 100, 200, sparse and condensed, with the cvxpy baseline.

Reported: median and 90th percentile of the wall time per step (everything from the measured
state to the input: vector update, solve, unpacking), the solver's own time, and the ratio
cvxpy / robmpc of the medians (> 1: robmpc faster).

Run: ``.venv/bin/python benchmarks/linear_mpc_step.py [--quick]``
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import cvxpy as cp
import numpy as np

import robmpc
from robmpc import MPC, OCP, ConstraintTighteningMPC, QuadraticCost, TubeMPC
from robmpc.systems import double_integrator, oscillating_masses

TOL = 1e-6
CVXPY_OPTS: dict[str, dict[str, Any]] = {
    "OSQP": {"eps_abs": TOL, "eps_rel": TOL, "polish": False},
    "CLARABEL": {"tol_gap_abs": TOL, "tol_gap_rel": TOL, "tol_feas": TOL},
    "DAQP": {},
}


def user_cvxpy(ocp: OCP) -> tuple[cp.Problem, cp.Parameter, cp.Variable, cp.Variable]:
    """The OCP as a cvxpy user writes it: a loop over stages with a Parameter for x0."""
    N, nx, nu = ocp.horizon, ocp.nx, ocp.nu
    x = cp.Variable((N + 1, nx))
    u = cp.Variable((N, nu))
    x0 = cp.Parameter(nx)
    c = ocp.cost
    cost = 0
    cons = []
    if ocp.Hz is not None:
        cons.append(ocp.Hz @ (x0 - x[0]) <= ocp.hz)
    else:
        cons.append(x[0] == x0)
    fb = ocp.tightened_state_bounds()
    gb = ocp.tightened_input_bounds()
    k0 = 0 if ocp.Hz is not None else 1
    for k in range(N):
        cost += cp.quad_form(x[k], c.Q) + cp.quad_form(u[k], c.R)
        cons.append(x[k + 1] == ocp.A @ x[k] + ocp.B @ u[k])
        if ocp.G is not None:
            cons.append(ocp.G @ u[k] <= gb[k])
    if ocp.F is not None:
        for k in range(k0, N + 1):
            fin = np.isfinite(fb[k])
            cons.append(ocp.F[fin] @ x[k] <= fb[k][fin])
    cost += cp.quad_form(x[N], c.P)
    if ocp.Hf is not None:
        cons.append(ocp.Hf @ x[N] <= ocp.hf)
    return cp.Problem(cp.Minimize(cost), cons), x0, x, u


class CvxpyController:
    """Closed-loop wrapper of the cvxpy problem (tube law when x0 is free)."""

    def __init__(self, ocp: OCP, K: np.ndarray | None, solver: str) -> None:
        self.problem, self.x0, self.x, self.u = user_cvxpy(ocp)
        self.K = K if ocp.Hz is not None else None
        self.solver = solver
        self.last_solve = float("nan")

    def __call__(self, xm: np.ndarray) -> np.ndarray:
        self.x0.value = xm
        self.problem.solve(solver=self.solver, warm_start=True, **CVXPY_OPTS[self.solver])
        self.last_solve = float(self.problem.solver_stats.solve_time or np.nan)
        v0 = self.u.value[0]
        if self.K is None:
            return np.asarray(v0)
        return np.asarray(v0 - self.K @ (xm - self.x.value[0]))


def closed_loop_times(
    model: Any,
    step: Callable[[np.ndarray], tuple[np.ndarray, float]],
    x0: np.ndarray,
    W: np.ndarray,
    warmup: int = 2,
) -> tuple[np.ndarray, np.ndarray]:
    """Wall and solver times per step of the closed loop driven by ``W`` (steps, nw)."""
    walls, solves = [], []
    for rep in range(2):  # two passes, the first one partly as warm-up
        x = x0.copy()
        for t in range(W.shape[0]):
            t0 = time.perf_counter()
            u, ts = step(x)
            wall = time.perf_counter() - t0
            if rep == 1 or t >= warmup:
                walls.append(wall)
                solves.append(ts)
            x = model.step(x, u, W[t])
    return np.asarray(walls), np.asarray(solves)


def robmpc_step(ctrl: Any) -> Callable[[np.ndarray], tuple[np.ndarray, float]]:
    def f(x: np.ndarray) -> tuple[np.ndarray, float]:
        r = ctrl.step(x)
        if r.fallback:
            raise RuntimeError(f"robmpc step failed: {r.status}")
        return r.u, r.solve_time

    return f


def cvxpy_step(ctrl: CvxpyController) -> Callable[[np.ndarray], tuple[np.ndarray, float]]:
    def f(x: np.ndarray) -> tuple[np.ndarray, float]:
        u = ctrl(x)
        return u, ctrl.last_solve

    return f


def ms(a: np.ndarray) -> str:
    return f"{1e3 * float(np.nanmedian(a)):8.3f}"


def p90(a: np.ndarray) -> str:
    return f"{1e3 * float(np.nanpercentile(a, 90)):8.3f}"


def table_controllers(steps: int, seed: int) -> None:
    s = double_integrator()
    ocp = OCP(s.model, s.horizon, QuadraticCost(s.Q, s.R), s.state_set(), s.input_set())
    Wset = s.disturbance_set()
    rng = np.random.default_rng(seed)
    W = robmpc.VertexDisturbance(Wset).sample(rng, (steps,))
    W_nom = np.zeros_like(W)
    base = {
        "MPC": MPC(ocp, solver="daqp"),
        "ConstraintTighteningMPC": ConstraintTighteningMPC(ocp, Wset, solver="daqp"),
        "TubeMPC": TubeMPC(ocp, Wset, solver="daqp"),
    }
    print(
        "\nTable 1. Per-step time, Mayne double integrator (N = 9), closed loop of",
        steps,
        "steps (x2); ms",
    )
    hdr = (
        f"{'controller':<24}{'solver':<9}{'path':<18}{'wall med':>9}{'wall p90':>9}"
        f"{'solver med':>11}{'cvxpy/robmpc':>13}"
    )
    print(hdr)
    print("-" * len(hdr))
    for name, ctrl0 in base.items():
        Wuse = W_nom if name == "MPC" else W
        for solver in ("osqp", "daqp", "clarabel"):
            cv = CvxpyController(ctrl0.ocp, ctrl0.K, solver.upper())
            cw, cs = closed_loop_times(s.model, cvxpy_step(cv), s.x0, Wuse)
            rows = [("cvxpy + Parameter", cw, cs)]
            for form in ("sparse", "condensed"):
                ctrl = ctrl0.with_solver(solver, form)
                rw, rs = closed_loop_times(s.model, robmpc_step(ctrl), s.x0, Wuse)
                rows.append((f"robmpc {form}", rw, rs))
            for path, w, st in rows:
                ratio = "" if path.startswith("cvxpy") else f"{np.median(cw) / np.median(w):12.1f}x"
                print(f"{name:<24}{solver:<9}{path:<18}{ms(w):>9}{p90(w):>9}{ms(st):>11} {ratio}")


def table_horizon(steps: int, seed: int, horizons: list[int]) -> None:
    s = oscillating_masses()
    Wset = s.disturbance_set()
    rng = np.random.default_rng(seed)
    W = robmpc.disturbances.UniformDisturbance(Wset).sample(rng, (steps,))
    x0 = 0.5 * s.x0
    print(
        f"\nTable 2. Nominal MPC on oscillating masses (nx = 8, nu = 2) vs horizon; "
        f"{steps} steps (x2); wall time per step, ms (median / p90)"
    )
    cols = [
        ("osqp", "sparse"),
        ("osqp", "condensed"),
        ("daqp", "condensed"),
        ("clarabel", "sparse"),
    ]
    hdr = f"{'N':>5}" + "".join(f"{s_ + ' ' + f_:>22}" for s_, f_ in cols)
    hdr += f"{'cvxpy OSQP':>22}{'cvxpy/robmpc osqp sparse':>26}"
    print(hdr)
    print("-" * len(hdr))
    per_N: dict[int, float] = {}
    for N in horizons:
        ocp = OCP(s.model, N, QuadraticCost(s.Q, s.R), s.state_set(), s.input_set())
        ctrl0 = MPC(ocp, solver="osqp")
        line = f"{N:>5}"
        med_sparse = float("nan")
        for solver, form in cols:
            if solver == "daqp" and N > 100:
                line += f"{'(skipped)':>22}"
                continue
            ctrl = ctrl0.with_solver(solver, form)
            w, _ = closed_loop_times(s.model, robmpc_step(ctrl), x0, W)
            if (solver, form) == ("osqp", "sparse"):
                med_sparse = float(np.median(w))
            line += f"{ms(w) + ' / ' + p90(w).strip():>22}"
        cv = CvxpyController(ocp, None, "OSQP")
        cw, _ = closed_loop_times(s.model, cvxpy_step(cv), x0, W)
        line += f"{ms(cw) + ' / ' + p90(cw).strip():>22}{np.median(cw) / med_sparse:>25.1f}x"
        per_N[N] = med_sparse
        print(line)
    Ns = sorted(per_N)
    if len(Ns) >= 2:
        g = np.polyfit(np.log(Ns), np.log([per_N[n] for n in Ns]), 1)[0]
        print(
            f"robmpc osqp sparse: time ~ N^{g:.2f} over N = {Ns[0]}..{Ns[-1]} "
            "(log-log slope; <= 1 means at most linear)"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps and horizons")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    steps = 10 if args.quick else 30
    horizons = [10, 20, 50] if args.quick else [10, 20, 50, 100, 200]
    print("robmpc linear MPC step benchmark; solvers:", ", ".join(robmpc.available_solvers()[:5]))
    print(f"tolerances 1e-6 (robmpc default preset; cvxpy options {CVXPY_OPTS})")
    table_controllers(steps, args.seed)
    table_horizon(max(10, steps // 2), args.seed, horizons)


if __name__ == "__main__":
    main()
