"""Direct tests of robmpc.plotting (matplotlib's Agg backend, no display).

Each test reads back what was drawn (patch vertices, line data, labels, scales) and compares it
with the set or table it came from.
"""

from __future__ import annotations

import numpy as np
import pytest

matplotlib = pytest.importorskip("matplotlib")
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Polygon as MplPolygon  # noqa: E402

import robmpc  # noqa: E402
from robmpc import plotting  # noqa: E402
from robmpc._geometry import polygon_area, sort_ccw  # noqa: E402
from robmpc.exceptions import DimensionError  # noqa: E402
from robmpc.studies import FeasibleRegion, feasible_region  # noqa: E402


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def _patches(ax) -> list[MplPolygon]:
    return [p for p in ax.patches if isinstance(p, MplPolygon)]


def _same_cycle(V: np.ndarray, W: np.ndarray) -> bool:
    """Do V and W list the same polygon vertices in the same cyclic order?"""
    if V.shape != W.shape:
        return False
    i = int(np.argmin(np.linalg.norm(W - V[0], axis=1)))
    return bool(np.allclose(np.roll(W, -i, axis=0), V, atol=1e-9))


def test_get_axes_returns_the_given_axes_or_a_new_one() -> None:
    fig, ax = plt.subplots()
    assert plotting.get_axes(ax) is ax
    new = plotting.get_axes(None)
    assert new is not ax and new.figure is not fig


def test_plot_polygon_draws_a_patch_with_the_vertices() -> None:
    V = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]])
    _, ax = plt.subplots()
    out = plotting.plot_polygon(V, ax=ax, color="C2", alpha=0.4, label="box")
    assert out is ax
    (patch,) = _patches(ax)
    xy = patch.get_xy()
    np.testing.assert_array_equal(xy[:4], V)  # closed path: the first vertex repeated
    np.testing.assert_array_equal(xy[-1], V[0])
    assert patch.get_label() == "box"
    assert patch.get_fill() and patch.get_alpha() == pytest.approx(0.4)
    # the data limits cover the polygon
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    assert x0 <= 0.0 and x1 >= 2.0 and y0 <= 0.0 and y1 >= 1.0


def test_plot_polygon_unfilled_point_segment_and_bad_shape() -> None:
    _, ax = plt.subplots()
    plotting.plot_polygon(np.eye(3)[:, :2], ax=ax, fill=False)
    (patch,) = _patches(ax)
    assert not patch.get_fill() and patch.get_alpha() is None
    _, ax = plt.subplots()
    plotting.plot_polygon(np.array([[1.0, 2.0], [3.0, 4.0]]), ax=ax)
    assert not _patches(ax)
    (line,) = ax.lines
    np.testing.assert_array_equal(line.get_xydata(), [[1.0, 2.0], [3.0, 4.0]])
    with pytest.raises(DimensionError):
        plotting.plot_polygon(np.zeros((3, 3)), ax=ax)


def test_plot_polytope_draws_its_vertices_counter_clockwise() -> None:
    P = robmpc.Polytope.from_vertices(np.array([[0.0, 0.0], [3.0, 0.0], [1.0, 2.0], [0.5, 0.5]]))
    _, ax = plt.subplots()
    plotting.plot_polytope(P, ax=ax)
    (patch,) = _patches(ax)
    V = patch.get_xy()[:-1]
    assert _same_cycle(V, np.array([[0.0, 0.0], [3.0, 0.0], [1.0, 2.0]]))
    # counter-clockwise: positive signed area
    x, y = V[:, 0], V[:, 1]
    assert 0.5 * (x @ np.roll(y, -1) - y @ np.roll(x, -1)) == pytest.approx(3.0)
    with pytest.raises(DimensionError):
        plotting.plot_polytope(robmpc.Polytope.box(-np.ones(3), np.ones(3)), ax=ax)


def test_plot_ellipsoid_and_plot_set_dispatch() -> None:
    E = robmpc.Ellipsoid(np.array([1.0, -1.0]), np.diag([4.0, 1.0]))
    _, ax = plt.subplots()
    plotting.plot_ellipsoid(E, ax=ax, k=50)
    (patch,) = _patches(ax)
    V = patch.get_xy()[:-1]
    assert V.shape == (50, 2)
    d = V - E.center
    np.testing.assert_allclose(d[:, 0] ** 2 / 4.0 + d[:, 1] ** 2, 1.0, atol=1e-12)
    _, ax = plt.subplots()
    plotting.plot_set(E, ax=ax, k=40)
    assert _patches(ax)[0].get_xy().shape == (41, 2)  # the ellipsoid path, not a polygon
    box = robmpc.Polytope.box([-1.0, -2.0], [1.0, 2.0])
    _, ax = plt.subplots()
    plotting.plot_set(box, ax=ax)
    assert polygon_area(_patches(ax)[0].get_xy()[:-1]) == pytest.approx(8.0)


