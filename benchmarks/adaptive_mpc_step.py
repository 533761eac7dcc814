"""Per-step SOCP time of AdaptiveTubeMPC: native clarabel vs the same SOCP in cvxpy + CLARABEL.

All paths solve the *same* SOCP at the same data, step by step along one closed-loop run of
the 2-state example of ``tests/test_adaptive_mpc.py`` (docs/theory.md §5.1's system, provenance
unconfirmed), while the parameter set shrinks:

* **native**: the controller's persistent :class:`robmpc.Solver` ("clarabel"); per step the
  set/estimate-dependent coefficients are written as values into the cone blocks
  (``Gx``, ``g``) and the linear rows (``Ax``, ``l``, ``u``, ``q``) of a fixed sparsity
  pattern; no rebuild (the backend sends Clarabel only the matrix entries that changed).
  Timed: data assembly + ``Solver.solve`` (``ctrl._solve_once``); the split into the wall
  time of Clarabel's ``solve()`` and the rest (robmpc's data and the Solver layer) is printed.
* **cvxpy (DPP)** -- the target baseline: the problem written with cvxpy norms and
  ``cp.Parameter`` for ``x``, the set centre ``c``, ``Sigma^{1/2}`` and the point estimate
  (DPP: compiled once, later solves only re-apply the parameters). Timed: ``prob.solve``.
* **cvxpy rebuilt each step** -- a second baseline: the same model with the data as
  constants, re-created every step (how it is written without Parameters). Timed: building
  the problem + ``prob.solve``.

The closed loop (driven by the native inputs) runs in blocks of ``--block`` steps (default
10): the native controller solves a block's steps, then each cvxpy path solves the same
recorded steps. Each path so runs a few steps in a row as in a control loop of its own, and
alternating blocks expose all paths to the same machine load; ``--block 1`` interleaves the
paths step by step, so that each starts every step with the caches the others left (this
was the only mode before, and it slows the small native step relatively more).

Clarabel runs with IDENTICAL settings on every path: the native backend's settings that
differ from ``clarabel.DefaultSettings()`` (tolerances 1e-6, presolve off, iterative
refinement off as the controller's default, ...) are passed to cvxpy's CLARABEL call, so the
ratio measures formulation + modeling overhead only. The solver's own time (Clarabel's
``solve_time``) is reported for each path, with the iteration counts, and the sizes of both
conic forms (variables, zero-cone / nonnegative rows, second-order cones and their rows).
Run::

    .venv/bin/python benchmarks/adaptive_mpc_step.py [--steps 200] [--horizon 10 20] [--block 10]
"""

from __future__ import annotations

import argparse
import itertools
import time
from typing import Any

import numpy as np

import robmpc

A0 = np.array([[0.85, 0.5], [0.6, 0.6]])
A_LIST = [np.diag([0.1, 0.3]), np.array([[0.0, 0.2], [0.0, 0.0]])]
B0 = np.array([[1.5], [0.4]])
W_BAR = 0.05


def build(horizon: int) -> robmpc.AdaptiveTubeMPC:
    m = robmpc.LinearParameterAffineModel(A0, B0, A_LIST, [np.zeros((2, 1))] * 2)
    th = np.array(list(itertools.product([-1.0, 1.0], repeat=2)))
    metric = robmpc.tubes.contraction_metric(
        np.stack([m.A_of(t) for t in th]), np.stack([m.B_of(t) for t in th]), rho=0.7
    )
    ocp = robmpc.OCP(
        m,
        horizon,
        robmpc.QuadraticCost(np.eye(2), np.eye(1)),
        state_set=robmpc.Polytope.box([-10.0, -10.0], [10.0, 10.0]),
        input_set=robmpc.Polytope.box([-2.0], [2.0]),
    )
    return robmpc.AdaptiveTubeMPC(
        ocp, robmpc.Ellipsoid(np.zeros(2), np.eye(2)), W_BAR, metric=metric
    )


