"""`networks.Twin`: the policy and value MLPs stacked for SGD compute the same outputs, and an
iteration's SGD on stacked params ends where the one on the two networks apart ends (Adam, KL
penalty, global-norm clipping), since the value output's zero padding gets zero gradients."""

import jax
import numpy as np
import pytest

from uav_rl.ppo import networks as nets
from uav_rl.ppo import train as T

from .conftest import FAKE_L, FakeAutoResetEnv, fake_config, fast_fake_config


def test_stacked_forward_and_round_trip():
    networks = nets.make_networks(15, (16, 8))
    params = networks.init(jax.random.key(0), 110)
    twin = nets.Twin.of(networks)
    stacked = twin.stack(params)
    assert stacked["kernel"][2].shape == (2, 8, 15)  # value output padded to the logits' width
    x = jax.random.normal(jax.random.key(1), (3, 7, 110))
    np.testing.assert_allclose(twin.logits(stacked, x), networks.logits(params, x), atol=1e-6)
    np.testing.assert_allclose(twin.value(stacked, x), networks.value(params, x), atol=1e-6)
    back = twin.unstack(stacked, params)
    assert jax.tree.structure(back) == jax.tree.structure(params)
    for a, b in zip(jax.tree.leaves(back), jax.tree.leaves(params), strict=True):
        np.testing.assert_array_equal(a, b)
    assert nets.Twin.of(nets.Networks(networks.policy, nets.MLP((16,), 1, 0.01))) is None


@pytest.mark.parametrize("make_config", [fake_config, fast_fake_config], ids=["paper", "fast"])
def test_iteration_equals_the_untwinned_one(make_config, monkeypatch):
    cfg = make_config()
    env = FakeAutoResetEnv(FAKE_L)
    twinned = T.make_trainer(cfg, env)
    monkeypatch.setattr(nets.Twin, "of", staticmethod(lambda networks: None))
    apart = T.make_trainer(cfg, env)
    a = b = jax.jit(twinned.init)(jax.random.PRNGKey(2))
    step_a, step_b = jax.jit(twinned.iteration), jax.jit(apart.iteration)
    for _ in range(2):
        (a, ma), (b, mb) = step_a(a), step_b(b)
        for x, y in zip(
            jax.tree.leaves((a.params, a.opt_state)),
            jax.tree.leaves((b.params, b.opt_state)),
            strict=True,
        ):
            np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(ma["total_loss"], mb["total_loss"], rtol=1e-5, atol=1e-6)
    assert jax.tree.structure(a.opt_state) == jax.tree.structure(b.opt_state)
