"""Size and solve time of the multi-stage (scenario-tree) QP versus scenarios x horizon.

Part 1 (linear): a 2-state plant with a parameter box (2 vertices) and a disturbance box
(4 vertices), ``M = 8`` realizations, for horizons ``N`` and robust horizons ``R``
(``S = 8^R`` scenarios). Prints variables, nonzeros, the interior-point iterations, the
median solver time, the median and smallest step (wall) time of
:class:`robmpc.controllers.MultiStageMPC` over the repeats, and the sizes and the step time
per iteration divided by ``S x N``: constant ratios mean linear growth. The least-squares
exponent ``p`` of ``value ~ (S N)^p`` is printed under the table.

Part 2 (nonlinear): the CSTR with a box of its two kinetic parameters
(``robmpc.systems.cstr().parameter_model``, 4 vertices); the converged multi-stage SQP
against an independent CasADi + IPOPT NLP of the same tree (:func:`cstr_tree_nlp`, also used
by ``tests/test_multistage_cstr.py``): optimal costs, their relative difference and times.

Run: ``.venv/bin/python -m benchmarks.multistage_scaling [--quick]``.
"""

from __future__ import annotations

import argparse
import itertools
import time
from typing import Any

import numpy as np
import scipy.linalg

import robmpc
from robmpc.controllers import MultiStageMPC
from robmpc.models import LinearParameterAffineModel

A0 = np.array([[1.0, 0.1], [0.0, 1.0]])
B0 = np.array([[0.005], [0.1]])
A1 = np.array([[0.0, 0.0], [0.0, 0.05]])
B1 = np.array([[0.0], [0.02]])


def linear_controller(N: int, Rh: int, solver: str = "auto") -> MultiStageMPC:
    """The linear test plant's multi-stage controller (parameter box x disturbance box)."""
    Q, R = np.eye(2), np.array([[0.1]])
    P = scipy.linalg.solve_discrete_are(A0, B0, Q, R)
    ocp = robmpc.OCP(
        LinearParameterAffineModel(A0, B0, [A1], [B1]),
        N,
        robmpc.QuadraticCost(Q, R, P),
        state_set=robmpc.Polytope.box([-5.0, -1.2], [5.0, 1.2]),
        input_set=robmpc.Polytope.box([-1.0], [1.0]),
    )
    w = np.array([0.02, 0.02])
    return MultiStageMPC(
        ocp,
        parameter_set=robmpc.Polytope.box([-1.0], [1.0]),
        disturbance_set=robmpc.Polytope.box(-w, w),
        robust_horizon=Rh,
        solver=solver,
    )


def linear_table(cases: list[tuple[int, int]], repeats: int) -> list[dict[str, Any]]:
    """One row per (N, R): sizes, median step time, and each per S x N."""
    rows = []
    rng = np.random.default_rng(0)
    for N, Rh in cases:
        ctrl = linear_controller(N, Rh)
        sz = ctrl.qp_size
        times, walls, iters = [], [], []
        for _ in range(repeats):
            x0 = rng.uniform([-2.0, -0.5], [2.0, 0.5])
            st = ctrl.step(x0)
            assert st.success
            times.append(st.solve_time)
            walls.append(st.wall_time)
            iters.append(st.info["iterations"])
        SN = sz["scenarios"] * N
        it = float(np.median(iters))
        rows.append(
            {
                "N": N,
                "R": Rh,
                "S": sz["scenarios"],
                "SxN": SN,
                "variables": sz["variables"],
                "nonzeros": sz["nonzeros"],
                "iters": it,
                "solve_ms": 1e3 * float(np.median(times)),
                "step_ms": 1e3 * float(np.median(walls)),
                "min_step_ms": 1e3 * float(np.min(walls)),
                "var/SN": sz["variables"] / SN,
                "nnz/SN": sz["nonzeros"] / SN,
                "us/it/SN": 1e6 * float(np.median(walls)) / it / SN,
                "min_us/it/SN": 1e6 * float(np.min(walls)) / it / SN,
            }
        )
    return rows


