"""The argument parser and the entry point of the ``robmpc`` console script."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from robmpc.cli.bench import _QPBENCHMARK_PRESETS, _ROBMPC_PRESETS, _cmd_bench
from robmpc.cli.common import (
    _list_of,
    _nonneg_int,
    _positive_float,
    _positive_int,
    _size,
    _type,
)
from robmpc.cli.demo import _cmd_demo
from robmpc.cli.study import _cmd_study_horizon
from robmpc.studies.conservatism import CONTROLLERS, LINEAR_SYSTEMS, NONLINEAR_CONTROLLERS

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``robmpc`` console script."""
    all_controllers = tuple(dict.fromkeys(CONTROLLERS + NONLINEAR_CONTROLLERS))

    parser = argparse.ArgumentParser(
        prog="robmpc",
        description="Robust model predictive control studies and solver benchmarks.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    cpu = max(1, min(2, os.cpu_count() or 1))

    demo = sub.add_parser(
        "demo",
        help="short real run a new user sees first (tables + figures)",
        description="A small conservatism-vs-horizon study on the double integrator and a "
        "small solver comparison: tables printed, CSV files and figures written to --out.",
    )
    demo.add_argument(
        "--out",
        default="results/demo",
        help="folder for figures and CSV files (default: results/demo)",
    )
    demo.add_argument(
        "--workers",
        type=_type(_positive_int, "number of workers"),
        default=cpu,
        help=f"processes for the study (default: {cpu}; 1 runs serially)",
    )
    demo.set_defaults(func=_cmd_demo, _parser=demo)

    study = sub.add_parser(
        "study",
        help="conservatism studies (robmpc study horizon --help)",
        description="Conservatism studies.",
    )
    ssub = study.add_subparsers(dest="study", metavar="STUDY", required=True)
    hz = ssub.add_parser(
        "horizon",
        help="feasible-region area and closed-loop cost against the horizon",
        description="Sweep horizons x controllers (x disturbance scales x seeds) on a linear "
        "example plant; print the area table, write study_horizon.csv/.jsonl and figures. "
        "The JSON-lines file makes the sweep resumable: re-running with the same --out skips "
        "finished points.",
    )
    hz.add_argument(
        "--system",
        default="double_integrator",
        choices=(*LINEAR_SYSTEMS, "cstr"),
        help="example plant (default: double_integrator; regions of higher-dimensional "
        "plants are taken in the plane of the first two states; cstr: the nonlinear "
        "successive-linearization controllers, regions by ray bisection)",
    )
    hz.add_argument(
        "--controllers",
        type=_list_of(str, "controller", all_controllers),
        default=None,
        help=f"comma-separated controllers; linear plants: {', '.join(CONTROLLERS)} "
        f"(default: mpc,tightening,tube); cstr: {', '.join(NONLINEAR_CONTROLLERS)} "
        "(default: all)",
    )
    hz.add_argument(
        "--horizons",
        type=_list_of(_positive_int, "horizon"),
        default=[1, 2, 4, 8, 12, 16],
        help="comma-separated horizons (default: 1,2,4,8,12,16)",
    )
    hz.add_argument(
        "--w-scales",
        type=_list_of(_positive_float, "disturbance scale"),
        default=[1.0],
        help="comma-separated factors on the plant's disturbance bound (default: 1; for "
        "cstr the base bound is 1e-4 in scaled units)",
    )
    hz.add_argument(
        "--seeds",
        type=_list_of(_nonneg_int, "seed"),
        default=[0],
        help="comma-separated Monte Carlo seeds (default: 0)",
    )
    hz.add_argument(
        "--solver", default="clarabel", help="QP backend of the controllers (default: clarabel)"
    )
    hz.add_argument(
        "--runs",
        type=_type(_nonneg_int, "number of runs"),
        default=3,
        help="Monte Carlo closed-loop runs from the plant's x0 per point (default: 3; 0: none)",
    )
    hz.add_argument(
        "--steps",
        type=_type(_positive_int, "number of steps"),
        default=15,
        help="closed-loop steps per run (default: 15)",
    )
    hz.add_argument(
        "--region",
        choices=("projection", "rays"),
        default="projection",
        help="feasible-region method: exact projection by support LPs or ray bisection with "
        "backend feasibility QPs (default: projection)",
    )
    hz.add_argument(
        "--executor",
        choices=("process", "thread", "serial", "dask"),
        default="process",
        help="where grid points run: local process pool, threads, this process, or dask "
        "(a LocalCluster with --workers processes, or --dask-address) (default: process)",
    )
    hz.add_argument(
        "--workers",
        type=_type(_positive_int, "number of workers"),
        default=cpu,
        help=f"workers of the pool / local dask cluster (default: {cpu})",
    )
    hz.add_argument(
        "--dask-address", default=None, help="scheduler address of a running dask cluster"
    )
    hz.add_argument(
        "--out",
        default="results/study_horizon",
        help="output folder (default: results/study_horizon)",
    )
    hz.add_argument(
        "--no-resume",
        action="store_true",
        help="recompute every point (delete the previous study_horizon.jsonl)",
    )
    hz.add_argument("--no-figures", action="store_true", help="write no figures")
    hz.add_argument("--quiet", action="store_true", help="no progress bar")
    hz.set_defaults(func=_cmd_study_horizon, _parser=hz)

    bench = sub.add_parser(
        "bench",
        help="solver comparison on MPC QPs",
        description="Solve random MPC QPs (and qpsolvers .npz problems) with every given "
        "solver at one tolerance preset; print a markdown table, write CSV files and a plot.",
    )
    bench.add_argument(
        "--solvers",
        type=_list_of(str, "solver"),
        default=None,
        help="comma-separated backends, e.g. clarabel,osqp,daqp,qpsolvers:quadprog,"
        "cvxpy:CLARABEL; 'native' (the default: the installed native backends) or 'all' "
        "(every installed route, incl. qpsolvers:* and cvxpy:*)",
    )
    bench.add_argument(
        "--sizes",
        type=_list_of(_size, "size NXxNUxN"),
        default=[(4, 2, 10), (4, 2, 20)],
        help="comma-separated problem sizes nx x nu x N (default: 4x2x10,4x2x20)",
    )
    bench.add_argument(
        "--forms",
        type=_list_of(str, "form", ("sparse", "condensed")),
        default=["sparse", "condensed"],
        help="transcriptions: sparse and/or condensed (default: both)",
    )
    bench.add_argument(
        "--seeds",
        type=_list_of(_nonneg_int, "seed"),
        default=[0, 1, 2],
        help="random problems per size and form (seeds, default: 0,1,2)",
    )
    bench.add_argument(
        "--preset",
        choices=tuple(dict.fromkeys(_ROBMPC_PRESETS + _QPBENCHMARK_PRESETS)),
        default="default",
        help="tolerance preset of every solver and of the success test (default: default, "
        "eps = 1e-6); with --criterion qpbenchmark one of qpbenchmark's settings "
        "(default = tolerance 1, low_accuracy 1e-3, mid_accuracy 1e-6, high_accuracy 1e-9)",
    )
    bench.add_argument(
        "--criterion",
        choices=("robmpc", "qpbenchmark"),
        default="robmpc",
        help="success test: robmpc's scaled residual test (default) or qpbenchmark's absolute "
        "one with qpbenchmark's per-solver settings, to compare verdicts with its tables",
    )
    bench.add_argument(
        "--npz-dir", default=None, help="also solve every qpsolvers .npz problem in this folder"
    )
    bench.add_argument(
        "--time-limit",
        type=_type(_positive_float, "time limit"),
        default=10.0,
        help="seconds per solve where the solver has a limit (default: 10)",
    )
    bench.add_argument(
        "--no-overhead", action="store_true", help="skip the parametric-loop overhead table"
    )
    bench.add_argument("--no-figures", action="store_true", help="write no plot")
    bench.add_argument(
        "--out", default="results/bench", help="output folder (default: results/bench)"
    )
    bench.set_defaults(func=_cmd_bench, _parser=bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``robmpc`` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:  # pragma: no cover - interactive
        print("interrupted (a study can be resumed with the same --out)", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
