"""The visibility-graph planner against the map, the straight line, and a grid search."""

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from uav_rl import planner
from uav_rl.layout import DEFAULT_LAYOUT as LAYOUT

QUAD_RADIUS_M = 0.3
# Corner-to-corner queries whose straight lines the field of obstacles blocks, and one clear one.
STARTS = np.array([[-12.0, 12.0], [-12.5, 12.5], [12.0, -12.0], [-12.0, 0.0], [-12.0, 12.0]])
GOALS = np.array([[12.0, -12.0], [12.0, 12.0], [-12.0, -12.0], [12.0, 1.0], [-12.0, 10.0]])


def _sample_polyline(path, step_m=0.02):
    pts = [
        a + np.linspace(0, 1, max(2, int(np.linalg.norm(b - a) / step_m)))[:, None] * (b - a)
        for a, b in zip(path[:-1], path[1:], strict=True)
    ]
    return np.concatenate(pts)


@pytest.mark.parametrize("clearance_m", [QUAD_RADIUS_M, 0.8])
def test_paths_avoid_inflated_obstacles(clearance_m):
    graph = planner.build_graph(LAYOUT, clearance_m, 0.0)
    for path, s, g in zip(planner.plan(graph, STARTS, GOALS), STARTS, GOALS, strict=True):
        np.testing.assert_allclose(path[0], s)
        np.testing.assert_allclose(path[-1], g)
        pts = _sample_polyline(path)
        assert LAYOUT.clearance(pts).min() >= clearance_m - 1e-6
        assert np.abs(pts).max() <= LAYOUT.half_extent_m


def test_no_shorter_than_the_straight_line_and_equal_when_clear():
    lengths = planner.shortest_path_length(LAYOUT, STARTS, GOALS, QUAD_RADIUS_M)
    straight = np.linalg.norm(GOALS - STARTS, axis=-1)
    assert np.all(lengths >= straight - 1e-9)
    assert np.all(lengths[:4] > straight[:4] + 0.01)  # blocked
    assert lengths[4] == pytest.approx(straight[4])  # clear: the straight line itself


def test_a_bigger_margin_never_shortens_the_path():
    tight = planner.shortest_path_length(LAYOUT, STARTS, GOALS, QUAD_RADIUS_M)
    wide = [
        planner.path_length(p)
        for p in planner.plan(planner.build_graph(LAYOUT, 0.8), STARTS, GOALS)
    ]
    assert np.all(np.array(wide) >= tight - 1e-9)


def _grid_shortest(start, goal, clearance_m, cell_m=0.1):
    """Reference: Dijkstra on a 16-connected grid of free cells (centres clear by clearance_m),
    each move checked at 5 points along it. Overestimates free-space distances by <= 2.7 %."""
    h = LAYOUT.half_extent_m
    xs = np.arange(-h + cell_m / 2, h, cell_m)
    n = len(xs)
    moves = [(1, 0), (0, 1), (1, 1), (1, -1), (2, 1), (1, 2), (2, -1), (1, -2)]
    ii, jj = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    rows, cols, w = [], [], []
    for di, dj in moves:
        i2, j2 = ii + di, jj + dj
        ok = (i2 >= 0) & (i2 < n) & (j2 >= 0) & (j2 < n)
        a, b = ii[ok], jj[ok]
        c, d = i2[ok], j2[ok]
        good = np.ones(len(a), bool)
        for t in np.linspace(0, 1, 5):
            p = np.stack([xs[0] + cell_m * (a + t * di), xs[0] + cell_m * (b + t * dj)], -1)
            good &= LAYOUT.clearance(p) >= clearance_m
        rows.append((a * n + b)[good])
        cols.append((c * n + d)[good])
        w.append(np.full(good.sum(), cell_m * np.hypot(di, dj)))
    graph = coo_matrix(
        (np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))), (n * n,) * 2
    )
    cell = lambda p: int(round((p[0] - xs[0]) / cell_m)) * n + int(round((p[1] - xs[0]) / cell_m))
    return dijkstra(graph, directed=False, indices=cell(start))[cell(goal)]


def test_matches_a_grid_search():
    s, g = np.array([-12.05, 12.05]), np.array([12.05, -12.05])  # on cell centres
    exact = planner.shortest_path_length(LAYOUT, s[None], g[None], QUAD_RADIUS_M)[0]
    grid = _grid_shortest(s, g, QUAD_RADIUS_M)
    assert grid * 0.97 <= exact <= grid * 1.005


def test_rejects_a_start_inside_an_obstacle():
    box = LAYOUT.boxes[0]
    with pytest.raises(ValueError, match="within"):
        planner.plan(
            planner.build_graph(LAYOUT, QUAD_RADIUS_M), [[box.x_m, box.y_m]], [[0.0, 12.0]]
        )


def test_pad_paths_repeats_the_goal():
    out = planner.pad_paths([np.zeros((2, 2)), np.ones((3, 2))], 5)
    assert out.shape == (2, 5, 2)
    np.testing.assert_array_equal(out[1, 2:], 1.0)
    with pytest.raises(ValueError):
        planner.pad_paths([np.zeros((6, 2))], 5)
