"""World files: a fixed world (`Layout`) read from a file, and written to one.

`load(path)` reads, by the file's suffix (and a YAML file's keys):

- a uav_rl world, JSON (`.json`) or YAML (`.yaml`, `.yml`) with `format: uav_rl.world/1`: the
  arena, boxes, pillars and the start/goal rectangles of each split (`to_dict` documents the
  schema; docs/worlds.md shows an example);
- a MuJoCo MJCF file (`.xml`, `.mjcf`): its static geoms (on no body that a joint moves) of type
  box, capsule or cylinder become obstacles (a cylinder becomes a capsule pillar of the same
  radius and top), horizontal planes at z = 0 are the floor; sites named `train*` / `test*`
  are the start/goal rectangles;
- a ROS occupancy map (`.yaml` of `map_server`: image, resolution, origin, negate,
  occupied_thresh, free_thresh, mode, beside its PGM/PNG image): the occupied cells, merged
  into few rectangles, become boxes `height_m` tall; an optional `uav_rl:` key of the map YAML
  holds `height_m` and the `train` / `test` rectangles (in the map's frame).

Every obstacle stands on the floor (z = 0) up to its height. Where a file gives no rectangles of
a split, `default_rects` places them: 1 m squares in the free space nearest the middle of the
west and east edges (train) and of the south and north edges (test). A map's centre becomes the
arena's origin (world x = map x - centre x); an MJCF world keeps its coordinates.

`save(layout, path)` writes `.json`, `.yaml`/`.yml`, `.xml`/`.mjcf` (MJCF that `load` and
`mujoco.MjModel.from_xml_path` read back) or `.sdf` (SDF 1.6 for Gazebo: a world with a ground
plane and one static model of box and cylinder links; write-only: it holds no rectangles).

A bad file raises `WorldFileError`, one line naming the file, the element and what is wrong.
"""

from __future__ import annotations

import json
import math
import pathlib
from collections.abc import Sequence
from xml.sax.saxutils import quoteattr

import numpy as np

from uav_rl.layout import Box, Layout, Pillar, Rect

FORMAT = "uav_rl.world/1"
"""The `format` value of a uav_rl world file (JSON or YAML): the schema's name and version."""
MAX_OBSTACLES = 256
"""Most boxes plus pillars a world file may hold: the depth camera casts every ray against every
obstacle (the paper world has 33), so a few hundred keep a step as cheap as a sampled world's."""
DEFAULT_HEIGHT_M = 4.0
"""Height (m) of an obstacle whose file gives none (a map's boxes): the sampled families'."""
MIN_HALF_EXTENT_M = 10.0
"""The smallest arena (|x|, |y| <= this, m) an env flies (`EnvConfig`'s check)."""
RECT_HALF_M = 0.5
"""Half side (m) of a default start/goal square (`default_rects`)."""
RECT_CLEARANCE_M = 2.1
"""Least distance (m) from a default square's centre to an obstacle: the env's default
`start_clearance_m` (1 m) plus the square's half diagonal and the check's grid slack."""
EDGE_MARGIN_M = 1.5
"""A default square keeps this far (m) inside the arena's edge (`WorldConfig.edge_margin_m`)."""
LOADABLE = (".json", ".yaml", ".yml", ".xml", ".mjcf")
"""Suffixes `load` reads."""
WRITABLE = (".json", ".yaml", ".yml", ".xml", ".mjcf", ".sdf")
"""Suffixes `save` writes."""
SDF_VERSION = "1.6"

_FLOOR_TOL_M = 0.01  # an obstacle's bottom may sit this far above the floor
_ANGLE_TOL = 1e-6  # |cos| off 1 for "vertical" / "unturned"
_MAP_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh", "mode")


class WorldFileError(ValueError):
    """A world file that cannot be read or written: one line naming the file, the element and
    what is wrong."""


def is_world_path(name: object) -> bool:
    """Whether a `--world` / `make_env(world=...)` string names a file rather than a family: it
    ends with a suffix of `LOADABLE` or `.sdf`, or holds a path separator."""
    if isinstance(name, pathlib.Path):
        return True
    if not isinstance(name, str):
        return False
    return pathlib.PurePath(name).suffix.lower() in (*LOADABLE, ".sdf") or "/" in name


