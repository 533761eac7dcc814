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

from robmpc.cli.main import build_parser, main

__all__ = ["build_parser", "main"]
