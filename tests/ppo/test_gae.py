"""GAE as a reverse scan vs a plain NumPy loop."""

import numpy as np
import pytest

from uav_rl.ppo.gae import compute_gae


def gae_loop(rewards, values, next_values, dones, gamma, lam):
    T, B = rewards.shape
    adv = np.zeros((T, B))
    for b in range(B):
        acc = 0.0
        for t in reversed(range(T)):
            delta = rewards[t, b] + gamma * next_values[t, b] - values[t, b]
            acc = delta + gamma * lam * (1.0 - dones[t, b]) * acc
            adv[t, b] = acc
    return adv, adv + values


@pytest.mark.parametrize(("gamma", "lam"), [(0.99, 1.0), (0.9, 0.95), (1.0, 0.0)])
def test_matches_numpy_loop(gamma, lam):
    rng = np.random.default_rng(0)
    T, B = 37, 5
    rewards = rng.normal(size=(T, B)).astype(np.float32)
    values = rng.normal(size=(T, B)).astype(np.float32)
    dones = (rng.random((T, B)) < 0.15).astype(np.float32)
    # Within an episode the target bootstraps from the next row's value; at a done, from 0
    # (terminal) or a truncation value; after the last row, from a bootstrap value.
    next_values = np.concatenate([values[1:], rng.normal(size=(1, B))]).astype(np.float32)
    trunc = rng.normal(size=(T, B)).astype(np.float32) * (rng.random((T, B)) < 0.5)
    next_values = np.where(dones > 0, trunc, next_values).astype(np.float32)
    adv, targets = compute_gae(rewards, values, next_values, dones, gamma, lam)
    ref_adv, ref_targets = gae_loop(rewards, values, next_values, dones, gamma, lam)
    np.testing.assert_allclose(adv, ref_adv, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(targets, ref_targets, rtol=1e-5, atol=1e-5)


def test_lambda_one_is_discounted_return_minus_value():
    rewards = np.array([[1.0], [2.0], [3.0]], np.float32)
    values = np.array([[0.5], [0.25], [0.125]], np.float32)
    dones = np.array([[0.0], [0.0], [1.0]], np.float32)
    next_values = np.array([[0.25], [0.125], [0.0]], np.float32)
    adv, targets = compute_gae(rewards, values, next_values, dones, 0.9, 1.0)
    returns = np.array([1 + 0.9 * 2 + 0.81 * 3, 2 + 0.9 * 3, 3.0])
    np.testing.assert_allclose(targets[:, 0], returns, rtol=1e-6)
    np.testing.assert_allclose(adv[:, 0], returns - values[:, 0], rtol=1e-6)
