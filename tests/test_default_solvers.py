"""The default solver (``solver="auto"``) succeeds on robmpc's own problem classes.

OSQP, a first-order method, hits its iteration limit on the lifted tube QP and on the condensed
SL-MPC QP; the default picks clarabel for sparse QPs and SOCPs and DAQP for small condensed
QPs (:func:`robmpc.controllers.base.resolve_solver`). Each answer is checked against an
independent solver on the same problem (cvxpy with PIQP, or another backend and transcription).
"""

from __future__ import annotations

import numpy as np
import pytest

import robmpc
from robmpc.controllers.base import resolve_solver
from robmpc.controllers.nonlinear import SQPSettings, SuccessiveLinearizationMPC
from robmpc.systems import double_integrator, oscillating_masses
from robmpc.systems.cstr import cstr


def _linear_ocp(system):
    return robmpc.OCP(
        system.model,
        system.horizon,
        robmpc.QuadraticCost(system.Q, system.R),
        state_set=system.state_set(),
        input_set=system.input_set(),
    )


def _tube_input_cvxpy(ctrl, x):
    """First input of the tube law from the cvxpy export of the same QP, solved by PIQP."""
    Z, V = ctrl.to_cvxpy().solve(x, solver="PIQP", eps_abs=1e-10, eps_rel=1e-10)
    return V[0] - ctrl.K @ (x - Z[0])


def test_default_tube_mpc_solves_the_lifted_tube_qp() -> None:
    # four oscillating masses, nx = 8: the tube constraint x - z0 in Z is lifted
    # (s * nw extra variables, about 1000 in all); OSQP ends at its iteration limit on it
    system = oscillating_masses(4)
    ctrl = robmpc.TubeMPC(_linear_ocp(system), system.disturbance_set())
    assert ctrl.Z_polytope is None  # the lifted form
    x = 0.3 * np.asarray(system.x0)
    steps = [ctrl.step(x)]
    assert steps[0].success, steps[0].status
    np.testing.assert_allclose(steps[0].u, _tube_input_cvxpy(ctrl, x), atol=1e-5)
    W = robmpc.VertexDisturbance(system.disturbance_set())
    rng = np.random.default_rng(0)
    for _ in range(3):
        x = system.model.step(x, steps[-1].u, W.sample(rng, ()))
        steps.append(ctrl.step(x))
    assert all(s.success for s in steps), [s.status.value for s in steps]


def test_default_condensed_sl_mpc_converges_every_step() -> None:
    sysc = cstr(dt=0.1, T_bounds=(300.0, 351.0))
    ocp = robmpc.OCP(
        sysc.model,
        20,
        robmpc.QuadraticCost(sysc.Q, sysc.R),
        state_set=sysc.state_set(),
        input_set=sysc.input_set(),
        state_reference=sysc.x_ref,
        input_reference=sysc.u_ref,
    )
    condensed = SuccessiveLinearizationMPC(ocp, settings=SQPSettings(form="condensed"))
    # the reference: the other transcription, another backend, at high accuracy
    sparse = SuccessiveLinearizationMPC(ocp, "piqp", preset="high")
    x = sysc.to_scaled_state((0.3, 335.0))
    for t in range(30):
        a, b = condensed.step(x), sparse.step(x)
        assert a.success, (t, a.status, a.info.get("error"))
        assert b.success
        np.testing.assert_allclose(a.u, b.u, atol=1e-5)
        x = sysc.model.step(x, a.u)


@pytest.mark.parametrize("form", ["sparse", "condensed"])
@pytest.mark.parametrize("family", ["MPC", "ConstraintTighteningMPC", "TubeMPC"])
def test_default_linear_controllers_agree_with_piqp(family, form) -> None:
    system = double_integrator()
    ocp = _linear_ocp(system)
    W = system.disturbance_set()
    if family == "MPC":
        ctrl = robmpc.MPC(ocp, form=form)
    elif family == "ConstraintTighteningMPC":
        ctrl = robmpc.ConstraintTighteningMPC(ocp, W, form=form)
    else:
        ctrl = robmpc.TubeMPC(ocp, W, form=form)
    rng = np.random.default_rng(1)
    x = np.asarray(system.x0, dtype=float)
    for _ in range(10):
        step = ctrl.step(x)
        assert step.success, step.status
        np.testing.assert_allclose(step.u, _tube_input_cvxpy(ctrl, x), atol=1e-5)
        x = system.model.step(x, step.u, robmpc.VertexDisturbance(W).sample(rng, ()))


def test_auto_resolution_by_problem_class() -> None:
    system = double_integrator()
    ocp = _linear_ocp(system)
    sparse = robmpc.MPC(ocp)
    condensed = robmpc.MPC(ocp, form="condensed")
    assert sparse.options.solver == condensed.options.solver == "auto"
    assert sparse.solver.name == "clarabel"
    assert condensed.solver.name == "daqp"
    # a singular Hessian (a zero input weight on an unused input) is not given to DAQP
    qp = condensed.solver.program
    singular = robmpc.QP(0.0 * qp.P, qp.q, qp.A, qp.l, qp.u)
    assert resolve_solver("auto", singular, "condensed") == "clarabel"
    assert resolve_solver("osqp", singular, "condensed") == "osqp"
