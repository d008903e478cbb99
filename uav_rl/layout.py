"""The arena: static obstacles and the start/goal rectangles (the paper's single world, Fig. 2).

Everything here is plain Python/NumPy data; `scene.py` turns it into MJCF and `sensor.py` /
`collision.py` read the compiled model's geoms, so a layout has one source of truth.
"""

from __future__ import annotations

import dataclasses

import numpy as np

SPLITS = ("train", "test")
"""The two sets of start/goal rectangles (or of sampled worlds): trained on, and held out."""


def box_distance(local, half, xp=np):
    """Signed distance (...) from points `local` (..., D), in a box's own frame, to the surface
    of the box of half sizes `half` (..., D): negative inside. The one box distance of the
    package: on the host (`xp=np`) and in traced code (`xp=jax.numpy`: world sampling, the hull
    test)."""
    q = xp.abs(local) - half
    return xp.linalg.norm(xp.maximum(q, 0.0), axis=-1) + xp.minimum(xp.max(q, -1), 0.0)


@dataclasses.dataclass(frozen=True)
class Box:
    """An upright box standing on the floor."""

    x_m: float
    y_m: float
    half_x_m: float
    half_y_m: float
    height_m: float
    yaw_rad: float = 0.0


@dataclasses.dataclass(frozen=True)
class Pillar:
    """A vertical capsule pillar (MJX ray-casts and collides capsules, not cylinders)."""

    x_m: float
    y_m: float
    radius_m: float
    height_m: float


@dataclasses.dataclass(frozen=True)
class Rect:
    """An axis-aligned rectangle of start/goal coordinates, (x_min, x_max, y_min, y_max) in m."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float

    def as_array(self) -> np.ndarray:
        return np.array([self.x_min, self.x_max, self.y_min, self.y_max], np.float32)


@dataclasses.dataclass(frozen=True)
class Layout:
    """A static world: arena bounds, obstacles, and the train/test start-goal rectangles."""

    half_extent_m: float
    boxes: tuple[Box, ...]
    pillars: tuple[Pillar, ...]
    train_rects: tuple[Rect, ...]
    test_rects: tuple[Rect, ...]

    @property
    def num_obstacles(self) -> int:
        return len(self.boxes) + len(self.pillars)

    def rects(self, split: str) -> tuple[Rect, ...]:
        """The start/goal rectangles of `split` (one of `SPLITS`)."""
        return {"train": self.train_rects, "test": self.test_rects}[split]

    def clearance(self, xy: np.ndarray) -> np.ndarray:
        """Horizontal distance (m) from points `xy` (..., 2) to the nearest obstacle surface."""
        xy = np.asarray(xy, np.float64)
        d = np.full(xy.shape[:-1], np.inf)
        for b in self.boxes:
            c, s = np.cos(b.yaw_rad), np.sin(b.yaw_rad)
            rel = xy - np.array([b.x_m, b.y_m])
            local = np.stack(
                [c * rel[..., 0] + s * rel[..., 1], -s * rel[..., 0] + c * rel[..., 1]], -1
            )
            d = np.minimum(d, box_distance(local, np.array([b.half_x_m, b.half_y_m])))
        for p in self.pillars:
            d = np.minimum(d, np.linalg.norm(xy - np.array([p.x_m, p.y_m]), axis=-1) - p.radius_m)
        return d


# The default world: a 30 m x 30 m open space. A field of boxes and pillars fills the middle so
# that most straight lines between two rectangles on the rim are blocked, while corridors of at
# least ~2 m stay open between neighbours. Start/goal rectangles sit on the rim: at the middle
# of each side and in each corner, alternately training (red in the paper's Fig. 2) and test
# (blue) ones.
_H = 4.0  # obstacle height, m: well above the flight altitude, so the quad must go around

DEFAULT_LAYOUT = Layout(
    half_extent_m=15.0,
    boxes=(
        Box(-6.0, 6.0, 1.0, 1.0, _H),
        Box(0.0, 6.5, 2.0, 0.6, _H),
        Box(6.0, 6.0, 0.8, 1.2, _H, 0.4),
        Box(-6.5, 0.0, 0.6, 2.0, _H),
        Box(0.0, 0.0, 1.2, 1.2, _H, 0.785398),
        Box(6.5, 0.0, 0.6, 2.0, _H),
        Box(-6.0, -6.0, 1.2, 0.8, _H, -0.4),
        Box(0.0, -6.5, 2.0, 0.6, _H),
        Box(6.0, -6.0, 1.0, 1.0, _H),
        Box(-8.5, 8.5, 0.8, 0.8, _H),
        Box(8.5, -8.5, 0.8, 0.8, _H),
        # rim walls between the side and corner rectangles
        Box(-7.0, 12.5, 0.6, 1.5, _H),
        Box(7.0, 12.5, 0.6, 1.5, _H),
        Box(-7.0, -12.5, 0.6, 1.5, _H),
        Box(7.0, -12.5, 0.6, 1.5, _H),
        Box(12.5, 7.0, 1.5, 0.6, _H),
        Box(-12.5, 7.0, 1.5, 0.6, _H),
        Box(12.5, -7.0, 1.5, 0.6, _H),
        Box(-12.5, -7.0, 1.5, 0.6, _H),
    ),
    pillars=(
        Pillar(-3.0, 3.0, 0.5, _H),
        Pillar(3.0, 3.0, 0.5, _H),
        Pillar(-3.0, -3.0, 0.5, _H),
        Pillar(3.0, -3.0, 0.5, _H),
        Pillar(-3.0, 9.0, 0.6, _H),
        Pillar(3.0, 9.0, 0.6, _H),
        Pillar(-3.0, -9.0, 0.6, _H),
        Pillar(3.0, -9.0, 0.6, _H),
        Pillar(-9.0, 3.0, 0.6, _H),
        Pillar(-9.0, -3.0, 0.6, _H),
        Pillar(9.0, 3.0, 0.6, _H),
        Pillar(9.0, -3.0, 0.6, _H),
        Pillar(8.5, 8.5, 0.7, _H),
        Pillar(-8.5, -8.5, 0.7, _H),
    ),
    # Train and test are each other's 90-degree rotation (the obstacle field nearly is too): the
    # test split asks for the same kind of flights between coordinates never trained on.
    train_rects=(
        Rect(-13.5, -11.0, -2.5, 2.5),  # west
        Rect(11.0, 13.5, -2.5, 2.5),  # east
        Rect(-13.5, -11.0, 11.0, 13.5),  # north-west
        Rect(11.0, 13.5, -13.5, -11.0),  # south-east
    ),
    test_rects=(
        Rect(-2.5, 2.5, 11.0, 13.5),  # north
        Rect(-2.5, 2.5, -13.5, -11.0),  # south
        Rect(11.0, 13.5, 11.0, 13.5),  # north-east
        Rect(-13.5, -11.0, -13.5, -11.0),  # south-west
    ),
)
