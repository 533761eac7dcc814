"""MultiStageMPC on the CSTR with its uncertain kinetic parameters: the converged multi-stage
SQP against an independent CasADi + IPOPT NLP of the same scenario tree (docs/theory.md §8.3)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import robmpc
from robmpc.controllers import MultiStageMPC

pytest.importorskip("casadi")

from benchmarks.multistage_scaling import cstr_problem, cstr_tree_nlp

THETAS = [np.array(v) for v in itertools.product((0.9, 1.1), repeat=2)]


@pytest.mark.parametrize(("N", "Rh"), [(8, 1), (6, 2)])
def test_converged_sqp_matches_ipopt(N, Rh):
    sys_, ocp = cstr_problem(N)
    ctrl = MultiStageMPC(
        ocp, parameter_set=robmpc.Polytope.box([0.9, 0.9], [1.1, 1.1]), robust_horizon=Rh
    )
    # the box's vertices are the four corners (in some order): the same tree up to ordering
    assert ctrl.tree.n_scenarios == 4**Rh
    for x0 in (sys_.x0, sys_.initial_states["near"]):
        st = ctrl.step(x0)
        assert st.success, st.info.get("message")
        J_ref, u_ref, _ = cstr_tree_nlp(x0, N, Rh, THETAS)
        assert abs(st.info["cost"] - J_ref) <= 1e-6 * abs(J_ref)
        assert np.allclose(st.u, u_ref, atol=1e-5)
        ctrl.reset()


def test_closed_loop_at_parameter_vertices_keeps_the_temperature_bound():
    """Plant = the parameter model at a vertex; T <= 351 K holds, and every step converges."""
    sys_, ocp = cstr_problem(8)
    pm = sys_.parameter_model
    ctrl = MultiStageMPC(ocp, parameter_set=np.array(THETAS), robust_horizon=1)
    for th in (THETAS[1], THETAS[2]):
        ctrl.reset()
        x = sys_.x0.copy()
        for _ in range(15):
            st = ctrl.step(x)
            assert st.success
            x = pm.step(x, st.u, theta=th)
            assert np.all(x <= sys_.x_ub + 1e-9) and np.all(x >= sys_.x_lb - 1e-9)


def test_rti_mode_runs_one_qp_per_step():
    sys_, ocp = cstr_problem(8)
    ctrl = MultiStageMPC(
        ocp, parameter_set=np.array(THETAS), settings=robmpc.controllers.SQPSettings(mode="rti")
    )
    x = sys_.x0.copy()
    its = []
    for _ in range(5):
        st = ctrl.step(x)
        its.append(st.info["iterations"])
        x = sys_.parameter_model.step(x, st.u, theta=THETAS[3])
    assert its[0] > 1 and all(i == 1 for i in its[1:])


def test_nonlinear_model_with_disturbance_tree_matches_ipopt():
    """The scaled RK4 NonlinearModel with a tree over the disturbance box's vertices."""
    N, Rh = 6, 2
    sys_ = robmpc.systems.cstr(T_bounds=(300.0, 351.0))
    ocp = robmpc.OCP(
        sys_.model,
        N,
        robmpc.QuadraticCost(sys_.Q, sys_.R, 5.0 * np.eye(2)),
        state_set=robmpc.Polytope.box(sys_.x_lb, sys_.x_ub),
        input_set=robmpc.Polytope.box(sys_.u_lb, sys_.u_ub),
        state_reference=sys_.x_ref,
        input_reference=sys_.u_ref,
    )
    wb = 0.05
    W = [np.array(v) for v in itertools.product((-wb, wb), repeat=2)]
    ctrl = MultiStageMPC(ocp, disturbance_set=np.array(W), robust_horizon=Rh)
    x0 = sys_.x0
    st = ctrl.step(x0)
    assert st.success, st.info.get("message")
    J_ref, u_ref, _ = cstr_tree_nlp(x0, N, Rh, [np.ones(2)], disturbances=W, integrator="rk4")
    assert abs(st.info["cost"] - J_ref) <= 1e-6 * abs(J_ref)
    assert np.allclose(st.u, u_ref, atol=1e-5)
