"""Policy and value networks over the flat observation, and the categorical distribution.

Two encoders (`PPOConfig.encoder`):

- mlp (the default): two separate tanh MLPs over the whole flat observation, RLlib's
  `FullyConnectedNetwork` with `vf_share_layers=False`. Right for the paper's 9x12 image (108
  pixels), where a dense layer over every pixel is small.
- cnn: convolutional layers over the depth image (`ConvMLP`), their features together with the
  scalar observations into the same tanh MLP. For camera-sized images (64x64: 4,096 pixels),
  where a dense first layer would be large and blind to locality.

Policy and value each own their network, encoder included (RLlib's `vf_share_layers=False`,
as the MLP): no value-loss gradient reaches the policy's features, so the value loss's scale
(`vf_loss_coeff`, the returns' size) cannot swamp the policy's gradient in a shared trunk, and
the params keep the default's layout, one network per head. The price is a second encoder's
params and FLOPs.

With memory (`PPOConfig.memory` gru, `RecurrentNetworks`), each network has a GRU cell between
its encoder's hidden layers and its linear output (RLlib's `use_lstm` wrapper, with a GRU), each
its own as the encoders are: the hidden state {"policy", "value"} (..., G) is an input and an
output of every step, zeros at an episode's start.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jp

if TYPE_CHECKING:
    from uav_rl.ppo.config import PPOConfig

Params = Any


def flatten_obs(obs: dict[str, jax.Array], distance_scale_m: float) -> jax.Array:
    """(..., H*W + 2 [+ A]): depth image (..., H, W) raveled, heading (...) rad, distance (...) m
    divided by `distance_scale_m`, and the one-hot previous action (..., A) where the env
    observes it (`EnvConfig.obs_prev_action`)."""
    depth = obs["depth"]
    batch = depth.shape[:-2]
    parts = [
        depth.reshape(batch + (-1,)),
        obs["heading"][..., None],
        obs["distance"][..., None] / distance_scale_m,
    ]
    if "prev_action" in obs:
        parts.append(obs["prev_action"])
    return jp.concatenate(parts, axis=-1).astype(jp.float32)


def normc(std: float):
    """RLlib's `normc_initializer`: Gaussian columns rescaled to norm `std` (one per unit)."""

    def init(key, shape, dtype=jp.float32):
        w = jax.random.normal(key, shape, dtype)
        return w * std / jp.sqrt(jp.sum(jp.square(w), axis=0, keepdims=True))

    return init


def unbatched(initializer):
    """`initializer` (key, shape, dtype) -> array, drawn one key at a time under vmap: the
    batched call of a vmap over seeds becomes `lax.map` over its keys, each draw the unbatched
    one, the same values. For the orthogonal initializers: a vmapped QR runs as jaxlib's batched
    LAPACK kernel, which on the CPU fans out into XLA's intra-op thread pool from one of that
    pool's own threads and waits; two at once (the policy's and the value's recurrent kernels)
    wait on each other on a 2-core machine and the process hangs (seen with 2 seeds of a GRU)."""

    def init(key, shape, dtype=jp.float32):
        @jax.custom_batching.custom_vmap
        def draw(k):
            return initializer(k, shape, dtype)

        @draw.def_vmap
        def _(axis_size, in_batched, k):
            return jax.lax.map(draw, k), True

        return draw(key)

    return init


def orthogonal(scale: float = 1.0):
    """flax's orthogonal initializer, drawn one key at a time under vmap (`unbatched`)."""
    return unbatched(nn.initializers.orthogonal(scale))


def _hidden_layers(x: jax.Array, hidden_sizes: Sequence[int]) -> jax.Array:
    """tanh hidden layers (`Dense_0` .. `Dense_{len(hidden_sizes) - 1}` of the module whose
    compact method calls it)."""
    for width in hidden_sizes:
        x = jp.tanh(nn.Dense(width, kernel_init=normc(1.0))(x))
    return x


def _dense_head(x: jax.Array, hidden_sizes: Sequence[int], out_size: int, out_std: float):
    """tanh hidden layers, linear output (`Dense_0` .. `Dense_{len(hidden_sizes)}` of the module
    whose compact method calls it)."""
    x = _hidden_layers(x, hidden_sizes)
    return nn.Dense(out_size, kernel_init=normc(out_std))(x)


