"""Smoke tests of the benchmark scripts: tiny configurations, answers checked (no timings)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

import robmpc
from benchmarks import parametric_loop, solver_comparison
from robmpc.benchmarking import mpc_problem

SOLVERS = [
    s
    for s in ("clarabel", "osqp", "daqp", "piqp", "proxqp", "qpsolvers:quadprog")
    if s in robmpc.available_solvers(cvxpy=False)
]


def test_solver_comparison_tiny(tmp_path: Path) -> None:
    # one extra problem through the .npz route: the 2x1 condensed QP saved by qpsolvers
    npz = tmp_path / "npz"
    npz.mkdir()
    qp = mpc_problem(2, 1, 4, "condensed", seed=3).qp
    qp.to_qpsolvers(dense=True).save(str(npz / "tiny_condensed.npz"))
    out = tmp_path / "out"
    res = solver_comparison.main(
        [
            "--sizes=2x1",
            "--horizons=5",
            "--forms=sparse,condensed",
            f"--solvers={','.join(SOLVERS)}",
            "--presets=default,high",
            "--repeats=1",
            f"--npz-dir={npz}",
            f"--out={out}",
            "--quiet",
        ]
    )
    rows = res["rows"]
    problems = {r["problem"] for r in rows}
    assert len(problems) == 3  # sparse, condensed, npz
    # one CSV row per (problem, solver, preset)
    with open(out / "solver_comparison.csv") as fh:
        csv_rows = list(csv.DictReader(fh))
    assert len(csv_rows) == 3 * len(SOLVERS) * 2
    keys = {(r["problem"], r["solver"], r["preset"]) for r in csv_rows}
    assert len(keys) == len(csv_rows)
    # the .npz problem is the condensed QP itself: same reference cost as a direct solve
    by = {(r["problem"], r["solver"], r["preset"]): r for r in rows}
    f_npz = by[("tiny_condensed", "clarabel", "high")]["objective"]
    assert f_npz == pytest.approx(robmpc.solve(qp, "clarabel", preset="high").objective, rel=1e-7)
    # every solver's true cost matches the Clarabel reference to 10x the preset tolerance
    for r in rows:
        assert r["status"] in ("optimal", "optimal_inaccurate"), r
        eps = 1e-6 if r["preset"] == "default" else 1e-9
        assert r["objective_error"] <= max(10 * eps, 1e-8), r
    # interior-point and active-set solvers pass all of robmpc's checks at the default preset
    for r in rows:
        if r["preset"] == "default" and r["solver"] in ("clarabel", "daqp", "piqp"):
            assert r["success"], r
    summary = {(s["preset"], s["solver"]): s for s in res["summary"]}
    assert len(summary) == 2 * len(SOLVERS)
    assert min(s["shgm_solve_rel"] for s in res["summary"] if s["preset"] == "default") == 1.0
    assert (out / "solver_comparison.md").read_text().count("\n|") >= 2 * len(SOLVERS)


def test_npz_with_pickled_sparse_matrix_is_refused(tmp_path: Path) -> None:
    qp = mpc_problem(2, 1, 3, "condensed").qp
    qp.to_qpsolvers().save(str(tmp_path / "sparse.npz"))  # sparse G: pickled object
    with pytest.raises(ValueError, match="pickled"):
        solver_comparison.load_npz_folder(tmp_path)


def test_parametric_loop_tiny(tmp_path: Path) -> None:
    backends = [b for b in ("osqp", "daqp", "clarabel") if b in SOLVERS]
    res = parametric_loop.main(
        [
            "--size=2x1",
            "--horizons=5",
            "--forms=sparse,condensed",
            f"--backends={','.join(backends)}",
            "--variants=robmpc,native,cvxpy,rebuild",
            "--steps=4",
            "--rounds=1",
            f"--out={tmp_path}",
        ]
    )
    rows = res["rows"]
    # per form: (robmpc, native, rebuild) per backend + cvxpy:osqp
    assert len(rows) == 2 * (3 * len(backends) + 1)
    for r in rows:
        assert r["samples"] == 4 and r["missing"] == 0, r
        # every variant answers every step with the reference cost (tolerance 1e-6)
        assert r["max_cost_error"] <= 1e-5, r
        assert r["max_primal_residual"] <= 1e-5, r
        assert r["wall_median"] > 0
    ratios = [r for r in res["ratios"] if "robmpc_over_native" in r]
    assert len(ratios) == 2 * len(backends)
    assert all(np.isfinite(r["robmpc_over_native"]) for r in ratios)
    with open(tmp_path / "parametric_loop.csv") as fh:
        assert len(list(csv.DictReader(fh))) == len(rows)


def test_zoo_quick_as_a_user_runs_it() -> None:
    """``python -m benchmarks.zoo --quick`` on two plants: one parseable row per controller."""
    import re
    import subprocess
    import sys

    pytest.importorskip("casadi")
    root = Path(__file__).resolve().parents[1]
    cmd = [
        sys.executable,
        "-m",
        "benchmarks.zoo",
        "--quick",
        "--plants=double_integrator,cstr",
        "--controllers=MPC,TubeMPC,SQP,RTI",
        "--runs=2",
        "--steps=3",
        "--units-steps=3",
    ]
    out = subprocess.run(cmd, cwd=root, capture_output=True, text=True, timeout=600, check=True)
    table = [ln for ln in out.stdout.splitlines() if ln.startswith("| ") and "---" not in ln]
    rows = {}
    for ln in table:
        cells = [c.strip() for c in ln.strip("|").split("|")]
        if cells[0] in ("plant", "CSTR"):
            continue
        rows[tuple(cells[:3]) if len(cells) == 11 else (cells[0],)] = cells
    expected = {
        ("double_integrator", "2", "MPC"),
        ("double_integrator", "2", "TubeMPC"),
        ("cstr", "2", "SQP"),
        ("cstr", "2", "RTI"),
        ("scaled",),
        ("physical",),
    }
    assert set(rows) == expected, out.stdout
    for key, cells in rows.items():
        if len(key) == 3:
            build, step, runs, fallbacks, violations = cells[3:8]
            assert float(build) > 0 and float(step) > 0, cells
            assert int(runs) >= 1 and int(fallbacks) >= 0 and int(violations) >= 0, cells
        else:
            assert float(cells[1]) >= 1 and int(cells[2]) >= 1 and float(cells[3]) > 0, cells
    # the converged SQP and IPOPT reach the same optimum of the same discretized OCP
    gap = rows[("cstr", "2", "SQP")][9]
    assert re.fullmatch(r"-?\d\.\de[-+]\d+", gap) and abs(float(gap)) < 1e-5, gap
    assert rows[("double_integrator", "2", "MPC")][9] == "n/a"
