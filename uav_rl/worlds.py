"""Worlds: the obstacle field and the start and goal of an episode, drawn on the device.

A `World` is a pytree of fixed-size arrays (boxes, pillars, each with a validity mask, so the
number of obstacles varies from world to world while every shape stays static), so a batch of
envs holds one world each and `sample_world` is jit-able and vmappable. Families by name in
`FAMILIES`:

- `"paper"`: a fixed `Layout` (`WorldConfig.layout`; by default `DEFAULT_LAYOUT`, the paper's
  world) with start and goal drawn from the split's rim rectangles, exactly as before worlds
  existed. Its geometry is compiled into the MuJoCo model and the sensor reads it as constants.
- `"random"`: a uniform scatter of boxes (random sizes and yaw) and capsule pillars over the
  arena; the family the random-world policy trains on.
- `"forest"`: dense pillars of mixed radii; held out (never trained on in the reported figures).
- `"city"`: a jittered grid of blocks with streets between them; held out.
- `"dense"`: a scatter of many more boxes and pillars, most flights rim to rim (25-40 m).
- `"walls"`: rows of long thin walls across the arena, each with gaps that never line up with
  the next row's, the start before the first row and the goal beyond the last, so the straight
  line is blocked and the quad must detour sideways through the gaps.
- `"maze"`: a random spanning-tree maze of corridors on a coarse grid, start and goal in cells
  far apart along the maze; held out.
- `"mix"`: each world one of `mixture`'s families, drawn by weight from the world's id (the
  paper map among them, a sampled `World` of its layout); by default paper, random, dense and
  walls, never a held-out family.

For the scatter and city families, start and goal lie anywhere in the arena (`edge_margin_m`
inside its edge; with `rim_to_rim`, on opposite rims), at least `min_start_goal_m` apart; walls
and maze place them by their structure. In every sampled family, every obstacle that comes within
`clearance_m` of the start or the goal is dropped from the world (its mask cleared), so each
episode starts and ends in the open (walls and maze keep their walls that far by construction).

Train and test worlds never meet: an env draws a world id, an int whose lowest bit is its split
(0 train, 1 test), and the world is a function of its id alone (`world_from_id`). A test-split
env therefore only ever sees worlds that no training env can draw.

`WorldConfig`, how a family's worlds are drawn, lives in `config.py` beside the env's config
(configs import nothing that draws), and is re-exported here.

`Worlds` is what an env holds, one interface for the fixed and the sampled families
(`make_worlds`): it draws an episode's world, hands the sensor and the collision test the
episode's geometry, gives a world's host `Layout` and plans shortest paths in it. `to_layout`
turns one sampled world into a host `Layout`, so that `make_env(world=of_layout(layout))` is a
fixed-world env of that same world (scene, renderer, planner and plots all work on it).
"""

from __future__ import annotations

import abc
import functools
import math
import os
from typing import TYPE_CHECKING

import jax
import jax.numpy as jp
import numpy as np
from flax import struct

from uav_rl import planner, sensor, task
from uav_rl.config import FAMILIES, HELD_OUT, WALLS_BAND_M, WorldConfig  # noqa: F401 (re-exported)
from uav_rl.layout import SPLITS, Box, Layout, Pillar, Rect, box_distance
from uav_rl.validation import check

if TYPE_CHECKING:
    import mujoco

_AWAY_M = 1000.0
"""Depth below the floor (m) where an invalid obstacle is put for the sensor and the collision
test: no ray within range and no hull above the floor can reach it, so they need no mask."""

_CANDIDATES = 32  # goal candidates per world; the farthest corner if none is far enough

RIM_STREAM = 0x121
"""`fold_in` constant of a world's rim-to-rim draws (`WorldConfig.rim_to_rim`), drawn only
where it is on."""
MIX_STREAM = 0x313
"""`fold_in` constant of a mixture world's family draw (`family_index`)."""
_PAD_M = 0.5  # half size, radius (m) of the invalid slots that pad a mixture's components


@struct.dataclass
class World:
    """One episode's world (or a batch of them, with leading axes on every array)."""

    box_xy: jax.Array  # (B, 2) m, centre
    box_half: jax.Array  # (B, 2) m, half sizes along the box's own x and y
    box_yaw: jax.Array  # (B,) rad
    box_height: jax.Array  # (B,) m; boxes stand on the floor
    box_valid: jax.Array  # (B,) bool
    pillar_xy: jax.Array  # (P, 2) m
    pillar_radius: jax.Array  # (P,) m
    pillar_height: jax.Array  # (P,) m, top of the capsule
    pillar_valid: jax.Array  # (P,) bool
    start: jax.Array  # (2,) m, start xy
    goal: jax.Array  # (2,) m, goal xy
    id: jax.Array  # () int32: the world's id (`world_from_id`); -1 for a fixed layout
    half_extent_m: float = struct.field(pytree_node=False, default=15.0)

    @property
    def num_obstacles(self) -> jax.Array:
        """Valid obstacles (...,)."""
        return jp.sum(self.box_valid, -1) + jp.sum(self.pillar_valid, -1)


