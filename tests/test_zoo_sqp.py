"""Converged SQP on every nonlinear plant of the zoo equals an independent NLP solve.

For every nonlinear plant of :func:`robmpc.systems.catalog` and every one of its named initial
states (near the target, far from it, cold starts from a distant steady state), the converged
SQP of :class:`robmpc.SuccessiveLinearizationMPC` (default settings, default initial guess:
the state held, the input reference) must reach, within the default iteration limit, the cost
that scipy's SLSQP finds on the same discretized OCP (``tests/_nlp_reference.py``: multiple
shooting, central-difference Jacobians) to a relative 1e-6.

SLSQP starts from the same default guess on the problems with up to ``COLD_LIMIT`` decision
variables. Its dense subproblems make it slow on the larger ones (about a minute per solve
for the planar quadrotor, N = 25, 200 variables), so there it starts from the SQP's solution:
it then checks that the SQP's point is a KKT point of the independent transcription and that
SLSQP finds no lower cost near it (the SQP converging to a worse local minimum than SLSQP
from the same guess is not excluded on those).
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
from _nlp_reference import solve_reference

import robmpc
from robmpc.controllers.nonlinear import SQPSettings, SuccessiveLinearizationMPC

catalog = getattr(robmpc.systems, "catalog", None)
ENTRIES = [] if catalog is None else [e.name for e in catalog(kind="nonlinear")]
COLD_LIMIT = 100


@functools.cache
def _problem(name):
    entry = next(e for e in catalog(kind="nonlinear") if e.name == name)
    system = entry.build()
    ocp = robmpc.OCP(
        system.model,
        system.horizon,
        robmpc.QuadraticCost(system.Q, system.R),
        state_set=system.state_set(),
        input_set=system.input_set(),
        state_reference=system.x_ref,
        input_reference=system.u_ref,
    )
    return system, ocp


def _units(system):
    """Scales and centres for SLSQP (not invariant to units) from the system's boxes."""

    def half(lo, hi, ref):
        lo, hi, ref = (np.asarray(a, dtype=float) for a in (lo, hi, ref))
        ok = np.isfinite(lo) & np.isfinite(hi) & (hi > lo)
        return np.where(ok, 0.5 * (hi - lo), 1.0), np.where(ok, 0.5 * (hi + lo), ref)

    sx, ox = half(system.x_lb, system.x_ub, system.x_ref)
    su, ou = half(system.u_lb, system.u_ub, system.u_ref)
    return sx, su, ox, ou


def _cases():
    out = []
    for name in ENTRIES:
        system, _ = _problem(name)
        for state in system.initial_states:
            out.append((name, state))
    return out


@pytest.mark.skipif(catalog is None, reason="robmpc.systems.catalog is not available")
@pytest.mark.parametrize(("name", "state"), _cases())
def test_converged_sqp_equals_slsqp_on_the_zoo(name, state) -> None:
    system, ocp = _problem(name)
    x0 = np.asarray(system.initial_states[state], dtype=float)
    ctrl = SuccessiveLinearizationMPC(ocp, "clarabel", preset="high")
    step = ctrl.step(x0)
    rep = step.info["sqp"]
    assert step.status is robmpc.Status.OPTIMAL and rep.converged, rep.message
    assert rep.iterations <= SQPSettings().max_iterations
    guess = {}
    if ocp.horizon * (ocp.nx + ocp.nu) > COLD_LIMIT:
        guess = {"X_guess": step.plan.states, "U_guess": step.plan.inputs}
    ref = solve_reference(ocp, x0, units=_units(system), **guess)
    assert ref.success and ref.max_defect < 1e-8 and ref.max_violation < 1e-8, ref.message
    assert abs(step.plan.cost - ref.cost) <= 1e-6 * max(abs(ref.cost), 1e-12), (
        step.plan.cost,
        ref.cost,
    )
