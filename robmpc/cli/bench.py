"""``robmpc bench``: the solver comparison on random MPC QPs (and qpsolvers ``.npz`` files)."""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence
from pathlib import Path

from robmpc.backends import available_solvers
from robmpc.backends.base import PRESETS
from robmpc.benchmarking import (
    QPBENCHMARK_TOLERANCES,
    compare_solvers,
    load_npz_problems,
    markdown_table,
    mpc_problems,
    parametric_overhead,
    summarize,
)
from robmpc.cli.common import _check_solvers, _pyplot, _save
from robmpc.plotting import plot_solver_summary


def _bench(
    *,
    solvers: Sequence[str],
    sizes: Sequence[tuple[int, int, int]],
    forms: Sequence[str],
    seeds: Sequence[int],
    preset: str,
    npz_dir: str | None,
    time_limit: float | None,
    overhead: bool,
    out: Path,
    prefix: str = "bench_",
    figures: bool = True,
    criterion: str = "robmpc",
) -> tuple[str, list[Path]]:
    problems = mpc_problems(sizes, forms, seeds)
    if npz_dir:
        problems += load_npz_problems(npz_dir)
    res = compare_solvers(problems, solvers, preset, time_limit=time_limit, criterion=criterion)
    summ = summarize(res)
    written: list[Path] = []
    res.to_csv(out / f"{prefix}results.csv", index=False)
    summ.to_csv(out / f"{prefix}summary.csv")
    written += [out / f"{prefix}results.csv", out / f"{prefix}summary.csv"]
    judged_by = (
        "qpbenchmark's absolute residual test at its tolerances"
        if criterion == "qpbenchmark"
        else "residuals within the preset tolerances"
    )
    text = [
        f"Solver comparison: {len(problems)} problems, preset {preset!r} "
        f"(success = success status and {judged_by})",
        "",
        markdown_table(
            summ[["problems", "success_rate", "sgm_time", "sgm_relative", "max_objective_error"]]
        ),
        "",
        "sgm_time: shifted geometric mean of the solver's own time in ms (shift 10 us, "
        "failures at 10x the slowest success); sgm_relative: to the fastest solver",
    ]
    if overhead and criterion == "robmpc":
        mpc = [p for p in problems if p.transcription is not None]
        if mpc:
            oh = parametric_overhead(mpc[0], solvers, steps=30, preset=preset)
            oh.to_csv(out / f"{prefix}overhead.csv", index=False)
            written.append(out / f"{prefix}overhead.csv")
            text += [
                "",
                f"Parametric MPC loop on {mpc[0].name} (30 re-solves, median per solve)",
                "",
                markdown_table(oh, index=False),
            ]
    plt = _pyplot() if figures else None
    if plt is not None:
        fig, ax = plt.subplots(figsize=(6, 0.45 * len(summ) + 1.2))
        plot_solver_summary(summ, ax=ax)
        ax.set_title(f"{len(problems)} MPC QPs, preset {preset!r}")
        _save(fig, out / f"{prefix}solvers.png", written)
    return "\n".join(text), written


_ROBMPC_PRESETS = tuple(PRESETS)
_QPBENCHMARK_PRESETS = tuple(QPBENCHMARK_TOLERANCES)


def _default_solvers() -> list[str]:
    return available_solvers(qpsolvers=False, cvxpy=False)


def _cmd_bench(args: argparse.Namespace) -> int:
    solvers = args.solvers or _default_solvers()
    if solvers in (["all"], ["native"]):
        solvers = available_solvers() if solvers == ["all"] else _default_solvers()
    _check_solvers(args._parser, solvers)
    presets = _QPBENCHMARK_PRESETS if args.criterion == "qpbenchmark" else _ROBMPC_PRESETS
    if args.preset not in presets:
        args._parser.error(
            f"--preset {args.preset!r} is not a preset of --criterion {args.criterion}; "
            f"choose one of {', '.join(presets)}"
        )
    if args.npz_dir and not Path(args.npz_dir).is_dir():
        args._parser.error(f"--npz-dir {args.npz_dir!r} is not a folder")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    text, written = _bench(
        solvers=solvers,
        sizes=args.sizes,
        forms=args.forms,
        seeds=args.seeds,
        preset=args.preset,
        npz_dir=args.npz_dir,
        time_limit=args.time_limit,
        overhead=not args.no_overhead,
        out=out,
        figures=not args.no_figures,
        criterion=args.criterion,
    )
    print(text)
    print(f"\nfinished in {time.perf_counter() - t0:.1f} s")
    for p in written:
        print(("figure: " if p.suffix == ".png" else "CSV: ") + str(p))
    return 0