def family(name_or_config: str | os.PathLike | WorldConfig) -> WorldConfig:
    """The `WorldConfig` of a family name (its defaults), of a world file (a path: the fixed
    world of its layout, `world_files.load`), or the config itself: where a family name is
    checked (ConfigError naming `EnvConfig.world` for an unknown one; `WorldFileError` for a
    bad file)."""
    if isinstance(name_or_config, WorldConfig):
        return name_or_config
    if name_or_config not in FAMILIES:
        from uav_rl import world_files  # only where a file is read

        if world_files.is_world_path(name_or_config):
            return of_layout(world_files.load(name_or_config))
    check(
        "EnvConfig",
        name_or_config in FAMILIES,
        "world",
        f"one of {tuple(FAMILIES)}, a world file (.json, .yaml, .xml) or a WorldConfig",
        name_or_config,
    )
    return FAMILIES[name_or_config]


def of_layout(layout: Layout) -> WorldConfig:
    """The fixed family ("paper") flying `layout` in every episode."""
    return FAMILIES["paper"].replace(layout=layout)


# --- sampling ------------------------------------------------------------------------------


def _box_clearance(xy, half, yaw, p):
    """Horizontal distance (B,) from point p (2,) to each box's surface (negative inside)."""
    c, s = jp.cos(yaw), jp.sin(yaw)
    rel = p - xy
    local = jp.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]], -1)
    return box_distance(local, half, jp)


def _start_goal(key: jax.Array, c: WorldConfig):
    """Start and goal (2,) each: uniform in the arena less its margins, at least
    `min_start_goal_m` apart (the first far-enough of `_CANDIDATES` uniform goals; the corner
    farthest from the start if none is)."""
    k_start, k_goal = jax.random.split(key)
    a = c.half_extent_m - c.edge_margin_m
    start = jax.random.uniform(k_start, (2,), minval=-a, maxval=a)
    cand = jax.random.uniform(k_goal, (_CANDIDATES, 2), minval=-a, maxval=a)
    far = jp.linalg.norm(cand - start, axis=-1) >= c.min_start_goal_m
    corner = jp.where(start >= 0, -a, a)
    goal = jp.where(jp.any(far), cand[jp.argmax(far)], corner)
    if c.rim_to_rim > 0:  # a static switch: off, no further numbers are drawn
        start, goal = _rim_to_rim(jax.random.fold_in(key, RIM_STREAM), c, start, goal)
    return start, goal


def _rim_to_rim(key: jax.Array, c: WorldConfig, start: jax.Array, goal: jax.Array):
    """(start, goal) (2,) each: with probability `rim_to_rim` a rim-to-rim pair, else the
    given ones. The start's side of the arena is uniform over the four, the goal's the opposite
    one; each lies `edge_margin_m` to 2 x `edge_margin_m` inside its edge, uniform along it."""
    k_on, k_side, k_along, k_depth = jax.random.split(key, 4)
    a = c.half_extent_m - c.edge_margin_m
    side = jax.random.randint(k_side, (), 0, 4)  # start on the west, east, south, north side
    along = jax.random.uniform(k_along, (2,), minval=-a, maxval=a)
    depth = jax.random.uniform(k_depth, (2,), minval=a - c.edge_margin_m, maxval=a)
    normal = jp.where(side % 2 == 0, -1.0, 1.0) * depth * jp.array([1.0, -1.0])  # start, goal
    across_x = side < 2  # west/east: the normal coordinate is x
    rim = jp.where(across_x, jp.stack([normal, along], -1), jp.stack([along, normal], -1))
    on = jax.random.bernoulli(k_on, c.rim_to_rim)
    return jp.where(on, rim[0], start), jp.where(on, rim[1], goal)


def _scatter(key: jax.Array, c: WorldConfig):
    """Boxes and pillars uniform over the arena: (box fields, pillar fields) before clearing."""
    k = jax.random.split(key, 7)
    b, p, h = c.max_boxes, c.max_pillars, c.half_extent_m
    nb = jax.random.randint(k[0], (), c.num_boxes[0], c.num_boxes[1] + 1)
    npl = jax.random.randint(k[1], (), c.num_pillars[0], c.num_pillars[1] + 1)
    box_xy = jax.random.uniform(k[2], (b, 2), minval=-h, maxval=h)
    box_half = jax.random.uniform(k[3], (b, 2), minval=c.box_half_m[0], maxval=c.box_half_m[1])
    yaw = jax.random.uniform(k[4], (b,), minval=-jp.pi, maxval=jp.pi) * c.box_yaw
    pil_xy = jax.random.uniform(k[5], (p, 2), minval=-h, maxval=h)
    radius = jax.random.uniform(
        k[6], (p,), minval=c.pillar_radius_m[0], maxval=c.pillar_radius_m[1]
    )
    return (box_xy, box_half, yaw, jp.arange(b) < nb), (pil_xy, radius, jp.arange(p) < npl)


