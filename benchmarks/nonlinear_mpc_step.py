"""Per-step time of nonlinear MPC by successive linearization vs cvxpy and CasADi + IPOPT.

The problem (the same discretized OCP for every method): the scaled CSTR of docs/theory.md §4.5,
RK4 with dt = 0.1 min (one step per sample), N = 20, Q = I, R = 0.1, terminal weight = the
LQR cost-to-go at the target, 290 <= T_c <= 330 K, T <= 351 K (stages 1..N), target the
unstable steady state (0.5 mol/L, 350 K). Closed loop from (C_A, T) = (0.3, 335) and
(0.2, 340) for 40 steps each, the plant being the RK4 model plus a small random disturbance
(uniform in |w_i| <= 0.002 scaled, the same seeded sequence for every method), so that every
step's problem is new (without it the shifted solution is already optimal and converged SQP
needs a single QP).

Methods (medians and 90th percentiles of the wall time per step, in one run):

* robmpc RTI (``SuccessiveLinearizationMPC``, mode "rti", OSQP or DAQP, in-place ``Ax``
  updates):
  the *feedback* time (what the loop waits for after the measurement) and the full step
  (feedback + preparation for the next instant);
* robmpc converged SQP (mode "sqp", OSQP at 1e-8 with polishing, l1-merit line search,
  step tolerance 1e-6), warm-started from the shifted previous solution, confirming
  convergence with a last QP (``contraction_stop=False``); also with ``contraction_stop``
  (robmpc's default: stop when the observed linear rate bounds the remaining distance);
  the same SQP with DAQP (dense active set, primal tolerance 1e-9; also with the rate stop) and
  PIQP (interior point, 1e-9), each cost-checked against IPOPT on its own closed-loop states;
  and the DAQP SQP on the condensed QP (``SQPSettings(form="condensed")``, states eliminated);
* cvxpy RTI: the same linearized QP written in cvxpy and rebuilt every step (Jacobians change
  every step, so a user rebuilds the Problem), solved by OSQP at the same tolerance;
* CasADi + IPOPT (multiple shooting, same RK4 / N / bounds, exact Hessian, tol 1e-8,
  warm-started with the shifted previous primal and dual solution), if casadi is installed.

The costs: converged SQP and IPOPT are run on the *same* sequence of states (the SQP closed
loop) and their optimal costs compared (max relative difference); RTI's closed-loop cost is
compared with the SQP closed loop.

Also reported: where robmpc's time goes (linearization = one vectorized complex-step Jacobian
call, update = building/loading Ax, l, u, solve = OSQP, glue = the rest).

Run: ``.venv/bin/python benchmarks/nonlinear_mpc_step.py [--quick]``
"""

from __future__ import annotations

import argparse
import gc
import os
import time
from typing import Any

# one BLAS thread unless the caller chose: the dense products of these small QPs (the condensed
# form's elimination) gain nothing from threads, and on a shared machine the threads of
# OpenBLAS wait for each other; set OPENBLAS_NUM_THREADS to measure with threads
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

import robmpc
from robmpc import OCP, ControllerOptions, SQPSettings, SuccessiveLinearizationMPC
from robmpc.systems.cstr import cstr
from robmpc.systems.zoo_nonlinear import planar_quadrotor

N = 20
TOL = 1e-6


def make_problem(form: str = "numpy") -> tuple[Any, OCP]:
    """The CSTR OCP with the numpy model or (``form="casadi"``) the compiled CasADi model."""
    if form == "casadi":
        from robmpc.systems.casadi_forms import cstr_casadi

        sysc = cstr_casadi(dt=0.1, T_bounds=(300.0, 351.0))
    else:
        sysc = cstr(dt=0.1, T_bounds=(300.0, 351.0))
    ocp = OCP(
        sysc.model,
        N,
        robmpc.QuadraticCost(sysc.Q, sysc.R),
        state_set=sysc.state_set(),
        input_set=sysc.input_set(),
        state_reference=sysc.x_ref,
        input_reference=sysc.u_ref,
    )
    return sysc, ocp


def stage_cost(sysc: Any, x: np.ndarray, u: np.ndarray) -> float:
    e, v = x - sysc.x_ref, u - sysc.u_ref
    return float(e @ sysc.Q @ e + v @ sysc.R @ v)


# -- robmpc ------------------------------------------------------------------------------------


W_BOUND = 0.002


def disturbances(steps: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-W_BOUND, W_BOUND, (steps, 2))