def clarabel_options(ctrl: robmpc.AdaptiveTubeMPC) -> dict[str, Any]:
    """The native solver's clarabel settings that differ from Clarabel's defaults."""
    import clarabel

    st = ctrl.solver._backend._st  # type: ignore[attr-defined]
    default = clarabel.DefaultSettings()
    out = {}
    for key in dir(default):
        if key.startswith("_"):
            continue
        val = getattr(st, key)
        if callable(val):
            continue
        if val != getattr(default, key):
            out[key] = val
    return out


def formulate(ctrl: robmpc.AdaptiveTubeMPC, x: Any, c: Any, th: Any, Sh: Any):  # type: ignore[no-untyped-def]
    """The step's SOCP in cvxpy; ``x, c, th, Sh`` are Parameters (DPP) or arrays."""
    import cvxpy as cp

    m, d = ctrl.model, ctrl.design
    N, nx, nu = ctrl.N, ctrl.nx, ctrl.nu
    S = ctrl.S
    Si = np.linalg.inv(S)
    K = d.K
    Fx, fx, Gu, gu = ctrl.Fx, ctrl.fx, ctrl.Gu, ctrl.gu
    cx = np.linalg.norm(Fx @ Si, axis=1)
    cu = np.linalg.norm(Gu @ K @ Si, axis=1)
    z = cp.Variable((N + 1, nx))
    v = cp.Variable((N, nu))
    s = cp.Variable(N + 1)
    zh = cp.Variable((N + 1, nx))
    cons = [cp.norm(S @ (x - z[0])) <= s[0], zh[0] == x]
    cost = 0
    for k in range(N):
        cols = [m.A_list[i] @ z[k] + m.B_list[i] @ v[k] for i in range(2)]
        SD = cp.hstack([cp.reshape(S @ col, (nx, 1), order="F") for col in cols])
        nominal_c = A0 @ z[k] + B0 @ v[k] + sum(c[i] * cols[i] for i in range(2))
        uh = v[k] - K @ (zh[k] - z[k])
        colh = [m.A_list[i] @ zh[k] + m.B_list[i] @ uh for i in range(2)]
        cons += [
            s[k + 1]
            >= d.rho * s[k]
            + cp.norm(S @ (nominal_c - z[k + 1]))
            + cp.norm(SD @ Sh, "fro")
            + d.w_bar,
            zh[k + 1] == A0 @ zh[k] + B0 @ uh + sum(th[i] * colh[i] for i in range(2)),
            Gu @ v[k] + cu * s[k] <= gu,
        ]
        cost += cp.quad_form(zh[k], ctrl.Q) + cp.quad_form(uh, ctrl.R)
    for k in range(N + 1):
        cons.append(Fx @ z[k] + cx * s[k] <= fx)
    cons += [cp.norm(S @ z[N]) <= d.alpha, s[N] <= d.s_bar]
    cost += cp.quad_form(zh[N], ctrl.P_terminal)
    return cp.Problem(cp.Minimize(cost), cons), v, z


def cvxpy_problem(ctrl: robmpc.AdaptiveTubeMPC):  # type: ignore[no-untyped-def]
    import cvxpy as cp

    pars = (cp.Parameter(ctrl.nx), cp.Parameter(2), cp.Parameter(2), cp.Parameter((2, 2)))
    prob, v, z = formulate(ctrl, *pars)
    assert prob.is_dcp(dpp=True)  # type: ignore[call-arg]
    return prob, pars, v, z


def native_sizes(ctrl: robmpc.AdaptiveTubeMPC) -> dict[str, int]:
    prog = ctrl.socp.program
    eq = prog.l == prog.u
    ineq = int(np.sum(np.isfinite(prog.u[~eq])) + np.sum(np.isfinite(prog.l[~eq])))
    return {
        "n": prog.n,
        "zero": int(np.sum(eq)),
        "nonneg": ineq,
        "cones": len(prog.cones),
        "cone_rows": prog.cone_rows,
        "nnz": int(prog.A.nnz + prog.cone_nnz),
        "P_nnz": int(prog.P.nnz),
    }


