"""PPO training as pure functions: `make_train(config)(key)` is a whole run (purejaxrl style, so
`jax.jit(jax.vmap(train))(keys)` trains several seeds), and `make_trainer(config)` also gives
the iteration-level `init(key)` / `iteration(state)` that the run layer drives for logs and
checkpoints. An iteration is `learning.learn(state, acting.rollout(state, key))`.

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
  bootstraps from the value of its final observation. The only mode of a recurrent learner
  (`PPOConfig.memory`), whose hidden state the state carries from step to step and from
  iteration to iteration (`TrainState.hidden`), and whose minibatches are whole sequences.

SGD is in `learning.py`.

Devices: with a `mesh` (`distributed.make_mesh`), the env axis N of the env state, the buffer
and the carry is split over the mesh's devices, the flat batch is gathered onto every device
for SGD, and each minibatch is split over the devices again (its gradient mean is then an
all-reduce); params and counters are replicated (`state_sharding`). The minibatches are the
same as without a mesh, so the result is the one-device result up to float summation order.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jp
import optax
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from uav_rl.env import AutoReset, Env, make_env
from uav_rl.ppo import acting, learning
from uav_rl.ppo import networks as nets
from uav_rl.ppo.config import TrainConfig
from uav_rl.ppo.distributed import AXIS
from uav_rl.ppo.state import STOP_REASONS, Learner, Rollout, TrainState, Transition

__all__ = [
    "STOP_REASONS",
    "Learner",
    "Rollout",
    "TrainState",
    "Trainer",
    "Transition",
    "buffer_shape",
    "make_optimizer",
    "make_train",
    "make_trainer",
    "rollout_sharding",
    "state_sharding",
    "unless_stopped",
]

Step = Callable[[TrainState], tuple[TrainState, dict[str, jax.Array]]]


class Trainer(NamedTuple):
    """Pure functions of one run (jit / vmap them): `init(key) -> TrainState`,
    `iteration(state) -> (state, metrics)` (= `learn(state, rollout(state, key))` with the key
    split from `state.rng`: sampling, then GAE, SGD and the metrics),
    `guarded_iteration(state)` (the same, but a no-op with zero metrics once
    `state.stop_code > 0`: for vmapped seeds that stop apart),
    `train(key) -> (state, metrics [max_iterations])`."""

    init: Callable[[jax.Array], TrainState]
    iteration: Step
    guarded_iteration: Step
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


def _env_axis_on(mesh: Mesh, lead: int, axis: int) -> NamedSharding:
    """The NamedSharding with the env axis, `axis` after `lead` seed axes, on `AXIS`."""
    return NamedSharding(mesh, P(*(None,) * (lead + axis), AXIS))


def _env_axis_tree(tree: Any, mesh: Mesh, lead: int, axis: int) -> Any:
    return jax.tree.map(lambda _: _env_axis_on(mesh, lead, axis), tree)


def state_sharding(state: TrainState, mesh: Mesh, lead: int = 0) -> TrainState:
    """NamedShardings of `state` (concrete or abstract, with `lead` leading seed axes): the env
    axis on `AXIS` (axis 0 of env_state's and hidden's leaves, axis 1 of carry and
    carry_present), the rest replicated."""
    out = jax.tree.map(lambda _: NamedSharding(mesh, P()), state)
    return out.replace(
        env_state=_env_axis_tree(state.env_state, mesh, lead, 0),
        carry=_env_axis_tree(state.carry, mesh, lead, 1),
        carry_present=_env_axis_on(mesh, lead, 1),
        hidden=_env_axis_tree(state.hidden, mesh, lead, 0),
    )


def rollout_sharding(ro: Rollout, mesh: Mesh, lead: int = 0) -> Rollout:
    """NamedShardings of a `Rollout` (concrete or abstract, with `lead` leading seed axes), as
    `state_sharding` lays out the state it comes from: the env axis on `AXIS` (axis 0 of
    env_state's and hidden's leaves and last_value, axis 1 of buffer, mask, carry and
    carry_present), env_steps replicated."""
    return Rollout(
        env_state=_env_axis_tree(ro.env_state, mesh, lead, 0),
        buffer=_env_axis_tree(ro.buffer, mesh, lead, 1),
        mask=_env_axis_on(mesh, lead, 1),
        last_value=_env_axis_on(mesh, lead, 0),
        carry=_env_axis_tree(ro.carry, mesh, lead, 1),
        carry_present=_env_axis_on(mesh, lead, 1),
        env_steps=NamedSharding(mesh, P()),
        hidden=_env_axis_tree(ro.hidden, mesh, lead, 0),
    )


def init(spec: Learner, key: jax.Array) -> TrainState:
    """A run's first state: fresh params, optimizer, env states and counters from `key`."""
    k_params, k_env, k_run = jax.random.split(key, 3)
    params = spec.networks.init(k_params, spec.obs_size)
    n = spec.num_envs
    env_state = jax.vmap(spec.env.reset)(acting.on_envs(spec, jax.random.split(k_env, n)))
    # Strong dtypes (reset leaves some weak-typed), so `iteration` compiles once.
    env_state = acting.on_envs(spec, jax.tree.map(lambda x: jp.asarray(x, x.dtype), env_state))
    hidden = None
    if nets.is_recurrent(spec.networks):
        hidden = acting.on_envs(spec, spec.networks.initial_hidden((n,)))
    return TrainState(
        params=params,
        opt_state=spec.optimizer.init(params),
        env_state=env_state,
        carry=acting.on_rows_envs(spec, acting.empty_transitions(spec, spec.carry_rows)),
        carry_present=acting.on_rows_envs(spec, jp.zeros((spec.carry_rows, n), bool)),
        rng=k_run,
        iteration=jp.asarray(0, jp.int32),
        env_steps=jp.asarray(0, jp.int32),
        kl_coeff=jp.asarray(spec.config.ppo.kl_coeff, jp.float32),
        streak=jp.asarray(0, jp.int32),
        stop_code=jp.asarray(0, jp.int32),
        hidden=hidden,
    )


