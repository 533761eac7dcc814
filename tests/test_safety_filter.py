"""SafetyFilter on linear plants (Wabersich & Zeilinger 2018, 2021; docs/theory.md §11).

The double integrator of Mayne, Seron, Raković (2005) (docs/theory.md §2.3): x2 <= 2,
|x1| <= 10, |u| <= 1, ||w||_inf <= 0.1, N = 9, both linear tubes.

Checked here:

(a) closed loop under vertex disturbances (random vertices, and the vertex that pushes at the
    most active state row): no violation of X or U and no fallback (the filter problem is
    recursively feasible) whatever the proposal: random inputs far outside U, the input that
    drives the state straight through the nearest state bound, a constant maximal input;
(b) the applied input is the minimizer of the filter problem: an independent cvxpy statement
    of the same problem (the tube's sets, margins recomputed from the vertices of W for the
    reachable-set tube) solved by PIQP agrees to 1e-6 at sampled states, the proposal is
    applied unchanged where the minimizer is the proposal (mild LQR proposals deep inside the
    feasible set) and modified where it is not;
(c) bad input raises robmpc errors that name the argument;
(d) when every solve fails the filter applies the shifted plan with tube feedback, and the
    closed loop stays in the constraints.
"""

from __future__ import annotations

import weakref
from types import SimpleNamespace

import numpy as np
import pytest

from robmpc import OCP, ConstraintTighteningMPC, QuadraticCost, TubeMPC
from robmpc.controllers import ControllerOptions, SafetyFilter
from robmpc.exceptions import DimensionError, OptionError, ValidationError
from robmpc.lqr import dlqr
from robmpc.status import Status
from robmpc.systems import double_integrator

SYS = double_integrator()
A, B = SYS.model.A, SYS.model.B
F, f = SYS.state_constraints
G, g = SYS.input_constraints
W = SYS.disturbance_set()
WV = np.array(W.vertices(), dtype=float)
K_LQR = dlqr(A, B, SYS.Q, SYS.R)[0]
TOL = 1e-7  # constraint tolerance of the closed-loop checks (solver accuracy)


def _ocp() -> OCP:
    return OCP(
        SYS.model, SYS.horizon, QuadraticCost(SYS.Q, SYS.R), SYS.state_set(), SYS.input_set()
    )


@pytest.fixture(scope="module", params=["rigid", "tightening"])
def sf(request: pytest.FixtureRequest) -> SafetyFilter:
    return SafetyFilter(_ocp(), W, tube=request.param, preset="high")


# -- proposals ---------------------------------------------------------------------------------
def _through_the_bound(x: np.ndarray) -> np.ndarray:
    """The input that puts the next state 50 % beyond the most active state row."""
    j = int(np.argmax((F @ x) / f))
    Fb = float(F[j] @ B[:, 0])
    if abs(Fb) < 1e-12:  # position rows: push the velocity towards the row instead
        return np.array([10.0 * np.sign(F[j] @ A @ np.array([0.0, 1.0]) or 1.0)])
    return np.array([(1.5 * f[j] - F[j] @ A @ x) / Fb])


def _worst_vertex(x: np.ndarray) -> np.ndarray:
    j = int(np.argmax((F @ x) / f))
    return WV[int(np.argmax(WV @ F[j]))]


def _closed_loop(sf: SafetyFilter, law, x0, steps, rng, adversarial_w: bool):
    sf.reset()
    x = np.array(x0, dtype=float)
    worst_x = worst_u = -np.inf
    modified = 0
    for _ in range(steps):
        st = sf.step(x, proposal=law)
        assert not st.fallback, st.info
        assert st.info["proposal"].shape == (1,)
        modified += st.info["modified"]
        worst_u = max(worst_u, float(np.max(G @ st.u - g)))
        w = _worst_vertex(x) if adversarial_w else WV[rng.integers(len(WV))]
        x = A @ x + B @ st.u + w
        worst_x = max(worst_x, float(np.max(F @ x - f)))
    return worst_x, worst_u, modified


def test_zero_violations_whatever_the_proposal(sf: SafetyFilter) -> None:
    rng = np.random.default_rng(0)
    laws = {
        "random": lambda x: rng.uniform(-5.0, 5.0, size=1),
        "through the bound": _through_the_bound,
        "constant max": lambda x: np.array([1.0]),
        "constant min": lambda x: np.array([-1.0]),
    }
    starts = [SYS.x0, (0.0, 0.0), (8.0, -1.0), (-3.0, 1.5)]
    total_modified = 0
    for name, law in laws.items():
        for x0 in starts:
            for adversarial in (False, True):
                wx, wu, mod = _closed_loop(sf, law, x0, 25, rng, adversarial)
                assert wx <= TOL, (name, x0, wx)
                assert wu <= TOL, (name, x0, wu)
                total_modified += mod
    # the proposals above are unsafe most of the time: the filter did act
    assert total_modified > 100
    assert sf.n_fallbacks == 0


