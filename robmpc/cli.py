"""The ``robmpc`` command line.

Subcommands
-----------
``robmpc demo``
    The main job a new user runs first: a small conservatism-vs-horizon study on the
    Mayne-Seron-Raković double integrator (feasible-region areas of nominal, constraint-
    tightening and rigid-tube MPC for a few horizons, exact projections) plus the rigid-tube
    ingredients and a small solver comparison; tables printed, CSV files and figures in
    ``--out``.
``robmpc study horizon``
    The conservatism sweep: horizons x controllers (x disturbance scales x seeds) on a linear
    example plant, run with :func:`robmpc.sweep` on a process pool, threads, serially or on
    dask; resumable (``--out/study_horizon.jsonl``); table, CSV and figures.
``robmpc bench``
    The solver comparison of :mod:`robmpc.benchmarking` on random MPC QPs (and qpsolvers
    ``.npz`` folders): markdown table, CSV and a plot.

Each subcommand documents its options in ``--help``; unknown options and bad values (unknown
solver, controller or system names, malformed lists) are rejected with a message and exit
status 2, without a traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from robmpc.backends.base import PRESETS
from robmpc.benchmarking import QPBENCHMARK_TOLERANCES

__all__ = ["build_parser", "main"]

_DEMO_HORIZONS = (1, 2, 4, 8, 12, 16)
_DEMO_CONTROLLERS = ("mpc", "tightening", "tube")
_CSTR_W = 1e-4  # disturbance bound of the CSTR study at --w-scales 1 (scaled units)


# ---------------------------------------------------------------------------------------------
# small helpers
# ---------------------------------------------------------------------------------------------
def _format_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """Render rows as a fixed-width plain-text table (also valid GitHub markdown)."""
    cells = [[str(h) for h in header]] + [
        [f"{v:.6g}" if isinstance(v, float) else str(v) for v in row] for row in rows
    ]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    lines = ["| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |" for r in cells]
    lines.insert(1, "|" + "|".join("-" * (w + 2) for w in widths) + "|")
    return "\n".join(lines)


def _list_of(kind: Callable[[str], Any], what: str, choices: Sequence[str] | None = None) -> Any:
    """argparse type: comma-separated list of ``kind`` values (optionally from ``choices``)."""

    def parse(text: str) -> list[Any]:
        items = [t.strip() for t in text.split(",") if t.strip()]
        if not items:
            raise argparse.ArgumentTypeError(f"empty list of {what}")
        out = []
        for t in items:
            try:
                v = kind(t)
            except ValueError:
                raise argparse.ArgumentTypeError(f"{t!r} is not a valid {what}") from None
            if choices is not None and v not in choices:
                raise argparse.ArgumentTypeError(
                    f"unknown {what} {t!r}; choose from {', '.join(choices)}"
                )
            out.append(v)
        return out

    return parse


def _positive_int(text: str) -> int:
    v = int(text)
    if v < 1:
        raise ValueError(text)
    return v


def _nonneg_int(text: str) -> int:
    v = int(text)
    if v < 0:
        raise ValueError(text)
    return v


def _positive_float(text: str) -> float:
    v = float(text)
    if not v > 0:
        raise ValueError(text)
    return v


def _size(text: str) -> tuple[int, int, int]:
    parts = text.lower().split("x")
    if len(parts) != 3:
        raise ValueError(text)
    nx, nu, N = (int(p) for p in parts)
    if min(nx, nu, N) < 1:
        raise ValueError(text)
    return nx, nu, N


def _type(kind: Callable[[str], Any], what: str) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        try:
            return kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a valid {what}") from None

    return parse


def _check_solvers(parser: argparse.ArgumentParser, names: Sequence[str]) -> None:
    from robmpc.backends import available_solvers

    cv = any(n.startswith("cvxpy:") for n in names)
    installed = available_solvers(cvxpy=cv)
    bad = [n for n in names if n not in installed]
    if bad:
        shown = ", ".join(available_solvers(cvxpy=False)) + ", cvxpy:<SOLVER>"
        parser.error(f"unknown or not installed solver(s) {', '.join(bad)}; installed: {shown}")


def _pyplot() -> Any:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # pragma: no cover - plot extra not installed
        return None
    return plt


def _save(fig: Any, path: Path, written: list[Path]) -> None:
    fig.savefig(path, dpi=110, bbox_inches="tight")
    written.append(path)
    import matplotlib.pyplot as plt

    plt.close(fig)


# ---------------------------------------------------------------------------------------------
# study horizon
# ---------------------------------------------------------------------------------------------
def _make_executor(kind: str, workers: int, address: str | None) -> tuple[Any, Any]:
    """(executor for robmpc.sweep, closer)."""
    if kind in ("serial", "thread", "process"):
        if kind == "process":
            from concurrent.futures import ProcessPoolExecutor

            ex = ProcessPoolExecutor(max_workers=workers)
            return ex, ex.shutdown
        if kind == "thread":
            from concurrent.futures import ThreadPoolExecutor

            tx = ThreadPoolExecutor(max_workers=workers)
            return tx, tx.shutdown
        return "serial", lambda: None
    import distributed  # checked by the caller

    if address:
        client = distributed.Client(address)
        return client, client.close
    cluster = distributed.LocalCluster(
        n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
    )
    client = distributed.Client(cluster)

    def close() -> None:
        client.close()
        cluster.close()

    return client, close


def _run_horizon_study(
    *,
    system: str,
    controllers: Sequence[str],
    horizons: Sequence[int],
    w_scales: Sequence[float],
    seeds: Sequence[int],
    solver: str,
    runs: int,
    steps: int,
    region: str,
    executor: str,
    workers: int,
    address: str | None,
    out: Path,
    resume: bool,
    progress: bool | None,
) -> Any:
    import robmpc
    from robmpc.studies import cstr_horizon_point, horizon_point

    func: Callable[..., Any]
    if system == "cstr":
        func = cstr_horizon_point
        grid: dict[str, list[Any]] = {
            "controller": list(controllers),
            "horizon": list(horizons),
            "w_bound": [_CSTR_W * w for w in w_scales],
            "seed": list(seeds),
        }
        fixed: dict[str, Any] = {"runs": runs, "steps": steps}
    else:
        func = horizon_point
        grid = {
            "system": [system],
            "controller": list(controllers),
            "horizon": list(horizons),
            "w_scale": list(w_scales),
            "solver": [solver],
            "seed": list(seeds),
        }
        fixed = {"runs": runs, "steps": steps, "region": region}
    path = out / "study_horizon.jsonl"
    if not resume and path.exists():
        path.unlink()
    ex, close = _make_executor(executor, workers, address)
    try:
        df = robmpc.sweep(
            func, grid, ex, path=path, fixed=fixed, progress=progress, desc="study horizon"
        )
    finally:
        close()
    if "w_bound" in df.columns and "w_scale" not in df.columns:
        df.insert(2, "w_scale", df["w_bound"] / _CSTR_W)
    return df


def _area_table(df: Any, controllers: Sequence[str], value: str = "area") -> str:
    horizons = sorted(set(int(h) for h in df["horizon"]))
    rows = []
    for N in horizons:
        row: list[object] = [N]
        for c in controllers:
            sel = df[(df["controller"] == c) & (df["horizon"] == N)]
            v = float(sel[value].mean()) if len(sel) else float("nan")
            exists = bool(sel["exists"].all()) if len(sel) else False
            row.append(v if exists or value != "area" else 0.0)
        rows.append(row)
    return _format_table(["N", *controllers], rows)


def _study_figures(df: Any, controllers: Sequence[str], out: Path, prefix: str) -> list[Path]:
    plt = _pyplot()
    written: list[Path] = []
    if plt is None:  # pragma: no cover
        return written
    from robmpc.plotting import plot_area_vs_horizon, plot_regions

    base = df[df["seed"] == df["seed"].min()] if "seed" in df else df
    if "w_scale" in base:
        base = base[base["w_scale"] == base["w_scale"].iloc[0]]
    fig, ax = plt.subplots(figsize=(5.5, 4))
    plot_area_vs_horizon(base, ax=ax)
    ax.set_title("feasible-region area vs horizon")
    ax.set_ylabel("area of the feasible region")
    _save(fig, out / f"{prefix}area_vs_horizon.png", written)
    horizons = sorted(set(int(h) for h in base["horizon"]))
    pick = sorted({horizons[0], horizons[len(horizons) // 2], horizons[-1]})
    fig, axes = plt.subplots(1, len(pick), figsize=(4.2 * len(pick), 3.6), squeeze=False)
    for ax, N in zip(axes[0], pick):
        regs = {}
        for c in controllers:
            sel = base[(base["controller"] == c) & (base["horizon"] == N)]
            if len(sel) and "vertices" in sel:
                regs[c] = sel["vertices"].iloc[0] or []
        plot_regions(regs, ax=ax)
        ax.set_title(f"feasible regions, N = {N}")
    _save(fig, out / f"{prefix}regions.png", written)
    if "cost_mean" in base and base["cost_mean"].notna().any():
        fig, ax = plt.subplots(figsize=(5.5, 4))
        plot_area_vs_horizon(base, ax=ax, value="cost_mean")
        ax.set_title("closed-loop cost from x0 (Monte Carlo mean)")
        _save(fig, out / f"{prefix}cost_vs_horizon.png", written)
    return written


def _write_csv(df: Any, path: Path) -> Path:
    flat = df.drop(columns=[c for c in ("vertices",) if c in df.columns])
    flat.to_csv(path, index=False)
    return path


def _cmd_study_horizon(args: argparse.Namespace) -> int:
    if args.executor == "dask":
        try:
            import distributed  # noqa: F401
        except ImportError:
            args._parser.error("--executor dask needs dask.distributed: pip install robmpc[dask]")
    _check_solvers(args._parser, [args.solver])
    from robmpc.studies import CONTROLLERS, NONLINEAR_CONTROLLERS

    allowed = NONLINEAR_CONTROLLERS if args.system == "cstr" else CONTROLLERS
    if args.controllers is None:
        args.controllers = (
            ["sl_mpc", "lipschitz", "lipschitz_prestab", "contraction"]
            if args.system == "cstr"
            else ["mpc", "tightening", "tube"]
        )
    bad = [c for c in args.controllers if c not in allowed]
    if bad:
        args._parser.error(
            f"controller(s) {', '.join(bad)} not available for --system {args.system}; "
            f"choose from {', '.join(allowed)}"
        )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    df = _run_horizon_study(
        system=args.system,
        controllers=args.controllers,
        horizons=args.horizons,
        w_scales=args.w_scales,
        seeds=args.seeds,
        solver=args.solver,
        runs=args.runs,
        steps=args.steps,
        region=args.region,
        executor=args.executor,
        workers=args.workers,
        address=args.dask_address,
        out=out,
        resume=not args.no_resume,
        progress=None if not args.quiet else False,
    )
    how = (
        "ray bisection with the controllers' SQP, inside robmpc.studies.CSTR_REGION, scaled units"
        if args.system == "cstr"
        else "exact projection unless --region rays"
    )
    print(f"Feasible-region area ({args.system}, {how})")
    print(_area_table(df, args.controllers))
    if args.runs > 0:
        print("\nClosed-loop cost from the plant's x0 (mean over runs; nan: x0 infeasible)")
        print(_area_table(df, args.controllers, "cost_mean"))
    csv = _write_csv(df, out / "study_horizon.csv")
    figs = [] if args.no_figures else _study_figures(df, args.controllers, out, "")
    print(f"\n{len(df)} grid points in {time.perf_counter() - t0:.1f} s")
    print(f"CSV: {csv}")
    for f in figs:
        print(f"figure: {f}")
    return 0


# ---------------------------------------------------------------------------------------------
# bench
# ---------------------------------------------------------------------------------------------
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
    from robmpc.benchmarking import (
        compare_solvers,
        load_npz_problems,
        markdown_table,
        mpc_problems,
        parametric_overhead,
        summarize,
    )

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
        from robmpc.plotting import plot_solver_summary

        fig, ax = plt.subplots(figsize=(6, 0.45 * len(summ) + 1.2))
        plot_solver_summary(summ, ax=ax)
        ax.set_title(f"{len(problems)} MPC QPs, preset {preset!r}")
        _save(fig, out / f"{prefix}solvers.png", written)
    return "\n".join(text), written


_ROBMPC_PRESETS = tuple(PRESETS)
_QPBENCHMARK_PRESETS = tuple(QPBENCHMARK_TOLERANCES)


def _default_solvers() -> list[str]:
    from robmpc.backends import available_solvers

    return available_solvers(qpsolvers=False, cvxpy=False)


def _cmd_bench(args: argparse.Namespace) -> int:
    solvers = args.solvers or _default_solvers()
    if solvers in (["all"], ["native"]):
        from robmpc.backends import available_solvers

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


# ---------------------------------------------------------------------------------------------
# demo
# ---------------------------------------------------------------------------------------------
def _demo_tube(out: Path, written: list[Path]) -> str:
    """Rigid-tube ingredients of the Mayne-Seron-Rakovic (2005) double integrator."""
    import numpy as np

    import robmpc
    from robmpc.systems import double_integrator

    system = double_integrator()
    model = system.model
    K, _, poles = robmpc.dlqr(model.A, model.B, system.Q, system.R)
    A_K = model.A - model.B @ K
    W = system.disturbance_set()
    X = system.state_set()
    U = system.input_set()
    Z = robmpc.mrpi_outer(A_K, W, eps=5e-5)
    lines = [
        "Rigid tube of the Mayne-Seron-Rakovic (2005) double integrator",
        f"LQR gain K = {np.array2string(K.ravel(), precision=4)} (u = -K x), "
        f"closed-loop poles {np.array2string(np.abs(poles), precision=4)}",
        f"mRPI outer approximation (Rakovic et al. 2005): s = {Z.s}, alpha = {Z.alpha:.3e}",
        "",
    ]
    rows = []
    for name, S, margin_set in (("state", X, Z), ("input", U, None)):
        for j in range(S.H.shape[0]):
            row = S.H[j]
            margin = Z.support(row) if margin_set is not None else Z.support(-K.T @ row)
            rows.append(
                [
                    name,
                    np.array2string(row, precision=3),
                    float(S.h[j]),
                    float(margin),
                    float(S.h[j] - margin),
                ]
            )
    lines.append(_format_table(["set", "row H_j", "bound h_j", "margin h_Z", "tightened"], rows))
    plt = _pyplot()
    if plt is None:  # pragma: no cover - plot extra not installed
        lines.append("(matplotlib not installed: no figure written; pip install robmpc[plot])")
        return "\n".join(lines)
    fig, ax = plt.subplots(figsize=(5, 4))
    Zp = Z.to_polytope()
    tightened = X.pontryagin_difference(Z)
    box = robmpc.Polytope.box([-10.0, -4.0], [10.0, 4.0])
    X.intersect(box).plot(ax=ax, alpha=0.15, color="C0", label="X")
    tightened.intersect(box).plot(ax=ax, alpha=0.3, color="C1", label="X ⊖ Z")
    Zp.plot(ax=ax, alpha=0.8, color="C3", label="Z (tube cross-section)")
    ax.set_xlabel("x1")
    ax.set_ylabel("x2")
    ax.legend(loc="lower right")
    ax.set_title("Mayne-Seron-Rakovic tube")
    _save(fig, out / "tube_double_integrator.png", written)
    return "\n".join(lines)


def _cmd_demo(args: argparse.Namespace) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    written: list[Path] = []
    workers = args.workers
    print(
        "robmpc demo: how conservative are robust MPC controllers, and how fast are the solvers?\n"
    )
    print(_demo_tube(out, written))
    print(
        "\n1. Conservatism vs horizon on the double integrator (x2 <= 2, |x1| <= 10, |u| <= 1,"
        " |w|_inf <= 0.1)\n   Area of the feasible region (set of initial states with a "
        "feasible problem), exact projection by support LPs;\n   mpc = nominal MPC, "
        "tightening = Chisci et al. 2001, tube = Mayne et al. 2005.\n"
    )
    t0 = time.perf_counter()
    df = _run_horizon_study(
        system="double_integrator",
        controllers=_DEMO_CONTROLLERS,
        horizons=_DEMO_HORIZONS,
        w_scales=[1.0],
        seeds=[0],
        solver="clarabel",
        runs=3,
        steps=15,
        region="projection",
        executor="process" if workers > 1 else "serial",
        workers=workers,
        address=None,
        out=out,
        resume=False,
        progress=False,
    )
    print(_area_table(df, _DEMO_CONTROLLERS))
    print(
        "\n   Closed-loop cost from x0 = (-5, -2), mean of 3 runs with uniform disturbances "
        "(nan: x0 outside the region)\n"
    )
    print(_area_table(df, _DEMO_CONTROLLERS, "cost_mean"))
    written.append(_write_csv(df, out / "study_horizon.csv"))
    written += _study_figures(df, _DEMO_CONTROLLERS, out, "")
    print(
        f"\n   ({len(df)} controllers and regions in {time.perf_counter() - t0:.1f} s on "
        f"{workers} worker(s); robust regions are inside the nominal one, the tube region "
        "saturates as N grows)"
    )
    print("\n2. Solver comparison on random MPC QPs (nx=4, nu=2, N=10 and 20)\n")
    t1 = time.perf_counter()
    text, more = _bench(
        solvers=_default_solvers(),
        sizes=[(4, 2, 10), (4, 2, 20)],
        forms=["sparse", "condensed"],
        seeds=[0, 1],
        preset="default",
        npz_dir=None,
        time_limit=10.0,
        overhead=True,
        out=out,
    )
    print(text)
    written += more
    print(f"\n   (solver comparison in {time.perf_counter() - t1:.1f} s)")
    print(f"\ndemo finished in {time.perf_counter() - start:.1f} s; outputs in {out.resolve()}:")
    for p in written:
        print(("  figure: " if p.suffix == ".png" else "  CSV:    ") + str(p))
    return 0


# ---------------------------------------------------------------------------------------------
# parser
# ---------------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``robmpc`` console script."""
    from robmpc.studies.conservatism import CONTROLLERS, LINEAR_SYSTEMS, NONLINEAR_CONTROLLERS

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
