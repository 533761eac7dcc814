"""SafetyFilter on a nonlinear plant: the CSTR with the contraction tube (docs/theory.md §11.3).

The CSTR of docs/theory.md §4.5 in scaled units (T <= 351 K, 290 <= T_c <= 330 K), the plant
being the RK4 model plus a vertex of the disturbance box (the model the tube is designed for),
the contraction tube of Köhler et al. (2021) with N = 10.

Checked here:

- closed loop: no violation of the state or input set whatever the proposal (random inputs
  beyond U, a constant maximal coolant temperature, which drives T into its bound, a constant
  minimal one), the filter starting from states where its problem is feasible;
- the applied input is a local minimizer of the filter problem: an independent single-shooting
  statement of it (the nominal RK4 rollout, the design's margins and terminal set) solved by
  scipy's SLSQP from the filter's plan reaches no smaller distance and the same first input;
- where the proposal is safe it is applied unchanged (the terminal law near the target, and
  the minimal coolant temperature where SLSQP finds a plan that starts with it);
- the Lipschitz tube (N = 3, a small disturbance): no violation under the maximal input;
- the construction paths (tube=, design=, a ContractionTubeMPC) and their bad input.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

import robmpc
from robmpc.controllers import SafetyFilter
from robmpc.controllers.robust import ContractionTubeMPC, design_contraction_tube
from robmpc.controllers.sqp import SQPSettings
from robmpc.exceptions import OptionError, ValidationError
from robmpc.systems.cstr import cstr

REGION = ([-0.5, -0.5], [0.5, 0.1])
STARTS_PHYS = [(0.5, 347.0), (0.47, 349.0), (0.53, 350.0)]
SYSC = cstr(dt=0.1, T_bounds=(300.0, 351.0), w_bound=2e-3)
X_SET, U_SET = SYSC.state_set(), SYSC.input_set()
WV = np.asarray(SYSC.disturbance_set().vertices(), dtype=float)
U_LB, U_UB = float(SYSC.u_lb[0]), float(SYSC.u_ub[0])


def _ocp() -> robmpc.OCP:
    return robmpc.OCP(
        SYSC.model,
        10,
        robmpc.QuadraticCost(SYSC.Q, SYSC.R),
        state_set=X_SET,
        input_set=U_SET,
        state_reference=SYSC.x_ref,
        input_reference=SYSC.u_ref,
    )


@pytest.fixture(scope="module")
def sf() -> SafetyFilter:
    ocp = _ocp()
    design = design_contraction_tube(ocp, SYSC.disturbance_set(), region=REGION)
    return SafetyFilter(ocp, design=design)


@pytest.mark.filterwarnings("ignore::robmpc.exceptions.SolverFailureWarning")
def test_zero_violations_whatever_the_proposal(sf: SafetyFilter) -> None:
    # some SQP solves stop at their iteration limit (the minimal input drives the plant along
    # a curved part of the feasible set); the fallback (the shifted safe plan) covers them
    rng = np.random.default_rng(0)
    laws = {
        "random": lambda x: rng.uniform(U_LB - 2.0, U_UB + 2.0, size=1),
        "constant max": lambda x: np.array([U_UB]),
        "constant min": lambda x: np.array([U_LB]),
    }
    modified = steps = 0
    for law in laws.values():
        for p in STARTS_PHYS:
            sf.reset()
            x = SYSC.to_scaled_state(p)
            for _ in range(20):
                st = sf.step(x, proposal=law)
                steps += 1
                modified += st.info["modified"]
                assert U_SET.contains(st.u, tol=1e-9)
                x = SYSC.model.step(x, st.u, WV[rng.integers(len(WV))])
                assert X_SET.contains(x, tol=1e-9), (p, x)
    assert modified > steps // 4


def _rollout(sf: SafetyFilter, x: np.ndarray, V: np.ndarray) -> np.ndarray:
    Z = [np.asarray(x, dtype=float)]
    for v in V:
        Z.append(np.asarray(SYSC.model.step(Z[-1], np.atleast_1d(v)), dtype=float))
    return np.array(Z)


def _slsqp(sf: SafetyFilter, x: np.ndarray, u_L: np.ndarray, V0: np.ndarray):
    """The filter problem by single shooting: min (v_0 - u_L)^2 s.t. the tightened rows."""
    ocp, N = sf.ocp, sf.horizon
    F, f, G, g = ocp.F, ocp.f, ocp.G, ocp.g
    mX, mU = ocp.state_margins, ocp.input_margins

    def cons(V: np.ndarray) -> np.ndarray:
        Z = _rollout(sf, x, V)
        rows = [(f - mX[k]) - F @ Z[k] for k in range(1, N + 1)]
        rows += [(g - mU[k]) - G @ np.atleast_1d(V[k]) for k in range(N)]
        rows.append(ocp.hf - ocp.Hf @ Z[N])
        return np.concatenate(rows)

    res = minimize(
        lambda V: float((V[0] - u_L[0]) ** 2),
        V0,
        jac=lambda V: np.r_[2.0 * (V[0] - u_L[0]), np.zeros(N - 1)],
        constraints=[{"type": "ineq", "fun": cons}],
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 500},
    )
    return res, cons(res.x)


def test_first_input_is_a_local_minimizer(sf: SafetyFilter) -> None:
    rng = np.random.default_rng(3)
    checked = 0
    for p in STARTS_PHYS:
        x = SYSC.to_scaled_state(p)
        for u_L in rng.uniform(U_LB, U_UB, size=(3, 1)):
            sf.reset()
            st = sf.step(x, proposal=u_L)
            if st.fallback or st.plan is None:
                continue
            V = st.plan.inputs[:, 0]
            # the plan is feasible for the nonlinear rollout (to the SQP's tolerance)
            Z = _rollout(sf, x, V)
            np.testing.assert_allclose(Z, st.plan.states, atol=1e-6)
            res, c = _slsqp(sf, x, u_L, V)
            assert c.min() >= -1e-8
            d_filter = float((st.u[0] - u_L[0]) ** 2)
            assert res.fun >= d_filter - 1e-6
            np.testing.assert_allclose(res.x[0], st.u[0], atol=1e-6)
            checked += 1
    assert checked >= 6


def test_proposal_on_the_input_bound(sf: SafetyFilter) -> None:
    # T_c at its lower bound from two starts: SLSQP finds a feasible plan that starts with
    # it (distance 0), so the filter must apply it; from the first start it is unsafe
    u_L = np.array([U_LB])
    for p, safe in zip(STARTS_PHYS, (False, True, True)):
        x = SYSC.to_scaled_state(p)
        sf.reset()
        st = sf.step(x, proposal=u_L)
        assert not st.fallback and st.plan is not None
        res, c = _slsqp(sf, x, u_L, st.plan.inputs[:, 0])
        assert c.min() >= -1e-8
        assert (res.fun < 1e-12) == safe
        np.testing.assert_allclose(st.u, res.x[:1], atol=1e-6)
        assert st.info["modified"] != safe


def test_safe_proposal_is_applied_unchanged(sf: SafetyFilter) -> None:
    # the LQR terminal law near the target: its own plan is feasible, so u = u_L
    ocp = sf.ocp
    xr, ur, K = ocp.state_reference[-1], ocp.input_reference[-1], ocp.K_terminal
    rng = np.random.default_rng(4)
    for dx in rng.uniform(-0.01, 0.01, size=(8, 2)):
        x = xr + dx
        u_L = ur - K @ dx
        sf.reset()
        st = sf.step(x, proposal=u_L)
        assert not st.fallback
        np.testing.assert_allclose(st.u, u_L, atol=1e-6)
        assert not st.info["modified"]


def test_nonlinear_construction_paths_and_bad_input(sf: SafetyFilter) -> None:
    ocp = _ocp()
    W = SYSC.disturbance_set()
    with pytest.raises(OptionError, match="needs tube="):
        SafetyFilter(ocp, W)
    with pytest.raises(OptionError, match=r"unexpected keyword.*\['Z'\]"):
        SafetyFilter(ocp, W, tube="contraction", Z=1.0)
    with pytest.raises(OptionError, match="mode='sqp'"):
        SafetyFilter(ocp, design=sf.design, settings=SQPSettings(mode="rti"))
    with pytest.raises(OptionError, match="form='sparse'"):
        SafetyFilter(ocp, design=sf.design, settings=SQPSettings(form="condensed"))
    with pytest.raises(ValidationError, match="design must be"):
        SafetyFilter(ocp, design="contraction")
    with pytest.raises(ValidationError, match="pass no disturbance_set"):
        SafetyFilter(ocp, W, design=sf.design)
    # from a tube controller: the same design, the same answer
    ctrl = ContractionTubeMPC(ocp, design=sf.design)
    other = SafetyFilter(ctrl, proposal=lambda x: np.array([U_UB]))
    assert other.design is sf.design and other.tube == "contraction"
    x = SYSC.to_scaled_state(STARTS_PHYS[0])
    sf.reset()
    np.testing.assert_allclose(other(x), sf.step(x, proposal=[U_UB]).u, atol=1e-6)


def test_lipschitz_tube_closed_loop_and_other_backend() -> None:
    # the Lipschitz tube grows like L^k: a short horizon and a small disturbance (as in
    # tests/test_nonlinear_tubes.py); the maximal coolant temperature pushes T into its bound
    sysc = cstr(dt=0.1, T_bounds=(300.0, 351.0), w_bound=1e-4)
    ocp = robmpc.OCP(
        sysc.model,
        3,
        robmpc.QuadraticCost(sysc.Q, sysc.R),
        state_set=sysc.state_set(),
        input_set=sysc.input_set(),
        state_reference=sysc.x_ref,
        input_reference=sysc.u_ref,
    )
    W = sysc.disturbance_set()
    sf = SafetyFilter(
        ocp, W, tube="lipschitz", L=2.5, region=REGION, proposal=lambda x: np.array([U_UB])
    )
    assert sf.tube == "lipschitz" and sf.K is None
    V = np.asarray(W.vertices(), dtype=float)
    rng = np.random.default_rng(5)
    for p in STARTS_PHYS:
        sf.reset()
        x = sysc.to_scaled_state(p)
        for _ in range(20):
            st = sf.step(x)
            assert st.info["modified"]
            x = sysc.model.step(x, st.u, V[rng.integers(len(V))])
            assert sysc.state_set().contains(x, tol=1e-9)
    assert sf.n_fallbacks == 0
    x = sysc.to_scaled_state(STARTS_PHYS[0])
    other = sf.with_options(solver="osqp", preset="high")
    sf.reset()
    np.testing.assert_allclose(other(x), sf(x), atol=1e-5)