def _grid(key: jax.Array, c: WorldConfig):
    """A building per block of a `city_blocks`^2 grid (each present with `city_fill`), sized and
    shifted inside its block so that every street keeps this world's width."""
    k_street, k_size, k_jit, k_fill = jax.random.split(key, 4)
    n, cell = c.city_blocks, c.cell_m
    centres = -c.half_extent_m + cell * (jp.arange(n) + 0.5)
    cx, cy = jp.meshgrid(centres, centres, indexing="ij")
    street = jax.random.uniform(k_street, (), minval=c.city_street_m[0], maxval=c.city_street_m[1])
    room = (cell - street) / 2  # the largest half size that keeps the street
    half = room * jax.random.uniform(k_size, (n * n, 2), minval=0.5, maxval=1.0)
    shift = jax.random.uniform(k_jit, (n * n, 2), minval=-1.0, maxval=1.0)
    xy = jp.stack([cx.ravel(), cy.ravel()], -1) + shift * jp.minimum(c.city_jitter_m, room - half)
    present = jax.random.uniform(k_fill, (n * n,)) < c.city_fill
    empty = jp.zeros((0, 2)), jp.zeros((0,)), jp.zeros((0,), bool)
    return (xy, half, jp.zeros(n * n), present), empty


def _walls(key: jax.Array, c: WorldConfig):
    """Rows of walls across the arena with gaps (`walls_*`), the start before the first row and
    the goal beyond the last, the whole turned by a multiple of 90 degrees: (start, goal, box
    fields, pillar fields) before clearing. Row r of a world's n is (G + 1) box slots: the
    walls between its g gaps and the arena's edges, from edge to edge. The goal is the first of
    `_CANDIDATES` whose straight line from the start meets a wall (the first if none does)."""
    k = jax.random.split(key, 10)
    rows_max, gaps_max = c.walls_rows[1], c.walls_gaps[1]
    h, a, t = c.half_extent_m, c.half_extent_m - c.edge_margin_m, c.wall_thickness_m
    n = jax.random.randint(k[0], (), c.walls_rows[0], rows_max + 1)
    g = jax.random.randint(k[1], (), c.walls_gaps[0], gaps_max + 1)
    r = jp.arange(rows_max)
    reach = c.walls_reach_m
    row_y = jp.where(n > 1, -reach + 2 * reach * r / jp.maximum(n - 1, 1), 0.0)  # (R,)
    # gap j of row r lies in section 2j + parity_r of the row's 2g, the parity alternating
    parity = (r + jax.random.randint(k[2], (), 0, 2)) % 2  # (R,)
    section = h / g
    width = jax.random.uniform(
        k[3], (rows_max, gaps_max), minval=c.walls_gap_m[0], maxval=c.walls_gap_m[1]
    )
    j = jp.arange(gaps_max)
    low = -h + (2 * j + parity[:, None]) * section + 0.5 + width / 2  # (R, G) least centre
    centre = low + jax.random.uniform(k[4], (rows_max, gaps_max)) * (section - 1.0 - width)
    # wall s (0..g) of a row runs from gap s - 1's east edge (the arena's west edge for s = 0)
    # to gap s's west edge (the arena's east edge for s = g)
    s = jp.arange(gaps_max + 1)
    west = jp.concatenate([jp.full((rows_max, 1), -h), centre + width / 2], 1)  # (R, G + 1)
    east = jp.concatenate([centre - width / 2, jp.full((rows_max, 1), h)], 1)
    east = jp.where(s[None] == g, h, east)
    wall_ok = (s[None] <= g) & (r[:, None] < n)  # (R, G + 1)
    wall_half = jp.stack(
        [jp.where(wall_ok, (east - west) / 2, _PAD_M), jp.full(east.shape, t / 2)], -1
    )
    wall_xy = jp.stack([(west + east) / 2, jp.broadcast_to(row_y[:, None], east.shape)], -1)
    # start and goal in their bands; the goal the first candidate whose line meets a wall
    start = jp.stack(
        [
            jax.random.uniform(k[5], (), minval=-a, maxval=a),
            jax.random.uniform(k[6], (), minval=-a, maxval=-a + WALLS_BAND_M),
        ]
    )
    cand = jp.stack(
        [
            jax.random.uniform(k[7], (_CANDIDATES,), minval=-a, maxval=a),
            jax.random.uniform(k[8], (_CANDIDATES,), minval=a - WALLS_BAND_M, maxval=a),
        ],
        -1,
    )  # (K, 2)
    frac = (row_y[None] - start[1]) / (cand[:, 1:2] - start[1])  # (K, R)
    cross_x = start[0] + frac * (cand[:, 0:1] - start[0])  # where the line crosses each row
    gap_ok = (j[None] < g) & (r[:, None] < n)  # (R, G)
    through = jp.abs(cross_x[..., None] - centre[None]) < width[None] / 2  # (K, R, G)
    row_open = jp.any(through & gap_ok[None], -1) | (r[None] >= n)  # (K, R)
    blocked = ~jp.all(row_open, -1)  # (K,)
    goal = cand[jp.argmax(blocked)]
    # the whole world turned by turn x 90 degrees (exactly: a swap and signs)
    turn = jax.random.randint(k[9], (), 0, 4)
    cos = jp.array([1.0, 0.0, -1.0, 0.0])[turn]
    sin = jp.array([0.0, 1.0, 0.0, -1.0])[turn]

    def rotate(xy):
        return jp.stack(
            [cos * xy[..., 0] - sin * xy[..., 1], sin * xy[..., 0] + cos * xy[..., 1]], -1
        )

    half = jp.where(turn % 2 == 1, wall_half[..., ::-1], wall_half)
    b = rows_max * (gaps_max + 1)
    boxes = (
        rotate(wall_xy).reshape(b, 2),
        half.reshape(b, 2),
        jp.zeros(b),
        wall_ok.reshape(b),
    )
    return rotate(start), rotate(goal), boxes, _no_pillars()


