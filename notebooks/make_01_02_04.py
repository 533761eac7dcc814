"""Write notebooks 01 (double integrator and CSTR), 02 and 04 of robmpc, without outputs.

Run from anywhere: ``python notebooks/make_01_02_04.py``. The notebooks read
``ROBMPC_NOTEBOOK_SCALE`` ("small", the default used by the test suite, or "full").
"""

from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

ROOT = Path(__file__).resolve().parent

SCALE = """import os

SCALE = os.environ.get("ROBMPC_NOTEBOOK_SCALE", "small")  # "small" (test suite) or "full"
FULL = SCALE == "full"
print("scale:", SCALE)"""


def write(name, cells):
    for i, cell in enumerate(cells):  # stable ids: regenerating gives identical files
        cell["id"] = f"{Path(name).stem[:2]}-{i:02d}"
    nb = new_notebook(cells=cells)
    nb.metadata["kernelspec"] = {
        "name": "python3",
        "display_name": "Python 3",
        "language": "python",
    }
    nb.metadata["language_info"] = {"name": "python"}
    nbformat.write(nb, ROOT / name)


md = new_markdown_cell
code = new_code_cell

# ---------------------------------------------------------------------------------------------
nb04 = [
    md(
        """# The modeling layer: an OCP, its QP, cvxpy, and your own constraints

robmpc describes an optimal control problem once (`robmpc.OCP`, a frozen description with no
solver state) and gives it back in three forms:

1. **QP matrices** (`robmpc.transcribe`): `min 1/2 z'Pz + q'z s.t. l <= Az <= u`, where only
   `q, l, u` depend on the measured state, affinely;
2. **a controller** on the fast path (`robmpc.MPC`): transcribed once, one solver object kept
   alive, only vectors updated per step;
3. **a cvxpy problem** (`ocp.to_cvxpy()`), with the measured state as a `cp.Parameter`, to which
   you can add any convex constraint or cost term.

We build the Mayne-Seron-Raković double integrator problem, check that the three agree, then add
a constraint the OCP class does not know (an input-rate limit) through cvxpy."""
    ),
    code(
        SCALE
        + """

import numpy as np
import cvxpy as cp
import matplotlib.pyplot as plt
import robmpc

system = robmpc.systems.double_integrator()
print(system.description)
X, U = system.state_set(), system.input_set()
cost = robmpc.QuadraticCost(system.Q, system.R)          # terminal weight: LQR cost-to-go
terminal = robmpc.lqr_terminal_ingredients(system.model, cost, X, U).terminal_set
N = 12 if FULL else 9
ocp = robmpc.OCP(system.model, N, cost, state_set=X, input_set=U, terminal_set=terminal)
print(f"OCP: N = {ocp.horizon}, nx = {ocp.nx}, nu = {ocp.nu}, terminal set with "
      f"{terminal.H.shape[0]} rows")"""
    ),
    md(
        """## 1. The QP

`robmpc.transcribe(ocp, form)` returns the matrices once, plus the affine maps of the vectors:
`q = q0 + q_x x0`, `l = l0 + L_x x0`, `u = u0 + L_x x0`. The sparse form keeps states and inputs
as variables (dynamics as equality rows); the condensed form eliminates the states."""
    ),
    code(
        """x0 = np.array([-5.0, -2.0])
for form in ("sparse", "condensed"):
    tr = robmpc.transcribe(ocp, form)
    qp = tr.qp(x0)
    sol = robmpc.solve(qp, "clarabel")
    states, inputs, _ = tr.unpack(sol.x, x0)
    J = sol.objective + tr.objective_constant(x0)   # the QP drops a constant
    print(f"{form:9s}: n = {qp.n:3d}, m = {qp.m:3d}, nnz(P) = {qp.P.nnz:4d}, nnz(A) = {qp.A.nnz:4d}, "
          f"status {sol.status.value}, OCP cost {J:.6f}, u0 = {inputs[0, 0]:+.6f}")
    print(f"           residuals recomputed from the data: {sol.kkt_residuals()}")"""
    ),
    md(
        """## 2. The fast path: a controller

`robmpc.MPC` solves the same QP; per step only `q, l, u` change."""
    ),
    code(
        """mpc = robmpc.MPC(
    ocp, options=robmpc.ControllerOptions(solver="osqp", eps_abs=1e-8, eps_rel=1e-8)
)
step = mpc.step(x0)
fast_states, fast_inputs = step.plan.states, step.plan.inputs
print(step.status, "u =", step.u, f"solver time {1e3 * step.solve_time:.3f} ms, "
      f"wall time {1e3 * step.wall_time:.3f} ms")"""
    ),
    md(
        """## 3. The same problem in cvxpy

`ocp.to_cvxpy()` writes the same problem with cvxpy variables (`states`, `inputs`) and parameters
(`x0`, references). Solving it must reproduce the fast path."""
    ),
    code(
        """cv = ocp.to_cvxpy()
print(cv.problem.is_dpp(), list(cv.constraints))
cv_states, cv_inputs = cv.solve(x0, solver="CLARABEL")
print("cvxpy objective:", cv.problem.value)
print("max |u_cvxpy - u_fast| =", np.max(np.abs(cv_inputs - fast_inputs)))
print("max |x_cvxpy - x_fast| =", np.max(np.abs(cv_states - fast_states)))
assert np.allclose(cv_inputs, fast_inputs, atol=1e-5)
assert np.isclose(cv.problem.value, step.plan.cost, rtol=1e-6)"""
    ),
    md(
        """## 4. Add your own constraint

An input-rate limit `|u_{k+1} - u_k| <= 0.25` and `|u_0 - u_prev| <= 0.25` is not part of
`robmpc.OCP`. With the cvxpy export it is one line: take the exported cost and constraints and
add yours. The problem stays DPP (the measured state is still a parameter), so re-solving for a
new state is cheap."""
    ),
    code(
        """u_prev = cp.Parameter(1, name="u_prev", value=np.zeros(1))
rate = 0.25
extra = [cp.abs(cp.diff(cv.inputs, axis=0)) <= rate, cp.abs(cv.inputs[0] - u_prev) <= rate]
base = [c for group in cv.constraints.values() for c in group]
rate_problem = cp.Problem(cp.Minimize(cv.cost), base + extra)
print("DPP:", rate_problem.is_dpp())
cv.x0.value = x0
rate_problem.solve(solver="CLARABEL")
print(rate_problem.status, "objective", rate_problem.value, "(without the limit:", cv.problem.value, ")")
du = np.diff(np.concatenate([[0.0], cv.inputs.value[:, 0]]))
print("largest input step:", np.max(np.abs(du)))
assert rate_problem.value >= cv.problem.value - 1e-6       # a constraint more cannot lower the cost
assert np.max(np.abs(du)) <= rate + 1e-6"""
    ),
    md(
        """## 5. A closed loop with the custom problem, next to the fast path

A short receding-horizon loop that re-solves the rate-limited cvxpy problem at each state
(only the parameters change), against `robmpc.simulate` with the fast-path controller. The
cvxpy route is for modeling freedom; the fast path for speed (compare the times)."""
    ),
    code(
        """import time

steps = 25 if FULL else 12
plant = system.model
x, u_last = x0.copy(), np.zeros(1)
xs, us, t_cvx = [x.copy()], [], []
for k in range(steps):
    cv.x0.value, u_prev.value = x, u_last
    t0 = time.perf_counter()
    rate_problem.solve(solver="CLARABEL")
    t_cvx.append(time.perf_counter() - t0)
    u_last = cv.inputs.value[0].copy()
    x = plant.step(x, u_last)
    xs.append(x.copy()); us.append(u_last)
xs, us = np.array(xs), np.array(us)
traj = robmpc.simulate(plant, robmpc.MPC(ocp, solver="osqp"), x0, steps)
print(f"cvxpy loop: median {1e3 * np.median(t_cvx):.2f} ms per step; "
      f"fast path: median {1e3 * np.median(traj.wall_times):.3f} ms per step")

fig, ax = plt.subplots(1, 2, figsize=(10, 3.5))
ax[0].plot(traj.states[:, 0], traj.states[:, 1], "o-", ms=3, label="MPC (fast path)")
ax[0].plot(xs[:, 0], xs[:, 1], "s-", ms=3, label="MPC + rate limit (cvxpy)")
X.intersect(robmpc.Polytope.box([-10, -4], [10, 4])).plot(ax=ax[0], alpha=0.1, color="C7")
ax[0].set_xlabel("x1"); ax[0].set_ylabel("x2"); ax[0].legend()
ax[1].step(range(steps), traj.inputs[:, 0], where="post", label="MPC")
ax[1].step(range(steps), us[:, 0], where="post", label="rate-limited")
ax[1].set_xlabel("step"); ax[1].set_ylabel("u"); ax[1].legend()
plt.tight_layout()"""
    ),
    md(
        """## 6. Robust controllers export the problem they actually solve

`TubeMPC(...).to_cvxpy()` exports the tightened problem (tightened sets, `x0 - z0 in Z`,
terminal set), so the same extension works for robust controllers."""
    ),
    code(
        """tube = robmpc.TubeMPC(robmpc.OCP(system.model, N, cost, state_set=X, input_set=U),
                      system.disturbance_set(), solver="clarabel")
tcv = tube.to_cvxpy()
_, tube_inputs = tcv.solve(x0, solver="CLARABEL")
tstep = tube.step(x0)
print("tube MPC, first nominal input: cvxpy", tube_inputs[0], "fast path", tstep.plan.inputs[0])
assert np.allclose(tube_inputs[0], tstep.plan.inputs[0], atol=1e-4)"""
    ),
]