def rollout_key(ts: TrainState) -> jax.Array:
    """The key an iteration samples its rollout with: the middle one of `split(ts.rng, 3)`."""
    return jax.random.split(ts.rng, 3)[1]


def iteration(spec: Learner, ts: TrainState) -> tuple[TrainState, dict[str, jax.Array]]:
    """One iteration: the rollout, then learning from it."""
    return learning.learn(spec, ts, acting.rollout(spec, ts, rollout_key(ts)))


def unless_stopped(step: Callable, ts: TrainState, *args: Any) -> tuple[TrainState, Any]:
    """`step(ts, *args)` -> (state, metrics), or (ts, zero metrics) once `ts.stop_code > 0`:
    the one guard of seeds vmapped together that stop apart (zero metrics, `iteration` 0 among
    them, mark a frozen seed)."""
    shapes = jax.eval_shape(step, ts, *args)[1]

    def skipped(ts: TrainState, *_: Any) -> tuple[TrainState, Any]:
        return ts, jax.tree.map(lambda x: jp.zeros(x.shape, x.dtype), shapes)

    return jax.lax.cond(ts.stop_code > 0, skipped, step, ts, *args)


def guarded_iteration(spec: Learner, ts: TrainState) -> tuple[TrainState, dict[str, jax.Array]]:
    return unless_stopped(functools.partial(iteration, spec), ts)


def _scan_iteration(spec: Learner, ts: TrainState, _: None):
    return guarded_iteration(spec, ts)


def train(spec: Learner, key: jax.Array) -> tuple[TrainState, dict[str, jax.Array]]:
    """The whole run: `max_iterations` iterations, frozen once a stopping rule fires (their
    metrics are zeros; `metrics["iteration"] == 0` marks them)."""
    body = functools.partial(_scan_iteration, spec)
    return jax.lax.scan(body, init(spec, key), None, length=spec.config.max_iterations)


def make_learner(config: TrainConfig, env: Any, mesh: Mesh | None = None) -> Learner:
    """The static bundle of `config` on `env` (an `AutoReset`, or a fake with its info keys)."""
    carry_rows, t_max, rows = buffer_shape(config, env.config.max_episode_steps)
    return Learner(
        config=config,
        networks=nets.networks_for(config.ppo, env.num_actions, nets.image_shape(env.config)),
        env=env,
        optimizer=make_optimizer(config.ppo),
        mesh=mesh,
        carry_rows=carry_rows,
        new_rows=t_max,
        rows=rows,
    )


def training_env(config: TrainConfig, env: Env | AutoReset | None = None):
    """The auto-resetting env a run of `config` trains on: `env` (default `make_env()`, the
    train split) in `AutoReset` that keeps the terminal
    observation only where a truncation bootstraps from it. Anything but an `Env` is taken to
    auto-reset already, with AutoReset's info keys (a test's fake)."""
    base = env if env is not None else make_env()
    if isinstance(base, AutoReset):
        base = base.env
    if not isinstance(base, Env):
        return base
    return AutoReset(base, final_obs=config.bootstrap_truncated)


def make_trainer(config: TrainConfig, env: Env | None = None, mesh: Mesh | None = None) -> Trainer:
    """The run's pure functions for `config` on `env` (default `make_env()`, the train split;
    wrapped in `AutoReset` here), with the env axis split over `mesh` (default: no sharding
    constraints, wherever JAX puts the arrays)."""
    spec = make_learner(config, training_env(config, env), mesh)
    return Trainer(
        init=functools.partial(init, spec),
        iteration=functools.partial(iteration, spec),
        guarded_iteration=functools.partial(guarded_iteration, spec),
        train=functools.partial(train, spec),
        rollout=functools.partial(acting.rollout, spec),
        learn=functools.partial(learning.learn, spec),
        networks=spec.networks,
        env=spec.env,
        config=config,
        buffer_rows=spec.rows,
        carry_rows=spec.carry_rows,
        mesh=mesh,
    )


def make_train(config: TrainConfig, env: Env | None = None, mesh: Mesh | None = None):
    """`train(key) -> (final TrainState, metrics)`, each metric stacked [max_iterations]."""
    return make_trainer(config, env, mesh).train
