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

from uav_rl import sensor_kernel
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
    # Chosen once from the model: every box turned about z only / every capsule upright. The
    # caster then skips the parts of the frame transform that are known to be identity.
    boxes_yaw_only: bool = struct.field(pytree_node=False, default=False)
    capsules_upright: bool = struct.field(pytree_node=False, default=False)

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
        # float32 on the host: a device-side conversion would compile a program for each
        return jax.device_put(
            np.stack([np.asarray(r[k], np.float64) for r in rows]).astype(np.float32)
        )

    def upright(rots, tol=1e-6):  # local z is world z for every rotation
        return all(abs(r[1][2, 2] - 1.0) < tol for r in rots)

    caps_upright = all(np.abs(r[1] - np.eye(3)).max() < 1e-6 for r in out["cap"])
    return Geometry(
        boxes_yaw_only=upright(out["box"]),
        capsules_upright=caps_upright,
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
    rot_body: jax.Array  # (3, 3) camera-to-body rotation (times diag(s, s, 1) if fov_scaled)
    max_range_m: float = struct.field(pytree_node=False, default=10.0)
    # Whether rot_body's x and y columns are scaled by s, the tangent of the field of view's
    # half-angle over the rays' (`mounted`): a ray's direction is still rot_body @ ray, but a
    # frustum plane's normal turns by rot_body's inverse transpose.
    fov_scaled: bool = struct.field(pytree_node=False, default=False)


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
        rays=jax.device_put(rays.astype(np.float32)),
        pos_body=jax.device_put(m.cam_pos[cam.id].astype(np.float32)),
        rot_body=jax.device_put(rot.reshape(3, 3).astype(np.float32)),
        max_range_m=float(max_range_m),
    )


def mount_rotation(roll_pitch_yaw_rad: jax.Array) -> jax.Array:
    """(3, 3) turn of a camera on its mount, in the body frame, by (roll, pitch, yaw) (3,) rad:
    Rz(yaw) Ry(-pitch) Rx(roll), intrinsic angles: yaw turns the optical axis (body +x) left
    about body z, pitch then tilts it up, and roll then turns the camera about it."""
    roll, pitch, yaw = roll_pitch_yaw_rad[0], roll_pitch_yaw_rad[1], roll_pitch_yaw_rad[2]
    cr, sr, cp, sp, cy, sy = (f(a) for a in (roll, pitch, yaw) for f in (jp.cos, jp.sin))
    one, zero = jp.ones_like(cr), jp.zeros_like(cr)
    rz = jp.array([[cy, -sy, zero], [sy, cy, zero], [zero, zero, one]])
    ry = jp.array([[cp, zero, -sp], [zero, one, zero], [sp, zero, cp]])  # Ry(-pitch)
    rx = jp.array([[one, zero, zero], [zero, cr, -sr], [zero, sr, cr]])
    return _matmul(_matmul(rz, ry), rx)


def _matmul(a: jax.Array, b: jax.Array) -> jax.Array:
    """a @ b of (3, 3) matrices as broadcast products, not a dot_general (see `_to_local`)."""
    return jp.sum(a[:, :, None] * b[None], 1)


def mounted(cam: Camera, roll_pitch_yaw_rad: jax.Array, fov_scale: jax.Array) -> Camera:
    """`cam` turned on its mount by `mount_rotation(roll_pitch_yaw_rad)` (3,) and with its field
    of view scaled by `fov_scale` () (> 0: the tangent of each half-angle times it): one
    episode's camera. The rays stay `cam`'s; the turn and the scale go into `rot_body` (9
    numbers per env, not a ray per pixel): rot_body = M @ cam.rot_body @ diag(s, s, 1), whose
    rays keep z component -1 in the camera's frame, so the caster's ray parameter is still
    the z-depth."""
    scale = jp.stack([fov_scale, fov_scale, jp.ones_like(fov_scale)])
    rot = _matmul(mount_rotation(roll_pitch_yaw_rad), cam.rot_body) * scale  # columns scaled
    return cam.replace(rot_body=rot, fov_scaled=True)


def camera_pose(cam: Camera, body_pos: jax.Array, body_quat: jax.Array):
    """World position (3,) and camera-to-world rotation (3, 3) of `cam` on a body at a pose
    (times diag(s, s, 1) where `cam.fov_scaled`)."""
    rot = quat_to_mat(body_quat)
    # broadcast products, not matmuls: see _to_local
    return body_pos + jp.sum(rot * cam.pos_body, -1), jp.sum(rot[:, :, None] * cam.rot_body, 1)


