"""Acting: the policy steps the envs and the steps become the iteration's `Rollout`.

complete_episodes: the buffer's first C rows are the carried steps of each env's unfinished
episode, then chunks of `chunk_steps` new rows until the episodes that ended in the window sum to
>= train_batch_size steps (at most T_max rows); the steps of the episode still running at the
end are the next iteration's carry. truncate_episodes: T = train_batch_size / N rows, the tail
bootstrapped from the value of the last observation.

With memory (`PPOConfig.memory`, truncate_episodes only), the networks' hidden state travels
with the env states: each step feeds it the observation, and where the step ended an episode
it restarts from zeros for the next episode's first observation. A truncation bootstraps from
the value of its final observation fed after the step's own hidden state (the state the
episode would have gone on with), and the tail from the last observation's after the last
row's.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jp
from jax.sharding import PartitionSpec as P

from uav_rl.env import State
from uav_rl.ppo import networks as nets
from uav_rl.ppo.distributed import AXIS, constrain
from uav_rl.ppo.state import Learner, Rollout, TrainState, Transition
from uav_rl.task import OUTCOMES


def on_envs(spec: Learner, tree):
    """`tree` with its leading env axis (N, ...) split over the devices."""
    return constrain(spec.mesh, P(AXIS), tree)


def on_rows_envs(spec: Learner, tree):
    """`tree` [rows, N, ...] with its env axis split over the devices."""
    return constrain(spec.mesh, P(None, AXIS), tree)


def empty_transitions(spec: Learner, rows: int) -> Transition:
    """[rows, N] zeros (actions int32)."""
    n = spec.num_envs

    def zeros(*shape):
        return jp.zeros((rows, n, *shape), jp.float32)

    return Transition(
        obs=zeros(spec.obs_size),
        action=jp.zeros((rows, n), jp.int32),
        logits=zeros(spec.env.num_actions),
        **{k: zeros() for k in Transition._fields[3:]},
    )


def flat_obs(spec: Learner, obs) -> jax.Array:
    """(..., D) the network's input of an observation dict (...)."""
    return nets.flatten_obs(obs, spec.config.ppo.distance_scale_m)


def step_envs(env, state: State, action: jax.Array) -> State:
    """One step of a batch of envs (N,): `env.step_batch` where the env has it (`AutoReset`:
    each image rendered once, the terminal ones only where an episode ended), else
    `vmap(env.step)` (a test's fake)."""
    batch = getattr(env, "step_batch", None)
    return batch(state, action) if batch is not None else jax.vmap(env.step)(state, action)


def env_step(spec: Learner, params, env_state: State, key: jax.Array) -> tuple[State, Transition]:
    """One step of every env (N,) by the policy with `params`: the next states and the step's
    `Transition` row (N,)."""
    networks = spec.networks
    x = flat_obs(spec, env_state.obs)  # (N, D)
    logits = networks.logits(params, x)
    value = networks.value(params, x)
    action = nets.sample_action(key, logits)
    nxt = on_envs(spec, step_envs(spec.env, env_state, action))
    info = nxt.info
    if spec.config.bootstrap_truncated:
        trunc_value = networks.value(params, flat_obs(spec, info["final_obs"])) * info["truncated"]
    else:
        trunc_value = jp.zeros_like(value)
    return nxt, transition(x, action, logits, value, nxt, trunc_value)


def transition(
    x: jax.Array,
    action: jax.Array,
    logits: jax.Array,
    value: jax.Array,
    nxt: State,
    trunc_value: jax.Array,
) -> Transition:
    """The `Transition` row (N,) of a step from observations x (N, D) by `action` (N,) to the
    env states `nxt` (N,)."""
    info, done = nxt.info, nxt.done
    return Transition(
        obs=x,
        action=action,
        logits=logits,
        value=value,
        reward=nxt.reward,
        done=done,
        trunc_value=trunc_value,
        ep_return=info["final_return"] * done,
        ep_length=info["final_steps"].astype(jp.float32) * done,
        **{name: info[flag] * done for name, flag in OUTCOMES.items()},
    )


def recurrent_env_step(
    spec: Learner, params, c: tuple[State, nets.Hidden], key: jax.Array
) -> tuple[tuple[State, nets.Hidden], Transition]:
    """`env_step` of networks with memory: from the env states (N,) and the hidden state (N, G)
    each, the next of both (zeros where the step ended an episode) and the step's row (N,)."""
    env_state, hidden = c
    networks = spec.networks
    x = flat_obs(spec, env_state.obs)  # (N, D)
    hidden, logits, value = networks.step(params, hidden, x)
    action = nets.sample_action(key, logits)
    nxt = on_envs(spec, step_envs(spec.env, env_state, action))
    info = nxt.info
    if spec.config.bootstrap_truncated:
        final = flat_obs(spec, info["final_obs"])
        trunc_value = networks.value_step(params, hidden["value"], final)[1] * info["truncated"]
    else:
        trunc_value = jp.zeros_like(value)
    hidden = on_envs(spec, nets.reset_where(nxt.done, hidden))
    return (nxt, hidden), transition(x, action, logits, value, nxt, trunc_value)