def _fail(path, where: str, what: str):
    where = f" {where}:" if where else ""
    raise WorldFileError(f"{path}:{where} {what}")


def _one_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return text[0] if text else type(e).__name__


# --- the uav_rl schema ---------------------------------------------------------------------


def to_dict(layout: Layout) -> dict:
    """`layout` in the uav_rl world schema (`FORMAT`); lengths in m, angles in rad::

        format: uav_rl.world/1
        arena: {half_extent: 15.0}            # the arena is |x|, |y| <= half_extent
        boxes:                                # upright boxes standing on the floor
          - {center: [x, y], size: [sx, sy], height: h, yaw: 0.4}   # yaw optional, default 0
        pillars:                              # vertical capsules standing on the floor
          - {center: [x, y], radius: r, height: h}                  # height >= 2 radius
        train:                                # start/goal rectangles of the training split
          - {x: [x_min, x_max], y: [y_min, y_max]}
        test: [...]                           # ... and of the test split

    An episode of a split starts in one of its rectangles and ends in another (either way
    round), so each split has at least two; `height` may be left out (`DEFAULT_HEIGHT_M`), and
    `train` / `test` too (`default_rects`). An optional `name` (a string) is kept for the
    reader. Unknown keys are errors."""

    def box(b: Box) -> dict:
        out = {"center": [b.x_m, b.y_m], "size": [2 * b.half_x_m, 2 * b.half_y_m]}
        out["height"] = b.height_m
        if b.yaw_rad:
            out["yaw"] = b.yaw_rad
        return out

    rect = lambda r: {"x": [r.x_min, r.x_max], "y": [r.y_min, r.y_max]}
    return {
        "format": FORMAT,
        "arena": {"half_extent": layout.half_extent_m},
        "boxes": [box(b) for b in layout.boxes],
        "pillars": [
            {"center": [p.x_m, p.y_m], "radius": p.radius_m, "height": p.height_m}
            for p in layout.pillars
        ],
        "train": [rect(r) for r in layout.train_rects],
        "test": [rect(r) for r in layout.test_rects],
    }


class _Reader:
    """Typed reads of a parsed document, each error naming the file and the element."""

    def __init__(self, path):
        self.path = path

    def fail(self, where: str, what: str):
        _fail(self.path, where, what)

    def mapping(self, v, where: str, keys: Sequence[str], required: Sequence[str] = ()) -> dict:
        if not isinstance(v, dict):
            self.fail(where, f"must be a mapping with keys {', '.join(keys)}; got {v!r}")
        for k in v:
            if k not in keys:
                self.fail(where, f"unknown key {k!r} (known: {', '.join(keys)})")
        for k in required:
            if k not in v:
                self.fail(where, f"missing key {k!r}")
        return v

    def number(self, v, where: str, low: float | None = None, strict: bool = True) -> float:
        real = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
        if not real:
            self.fail(where, f"must be a finite number; got {v!r}")
        if low is not None and (v <= low if strict else v < low):
            self.fail(where, f"must be {'>' if strict else '>='} {low}; got {v!r}")
        return float(v)

    def numbers(self, v, where: str, n: int) -> list[float]:
        if not isinstance(v, list | tuple) or len(v) != n:
            self.fail(where, f"must be a list of {n} numbers; got {v!r}")
        return [self.number(x, f"{where}[{i}]") for i, x in enumerate(v)]

    def items(self, v, where: str) -> list:
        if v is None:
            return []
        if not isinstance(v, list):
            self.fail(where, f"must be a list; got {v!r}")
        return v

    def rects(self, v, where: str) -> tuple[Rect, ...]:
        out = []
        for i, r in enumerate(self.items(v, where)):
            here = f"{where}[{i}]"
            r = self.mapping(r, here, ("x", "y"), ("x", "y"))
            x, y = self.numbers(r["x"], f"{here}.x", 2), self.numbers(r["y"], f"{here}.y", 2)
            if not (x[0] < x[1] and y[0] < y[1]):
                self.fail(here, f"must have x[0] < x[1] and y[0] < y[1]; got x={x}, y={y}")
            out.append(Rect(x[0], x[1], y[0], y[1]))
        return tuple(out)


