"""The depth camera: an analytic, jit-able, vmappable ray caster over the static scene.

Work per image: rows * cols rays against every static primitive (floor plane, boxes, capsules);
for the default scene that is 108 rays x 34 primitives, all evaluated as one broadcast and reduced
with a min. It computes the same function as MuJoCo's `mj_ray` over the world body's geoms (the
quad's own geoms are never in `Geometry`), converted to z-depth: rays are cast along
(x, y, -1) in the camera frame, so the ray parameter is the distance along the optical axis.
"""

from __future__ import annotations

import jax
import jax.numpy as jp
import mujoco
import numpy as np
from flax import struct

from uav_rl.quadrotor import quat_to_mat

_BIG = 1e9  # "no hit" inside the caster; replaced by the max range at the end


@struct.dataclass
class Geometry:
    """Static primitives in world coordinates. A sphere is a capsule of zero half-length."""

    box_pos: jax.Array  # (B, 3)
    box_rot: jax.Array  # (B, 3, 3) local-to-world
    box_half: jax.Array  # (B, 3)
    cap_pos: jax.Array  # (C, 3)
    cap_rot: jax.Array  # (C, 3, 3) local-to-world; the axis is local z
    cap_radius: jax.Array  # (C,)
    cap_half: jax.Array  # (C,) half-length of the axis segment
    plane_pos: jax.Array  # (P, 3)
    plane_rot: jax.Array  # (P, 3, 3); the normal is local z
    plane_half: jax.Array  # (P, 2) half-extents; <= 0 means unbounded (MuJoCo's convention)

    @property
    def num_primitives(self) -> int:
        return self.box_pos.shape[0] + self.cap_pos.shape[0] + self.plane_pos.shape[0]


def geometry_from_model(m: mujoco.MjModel) -> Geometry:
    """Collect the world body's visible geoms: what `mj_ray(..., flg_static=1)` sees of them.

    Raises for a world geom type the caster does not handle, rather than silently skipping it.
    """
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    alpha = np.where(m.geom_matid >= 0, m.mat_rgba[m.geom_matid, 3], m.geom_rgba[:, 3])
    out = {"box": [], "cap": [], "plane": []}
    t = mujoco.mjtGeom
    for g in range(m.ngeom):
        if m.geom_bodyid[g] != 0 or alpha[g] == 0:
            continue
        pos, rot, size = d.geom_xpos[g].copy(), d.geom_xmat[g].reshape(3, 3).copy(), m.geom_size[g]
        kind = m.geom_type[g]
        if kind == t.mjGEOM_BOX:
            out["box"].append((pos, rot, size.copy()))
        elif kind == t.mjGEOM_CAPSULE:
            out["cap"].append((pos, rot, size[0], size[1]))
        elif kind == t.mjGEOM_SPHERE:
            out["cap"].append((pos, rot, size[0], 0.0))
        elif kind == t.mjGEOM_PLANE:
            out["plane"].append((pos, rot, size[:2].copy()))
        else:
            raise ValueError(
                f"geom {g} ({mujoco.mjtGeom(kind).name}): the caster handles "
                "world geoms of type plane, box, capsule and sphere only"
            )

    def stack(rows, k, shape):
        if not rows:
            return jp.zeros((0, *shape), jp.float32)
        return jp.asarray(np.stack([np.asarray(r[k], np.float64) for r in rows]), jp.float32)

    return Geometry(
        box_pos=stack(out["box"], 0, (3,)),
        box_rot=stack(out["box"], 1, (3, 3)),
        box_half=stack(out["box"], 2, (3,)),
        cap_pos=stack(out["cap"], 0, (3,)),
        cap_rot=stack(out["cap"], 1, (3, 3)),
        cap_radius=stack(out["cap"], 2, ()),
        cap_half=stack(out["cap"], 3, ()),
        plane_pos=stack(out["plane"], 0, (3,)),
        plane_rot=stack(out["plane"], 1, (3, 3)),
        plane_half=stack(out["plane"], 2, (2,)),
    )


