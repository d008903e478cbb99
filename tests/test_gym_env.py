"""Gymnasium adapters: the API checker, spaces, seeding, the time limit, registration and the
SAME_STEP vector env; and episodes that end in a collision, at the goal and at the time limit,
step by step against `uav_rl.Env`. Two configs, so that each jitted function compiles once per
config for the module (`uav_rl.gym_env` caches them per config): a short-episode one, and for
the comparisons the default, the config of the session's jitted `env` functions."""

import subprocess
import sys

import jax
import jax.numpy as jp
import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402
from gymnasium.vector import AutoresetMode  # noqa: E402

import uav_rl  # noqa: E402  (importing it registers the env id)
from tests.test_env import _facing  # noqa: E402
from uav_rl.env import OUTCOME_FLAGS  # noqa: E402
from uav_rl.gym_env import ENV_ID, OpenSpaceEnv, register  # noqa: E402

STEPS = 3  # the time limit of every env here: a truncation after three steps
HOVER = 2  # forward 0 m/s, yaw rate 0: no collision within STEPS from any start


@pytest.fixture(scope="module")
def short_env():
    # Through `gymnasium.make`, so the checker also finds a spec to rebuild the env from.
    return gym.make(ENV_ID, config=uav_rl.EnvConfig(max_episode_steps=STEPS)).unwrapped


@pytest.fixture(scope="module")
def vec_env():
    return gym.make_vec(
        ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", max_episode_steps=STEPS
    )


# The distance has no upper bound, which the checker warns about. Rendering needs a GL backend
# chosen before mujoco is imported: its checks run in test_rgb_array_frames' process.
@pytest.mark.filterwarnings("ignore:.*maximum value is infinity")
def test_check_env_passes(short_env):
    assert isinstance(short_env, OpenSpaceEnv)
    check_env(short_env, skip_render_check=True)


def test_spaces(short_env):
    obs_space = short_env.observation_space
    assert isinstance(obs_space, gym.spaces.Dict)
    assert obs_space["depth"].shape == (9, 12) and obs_space["depth"].dtype == np.float32
    assert obs_space["heading"].shape == () and obs_space["distance"].shape == ()
    assert obs_space["heading"].high == np.float32(np.pi)
    assert obs_space["distance"].low == 0 and obs_space["distance"].high == np.inf
    assert short_env.action_space == gym.spaces.Discrete(15)


def test_reset_seed_is_reproducible(short_env):
    obs_a, info_a = short_env.reset(seed=7)
    obs_b, info_b = short_env.reset(seed=7)
    obs_c, info_c = short_env.reset(seed=8)
    assert obs_a in short_env.observation_space
    for k in obs_a:
        np.testing.assert_array_equal(obs_a[k], obs_b[k])
    np.testing.assert_array_equal(info_a["goal"], info_b["goal"])
    assert not np.array_equal(info_a["start"], info_c["start"])
    assert info_a["steps"] == 0 and not info_a["goal_reached"]
    # The same episode as the JAX env's reset(PRNGKey(seed)).
    jax_state = jax.jit(uav_rl.make_env(max_episode_steps=STEPS).reset)(jax.random.PRNGKey(7))
    np.testing.assert_array_equal(info_a["goal"], np.asarray(jax_state.info["goal"]))
    np.testing.assert_allclose(obs_a["depth"], np.asarray(jax_state.obs["depth"]), atol=1e-6)


def test_steps_until_time_limit(short_env):
    short_env.reset(seed=0)
    for t in range(1, STEPS + 1):
        obs, reward, terminated, truncated, info = short_env.step(HOVER)
        assert obs in short_env.observation_space
        assert isinstance(reward, float) and np.isfinite(reward)
        assert type(terminated) is bool and type(truncated) is bool
        assert info["steps"] == t and not info["collision"]
        assert truncated == (t == STEPS) == info["truncated"]
        assert not terminated


@pytest.mark.parametrize("action", [15, -1, 2.0, True, "3", np.array([1, 2])])
def test_bad_action_raises(short_env, action):
    short_env.reset(seed=0)
    with pytest.raises(ValueError, match=r"\[0, 15\)"):
        short_env.step(action)


def test_make_passes_kwargs():
    register()  # a second registration is a no-op, not an "overriding" warning
    made = gym.make(ENV_ID, split="test")
    assert made.unwrapped.config.split == "test"
    assert made.spec.kwargs == {"split": "test"}
    obs, _ = made.reset(seed=0)
    assert obs in made.observation_space
    with pytest.raises(ValueError, match=r"render_mode must be None or one of \['rgb_array'\]"):
        OpenSpaceEnv(render_mode="human")


