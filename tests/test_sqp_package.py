"""robmpc.controllers.sqp: the package's public names, the old module paths, the options."""

from __future__ import annotations

import importlib
import sys
import warnings

import numpy as np
import pytest

import robmpc
from robmpc.controllers import sqp
from robmpc.controllers.base import ControllerOptions
from robmpc.controllers.sqp import SQPSettings, SuccessiveLinearizationMPC
from robmpc.exceptions import OptionError
from robmpc.systems.cstr import cstr


def _fresh_import(name: str):
    sys.modules.pop(name, None)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        mod = importlib.import_module(name)
    return mod, caught


@pytest.mark.parametrize(
    ("old", "new", "names"),
    [
        ("robmpc.scaling", sqp.scaling, ["VariableScaling", "box_half_widths", "variable_scaling"]),
        (
            "robmpc.controllers.sqp_globalization",
            sqp.globalization,
            ["elastic_weight", "update_penalties"],
        ),
    ],
)
def test_old_module_paths_warn_and_reexport(old, new, names) -> None:
    mod, caught = _fresh_import(old)
    assert any(issubclass(w.category, DeprecationWarning) and old in str(w.message) for w in caught)
    for name in names:
        assert getattr(mod, name) is getattr(new, name)


def test_old_nonlinear_module_warns_and_reexports() -> None:
    from robmpc.controllers import robust

    mod, caught = _fresh_import("robmpc.controllers.nonlinear")
    assert any(
        issubclass(w.category, DeprecationWarning) and "controllers.nonlinear" in str(w.message)
        for w in caught
    )
    for name in ("SQPReport", "SQPSettings", "SuccessiveLinearizationMPC"):
        assert getattr(mod, name) is getattr(sqp, name)
    for name in ("ContractionTubeMPC", "LipschitzTubeMPC", "RobustSLMPC", "TerminalDesign"):
        assert getattr(mod, name) is getattr(robust, name)
    assert mod.NonlinearOCP is robmpc.ocp.NonlinearOCP


def test_package_exports() -> None:
    for name in sqp.__all__:
        assert hasattr(sqp, name), name
    assert robmpc.SuccessiveLinearizationMPC is SuccessiveLinearizationMPC
    assert robmpc.SQPSettings is SQPSettings


@pytest.fixture(scope="module")
def ocp():
    sysc = cstr(dt=0.1, T_bounds=(300.0, 351.0))
    return sysc, robmpc.OCP(
        sysc.model,
        10,
        robmpc.QuadraticCost(sysc.Q, sysc.R),
        state_set=sysc.state_set(),
        input_set=sysc.input_set(),
        state_reference=sysc.x_ref,
        input_reference=sysc.u_ref,
    )


def test_options_and_shortcuts(ocp) -> None:
    """options= and the shortcuts give the same controller; the old keywords warn."""
    sysc, problem = ocp
    x0 = sysc.to_scaled_state((0.6, 335.0))
    a = SuccessiveLinearizationMPC(problem, options=ControllerOptions(solver="daqp", eps_abs=1e-9))
    b = SuccessiveLinearizationMPC(problem, "daqp", options=ControllerOptions(eps_abs=1e-9))
    with pytest.warns(DeprecationWarning, match="eps_abs"):
        c = SuccessiveLinearizationMPC(problem, "daqp", eps_abs=1e-9)
    assert a.options == b.options == c.options
    assert a.options.solver == "daqp" and a.options.eps_abs == 1e-9
    ua, ub, uc = (ctrl.step(x0).u for ctrl in (a, b, c))
    np.testing.assert_array_equal(ua, ub)
    np.testing.assert_array_equal(ua, uc)
    assert SuccessiveLinearizationMPC(problem, on_failure="raise").options.on_failure == "raise"
    with pytest.raises(OptionError, match="unexpected keyword"):
        SuccessiveLinearizationMPC(problem, tolerance=1e-3)
    with pytest.raises(OptionError, match="options"):
        SuccessiveLinearizationMPC(problem, options={"solver": "daqp"})


def test_subclass_builds_its_design_then_calls_super(ocp) -> None:
    """The construction path of the robust controllers: design first, then super().__init__
    once with the tightened OCP; the attributes set before it survive."""
    sysc, problem = ocp

    class Tightened(SuccessiveLinearizationMPC):
        def __init__(self, nominal, margin, **kw):
            self.K = np.zeros((nominal.nu, nominal.nx))
            self.nominal_ocp = nominal
            m = np.full(nominal.F.shape[0], margin)
            super().__init__(nominal.replace(state_margins=m), **kw)

    ctrl = Tightened(problem, 0.05, solver="daqp")
    assert ctrl.K is not None and ctrl.nominal_ocp is problem
    np.testing.assert_array_equal(ctrl.ocp.state_margins[0], np.full(problem.F.shape[0], 0.05))
    assert SuccessiveLinearizationMPC(problem).K is None
    st = ctrl.step(sysc.to_scaled_state((0.6, 335.0)))
    assert st.success and isinstance(st.info["shift_linearized"], bool)
