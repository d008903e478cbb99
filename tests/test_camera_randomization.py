"""The camera's per-episode mount offsets and field of view (`EnvConfig.camera_*_deg`,
`horizontal_fov_offset_deg`, `sensor.mounted`): off is the nominal camera; on, the depth image
equals MuJoCo's `mj_ray` on a model whose camera has the episode's pose and fovy (the paper map
and a sampled family), the culled caster renders what the full one does, and bad ranges are
refused naming the field. (tests/test_timing.py checks that the draws fill their ranges.)"""

import jax
import jax.numpy as jp
import mujoco
import numpy as np
import pytest

import uav_rl
from tests.test_sensor import _mj_depth
from tests.test_worlds import _poses
from uav_rl import scene, sensor, worlds
from uav_rl.config import CAMERA_RANGE_FIELDS, REALISTIC_CAMERA, ConfigError, EnvConfig

WIDE = {  # mount offsets well beyond a real one's, and a FOV from 70 to 110 deg
    "camera_roll_deg": (-15.0, 15.0),
    "camera_pitch_deg": (-20.0, 20.0),
    "camera_yaw_deg": (-30.0, 30.0),
    "horizontal_fov_offset_deg": (-20.0, 20.0),
}


def test_off_is_the_nominal_camera(env):
    cfg = EnvConfig()
    assert all(getattr(cfg, name) == (0.0, 0.0) for name in CAMERA_RANGE_FIELDS)
    assert not cfg.camera_randomized
    assert env.episode_camera({}) is env.camera
    assert not env.camera.fov_scaled


def test_mount_rotation_turns_the_optical_axis_as_documented():
    """Yaw turns the optical axis (body +x) left, pitch tilts it up, roll turns the camera
    about it (positive lowers its right side); roll comes last, about the turned axis."""
    deg = np.radians
    turn = lambda r, p, y: np.asarray(sensor.mount_rotation(jp.array(deg([r, p, y]))))  # noqa: E731
    np.testing.assert_allclose(
        turn(0, 0, 30)[:, 0], [np.cos(deg(30)), np.sin(deg(30)), 0], atol=1e-6
    )
    np.testing.assert_allclose(
        turn(0, 20, 0)[:, 0], [np.cos(deg(20)), 0, np.sin(deg(20))], atol=1e-6
    )
    rolled = turn(10, 0, 0)
    np.testing.assert_allclose(rolled[:, 0], [1, 0, 0], atol=1e-6)
    assert rolled[2, 1] > 0  # body +y (the camera's left) goes up: its right side goes down
    both = turn(10, 20, 30)
    np.testing.assert_allclose(both[:, 0], turn(0, 20, 30)[:, 0], atol=1e-6)
    np.testing.assert_allclose(both.T @ both, np.eye(3), atol=1e-6)


def _model_with_camera(cfg, info, nominal_rot):
    """The scene of `cfg` (a fixed world) with its depth camera turned as the episode of
    `info` (one env's) turns it and with its fovy: the reference `mj_ray` casts through."""
    spec = scene.build_spec(cfg)
    cam = spec.camera(scene.DEPTH_CAMERA)
    hfov = float(info["camera_hfov_rad"])
    cam.fovy = np.degrees(2 * np.arctan(np.tan(hfov / 2) * cfg.image_rows / cfg.image_cols))
    turn = np.asarray(sensor.mount_rotation(info["camera_mount_rad"]), np.float64)
    rot = turn @ np.asarray(nominal_rot, np.float64)  # camera-to-body
    cam.alt.xyaxes = np.concatenate([rot[:, 0], rot[:, 1]])
    return spec.compile()