@struct.dataclass
class Camera:
    """A pinhole depth camera fixed to a body."""

    rays: jax.Array  # (H, W, 3) pixel-centre directions in the camera frame, z component -1
    pos_body: jax.Array  # (3,) camera position in the body frame
    rot_body: jax.Array  # (3, 3) camera-to-body rotation
    max_range_m: float = struct.field(pytree_node=False, default=10.0)


def camera_from_model(
    m: mujoco.MjModel, name: str, rows: int, cols: int, max_range_m: float
) -> Camera:
    """The camera `name` of the model: its pose on its body and its vertical FOV (`cam_fovy`)."""
    cam = m.camera(name)
    tan_y = np.tan(np.radians(m.cam_fovy[cam.id]) / 2)
    tan_x = tan_y * cols / rows  # square pixels
    u = ((np.arange(cols) + 0.5) / cols * 2 - 1) * tan_x  # column 0 is the left
    v = (1 - (np.arange(rows) + 0.5) / rows * 2) * tan_y  # row 0 is the top
    vv, uu = np.meshgrid(v, u, indexing="ij")
    rays = np.stack([uu, vv, -np.ones_like(uu)], -1)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, m.cam_quat[cam.id])
    return Camera(
        rays=jp.asarray(rays, jp.float32),
        pos_body=jp.asarray(m.cam_pos[cam.id], jp.float32),
        rot_body=jp.asarray(rot.reshape(3, 3), jp.float32),
        max_range_m=float(max_range_m),
    )


def camera_pose(cam: Camera, body_pos: jax.Array, body_quat: jax.Array):
    """World position (3,) and camera-to-world rotation (3, 3) of `cam` on a body at a pose."""
    rot = quat_to_mat(body_quat)
    # broadcast products, not matmuls: see to_local
    return body_pos + jp.sum(rot * cam.pos_body, -1), jp.sum(rot[:, :, None] * cam.rot_body, 1)


def to_local(rot: jax.Array, vec: jax.Array) -> jax.Array:
    """rot^T vec for rotations (K, 3, 3) and vectors (..., 3) -> (..., K, 3).

    A broadcast multiply and sum, not einsum: XLA:CPU (jaxlib 0.10.2) miscompiled the
    dot_general form fused with the rest of the caster under vmap at batch >= 32 (hits metres
    off; NOTES.md). The broadcast is also what the GPU wants for 3x3 products.
    """
    return jp.sum(rot * vec[..., None, :, None], axis=-2)


def _min_valid(t: jax.Array, ok: jax.Array, axis: int) -> jax.Array:
    return jp.min(jp.where(ok & (t >= 0), t, _BIG), axis=axis)


def _cast_boxes(g: Geometry, p: jax.Array, v: jax.Array) -> jax.Array:
    lp = jp.sum(g.box_rot * (p[None] - g.box_pos)[:, :, None], axis=1)  # (B, 3)
    lv = to_local(g.box_rot, v)  # (R, B, 3)
    safe = jp.where(jp.abs(lv) < 1e-12, 1e-12, lv)
    # Each face: the hit parameter and whether the hit lies inside the face's rectangle.
    ts, oks = [], []
    for sign in (-1.0, 1.0):
        t = (sign * g.box_half - lp) / safe  # (R, B, 3)
        hit = lp[None, :, None, :] + t[..., None] * lv[:, :, None, :]  # (R, B, face axis, 3)
        inside = jp.abs(hit) <= g.box_half[None, :, None, :] * (1 + 1e-6)
        off_axis = ~jp.eye(3, dtype=bool)  # the face's own axis is not tested
        ok = jp.all(inside | ~off_axis, axis=-1) & (jp.abs(lv) >= 1e-12)
        ts.append(t)
        oks.append(ok)
    t = jp.concatenate(ts, -1)  # (R, B, 6)
    return _min_valid(t, jp.concatenate(oks, -1), axis=(1, 2))


