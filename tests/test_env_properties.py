"""Property-based checks of the env (hypothesis): any action sequence keeps observations finite
and in range and rewards finite; any reset key puts start and goal in the split's rectangles."""

import jax
import jax.numpy as jp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import uav_rl

T = 40  # control steps per example: one compiled scan for every example


@pytest.fixture(scope="module")
def run_actions(env):
    wrapped = uav_rl.AutoReset(env)

    @jax.jit
    def run(key, actions):
        def body(s, a):
            s = wrapped.step(s, a)
            return s, (s.obs, s.reward, s.done, s.info["final_obs"])

        return jax.lax.scan(body, wrapped.reset(key), actions)[1]

    return run


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), actions=st.lists(st.integers(0, 14), min_size=T, max_size=T))
def test_any_actions_keep_obs_in_range(run_actions, seed, actions):
    obs, reward, done, final_obs = jax.tree.map(
        np.asarray, run_actions(jax.random.PRNGKey(seed), jp.asarray(actions, jp.int32))
    )
    assert np.all(np.isfinite(reward))
    assert set(np.unique(done)) <= {0.0, 1.0}
    for o in (obs, final_obs):
        assert np.all((o["depth"] >= 0) & (o["depth"] <= 1))
        assert np.all((o["heading"] > -np.pi) & (o["heading"] <= np.pi))
        assert np.all(np.isfinite(o["distance"]) & (o["distance"] >= 0))


@pytest.fixture(scope="module")
def reset_fns(env, test_env):
    return {e.config.split: (e, jax.jit(e.reset)) for e in (env, test_env)}


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), split=st.sampled_from(["train", "test"]))
def test_any_key_resets_inside_split(reset_fns, seed, split):
    e, reset = reset_fns[split]
    s = reset(jax.random.PRNGKey(seed))
    lay = e.config.layout
    rects = lay.rects(split)

    def rect_of(p):
        hits = [
            i
            for i, r in enumerate(rects)
            if r.x_min <= p[0] <= r.x_max and r.y_min <= p[1] <= r.y_max
        ]
        assert len(hits) == 1, (p, hits)
        return hits[0]

    start, goal = np.asarray(s.info["start"]), np.asarray(s.info["goal"])
    assert rect_of(start) != rect_of(goal)
    assert lay.clearance(np.stack([start[:2], goal[:2]])).min() >= e.config.start_clearance_m
    assert np.all(np.isfinite(s.obs["depth"]))
