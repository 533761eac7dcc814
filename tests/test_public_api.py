"""The public API: the curated top level, the one-release aliases of moved names, the packages.

``robmpc.*`` holds what a user builds and calls; everything else lives in a documented
subpackage. A name that left the top level still resolves for one release, with a
DeprecationWarning that names its new path, and returns the very object of that path.
"""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
import warnings

import pytest

import robmpc

#: The curated top level (CHANGELOG.md, "Unreleased"). A change here is an API change.
CURATED = {
    # subpackages
    "backends",
    "benchmarking",
    "controllers",
    "estimation",
    "exceptions",
    "sets",
    "studies",
    "systems",
    "tubes",
    # models, LQR, sets
    "LinearModel",
    "LinearParameterAffineModel",
    "NonlinearModel",
    "ParameterAffineModel",
    "dlqr",
    "Ellipsoid",
    "Polytope",
    "mrpi_outer",
    # the problem
    "OCP",
    "QuadraticCost",
    "lqr_terminal_ingredients",
    # controllers and their settings
    "MPC",
    "ConstraintTighteningMPC",
    "TubeMPC",
    "MultiStageMPC",
    "StochasticMPC",
    "EllipsoidalTubeMPC",
    "SafetyFilter",
    "SuccessiveLinearizationMPC",
    "RobustSLMPC",
    "LipschitzTubeMPC",
    "ContractionTubeMPC",
    "AdaptiveTubeMPC",
    "AdaptiveSLMPC",
    "ControllerOptions",
    "SQPSettings",
    "RobustSLSettings",
    "AdaptiveSettings",
    "ControlStep",
    "Plan",
    # programs and solvers
    "QP",
    "transcribe",
    "solve",
    "Solver",
    "available_solvers",
    "Solution",
    "Status",
    # closed loop
    "simulate",
    "Trajectory",
    "monte_carlo",
    "MonteCarloResult",
    "VertexDisturbance",
    # estimation and studies
    "SetMembershipEstimator",
    "RLSRadiusEstimator",
    "obe_update",
    "sweep",
    # errors and warnings
    "RobMPCError",
    "SolveError",
    "InfeasibleError",
    "TighteningError",
    "BackendNotFound",
    "RobMPCWarning",
    "SolverFailureWarning",
}

#: The documented packages and modules whose ``__all__`` is public API.
PACKAGES = [
    "robmpc.backends",
    "robmpc.benchmarking",
    "robmpc.controllers",
    "robmpc.controllers.sqp",
    "robmpc.cost",
    "robmpc.derivatives",
    "robmpc.disturbances",
    "robmpc.estimation",
    "robmpc.exceptions",
    "robmpc.interval",
    "robmpc.lqr",
    "robmpc.models",
    "robmpc.ocp",
    "robmpc.programs",
    "robmpc.sets",
    "robmpc.simulate",
    "robmpc.solution",
    "robmpc.status",
    "robmpc.studies",
    "robmpc.systems",
    "robmpc.transcription",
    "robmpc.tubes",
]

MOVED = sorted(robmpc._MOVED)


def _module(name: str):  # type: ignore[no-untyped-def]
    # ``robmpc.simulate`` and ``robmpc.transcribe`` are functions at the top level, so the
    # modules are taken from the import system, not by attribute access
    return importlib.import_module(name)


def test_curated_names_are_all() -> None:
    assert set(robmpc.__all__) == CURATED
    assert len(robmpc.__all__) == len(CURATED), "duplicates in robmpc.__all__"
    assert len(CURATED) <= 64


@pytest.mark.parametrize("name", sorted(CURATED))
def test_curated_name_imports_without_warning(name: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        obj = getattr(robmpc, name)
    assert obj is not None


def test_star_import_gives_the_curated_names_without_warning() -> None:
    namespace: dict[str, object] = {}
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        exec("from robmpc import *", namespace)
    assert set(namespace) - {"__builtins__"} == CURATED


def test_import_robmpc_is_silent() -> None:
    """A fresh interpreter imports robmpc with DeprecationWarnings as errors."""
    code = "import warnings; warnings.simplefilter('error', DeprecationWarning); import robmpc"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_moved_and_curated_are_disjoint() -> None:
    assert not CURATED & set(MOVED)


@pytest.mark.parametrize("name", MOVED)
def test_moved_name_warns_and_is_the_object_of_its_new_path(name: str) -> None:
    module_name, _, attr = robmpc._MOVED[name].partition(":")
    new = getattr(_module(module_name), attr)
    assert module_name != "robmpc" and attr == name
    message = rf"robmpc\.{name} moved to {re.escape(module_name)}\.{name}; the alias is removed"
    with pytest.warns(DeprecationWarning, match=message):
        old = getattr(robmpc, name)
    assert old is new


@pytest.mark.parametrize("name", MOVED[:3])
def test_from_import_of_a_moved_name_warns_once_at_the_caller(name: str) -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        exec(f"from robmpc import {name}", {})
    deprecations = [w for w in caught if issubclass(w.category, DeprecationWarning)]
    assert len(deprecations) == 1
    assert deprecations[0].filename == "<string>"  # attributed to the importing code


def test_dir_hides_the_moved_names() -> None:
    listed = set(dir(robmpc))
    assert CURATED <= listed
    assert not listed & set(MOVED)
    assert listed - CURATED == {"__version__"}


def test_unknown_name_is_an_attribute_error() -> None:
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        robmpc.no_such_name  # noqa: B018
    with pytest.raises(ImportError):
        exec("from robmpc import no_such_name", {})


@pytest.mark.parametrize("package", PACKAGES)
def test_every_public_name_of_a_package_resolves(package: str) -> None:
    module = _module(package)
    names = module.__all__
    assert len(names) == len(set(names)), f"duplicates in {package}.__all__"
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        for name in names:
            assert getattr(module, name) is not None, f"{package}.{name}"


@pytest.mark.parametrize("target", sorted(set(robmpc._MOVED.values())))
def test_every_new_path_is_in_its_package_all(target: str) -> None:
    """A moved name lands on a name its package declares public."""
    module_name, _, attr = target.partition(":")
    assert attr in _module(module_name).__all__


@pytest.mark.parametrize("package", PACKAGES)
def test_package_docstring_names_its_public_names(package: str) -> None:
    module = _module(package)
    doc = module.__doc__ or ""
    missing = [n for n in module.__all__ if not re.search(rf"\b{re.escape(n)}\b", doc)]
    assert not missing, f"{package} docstring does not name {missing}"
