"""MultiStageMPC on linear plants: an independent cvxpy scenario formulation, closed loops at
the tree's vertices, every backend, bad input (docs/theory.md §8)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import scipy.linalg

import robmpc
from robmpc.controllers import MultiStageMPC
from robmpc.exceptions import DimensionError, OptionError, SetError, ValidationError
from robmpc.models import LinearParameterAffineModel

cp = pytest.importorskip("cvxpy")

A0 = np.array([[1.0, 0.1], [0.0, 1.0]])
B0 = np.array([[0.005], [0.1]])
A1 = np.array([[0.0, 0.0], [0.0, 0.05]])
B1 = np.array([[0.0], [0.02]])
TH_LO, TH_HI = -1.0, 1.0
W_HI = np.array([0.02, 0.02])
Q, R = np.eye(2), np.array([[0.1]])
X_BOX = (np.array([-5.0, -1.2]), np.array([5.0, 1.2]))
U_MAX = 1.0


def plant() -> LinearParameterAffineModel:
    return LinearParameterAffineModel(A0, B0, [A1], [B1])


def terminal_weight() -> np.ndarray:
    return scipy.linalg.solve_discrete_are(A0, B0, Q, R)


def make_ocp(N: int, terminal_box: float | None = None) -> robmpc.OCP:
    Pf = terminal_weight()
    term = None
    if terminal_box is not None:
        term = robmpc.Polytope.box([-terminal_box] * 2, [terminal_box] * 2)
    return robmpc.OCP(
        plant(),
        N,
        robmpc.QuadraticCost(Q, R, Pf),
        state_set=robmpc.Polytope.box(*X_BOX),
        input_set=robmpc.Polytope.box([-U_MAX], [U_MAX]),
        terminal_set=term,
    )


def cvxpy_tree(x0, N, Rh, thetas, ws, weights=None, terminal_box=None):
    """The same tree written per scenario, with explicit non-anticipativity constraints.

    Scenario s has the realization sequence of the s-th element of
    itertools.product(range(M), repeat=Rh), the last one held to the end of the horizon;
    realization (i, j) = (thetas[i], ws[j]). States X[k] (S, 2), inputs U[k] (S, 1) per stage.
    """
    real = list(itertools.product(thetas, ws))  # (theta, w) pairs, theta slowest
    M = len(real)
    seqs = [tuple(s) + (s[-1],) * (N - Rh) for s in itertools.product(range(M), repeat=Rh)]
    S = len(seqs)
    wts = np.full(S, 1.0 / S) if weights is None else np.asarray(weights) / np.sum(weights)
    sq = np.sqrt(wts)[:, None]
    Pf = terminal_weight()
    Lq, Lr, Lp = np.linalg.cholesky(Q), np.linalg.cholesky(R), np.linalg.cholesky(Pf)
    X = [cp.Variable((S, 2)) for _ in range(N + 1)]
    U = [cp.Variable((S, 1)) for _ in range(N)]
    cons = [X[0] == np.tile(x0, (S, 1))]
    obj = 0
    seq = np.array(seqs)
    for k in range(N):
        for r, (th, w) in enumerate(real):
            idx = np.flatnonzero(seq[:, k] == r)
            if idx.size == 0:
                continue
            A = A0 + th * A1
            B = B0 + th * B1
            cons.append(
                X[k + 1][idx] == X[k][idx] @ A.T + U[k][idx] @ B.T + np.tile(w, (idx.size, 1))
            )
        cons += [X[k + 1] <= np.tile(X_BOX[1], (S, 1)), X[k + 1] >= np.tile(X_BOX[0], (S, 1))]
        cons += [cp.abs(U[k]) <= U_MAX]
        obj += cp.sum_squares(cp.multiply(sq, X[k] @ Lq)) + cp.sum_squares(
            cp.multiply(sq, U[k] @ Lr)
        )
        # non-anticipativity: scenarios with the same realizations before stage k share u_k
        first: dict[tuple[int, ...], int] = {}
        lead = np.array([first.setdefault(tuple(sq_[:k]), s) for s, sq_ in enumerate(seqs)])
        cons.append(U[k] == U[k][lead])
    obj += cp.sum_squares(cp.multiply(sq, X[N] @ Lp))
    if terminal_box is not None:
        cons.append(cp.abs(X[N]) <= terminal_box)
    prob = cp.Problem(cp.Minimize(obj), cons)
    prob.solve(solver="PIQP", eps_abs=1e-11, eps_rel=1e-11)
    assert prob.status == "optimal"
    return prob.value, U[0].value[0]


THETAS = [TH_LO, TH_HI]
WS = [np.array(v) for v in itertools.product(*[(-h, h) for h in W_HI])]


@pytest.mark.parametrize("Rh", [1, 2, 3])
def test_cost_and_first_input_match_cvxpy(Rh):
    N = 3
    x0 = np.array([2.0, 0.4])
    ctrl = MultiStageMPC(
        make_ocp(N, terminal_box=3.0),
        parameter_set=robmpc.Polytope.box([TH_LO], [TH_HI]),
        disturbance_set=robmpc.Polytope.box(-W_HI, W_HI),
        robust_horizon=Rh,
        preset="high",
    )
    assert ctrl.tree.n_scenarios == 8**Rh
    step = ctrl.step(x0)
    assert step.success
    J_ref, u_ref = cvxpy_tree(x0, N, Rh, THETAS, WS, terminal_box=3.0)
    assert abs(step.info["cost"] - J_ref) <= 1e-6 * max(1.0, abs(J_ref))
    assert np.allclose(step.u, u_ref, atol=1e-6)
    # the weighted cost is the weighted sum of the scenario costs
    Xs, Us = step.info["tree_states"], step.info["tree_inputs"]
    Jsum = np.mean([ctrl.cost.trajectory_cost(Xs[s], Us[s]) for s in range(Xs.shape[0])])
    assert abs(Jsum - J_ref) <= 1e-6 * max(1.0, abs(J_ref))


def test_user_weights_match_cvxpy():
    N, Rh = 3, 1
    x0 = np.array([-1.5, 0.8])
    wts = np.arange(1.0, 9.0)
    ctrl = MultiStageMPC(
        make_ocp(N),
        parameter_set=[[TH_LO], [TH_HI]],
        disturbance_set=np.array(WS),  # explicit points: the order of the weights
        robust_horizon=Rh,
        weights=wts,
        preset="high",
    )
    step = ctrl.step(x0)
    J_ref, u_ref = cvxpy_tree(x0, N, Rh, THETAS, WS, weights=wts)
    assert abs(step.info["cost"] - J_ref) <= 1e-6 * max(1.0, abs(J_ref))
    assert np.allclose(step.u, u_ref, atol=1e-6)


W_BIG = np.array([0.05, 0.05])
X0_EDGE = np.array([-4.5, 1.15])  # near the velocity bound 1.2


def closed_loop(ctrl, theta, x0, steps, rng):
    """Plant at a parameter vertex (None: a random vertex each step), disturbances at random
    vertices of the box."""
    x = x0.copy()
    violations = fallbacks = 0
    for _ in range(steps):
        st = ctrl.step(x)
        fallbacks += st.fallback
        assert np.all(np.abs(st.u) <= U_MAX + 1e-9)
        w = rng.choice([-1.0, 1.0], size=2) * W_BIG
        th = rng.choice([TH_LO, TH_HI]) if theta is None else theta  # None: a random vertex
        x = (A0 + th * A1) @ x + (B0 + th * B1) @ st.u + w
        violations += int(np.any(x > X_BOX[1] + 1e-9) or np.any(x < X_BOX[0] - 1e-9))
    return violations, fallbacks


@pytest.mark.parametrize("Rh", [1, 2])
def test_closed_loop_vertex_disturbances_no_violation(Rh):
    ctrl = MultiStageMPC(
        make_ocp(5),
        parameter_set=robmpc.Polytope.box([TH_LO], [TH_HI]),
        disturbance_set=robmpc.Polytope.box(-W_BIG, W_BIG),
        robust_horizon=Rh,
    )
    total = 0
    for theta in (TH_LO, TH_HI, None):
        for seed in range(3 if Rh == 1 else 1):
            ctrl.reset()
            v, fb = closed_loop(ctrl, theta, X0_EDGE, 25, np.random.default_rng(seed))
            assert fb == 0
            total += v
    assert total == 0


def test_nominal_mpc_violates_in_the_same_loop():
    """The closed loop above is a real test: nominal MPC leaves the state set there."""
    ocp = robmpc.OCP(
        robmpc.LinearModel(A0, B0),
        5,
        robmpc.QuadraticCost(Q, R, terminal_weight()),
        state_set=robmpc.Polytope.box(*X_BOX),
        input_set=robmpc.Polytope.box([-U_MAX], [U_MAX]),
    )
    ctrl = robmpc.MPC(ocp)
    with pytest.warns(Warning):
        v, _ = closed_loop(ctrl, TH_HI, X0_EDGE, 25, np.random.default_rng(0))
    assert v > 0


def test_every_qp_backend_gives_the_same_first_input():
    ocp = make_ocp(4)
    kw = dict(
        parameter_set=robmpc.Polytope.box([TH_LO], [TH_HI]),
        disturbance_set=robmpc.Polytope.box(-W_HI, W_HI),
        robust_horizon=2,
    )
    x0 = np.array([2.0, 0.4])
    _, u_ref = cvxpy_tree(x0, 4, 2, THETAS, WS)
    names = robmpc.available_solvers(qpsolvers=False, cvxpy=False)
    assert "clarabel" in names
    # one route through each wrapper, when installed
    names += [n for n in ("qpsolvers:highs", "cvxpy:CLARABEL") if n in robmpc.available_solvers()]
    for name in names:
        ctrl = MultiStageMPC(ocp, solver=name, **kw)
        st = ctrl.step(x0)
        assert st.success, name
        assert np.allclose(st.u, u_ref, atol=2e-3), (name, st.u, u_ref)
        # a second step with another x0 changes only the bounds (warm solver)
        st2 = ctrl.step(np.array([1.0, -0.2]))
        assert st2.success, name


def test_linear_model_with_disturbance_tree_matches_cvxpy():
    """A LinearModel (no parameters): the tree over the disturbance vertices only."""
    N, Rh = 3, 2
    ocp = robmpc.OCP(
        robmpc.LinearModel(A0, B0),
        N,
        robmpc.QuadraticCost(Q, R, terminal_weight()),
        state_set=robmpc.Polytope.box(*X_BOX),
        input_set=robmpc.Polytope.box([-U_MAX], [U_MAX]),
    )
    ctrl = MultiStageMPC(ocp, disturbance_set=np.array(WS), robust_horizon=Rh, preset="high")
    x0 = np.array([2.0, 0.4])
    st = ctrl.step(x0)
    J_ref, u_ref = cvxpy_tree(x0, N, Rh, [0.0], WS)
    assert abs(st.info["cost"] - J_ref) <= 1e-6 * max(1.0, abs(J_ref))
    assert np.allclose(st.u, u_ref, atol=1e-6)


def test_qp_size_is_linear_in_the_nodes():
    """Variables = nodes * nx + inner nodes * nu; A nonzeros per node bounded."""
    for Rh in (1, 2, 3):
        ctrl = MultiStageMPC(
            make_ocp(4),
            parameter_set=robmpc.Polytope.box([TH_LO], [TH_HI]),
            disturbance_set=robmpc.Polytope.box(-W_HI, W_HI),
            robust_horizon=Rh,
        )
        t = ctrl.tree
        assert t.n_nodes == sum(8 ** min(k, Rh) for k in range(5))
        sz = ctrl.qp_size
        assert sz["variables"] == t.n_nodes * 2 + t.n_inner * 1
        assert sz["variables"] <= t.n_scenarios * (4 + 1) * 3
        # per node: dynamics 2 x (1 + 2 + 1), state rows 4 x 1, terminal 0, input 2, P 9
        assert sz["nonzeros"] <= t.n_nodes * (8 + 4 + 2 + 9) + 4


# -- bad input --------------------------------------------------------------------------------
def _kw():
    return dict(
        parameter_set=robmpc.Polytope.box([TH_LO], [TH_HI]),
        disturbance_set=robmpc.Polytope.box(-W_HI, W_HI),
    )


def test_robust_horizon_larger_than_N_names_it():
    with pytest.raises(ValidationError, match="robust_horizon"):
        MultiStageMPC(make_ocp(3), robust_horizon=4, **_kw())
    with pytest.raises(ValidationError, match="robust_horizon"):
        MultiStageMPC(make_ocp(3), robust_horizon=0, **_kw())
    with pytest.raises(ValidationError, match="robust_horizon"):
        MultiStageMPC(make_ocp(3), robust_horizon=1.5, **_kw())


def test_empty_tree_names_the_sets():
    with pytest.raises(ValidationError, match="parameter_set and/or a disturbance_set"):
        MultiStageMPC(make_ocp(3))
    with pytest.raises(DimensionError, match="disturbance_set"):
        MultiStageMPC(make_ocp(3), disturbance_set=np.zeros((0, 2)))
    with pytest.raises(DimensionError, match="parameter_set"):
        MultiStageMPC(make_ocp(3), parameter_set=np.zeros((0, 1)))


def test_wrong_shapes_name_the_argument():
    with pytest.raises(DimensionError, match="disturbance_set"):
        MultiStageMPC(make_ocp(3), disturbance_set=robmpc.Polytope.box([-1], [1]))
    with pytest.raises(DimensionError, match="parameter_set"):
        MultiStageMPC(make_ocp(3), parameter_set=[[0.0, 1.0]])
    with pytest.raises(DimensionError, match="weights"):
        MultiStageMPC(make_ocp(3), weights=[1.0, 2.0], **_kw())
    with pytest.raises(ValidationError, match="weights"):
        MultiStageMPC(make_ocp(3), weights=-np.ones(8), **_kw())
    with pytest.raises(SetError, match="disturbance_set"):
        MultiStageMPC(make_ocp(3), disturbance_set=robmpc.Ellipsoid.ball(np.zeros(2), 0.1))
    ctrl = MultiStageMPC(make_ocp(3), **_kw())
    with pytest.raises(DimensionError):
        ctrl.step(np.zeros(3))


def test_parameter_set_needs_a_parameter_model_and_options_are_checked():
    ocp = robmpc.OCP(robmpc.LinearModel(A0, B0), 3, robmpc.QuadraticCost(Q, R))
    with pytest.raises(ValidationError, match="parameter_set"):
        MultiStageMPC(ocp, parameter_set=[[0.0]])
    with pytest.raises(OptionError):
        MultiStageMPC(ocp, disturbance_set=np.array(WS), settings="fast")
    with pytest.raises(ValidationError, match="ocp"):
        MultiStageMPC("not an ocp", disturbance_set=np.array(WS))


def test_include_nominal_makes_the_plan_the_nominal_prediction():
    ctrl = MultiStageMPC(make_ocp(4), robust_horizon=2, include_nominal=True, **_kw())
    assert ctrl.tree.n_realizations == 9  # nominal (theta = 0, w = 0) plus the 8 vertex pairs
    st = ctrl.step(np.array([1.0, 0.3]))
    z, v = st.plan.states, st.plan.inputs
    for k in range(4):  # theta_nominal = 0, w = 0
        assert np.allclose(z[k + 1], A0 @ z[k] + B0 @ v[k], atol=1e-7)
    assert np.allclose(st.info["tree_states"][0], z)


def test_fallback_and_raise_on_an_infeasible_state():
    x_bad = np.array([0.0, 3.0])  # far above the velocity bound: no input brings it back
    ctrl = MultiStageMPC(make_ocp(3), **_kw())
    st = ctrl.step(x_bad)
    assert st.fallback and st.status.is_infeasible
    assert st.info["fallback"] == "terminal_law"
    assert np.all(np.abs(st.u) <= U_MAX + 1e-12)
    # after a solved step the fallback is the shifted scenario-0 plan
    ok = ctrl.step(np.array([1.0, 0.3]))
    assert ok.success
    st = ctrl.step(x_bad)
    assert st.info["fallback"] == "shifted_plan"
    assert np.allclose(st.plan.states[0], ok.plan.states[1])
    strict = MultiStageMPC(make_ocp(3), on_failure="raise", **_kw())
    with pytest.raises(robmpc.InfeasibleError):
        strict.step(x_bad)


def test_with_options_switches_the_backend():
    ctrl = MultiStageMPC(make_ocp(3), robust_horizon=2, **_kw())
    other = ctrl.with_options(solver="osqp", preset="high")
    x0 = np.array([1.0, 0.3])
    a, b = ctrl.step(x0), other.step(x0)
    assert other.solver.name == "osqp" and ctrl.solver.name == "clarabel"
    assert np.allclose(a.u, b.u, atol=1e-5)


def test_benchmark_quick_runs(capsys):
    from benchmarks import multistage_scaling

    rows = multistage_scaling.linear_table([(3, 1), (6, 1)], repeats=2)
    # sizes linear in S x N: variables per S*N within a small band
    ratios = [r["variables"] / r["SxN"] for r in rows]
    assert max(ratios) / min(ratios) < 1.2


def test_first_stage_holds_for_interior_uncertainty():
    """docs/theory.md §8.4: x_1 is a convex combination of the root's children, so the state
    set holds after every solved step for any theta in [-1, 1] and w in the box (R = 1)."""
    ctrl = MultiStageMPC(
        make_ocp(5),
        parameter_set=robmpc.Polytope.box([TH_LO], [TH_HI]),
        disturbance_set=robmpc.Polytope.box(-W_BIG, W_BIG),
        robust_horizon=1,
    )
    rng = np.random.default_rng(7)
    for _ in range(3):
        ctrl.reset()
        x = X0_EDGE.copy()
        for _ in range(20):
            st = ctrl.step(x)
            assert st.success
            th = rng.uniform(TH_LO, TH_HI)
            w = rng.uniform(-W_BIG, W_BIG)
            x = (A0 + th * A1) @ x + (B0 + th * B1) @ st.u + w
            assert np.all(x <= X_BOX[1] + 1e-7) and np.all(x >= X_BOX[0] - 1e-7)


def test_simulate_with_vertex_disturbances_counts_no_violation():
    """robmpc.simulate on the LinearModel at the parameter vertex theta = 1, VertexDisturbance."""
    W = robmpc.Polytope.box(-W_BIG, W_BIG)
    ctrl = MultiStageMPC(
        make_ocp(5), parameter_set=[[TH_LO], [TH_HI]], disturbance_set=W, robust_horizon=1
    )
    plant = robmpc.LinearModel(A0 + A1, B0 + B1)
    traj = robmpc.simulate(
        plant,
        ctrl,
        X0_EDGE,
        25,
        disturbance=robmpc.disturbances.VertexDisturbance(W),
        rng=np.random.default_rng(3),
    )
    v = traj.violations(robmpc.Polytope.box(*X_BOX), robmpc.Polytope.box([-U_MAX], [U_MAX]))
    assert v.n_state == 0 and v.n_input == 0
    assert traj.states.shape == (26, 2)
