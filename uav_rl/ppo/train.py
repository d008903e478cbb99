"""PPO training as pure functions: `make_train(config)(key)` is a whole run (purejaxrl style, so
`jax.jit(jax.vmap(train))(keys)` trains several seeds), and `make_trainer(config)` also gives
the iteration-level `init(key)` / `iteration(state)` that the CLI drives for logs and checkpoints.

Batching (`TrainConfig.batch_mode`):

- complete_episodes (RLlib's, the paper's). The rollout buffer has R = C + T_max rows of N envs:
  C = max_episode_steps - 1 rows that hold the steps each env's unfinished episode took in
  earlier iterations, then new steps in chunks of `chunk_steps` until the episodes that ended
  in the window sum to >= train_batch_size steps. A step is trained on iff its episode ended in
  the window, so a batch is whole episodes and nothing bootstraps; the episode still running at
  the end moves its steps into the next iteration's carry rows, so no episode is lost (long ones
  are not under-sampled) and, as in RLlib, its early steps keep the behaviour policy's logits
  and value from when they were sampled. Env state continues across iterations. Time-limit
  truncations are terminal (RLlib 1.x) unless `bootstrap_truncated`.
- truncate_episodes: T = train_batch_size / N steps of every env, the tail bootstrapped with
  the value of the last observation; with `bootstrap_truncated`, a time-limit truncation
  bootstraps from the value of its final observation.

SGD: `num_sgd_epochs` epochs, each a fresh random permutation of the valid steps cut into
floor(valid / minibatch_size) minibatches (the remainder sits out that epoch, as in RLlib's
multi-GPU optimizer). Inside the SGD loop the params and the optimizer's moments are one flat
vector each (`ravel_pytree`; the state keeps their trees): Adam is elementwise, so this is the
same arithmetic in one pass per step instead of one per layer (a paper-preset iteration runs
2,340 steps of a few microseconds each). Advantages are standardised once over the whole
batch. The loss statistics reported, and the KL that adapts `kl_coeff`, are the means over
the last epoch's minibatches (what RLlib's learner stats held).

Devices: with a `mesh` (`distributed.make_mesh`), the env axis N of the env state, the buffer
and the carry is split over the mesh's devices, the flat batch is gathered onto every device
for SGD, and each minibatch is split over the devices again (its gradient mean is then an
all-reduce); params and counters are replicated (`state_sharding`). The minibatches are the
same as without a mesh, so the result is the one-device result up to float summation order.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jp
import optax
from flax import struct
from jax.flatten_util import ravel_pytree
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from uav_rl.env import AutoReset, Env, State, make_env
from uav_rl.ppo import losses
from uav_rl.ppo import networks as nets
from uav_rl.ppo.config import TrainConfig
from uav_rl.ppo.distributed import AXIS
from uav_rl.ppo.gae import compute_gae

STOP_REASONS = ("running", "goal_rate", "max_iterations", "max_env_steps")
"""`TrainState.stop_code` indexes this."""


class Transition(NamedTuple):
    """Per-step rollout data; every field has leading axes [R, N] (rows, envs)."""

    obs: jax.Array  # (R, N, D) flat observation the action was chosen on
    action: jax.Array  # (R, N) int32
    logits: jax.Array  # (R, N, A) behaviour policy's logits
    value: jax.Array  # (R, N) value when sampled
    reward: jax.Array  # (R, N) raw env reward
    done: jax.Array  # (R, N) 1.0 on an episode's last step
    trunc_value: jax.Array  # (R, N) V(final obs) at a bootstrapped truncation, else 0
    ep_return: jax.Array  # (R, N) the finished episode's return at a done step, else 0
    ep_length: jax.Array  # (R, N) its length (steps) at a done step, else 0
    goal: jax.Array  # (R, N) 1.0 where the episode ended at the goal
    collision: jax.Array  # (R, N) 1.0 where it ended in a collision (or out of the arena)
    timeout: jax.Array  # (R, N) 1.0 where it hit the time limit
    nonfinite: jax.Array  # (R, N) 1.0 where the physics went non-finite


class Rollout(NamedTuple):
    """One iteration's samples."""

    env_state: State  # (N,) env states after the last step
    buffer: Transition  # [R, N]
    mask: jax.Array  # (R, N) bool, the steps the loss sees
    last_value: jax.Array  # (N,) bootstrap value after the last row (truncate_episodes)
    carry: Transition  # [C, N] the next iteration's carry rows
    carry_present: jax.Array  # (C, N) bool
    env_steps: jax.Array  # () int32, env steps taken (all envs)


