"""The offline designs of the robust SL-MPCs (robmpc.controllers.robust): frozen objects that
the constructors compute by default or accept precomputed, with the same controller."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

import robmpc
from robmpc.controllers.base import ControllerOptions
from robmpc.controllers.robust import (
    ContractionTubeDesign,
    ContractionTubeMPC,
    LipschitzTubeDesign,
    LipschitzTubeMPC,
    MetricDesign,
    RobustSLDesign,
    RobustSLMPC,
    RobustSLSettings,
    TerminalDesign,
    design_contraction_tube,
    design_lipschitz_tube,
    design_metric,
    design_robust_sl,
)
from robmpc.controllers.robust.common import region_box
from robmpc.exceptions import OptionError, ValidationError
from robmpc.ocp import OCP
from robmpc.systems.cstr import cstr

REGION = ([-0.5, -0.5], [0.5, 0.1])


def _setup(w_bound: float = 1e-4, N: int = 3):
    sysc = cstr(dt=0.1, T_bounds=(300.0, 351.0), w_bound=w_bound)
    ocp = OCP(
        sysc.model,
        N,
        robmpc.QuadraticCost(sysc.Q, sysc.R),
        state_set=sysc.state_set(),
        input_set=sysc.input_set(),
        state_reference=sysc.x_ref,
        input_reference=sysc.u_ref,
    )
    return sysc, ocp


def _same_steps(a, b, sysc, steps: int = 3) -> None:
    x = sysc.to_scaled_state((0.47, 347.0))
    for _ in range(steps):
        sa, sb = a.step(x), b.step(x)
        assert sa.status == sb.status
        np.testing.assert_array_equal(sa.u, sb.u)
        x = sysc.model.step(x, sa.u)


def test_lipschitz_design_is_frozen_and_reused() -> None:
    sysc, ocp = _setup()
    W = sysc.disturbance_set()
    d = design_lipschitz_tube(ocp, W, region=REGION, K="lqr", norm="lqr")
    assert isinstance(d, LipschitzTubeDesign) and isinstance(d.terminal, TerminalDesign)
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.L = 1.0  # type: ignore[misc]
    # r_k = mu (L^k - 1)/(L - 1) in the margins of the tightened OCP
    np.testing.assert_array_equal(d.tightened_ocp.state_margins, d.state_margins)
    np.testing.assert_array_equal(d.state_margins[-1], d.state_margins[-2])
    built = LipschitzTubeMPC(ocp, W, region=REGION, K="lqr", norm="lqr")
    given = LipschitzTubeMPC(ocp, design=d)
    assert given.design is d and given.L == built.L and given.mu == built.mu
    assert given.K is d.K and given.nominal_ocp is ocp and given.ocp is d.tightened_ocp
    np.testing.assert_array_equal(given.ocp.state_margins, built.ocp.state_margins)
    _same_steps(built, given, sysc)


def test_contraction_design_is_reused() -> None:
    sysc, ocp = _setup()
    W = sysc.disturbance_set()
    d = design_contraction_tube(ocp, W, region=REGION)
    assert isinstance(d, ContractionTubeDesign) and isinstance(d.metric, MetricDesign)
    assert 0.0 < d.rho < 1.0 and d.w_bar == d.metric.w_bar
    built = ContractionTubeMPC(ocp, W, region=REGION)
    given = ContractionTubeMPC(ocp, design=d)
    assert given.metric_method == built.metric_method and given.rho == built.rho
    np.testing.assert_array_equal(given.K, built.K)
    np.testing.assert_array_equal(given.ocp.state_margins, built.ocp.state_margins)
    _same_steps(built, given, sysc)


def test_metric_design_is_shared_by_contraction_and_robust_sl() -> None:
    sysc, ocp = _setup(2e-3, 20)
    W = sysc.disturbance_set()
    box = region_box(REGION, 2)
    md = design_metric(ocp, W, box, rho=0.9, rng=np.random.default_rng(0))
    rs = RobustSLSettings(error_model="nominal")
    d = design_robust_sl(ocp, W, region=REGION, rho=0.9, robust_settings=rs)
    assert isinstance(d, RobustSLDesign)
    np.testing.assert_array_equal(d.metric.P, md.P)
    assert d.w_bar == md.w_bar and d.c_xi == 0.0 and d.s_bar > d.s_nominal[-1]
    built = RobustSLMPC(ocp, W, region=REGION, rho=0.9, robust_settings=rs)
    given = RobustSLMPC(ocp, design=d)
    assert given.options.solver == "clarabel" and given.socp is not d.socp.program
    _same_steps(built, given, sysc, steps=2)


def test_design_with_design_keywords_is_refused() -> None:
    sysc, ocp = _setup()
    d = design_lipschitz_tube(ocp, sysc.disturbance_set(), L=2.5, region=REGION)
    with pytest.raises(ValidationError, match="design keyword"):
        LipschitzTubeMPC(ocp, design=d, L=3.0)
    with pytest.raises(ValidationError, match="LipschitzTubeDesign"):
        LipschitzTubeMPC(ocp, design=object())
    with pytest.raises(ValidationError, match="disturbance_set"):
        LipschitzTubeMPC(ocp, L=2.5, region=REGION)


def test_options_and_deprecated_solver_keywords() -> None:
    sysc, ocp = _setup()
    W = sysc.disturbance_set()
    ctrl = LipschitzTubeMPC(
        ocp, W, L=2.5, region=REGION, options=ControllerOptions(eps_abs=1e-8), preset="high"
    )
    assert ctrl.options.eps_abs == 1e-8 and ctrl.options.preset == "high"
    with pytest.warns(DeprecationWarning, match="eps_abs"):
        old = LipschitzTubeMPC(ocp, W, L=2.5, region=REGION, eps_abs=1e-8)
    assert old.options.eps_abs == 1e-8
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        LipschitzTubeMPC(ocp, W, "clarabel", L=2.5, region=REGION, on_failure="raise")
    with pytest.raises(OptionError):
        LipschitzTubeMPC(ocp, W, L=2.5, region=REGION, options="fast")  # type: ignore[arg-type]
