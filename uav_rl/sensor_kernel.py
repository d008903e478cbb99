"""The depth caster as one fused kernel (Pallas; Triton on a GPU): each ray loops over its
tile's primitives in registers and writes its depth once.

`sensor.cast`'s XLA programs either keep a (primitives, rays) intermediate or, one primitive at
a time (`cast(each=True)`), read every ray's direction and running min from memory and write
the min back for every primitive: about 20 bytes per ray-primitive test, where the test itself
is ~30 FLOPs. Here a program casts a block of one tile's rays: it forms their world directions
from the camera's 12 numbers and the tile's camera-frame rays (shared by every image), tests
them against each of the tile's primitives (scalars, loaded in a loop), and stores the clipped
z-depth: 4 bytes a ray, whatever the count.

The formulas are `sensor`'s (`_cast_boxes`, `_cast_capsules`, `_cast_planes`) term by term, so
the image is the same function (tested against `sensor.depth_image` and `mj_ray` in
`tests/test_sensor_kernel.py`). On a backend other than a GPU the kernel is interpreted: the
same operations as ordinary XLA ones, exact and slow, for tests.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jp
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as pltriton

BIG = 1e9  # "no hit" inside the kernel, as `sensor`'s
MAX_BLOCK_RAYS = 256
"""Rays one program casts at most: a tile's rays are split into blocks of this many."""


def chosen(choice: str) -> bool:
    """Whether `EnvConfig.sensor_kernel` `choice` casts with this kernel: "pallas" always,
    "auto" where JAX's default backend is a GPU (elsewhere the kernel is only interpreted),
    "xla" never."""
    return choice == "pallas" or (choice == "auto" and jax.default_backend() == "gpu")


PLANE_WIDTH = 14  # pos (3), rotation (9), half-extents (2)


def box_width(yaw_only: bool) -> int:
    """Scalars a box is packed into: pos (3), then cos and sin of its yaw (2) or its
    local-to-world rotation row-major (9), then its half-sizes (3)."""
    return 8 if yaw_only else 15


def capsule_width(upright: bool) -> int:
    """Scalars a capsule is packed into: pos (3), [its rotation row-major (9) unless upright],
    radius, half-length."""
    return 5 if upright else 14


def _pow2(n: int) -> int:
    return 1 << max(0, (int(n) - 1).bit_length())


def _flat(fields: list[jax.Array]) -> jax.Array:
    """(..., K, w_1), ... -> (..., pow2(K * sum w)): each primitive's scalars in a row,
    zero-padded to a power of two (Triton's blocks)."""
    x = jp.concatenate(fields, -1)
    x = x.reshape(*x.shape[:-2], -1)
    return jp.pad(x, [(0, 0)] * (x.ndim - 1) + [(0, _pow2(max(x.shape[-1], 1)) - x.shape[-1])])


def _rot_fields(rot: jax.Array) -> list[jax.Array]:
    return [rot.reshape(*rot.shape[:-2], 9)]


def _local(o, p, rot, d, yaw_only):
    """The ray origin (3 scalars) and directions (3 vectors) in a primitive's frame, as
    `sensor._to_local` / `_to_local_yaw`: rot is the primitive's scalars (cos, sin) or its
    rotation row-major (9); p its position."""
    rel = [o[i] - p[i] for i in range(3)]
    if yaw_only:
        c, s = rot
        lp = [c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1], rel[2]]
        return lp, [c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]]
    col = lambda x, i: x[0] * rot[i] + x[1] * rot[3 + i] + x[2] * rot[6 + i]  # (rot^T x)_i
    return [col(rel, i) for i in range(3)], [col(d, i) for i in range(3)]


def _nearest(t, ok):
    return jp.where(ok & (t >= 0), t, BIG)


