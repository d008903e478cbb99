"""An oracle path planner that knows the map: shortest paths on a visibility graph (host, NumPy).

Every obstacle, inflated by a clearance (the quad's radius, plus a safety margin for the path a
follower flies), is a convex polygon that contains the inflated shape: a pillar's disk or a box's
rounded rectangle (the Minkowski sum of the box and a disk) with its arcs replaced by the edges of
a circumscribed regular polygon. Between convex polygonal obstacles the shortest path is a
polyline through their vertices (Lozano-Perez & Wesley, 1979), so Dijkstra on the graph of
mutually visible vertices, plus start and goal, gives the exact shortest path among the polygons.
That path is already taut: the grid A* + line-of-sight smoothing it replaces converges to it as
the grid is refined (`tests/test_planner.py` checks it against a grid search).

Against the true inflated shapes the polygon path is longer by at most a factor
tan(pi/n)/(pi/n) on the arcs it wraps (n = `sides`: 1.3 % for the default 16) and never shorter,
so `shortest_path_length` is a tight upper bound of the geometric shortest path.

The graph between obstacle vertices (all-pairs distances) is built once per layout and clearance;
a query only tests start and goal against the vertices.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import pathlib
import pickle
import subprocess
import sys
import tempfile

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra as _csgraph_dijkstra
from scipy.sparse.csgraph import shortest_path as _csgraph_shortest_path
from scipy.spatial import ConvexHull

from uav_rl.layout import Layout

_EPS_M = 1e-6  # polygons shrink by this for visibility, so paths may run along their edges
_CHUNK = 4096  # segments tested at once (bounds the (N, P, E) temporaries)


@dataclasses.dataclass(frozen=True)
class Graph:
    """The visibility graph of a layout's obstacles inflated by `clearance_m`. P polygons with at
    most E edges each (padded with always-satisfied half-planes), V usable vertices."""

    clearance_m: float
    """Least distance (m) from a path to any obstacle surface (up to the polygon slack)."""
    bound_m: float
    """A path keeps |x|, |y| <= bound_m (m)."""
    normals: np.ndarray  # (P, E, 2) outward unit normals of the polygon edges
    offsets: np.ndarray  # (P, E) inside a polygon: normals @ x < offsets for every edge
    bounds: np.ndarray  # (P, 4) each polygon's bounding box: x_min, x_max, y_min, y_max (m)
    nodes: np.ndarray  # (V, 2) polygon vertices outside every other polygon, inside the bound (m)
    prev: np.ndarray  # (V, 2) each node's neighbour before it on its own polygon (m)
    next: np.ndarray  # (V, 2) each node's neighbour after it on its own polygon (m)
    edges: csr_matrix  # (V, V) visibility edges' lengths (m), upper triangle
    dist: np.ndarray | None  # (V, V) shortest-path length between nodes (m), inf if disconnected
    pred: np.ndarray | None  # (V, V) int, predecessor of j on the shortest path from i (-9999)
    # dist and pred are None for a graph built for one query (`build_graph(all_pairs=False)`)


def _circumscribed(radius_m: float, sides: int, phase_rad: float) -> np.ndarray:
    """(sides, 2) vertices of the regular polygon whose edges touch a circle of `radius_m`, the
    first edge's outward normal at angle `phase_rad`."""
    a = phase_rad + (np.arange(sides) + 0.5) * 2 * np.pi / sides
    return radius_m / np.cos(np.pi / sides) * np.stack([np.cos(a), np.sin(a)], -1)


def obstacle_polygons(layout: Layout, clearance_m: float, sides: int = 16) -> list[np.ndarray]:
    """Each obstacle inflated by `clearance_m` (m) as a convex polygon (k, 2), counter-clockwise,
    containing the inflated shape. `sides` must be a multiple of 4 (so box edges stay edges)."""
    if sides % 4 or sides < 8:
        raise ValueError(f"sides must be a multiple of 4, >= 8; got {sides}")
    polys = []
    for b in layout.boxes:
        c, s = np.cos(b.yaw_rad), np.sin(b.yaw_rad)
        local = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]]) * [b.half_x_m, b.half_y_m]
        corners = local @ np.array([[c, s], [-s, c]]) + [b.x_m, b.y_m]
        disk = _circumscribed(clearance_m, sides, b.yaw_rad)  # edges parallel to the sides
        polys.append((corners[:, None] + disk[None]).reshape(-1, 2))
    for p in layout.pillars:
        polys.append([p.x_m, p.y_m] + _circumscribed(p.radius_m + clearance_m, sides, 0.0))
    return [pts[ConvexHull(pts).vertices] for pts in polys]  # 2-D hulls are counter-clockwise