def from_dict(doc, path="<dict>") -> Layout:
    """The `Layout` of a parsed uav_rl world document (`to_dict`'s schema); WorldFileError
    naming `path` and the element for anything else."""
    rd = _Reader(path)
    keys = ("format", "name", "arena", "boxes", "pillars", "train", "test")
    doc = rd.mapping(doc, "", keys, ("format", "arena"))
    if doc["format"] != FORMAT:
        rd.fail("format", f"must be {FORMAT!r}; got {doc['format']!r}")
    if "name" in doc and not isinstance(doc["name"], str):
        rd.fail("name", f"must be a string; got {doc['name']!r}")
    arena = rd.mapping(doc["arena"], "arena", ("half_extent",), ("half_extent",))
    half = rd.number(arena["half_extent"], "arena.half_extent", MIN_HALF_EXTENT_M, strict=False)
    boxes = []
    for i, b in enumerate(rd.items(doc.get("boxes"), "boxes")):
        here = f"boxes[{i}]"
        b = rd.mapping(b, here, ("center", "size", "height", "yaw"), ("center", "size"))
        x, y = rd.numbers(b["center"], f"{here}.center", 2)
        sx, sy = rd.numbers(b["size"], f"{here}.size", 2)
        if min(sx, sy) <= 0:
            rd.fail(f"{here}.size", f"must be > 0; got {[sx, sy]}")
        h = rd.number(b.get("height", DEFAULT_HEIGHT_M), f"{here}.height", 0.0)
        yaw = rd.number(b.get("yaw", 0.0), f"{here}.yaw")
        boxes.append(Box(x, y, sx / 2, sy / 2, h, yaw))
    pillars = []
    for i, p in enumerate(rd.items(doc.get("pillars"), "pillars")):
        here = f"pillars[{i}]"
        p = rd.mapping(p, here, ("center", "radius", "height"), ("center", "radius"))
        x, y = rd.numbers(p["center"], f"{here}.center", 2)
        r = rd.number(p["radius"], f"{here}.radius", 0.0)
        h = rd.number(p.get("height", DEFAULT_HEIGHT_M), f"{here}.height", 0.0)
        if h < 2 * r:
            rd.fail(f"{here}.height", f"must be >= 2 x radius = {2 * r} (a capsule); got {h}")
        pillars.append(Pillar(x, y, r, h))
    return _finish(
        path,
        half,
        boxes,
        pillars,
        rd.rects(doc.get("train"), "train"),
        rd.rects(doc.get("test"), "test"),
    )


def _finish(path, half, boxes, pillars, train=(), test=()) -> Layout:
    """The layout, with default rectangles for a split without any; WorldFileError where there
    are more than `MAX_OBSTACLES` obstacles."""
    n = len(boxes) + len(pillars)
    if n > MAX_OBSTACLES:
        _fail(
            path,
            "",
            f"{n} obstacles; a world holds at most {MAX_OBSTACLES} "
            "(world_files.MAX_OBSTACLES: the depth camera casts every ray at each)",
        )
    lay = Layout(float(half), tuple(boxes), tuple(pillars), tuple(train), tuple(test))
    if train and test:
        return lay
    return default_rects(lay, path, train=not train, test=not test)