def _maze(key: jax.Array, c: WorldConfig):
    """A maze on a `maze_cells`^2 grid over the arena: a random spanning tree of the cells
    (Kruskal's algorithm on uniform random edge weights), a wall on every grid edge it does not
    cross and around the arena; the start in a uniform cell, the goal in a uniform one of the
    cells at least half the tree's greatest distance from it (in cells) and `min_start_goal_m`
    away in a straight line (else the farthest cell in a straight line), each shifted inside its
    cell by up to what keeps it `clearance_m` (+ 0.1 m) from the walls. (start, goal, box
    fields, pillar fields) before clearing; E = 2 n (n - 1) inner wall slots, then the four
    outer ones."""
    k_order, k_start, k_goal, k_shift = jax.random.split(key, 4)
    n, cell, h, t = c.maze_cells, c.maze_cell_m, c.half_extent_m, c.wall_thickness_m
    i, j = jp.meshgrid(jp.arange(n), jp.arange(n), indexing="ij")  # cell i * n + j at (x_i, y_j)
    east = (i[:-1] * n + j[:-1]).ravel()  # the cell west of each east-west edge
    north = (i[:, :-1] * n + j[:, :-1]).ravel()  # the cell south of each north-south edge
    cell_a = jp.concatenate([east, north])  # (E,)
    cell_b = jp.concatenate([east + n, north + 1])
    num_edges = cell_a.shape[0]
    order = jp.argsort(jax.random.uniform(k_order, (num_edges,)))

    def join(k, carry):
        label, carved = carry  # (n^2,) the tree each cell is in; (E,) edges opened
        e = order[k]
        la, lb = label[cell_a[e]], label[cell_b[e]]
        cut = la != lb
        return jp.where(cut & (label == lb), la, label), carved.at[e].set(cut)

    _, carved = jax.lax.fori_loop(0, num_edges, join, (jp.arange(n * n), jp.zeros(num_edges, bool)))
    first = jax.random.randint(k_start, (), 0, n * n)
    beyond = n * n  # more than any distance in the tree

    def relax(_, d):  # one step of every tree edge, both ways
        d = d.at[cell_a].min(jp.where(carved, d[cell_b] + 1, beyond))
        return d.at[cell_b].min(jp.where(carved, d[cell_a] + 1, beyond))

    dist = jax.lax.fori_loop(0, n * n - 1, relax, jp.where(jp.arange(n * n) == first, 0, beyond))
    centres = -h + cell * (jp.stack([i.ravel(), j.ravel()], -1) + 0.5)  # (n^2, 2)
    room = max((cell - t) / 2 - c.clearance_m - 0.1, 0.0)
    # far along the maze, and far enough in a straight line whatever the shifts
    apart = jp.linalg.norm(centres - centres[first], axis=-1)
    far = (2 * dist >= jp.max(dist)) & (apart >= c.min_start_goal_m + 2 * math.sqrt(2) * room)
    pick = jp.argmax(jp.where(far, jax.random.uniform(k_goal, (n * n,)), -1.0))
    last = jp.where(jp.any(far), pick, jp.argmax(apart))
    shift = jax.random.uniform(k_shift, (2, 2), minval=-room, maxval=room)
    a = h - c.edge_margin_m
    start = jp.clip(centres[first] + shift[0], -a, a)
    goal = jp.clip(centres[last] + shift[1], -a, a)
    # inner walls on the grid's edges, long enough to close the corners; then the outer four
    wall_xy = jp.concatenate(
        [
            (centres[east] + centres[east + n]) / 2,
            (centres[north] + centres[north + 1]) / 2,
            jp.array([[-h, 0.0], [h, 0.0], [0.0, -h], [0.0, h]]),
        ]
    )
    across, along = t / 2, cell / 2 + t / 2
    m = east.shape[0]
    wall_half = jp.concatenate(
        [
            jp.broadcast_to(jp.array([across, along]), (m, 2)),
            jp.broadcast_to(jp.array([along, across]), (m, 2)),
            jp.array([[across, h + across]] * 2 + [[h + across, across]] * 2),
        ]
    )
    wall_ok = jp.concatenate([~carved, jp.ones(4, bool)])
    return start, goal, (wall_xy, wall_half, jp.zeros(wall_ok.shape), wall_ok), _no_pillars()