def test_vector_env_spaces_and_reset(vec_env):
    assert vec_env.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    assert vec_env.num_envs == 3
    assert vec_env.observation_space["depth"].shape == (3, 9, 12)
    assert vec_env.observation_space["distance"].shape == (3,)
    assert vec_env.action_space == gym.spaces.MultiDiscrete([15, 15, 15])
    obs_a, info = vec_env.reset(seed=5)
    obs_b, _ = vec_env.reset(seed=5)
    assert obs_a in vec_env.observation_space
    np.testing.assert_array_equal(obs_a["depth"], obs_b["depth"])
    assert not np.array_equal(obs_a["distance"][0], obs_a["distance"][1])
    np.testing.assert_array_equal(info["steps"], 0)


def test_vector_env_same_step_autoreset(vec_env):
    vec_env.reset(seed=1)
    actions = np.full(3, HOVER)
    for _ in range(STEPS - 1):
        obs, reward, terminated, truncated, info = vec_env.step(actions)
        assert not truncated.any() and "final_obs" not in info
    obs, reward, terminated, truncated, info = vec_env.step(actions)
    assert reward.shape == (3,) and reward.dtype == np.float32
    np.testing.assert_array_equal(truncated, True)
    np.testing.assert_array_equal(terminated, False)
    np.testing.assert_array_equal(info["_final_obs"], True)
    np.testing.assert_array_equal(info["final_info"]["steps"], STEPS)
    np.testing.assert_array_equal(info["steps"], 0)  # the new episodes have begun
    single = vec_env.single_observation_space
    for i, final in enumerate(info["final_obs"]):
        assert final in single
        # The terminal and the fresh observation are of different episodes.
        assert final["distance"] != obs["distance"][i]
    assert obs in vec_env.observation_space


def test_vector_env_bad_actions_raise(vec_env):
    vec_env.reset(seed=0)
    for actions in (np.full(2, HOVER), np.array([0, 1, 15]), np.full(3, 1.0)):
        with pytest.raises(ValueError, match=r"3 integers, each in \[0, 15\)"):
            vec_env.step(actions)


def test_render_modes(short_env):
    assert short_env.metadata["render_modes"] == ["rgb_array"]
    assert short_env.render_mode is None
    with pytest.warns(UserWarning, match='render_mode="rgb_array"'):
        assert short_env.render() is None  # gymnasium's way
    rgb = OpenSpaceEnv(uav_rl.EnvConfig(max_episode_steps=STEPS), render_mode="rgb_array")
    with pytest.raises(gym.error.ResetNeeded):
        rgb.render()


# Run in a fresh process with a GL backend that starts (MUJOCO_GL is read when mujoco is first
# imported): frames of the fixed map and of two sampled worlds, each as `uav_rl.rendering` draws
# the same state over the episode's own scene, and not as over another world's.
RGB_ARRAY = """
import gymnasium as gym, jax, numpy as np
import uav_rl
from uav_rl import rendering

def frame_of(env, scene):
    s = env.unwrapped._state
    depth = np.asarray(s.obs["depth"])[None] * env.unwrapped.config.max_range_m
    q = np.asarray(s.data.qpos)[None]
    return rendering.render_frames(scene, q, depth, np.asarray(s.info["goal"]), 96, 64)[0]

cfg = uav_rl.EnvConfig(max_episode_steps=3)
fixed = gym.make("uav_rl/OpenSpace-v0", config=cfg, render_mode="rgb_array", width=96, height=64)
fixed.reset(seed=0)
frame = fixed.render()
assert frame.shape == (64, 96, 3) and frame.dtype == np.uint8 and frame.std() > 1, frame.shape
np.testing.assert_array_equal(frame, frame_of(fixed, fixed.unwrapped.jax_env))
fixed.reset(seed=1)  # another start: the frame follows the state (no step: no compile of it)
moved = fixed.render()
np.testing.assert_array_equal(moved, frame_of(fixed, fixed.unwrapped.jax_env))
assert not np.array_equal(moved, frame)

sampled = gym.make(
    "uav_rl/OpenSpace-v0", world="random", render_mode="rgb_array", width=96, height=64
)
for seed in (0, 1):  # two worlds: the second render builds the second world's scene
    _, info = sampled.reset(seed=seed)
    world = jax.device_get(sampled.unwrapped._state.info["world"])
    assert int(world.id) == info["world_id"] >= 0
    frame = sampled.render()
    jax_env = sampled.unwrapped.jax_env
    scene = rendering.world_scene(jax_env, jax_env.worlds.layout(world))
    np.testing.assert_array_equal(frame, frame_of(sampled, scene))
    assert not np.array_equal(frame, frame_of(sampled, sampled.unwrapped.jax_env))
sampled.close()
print("ok")
"""