def _to_local(rot: jax.Array, pos: jax.Array, origin: jax.Array, dirs: jax.Array):
    """The ray origin and directions in each primitive's frame, one coordinate per array so the
    ray axis stays the long, contiguous one: origin (3 x (K, 1)), directions (3 x (K, R)).

    Broadcast products, not einsum/matmul: XLA:CPU (jaxlib 0.10.2) miscompiled the dot_general
    form fused with the rest of the caster under vmap at batch >= 32 (hits metres off; NOTES.md).
    """
    rel = origin[None] - pos  # (K, 3)
    lp = [jp.sum(rot[:, :, i] * rel, -1)[:, None] for i in range(3)]
    lv = [sum(rot[:, j, i][:, None] * dirs[None, :, j] for j in range(3)) for i in range(3)]
    return lp, lv


def _to_local_yaw(rot: jax.Array, pos: jax.Array, origin: jax.Array, dirs: jax.Array):
    """`_to_local` for rotations about z only: 4 products per ray instead of 9."""
    rel = origin[None] - pos  # (K, 3)
    c, s = rot[:, 0, 0][:, None], rot[:, 1, 0][:, None]  # (K, 1)
    vx, vy = dirs[None, :, 0], dirs[None, :, 1]  # (1, R)
    lp = [c[:, 0] * rel[:, 0] + s[:, 0] * rel[:, 1], -s[:, 0] * rel[:, 0] + c[:, 0] * rel[:, 1]]
    lp = [x[:, None] for x in lp] + [rel[:, 2:3]]
    return lp, [c * vx + s * vy, -s * vx + c * vy, dirs[None, :, 2]]


def _nearest(t: jax.Array, ok: jax.Array) -> jax.Array:
    """Min over primitives (axis 0) of the valid, non-negative hits; `_BIG` if none."""
    return jp.min(jp.where(ok & (t >= 0), t, _BIG), axis=0)


def _cast_boxes(g: Geometry, origin: jax.Array, dirs: jax.Array) -> jax.Array:
    """Slab test: the entry parameter, or the exit one for a ray starting inside (as mj_ray)."""
    to_local = _to_local_yaw if g.boxes_yaw_only else _to_local
    lp, lv = to_local(g.box_rot, g.box_pos, origin, dirs)
    t_near, t_far = -jp.inf, jp.inf
    for i in range(3):
        inv = 1.0 / jp.where(jp.abs(lv[i]) < 1e-30, 1e-30, lv[i])  # parallel: +-huge, no NaN
        h = g.box_half[:, i : i + 1]
        t1, t2 = (-h - lp[i]) * inv, (h - lp[i]) * inv
        t_near = jp.maximum(t_near, jp.minimum(t1, t2))
        t_far = jp.minimum(t_far, jp.maximum(t1, t2))
    t = jp.where(t_near >= 0, t_near, t_far)
    return _nearest(t, t_near <= t_far)


def _roots(px, py, pz, vx, vy, vz, radius):
    """Both ray parameters where |(p + t v)| = radius (over the given components, pz/vz may be
    None), in the closest-approach form that keeps float32 accurate near grazing rays."""
    comps = [(px, vx), (py, vy)] + ([(pz, vz)] if pz is not None else [])
    a = sum(v * v for _, v in comps)
    a_safe = jp.maximum(a, 1e-20)
    t_ca = -sum(p * v for p, v in comps) / a_safe
    miss2 = sum((p + t_ca * v) ** 2 for p, v in comps)
    half_chord2 = radius**2 - miss2
    dt = jp.sqrt(jp.maximum(half_chord2, 0.0) / a_safe)
    ok = (half_chord2 >= 0) & (a > 1e-20)
    return (t_ca - dt, t_ca + dt), ok


