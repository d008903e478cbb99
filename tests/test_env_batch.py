"""The batch steps (`AutoReset.step_batch`, `Env.step_batch`) against `vmap` of the one-env
steps: the same states, rewards and flags (to float32 rounding: XLA fuses the batch programs
otherwise, and a distance 1e-6 m off moves the progress reward by 2e-5); the terminal
observation rendered only where an episode ended, however many end; with culling and with every
randomisation of `config.REALISTIC` on at once.

Every program compiles with LLVM unoptimised (`UNOPTIMISED_OPTIONS`), the batch step and its
reference alike: compiling is most of this module's time, and that halves it."""

import jax
import jax.numpy as jp
import numpy as np
import pytest

import uav_rl
from uav_rl.config import REALISTIC

from .conftest import UNOPTIMISED_OPTIONS

N, STEPS = 24, 50


def jit(f):
    """`jax.jit(f)`, compiled with `UNOPTIMISED_OPTIONS`."""
    return jax.jit(f, compiler_options=UNOPTIMISED_OPTIONS)


def _run(env, step, state):
    def body(s, k):
        a = jax.random.randint(k, (N,), 0, env.num_actions)
        s = step(s, a)
        return s, s

    keys = jax.random.split(jax.random.PRNGKey(1), STEPS)
    return jit(lambda s: jax.lax.scan(body, s, keys)[1])(state)


def _close(a, b, atol):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        x, y = np.asarray(x), np.asarray(y)
        if np.issubdtype(x.dtype, np.floating):
            np.testing.assert_allclose(x, y, rtol=1e-4, atol=atol)
        else:
            np.testing.assert_array_equal(x, y)


@pytest.fixture(
    scope="module",
    params=[
        {},
        {
            "world": "forest",
            "image_rows": 16,
            "image_cols": 16,
            "sensor_culling": True,
            "culling_tiles": (1, 4),
            "culling_candidates": 1,  # most images overflow: the fallback is exercised
            # and every imperfection on (the camera's mount, latency, airframe, wind, noise),
            # but the range quantisation, whose 1 mm steps a float32 rounding can flip
            **{k: v for k, v in REALISTIC.items() if k != "depth_quantization_m"},
        },
    ],
    ids=["paper", "forest-culled"],
)
def runs(request):
    env = uav_rl.make_env(**request.param)
    auto = uav_rl.AutoReset(env, final_obs=True, final_obs_chunk=1)  # one env per pass
    state = jit(jax.vmap(auto.reset))(jax.random.split(jax.random.PRNGKey(0), N))
    return _run(env, jax.vmap(auto.step), state), _run(env, auto.step_batch, state), request.param


def test_step_batch_equals_vmap_step(runs):
    ref, got, config = runs
    assert int(ref.done.sum()) >= 2  # episodes end inside the window
    if not config:  # and on some step more than one ends: several passes of chunk 1
        assert int(ref.done.sum(-1).max()) >= 2
    _close(got, ref, atol=1e-4)


def test_terminal_observation_is_the_ended_episodes_last(runs):
    """Where an episode ended the terminal observation is its own last one, not the next
    episode's first; elsewhere it is the next observation."""
    _, got, _ = runs
    ended = np.asarray(got.done) > 0
    depth_final, depth = np.asarray(got.info["final_obs"]["depth"]), np.asarray(got.obs["depth"])
    np.testing.assert_array_equal(depth_final[~ended], depth[~ended])
    assert np.abs(depth_final[ended] - depth[ended]).max() > 0


def test_env_step_batch_equals_vmap_step():
    env = uav_rl.make_env(world="random", sensor_culling=True, culling_candidates=1)
    state = jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(2), N))
    a = jp.arange(N) % env.num_actions
    ref = jit(jax.vmap(env.step))(state, a)
    got = jit(env.step_batch)(state, a)
    _close(got, ref, atol=1e-4)


def test_final_obs_chunk_is_checked():
    env = uav_rl.make_env()
    with pytest.raises(ValueError, match="final_obs_chunk"):
        uav_rl.AutoReset(env, final_obs_chunk=0)