class MLP(nn.Module):
    """tanh hidden layers, linear output; normc(1.0) hidden, normc(`out_std`) output, zero
    biases, as RLlib's fcnet."""

    hidden_sizes: Sequence[int]
    out_size: int
    out_std: float

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        return _dense_head(x, self.hidden_sizes, self.out_size, self.out_std)


class Conv(NamedTuple):
    """The conv layers of `ConvMLP`: layer i has `channels[i]` output channels, a square
    `kernels[i]` kernel and stride `strides[i]` (pixels), VALID padding, ReLU. The image is
    `image_shape` (H, W) pixels, the first H*W features of the flat observation."""

    image_shape: tuple[int, int]
    channels: tuple[int, ...]
    kernels: tuple[int, ...]
    strides: tuple[int, ...]


class ConvMLP(nn.Module):
    """`Conv` layers over the depth image, flattened and concatenated with the observation's
    scalar features (heading, distance, prev_action), then `MLP`'s tanh layers and linear
    output. Params: `Conv_0` .. `Conv_{L-1}`, then `Dense_0` .. `Dense_{len(hidden_sizes)}`
    as the MLP's.

    ReLU in the conv layers, tanh after: ReLU is what conv stacks that learn from pixels with
    PPO or DQN use (Nature DQN, RLlib's `VisionNetwork` default `conv_activation`, cleanrl's
    Atari PPO), with the orthogonal gain-sqrt(2) init that keeps a ReLU stack's activations at
    scale, and it does not saturate however many layers are stacked; the dense layers stay the
    default MLP's tanh (RLlib's fcnet), so that the head is the same network in both encoders.
    Conv kernels orthogonal with gain sqrt(2), zero biases (cleanrl's Atari init)."""

    conv: Conv
    hidden_sizes: Sequence[int]
    out_size: int
    out_std: float

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        return _dense_head(
            _conv_features(self.conv, x), self.hidden_sizes, self.out_size, self.out_std
        )


def _conv_features(conv: Conv, x: jax.Array) -> jax.Array:
    """(..., F + scalars): `conv`'s layers over the image of flat observations x (..., D)
    (`Conv_0` .. `Conv_{L-1}` of the module whose compact method calls it), flattened and
    joined by the observation's scalar features."""
    rows, cols = conv.image_shape
    batch = x.shape[:-1]
    y = x[..., : rows * cols].reshape(batch + (rows, cols, 1))  # (..., H, W, 1)
    for c, k, s in zip(conv.channels, conv.kernels, conv.strides, strict=True):
        y = nn.Conv(
            c,
            (k, k),
            strides=(s, s),
            padding="VALID",
            kernel_init=orthogonal(math.sqrt(2.0)),
        )(y)
        y = nn.relu(y)  # (..., (h - k) // s + 1, (w - k) // s + 1, c)
    features = y.reshape(batch + (-1,))  # (..., h_L * w_L * c_L)
    return jp.concatenate([features, x[..., rows * cols :]], axis=-1)  # (..., F + scalars)


class RecurrentNet(nn.Module):
    """One step of a network with memory: the encoder (`conv`'s layers where given, as
    `ConvMLP`, then the tanh hidden layers), a GRU cell of `gru_size` units, the linear output.
    `(h (..., G), x (..., D)) -> (h' (..., G), out (..., out_size))`. Params: `Conv_*` (cnn),
    `Dense_0` .. `Dense_{L-1}`, `GRUCell_0`, `Dense_L` (the output, named as the MLP's). The GRU
    is flax's (`nn.GRUCell`: lecun-normal input kernels, orthogonal recurrent kernels, zero
    biases), its orthogonal init drawn one seed at a time under vmap (`unbatched`)."""

    conv: Conv | None
    hidden_sizes: Sequence[int]
    gru_size: int
    out_size: int
    out_std: float

    @nn.compact
    def __call__(self, h: jax.Array, x: jax.Array) -> tuple[jax.Array, jax.Array]:
        if self.conv is not None:
            x = _conv_features(self.conv, x)
        cell = nn.GRUCell(self.gru_size, recurrent_kernel_init=orthogonal())
        h, y = cell(h, _hidden_layers(x, self.hidden_sizes))
        return h, nn.Dense(self.out_size, kernel_init=normc(self.out_std))(y)