# ---------------------------------------------------------------------------------------------
nb01 = [
    md(
        """# Conservatism versus horizon

How much of the state space does a robust MPC controller give up, and how does that change with
the horizon `N`? We measure, for each controller (docs/theory.md §5.4):

* (i) the tightening margins per stage, relative to the constraint bound;
* (ii) the **area of the feasible region** (initial states from which the controller's problem is
  feasible), computed *exactly* by projecting the polyhedron `{(x0, z) : constraints}` onto `x0`
  (`robmpc.studies.feasible_region`);
* (iii) the closed-loop cost over Monte Carlo disturbance realizations.

Controllers: nominal MPC, constraint tightening (Chisci et al. 2001), rigid tube (Mayne et al.
2005), and MPC with the margins of a Lipschitz tube (open loop and pre-stabilized) and of a
contraction tube (docs/theory.md §1.2-1.5), on the double integrator. The nonlinear CSTR, where the
Lipschitz constant exceeds one and the margins grow geometrically, is the companion notebook
`01_conservatism_vs_horizon_cstr.ipynb`."""
    ),
    code(
        SCALE
        + """

import numpy as np
import pandas as pd
import matplotlib.pyplot as plt
import robmpc
from robmpc.studies import (CONTROLLERS, build_controller, example_system, feasibility_set,
                            feasible_region, horizon_point)
from robmpc.plotting import plot_area_vs_horizon, plot_regions

horizons = list(range(1, 26)) if FULL else [1, 2, 4, 8, 16]
runs = 20 if FULL else 2
print("controllers:", CONTROLLERS)
print("horizons:", horizons)"""
    ),
    md(
        """## The double integrator

`x+ = [[1, 1], [0, 1]] x + [0.5, 1] u + w`, `x2 <= 2`, `|x1| <= 10`, `|u| <= 1`,
`|w|_inf <= 0.1`. One `robmpc.sweep` over controllers x horizons; each point builds the
controller, computes its exact feasible region and runs a short closed loop from
`x0 = (-5, -2)` (NaN cost when `x0` is outside the region). With `FULL` the sweep runs on a local
process pool; pass a `dask.distributed.Client` as executor for a cluster."""
    ),
    code(
        """grid = {"controller": list(CONTROLLERS), "horizon": horizons}
study = robmpc.sweep(horizon_point, grid, None if FULL else "serial", progress=FULL,
                     fixed={"system": "double_integrator", "runs": runs, "steps": 15})
areas = study.pivot(index="horizon", columns="controller", values="area")[list(CONTROLLERS)]
areas.round(2)"""
    ),
    code(
        """fig, ax = plt.subplots(1, 2, figsize=(11, 4))
plot_area_vs_horizon(study, ax=ax[0])
ax[0].set_title("feasible-region area")
plot_area_vs_horizon(study, ax=ax[1], value="max_relative_margin")
ax[1].set_title("largest margin / bound")
plt.tight_layout()"""
    ),
    md(
        """Reading the table:

* **Rigid tube, constraint tightening and contraction** grow with `N` and saturate: their margins
  are bounded (the rigid tube's is constant; Chisci's reachable-set margins converge to those of
  the minimal RPI set; the contraction tube's saturate at `w̄/(1 - ρ)`).
* **Lipschitz tubes** use `L = ||A||_2 ≈ 1.62` (open loop) and `L_K = ||A - BK||_2` (the LQR loop
  in the Euclidean norm, also above 1 here): their margins grow like `L^k`, and beyond a few
  stages the tightened sets are empty (area 0: the controller does not exist).

The regions themselves, for a short and a long horizon:"""
    ),
    code(
        """pick = [horizons[1], horizons[-1]]
fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
for ax, N in zip(axes, pick):
    rows = study[study.horizon == N]
    plot_regions({r.controller: r.vertices for r in rows.itertuples()}, ax=ax)
    ax.set_title(f"feasible regions, N = {N}")
plt.tight_layout()"""
    ),
    md(
        """Every robust region must lie inside the nominal one for the same horizon (a robust plan is
also a nominal plan). Check it on the exact vertices with exact LPs:"""
    ),
    code(
        """di = example_system("double_integrator")
for N in pick:
    nominal = feasibility_set(build_controller("mpc", di, N))   # the (x0, z) polyhedron
    for r in study[(study.horizon == N) & study.controller.isin(["tightening", "tube", "contraction"])].itertuples():
        V = np.array(r.vertices)
        c = V.mean(axis=0)
        inside = all(nominal.contains(v + 1e-7 * (c - v)) for v in V)
        print(f"N = {N:2d} {r.controller:11s}: area {r.area:8.3f}, all {len(V)} vertices in the nominal region: {inside}")
        assert inside"""
    ),
    md(
        """Closed-loop cost from `x0 = (-5, -2)` (mean over the Monte Carlo runs with uniform
disturbances; NaN where `x0` is infeasible). The robust controllers pay a little for their
margins; once feasible, a longer horizon changes little here."""
    ),
    code(
        """cost = study.pivot(index="horizon", columns="controller", values="cost_mean")[list(CONTROLLERS)]
print("constraint violations in the robust closed loops:",
      int(study[study.controller != "mpc"].violations.sum()))
cost.round(3)"""
    ),
    md(
        """## Margin growth: Lipschitz tubes versus contraction tubes

docs/theory.md §1.3: the Lipschitz tube radius is `r_k = mu (L^k - 1)/(L - 1)` (geometric for `L > 1`);
docs/theory.md §1.5: the contraction tube `s_k = w̄ (1 - ρ^k)/(1 - ρ)` saturates. The margins of the
constraint `x2 <= 2`, straight from `robmpc.tubes`:"""
    ),
    code(
        """from robmpc.studies import margin_table

K, P, _ = robmpc.dlqr(di.model.A, di.model.B, di.Q, di.R)
A_K = di.model.A - di.model.B @ K
W = di.disturbance_set()
w, V = np.linalg.eigh(P)
rho = float(np.linalg.norm((V * np.sqrt(w)) @ V.T @ A_K @ (V / np.sqrt(w)) @ V.T, 2))
tubes = {
    "lipschitz (L=%.2f)" % np.linalg.norm(di.model.A, 2):
        robmpc.tubes.LipschitzTube(np.linalg.norm(di.model.A, 2), robmpc.tubes.disturbance_bound(W), "2"),
    "lipschitz pre-stab. (L_K=%.2f)" % np.linalg.norm(A_K, 2):
        robmpc.tubes.PrestabilizedLipschitzTube(np.linalg.norm(A_K, 2), robmpc.tubes.disturbance_bound(W), K, "2"),
    "contraction (rho=%.3f)" % rho:
        robmpc.tubes.ContractionTube(P, K, rho, robmpc.tubes.disturbance_bound_P(P, W)),
    "reachable sets (Chisci)": robmpc.tubes.ReachableSetTube(A_K, K, W),
    "rigid tube (mRPI)": robmpc.tubes.RigidTube(A_K, K, W),
}
Nmax = 25 if FULL else 12
X2 = robmpc.Polytope(np.array([[0.0, 1.0]]), np.array([2.0]))
fig, ax = plt.subplots(figsize=(6.5, 4))
for label, tube in tubes.items():
    t = margin_table(tube, Nmax, X2)
    ax.semilogy(t.stage, t.relative, "o-", ms=3, label=label)
ax.axhline(1.0, color="k", lw=0.8, ls="--")
ax.text(0.5, 1.1, "margin = bound: empty set", fontsize="small")
ax.set_xlabel("stage k"); ax.set_ylabel("margin / bound of x2 <= 2")
ax.legend(fontsize="small"); ax.grid(True, alpha=0.3)
# docs/theory.md §1.3 check: the Lipschitz margin is ||e2|| mu sum_{i<k} L^i
L = np.linalg.norm(di.model.A, 2); mu = robmpc.tubes.disturbance_bound(W)
t = margin_table(next(iter(tubes.values())), Nmax, X2)
assert np.allclose(t.margin, mu * np.array([sum(L**i for i in range(k)) for k in range(Nmax + 1)]))"""
    ),
    md(
        """The same study on a nonlinear plant, the CSTR, with the successive-linearization
controllers and their Lipschitz and contraction tubes, is notebook
`01_conservatism_vs_horizon_cstr.ipynb`."""
    ),
]

