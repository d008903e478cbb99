"""Learning: from a `Rollout` to the next `TrainState` and the iteration's metrics (GAE,
advantages standardised once over the whole batch, SGD, the KL coefficient, the stopping rule).

SGD: `num_sgd_epochs` epochs, each a fresh random permutation of the valid steps cut into
floor(valid / minibatch_size) minibatches (the remainder sits out that epoch, as in RLlib's
multi-GPU optimizer). Inside the SGD loop the params and the optimizer's moments are one flat
vector each (`ravel_pytree`; the state keeps their trees): Adam is elementwise, so this is the
same arithmetic in one pass per step instead of one per layer. The loss statistics reported, and
the KL that adapts `kl_coeff`, are the means over the last epoch's minibatches (what RLlib's
learner stats held).

With memory (`PPOConfig.memory`) the SGD data are the rollout's N whole length-T sequences,
env-major [N, T] with the hidden state each began with (`sequences`), and the same epochs
permute the N envs instead of the steps: a minibatch is `TrainConfig.sequences_per_minibatch`
whole sequences (`ppo.minibatch_size` steps, never cut or shuffled in time), whose networks
the loss re-runs from their first hidden state with the resets at the recorded dones
(`losses.sequence_loss`), so that before any update it recomputes the rollout's log-probs and
values.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jp
import optax
from jax.flatten_util import ravel_pytree
from jax.sharding import PartitionSpec as P

from uav_rl.ppo import losses
from uav_rl.ppo import networks as nets
from uav_rl.ppo.config import TrainConfig
from uav_rl.ppo.distributed import AXIS, constrain
from uav_rl.ppo.gae import compute_gae
from uav_rl.ppo.state import Learner, Rollout, TrainState
from uav_rl.task import OUTCOMES


def learn(spec: Learner, ts: TrainState, ro: Rollout) -> tuple[TrainState, dict[str, jax.Array]]:
    """The state after learning from `ro` (drawn with the middle key of `split(ts.rng, 3)`) and
    the iteration's metrics."""
    config, ppo, mesh = spec.config, spec.config.ppo, spec.mesh
    rng, _, k_sgd = jax.random.split(ts.rng, 3)  # the middle key drew `ro`
    env_state, buf, mask, last_value = ro.env_state, ro.buffer, ro.mask, ro.last_value
    steps = ro.env_steps

    next_values = jp.concatenate([buf.value[1:], last_value[None]])
    next_values = jp.where(buf.done > 0, buf.trunc_value, next_values)
    adv, targets = compute_gae(
        buf.reward * ppo.reward_scale,
        buf.value,
        next_values,
        buf.done,
        ppo.gamma,
        ppo.gae_lambda,
    )
    adv = losses.standardize(adv, mask)
    num_valid = jp.sum(mask).astype(jp.int32)
    if nets.is_recurrent(spec.networks):  # SGD over whole sequences, all of them valid
        data = sequences(buf, ts.hidden, adv, targets)
        units_mask = jp.ones((spec.num_envs,), bool)
        units = jp.int32(spec.num_envs)
    else:
        data = losses.Minibatch(
            obs=flat_rows(buf.obs),
            action=flat_rows(buf.action),
            behaviour_logp=flat_rows(jax.nn.log_softmax(buf.logits)),
            value_old=flat_rows(buf.value),
            advantage=flat_rows(adv),
            value_target=flat_rows(targets),
        )
        units_mask, units = flat_rows(mask), num_valid
    # Replicated: every device gathers its part of any minibatch locally.
    params, opt_state, stats = sgd(
        spec,
        ts.params,
        ts.opt_state,
        ts.kl_coeff,
        constrain(mesh, P(), data),
        constrain(mesh, P(), units_mask),
        units,
        k_sgd,
    )
    if ppo.kl_coeff > 0:
        kl_coeff = losses.update_kl_coeff(ts.kl_coeff, stats["kl"], ppo.kl_target)
    else:
        kl_coeff = ts.kl_coeff

    episodes = jp.sum(buf.done)

    def rate(x):  # per finished episode; NaN for an iteration that finished none
        return jp.where(episodes > 0, jp.sum(x) / jp.maximum(episodes, 1), jp.nan)

    outcome_rates = {f"{name}_rate": rate(getattr(buf, name)) for name in OUTCOMES}
    streak = update_streak(ts.streak, episodes, outcome_rates["goal_rate"], config.stop_goal_rate)
    it = ts.iteration + 1
    env_steps = ts.env_steps + steps
    stop_code = stop_code_for(config, it, env_steps, streak)
    metrics = {
        "iteration": it,
        "env_steps": env_steps,
        "iteration_env_steps": steps,
        "batch_steps": num_valid,
        "episodes": episodes.astype(jp.int32),
        "mean_return": rate(buf.ep_return),
        **outcome_rates,
        "mean_episode_length": rate(buf.ep_length),
        "policy_loss": stats["policy_loss"],
        "vf_loss": stats["vf_loss"],
        "total_loss": stats["total_loss"],
        "kl": stats["kl"],
        "kl_coeff": ts.kl_coeff,
        "entropy": stats["entropy"],
        "streak": streak,
        "stop_code": stop_code,
    }
    new = ts.replace(
        params=params,
        opt_state=opt_state,
        env_state=env_state,
        carry=ro.carry,
        carry_present=ro.carry_present,
        rng=rng,
        iteration=it,
        env_steps=env_steps,
        kl_coeff=kl_coeff,
        streak=streak,
        stop_code=stop_code,
        hidden=ro.hidden,
    )
    return new, metrics


