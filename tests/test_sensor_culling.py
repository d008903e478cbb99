"""The culled depth caster (`sensor.depth_image_culled`) computes the full caster's image, and
through it MuJoCo's `mj_ray`; an image whose tiles overflow is flagged, and `Env.observe_batch`
renders those in full."""

import jax
import jax.numpy as jp
import mujoco
import numpy as np
import pytest

import uav_rl
from tests.test_sensor import CAMERAS, _aimed_poses, _primitive_scene, _worst_error
from uav_rl import sensor
from uav_rl.config import ConfigError, EnvConfig

FAMILIES = ("paper", "random", "forest", "city")
SIZES = ((9, 12), (32, 32), (48, 64))
CASES = [(f, s, 4) for f in FAMILIES for s in SIZES] + [
    # one small size (compiles cost): the maze's long walls reach many tiles (with 4 candidates
    # 2 images in 3 overflow). A mix's worlds are its families' (tests/test_world_mixture.py).
    ("maze", (9, 12), 8),
]


def _random_poses(n, seed, half=13.0):
    """(pos (n, 3), quat (n, 4)): anywhere over the arena (inside obstacles too), 0.3-3.5 m up,
    any yaw, roll and pitch up to 0.6 rad."""
    rng = np.random.default_rng(seed)
    pos = np.concatenate([rng.uniform(-half, half, (n, 2)), rng.uniform(0.3, 3.5, (n, 1))], -1)
    quat = np.zeros((n, 4))
    for i in range(n):
        e = [rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(-np.pi, np.pi)]
        mujoco.mju_euler2Quat(quat[i], np.array(e), "xyz")
    return jp.asarray(pos, jp.float32), jp.asarray(quat, jp.float32)


def _images(env, n, seed, tiles, candidates):
    """(full (n, H, W), culled (n, H, W), overflow (n,)) at random poses, one world per pose."""
    keys = jax.random.split(jax.random.PRNGKey(seed), n)
    world = jax.vmap(env.worlds.sample)(keys)
    pos, quat = _random_poses(n, seed)

    def both(w, p, q):
        g = env.worlds.geometry(w)
        full = sensor.depth_image(g, env.camera, p, q)
        return full, *sensor.depth_image_culled(g, env.camera, p, q, tiles, candidates)

    return jax.jit(jax.vmap(both))(world, pos, quat)


@pytest.mark.parametrize(
    ("family", "size", "candidates"), CASES, ids=[f"{f}-{s[0]}x{s[1]}" for f, s, _ in CASES]
)
def test_culled_equals_full_where_no_tile_overflows(family, size, candidates):
    """Every family, several image sizes, poses anywhere (inside obstacles too) with roll and
    pitch: the culled image equals the full one wherever it does not overflow (to float32
    rounding: the same formulas on gathered operands, compiled in another fusion), and few do."""
    env = uav_rl.make_env(world=family, image_rows=size[0], image_cols=size[1])
    full, culled, overflow = (np.asarray(x) for x in _images(env, 48, 1, (1, 16), candidates))
    ok = ~overflow
    assert ok.mean() > 0.7
    np.testing.assert_allclose(culled[ok], full[ok], rtol=0, atol=1e-4)


def test_overflow_is_flagged_whenever_a_tile_misses_an_obstacle():
    """One candidate per tile in the forest: many images overflow, and every image that does
    not is exact, so a missed obstacle is always flagged."""
    env = uav_rl.make_env(world="forest", image_rows=16, image_cols=16)
    full, culled, overflow = (np.asarray(x) for x in _images(env, 64, 2, (1, 4), 1))
    assert overflow.mean() > 0.3
    assert np.abs(culled[~overflow] - full[~overflow]).max() <= 1e-4
    # where it overflows the culled image is missing something (else the flag would be waste)
    assert (np.abs(culled[overflow] - full[overflow]).max(axis=(1, 2)) > 1e-3).any()


@pytest.mark.parametrize("camera", CAMERAS)
@pytest.mark.parametrize("world", ["yawed", "tilted"])
def test_culled_matches_mj_ray_every_primitive(world, camera):
    """test_sensor's primitive scenes (yawed boxes and upright pillars, boxes and capsules tilted
    any way, spheres) through each camera: the culled image (overflowing ones cast in full, as
    `Env.observe_batch` does) is within 1e-3 m of mj_ray on every pixel, every obstacle seen."""
    cfg = CAMERAS[camera]
    m, geo, cam, targets = _primitive_scene(world, camera)

    def culled(p, q):
        img, over = sensor.depth_image_culled(geo, cam, p, q, (2, 4), 2)
        return jp.where(over, sensor.depth_image(geo, cam, p, q), img)

    poses = _aimed_poses(np.random.default_rng(5), m, targets, 4)
    seen = set()
    assert _worst_error(m, jax.jit(jax.vmap(culled)), cam, cfg.max_range_m, poses, seen) < 1e-3
    assert set(targets) <= seen


def test_tile_grid_divides_the_image():
    assert sensor.tile_grid(9, 12, (1, 16)) == (1, 12)
    assert sensor.tile_grid(64, 64, (1, 16)) == (1, 16)
    assert sensor.tile_grid(48, 64, (5, 5)) == (4, 4)
    assert sensor.tile_grid(7, 7, (3, 3)) == (1, 1)


@pytest.mark.parametrize(
    "field, value",
    [
        ("sensor_culling", 1),
        ("culling_tiles", (0, 4)),
        ("culling_tiles", (4,)),
        ("culling_tiles", [1, 4]),
        ("culling_candidates", 0),
        ("culling_candidates", 2.0),
    ],
)
def test_bad_culling_config_names_the_field(field, value):
    with pytest.raises(ConfigError, match=field):
        EnvConfig(**{field: value})


def test_culling_is_a_compile_option_of_one_scene():
    """Configs that differ only in culling share one scene (the models are built once)."""
    a = uav_rl.make_env()
    b = uav_rl.make_env(sensor_culling=True, culling_tiles=(1, 4), culling_candidates=2)
    assert a.mj_model is b.mj_model