def _no_pillars():
    """The pillar fields (P = 0) of a family of boxes only."""
    return jp.zeros((0, 2)), jp.zeros((0,)), jp.zeros((0,), bool)


def sample_world(key: jax.Array, config: WorldConfig | str) -> World:
    """A world of a sampled family (not "paper", whose world is its fixed layout: `Worlds`;
    not "mix", drawn by id: `world_from_id`) drawn from `key`; jit-able and vmappable. Its
    `id` is -1: `world_from_id` draws a world that records its id."""
    c = family(config)
    if c.kind == "fixed":
        raise ValueError('sample_world draws sampled families; the "paper" world is its layout')
    if c.kind == "mixture":
        raise ValueError(
            "a mixture's worlds are drawn by id (world_from_id): its paper component's start "
            "and goal come from the rectangles of the id's split"
        )
    k_task, k_obstacles = jax.random.split(key)
    if c.kind in ("walls", "maze"):
        make = _walls if c.kind == "walls" else _maze
        start, goal, boxes, pillars = make(k_obstacles, c)
    else:
        start, goal = _start_goal(k_task, c)
        boxes, pillars = (_scatter if c.kind == "scatter" else _grid)(k_obstacles, c)
    (box_xy, box_half, yaw, box_ok), (pil_xy, radius, pil_ok) = boxes, pillars
    for p in (start, goal):
        box_ok &= _box_clearance(box_xy, box_half, yaw, p) >= c.clearance_m
        pil_ok &= jp.linalg.norm(pil_xy - p, axis=-1) - radius >= c.clearance_m
    f32 = lambda x: jp.asarray(x, jp.float32)
    return World(
        box_xy=f32(box_xy),
        box_half=f32(box_half),
        box_yaw=f32(yaw),
        box_height=jp.full(box_ok.shape, c.height_m, jp.float32),
        box_valid=box_ok,
        pillar_xy=f32(pil_xy),
        pillar_radius=f32(radius),
        pillar_height=jp.full(pil_ok.shape, c.height_m, jp.float32),
        pillar_valid=pil_ok,
        start=f32(start),
        goal=f32(goal),
        id=jp.asarray(-1, jp.int32),
        half_extent_m=float(c.half_extent_m),
    )


def world_from_id(world_id: jax.Array | int, config: WorldConfig | str) -> World:
    """The world with id `world_id` (an int32 >= 0; its lowest bit is its split: 0 train,
    1 test): what an env of that split draws when it draws that id. A mixture's is the world of
    the same id of its family `family_index(world_id)`, padded to the mixture's (B, P)."""
    world_id = jp.asarray(world_id, jp.int32)
    c = family(config)
    if c.kind == "mixture":
        return _mixture_world(world_id, c)
    return sample_world(jax.random.PRNGKey(world_id), c).replace(id=world_id)


def family_index(world_id: jax.Array | int, config: WorldConfig | str) -> jax.Array:
    """The index () int32 into a mixture's `mixture` of the family of world `world_id`, drawn
    by weight from the id (0 for any other family); jit-able."""
    c = family(config)
    if c.kind != "mixture":
        return jp.zeros((), jp.int32)
    key = jax.random.fold_in(jax.random.PRNGKey(jp.asarray(world_id, jp.int32)), MIX_STREAM)
    weights = jp.asarray([w for _, w in c.components], jp.float32)
    return jax.random.categorical(key, jp.log(weights)).astype(jp.int32)