def loglog_slopes(rows: list[dict[str, Any]]) -> dict[str, float]:
    """Least-squares exponents ``p`` of ``value ~ (S N)^p`` (1: linear growth)."""
    sn = np.log([r["SxN"] for r in rows])
    out = {}
    for key in ("variables", "nonzeros", "iters", "step_ms", "min_step_ms"):
        out[key] = float(np.polyfit(sn, np.log([r[key] for r in rows]), 1)[0])
    return out


def cstr_problem(N: int, T_max: float = 351.0) -> tuple[Any, robmpc.OCP]:
    """The CSTR (scaled) with its parameter-affine model, temperature bound ``T_max`` [K]."""
    sys_ = robmpc.systems.cstr(T_bounds=(300.0, T_max))
    ocp = robmpc.OCP(
        sys_.parameter_model,
        N,
        robmpc.QuadraticCost(sys_.Q, sys_.R, 5.0 * np.eye(2)),
        state_set=robmpc.Polytope.box(sys_.x_lb, sys_.x_ub),
        input_set=robmpc.Polytope.box(sys_.u_lb, sys_.u_ub),
        state_reference=sys_.x_ref,
        input_reference=sys_.u_ref,
    )
    return sys_, ocp


def cstr_tree_nlp(
    x0: np.ndarray,
    N: int,
    Rh: int,
    thetas: list[np.ndarray],
    *,
    T_max: float = 351.0,
    dt: float = 0.1,
    disturbances: list[np.ndarray] | None = None,
    integrator: str = "euler",
) -> tuple[float, np.ndarray, float]:
    """CasADi + IPOPT NLP of the CSTR scenario tree, written from the physical equations.

    Per-scenario variables with explicit non-anticipativity equalities; the scaled states
    ``((C_A - 0.5)/0.1, (T - 350)/10)``, the normalized kinetic parameters ``theta``
    multiplying ``k_0`` and ``(-dH) k_0 / (rho c_p)``, one forward-Euler step per sample
    (``integrator="euler"``, the parameter-affine model) or one RK4 step (``"rk4"``, the
    scaled :class:`robmpc.NonlinearModel`), plus the additive scaled disturbance. The
    realizations are the pairs ``(thetas[i], disturbances[j])`` (theta slowest; no
    disturbance when None). Cost
    ``sum_s (1/S) [sum_k |x - x_ref|^2 + 0.1 |u - u_ref|^2 + 5 |x_N - x_ref|^2]``.
    Returns ``(cost, u_0, seconds)``.
    """
    import casadi as ca  # optional dependency

    p = robmpc.systems.CSTRParameters()
    sys_ = robmpc.systems.cstr(T_bounds=(300.0, T_max))
    xr, ur = sys_.x_ref, sys_.u_ref
    a = p.q / p.V
    b = p.UA / (p.rho * p.cp * p.V)
    k2 = -p.dH * p.k0 / (p.rho * p.cp)

    def field(x: Any, u: Any, th: np.ndarray) -> Any:
        C, T, Tc = 0.5 + 0.1 * x[0], 350.0 + 10.0 * x[1], 300.0 + 10.0 * u[0]
        r = ca.exp(-p.E_R / T) * C
        dC = a * (p.CAf - C) - th[0] * p.k0 * r
        dT = a * (p.Tf - T) + b * (Tc - T) + th[1] * k2 * r
        return ca.vertcat(dC / 0.1, dT / 10.0)

    def F_pair(x: Any, u: Any, th: np.ndarray, w: np.ndarray) -> Any:
        if integrator == "euler":
            nxt = x + dt * field(x, u, th)
        else:
            k1 = field(x, u, th)
            k2_ = field(x + 0.5 * dt * k1, u, th)
            k3 = field(x + 0.5 * dt * k2_, u, th)
            k4 = field(x + dt * k3, u, th)
            nxt = x + dt / 6.0 * (k1 + 2 * k2_ + 2 * k3 + k4)
        return nxt + w

    ws = [np.zeros(2)] if disturbances is None else disturbances
    pairs = list(itertools.product(thetas, ws))

    def F(x: Any, u: Any, r: int) -> Any:
        return F_pair(x, u, *pairs[r])

    M = len(pairs)
    seqs = [tuple(s) + (s[-1],) * (N - Rh) for s in itertools.product(range(M), repeat=Rh)]
    S = len(seqs)
    opti = ca.Opti()
    X = [opti.variable(2, N + 1) for _ in range(S)]
    U = [opti.variable(1, N) for _ in range(S)]
    J: Any = 0
    for s, seq in enumerate(seqs):
        opti.subject_to(X[s][:, 0] == x0)
        for k in range(N):
            opti.subject_to(X[s][:, k + 1] == F(X[s][:, k], U[s][:, k], seq[k]))
            opti.subject_to(opti.bounded(sys_.x_lb, X[s][:, k + 1], sys_.x_ub))
            opti.subject_to(opti.bounded(sys_.u_lb[0], U[s][0, k], sys_.u_ub[0]))
            dx = X[s][:, k] - xr
            du = U[s][0, k] - ur[0]
            J += (ca.sumsqr(dx) + 0.1 * du**2) / S
        J += 5.0 * ca.sumsqr(X[s][:, N] - xr) / S
        opti.set_initial(X[s], np.tile(np.asarray(x0)[:, None], (1, N + 1)))
        opti.set_initial(U[s], ur[0])
    for k in range(N):
        lead: dict[tuple[int, ...], int] = {}
        for s, seq in enumerate(seqs):
            t = lead.setdefault(seq[:k], s)
            if t != s:
                opti.subject_to(U[s][0, k] == U[t][0, k])
    opti.minimize(J)
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "tol": 1e-12, "sb": "yes"})
    t0 = time.perf_counter()
    sol = opti.solve()
    return float(sol.value(J)), np.atleast_1d(sol.value(U[0][0, 0])), time.perf_counter() - t0