def test_callable_proposal_and_feedback_law_interface(sf: SafetyFilter) -> None:
    law = lambda x: -K_LQR @ x  # noqa: E731
    other = SafetyFilter(sf.tube_controller, proposal=law, preset="high")
    x = np.array([0.3, -0.2])
    u = other(x)  # Controller.__call__ uses the law given at construction
    np.testing.assert_allclose(u, sf.step(x, proposal=law).u, atol=1e-7)
    assert other.tube == sf.tube and other.K is not None


class _FailingSolver:
    """Stands in for the filter's solver: every solve stops at its iteration limit."""

    name = "failing"

    def solve(self, **_: object) -> SimpleNamespace:
        return SimpleNamespace(
            status=Status.MAX_ITER, x=None, iterations=0, wall_time=0.0, solve_time=0.0
        )


@pytest.mark.filterwarnings("ignore::robmpc.exceptions.SolverFailureWarning")
def test_fallback_is_the_shifted_safe_plan(sf: SafetyFilter) -> None:
    # after one solved step every solve fails: the filter keeps applying the shifted plan with
    # tube feedback, which stays feasible for every disturbance (docs/theory.md §11.2)
    clone = sf.with_options(preset="high")
    assert isinstance(clone, SafetyFilter)
    rng = np.random.default_rng(6)
    x = np.array([-3.0, 1.5])
    st = clone.step(x, proposal=[1.0])
    assert not st.fallback and st.plan is not None
    plan = st.plan
    clone.solver = _FailingSolver()  # type: ignore[assignment]
    for k in range(25):
        x = A @ x + B @ st.u + WV[rng.integers(len(WV))]
        assert np.all(F @ x <= f + TOL)
        st = clone.step(x, proposal=[1.0])
        assert st.fallback and st.info["fallback"] == "shifted_plan" and st.info["modified"]
        assert st.plan is not None and st.plan.shifted == k + 1
        expected = clone.shift_plan(plan)
        np.testing.assert_allclose(st.plan.states, expected.states, atol=1e-12)
        u = expected.inputs[0] - sf.K @ (x - expected.states[0])
        np.testing.assert_allclose(st.u, np.clip(u, -1.0, 1.0), atol=1e-12)
        assert np.all(G @ st.u <= g + TOL)
        plan = st.plan


# -- the minimizer, by an independent formulation -------------------------------------------------
def _reachable_margins(rows: np.ndarray, A_K: np.ndarray, M: np.ndarray, N: int) -> np.ndarray:
    """sum_{i<k} h_W((M A_K^i)^T r) for each row r, k = 0..N (support by the vertices of W)."""
    out = np.zeros((N + 1, rows.shape[0]))
    P = np.eye(A_K.shape[0])
    for k in range(1, N + 1):
        out[k] = out[k - 1] + np.max((rows @ M @ P) @ WV.T, axis=1)
        P = A_K @ P
    return out


# keyed by the filter itself (an id could be reused by the next module-scoped fixture)
_CVXPY: weakref.WeakKeyDictionary[SafetyFilter, tuple] = weakref.WeakKeyDictionary()


def _cvxpy_filter(sf: SafetyFilter, x: np.ndarray, u_L: np.ndarray):
    """The filter problem stated from the tube's sets, solved by cvxpy + PIQP (or None)."""
    cp = pytest.importorskip("cvxpy")
    if sf not in _CVXPY:
        ctrl, N, K = sf.tube_controller, sf.horizon, sf.K
        assert K is not None
        xp, up = cp.Parameter(2), cp.Parameter(1)
        z = cp.Variable((N + 1, 2))
        v = cp.Variable((N, 1))
        cons = [z[k + 1] == A @ z[k] + B @ v[k] for k in range(N)]
        Hf, hf = ctrl.terminal_set.H, ctrl.terminal_set.h
        cons.append(Hf @ z[N] <= hf)
        if sf.tube == "rigid":
            Z = ctrl.Z_polytope
            Xt, Ut = ctrl.tightened_state_set, ctrl.tightened_input_set
            cons.append(Z.H @ (xp - z[0]) <= Z.h)
            cons += [Xt.H @ z[k] <= Xt.h for k in range(N + 1)]
            cons += [Ut.H @ v[k] <= Ut.h for k in range(N)]
            u0 = v[0] - K @ (xp - z[0])
        else:
            A_K = A - B @ K
            mu = _reachable_margins(F, A_K, np.eye(2), N)
            nu = _reachable_margins(G, A_K, -K, N)
            cons.append(z[0] == xp)
            cons += [F @ z[k] <= f - mu[k] for k in range(1, N + 1)]
            cons += [G @ v[k] <= g - nu[k] for k in range(N)]
            u0 = v[0]
        prob = cp.Problem(cp.Minimize(cp.sum_squares(u0 - up)), cons)
        _CVXPY[sf] = (prob, xp, up, u0)
    prob, xp, up, u0 = _CVXPY[sf]
    xp.value, up.value = x, u_L
    prob.solve(solver="PIQP", eps_abs=1e-11, eps_rel=1e-11)
    if prob.status != "optimal":
        return None
    return np.asarray(u0.value, dtype=float).reshape(1)