def run_robmpc(
    sysc: Any,
    ctrl: SuccessiveLinearizationMPC,
    x0: np.ndarray,
    steps: int,
    seed: int = 0,
    Wd: np.ndarray | None = None,
) -> dict[str, Any]:
    """Closed loop on ``sysc.model`` plus the disturbance rows ``Wd`` (default the CSTR's)."""
    ctrl.reset()
    x = x0.copy()
    X, wall, feedback, prep, parts, costs, its = [x], [], [], [], [], [], []
    cpu, cpu_fb = [], []
    J = 0.0
    if Wd is None:
        Wd = disturbances(steps, seed)
    for t in range(steps):
        c0 = time.process_time()
        t0 = time.perf_counter()
        if ctrl.settings.mode == "rti":
            st = ctrl.feedback(x)
            t1 = time.perf_counter()
            c1 = time.process_time()
            ctrl.prepare()
            t2 = time.perf_counter()
            c2 = time.process_time()
            feedback.append(t1 - t0)
            prep.append(t2 - t1)
            wall.append(t2 - t0)
            cpu_fb.append(c1 - c0)
            cpu.append(c2 - c0)
        else:
            st = ctrl.step(x)
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        assert st.success and st.plan is not None, st.info.get("error")
        rep = st.info["sqp"]
        parts.append((rep.time_linearize, rep.time_update, rep.time_solve, rep.time_glue))
        its.append(rep.iterations)
        costs.append(st.plan.cost)
        J += stage_cost(sysc, x, st.u)
        x = sysc.model.step(x, st.u) + Wd[t]
        X.append(x)
    return {
        "wall": np.array(wall),
        "cpu": np.array(cpu),
        "cpu_feedback": np.array(cpu_fb),
        "feedback": np.array(feedback),
        "prep": np.array(prep),
        "parts": np.array(parts),
        "J": J,
        "X": np.array(X),
        "costs": np.array(costs),
        "iterations": np.array(its),
    }


# -- cvxpy rebuilt each step -------------------------------------------------------------------


def run_cvxpy_rti(sysc: Any, ocp: OCP, x0: np.ndarray, steps: int, seed: int = 0) -> dict[str, Any]:
    """RTI with the linearized QP written in cvxpy and rebuilt every step (OSQP)."""
    import cvxpy as cp

    model = sysc.model
    Q, R, P = np.asarray(ocp.cost.Q), np.asarray(ocp.cost.R), np.asarray(ocp.cost.P)
    xr, ur = ocp.state_reference, ocp.input_reference
    F, f, G, g = ocp.F, ocp.f, ocp.G, ocp.g
    # initialize like robmpc's RTI: converged SQP at the first state
    init = SuccessiveLinearizationMPC(ocp, "osqp", preset="high")
    x = x0.copy()
    st = init.step(x)
    guess0 = init._take_guess()  # shifted solution: the next linearization trajectory
    assert guess0 is not None
    Xb, Ub = guess0
    J = stage_cost(sysc, x, st.u)
    Wd = disturbances(steps, seed)
    x = model.step(x, st.u) + Wd[0]
    wall, cpu = [], []
    for t in range(1, steps):
        c0 = time.process_time()
        t0 = time.perf_counter()
        A, B, c = model.linearize_stages(Xb[:-1], Ub)
        xs = cp.Variable((N + 1, 2))
        us = cp.Variable((N, 1))
        cost = 0
        cons = [xs[0] == x]
        for k in range(N):
            cost += cp.quad_form(xs[k] - xr[k], Q) + cp.quad_form(us[k] - ur[k], R)
            cons += [xs[k + 1] == A[k] @ xs[k] + B[k] @ us[k] + c[k]]
            cons += [F @ xs[k + 1] <= f, G @ us[k] <= g]
        cost += cp.quad_form(xs[N] - xr[N], P)
        prob = cp.Problem(cp.Minimize(cost), cons)
        prob.solve(solver="OSQP", eps_abs=TOL, eps_rel=TOL, polish=False)
        Xs, Us = np.asarray(xs.value), np.asarray(us.value)
        u = Us[0]
        vN = ur[-1] - ocp.K_terminal @ (Xs[-1] - xr[-1])
        Xb = np.vstack([Xs[1:], model.step(Xs[-1], vN)[None]])
        Ub = np.vstack([Us[1:], vN[None]])
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        J += stage_cost(sysc, x, u)
        x = model.step(x, u) + Wd[t]
    return {"wall": np.array(wall), "cpu": np.array(cpu), "J": J}


# -- CasADi + IPOPT ----------------------------------------------------------------------------


def shooting_ipopt(step: Any, nx: int, nu: int, horizon: int, ocp: OCP, name: str) -> Any:
    """Warm-startable IPOPT on the multiple-shooting NLP of ``ocp`` with the CasADi map ``step``.

    Variables: the states (column by column) then the inputs; parameter: the initial state;
    cost: the OCP's stage and terminal weights around its references; equality constraints:
    ``x_0 = p`` and ``x_{k+1} = step(x_k, u_k)``. The bounds are the caller's.
    """
    import casadi as ca

    Q, R, P = np.asarray(ocp.cost.Q), np.asarray(ocp.cost.R), np.asarray(ocp.cost.P)
    xr, ur = ocp.state_reference, ocp.input_reference
    X = ca.SX.sym("X", nx, horizon + 1)
    U = ca.SX.sym("U", nu, horizon)
    x0 = ca.SX.sym("x0", nx)
    J = 0
    g = [X[:, 0] - x0]
    for k in range(horizon):
        e = X[:, k] - xr[k]
        v = U[:, k] - ur[k]
        J += ca.mtimes([e.T, Q, e]) + ca.mtimes([v.T, R, v])
        g.append(X[:, k + 1] - step(X[:, k], U[:, k]))
    e = X[:, horizon] - xr[horizon]
    J += ca.mtimes([e.T, P, e])
    w = ca.vertcat(ca.reshape(X, -1, 1), ca.reshape(U, -1, 1))
    nlp = {"x": w, "p": x0, "f": J, "g": ca.vertcat(*g)}
    opts: dict[str, Any] = {
        "ipopt.print_level": 0,
        "print_time": 0,
        "ipopt.tol": 1e-8,
        "ipopt.warm_start_init_point": "yes",
        "ipopt.warm_start_bound_push": 1e-9,
        "ipopt.warm_start_mult_bound_push": 1e-9,
        "ipopt.mu_init": 1e-5,
        "ipopt.sb": "yes",
    }
    return ca.nlpsol(name, "ipopt", nlp, opts)  # type: ignore[arg-type]


