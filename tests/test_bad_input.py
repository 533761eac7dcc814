"""Bad input at the public entry points: a robmpc error that names the argument.

Gaps fixed by the audit (simulate / monte_carlo counts and plant, sweep func and grid) and a
sample of entry points that were already right, so that they stay right.
"""

from __future__ import annotations

import numpy as np
import pytest

import robmpc
from robmpc import MPC, OCP, QuadraticCost, TubeMPC
from robmpc.exceptions import (
    BackendNotFound,
    DimensionError,
    EstimationError,
    OptionError,
    SetError,
    ValidationError,
)
from robmpc.sets import Ellipsoid, Polytope
from robmpc.systems import double_integrator, oscillating_masses

SYS = double_integrator()


def _ocp(**kw: object) -> OCP:
    args: dict[str, object] = dict(
        model=SYS.model,
        horizon=10,
        cost=QuadraticCost(SYS.Q, SYS.R),
        state_set=SYS.state_set(),
        input_set=SYS.input_set(),
    )
    args.update(kw)
    return OCP(**args)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def mpc() -> MPC:
    return MPC(_ocp(), solver="daqp")


def _point(a: int) -> int:
    return a


# ----------------------------------------------------------------------------------------------
# Gaps fixed: simulate / monte_carlo


@pytest.mark.parametrize("steps", [-1, 2.5, "3", True])
def test_simulate_bad_steps(mpc: MPC, steps: object) -> None:
    with pytest.raises(ValidationError, match="steps"):
        robmpc.simulate(SYS.model, mpc, np.zeros(2), steps)  # type: ignore[arg-type]


def test_simulate_plant_not_a_model(mpc: MPC) -> None:
    # was AttributeError: 'str' object has no attribute 'nx'
    with pytest.raises(ValidationError, match="plant"):
        robmpc.simulate("plant", mpc, np.zeros(2), 3)


def test_monte_carlo_plant_not_a_model(mpc: MPC) -> None:
    with pytest.raises(ValidationError, match="plant"):
        robmpc.monte_carlo(object(), mpc, np.zeros(2), 3, runs=2)


@pytest.mark.parametrize("runs", [-1, 2.5, "2"])
def test_monte_carlo_bad_runs(mpc: MPC, runs: object) -> None:
    # runs=-1 was numpy's "negative dimensions are not allowed"; runs=2.5 ran 2 runs silently
    with pytest.raises(ValidationError, match="runs"):
        robmpc.monte_carlo(SYS.model, mpc, np.zeros(2), 3, runs=runs)  # type: ignore[arg-type]


@pytest.mark.parametrize("steps", [-3, 1.5])
def test_monte_carlo_bad_steps(mpc: MPC, steps: object) -> None:
    # steps=-3 was numpy's "negative dimensions are not allowed" from the sampler
    with pytest.raises(ValidationError, match="steps"):
        robmpc.monte_carlo(SYS.model, mpc, np.zeros(2), steps, runs=2)  # type: ignore[arg-type]


def test_monte_carlo_chunks_zero(mpc: MPC) -> None:
    # chunks=0 silently meant "the default"
    with pytest.raises(ValidationError, match="chunks"):
        robmpc.monte_carlo(SYS.model, mpc, np.zeros(2), 3, runs=2, chunks=0)


def test_monte_carlo_valid_counts_still_work(mpc: MPC) -> None:
    res = robmpc.monte_carlo(SYS.model, mpc, np.zeros(2), np.int64(3), runs=np.int64(2))
    assert res.runs == 2
    assert res.states.shape[:2] == (2, 4)


# ----------------------------------------------------------------------------------------------
# Gaps fixed: sweep


def test_sweep_func_not_callable() -> None:
    # was TypeError: 'int' object is not callable, from inside the process pool
    with pytest.raises(ValidationError, match="func"):
        robmpc.sweep(3, {"a": [1, 2]})  # type: ignore[arg-type]


def test_sweep_grid_not_a_grid() -> None:
    # was TypeError: 'int' object is not iterable
    with pytest.raises(ValidationError, match="grid"):
        robmpc.sweep(_point, 5)  # type: ignore[arg-type]
    with pytest.raises(ValidationError, match="grid"):
        robmpc.sweep(_point, "abc")  # type: ignore[arg-type]


