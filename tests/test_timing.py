"""Observation and action latency (`EnvConfig.obs_latency_steps`, `action_latency_steps`): off
adds nothing; on, the observation is the undelayed env's of d steps earlier on the same
trajectory, the flown commands are the chosen ones d steps later (hover first), the reward is
the undelayed one, and the per-episode draws fill their ranges (tests/test_env_batch.py checks
the batched paths with every option on)."""

import jax
import jax.numpy as jp
import numpy as np
import pytest

import uav_rl
from tests.test_camera_randomization import WIDE
from tests.test_dynamics_randomization import HEAD_INFO_KEYS as BASE_INFO
from uav_rl.config import (
    CAMERA_RANGE_FIELDS,
    LATENCY_STEPS_MAX,
    REALISTIC_TIMING,
    ConfigError,
    EnvConfig,
)
from uav_rl.env import OBSERVED_KEYS

T, D = 10, 2  # steps of a rollout, the fixed latency
HOVER = 2  # forward 0 m/s, yaw rate 0 rad/s under the default action table
# forward and turning actions mixed, so every step's pose differs from the last
ACTIONS = jp.array([14, 10, 13, 7, 5, 12, 11, 9, 14, 6], jp.int32)


def rollout(reset, step, key, actions):
    """The reset state and the states after each step under `actions` (T,), stacked (T, ...):
    one env, stepped by the jitted `step` (one compile, shared by the session's fixtures)."""
    start = state = reset(key)
    states = []
    for a in actions:
        state = step(state, a)
        states.append(state)
    return start, jax.tree.map(lambda *x: jp.stack(x), *states)


@pytest.fixture(scope="module")
def rollouts(jit_reset, jit_step):
    """(undelayed, delayed): the reset state and the T states after it of the default env
    under ACTIONS shifted by D steps (hover first), and of an env with both latencies D under
    ACTIONS, from one key."""
    key = jax.random.PRNGKey(3)
    shifted = jp.concatenate([jp.full((D,), HOVER, jp.int32), ACTIONS[:-D]])
    env = uav_rl.make_env(obs_latency_steps=(D, D), action_latency_steps=(D, D))
    delayed = rollout(jax.jit(env.reset), jax.jit(env.step), key, ACTIONS)
    return rollout(jit_reset, jit_step, key, shifted), delayed, env


def test_off_adds_nothing(env):
    """At the defaults both options are off: no info key of theirs, no observed key, and the
    observation of a pose is the undelayed one."""
    cfg = EnvConfig()
    assert cfg.obs_latency_steps == cfg.action_latency_steps == (0, 0)
    assert not cfg.obs_delayed and not cfg.action_delayed
    _, info = jax.eval_shape(env.initial, jax.random.PRNGKey(0))
    assert set(info) == BASE_INFO
    assert env.observed_keys == OBSERVED_KEYS
    qpos = jp.arange(7.0)
    assert env.observed_qpos(qpos, {}) is qpos


def test_the_flown_action_is_the_one_chosen_d_steps_earlier(rollouts):
    """action latency (D, D): the trajectory is the undelayed env's under ACTIONS shifted by D
    steps, hover first, bit for bit, and so are the rewards (whose progress term reads the
    true distances, not the delayed observation's) and the ends; prev_action is the action
    chosen, and the queue holds the last D chosen commands, newest first."""
    (_, ref), (_, got), env = rollouts
    for name in ("qpos", "qvel"):
        np.testing.assert_array_equal(getattr(got.data, name), getattr(ref.data, name))
    assert np.abs(np.diff(np.asarray(ref.data.qpos[D:, :2]), axis=0)).max(-1).min() > 1e-3
    np.testing.assert_allclose(got.reward, ref.reward, rtol=0, atol=1e-5)
    np.testing.assert_array_equal(got.done, ref.done)
    np.testing.assert_array_equal(got.info["prev_action"], ACTIONS)
    newest_first = jp.stack(jax.vmap(env.decode_action)(ACTIONS[::-1][:D]), -1)  # (D, 2)
    np.testing.assert_array_equal(got.info["command_queue"][-1], newest_first)


def test_the_observation_is_the_one_of_d_steps_earlier(rollouts):
    """obs latency (D, D): on that same trajectory, the observation after step t is the
    undelayed one after step t - D (the start's while t < D): depth, heading, distance."""
    (start, ref), (start_d, got), _ = rollouts
    assert np.abs(np.diff(np.asarray(ref.obs["distance"][D:]))).min() > 0  # every step moves
    for k in ("depth", "heading", "distance"):
        want = np.concatenate([np.repeat(start.obs[k][None], D, 0), ref.obs[k][:-D]])
        np.testing.assert_array_equal(got.obs[k], want, err_msg=k)
        np.testing.assert_array_equal(start_d.obs[k], start.obs[k])


def test_draws_fill_their_ranges():
    """Per episode: each latency takes every value of its range, the history starts at the
    start pose and the queue at hover; each camera angle and the FOV offset are uniform over
    their ranges (the ends nearly reached), independently of one another and of the
    latencies (a stream of its own per option)."""
    env = uav_rl.make_env(obs_latency_steps=(1, 3), action_latency_steps=(0, 2), **WIDE)
    n = 512
    data, info = jax.jit(jax.vmap(env.initial))(jax.random.split(jax.random.PRNGKey(1), n))
    obs_d, act_d = np.asarray(info["obs_latency_steps"]), np.asarray(info["action_latency_steps"])
    assert set(obs_d.tolist()) == {1, 2, 3} and set(act_d.tolist()) == {0, 1, 2}
    assert info["qpos_history"].shape == (n, 3, 7) and info["command_queue"].shape == (n, 2, 2)
    np.testing.assert_array_equal(info["qpos_history"], np.repeat(data.qpos[:, None], 3, 1))
    np.testing.assert_array_equal(info["command_queue"], 0.0)
    angles = np.degrees(np.asarray(info["camera_mount_rad"]))  # (n, 3)
    fov = np.degrees(np.asarray(info["camera_hfov_rad"])) - env.config.horizontal_fov_deg
    draws = np.concatenate([angles, fov[:, None]], 1)
    for j, name in enumerate(CAMERA_RANGE_FIELDS):
        low, high = WIDE[name]
        x = draws[:, j]
        assert low <= x.min() < low + 0.02 * (high - low), name
        assert high - 0.02 * (high - low) < x.max() <= high, name
        assert abs(x.mean() - (low + high) / 2) < 0.1 * (high - low), name
    every = np.concatenate([draws, obs_d[:, None], act_d[:, None]], 1).T  # (6, n)
    assert np.abs(np.corrcoef(every) - np.eye(6)).max() < 0.2


@pytest.mark.parametrize(
    "field, value",
    [
        ("obs_latency_steps", (-1, 0)),
        ("obs_latency_steps", (2, 1)),
        ("obs_latency_steps", (0, LATENCY_STEPS_MAX + 1)),
        ("obs_latency_steps", (0.0, 1.0)),
        ("action_latency_steps", (0,)),
        ("action_latency_steps", 1),
        ("action_latency_steps", (True, True)),
    ],
)
def test_bad_values_are_refused_naming_the_field(field, value):
    with pytest.raises(ConfigError, match=field) as e:
        EnvConfig(**{field: value})
    assert e.value.field == field


def test_the_realistic_preset_is_a_valid_config_that_round_trips():
    cfg = EnvConfig(**REALISTIC_TIMING)
    assert cfg.obs_delayed and cfg.action_delayed
    assert EnvConfig.from_dict(cfg.to_dict()) == cfg
