"""The stopping rule on synthetic sequences of iteration goal rates."""

import numpy as np
import pytest

from uav_rl.ppo import config as C
from uav_rl.ppo import learning
from uav_rl.ppo import train as T


def run_rule(goal_rates, episodes=None, cfg=None, steps_per_iter=10_000):
    """(stop iteration, reason) applying update_streak and stop_code_for per iteration."""
    cfg = cfg or C.paper()
    episodes = episodes or [100] * len(goal_rates)
    streak = 0
    for i, (g, n) in enumerate(zip(goal_rates, episodes, strict=True), start=1):
        streak = int(learning.update_streak(streak, n, g, cfg.stop_goal_rate))
        code = int(learning.stop_code_for(cfg, i, i * steps_per_iter, streak))
        if code:
            return i, T.STOP_REASONS[code]
    return None, "running"


def test_five_consecutive_above_threshold():
    rates = [0.5, 0.85, 0.9, 0.81, 0.95, 0.7, 0.81, 0.82, 0.83, 0.84, 0.85, 0.5]
    assert run_rule(rates) == (11, "goal_rate")


def test_exactly_threshold_does_not_count():
    assert run_rule([0.8] * 20) == (None, "running")
    assert run_rule([0.8001] * 20) == (5, "goal_rate")


def test_iterations_without_episodes_neither_count_nor_break():
    rates = [0.9, 0.9, np.nan, 0.9, 0.9, 0.9]
    assert run_rule(rates, episodes=[50, 50, 0, 50, 50, 50]) == (6, "goal_rate")


def test_configurable_threshold_and_patience():
    cfg = C.paper().replace(stop_goal_rate=0.5, stop_patience=2)
    assert run_rule([0.6, 0.4, 0.6, 0.6], cfg=cfg) == (4, "goal_rate")
    off = C.paper().replace(stop_patience=0, max_iterations=8)
    assert run_rule([1.0] * 10, cfg=off) == (8, "max_iterations")


@pytest.mark.parametrize(
    ("max_iterations", "max_env_steps", "expected"),
    [(3, None, (3, "max_iterations")), (100, 25_000, (3, "max_env_steps"))],
)
def test_limits(max_iterations, max_env_steps, expected):
    cfg = C.paper().replace(max_iterations=max_iterations, max_env_steps=max_env_steps)
    assert run_rule([0.1] * 10, cfg=cfg) == expected


def test_goal_rule_wins_over_limits_on_the_same_iteration():
    cfg = C.paper().replace(max_iterations=5)
    assert run_rule([0.9] * 5, cfg=cfg) == (5, "goal_rate")