def test_sweep_grid_points_not_mappings() -> None:
    with pytest.raises(ValidationError, match="grid points"):
        robmpc.studies.sweeps.grid_points([1, 2])  # type: ignore[list-item]


def test_sweep_grid_single_value_not_list() -> None:
    with pytest.raises(ValidationError, match=r"grid\['a'\]"):
        robmpc.sweep(_point, {"a": 3})  # type: ignore[dict-item]


# ----------------------------------------------------------------------------------------------
# Already fine: models, sets, costs, LQR


def test_models_and_weights() -> None:
    A, B = SYS.model.A, SYS.model.B
    with pytest.raises(DimensionError, match="A must be square"):
        robmpc.LinearModel(np.ones((2, 3)), B)
    with pytest.raises(DimensionError, match="B"):
        robmpc.LinearModel(A, np.ones((3, 1)))
    with pytest.raises(ValidationError, match="nx"):
        robmpc.NonlinearModel(lambda x, u: x, 2.5, 1)  # type: ignore[arg-type]
    with pytest.raises(DimensionError, match="Q"):
        robmpc.dlqr(A, B, np.eye(3), np.eye(1))
    with pytest.raises(ValidationError, match="R must be positive definite"):
        robmpc.dlqr(A, B, np.eye(2), -np.eye(1))
    with pytest.raises(ValidationError, match="Q must be positive semidefinite"):
        QuadraticCost(-np.eye(2), np.eye(1))
    with pytest.raises(DimensionError, match="P"):
        QuadraticCost(np.eye(2), np.eye(1), P=np.eye(3))


def test_sets() -> None:
    with pytest.raises(DimensionError, match="h"):
        Polytope(np.eye(2), np.ones(3))
    with pytest.raises(SetError, match="lb"):
        Polytope.box([1, 1], [0, 0])
    with pytest.raises(DimensionError, match="lb"):
        Polytope.box([0, 0], [1, 1, 1])
    with pytest.raises(ValidationError, match="shape must be positive definite"):
        Ellipsoid(np.zeros(2), -np.eye(2))
    with pytest.raises(ValidationError, match="radius"):
        Ellipsoid.ball(np.zeros(2), -1.0)
    with pytest.raises(DimensionError, match="W"):
        robmpc.mrpi_outer(SYS.model.A, Polytope.box([-1], [1]))
    with pytest.raises(ValidationError, match="A_cl"):
        robmpc.mrpi_outer(2 * np.eye(2), SYS.disturbance_set())


# ----------------------------------------------------------------------------------------------
# Already fine: OCP and controllers


@pytest.mark.parametrize("horizon", [0, -1, 2.5, "3", True])
def test_ocp_bad_horizon(horizon: object) -> None:
    with pytest.raises(ValidationError, match="horizon"):
        _ocp(horizon=horizon)


def test_ocp_wrong_dimensions() -> None:
    with pytest.raises(DimensionError, match="state_set"):
        _ocp(state_set=Polytope.box([-1] * 3, [1] * 3))
    with pytest.raises(DimensionError, match="input_set"):
        _ocp(input_set=Polytope.box([-1] * 2, [1] * 2))
    with pytest.raises(DimensionError, match="terminal_set"):
        _ocp(terminal_set=Polytope.box([-1] * 3, [1] * 3))
    with pytest.raises(DimensionError, match="state_reference"):
        _ocp(state_reference=np.zeros(3))
    with pytest.raises(DimensionError, match="state_reference"):
        _ocp(state_reference=np.zeros((5, 2)))
    with pytest.raises(DimensionError, match="input_reference"):
        _ocp(input_reference=np.zeros(2))
    with pytest.raises(SetError, match="state_set"):
        _ocp(state_set=[1, 2])


@pytest.mark.parametrize("cls", [MPC, robmpc.ConstraintTighteningMPC, TubeMPC])
def test_controller_options(cls: type) -> None:
    extra = () if cls is MPC else (SYS.disturbance_set(),)
    ocp = _ocp()
    with pytest.raises(BackendNotFound, match="nosuch"):
        cls(ocp, *extra, solver="nosuch")
    with pytest.raises(OptionError, match="solver"):
        cls(ocp, *extra, solver=3)
    with pytest.raises(OptionError, match="form"):
        cls(ocp, *extra, solver="daqp", form="weird")
    with pytest.raises(OptionError, match="on_failure"):
        cls(ocp, *extra, solver="daqp", on_failure="explode")
    if cls is not MPC:
        with pytest.raises(DimensionError, match="disturbance_set"):
            cls(ocp, Polytope.box([-1], [1]), solver="daqp")


