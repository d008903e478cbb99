"""The depth sensor against MuJoCo's C `mj_ray`, converted to z-depth."""

import jax
import jax.numpy as jp
import mujoco
import numpy as np
import pytest

import uav_rl
from uav_rl import scene, sensor, worlds
from uav_rl.config import EnvConfig
from uav_rl.layout import Box, Layout, Pillar, Rect


def _pixel_rays(m, cid):
    """Unit pixel-centre directions (rows, cols, 3) in the frame of camera `cid`, from the model
    alone: its resolution, its vertical FOV `cam_fovy` and square pixels. MuJoCo's camera looks
    along -z, +y up, +x right; row 0 is the top, column 0 the left."""
    cols, rows = m.cam_resolution[cid]
    tan_y = np.tan(np.radians(m.cam_fovy[cid]) / 2)
    x = (2 * (np.arange(cols) + 0.5) / cols - 1) * tan_y * cols / rows
    y = (1 - 2 * (np.arange(rows) + 0.5) / rows) * tan_y
    rays = np.stack(np.broadcast_arrays(x[None], y[:, None], -1.0), -1)
    return rays / np.linalg.norm(rays, axis=-1, keepdims=True)


def _mj_depth(m, d, cam, max_range, seen=None):
    """Reference z-depth image from mj_ray over the pixel-centre rays of the model's camera
    `depth` (`_pixel_rays`: not `cam.rays`, whose image size must match). The ids of the geoms
    hit are added to the set `seen` if one is given."""
    cid = m.camera(scene.DEPTH_CAMERA).id
    pos, rot = d.cam_xpos[cid], d.cam_xmat[cid].reshape(3, 3)
    rays = _pixel_rays(m, cid)
    assert rays.shape == cam.rays.shape, (rays.shape, cam.rays.shape)
    axis = -rot[:, 2]  # the optical axis in the world
    out = np.empty(rays.shape[:2])
    geomid = np.zeros(1, np.int32)
    body = m.body(scene.QUAD_BODY).id
    for i in range(rays.shape[0]):
        for j in range(rays.shape[1]):
            vec = rot @ rays[i, j]
            dist = mujoco.mj_ray(m, d, pos, vec, None, 1, body, geomid)
            # z-depth: the hit's distance along the optical axis
            out[i, j] = max_range if dist < 0 else min(dist * (vec @ axis), max_range)
            if seen is not None and dist >= 0:
                seen.add(int(geomid[0]))
    return out


def _poses(rng, n, env):
    """Random poses clear of obstacles, with roll and pitch, at all heights of the arena."""
    out = []
    lay = env.config.world.layout
    while len(out) < n:
        xy = rng.uniform(-lay.half_extent_m + 0.5, lay.half_extent_m - 0.5, 2)
        if lay.clearance(xy[None])[0] < 0.4:
            continue
        pos = np.array([*xy, rng.uniform(0.3, 3.8)])
        euler = np.array(
            [rng.uniform(-0.8, 0.8), rng.uniform(-0.8, 0.8), rng.uniform(-np.pi, np.pi)]
        )
        quat = np.zeros(4)
        mujoco.mju_euler2Quat(quat, euler, "xyz")
        out.append((pos, quat))
    return out


@pytest.fixture(scope="module")
def depth_fn(env):
    return jax.jit(jax.vmap(lambda p, q: sensor.depth_image(env.geometry, env.camera, p, q)))


def _worst_error(m, depth_fn, cam, max_range, poses, seen=None):
    """Largest |depth_fn - mj_ray reference| (m) over every pixel of the poses (body position
    (3,), quaternion (4,)) on model `m`; geoms hit are added to `seen` (see `_mj_depth`)."""
    d = mujoco.MjData(m)
    ours = np.asarray(
        depth_fn(
            jp.asarray(np.stack([p for p, _ in poses]), jp.float32),
            jp.asarray(np.stack([q for _, q in poses]), jp.float32),
        )
    )
    worst = 0.0
    for k, (pos, quat) in enumerate(poses):
        d.qpos[:3], d.qpos[3:7] = pos, quat
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)
        ref = _mj_depth(m, d, cam, max_range, seen)
        worst = max(worst, float(np.abs(ours[k] - ref).max()))
    return worst