def default_rects(layout: Layout, path="<layout>", train: bool = True, test: bool = True):
    """`layout` with default start/goal rectangles for the splits asked for: `RECT_HALF_M`
    squares whose centres are `RECT_CLEARANCE_M` clear of every obstacle and `EDGE_MARGIN_M`
    inside the edge, each the free one nearest the middle of an edge (west, east for train;
    south, north for test) within the arena's outer third on that side, none overlapping
    another. WorldFileError naming the side where no free square fits."""
    a = layout.half_extent_m - EDGE_MARGIN_M - RECT_HALF_M  # centres within |x|, |y| <= a
    n = int(a / 0.25)
    ticks = np.linspace(-n * 0.25, n * 0.25, 2 * n + 1)
    grid = np.stack(np.meshgrid(ticks, ticks, indexing="ij"), -1).reshape(-1, 2)
    free = grid[layout.clearance(grid) >= RECT_CLEARANCE_M] if layout.num_obstacles else grid
    sides = {  # name: (axis, sign)
        "west": (0, -1.0),
        "east": (0, 1.0),
        "south": (1, -1.0),
        "north": (1, 1.0),
    }
    taken = list(layout.train_rects) + list(layout.test_rects)
    picked = {}
    for split, names in (("train", ("west", "east")), ("test", ("south", "north"))):
        if not (train if split == "train" else test):
            continue
        for name in names:
            axis, sign = sides[name]
            target = np.zeros(2)
            target[axis] = sign * a
            ok = sign * free[:, axis] >= a / 3
            for r in taken:  # keep a gap of one square from every rectangle taken
                cx, cy = (r.x_min + r.x_max) / 2, (r.y_min + r.y_max) / 2
                hx, hy = (r.x_max - r.x_min) / 2, (r.y_max - r.y_min) / 2
                far_x = np.abs(free[:, 0] - cx) >= hx + 3 * RECT_HALF_M
                far_y = np.abs(free[:, 1] - cy) >= hy + 3 * RECT_HALF_M
                ok &= far_x | far_y
            if not ok.any():
                _fail(
                    path,
                    "",
                    f"no free {2 * RECT_HALF_M:g} m square for a default {split} "
                    f"rectangle near the {name} edge: give the file's own {split} rectangles",
                )
            x, y = free[ok][np.argmin(np.linalg.norm(free[ok] - target, axis=-1))]
            h = RECT_HALF_M
            rect = Rect(float(x - h), float(x + h), float(y - h), float(y + h))
            taken.append(rect)
            picked.setdefault(split, []).append(rect)
    return Layout(
        layout.half_extent_m,
        layout.boxes,
        layout.pillars,
        tuple(picked["train"]) if train else layout.train_rects,
        tuple(picked["test"]) if test else layout.test_rects,
    )


# --- MJCF ----------------------------------------------------------------------------------