@struct.dataclass
class TrainState:
    params: nets.Params  # {"policy", "value"} flax params
    opt_state: optax.OptState
    env_state: State  # (N,) AutoReset env states
    carry: Transition  # [C, N] steps of each env's unfinished episode (complete_episodes)
    carry_present: jax.Array  # (C, N) bool, which carry rows hold such steps
    rng: jax.Array  # (2,) uint32
    iteration: jax.Array  # () int32, iterations done
    env_steps: jax.Array  # () int32, env steps sampled so far (all envs)
    kl_coeff: jax.Array  # () float32, current KL penalty weight
    streak: jax.Array  # () int32, consecutive iterations with goal rate > stop_goal_rate
    stop_code: jax.Array  # () int32, index into STOP_REASONS; > 0 once stopped


class Trainer(NamedTuple):
    """Pure functions of one run (jit / vmap them): `init(key) -> TrainState`,
    `iteration(state) -> (state, metrics)` (= `learn(state, rollout(state, key))` with the key
    split from `state.rng`: sampling, then GAE, SGD and the metrics),
    `guarded_iteration(state)` (the same, but a no-op with zero metrics once
    `state.stop_code > 0`: for vmapped seeds that stop apart),
    `train(key) -> (state, metrics [max_iterations])`."""

    init: Callable[[jax.Array], TrainState]
    iteration: Callable[[TrainState], tuple[TrainState, dict[str, jax.Array]]]
    guarded_iteration: Callable[[TrainState], tuple[TrainState, dict[str, jax.Array]]]
    train: Callable[[jax.Array], tuple[TrainState, dict[str, jax.Array]]]
    rollout: Callable[[TrainState, jax.Array], Rollout]  # the sampling half of `iteration`
    learn: Callable[[TrainState, Rollout], tuple[TrainState, dict[str, jax.Array]]]  # the rest
    networks: nets.Networks
    env: AutoReset
    config: TrainConfig
    buffer_rows: int  # R
    carry_rows: int  # C
    mesh: Mesh | None = None  # the devices the envs are split over; None: no constraints


def buffer_shape(config: TrainConfig, max_episode_steps: int) -> tuple[int, int, int]:
    """(C, T_max, R) rows of the rollout buffer. complete_episodes: an env's steps up to its
    last episode end are all valid and its unfinished suffix is < max_episode_steps, so
    T_max >= ceil(B / N) + max_episode_steps - 1 new rows guarantee >= B valid steps."""
    if config.batch_mode == "truncate_episodes":
        return 0, config.rollout_length, config.rollout_length
    c = max_episode_steps - 1
    need = math.ceil(config.train_batch_size / config.num_envs) + c
    t_max = config.chunk_steps * math.ceil(need / config.chunk_steps)
    return c, t_max, c + t_max


def make_optimizer(ppo) -> optax.GradientTransformation:
    adam = optax.adam(ppo.lr, eps=ppo.adam_eps)
    if ppo.grad_clip is None:
        return adam
    return optax.chain(optax.clip_by_global_norm(ppo.grad_clip), adam)


def _env_axis_on(mesh: Mesh, lead: int):
    """on(axis)(leaf): the NamedSharding with the env axis, `axis` after `lead` seed axes, on
    `AXIS`."""
    return lambda axis: lambda _: NamedSharding(mesh, P(*(None,) * (lead + axis), AXIS))


def state_sharding(state: TrainState, mesh: Mesh, lead: int = 0) -> TrainState:
    """NamedShardings of `state` (concrete or abstract, with `lead` leading seed axes): the env
    axis on `AXIS` (axis 0 of env_state's leaves, axis 1 of carry and carry_present), the rest
    replicated."""
    on = _env_axis_on(mesh, lead)
    out = jax.tree.map(lambda _: NamedSharding(mesh, P()), state)
    return out.replace(
        env_state=jax.tree.map(on(0), state.env_state),
        carry=jax.tree.map(on(1), state.carry),
        carry_present=on(1)(state.carry_present),
    )


def rollout_sharding(ro: Rollout, mesh: Mesh, lead: int = 0) -> Rollout:
    """NamedShardings of a `Rollout` (concrete or abstract, with `lead` leading seed axes), as
    `state_sharding` lays out the state it comes from: the env axis on `AXIS` (axis 0 of
    env_state's leaves and last_value, axis 1 of buffer, mask, carry and carry_present),
    env_steps replicated."""
    on = _env_axis_on(mesh, lead)
    return Rollout(
        env_state=jax.tree.map(on(0), ro.env_state),
        buffer=jax.tree.map(on(1), ro.buffer),
        mask=on(1)(ro.mask),
        last_value=on(0)(ro.last_value),
        carry=jax.tree.map(on(1), ro.carry),
        carry_present=on(1)(ro.carry_present),
        env_steps=NamedSharding(mesh, P()),
    )