def _check(env, depth_fn, poses):
    return _worst_error(env.mj_model, depth_fn, env.camera, env.config.max_range_m, poses)


def test_depth_matches_mj_ray_random_poses(env, depth_fn):
    assert _check(env, depth_fn, _poses(np.random.default_rng(0), 64, env)) < 1e-3


def test_depth_matches_mj_ray_close_and_grazing(env, depth_fn):
    """Cameras 0.35-0.6 m from box faces and pillar surfaces, looking at them at shallow angles."""
    rng = np.random.default_rng(1)
    lay = env.config.world.layout
    poses = []
    for b in lay.boxes[:6]:
        for side in (-1, 1):
            gap = rng.uniform(0.35, 0.6)
            c, s = np.cos(b.yaw_rad), np.sin(b.yaw_rad)
            local = np.array([side * (b.half_x_m + gap), rng.uniform(-b.half_y_m, b.half_y_m)])
            xy = np.array(
                [b.x_m + c * local[0] - s * local[1], b.y_m + s * local[0] + c * local[1]]
            )
            # heading nearly parallel to the face: grazing rays along it
            yaw = b.yaw_rad + np.pi / 2 + rng.uniform(-0.15, 0.15) + (np.pi if side > 0 else 0)
            quat = np.zeros(4)
            mujoco.mju_euler2Quat(
                quat, np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), yaw]), "xyz"
            )
            poses.append((np.array([*xy, rng.uniform(1.0, 2.0)]), quat))
    for p in lay.pillars[:6]:
        ang = rng.uniform(-np.pi, np.pi)
        r = p.radius_m + rng.uniform(0.35, 0.6)
        xy = np.array([p.x_m + r * np.cos(ang), p.y_m + r * np.sin(ang)])
        quat = np.zeros(4)
        mujoco.mju_euler2Quat(
            quat, np.array([0.0, 0.0, ang + np.pi / 2 + rng.uniform(-0.2, 0.2)]), "xyz"
        )
        poses.append((np.array([*xy, rng.uniform(1.0, 2.0)]), quat))
    assert _check(env, depth_fn, poses) < 1e-3


def test_far_from_everything_reads_max_range(env, depth_fn):
    """Looking straight up sees nothing: every pixel is the max range."""
    quat = np.zeros(4)
    mujoco.mju_euler2Quat(quat, np.array([0.0, -np.pi / 2, 0.0]), "xyz")  # body x (optical axis) up
    out = np.asarray(depth_fn(jp.asarray([[0.0, 10.0, 1.5]]), jp.asarray(quat[None], jp.float32)))
    assert np.all(out == env.config.max_range_m)


def test_image_orientation(env, depth_fn):
    """Row 0 is the top, column 0 the left: a level camera sees the floor in its bottom rows only,
    and a pillar on its left in its left columns."""
    out = np.asarray(depth_fn(jp.asarray([[-12.0, 0.0, 1.5]]), jp.asarray([[1.0, 0, 0, 0]])))[0]
    assert np.all(out[-1] < env.config.max_range_m)  # floor below
    assert np.all(out[0] == env.config.max_range_m) or out[0].min() > out[-1].max()
    lay = env.config.world.layout
    p = lay.pillars[0]
    yaw = np.arctan2(p.y_m - 0.0, p.x_m - (-5.0)) - np.pi / 6  # pillar 30 deg to the left
    quat = np.array([np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])
    img = np.asarray(depth_fn(jp.asarray([[-5.0, 0.0, 1.5]]), jp.asarray(quat[None], jp.float32)))[
        0
    ]
    mid = img[3:6]
    assert mid[:, :6].min() < mid[:, 6:].min()


