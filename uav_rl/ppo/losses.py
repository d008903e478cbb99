"""The RLlib 1.x PPO loss (`ppo_tf_policy.py`, Ray 1.0-1.2) and its adaptive KL coefficient."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jp

from uav_rl.ppo import networks as nets

STAT_KEYS = ("total_loss", "policy_loss", "vf_loss", "kl", "entropy")
"""The keys of `ppo_loss`'s statistics."""


class Minibatch(NamedTuple):
    """One SGD minibatch of M steps."""

    obs: jax.Array  # (M, D) flat observations
    action: jax.Array  # (M,) int32
    behaviour_logp: jax.Array  # (M, A) log-probabilities (log_softmax of the logits) of the
    # policy that sampled the action: normalised once per iteration, not per minibatch
    value_old: jax.Array  # (M,) value predicted when sampling
    advantage: jax.Array  # (M,) standardised over the whole train batch
    value_target: jax.Array  # (M,)


class SequenceMinibatch(NamedTuple):
    """One SGD minibatch of a recurrent learner: M whole length-T sequences, env-major, with
    `Minibatch`'s fields per step, the dones and the hidden state each sequence began with."""

    obs: jax.Array  # (M, T, D) flat observations
    action: jax.Array  # (M, T) int32
    behaviour_logp: jax.Array  # (M, T, A) as Minibatch's
    value_old: jax.Array  # (M, T)
    advantage: jax.Array  # (M, T)
    value_target: jax.Array  # (M, T)
    done: jax.Array  # (M, T) 1.0 on an episode's last step: the hidden state resets after it
    hidden: nets.Hidden  # {"policy", "value"} (M, G) at each sequence's first step


def ppo_loss(
    params: nets.Params,
    networks: nets.Networks,
    batch: Minibatch,
    kl_coeff: jax.Array,
    *,
    clip_param: float,
    vf_clip_param: float,
    vf_loss_coeff: float,
    entropy_coeff: float,
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """total = mean(-min(A rho, A clip(rho, 1 - clip, 1 + clip)) + kl_coeff KL(old || new)
    + vf_loss_coeff max((V - R)^2, (V_old + clip(V - V_old, +-vf_clip) - R)^2) - ent_coeff H).
    Returns (total, stats) with stats policy_loss, vf_loss, kl, entropy (minibatch means)."""
    logits = networks.logits(params, batch.obs)
    value = networks.value(params, batch.obs)
    return loss_terms(
        logits,
        value,
        batch,
        kl_coeff,
        clip_param=clip_param,
        vf_clip_param=vf_clip_param,
        vf_loss_coeff=vf_loss_coeff,
        entropy_coeff=entropy_coeff,
    )


def sequence_loss(
    params: nets.Params,
    networks: nets.RecurrentNetworks,
    batch: SequenceMinibatch,
    kl_coeff: jax.Array,
    *,
    clip_param: float,
    vf_clip_param: float,
    vf_loss_coeff: float,
    entropy_coeff: float,
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """`ppo_loss` of whole sequences: the networks re-run over each sequence from its first
    hidden state, reset after every done step (`RecurrentNetworks.unroll`, one scan over T),
    the loss's means over all M x T steps."""
    x, done = jp.swapaxes(batch.obs, 0, 1), jp.swapaxes(batch.done, 0, 1)  # time-major
    logits, value = networks.unroll(params, batch.hidden, x, done)  # (T, M, A), (T, M)
    return loss_terms(
        jp.swapaxes(logits, 0, 1),
        jp.swapaxes(value, 0, 1),
        batch,
        kl_coeff,
        clip_param=clip_param,
        vf_clip_param=vf_clip_param,
        vf_loss_coeff=vf_loss_coeff,
        entropy_coeff=entropy_coeff,
    )


def loss_terms(
    logits: jax.Array,
    value: jax.Array,
    batch: Minibatch | SequenceMinibatch,
    kl_coeff: jax.Array,
    *,
    clip_param: float,
    vf_clip_param: float,
    vf_loss_coeff: float,
    entropy_coeff: float,
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """`ppo_loss` from the networks' outputs on the batch's steps: logits (..., A) and values
    (...), the batch's fields of the same leading shape."""
    logp = jax.nn.log_softmax(logits)
    ratio = jp.exp(nets.pick(logp, batch.action) - nets.pick(batch.behaviour_logp, batch.action))
    surrogate = jp.minimum(
        batch.advantage * ratio,
        batch.advantage * jp.clip(ratio, 1 - clip_param, 1 + clip_param),
    )
    kl = nets.kl_logp(batch.behaviour_logp, logp)
    ent = nets.entropy_logp(logp)
    vf_unclipped = jp.square(value - batch.value_target)
    vf_clipped = jp.square(
        batch.value_old
        + jp.clip(value - batch.value_old, -vf_clip_param, vf_clip_param)
        - batch.value_target
    )
    vf_loss = jp.maximum(vf_unclipped, vf_clipped)
    total = jp.mean(-surrogate + kl_coeff * kl + vf_loss_coeff * vf_loss - entropy_coeff * ent)
    stats = {
        "total_loss": total,
        "policy_loss": jp.mean(-surrogate),
        "vf_loss": jp.mean(vf_loss),
        "kl": jp.mean(kl),
        "entropy": jp.mean(ent),
    }
    return total, stats


def update_kl_coeff(kl_coeff: jax.Array, kl: jax.Array, kl_target: float) -> jax.Array:
    """RLlib's once-per-iteration rule: x1.5 if kl > 2 target, x0.5 if kl < target / 2."""
    return jp.where(
        kl > 2.0 * kl_target,
        kl_coeff * 1.5,
        jp.where(kl < 0.5 * kl_target, kl_coeff * 0.5, kl_coeff),
    )


def standardize(x: jax.Array, mask: jax.Array) -> jax.Array:
    """RLlib's `standardized`, (x - mean) / max(1e-4, std), with the moments taken over the
    entries where `mask` (same shape) holds; masked-out entries become 0."""
    m = mask.astype(x.dtype)
    n = jp.maximum(jp.sum(m), 1.0)
    mean = jp.sum(x * m) / n
    std = jp.sqrt(jp.sum(jp.square(x - mean) * m) / n)
    return jp.where(mask, (x - mean) / jp.maximum(std, 1e-4), 0.0)