class Networks(NamedTuple):
    """`init(key, obs_size) -> params` {"policy", "value"}; `logits(params, x) -> (..., A)`;
    `value(params, x) -> (...)` for flat observations x (..., D)."""

    policy: MLP | ConvMLP
    value_net: MLP | ConvMLP

    def init(self, key: jax.Array, obs_size: int) -> Params:
        k_pi, k_v = jax.random.split(key)
        x = jp.zeros((1, obs_size), jp.float32)
        return {
            "policy": self.policy.init(k_pi, x)["params"],
            "value": self.value_net.init(k_v, x)["params"],
        }

    def logits(self, params: Params, x: jax.Array) -> jax.Array:
        return self.policy.apply({"params": params["policy"]}, x)

    def value(self, params: Params, x: jax.Array) -> jax.Array:
        return self.value_net.apply({"params": params["value"]}, x)[..., 0]


Hidden = dict[str, jax.Array]
"""The hidden state of `RecurrentNetworks`: {"policy": (..., G), "value": (..., G)}."""


class RecurrentNetworks(NamedTuple):
    """Policy and value `RecurrentNet`s, each with its GRU of `gru_size` units. `init(key,
    obs_size) -> params` {"policy", "value"}; `initial_hidden(batch) -> Hidden` zeros;
    `step(params, hidden, x (..., D)) -> (hidden, logits (..., A), value (...))`, one step;
    `unroll(params, hidden (B, G), x [T, B, D], done [T, B]) -> (logits [T, B, A], value
    [T, B])`, T steps whose hidden state resets to zeros after each done step."""

    policy: RecurrentNet
    value_net: RecurrentNet
    gru_size: int

    def init(self, key: jax.Array, obs_size: int) -> Params:
        k_pi, k_v = jax.random.split(key)
        x = jp.zeros((1, obs_size), jp.float32)
        h = jp.zeros((1, self.gru_size), jp.float32)
        return {
            "policy": self.policy.init(k_pi, h, x)["params"],
            "value": self.value_net.init(k_v, h, x)["params"],
        }

    def initial_hidden(self, batch: tuple[int, ...] = ()) -> Hidden:
        """Zeros (*batch, G) for each network: the state at an episode's start."""
        zeros = jp.zeros((*batch, self.gru_size), jp.float32)
        return {"policy": zeros, "value": zeros}

    def logits_step(
        self, params: Params, h: jax.Array, x: jax.Array
    ) -> tuple[jax.Array, jax.Array]:
        """The policy's (h' (..., G), logits (..., A)) from its state h and observations x."""
        return self.policy.apply({"params": params["policy"]}, h, x)

    def value_step(self, params: Params, h: jax.Array, x: jax.Array) -> tuple[jax.Array, jax.Array]:
        """The value network's (h' (..., G), value (...)) from its state h and observations x."""
        h, v = self.value_net.apply({"params": params["value"]}, h, x)
        return h, v[..., 0]

    def step(
        self, params: Params, hidden: Hidden, x: jax.Array
    ) -> tuple[Hidden, jax.Array, jax.Array]:
        h_pi, logits = self.logits_step(params, hidden["policy"], x)
        h_v, value = self.value_step(params, hidden["value"], x)
        return {"policy": h_pi, "value": h_v}, logits, value

    def unroll(
        self, params: Params, hidden: Hidden, x: jax.Array, done: jax.Array
    ) -> tuple[jax.Array, jax.Array]:
        def one(hidden: Hidden, step: tuple[jax.Array, jax.Array]):
            x_t, done_t = step  # (B, D), (B,)
            hidden, logits, value = self.step(params, hidden, x_t)
            return reset_where(done_t, hidden), (logits, value)

        _, (logits, value) = jax.lax.scan(one, hidden, (x, done))
        return logits, value


def reset_where(done: jax.Array, hidden: Hidden) -> Hidden:
    """`hidden` (B, G) with zeros where `done` (B,) > 0: the state the next step starts from."""
    return jax.tree.map(lambda h: jp.where(done[..., None] > 0, 0.0, h), hidden)


def make_networks(
    num_actions: int, hidden_sizes: Sequence[int] = (256, 256), conv: Conv | None = None
) -> Networks:
    """Policy and value networks: `MLP`s, or with `conv` `ConvMLP`s (each its own encoder)."""
    # RLlib: logits layer normc(0.01) (near-uniform first policy), value output normc(0.01).
    hidden = tuple(hidden_sizes)
    if conv is None:
        return Networks(policy=MLP(hidden, num_actions, 0.01), value_net=MLP(hidden, 1, 0.01))
    return Networks(
        policy=ConvMLP(conv, hidden, num_actions, 0.01),
        value_net=ConvMLP(conv, hidden, 1, 0.01),
    )


