"""The SGD loop's flat params and moments (`train.ravel_moments`): the same optimizer state as the
trees hold, and Adam on the flat vector is Adam on the trees (with and without global-norm
clipping), step by step."""

import jax
import jax.numpy as jp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree

from uav_rl.ppo import config as C
from uav_rl.ppo import learning
from uav_rl.ppo import networks as nets
from uav_rl.ppo import train as T


@pytest.fixture(scope="module")
def params():
    return nets.make_networks(15, (8, 6)).init(jax.random.PRNGKey(0), 110)


@pytest.mark.parametrize("preset", ["paper", "fast"])  # fast: clip_by_global_norm(0.5) first
def test_flat_adam_is_tree_adam(params, preset):
    opt = T.make_optimizer(C.PRESET_FNS[preset]().ppo)
    tree_state = opt.init(params)
    flat_state, unravel_opt = learning.ravel_moments(tree_state, params)
    flat, unravel = ravel_pytree(params)
    # the flat state is what the optimizer initialises for the raveled params
    ref = opt.init(flat)
    assert jax.tree.structure(flat_state) == jax.tree.structure(ref)
    for a, b in zip(jax.tree.leaves(flat_state), jax.tree.leaves(ref), strict=True):
        assert a.shape == b.shape
    tree = params
    for i in range(4):
        # gradients of different scales per layer, large enough that clipping acts
        grads = jax.tree.map(
            lambda x, i=i: jax.random.normal(jax.random.PRNGKey(i + x.size), x.shape) * (i + 1),
            tree,
        )
        up, tree_state = opt.update(grads, tree_state, tree)
        tree = jax.tree.map(jp.add, tree, up)
        up_flat, flat_state = opt.update(ravel_pytree(grads)[0], flat_state, flat)
        flat = flat + up_flat
    for a, b in zip(jax.tree.leaves(tree), jax.tree.leaves(unravel(flat)), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)
    back = unravel_opt(flat_state)
    assert jax.tree.structure(back) == jax.tree.structure(tree_state)
    for a, b in zip(jax.tree.leaves(back), jax.tree.leaves(tree_state), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)
    # and the params moved: the comparison is of trained values
    moved = max(
        float(np.abs(a - b).max())
        for a, b in zip(*map(jax.tree.leaves, (tree, params)), strict=True)
    )
    assert moved > 1e-4


def test_ravel_moments_round_trip(params):
    state = T.make_optimizer(C.paper().ppo).init(params)
    state = jax.tree.map(lambda x: x + 1.0, state)  # nonzero moments, count 1
    flat, unravel = learning.ravel_moments(state, params)
    assert sum(x.ndim == 1 for x in jax.tree.leaves(flat)) == 2  # mu and nu, one vector each
    back = unravel(flat)
    assert jax.tree.structure(back) == jax.tree.structure(state)
    for a, b in zip(jax.tree.leaves(back), jax.tree.leaves(state), strict=True):
        np.testing.assert_array_equal(a, b)