def test_step_bad_state_and_reference(mpc: MPC) -> None:
    with pytest.raises(DimensionError, match="x must have length 2"):
        mpc.step(np.zeros(3))
    with pytest.raises(DimensionError, match="x contains NaN"):
        mpc.step(np.array([np.nan, 0.0]))
    with pytest.raises(DimensionError, match="x must be a numeric array"):
        mpc.step("ab")  # type: ignore[arg-type]
    with pytest.raises(DimensionError, match="state_reference"):
        mpc.step(np.zeros(2), state_reference=np.zeros(3))
    with pytest.raises(DimensionError, match="input_reference"):
        mpc.step(np.zeros(2), input_reference=np.zeros(3))


def test_simulate_shapes(mpc: MPC) -> None:
    with pytest.raises(DimensionError, match="x0"):
        robmpc.simulate(SYS.model, mpc, np.zeros(3), 3)
    with pytest.raises(DimensionError, match="disturbance"):
        robmpc.simulate(
            SYS.model,
            mpc,
            np.zeros(2),
            3,
            disturbance=robmpc.disturbances.UniformDisturbance(Polytope.box([-1] * 3, [1] * 3)),
        )
    with pytest.raises(OptionError, match="controller"):
        robmpc.simulate(SYS.model, "ctrl", np.zeros(2), 3)
    with pytest.raises(DimensionError, match="x0"):
        robmpc.monte_carlo(SYS.model, mpc, np.zeros(3), 3, runs=2)


# ----------------------------------------------------------------------------------------------
# Already fine: solver, estimation, regions


def test_solver_updates() -> None:
    qp = robmpc.QP(P=np.eye(2), q=np.zeros(2), A=np.eye(2), l=-np.ones(2), u=np.ones(2))
    with pytest.raises(BackendNotFound, match="nosuch"):
        robmpc.solve(qp, solver="nosuch")
    s = robmpc.Solver(qp, "daqp")
    with pytest.raises(DimensionError, match="q must have shape"):
        s.solve(q=np.zeros(3))
    with pytest.raises(DimensionError, match="l must have shape"):
        s.solve(l=np.zeros(3))
    with pytest.raises(DimensionError, match="u must have shape"):
        s.solve(u=np.zeros(1))
    with pytest.raises(OptionError, match="qq"):
        s.solve(qq=np.zeros(2))  # type: ignore[call-arg]


def test_estimation() -> None:
    E0 = Ellipsoid(np.zeros(2), np.eye(2))
    with pytest.raises(DimensionError, match="phi"):
        robmpc.obe_update(E0, [1.0, 0.0, 0.0], 0.5, 0.2)
    with pytest.raises(EstimationError, match="gamma"):
        robmpc.obe_update(E0, [1.0, 0.0], 0.5, -0.2)
    with pytest.raises(EstimationError, match="ellipsoid"):
        robmpc.obe_update("E", [1.0, 0.0], 0.5, 0.2)  # type: ignore[arg-type]
    with pytest.raises(EstimationError, match="noise_bound"):
        robmpc.SetMembershipEstimator(E0, -0.2)
    with pytest.raises(OptionError, match="criterion"):
        robmpc.SetMembershipEstimator(E0, 0.2, criterion="xyz")  # type: ignore[arg-type]
    est = robmpc.SetMembershipEstimator(E0, 0.2)
    with pytest.raises(DimensionError, match="y contains NaN"):
        est.update([1.0, 0.0], np.nan)


def test_feasible_region_needs_plane_above_2d() -> None:
    om = oscillating_masses()
    ctrl = MPC(
        OCP(om.model, 5, QuadraticCost(om.Q, om.R), om.state_set(), om.input_set()),
        solver="daqp",
    )
    with pytest.raises(DimensionError, match="plane"):
        robmpc.studies.feasible_region(ctrl)
    with pytest.raises(OptionError, match="method"):
        robmpc.studies.feasible_region(ctrl, method="xyz")  # type: ignore[arg-type]


# ----------------------------------------------------------------------------------------------
# Gaps fixed: wrong set types were a builtin TypeError; sweep fixed / max_workers; region bounds