def family_names(ids, config: WorldConfig | str) -> np.ndarray:
    """The family name (N,) of each world id (N,) of `config`'s worlds (e.g. `run_episodes(...)
    ["world_id"]`, -1 for the fixed layout), on the host: a mixture's by `family_index`, else
    the family's own, so outcomes break down by family."""
    c = family(config)
    ids = np.asarray(ids)
    if c.kind != "mixture":
        return np.full(ids.shape, c.family, dtype=object)
    index = _batched(family_index, c)(jp.asarray(ids, jp.int32))
    return np.array([name for name, _ in c.mixture], dtype=object)[np.asarray(index)]


def _mixture_world(world_id: jax.Array, c: WorldConfig) -> World:
    """World `world_id` of mixture `c`: its family's (`family_index`) world of the same id."""
    key = jax.random.PRNGKey(world_id)
    b, p = c.max_boxes, c.max_pillars

    def draw(part: WorldConfig):
        def one(key, split_bit):
            if part.kind == "fixed":
                w = _fixed_world(key, split_bit, part.layout)
            else:
                w = sample_world(key, part)
            return _pad(w, b, p)

        return one

    branches = [draw(part) for part, _ in c.components]
    world = jax.lax.switch(family_index(world_id, c), branches, key, world_id % 2)
    return world.replace(id=world_id)


def _fixed_world(key: jax.Array, split_bit: jax.Array, layout: Layout) -> World:
    """The fixed `layout` as a sampled world: start and goal from the rectangles of split
    `split_bit` () (0 train, 1 test), drawn as the fixed family draws them
    (`task.sample_start_goal`)."""
    k_task, _ = jax.random.split(key)
    rects = [jp.asarray(np.stack([r.as_array() for r in layout.rects(split)])) for split in SPLITS]
    start, goal = jax.lax.switch(
        split_bit, [lambda k, r=r: task.sample_start_goal(k, r, 0.0) for r in rects], k_task
    )
    return from_layout(layout, start[:2], goal[:2])


def _pad(world: World, boxes: int, pillars: int) -> World:
    """`world` with invalid slots appended up to `boxes` boxes and `pillars` pillars."""

    def fill(x, n, value):
        extra = jp.full((n - x.shape[0], *x.shape[1:]), value, x.dtype)
        return jp.concatenate([x, extra])

    return world.replace(
        box_xy=fill(world.box_xy, boxes, 0.0),
        box_half=fill(world.box_half, boxes, _PAD_M),
        box_yaw=fill(world.box_yaw, boxes, 0.0),
        box_height=fill(world.box_height, boxes, 4 * _PAD_M),
        box_valid=fill(world.box_valid, boxes, False),
        pillar_xy=fill(world.pillar_xy, pillars, 0.0),
        pillar_radius=fill(world.pillar_radius, pillars, _PAD_M),
        pillar_height=fill(world.pillar_height, pillars, 4 * _PAD_M),
        pillar_valid=fill(world.pillar_valid, pillars, False),
    )


def from_ids(ids, config: WorldConfig | str) -> World:
    """The worlds (N,) of world ids (N,) (e.g. `run_episodes(...)["world_id"]`), on the host."""
    draw = _batched(world_from_id, family(config))
    return jax.device_get(draw(jp.asarray(np.asarray(ids), jp.int32)))


@functools.cache
def _batched(fn, c: WorldConfig):
    """`fn(ids, c)` for a batch of ids, compiled once per function, config and batch size."""
    return jax.jit(jax.vmap(lambda i: fn(i, c)))


def from_layout(layout: Layout, start: jax.Array, goal: jax.Array) -> World:
    """The fixed layout as a `World` with the given start and goal (2,) each."""
    boxes, pillars = layout.boxes, layout.pillars
    f32 = lambda rows, n: jp.asarray(np.asarray(rows, np.float32).reshape(len(rows), *n))
    return World(
        box_xy=f32([(b.x_m, b.y_m) for b in boxes], (2,)),
        box_half=f32([(b.half_x_m, b.half_y_m) for b in boxes], (2,)),
        box_yaw=f32([b.yaw_rad for b in boxes], ()),
        box_height=f32([b.height_m for b in boxes], ()),
        box_valid=jp.ones(len(boxes), bool),
        pillar_xy=f32([(p.x_m, p.y_m) for p in pillars], (2,)),
        pillar_radius=f32([p.radius_m for p in pillars], ()),
        pillar_height=f32([p.height_m for p in pillars], ()),
        pillar_valid=jp.ones(len(pillars), bool),
        start=jp.asarray(start, jp.float32),
        goal=jp.asarray(goal, jp.float32),
        id=jp.asarray(-1, jp.int32),
        half_extent_m=float(layout.half_extent_m),
    )


# --- what the sensor and the collision test see -------------------------------------------