def scan_steps(
    spec: Learner, params, env_state: State, key: jax.Array, length: int
) -> tuple[State, Transition]:
    """`length` env steps: the states after them and their rows [length, N]."""
    step = functools.partial(env_step, spec, params)
    return jax.lax.scan(step, env_state, jax.random.split(key, length))


def scan_recurrent_steps(
    spec: Learner, params, env_state: State, hidden: nets.Hidden, key: jax.Array, length: int
) -> tuple[tuple[State, nets.Hidden], Transition]:
    """`scan_steps` of networks with memory: the env and hidden states after `length` steps
    and their rows [length, N]."""
    step = functools.partial(recurrent_env_step, spec, params)
    return jax.lax.scan(step, (env_state, hidden), jax.random.split(key, length))


def rollout(spec: Learner, ts: TrainState, key: jax.Array) -> Rollout:
    """The iteration's samples by the policy of `ts.params`, drawn with `key`."""
    if spec.config.batch_mode == "complete_episodes":
        return rollout_complete(spec, ts, key)
    return rollout_truncate(spec, ts, key)


def _batch_short(spec: Learner, c) -> jax.Array:
    """Whether complete_episodes' window needs another chunk."""
    _, _, t, valid, _ = c
    return (valid < spec.config.train_batch_size) & (t < spec.new_rows)


def _add_chunk(spec: Learner, params, c):
    """complete_episodes: one chunk of `chunk_steps` new rows into the buffer."""
    env_state, buf, t, valid, key = c
    chunk_steps = spec.config.chunk_steps
    key, k = jax.random.split(key)
    env_state, chunk = scan_steps(spec, params, env_state, k, chunk_steps)
    buf = jax.tree.map(
        lambda b, x: jax.lax.dynamic_update_slice_in_dim(b, x, spec.carry_rows + t, 0),
        buf,
        on_rows_envs(spec, chunk),
    )
    # ep_length is the whole episode's length, carried steps included.
    valid = valid + jp.sum(chunk.ep_length).astype(jp.int32)
    return env_state, buf, t + chunk_steps, valid, key


def rollout_complete(spec: Learner, ts: TrainState, key: jax.Array) -> Rollout:
    """complete_episodes' rollout: carried rows, then chunks until the batch is full."""
    c_rows, t_max, n = spec.carry_rows, spec.new_rows, spec.num_envs
    buf = jax.tree.map(
        lambda z, c: z.at[:c_rows].set(c), empty_transitions(spec, spec.rows), ts.carry
    )
    buf = on_rows_envs(spec, buf)
    init_c = (ts.env_state, buf, jp.int32(0), jp.int32(0), key)
    env_state, buf, t, _, _ = jax.lax.while_loop(
        functools.partial(_batch_short, spec),
        functools.partial(_add_chunk, spec, ts.params),
        init_c,
    )
    new_rows = jp.broadcast_to((jp.arange(t_max) < t)[:, None], (t_max, n))
    present = jp.concatenate([ts.carry_present, new_rows])
    ended = jax.lax.cummax(buf.done, axis=0, reverse=True) > 0
    unfinished = present & ~ended
    start = t  # rows [t, t + C) = the last C filled rows
    carry_present = jax.lax.dynamic_slice_in_dim(unfinished, start, c_rows, 0)
    carry = jax.tree.map(
        lambda x: where_rows(carry_present, jax.lax.dynamic_slice_in_dim(x, start, c_rows, 0)),
        buf,
    )
    return Rollout(env_state, buf, present & ended, jp.zeros((n,)), carry, carry_present, t * n)


def rollout_truncate(spec: Learner, ts: TrainState, key: jax.Array) -> Rollout:
    """truncate_episodes' rollout: T rows of every env, the value of the last observation."""
    if nets.is_recurrent(spec.networks):
        return rollout_recurrent(spec, ts, key)
    env_state, buf = scan_steps(spec, ts.params, ts.env_state, key, spec.new_rows)
    last_value = spec.networks.value(ts.params, flat_obs(spec, env_state.obs))
    mask = jp.ones((spec.rows, spec.num_envs), bool)
    steps = jp.int32(spec.new_rows * spec.num_envs)
    return Rollout(env_state, buf, mask, last_value, ts.carry, ts.carry_present, steps)


def rollout_recurrent(spec: Learner, ts: TrainState, key: jax.Array) -> Rollout:
    """`rollout_truncate` of networks with memory, from the hidden state `ts.hidden`; the tail's
    value is the last observation's after the last row's hidden state, and the hidden state
    after the last row is the rollout's."""
    (env_state, hidden), buf = scan_recurrent_steps(
        spec, ts.params, ts.env_state, ts.hidden, key, spec.new_rows
    )
    x = flat_obs(spec, env_state.obs)
    last_value = spec.networks.value_step(ts.params, hidden["value"], x)[1]
    mask = jp.ones((spec.rows, spec.num_envs), bool)
    steps = jp.int32(spec.new_rows * spec.num_envs)
    return Rollout(env_state, buf, mask, last_value, ts.carry, ts.carry_present, steps, hidden)


def where_rows(keep: jax.Array, x: jax.Array) -> jax.Array:
    """x [R, N, ...] where keep (R, N), else 0."""
    return jp.where(keep.reshape(keep.shape + (1,) * (x.ndim - 2)), x, jp.zeros_like(x))
