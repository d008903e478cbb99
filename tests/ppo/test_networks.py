"""Networks: separate policy/value MLPs, RLlib's normc init, observation flattening."""

import jax
import jax.numpy as jp
import numpy as np

from uav_rl.ppo import networks as nets


def test_shapes_and_separate_params():
    networks = nets.make_networks(15, (256, 256))
    params = networks.init(jax.random.PRNGKey(0), 110)
    assert set(params) == {"policy", "value"}
    x = jp.ones((7, 110))
    assert networks.logits(params, x).shape == (7, 15)
    assert networks.value(params, x).shape == (7,)
    # no shared layers: the value does not depend on the policy's params
    g = jax.grad(lambda p: jp.sum(networks.value(p, x)))(params)
    assert all(float(jp.abs(v).max()) == 0.0 for v in jax.tree.leaves(g["policy"]))
    shapes = jax.tree.map(jp.shape, params["policy"])
    assert shapes["Dense_0"]["kernel"] == (110, 256) and shapes["Dense_2"]["kernel"] == (256, 15)


def test_normc_columns():
    w = nets.normc(0.01)(jax.random.PRNGKey(1), (256, 15))
    np.testing.assert_allclose(np.linalg.norm(w, axis=0), 0.01, rtol=1e-5)
    # near-uniform initial policy, as RLlib's logits layer
    networks = nets.make_networks(15)
    params = networks.init(jax.random.PRNGKey(2), 110)
    logits = networks.logits(params, jax.random.uniform(jax.random.PRNGKey(3), (32, 110)))
    assert float(jp.max(jp.abs(logits))) < 0.1


def test_flatten_obs_batched():
    obs = {
        "depth": jp.arange(2 * 9 * 12, dtype=jp.float32).reshape(2, 9, 12) / 216,
        "heading": jp.array([0.5, -1.0]),
        "distance": jp.array([30.0, 15.0]),
    }
    x = nets.flatten_obs(obs, 30.0)
    assert x.shape == (2, 110)
    np.testing.assert_allclose(x[:, :108], obs["depth"].reshape(2, 108))
    np.testing.assert_allclose(x[:, 108], [0.5, -1.0])
    np.testing.assert_allclose(x[:, 109], [1.0, 0.5])
    single = nets.flatten_obs(jax.tree.map(lambda a: a[1], obs), 30.0)
    np.testing.assert_allclose(single, x[1])


def test_pick_is_take_along_axis_with_a_one_hot_gradient():
    x = jax.random.normal(jax.random.PRNGKey(0), (6, 15))
    a = jax.random.randint(jax.random.PRNGKey(1), (6,), 0, 15)
    np.testing.assert_array_equal(nets.pick(x, a), jp.take_along_axis(x, a[:, None], axis=-1)[:, 0])
    grad = jax.grad(lambda x: jp.sum(nets.pick(x, a)))(x)
    np.testing.assert_array_equal(grad, jax.nn.one_hot(a, 15))