def geometry(world: World, floor: sensor.Geometry) -> sensor.Geometry:
    """The sensor's primitives of one world: its boxes and pillars (invalid ones moved
    `_AWAY_M` below the floor) and the floor plane(s) of `floor`."""
    away = lambda valid, z: jp.where(valid, z, -_AWAY_M)
    c, s = jp.cos(world.box_yaw), jp.sin(world.box_yaw)
    zero, one = jp.zeros_like(c), jp.ones_like(c)
    box_rot = jp.stack(
        [jp.stack([c, -s, zero], -1), jp.stack([s, c, zero], -1), jp.stack([zero, zero, one], -1)],
        -2,
    )  # (B, 3, 3) local-to-world
    half_h = world.box_height / 2
    cap_half = world.pillar_height / 2 - world.pillar_radius  # the top cap ends at the height
    num_p = world.pillar_xy.shape[0]
    return sensor.Geometry(
        box_pos=jp.concatenate([world.box_xy, away(world.box_valid, half_h)[:, None]], -1),
        box_rot=box_rot,
        box_half=jp.concatenate([world.box_half, half_h[:, None]], -1),
        cap_pos=jp.concatenate(
            [world.pillar_xy, away(world.pillar_valid, world.pillar_height / 2)[:, None]], -1
        ),
        cap_rot=jp.broadcast_to(jp.eye(3), (num_p, 3, 3)),
        cap_radius=world.pillar_radius,
        cap_half=cap_half,
        plane_pos=floor.plane_pos,
        plane_rot=floor.plane_rot,
        plane_half=floor.plane_half,
        boxes_yaw_only=True,
        capsules_upright=True,
    )


class Worlds(abc.ABC):
    """The worlds an env's episodes fly in: its `EnvConfig.world` on its split (`make_worlds`).

    `sample(key)` draws an episode's `World`; `geometry(world)` is what the depth sensor and
    the collision test see of it; `layout(world)` is one world as a host `Layout`, and
    `layouts(ids)` those of episodes by their world ids; `plan` finds shortest paths in each
    episode's own world (the oracle's and SPL's reference).
    """

    @abc.abstractmethod
    def sample(self, key: jax.Array) -> World:
        """One episode's world drawn from `key`."""

    @abc.abstractmethod
    def geometry(self, world: World | None) -> sensor.Geometry:
        """The primitives of `world` (no batch axes) for `sensor.depth_image` and
        `collision.collides`."""

    @abc.abstractmethod
    def layout(self, world: World | None) -> Layout:
        """`world` (no batch axes) as a host `Layout`."""

    @abc.abstractmethod
    def layouts(self, ids: np.ndarray) -> list[Layout]:
        """The host `Layout` of each episode's world, by world id (N,) (`run_episodes(...)
        ["world_id"]`: -1 for the fixed layout)."""

    @abc.abstractmethod
    def plan(
        self,
        start_xy: np.ndarray,
        goal_xy: np.ndarray,
        world: World | np.ndarray | None,
        clearance_m: float,
        border_m: float = 0.0,
        workers: int | None = None,
    ) -> list[np.ndarray | None]:
        """Shortest paths (k_i, 2) m from start_xy[i] to goal_xy[i] ((N, 2) m) in episode i's
        world (`world`: a batch (N,) of host `World`s, or their ids (N,)), with obstacles
        inflated by `clearance_m` and the arena's edge kept `border_m` away (`planner`)."""


class FixedWorlds(Worlds):
    """The fixed family: one layout, start and goal drawn from the split's rectangles. Its
    obstacles are the model's own geoms (constants to XLA)."""

    def __init__(self, config: WorldConfig, split: str, altitude_m: float, model: mujoco.MjModel):
        self.config = config
        self._layout = config.layout
        self._altitude_m = altitude_m
        self._model_geometry = sensor.geometry_from_model(model)
        rects = np.stack([r.as_array() for r in config.layout.rects(split)])
        self._rects = jax.device_put(rects.astype(np.float32))  # converted on the host

    def sample(self, key: jax.Array) -> World:
        """The layout, with start and goal from the split's rectangles (`task.sample_start_goal`,
        the same draw as before worlds existed)."""
        start, goal = task.sample_start_goal(key, self._rects, self._altitude_m)
        return from_layout(self._layout, start[:2], goal[:2])

    def geometry(self, world: World | None = None) -> sensor.Geometry:
        """The model's geoms, whatever the world (equal to its arrays); `world` may be None."""
        return self._model_geometry

    def layout(self, world: World | None = None) -> Layout:
        """The fixed layout; `world` may be None."""
        return self._layout

    def layouts(self, ids: np.ndarray) -> list[Layout]:
        """The one layout for every episode."""
        return [self._layout] * len(ids)

    def plan(self, start_xy, goal_xy, world, clearance_m, border_m=0.0, workers=None):
        """`Worlds.plan` on the one layout's visibility graph (`world` may be None): every path
        exists (start and goal rectangles are clear of the obstacles), else ValueError."""
        graph = planner.build_graph(self._layout, clearance_m, border_m)
        return planner.plan(graph, start_xy, goal_xy)