def _box(o, d, q, yaw_only):
    """Slab test of one box (its scalars q): `sensor._cast_boxes`."""
    nr = 2 if yaw_only else 9
    lp, lv = _local(o, q[:3], q[3 : 3 + nr], d, yaw_only)
    half = q[3 + nr : 6 + nr]
    t_near = t_far = None
    for i in range(3):
        inv = 1.0 / jp.where(jp.abs(lv[i]) < 1e-30, 1e-30, lv[i])
        t1, t2 = (-half[i] - lp[i]) * inv, (half[i] - lp[i]) * inv
        lo, hi = jp.minimum(t1, t2), jp.maximum(t1, t2)
        t_near = lo if t_near is None else jp.maximum(t_near, lo)
        t_far = hi if t_far is None else jp.minimum(t_far, hi)
    return _nearest(jp.where(t_near >= 0, t_near, t_far), t_near <= t_far)


def _roots(p, v, radius):
    """`sensor._roots` over the components p (scalars), v (vectors)."""
    a = sum(x * x for x in v)
    a_safe = jp.maximum(a, 1e-20)
    t_ca = -sum(pi * vi for pi, vi in zip(p, v, strict=True)) / a_safe
    miss2 = sum((pi + t_ca * vi) ** 2 for pi, vi in zip(p, v, strict=True))
    half_chord2 = radius * radius - miss2
    dt = jp.sqrt(jp.maximum(half_chord2, 0.0) / a_safe)
    return (t_ca - dt, t_ca + dt), (half_chord2 >= 0) & (a > 1e-20)


def _capsule(o, d, q, upright):
    """Cylinder side and both caps of one capsule (its scalars q): `sensor._cast_capsules`."""
    if upright:
        (px, py, pz), (vx, vy, vz) = [o[i] - q[i] for i in range(3)], d
        r, h = q[3], q[4]
    else:
        (px, py, pz), (vx, vy, vz) = _local(o, q[:3], q[3:12], d, False)
        r, h = q[12], q[13]
    roots, ok = _roots((px, py), (vx, vy), r)
    best = None
    for t in roots:
        hit = _nearest(t, ok & (jp.abs(pz + t * vz) <= h))
        best = hit if best is None else jp.minimum(best, hit)
    for side in (1.0, -1.0):
        roots, ok = _roots((px, py, pz - side * h), (vx, vy, vz), r)
        for t in roots:
            best = jp.minimum(best, _nearest(t, ok & (side * (pz + t * vz) >= h)))
    return best


def _plane(o, d, q):
    """One plane's front face within its half-extents (its scalars q): `sensor._cast_planes`."""
    (px, py, pz), (vx, vy, vz) = _local(o, q[:3], q[3:12], d, False)
    hx, hy = q[12], q[13]
    front = vz < -1e-15
    t = -pz / jp.where(front, vz, -1.0)
    inside = ((hx <= 0) | (jp.abs(px + t * vx) <= hx)) & ((hy <= 0) | (jp.abs(py + t * vy) <= hy))
    return _nearest(t, front & inside)


def _kernel(
    cam_ref, rx_ref, ry_ref, rz_ref, box_ref, cap_ref, plane_ref, out_ref, *, counts, flags, rng
):
    """One block of one tile's rays: cam (16,) origin and camera-to-world rotation row-major;
    rx, ry, rz (RB,) the camera-frame rays; box, cap (W,) the tile's primitives; plane (W,)."""
    nb, nc, npl = counts
    yaw_only, upright = flags
    cam = [cam_ref[i] for i in range(12)]
    o, rot = cam[:3], cam[3:]
    u = (rx_ref[...], ry_ref[...], rz_ref[...])  # (RB,) each
    d = [rot[3 * i] * u[0] + rot[3 * i + 1] * u[1] + rot[3 * i + 2] * u[2] for i in range(3)]
    best = jp.full(u[0].shape, BIG, jp.float32)

    def over(ref, count, width, test, best):
        def body(k, best):
            q = [ref[k * width + f] for f in range(width)]
            return jp.minimum(best, test(o, d, q))

        return jax.lax.fori_loop(0, count, body, best) if count else best

    best = over(box_ref, nb, box_width(yaw_only), functools.partial(_box, yaw_only=yaw_only), best)
    best = over(
        cap_ref, nc, capsule_width(upright), functools.partial(_capsule, upright=upright), best
    )
    best = over(plane_ref, npl, PLANE_WIDTH, _plane, best)
    out_ref[...] = jp.clip(jp.where(best >= BIG, rng, best), 0.0, rng)


