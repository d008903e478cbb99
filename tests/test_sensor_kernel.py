"""The fused depth kernel (`uav_rl.sensor_kernel`, `EnvConfig.sensor_kernel="pallas"`;
interpreted here, on the CPU) computes the XLA caster's image, culled or not, and through it
MuJoCo's `mj_ray`."""

import jax
import jax.numpy as jp
import numpy as np
import pytest

import uav_rl
from tests.conftest import UNOPTIMISED_OPTIONS
from tests.test_sensor import CAMERAS, _aimed_poses, _primitive_scene, _worst_error
from tests.test_sensor_culling import _random_poses
from uav_rl import sensor, sensor_kernel
from uav_rl.config import REALISTIC_CAMERA, ConfigError, EnvConfig

CASES = [(f, (9, 12)) for f in ("paper", "random", "forest", "city", "maze")] + [
    (f, s) for f in ("random", "forest") for s in ((32, 32), (48, 64))
]


def _images(env, n, seed, tiles=(1, 16), candidates=4):
    """Per pose (one world each): the full image by XLA and by the kernel, the culled image and
    its overflow flag by XLA and by the kernel."""
    keys = jax.random.split(jax.random.PRNGKey(seed), n)
    pos, quat = _random_poses(n, seed)

    def each(key, p, q):  # the world drawn in the same program as its images
        g, cam = env.worlds.geometry(env.worlds.sample(key)), env.camera
        culled = [sensor.depth_image_culled(g, cam, p, q, tiles, candidates, k) for k in (0, 1)]
        full = [sensor.depth_image(g, cam, p, q, k) for k in (False, True)]
        return full, culled

    return jax.jit(jax.vmap(each), compiler_options=UNOPTIMISED_OPTIONS)(keys, pos, quat)


@pytest.mark.parametrize(("family", "size"), CASES, ids=[f"{f}-{s[0]}x{s[1]}" for f, s in CASES])
def test_kernel_image_is_the_xla_image(family, size):
    """Every family, several image sizes (ray counts that are not a power of two included),
    poses anywhere (inside obstacles too) with roll and pitch: the kernel's full and culled
    images equal XLA's to float32 rounding, and they overflow on the same images."""
    env = uav_rl.make_env(world=family, image_rows=size[0], image_cols=size[1])
    (full, full_k), ((culled, over), (culled_k, over_k)) = jax.tree.map(
        np.asarray, _images(env, 24, 3)
    )
    assert (full < env.config.max_range_m).mean() > 0.2  # the images see something
    np.testing.assert_allclose(full_k, full, rtol=0, atol=1e-4)
    np.testing.assert_array_equal(over_k, over)
    np.testing.assert_allclose(culled_k[~over], culled[~over], rtol=0, atol=1e-4)


@pytest.mark.parametrize("camera", CAMERAS)
@pytest.mark.parametrize("world", ["yawed", "tilted"])
def test_kernel_matches_mj_ray_every_primitive(world, camera):
    """test_sensor's primitive scenes (yawed boxes and upright pillars; boxes and capsules
    tilted any way, and spheres: the kernel's general-rotation path) through each camera: the
    kernel's full image and its culled one (overflows cast in full) are within 1e-3 m of
    mj_ray on every pixel, every obstacle seen."""
    cfg = CAMERAS[camera]
    m, geo, cam, targets = _primitive_scene(world, camera)

    def full(p, q):
        return sensor.depth_image(geo, cam, p, q, kernel=True)

    def culled(p, q):
        img, over = sensor.depth_image_culled(geo, cam, p, q, (2, 4), 2, kernel=True)
        return jp.where(over, full(p, q), img)

    poses = _aimed_poses(np.random.default_rng(6), m, targets, 3)
    for fn in (full, culled):
        seen = set()
        assert (
            _worst_error(
                m,
                jax.jit(jax.vmap(fn), compiler_options=UNOPTIMISED_OPTIONS),
                cam,
                cfg.max_range_m,
                poses,
                seen,
            )
            < 1e-3
        )
        assert set(targets) <= seen


def test_env_with_the_kernel_steps_as_with_xla():
    """A culled batch step with per-episode cameras (mount turns and FOV offsets), one
    candidate a tile (the full fallback exercised) and the terminal observations: the kernel's
    env steps to XLA's states."""
    over = dict(world="random", sensor_culling=True, culling_candidates=1, **REALISTIC_CAMERA)
    envs = [uav_rl.make_env(sensor_kernel=k, **over) for k in ("xla", "pallas")]
    autos = [uav_rl.AutoReset(e, final_obs=True) for e in envs]
    keys = jax.random.split(jax.random.PRNGKey(4), 8)
    state = jax.jit(jax.vmap(autos[0].reset), compiler_options=UNOPTIMISED_OPTIONS)(keys)
    action = jp.arange(8) % envs[0].num_actions
    ref, got = (
        jax.jit(a.step_batch, compiler_options=UNOPTIMISED_OPTIONS)(state, action) for a in autos
    )
    for x, y in zip(jax.tree.leaves(got), jax.tree.leaves(ref), strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-5, atol=1e-4)
    assert (np.asarray(ref.obs["depth"]) < 1).mean() > 0.2


def test_bad_sensor_kernel_names_the_field():
    with pytest.raises(ConfigError, match="sensor_kernel"):
        EnvConfig(sensor_kernel="triton")


def test_auto_casts_with_the_kernel_on_a_gpu_only(monkeypatch):
    """Choice "auto": the kernel where the default backend is a GPU, XLA elsewhere (where the
    kernel is only interpreted); "pallas" and "xla" whatever the backend."""
    for backend, auto in (("cpu", False), ("gpu", True)):
        monkeypatch.setattr(sensor_kernel.jax, "default_backend", lambda b=backend: b)
        assert sensor_kernel.chosen("auto") is auto
        assert sensor_kernel.chosen("pallas") and not sensor_kernel.chosen("xla")


def test_kernel_is_a_compile_option_of_one_scene():
    assert uav_rl.make_env().mj_model is uav_rl.make_env(sensor_kernel="pallas").mj_model