class SampledWorlds(Worlds):
    """A sampled family: a new world per episode, drawn by id, the id's lowest bit its split."""

    def __init__(self, config: WorldConfig, split: str, model: mujoco.MjModel):
        self.config = config
        self._split_bit = SPLITS.index(split)
        # the model holds no obstacles, only the floor
        self._floor = sensor.geometry_from_model(model)

    def sample(self, key: jax.Array) -> World:
        """The world of an id drawn from `key` on this split (`world_from_id`)."""
        draw = jax.random.randint(key, (), 0, 2**30, jp.int32)
        return world_from_id(2 * draw + self._split_bit, self.config)

    def geometry(self, world: World | None) -> sensor.Geometry:
        """The world's boxes and pillars (`geometry`) and the model's floor."""
        if world is None:
            raise ValueError(
                f"a {self.config.family!r} env has a geometry per world: pass the episode's "
                '(state.info["world"])'
            )
        return geometry(world, self._floor)

    def layout(self, world: World | None) -> Layout:
        """`to_layout(world)`."""
        if world is None:
            raise ValueError(f"a {self.config.family!r} env has a layout per world")
        return to_layout(world)

    def layouts(self, ids: np.ndarray) -> list[Layout]:
        """`to_layout` of the world of each id (`from_ids`)."""
        ws = from_ids(ids, self.config)
        return [to_layout(index(ws, i)) for i in range(len(ids))]

    def plan(self, start_xy, goal_xy, world, clearance_m, border_m=0.0, workers=None):
        """`Worlds.plan`, one world at a time (over `workers` processes when there are many);
        None where a world leaves no path (obstacles that touch can wall a goal in)."""
        if not isinstance(world, World):
            world = from_ids(world, self.config)
        layouts = [to_layout(index(world, i)) for i in range(len(start_xy))]
        return planner.plan_each(layouts, start_xy, goal_xy, clearance_m, border_m, workers)


def make_worlds(
    config: WorldConfig, split: str, altitude_m: float, model: mujoco.MjModel
) -> Worlds:
    """The `Worlds` of family `config` on `split`, its starts and goals at `altitude_m` (m),
    for the scene `model` (`scene.build_model`: the fixed layout's geoms, or only the floor)."""
    if config.kind == "fixed":
        return FixedWorlds(config, split, altitude_m, model)
    return SampledWorlds(config, split, model)


# --- back to the host ----------------------------------------------------------------------

_RECT_HALF_M = 0.05  # to_layout's start/goal rectangles: squares of 0.1 m
_TEST_SHIFT_M = 0.15  # ... and their test twins, this far east (disjoint from the train ones)


def to_layout(world: World) -> Layout:
    """One world (no batch axes) as a host `Layout`: its valid obstacles, and 0.1 m training
    rectangles centred on its start and its goal (test rectangles 0.15 m east of them), so
    that `make_env(world=of_layout(to_layout(world)))` is a fixed-world env of this world."""
    w = jax.device_get(world)
    if np.ndim(w.start) != 1:
        raise ValueError(
            f"to_layout takes one world; this one has batch axes {np.shape(w.start)[:-1]}: "
            "index it first, e.g. jax.tree.map(lambda x: x[i], world)"
        )
    boxes = tuple(
        Box(float(x), float(y), float(hx), float(hy), float(h), float(yaw))
        for (x, y), (hx, hy), yaw, h, ok in zip(
            w.box_xy, w.box_half, w.box_yaw, w.box_height, w.box_valid, strict=True
        )
        if ok
    )
    pillars = tuple(
        Pillar(float(x), float(y), float(r), float(h))
        for (x, y), r, h, ok in zip(
            w.pillar_xy, w.pillar_radius, w.pillar_height, w.pillar_valid, strict=True
        )
        if ok
    )

    def square(xy, shift=0.0):
        x, y = float(xy[0]) + shift, float(xy[1])
        return Rect(x - _RECT_HALF_M, x + _RECT_HALF_M, y - _RECT_HALF_M, y + _RECT_HALF_M)

    return Layout(
        half_extent_m=float(w.half_extent_m),
        boxes=boxes,
        pillars=pillars,
        train_rects=(square(w.start), square(w.goal)),
        test_rects=(square(w.start, _TEST_SHIFT_M), square(w.goal, _TEST_SHIFT_M)),
    )


def index(world: World, i: int) -> World:
    """World `i` of a batch of worlds (leading axis)."""
    return jax.tree.map(lambda x: x[i], world)