def _cast_capsules(g: Geometry, origin: jax.Array, dirs: jax.Array) -> jax.Array:
    """Cylinder side (|z| <= half) and the two hemispherical caps (beyond +-half)."""
    if g.capsules_upright:  # the ray directions need no transform at all: (1, R) each
        rel = origin[None] - g.cap_pos
        (px, py, pz), (vx, vy, vz) = (
            [rel[:, i : i + 1] for i in range(3)],
            [dirs[None, :, i] for i in range(3)],
        )
    else:
        (px, py, pz), (vx, vy, vz) = _to_local(g.cap_rot, g.cap_pos, origin, dirs)
    r, h = g.cap_radius[:, None], g.cap_half[:, None]
    best = jp.full(dirs.shape[:1], _BIG, dirs.dtype)
    roots, ok = _roots(px, py, None, vx, vy, None, r)
    for t in roots:
        best = jp.minimum(best, _nearest(t, ok & (jp.abs(pz + t * vz) <= h)))
    for side in (1.0, -1.0):
        roots, ok = _roots(px, py, pz - side * h, vx, vy, vz, r)
        for t in roots:
            best = jp.minimum(best, _nearest(t, ok & (side * (pz + t * vz) >= h)))
    return best


def _cast_planes(g: Geometry, origin: jax.Array, dirs: jax.Array) -> jax.Array:
    (px, py, pz), (vx, vy, vz) = _to_local(g.plane_rot, g.plane_pos, origin, dirs)
    front = vz < -1e-15  # mj_ray hits a plane's front face only
    t = -pz / jp.where(front, vz, -1.0)
    hx, hy = g.plane_half[:, :1], g.plane_half[:, 1:]
    inside = ((hx <= 0) | (jp.abs(px + t * vx) <= hx)) & ((hy <= 0) | (jp.abs(py + t * vy) <= hy))
    return _nearest(t, front & inside)


PER_PRIMITIVE_MIN_TESTS = 12288
"""A cast of an image whose rays times the primitives of its largest kind reach this many
ray-primitive tests is cast one primitive at a time (`cast`'s `each`): the rays' running minimum
is then the only array of the image's size, where the broadcast form's (primitives, rays)
intermediates are materialised under vmap once they are large (at 64x64 and 65,536 envs, 20 GiB
each: XLA:GPU neither fuses them into the min nor fits them). Measured at 65,536 envs on random
worlds (`experiments/results/bench_env_cameras_scan_h200.json`, one H200): the culled 32x32
image (4 candidates a kind x 1,024 rays = 4,096 tests) ran 6.65 M env steps/s in the broadcast
form against 5.73 M as a scan; the culled 64x64 one (16,384) asked for 109 GiB in the broadcast
form. Below the threshold stay the paper's 9x12 and every family's 9x12 image (forest: 80
pillars x 108 rays = 8,640), as before; the full caster at 32x32 (20 boxes x 1,024) and
everything at 64x64 are cast one primitive at a time."""


def _per_primitive(num_rays: int, *counts: int) -> bool:
    """Whether a cast of `num_rays` rays against kinds of `counts` primitives each is made one
    primitive at a time (`PER_PRIMITIVE_MIN_TESTS`)."""
    return num_rays * max(counts, default=0) >= PER_PRIMITIVE_MIN_TESTS


_KINDS = (  # each kind's fields of `Geometry` and its caster
    (("box_pos", "box_rot", "box_half"), _cast_boxes),
    (("cap_pos", "cap_rot", "cap_radius", "cap_half"), _cast_capsules),
    (("plane_pos", "plane_rot", "plane_half"), _cast_planes),
)


def cast(g: Geometry, origin: jax.Array, dirs: jax.Array, each: bool = False) -> jax.Array:
    """Ray parameters (R,) to the nearest surface along origin + t * dirs[r], t >= 0, in units of
    |dirs[r]| (like `mj_ray`); `_BIG` where nothing is hit. origin: (3,), dirs: (R, 3).
    With `each`, the primitives of each kind are cast one after another (a scan: one
    primitive against every ray per iteration, the running min its carry) and their hits
    min-reduced as they come: the same values (a min is exact in any order), and no (K, R)
    array, nor K arrays of (R,) alive at once (an unrolled loop of them was scheduled all at
    once: 181 GiB at 64x64 and 65,536 envs on an H100)."""
    t = jp.full(dirs.shape[:1], _BIG, dirs.dtype)
    for fields, cast_kind in _KINDS:
        if not getattr(g, fields[0]).shape[0]:
            continue
        if not each:
            t = jp.minimum(t, cast_kind(g, origin, dirs))
            continue

        def body(t, prim, fields=fields, cast_kind=cast_kind):  # one primitive's fields
            one = g.replace(**{f: prim[f][None] for f in fields})
            return jp.minimum(t, cast_kind(one, origin, dirs)), None

        prims = {f: getattr(g, f) for f in fields}
        t, _ = jax.lax.scan(body, t, prims, unroll=True if UNROLL_PRIMITIVE_SCAN else 1)
    return t


