"""Brax adapter: its observations, rewards and dones step by step against `uav_rl.Env`'s, shapes
under brax's own wrappers and ours, the action mappings, auto-reset with a new goal, and a very
short brax PPO run. Shapes are checked with `jax.eval_shape` (no compile)."""

import functools

import jax
import jax.numpy as jp
import numpy as np
import pytest

pytest.importorskip("brax")

from brax.envs.wrappers import training as brax_training  # noqa: E402
from brax.training.agents.ppo import networks as ppo_networks  # noqa: E402
from brax.training.agents.ppo import train as ppo  # noqa: E402

from tests.test_env import _facing  # noqa: E402
from uav_rl.brax_env import ActionMode, BraxEnv, jax_compat, wrap_for_training  # noqa: E402

LENGTH = 4  # episode length of every env here
OBS_SIZE = 9 * 12 + 2


@pytest.fixture(scope="module")
def short_env():
    return BraxEnv(max_episode_steps=LENGTH)


@pytest.fixture(scope="module")
def brax_fns(env):
    """A BraxEnv over the session's `uav_rl.Env`, with its reset and step jitted once (the Env's
    own are the session's `jit_reset` and `jit_step`)."""
    benv = BraxEnv(env)
    return benv, jax.jit(benv.reset), jax.jit(benv.step)


def _grid_action(env, action, rng):
    """A continuous GRID action (2,) that stands for the discrete `action`: the grid point of its
    (forward, yaw) command, moved at random within 80% of the way to the next rounding edge."""
    n_fwd, n_yaw = len(env.config.forward_speeds_m_s), len(env.config.yaw_rates_rad_s)
    fwd, yaw = divmod(int(action), n_yaw)
    half_cell = np.array([1 / (n_fwd - 1), 1 / (n_yaw - 1)])
    point = 2 * np.array([fwd, yaw]) * half_cell - 1
    return jp.asarray(point + rng.uniform(-0.8, 0.8, 2) * half_cell, jp.float32)


def _assert_same(env, ours, theirs):
    """The brax state `theirs` is the `uav_rl.Env` state `ours`: obs as the module docstring of
    brax_env says (depth raveled, heading, distance / arena side), reward, done (the env's less
    truncation), metrics, and the physics."""
    o = ours.obs
    flat = [np.ravel(o["depth"]), [o["heading"], o["distance"] / (2 * env.config.half_extent_m)]]
    np.testing.assert_allclose(theirs.obs, np.concatenate(flat), atol=1e-6)
    np.testing.assert_allclose(theirs.reward, ours.reward, atol=1e-4)
    assert float(theirs.done) == float(ours.done) * (1 - float(ours.info["truncated"]))
    for k in ("goal_reached", "collision", "nonfinite"):
        assert float(theirs.metrics[k]) == float(ours.info[k]), k
    np.testing.assert_allclose(theirs.pipeline_state.data.qpos, ours.data.qpos, atol=1e-5)


# Hover, turn left, then 2 m/s straight on: from key 10 the quad hits a pillar on step 20 (and
# both envs, which never reset, go on stepping inside it).
KEY, ACTIONS, END = 10, [2, 2, 8, 8, 9, 9] + [12] * 18, 20


def test_steps_match_the_env(env, jit_reset, jit_step, brax_fns):
    benv, reset, step = brax_fns
    ours, theirs = jit_reset(jax.random.PRNGKey(KEY)), reset(jax.random.PRNGKey(KEY))
    _assert_same(env, ours, theirs)
    rng = np.random.default_rng(0)
    done = []
    for a in ACTIONS:
        ours = jit_step(ours, jp.int32(a))
        theirs = step(theirs, _grid_action(env, a, rng))
        _assert_same(env, ours, theirs)
        done.append(float(theirs.done))
    assert done.index(1.0) == END - 1 and float(ours.info["collision"]) == 1


def test_goal_and_time_limit_end_as_in_the_env(env, jit_reset, jit_step, brax_fns):
    """A goal ends the episode in both; the env's time limit is no end for brax (the trainer's
    EpisodeWrapper owns it), with the same reward and observation."""
    benv, reset, step = brax_fns
    key = jax.random.PRNGKey(KEY)
    rng = np.random.default_rng(1)
    start = jit_reset(key)
    goal = np.asarray(start.info["goal"][:2])
    ours = _facing(start, goal, 1.2, goal - np.asarray(start.info["start"][:2]))
    theirs = reset(key).replace(pipeline_state=ours)
    for _ in range(8):
        ours = jit_step(ours, jp.int32(12))
        theirs = step(theirs, _grid_action(env, 12, rng))
        _assert_same(env, ours, theirs)
        if ours.done:
            break
    assert float(ours.info["goal_reached"]) == 1 and float(theirs.done) == 1

    last = start.replace(info={**start.info, "steps": jp.int32(env.config.max_episode_steps - 1)})
    ours = jit_step(last, jp.int32(2))
    theirs = step(reset(key).replace(pipeline_state=last), _grid_action(env, 2, rng))
    _assert_same(env, ours, theirs)
    assert float(ours.info["truncated"]) == 1 and float(ours.done) == 1
    assert float(theirs.done) == 0