def flat_rows(x: jax.Array) -> jax.Array:
    """x [R, N, ...] as [R * N, ...]."""
    return x.reshape((x.shape[0] * x.shape[1],) + x.shape[2:])


def env_major(x: jax.Array) -> jax.Array:
    """x [T, N, ...] as [N, T, ...]: env n's sequence in row n."""
    return jp.swapaxes(x, 0, 1)


def sequences(
    buf: Any, hidden: nets.Hidden, adv: jax.Array, targets: jax.Array
) -> losses.SequenceMinibatch:
    """The SGD data of a recurrent learner: the N sequences of the rollout `buf` [T, N] with
    the hidden state (N, G) each began with, standardised advantages and value targets [T, N],
    env-major [N, T]."""
    return losses.SequenceMinibatch(
        obs=env_major(buf.obs),
        action=env_major(buf.action),
        behaviour_logp=env_major(jax.nn.log_softmax(buf.logits)),
        value_old=env_major(buf.value),
        advantage=env_major(adv),
        value_target=env_major(targets),
        done=env_major(buf.done),
        hidden=hidden,
    )


def minibatch_units(spec: Learner) -> int:
    """Rows of the SGD data in one minibatch: `ppo.minibatch_size` steps, or with memory
    `sequences_per_minibatch` whole sequences."""
    if nets.is_recurrent(spec.networks):
        return spec.config.sequences_per_minibatch
    return spec.config.ppo.minibatch_size


def loss_of(spec: Learner) -> Callable:
    """The loss of an SGD minibatch: `losses.ppo_loss` of steps, or with memory
    `losses.sequence_loss` of whole sequences."""
    return losses.sequence_loss if nets.is_recurrent(spec.networks) else losses.ppo_loss


def sgd(
    spec: Learner,
    params: Any,
    opt_state: Any,
    kl_coeff: jax.Array,
    data: losses.Minibatch,
    mask: jax.Array,
    num_valid: jax.Array,
    key: jax.Array,
) -> tuple[Any, Any, dict[str, jax.Array]]:
    """(params, opt_state, the last epoch's mean loss statistics) after `num_sgd_epochs` epochs
    over the valid rows (`mask` (S,)) of `data` [S]: steps, or with memory whole sequences."""
    num_mb = num_valid // minibatch_units(spec)
    opt_state, unravel_opt = ravel_moments(opt_state, params)
    params, unravel = ravel_pytree(params)  # (P,)
    loss = functools.partial(flat_loss, unravel, loss_fn=loss_of(spec))
    loss_grad = jax.value_and_grad(loss, has_aux=True)
    epoch = functools.partial(sgd_epoch, spec, loss_grad, data, mask, num_mb, kl_coeff)
    (params, opt_state), stats = jax.lax.scan(
        epoch, (params, opt_state), jax.random.split(key, spec.config.ppo.num_sgd_epochs)
    )
    return unravel(params), unravel_opt(opt_state), jax.tree.map(lambda s: s[-1], stats)


def flat_loss(
    unravel: Callable[[jax.Array], Any],
    flat_params: jax.Array,
    *args,
    loss_fn: Callable = losses.ppo_loss,
    **kwargs,
):
    """`loss_fn` (`losses.ppo_loss` or `losses.sequence_loss`) of raveled params (P,)."""
    return loss_fn(unravel(flat_params), *args, **kwargs)