@pytest.mark.slow
def test_rgb_array_frames():
    from tests.test_render import gl_env  # its skip: no GL backend starts here

    proc = subprocess.run(
        [sys.executable, "-c", RGB_ARRAY], env=gl_env(), capture_output=True, text=True
    )
    assert proc.returncode == 0 and "ok" in proc.stdout, proc.stderr[-3000:]


@pytest.fixture(scope="module")
def default_env():
    """The adapter on the default config: the config of the session's `env`."""
    return gym.make(ENV_ID).unwrapped


def _check_step(got, ours):
    """One adapter step `got` (obs, reward, terminated, truncated, info) against the JAX env's
    state `ours` after the same action: the same observation and reward, `terminated` the env's
    done less truncation, `truncated` its time limit, the same outcome flags."""
    obs, reward, terminated, truncated, info = got
    for k, v in ours.obs.items():
        np.testing.assert_array_equal(obs[k], np.asarray(v), err_msg=k)
    assert reward == float(ours.reward)
    assert truncated == bool(ours.info["truncated"])
    assert terminated == (bool(ours.done) and not truncated)
    assert {k: info[k] for k in OUTCOME_FLAGS} == {k: bool(ours.info[k]) for k in OUTCOME_FLAGS}
    assert info["steps"] == int(ours.info["steps"])
    assert info["return"] == float(ours.info["return"])


# tests/test_brax_env.py's flight: hover, turn left, then 2 m/s straight on; from key 10 the quad
# hits a pillar on step 20.
KEY, ACTIONS, COLLISION_STEP = 10, [2, 2, 8, 8, 9, 9] + [12] * 18, 20


def test_collision_terminates_as_in_the_env(default_env, env, jit_reset, jit_step):
    obs, info = default_env.reset(seed=KEY)
    ours = jit_reset(jax.random.PRNGKey(KEY))
    for k, v in ours.obs.items():
        np.testing.assert_array_equal(obs[k], np.asarray(v), err_msg=k)
    for a in ACTIONS:
        got = default_env.step(a)
        ours = jit_step(ours, jp.int32(a))
        _check_step(got, ours)
        if got[2] or got[3]:
            break
    _, reward, terminated, truncated, info = got
    assert info["steps"] == COLLISION_STEP and terminated and not truncated
    assert info["collision"] and not info["goal_reached"]
    assert reward < env.config.collision_reward / 2  # the penalty is in the step's reward


def test_goal_terminates_and_time_limit_truncates_as_in_the_env(
    default_env, env, jit_reset, jit_step
):
    """The quad placed 1.2 m short of the goal, facing it (as in test_brax_env), flies into the
    goal disk; and a state one step before the time limit ends truncated, not terminated."""
    _, info = default_env.reset(seed=KEY)
    start = jit_reset(jax.random.PRNGKey(KEY))
    np.testing.assert_array_equal(info["goal"], np.asarray(start.info["goal"]))
    goal = np.asarray(start.info["goal"][:2])
    ours = _facing(start, goal, 1.2, goal - np.asarray(start.info["start"][:2]))
    default_env._state = ours  # the adapter steps from the same placed state
    for _ in range(8):
        got = default_env.step(12)
        ours = jit_step(ours, jp.int32(12))
        _check_step(got, ours)
        if got[2] or got[3]:
            break
    _, reward, terminated, truncated, info = got
    assert terminated and not truncated and info["goal_reached"] and not info["collision"]
    assert reward > env.config.goal_reward / 2

    limit = env.config.max_episode_steps
    last = start.replace(info={**start.info, "steps": jp.int32(limit - 1)})
    default_env._state = last
    got = default_env.step(HOVER)
    ours = jit_step(last, jp.int32(HOVER))
    _check_step(got, ours)
    _, _, terminated, truncated, info = got
    assert truncated and not terminated and info["steps"] == limit