def _quadratic_hits(lp, lv, center_z, radius, half, part):
    """Hits of rays lp + t lv with a z-axis cylinder (part 0) or sphere at z=center_z (±1)."""
    if part == 0:
        pc, vc = lp[..., :2], lv[..., :2]
    else:
        pc, vc = lp - jp.stack([0.0 * center_z, 0.0 * center_z, center_z], -1), lv
    a = jp.sum(vc * vc, -1)
    a_safe = jp.maximum(a, 1e-20)
    t_ca = -jp.sum(pc * vc, -1) / a_safe  # closest approach
    closest = pc + t_ca[..., None] * vc
    half_chord2 = radius**2 - jp.sum(closest * closest, -1)
    dt = jp.sqrt(jp.maximum(half_chord2, 0.0) / a_safe)
    hits = []
    for t in (t_ca - dt, t_ca + dt):
        z = lp[..., 2] + t * lv[..., 2]
        region = jp.abs(z) <= half if part == 0 else part * (z - center_z) >= 0
        hits.append((t, (half_chord2 >= 0) & (a > 1e-20) & region))
    return hits


def _cast_capsules(g: Geometry, p: jax.Array, v: jax.Array) -> jax.Array:
    lp = jp.sum(g.cap_rot * (p[None] - g.cap_pos)[:, :, None], axis=1)[None]  # (1, C, 3)
    lv = to_local(g.cap_rot, v)  # (R, C, 3)
    ts, oks = [], []
    for part, cz in ((0, 0.0 * g.cap_half), (1, g.cap_half), (-1, -g.cap_half)):
        for t, ok in _quadratic_hits(lp, lv, cz, g.cap_radius, g.cap_half, part):
            ts.append(t)
            oks.append(ok)
    return _min_valid(jp.stack(ts, -1), jp.stack(oks, -1), axis=(1, 2))


def _cast_planes(g: Geometry, p: jax.Array, v: jax.Array) -> jax.Array:
    lp = jp.sum(g.plane_rot * (p[None] - g.plane_pos)[:, :, None], axis=1)  # (P, 3)
    lv = to_local(g.plane_rot, v)  # (R, P, 3)
    front = lv[..., 2] < -1e-15  # mj_ray only hits a plane's front face
    t = -lp[None, :, 2] / jp.where(front, lv[..., 2], -1.0)
    hit = lp[None, :, :2] + t[..., None] * lv[..., :2]
    half = g.plane_half[None]
    inside = jp.all((half <= 0) | (jp.abs(hit) <= half), -1)
    return _min_valid(t, front & inside, axis=1)


def cast(g: Geometry, origin: jax.Array, dirs: jax.Array) -> jax.Array:
    """Ray parameters (R,) to the nearest surface along origin + t * dirs[r], t >= 0, in units of
    |dirs[r]| (like `mj_ray`); `_BIG` where nothing is hit. origin: (3,), dirs: (R, 3)."""
    t = jp.full(dirs.shape[:1], _BIG, dirs.dtype)
    if g.box_pos.shape[0]:
        t = jp.minimum(t, _cast_boxes(g, origin, dirs))
    if g.cap_pos.shape[0]:
        t = jp.minimum(t, _cast_capsules(g, origin, dirs))
    if g.plane_pos.shape[0]:
        t = jp.minimum(t, _cast_planes(g, origin, dirs))
    return t


def depth_image(g: Geometry, cam: Camera, body_pos: jax.Array, body_quat: jax.Array) -> jax.Array:
    """(H, W) z-depth in metres for a camera on a body at (body_pos (3,), body_quat (4,));
    no hit reads as the max range; values clipped to [0, max range]."""
    pos, rot = camera_pose(cam, body_pos, body_quat)
    h, w, _ = cam.rays.shape
    dirs = jp.sum(rot * cam.rays.reshape(-1, 1, 3), -1)  # (H*W, 3) world, unnormalised: t = z-depth
    t = cast(g, pos, dirs)
    return jp.clip(jp.where(t >= _BIG, cam.max_range_m, t), 0.0, cam.max_range_m).reshape(h, w)
