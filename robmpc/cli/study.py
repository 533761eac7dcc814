"""``robmpc study horizon``: the conservatism sweep over horizons and controllers."""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from pathlib import Path
from typing import Any

from robmpc.cli.common import _check_solvers, _format_table, _pyplot, _save
from robmpc.plotting import plot_area_vs_horizon, plot_regions
from robmpc.studies import (
    CONTROLLERS,
    NONLINEAR_CONTROLLERS,
    cstr_horizon_point,
    horizon_point,
    sweep,
)

_CSTR_W = 1e-4  # disturbance bound of the CSTR study at --w-scales 1 (scaled units)


def _make_executor(kind: str, workers: int, address: str | None) -> tuple[Any, Any]:
    """(executor for robmpc.sweep, closer)."""
    if kind in ("serial", "thread", "process"):
        if kind == "process":
            ex = ProcessPoolExecutor(max_workers=workers)
            return ex, ex.shutdown
        if kind == "thread":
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
        df = sweep(func, grid, ex, path=path, fixed=fixed, progress=progress, desc="study horizon")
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
