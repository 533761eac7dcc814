"""The console script, run as a user runs it (a subprocess of the installed ``robmpc``)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest


def _robmpc_exe() -> list[str]:
    exe = Path(sys.executable).parent / "robmpc"
    if exe.exists():
        return [str(exe)]
    found = shutil.which("robmpc")
    if found is None:
        pytest.fail("the robmpc console script is not installed (pip install -e .)")
    return [found]


def _run(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*_robmpc_exe(), *args], cwd=cwd, capture_output=True, text=True, timeout=600
    )


def _table(text: str, header_start: str) -> pd.DataFrame:
    """Parse the first markdown table whose header line starts with ``header_start``."""
    lines = text.splitlines()
    i = next(k for k, line in enumerate(lines) if line.startswith(header_start))
    head = [c.strip() for c in lines[i].strip("|").split("|")]
    rows = []
    for line in lines[i + 2 :]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip("|").split("|")])
    return pd.DataFrame(rows, columns=head)


# -- help and errors ------------------------------------------------------------------------
def test_help_lists_subcommands(tmp_path: Path) -> None:
    res = _run("--help", cwd=tmp_path)
    assert res.returncode == 0
    for cmd in ("demo", "study", "bench"):
        assert cmd in res.stdout


@pytest.mark.parametrize(
    ("args", "options"),
    [
        (
            ("study", "horizon", "--help"),
            [
                "--system",
                "--controllers",
                "--horizons",
                "--w-scales",
                "--seeds",
                "--solver",
                "--runs",
                "--steps",
                "--region",
                "--executor",
                "--workers",
                "--dask-address",
                "--out",
                "--no-resume",
                "--no-figures",
                "--quiet",
            ],
        ),
        (
            ("bench", "--help"),
            [
                "--solvers",
                "--sizes",
                "--forms",
                "--seeds",
                "--preset",
                "--npz-dir",
                "--time-limit",
                "--no-overhead",
                "--no-figures",
                "--out",
            ],
        ),
        (("demo", "--help"), ["--out", "--workers"]),
    ],
)
def test_help_documents_every_option(tmp_path: Path, args, options) -> None:
    res = _run(*args, cwd=tmp_path)
    assert res.returncode == 0
    text = " ".join(res.stdout.split())
    for opt in options:
        # each option appears with its own help text (more than the usage line)
        assert text.count(opt) >= 2, opt


def test_bad_option_is_a_clear_error(tmp_path: Path) -> None:
    res = _run("demo", "--no-such-option", cwd=tmp_path)
    assert res.returncode == 2
    assert "unrecognized arguments: --no-such-option" in res.stderr
    assert "Traceback" not in res.stderr


def test_unknown_subcommand_is_a_clear_error(tmp_path: Path) -> None:
    res = _run("frobnicate", cwd=tmp_path)
    assert res.returncode == 2
    assert "invalid choice" in res.stderr


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("study", "horizon", "--controllers", "mpc,fancy"), "unknown controller 'fancy'"),
        (
            ("study", "horizon", "--system", "cstr", "--controllers", "tube"),
            "controller(s) tube not available for --system cstr",
        ),
        (("study", "horizon", "--horizons", "4,0"), "'0' is not a valid horizon"),
        (("study", "horizon", "--system", "toaster"), "invalid choice: 'toaster'"),
        (("study", "horizon", "--executor", "gpu"), "invalid choice: 'gpu'"),
        (("study", "horizon", "--solver", "nosuch"), "unknown or not installed solver(s) nosuch"),
        (("bench", "--solvers", "osqp,qpsolvers:nosuch"), "qpsolvers:nosuch"),
        (("bench", "--sizes", "4x2"), "'4x2' is not a valid size"),
        (("bench", "--preset", "ultra"), "invalid choice: 'ultra'"),
        (("bench", "--npz-dir", "does/not/exist"), "is not a folder"),
        (("demo", "--workers", "0"), "'0' is not a valid number of workers"),
        (("study",), "required"),
    ],
)
def test_bad_values_are_clear_errors(tmp_path: Path, args, message) -> None:
    res = _run(*args, cwd=tmp_path)
    assert res.returncode == 2, res.stdout + res.stderr
    assert message in res.stderr
    assert "Traceback" not in res.stderr


# -- demo -----------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def demo(tmp_path_factory) -> tuple[str, Path]:
    cwd = tmp_path_factory.mktemp("demo")
    out = cwd / "out"
    res = _run("demo", "--out", str(out), cwd=cwd)
    assert res.returncode == 0, res.stderr
    return res.stdout, out


@pytest.mark.xdist_group(name="cli_demo")
def test_demo_tube_table_matches_independent_support_sums(demo) -> None:
    text, out = demo
    s = int(re.search(r"s = (\d+)", text).group(1))
    alpha = float(re.search(r"alpha = ([0-9.eE+-]+)", text).group(1))
    # Independent rigid-tube margin of x2 <= 2: h_Z(e2) = (1-alpha)^-1 sum_i h_W((A_K^i)^T e2)
    A = np.array([[1.0, 1.0], [0.0, 1.0]])
    B = np.array([[0.5], [1.0]])
    import scipy.linalg

    P = scipy.linalg.solve_discrete_are(A, B, np.eye(2), 0.01 * np.eye(1))
    K = np.linalg.solve(0.01 * np.eye(1) + B.T @ P @ B, B.T @ P @ A)
    A_K = A - B @ K
    c = np.array([0.0, 1.0])
    margin = sum(0.1 * np.abs(np.linalg.matrix_power(A_K, i).T @ c).sum() for i in range(s))
    margin /= 1.0 - alpha
    row = next(
        line for line in text.splitlines() if line.startswith("| state") and "[0. 1.]" in line
    )
    tightened = float(row.strip("|").split("|")[-1])
    assert tightened == pytest.approx(2.0 - margin, rel=1e-5)
    png = out / "tube_double_integrator.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _nominal_region_area_by_recursion(N: int) -> float:
    """Independent: N-step controllable set of nominal MPC by polytope operations.

    K_N = X_f (maximal positively invariant set of the LQR loop in X and -K x in U,
    by Gilbert-Tan iterations written out here with numpy + robmpc.Polytope), then
    K_k = X ∩ Pre(K_{k+1}), region = Pre(K_1), Pre(K) = A^{-1}(K ⊕ (-B) U).
    """
    import scipy.linalg

    import robmpc

    A = np.array([[1.0, 1.0], [0.0, 1.0]])
    B = np.array([[0.5], [1.0]])
    P = scipy.linalg.solve_discrete_are(A, B, np.eye(2), 0.01 * np.eye(1))
    K = np.linalg.solve(0.01 * np.eye(1) + B.T @ P @ B, B.T @ P @ A)
    A_K = A - B @ K
    X = robmpc.Polytope(np.array([[1.0, 0], [0, 1.0], [-1.0, 0]]), np.array([10.0, 2.0, 10.0]))
    U = robmpc.Polytope.box([-1.0], [1.0])
    H0 = np.vstack([X.H, -U.H @ K])
    h0 = np.concatenate([X.h, U.h])
    O = robmpc.Polytope(H0, h0)
    M = np.eye(2)
    for _ in range(100):  # O_{j+1} = O_j ∩ {x : H0 A_K^{j+1} x <= h0}
        M = A_K @ M
        new = robmpc.Polytope(np.vstack([O.H, H0 @ M]), np.concatenate([O.h, h0]))
        if np.all(O.support(H0 @ M) <= h0 + 1e-10):
            break
        O = new.remove_redundant()
    Kset = O
    Ainv = np.linalg.inv(A)
    for _ in range(N - 1):
        Kset = X.intersect(Kset.minkowski_sum(U.affine_map(-B)).affine_map(Ainv))
        Kset = Kset.remove_redundant()
    return Kset.minkowski_sum(U.affine_map(-B)).affine_map(Ainv).volume()


@pytest.mark.xdist_group(name="cli_demo")
def test_demo_area_table_matches_independent_recursion(demo) -> None:
    text, out = demo
    areas = _table(text, "| N ").astype(float).set_index("N")
    assert list(areas.index) == [1, 2, 4, 8, 12, 16]
    for N in (2, 8):
        assert float(areas.loc[N, "mpc"]) == pytest.approx(
            _nominal_region_area_by_recursion(N), rel=1e-5
        )
    # robust regions are smaller; the tube region grows and saturates
    assert np.all(areas["tube"] < areas["tightening"])
    assert np.all(areas["tightening"] < areas["mpc"])
    assert np.all(np.diff(areas["tube"].to_numpy()) >= 0)
    assert areas.loc[16, "tube"] - areas.loc[12, "tube"] < 0.01 * areas.loc[16, "tube"]
    # the CSV holds the same numbers at full precision
    csv = pd.read_csv(out / "study_horizon.csv")
    assert set(csv["controller"]) == {"mpc", "tightening", "tube"}
    full = csv.pivot(index="horizon", columns="controller", values="area")
    np.testing.assert_allclose(full.loc[areas.index, areas.columns], areas, rtol=1e-5)
    for name in ("area_vs_horizon.png", "regions.png", "bench_solvers.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "figure:" in text and str(out.resolve()) in text


@pytest.mark.xdist_group(name="cli_demo")
def test_demo_solver_comparison(demo) -> None:
    text, out = demo
    summary = _table(text, "| solver ")
    assert "daqp" in set(summary["solver"])
    res = pd.read_csv(out / "bench_results.csv")
    assert len(res) == 8 * len(summary)
    ok = res[res["success"]]
    # successes: residuals recomputed from the data are within 10x the 1e-6 preset
    assert (ok["primal_residual"] <= 1e-4).all()
    assert (ok["objective_error"] <= 1e-4).all()


# -- study horizon and bench ----------------------------------------------------------------
def test_study_horizon_writes_and_resumes(tmp_path: Path) -> None:
    out = tmp_path / "study"
    args = ("study", "horizon", "--controllers", "mpc,tube", "--horizons", "2,4")
    args += ("--runs", "0", "--executor", "serial", "--quiet", "--out", str(out))
    first = _run(*args, cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    table = _table(first.stdout, "| N ").astype(float).set_index("N")
    assert table.loc[2, "tube"] < table.loc[4, "tube"] < table.loc[4, "mpc"]
    lines = (out / "study_horizon.jsonl").read_text().splitlines()
    assert len(lines) == 4
    recs = [json.loads(line) for line in lines]
    assert {r["point"]["controller"] for r in recs} == {"mpc", "tube"}
    second = _run(*args, cwd=tmp_path)
    assert second.returncode == 0
    assert (out / "study_horizon.jsonl").read_text().splitlines() == lines  # nothing recomputed
    assert _table(second.stdout, "| N ").equals(_table(first.stdout, "| N "))
    assert (out / "study_horizon.csv").exists() and (out / "regions.png").exists()


def test_bench_with_npz_folder(tmp_path: Path) -> None:
    npz = tmp_path / "npz"
    npz.mkdir()
    # min 1/2 |x|^2 - x1 - x2  s.t.  x1 + x2 <= 1  ->  x = (1/2, 1/2), objective -3/4
    np.savez(
        npz / "tiny.npz",
        P=np.eye(2),
        q=-np.ones(2),
        G=np.ones((1, 2)),
        h=np.ones(1),
    )
    out = tmp_path / "bench"
    res = _run(
        "bench",
        "--solvers",
        "osqp,clarabel",
        "--sizes",
        "3x1x5",
        "--seeds",
        "0",
        "--forms",
        "condensed",
        "--npz-dir",
        str(npz),
        "--no-overhead",
        "--out",
        str(out),
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    summary = _table(res.stdout, "| solver ")
    assert list(summary["solver"]) == ["osqp", "clarabel"]
    df = pd.read_csv(out / "bench_results.csv")
    tiny = df[df["problem"] == "tiny"]
    assert len(tiny) == 2 and tiny["success"].all()
    np.testing.assert_allclose(tiny["objective"], -0.75, atol=1e-5)
    assert (out / "bench_solvers.png").exists()


def test_bench_criterion_qpbenchmark_reproduces_published_verdicts(tmp_path: Path) -> None:
    """`robmpc bench --criterion qpbenchmark` on two mpc_qpbenchmark problems gives the verdicts
    qpbenchmark publishes for them (found and within high_accuracy's absolute tolerance 1e-9)."""
    data = Path(__file__).parent / "data" / "mpc_qpbenchmark"
    published = pd.read_csv(data / "published_results.csv")
    solvers = ["clarabel", "piqp"]
    out = tmp_path / "bench"
    res = _run(
        "bench",
        "--solvers",
        ",".join(solvers),
        "--sizes",
        "2x1x3",
        "--seeds",
        "0",
        "--forms",
        "sparse",
        "--npz-dir",
        str(data),
        "--criterion",
        "qpbenchmark",
        "--preset",
        "high_accuracy",
        "--no-figures",
        "--out",
        str(out),
        cwd=tmp_path,
    )
    assert res.returncode == 0, res.stderr
    assert "qpbenchmark's absolute residual test" in res.stdout
    df = pd.read_csv(out / "bench_results.csv")
    for name in ("LIPMWALK7", "LIPMWALK21"):
        for solver in solvers:
            ours = df[(df["problem"] == name) & (df["solver"] == solver)]
            theirs = published[
                (published["problem"] == name)
                & (published["solver"] == solver)
                & (published["settings"] == "high_accuracy")
            ]
            assert len(ours) == 1 and len(theirs) == 1
            pub = theirs.iloc[0]
            pub_ok = (
                bool(pub["found"])
                and max(pub["primal_residual"], pub["dual_residual"], pub["duality_gap"]) < 1e-9
            )
            assert bool(ours["success"].iloc[0]) == pub_ok, (name, solver)


def test_bench_preset_must_belong_to_the_criterion(tmp_path: Path) -> None:
    res = _run("bench", "--criterion", "qpbenchmark", "--preset", "high", cwd=tmp_path)
    assert res.returncode == 2
    assert "not a preset of --criterion qpbenchmark" in res.stderr
    assert "high_accuracy" in res.stderr
    assert "Traceback" not in res.stderr