def test_support_polygon_contains_the_set_and_converges() -> None:
    E = robmpc.Ellipsoid(np.zeros(2), np.eye(2))
    coarse = plotting.support_polygon(E, k=8)
    fine = plotting.support_polygon(E, k=256)
    # outer polygons of the unit disc: area above pi, decreasing to it
    a8, a256 = polygon_area(sort_ccw(coarse)), polygon_area(sort_ccw(fine))
    assert a8 == pytest.approx(8.0 * np.tan(np.pi / 8.0))  # the regular octagon around it
    assert np.pi < a256 < a8 and a256 == pytest.approx(np.pi, rel=1e-3)
    with pytest.raises(DimensionError):
        plotting.support_polygon(robmpc.Ellipsoid(np.zeros(3), np.eye(3)))


def test_plot_regions_largest_first_with_labels_and_empty_entries() -> None:
    small = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    big = 3.0 * small
    _, ax = plt.subplots()
    out = plotting.plot_regions(
        {"small": small, "big": big, "none": np.zeros((0, 2))}, ax=ax, xlabel="a", ylabel="b"
    )
    assert out is ax
    patches = _patches(ax)
    assert [p.get_label() for p in patches] == ["big", "small"]  # largest drawn first
    np.testing.assert_array_equal(patches[0].get_xy()[:3], big)
    assert ax.get_xlabel() == "a" and ax.get_ylabel() == "b"
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert set(legend) == {"big", "small", "none (empty)"}


def test_feasible_region_plot_draws_its_polygon() -> None:
    V = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 2.0], [0.0, 2.0]])
    reg = FeasibleRegion(V, 2.0, "projection", (2.0, 2.0), 0.0, 1, np.zeros(2), np.eye(2))
    _, ax = plt.subplots()
    assert reg.plot(ax=ax, color="C1") is ax
    np.testing.assert_array_equal(_patches(ax)[0].get_xy()[:4], V)
    empty = FeasibleRegion(
        np.zeros((0, 2)), 0.0, "projection", (0.0, 0.0), 0.0, 1, np.zeros(2), np.eye(2)
    )
    _, ax = plt.subplots()
    assert empty.plot(ax=ax) is ax
    assert not ax.patches and not ax.lines


def test_plot_regions_of_a_controller_region() -> None:
    system = robmpc.systems.double_integrator()
    ocp = robmpc.OCP(
        system.model,
        3,
        robmpc.QuadraticCost(system.Q, system.R),
        state_set=system.state_set(),
        input_set=system.input_set(),
    )
    reg = feasible_region(ocp)
    _, ax = plt.subplots()
    plotting.plot_regions({"mpc": reg}, ax=ax)
    (patch,) = _patches(ax)
    assert _same_cycle(patch.get_xy()[:-1], reg.vertices)
    assert polygon_area(patch.get_xy()[:-1]) == pytest.approx(reg.area)


def test_plot_area_vs_horizon_one_sorted_line_per_group() -> None:
    pd = pytest.importorskip("pandas")
    table = pd.DataFrame(
        {
            "controller": ["tube", "mpc", "tube", "mpc", "tube"],
            "horizon": [4, 1, 1, 4, 2],
            "area": [3.0, 5.0, 1.0, 6.0, 2.0],
        }
    )
    _, ax = plt.subplots()
    assert plotting.plot_area_vs_horizon(table, ax=ax, logy=True) is ax
    lines = {line.get_label(): line for line in ax.lines}
    assert set(lines) == {"tube", "mpc"}
    np.testing.assert_array_equal(lines["tube"].get_xdata(), [1, 2, 4])
    np.testing.assert_array_equal(lines["tube"].get_ydata(), [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(lines["mpc"].get_ydata(), [5.0, 6.0])
    assert ax.get_xlabel() == "horizon N" and ax.get_ylabel() == "area"
    assert ax.get_yscale() == "log"


def test_plot_solver_summary_bars_sorted_with_success_labels() -> None:
    pd = pytest.importorskip("pandas")
    summary = pd.DataFrame(
        {"sgm_time": [2.0, 0.5, 8.0], "success_rate": [100.0, 90.0, 50.0]},
        index=["osqp", "daqp", "slow"],
    )
    _, ax = plt.subplots()
    assert plotting.plot_solver_summary(summary, ax=ax) is ax
    widths = [b.get_width() for b in ax.patches]
    assert widths == [0.5, 2.0, 8.0]
    assert [t.get_text() for t in ax.get_yticklabels()] == ["daqp", "osqp", "slow"]
    assert [t.get_text().strip() for t in ax.texts] == ["90% ok", "100% ok", "50% ok"]
    assert ax.get_xscale() == "log" and ax.yaxis_inverted()
