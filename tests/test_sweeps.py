"""robmpc.sweep: same results with serial, process-pool and dask execution; resuming skips
finished points (calls counted)."""

from __future__ import annotations

import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import robmpc
from robmpc.studies import grid_points, horizon_point, load_results, point_key

# one xdist worker for the module: the serial reference table is computed once
pytestmark = pytest.mark.xdist_group(name="sweeps")

GRID = {"controller": ["mpc", "tube"], "horizon": [3, 6], "seed": [0, 1]}
FIXED = {"runs": 2, "steps": 8, "keep_vertices": False}
TIMING = ["elapsed", "build_time", "region_time", "solve_time_median"]


def _results(df: pd.DataFrame) -> pd.DataFrame:
    return df.drop(columns=TIMING).reset_index(drop=True)


@pytest.fixture(scope="module")
def serial() -> pd.DataFrame:
    return robmpc.sweep(horizon_point, GRID, "serial", fixed=FIXED)


def test_grid_order_and_columns(serial):
    assert list(serial[["controller", "horizon", "seed"]].itertuples(index=False, name=None)) == [
        (c, n, s) for c in GRID["controller"] for n in GRID["horizon"] for s in GRID["seed"]
    ]
    assert {"area", "cost_mean", "key", "elapsed"} <= set(serial.columns)
    # seeds change the Monte Carlo cost only where the closed loop runs
    mpc6 = serial[(serial.controller == "mpc") & (serial.horizon == 6)]
    assert mpc6.cost_mean.nunique() == 2
    assert mpc6.area.nunique() == 1


def test_process_pool_gives_identical_results(serial, tmp_path):
    with ProcessPoolExecutor(max_workers=2) as ex:
        pooled = robmpc.sweep(horizon_point, GRID, ex, fixed=FIXED, path=tmp_path / "p.jsonl")
    pd.testing.assert_frame_equal(_results(pooled), _results(serial))
    # and the default executor (a local process pool created by sweep)
    small = {"controller": ["mpc"], "horizon": [6], "seed": [0, 1]}
    default = robmpc.sweep(horizon_point, small, fixed=FIXED, max_workers=2)
    expect = serial[(serial.controller == "mpc") & (serial.horizon == 6)]
    pd.testing.assert_frame_equal(_results(default), _results(expect))


def test_dask_local_cluster_gives_identical_results(serial):
    distributed = pytest.importorskip("distributed")
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        on_dask = robmpc.sweep(horizon_point, GRID, client, fixed=FIXED)
        # the points really ran in the workers' processes
        workers = client.run(lambda: __import__("os").getpid())
    assert len(workers) == 2
    pd.testing.assert_frame_equal(_results(on_dask), _results(serial))


CALLS: list[dict] = []


def counting(a: int, b: str, fail_at: int | None = None) -> dict:
    """A cheap study function that records its calls (serial executor: same process)."""
    CALLS.append({"a": a, "b": b})
    if fail_at is not None and len(CALLS) == fail_at:
        raise KeyboardInterrupt("simulated interruption")
    rng = np.random.default_rng(a)
    return {"value": float(rng.normal()), "label": f"{b}{a}"}


def test_resume_skips_finished_points(tmp_path: Path):
    grid = {"a": [1, 2, 3], "b": ["x", "y"]}
    path = tmp_path / "sweep.jsonl"
    CALLS.clear()
    with pytest.raises(KeyboardInterrupt):
        robmpc.sweep(counting, grid, "serial", path=path, fixed={"fail_at": 4})
    assert len(CALLS) == 4
    assert len(load_results(path)) == 3  # the interrupted point was not recorded
    done = [tuple(r["point"].values()) for r in load_results(path).values()]
    CALLS.clear()
    df = robmpc.sweep(counting, grid, "serial", path=path)
    assert len(CALLS) == 3
    assert not {(c["a"], c["b"]) for c in CALLS} & set(done)
    assert len(df) == 6 and df["key"].is_unique
    # complete: a third run computes nothing and returns the same table
    CALLS.clear()
    again = robmpc.sweep(counting, grid, "serial", path=path)
    assert CALLS == []
    pd.testing.assert_frame_equal(again, df)
    # the values equal a fresh computation without a file
    fresh = robmpc.sweep(counting, grid, "serial")
    pd.testing.assert_frame_equal(fresh.drop(columns="elapsed"), df.drop(columns="elapsed"))


def test_resume_tolerates_a_truncated_last_line(tmp_path: Path):
    path = tmp_path / "s.jsonl"
    grid = {"a": [1, 2], "b": ["x"]}
    robmpc.sweep(counting, grid, "serial", path=path)
    text = path.read_text().splitlines()
    path.write_text(text[0] + "\n" + text[1][:10])  # killed while writing point 2
    CALLS.clear()
    df = robmpc.sweep(counting, grid, "serial", path=path)
    assert [c["a"] for c in CALLS] == [2]
    assert len(df) == 2
    recs = [json.loads(line) for line in path.read_text().splitlines() if line.endswith("}")]
    assert {r["key"] for r in recs} == {point_key(p, counting) for p in grid_points(grid)}


def test_bad_arguments_are_clear():
    with pytest.raises(robmpc.exceptions.OptionError, match="executor"):
        robmpc.sweep(counting, {"a": [1], "b": ["x"]}, "gpu")
    with pytest.raises(robmpc.exceptions.ValidationError, match="list of values"):
        robmpc.sweep(counting, {"a": 1, "b": ["x"]}, "serial")
    with pytest.raises(robmpc.exceptions.ValidationError, match="JSON scalar"):
        grid_points([{"a": object()}])
    with pytest.raises(robmpc.exceptions.ValidationError, match="duplicate"):
        robmpc.sweep(counting, [{"a": 1, "b": "x"}, {"a": 1, "b": "x"}], "serial")