def make_recurrent_networks(
    num_actions: int,
    hidden_sizes: Sequence[int],
    gru_size: int,
    conv: Conv | None = None,
) -> RecurrentNetworks:
    """Policy and value `RecurrentNet`s (each its own encoder and GRU), outputs initialised as
    `make_networks`'."""
    hidden = tuple(hidden_sizes)
    return RecurrentNetworks(
        policy=RecurrentNet(conv, hidden, gru_size, num_actions, 0.01),
        value_net=RecurrentNet(conv, hidden, gru_size, 1, 0.01),
        gru_size=gru_size,
    )


def image_shape(env_config: Any) -> tuple[int, int]:
    """(H, W) pixels of the depth image of an env's config (an `EnvConfig`, or a test fake's)."""
    return env_config.image_rows, env_config.image_cols


def networks_for(
    ppo: PPOConfig, num_actions: int, image: tuple[int, int] | None = None
) -> Networks | RecurrentNetworks:
    """The networks of learner `ppo` on an env of `num_actions` actions whose depth image is
    `image` (H, W) pixels (`EnvConfig.image_rows`, `image_cols`): the encoder
    `ppo.encoder` says, with a GRU where `ppo.memory` says (`RecurrentNetworks`). The cnn
    encoder needs `image` (ValueError without it) and refuses, with a `ConfigError` naming the
    field, layers that shrink the image below a pixel (`PPOConfig.check_image`)."""
    conv = None
    if ppo.encoder == "cnn":
        if image is None:
            raise ValueError(
                "the cnn encoder needs the depth image's shape (image_rows, image_cols)"
            )
        rows, cols = image
        ppo.check_image(rows, cols)
        conv = Conv((rows, cols), ppo.cnn_channels, ppo.cnn_kernels, ppo.cnn_strides)
    if ppo.memory == "gru":
        return make_recurrent_networks(num_actions, ppo.hidden_sizes, ppo.gru_size, conv)
    return make_networks(num_actions, ppo.hidden_sizes, conv)


def is_recurrent(networks: Any) -> bool:
    """Whether `networks` carry a hidden state (`RecurrentNetworks`)."""
    return isinstance(networks, RecurrentNetworks)


def log_prob(logits: jax.Array, action: jax.Array) -> jax.Array:
    """log pi(action) (...) for logits (..., A) and int actions (...)."""
    return pick(jax.nn.log_softmax(logits), action)


def pick(x: jax.Array, action: jax.Array) -> jax.Array:
    """x[..., action] (...) for x (..., A) and int actions (...), as a one-hot sum: its
    gradient is elementwise (a gather's is a scatter, more GPU kernels in each SGD step)."""
    hot = jax.nn.one_hot(action, x.shape[-1], dtype=x.dtype)
    return jp.sum(jp.where(hot > 0, x, 0.0), axis=-1)


def entropy(logits: jax.Array) -> jax.Array:
    """(...) entropy of the categorical with logits (..., A)."""
    return entropy_logp(jax.nn.log_softmax(logits))


def entropy_logp(logp: jax.Array) -> jax.Array:
    """`entropy` from log-probabilities (..., A)."""
    return -jp.sum(jp.exp(logp) * logp, axis=-1)


def kl_divergence(logits_p: jax.Array, logits_q: jax.Array) -> jax.Array:
    """(...) KL(p || q) between categoricals with logits (..., A)."""
    return kl_logp(jax.nn.log_softmax(logits_p), jax.nn.log_softmax(logits_q))


def kl_logp(logp: jax.Array, logq: jax.Array) -> jax.Array:
    """`kl_divergence` from log-probabilities (..., A)."""
    return jp.sum(jp.exp(logp) * (logp - logq), axis=-1)


def sample_action(
    key: jax.Array, logits: jax.Array, deterministic: bool | jax.Array = False
) -> jax.Array:
    """int32 actions (...): argmax if `deterministic`, else a categorical draw. `deterministic`
    may be a traced bool (), so that one compiled program serves both modes."""
    if isinstance(deterministic, bool):
        if deterministic:
            return jp.argmax(logits, axis=-1).astype(jp.int32)
        return jax.random.categorical(key, logits).astype(jp.int32)
    greedy = jp.argmax(logits, axis=-1).astype(jp.int32)
    return jp.where(deterministic, greedy, jax.random.categorical(key, logits).astype(jp.int32))