UNROLL_PRIMITIVE_SCAN = False
"""Trace `cast(each=True)`'s scan fully unrolled instead (no loop left): the same operations,
for XLA's cost analysis, which counts a loop's body once (`experiments/common.py`'s
`step_cost`). Its arrays are all scheduled at once, so a program traced with it is counted,
not run."""


def depth_image(
    g: Geometry, cam: Camera, body_pos: jax.Array, body_quat: jax.Array, kernel: bool = False
) -> jax.Array:
    """(H, W) z-depth in metres for a camera on a body at (body_pos (3,), body_quat (4,));
    no hit reads as the max range; values clipped to [0, max range]. With `kernel`, cast by
    the fused kernel (`sensor_kernel.depth_tiles`, the image one tile): the same function."""
    pos, rot = camera_pose(cam, body_pos, body_quat)
    h, w, _ = cam.rays.shape
    if kernel:
        rays = cam.rays.reshape(1, h * w, 3)
        return sensor_kernel.depth_tiles(g, pos, rot, rays, cam.max_range_m).reshape(h, w)
    dirs = jp.sum(rot * cam.rays.reshape(-1, 1, 3), -1)  # (H*W, 3) world, unnormalised: t = z-depth
    t = cast(g, pos, dirs, each=_per_primitive(h * w, g.box_pos.shape[0], g.cap_pos.shape[0]))
    return jp.clip(jp.where(t >= _BIG, cam.max_range_m, t), 0.0, cam.max_range_m).reshape(h, w)


def noisy_depth(
    depth: jax.Array,
    key: jax.Array,
    max_range_m: float,
    *,
    noise_std: float = 0.0,
    dropout: float = 0.0,
    quantization_m: float = 0.0,
    min_range_m: float = 0.0,
) -> jax.Array:
    """The exact z-depth `depth` (any shape, m, in [0, max_range_m]) as an imperfect sensor
    reads it, drawn from `key` (`EnvConfig`'s `depth_*` fields say what each does). A pixel
    returns where its true depth is in [min_range_m, max_range_m); a return reads
    depth * (1 + noise_std * N(0, 1)), rounded to a multiple of quantization_m, clipped to
    [min_range_m, max_range_m]; a pixel without a return (a miss, too near, or dropped with
    probability `dropout`) reads max_range_m. A part whose value is 0 draws nothing."""
    k_noise, k_drop = jax.random.split(key)
    returns = depth < max_range_m
    if min_range_m > 0:
        returns &= depth >= min_range_m
    if noise_std > 0:
        depth = depth * (1 + noise_std * jax.random.normal(k_noise, depth.shape, depth.dtype))
    if quantization_m > 0:
        depth = jp.round(depth / quantization_m) * quantization_m
    depth = jp.clip(depth, min_range_m, max_range_m)
    if dropout > 0:
        returns &= ~jax.random.bernoulli(k_drop, dropout, depth.shape)
    return jp.where(returns, depth, jp.asarray(max_range_m, depth.dtype))


# --- Culling: each tile of the image cast only against the primitives that can reach it ---------

_CULL_MARGIN_M = 1e-3  # a primitive this close outside a tile's frustum is kept (float32 slack)


def tile_grid(rows: int, cols: int, tiles: tuple[int, int]) -> tuple[int, int]:
    """The (tile rows, tile cols) actually used for an image of rows x cols: `tiles`, each count
    lowered to the largest divisor of the image's size that does not exceed it (tiles are equal
    blocks of pixels)."""

    def fit(n, k):
        k = max(1, min(int(k), n))
        while n % k:
            k -= 1
        return k

    return fit(rows, tiles[0]), fit(cols, tiles[1])


