"""`EnvConfig`: every knob of the navigation task, with units, defaults and validation; and
`WorldConfig`, how its worlds are drawn (`uav_rl/worlds.py` draws them)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from uav_rl.layout import DEFAULT_LAYOUT, SPLITS, Box, Layout, Pillar, Rect
from uav_rl.validation import ConfigError, check, is_int, is_real

KINDS = {
    "paper": "fixed",
    "random": "scatter",
    "forest": "scatter",
    "city": "grid",
    "dense": "scatter",
    "walls": "walls",
    "maze": "maze",
    "mix": "mixture",
}
"""Family name -> its generator: the fixed layout, a uniform scatter, a jittered grid, rows of
walls with gaps, a spanning-tree maze, or a mixture of other families drawn per world."""
MIN_CORRIDOR_M = 2.5
"""Least width (m) of the open space between two walls of "walls" and of a corridor of "maze"."""
WALLS_BAND_M = 1.0
"""Walls: depth (m) of the bands, `edge_margin_m` inside the arena's edge, where the start
(before the first row) and the goal (beyond the last) are drawn."""


def _check_int_range(owner: str, field: str, v, low: int, high: int) -> None:
    """`v` is a (low, high) pair of ints with `low` <= v[0] <= v[1] <= `high`, else ConfigError
    naming `owner`.`field`."""
    ok = isinstance(v, tuple) and len(v) == 2 and all(is_int(x) for x in v)
    check(
        owner,
        ok and low <= v[0] <= v[1] <= high,
        field,
        f"(low, high) ints, {low} <= low <= high <= {high}",
        v,
    )


@dataclasses.dataclass(frozen=True)
class WorldConfig:
    """How a family's worlds are drawn. Ranges are (low, high), both inclusive; fields that a
    family's generator does not use are ignored by it (`city_*` outside "city", `walls_*`
    outside "walls", `maze_cells` outside "maze", counts and sizes for "paper", `layout`
    outside it, `mixture` outside "mix", whose components are `FAMILIES`' own configs).
    `FAMILIES` holds the documented defaults of each family."""

    family: str = "paper"
    """One of `KINDS`: "paper" (the fixed `layout`), "random", "forest", "city", "dense",
    "walls", "maze", or "mix" (a world of one of `mixture`'s families, drawn per world id)."""
    layout: Layout = DEFAULT_LAYOUT
    """The fixed family's world: arena, obstacles, start/goal rectangles (`EnvConfig` checks it
    against its start clearance). The sampled families draw their own and ignore it."""
    half_extent_m: float = 15.0
    """Sampled families: the arena is |x|, |y| <= this (m). "paper" uses its layout's."""
    num_boxes: tuple[int, int] = (0, 0)
    """Scatter: range of the number of boxes drawn (before those near start or goal drop)."""
    num_pillars: tuple[int, int] = (0, 0)
    """Scatter: range of the number of pillars drawn (before those near start or goal drop)."""
    box_half_m: tuple[float, float] = (0.3, 1.5)
    """Scatter: range of each half size of a box (m)."""
    box_yaw: bool = True
    """Scatter: boxes turned by a uniform yaw (True) or axis-aligned."""
    pillar_radius_m: tuple[float, float] = (0.2, 0.7)
    """Scatter: range of pillar radii (m)."""
    height_m: float = 4.0
    """Height of every obstacle (m): above the flight altitude, so the quad must go around."""
    min_start_goal_m: float = 10.0
    """Least straight-line distance between start and goal (m)."""
    clearance_m: float = 1.5
    """Obstacles whose surface comes closer than this (m) to the start or the goal are dropped."""
    edge_margin_m: float = 1.5
    """Start and goal keep this far (m) inside the arena's edge."""
    city_blocks: int = 6
    """City: blocks per side of the grid."""
    city_street_m: tuple[float, float] = (2.0, 3.0)
    """City: range of the street width (m), one width per world; streets never narrow below it."""
    city_fill: float = 0.8
    """City: probability that a block holds a building."""
    city_jitter_m: float = 0.5
    """City: largest shift (m) of a building inside its block (never into the street)."""
    rim_to_rim: float = 0.0
    """Probability (in [0, 1]; 0 = off) that a world's start and goal lie on opposite rims of
    the arena instead of anywhere: both `edge_margin_m` to 2 x `edge_margin_m` inside the edge
    (the start's side of the four uniform, the goal on the opposite one, each uniform along its
    side), so at least 2 x (`half_extent_m` - 2 x `edge_margin_m`) apart (24 m in the 30 m
    arena), the paper's long flights. For the families that draw start and goal anywhere
    (scatter, city); "walls" and "maze" place their own. 0 draws no extra random numbers."""
    walls_rows: tuple[int, int] = (2, 5)
    """Walls: range of the number of rows of walls across the arena, evenly spaced between the
    start's side and the goal's."""
    walls_gaps: tuple[int, int] = (2, 3)
    """Walls: range of the number of gaps in a row (one count per world). A row of g gaps is
    cut into 2g equal sections and its gaps lie in every other one, the odd sections in one row
    and the even in the next, so no two neighbouring rows have gaps in line. At least 2 by
    default: with one gap a row, the gaps alternate between the arena's halves and the shortest
    paths zigzag up to 98 m (mean 47 m, 21% over 60 m; 300 test worlds of 2-5 rows), longer
    than the 40 s episode limit lets even the oracle fly (0.88 on 1,000); with 2-3 gaps they
    are 32 m on average and at most 42 m."""
    walls_gap_m: tuple[float, float] = (2.5, 4.0)
    """Walls: range of the width (m) of a gap, one per gap."""
    wall_thickness_m: float = 0.4
    """Walls and maze: thickness (m) of a wall."""
    maze_cells: int = 6
    """Maze: cells per side of the maze's square grid over the arena (each cell 2 x
    `half_extent_m` / `maze_cells` wide, its corridor that less `wall_thickness_m`)."""
    mixture: tuple[tuple[str, float], ...] = ()
    """Mix: the (family name, weight) of each component, weights > 0 (normalised): each world id
    draws its family by weight, then that family's world of the same id (the "paper" component
    is `FAMILIES["paper"]`'s layout with start and goal from the id's split's rectangles). Every
    component is the family's default config (`FAMILIES`); all share the arena
    (`half_extent_m`)."""

    def __post_init__(self):
        own = "WorldConfig"
        check(
            own,
            isinstance(self.family, str) and self.family in KINDS,
            "family",
            f"one of {tuple(KINDS)}",
            self.family,
        )
        check(own, isinstance(self.layout, Layout), "layout", "a Layout", self.layout)
        check(
            own,
            is_real(self.half_extent_m) and self.half_extent_m >= 10,
            "half_extent_m",
            ">= 10 (a 20 m x 20 m arena at least)",
            self.half_extent_m,
        )
        for name in ("num_boxes", "num_pillars"):
            _check_int_range(own, name, getattr(self, name), 0, 4096)
        for name in ("box_half_m", "pillar_radius_m", "city_street_m"):
            v = getattr(self, name)
            ok = isinstance(v, tuple) and len(v) == 2 and all(is_real(x) for x in v)
            check(own, ok and 0 < v[0] <= v[1], name, "(low, high) numbers, 0 < low <= high (m)", v)
        check(own, isinstance(self.box_yaw, bool), "box_yaw", "a bool", self.box_yaw)
        check(
            own,
            is_real(self.height_m) and self.height_m >= 2 * self.pillar_radius_m[1],
            "height_m",
            f"a number >= 2 x the largest pillar radius = {2 * self.pillar_radius_m[1]} m "
            "(a capsule's caps fit in its height)",
            self.height_m,
        )
        check(
            own,
            is_real(self.clearance_m) and self.clearance_m > 0,
            "clearance_m",
            "a number > 0 (m)",
            self.clearance_m,
        )
        check(
            own,
            is_real(self.edge_margin_m) and 0.5 <= self.edge_margin_m < self.half_extent_m,
            "edge_margin_m",
            f"a number in [0.5, half_extent_m={self.half_extent_m}) (m)",
            self.edge_margin_m,
        )
        reach = (self.half_extent_m - self.edge_margin_m) * math.sqrt(2)
        check(
            own,
            is_real(self.min_start_goal_m) and 0 <= self.min_start_goal_m <= reach,
            "min_start_goal_m",
            f"a number in [0, {reach:.2f}] m (the arena, less its margins, from its centre to "
            "a corner: a start anywhere can find a goal that far)",
            self.min_start_goal_m,
        )
        side = 2 * self.half_extent_m
        footprint = (
            self.num_boxes[1] * 4 * self.box_half_m[0] ** 2
            + self.num_pillars[1] * math.pi * self.pillar_radius_m[0] ** 2
        )
        check(
            own,
            self.kind != "scatter" or footprint <= 0.5 * side * side,
            "num_pillars" if self.num_pillars[1] else "num_boxes",
            f"few enough that the smallest obstacles cover at most half the arena "
            f"({0.5 * side * side:.0f} m^2; these cover {footprint:.0f} m^2)",
            self.num_pillars if self.num_pillars[1] else self.num_boxes,
        )
        check(
            own,
            is_int(self.city_blocks) and self.city_blocks >= 1,
            "city_blocks",
            "an int >= 1",
            self.city_blocks,
        )
        check(
            own,
            self.kind != "grid" or self.city_street_m[1] < self.cell_m - 0.2,
            "city_street_m",
            f"streets narrower than a block less 0.2 m (block {self.cell_m:.2f} m for "
            f"city_blocks={self.city_blocks})",
            self.city_street_m,
        )
        check(
            own,
            is_real(self.city_fill) and 0 <= self.city_fill <= 1,
            "city_fill",
            "a number in [0, 1]",
            self.city_fill,
        )
        check(
            own,
            is_real(self.city_jitter_m) and self.city_jitter_m >= 0,
            "city_jitter_m",
            "a number >= 0 (m)",
            self.city_jitter_m,
        )

        self._check_structures(own)
        self._check_mixture(own)

    def _check_structures(self, own: str) -> None:
        """The fields of rim-to-rim flights, of "walls" and of "maze"."""
        check(
            own,
            is_real(self.rim_to_rim) and 0 <= self.rim_to_rim <= 1,
            "rim_to_rim",
            "a probability in [0, 1] (0 = off)",
            self.rim_to_rim,
        )
        rim_apart = 2 * (self.half_extent_m - 2 * self.edge_margin_m)
        check(
            own,
            self.rim_to_rim == 0 or self.min_start_goal_m <= rim_apart,
            "min_start_goal_m",
            f"at most 2 x (half_extent_m - 2 x edge_margin_m) = {rim_apart:.2f} m with rim_to_rim "
            "> 0 (the least distance of a rim-to-rim flight)",
            self.min_start_goal_m,
        )
        for name in ("walls_rows", "walls_gaps"):
            _check_int_range(own, name, getattr(self, name), 1, 64)
        v = self.walls_gap_m
        ok = isinstance(v, tuple) and len(v) == 2 and all(is_real(x) for x in v)
        section = self.half_extent_m / self.walls_gaps[1]
        check(
            own,
            ok and 0 < v[0] <= v[1] <= section - 1.0,
            "walls_gap_m",
            f"(low, high) numbers, 0 < low <= high <= {section - 1.0:.2f} m (a gap leaves 0.5 m "
            f"of its section, half_extent_m / walls_gaps[1] = {section:.2f} m, on each side)",
            v,
        )
        check(
            own,
            is_real(self.wall_thickness_m) and 0 < self.wall_thickness_m <= 2,
            "wall_thickness_m",
            "a number in (0, 2] (m)",
            self.wall_thickness_m,
        )
        if self.kind == "walls":
            spacing = self.walls_spacing_m
            check(
                own,
                self.walls_reach_m > 0 and spacing - self.wall_thickness_m >= MIN_CORRIDOR_M,
                "walls_rows",
                f"few enough rows that {MIN_CORRIDOR_M} m stay open between two (rows span "
                f"{2 * max(self.walls_reach_m, 0.0):.2f} m; {spacing:.2f} m apart at the most "
                "rows)",
                self.walls_rows,
            )
        check(
            own,
            is_int(self.maze_cells) and self.maze_cells >= 2,
            "maze_cells",
            "an int >= 2",
            self.maze_cells,
        )
        if self.kind == "maze":
            corridor = self.maze_cell_m - self.wall_thickness_m
            need = max(MIN_CORRIDOR_M, 2 * self.clearance_m)
            check(
                own,
                corridor >= need,
                "maze_cells",
                f"few enough cells that a corridor (cell less wall_thickness_m) is >= {need} m "
                f"({MIN_CORRIDOR_M} m, and 2 x clearance_m for a start at a cell's centre); "
                f"this one is {corridor:.2f} m",
                self.maze_cells,
            )

    def _check_mixture(self, own: str) -> None:
        """`mixture`: (family, weight) pairs of distinct families other than "mix", weights > 0,
        every component's arena this one's."""
        v = self.mixture
        pairs = isinstance(v, tuple) and all(
            isinstance(p, tuple) and len(p) == 2 and isinstance(p[0], str) and is_real(p[1])
            for p in v
        )
        names = [p[0] for p in v] if pairs else []
        parts = tuple(n for n in KINDS if KINDS[n] != "mixture")
        check(
            own,
            pairs
            and (self.kind != "mixture" or len(v) > 0)
            and all(n in parts for n in names)
            and len(set(names)) == len(names)
            and all(p[1] > 0 for p in v),
            "mixture",
            f"(family, weight) pairs of distinct families of {parts}, weights > 0 (at least one "
            'pair for family "mix")',
            v,
        )
        if self.kind == "mixture":
            for name, _ in v:
                arena = FAMILIES[name].arena_half_extent_m
                check(
                    own,
                    arena == self.half_extent_m,
                    "half_extent_m",
                    f"every component's arena: {name!r} has {arena} m",
                    self.half_extent_m,
                )

    @property
    def kind(self) -> str:
        """The family's generator: "fixed", "scatter", "grid", "walls", "maze" or "mixture"."""
        return KINDS[self.family]

    @property
    def components(self) -> tuple[tuple[WorldConfig, float], ...]:
        """Mix: each component's config (`FAMILIES`) and its probability (weights normalised);
        () for any other family."""
        if self.kind != "mixture":
            return ()
        total = sum(w for _, w in self.mixture)
        return tuple((FAMILIES[name], w / total) for name, w in self.mixture)

    @property
    def walls_reach_m(self) -> float:
        """Walls: the rows' centre lines span |y| <= this (m) before the world's turn: start and
        goal bands (`WALLS_BAND_M` deep, `edge_margin_m` inside the edge) stay `clearance_m` and
        0.25 m clear of the first and the last row."""
        a = self.half_extent_m - self.edge_margin_m
        return a - WALLS_BAND_M - self.clearance_m - self.wall_thickness_m / 2 - 0.25

    @property
    def walls_spacing_m(self) -> float:
        """Walls: distance (m) between neighbouring rows' centre lines at the most rows."""
        n = self.walls_rows[1]
        return 2 * self.walls_reach_m / (n - 1) if n > 1 else math.inf

    @property
    def maze_cell_m(self) -> float:
        """Maze: side of one cell (m)."""
        return 2 * self.half_extent_m / self.maze_cells

    @property
    def fixed_layout(self) -> Layout | None:
        """The layout every episode flies, compiled into the scene: `layout` for the fixed
        family, None for the sampled ones (their obstacles are per-episode arrays)."""
        return self.layout if self.kind == "fixed" else None

    @property
    def arena_half_extent_m(self) -> float:
        """The arena is |x|, |y| <= this (m): the layout's for the fixed family, else
        `half_extent_m`."""
        return self.layout.half_extent_m if self.kind == "fixed" else self.half_extent_m

    @property
    def cell_m(self) -> float:
        """City: side of one block of the grid (m)."""
        return 2 * self.half_extent_m / self.city_blocks

    @property
    def max_boxes(self) -> int:
        """B of a sampled world's arrays (a mix's: its largest component's)."""
        if self.kind == "mixture":
            return max(c.max_boxes for c, _ in self.components)
        if self.kind == "fixed":
            return len(self.layout.boxes)
        if self.kind == "walls":
            return self.walls_rows[1] * (self.walls_gaps[1] + 1)
        if self.kind == "maze":
            return 2 * self.maze_cells * (self.maze_cells - 1) + 4
        return self.city_blocks**2 if self.kind == "grid" else self.num_boxes[1]

    @property
    def max_pillars(self) -> int:
        """P of a sampled world's arrays (a mix's: its largest component's)."""
        if self.kind == "mixture":
            return max(c.max_pillars for c, _ in self.components)
        if self.kind == "fixed":
            return len(self.layout.pillars)
        return self.num_pillars[1] if self.kind == "scatter" else 0

    def replace(self, **changes) -> WorldConfig:
        return dataclasses.replace(self, **changes)


FAMILIES: dict[str, WorldConfig] = {
    "paper": WorldConfig(),
    "random": WorldConfig(
        family="random",
        num_boxes=(8, 20),
        num_pillars=(8, 20),
        box_half_m=(0.3, 1.5),
        pillar_radius_m=(0.2, 0.7),
    ),
    "forest": WorldConfig(
        family="forest",
        num_boxes=(0, 0),
        num_pillars=(50, 80),
        pillar_radius_m=(0.15, 0.5),
    ),
    "city": WorldConfig(family="city", box_yaw=False),
    "dense": WorldConfig(
        family="dense",
        num_boxes=(30, 45),
        num_pillars=(30, 45),
        box_half_m=(0.3, 1.0),
        pillar_radius_m=(0.2, 0.5),
        rim_to_rim=0.75,
    ),
    "walls": WorldConfig(family="walls"),
    "maze": WorldConfig(family="maze"),
}
"""Each family's default config. The random-world policy trains on "random"; "forest", "city"
and "maze" are held out for evaluation (`HELD_OUT`); "mix" (added below) mixes the others."""
FAMILIES["mix"] = WorldConfig(
    family="mix",
    mixture=(("paper", 1.0), ("random", 1.0), ("dense", 1.0), ("walls", 1.0)),
)

HELD_OUT = ("forest", "city", "maze")
"""Families no policy trains on in the reported figures (never in the default mix)."""


PHYSICS = ("rigid", "mjx")
"""The `physics` choices (`uav_rl/physics.py`)."""
SENSOR_KERNELS = ("xla", "pallas", "auto")
"""The `sensor_kernel` choices: XLA programs, the fused Pallas kernel (`sensor_kernel.py`), or
the kernel on a GPU and XLA elsewhere (`sensor_kernel.chosen`)."""
DEPTH_NOISE_FIELDS = (
    "depth_noise_std",
    "depth_dropout",
    "depth_quantization_m",
    "depth_min_range_m",
)
"""`EnvConfig`'s depth sensor imperfections, each 0 (off) by default."""
REALISTIC_SENSOR = {
    # Intel RealSense D400 Series datasheet: D435 depth RMS error < 2% at 2 m (taken as a
    # fraction of the depth at every range; the real error grows with depth).
    "depth_noise_std": 0.02,
    # Aerial Gym Simulator's default (`BaseDepthCameraConfig.sensor_noise.pixel_dropout_prob`).
    "depth_dropout": 0.01,
    # librealsense's default depth unit for the D400 series: 1 mm per z16 count.
    "depth_quantization_m": 0.001,
    # Intel RealSense D400 Series datasheet: D435 minimum depth (Min-Z) ~0.28 m at its maximum
    # resolution (1280x720); lower at lower resolutions.
    "depth_min_range_m": 0.28,
}
"""`EnvConfig` overrides of a realistic depth camera (a RealSense D435 behind the 9x12 image),
each value's source beside it: `EnvConfig(**REALISTIC_SENSOR)` or
`make_env(**REALISTIC_SENSOR)`."""
CAMERA_RANGE_FIELDS = (
    "camera_roll_deg",
    "camera_pitch_deg",
    "camera_yaw_deg",
    "horizontal_fov_offset_deg",
)
"""`EnvConfig`'s per-episode camera ranges (mount offsets and field of view), each (0.0, 0.0)
(off) by default."""
REALISTIC_CAMERA = {
    # Aerial Gym Simulator's default (`BaseDepthCameraConfig`: randomize_placement with
    # min/max_euler_rotation_deg = -5/+5 about each axis, drawn per reset).
    "camera_roll_deg": (-5.0, 5.0),
    "camera_pitch_deg": (-5.0, 5.0),
    "camera_yaw_deg": (-5.0, 5.0),
    # Intel RealSense D400 Series datasheet: D435 depth field of view 87 deg +- 3 deg
    # (horizontal), the tolerance of one unit's lens.
    "horizontal_fov_offset_deg": (-3.0, 3.0),
}
"""`EnvConfig` overrides of a depth camera mounted and built with realistic tolerances, each
value's source beside it: `EnvConfig(**REALISTIC_CAMERA)`."""
LATENCY_STEPS_MAX = 50
"""The largest latency (control steps) `obs_latency_steps` and `action_latency_steps` accept: it
sizes their per-env queues in `info`."""
REALISTIC_TIMING = {
    # DiffPhysDrone (`main_cuda.py`: act_lag = 1): the command chosen on one control step is
    # flown from the next.
    "action_latency_steps": (1, 1),
    # Own choice: a 30 fps depth camera's frame is up to 33 ms old, plus transfer and
    # inference, less than one 0.1 s control step: the image is of this step or of the last.
    "obs_latency_steps": (0, 1),
}
"""`EnvConfig` overrides of realistic observation and action latency, each value's source beside
it: `EnvConfig(**REALISTIC_TIMING)`."""
AIRFRAME_FIELDS = (
    "mass_error",
    "thrust_error",
    "linear_drag_n_s_m",
    "wind_speed_m_s",
    "wind_gust_m_s",
)
"""`EnvConfig`'s airframe and air randomisation, each off by default: drawn per episode into
`info["airframe"]` (`physics.Airframe`)."""
DYNAMICS_FIELDS = (*AIRFRAME_FIELDS, "wind_gust_tau_s", "control_jitter_substeps")
"""`EnvConfig`'s dynamics and timing randomisation fields, `REALISTIC_DYNAMICS`' keys."""
REALISTIC_DYNAMICS = {
    # Our choice: +-10% of the 1.48 kg airframe (a battery or payload of +-150 g). OmniDrones'
    # randomised hover and tracking tasks (cfg/task/HoverRand.yaml) train over 0.26-1.74x,
    # a range for adaptive control rather than for an airframe that was weighed.
    "mass_error": (-0.1, 0.1),
    # Our choice, between DiffPhysDrone's collective thrust estimate error (env_cuda.py:
    # `thr_est_error = 1 + N(0, 0.01)` per episode) and the +-30% per-motor thrust constants
    # of Aerial Gym (`motor_thrust_constant_min/max`, base_quad_config.py) and OmniDrones
    # (`RandomizeRotorParams(kf_range=(0.7, 1.3))`): +-5% per rotor, a prop or motor that is
    # within its tolerance.
    "thrust_error": (-0.05, 0.05),
    # DiffPhysDrone (env_cuda.py): linear drag acceleration 0.3-0.45 per second
    # (`drag_2[:, 1] = 0.3 + 0.15 U`, its quadratic term 0), times our 1.477 kg.
    "linear_drag_n_s_m": (0.44, 0.66),
    # DiffPhysDrone (env_cuda.py): a constant wind per episode, N(0, 1 m/s) on each
    # horizontal axis (`v_wind = randn * (1, 1, 0.2)`), whose speed is below 2 m/s 86% of the
    # time (Rayleigh); taken as uniform speeds up to 2 m/s.
    "wind_speed_m_s": (0.0, 2.0),
    # DiffPhysDrone (env_cuda.py `run`): a Gauss-Markov disturbance acceleration of std
    # 0.2 m/s^2 (`dg = dg sqrt(1 - dt/4) + 0.2 sqrt(dt/4) N`), i.e. ~0.5 m/s of gust through
    # its ~0.375 /s drag; MIL-HDBK-1797's Dryden model at 1.5 m gives sigma_u ~0.2 x the
    # 6 m wind, 0.4 m/s in a 2 m/s wind.
    "wind_gust_m_s": 0.5,
    # DiffPhysDrone's `dg`: a factor sqrt(1 - dt/4) per step, a correlation time of 8 s.
    "wind_gust_tau_s": 8.0,
    # DiffPhysDrone (main_cuda.py): the control period drawn every step as N(1/15 s, (10%)^2);
    # here +-1 physics step of the 10 per 0.1 s control step (+-10%, uniform).
    "control_jitter_substeps": 1,
}
"""`EnvConfig` overrides of a realistic airframe, air and control loop (each value's source
beside it): `make_env(**REALISTIC_DYNAMICS)`, with `REALISTIC_SENSOR` or without."""
LATENCY_FIELDS = ("obs_latency_steps", "action_latency_steps")
"""`EnvConfig`'s observation and action latency ranges, (0, 0) (off) by default."""
RANDOMISATION_FIELDS = (
    *DEPTH_NOISE_FIELDS,
    *CAMERA_RANGE_FIELDS,
    *LATENCY_FIELDS,
    *DYNAMICS_FIELDS,
)
"""Every `EnvConfig` field of the sensor's, the camera's, the timing's and the airframe's
imperfections: at their defaults the env is the ideal one (the paper's)."""
REALISTIC = {**REALISTIC_SENSOR, **REALISTIC_CAMERA, **REALISTIC_TIMING, **REALISTIC_DYNAMICS}
"""All of the realistic presets at once (`REALISTIC_SENSOR`, `REALISTIC_CAMERA`,
`REALISTIC_TIMING`, `REALISTIC_DYNAMICS`; each value's source beside it there): the
randomisation `--preset general` trains under."""


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """The paper's task. Defaults reproduce its setup where it states one (actions, reward,
    9x12 depth image); the rest are documented choices."""

    split: str = "train"
    """Which start/goal rectangles reset draws from: "train" (red, Fig. 2) or "test" (blue)."""
    world: WorldConfig = WorldConfig()
    """Where episodes fly (`uav_rl/worlds.py`): family "paper" (default) flies its `layout`
    (the paper's map unless given another) in every episode; "random", "forest", "city",
    "dense", "walls", "maze" draw a new world every episode, and "mix" a world of one of its
    `mixture`'s families."""

    physics: str = "rigid"
    """How a physics substep is computed: "rigid" (default), the quad's free-body step reduced
    from MuJoCo's Euler step (`uav_rl/rigid_body.py`, tested against `mjx.step` and `mj_step`),
    or "mjx", the generic `mjx.step` (the reference path)."""
    substep_unroll: int = 2
    """A compile option, not a change of results: rigid-body substeps per iteration of the
    control step's substep loop (a scan's unroll: the same operations in the same order for any
    value). More cut kernel launches where a step is short (few envs); fewer compile faster.
    The "mjx" physics runs its loop unrolled once. The fast and worlds presets use 1
    (`ppo.config.PRESET_ENV`). A run config written when this was a trainer field has it at
    `train.substep_unroll` (`runs.files.read_config` reads it here)."""
    physics_dt_s: float = 0.01
    """MuJoCo timestep (s)."""
    control_dt_s: float = 0.1
    """Time between two actions (s); a whole number of physics steps."""
    max_episode_steps: int = 400
    """Truncation limit in control steps (40 s at 0.1 s): about three times the longest oracle
    path at 2 m/s."""
    flight_altitude_m: float = 1.5
    """Altitude the controller holds (m); starts and goals lie at this height."""

    forward_speeds_m_s: tuple[float, ...] = (0.0, 1.0, 2.0)
    """Forward speed commands (m/s), Table 2 of the paper."""
    yaw_rates_rad_s: tuple[float, ...] = (-math.pi / 2, -math.pi / 4, 0.0, math.pi / 4, math.pi / 2)
    """Yaw rate commands (rad/s), Table 2. Action index = forward_index * len(yaw) + yaw_index."""

    goal_radius_m: float = 1.0
    """The goal is reached when the quad's centre is closer than this to it (m)."""
    quad_radius_m: float = 0.3
    """Radius of the sphere that bounds the airframe and rotors (m); used for collisions."""
    start_clearance_m: float = 1.0
    """Least horizontal distance from any start/goal rectangle to an obstacle surface (m)."""

    image_rows: int = 9
    """Depth image height (pixels)."""
    image_cols: int = 12
    """Depth image width (pixels)."""
    horizontal_fov_deg: float = 90.0
    """Horizontal field of view (deg); the camera's fovy follows from the aspect ratio."""
    max_range_m: float = 10.0
    """Depth range (m): no hit reads as this; depths are clipped to [0, max_range_m]."""
    depth_noise_std: float = 0.0
    """Multiplicative Gaussian depth noise (a fraction of the depth, >= 0; 0 = off): each pixel
    that returns reads depth * (1 + depth_noise_std * N(0, 1)), drawn afresh every step, then
    clipped to [depth_min_range_m, max_range_m]. A pixel with no return stays at max range.
    `sensor.noisy_depth` applies this and the three fields below."""
    depth_dropout: float = 0.0
    """Probability (in [0, 1]; 0 = off) that a pixel reads "no return" on a step, drawn per
    pixel and step: it reads max_range_m, as a ray that hits nothing does."""
    depth_quantization_m: float = 0.0
    """Depth resolution (m, >= 0; 0 = off): returned depths are rounded to the nearest multiple
    of this (after the noise, before the clip to the range's ends)."""
    depth_min_range_m: float = 0.0
    """Minimum range (m, in [0, max_range_m); 0 = off): a pixel whose true depth is below this
    reads "no return" (max_range_m), the value of a dropout. A real depth camera returns no
    data there: the RealSense D435 writes 0, its one invalid value, for too near and for no
    return alike, so this env keeps one "no return" value too, the max range (chosen; Aerial
    Gym gives too near a value of its own). A too-near surface then reads as open space, and a
    policy flown on a real camera reads its invalid pixels as the max range likewise."""
    sensor_culling: bool = False
    """A compile option of batched steps: cast each tile of the depth image (`culling_tiles`)
    only against the boxes and capsules whose bounds reach into the tile's frustum within range
    (`sensor.depth_image_culled`); an image where more than `culling_candidates` of a kind reach
    one tile is rendered in full (`Env.observe_batch`). The same images (to float32 rounding:
    tested against the full caster and `mj_ray`); the work per ray grows with what the ray can
    hit, not with the world's slots. Used by `AutoReset.step_batch` (the trainer); a single env's
    `observe` casts against every primitive. Meant for large images (NOTES.md, "The terminal
    observation and sensor culling")."""
    culling_tiles: tuple[int, int] = (1, 16)
    """Tiles (rows, cols) of the image for `sensor_culling`, each lowered to a divisor of the
    image's size (`sensor.tile_grid`)."""
    culling_candidates: int = 4
    """Boxes and capsules (each) a tile is cast against with `sensor_culling`."""
    sensor_kernel: str = "xla"
    """A compile option: how the depth images are cast, one of `SENSOR_KERNELS`. "xla": XLA
    programs of the caster's formulas (`sensor.cast`); "pallas": the fused kernel
    (`uav_rl.sensor_kernel`; Triton on a GPU, interpreted elsewhere, which is exact and slow),
    each ray's tests in registers, its depth written once; "auto": the kernel where the default
    backend is a GPU, XLA elsewhere. The same images (to float32 rounding; tested against
    `mj_ray`), culled or not."""
    camera_offset_m: tuple[float, float, float] = (0.1, 0.0, 0.0)
    """Camera position in the body frame (m), looking along body +x."""
    camera_roll_deg: tuple[float, float] = (0.0, 0.0)
    """Range (low, high) in [-90, 90] deg of the camera's roll on its mount, drawn uniformly per
    episode (default (0, 0): off): a turn about the optical axis, right-handed about body +x
    (positive lowers the camera's right side). Applied after pitch and yaw
    (`sensor.mount_rotation`)."""
    camera_pitch_deg: tuple[float, float] = (0.0, 0.0)
    """Range (low, high) in [-90, 90] deg of the camera's pitch on its mount, drawn uniformly per
    episode (default (0, 0): off): positive tilts the optical axis up from body +x."""
    camera_yaw_deg: tuple[float, float] = (0.0, 0.0)
    """Range (low, high) in [-90, 90] deg of the camera's yaw on its mount, drawn uniformly per
    episode (default (0, 0): off): positive turns the optical axis left, towards body +y."""
    horizontal_fov_offset_deg: tuple[float, float] = (0.0, 0.0)
    """Range (low, high) deg added to `horizontal_fov_deg`, drawn uniformly per episode (default
    (0, 0): off); the field of view stays in (0, 180) and the pixels square (the vertical FOV
    follows from the aspect ratio). With any of the four camera ranges on, each episode's
    `info` holds its draws: camera_mount_rad (3,) (roll, pitch, yaw) and camera_hfov_rad ().
    Every rendering path, `sensor_culling` included, casts the episode's camera."""

    progress_reward_scale: float = 20.0
    """Reward per metre of progress towards the goal (the paper's scaling factor)."""
    goal_reward: float = 2000.0
    """Reward on reaching the goal."""
    collision_reward: float = -1000.0
    """Reward on a collision (or leaving the arena, or a non-finite physics state)."""
    step_reward: float = -1.0
    """Reward every step."""

    obs_prev_action: bool = False
    """Add the previous action, one-hot (num_actions,), to the observation as
    `obs["prev_action"]` (zeros on an episode's first step): a step of memory for worlds where
    what left the camera's view still matters. The paper's observation leaves it out."""
    obs_latency_steps: tuple[int, int] = (0, 0)
    """Range (low, high) of the observation's latency in control steps, ints in [0, 50]
    (`LATENCY_STEPS_MAX`), drawn uniformly per episode (default (0, 0): off): the observation
    after step t shows the quad's pose after step t - d (the start pose while t < d): its depth
    image, heading and distance. The depth noise is still drawn per step and prev_action is
    the one chosen last; the reward's progress term reads the true distances. Each episode's
    `info` holds obs_latency_steps () int32 and qpos_history (high, nq), the poses after steps
    t - 1, t - 2, and so on (`Env.observed_qpos` reads them)."""
    action_latency_steps: tuple[int, int] = (0, 0)
    """Range (low, high) of the action's latency in control steps, ints in [0, 50]
    (`LATENCY_STEPS_MAX`), drawn uniformly per episode (default (0, 0): off): the command of
    the action chosen at step t is flown at step t + d, and hover (forward 0, yaw rate 0) is
    flown while t < d. A velocity command (`Env.advance_command`, ROS 2) is delayed alike.
    `info["prev_action"]` (and `obs["prev_action"]`) stays the action chosen, not the one
    flown: the policy knows what it chose. Each episode's `info` holds action_latency_steps ()
    int32 and command_queue (high, 2), the commands (forward m/s, yaw rate rad/s) chosen at
    steps t - 1, t - 2, and so on."""

    mass_error: tuple[float, float] = (0.0, 0.0)
    """Range (low, high) of the airframe's mass error u, drawn uniformly per episode: the quad
    weighs nominal x (1 + u), its inertia scaled by the same factor (a uniformly denser or
    lighter airframe). The controller keeps the nominal mass: it does not know the error.
    -0.5 < low <= high <= 1; (0, 0) = off."""
    thrust_error: tuple[float, float] = (0.0, 0.0)
    """Range (low, high) of each rotor's thrust-coefficient error u_k, drawn uniformly per rotor
    and episode: rotor k delivers its commanded (clipped) thrust x (1 + u_k), and so does its
    drag torque; unequal errors are a torque imbalance the attitude loop must reject.
    -0.5 < low <= high <= 0.5; (0, 0) = off."""
    linear_drag_n_s_m: tuple[float, float] = (0.0, 0.0)
    """Range (low, high) of the linear drag coefficient c (N per m/s), drawn uniformly per
    episode: a world-frame force -c (v - w) at the centre of mass, v the quad's velocity and w
    the wind's (horizontal, `wind_speed_m_s`, `wind_gust_m_s`). 0 <= low <= high <= 10;
    (0, 0) = off."""
    wind_speed_m_s: tuple[float, float] = (0.0, 0.0)
    """Range (low, high) of a constant horizontal wind (m/s) per episode: its speed uniform in
    the range, its direction uniform. It acts through the drag law of `linear_drag_n_s_m`
    (which must then be on). 0 <= low <= high <= 20; (0, 0) = off."""
    wind_gust_m_s: float = 0.0
    """Gusts: the standard deviation (m/s) of a gust velocity added to the wind on each
    horizontal axis, a first-order Gauss-Markov (Ornstein-Uhlenbeck) process with correlation
    time `wind_gust_tau_s`, stepped once per control step and held through its substeps,
    started in its stationary law (`physics.next_gust`). Needs `linear_drag_n_s_m` on. In
    [0, 10]; 0 = off."""
    wind_gust_tau_s: float = 2.0
    """Correlation time (s, > 0) of the gusts (`wind_gust_m_s`): successive control steps'
    gusts correlate by exp(-control_dt_s / wind_gust_tau_s)."""
    control_jitter_substeps: int = 0
    """Control-period jitter j in physics steps: each control step runs `substeps` + k physics
    steps, k uniform in {-j, ..., j} drawn per step, so the period varies by +-j physics steps
    (`data.time` advances by the steps run). An int in [0, substeps); 0 = off."""

    def __post_init__(self):
        _check(self.split in SPLITS, "split", f"one of {SPLITS}", self.split)
        _check(self.physics in PHYSICS, "physics", f"one of {PHYSICS}", self.physics)
        _check(
            is_int(self.substep_unroll) and self.substep_unroll >= 1,
            "substep_unroll",
            "an int >= 1",
            self.substep_unroll,
        )
        _check(
            isinstance(self.sensor_culling, bool),
            "sensor_culling",
            "True or False",
            self.sensor_culling,
        )
        tiles = self.culling_tiles
        _check(
            isinstance(tiles, tuple)
            and len(tiles) == 2
            and all(is_int(t) and t >= 1 for t in tiles),
            "culling_tiles",
            "a pair (rows, cols) of ints >= 1",
            tiles,
        )
        _check(
            is_int(self.culling_candidates) and self.culling_candidates >= 1,
            "culling_candidates",
            "an int >= 1",
            self.culling_candidates,
        )
        _check(
            self.sensor_kernel in SENSOR_KERNELS,
            "sensor_kernel",
            f"one of {SENSOR_KERNELS}",
            self.sensor_kernel,
        )
        for name in (
            "physics_dt_s",
            "control_dt_s",
            "flight_altitude_m",
            "goal_radius_m",
            "quad_radius_m",
            "max_range_m",
            "horizontal_fov_deg",
            "progress_reward_scale",
        ):
            v = getattr(self, name)
            _check(is_real(v) and v > 0, name, "a finite number > 0", v)
        _check(self.physics_dt_s <= 0.01, "physics_dt_s", "in (0, 0.01]", self.physics_dt_s)
        ratio = self.control_dt_s / self.physics_dt_s
        _check(
            abs(ratio - round(ratio)) < 1e-6 and round(ratio) >= 1,
            "control_dt_s",
            f"a whole multiple (>= 1) of physics_dt_s={self.physics_dt_s}",
            self.control_dt_s,
        )
        for name in ("max_episode_steps", "image_rows", "image_cols"):
            v = getattr(self, name)
            _check(isinstance(v, int) and not isinstance(v, bool) and v > 0, name, "int > 0", v)
        _check(
            self.horizontal_fov_deg < 180,
            "horizontal_fov_deg",
            "in (0, 180)",
            self.horizontal_fov_deg,
        )
        _check(
            is_real(self.start_clearance_m) and self.start_clearance_m >= self.quad_radius_m,
            "start_clearance_m",
            f">= quad_radius_m={self.quad_radius_m}",
            self.start_clearance_m,
        )
        for name in ("forward_speeds_m_s", "yaw_rates_rad_s"):
            v = getattr(self, name)
            _check(
                isinstance(v, tuple) and len(v) > 0 and all(is_real(x) for x in v),
                name,
                "a non-empty tuple of finite numbers",
                v,
            )
        _check(
            isinstance(self.obs_prev_action, bool),
            "obs_prev_action",
            "a bool",
            self.obs_prev_action,
        )
        for name in ("obs_latency_steps", "action_latency_steps"):
            v = getattr(self, name)
            _check(
                isinstance(v, tuple)
                and len(v) == 2
                and all(is_int(x) for x in v)
                and 0 <= v[0] <= v[1] <= LATENCY_STEPS_MAX,
                name,
                f"(low, high) ints, 0 <= low <= high <= {LATENCY_STEPS_MAX} (control steps)",
                v,
            )
        for name in CAMERA_RANGE_FIELDS[:3]:
            v = getattr(self, name)
            _check(
                _is_range(v) and -90 <= v[0] <= v[1] <= 90,
                name,
                "(low, high) numbers, -90 <= low <= high <= 90 (deg)",
                v,
            )
        v, fov = self.horizontal_fov_offset_deg, self.horizontal_fov_deg
        _check(
            _is_range(v) and is_real(fov) and 0 < fov + v[0] and fov + v[1] < 180,
            "horizontal_fov_offset_deg",
            f"(low, high) numbers, low <= high, with horizontal_fov_deg={fov} + each in (0, 180)",
            v,
        )
        for name in ("goal_reward", "collision_reward", "step_reward"):
            _check(is_real(getattr(self, name)), name, "a finite number", getattr(self, name))
        _check(
            isinstance(self.camera_offset_m, tuple)
            and len(self.camera_offset_m) == 3
            and all(is_real(x) for x in self.camera_offset_m),
            "camera_offset_m",
            "3 finite numbers (m)",
            self.camera_offset_m,
        )
        for name in ("depth_noise_std", "depth_quantization_m"):
            v = getattr(self, name)
            _check(is_real(v) and v >= 0, name, "a finite number >= 0 (0 = off)", v)
        _check(
            is_real(self.depth_dropout) and 0 <= self.depth_dropout <= 1,
            "depth_dropout",
            "a probability in [0, 1] (0 = off)",
            self.depth_dropout,
        )
        _check(
            is_real(self.depth_min_range_m)
            and 0 <= self.depth_min_range_m
            and self.depth_min_range_m < self.max_range_m,
            "depth_min_range_m",
            f"in [0, max_range_m={self.max_range_m}) m (0 = off)",
            self.depth_min_range_m,
        )
        self._check_dynamics()
        _check(isinstance(self.world, WorldConfig), "world", "a WorldConfig", self.world)
        for part in [c for c, _ in self.world.components] or [self.world]:
            if part.fixed_layout is not None:
                _check_layout(self, part.fixed_layout)
            else:
                need = self.start_clearance_m + 0.25
                _check(
                    part.clearance_m >= need,
                    "world.clearance_m",
                    f">= start_clearance_m + 0.25 = {need} m (so that `worlds.to_layout` of a "
                    "world is a valid layout)",
                    part.clearance_m,
                )

    @property
    def half_extent_m(self) -> float:
        """The arena is |x|, |y| <= this (m): the layout's for "paper", else the world's."""
        return self.world.arena_half_extent_m

    @property
    def depth_noisy(self) -> bool:
        """Whether any of the depth sensor's imperfections is on (`depth_noise_std`,
        `depth_dropout`, `depth_quantization_m`, `depth_min_range_m`); off, an observation
        draws no random numbers and is the exact depth."""
        return any(getattr(self, name) > 0 for name in DEPTH_NOISE_FIELDS)

    def _check_dynamics(self) -> None:
        """The airframe, wind and timing fields (`DYNAMICS_FIELDS`)."""
        for name, lo, hi, allowed in (
            ("mass_error", -0.5, 1.0, "-0.5 < low <= high <= 1"),
            ("thrust_error", -0.5, 0.5, "-0.5 < low <= high <= 0.5"),
            ("linear_drag_n_s_m", 0.0, 10.0, "0 <= low <= high <= 10 (N s/m)"),
            ("wind_speed_m_s", 0.0, 20.0, "0 <= low <= high <= 20 (m/s)"),
        ):
            v = getattr(self, name)
            ok = isinstance(v, tuple) and len(v) == 2 and all(is_real(x) for x in v)
            in_range = ok and lo <= v[0] <= v[1] <= hi and (lo >= 0 or v[0] > lo)
            _check(in_range, name, f"(low, high) numbers, {allowed}; (0, 0) = off", v)
        _check(
            is_real(self.wind_gust_m_s) and 0 <= self.wind_gust_m_s <= 10,
            "wind_gust_m_s",
            "a number in [0, 10] (m/s; 0 = off)",
            self.wind_gust_m_s,
        )
        _check(
            is_real(self.wind_gust_tau_s) and self.wind_gust_tau_s > 0,
            "wind_gust_tau_s",
            "a finite number > 0 (s)",
            self.wind_gust_tau_s,
        )
        for name, off in (("wind_speed_m_s", (0.0, 0.0)), ("wind_gust_m_s", 0.0)):
            _check(
                getattr(self, name) == off or self.linear_drag_n_s_m[1] > 0,
                name,
                f"{off} (off) unless linear_drag_n_s_m is on: wind acts through the drag",
                getattr(self, name),
            )
        j = self.control_jitter_substeps
        _check(
            is_int(j) and 0 <= j < self.substeps,
            "control_jitter_substeps",
            f"an int in [0, substeps={self.substeps}) (0 = off)",
            j,
        )

    @property
    def airframe_randomised(self) -> bool:
        """Whether an episode draws its airframe and air (`mass_error`, `thrust_error`,
        `linear_drag_n_s_m`, `wind_speed_m_s`, `wind_gust_m_s`): `Env.initial`'s
        `info["airframe"]`. Off, a step computes the nominal airframe in still air, with no
        random draw."""
        return any(getattr(self, name) != getattr(EnvConfig, name) for name in AIRFRAME_FIELDS)

    @property
    def obs_delayed(self) -> bool:
        """Whether `obs_latency_steps` is on (its high end > 0)."""
        return self.obs_latency_steps[1] > 0

    @property
    def action_delayed(self) -> bool:
        """Whether `action_latency_steps` is on (its high end > 0)."""
        return self.action_latency_steps[1] > 0

    @property
    def camera_randomized(self) -> bool:
        """Whether any camera range (`CAMERA_RANGE_FIELDS`) is on; off, every episode flies the
        nominal camera and draws no random numbers for it."""
        return any(getattr(self, name) != (0.0, 0.0) for name in CAMERA_RANGE_FIELDS)

    @property
    def obs_size(self) -> int:
        """Length of the flat observation (`ppo.networks.flatten_obs`)."""
        extra = self.num_actions if self.obs_prev_action else 0
        return self.image_rows * self.image_cols + 2 + extra

    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        return round(self.control_dt_s / self.physics_dt_s)

    @property
    def num_actions(self) -> int:
        return len(self.forward_speeds_m_s) * len(self.yaw_rates_rad_s)

    @property
    def fovy_deg(self) -> float:
        """Vertical field of view (deg), MuJoCo's camera `fovy`."""
        half = math.radians(self.horizontal_fov_deg) / 2
        return math.degrees(2 * math.atan(math.tan(half) * self.image_rows / self.image_cols))

    def replace(self, **changes) -> EnvConfig:
        return dataclasses.replace(self, **changes)

    def ideal(self) -> EnvConfig:
        """This config with every imperfection off (`RANDOMISATION_FIELDS` at their defaults):
        the same task, observation and world, flown with an exact sensor, no latency and the
        nominal airframe in still air."""
        return self.replace(**{f: getattr(EnvConfig, f) for f in RANDOMISATION_FIELDS})

    def to_dict(self) -> dict:
        """JSON-able form; `from_dict` inverts it."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> EnvConfig:
        """The config of `to_dict` (a run's config.json "env"); keys left out take their
        defaults. ConfigError naming the key for an unknown key or a bad value.

        Older forms still load: a config written before the fixed world's layout moved into
        `world` has it at "layout" (read into `world.layout`); one written before
        `substep_unroll` takes the default."""
        _known(cls, d, "", legacy=("layout",))
        d = dict(d)
        if "world" in d or "layout" in d:
            w = dict(_known(WorldConfig, d.pop("world", {}), "world."))
            if "layout" in w:
                w["layout"] = _layout_from_dict(w["layout"], "world.layout.")
            if "layout" in d:  # the older form
                w.setdefault("layout", _layout_from_dict(d.pop("layout"), "layout."))
            try:
                d["world"] = WorldConfig(**{k: _tuples(v) for k, v in w.items()})
            except ConfigError as e:  # named from the env: world.<field>
                raise ConfigError("EnvConfig", f"world.{e.field}", e.allowed, e.value) from e
        for key, value in d.items():
            if isinstance(value, list):
                d[key] = tuple(value)
        return cls(**d)


__all__ = [
    "CAMERA_RANGE_FIELDS",
    "AIRFRAME_FIELDS",
    "DEPTH_NOISE_FIELDS",
    "DYNAMICS_FIELDS",
    "FAMILIES",
    "HELD_OUT",
    "KINDS",
    "LATENCY_FIELDS",
    "LATENCY_STEPS_MAX",
    "RANDOMISATION_FIELDS",
    "REALISTIC",
    "REALISTIC_CAMERA",
    "REALISTIC_DYNAMICS",
    "REALISTIC_SENSOR",
    "REALISTIC_TIMING",
    "SPLITS",
    "ConfigError",
    "EnvConfig",
    "WorldConfig",
    "is_real",
]


def _known(cls, d, prefix: str, legacy: tuple[str, ...] = ()) -> dict:
    """`d` itself if it is a dict whose keys are all fields of `cls` (or `legacy` keys that
    `from_dict` still reads), else ConfigError."""
    names = [f.name for f in dataclasses.fields(cls)]
    if not isinstance(d, dict):
        raise ConfigError("EnvConfig", prefix.rstrip(".") or "env", "a JSON object", d)
    for key in d:
        if key not in names and key not in legacy:
            raise ConfigError("EnvConfig", prefix + key, f"a known key ({', '.join(names)})", key)
    return d


def _tuples(value):
    """`value` with its JSON lists, nested ones too, as tuples (a `WorldConfig` field's form)."""
    return tuple(_tuples(v) for v in value) if isinstance(value, list) else value


def _layout_from_dict(lay, prefix: str) -> Layout:
    """The `Layout` of its `dataclasses.asdict` form; keys left out take `DEFAULT_LAYOUT`'s."""
    lay = dict(_known(Layout, lay, prefix))
    for key, kind in (
        ("boxes", Box),
        ("pillars", Pillar),
        ("train_rects", Rect),
        ("test_rects", Rect),
    ):
        lay[key] = _items(kind, lay.get(key, ()), f"{prefix}{key}")
    return dataclasses.replace(DEFAULT_LAYOUT, **lay)


def _items(kind, items, name: str) -> tuple:
    """The `kind` objects (Box, Pillar, Rect) of a JSON list of their dicts, else ConfigError."""
    fields = ", ".join(f.name for f in dataclasses.fields(kind))
    if not isinstance(items, list | tuple):
        raise ConfigError("EnvConfig", name, f"a list of objects with {fields}", items)
    out = []
    for x in items:
        try:
            out.append(kind(**_known(kind, x, f"{name}.")))
        except TypeError:  # a required key left out
            raise ConfigError("EnvConfig", name, f"objects with {fields}", x) from None
    return tuple(out)


def _is_range(v) -> bool:
    """A (low, high) tuple of finite numbers, low <= high."""
    return isinstance(v, tuple) and len(v) == 2 and all(is_real(x) for x in v) and v[0] <= v[1]


def _check(ok: bool, field: str, allowed: str, value) -> None:
    if not ok:
        raise ConfigError("EnvConfig", field, allowed, value)


def _check_layout(cfg: EnvConfig, lay: Layout) -> None:
    """The fixed world's layout `lay` is a valid arena for `cfg`: its errors name
    `world.layout.<field>`."""
    _check(
        is_real(lay.half_extent_m) and lay.half_extent_m >= 10.0,
        "world.layout.half_extent_m",
        ">= 10 (a 20 m x 20 m arena at least)",
        lay.half_extent_m,
    )
    for b in lay.boxes:
        _check(
            min(b.half_x_m, b.half_y_m, b.height_m) > 0, "world.layout.boxes", "positive sizes", b
        )
    for p in lay.pillars:
        _check(min(p.radius_m, p.height_m) > 0, "world.layout.pillars", "positive sizes", p)
    for split in SPLITS:
        rects = lay.rects(split)
        name = f"world.layout.{split}_rects"
        _check(len(rects) >= 2, name, "at least 2 rectangles (start and goal differ)", len(rects))
        for r in rects:
            inside = -lay.half_extent_m < r.x_min < r.x_max < lay.half_extent_m and (
                -lay.half_extent_m < r.y_min < r.y_max < lay.half_extent_m
            )
            _check(inside, name, "rectangles with min < max inside the arena", r)
            xs = np.linspace(r.x_min, r.x_max, 25)
            ys = np.linspace(r.y_min, r.y_max, 25)
            grid = np.stack(np.meshgrid(xs, ys), -1)
            # The rectangle's closest point to a convex obstacle may lie between grid points, so
            # demand the grid spacing's half-diagonal on top of the clearance.
            slack = 0.5 * np.hypot(xs[1] - xs[0], ys[1] - ys[0])
            clear = float(lay.clearance(grid).min()) if lay.num_obstacles else np.inf
            _check(
                clear >= cfg.start_clearance_m + slack,
                name,
                f"clear of every obstacle by start_clearance_m={cfg.start_clearance_m} m",
                f"{r} at {clear:.2f} m",
            )
    for a in lay.train_rects:
        for b in lay.test_rects:
            overlap = (
                a.x_min < b.x_max and b.x_min < a.x_max and a.y_min < b.y_max and b.y_min < a.y_max
            )
            _check(
                not overlap, "world.layout.test_rects", "disjoint from every training rectangle", b
            )