def _from_mjcf(path: pathlib.Path) -> Layout:
    import mujoco

    try:
        m = mujoco.MjModel.from_xml_path(str(path))
    except Exception as e:  # noqa: BLE001 - MuJoCo's parse errors are plain Exceptions
        _fail(path, "", f"not a loadable MJCF file ({_one_line(e)})")
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    t = mujoco.mjtGeom
    boxes, pillars, planes = [], [], []
    for g in range(m.ngeom):
        if m.body_weldid[m.geom_bodyid[g]] != 0:  # moves with a joint: not part of the world
            continue
        name = f"geom {m.geom(g).name!r}" if m.geom(g).name else f"geom {g}"
        pos, rot, size = d.geom_xpos[g], d.geom_xmat[g].reshape(3, 3), m.geom_size[g]
        kind = mujoco.mjtGeom(int(m.geom_type[g]))
        vertical = abs(rot[2, 2]) > 1 - _ANGLE_TOL
        if kind == t.mjGEOM_PLANE:
            if not (vertical and rot[2, 2] > 0 and abs(pos[2]) < _FLOOR_TOL_M):
                _fail(
                    path,
                    name,
                    "a plane that is not the floor (horizontal, facing up, at "
                    "z = 0); make walls boxes",
                )
            planes.append(size)
            continue
        if kind not in (t.mjGEOM_BOX, t.mjGEOM_CAPSULE, t.mjGEOM_CYLINDER):
            _fail(
                path,
                name,
                f"type {kind.name[7:].lower()} is not supported "
                "(obstacles are boxes, capsules or cylinders)",
            )
        shape = "box" if kind == t.mjGEOM_BOX else "capsule/cylinder"
        if not vertical:
            _fail(
                path,
                name,
                f"a tilted {shape}: obstacles stand upright (turned about the vertical axis only)",
            )
        reach = (
            size[2]
            if kind == t.mjGEOM_BOX
            else size[1] + (size[0] if kind == t.mjGEOM_CAPSULE else 0.0)
        )
        bottom, top = pos[2] - reach, pos[2] + reach
        if bottom > _FLOOR_TOL_M or top <= 0:
            _fail(
                path,
                name,
                f"spans z = {bottom:.3g} .. {top:.3g} m: obstacles stand on the "
                "floor (bottom at or below z = 0, top above it)",
            )
        if kind == t.mjGEOM_BOX:
            yaw = math.atan2(rot[1, 0], rot[0, 0])
            boxes.append(
                Box(
                    float(pos[0]),
                    float(pos[1]),
                    float(size[0]),
                    float(size[1]),
                    float(top),
                    float(yaw),
                )
            )
        else:
            if top < 2 * size[0]:
                _fail(
                    path,
                    name,
                    f"top z = {top:.3g} m is below its diameter {2 * size[0]:.3g}"
                    " m (a pillar is a capsule from the floor)",
                )
            pillars.append(Pillar(float(pos[0]), float(pos[1]), float(size[0]), float(top)))
    half = _mjcf_half_extent(path, m, planes, boxes, pillars)
    rects = {"train": [], "test": []}
    for s in range(m.nsite):
        name = m.site(s).name
        split = next((k for k in rects if name.startswith(k)), None)
        if split is None:
            continue
        rot = d.site_xmat[s].reshape(3, 3)
        if np.abs(rot - np.eye(3)).max() > _ANGLE_TOL:
            _fail(path, f"site {name!r}", "a start/goal rectangle must not be turned")
        size = m.site_size[s]
        two_d = mujoco.mjtGeom(int(m.site_type[s])) in (
            mujoco.mjtGeom.mjGEOM_BOX,
            mujoco.mjtGeom.mjGEOM_ELLIPSOID,
        )
        hx, hy = (size[0], size[1]) if two_d else (size[0], size[0])
        x, y = d.site_xpos[s][:2]
        rects[split].append(Rect(float(x - hx), float(x + hx), float(y - hy), float(y + hy)))
    return _finish(path, half, boxes, pillars, rects["train"], rects["test"])


def _mjcf_half_extent(path, m, planes, boxes, pillars) -> float:
    """The arena of an MJCF world: custom numeric `uav_rl_half_extent_m` if given, else the
    floor plane's larger half size if it is finite, else the obstacles' extent plus 2 m."""
    for i in range(m.nnumeric):
        if m.numeric(i).name == "uav_rl_half_extent_m":
            start = m.numeric_adr[i]
            value = float(m.numeric_data[start]) if m.numeric_size[i] else float("nan")
            if not (math.isfinite(value) and value >= MIN_HALF_EXTENT_M):
                _fail(
                    path,
                    "numeric 'uav_rl_half_extent_m'",
                    f"must be a number >= {MIN_HALF_EXTENT_M}; got {value}",
                )
            return value
    finite = [max(s[0], s[1]) for s in planes if s[0] > 0 and s[1] > 0]
    if finite:
        return max(MIN_HALF_EXTENT_M, float(max(finite)))
    reach = [max(abs(b.x_m), abs(b.y_m)) + max(b.half_x_m, b.half_y_m) for b in boxes]
    reach += [max(abs(p.x_m), abs(p.y_m)) + p.radius_m for p in pillars]
    return max(MIN_HALF_EXTENT_M, float(max(reach, default=0.0)) + 2.0)


def _num(x: float) -> str:
    return repr(float(x))


def _vec(*xs: float) -> str:
    return " ".join(_num(x) for x in xs)


