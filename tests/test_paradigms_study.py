"""The conservatism study over the paradigms (robmpc.studies.paradigms).

Oracles: an independent scipy HiGHS LP feasibility test of the controller's constraint data at
sampled points inside and outside the tabulated region; the robust paradigms' guarantee (no
violation under vertex disturbances); the nesting X_N ⊆ X_{N+1} of nominal and rigid-tube MPC
with an invariant terminal set (a theorem); the §12 error bound of the CSTR ray regions.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import linprog

from robmpc.exceptions import OptionError
from robmpc.studies import feasibility_set, feasible_region
from robmpc.studies.paradigms import (
    PARADIGMS,
    paradigm_point,
    paradigm_study,
    register_paradigm,
    study_system,
)

X0_DI = [-3.0, -1.0]


@pytest.fixture(scope="module")
def di_table():
    return paradigm_study(
        "double_integrator", [3, 6], ["mpc", "tightening", "tube"], runs=2, steps=12, x0=X0_DI
    )


def _lp_feasible(tr, x):
    """Is there z with l0 + L_x x <= A z <= u0 + L_x x? (scipy linprog, HiGHS)."""
    A = sp.csr_matrix(tr.A)
    lo = tr.l0 + tr.L_x @ x
    hi = tr.u0 + tr.L_x @ x
    up, low = np.isfinite(hi), np.isfinite(lo)
    res = linprog(
        np.zeros(A.shape[1]),
        A_ub=sp.vstack([A[np.flatnonzero(up)], -A[np.flatnonzero(low)]]),
        b_ub=np.concatenate([hi[up], -lo[low]]),
        bounds=(None, None),
        method="highs",
    )
    return res.status == 0


def test_areas_against_lp_feasibility(di_table):
    sysm = study_system("double_integrator")
    rng = np.random.default_rng(3)
    for name in ("tightening", "tube"):
        ctrl = PARADIGMS[name].build(sysm, 3, "clarabel")
        reg = feasible_region(feasibility_set(ctrl))
        row = di_table[(di_table.paradigm == name) & (di_table.horizon == 3)].iloc[0]
        assert row.area == pytest.approx(reg.area, rel=1e-9)
        V = reg.vertices
        c = V.mean(axis=0)
        tr = ctrl.transcription
        for _ in range(15):
            lam = rng.dirichlet(np.ones(V.shape[0]))
            y = lam @ V
            assert _lp_feasible(tr, c + 0.98 * (y - c))
            k = rng.integers(V.shape[0])
            edge_mid = 0.5 * (V[k] + V[(k + 1) % V.shape[0]])
            assert not _lp_feasible(tr, c + 1.02 * (edge_mid - c))


def test_robust_paradigms_do_not_violate(di_table):
    rob = di_table[di_table.robust & di_table.x0_feasible]
    assert len(rob) >= 3
    assert (rob.steps_run > 0).all()
    assert (rob.violations == 0).all()
    # 24 violation-free steps: the one-sided 95 % bound is 1 - 0.05^(1/24)
    assert np.allclose(rob.violation_rate_upper, 1 - 0.05 ** (1 / 24))


def test_nested_regions_where_a_theorem_says_so(di_table):
    # nominal MPC with a positively invariant terminal set and rigid-tube MPC with a
    # (robust) invariant terminal set: X_N is contained in X_{N+1}
    for name in ("mpc", "tube"):
        sub = di_table[di_table.paradigm == name].sort_values("horizon")
        assert np.all(np.diff(sub.area.to_numpy()) >= -1e-6 * sub.area.max())


def test_cstr_ray_area_has_proven_error():
    row = paradigm_point("cstr", "contraction_sl", 5, runs=1, steps=10, area_tol=0.02)
    assert row["exists"] and row["area_method"] == "rays"
    assert row["area_relative_error"] <= 0.02 and row["area_converged"]
    assert row["area_lower"] <= row["area"] <= row["area_upper"]
    # the region lies in the CSTR study box of area 1.0 x 0.6
    assert row["area_upper"] <= 0.6 + 1e-9
    assert row["area_uncertain"] == 0
    assert row["violations"] == 0


def test_registry_one_builder_adds_a_paradigm():
    def build(system, horizon, solver):
        return PARADIGMS["tube"].build(system, horizon, solver)

    try:
        register_paradigm("tube_copy", build, robust=True, kind="linear")
        row = paradigm_point("double_integrator", "tube_copy", 3, runs=0, x0=X0_DI)
        ref = paradigm_point("double_integrator", "tube", 3, runs=0, x0=X0_DI)
        assert row["area"] == pytest.approx(ref["area"], rel=1e-12)
        with pytest.raises(OptionError, match="registered"):
            register_paradigm("tube_copy", build, robust=True, kind="linear")
    finally:
        PARADIGMS.pop("tube_copy", None)
    with pytest.raises(OptionError, match="nonlinear"):
        paradigm_point("double_integrator", "contraction_sl", 3, runs=0)
    with pytest.raises(OptionError, match="unknown paradigm"):
        paradigm_point("double_integrator", "nope", 3)


def test_adaptive_paradigm_applies_to_parameter_affine_plants_only():
    adaptive = PARADIGMS["adaptive_tube"]
    assert adaptive.applies(study_system("quadruple_tank"))
    assert not adaptive.applies(study_system("double_integrator"))
    assert not adaptive.applies(study_system("cstr"))
    with pytest.raises(OptionError, match="requires"):
        paradigm_point("double_integrator", "adaptive_tube", 3, runs=0)


@pytest.mark.parametrize("name", ["multistage", "ellipsoidal_tube", "safety_filter"])
def test_new_robust_paradigms_in_the_study(name):
    """The paradigms of issue 15 run in the same table: feasible from x0, no violation under
    vertex disturbances, and a region whose proven error meets the 1 % tolerance."""
    row = paradigm_point("double_integrator", name, 6, runs=2, steps=12, x0=X0_DI)
    assert row["x0_feasible"]
    assert row["violations"] == 0
    assert row["area_lower"] <= row["area_upper"]
    assert (row["area_upper"] - row["area_lower"]) <= 0.011 * row["area_upper"]


def test_stochastic_paradigm_row_is_complete():
    """StochasticMPC's row has a region, a cost and a violation rate (chance constraints:
    the rate is measured, not required to be 0)."""
    row = paradigm_point("double_integrator", "stochastic", 6, runs=2, steps=12, x0=X0_DI)
    assert row["x0_feasible"]
    assert np.isfinite(row["cost_mean"]) and 0.0 <= row["violation_rate"] <= 1.0
    assert row["area_upper"] > 0