# Camera settings other than the defaults: image size and aspect ratio (landscape, portrait),
# horizontal FOV, offset on the body, max range.
CAMERAS = {
    "default": EnvConfig(),
    "wide": EnvConfig(
        image_rows=12,
        image_cols=32,
        horizontal_fov_deg=130.0,
        camera_offset_m=(0.25, -0.05, 0.08),
        max_range_m=6.0,
    ),
    "portrait": EnvConfig(
        image_rows=20, image_cols=14, horizontal_fov_deg=60.0, camera_offset_m=(-0.1, 0.15, -0.1)
    ),
}


@pytest.mark.parametrize("name", CAMERAS)
def test_camera_pose_matches_mujoco(name):
    cfg = CAMERAS[name]
    env = uav_rl.make_env(cfg)
    m = env.mj_model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(2)
    cid, body = m.camera(scene.DEPTH_CAMERA).id, m.body(scene.QUAD_BODY).id
    np.testing.assert_allclose(m.cam_pos[cid], cfg.camera_offset_m)
    for _ in range(5):
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        d.qpos[:3], d.qpos[3:7] = rng.uniform(-5, 5, 3), quat
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)
        pos, rot = sensor.camera_pose(env.camera, jp.asarray(d.qpos[:3]), jp.asarray(d.qpos[3:7]))
        np.testing.assert_allclose(pos, d.cam_xpos[cid], atol=1e-5)
        np.testing.assert_allclose(rot, d.cam_xmat[cid].reshape(3, 3), atol=1e-5)
        # the optical axis (camera -z) is the body's +x
        np.testing.assert_allclose(-rot[:, 2], d.xmat[body].reshape(3, 3)[:, 0], atol=1e-5)


@pytest.mark.parametrize("name", CAMERAS)
def test_fov_from_model_camera(name):
    """The env's camera has the config's image size and max range, and its pixel-centre rays
    span the config's horizontal FOV (both sides) and the model's vertical one (`cam_fovy`)."""
    cfg = CAMERAS[name]
    env = uav_rl.make_env(cfg)
    rows, cols = cfg.image_rows, cfg.image_cols
    rays = np.asarray(env.camera.rays)
    assert rays.shape == (rows, cols, 3) and env.camera.max_range_m == cfg.max_range_m
    np.testing.assert_allclose(env.mj_model.cam_fovy[0], cfg.fovy_deg)
    np.testing.assert_array_equal(env.mj_model.cam_resolution[0], [cols, rows])
    edge_x = np.tan(np.radians(cfg.horizontal_fov_deg) / 2) * (cols - 1) / cols
    edge_y = np.tan(np.radians(cfg.fovy_deg) / 2) * (rows - 1) / rows
    np.testing.assert_allclose(rays[0, [0, -1], 0], [-edge_x, edge_x], rtol=1e-6)
    np.testing.assert_allclose(rays[[0, -1], 0, 1], [edge_y, -edge_y], rtol=1e-6)
    np.testing.assert_array_equal(rays[..., 2], -1.0)


def test_rejects_unsupported_world_geom(env):
    spec = scene.build_spec(env.config)
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.3, 1.0, 0], pos=[0, 0, 1])
    with pytest.raises(ValueError, match="CYLINDER"):
        sensor.geometry_from_model(spec.compile())


def test_specialised_paths_compute_the_general_function(env):
    """The yaw-only-box and upright-capsule fast paths against the general frame transform."""
    g = env.geometry
    assert g.boxes_yaw_only and g.capsules_upright  # the default scene takes the fast paths
    general = g.replace(boxes_yaw_only=False, capsules_upright=False)
    poses = _poses(np.random.default_rng(3), 32, env)
    pos = jp.asarray(np.stack([p for p, _ in poses]), jp.float32)
    quat = jp.asarray(np.stack([q for _, q in poses]), jp.float32)
    fast, slow = (
        np.asarray(
            jax.jit(jax.vmap(lambda p, q, g=geo: sensor.depth_image(g, env.camera, p, q)))(
                pos, quat
            )
        )
        for geo in (g, general)
    )
    np.testing.assert_allclose(fast, slow, atol=1e-4)