# ---------------------------------------------------------------------------------------------
nb02 = [
    md(
        """# Solver comparison on MPC QPs

The same MPC problems, solved by every installed QP solver through robmpc's one interface, in the
style of qpbenchmark: **success rate** (a success status *and* residuals within the preset's
tolerances, recomputed by robmpc from the problem data, not taken from the solver), **shifted
geometric mean** of the solver's own time, **accuracy** against a high-accuracy reference, and the
**overhead** of the parametric MPC loop (new `x0`, vectors updated, persistent solver) versus
rebuilding the solver each step. Everything comes from `robmpc.benchmarking`, which
`robmpc bench` also uses."""
    ),
    code(
        SCALE
        + """

import numpy as np
import pandas as pd
import matplotlib.pyplot as plt
import robmpc
from robmpc.benchmarking import (compare_solvers, markdown_table, mpc_problems,
                                 parametric_overhead, summarize)
from robmpc.plotting import plot_solver_summary

installed = robmpc.available_solvers()
wanted = ["clarabel", "osqp", "daqp", "piqp", "proxqp", "qpsolvers:quadprog", "qpsolvers:highs",
          "cvxpy:CLARABEL", "cvxpy:OSQP"]
solvers = [s for s in wanted if s in installed]
sizes = [(4, 2, 10), (4, 2, 20), (8, 3, 20), (12, 4, 40)] if FULL else [(4, 2, 10), (4, 2, 20), (8, 3, 20)]
seeds = range(5) if FULL else [0, 1]
problems = mpc_problems(sizes, forms=("sparse", "condensed"), seeds=seeds)
print(len(problems), "problems; solvers:", solvers)"""
    ),
    md("""## Success, time and accuracy at the default preset (eps = 1e-6)"""),
    code(
        """results = compare_solvers(problems, solvers, "default")
summary = summarize(results)
summary"""
    ),
    code(
        """fig, ax = plt.subplots(figsize=(7, 4))
plot_solver_summary(summary, ax=ax)
ax.set_title(f"{len(problems)} MPC QPs, preset 'default'")"""
    ),
    md(
        """Sparse versus condensed: dense active-set solvers (DAQP, quadprog) win on the small condensed
problems; the sparse interior-point and ADMM solvers prefer the sparse form as `N` grows."""
    ),
    code(
        """results["form"] = results.problem.str.extract(r"_(sparse|condensed)_")[0]
by_form = (results[results.success]
           .groupby(["solver", "form"]).solve_time.median().unstack() * 1e3)
by_form.round(4).rename(columns=lambda c: c + " (median ms)")"""
    ),
    md(
        """## Accuracy across tolerance presets

The same solvers at `low` (1e-4), `default` (1e-6) and `high` (1e-9) tolerances: the success test
follows the preset, and the objective error is measured against a `high`-accuracy Clarabel solve.
Solver defaults differ by orders of magnitude, so only matched tolerances make a fair race."""
    ),
    code(
        """native = [s for s in ("clarabel", "osqp", "daqp", "piqp", "proxqp") if s in installed]
rows = []
for preset in ("low", "default", "high"):
    r = compare_solvers(problems[: 6 if not FULL else None], native, preset)
    s = summarize(r)
    for solver, row in s.iterrows():
        rows.append({"preset": preset, "solver": solver, "success %": row.success_rate,
                     "max objective error": row.max_objective_error, "sgm ms": row.sgm_time})
acc = pd.DataFrame(rows).pivot(index="solver", columns="preset")
acc"""
    ),
    md(
        """## The parametric loop: robmpc's own overhead

An MPC controller re-solves the same QP with a new `x0`. robmpc transcribes once, updates only
`q, l, u` and keeps the solver alive (warm-started). We time that loop against rebuilding the
solver every step; `overhead = wall time - solver time` is the share of robmpc and the solver's
Python binding."""
    ),
    code(
        """loops = []
for pb in [p for p in problems if p.info["seed"] == 0 and p.info["horizon"] == 20]:
    df = parametric_overhead(pb, native, steps=60 if FULL else 25)
    df.insert(0, "problem", pb.name)
    loops.append(df)
loops = pd.concat(loops, ignore_index=True)
loops"""
    ),
    code(
        """fig, ax = plt.subplots(figsize=(8, 3.8))
pv = loops.pivot_table(index="solver", columns=["problem", "mode"], values="median_wall_ms")
pv.plot.bar(ax=ax, logy=True, rot=0)
ax.set_ylabel("median wall time per step (ms)")
ax.legend(fontsize="x-small", ncol=2)
ax.set_title("persistent solver with vector updates vs rebuilt each step")
print(markdown_table(summary[["success_rate", "sgm_time", "sgm_relative"]]))"""
    ),
]


