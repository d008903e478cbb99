"""Analytic collision test of the quad's hull sphere against the static scene.

The env simulates no contacts (an episode ends at the first one), so MJX's collision pipeline,
the most expensive part of `mjx.step` here, is off. This computes what MuJoCo's sphere-box,
sphere-capsule and sphere-plane collision functions decide (penetration > 0 at zero margin);
`tests/test_collision.py` checks it against `mj_collision` on a model with contacts on.
"""

from __future__ import annotations

import jax
import jax.numpy as jp

from uav_rl.layout import box_distance
from uav_rl.sensor import Geometry


def clearance(g: Geometry, center: jax.Array, radius: float) -> jax.Array:
    """Signed distance () from a sphere at `center` (3,) with `radius` to the nearest primitive:
    negative when they overlap."""
    d = jp.inf
    if g.box_pos.shape[0]:
        lp = jp.sum(g.box_rot * (center[None] - g.box_pos)[:, :, None], axis=1)  # (B, 3)
        d = jp.minimum(d, jp.min(box_distance(lp, g.box_half, jp)))
    if g.cap_pos.shape[0]:
        lp = jp.sum(g.cap_rot * (center[None] - g.cap_pos)[:, :, None], axis=1)  # (C, 3)
        z = jp.clip(lp[:, 2], -g.cap_half, g.cap_half)
        seg = lp - jp.stack([jp.zeros_like(z), jp.zeros_like(z), z], -1)
        d = jp.minimum(d, jp.min(jp.linalg.norm(seg, axis=-1) - g.cap_radius))
    if g.plane_pos.shape[0]:
        lp = jp.sum(g.plane_rot * (center[None] - g.plane_pos)[:, :, None], axis=1)
        d = jp.minimum(d, jp.min(lp[:, 2]))  # MuJoCo's plane collides as an infinite plane
    return d - radius


def collides(g: Geometry, center: jax.Array, radius: float) -> jax.Array:
    """True () where the hull sphere overlaps any primitive."""
    return clearance(g, center, radius) < 0.0