def test_set_arguments_of_the_wrong_type() -> None:
    A_cl = 0.5 * np.eye(2)
    box = Polytope.box([-1, -1], [1, 1])
    with pytest.raises(SetError, match="W must be a Polytope"):
        robmpc.mrpi_outer(A_cl, np.ones(2))
    with pytest.raises(SetError, match="X must be a Polytope"):
        robmpc.sets.max_positively_invariant(A_cl, "X")
    with pytest.raises(SetError, match="X must be a Polytope"):
        robmpc.sets.max_robust_positively_invariant(A_cl, "X", box)
    with pytest.raises(SetError, match="other must be a Polytope"):
        box.intersect(3)  # type: ignore[arg-type]
    with pytest.raises(SetError, match="S must be a ConvexSet"):
        box.pontryagin_difference("S")  # type: ignore[arg-type]
    E = Ellipsoid.ball([0.0, 0.0], 1.0)
    with pytest.raises(SetError, match="other must be an Ellipsoid"):
        E.minkowski_sum_outer(box)  # type: ignore[arg-type]


def test_sweep_fixed_and_max_workers() -> None:
    # fixed=3 was TypeError: 'int' object is not iterable; max_workers=0 was the pool's ValueError
    with pytest.raises(ValidationError, match="fixed"):
        robmpc.sweep(_point, {"a": [1]}, fixed=3)  # type: ignore[arg-type]
    with pytest.raises(ValidationError, match="max_workers"):
        robmpc.sweep(_point, {"a": [1]}, max_workers=0)


def test_feasible_region_bounds_not_a_pair(mpc: MPC) -> None:
    # was ValueError: too many values to unpack (expected 2)
    with pytest.raises(DimensionError, match="bounds"):
        robmpc.studies.feasible_region(mpc, bounds=np.zeros(5))
    with pytest.raises(DimensionError, match="bounds"):
        robmpc.studies.feasible_region(mpc, bounds=3)


# ----------------------------------------------------------------------------------------------
# Gap fixed: an empty state/input/terminal set surfaced as the QP's "l must be <= u ... row 12"


_EMPTY_1D = Polytope(np.array([[1.0], [-1.0]]), np.array([-1.0, -1.0]))
_EMPTY_2D = Polytope(np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([-1.0, -1.0]))


@pytest.mark.parametrize(
    ("kw", "name"),
    [
        ({"state_set": _EMPTY_2D}, "state_set"),
        ({"input_set": _EMPTY_1D}, "input_set"),
        ({"terminal_set": _EMPTY_2D}, "terminal_set"),
    ],
)
@pytest.mark.parametrize("form", ["sparse", "condensed"])
def test_empty_constraint_set_named(kw: dict[str, Polytope], name: str, form: str) -> None:
    with pytest.raises(SetError, match=f"{name} is empty"):
        MPC(_ocp(**kw), solver="daqp", form=form)


def test_warm_start_must_be_bool() -> None:
    # warm_start="no" was accepted (a truthy string: warm starting stayed on)
    with pytest.raises(OptionError, match="warm_start"):
        MPC(_ocp(), solver="daqp", warm_start="no")  # type: ignore[arg-type]
    assert not MPC(_ocp(), solver="daqp", warm_start=np.bool_(False)).options.warm_start


def test_sweep_lambda_with_process_pool() -> None:
    # was AttributeError: Can't pickle local object '<lambda>', from inside multiprocessing
    with pytest.raises(ValidationError, match="pickled"):
        robmpc.sweep(lambda a: a, {"a": [1, 2]})
    df = robmpc.sweep(lambda a: 2 * a, {"a": [1, 2]}, executor="serial")
    assert list(df["value"]) == [2, 4]


def test_sqp_contraction_stop_must_be_bool() -> None:
    from robmpc.exceptions import OptionError

    with pytest.raises(OptionError, match="contraction_stop"):
        robmpc.SQPSettings(contraction_stop="yes")


def test_interval_f_must_be_callable() -> None:
    from robmpc.systems import cstr
    from robmpc.tubes.estimates import lipschitz_constant

    s = cstr(dt=0.1)
    with pytest.raises(robmpc.exceptions.ValidationError, match="interval_f must be a callable"):
        lipschitz_constant(
            s.model, [-0.5, -0.5], [0.5, 0.1], s.u_lb, s.u_ub, method="interval", interval_f=3
        )
