"""`sgd_unroll`: k minibatch updates per loop iteration are the same updates in the same order,
so an iteration's params and metrics do not depend on it (with a remainder: 60+ valid steps in
minibatches of 16 leave num_mb = 3 or more, not a multiple of 2 or 4 in every iteration)."""

import jax
import numpy as np
import pytest

from uav_rl.ppo import train as T

from .conftest import FAKE_L, FakeAutoResetEnv, fake_config


@pytest.mark.parametrize("unroll", [2])
def test_unroll_changes_nothing(fake_complete, unroll):
    cfg = fake_complete.config.replace(sgd_unroll=unroll)
    trainer = T.make_trainer(cfg, FakeAutoResetEnv(FAKE_L))
    ts_ref = ts = fake_complete.init(jax.random.PRNGKey(1))
    step = jax.jit(trainer.iteration)
    for _ in range(2):
        ts_ref, m_ref = fake_complete.iteration(ts_ref)
        ts, m = step(ts)
        for a, b in zip(jax.tree.leaves(ts_ref.params), jax.tree.leaves(ts.params), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
        for k in ("total_loss", "kl", "entropy"):
            np.testing.assert_allclose(m_ref[k], m[k], rtol=1e-5, atol=1e-6)
    # the params did move: the test compares trained params, not the initial ones
    init = fake_complete.init(jax.random.PRNGKey(1))
    moved = jax.tree.leaves(jax.tree.map(lambda a, b: np.abs(a - b).max(), ts.params, init.params))
    assert max(moved) > 1e-4


def test_unroll_is_validated():
    with pytest.raises(ValueError, match="sgd_unroll"):
        fake_config().replace(sgd_unroll=0)