def casadi_solver(sysc: Any, ocp: OCP) -> Any:
    import casadi as ca

    p = sysc.params
    xo, xsc, uo, usc = sysc.x_offset, sysc.x_scale, sysc.u_offset, sysc.u_scale
    dt = 0.1

    def f(xs: Any, us: Any) -> Any:
        CA = xo[0] + xsc[0] * xs[0]
        T = xo[1] + xsc[1] * xs[1]
        Tc = uo[0] + usc[0] * us[0]
        r = p.k0 * ca.exp(-p.E_R / T) * CA
        dCA = p.q / p.V * (p.CAf - CA) - r
        dT = (
            p.q / p.V * (p.Tf - T)
            + (-p.dH) / (p.rho * p.cp) * r
            + p.UA / (p.rho * p.cp * p.V) * (Tc - T)
        )
        return ca.vertcat(dCA / xsc[0], dT / xsc[1])

    def rk4(x: Any, u: Any) -> Any:
        k1 = f(x, u)
        k2 = f(x + dt / 2 * k1, u)
        k3 = f(x + dt / 2 * k2, u)
        k4 = f(x + dt * k3, u)
        return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    solver = shooting_ipopt(rk4, 2, 1, N, ocp, "cstr")
    nX = 2 * (N + 1)
    lbw = np.full(nX + N, -np.inf)
    ubw = np.full(nX + N, np.inf)
    # T <= 351 K on x_1..x_N (x2 <= 0.1); the box of the state set (loose) on all
    lbw[:nX] = np.tile(sysc.x_lb, N + 1)
    ubw[:nX] = np.tile(sysc.x_ub, N + 1)
    lbw[:2] = -np.inf
    ubw[:2] = np.inf
    lbw[nX:] = sysc.u_lb[0]
    ubw[nX:] = sysc.u_ub[0]
    return solver, lbw, ubw, nX


def run_ipopt_on_states(
    sysc: Any, ocp: OCP, states: np.ndarray, guesses: list[Any]
) -> dict[str, Any]:
    """IPOPT at the given states, warm-started from the shifted previous IPOPT solution."""
    solver, lbw, ubw, nX = casadi_solver(sysc, ocp)
    ng = 2 * (N + 1)
    wall, cpu, costs, its = [], [], [], []
    w0 = np.concatenate([guesses[0][0].reshape(-1, order="C"), guesses[0][1].reshape(-1)])
    # casadi reshapes column-major: X (2, N+1) -> stack columns = states in order
    lam_x = np.zeros(nX + N)
    lam_g = np.zeros(ng)
    for x in states:
        c0 = time.process_time()
        t0 = time.perf_counter()
        sol = solver(x0=w0, p=x, lbx=lbw, ubx=ubw, lbg=0, ubg=0, lam_x0=lam_x, lam_g0=lam_g)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        stats = solver.stats()
        assert stats["success"], stats["return_status"]
        its.append(stats["iter_count"])
        wv = np.asarray(sol["x"]).reshape(-1)
        costs.append(float(sol["f"]))
        Xs = wv[:nX].reshape(N + 1, 2)
        Us = wv[nX:].reshape(N, 1)
        vN = ocp.input_reference[-1] - ocp.K_terminal @ (Xs[-1] - ocp.state_reference[-1])
        Xn = np.vstack([Xs[1:], sysc.model.step(Xs[-1], vN)[None]])
        Un = np.vstack([Us[1:], vN[None]])
        w0 = np.concatenate([Xn.reshape(-1), Un.reshape(-1)])
        lam_x = np.asarray(sol["lam_x"]).reshape(-1)
        lam_g = np.asarray(sol["lam_g"]).reshape(-1)
    return {
        "wall": np.array(wall),
        "cpu": np.array(cpu),
        "costs": np.array(costs),
        "iterations": np.array(its),
    }


# -- reporting ---------------------------------------------------------------------------------


def _key(name: str) -> str:
    return "sqp_" + name.lower().replace(", rate stop", "_rate").replace(", condensed", "_cond")


def ms(a: np.ndarray) -> str:
    return f"{1e3 * float(np.median(a)):8.3f}"


def p90(a: np.ndarray) -> str:
    return f"{1e3 * float(np.percentile(a, 90)):8.3f}"


