"""Generalised advantage estimation as a reverse `lax.scan` over time."""

from __future__ import annotations

import jax
import jax.numpy as jp


def compute_gae(
    rewards: jax.Array,
    values: jax.Array,
    next_values: jax.Array,
    dones: jax.Array,
    gamma: float,
    lam: float,
) -> tuple[jax.Array, jax.Array]:
    """Advantages and value targets, both [T, B].

    rewards, values, dones: [T, B]; `next_values` [T, B] is the value the step's target
    bootstraps from: V(s_{t+1}) within an episode, 0 at a terminal step, V(final obs) at a
    truncation one chooses to bootstrap. A done step (dones > 0) cuts the recursion:
    A_t = delta_t + gamma lam (1 - done_t) A_{t+1}, delta_t = r_t + gamma next_t - V_t.
    Targets are A + V (the discounted return when lam = 1)."""
    deltas = rewards + gamma * next_values - values
    keep = gamma * lam * (1.0 - dones)

    def step(acc, x):
        delta, k = x
        acc = delta + k * acc
        return acc, acc

    _, adv = jax.lax.scan(step, jp.zeros_like(rewards[0]), (deltas, keep), reverse=True)
    return adv, adv + values
