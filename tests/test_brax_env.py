"""Brax adapter: shapes under brax's own wrappers and ours, the action mappings, auto-reset with a
new goal, and a very short brax PPO run. Shapes are checked with `jax.eval_shape` (no compile)."""

import functools

import jax
import jax.numpy as jp
import numpy as np
import pytest

pytest.importorskip("brax")

from brax.envs.wrappers import training as brax_training  # noqa: E402
from brax.training.agents.ppo import networks as ppo_networks  # noqa: E402
from brax.training.agents.ppo import train as ppo  # noqa: E402

from uav_rl.brax_env import ActionMode, BraxEnv, jax_compat, wrap_for_training  # noqa: E402

LENGTH = 4  # episode length of every env here
OBS_SIZE = 9 * 12 + 2


@pytest.fixture(scope="module")
def env():
    return BraxEnv(max_episode_steps=LENGTH)


def _shapes(tree):
    return jax.tree.map(lambda x: x.shape, tree)


@pytest.mark.parametrize("mode, size", [(ActionMode.GRID, 2), (ActionMode.ARGMAX, 15)])
def test_reset_step_shapes(env, mode, size):
    env = BraxEnv(env.env, action_mode=mode)
    assert (env.observation_size, env.action_size) == (OBS_SIZE, size)
    state = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
    nxt = jax.eval_shape(env.step, state, jax.ShapeDtypeStruct((size,), jp.float32))
    for s in (state, nxt):
        assert s.obs.shape == (OBS_SIZE,) and s.obs.dtype == jp.float32
        assert s.reward.shape == () and s.done.shape == ()
        assert set(s.metrics) == {"goal_reached", "collision", "nonfinite"}


@pytest.mark.parametrize("wrap", [brax_training.wrap, wrap_for_training])
def test_wrapped_shapes(env, wrap):
    wrapped = wrap(env, episode_length=LENGTH)
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    state = jax.eval_shape(wrapped.reset, keys)
    nxt = jax.eval_shape(wrapped.step, state, jax.ShapeDtypeStruct((3, 2), jp.float32))
    assert nxt.obs.shape == (3, OBS_SIZE) and nxt.done.shape == (3,)
    for key in ("steps", "truncation", "episode_done"):
        assert nxt.info[key].shape == (3,)
    assert _shapes(nxt.info["episode_metrics"]) == _shapes(state.info["episode_metrics"])


def test_discrete_action(env):
    grid = env.discrete_action(jp.array([[-1.0, -1.0], [1.0, 1.0], [0.0, 0.0], [0.4, -0.6]]))
    np.testing.assert_array_equal(grid, [0, 14, 7, 1 * 5 + 1])
    argmax = BraxEnv(env.env, action_mode="argmax")
    np.testing.assert_array_equal(argmax.discrete_action(jp.eye(15)[jp.array([3, 12])]), [3, 12])
    with pytest.raises(ValueError, match="action_mode"):
        BraxEnv(env.env, action_mode="nearest")


def test_training_wrapper_draws_new_goal(env):
    wrapped = wrap_for_training(env)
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


def test_ppo_train_runs(env):
    networks = functools.partial(
        ppo_networks.make_ppo_networks,
        policy_hidden_layer_sizes=(16,),
        value_hidden_layer_sizes=(16,),
    )
    with jax_compat():
        make_policy, params, _ = ppo.train(
            environment=env,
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