def to_mjcf(layout: Layout, name: str = "uav_rl_world") -> str:
    """`layout` as MJCF: a finite floor plane the arena's size, box and capsule geoms as
    `scene.build_spec` places them, the arena's half extent as custom numeric
    `uav_rl_half_extent_m` and box sites `train<i>` / `test<i>` for the rectangles."""
    h = layout.half_extent_m
    lines = [
        f"<mujoco model={quoteattr(name)}>",
        "  <custom>",
        f'    <numeric name="uav_rl_half_extent_m" data="{_num(h)}"/>',
        "  </custom>",
        "  <asset>",
        '    <material name="floor" rgba="0.45 0.5 0.45 1"/>',
        '    <material name="obstacle" rgba="0.65 0.55 0.45 1"/>',
        "  </asset>",
        "  <worldbody>",
        '    <light pos="0 0 20" dir="0 0 -1" diffuse="0.8 0.8 0.8"/>',
        f'    <geom name="floor" type="plane" size="{_vec(h, h, 0.1)}" material="floor"/>',
    ]
    for i, b in enumerate(layout.boxes):
        quat = _vec(math.cos(b.yaw_rad / 2), 0, 0, math.sin(b.yaw_rad / 2))
        lines.append(
            f'    <geom name="box{i}" type="box" pos="{_vec(b.x_m, b.y_m, b.height_m / 2)}" '
            f'size="{_vec(b.half_x_m, b.half_y_m, b.height_m / 2)}" quat="{quat}" '
            'material="obstacle"/>'
        )
    for i, p in enumerate(layout.pillars):
        half = p.height_m / 2 - p.radius_m  # the top cap ends at the height, as in scene.py
        lines.append(
            f'    <geom name="pillar{i}" type="capsule" '
            f'pos="{_vec(p.x_m, p.y_m, p.radius_m + half)}" size="{_vec(p.radius_m, half)}" '
            'material="obstacle"/>'
        )
    for split, rgba in (("train", "0.9 0.2 0.2 0.3"), ("test", "0.2 0.3 0.9 0.3")):
        for i, r in enumerate(layout.rects(split)):
            cx, cy = (r.x_min + r.x_max) / 2, (r.y_min + r.y_max) / 2
            hx, hy = (r.x_max - r.x_min) / 2, (r.y_max - r.y_min) / 2
            lines.append(
                f'    <site name="{split}{i}" type="box" pos="{_vec(cx, cy, 0.01)}" '
                f'size="{_vec(hx, hy, 0.01)}" rgba="{rgba}"/>'
            )
    lines += ["  </worldbody>", "</mujoco>", ""]
    return "\n".join(lines)


def to_sdf(layout: Layout, name: str = "uav_rl_world") -> str:
    """`layout` as an SDF 1.6 world for Gazebo: a sun, a ground plane the arena's size, and
    one static model `obstacles` with a link per obstacle (box and cylinder collision and
    visual; a pillar's capsule becomes a cylinder of the same radius and height: SDF before
    1.9 has no capsule)."""
    h = layout.half_extent_m

    def link(lname: str, pose: tuple, geometry: str) -> list[str]:
        inner = [f"<geometry>{geometry}</geometry>"]
        return [
            f"      <link name={quoteattr(lname)}>",
            f"        <pose>{_vec(*pose)}</pose>",
            f'        <collision name="collision">{inner[0]}</collision>',
            f'        <visual name="visual">{inner[0]}'
            "<material><ambient>0.65 0.55 0.45 1</ambient><diffuse>0.65 0.55 0.45 1</diffuse>"
            "</material></visual>",
            "      </link>",
        ]

    lines = [
        '<?xml version="1.0"?>',
        f'<sdf version="{SDF_VERSION}">',
        f"  <world name={quoteattr(name)}>",
        '    <light name="sun" type="directional">',
        "      <cast_shadows>true</cast_shadows><pose>0 0 20 0 0 0</pose>",
        "      <diffuse>0.8 0.8 0.8 1</diffuse><direction>-0.3 0.2 -0.9</direction>",
        "    </light>",
        '    <model name="ground_plane">',
        "      <static>true</static>",
        '      <link name="link">',
        '        <collision name="collision"><geometry><plane><normal>0 0 1</normal>'
        f"<size>{_vec(2 * h, 2 * h)}</size></plane></geometry></collision>",
        '        <visual name="visual"><geometry><plane><normal>0 0 1</normal>'
        f"<size>{_vec(2 * h, 2 * h)}</size></plane></geometry></visual>",
        "      </link>",
        "    </model>",
        '    <model name="obstacles">',
        "      <static>true</static>",
    ]
    for i, b in enumerate(layout.boxes):
        size = f"<box><size>{_vec(2 * b.half_x_m, 2 * b.half_y_m, b.height_m)}</size></box>"
        lines += link(f"box{i}", (b.x_m, b.y_m, b.height_m / 2, 0, 0, b.yaw_rad), size)
    for i, p in enumerate(layout.pillars):
        cyl = f"<cylinder><radius>{_num(p.radius_m)}</radius><length>{_num(p.height_m)}</length>"
        lines += link(f"pillar{i}", (p.x_m, p.y_m, p.height_m / 2, 0, 0, 0), cyl + "</cylinder>")
    lines += ["    </model>", "  </world>", "</sdf>", ""]
    return "\n".join(lines)