def _shapes(tree):
    return jax.tree.map(lambda x: x.shape, tree)


@pytest.mark.parametrize("mode, size", [(ActionMode.GRID, 2), (ActionMode.ARGMAX, 15)])
def test_reset_step_shapes(short_env, mode, size):
    env = BraxEnv(short_env.env, action_mode=mode)
    assert (env.observation_size, env.action_size) == (OBS_SIZE, size)
    state = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
    nxt = jax.eval_shape(env.step, state, jax.ShapeDtypeStruct((size,), jp.float32))
    for s in (state, nxt):
        assert s.obs.shape == (OBS_SIZE,) and s.obs.dtype == jp.float32
        assert s.reward.shape == () and s.done.shape == ()
        assert set(s.metrics) == {"goal_reached", "collision", "nonfinite"}


@pytest.mark.parametrize("wrap", [brax_training.wrap, wrap_for_training])
def test_wrapped_shapes(short_env, wrap):
    wrapped = wrap(short_env, episode_length=LENGTH)
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    state = jax.eval_shape(wrapped.reset, keys)
    nxt = jax.eval_shape(wrapped.step, state, jax.ShapeDtypeStruct((3, 2), jp.float32))
    assert nxt.obs.shape == (3, OBS_SIZE) and nxt.done.shape == (3,)
    for key in ("steps", "truncation", "episode_done"):
        assert nxt.info[key].shape == (3,)
    assert _shapes(nxt.info["episode_metrics"]) == _shapes(state.info["episode_metrics"])


def test_discrete_action(short_env):
    grid = short_env.discrete_action(jp.array([[-1.0, -1.0], [1.0, 1.0], [0.0, 0.0], [0.4, -0.6]]))
    np.testing.assert_array_equal(grid, [0, 14, 7, 1 * 5 + 1])
    argmax = BraxEnv(short_env.env, action_mode="argmax")
    np.testing.assert_array_equal(argmax.discrete_action(jp.eye(15)[jp.array([3, 12])]), [3, 12])
    with pytest.raises(ValueError, match="action_mode"):
        BraxEnv(short_env.env, action_mode="nearest")


def test_training_wrapper_draws_new_goal(short_env):
    wrapped = wrap_for_training(short_env)
    hover = jp.array([[-1.0, 0.0]] * 2)  # 0 m/s, no yaw: no collision within LENGTH

    @jax.jit
    def rollout(keys):
        state = wrapped.reset(keys)

        def step(s, _):
            s = wrapped.step(s, hover)
            return s, (s.done, s.info, s.pipeline_state.info["goal"])

        return state.pipeline_state.info["goal"], jax.lax.scan(step, state, None, LENGTH + 1)[1]

    goal0, (done, info, goal) = rollout(jax.random.split(jax.random.PRNGKey(0), 2))
    np.testing.assert_array_equal(done[:, 0], [0, 0, 0, 1, 0])
    np.testing.assert_array_equal(info["truncation"][:, 0], [0, 0, 0, 1, 0])
    np.testing.assert_array_equal(info["steps"][:, 0], [1, 2, 3, 4, 1])
    np.testing.assert_array_equal(info["episode_metrics"]["length"][:, 0], [1, 2, 3, 4, 1])
    np.testing.assert_array_equal(goal[LENGTH - 2], goal0)
    assert np.all(np.linalg.norm(goal[LENGTH - 1] - goal0, axis=-1) > 0)  # a new episode


def test_ppo_train_runs(short_env):
    networks = functools.partial(
        ppo_networks.make_ppo_networks,
        policy_hidden_layer_sizes=(16,),
        value_hidden_layer_sizes=(16,),
    )
    with jax_compat():
        make_policy, params, _ = ppo.train(
            environment=short_env,
            num_timesteps=32,
            episode_length=LENGTH,
            wrap_env_fn=wrap_for_training,
            num_envs=4,
            unroll_length=4,
            batch_size=4,
            num_minibatches=2,
            num_updates_per_batch=1,
            network_factory=networks,
            num_evals=1,
            run_evals=False,
            num_eval_envs=4,
            seed=0,
        )
    obs = jp.zeros((1, OBS_SIZE))
    action, _ = make_policy(params, deterministic=True)(obs, jax.random.PRNGKey(0))
    assert action.shape == (1, 2) and bool(jp.all(jp.abs(action) <= 1))
