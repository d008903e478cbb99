"""The greedy and oracle baselines: action choice, pure pursuit, and short rollouts."""

import types

import jax
import jax.numpy as jp
import numpy as np
import pytest

from uav_rl import baselines, evaluation

BATCH = 4  # as in test_evaluation.py: the greedy rollout compiles once for the session


def test_greedy_action_choice(test_env):
    act = baselines.greedy_policy(test_env)
    key = jax.random.key(0)

    def decode(heading):
        state = types.SimpleNamespace(obs={"heading": jp.float32(heading)})  # all act reads
        return tuple(float(x) for x in test_env.decode_action(act(state, key)))

    assert decode(0.0) == (2.0, 0.0)
    assert decode(0.2) == pytest.approx((2.0, np.pi / 4))  # aligned enough: fly, turn left
    assert decode(-0.5) == pytest.approx((1.0, -np.pi / 2))
    assert decode(2.5) == pytest.approx((0.0, np.pi / 2))  # turn in place


def test_pursuit_target_on_an_l_shaped_path():
    wp = jp.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [4.0, 4.0]])  # padded with the goal
    target, left = baselines.pursuit_target(wp, jp.array([1.0, 0.3]), 1.0)
    np.testing.assert_allclose(target, [2.0, 0.0], atol=1e-6)
    assert float(left) == pytest.approx(7.0)
    target, _ = baselines.pursuit_target(wp, jp.array([3.5, 0.0]), 1.0)
    np.testing.assert_allclose(target, [4.0, 0.5], atol=1e-6)  # wraps round the corner
    target, left = baselines.pursuit_target(wp, jp.array([4.0, 3.8]), 1.0)
    np.testing.assert_allclose(target, [4.0, 4.0], atol=1e-6)  # clamped at the goal
    assert float(left) == pytest.approx(0.2, abs=1e-6)


def test_greedy_flies_straight_at_the_goal(test_env):
    act = baselines.greedy_policy(test_env)
    eps = evaluation.run_episodes(test_env, act, jax.random.key(3), 4, True, batch_size=BATCH)
    for i in range(4):
        end = eps["length"][i]
        xy = eps["xy"][i, : end + 1]
        start, goal = eps["start"][i, :2], eps["goal"][i, :2]
        progress = np.linalg.norm(goal - start) - np.linalg.norm(goal - xy[-1])
        assert progress >= 0.9 * eps["path_length"][i] - 0.5  # nearly all of it towards the goal
        line = (goal - start) / np.linalg.norm(goal - start)
        off = np.abs((xy[:, 0] - start[0]) * line[1] - (xy[:, 1] - start[1]) * line[0])
        # on the straight line, blind to the obstacles on it; the initial turn at 1 m/s and
        # pi/2 rad/s has a 0.64 m radius, which bounds how far off the line it can swing
        assert off.max() < 1.0
    assert not eps["goal_reached"].any()  # every straight test-split line is blocked


def test_oracle_reaches_test_goals_without_touching(test_env):
    act, plan = baselines.oracle_policy(test_env)
    eps = evaluation.run_episodes(
        test_env, act, jax.random.key(5), 4, True, act_params=plan, batch_size=BATCH
    )
    assert eps["goal_reached"].all(), eps
    clearance = test_env.config.world.layout.clearance(eps["xy"])
    assert clearance[eps["valid"]].min() > test_env.config.quad_radius_m