# ---------------------------------------------------------------------------------------------
nb01c = [
    md(
        """# Conservatism versus horizon on a nonlinear plant: the CSTR

Companion of `01_conservatism_vs_horizon.ipynb`. The exothermic CSTR (docs/theory.md §4.5,
`robmpc.systems.cstr`, scaled coordinates) is open-loop unstable at its operating point, so the
Lipschitz constant of its discrete map exceeds one (docs/theory.md §1.3). Two parts:

1. the **margins** against the stage, straight from `robmpc.tubes` (Lipschitz open loop,
   Lipschitz pre-stabilized in the LQR P-norm, contraction metric from the LMI of docs/theory.md §1.5);
2. the **nonlinear closed loops**: successive-linearization MPC (converged SQP) without tube,
   with Lipschitz tubes (open loop, pre-stabilized) and with a contraction tube
   (`robmpc.LipschitzTubeMPC`, `robmpc.ContractionTubeMPC`): feasible-region area against `N`
   (ray bisection with the controller's own SQP as the feasibility test) and closed-loop cost."""
    ),
    code(
        SCALE
        + """

import numpy as np
import pandas as pd
import matplotlib.pyplot as plt
import robmpc
from robmpc.studies import (CSTR_REGION, NONLINEAR_CONTROLLERS, cstr_horizon_point,
                            margin_table)
from robmpc.plotting import plot_area_vs_horizon, plot_regions"""
    ),
    md(
        """## 1. Margins: Lipschitz versus contraction (docs/theory.md §1.3, 1.5)

The exothermic CSTR in scaled coordinates (`robmpc.systems.cstr`, RK4 with `dt = 0.05 min`) is
open-loop unstable at its operating point. Over a neighbourhood of the equilibrium we estimate
(sampled, exact Jacobians):

* the open-loop Lipschitz constant `L` of the discrete map (Euclidean norm),
* `L_K`, the Lipschitz constant of the LQR pre-stabilized loop in the LQR `P`-norm,
* a contraction metric and rate `ρ` from the LMI of docs/theory.md §1.5 at the vertices of a polytope
  containing the Jacobians (`robmpc.tubes.contraction_metric`).

Then the margins of the temperature bound against the horizon. Over the large region (C_A in
[0.3, 0.7], T in [340, 360] K) no single linear feedback makes the loop contractive: the LMI is
infeasible and robmpc says so."""
    ),
    code(
        """cstr = robmpc.systems.cstr(dt=0.05, w_bound=0.005)   # |w_i| <= 0.005 in scaled units
rng = np.random.default_rng(0)
K_c, P_c, _ = cstr.lqr()
def constants(box):
    lo, hi = cstr.to_scaled_state(np.array(box[0])), cstr.to_scaled_state(np.array(box[1]))
    L = robmpc.tubes.lipschitz_constant(cstr.model, lo, hi, cstr.u_lb, cstr.u_ub, n_samples=300, rng=rng)
    LK = robmpc.tubes.lipschitz_constant(cstr.model, lo, hi, cstr.u_lb, cstr.u_ub, norm=P_c, K=K_c,
                                   n_samples=300, rng=rng)
    try:
        jp = robmpc.tubes.jacobian_polytope(cstr.model, lo, hi, cstr.u_lb, cstr.u_ub, 200, rng)
        metric = robmpc.tubes.contraction_metric(jp.A_vertices, jp.B_vertices)
    except robmpc.TighteningError as exc:
        print("   contraction metric:", str(exc)[:140], "...")
        metric = None
    return float(L), float(LK), metric

for box in (([0.3, 340.0], [0.7, 360.0]), ([0.45, 347.0], [0.55, 353.0])):
    L, LK, metric = constants(box)
    print(f"C_A in [{box[0][0]}, {box[1][0]}], T in [{box[0][1]}, {box[1][1]}]: L = {L:.3f}, "
          f"L_K (P-norm) = {LK:.3f}, rho = {metric.rho if metric else float('nan'):.3f}")"""
    ),
    code(
        """W_c = cstr.disturbance_set()
T_row = robmpc.Polytope(np.array([[0.0, 1.0]]), np.array([cstr.to_scaled_state(np.array([0.5, 353.0]))[1]]))
cstr_tubes = {
    f"Lipschitz, open loop (L={L:.2f})": robmpc.tubes.LipschitzTube(L, robmpc.tubes.disturbance_bound(W_c), "2"),
    f"Lipschitz, pre-stabilized, P-norm (L_K={LK:.2f})":
        robmpc.tubes.PrestabilizedLipschitzTube(LK, robmpc.tubes.disturbance_bound(W_c, P_c), K_c, P_c),
    f"contraction (rho={metric.rho:.2f})":
        robmpc.tubes.ContractionTube.from_metric(metric, robmpc.tubes.disturbance_bound_P(metric.P, W_c)),
}
Nmax = 40 if FULL else 25
fig, ax = plt.subplots(figsize=(6.5, 4))
rows = []
for label, tube in cstr_tubes.items():
    t = margin_table(tube, Nmax, T_row)
    ax.semilogy(t.stage, t.relative, "o-", ms=3, label=label)
    empty = t[t.relative >= 1.0].stage
    rows.append({"tube": label, "margin/bound at N=10": float(t.relative.iloc[10]),
                 f"at N={Nmax}": float(t.relative.iloc[-1]),
                 "first stage with an empty set": str(int(empty.iloc[0])) if len(empty) else "none"})
ax.axhline(1.0, color="k", lw=0.8, ls="--")
ax.set_xlabel("stage k"); ax.set_ylabel("margin / bound (T <= 353 K)")
ax.legend(fontsize="small"); ax.grid(True, alpha=0.3)
pd.DataFrame(rows)"""
    ),
    md(
        """With `L > 1` the open-loop Lipschitz tube eats the constraint geometrically: beyond a
horizon of a few tens of steps the tightened temperature bound is empty, so *longer horizons make
the controller infeasible everywhere*. Pre-stabilizing in a tailored norm (`L_K < 1`) or a
contraction metric (`ρ < 1`) turns the growth into saturation, as docs/theory.md §1.5 predicts; both
require the region to be small enough for one linear feedback to contract it.

The nonlinear closed loops (successive-linearization MPC with these tubes) run the same
comparison on the plant itself, below."""
    ),
    md(
        """## 2. The nonlinear controllers against the horizon

Now the controllers themselves on the RK4 model (`dt = 0.1 min`, `T <= 351 K`, disturbance
`|w_i| <= 1e-4` in scaled units), with their tubes kept inside the region `CSTR_REGION`
(`C_A` in [0.45, 0.55] mol/L, `T` in [345, 351] K) where their constants are estimated. The
open-loop Lipschitz tube needs this small disturbance to exist at all; its constant is
`L ≈ 2.4`. Each point: the region (ray bisection, the controller's converged SQP deciding
feasibility, inside the region box; the reported `area_error` bounds the missed area between
rays), the largest relative margin, and a short Monte Carlo from `(0.47 mol/L, 347 K)` with
vertex disturbances."""
    ),
    code(
        """horizons = [2, 4, 6, 8, 12, 16, 20] if FULL else [2, 4, 8]
rays = dict(rays=32, max_rays=64) if FULL else dict(rays=12, max_rays=16)
nl = robmpc.sweep(cstr_horizon_point,
                  {"controller": list(NONLINEAR_CONTROLLERS), "horizon": horizons},
                  None if FULL else "serial", progress=FULL,
                  fixed={"w_bound": 1e-4, "runs": 4 if FULL else 2, "steps": 30 if FULL else 20, **rays})
nl[["controller", "horizon", "exists", "area", "area_error", "tube_rate", "max_relative_margin",
    "cost_mean", "violations", "fallbacks"]]"""
    ),
    code(
        """fig, ax = plt.subplots(1, 3, figsize=(15, 4))
plot_area_vs_horizon(nl, ax=ax[0]); ax[0].set_title("feasible-region area (scaled units)")
plot_area_vs_horizon(nl[nl.exists], ax=ax[1], value="max_relative_margin", logy=True)
ax[1].set_title("largest margin / bound")
N = horizons[1]
rows = nl[nl.horizon == N]
plot_regions({r.controller: r.vertices for r in rows.itertuples()}, ax=ax[2],
             xlabel="C_A (scaled)", ylabel="T (scaled)")
ax[2].set_title(f"regions inside CSTR_REGION, N = {N}")
plt.tight_layout()
assert not nl[nl.controller == "lipschitz"].exists.all()          # open-loop Lipschitz dies out
assert nl[nl.controller.isin(["lipschitz_prestab", "contraction"])].exists.all()
assert int(nl.violations.sum()) == 0"""
    ),
    md(
        """The open-loop Lipschitz tube disappears once `L^k` has eaten the constraint; the
pre-stabilized Lipschitz tube (`L_K < 1` in the P-norm) and the contraction tube (`ρ < 1`)
exist for every horizon and their regions grow towards the nominal one as the terminal
constraint relaxes, with bounded margins. None of the robust closed loops violates a
constraint. (Regions are inside the estimation box by construction; the nominal controller's
region is measured in the same box for comparison.)"""
    ),
]


write("04_modeling_layer.ipynb", nb04)
write("01_conservatism_vs_horizon.ipynb", nb01)
write("02_solver_comparison.ipynb", nb02)
print("written")
write("01_conservatism_vs_horizon_cstr.ipynb", nb01c)
