"""Networks: separate policy/value MLPs, RLlib's normc init, observation flattening; the conv
encoder (shapes, a NumPy reference, its config checks), and the default MLP pinned to the
params and outputs it had before the encoder existed."""

import hashlib

import jax
import jax.numpy as jp
import numpy as np
import pytest

from uav_rl.ppo import networks as nets
from uav_rl.ppo.config import ConfigError, PPOConfig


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


def _digest(params) -> str:
    h = hashlib.sha256()
    for path, leaf in jax.tree_util.tree_leaves_with_path(params):
        h.update(jax.tree_util.keystr(path).encode())
        h.update(np.asarray(leaf).tobytes())
    return h.hexdigest()


def test_the_default_mlp_is_the_one_before_the_conv_encoder():
    """`PPOConfig()`'s networks: the same param tree, the same init (every bit) and the same
    outputs at a fixed key as at commit 520814e, before the encoder option: the shipped policies
    and the pinned fixed-seed runs (tests/test_behaviour.py) depend on it."""
    networks = nets.networks_for(PPOConfig(), 15, (9, 12))
    assert networks == nets.make_networks(15, (256, 256))
    params = networks.init(jax.random.PRNGKey(0), 110)
    shapes = jax.tree.map(jp.shape, params)
    dense = lambda out: {
        "Dense_0": {"bias": (256,), "kernel": (110, 256)},
        "Dense_1": {"bias": (256,), "kernel": (256, 256)},
        "Dense_2": {"bias": (out,), "kernel": (256, out)},
    }
    assert shapes == {"policy": dense(15), "value": dense(1)}
    assert _digest(params) == "db3a3ca8771f7e7cd0c6d79af0a7b00bc6c56423af671d9876d5a11250a855d6"
    x = jax.random.uniform(jax.random.PRNGKey(1), (3, 110))
    before = [
        [0.006346164, -0.007374322, -0.0007581387],
        [0.010595443, -0.006629769, -0.0039739115],
        [0.007551421, -0.008724922, -0.0055498527],
    ]
    np.testing.assert_allclose(networks.logits(params, x)[:, :3], before, rtol=1e-6)
    value = [-0.008182362, -0.0020959442, -0.001277416]
    np.testing.assert_allclose(networks.value(params, x), value, rtol=1e-6)


CNN = PPOConfig(encoder="cnn")  # Nature DQN's layers, the camera preset's


def test_cnn_shapes_and_separate_encoders():
    """64x64: 8/4/3 kernels, 4/2/1 strides take the image to 15x15x32, 6x6x64, 4x4x64; the
    1,024 features and the two scalars feed the hidden layers (shapes only, nothing compiled).
    A small CNN then takes any leading axes, or none, and each head has its own encoder."""
    assert CNN.conv_shapes(64, 64) == ((15, 15, 32), (6, 6, 64), (4, 4, 64))
    networks = nets.networks_for(CNN, 15, (64, 64))
    params = jax.eval_shape(lambda k: networks.init(k, 64 * 64 + 2), jax.random.PRNGKey(0))
    assert set(params) == {"policy", "value"}
    for head, out in (("policy", 15), ("value", 1)):
        assert jax.tree.map(jp.shape, params[head]) == {
            "Conv_0": {"bias": (32,), "kernel": (8, 8, 1, 32)},
            "Conv_1": {"bias": (64,), "kernel": (4, 4, 32, 64)},
            "Conv_2": {"bias": (64,), "kernel": (3, 3, 64, 64)},
            "Dense_0": {"bias": (256,), "kernel": (4 * 4 * 64 + 2, 256)},
            "Dense_1": {"bias": (256,), "kernel": (256, 256)},
            "Dense_2": {"bias": (out,), "kernel": (256, out)},
        }

    small = PPOConfig(encoder="cnn", cnn_channels=(4, 8), cnn_kernels=(4, 3), cnn_strides=(2, 1))
    networks = nets.networks_for(small, 15, (16, 16))
    params = networks.init(jax.random.PRNGKey(0), 16 * 16 + 2)
    x = jax.random.uniform(jax.random.PRNGKey(1), (2, 3, 16 * 16 + 2))
    logits = networks.logits(params, x)
    assert logits.shape == (2, 3, 15) and networks.value(params, x).shape == (2, 3)
    one = networks.logits(params, x[1, 2])
    assert one.shape == (15,)
    np.testing.assert_allclose(one, logits[1, 2], rtol=1e-5, atol=1e-7)
    assert float(jp.max(jp.abs(logits))) < 0.1  # a near-uniform first policy, as the MLP's
    # each head its own encoder: the value does not depend on the policy's params
    g = jax.grad(lambda p: jp.sum(networks.value(p, x)))(params)
    assert all(float(jp.abs(v).max()) == 0.0 for v in jax.tree.leaves(g["policy"]))
    assert float(jp.abs(g["value"]["Conv_0"]["kernel"]).max()) > 0


