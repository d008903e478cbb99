"""The depth sensor against MuJoCo's C `mj_ray`, converted to z-depth."""

import jax
import jax.numpy as jp
import mujoco
import numpy as np
import pytest

from uav_rl import scene, sensor


def _mj_depth(m, d, cam, max_range):
    """Reference z-depth image from mj_ray over pixel-centre rays of camera `depth`."""
    cid = m.camera(scene.DEPTH_CAMERA).id
    pos, rot = d.cam_xpos[cid], d.cam_xmat[cid].reshape(3, 3)
    rays = np.asarray(cam.rays, np.float64)
    out = np.empty(rays.shape[:2])
    geomid = np.zeros(1, np.int32)
    body = m.body(scene.QUAD_BODY).id
    for i in range(rays.shape[0]):
        for j in range(rays.shape[1]):
            vec = rot @ rays[i, j]
            norm = np.linalg.norm(vec)
            dist = mujoco.mj_ray(m, d, pos, vec / norm, None, 1, body, geomid)
            # mj_ray's distance is along the unit ray; z-depth = distance * cos = distance / |vec|
            out[i, j] = max_range if dist < 0 else min(dist / norm, max_range)
    return out


def _poses(rng, n, env):
    """Random poses clear of obstacles, with roll and pitch, at all heights of the arena."""
    out = []
    lay = env.config.layout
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


def _check(env, depth_fn, poses):
    m = env.mj_model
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
        ref = _mj_depth(m, d, env.camera, env.config.max_range_m)
        worst = max(worst, float(np.abs(ours[k] - ref).max()))
    return worst


def test_depth_matches_mj_ray_random_poses(env, depth_fn):
    assert _check(env, depth_fn, _poses(np.random.default_rng(0), 64, env)) < 1e-3


def test_depth_matches_mj_ray_close_and_grazing(env, depth_fn):
    """Cameras 0.35-0.6 m from box faces and pillar surfaces, looking at them at shallow angles."""
    rng = np.random.default_rng(1)
    lay = env.config.layout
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
    lay = env.config.layout
    p = lay.pillars[0]
    yaw = np.arctan2(p.y_m - 0.0, p.x_m - (-5.0)) - np.pi / 6  # pillar 30 deg to the left
    quat = np.array([np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])
    img = np.asarray(depth_fn(jp.asarray([[-5.0, 0.0, 1.5]]), jp.asarray(quat[None], jp.float32)))[
        0
    ]
    mid = img[3:6]
    assert mid[:, :6].min() < mid[:, 6:].min()


def test_camera_pose_matches_mujoco(env):
    m = env.mj_model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(2)
    cid = m.camera(scene.DEPTH_CAMERA).id
    for _ in range(5):
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        d.qpos[:3], d.qpos[3:7] = rng.uniform(-5, 5, 3), quat
        mujoco.mj_kinematics(m, d)
        mujoco.mj_camlight(m, d)
        pos, rot = sensor.camera_pose(env.camera, jp.asarray(d.qpos[:3]), jp.asarray(d.qpos[3:7]))
        np.testing.assert_allclose(pos, d.cam_xpos[cid], atol=1e-5)
        np.testing.assert_allclose(rot, d.cam_xmat[cid].reshape(3, 3), atol=1e-5)


def test_fov_from_model_camera(env):
    """The horizontal FOV follows from the model's fovy and the aspect ratio: 90 deg by default."""
    rays = np.asarray(env.camera.rays)
    cols = env.config.image_cols
    edge = np.tan(np.radians(env.config.horizontal_fov_deg) / 2)
    np.testing.assert_allclose(rays[0, 0, 0], -edge * (cols - 1) / cols, rtol=1e-6)
    np.testing.assert_allclose(env.mj_model.cam_fovy[0], env.config.fovy_deg)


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
