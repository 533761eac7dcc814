"""Write notebooks/03_robust_adaptive_cstr.ipynb (no outputs stored).

Run ``.venv/bin/python notebooks/make_03.py``; the test suite executes the notebook.
"""

from __future__ import annotations

from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

CELLS: list[tuple[str, str]] = [
    (
        "md",
        r"""# Robust adaptive MPC of a CSTR with uncertain kinetics

The exothermic CSTR of docs/theory.md §4.5 (Seborg/Henson parameters; states $C_A$, $T$; input the
coolant temperature $T_c$) with two uncertain kinetic parameters,
$\theta_1 = k_0$ and $\theta_2 = (-\Delta H) k_0 / (\rho c_p)$, normalized by their nominal
values (nominal $\theta = (1, 1)$). The model is affine in $\theta$,
$\dot x = f_0(x, u) + G(x)\theta$, and its forward-Euler discretization
(`cstr().parameter_model`, $\Delta t = 0.1$ min) is what the set-membership estimator, the
controller and — here — the plant use, so the measurement model
$x^+ - f_{0,d}(x,u) = G_d(x,u)\theta + w$ is exact.

This is the setting of Guay, Adetola & DeHaan, *Robust and Adaptive Model Predictive Control of
Nonlinear Systems* (IET 2015), whose discrete-time chapters run robust adaptive MPC on this
reactor from $(C_A, T) = (0.3, 335), (0.6, 335), (0.3, 363)$. We could not read the book: its
uncertain-parameter ranges, $T_c$ bounds and sampling time are unknown to us (docs/theory.md §4.5),
so the numbers below (prior $\pm 5\%$ ball, $250 \le T_c \le 350$ K,
$|w_i| \le 0.005$ in scaled units) are **our** choices, and the plots reproduce the *kind* of
figures the book shows, not its data.

Controller: `robmpc.AdaptiveSLMPC` — one SOCP per sample (clarabel through `robmpc.Solver`,
values updated in place), successive linearization along the previous point-estimate prediction
(unique, unlike the tube centre: docs/theory.md §5.6), a scalar tube in a
contraction metric whose parametric part $\|S\,D_k(z,v)\,\Sigma^{1/2}\|_F$ shrinks as the
ellipsoidal parameter set $E(c_t, \Sigma_t)$ of `robmpc.SetMembershipEstimator` shrinks (nested
updates only), and a projected-LMS point estimate for the cost. For this nonlinear plant the
tube is **not a certificate**: the metric comes from sampled Jacobians on a neighbourhood of the
operating point, the linearization error is not bounded, and there is no terminal set
(`terminal="none"`: the parametric uncertainty does not vanish at the target, whose location
depends on $\theta$). Fallbacks (shifted previous plan) are counted below.""",
    ),
    (
        "code",
        r"""import os

import matplotlib.pyplot as plt
import numpy as np

import robmpc
from robmpc.systems.cstr import cstr_equilibrium

SCALE = os.environ.get("ROBMPC_NOTEBOOK_SCALE", "small")
STEPS = 40 if SCALE == "small" else 120  # samples of 0.1 min
HORIZON = 15 if SCALE == "small" else 20
print("scale:", SCALE, "steps:", STEPS, "horizon:", HORIZON)""",
    ),
    (
        "md",
        r"""## Plant, parameter sets and the controller

The cost steers the point-estimate prediction to *its own* steady state with $T = 350$ K
(`target(theta_hat)`), so the offset caused by wrong kinetics disappears as
$\hat\theta \to \theta$.""",
    ),
    (
        "code",
        r"""sysc = robmpc.systems.cstr(dt=0.1, Tc_bounds=(250.0, 350.0))
pm = sysc.parameter_model  # Euler, scaled states, normalized parameters
p0 = sysc.params
theta_true = np.array([1.03, 0.975])  # k0 +3 %, (-dH) k0 -2.5 %
prior = robmpc.Ellipsoid.ball([1.0, 1.0], 0.05)
w_bound = 0.005
assert prior.contains(theta_true)


def target(theta):
    # equilibrium with T = 350 K of the model with parameter theta (physical -> scaled)
    prm = robmpc.systems.CSTRParameters(k0=p0.k0 * theta[0], dH=p0.dH * theta[1] / theta[0])
    eq = cstr_equilibrium(350.0, prm)
    return sysc.to_scaled_state(eq[:2]), np.atleast_1d(sysc.to_scaled_input(eq[2]))


X = robmpc.Polytope.box(sysc.x_lb, sysc.x_ub)
U = robmpc.Polytope.box(sysc.u_lb, sysc.u_ub)


ocp = robmpc.OCP(
    pm, HORIZON, robmpc.QuadraticCost(np.eye(2), np.eye(1)), state_set=X, input_set=U
)


def make_controller(update_set=True):
    return robmpc.AdaptiveSLMPC(
        ocp,
        prior,
        w_bound,
        x_ref=sysc.x_ref,
        u_ref=sysc.u_ref,
        region=([-0.6, -0.6], [0.6, 0.6]),
        settings=robmpc.AdaptiveSettings(rho=0.95, terminal="none", update_set=update_set),
        target=target,
        rng=np.random.default_rng(0),
    )


ctrl = make_controller()
d = ctrl.design
print(f"contraction rate rho = {d.rho:.3f}, K = {d.K.round(3)}, w_bar_P = {d.w_bar:.4f}")
print("SOCP:", ctrl.socp.program)""",
    ),
    (
        "md",
        r"""## Closed loops from the book's three initial conditions

The plant is the Euler model with the true parameter plus a uniform disturbance. Alongside,
`robmpc.RLSRadiusEstimator` (docs/theory.md §4.4, the discrete analogue of the book's radius
estimator) is fed the same transitions; with $w \ne 0$ its radius is **not** a valid bound
(docs/theory.md §4.4 says so), it is shown for the shape of the book's radius plots.""",
    ),
    (
        "code",
        r"""class Plant:
    nx, nu, nw = 2, 1, 2

    def step(self, x, u, w):
        return pm.step(x, u, theta_true, w)


starts = [(0.3, 335.0), (0.6, 335.0), (0.3, 363.0)]
rng = np.random.default_rng(42)
runs = []
for start in starts:
    W = rng.uniform(-w_bound, w_bound, (STEPS, 2))
    traj = robmpc.simulate(Plant(), ctrl, sysc.to_scaled_state(start), STEPS, W)
    rls = robmpc.RLSRadiusEstimator(prior.center, np.eye(2), 0.05)
    for t in range(STEPS):
        x, u, xn = traj.states[t], traj.inputs[t], traj.states[t + 1]
        rls.update(pm.regressor(x, u), xn - pm.f0_discrete(x, u))
    runs.append(
        dict(
            start=start,
            traj=traj,
            theta_hat=np.array(ctrl.history.theta_hat),
            centers=np.array(ctrl.history.centers),
            volumes=ctrl.estimator.volumes.copy(),
            raw_volumes=ctrl.estimator.raw_volumes.copy(),
            semi_axis=np.array([np.sqrt(np.linalg.eigvalsh(S)[-1]) for S in ctrl.history.shapes]),
            rls_radius=rls.history["z_theta"],
            updates=ctrl.n_set_updates,
            contains=ctrl.parameter_set.contains(theta_true),
            violations=traj.violations(X, U).count,
            fallbacks=int(traj.fallbacks.sum()),
            step_ms=1e3 * np.median(traj.wall_times),
        )
    )
for r in runs:
    print(
        f"start {r['start']}: violations {r['violations']}, fallbacks {r['fallbacks']}/{STEPS}, "
        f"set updates {r['updates']}, truth in set {r['contains']}, "
        f"final theta_hat {r['theta_hat'][-1].round(4)}, median step {r['step_ms']:.1f} ms"
    )""",
    ),
    (
        "code",
        r"""t = np.arange(STEPS + 1) * sysc.model.dt
fig, ax = plt.subplots(1, 3, figsize=(14, 3.8))
for r in runs:
    xp = sysc.to_physical_state(r["traj"].states)
    up = sysc.to_physical_input(r["traj"].inputs[:, 0])
    lab = f"$(C_A, T)_0$ = {r['start']}"
    ax[0].plot(t, xp[:, 0], label=lab)
    ax[1].plot(t, xp[:, 1], label=lab)
    ax[2].step(t[:-1], up, where="post", label=lab)
ax[0].set_ylabel("$C_A$ [mol/L]")
ax[1].set_ylabel("$T$ [K]")
ax[1].axhline(350.0, color="k", lw=0.6, ls=":")
ax[2].set_ylabel("$T_c$ [K]")
for a in ax:
    a.set_xlabel("time [min]")
ax[2].axhline(250.0, color="r", lw=0.6)
ax[2].axhline(350.0, color="r", lw=0.6)
ax[0].legend(fontsize=8)
fig.suptitle("closed-loop states and input")
fig.tight_layout()""",
    ),
    (
        "code",
        r"""fig, ax = plt.subplots(1, 3, figsize=(14, 3.8))
for r in runs:
    ts = np.arange(len(r["theta_hat"])) * sysc.model.dt
    ax[0].plot(ts, r["theta_hat"][:, 0], label=f"{r['start']}")
    ax[1].plot(ts, r["theta_hat"][:, 1], label=f"{r['start']}")
for i in range(2):
    ax[i].axhline(theta_true[i], color="k", ls="--", lw=1, label="true")
    ax[i].set_xlabel("time [min]")
ax[0].set_ylabel(r"$\hat\theta_1 = \hat k_0 / k_0^{nom}$")
ax[1].set_ylabel(r"$\hat\theta_2$")
ax[0].legend(fontsize=8)
def tax(arr):
    return np.arange(len(arr)) * sysc.model.dt


for r in runs:
    ax[2].semilogy(tax(r["volumes"]), r["volumes"], label=f"controller set {r['start']}")
    ax[2].semilogy(
        tax(r["raw_volumes"]), r["raw_volumes"], ls="--", lw=0.8, label=f"running OBE {r['start']}"
    )
    rr = r["rls_radius"]
    ax[2].semilogy(tax(rr), np.pi * rr**2, ls=":", label=f"RLS ball {r['start']}")
ax[2].set_xlabel("time [min]")
ax[2].set_ylabel("area of the parameter set")
ax[2].legend(fontsize=7)
fig.suptitle("parameter estimates (projected LMS) and uncertainty-set size")
fig.tight_layout()""",
    ),
    (
        "md",
        r"""The controller's set (solid lines in the last panel; dashed: the running OBE set,
which is not nested) changes only when the running OBE
ellipsoid is nested in it (docs/theory.md §4.3): a few large steps, not a smooth decay. The largest
semi-axis and the RLS radius over time:""",
    ),
    (
        "code",
        r"""fig, ax = plt.subplots(figsize=(6, 3.5))
for r in runs:
    ax.plot(tax(r["semi_axis"]), r["semi_axis"], label=f"largest semi-axis {r['start']}")
    ax.plot(tax(r["rls_radius"]), r["rls_radius"], ls=":", label=f"RLS radius {r['start']}")
ax.set_xlabel("time [min]")
ax.set_ylabel("size")
ax.legend(fontsize=7)
fig.tight_layout()""",
    ),
    (
        "md",
        r"""## Adaptive vs non-adaptive

The same controller with `update_set=False` keeps the prior set and the prior-centre model in
the cost. Closed-loop cost $\sum_t \|x_t - x_r\|^2 + 0.1\|u_t - u_r\|^2$ (scaled units, $x_r,
u_r$ the true steady state with $T = 350$ K):""",
    ),
    (
        "code",
        r"""fixed = make_controller(update_set=False)
xr_true, ur_true = target(theta_true)


def cost(traj):
    dx = traj.states[:-1] - xr_true
    du = traj.inputs - ur_true
    return float(np.sum(dx**2) + 0.1 * np.sum(du**2))


rng = np.random.default_rng(42)
for r in runs:
    W = rng.uniform(-w_bound, w_bound, (STEPS, 2))
    tf = robmpc.simulate(Plant(), fixed, sysc.to_scaled_state(r["start"]), STEPS, W)
    print(
        f"start {r['start']}: adaptive {cost(r['traj']):8.3f}   non-adaptive {cost(tf):8.3f}   "
        f"final T adaptive {sysc.to_physical_state(r['traj'].states[-1])[1]:.2f} K, "
        f"non-adaptive {sysc.to_physical_state(tf.states[-1])[1]:.2f} K"
    )""",
    ),
]


def main() -> None:
    nb = new_notebook()
    nb.cells = [
        new_markdown_cell(src) if kind == "md" else new_code_cell(src) for kind, src in CELLS
    ]
    nb.metadata["kernelspec"] = {
        "display_name": "Python 3",
        "language": "python",
        "name": "python3",
    }
    out = Path(__file__).with_name("03_robust_adaptive_cstr.ipynb")
    nbformat.write(nb, out)
    print("wrote", out)


if __name__ == "__main__":
    main()