def depth_tiles(g, origin: jax.Array, rot: jax.Array, rays: jax.Array, max_range_m: float):
    """(T, R) z-depth in metres of the rays `rays` (T, R, 3) (camera frame, z component -1)
    of a camera at `origin` (3,) with camera-to-world `rot` (3, 3), each tile's rays cast
    against its primitives: `g` is a `sensor.Geometry` whose box and capsule fields are either
    the scene's, (K, ...), shared by every tile, or per tile, (T, K, ...) (a culled image's
    candidates); its planes are shared. No hit reads as the max range; values clipped to
    [0, max range], as `sensor.depth_image`'s."""
    t_count, r_count, _ = rays.shape
    block = min(_pow2(r_count), MAX_BLOCK_RAYS)
    padded = -(-r_count // block) * block
    # rays padded with the tile's last ray (cast, then dropped)
    rays = jp.pad(rays, ((0, 0), (0, padded - r_count), (0, 0)), mode="edge")
    rx, ry, rz = (rays[..., i] for i in range(3))  # (T, padded) each
    yaw = [g.box_rot[..., 0, 0:1], g.box_rot[..., 1, 0:1]]  # (..., K, 1) cos, sin
    boxes = _flat([g.box_pos, *(yaw if g.boxes_yaw_only else _rot_fields(g.box_rot)), g.box_half])
    caps = _flat(
        [g.cap_pos]
        + ([] if g.capsules_upright else _rot_fields(g.cap_rot))
        + [g.cap_radius[..., None], g.cap_half[..., None]]
    )
    planes = _flat([g.plane_pos, *_rot_fields(g.plane_rot), g.plane_half])
    cam = jp.concatenate([origin, rot.reshape(9), jp.zeros((4,), jp.float32)])
    # a kind's rows: one per tile (a culled image's candidates) or one read by every tile
    boxes, caps = (x if x.ndim == 2 else x[None] for x in (boxes, caps))

    def prim_spec(x):
        index = (lambda t, j: (t, 0)) if x.shape[0] > 1 else (lambda t, j: (0, 0))
        return pl.BlockSpec((None, x.shape[-1]), index)

    tile_map = lambda t, j: (t, j)
    ray_spec = pl.BlockSpec((None, block), tile_map)
    kernel = functools.partial(
        _kernel,
        counts=(g.box_pos.shape[-2], g.cap_pos.shape[-2], g.plane_pos.shape[0]),
        flags=(g.boxes_yaw_only, g.capsules_upright),
        rng=float(max_range_m),
    )
    gpu = jax.default_backend() == "gpu"
    out = pl.pallas_call(
        kernel,
        out_shape=jax.ShapeDtypeStruct((t_count, padded), jp.float32),
        grid=(t_count, padded // block),
        in_specs=[
            pl.BlockSpec((16,), lambda t, j: (0,)),
            ray_spec,
            ray_spec,
            ray_spec,
            prim_spec(boxes),
            prim_spec(caps),
            pl.BlockSpec((planes.shape[-1],), lambda t, j: (0,)),
        ],
        out_specs=pl.BlockSpec((None, block), tile_map),
        interpret=not gpu,
        compiler_params=pltriton.CompilerParams(num_warps=max(1, min(4, block // 64)))
        if gpu
        else None,
    )(cam, rx, ry, rz, boxes, caps, planes)
    return out[:, :r_count]