def cvxpy_sizes(prob: Any) -> dict[str, int]:
    import cvxpy as cp
    import scipy.sparse as sp

    data, _, _ = prob.get_problem_data(cp.CLARABEL)
    dims = data["dims"]
    P = data.get("P")
    return {
        "n": int(data["A"].shape[1]),
        "zero": int(dims.zero),
        "nonneg": int(dims.nonneg),
        "cones": len(dims.soc),
        "cone_rows": int(sum(dims.soc)),
        "nnz": int(data["A"].nnz),
        # cvxpy stores the upper triangle; count it as full symmetric like robmpc does
        "P_nnz": 0 if P is None else int((sp.triu(P) + sp.triu(P, 1).T).nnz),
    }


class _TimedClarabel:
    """The backend's ``clarabel.DefaultSolver`` with the wall time of each ``solve()`` kept."""

    def __init__(self, raw: Any) -> None:
        self.raw = raw
        self.walls: list[float] = []

    def solve(self) -> Any:
        t0 = time.perf_counter()
        r = self.raw.solve()
        self.walls.append(time.perf_counter() - t0)
        return r

    def update(self, **kw: Any) -> None:
        self.raw.update(**kw)


def run(
    horizon: int, steps: int, seed: int = 0, rebuilt: bool = True, block: int = 10
) -> dict[str, Any]:
    """Time the paths along one closed loop (driven by the native controller's inputs).

    The closed loop runs in blocks of ``block`` steps: the native controller solves the
    block's steps (recording each step's data), then cvxpy DPP solves the same steps, then
    the rebuilt cvxpy model. Within a block each path runs as in a control loop of its own
    (its caches warm from its previous step); alternating blocks keep the paths under the
    same machine load. ``block=1`` interleaves the paths step by step (each then starts
    with the caches the others left behind).
    """
    import cvxpy as cp

    ctrl = build(horizon)
    prob, (xp, cp_, thp, Shp), v, z = cvxpy_problem(ctrl)
    opts = clarabel_options(ctrl)
    rng = np.random.default_rng(seed)
    plant = ctrl.model.model(np.array([0.5, -0.4]))
    x = np.array([1.0, 1.5])
    nat_w, nat_s, dpp_w, dpp_s, reb_w, reb_s, du, du_reb = [], [], [], [], [], [], [], []
    step_w: list[float] = []
    nat_it, dpp_it, dobj = [], [], []
    backend = ctrl.solver._backend  # type: ignore[attr-defined]
    timed = _TimedClarabel(backend._solver)
    K = ctrl.design.K

    def dpp(t: int, x: Any, c: Any, th: Any, Sh: Any, u: Any, obj: float) -> None:
        xp.value, cp_.value, thp.value, Shp.value = x, c, th, Sh
        t0 = time.perf_counter()
        prob.solve(solver=cp.CLARABEL, **opts)
        w = time.perf_counter() - t0
        if t > 0:  # the first call compiles the problem
            dpp_w.append(w)
            dpp_s.append(prob.solver_stats.solve_time or np.nan)
            dpp_it.append(prob.solver_stats.num_iters)
        du.append(float(np.max(np.abs(u - (v.value[0] - K @ (x - z.value[0]))))))
        dobj.append(abs(obj - float(prob.value)) / max(1.0, abs(float(prob.value))))

    def reb(t: int, x: Any, c: Any, th: Any, Sh: Any, u: Any, obj: float) -> None:
        t0 = time.perf_counter()
        pr, vr, zr = formulate(ctrl, x, c, th, Sh)
        pr.solve(solver=cp.CLARABEL, **opts)
        w = time.perf_counter() - t0
        if t > 0:
            reb_w.append(w)
            reb_s.append(pr.solver_stats.solve_time or np.nan)
        du_reb.append(float(np.max(np.abs(u - (vr.value[0] - K @ (x - zr.value[0]))))))

    others = [dpp] + ([reb] if rebuilt else [])
    record = []
    backend._solver = timed
    try:
        for t in range(steps):
            ts = time.perf_counter()
            if ctrl._prev is not None:
                ctrl.observe(ctrl._prev[0], ctrl._prev[1], x)
            tube = ctrl._stage_model(x)
            t0 = time.perf_counter()
            sol, parts = ctrl._solve_once(x, tube)
            t1 = time.perf_counter()
            nat_w.append(t1 - t0)
            step_w.append(t1 - ts)
            nat_s.append(sol.solve_time)
            nat_it.append(sol.iterations)
            u = parts["v"][0] - K @ (x - parts["z"][0])
            ps = ctrl.parameter_set
            obj = float(sol.objective) + ctrl.socp.objective_constant
            step = (t, x, ps.center, ctrl.theta_hat, ps.sqrt_shape, u, obj)
            record.append(step)
            if len(record) == block or t == steps - 1:
                backend._solver = timed.raw
                for f in others:
                    for st in record:
                        f(*st)
                record.clear()
                backend._solver = timed
            ctrl._prev = (x, u)
            x = plant.step(x, u, rng.uniform(-W_BAR, W_BAR, 2))
    finally:
        backend._solver = timed.raw
    raw_w = timed.walls
    floor = np.asarray(nat_w) / np.asarray(raw_w)  # per step: robmpc's SOCP solve / clarabel
    step_floor = np.asarray(step_w) / np.asarray(raw_w)
    ms = lambda a: 1e3 * float(np.nanmedian(a))  # noqa: E731
    p90 = lambda a: 1e3 * float(np.nanpercentile(a, 90))  # noqa: E731
    res: dict[str, Any] = {
        "native_median_ms": ms(nat_w),
        "native_p90_ms": p90(nat_w),
        "native_solver_median_ms": ms(nat_s),
        "native_iterations": float(np.median(nat_it)),
        "native_clarabel_wall_median_ms": ms(raw_w),
        "native_rest_median_ms": ms(np.asarray(nat_w) - np.asarray(raw_w)),
        "native_step_median_ms": ms(step_w),
        "floor_ratio_median": float(np.median(floor)),
        "step_floor_ratio_median": float(np.median(step_floor)),
        "block": block,
        "cvxpy_median_ms": ms(dpp_w),
        "cvxpy_p90_ms": p90(dpp_w),
        "cvxpy_solver_median_ms": ms(dpp_s),
        "cvxpy_iterations": float(np.median(dpp_it)),
        "max_abs_du": float(np.max(du)),
        "max_rel_dobj": float(np.max(dobj)),
        "native_sizes": native_sizes(ctrl),
        "cvxpy_sizes": cvxpy_sizes(prob),
        "set_updates": ctrl.n_set_updates,
        "clarabel_options": opts,
    }
    res["ratio_median"] = res["cvxpy_median_ms"] / res["native_median_ms"]
    res["ratio_p90"] = res["cvxpy_p90_ms"] / res["native_p90_ms"]
    if rebuilt:
        res["rebuilt_median_ms"] = ms(reb_w)
        res["rebuilt_solver_median_ms"] = ms(reb_s)
        res["rebuilt_ratio_median"] = res["rebuilt_median_ms"] / res["native_median_ms"]
        res["max_abs_du_rebuilt"] = float(np.max(du_reb))
    return res


