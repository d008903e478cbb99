"""The compiled programs a training run drives, for every seed of the run at once.

All seeds of a run live in one state with a leading seed axis [S]; with S = 1 the iteration is
jitted without vmap (a vmapped while loop pays for its batched predicate). The run layer steps
an iteration as two programs, its rollout and its learning half (`seed_halves`), compiled at
once in two threads (`compile_halves`); `seed_fns`' step is the same iteration as one program.
None of the steps donates its input: the run checkpoints a state while the next iteration runs
from it.
"""

from __future__ import annotations

import concurrent.futures
import functools
import threading
import time
from typing import Any

import jax
import jax.numpy as jp

from uav_rl.ppo import distributed
from uav_rl.ppo.config import TrainConfig
from uav_rl.ppo.train import (
    Trainer,
    rollout_key,
    rollout_sharding,
    state_sharding,
    unless_stopped,
)


def seed_keys(config: TrainConfig) -> jax.Array:
    """(S, 2) uint32: the PRNG keys of the run's seeds, `config.seed + i`."""
    return jax.vmap(jax.random.PRNGKey)(jp.arange(config.num_seeds) + config.seed)


def finite_per_seed(params: Any) -> Any:
    """Per leaf of `params` ([S, ...]), (S,) whether each seed's entries are all finite; the
    steps compute it inside the iteration's program."""
    return jax.tree.map(lambda x: jp.all(jp.isfinite(x), axis=tuple(range(1, x.ndim))), params)


def _add_seed_axis(tree: Any) -> Any:
    return jax.tree.map(lambda x: x[None], tree)


def _drop_seed_axis(tree: Any) -> Any:
    return jax.tree.map(lambda x: x[0], tree)


def seed_fns(trainer: Trainer, num_seeds: int):
    """(init(keys [S]) -> state [S], step(state [S]) -> (state, metrics [S], finite)), both
    jitted; `finite` is `finite_per_seed` of the new params. With `trainer.mesh`, states laid out
    by `state_sharding`, metrics and flags replicated."""
    init = jax.vmap(trainer.init)

    def iterate(ts):
        if num_seeds == 1:
            return _add_seed_axis(trainer.iteration(_drop_seed_axis(ts)))
        return jax.vmap(trainer.guarded_iteration)(ts)

    def step(ts):
        ts, metrics = iterate(ts)
        return ts, metrics, finite_per_seed(ts.params)

    if trainer.mesh is None:
        return jax.jit(init), jax.jit(step)
    keys = jax.ShapeDtypeStruct((num_seeds, 2), jp.uint32)
    shard = state_sharding(jax.eval_shape(init, keys), trainer.mesh, lead=1)
    rep = distributed.replicated(trainer.mesh)
    return (
        jax.jit(init, in_shardings=rep, out_shardings=shard),
        jax.jit(step, in_shardings=(shard,), out_shardings=(shard, rep, rep)),
    )


def seed_halves(trainer: Trainer, abstract: Any):
    """`seed_fns`' step for states like `abstract` ([S] seeds, concrete or abstract) as two
    jitted programs, `rollout(state [S]) -> Rollout [S]` and `learn(state, rollout) -> (state,
    metrics [S], finite)`: learn(ts, rollout(ts)) is step(ts); a stopped seed stays as it is
    (`train.unless_stopped`). With `trainer.mesh`, states laid out by `state_sharding`,
    rollouts by `rollout_sharding`, metrics and flags replicated."""
    num_seeds = abstract.iteration.shape[0]

    def sample(ts):
        return trainer.rollout(ts, rollout_key(ts))

    def rollout_step(ts):  # named: the program's name in profiles and XLA dumps
        if num_seeds == 1:
            return _add_seed_axis(sample(_drop_seed_axis(ts)))
        return jax.vmap(sample)(ts)

    def learn_step(ts, ro):
        if num_seeds == 1:
            ts, metrics = _add_seed_axis(trainer.learn(_drop_seed_axis(ts), _drop_seed_axis(ro)))
        else:
            ts, metrics = jax.vmap(functools.partial(unless_stopped, trainer.learn))(ts, ro)
        return ts, metrics, finite_per_seed(ts.params)

    if trainer.mesh is None:
        return jax.jit(rollout_step), jax.jit(learn_step)
    # the rollout's shapes: one trace, which the sharded jit below lowers without tracing again
    shapes = jax.eval_shape(jax.jit(rollout_step), abstract)
    shard = state_sharding(abstract, trainer.mesh, lead=1)
    ro_shard = rollout_sharding(shapes, trainer.mesh, lead=1)
    rep = distributed.replicated(trainer.mesh)
    return (
        jax.jit(rollout_step, in_shardings=(shard,), out_shardings=ro_shard),
        jax.jit(learn_step, in_shardings=(shard, ro_shard), out_shardings=(shard, rep, rep)),
    )


def compile_halves(
    roll, learn, abstract, lowered: threading.Event | None = None
) -> tuple[Any, float]:
    """`seed_halves`' programs traced and lowered for states like `abstract` (then `lowered`
    is set, also if that fails), then compiled in two threads at once (XLA compiles each
    program on one thread for the most part), as one step `ts -> learn(ts, roll(ts))`, and the
    seconds that took. The rollout's compile starts as soon as it is lowered, while the
    learner is traced."""
    t0 = time.perf_counter()
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        try:
            roll_c = pool.submit(roll.lower(abstract).compile)
            learn_c = pool.submit(learn.lower(abstract, jax.eval_shape(roll, abstract)).compile)
        finally:
            if lowered is not None:
                lowered.set()
        roll_c, learn_c = roll_c.result(), learn_c.result()

    def step(ts):
        return learn_c(ts, roll_c(ts))

    return step, time.perf_counter() - t0
