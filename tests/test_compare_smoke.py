"""experiments/compare_trainers.py's shared parts: the stopping rule as the trainers apply it, the
flat Gymnasium observation the torch peers see (= the JAX trainers' input), and the host policy
wrapper that plays torch policies inside the JAX evaluation. No peer library is needed."""

import os
import sys
from typing import NamedTuple

import jax
import jax.numpy as jp
import numpy as np
import pytest

pytest.importorskip("gymnasium")
sys.path.insert(0, os.path.join(os.path.dirname(__file__), os.pardir, "experiments"))

import compare_trainers as ct  # noqa: E402

import uav_rl  # noqa: E402
from uav_rl.ppo import networks  # noqa: E402


def test_stop_rule_streak_and_budget():
    p = ct.Progress(threshold=0.8, patience=3, budget_s=1e9, log=lambda _: None)
    rates = [(0.9, 10), (None, 0), (0.85, 7), (0.7, 9), (0.9, 5), (float("nan"), 0), (0.81, 3)]
    stops = [p.record(100 * (i + 1), r, e) for i, (r, e) in enumerate(rates)]
    assert stops[:6] == [None] * 6  # no episodes neither count nor break; 0.7 resets
    assert stops[6] is None and p.streak == 2
    assert p.record(800, 0.95, None) == "goal_rate"  # unknown episode count, rate over some
    s = p.summary()
    assert s["stopped_by"] == "goal_rate" and s["iterations"] == 8 and s["env_steps"] == 800
    assert s["last_goal_rate"] == 0.95 and s["max_goal_rate"] == 0.95
    assert [h["goal_rate"] for h in s["history"]][:3] == [0.9, None, 0.85]
    q = ct.Progress(threshold=0.8, patience=5, budget_s=0.0, log=lambda _: None)
    assert q.record(10, 0.1, 1) == "budget"


def test_flat_gym_obs_is_the_trainers_input():
    env = ct.make_flat_gym_env("test")
    obs, _ = env.reset(seed=3)
    assert obs in env.observation_space and obs.shape == (9 * 12 + 2,)
    jax_env = env.unwrapped.jax_env
    state = jax.jit(jax_env.reset)(jax.random.PRNGKey(3))
    expect = networks.flatten_obs(state.obs, 2 * jax_env.config.half_extent_m)
    np.testing.assert_allclose(obs, np.asarray(expect), atol=1e-6)


class _State(NamedTuple):
    obs: dict


def test_host_act_fn_argmax_and_sampling():
    env = uav_rl.make_env(max_episode_steps=4)
    n, a = 4000, env.num_actions
    w = np.random.default_rng(0).normal(size=(9 * 12 + 2, a)).astype(np.float32)
    logits_fn = lambda x: x @ w
    keys = jax.random.split(jax.random.PRNGKey(0), n)
    depth = jax.random.uniform(jax.random.PRNGKey(1), (n, 9, 12))
    obs = {"depth": depth, "heading": jp.zeros(n), "distance": jp.full(n, 15.0)}
    x = np.asarray(networks.flatten_obs(obs, 30.0))

    greedy = jax.jit(jax.vmap(ct.host_act_fn(logits_fn, env, True)))(_State(obs), keys)
    np.testing.assert_array_equal(greedy, np.argmax(x @ w, -1))
    # One fixed observation: the sampled actions follow its softmax.
    one = jax.tree.map(lambda v: jp.broadcast_to(v[:1], v.shape), obs)
    sampled = jax.jit(jax.vmap(ct.host_act_fn(logits_fn, env, False)))(_State(one), keys)
    logits = x[0] @ w
    p = np.exp(logits - logits.max())
    p /= p.sum()
    freq = np.bincount(np.asarray(sampled), minlength=a) / n
    assert np.abs(freq - p).max() < 0.03
