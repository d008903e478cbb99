"""The env's action input (`Env.step`, `Env.advance`, `Env.decode_action`, through `AutoReset`):
bad dtypes and shapes refused when traced, out-of-range values refused on the host, a traced
out-of-range value flown as a flagged hover; and the Brax / Playground size properties."""

import re

import jax
import jax.numpy as jp
import numpy as np
import pytest

import uav_rl
from uav_rl.env import INVALID_ACTION, STEP_FLAGS

OUT_OF_RANGE = (15, -1, 100, np.int32(-1), np.int64(15), np.uint8(200), jp.int32(15), 2**70)
NOT_INTEGER = (12.5, 12.0, np.float32(3.7), jp.float32(3.0), None, True, np.bool_(False), "3", [1])
NOT_SCALAR = (np.array([1, 2]), jp.array([3, 4]), np.zeros((1,), np.int32))
ALLOWED = "action must be an integer scalar in [0, 15)"


@pytest.fixture(scope="module")
def state(jit_reset):
    return jit_reset(jax.random.PRNGKey(0))


def _hover_index(env):
    """The action whose command is (0 m/s, 0 rad/s)."""
    fwd, yaw = jax.vmap(env.decode_action)(jp.arange(env.num_actions))
    return int(np.flatnonzero((np.asarray(fwd) == 0) & (np.asarray(yaw) == 0))[0])


@pytest.mark.parametrize("action", OUT_OF_RANGE, ids=repr)
def test_a_known_value_out_of_range_is_refused_naming_it(env, state, action):
    got = int(action)
    for call in (
        lambda: env.step(state, action),
        lambda: env.advance(state, action),
        lambda: env.decode_action(action),
        lambda: uav_rl.AutoReset(env).step(state, action),
    ):
        with pytest.raises(ValueError, match=f"^{re.escape(ALLOWED)}; got {got}$"):
            call()


@pytest.mark.parametrize("action", NOT_INTEGER + NOT_SCALAR, ids=repr)
def test_a_bad_dtype_or_shape_is_refused_eager_and_under_jit(env, state, jit_step, action):
    kind = TypeError if any(action is a for a in NOT_INTEGER) else ValueError
    calls = [
        lambda: env.step(state, action),
        lambda: env.decode_action(action),
        lambda: uav_rl.AutoReset(env).step(state, action),
    ]
    if not isinstance(action, str | list):  # jit takes arrays and scalars (None: no leaves)
        calls += [lambda: jit_step(state, action), lambda: jax.jit(env.decode_action)(action)]
    for call in calls:
        with pytest.raises(kind) as e:
            call()
        _one_line(e.value, ".+")


def test_a_bad_dtype_is_refused_under_vmap(env):
    with pytest.raises(TypeError) as e:
        jax.vmap(env.decode_action)(jp.arange(3.0))
    _one_line(e.value, re.escape("an array of dtype float32 and shape () (traced)"))


def _one_line(error, got):
    """The message: one line naming what was given (JAX may append its own note on traceback
    filtering below it, as it does to any error raised while tracing)."""
    first, *rest = str(error).splitlines()
    assert re.fullmatch(f"{re.escape(ALLOWED)}; got {got}", first), first
    assert not rest or "JAX_TRACEBACK_FILTERING" in rest[-1], str(error)


def test_integer_scalars_of_any_dtype_decode(env):
    want = tuple(float(x) for x in env.decode_action(13))
    assert want == (2.0, pytest.approx(np.pi / 4))
    for a in (np.int8(13), np.uint16(13), np.int64(13), np.array(13), jp.int32(13), jp.uint8(13)):
        assert tuple(float(x) for x in env.decode_action(a)) == want, repr(a)
        assert tuple(float(x) for x in jax.jit(env.decode_action)(a)) == want, repr(a)


def test_a_traced_value_out_of_range_decodes_to_hover(env):
    """Under jit and vmap the value is unknown on the host: (0, 0), never a clamped row."""
    acts = jp.array([-100, -1, 0, 14, 15, 100, 2**31 - 1], jp.int32)
    fwd, yaw = jax.jit(jax.vmap(env.decode_action))(acts)
    table = np.asarray(env._action_table)
    np.testing.assert_array_equal(fwd, [0, 0, table[0, 0], table[14, 0], 0, 0, 0])
    np.testing.assert_array_equal(yaw, [0, 0, table[0, 1], table[14, 1], 0, 0, 0])
    fwd, yaw = jax.jit(env.decode_action)(jp.uint8(255))
    assert (float(fwd), float(yaw)) == (0.0, 0.0)


