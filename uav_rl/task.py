"""The navigation task: start/goal sampling, observation terms, reward (eq. 1) and termination."""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jp

if TYPE_CHECKING:
    from uav_rl.config import EnvConfig

OUTCOMES = {
    "goal": "goal_reached",
    "collision": "collision",
    "timeout": "truncated",
    "nonfinite": "nonfinite",
}
"""How an episode ends, defined once: report name (the trainer's `<name>_rate` metrics and
`Transition` fields, evaluation's episode arrays and summaries, the adapters) -> the env's
`info` flag (float32 0/1 on the step that ends the episode). Exactly one holds at an end."""


def sample_start_goal(key: jax.Array, rects: jax.Array, altitude_m: float):
    """Start (3,) and goal (3,) drawn uniformly from two different rectangles of `rects` (K, 4),
    each rectangle (x_min, x_max, y_min, y_max), both at the flight altitude."""
    k_pair, k_offset, k_start, k_goal = jax.random.split(key, 4)
    num = rects.shape[0]
    i = jax.random.randint(k_pair, (), 0, num)
    j = (i + jax.random.randint(k_offset, (), 1, num)) % num  # uniform over the other K - 1

    def point(k, r):
        u = jax.random.uniform(k, (2,))
        xy = jp.array([r[0], r[2]]) + u * jp.array([r[1] - r[0], r[3] - r[2]])
        return jp.array([xy[0], xy[1], altitude_m])

    return point(k_start, rects[i]), point(k_goal, rects[j])


def wrap_angle(a: jax.Array) -> jax.Array:
    """Wrap to (-pi, pi]."""
    w = jp.arctan2(jp.sin(a), jp.cos(a))
    return jp.where(w <= -jp.pi, w + 2 * jp.pi, w)


def heading_error(pos: jax.Array, yaw: jax.Array, goal: jax.Array) -> jax.Array:
    """Signed angle () from the quad's heading to the goal direction: bearing - yaw."""
    delta = goal[:2] - pos[:2]
    return wrap_angle(jp.arctan2(delta[1], delta[0]) - yaw)


def reward(
    cfg: EnvConfig,
    prev_distance: jax.Array,
    distance: jax.Array,
    goal_reached: jax.Array,
    failed: jax.Array,
) -> jax.Array:
    """Equation (1) as the paper's text means it: a positive reward for each step *closer*,
    r = 20 (d_{t-1} - d_t) + 2000 [goal] - 1000 [collision] - 1. (The printed equation reads
    d_t - d_{t-1}, which would pay the quad for flying away; the text says otherwise.)"""
    return (
        cfg.progress_reward_scale * (prev_distance - distance)
        + cfg.goal_reward * goal_reached
        + cfg.collision_reward * failed
        + cfg.step_reward
    )


def out_of_arena(cfg: EnvConfig, pos: jax.Array) -> jax.Array:
    """True () once the quad's centre leaves the arena's square (counts as a collision)."""
    return jp.any(jp.abs(pos[:2]) > cfg.half_extent_m)