def _half_planes(polys: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    num_edges = max(len(p) for p in polys)
    normals = np.zeros((len(polys), num_edges, 2))
    offsets = np.ones((len(polys), num_edges))  # padding: 0 . x < 1 always holds
    for i, p in enumerate(polys):
        edge = np.roll(p, -1, axis=0) - p
        n = np.stack([edge[:, 1], -edge[:, 0]], -1) / np.linalg.norm(edge, axis=-1)[:, None]
        normals[i, : len(p)] = n
        offsets[i, : len(p)] = np.einsum("ki,ki->k", n, p) - _EPS_M
    return normals, offsets


def _bounds(polys: list[np.ndarray]) -> np.ndarray:
    return np.array([[p[:, 0].min(), p[:, 0].max(), p[:, 1].min(), p[:, 1].max()] for p in polys])


def segments_free(
    normals: np.ndarray,
    offsets: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    bounds: np.ndarray | None = None,
):
    """(N,) bool: whether each segment a[i] -> b[i] ((N, 2) each, m) misses the interior of every
    polygon given as half-planes (P, E, 2), (P, E) (Cyrus-Beck clipping). With the polygons'
    bounding boxes `bounds` (P, 4), only the pairs whose boxes overlap are clipped (the same
    answer; in dense worlds most pairs are far apart)."""
    if bounds is None:
        pairs = np.indices((len(a), len(normals))).reshape(2, -1)
    else:
        lo, hi = np.minimum(a, b), np.maximum(a, b)  # (N, 2)
        near = (lo[:, None, 0] <= bounds[None, :, 1]) & (hi[:, None, 0] >= bounds[None, :, 0])
        near &= (lo[:, None, 1] <= bounds[None, :, 3]) & (hi[:, None, 1] >= bounds[None, :, 2])
        pairs = np.nonzero(near)
    n, q = pairs
    d = b[n] - a[n]  # (K, 2) for the K pairs
    num = offsets[q] - np.einsum("kei,ki->ke", normals[q], a[n])  # (K, E)
    den = np.einsum("kei,ki->ke", normals[q], d)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num / den
    t_in = np.max(np.where(den < 0, t, 0.0), axis=-1)  # (K,)
    t_out = np.min(np.where(den > 0, t, 1.0), axis=-1)
    parallel_out = np.any((den == 0) & (num <= 0), axis=-1)
    hit = (t_in < t_out) & ~parallel_out
    return np.bincount(n[hit], minlength=len(a)) == 0


def _inside_any(normals: np.ndarray, offsets: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """(N,) bool: whether points (N, 2) lie strictly inside any polygon."""
    return np.any(np.all(np.einsum("pei,ni->npe", normals, xy) < offsets[None], -1), -1)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _tangent(xy: np.ndarray, nodes: np.ndarray, prev: np.ndarray, nxt: np.ndarray) -> np.ndarray:
    """(N, V) bool: whether the line from each point xy (N, 2) to each node (V, 2) leaves the
    node's polygon (neighbours `prev`, `nxt` (V, 2)) on one side. Only such lines can be part of a
    shortest path, which bends at a vertex only to wrap around its obstacle."""
    ray = nodes[None] - xy[:, None]  # (N, V, 2)
    c1 = _cross(ray, prev[None] - xy[:, None])
    c2 = _cross(ray, nxt[None] - xy[:, None])
    return c1 * c2 >= -1e-12


def _visible(graph: Graph, xy: np.ndarray) -> np.ndarray:
    """(N, V) bool: which graph nodes each point xy (N, 2) sees along a tangent line."""
    cand = _tangent(xy, graph.nodes, graph.prev, graph.next)
    q, v = np.nonzero(cand)
    free = np.zeros(len(q), bool)
    for k in range(0, len(q), _CHUNK):
        s = slice(k, k + _CHUNK)
        free[s] = segments_free(
            graph.normals, graph.offsets, xy[q[s]], graph.nodes[v[s]], graph.bounds
        )
    out = np.zeros(cand.shape, bool)
    out[q[free], v[free]] = True
    return out


@functools.lru_cache(maxsize=8)
def build_graph(
    layout: Layout,
    clearance_m: float,
    border_m: float = 0.0,
    sides: int = 16,
    all_pairs: bool = True,
) -> Graph:
    """The (reduced) visibility graph of `layout` with obstacles inflated by `clearance_m` (m),
    paths kept `border_m` (m) inside the arena's edge (the env ends an episode when the quad's
    centre leaves the arena, so 0 is the physical limit). Only edges tangent to the polygons at
    both ends are kept (the others are on no shortest path). Cached: layouts are hashable.

    With `all_pairs` (for many queries on one layout) the shortest paths between all nodes are
    solved once; without, `plan` runs one Dijkstra per query (for a world flown once)."""
    polys = obstacle_polygons(layout, clearance_m, sides)
    normals, offsets = _half_planes(polys)
    bounds = _bounds(polys)
    bound = layout.half_extent_m - border_m
    nodes = np.concatenate(polys)
    prev = np.concatenate([np.roll(p, 1, axis=0) for p in polys])
    nxt = np.concatenate([np.roll(p, -1, axis=0) for p in polys])
    keep = ~_inside_any(normals, offsets, nodes) & np.all(np.abs(nodes) <= bound, -1)
    nodes, prev, nxt = nodes[keep], prev[keep], nxt[keep]
    v = len(nodes)
    tangent = _tangent(nodes, nodes, prev, nxt)
    i, j = np.nonzero(np.triu(tangent & tangent.T, 1))
    free = np.zeros(len(i), bool)
    for k in range(0, len(i), _CHUNK):
        s = slice(k, k + _CHUNK)
        free[s] = segments_free(normals, offsets, nodes[i[s]], nodes[j[s]], bounds)
    i, j = i[free], j[free]
    length = np.linalg.norm(nodes[i] - nodes[j], axis=-1)
    keep_edge = length > 0  # as a dense matrix's zeros: no edge
    w = csr_matrix((length[keep_edge], (i[keep_edge], j[keep_edge])), shape=(v, v))
    dist = pred = None
    if all_pairs:
        dist, pred = _csgraph_shortest_path(w, method="D", directed=False, return_predecessors=True)
    return Graph(
        float(clearance_m), float(bound), normals, offsets, bounds, nodes, prev, nxt, w, dist, pred
    )


def _one_query(graph: Graph, su, d_s, gv, d_g) -> list[int] | None:
    """Node chain from a start (seeing nodes `su` at distances `d_s`) to a goal (seen from `gv`
    at `d_g`), by one Dijkstra from a virtual start node V; None if unreachable."""
    v = len(graph.nodes)
    e = graph.edges.tocoo()
    rows = np.concatenate([e.row, e.col, np.full(len(su), v), gv])
    cols = np.concatenate([e.col, e.row, su, np.full(len(gv), v + 1)])
    w = np.concatenate([e.data, e.data, np.maximum(d_s, 1e-12), np.maximum(d_g, 1e-12)])
    g = csr_matrix((w, (rows, cols)), shape=(v + 2, v + 2))
    dist, pred = _csgraph_dijkstra(g, directed=True, indices=v, return_predecessors=True)
    if not np.isfinite(dist[v + 1]):
        return None
    chain = [int(pred[v + 1])]
    while pred[chain[-1]] != v:
        chain.append(int(pred[chain[-1]]))
    return chain[::-1]


def plan(graph: Graph, start_xy: np.ndarray, goal_xy: np.ndarray) -> list[np.ndarray]:
    """Shortest paths for a batch of queries, start_xy and goal_xy (N, 2) in m: a list of N
    waypoint arrays (k_i, 2) from start to goal (k_i >= 2). Raises if a start or goal lies inside
    an inflated obstacle or outside the bound, or the goal cannot be reached."""
    start_xy = np.asarray(start_xy, np.float64).reshape(-1, 2)
    goal_xy = np.asarray(goal_xy, np.float64).reshape(-1, 2)
    ends = np.concatenate([start_xy, goal_xy])
    bad = _inside_any(graph.normals, graph.offsets, ends) | np.any(np.abs(ends) > graph.bound_m, -1)
    if bad.any():
        raise ValueError(
            f"{int(bad.sum())} start/goal points lie within {graph.clearance_m} m of an obstacle "
            f"or outside |x|, |y| <= {graph.bound_m} m"
        )
    direct = segments_free(graph.normals, graph.offsets, start_xy, goal_xy, graph.bounds)
    vis_s, vis_g = _visible(graph, start_xy), _visible(graph, goal_xy)
    paths = []
    for n in range(len(start_xy)):
        if direct[n]:
            paths.append(np.stack([start_xy[n], goal_xy[n]]))
            continue
        su, gv = np.flatnonzero(vis_s[n]), np.flatnonzero(vis_g[n])
        d_s = np.linalg.norm(graph.nodes[su] - start_xy[n], axis=-1)
        d_g = np.linalg.norm(graph.nodes[gv] - goal_xy[n], axis=-1)
        if graph.dist is None:
            chain = _one_query(graph, su, d_s, gv, d_g) if len(su) and len(gv) else None
        else:
            total = d_s[:, None] + graph.dist[np.ix_(su, gv)] + d_g[None]
            chain = None
            if total.size and np.isfinite(total.min()):
                a, b = np.unravel_index(np.argmin(total), total.shape)
                u, chain = su[a], [gv[b]]
                while chain[-1] != u:
                    chain.append(graph.pred[u, chain[-1]])
                chain = chain[::-1]
        if chain is None:
            raise ValueError(f"no path from {start_xy[n]} to {goal_xy[n]}")
        inner = graph.nodes[chain]
        paths.append(np.concatenate([start_xy[n : n + 1], inner, goal_xy[n : n + 1]]))
    return paths


def path_length(path: np.ndarray) -> float:
    """Length (m) of a polyline (k, 2)."""
    return float(np.linalg.norm(np.diff(path, axis=0), axis=-1).sum())


def shortest_path_length(
    layout: Layout, start_xy: np.ndarray, goal_xy: np.ndarray, quad_radius_m: float = 0.3
) -> np.ndarray:
    """(N,) geometric shortest horizontal path length (m) from start_xy to goal_xy (N, 2) for a
    sphere of `quad_radius_m`: obstacles inflated by the radius only, the centre allowed up to the
    arena's edge. The SPL reference l_i; exact up to the polygon slack (module docstring)."""
    graph = build_graph(layout, quad_radius_m, 0.0)
    return np.array([path_length(p) for p in plan(graph, start_xy, goal_xy)])


def pad_paths(paths: list[np.ndarray], num_waypoints: int) -> np.ndarray:
    """(N, num_waypoints, 2): each path padded by repeating its last point (the goal)."""
    longest = max(len(p) for p in paths)
    if longest > num_waypoints:
        raise ValueError(f"a path has {longest} waypoints; num_waypoints={num_waypoints}")
    out = np.empty((len(paths), num_waypoints, 2), np.float32)
    for i, p in enumerate(paths):
        out[i, : len(p)] = p
        out[i, len(p) :] = p[-1]
    return out


def plan_one(layout: Layout, start_xy, goal_xy, clearance_m: float, border_m: float):
    """The shortest path (k, 2) of one query in its own layout, or None if there is none."""
    graph = build_graph(layout, clearance_m, border_m, all_pairs=False)
    try:
        return plan(graph, start_xy, goal_xy)[0]
    except ValueError:
        return None


_PARALLEL_FROM = 64  # queries; below this a process pool costs more than it saves


def plan_each(
    layouts: list[Layout],
    start_xy: np.ndarray,
    goal_xy: np.ndarray,
    clearance_m: float,
    border_m: float = 0.0,
    workers: int | None = None,
) -> list[np.ndarray | None]:
    """Query i (start_xy[i] -> goal_xy[i], (N, 2) m) in its own `layouts[i]` (one world per
    episode): a list of N paths (k_i, 2), None where there is none. Spread over `workers`
    processes (default: every core) when there are many."""
    start_xy = np.asarray(start_xy, np.float64).reshape(-1, 2)
    goal_xy = np.asarray(goal_xy, np.float64).reshape(-1, 2)
    jobs = [
        (lay, s, g, clearance_m, border_m)
        for lay, s, g in zip(layouts, start_xy, goal_xy, strict=True)
    ]
    workers = min(os.cpu_count() or 1, len(jobs) // 16) if workers is None else workers
    if workers <= 1 or len(jobs) < _PARALLEL_FROM:
        return [plan_one(*j) for j in jobs]
    # Fresh interpreters (`uav_rl/plan_worker.py`), not a multiprocessing pool: a fork would
    # copy JAX's threads, and spawn re-imports the caller's __main__ (a script without a main
    # guard would run again in every worker).
    out = [None] * len(jobs)
    with tempfile.TemporaryDirectory() as tmp:
        procs = []
        for i in range(workers):
            path = pathlib.Path(tmp) / f"{i}.pkl"
            path.write_bytes(pickle.dumps(jobs[i::workers]))
            cmd = [sys.executable, "-m", "uav_rl.plan_worker", str(path)]
            env = {**os.environ, "JAX_PLATFORMS": "cpu"}
            procs.append(subprocess.Popen(cmd, stdout=subprocess.DEVNULL, env=env))
        for i, p in enumerate(procs):
            if p.wait():
                raise RuntimeError(f"planner worker {i} failed with status {p.returncode}")
            out[i::workers] = pickle.loads((pathlib.Path(tmp) / f"{i}.pkl").read_bytes())
    return out