def test_a_traced_value_out_of_range_is_flown_as_a_flagged_hover(env, state, jit_step):
    hover = jit_step(state, jp.int32(_hover_index(env)))
    assert float(hover.info[INVALID_ACTION]) == 0.0
    for bad in (15, -1, 100):
        s = jit_step(state, jp.int32(bad))
        assert float(s.info[INVALID_ACTION]) == 1.0
        assert int(s.info["prev_action"]) == -1
        assert np.all(np.isfinite(s.data.qpos)) and np.isfinite(float(s.reward))
        # the same physics as the hover action, bit for bit; only the flag and prev_action differ
        np.testing.assert_array_equal(s.data.qpos, hover.data.qpos)
        np.testing.assert_array_equal(s.data.qvel, hover.data.qvel)
        assert float(s.reward) == float(hover.reward) and float(s.done) == float(hover.done)
        jax.tree.map(np.testing.assert_array_equal, s.obs, hover.obs)
    # a valid step after an invalid one clears the flag
    nxt = jit_step(jit_step(state, jp.int32(15)), jp.int32(3))
    assert float(nxt.info[INVALID_ACTION]) == 0.0 and int(nxt.info["prev_action"]) == 3


def test_valid_actions_step_as_before(env, state, jit_step):
    """Every valid action: no flag, `prev_action` the action, and its own command flown
    (different actions move the quad differently)."""
    assert float(state.info[INVALID_ACTION]) == 0.0
    positions = set()
    for a in range(env.num_actions):
        s = jit_step(state, jp.int32(a))
        assert float(s.info[INVALID_ACTION]) == 0.0 and int(s.info["prev_action"]) == a
        positions.add(tuple(np.asarray(s.data.qpos).round(6)))
    assert len(positions) == env.num_actions


def test_vmapped_auto_reset_flags_only_the_invalid_envs(env, batch_fns):
    reset, step = batch_fns  # the session's compiled batch (64 envs): no new compile
    states = reset(jax.random.split(jax.random.PRNGKey(4), 64))
    bad = np.zeros(64, bool)
    bad[[1, 7, 30]] = True
    acts = np.where(bad, [15, -1, 100] * 21 + [15], np.arange(64) % 15).astype(np.int32)
    nxt = step(states, jp.asarray(acts))
    assert set(STEP_FLAGS) <= set(nxt.info)
    np.testing.assert_array_equal(nxt.info[INVALID_ACTION], bad.astype(np.float32))
    ended = np.asarray(nxt.done) > 0  # an ended episode restarts with prev_action -1
    np.testing.assert_array_equal(nxt.info["prev_action"], np.where(bad | ended, -1, acts))
    assert np.all(np.isfinite(nxt.data.qpos)) and np.all(np.isfinite(nxt.reward))
    hover = np.where(bad, _hover_index(env), acts).astype(np.int32)
    flown = step(states, jp.asarray(hover))
    np.testing.assert_array_equal(nxt.data.qpos, flown.data.qpos)
    np.testing.assert_array_equal(nxt.reward, flown.reward)


def test_run_episodes_counts_invalid_steps(test_env):
    """A policy that plays an out-of-range action on its first 3 steps: 3 invalid steps an
    episode, flown as hovers; a policy that keeps to the range: 0."""

    def act(state, key):
        return jp.where(state.info["steps"] < 3, jp.int32(99), jp.int32(2))

    eps = uav_rl.run_episodes(test_env, act, jax.random.key(0), 2)
    np.testing.assert_array_equal(eps["invalid_actions"], [3, 3])


def test_size_properties(env):
    """Brax's `observation_size` / `action_size`: for a dict observation, {key: shape} as
    MuJoCo Playground gives it (what reset's observation has), and the number of discrete
    actions."""
    obs = jax.eval_shape(env.reset, jax.random.PRNGKey(0)).obs
    assert env.observation_size == {k: v.shape for k, v in obs.items()}
    assert env.observation_size == {"depth": (9, 12), "heading": (), "distance": ()}
    assert env.action_size == env.num_actions == 15
    assert uav_rl.AutoReset(env).action_size == 15
    memory = uav_rl.make_env(obs_prev_action=True)
    assert memory.observation_size["prev_action"] == (15,)
    assert list(memory.observation_size) == ["depth", "heading", "distance", "prev_action"]
    assert sum(int(np.prod(s)) for s in memory.observation_size.values()) == memory.config.obs_size