def _tiles(x: jax.Array, grid: tuple[int, int]) -> jax.Array:
    """(H, W, ...) -> (T, H*W/T, ...): the image's pixels grouped by tile, tiles row-major."""
    h, w = x.shape[:2]
    tr, tc = grid
    x = x.reshape(tr, h // tr, tc, w // tc, *x.shape[2:])
    return jp.swapaxes(x, 1, 2).reshape(tr * tc, (h // tr) * (w // tc), *x.shape[4:])


def _untile(x: jax.Array, grid: tuple[int, int], h: int, w: int) -> jax.Array:
    """(T, H*W/T) -> (H, W), the inverse of `_tiles`."""
    tr, tc = grid
    x = x.reshape(tr, tc, h // tr, w // tc)
    return jp.swapaxes(x, 1, 2).reshape(h, w)


def _frustum_planes(rays: jax.Array, max_range_m: float):
    """Per tile, the 6 planes (normal n (T, 6, 3) in the camera frame, offset (6,)) whose
    half-spaces n . q + offset >= 0 bound every point a ray of the tile (T, R, 3; z component -1)
    can hit within range: the 4 sides through the camera and the tile's extreme pixel rays, the
    image plane (z-depth >= 0) and the far plane (z-depth <= max range)."""
    u, v = rays[..., 0], rays[..., 1]
    umin, umax, vmin, vmax = u.min(-1), u.max(-1), v.min(-1), v.max(-1)  # (T,)
    zero, one = jp.zeros_like(umin), jp.ones_like(umin)
    n = jp.stack(
        [
            jp.stack([one, zero, umin], -1),  # x >= umin * (-z)
            jp.stack([-one, zero, -umax], -1),  # x <= umax * (-z)
            jp.stack([zero, one, vmin], -1),  # y >= vmin * (-z)
            jp.stack([zero, -one, -vmax], -1),  # y <= vmax * (-z)
            jp.stack([zero, zero, -one], -1),  # -z >= 0
            jp.stack([zero, zero, one], -1),  # -z <= max range
        ],
        1,
    )  # (T, 6, 3)
    offset = jp.array([0.0, 0.0, 0.0, 0.0, 0.0, max_range_m], jp.float32)
    return n, offset


def _in_frustum(n_w, offset, rel, extent):
    """(T, K) whether primitive k may reach into tile t's frustum: for every plane, the
    primitive's farthest point along the plane's normal lies on the inner side (with
    `_CULL_MARGIN_M`). n_w (T, 6, 3) world normals, rel (K, 3) primitive centre minus camera,
    extent (T, 6, K) the primitive's support beyond its centre along each normal."""
    centre = jp.sum(n_w[:, :, None, :] * rel[None, None], -1)  # (T, 6, K)
    norm = jp.sqrt(jp.sum(n_w * n_w, -1))[..., None]  # (T, 6, 1)
    return jp.all(centre + extent + offset[None, :, None] >= -_CULL_MARGIN_M * norm, axis=1)


def _abs_dot(n_w, axes):
    """(T, 6, K) |n . axis_k| for world normals (T, 6, 3) and axes (K, 3)."""
    return jp.abs(jp.sum(n_w[:, :, None, :] * axes[None, None], -1))


def _pick(mask: jax.Array, m: int):
    """(T, m) indices of the first `m` primitives where `mask` (T, K) holds (filled with index 0:
    a primitive cast twice leaves the min unchanged), and (T,) how many hold."""
    idx = jax.vmap(lambda row: jp.nonzero(row, size=m, fill_value=0)[0])(mask)
    return idx, jp.sum(mask, -1)


def _candidate_masks(g: Geometry, cam: Camera, pos: jax.Array, rot: jax.Array, grid):
    """(boxes (T, B), capsules (T, C)) bool: which primitives reach into each tile's frustum,
    for a camera at world position `pos` (3,) with camera-to-world `rot` (3, 3); None for a kind
    the geometry has none of."""
    n_cam, offset = _frustum_planes(_tiles(cam.rays, grid), cam.max_range_m)
    if cam.fov_scaled:  # rot = R diag(s, s, 1): normals turn by R diag(1/s, 1/s, 1)
        n_cam = n_cam / jp.sum(rot * rot, 0)  # rot @ (n / (s^2, s^2, 1))
    n_w = jp.sum(rot * n_cam[..., None, :], -1)  # (T, 6, 3) world normals
    boxes = caps = None
    if g.box_pos.shape[0]:
        ext = sum(
            g.box_half[None, None, :, i] * _abs_dot(n_w, g.box_rot[:, :, i]) for i in range(3)
        )
        boxes = _in_frustum(n_w, offset, g.box_pos - pos, ext)
    if g.cap_pos.shape[0]:
        norm = jp.sqrt(jp.sum(n_w * n_w, -1))[..., None]  # (T, 6, 1)
        ext = g.cap_half[None, None] * _abs_dot(n_w, g.cap_rot[:, :, 2])
        ext = ext + g.cap_radius[None, None] * norm
        caps = _in_frustum(n_w, offset, g.cap_pos - pos, ext)
    return boxes, caps


def candidate_counts(
    g: Geometry, cam: Camera, body_pos: jax.Array, body_quat: jax.Array, tiles: tuple[int, int]
) -> tuple[jax.Array, jax.Array]:
    """(boxes (T,), capsules (T,)) int32: how many primitives of each kind reach into each tile
    of `tile_grid(H, W, tiles)` (what `depth_image_culled` compares with its `candidates`)."""
    h, w, _ = cam.rays.shape
    grid = tile_grid(h, w, tiles)
    pos, rot = camera_pose(cam, body_pos, body_quat)
    boxes, caps = _candidate_masks(g, cam, pos, rot, grid)
    none = jp.zeros((grid[0] * grid[1],), jp.int32)
    count = lambda m: none if m is None else jp.sum(m, -1, dtype=jp.int32)
    return count(boxes), count(caps)


def depth_image_culled(
    g: Geometry,
    cam: Camera,
    body_pos: jax.Array,
    body_quat: jax.Array,
    tiles: tuple[int, int],
    candidates: int,
    kernel: bool = False,
) -> tuple[jax.Array, jax.Array]:
    """`depth_image`, each tile of the image (`tile_grid(H, W, tiles)`) cast against at most
    `candidates` boxes and `candidates` capsules: those whose box (an oriented box, a capsule's
    swept segment) reaches into the tile's frustum within range; the planes always. Returns
    (depth (H, W) m, overflow () bool): where more than `candidates` of a kind reach a tile the
    image misses some and `overflow` is True; the caller renders those with `depth_image`
    (`Env.observe_batch`). Elsewhere it is `depth_image`: a primitive outside every frustum plane
    cannot be hit by a ray of the tile at a z-depth in [0, max range], and the min over the
    rest is the same min. With `kernel` the tiles are cast by the fused kernel
    (`sensor_kernel.depth_tiles`): the same function."""
    h, w, _ = cam.rays.shape
    grid = tile_grid(h, w, tiles)
    pos, rot = camera_pose(cam, body_pos, body_quat)
    rays = _tiles(cam.rays, grid)  # (T, R, 3) camera frame
    box_mask, cap_mask = _candidate_masks(g, cam, pos, rot, grid)
    gathered, overflow = {}, jp.bool_(False)  # per tile (T, m, ...): the candidates
    most = 0  # the most candidates of a kind a tile is cast against
    if box_mask is not None:
        idx, count = _pick(box_mask, min(candidates, g.box_pos.shape[0]))
        overflow |= jp.any(count > idx.shape[1])
        most = max(most, idx.shape[1])
        gathered.update(box_pos=g.box_pos[idx], box_rot=g.box_rot[idx], box_half=g.box_half[idx])
    if cap_mask is not None:
        idx, count = _pick(cap_mask, min(candidates, g.cap_pos.shape[0]))
        overflow |= jp.any(count > idx.shape[1])
        most = max(most, idx.shape[1])
        gathered.update(
            cap_pos=g.cap_pos[idx],
            cap_rot=g.cap_rot[idx],
            cap_radius=g.cap_radius[idx],
            cap_half=g.cap_half[idx],
        )

    # the candidates materialised before the cast: their gathers are not fused (and copied)
    # into the cast's elementwise kernels (NOTES.md, "The terminal observation and sensor
    # culling": the culled step's GPU compile)
    gathered = jax.lax.optimization_barrier(gathered)
    if kernel:
        depth = sensor_kernel.depth_tiles(g.replace(**gathered), pos, rot, rays, cam.max_range_m)
        return _untile(depth, grid, h, w), overflow
    each = _per_primitive(h * w, most)  # the tiles' casts are vmapped: the image's rays count

    def one_tile(sub, tile_dirs):  # the tile's candidates (m, ...), its rays (R, 3)
        return cast(g.replace(**sub), pos, tile_dirs, each=each)

    dirs = jp.sum(rot * rays[..., None, :], -1)  # (T, R, 3) world, as depth_image's
    t = jax.vmap(one_tile)(gathered, dirs)  # (T, R)
    t = _untile(t, grid, h, w)
    return jp.clip(jp.where(t >= _BIG, cam.max_range_m, t), 0.0, cam.max_range_m), overflow
