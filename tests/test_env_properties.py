"""Property-based checks of the env (hypothesis): any action sequence keeps observations finite
and in range and rewards finite, and every episode it starts (auto-reset included) starts and
ends in the split's rectangles; any reset key puts start and goal in two different rectangles
of its split, none of the other split's, at the flight altitude, clear of every obstacle."""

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
            return s, (
                s.obs,
                s.reward,
                s.done,
                s.info["final_obs"],
                s.info["start"],
                s.info["goal"],
            )

        return jax.lax.scan(body, wrapped.reset(key), actions)[1]

    return run


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), actions=st.lists(st.integers(0, 14), min_size=T, max_size=T))
def test_any_actions_keep_obs_in_range(env, run_actions, seed, actions):
    obs, reward, done, final_obs, start, goal = jax.tree.map(
        np.asarray, run_actions(jax.random.PRNGKey(seed), jp.asarray(actions, jp.int32))
    )
    assert np.all(np.isfinite(reward))
    assert set(np.unique(done)) <= {0.0, 1.0}
    for o in (obs, final_obs):
        assert np.all((o["depth"] >= 0) & (o["depth"] <= 1))
        assert np.all((o["heading"] > -np.pi) & (o["heading"] <= np.pi))
        assert np.all(np.isfinite(o["distance"]) & (o["distance"] >= 0))
    check_start_goal(env, "train", start, goal)  # the auto-reset's episodes too


def check_start_goal(env, split, start, goal):
    """start, goal (..., 3): each in exactly one rectangle of `split` and none of the other
    split's, the two in different ones, at the flight altitude, clear of every obstacle."""
    cfg, lay = env.config, env.config.world.layout
    other = {"train": "test", "test": "train"}[split]

    def inside(p, rects):
        """(..., K) bool: which of the K rectangles holds each point."""
        r = np.array([x.as_array() for x in rects])  # (K, 4) x_min, x_max, y_min, y_max
        x, y = p[..., 0, None], p[..., 1, None]
        return (r[:, 0] <= x) & (x <= r[:, 1]) & (r[:, 2] <= y) & (y <= r[:, 3])

    for p in (start, goal):
        assert np.all(inside(p, lay.rects(split)).sum(-1) == 1), p
        assert not inside(p, lay.rects(other)).any(), p
        assert np.allclose(p[..., 2], cfg.flight_altitude_m)
        assert lay.clearance(p[..., :2]).min() >= cfg.start_clearance_m
    a = inside(start, lay.rects(split)).argmax(-1)
    b = inside(goal, lay.rects(split)).argmax(-1)
    assert np.all(a != b)


@pytest.fixture(scope="module")
def reset_fns(env, test_env):
    return {e.config.split: (e, jax.jit(e.reset)) for e in (env, test_env)}


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), split=st.sampled_from(["train", "test"]))
def test_any_key_resets_inside_split(reset_fns, seed, split):
    e, reset = reset_fns[split]
    s = reset(jax.random.PRNGKey(seed))
    check_start_goal(e, split, np.asarray(s.info["start"]), np.asarray(s.info["goal"]))
    assert np.all(np.isfinite(s.obs["depth"]))