def make_trainer(config: TrainConfig, env: Env | None = None, mesh: Mesh | None = None) -> Trainer:
    """The run's pure functions for `config` on `env` (default `make_env()`, the train split;
    wrapped in `AutoReset` here), with the env axis split over `mesh` (default: no sharding
    constraints, wherever JAX puts the arrays)."""
    ppo = config.ppo
    base = env if env is not None else make_env()
    if isinstance(base, AutoReset):
        base = base.env
    if isinstance(base, Env):
        base = base.with_substep_unroll(config.substep_unroll)
    # The terminal observation is rendered only when a truncation bootstraps from it. Anything
    # but an `Env` is taken to auto-reset already, with AutoReset's info keys (a test's fake).
    env = AutoReset(base, final_obs=config.bootstrap_truncated) if isinstance(base, Env) else base
    n = config.num_envs
    networks = nets.make_networks(env.num_actions, ppo.hidden_sizes)
    cfg_env = env.config
    obs_size = cfg_env.obs_size
    carry_rows, t_max, rows = buffer_shape(config, cfg_env.max_episode_steps)
    complete = config.batch_mode == "complete_episodes"
    optimizer = make_optimizer(ppo)
    flat = lambda obs: nets.flatten_obs(obs, ppo.distance_scale_m)

    def on(spec: P, tree):
        """`tree`'s leaves constrained to `spec` on the mesh (no-op without one)."""
        if mesh is None:
            return tree
        return jax.lax.with_sharding_constraint(tree, NamedSharding(mesh, spec))

    envs = lambda tree: on(P(AXIS), tree)  # leading env axis split over the devices
    rows_envs = lambda tree: on(P(None, AXIS), tree)  # [rows, N]

    def empty_transitions(r: int) -> Transition:
        f = lambda *shape: jp.zeros((r, n, *shape), jp.float32)
        return Transition(
            obs=f(obs_size),
            action=jp.zeros((r, n), jp.int32),
            logits=f(env.num_actions),
            **{k: f() for k in Transition._fields[3:]},
        )

    def init(key: jax.Array) -> TrainState:
        k_params, k_env, k_run = jax.random.split(key, 3)
        params = networks.init(k_params, obs_size)
        env_state = jax.vmap(env.reset)(envs(jax.random.split(k_env, n)))
        # Strong dtypes (reset leaves some weak-typed), so `iteration` compiles once.
        env_state = envs(jax.tree.map(lambda x: jp.asarray(x, x.dtype), env_state))
        i32 = lambda v: jp.asarray(v, jp.int32)
        return TrainState(
            params=params,
            opt_state=optimizer.init(params),
            env_state=env_state,
            carry=rows_envs(empty_transitions(carry_rows)),
            carry_present=rows_envs(jp.zeros((carry_rows, n), bool)),
            rng=k_run,
            iteration=i32(0),
            env_steps=i32(0),
            kl_coeff=jp.asarray(ppo.kl_coeff, jp.float32),
            streak=i32(0),
            stop_code=i32(0),
        )

    def env_step(params, env_state: State, key: jax.Array) -> tuple[State, Transition]:
        x = flat(env_state.obs)  # (N, D)
        logits = networks.logits(params, x)
        value = networks.value(params, x)
        action = nets.sample_action(key, logits)
        nxt = envs(jax.vmap(env.step)(env_state, action))
        info, done = nxt.info, nxt.done
        if config.bootstrap_truncated:
            trunc_value = networks.value(params, flat(info["final_obs"])) * info["truncated"]
        else:
            trunc_value = jp.zeros_like(value)
        return nxt, Transition(
            obs=x,
            action=action,
            logits=logits,
            value=value,
            reward=nxt.reward,
            done=done,
            trunc_value=trunc_value,
            ep_return=info["final_return"] * done,
            ep_length=info["final_steps"].astype(jp.float32) * done,
            goal=info["goal_reached"] * done,
            collision=info["collision"] * done,
            timeout=info["truncated"] * done,
            nonfinite=info["nonfinite"] * done,
        )

    def scan_steps(params, env_state, key, length):
        def body(s, k):
            return env_step(params, s, k)

        return jax.lax.scan(body, env_state, jax.random.split(key, length))

    def rollout_complete(ts: TrainState, key: jax.Array) -> Rollout:
        buf = jax.tree.map(lambda z, c: z.at[:carry_rows].set(c), empty_transitions(rows), ts.carry)
        buf = rows_envs(buf)

        def cond(c):
            _, _, t, valid, _ = c
            return (valid < config.train_batch_size) & (t < t_max)

        def body(c):
            env_state, buf, t, valid, key = c
            key, k = jax.random.split(key)
            env_state, chunk = scan_steps(ts.params, env_state, k, config.chunk_steps)
            buf = jax.tree.map(
                lambda b, x: jax.lax.dynamic_update_slice_in_dim(b, x, carry_rows + t, 0),
                buf,
                rows_envs(chunk),
            )
            # ep_length is the whole episode's length, carried steps included.
            valid = valid + jp.sum(chunk.ep_length).astype(jp.int32)
            return env_state, buf, t + config.chunk_steps, valid, key

        init_c = (ts.env_state, buf, jp.int32(0), jp.int32(0), key)
        env_state, buf, t, _, _ = jax.lax.while_loop(cond, body, init_c)
        new_rows = jp.broadcast_to((jp.arange(t_max) < t)[:, None], (t_max, n))
        present = jp.concatenate([ts.carry_present, new_rows])
        ended = jax.lax.cummax(buf.done, axis=0, reverse=True) > 0
        unfinished = present & ~ended
        start = t  # rows [t, t + C) = the last C filled rows
        carry_present = jax.lax.dynamic_slice_in_dim(unfinished, start, carry_rows, 0)
        carry = jax.tree.map(
            lambda x: _where_rows(
                carry_present, jax.lax.dynamic_slice_in_dim(x, start, carry_rows, 0)
            ),
            buf,
        )
        return Rollout(env_state, buf, present & ended, jp.zeros((n,)), carry, carry_present, t * n)

    def rollout_truncate(ts: TrainState, key: jax.Array) -> Rollout:
        env_state, buf = scan_steps(ts.params, ts.env_state, key, t_max)
        last_value = networks.value(ts.params, flat(env_state.obs))
        mask = jp.ones((rows, n), bool)
        return Rollout(
            env_state, buf, mask, last_value, ts.carry, ts.carry_present, jp.int32(t_max * n)
        )

    rollout = rollout_complete if complete else rollout_truncate

    def sgd(params, opt_state, kl_coeff, data: losses.Minibatch, mask, num_valid, key):
        mb = ppo.minibatch_size
        num_mb = num_valid // mb
        opt_state, unravel_opt = ravel_moments(opt_state, params)
        params, unravel = ravel_pytree(params)  # (P,)
        flat_loss = lambda p, *args, **kw: losses.ppo_loss(unravel(p), *args, **kw)
        loss_fn = jax.value_and_grad(flat_loss, has_aux=True)

        unroll = config.sgd_unroll

        def epoch(carry, k):
            params, opt_state = carry
            order = minibatch_order(mask, k)
            # the epoch's rows in minibatch order, gathered once: minibatch i is rows
            # [i * mb, (i + 1) * mb) of it
            shuffled = jax.tree.map(lambda x: x[order], data)

            def update(i, c):
                params, opt_state, acc = c
                batch = jax.tree.map(
                    lambda x: jax.lax.dynamic_slice_in_dim(x, i * mb, mb), shuffled
                )
                batch = on(P(AXIS), batch)
                (_, stats), grads = loss_fn(
                    params,
                    networks,
                    batch,
                    kl_coeff,
                    clip_param=ppo.clip_param,
                    vf_clip_param=ppo.vf_clip_param,
                    vf_loss_coeff=ppo.vf_loss_coeff,
                    entropy_coeff=ppo.entropy_coeff,
                )
                updates, opt_state = optimizer.update(grads, opt_state, params)
                acc = jax.tree.map(jp.add, acc, stats)
                return optax.apply_updates(params, updates), opt_state, acc

            def unrolled(j, c):  # `unroll` minibatches per loop iteration
                for u in range(unroll):
                    c = update(j * unroll + u, c)
                return c

            zeros = {k: jp.zeros(()) for k in _STAT_KEYS}
            c = jax.lax.fori_loop(0, num_mb // unroll, unrolled, (params, opt_state, zeros))
            if unroll > 1:  # the rest, one at a time
                c = jax.lax.fori_loop(num_mb - num_mb % unroll, num_mb, update, c)
            params, opt_state, acc = c
            mean = jax.tree.map(lambda s: s / jp.maximum(num_mb, 1), acc)
            return (params, opt_state), mean

        (params, opt_state), stats = jax.lax.scan(
            epoch, (params, opt_state), jax.random.split(key, ppo.num_sgd_epochs)
        )
        return unravel(params), unravel_opt(opt_state), jax.tree.map(lambda s: s[-1], stats)

    def iteration(ts: TrainState) -> tuple[TrainState, dict[str, jax.Array]]:
        return learn(ts, rollout(ts, jax.random.split(ts.rng, 3)[1]))

    def learn(ts: TrainState, ro: Rollout) -> tuple[TrainState, dict[str, jax.Array]]:
        rng, _, k_sgd = jax.random.split(ts.rng, 3)  # the middle key drew `ro`
        env_state, buf, mask, last_value, carry, carry_present, steps = ro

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
        flat_rows = lambda x: x.reshape((rows * n,) + x.shape[2:])
        # Replicated: every device gathers its part of any minibatch locally.
        data = on(
            P(),
            losses.Minibatch(
                obs=flat_rows(buf.obs),
                action=flat_rows(buf.action),
                behaviour_logp=flat_rows(jax.nn.log_softmax(buf.logits)),
                value_old=flat_rows(buf.value),
                advantage=flat_rows(adv),
                value_target=flat_rows(targets),
            ),
        )
        num_valid = jp.sum(mask).astype(jp.int32)
        params, opt_state, stats = sgd(
            ts.params, ts.opt_state, ts.kl_coeff, data, on(P(), flat_rows(mask)), num_valid, k_sgd
        )
        if ppo.kl_coeff > 0:
            kl_coeff = losses.update_kl_coeff(ts.kl_coeff, stats["kl"], ppo.kl_target)
        else:
            kl_coeff = ts.kl_coeff

        episodes = jp.sum(buf.done)
        rate = lambda x: jp.where(episodes > 0, jp.sum(x) / jp.maximum(episodes, 1), jp.nan)
        goal_rate = rate(buf.goal)
        streak = update_streak(ts.streak, episodes, goal_rate, config.stop_goal_rate)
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
            "goal_rate": goal_rate,
            "collision_rate": rate(buf.collision),
            "timeout_rate": rate(buf.timeout),
            "nonfinite_rate": rate(buf.nonfinite),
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
        new = TrainState(
            params=params,
            opt_state=opt_state,
            env_state=env_state,
            carry=carry,
            carry_present=carry_present,
            rng=rng,
            iteration=it,
            env_steps=env_steps,
            kl_coeff=kl_coeff,
            streak=streak,
            stop_code=stop_code,
        )
        return new, metrics

    def guarded_iteration(ts: TrainState) -> tuple[TrainState, dict[str, jax.Array]]:
        shapes = jax.eval_shape(iteration, ts)[1]
        skipped = lambda s: (s, jax.tree.map(lambda x: jp.zeros(x.shape, x.dtype), shapes))
        return jax.lax.cond(ts.stop_code > 0, skipped, iteration, ts)

    def train(key: jax.Array) -> tuple[TrainState, dict[str, jax.Array]]:
        """The whole run: `max_iterations` iterations, frozen once a stopping rule fires (their
        metrics are zeros; `metrics["iteration"] == 0` marks them)."""
        body = lambda s, _: guarded_iteration(s)
        return jax.lax.scan(body, init(key), None, length=config.max_iterations)

    return Trainer(
        init,
        iteration,
        guarded_iteration,
        train,
        rollout,
        learn,
        networks,
        env,
        config,
        rows,
        carry_rows,
        mesh,
    )


_STAT_KEYS = ("total_loss", "policy_loss", "vf_loss", "kl", "entropy")


def ravel_moments(opt_state: Any, params: Any) -> tuple[Any, Callable[[Any], Any]]:
    """(flat, unravel): `opt_state` with each subtree of `params`' structure (Adam's moments)
    raveled as `ravel_pytree(params)` ravels the params, i.e. the state an optax optimizer has
    for the raveled params; `unravel(flat)` gives `opt_state`'s structure back."""
    like = jax.tree.structure(params)
    is_moment = lambda x: jax.tree.structure(x) == like
    unravel_one = ravel_pytree(params)[1]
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


def _where_rows(keep: jax.Array, x: jax.Array) -> jax.Array:
    """x [R, N, ...] where keep (R, N), else 0."""
    return jp.where(keep.reshape(keep.shape + (1,) * (x.ndim - 2)), x, jp.zeros_like(x))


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


def make_train(config: TrainConfig, env: Env | None = None, mesh: Mesh | None = None):
    """`train(key) -> (final TrainState, metrics)`, each metric stacked [max_iterations]."""
    return make_trainer(config, env, mesh).train
