"""The depth sensor's imperfections (`EnvConfig.depth_*`, `sensor.noisy_depth`): off means the
exact image with no random draw; on, the noise has the statistics its field says, is drawn
afresh per step and per env from the episode's key, and every observing path applies it alike."""

import functools

import jax
import jax.numpy as jp
import numpy as np
import pytest
from mujoco import mjx

import uav_rl
from uav_rl import sensor
from uav_rl.config import DEPTH_NOISE_FIELDS, REALISTIC_SENSOR, ConfigError, EnvConfig

from .conftest import UNOPTIMISED_OPTIONS

STEPS = 64  # observations of one pose, each with its own step's noise


@pytest.fixture(scope="module")
def start(env):
    """(qpos (nq,), info, exact depth (H, W) m) of a fixed episode's first pose."""
    data, info = jax.jit(env.initial)(jax.random.PRNGKey(5))
    exact = env.depth_image(data, info["world"])
    return data.qpos, info, np.asarray(exact)


def mjx_data(env, qpos):
    return mjx.make_data(env.mjx_model).replace(qpos=qpos)


def observed_depth_m(env, qpos, info, steps=STEPS):
    """(steps, H, W) depth in metres that `env` observes at `qpos` on steps 0..steps-1."""
    many = jax.jit(jax.vmap(lambda s: env.observe(qpos, {**info, "steps": s})["depth"]))
    return np.asarray(many(jp.arange(steps, dtype=jp.int32))) * env.config.max_range_m


def test_off_is_the_exact_image_and_draws_nothing(env, start):
    """Every field at its default: the observation is the cast image over the max range, bit
    for bit, and the observation's program holds no random draw."""
    qpos, info, exact = start
    assert not env.config.depth_noisy
    assert all(getattr(EnvConfig(), name) == 0 for name in DEPTH_NOISE_FIELDS)
    obs = jax.jit(env.observe)(qpos, info)
    cast = jax.jit(lambda q, i: env.depth_image(q, i) / env.config.max_range_m)
    data = mjx_data(env, qpos)
    np.testing.assert_array_equal(obs["depth"], cast(data, info["world"]))
    jaxpr = str(jax.make_jaxpr(env.observe)(qpos, info))
    assert "random_" not in jaxpr  # random_bits, random_split, random_fold_in, ...
    noisy = uav_rl.make_env(depth_noise_std=0.05)
    assert "random_bits" in str(jax.make_jaxpr(noisy.observe)(qpos, info))


def test_multiplicative_noise_has_mean_0_and_std_s(start):
    s = 0.05
    env = uav_rl.make_env(depth_noise_std=s)
    qpos, info, exact = start
    near = exact < 0.5 * env.config.max_range_m  # never clipped at 4 sigma
    assert near.sum() >= 20, "the pose must see something"
    rel = (observed_depth_m(env, qpos, info) / exact - 1)[:, near]  # (STEPS, pixels)
    n = rel.size
    assert abs(rel.mean()) < 5 * s / np.sqrt(n), rel.mean()
    assert abs(rel.std() / s - 1) < 5 / np.sqrt(2 * n), rel.std()
    miss = exact >= env.config.max_range_m
    depth = observed_depth_m(env, qpos, info, 4)
    np.testing.assert_array_equal(depth[:, miss], env.config.max_range_m)  # no return stays one
    assert np.all((depth >= 0) & (depth <= env.config.max_range_m))


def test_dropout_reads_no_return_with_probability_p(start):
    p = 0.2
    env = uav_rl.make_env(depth_dropout=p)
    qpos, info, exact = start
    returns = exact < env.config.max_range_m
    depth = observed_depth_m(env, qpos, info)[:, returns]
    dropped = depth == env.config.max_range_m
    np.testing.assert_array_equal(
        depth[~dropped], np.broadcast_to(exact[returns], depth.shape)[~dropped]
    )
    n = dropped.size
    assert abs(dropped.mean() - p) < 5 * np.sqrt(p * (1 - p) / n), dropped.mean()


def test_quantization_rounds_to_multiples_of_q(start):
    q = 0.25
    env = uav_rl.make_env(depth_quantization_m=q)
    qpos, info, exact = start
    depth = observed_depth_m(env, qpos, info, 1)[0]
    np.testing.assert_allclose(depth / q, np.round(depth / q), atol=1e-4)
    assert np.all(np.abs(depth - exact) <= q / 2 + 1e-5)
    assert len(np.unique(np.round(depth / q))) > 1


def test_min_range_reads_no_return(start):
    qpos, info, exact = start
    returns = exact < 10.0
    lo = float(np.quantile(exact[returns], 0.5))  # half the returns are nearer than this
    env = uav_rl.make_env(depth_min_range_m=lo)
    depth = observed_depth_m(env, qpos, info, 1)[0]
    near = exact < lo
    assert near.any() and (~near & returns).any()
    np.testing.assert_array_equal(depth[near], env.config.max_range_m)
    np.testing.assert_array_equal(depth[~near], exact[~near])