# --- ROS occupancy maps --------------------------------------------------------------------


def merge_cells(occupied: np.ndarray) -> list[tuple[int, int, int, int]]:
    """Rectangles (row0, row1, col0, col1), ends exclusive, that tile the True cells of
    `occupied` (H, W) without overlap: from each uncovered cell in row-major order, the longest
    run along its row, then grown down while the whole run below is uncovered and occupied."""
    todo = np.asarray(occupied, bool).copy()
    h, w = todo.shape
    out = []
    for r in range(h):
        c = 0
        while c < w:
            if not todo[r, c]:
                c += 1
                continue
            c1 = c
            while c1 < w and todo[r, c1]:
                c1 += 1
            r1 = r + 1
            while r1 < h and todo[r1, c:c1].all():
                r1 += 1
            todo[r:r1, c:c1] = False
            out.append((r, r1, c, c1))
            c = c1
    return out


def _from_map(path: pathlib.Path, doc: dict) -> Layout:
    rd = _Reader(path)
    doc = rd.mapping(doc, "", (*_MAP_KEYS, "uav_rl"), ("image", "resolution", "origin"))
    res = rd.number(doc["resolution"], "resolution", 0.0)
    ox, oy, oyaw = rd.numbers(doc["origin"], "origin", 3)
    if abs(oyaw) > 1e-9:
        rd.fail("origin", f"a turned map (yaw {oyaw}) is not supported; yaw must be 0")
    occ_t = rd.number(doc.get("occupied_thresh", 0.65), "occupied_thresh")
    free_t = rd.number(doc.get("free_thresh", 0.196), "free_thresh")
    if not 0 <= free_t <= occ_t <= 1:
        rd.fail(
            "occupied_thresh",
            f"need 0 <= free_thresh <= occupied_thresh <= 1; got {free_t}, {occ_t}",
        )
    negate = doc.get("negate", 0)
    if negate not in (0, 1, True, False):
        rd.fail("negate", f"must be 0 or 1; got {negate!r}")
    mode = doc.get("mode", "trinary")
    if mode not in ("trinary", "scale", "raw"):
        rd.fail("mode", f"must be trinary, scale or raw; got {mode!r}")
    ext = rd.mapping(doc.get("uav_rl", {}), "uav_rl", ("height_m", "train", "test"))
    height = rd.number(ext.get("height_m", DEFAULT_HEIGHT_M), "uav_rl.height_m", 0.0)
    if not isinstance(doc["image"], str):
        rd.fail("image", f"must be a file name; got {doc['image']!r}")
    image = path.parent / doc["image"]
    try:
        from PIL import Image

        with Image.open(image) as img:
            pixels = np.asarray(img.convert("RGB") if img.mode not in ("L", "P") else img)
    except (OSError, ValueError) as e:
        rd.fail("image", f"cannot read {image} ({_one_line(e)})")
    value = pixels.astype(np.float64)
    if value.ndim == 3:  # map_server averages a colour image's channels
        value = value.mean(-1)
    if mode == "raw":  # the pixel is the occupancy in percent
        occupied = (value > 100 * occ_t) & (value <= 100)
    else:  # occupied where p = (255 - v) / 255 (v / 255 negated) exceeds occupied_thresh
        p = value / 255.0 if negate else (255.0 - value) / 255.0
        occupied = p > occ_t
    rows, cols = occupied.shape
    cx, cy = ox + cols * res / 2, oy + rows * res / 2  # the map's centre: the arena's origin
    boxes = []
    rects = merge_cells(occupied)
    if len(rects) > MAX_OBSTACLES:
        rd.fail(
            "image",
            f"{len(rects)} occupied rectangles after merging cells; a world "
            f"holds at most {MAX_OBSTACLES} obstacles (world_files.MAX_OBSTACLES): use a "
            "coarser map",
        )
    for r0, r1, c0, c1 in rects:  # row 0 is the image's top: the largest y
        x = ox + (c0 + c1) / 2 * res - cx
        y = oy + (rows - (r0 + r1) / 2) * res - cy
        boxes.append(Box(x, y, (c1 - c0) * res / 2, (r1 - r0) * res / 2, height))
    half = max(MIN_HALF_EXTENT_M, max(rows, cols) * res / 2)

    def shifted(split):
        return tuple(
            Rect(r.x_min - cx, r.x_max - cx, r.y_min - cy, r.y_max - cy)
            for r in rd.rects(ext.get(split), f"uav_rl.{split}")
        )

    return _finish(path, half, boxes, [], shifted("train"), shifted("test"))