def main(argv: list[str] | None = None) -> list[dict[str, Any]]:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--horizon", type=int, nargs="+", default=[10, 20])
    ap.add_argument("--no-rebuilt", action="store_true", help="skip the rebuilt-cvxpy baseline")
    ap.add_argument(
        "--block",
        type=int,
        default=10,
        help="steps per block: each path solves a block's steps in a row, blocks alternate "
        "(1: the paths interleaved step by step)",
    )
    args = ap.parse_args(argv)
    results = [
        run(N, args.steps, rebuilt=not args.no_rebuilt, block=args.block) for N in args.horizon
    ]
    print(
        f"timing: {args.steps} closed-loop steps, the paths alternating in blocks of {args.block}"
    )
    print(f"clarabel settings on all paths (non-defaults): {results[0]['clarabel_options']}")
    print()
    print("problem sizes (conic form handed to clarabel)")
    hdr = (
        f"{'N':>3} {'form':<12} {'n':>5} {'zero':>5} {'nonneg':>6} {'SOCs':>5} "
        f"{'SOC rows':>8} {'nnz(A)':>7} {'nnz(P)':>7}"
    )
    print(hdr)
    print("-" * len(hdr))
    for N, r in zip(args.horizon, results):
        for name, key in (("native", "native_sizes"), ("cvxpy (DPP)", "cvxpy_sizes")):
            z = r[key]
            print(
                f"{N:>3} {name:<12} {z['n']:>5} {z['zero']:>5} {z['nonneg']:>6} "
                f"{z['cones']:>5} {z['cone_rows']:>8} {z['nnz']:>7} {z['P_nnz']:>7}"
            )
    print()
    print(
        "per-step time [ms], AdaptiveTubeMPC: median, p90, (clarabel's own solve time); "
        "ratio = baseline / native"
    )
    hdr = (
        f"{'N':>3} | {'native med':>10} {'p90':>6} {'(solver)':>8} {'it':>3} | "
        f"{'cvxpy DPP med':>13} {'p90':>6} {'(solver)':>8} {'it':>3} | "
        f"{'ratio med':>9} {'p90':>5} | {'rebuilt med':>11} {'(solver)':>8} "
        f"{'ratio':>6} | {'max|du|':>8} {'max dobj':>8}"
    )
    print(hdr)
    print("-" * len(hdr))
    for N, r in zip(args.horizon, results):
        reb = (
            f"{r['rebuilt_median_ms']:>11.3f} {r['rebuilt_solver_median_ms']:>8.3f} "
            f"{r['rebuilt_ratio_median']:>6.1f}"
            if "rebuilt_median_ms" in r
            else f"{'-':>11} {'-':>8} {'-':>6}"
        )
        du = max(r["max_abs_du"], r.get("max_abs_du_rebuilt", 0.0))
        print(
            f"{N:>3} | {r['native_median_ms']:>10.3f} {r['native_p90_ms']:>6.3f} "
            f"{r['native_solver_median_ms']:>8.3f} {r['native_iterations']:>3.0f} | "
            f"{r['cvxpy_median_ms']:>13.3f} {r['cvxpy_p90_ms']:>6.3f} "
            f"{r['cvxpy_solver_median_ms']:>8.3f} {r['cvxpy_iterations']:>3.0f} | "
            f"{r['ratio_median']:>9.1f} {r['ratio_p90']:>5.1f} | {reb} | {du:>8.1e} "
            f"{r['max_rel_dobj']:>8.1e}"
        )
    print()
    print(
        "native step split [ms, medians]: clarabel solve() wall | the rest (robmpc data + Solver)"
    )
    for N, r in zip(args.horizon, results):
        print(
            f"{N:>3} | {r['native_clarabel_wall_median_ms']:>8.3f} | "
            f"{r['native_rest_median_ms']:>8.3f}"
        )
    print(
        "\nagainst the solver floor (target <= 1.3): per-step ratios, medians; 'SOCP' = data "
        "assembly + Solver.solve, 'step' = also the estimator update and the stage model"
    )
    print(f"{'N':>3} | {'step ms':>8} {'step/clarabel':>13} | {'SOCP/clarabel':>13}")
    for N, r in zip(args.horizon, results):
        print(
            f"{N:>3} | {r['native_step_median_ms']:>8.3f} {r['step_floor_ratio_median']:>13.2f}"
            f" | {r['floor_ratio_median']:>13.2f}"
        )
    print(
        "\nbaseline = cvxpy with Parameters (DPP, compiled once) is the target; 'rebuilt' = "
        "the cvxpy problem re-created with constants every step; max|du| = first-input "
        "difference native vs cvxpy, max dobj = relative objective difference native vs "
        "cvxpy DPP. Clarabel's reported "
        "solve_time can exceed the wall time around its solve() (docs/backends.md)."
    )
    return results


if __name__ == "__main__":
    main()