def sgd_epoch(
    spec: Learner,
    loss_grad: Callable,
    data: losses.Minibatch,
    mask: jax.Array,
    num_mb: jax.Array,
    kl_coeff: jax.Array,
    carry: tuple[jax.Array, Any],
    key: jax.Array,
) -> tuple[tuple[jax.Array, Any], dict[str, jax.Array]]:
    """One epoch: `num_mb` minibatches of a fresh permutation (drawn with `key`) of the valid
    rows (steps, or with memory sequences); ((flat params, flat opt_state), the epoch's mean
    loss statistics)."""
    params, opt_state = carry
    order = minibatch_order(mask, key)
    # the epoch's rows in minibatch order, gathered once: minibatch i is rows
    # [i * mb, (i + 1) * mb) of it
    shuffled = jax.tree.map(lambda x: x[order], data)
    update = functools.partial(sgd_update, spec, loss_grad, shuffled, kl_coeff)
    unroll = spec.config.sgd_unroll
    zeros = {k: jp.zeros(()) for k in losses.STAT_KEYS}
    c = jax.lax.fori_loop(
        0, num_mb // unroll, functools.partial(unrolled, update, unroll), (params, opt_state, zeros)
    )
    if unroll > 1:  # the rest, one at a time
        c = jax.lax.fori_loop(num_mb - num_mb % unroll, num_mb, update, c)
    params, opt_state, acc = c
    mean = jax.tree.map(lambda s: s / jp.maximum(num_mb, 1), acc)
    return (params, opt_state), mean


def unrolled(update: Callable, unroll: int, j: jax.Array, c: Any) -> Any:
    """Minibatches [j * unroll, (j + 1) * unroll) in one loop iteration (`sgd_unroll`)."""
    for u in range(unroll):
        c = update(j * unroll + u, c)
    return c


def sgd_update(
    spec: Learner,
    loss_grad: Callable,
    shuffled: losses.Minibatch,
    kl_coeff: jax.Array,
    i: jax.Array,
    c: tuple[jax.Array, Any, dict[str, jax.Array]],
) -> tuple[jax.Array, Any, dict[str, jax.Array]]:
    """One Adam step on minibatch `i` of `shuffled`, its statistics added to the sums."""
    ppo = spec.config.ppo
    params, opt_state, acc = c
    mb = minibatch_units(spec)
    batch = jax.tree.map(lambda x: jax.lax.dynamic_slice_in_dim(x, i * mb, mb), shuffled)
    batch = constrain(spec.mesh, P(AXIS), batch)
    (_, stats), grads = loss_grad(
        params,
        spec.networks,
        batch,
        kl_coeff,
        clip_param=ppo.clip_param,
        vf_clip_param=ppo.vf_clip_param,
        vf_loss_coeff=ppo.vf_loss_coeff,
        entropy_coeff=ppo.entropy_coeff,
    )
    updates, opt_state = spec.optimizer.update(grads, opt_state, params)
    acc = jax.tree.map(jp.add, acc, stats)
    return optax.apply_updates(params, updates), opt_state, acc


def ravel_moments(opt_state: Any, params: Any) -> tuple[Any, Callable[[Any], Any]]:
    """(flat, unravel): `opt_state` with each subtree of `params`' structure (Adam's moments)
    raveled as `ravel_pytree(params)` ravels the params, i.e. the state an optax optimizer has
    for the raveled params; `unravel(flat)` gives `opt_state`'s structure back."""
    like = jax.tree.structure(params)
    unravel_one = ravel_pytree(params)[1]

    def is_moment(x: Any) -> bool:
        return jax.tree.structure(x) == like

    flat = jax.tree.map(
        lambda x: ravel_pytree(x)[0] if is_moment(x) else x, opt_state, is_leaf=is_moment
    )

    def unravel(flat_state: Any) -> Any:
        return jax.tree.map(
            lambda t, x: unravel_one(x) if is_moment(t) else x,
            opt_state,
            flat_state,
            is_leaf=is_moment,
        )

    return flat, unravel


def minibatch_order(mask: jax.Array, key: jax.Array) -> jax.Array:
    """(S,) int32: the indices where `mask` (S,) holds, in random order, then the others. The
    first floor(valid / M) blocks of M are an epoch's minibatches, so a masked-out step never
    reaches the loss."""
    return jp.argsort(jp.where(mask, jax.random.uniform(key, mask.shape), 2.0)).astype(jp.int32)


def update_streak(streak: Any, episodes: Any, goal_rate: Any, threshold: float) -> jax.Array:
    """The paper's counter: +1 after an iteration whose goal rate > threshold, back to 0 after
    one at or below it; unchanged after an iteration that finished no episode."""
    return jp.where(episodes > 0, jp.where(goal_rate > threshold, streak + 1, 0), streak).astype(
        jp.int32
    )


def stop_code_for(config: TrainConfig, iteration: Any, env_steps: Any, streak: Any) -> jax.Array:
    """Index into STOP_REASONS after an iteration: the goal-rate rule first, then the limits."""
    goal = (config.stop_patience > 0) & (streak >= config.stop_patience)
    iters = iteration >= config.max_iterations
    steps = (
        env_steps >= config.max_env_steps if config.max_env_steps is not None else jp.bool_(False)
    )
    return jp.where(goal, 1, jp.where(iters, 2, jp.where(steps, 3, 0))).astype(jp.int32)
