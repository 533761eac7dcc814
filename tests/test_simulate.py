"""Closed-loop simulation, Monte Carlo and disturbance samplers.

Oracles: hand-written recursions, exact set memberships, seeded reproducibility, and exact
tracking of a reachable reference.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import matplotlib
import numpy as np
import pytest

import robmpc
from robmpc import MPC, OCP, QuadraticCost, VertexDisturbance
from robmpc.disturbances import FixedDisturbance, UniformDisturbance, ZeroDisturbance
from robmpc.exceptions import DimensionError, OptionError, ValidationError
from robmpc.models import LinearModel
from robmpc.sets import Polytope
from robmpc.systems import double_integrator

matplotlib.use("Agg")
SYS = double_integrator()
A, B = SYS.model.A, SYS.model.B


def test_uniform_box_exact() -> None:
    W = Polytope.box([-1.0, 0.0], [1.0, 2.0])
    s = UniformDisturbance(W)
    assert s.is_box
    w = s.sample(np.random.default_rng(0), (4000,))
    assert w.shape == (4000, 2)
    assert np.all(W.contains(w))
    np.testing.assert_allclose(w.mean(axis=0), [0.0, 1.0], atol=0.05)
    np.testing.assert_allclose(w.var(axis=0), [1 / 3, 1 / 3], atol=0.03)  # (b-a)^2/12


def test_uniform_polytope_rejection() -> None:
    T = Polytope.from_vertices(np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]))
    s = UniformDisturbance(T)
    assert not s.is_box
    w = s.sample(np.random.default_rng(1), (50, 40))
    assert w.shape == (50, 40, 2)
    assert np.all(T.contains(w.reshape(-1, 2), tol=1e-12))
    # uniform on the triangle: mean = centroid (1/3, 1/3)
    np.testing.assert_allclose(w.reshape(-1, 2).mean(axis=0), [1 / 3, 1 / 3], atol=0.02)


def test_vertex_and_fixed_and_zero() -> None:
    W = SYS.disturbance_set()
    v = VertexDisturbance(W)
    w = v.sample(np.random.default_rng(2), (1000,))
    np.testing.assert_allclose(np.abs(w), 0.1)
    assert len({tuple(r) for r in w}) == 4
    a = v.sample(np.random.default_rng(5), (3, 7))
    b = v.sample(np.random.default_rng(5), (3, 7))
    np.testing.assert_array_equal(a, b)  # seeded
    seq = np.arange(10.0).reshape(5, 2)
    f = FixedDisturbance(seq)
    np.testing.assert_array_equal(f.sample(None, (2, 5))[1], seq)
    with pytest.raises(DimensionError):
        f.sample(None, (6,))
    assert np.all(ZeroDisturbance(3).sample(None, (2, 4)) == 0)
    with pytest.raises(ValidationError, match="Generator"):
        v.sample(np.random.RandomState(0), 3)  # type: ignore[arg-type]


def test_simulate_feedback_law_matches_recursion() -> None:
    K, _, _ = robmpc.dlqr(A, B, SYS.Q, SYS.R)
    W = SYS.disturbance_set()
    tr = robmpc.simulate(
        SYS.model, lambda x: -K @ x, SYS.x0, 12, UniformDisturbance(W), np.random.default_rng(4)
    )
    w = UniformDisturbance(W).sample(np.random.default_rng(4), (12,))
    np.testing.assert_array_equal(tr.disturbances, w)
    x = SYS.x0.copy()
    for t in range(12):
        u = -K @ x
        np.testing.assert_allclose(tr.inputs[t], u)
        x = A @ x + B @ u + w[t]
        np.testing.assert_allclose(tr.states[t + 1], x, atol=1e-12)
    assert tr.states.shape == (13, 2) and tr.inputs.shape == (12, 1)
    # violations against hand computation
    X, U = SYS.state_set(), SYS.input_set()
    v = tr.violations(X, U)
    man_u = np.maximum(np.abs(tr.inputs[:, 0]) - 1.0, 0.0)
    np.testing.assert_allclose(v.input, man_u)
    assert v.n_input == int(np.sum(man_u > 1e-9))
    man_x = np.maximum.reduce([tr.states[:, 1] - 2, np.abs(tr.states[:, 0]) - 10, np.zeros(13)])
    np.testing.assert_allclose(v.state, man_x)
    J = sum(x @ SYS.Q @ x for x in tr.states[:-1]) + sum(u @ SYS.R @ u for u in tr.inputs)
    assert tr.closed_loop_cost(SYS.Q, SYS.R) == pytest.approx(J)


def test_trajectory_of_controller_and_pandas_plot() -> None:
    ocp = OCP(SYS.model, 9, QuadraticCost(SYS.Q, SYS.R), SYS.state_set(), SYS.input_set())
    ctrl = MPC(ocp, solver="daqp")
    tr = robmpc.simulate(SYS.model, ctrl, SYS.x0, 10, keep_plans=True)
    assert tr.all_feasible and tr.n_fallbacks == 0
    assert np.all(tr.wall_times > 0) and np.all(tr.wall_times >= np.nan_to_num(tr.solve_times))
    np.testing.assert_allclose(tr.nominal_states, tr.states[:-1], atol=1e-9)  # z0 = x
    assert len(tr.plans) == 10
    assert tr.closed_loop_cost() == pytest.approx(tr.closed_loop_cost(SYS.Q, SYS.R))
    df = tr.to_pandas()
    assert list(df.columns[:5]) == ["time", "x0", "x1", "u0", "w0"]
    assert len(df) == 10 and set(df["status"]) == {"optimal"}
    axes = tr.plot(state_set=SYS.state_set())
    assert len(axes) == 3


def test_closed_loop_tracks_time_varying_reference() -> None:
    """A reachable reference, started on it, is followed exactly in closed loop."""
    N, T = 8, 15
    us = 0.4 * np.sin(0.5 * np.arange(T + N))[:, None]
    xs = np.zeros((T + N + 1, 2))
    xs[0] = [0.5, 0.0]
    for k in range(T + N):
        xs[k + 1] = A @ xs[k] + B @ us[k]
    X = Polytope.box([-50.0, -5.0], [50.0, 5.0])
    assert np.all(X.contains(xs))
    ocp = OCP(SYS.model, N, QuadraticCost(SYS.Q, SYS.R), X, SYS.input_set())
    ctrl = MPC(ocp, solver="daqp")
    tr = robmpc.simulate(SYS.model, ctrl, xs[0], T, state_reference=xs, input_reference=us)
    np.testing.assert_allclose(tr.states, xs[: T + 1], atol=1e-7)
    np.testing.assert_allclose(tr.inputs, us[:T], atol=1e-7)
    # a callable reference gives the same
    tr2 = robmpc.simulate(
        SYS.model,
        ctrl,
        xs[0],
        T,
        state_reference=lambda t: xs[t : t + N + 1],
        input_reference=lambda t: us[t : t + N],
    )
    np.testing.assert_allclose(tr2.states, tr.states, atol=1e-9)


def _factory() -> MPC:
    ocp = OCP(SYS.model, 9, QuadraticCost(SYS.Q, SYS.R), SYS.state_set(), SYS.input_set())
    return MPC(ocp, solver="daqp")


def test_monte_carlo_shapes_and_executor_equivalence() -> None:
    rng = np.random.default_rng(0)
    x0s = np.column_stack([rng.uniform(-3, 3, 12), rng.uniform(-1, 1, 12)])
    W = SYS.disturbance_set()
    seq = robmpc.monte_carlo(
        SYS.model,
        _factory(),
        x0s,
        8,
        disturbance=VertexDisturbance(W),
        rng=np.random.default_rng(7),
    )
    assert seq.states.shape == (12, 9, 2) and seq.inputs.shape == (12, 8, 1)
    assert seq.disturbances.shape == (12, 8, 2) and seq.statuses.shape == (12, 8)
    np.testing.assert_array_equal(seq.states[:, 0], x0s)
    with ThreadPoolExecutor(max_workers=2) as ex:
        par = robmpc.monte_carlo(
            SYS.model,
            _factory,
            x0s,
            8,
            disturbance=VertexDisturbance(W),
            rng=np.random.default_rng(7),
            executor=ex,
            chunks=3,
        )
    np.testing.assert_allclose(par.states, seq.states, atol=1e-9)
    np.testing.assert_array_equal(par.disturbances, seq.disturbances)
    # run 3 alone reproduces row 3
    tr = seq.trajectory(3)
    again = robmpc.simulate(SYS.model, _factory(), x0s[3], 8, tr.disturbances)
    np.testing.assert_allclose(again.states, tr.states, atol=1e-9)
    v = seq.violations(SYS.state_set(), SYS.input_set())
    assert v.state.shape == (12, 9) and v.input.shape == (12, 8)
    with pytest.raises(OptionError, match="factory"):
        with ThreadPoolExecutor(max_workers=1) as ex:
            robmpc.monte_carlo(SYS.model, _factory(), x0s, 3, executor=ex)


def test_simulate_errors() -> None:
    m = LinearModel(A, B)
    with pytest.raises(DimensionError, match="x0"):
        robmpc.simulate(m, lambda x: np.zeros(1), [1.0, 2.0, 3.0], 3)
    with pytest.raises(DimensionError, match="dimension"):
        robmpc.simulate(m, lambda x: np.zeros(1), [1.0, 2.0], 3, ZeroDisturbance(3))
    with pytest.raises(OptionError, match="UniformDisturbance"):
        robmpc.simulate(m, lambda x: np.zeros(1), [1.0, 2.0], 3, SYS.disturbance_set())
    with pytest.raises(ValidationError, match="steps"):
        robmpc.simulate(m, lambda x: np.zeros(1), [1.0, 2.0], -1)


def test_monte_carlo_vectorized_feedback_law() -> None:
    K, _, _ = robmpc.dlqr(A, B, SYS.Q, SYS.R)
    x0s = np.random.default_rng(1).uniform(-1, 1, (50, 2))
    W = UniformDisturbance(SYS.disturbance_set())
    vec = robmpc.monte_carlo(
        SYS.model,
        lambda X: -X @ K.T,
        x0s,
        10,
        disturbance=W,
        rng=np.random.default_rng(3),
        vectorized=True,
    )
    loop = robmpc.monte_carlo(
        SYS.model, lambda x: -K @ x, x0s, 10, disturbance=W, rng=np.random.default_rng(3)
    )
    np.testing.assert_allclose(vec.states, loop.states, atol=1e-12)
    np.testing.assert_allclose(vec.inputs, loop.inputs, atol=1e-12)
    with pytest.raises(OptionError, match="batched"):
        robmpc.monte_carlo(SYS.model, _factory(), x0s, 2, vectorized=True)