def _numpy_conv_mlp(params, x, conv: nets.Conv, hidden: int):
    """ConvMLP's forward pass in NumPy, for one flat observation x (D,)."""
    rows, cols = conv.image_shape
    y = x[: rows * cols].reshape(rows, cols, 1)
    for i, (k, s) in enumerate(zip(conv.kernels, conv.strides, strict=True)):
        w, b = params[f"Conv_{i}"]["kernel"], params[f"Conv_{i}"]["bias"]  # (k, k, cin, cout)
        h, v = (y.shape[0] - k) // s + 1, (y.shape[1] - k) // s + 1
        out = np.zeros((h, v, w.shape[-1]), np.float64)
        for r in range(h):
            for c in range(v):
                patch = y[r * s : r * s + k, c * s : c * s + k, :]  # (k, k, cin)
                out[r, c] = np.tensordot(patch, w, axes=3) + b
        y = np.maximum(out, 0.0)
    z = np.concatenate([y.ravel(), x[rows * cols :]])
    for i in range(hidden):
        z = np.tanh(z @ params[f"Dense_{i}"]["kernel"] + params[f"Dense_{i}"]["bias"])
    return z @ params[f"Dense_{hidden}"]["kernel"] + params[f"Dense_{hidden}"]["bias"]


def test_cnn_equals_a_numpy_reference():
    """The conv encoder reads the first H*W features as the image row-major (as `flatten_obs`
    lays it out), convolves with VALID padding and ReLU, flattens rows, columns, channels and
    appends the scalar features: a 6x5 image, 2 layers, against a plain NumPy loop."""
    ppo = PPOConfig(
        encoder="cnn", cnn_channels=(2, 3), cnn_kernels=(3, 2), cnn_strides=(2, 1),
        hidden_sizes=(4,),
    )  # fmt: skip
    assert ppo.conv_shapes(6, 5) == ((2, 2, 2), (1, 1, 3))
    networks = nets.networks_for(ppo, 15, (6, 5))
    obs_size = 6 * 5 + 2 + 15  # with the previous action
    params = networks.init(jax.random.PRNGKey(0), obs_size)
    # O(1) params, so that every unit is active somewhere and the output is far from zero
    rng = np.random.default_rng(0)
    params = jax.tree.map(lambda a: rng.normal(0, 0.7, a.shape).astype(np.float32), params)
    x = rng.uniform(0, 1, (4, obs_size)).astype(np.float32)
    got = np.asarray(networks.logits(params, x))
    conv = nets.Conv((6, 5), ppo.cnn_channels, ppo.cnn_kernels, ppo.cnn_strides)
    np_params = jax.tree.map(lambda a: np.asarray(a, np.float64), params["policy"])
    want = np.stack([_numpy_conv_mlp(np_params, xi.astype(np.float64), conv, 1) for xi in x])
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)
    assert np.abs(want).max() > 0.1


def test_networks_for_refuses_what_the_cnn_cannot_read():
    with pytest.raises(ValueError, match="needs the depth image's shape"):
        nets.networks_for(CNN, 15)
    # the paper's 9x12: 8x8 stride 4 leaves 1x2, less than the second layer's 4x4 kernel
    with pytest.raises(ConfigError, match=r"cnn_kernels .*9x12 depth image is 1x2 pixels at la"):
        nets.networks_for(CNN, 15, (9, 12))
    with pytest.raises(ConfigError, match=r"is 4x4 pixels at layer 2 of 2"):
        PPOConfig(
            encoder="cnn", cnn_channels=(8, 8), cnn_kernels=(4, 5), cnn_strides=(4, 1)
        ).check_image(16, 16)
    PPOConfig().check_image(1, 1)  # the mlp reads any image


def _qr_operands(jaxpr, out):
    """The operand shapes of every `qr` in `jaxpr` and the jaxprs inside it."""
    for eqn in jaxpr.eqns:
        if eqn.primitive.name == "qr":
            out.append(eqn.invars[0].aval.shape)
        for param in eqn.params.values():
            for sub in param if isinstance(param, list | tuple) else [param]:
                inner = getattr(sub, "jaxpr", sub)
                if hasattr(inner, "eqns"):
                    _qr_operands(inner, out)
    return out


@pytest.mark.parametrize(
    "over", [dict(memory="gru"), dict(encoder="cnn", cnn_channels=(4, 4, 4), hidden_sizes=(8,))]
)
def test_vmapped_seeds_draw_their_orthogonal_inits_one_at_a_time(over):
    """Under vmap over seeds, no QR is batched (jaxlib's batched CPU QR waits on XLA's thread
    pool from inside it: two at once hung a 2-core machine), and each seed's params are the
    ones its key draws alone (to float32 rounding: normc's column norms fuse differently)."""
    image = (64, 64) if over.get("encoder") == "cnn" else None
    n = nets.networks_for(PPOConfig(**over), 15, image)
    obs = (64 * 64 if image else 108) + 2
    keys = jax.random.split(jax.random.PRNGKey(3), 2)
    init = jax.vmap(lambda k: n.init(k, obs))
    shapes = _qr_operands(jax.make_jaxpr(init)(keys).jaxpr, [])
    assert shapes and all(len(s) == 2 for s in shapes), shapes
    both = jax.jit(init)(keys)
    alone = jax.jit(lambda k: n.init(k, obs))(keys[1])
    jax.tree.map(
        lambda a, b: np.testing.assert_allclose(a[1], b, rtol=1e-6, atol=1e-9), both, alone
    )