def test_steps_and_envs_draw_their_own_noise_and_one_key_the_same(start):
    env = uav_rl.make_env(depth_noise_std=0.05, depth_dropout=0.1)
    qpos, info, _ = start
    observe = jax.jit(env.observe)
    a, b = observe(qpos, info)["depth"], observe(qpos, info)["depth"]
    np.testing.assert_array_equal(a, b)
    # AutoReset keys a terminal observation and the next episode's first with one rng; their
    # step counts differ
    later = observe(qpos, {**info, "steps": info["steps"] + 1})["depth"]
    other = observe(qpos, {**info, "rng": jax.random.PRNGKey(9)})["depth"]
    assert not np.array_equal(a, later) and not np.array_equal(a, other)
    # a batch of envs at one pose: each env's own key, each its own image
    keys = jax.random.split(jax.random.PRNGKey(1), 4)
    batch = {**jax.tree.map(lambda x: jp.stack([x] * 4), info), "rng": keys}
    images = np.asarray(jax.jit(env.observe_batch)(jp.stack([qpos] * 4), batch)["depth"])
    assert len({im.tobytes() for im in images}) == 4
    np.testing.assert_array_equal(images[0], observe(qpos, {**info, "rng": keys[0]})["depth"])


def test_every_path_applies_the_same_noise():
    """`AutoReset.step_batch` (culled or not, terminal observations of the envs that ended
    included) observes what `vmap(AutoReset.step)` does, noise and all."""
    env = uav_rl.make_env(max_episode_steps=2, **{**REALISTIC_SENSOR, "depth_noise_std": 0.05})
    culled = uav_rl.make_env(env.config.replace(sensor_culling=True))
    n = 4
    wrapped = uav_rl.AutoReset(env, final_obs_chunk=2)
    # every program with LLVM unoptimised: the paths are compared only with each other
    jit = functools.partial(jax.jit, compiler_options=UNOPTIMISED_OPTIONS)
    states = jit(jax.vmap(wrapped.reset))(jax.random.split(jax.random.PRNGKey(2), n))
    acts = jp.zeros((n,), jp.int32)  # hover: the episodes end by truncation, on step 2
    step = jit(jax.vmap(wrapped.step))
    batch = jit(wrapped.step_batch)
    batch_culled = jit(uav_rl.AutoReset(culled, final_obs_chunk=2).step_batch)
    for t in range(3):
        want, got, got_culled = step(states, acts), batch(states, acts), batch_culled(states, acts)
        for x in (got, got_culled):
            for k in ("depth", "distance"):
                np.testing.assert_allclose(x.obs[k], want.obs[k], atol=1e-5)
                np.testing.assert_allclose(
                    x.info["final_obs"][k], want.info["final_obs"][k], atol=1e-5
                )
        np.testing.assert_array_equal(got.obs["depth"], want.obs["depth"])
        assert np.all(np.asarray(want.done) > 0) == (t == 1)
        states = want


@pytest.mark.parametrize(
    "field, value",
    [
        ("depth_noise_std", -0.01),
        ("depth_noise_std", float("nan")),
        ("depth_dropout", -0.1),
        ("depth_dropout", 1.5),
        ("depth_quantization_m", -0.001),
        ("depth_min_range_m", -0.1),
        ("depth_min_range_m", 10.0),
        ("depth_dropout", "0.1"),
    ],
)
def test_bad_values_are_refused_naming_the_field(field, value):
    with pytest.raises(ConfigError, match=field) as e:
        EnvConfig(**{field: value})
    assert e.value.field == field


def test_the_realistic_preset_is_a_valid_config_of_the_sensor_fields():
    assert set(REALISTIC_SENSOR) == set(DEPTH_NOISE_FIELDS)
    cfg = EnvConfig(**REALISTIC_SENSOR)
    assert cfg.depth_noisy
    assert EnvConfig.from_dict(cfg.to_dict()) == cfg


def test_noisy_depth_at_the_range_ends():
    """A hit at the max range is no return; noise never leaves [min range, max range]."""
    depth = jp.array([0.1, 0.5, 9.9, 10.0])
    out = sensor.noisy_depth(depth, jax.random.PRNGKey(0), 10.0, noise_std=2.0, min_range_m=0.3)
    out = np.asarray(out)
    assert out[0] == 10.0 and out[3] == 10.0
    assert np.all((out >= 0.3) & (out <= 10.0))


def test_the_published_depth_is_the_observed_one(start):
    """What the ROS 2 sim publishes (`Env.sensed_depth_m`, `ros2.command.depth_m`) is the
    observation's depth in metres, noise and all."""
    from uav_rl.ros2 import command

    env = uav_rl.make_env(depth_noise_std=0.05, depth_dropout=0.1)
    qpos, info, exact = start
    published = jax.jit(lambda q, i: command.depth_m(env, q, i))(qpos, info)
    observed = jax.jit(env.observe)(qpos, info)["depth"]
    np.testing.assert_allclose(published / env.config.max_range_m, observed, rtol=1e-6)
    assert not np.allclose(published, exact)