def linearization_microbenchmark(calls: int = 300, repeats: int = 7) -> None:
    """One linearization of the CSTR at N = 20: numpy complex step vs CasADi VM vs compiled.

    Each path evaluates F and both Jacobians of all N stages in one call (the SQP's
    linearization; ``linearize_stages`` adds the offsets c = F - A x - B u). Median per call
    over ``repeats`` blocks of ``calls`` calls, the garbage collector off.
    """
    from robmpc.systems.casadi_forms import cstr_casadi

    paths = {
        "numpy complex step": cstr(dt=0.1, T_bounds=(300.0, 351.0)).model,
        "CasADi VM, buffer": cstr_casadi(dt=0.1, T_bounds=(300.0, 351.0), compile=False).model,
        "CasADi compiled, buffer": cstr_casadi(dt=0.1, T_bounds=(300.0, 351.0)).model,
    }
    rng = np.random.default_rng(0)
    X = rng.uniform(-2.0, 0.1, (N, 2))
    U = rng.uniform(-1.0, 3.0, (N, 1))
    res: dict[str, dict[str, float]] = {}
    for name, m in paths.items():
        res[name] = {}
        for what, fn in (
            ("F, A, B", lambda m=m: m._values_and_jacobians(X, U)),
            ("linearize_stages", lambda m=m: m.linearize_stages(X, U)),
            ("step (values)", lambda m=m: m.step(X, U)),
        ):
            fn()
            blocks = []
            gc.collect()
            gc.disable()
            try:
                for _ in range(repeats):
                    t0 = time.perf_counter()
                    for _ in range(calls):
                        fn()
                    blocks.append((time.perf_counter() - t0) / calls)
            finally:
                gc.enable()
            res[name][what] = float(np.median(blocks))
    base = res["numpy complex step"]
    print(f"\none linearization of the CSTR, N = {N} (median us per call)")
    whats = list(base)
    print(f"{'path':26s} " + " ".join(f"{w:>18s}" for w in whats))
    for name, r in res.items():
        print(
            f"{name:26s} " + " ".join(f"{1e6 * r[w]:9.1f} ({base[w] / r[w]:5.1f}x)" for w in whats)
        )
    print("(in parentheses: numpy time / path time)")


# -- a larger plant: the planar quadrotor (nx = 6, nu = 2), N = 50 --------------------------------


def ipopt_from_model(cmodel: Any, ocp: OCP, sysq: Any, N_h: int) -> Any:
    """Warm-started IPOPT (multiple shooting) on the RK4 map of a CasADi model."""

    nx, nu = cmodel.nx, cmodel.nu
    solver = shooting_ipopt(cmodel.map_function, nx, nu, N_h, ocp, "quad")
    nX = nx * (N_h + 1)
    lbw = np.concatenate([np.full(nx, -np.inf), np.tile(sysq.x_lb, N_h), np.tile(sysq.u_lb, N_h)])
    ubw = np.concatenate([np.full(nx, np.inf), np.tile(sysq.x_ub, N_h), np.tile(sysq.u_ub, N_h)])
    return solver, lbw, ubw, nX


