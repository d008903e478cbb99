"""Policy and value networks: two separate tanh MLPs over the flat observation (RLlib's
`FullyConnectedNetwork` with `vf_share_layers=False`), and the categorical distribution."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jp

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


class MLP(nn.Module):
    """tanh hidden layers, linear output; normc(1.0) hidden, normc(`out_std`) output, zero
    biases, as RLlib's fcnet."""

    hidden_sizes: Sequence[int]
    out_size: int
    out_std: float

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for width in self.hidden_sizes:
            x = jp.tanh(nn.Dense(width, kernel_init=normc(1.0))(x))
        return nn.Dense(self.out_size, kernel_init=normc(self.out_std))(x)


class Networks(NamedTuple):
    """`init(key, obs_size) -> params` {"policy", "value"}; `logits(params, x) -> (..., A)`;
    `value(params, x) -> (...)` for flat observations x (..., D)."""

    policy: MLP
    value_net: MLP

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


def make_networks(num_actions: int, hidden_sizes: Sequence[int] = (256, 256)) -> Networks:
    # RLlib: logits layer normc(0.01) (near-uniform first policy), value output normc(0.01).
    return Networks(
        policy=MLP(tuple(hidden_sizes), num_actions, 0.01),
        value_net=MLP(tuple(hidden_sizes), 1, 0.01),
    )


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
