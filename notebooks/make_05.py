"""Write notebooks/05_robust_paradigms.ipynb (no outputs stored).

Run ``.venv/bin/python notebooks/make_05.py``; the test suite executes the notebook.
"""

from __future__ import annotations

from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

CELLS: list[tuple[str, str]] = [
    (
        "md",
        r"""# The robust paradigms side by side

`robmpc.studies.paradigms.paradigm_study` runs every controller of its registry
(`PARADIGMS`) on one plant and tabulates, per horizon:

- the **feasible-region area** in the plane of the first two states: exact by projection
  (support LPs) where the controller's problem is a QP with a polyhedral feasible set, and by
  rays refined to a **proven** relative error otherwise (docs/theory.md §12; the bounds rest on
  the region being convex, which the nonlinear controllers' regions are assumed to be);
- the **closed-loop cost** over Monte Carlo runs with disturbances at the vertices of $W$;
- the **empirical violation rate** per closed-loop step, with its one-sided 95 %
  Clopper-Pearson bound;
- the **median solve time** per step.

Plants: the double integrator, two zoo plants (`dc_motor`, `oscillating_masses_2`, regions in
the plane of their first two states through the origin) and the CSTR (successive-linearization
controllers, tubes estimated over `CSTR_REGION`). The linear `lipschitz`, `lipschitz_prestab`
and `contraction` entries are nominal MPC on the margins of those tubes without robust
terminal sets (so `robust=False`), as in notebook 01. `ROBMPC_NOTEBOOK_SCALE=large` widens the
horizon grids and adds the four-state plant.""",
    ),
    (
        "code",
        r"""import os
import time

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from robmpc.studies.paradigms import PARADIGMS, paradigm_study

SCALE = os.environ.get("ROBMPC_NOTEBOOK_SCALE", "small")
small = SCALE == "small"
PLANTS = {
    "double_integrator": dict(horizons=[2, 4, 6] if small else list(range(1, 13)), x0=[-3.0, -1.0]),
    "dc_motor": dict(horizons=[2, 4] if small else [1, 2, 3, 4, 6, 8, 10], x0=None),
    "cstr": dict(horizons=[5, 10] if small else [3, 5, 7, 10, 12, 15], x0=None),
}
if not small:
    PLANTS["oscillating_masses_2"] = dict(horizons=[2, 4, 6, 8], x0=[0.5, -0.5, 0.0, 0.0])
RUNS, STEPS = (2, 12) if small else (10, 30)
print("scale:", SCALE)
for p in PARADIGMS.values():
    print(f"{p.name:22s} {p.kind:9s} robust={p.robust!s:5s} {p.description}")""",
    ),
    (
        "code",
        r"""tables = {}
for plant, cfg in PLANTS.items():
    t0 = time.perf_counter()
    tables[plant] = paradigm_study(
        plant, cfg["horizons"], runs=RUNS, steps=STEPS, x0=cfg["x0"], area_tol=0.01
    )
    print(f"{plant}: {len(tables[plant])} rows in {time.perf_counter() - t0:.1f} s")
df = pd.concat(tables.values(), ignore_index=True)
cols = ["system", "paradigm", "horizon", "exists", "area", "area_error", "area_method",
        "cost_mean", "violation_rate", "violation_rate_upper", "solve_time_median"]
df[cols].round(5)""",
    ),
    (
        "md",
        r"""Every ray region in the table carries its proven error; the tolerance was 1 % of the
area (`area_relative_error`, and `area_converged` says whether the budget of checks sufficed).""",
    ),
    (
        "code",
        r"""rays = df[df.area_method == "rays"]
print(rays[["system", "paradigm", "horizon", "area_lower", "area_upper", "area_relative_error",
            "area_checks", "area_converged"]].round(5).to_string())
assert ((rays.area_relative_error <= 0.01 + 1e-12) | ~rays.area_converged).all()""",
    ),
    (
        "code",
        r"""def figure(quantity, ylabel, logy=False):
    fig, axes = plt.subplots(1, len(tables), figsize=(4.2 * len(tables), 3.4))
    for ax, (plant, t) in zip(np.atleast_1d(axes), tables.items()):
        for name, g in t.groupby("paradigm", sort=False):
            g = g[g.exists].sort_values("horizon")
            if quantity == "area" and (g.area_method == "rays").any():
                ax.errorbar(g.horizon, g.area, yerr=[0 * g.area, g.area_error], marker="o",
                            capsize=3, label=name)
            else:
                ax.plot(g.horizon, g[quantity], marker="o", label=name)
        ax.set_title(plant)
        ax.set_xlabel("horizon N")
        ax.legend(fontsize=7)
        if logy:
            ax.set_yscale("log")
    np.atleast_1d(axes)[0].set_ylabel(ylabel)
    fig.tight_layout()
    return fig


figure("area", "feasible-region area");""",
    ),
    ("code", r"""figure("cost_mean", "closed-loop cost (mean over runs)");"""),
    ("code", r"""figure("violation_rate", "violations per step (vertex disturbances)");"""),
    ("code", r"""figure("solve_time_median", "median solve time per step [s]", logy=True);"""),
    (
        "md",
        r"""The robust paradigms (`robust=True`: constraint tightening, the rigid tube and the
nonlinear tubes) must show no violation under vertex disturbances; the nominal ones may.

On the CSTR the ray tests are the controllers' own converged SQP steps with the study's QP
backend (clarabel). With OSQP, linearized QPs near the boundary end at the iteration limit
instead of a certificate; such tests count as infeasible (`area_uncertain`), and in our runs
they made the regions look smaller than they are.""",
    ),
    (
        "code",
        r"""rob = df[df.robust & df.exists & (df.steps_run > 0)]
print("robust rows with a closed loop:", len(rob), " violations:", int(rob.violations.sum()))
assert int(rob.violations.sum()) == 0""",
    ),
]


def main() -> None:
    nb = new_notebook()
    nb.cells = [
        new_markdown_cell(src) if kind == "md" else new_code_cell(src) for kind, src in CELLS
    ]
    nb.metadata["kernelspec"] = {
        "display_name": "Python 3",
        "language": "python",
        "name": "python3",
    }
    out = Path(__file__).with_name("05_robust_paradigms.ipynb")
    nbformat.write(nb, out)
    print("wrote", out)


if __name__ == "__main__":
    main()
