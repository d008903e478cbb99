"""Complete-episode batching on a fake env: the loss sees only whole episodes, at least
train_batch_size steps of them, and an episode cut by the batch boundary is carried whole
into the next batch; truncate_episodes batches are fixed-size."""

from collections import defaultdict

import jax
import jax.numpy as jp
import numpy as np
import pytest

from uav_rl.ppo import learning
from uav_rl.ppo import train as T


def decode(obs):
    """(episode, step, length) int arrays from flat observations (..., D)."""
    return tuple(np.rint(np.asarray(obs[..., i])).astype(int) for i in range(3))


def test_buffer_shape_guarantees_batch(fake_complete):
    cfg, max_len = fake_complete.config, fake_complete.trainer.env.config.max_episode_steps
    c, t_max, r = T.buffer_shape(cfg, max_len)
    assert c == max_len - 1 and r == c + t_max
    assert t_max >= -(-cfg.train_batch_size // cfg.num_envs) + max_len - 1
    assert t_max % cfg.chunk_steps == 0


def test_only_whole_episodes_and_none_lost(fake_complete):
    cfg = fake_complete.config
    rollout = fake_complete.rollout
    ts = fake_complete.init(jax.random.PRNGKey(0))
    seen = defaultdict(list)  # (env, episode) -> [(iteration, step)]
    iterations = 6
    for it in range(iterations):
        r = rollout(ts, jax.random.PRNGKey(100 + it))
        ep, step, length = decode(r.buffer.obs)
        mask = np.asarray(r.mask)
        done = np.asarray(r.buffer.done) > 0
        assert mask.sum() >= cfg.train_batch_size
        assert int(r.env_steps) % cfg.num_envs == 0
        for n in range(cfg.num_envs):
            for e in np.unique(ep[mask[:, n], n]):
                rows = np.flatnonzero(mask[:, n] & (ep[:, n] == e))
                # every step 0..length-1 of the episode, in order, ending on its done step
                np.testing.assert_array_equal(step[rows, n], np.arange(length[rows[0], n]))
                assert np.all(np.diff(rows) == 1) and done[rows[-1], n]
                seen[(n, e)] += [(it, s) for s in step[rows, n]]
        # what the loss does not see is either carry padding or the unfinished tail
        carry_present = np.asarray(r.carry_present)
        ep_c, step_c, _ = decode(r.carry.obs)
        env_ep = np.asarray(r.env_state.info["episode"])
        env_steps_now = np.asarray(r.env_state.info["steps"])
        for n in range(cfg.num_envs):
            rows = np.flatnonzero(carry_present[:, n])
            assert len(rows) == env_steps_now[n]  # all steps of the running episode are kept
            assert np.all(ep_c[rows, n] == env_ep[n])
            np.testing.assert_array_equal(step_c[rows, n], np.arange(len(rows)))
            assert rows.size == 0 or rows[-1] == carry_present.shape[0] - 1  # right-aligned
        ts = ts.replace(env_state=r.env_state, carry=r.carry, carry_present=r.carry_present)
    # every episode that ended was trained on exactly once, whole
    final_ep = np.asarray(ts.env_state.info["episode"])
    for n in range(cfg.num_envs):
        for e in range(final_ep[n]):
            steps = seen[(n, e)]
            assert len({i for i, _ in steps}) == 1
            assert sorted(s for _, s in steps) == list(range(len(steps)))


def test_minibatch_order_takes_valid_steps_first():
    mask = jax.random.uniform(jax.random.PRNGKey(3), (500,)) < 0.3
    order = np.asarray(learning.minibatch_order(mask, jax.random.PRNGKey(4)))
    k = int(mask.sum())
    assert sorted(order[:k]) == list(np.flatnonzero(np.asarray(mask)))
    assert sorted(order) == list(range(500))
    other = np.asarray(learning.minibatch_order(mask, jax.random.PRNGKey(5)))
    assert not np.array_equal(order[:k], other[:k])  # a fresh permutation per key


def test_iteration_metrics(fake_complete):
    cfg = fake_complete.config
    ts = fake_complete.init(jax.random.PRNGKey(1))
    ts, m = fake_complete.iteration(ts)
    m = jax.device_get(m)
    expected = {
        "iteration", "env_steps", "episodes", "mean_return", "goal_rate", "collision_rate",
        "timeout_rate", "mean_episode_length", "policy_loss", "vf_loss", "kl", "kl_coeff",
        "entropy", "batch_steps", "stop_code",
    }  # fmt: skip
    assert expected <= set(m)
    assert m["iteration"] == 1 and m["batch_steps"] >= cfg.train_batch_size
    assert all(np.isfinite(v) for v in m.values())
    # fake env: return == length, goal on even episode indices, collision otherwise
    assert m["mean_return"] == pytest.approx(m["mean_episode_length"])
    assert m["goal_rate"] + m["collision_rate"] == pytest.approx(1.0)
    assert int(ts.iteration) == 1 and int(ts.env_steps) == m["env_steps"]


def test_truncate_episodes_batch_is_fixed(fake_truncate):
    trainer = fake_truncate.trainer
    assert trainer.carry_rows == 0 and trainer.buffer_rows == 8
    ts = fake_truncate.init(jax.random.PRNGKey(0))
    ts, m = fake_truncate.iteration(ts)
    assert int(m["batch_steps"]) == 32 and int(m["iteration_env_steps"]) == 32


def test_train_vmaps_over_seeds_and_stops_by_goal_rate(fake_complete, fake_env_cls):
    # every episode reaches the goal: the goal-rate rule fires after `stop_patience` iterations
    cfg = fake_complete.config.replace(stop_patience=3, max_iterations=6)
    train = T.make_train(cfg, fake_env_cls(20, goal_every=1))
    ts, m = jax.jit(jax.vmap(train))(jax.random.split(jax.random.PRNGKey(0), 2))
    np.testing.assert_array_equal(m["iteration"], [[1, 2, 3, 0, 0, 0]] * 2)
    np.testing.assert_array_equal(ts.stop_code, [1, 1])
    assert T.STOP_REASONS[1] == "goal_rate"
    np.testing.assert_array_equal(ts.iteration, [3, 3])
    # different seeds, different samples
    assert not np.array_equal(m["env_steps"][0], m["env_steps"][1]) or not np.allclose(
        m["policy_loss"][0], m["policy_loss"][1]
    )
    assert jp.all(ts.streak == 3)