def test_cast_one_primitive_at_a_time_is_the_broadcast_cast(env, monkeypatch):
    """`cast(each=True)` (a scan over each kind's primitives; casts of
    `PER_PRIMITIVE_MIN_TESTS` ray-primitive tests or more), with general frame transforms and the
    default scene's specialised ones, and its unrolled form (traced for XLA's cost analysis)
    against the broadcast form; and the casts measured on either side of the threshold fall on
    the sides they were measured on."""
    poses = _poses(np.random.default_rng(5), 8, env)
    pos = jp.asarray(np.stack([p for p, _ in poses]), jp.float32)
    quat = jp.asarray(np.stack([q for _, q in poses]), jp.float32)
    general = env.geometry.replace(boxes_yaw_only=False, capsules_upright=False)

    def cast(g, each):
        def one(p, q):
            origin, rot = sensor.camera_pose(env.camera, p, q)
            dirs = jp.sum(rot * env.camera.rays.reshape(-1, 1, 3), -1)
            return sensor.cast(g, origin, dirs, each=each)

        return np.asarray(jax.jit(jax.vmap(one))(pos, quat))

    broadcast, scanned = cast(general, False), cast(general, True)
    assert (broadcast < 1e8).any() and (broadcast >= 1e8).any()  # hits and misses
    np.testing.assert_allclose(scanned, broadcast, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(cast(env.geometry, True), broadcast, rtol=1e-5, atol=1e-5)
    monkeypatch.setattr(sensor, "UNROLL_PRIMITIVE_SCAN", True)
    np.testing.assert_allclose(cast(env.geometry, True), broadcast, rtol=1e-5, atol=1e-5)
    per = sensor._per_primitive
    g = env.geometry
    assert not per(9 * 12, g.box_pos.shape[0], g.cap_pos.shape[0])  # the paper's 9x12
    assert not per(9 * 12, 80) and not per(32 * 32, 4)  # forest's 9x12; culled 32x32 (4 a kind)
    assert per(32 * 32, 20, 20) and per(64 * 64, 4)  # random worlds' 32x32; culled 64x64


# A small world of every primitive the sensor casts against. Yawed boxes (all four quadrants of
# yaw) and upright pillars come through a Layout, as scene.py builds them; boxes and capsules
# tilted out of the vertical and spheres are world geoms that `geometry_from_model` handles but
# a Layout (and a sampled world) cannot express, so they are added to the MjSpec directly.
_LAYOUT = Layout(
    half_extent_m=10.0,
    boxes=(
        Box(3.0, 0.0, 0.5, 1.0, 2.5, 0.3),
        Box(-3.0, 2.0, 0.8, 0.4, 3.0, -1.1),
        Box(0.0, -4.0, 1.2, 0.3, 1.2, 2.5),  # low: its top is seen from above
        Box(-4.0, -4.0, 0.4, 0.9, 0.8, -2.8),
    ),
    pillars=(Pillar(0.0, 4.0, 0.4, 3.0), Pillar(4.0, -3.5, 0.7, 1.8)),
    train_rects=(Rect(-9.0, -8.0, -1.0, 1.0), Rect(8.0, 9.0, -1.0, 1.0)),
    test_rects=(Rect(-1.0, 1.0, 8.0, 9.0), Rect(-1.0, 1.0, -9.0, -8.0)),
)
# (type, pos, size, euler zyx (yaw, pitch, roll) rad)
_TILTED = (
    ("box", (5.0, 5.0, 1.5), (0.6, 0.4, 0.5), (0.8, 0.3, 0.5)),
    ("box", (-6.0, 5.0, 0.7), (0.8, 0.3, 0.3), (-0.4, 0.6, 0.0)),
    ("capsule", (6.0, -6.0, 1.5), (0.3, 0.8, 0.0), (0.4, -0.2, 0.7)),
    ("capsule", (-7.0, -7.0, 0.6), (0.35, 1.0, 0.0), (0.6, 0.0, np.pi / 2)),  # lying down
    ("sphere", (7.0, 3.0, 1.2), (0.6, 0.0, 0.0), (0.0, 0.0, 0.0)),
    ("sphere", (-6.0, 1.5, 2.0), (0.35, 0.0, 0.0), (0.0, 0.0, 0.0)),  # floating
)


def _primitive_model(world, cfg):
    """The scene of `cfg` (its camera) over `_LAYOUT`, with `_TILTED` added for "tilted"."""
    spec = scene.build_spec(cfg.replace(world=worlds.of_layout(_LAYOUT)))
    for kind, pos, size, euler in _TILTED if world == "tilted" else ():
        quat = np.zeros(4)
        mujoco.mju_euler2Quat(quat, np.array(euler), "zyx")
        spec.worldbody.add_geom(
            type=getattr(mujoco.mjtGeom, f"mjGEOM_{kind.upper()}"),
            pos=pos,
            size=size,
            quat=quat,
            material="obstacle",
        )
    return spec.compile()


def _primitive_scene(world, camera):
    """`_primitive_model` of `world` through `CAMERAS[camera]`: the model, its sensor geometry
    and camera, and its obstacle geoms (every world-body geom but the floor)."""
    cfg = CAMERAS[camera]
    m = _primitive_model(world, cfg)
    geo = sensor.geometry_from_model(m)
    cam = sensor.camera_from_model(
        m, scene.DEPTH_CAMERA, cfg.image_rows, cfg.image_cols, cfg.max_range_m
    )
    plane = mujoco.mjtGeom.mjGEOM_PLANE
    targets = [g for g in range(m.ngeom) if m.geom_bodyid[g] == 0 and m.geom_type[g] != plane]
    return m, geo, cam, targets


def _aimed_poses(rng, m, targets, per_target):
    """Poses 0.4-3 m from each target geom's bounding sphere, clear of every geom's, with the
    camera (body +x) turned and pitched towards the target give or take 0.4 rad, and rolled."""
    d = mujoco.MjData(m)
    mujoco.mj_kinematics(m, d)
    centre, bound = d.geom_xpos[targets], m.geom_rbound[targets]
    out = []
    for c, r in zip(centre, bound, strict=True):
        n = 0
        while n < per_target:
            ang = rng.uniform(-np.pi, np.pi)
            xy = c[:2] + (r + rng.uniform(0.4, 3.0)) * np.array([np.cos(ang), np.sin(ang)])
            pos = np.array([*xy, rng.uniform(0.4, 3.0)])
            if np.any(np.linalg.norm(centre - pos, axis=-1) < bound + 0.35):
                continue
            to = c - pos
            yaw = np.arctan2(to[1], to[0]) + rng.uniform(-0.4, 0.4)
            pitch = -np.arctan2(to[2], np.linalg.norm(to[:2])) + rng.uniform(-0.4, 0.4)
            quat = np.zeros(4)
            mujoco.mju_euler2Quat(quat, np.array([yaw, pitch, rng.uniform(-0.5, 0.5)]), "zyx")
            out.append((pos, quat))
            n += 1
    return out


@pytest.mark.parametrize("camera", CAMERAS)
@pytest.mark.parametrize("world", ["yawed", "tilted"])
def test_depth_matches_mj_ray_every_primitive(world, camera):
    """Yawed boxes and upright pillars (the sensor's fast paths), boxes and capsules tilted any
    way and spheres (its general paths), through default and non-default cameras: within 1e-3 m
    of mj_ray on every pixel of 4 poses aimed at each obstacle, and every obstacle is seen."""
    cfg = CAMERAS[camera]
    m, geo, cam, targets = _primitive_scene(world, camera)
    fast = world == "yawed"
    assert geo.boxes_yaw_only == fast and geo.capsules_upright == fast
    assert len(targets) == _LAYOUT.num_obstacles + (len(_TILTED) if world == "tilted" else 0)
    depth_fn = jax.jit(jax.vmap(lambda p, q: sensor.depth_image(geo, cam, p, q)))
    poses = _aimed_poses(np.random.default_rng(4), m, targets, 4)
    seen = set()
    assert _worst_error(m, depth_fn, cam, cfg.max_range_m, poses, seen) < 1e-3
    assert set(targets) <= seen
