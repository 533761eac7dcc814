"""``robmpc demo``: the first study a new user runs (conservatism, the tube, solvers)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from robmpc.cli.bench import _bench, _default_solvers
from robmpc.cli.common import _format_table, _pyplot, _save
from robmpc.cli.study import _area_table, _run_horizon_study, _study_figures, _write_csv
from robmpc.lqr import dlqr
from robmpc.sets import Polytope, mrpi_outer
from robmpc.systems import double_integrator

_DEMO_HORIZONS = (1, 2, 4, 8, 12, 16)
_DEMO_CONTROLLERS = ("mpc", "tightening", "tube")


def _demo_tube(out: Path, written: list[Path]) -> str:
    """Rigid-tube ingredients of the Mayne-Seron-Rakovic (2005) double integrator."""
    system = double_integrator()
    model = system.model
    K, _, poles = dlqr(model.A, model.B, system.Q, system.R)
    A_K = model.A - model.B @ K
    W = system.disturbance_set()
    X = system.state_set()
    U = system.input_set()
    Z = mrpi_outer(A_K, W, eps=5e-5)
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
    box = Polytope.box([-10.0, -4.0], [10.0, 4.0])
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