@pytest.mark.parametrize("family", ["paper", "forest"])
def test_depth_matches_mj_ray_with_mounted_cameras(family):
    """4 episodes' cameras (tilted, rolled, yawed, FOV 70-110 deg), 4 poses each: the observed
    depth is within 1e-3 m of mj_ray's on every pixel, on a model of the episode's world whose
    camera has the episode's pose and fovy."""
    env = uav_rl.make_env(world=family, **WIDE)
    cfg = env.config
    _, infos = jax.jit(jax.vmap(env.initial))(jax.random.split(jax.random.PRNGKey(6), 4))
    mount = np.degrees(np.asarray(infos["camera_mount_rad"]))  # (4, 3)
    assert np.abs(mount).max(0).min() > 3  # every axis turned by more than 3 deg somewhere
    observe = jax.jit(jax.vmap(env.observe, (0, None)))
    rng, worst = np.random.default_rng(7), 0.0
    for e in range(4):
        info = jax.tree.map(lambda x, e=e: x[e], infos)
        if family == "paper":
            fixed = cfg
        else:
            fixed = EnvConfig(world=worlds.of_layout(worlds.to_layout(info["world"])))
        m = _model_with_camera(fixed, info, env.camera.rot_body)
        poses = _poses(rng, 4, fixed.world.layout)
        qpos = jp.asarray([np.concatenate([p, q]) for p, q in poses], jp.float32)
        ours = np.asarray(observe(qpos, info)["depth"]) * cfg.max_range_m
        d = mujoco.MjData(m)
        for k, (p, q) in enumerate(poses):
            d.qpos[:3], d.qpos[3:7] = p, q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_camlight(m, d)
            ref = _mj_depth(m, d, env.camera, cfg.max_range_m)
            assert (ref < cfg.max_range_m).any()
            worst = max(worst, float(np.abs(ours[k] - ref).max()))
    assert worst < 1e-3


def test_culled_observations_equal_full_ones_with_mounted_cameras():
    """With `sensor_culling`, per-episode cameras (a FOV up to 130 deg, far from the rays'
    nominal 90) and an obs latency of 0 or 1 steps: `observe_batch` (culled, the overflowed
    images cast in full) equals vmap(observe) (every ray against every primitive), and most
    images come from the culled cast."""
    env = uav_rl.make_env(
        world="forest",
        image_rows=16,
        image_cols=16,
        sensor_culling=True,
        culling_tiles=(4, 4),
        culling_candidates=6,
        obs_latency_steps=(0, 1),
        **{**WIDE, "horizontal_fov_offset_deg": (10.0, 40.0)},
    )
    n, cfg = 8, env.config
    data, info = jax.jit(jax.vmap(env.initial))(jax.random.split(jax.random.PRNGKey(8), n))
    assert 0 < int(info["obs_latency_steps"].sum()) < n
    culled, full = jax.jit(env.observe_batch), jax.jit(jax.vmap(env.observe))

    def overflows(qpos, info):
        geom, cam = env.worlds.geometry(info["world"]), env.episode_camera(info)
        return sensor.depth_image_culled(
            geom, cam, qpos[:3], qpos[3:7], cfg.culling_tiles, cfg.culling_candidates
        )[1]

    overflow = jax.jit(jax.vmap(overflows))
    rng, overflowed = np.random.default_rng(9), 0
    for _ in range(4):  # poses around each start, turned every way
        qpos = np.array(data.qpos, np.float64)
        qpos[:, :2] += rng.uniform(-1.0, 1.0, (n, 2))
        for i in range(n):
            euler = [rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-np.pi, np.pi)]
            mujoco.mju_euler2Quat(qpos[i, 3:7], np.array(euler), "xyz")
        qpos = jp.asarray(qpos, jp.float32)
        got, want = culled(qpos, info), full(qpos, info)
        for k in want:
            np.testing.assert_allclose(got[k], want[k], rtol=1e-5, atol=1e-5, err_msg=k)
        seen = jax.vmap(env.observed_qpos)(qpos, info)
        overflowed += int(overflow(seen, info).sum())
    assert overflowed < n  # of 4 * n images


@pytest.mark.parametrize(
    "field, value",
    [
        ("camera_pitch_deg", (-91.0, 0.0)),
        ("camera_roll_deg", (5.0, -5.0)),
        ("camera_yaw_deg", (0.0, float("inf"))),
        ("camera_yaw_deg", 5.0),
        ("horizontal_fov_offset_deg", (-90.0, 0.0)),  # a FOV of 0 deg
        ("horizontal_fov_offset_deg", (0.0, 90.0)),  # of 180 deg
        ("horizontal_fov_offset_deg", (3.0, -3.0)),
    ],
)
def test_bad_values_are_refused_naming_the_field(field, value):
    with pytest.raises(ConfigError, match=field) as e:
        EnvConfig(**{field: value})
    assert e.value.field == field


def test_the_realistic_preset_is_a_valid_config_that_round_trips():
    assert set(REALISTIC_CAMERA) == set(CAMERA_RANGE_FIELDS)
    cfg = EnvConfig(**REALISTIC_CAMERA)
    assert cfg.camera_randomized
    assert EnvConfig.from_dict(cfg.to_dict()) == cfg