def run_ipopt_model(
    solver_data: Any, ocp: OCP, sysq: Any, states: np.ndarray, guess: Any
) -> dict[str, Any]:
    """IPOPT at ``states``, warm-started from the shifted previous primal-dual solution."""
    solver, lbw, ubw, nX = solver_data
    nx, nu = sysq.model.nx, sysq.model.nu
    N_h = (nX // nx) - 1
    w0 = np.concatenate([guess[0].reshape(-1), guess[1].reshape(-1)])
    lam_x, lam_g = np.zeros(lbw.size), np.zeros(nX)
    cpu, costs = [], []
    for x in states:
        c0 = time.process_time()
        sol = solver(x0=w0, p=x, lbx=lbw, ubx=ubw, lbg=0, ubg=0, lam_x0=lam_x, lam_g0=lam_g)
        cpu.append(time.process_time() - c0)
        assert solver.stats()["success"], solver.stats()["return_status"]
        wv = np.asarray(sol["x"]).reshape(-1)
        costs.append(float(sol["f"]))
        Xs, Us = wv[:nX].reshape(N_h + 1, nx), wv[nX:].reshape(N_h, nu)
        vN = ocp.input_reference[-1] - ocp.K_terminal @ (Xs[-1] - ocp.state_reference[-1])
        Xn = np.vstack([Xs[1:], sysq.model.step(Xs[-1], vN)[None]])
        w0 = np.concatenate([Xn.reshape(-1), np.vstack([Us[1:], vN[None]]).reshape(-1)])
        lam_x = np.asarray(sol["lam_x"]).reshape(-1)
        lam_g = np.asarray(sol["lam_g"]).reshape(-1)
    return {"cpu": np.array(cpu), "costs": np.array(costs)}


def larger_plant_table(steps: int, repeats: int, N_h: int = 50) -> None:
    """Converged SQP and RTI (DAQP) on the planar quadrotor, numpy vs CasADi model, vs IPOPT."""
    from robmpc.systems.casadi_forms import planar_quadrotor_casadi  # needs casadi

    sq, sk = planar_quadrotor(horizon=N_h), planar_quadrotor_casadi(horizon=N_h)

    def ocp_of(s: Any) -> OCP:
        return OCP(
            s.model,
            N_h,
            robmpc.QuadraticCost(s.Q, s.R),
            state_set=s.state_set(),
            input_set=s.input_set(),
            state_reference=s.x_ref,
            input_reference=s.u_ref,
        )

    ocps = {"numpy": ocp_of(sq), "CasADi": ocp_of(sk)}
    ctrls = {
        (form, mode): SuccessiveLinearizationMPC(
            ocp, "daqp", settings=SQPSettings(mode=mode) if mode == "rti" else None
        )
        for form, ocp in ocps.items()
        for mode in ("sqp", "rti")
    }
    x0 = np.asarray(sq.initial_states["far"], dtype=float)
    rng = np.random.default_rng(5)
    Wd = rng.uniform(-1.0, 1.0, (steps, sq.model.nw)) * sq.w_bound @ sq.model.E.T
    for c in ctrls.values():
        run_robmpc(sq, c, x0, 3, Wd=Wd)
    best: dict[Any, dict[str, Any]] = {}
    for _ in range(repeats):
        for key, c in ctrls.items():
            gc.collect()
            gc.disable()
            try:
                r = run_robmpc(sq, c, x0, steps, Wd=Wd)
            finally:
                gc.enable()
            stat = "cpu_feedback" if key[1] == "rti" else "cpu"
            if key not in best or np.median(r[stat][1:]) < np.median(best[key][stat][1:]):
                best[key] = r
    ref = best[("numpy", "sqp")]
    first = ctrls[("numpy", "sqp")]
    first.reset()
    st = first.step(x0)
    assert st.plan is not None
    data = ipopt_from_model(sk.model, ocps["numpy"], sq, N_h)
    ip = min(
        (
            run_ipopt_model(
                data, ocps["numpy"], sq, ref["X"][:-1], (st.plan.states, st.plan.inputs)
            )
            for _ in range(repeats)
        ),
        key=lambda r: float(np.median(r["cpu"][1:])),
    )
    base = float(np.median(ip["cpu"][1:]))
    print(
        f"\nlarger plant: planar quadrotor (nx = 6, nu = 2), RK4 dt = 0.05 s, N = {N_h}, "
        f"{steps} steps from 'far', DAQP, default SQPSettings; CPU time per step, best of "
        f"{repeats}"
    )
    print(f"{'method':40s} {'median ms':>9s} {'IPOPT/method':>13s}")
    for (form, mode), r in best.items():
        rows = (
            [("SQP (converged)", r["cpu"][1:])]
            if mode == "sqp"
            else [
                ("RTI feedback", r["cpu_feedback"][1:]),
                ("RTI feedback+prepare", r["cpu"][1:]),
            ]
        )
        for lab, a in rows:
            print(f"{lab + ' [' + form + ']':40s} {ms(a)}  {base / float(np.median(a)):11.1f}x")
    print(f"{'CasADi+IPOPT (warm)':40s} {ms(ip['cpu'][1:])}  {1.0:11.1f}x")
    print(f"{'mode':22s} {'linearize':>10s} {'update':>8s} {'solve':>8s} {'glue':>8s}  (median ms)")
    for (form, mode), r in best.items():
        Pm = np.median(r["parts"][1:], axis=0) * 1e3
        print(
            f"{mode + ' [' + form + ']':22s} {Pm[0]:10.3f} {Pm[1]:8.3f} {Pm[2]:8.3f} {Pm[3]:8.3f}"
        )
    for form in ocps:
        r = best[(form, "sqp")]
        big = r["costs"] > 1e-3
        gap = np.abs(ip["costs"] - r["costs"])[big] / r["costs"][big] if form == "numpy" else None
        dx = float(np.max(np.abs(r["X"] - ref["X"])))
        msg = (
            f"max relative cost difference vs IPOPT {np.max(gap):.2e}, " if gap is not None else ""
        )
        print(
            f"SQP [{form}]: {msg}max |x - x_numpy| {dx:.2e}, QPs per step (mean) "
            f"{np.mean(r['iterations'][1:]):.2f}"
        )


OSQP_POLISHED = ControllerOptions(
    solver="osqp", eps_abs=1e-8, eps_rel=1e-8, solver_options={"polishing": True}
)
DAQP_1E9 = ControllerOptions(solver="daqp", eps_abs=1e-9)


def build_controllers(ocp: OCP) -> dict[str, SuccessiveLinearizationMPC]:
    """The RTI and converged-SQP controllers of the table, on ``ocp``."""
    rti = SuccessiveLinearizationMPC(ocp, "osqp", settings=SQPSettings(mode="rti"))
    rti_daqp = SuccessiveLinearizationMPC(ocp, "daqp", settings=SQPSettings(mode="rti"))
    # converged SQP: step tolerance 1e-6 on QPs solved to 1e-8 with OSQP's polishing (the
    # active-set refinement), so the QP noise stays below the step tolerance
    sqp = SuccessiveLinearizationMPC(
        ocp,
        options=OSQP_POLISHED,
        settings=SQPSettings(step_tol=1e-6, contraction_stop=False),
    )
    sqp_rate = SuccessiveLinearizationMPC(
        ocp,
        options=OSQP_POLISHED,
        settings=SQPSettings(step_tol=1e-6, contraction_stop=True),
    )
    # the same converged SQP with other QP solvers: DAQP (dense active set, exact up to its
    # primal tolerance 1e-9) and PIQP (interior point, 1e-9)
    extra_sqp = {
        "DAQP": SuccessiveLinearizationMPC(
            ocp, options=DAQP_1E9, settings=SQPSettings(step_tol=1e-6, contraction_stop=False)
        ),
        "DAQP, rate stop": SuccessiveLinearizationMPC(
            ocp, options=DAQP_1E9, settings=SQPSettings(step_tol=1e-6, contraction_stop=True)
        ),
        # the same SQP on the condensed QP (states eliminated, SQPSettings(form="condensed"))
        "DAQP, condensed": SuccessiveLinearizationMPC(
            ocp,
            options=DAQP_1E9,
            settings=SQPSettings(step_tol=1e-6, contraction_stop=False, form="condensed"),
        ),
        "PIQP": SuccessiveLinearizationMPC(
            ocp,
            options=ControllerOptions(solver="piqp", eps_abs=1e-9, eps_rel=1e-9),
            settings=SQPSettings(step_tol=1e-6, contraction_stop=False),
        ),
    }
    return {
        "rti": rti,
        "rti_daqp": rti_daqp,
        "sqp": sqp,
        "sqp_rate": sqp_rate,
        **extra_sqp,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps")
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument(
        "--repeats", type=int, default=3, help="repeats (all methods each, best kept per method)"
    )
    args = ap.parse_args()
    steps = 15 if args.quick else args.steps
    sysc, ocp = make_problem()
    starts = [sysc.to_scaled_state(p) for p in [(0.3, 335.0), (0.2, 340.0)]]
    ctrls = build_controllers(ocp)
    rti, rti_daqp, sqp, sqp_rate = (ctrls.pop(k) for k in ("rti", "rti_daqp", "sqp", "sqp_rate"))
    extra_sqp = ctrls
    have_casadi = True
    try:
        import casadi  # noqa: F401
    except ImportError:
        have_casadi = False
    # the same methods on the CasADi model (AD Jacobians, compiled, buffer calls); the plant
    # of every closed loop stays the numpy RK4 model, so the states are comparable
    casadi_ctrls: dict[str, SuccessiveLinearizationMPC] = {}
    if have_casadi:
        _sysk, ocpk = make_problem("casadi")
        casadi_ctrls = build_controllers(ocpk)
        for ctrl in casadi_ctrls.values():
            run_robmpc(sysc, ctrl, starts[0], 3)
    casadi_gap: dict[str, list[float]] = {k: [] for k in casadi_ctrls}
    casadi_dx: dict[str, list[float]] = {k: [] for k in casadi_ctrls}
    # warm up (imports, first factorization)
    run_robmpc(sysc, rti, starts[0], 3)
    run_robmpc(sysc, rti_daqp, starts[0], 3)
    run_robmpc(sysc, sqp, starts[0], 3)
    run_robmpc(sysc, sqp_rate, starts[0], 3)
    for ctrl in extra_sqp.values():
        run_robmpc(sysc, ctrl, starts[0], 3)
    casadi_its: dict[str, list[np.ndarray]] = {}
    extra_gap: dict[str, list[float]] = {k: [] for k in extra_sqp}
    extra_its: dict[str, list[np.ndarray]] = {k: [] for k in extra_sqp}
    extra_parts: dict[str, list[np.ndarray]] = {k: [] for k in extra_sqp}

    rows: dict[str, list[np.ndarray]] = {}
    cpus: dict[str, list[np.ndarray]] = {}
    parts: dict[str, list[np.ndarray]] = {"rti": [], "rti_daqp": [], "sqp": [], "sqp_rate": []}
    sqpr_its: list[np.ndarray] = []
    J: dict[str, float] = {}
    cost_gap: list[float] = []
    abs_gap: list[float] = []
    cost_gap_rate: list[float] = []
    ipopt_its: list[np.ndarray] = []
    sqp_its: list[np.ndarray] = []

    def interleaved(fns: dict[Any, tuple[Any, str]]) -> dict[Any, dict[str, Any]]:
        # the machine may be shared: every repeat runs all methods one after the other (so a
        # change of the load hits all of them), and per method the run with the smallest
        # median is kept; the garbage collector is off inside a timed run
        runs: dict[Any, list[dict[str, Any]]] = {k: [] for k in fns}
        for _ in range(args.repeats):
            for k, (fn, _key) in fns.items():
                gc.collect()
                gc.disable()
                try:
                    runs[k].append(fn())
                finally:
                    gc.enable()

        def best_of(k: Any, stat: str) -> dict[str, Any]:
            return min(runs[k], key=lambda r: float(np.median(r[stat])))

        return {k: best_of(k, stat) for k, (_fn, stat) in fns.items()}

    for x0 in starts:
        guess = None
        if have_casadi:
            # IPOPT runs on the states of the SQP closed loop (deterministic: same seed)
            sqp.reset()
            first = sqp.step(x0)
            assert first.plan is not None
            guess = (first.plan.states, first.plan.inputs)
        s_states = run_robmpc(sysc, sqp, x0, steps)["X"]
        fns: dict[Any, tuple[Any, str]] = {
            "rti": (lambda x0=x0: run_robmpc(sysc, rti, x0, steps), "cpu_feedback"),
            "rti_daqp": (lambda x0=x0: run_robmpc(sysc, rti_daqp, x0, steps), "cpu_feedback"),
            "sqp": (lambda x0=x0: run_robmpc(sysc, sqp, x0, steps), "cpu"),
            "sqp_rate": (lambda x0=x0: run_robmpc(sysc, sqp_rate, x0, steps), "cpu"),
        }
        for name, ctrl in extra_sqp.items():
            fns[("extra", name)] = (
                lambda x0=x0, ctrl=ctrl: run_robmpc(sysc, ctrl, x0, steps),
                "cpu",
            )
        for name, ctrl in casadi_ctrls.items():
            fns[("casadi", name)] = (
                lambda x0=x0, ctrl=ctrl: run_robmpc(sysc, ctrl, x0, steps),
                "cpu_feedback" if name.startswith("rti") else "cpu",
            )
        fns["cvxpy"] = (lambda x0=x0: run_cvxpy_rti(sysc, ocp, x0, steps), "cpu")
        if have_casadi:
            fns["ipopt"] = (
                lambda s_states=s_states, guess=guess: run_ipopt_on_states(
                    sysc, ocp, s_states[:-1], [guess]
                ),
                "cpu",
            )
        out = interleaved(fns)
        r, rd, s, sr = out["rti"], out["rti_daqp"], out["sqp"], out["sqp_rate"]
        assert np.allclose(s["X"], s_states, rtol=0, atol=1e-12)
        # RTI: first step is the converged-SQP initialization; report the steady RTI steps
        for name, res in (("OSQP", r), ("DAQP", rd)):
            rows.setdefault(f"robmpc RTI feedback ({name})", []).append(res["feedback"][1:])
            rows.setdefault(f"robmpc RTI feedback+prepare ({name})", []).append(res["wall"][1:])
            cpus.setdefault(f"robmpc RTI feedback ({name})", []).append(res["cpu_feedback"][1:])
            cpus.setdefault(f"robmpc RTI feedback+prepare ({name})", []).append(res["cpu"][1:])
        rows.setdefault("robmpc SQP (converged, OSQP)", []).append(s["wall"][1:])
        cpus.setdefault("robmpc SQP (converged, OSQP)", []).append(s["cpu"][1:])
        rows.setdefault("robmpc SQP (converged, rate stop)", []).append(sr["wall"][1:])
        cpus.setdefault("robmpc SQP (converged, rate stop)", []).append(sr["cpu"][1:])
        parts["sqp_rate"].append(sr["parts"][1:])
        sqpr_its.append(sr["iterations"][1:])
        J[f"SQP-rate {x0.round(2)}"] = sr["J"]
        parts["rti_daqp"].append(rd["parts"][1:])
        J[f"RTI-DAQP {x0.round(2)}"] = rd["J"]
        parts["rti"].append(r["parts"][1:])
        parts["sqp"].append(s["parts"][1:])
        sqp_its.append(s["iterations"][1:])
        J[f"RTI {x0.round(2)}"] = r["J"]
        J[f"SQP {x0.round(2)}"] = s["J"]
        extra_runs = {}
        for name in extra_sqp:
            e = out[("extra", name)]
            extra_runs[name] = e
            rows.setdefault(f"robmpc SQP (converged, {name})", []).append(e["wall"][1:])
            cpus.setdefault(f"robmpc SQP (converged, {name})", []).append(e["cpu"][1:])
            extra_its[name].append(e["iterations"][1:])
            extra_parts[name].append(e["parts"][1:])
            J[f"SQP-{name} {x0.round(2)}"] = e["J"]
        numpy_runs = {"rti": r, "rti_daqp": rd, "sqp": s, "sqp_rate": sr, **extra_runs}
        for name in casadi_ctrls:
            e = out[("casadi", name)]
            if name.startswith("rti"):
                qp = "OSQP" if name == "rti" else "DAQP"
                for lab, key in (("feedback", "feedback"), ("feedback+prepare", "wall")):
                    rows.setdefault(f"robmpc RTI {lab} ({qp}) [CasADi]", []).append(e[key][1:])
                cpus.setdefault(f"robmpc RTI feedback ({qp}) [CasADi]", []).append(
                    e["cpu_feedback"][1:]
                )
                cpus.setdefault(f"robmpc RTI feedback+prepare ({qp}) [CasADi]", []).append(
                    e["cpu"][1:]
                )
            else:
                lab = {"sqp": "OSQP", "sqp_rate": "rate stop"}.get(name, name)
                rows.setdefault(f"robmpc SQP (converged, {lab}) [CasADi]", []).append(e["wall"][1:])
                cpus.setdefault(f"robmpc SQP (converged, {lab}) [CasADi]", []).append(e["cpu"][1:])
            parts.setdefault(f"casadi:{name}", []).append(e["parts"][1:])
            casadi_its.setdefault(f"casadi:{name}", []).append(e["iterations"][1:])
            casadi_dx[name].append(float(np.max(np.abs(e["X"] - numpy_runs[name]["X"]))))
            J[f"{name} [CasADi] {x0.round(2)}"] = e["J"]
            if have_casadi and not name.startswith("rti"):
                ip_e = run_ipopt_on_states(sysc, ocp, e["X"][:-1], [guess])
                big = e["costs"] > 1e-3
                rel_e = np.abs(ip_e["costs"] - e["costs"])[big] / e["costs"][big]
                casadi_gap[name].append(float(np.max(rel_e)))
        c = out["cvxpy"]
        rows.setdefault("cvxpy RTI (rebuilt/step)", []).append(c["wall"])
        cpus.setdefault("cvxpy RTI (rebuilt/step)", []).append(c["cpu"])
        J[f"cvxpy-RTI {x0.round(2)}"] = c["J"]
        if have_casadi:
            ip = out["ipopt"]
            rows.setdefault("CasADi+IPOPT (warm)", []).append(ip["wall"][1:])
            cpus.setdefault("CasADi+IPOPT (warm)", []).append(ip["cpu"][1:])
            ipopt_its.append(ip["iterations"][1:])
            big = s["costs"] > 1e-3  # relative gaps of costs ~ 0 near the target are noise
            rel = np.abs(ip["costs"] - s["costs"])[big] / s["costs"][big]
            cost_gap.append(float(np.max(rel)))
            abs_gap.append(float(np.max(np.abs(ip["costs"] - s["costs"]))))
            ip_r = run_ipopt_on_states(sysc, ocp, sr["X"][:-1], [guess])
            big = sr["costs"] > 1e-3
            rel_r = np.abs(ip_r["costs"] - sr["costs"])[big] / sr["costs"][big]
            cost_gap_rate.append(float(np.max(rel_r)))
            for name, e in extra_runs.items():
                ip_e = run_ipopt_on_states(sysc, ocp, e["X"][:-1], [guess])
                big = e["costs"] > 1e-3
                rel_e = np.abs(ip_e["costs"] - e["costs"])[big] / e["costs"][big]
                extra_gap[name].append(float(np.max(rel_e)))

    jac = "analytic (chain rule through RK4)" if sysc.model.jacobian_function else "complex-step"
    print(
        f"robmpc model: the scaled CSTR, one RK4 step per sample (the same RK4 as the CasADi "
        f"model); Jacobians: {jac} of the RK4 map, one batched call per linearization"
    )
    print(f"BLAS threads: OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}")
    print(
        f"CSTR, RK4 dt = 0.1 min, N = {N}, {steps} steps from {len(starts)} starts, best of "
        f"{args.repeats} repeats per method (methods interleaved within each repeat)"
    )
    if not have_casadi:
        print("casadi is not installed: the CasADi+IPOPT column is skipped")
    base_name = "CasADi+IPOPT (warm)" if have_casadi else "cvxpy RTI (rebuilt/step)"
    for label, table in (("wall time", rows), ("CPU time of the process", cpus)):
        base = float(np.median(np.concatenate(table[base_name])))
        print(f"\n{label} per step")
        print(f"{'method':42s} {'median ms':>9s} {'p90 ms':>8s} {'baseline/method':>16s}")
        for name, vals in table.items():
            a = np.concatenate(vals)
            print(f"{name:42s} {ms(a)}  {p90(a)}  {base / float(np.median(a)):14.1f}x")
    print(
        f"(ratios: median of {base_name} / median of the method, same run; CPU time is "
        "robust to other load on a shared machine, wall time is not)"
    )
    print("\nwhere robmpc's time goes (median ms per step)")
    head = ("mode", "linearize", "update", "solve", "glue", "QPs")
    print(f"{head[0]:14s} {head[1]:>10s} {head[2]:>8s} {head[3]:>8s} {head[4]:>8s} {head[5]:>5s}")
    for name in extra_sqp:
        parts[_key(name)] = extra_parts[name]
    for mode in parts:
        P = np.vstack(parts[mode])
        its_of = {"sqp": sqp_its, "sqp_rate": sqpr_its}
        for name in extra_sqp:
            its_of[_key(name)] = extra_its[name]
        its_of.update({k: v for k, v in casadi_its.items() if not k.startswith("casadi:rti")})
        nqp = float(np.mean(np.concatenate(its_of[mode]))) if mode in its_of else 1.0
        print(
            f"{mode:14s} {1e3 * np.median(P[:, 0]):10.3f} {1e3 * np.median(P[:, 1]):8.3f} "
            f"{1e3 * np.median(P[:, 2]):8.3f} {1e3 * np.median(P[:, 3]):8.3f} {nqp:5.1f}"
        )
    print(
        "(RTI: linearize + update are the preparation phase, before the measurement; "
        "solve + glue the feedback phase)"
    )
    if casadi_ctrls:
        print(
            "(casadi:*: the same controllers on the compiled CasADi model of the CSTR, "
            "AD Jacobians through Function.buffer())"
        )
    print("\nclosed-loop costs (sum of stage costs on the disturbed RK4 plant)")
    for k, v in J.items():
        print(f"  {k:28s} {v:.10f}")
    if have_casadi:
        print(
            f"\nconverged SQP vs IPOPT on the same {steps} states per start: max relative cost "
            f"difference {max(cost_gap):.2e} (steps with cost > 1e-3), max absolute "
            f"{max(abs_gap):.2e}; IPOPT iterations per step (median) "
            f"{np.median(np.concatenate(ipopt_its)):.0f}, SQP QPs per step (median) "
            f"{np.median(np.concatenate(sqp_its)):.0f}; with the rate stop: max relative cost "
            f"difference {max(cost_gap_rate):.2e}, QPs per step (mean) "
            f"{np.mean(np.concatenate(sqpr_its)):.2f}"
        )
        for name in extra_sqp:
            print(
                f"SQP with {name} vs IPOPT on its own states: max relative cost difference "
                f"{max(extra_gap[name]):.2e}, QPs per step (mean) "
                f"{np.mean(np.concatenate(extra_its[name])):.2f}"
            )
        for name in casadi_ctrls:
            gap = (
                f"max relative cost difference vs IPOPT on its own states "
                f"{max(casadi_gap[name]):.2e}, "
                if casadi_gap[name]
                else ""
            )
            print(
                f"{name} on the CasADi model: {gap}max |x_casadi - x_numpy| over the closed "
                f"loop {max(casadi_dx[name]):.2e}"
            )
    if have_casadi:
        linearization_microbenchmark()
        larger_plant_table(steps, args.repeats)


if __name__ == "__main__":
    main()