# --- load / save ---------------------------------------------------------------------------


def _parse(path: pathlib.Path, text: str):
    if path.suffix.lower() == ".json":
        try:
            return json.loads(text)
        except json.JSONDecodeError as e:
            _fail(path, f"line {e.lineno} column {e.colno}", f"not valid JSON ({e.msg})")
    try:
        import yaml
    except ImportError:
        _fail(path, "", "reading YAML needs PyYAML (pip install pyyaml)")
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"line {mark.line + 1} column {mark.column + 1}" if mark else ""
        _fail(path, where, f"not valid YAML ({getattr(e, 'problem', None) or _one_line(e)})")


def load(path: str | pathlib.Path) -> Layout:
    """The `Layout` of a world file (the module docstring lists the formats);
    WorldFileError, one line naming the file and the element, for a bad one."""
    path = pathlib.Path(path)
    suffix = path.suffix.lower()
    if suffix == ".sdf":
        _fail(
            path,
            "",
            "SDF is written for Gazebo, not read: load the .json, .yaml or .xml "
            "export of the same world",
        )
    if suffix not in LOADABLE:
        _fail(path, "", f"unknown world file suffix {suffix!r}; one of {', '.join(LOADABLE)}")
    if not path.is_file():
        _fail(path, "", "no such file")
    if suffix in (".xml", ".mjcf"):
        return _from_mjcf(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        _fail(path, "", f"cannot read it ({_one_line(e)})")
    doc = _parse(path, text)
    if isinstance(doc, dict) and "format" not in doc and "image" in doc:
        return _from_map(path, doc)
    if not isinstance(doc, dict) or "format" not in doc:
        _fail(
            path,
            "",
            f"neither a uav_rl world (format: {FORMAT}) nor a map_server map "
            "(image, resolution, origin)",
        )
    return from_dict(doc, path)


def save(layout: Layout, path: str | pathlib.Path) -> pathlib.Path:
    """Writes `layout` to `path` in the format of its suffix (`WRITABLE`); returns the path."""
    path = pathlib.Path(path)
    suffix = path.suffix.lower()
    if suffix == ".json":
        text = json.dumps(to_dict(layout), indent=2) + "\n"
    elif suffix in (".yaml", ".yml"):
        import yaml

        text = yaml.safe_dump(to_dict(layout), sort_keys=False, default_flow_style=None)
    elif suffix in (".xml", ".mjcf"):
        text = to_mjcf(layout)
    elif suffix == ".sdf":
        text = to_sdf(layout)
    else:
        _fail(path, "", f"unknown world file suffix {suffix!r}; one of {', '.join(WRITABLE)}")
    path.write_text(text)
    return path