def test_applied_input_is_the_minimizer_and_the_proposal_where_safe(sf: SafetyFilter) -> None:
    rng = np.random.default_rng(1)
    unchanged = modified = 0
    for _ in range(40):
        x = rng.uniform([-9.0, -3.0], [9.0, 2.0])
        for u_L in (-K_LQR @ x, rng.uniform(-3.0, 3.0, size=1)):
            ref = _cvxpy_filter(sf, x, u_L)
            sf.reset()
            st = sf.step(x, proposal=u_L)
            if ref is None:  # outside the feasible set of the tube problem
                assert st.fallback
                continue
            assert not st.fallback
            np.testing.assert_allclose(st.u, ref, atol=1e-6)
            if np.max(np.abs(ref - u_L)) < 1e-8:  # the proposal is safe
                np.testing.assert_allclose(st.u, u_L, atol=1e-6)
                assert not st.info["modified"]
                unchanged += 1
            elif np.max(np.abs(ref - u_L)) > 1e-4:
                assert st.info["modified"]
                assert st.info["proposal_distance"] == pytest.approx(
                    float(np.linalg.norm(ref - u_L)), abs=1e-6
                )
                modified += 1
    assert unchanged >= 15 and modified >= 15, (unchanged, modified)


def test_mild_proposal_deep_inside_is_applied_exactly(sf: SafetyFilter) -> None:
    # LQR inputs in a small box around the origin (inside the terminal set of either tube:
    # the LQR plan from x is feasible there), also along a closed loop
    rng = np.random.default_rng(2)
    Xf = sf.tube_controller.terminal_set
    for x in rng.uniform([-0.5, -0.3], [0.5, 0.3], size=(25, 2)):
        assert Xf.contains(x)
        st = sf.step(x, proposal=-K_LQR @ x)
        np.testing.assert_allclose(st.u, -K_LQR @ x, atol=1e-6)
        assert not st.info["modified"] and not st.fallback


def test_backends_agree(sf: SafetyFilter) -> None:
    x, u_L = np.array([5.0, 1.5]), np.array([1.0])
    ref = _cvxpy_filter(sf, x, u_L)
    assert ref is not None and abs(ref[0] - 1.0) > 1e-2  # unsafe: modified
    for solver, form in [("osqp", "sparse"), ("daqp", "condensed"), ("clarabel", "condensed")]:
        other = sf.with_options(solver=solver, form=form, preset="high")
        assert isinstance(other, SafetyFilter)
        np.testing.assert_allclose(other.step(x, proposal=u_L).u, ref, atol=1e-5)


# -- bad input -----------------------------------------------------------------------------------
def test_bad_input_names_the_argument() -> None:
    ocp = _ocp()
    with pytest.raises(ValidationError, match="proposal must be a callable"):
        SafetyFilter(ocp, W, proposal=np.array([1.0]))  # type: ignore[arg-type]
    good = SafetyFilter(ocp, W, proposal=lambda x: np.zeros(2))
    with pytest.raises(DimensionError, match=r"proposal\(x\).*shape \(1,\)"):
        good.step([0.0, 0.0])
    with pytest.raises(DimensionError, match=r"proposal must be an input vector"):
        good.step([0.0, 0.0], proposal=[1.0, 2.0])
    with pytest.raises(ValidationError, match=r"proposal.*finite"):
        good.step([0.0, 0.0], proposal=[np.nan])
    with pytest.raises(ValidationError, match=r"proposal.*numeric"):
        good.step([0.0, 0.0], proposal="fast")
    with pytest.raises(ValidationError, match="proposal law raised"):
        good.step([0.0, 0.0], proposal=lambda x: 1.0 / 0.0)
    bare = SafetyFilter(ocp, W)
    with pytest.raises(ValidationError, match="proposal: no proposal"):
        bare.step([0.0, 0.0])
    with pytest.raises(ValidationError, match="no references"):
        bare.step([0.0, 0.0], proposal=[0.0], state_reference=[0.0, 0.0])
    with pytest.raises(DimensionError, match="weight"):
        SafetyFilter(ocp, W, weight=np.eye(2))
    with pytest.raises(ValidationError, match="weight"):
        SafetyFilter(ocp, W, weight=[[-1.0]])
    with pytest.raises(OptionError, match="tube must be one of"):
        SafetyFilter(ocp, W, tube="ellipsoid")
    with pytest.raises(OptionError, match=r"unexpected keyword.*\['Z'\]"):
        SafetyFilter(ocp, W, tube="tightening", Z=W)
    with pytest.raises(ValidationError, match=r"problem must be a robmpc\.OCP"):
        SafetyFilter("ocp", W)
    with pytest.raises(ValidationError, match="disturbance_set"):
        SafetyFilter(ocp)
    with pytest.raises(ValidationError, match="pass no disturbance_set"):
        SafetyFilter(TubeMPC(ocp, W), W)
    with pytest.raises(ValidationError, match="soft_state"):
        SafetyFilter(ConstraintTighteningMPC(ocp.replace(soft_state=True), W))
    with pytest.raises(ValidationError, match="modification_tol"):
        SafetyFilter(ocp, W, modification_tol=-1.0)
    with pytest.raises(OptionError):
        SafetyFilter(ocp, W, options=ControllerOptions(form="diagonal"))