def cstr_table(cases: list[tuple[int, int]]) -> list[dict[str, Any]]:
    """Multi-stage SQP against the CasADi NLP at the CSTR's far start."""
    thetas = [np.array(v) for v in itertools.product((0.9, 1.1), repeat=2)]
    rows = []
    for N, Rh in cases:
        sys_, ocp = cstr_problem(N)
        ctrl = MultiStageMPC(ocp, parameter_set=np.array(thetas), robust_horizon=Rh)
        t0 = time.perf_counter()
        st = ctrl.step(sys_.x0)
        t_ms = time.perf_counter() - t0
        J_nlp, _u, t_nlp = cstr_tree_nlp(sys_.x0, N, Rh, thetas)
        rows.append(
            {
                "N": N,
                "R": Rh,
                "S": ctrl.tree.n_scenarios,
                "J_sqp": st.info["cost"],
                "J_ipopt": J_nlp,
                "rel_diff": abs(st.info["cost"] - J_nlp) / abs(J_nlp),
                "sqp_iters": st.info["iterations"],
                "sqp_s": t_ms,
                "ipopt_s": t_nlp,
            }
        )
    return rows


def print_table(rows: list[dict[str, Any]]) -> None:
    """Plain aligned table."""
    keys = list(rows[0])
    print("  ".join(f"{k:>10}" for k in keys))
    for r in rows:
        cells = []
        for k in keys:
            v = r[k]
            cells.append(f"{v:>10.4g}" if isinstance(v, float) else f"{v:>10}")
        print("  ".join(cells))


def main(argv: list[str] | None = None) -> None:
    """Print the linear scaling table and the CSTR comparison."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small cases only")
    ap.add_argument("--repeats", type=int, default=20)
    args = ap.parse_args(argv)
    if args.quick:
        lin = [(5, 1), (10, 1), (5, 2)]
        nl = [(5, 1)]
    else:
        lin = [(10, 1), (40, 1), (160, 1), (10, 2), (40, 2), (5, 3), (10, 3), (20, 3)]
        nl = [(10, 1), (10, 2), (20, 1)]
    print("linear plant, M = 8 realizations (2 parameter x 4 disturbance vertices)")
    rows = linear_table(lin, args.repeats)
    print_table(rows)
    slopes = loglog_slopes(rows)
    print("exponent p of value ~ (S N)^p: " + ", ".join(f"{k} {v:.2f}" for k, v in slopes.items()))
    try:
        import casadi  # noqa: F401  optional dependency
    except ImportError:
        print("casadi not installed: CSTR comparison skipped")
        return
    print("\nCSTR, parameter box [0.9, 1.1]^2 (4 vertices), converged SQP vs CasADi + IPOPT")
    print_table(cstr_table(nl))


if __name__ == "__main__":
    main()
