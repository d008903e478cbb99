"""run_episodes (freezing, exact counts, batching), Wilson intervals, SPL and summaries."""

import math

import jax
import numpy as np
import pytest

from uav_rl import baselines, evaluation

BATCH = 4  # every rollout in the suite uses this batch, so each policy compiles once


@pytest.fixture(scope="module")
def greedy_runs(test_env):
    act = baselines.greedy_policy(test_env)
    key = jax.random.key(3)
    six = evaluation.run_episodes(test_env, act, key, 6, True, batch_size=BATCH)
    four = evaluation.run_episodes(test_env, act, key, 4, True, batch_size=BATCH)
    return six, four


def test_wilson_matches_hand_computed_values():
    # p = 0.81, n = 100 (the paper's test), by hand: (0.829208 -+ 0.079254) / 1.038416.
    lo, hi = evaluation.wilson_interval(81, 100)
    z = 1.96
    p, n = 0.81, 100
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    assert lo == pytest.approx((p + z * z / (2 * n) - half) / (1 + z * z / n), abs=1e-12)
    assert (lo, hi) == pytest.approx((0.7222, 0.8749), abs=1e-4)
    assert evaluation.wilson_interval(0, 10) == pytest.approx((0.0, 0.2775), abs=1e-4)
    assert evaluation.wilson_interval(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)
    lo, hi = evaluation.wilson_interval(500, 1000)
    assert (lo + hi) / 2 == pytest.approx(0.5) and hi - lo == pytest.approx(0.0619, abs=1e-4)


def test_spl_on_toy_numbers():
    success = np.array([1, 1, 0, 1])
    shortest = np.array([10.0, 10.0, 10.0, 10.0])
    flown = np.array([10.0, 20.0, 10.0, 8.0])  # the last flew less than l (goal radius): caps at 1
    assert evaluation.spl(success, shortest, flown) == pytest.approx((1 + 0.5 + 0 + 1) / 4)
    assert evaluation.spl(np.zeros(3), np.ones(3), np.ones(3)) == 0.0


def test_outcomes_come_from_the_task():
    from uav_rl import task

    assert list(evaluation.OUTCOME_KEYS.values()) == list(task.OUTCOMES.values())
    assert list(evaluation.OUTCOME_KEYS) == ["goal_reached", "collision", "timeout", "nonfinite"]


def test_summarize_rates_and_intervals():
    n = 10
    eps = {
        "goal_reached": np.arange(n) < 7,
        "collision": (np.arange(n) >= 7) & (np.arange(n) < 9),
        "timeout": np.arange(n) == 9,
        "nonfinite": np.zeros(n, bool),
        "length": np.full(n, 100),
        "path_length": np.full(n, 20.0),
        "return": np.zeros(n),
    }
    s = evaluation.summarize(eps, shortest_path=np.full(n, 10.0))
    assert s["num_episodes"] == n
    assert (s["goal_rate"], s["collision_rate"], s["timeout_rate"]) == pytest.approx(
        (0.7, 0.2, 0.1)
    )
    assert s["goal_rate_ci95"] == pytest.approx(evaluation.wilson_interval(7, n))
    assert s["spl"] == pytest.approx(0.35)
    assert s["mean_episode_length"] == 100 and s["mean_path_length"] == 20.0
    assert "spl" not in evaluation.summarize(eps)


def test_counts_episodes_exactly_across_batches(greedy_runs):
    six, four = greedy_runs
    for k, v in six.items():
        assert len(v) == 6, k
    assert len(np.unique(six["start"], axis=0)) == 6  # padding repeats never leak out
    # episode i depends on (key, i) only, not on how many episodes or how they are batched
    for k in four:
        np.testing.assert_array_equal(six[k][:4], four[k], err_msg=k)


def test_each_episode_has_one_outcome(greedy_runs):
    six, _ = greedy_runs
    outcomes = np.stack([six[k] for k in evaluation.OUTCOME_KEYS])
    np.testing.assert_array_equal(outcomes.sum(0), 1)
    assert np.all((six["length"] >= 1) & (six["length"] <= 400))


def test_freezes_after_done(greedy_runs):
    six, _ = greedy_runs
    xy, valid, length = six["xy"], six["valid"], six["length"]
    assert xy.shape == (6, 401, 2) and valid.shape == (6, 401)
    np.testing.assert_array_equal(valid.sum(1), length + 1)
    for i in range(6):
        end = length[i]
        np.testing.assert_array_equal(xy[i, end:], np.broadcast_to(xy[i, end], xy[i, end:].shape))
        assert np.any(xy[i, end] != xy[i, end - 1])  # it still moved on its last step
        flown = np.linalg.norm(np.diff(xy[i, : end + 1], axis=0), axis=-1).sum()
        assert six["path_length"][i] == pytest.approx(flown, rel=1e-4, abs=1e-4)
    np.testing.assert_allclose(xy[:, 0], six["start"][:, :2], atol=1e-6)


def test_one_compile_serves_every_policy_mode_and_env_instance(test_env):
    """Two networks' params, both modes and a second env of the same config share one compiled
    rollout, which `warm_up` compiles without flying; each mode's episodes equal those of a
    rollout compiled for that mode alone."""
    from uav_rl import env as env_lib
    from uav_rl.ppo import networks as nets
    from uav_rl.ppo.config import PPOConfig
    from uav_rl.runs import policies

    ppo = PPOConfig(hidden_sizes=(16,))
    networks = nets.make_networks(test_env.num_actions, ppo.hidden_sizes)
    params = [networks.init(jax.random.key(i), test_env.config.obs_size) for i in (0, 1)]
    act = policies.act_fn(networks, ppo)
    key = jax.random.key(5)
    same_config = env_lib.Env(test_env.config)
    assert same_config == test_env and hash(same_config) == hash(test_env)
    before = evaluation._rollout._cache_size()
    # the warm-up compiles what the runs below run (they compile nothing more), and hands over
    # their episodes before its compile
    seen = []
    warm = evaluation.warm_up(
        test_env,
        act,
        key,
        3,
        policy_params=policies.act_params(params[0], True),
        batch_size=BATCH,
        on_episodes=lambda eps: seen.append((evaluation._rollout._cache_size(), eps)),
    )
    assert len(seen) == 1 and seen[0][0] == before and seen[0][1] is warm
    assert evaluation._rollout._cache_size() == before + 1
    runs = {
        (i, det): evaluation.run_episodes(
            e, act, key, 3, policy_params=policies.act_params(p, det), batch_size=BATCH
        )
        for i, p in enumerate(params)
        for det, e in ((True, test_env), (False, same_config))
    }
    assert evaluation._rollout._cache_size() == before + 1
    for det in (True, False):  # the mode as a compile-time constant, as before
        alone = evaluation.run_episodes(
            test_env,
            policies.act_fn(networks, ppo, det),
            key,
            3,
            policy_params=params[1],
            batch_size=BATCH,
        )
        for k, v in alone.items():
            np.testing.assert_array_equal(runs[1, det][k], v, err_msg=k)
    for k in ("start", "goal", "world_id"):
        np.testing.assert_array_equal(warm[k], runs[0, True][k], err_msg=k)
    # the two policies fly differently: the shared program did take each one's params
    assert not np.array_equal(runs[0, True]["return"], runs[1, True]["return"])
