"""Replay of the QPs of the converged DAQP SQP: robmpc's per-QP overhead (update + solve).

Records the ``(q, l, u, Ax, warm_start)`` calls that ``SuccessiveLinearizationMPC(ocp, "daqp",
options=ControllerOptions(eps_abs=1e-9), settings=SQPSettings(step_tol=1e-6,
contraction_stop=True))`` makes to its
:class:`robmpc.Solver` over the closed loops of ``benchmarks/nonlinear_mpc_step.py`` (CSTR,
N = 20, both starts), then replays that sequence through fresh Solvers and reports the median
wall time per ``Solver.solve`` call (update + solve + duals), next to DAQP's own solve time.

``--save FILE`` stores the recorded calls and the replay's outputs (x, y, objective per call);
``--check FILE`` replays the stored calls instead of recording new ones and compares the
outputs with the stored ones (max abs difference), so a change of the backend can be checked
for identical results on the same inputs.

Run: ``.venv/bin/python -m benchmarks.daqp_sqp_replay [--steps 15] [--form condensed]
[--save F | --check F]``
"""

from __future__ import annotations

import argparse
import gc
import pickle
import time
from typing import Any

import numpy as np

from benchmarks.nonlinear_mpc_step import disturbances, make_problem
from robmpc import Solver
from robmpc.controllers import ControllerOptions
from robmpc.controllers.sqp import SQPSettings, SuccessiveLinearizationMPC


def record(steps: int, form: str = "sparse") -> tuple[Any, list[dict[str, Any]]]:
    """The program and the solver calls of the DAQP rate-stop SQP over both closed loops."""
    sysc, ocp = make_problem()
    ctrl = SuccessiveLinearizationMPC(
        ocp,
        "daqp",
        options=ControllerOptions(eps_abs=1e-9),
        settings=SQPSettings(step_tol=1e-6, contraction_stop=True, form=form),
    )
    calls: list[dict[str, Any]] = []
    orig = ctrl.solver.solve

    def rec(**kw: Any) -> Any:
        calls.append({k: (np.array(v) if isinstance(v, np.ndarray) else v) for k, v in kw.items()})
        return orig(**kw)

    ctrl.solver.solve = rec  # type: ignore[method-assign]
    program = ctrl.solver.program
    for x0 in [sysc.to_scaled_state(p) for p in [(0.3, 335.0), (0.2, 340.0)]]:
        ctrl.reset()
        x = x0.copy()
        Wd = disturbances(steps, 0)
        for t in range(steps):
            st = ctrl.step(x)
            assert st.success, st.info.get("error")
            x = sysc.model.step(x, st.u) + Wd[t]
    return program, calls


def replay(
    program: Any, calls: list[dict[str, Any]]
) -> tuple[np.ndarray, np.ndarray, list[tuple[Any, Any, float]]]:
    """Wall and DAQP solve time per call, and the outputs (x, y, objective)."""
    s = Solver(program, "daqp", eps_abs=1e-9)
    wall, inner, out = [], [], []
    gc.collect()
    gc.disable()
    try:
        for kw in calls:
            t0 = time.perf_counter()
            sol = s.solve(**kw)
            y = sol.y
            wall.append(time.perf_counter() - t0)
            inner.append(sol.solve_time)
            out.append((sol.x, y, sol.objective))
    finally:
        gc.enable()
    return np.array(wall), np.array(inner), out


def max_diff(a: list[tuple[Any, Any, float]], b: list[tuple[Any, Any, float]]) -> float:
    d = 0.0
    for (xa, ya, fa), (xb, yb, fb) in zip(a, b, strict=True):
        d = max(d, float(np.max(np.abs(xa - xb))), float(np.max(np.abs(ya - yb))), abs(fa - fb))
    return d


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=15)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--form", choices=["sparse", "condensed"], default="sparse", help="SQP QP form")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--save", help="store calls and outputs in this file")
    g.add_argument("--check", help="replay the calls stored in this file and compare outputs")
    args = ap.parse_args()
    ref = None
    if args.check:
        with open(args.check, "rb") as fh:
            program, calls, ref = pickle.load(fh)
    else:
        program, calls = record(args.steps, args.form)
    runs = [replay(program, calls) for _ in range(args.repeats)]
    wall = np.min([r[0] for r in runs], axis=0)  # per call, best of the repeats
    inner = np.min([r[1] for r in runs], axis=0)
    out = runs[0][2]
    for r in runs[1:]:
        assert max_diff(out, r[2]) == 0.0, "replays differ from each other"
    print(f"{len(calls)} QPs (program n={program.n}, m={program.m}, nnz(A)={program.A.nnz})")
    print(
        f"per update+solve: median {1e6 * np.median(wall):.1f} us "
        f"(mean {1e6 * np.mean(wall):.1f}), DAQP solve_time median {1e6 * np.median(inner):.1f} us"
        f", overhead median {1e6 * np.median(wall - inner):.1f} us"
    )
    if args.save:
        with open(args.save, "wb") as fh:
            pickle.dump((program, calls, out), fh)
        print(f"saved to {args.save}")
    if ref is not None:
        print(f"max |difference| to the stored outputs: {max_diff(out, ref):.3e}")


if __name__ == "__main__":
    main()
