"""Evaluation: run a fixed number of whole episodes of a policy and summarise their outcomes.

Each episode runs in its own env slot of a vmapped batch, inside one jitted `lax.scan` over
`max_episode_steps` control steps; a slot freezes on the step its episode ends (the done step's
state and info are kept), and the scan skips the physics once every slot is done. Episode `i`
depends only on `jax.random.fold_in(key, i)`: not on the number of episodes or the batch size.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jp
import numpy as np

from uav_rl import planner, task
from uav_rl.env import INVALID_ACTION, Env, State

EVAL_KEY = 0
"""Evaluation episode i is drawn from fold_in(jax.random.key(EVAL_KEY), i): the same test
starts, goals and worlds for every run, every command's default `--eval-key` and the baselines."""


class StatefulAct(NamedTuple):
    """An act function with memory, for `run_episodes` (a policy with a GRU): each episode's
    carry starts as `initial_carry()` (a pytree for one env) and every step is `step(carry,
    state, key[, params]) -> (carry, action)` () int32, the carry handed on to the next step
    of the same episode."""

    initial_carry: Callable[[], Any]
    step: Callable[..., tuple[Any, jax.Array]]


ActFn = Callable[..., jax.Array] | StatefulAct
"""`act_fn(state, key) -> action` () int32 for one env, or `act_fn(state, key, params)` when
`run_episodes` gets per-episode `act_params` or shared `policy_params`; or a `StatefulAct`,
whose step takes and returns the episode's carry besides."""

EPISODE_NAMES = {name: "goal_reached" if name == "goal" else name for name in task.OUTCOMES}
"""Outcome (`task.OUTCOMES`' report name) -> its key in `run_episodes`' arrays: the report name,
but for the goal, which every reader of the episode arrays knows as "goal_reached"."""

OUTCOME_KEYS = {EPISODE_NAMES[name]: flag for name, flag in task.OUTCOMES.items()}
"""Outcome key in the episode arrays -> the env's info flag."""


def outcome_name(episodes: dict[str, np.ndarray], i: int) -> str:
    """The report name (`task.OUTCOMES`: goal, collision, timeout, nonfinite) of the outcome of
    episode `i` of `run_episodes`' arrays."""
    return next(name for name, key in EPISODE_NAMES.items() if episodes[key][i])


def _select(done: jax.Array, old, new):
    """Per-slot pick: `old` where done (B,), else `new`, for pytrees with leading axis B."""

    def pick(a, b):
        return jp.where(done.reshape(done.shape + (1,) * (a.ndim - 1)), a, b)

    return jax.tree.map(pick, old, new)


@functools.partial(jax.jit, static_argnums=(0,))
def _reset_episodes(env: Env, key: jax.Array, idx: jax.Array) -> tuple[State, jax.Array]:
    """The reset states [B] and act keys (B,) of episodes `idx` (B,): episode i resets from and
    acts with the two keys split from fold_in(key, i). One program, keys and resets together."""
    keys = jax.vmap(jax.random.fold_in, (None, 0))(key, idx)
    reset_keys, act_keys = jax.vmap(jax.random.split, out_axes=1)(keys)  # (B,) each
    return jax.vmap(env.reset)(reset_keys), act_keys


RECORDABLE = {
    "qpos": lambda s: s.data.qpos,
    "depth": lambda s: s.obs["depth"],
    "action": lambda s: s.info["prev_action"],
}
"""What `_rollout` can record of every state (B,): the quad's qpos (B, 7), the depth image
(B, H, W) and the action (B,) that led to it (-1 in a reset state)."""


@functools.partial(jax.jit, static_argnums=(0, 1, 2))
def _rollout(
    env: Env,
    act_fn: ActFn,
    record: tuple[str, ...],
    state: State,
    act_keys: jax.Array,
    params: Any,
    shared: Any,
) -> tuple[State, dict[str, jax.Array], jax.Array]:
    """Runs the batch (B,) to the end of every episode. Returns the frozen final states,
    {name: (T + 1, B, ...)} of each of `record` (names of `RECORDABLE`) in the reset states and
    after each step, and the number of steps (B,) int32 of each episode that the env flew as
    hovers for an invalid action (`INVALID_ACTION`). A `StatefulAct`'s carry (B, ...) travels
    beside the states, frozen with them."""
    initial, act = _with_carry(act_fn)
    if shared is not None:  # one pytree for every episode: not batched
        one = lambda c, s, k, _: act(c, s, k, shared)
    else:
        one = act if params is not None else lambda c, s, k, _: act(c, s, k)
    batched_act = jax.vmap(one)
    # vmap(env.step), with the batch's renders culled where the config says so
    step = getattr(env, "step_batch", None) or jax.vmap(env.step)
    recorded = lambda s: {name: RECORDABLE[name](s) for name in record}

    def advance(carry, t):
        state, memory, invalid = carry
        keys = jax.vmap(jax.random.fold_in, (0, None))(act_keys, t)
        next_memory, action = batched_act(memory, state, keys, params)
        nxt = step(state, action)
        frozen = state.done > 0
        invalid = invalid + (~frozen & (nxt.info[INVALID_ACTION] > 0)).astype(jp.int32)
        return _select(frozen, state, nxt), _select(frozen, memory, next_memory), invalid

    def body(carry, t):
        done = jp.all(carry[0].done > 0)
        carry = jax.lax.cond(done, lambda c, _: c, advance, carry, t)
        return carry, recorded(carry[0])

    invalid = jp.zeros(state.done.shape, jp.int32)
    batch = state.done.shape[0]
    memory = jax.tree.map(lambda x: jp.broadcast_to(x, (batch, *jp.shape(x))), initial())
    steps = jp.arange(env.config.max_episode_steps)
    (final, _, invalid), path = jax.lax.scan(body, (state, memory, invalid), steps)
    first = recorded(state)
    return final, {k: jp.concatenate([first[k][None], path[k]]) for k in record}, invalid


def _stateless_carry() -> tuple[()]:
    return ()


def _with_carry(act_fn: ActFn) -> tuple[Callable[[], Any], Callable[..., Any]]:
    """(initial_carry, step) of `act_fn` as a `StatefulAct`'s; an act function without memory
    carries the empty pytree (), which adds nothing to the compiled rollout."""
    if isinstance(act_fn, StatefulAct):
        return act_fn.initial_carry, act_fn.step

    def step(carry: tuple[()], state: State, key: jax.Array, *params: Any):
        return carry, act_fn(state, key, *params)

    return _stateless_carry, step


def _batches(env: Env, key: jax.Array, num_episodes: int, batch_size: int):
    """Yields (first, idx (B,), reset state [B], act keys (B,)) per batch of B =
    min(batch_size, N) episodes; episode i resets from and acts with keys split from
    fold_in(key, i), and the last batch is padded with repeats of episode N - 1."""
    batch = min(batch_size, num_episodes)
    for first in range(0, num_episodes, batch):
        idx = np.minimum(np.arange(first, first + batch), num_episodes - 1).astype(np.int32)
        yield first, idx, *_reset_episodes(env, key, idx)


def run_episodes(
    env: Env,
    act_fn: ActFn,
    key: jax.Array,
    num_episodes: int,
    record_trajectory: bool = False,
    *,
    record_depth: bool = False,
    record_actions: bool = False,
    act_params: Any = None,
    policy_params: Any = None,
    batch_size: int = 2048,
) -> dict[str, np.ndarray]:
    """Runs exactly `num_episodes` episodes of `act_fn` (a function, or a `StatefulAct` whose
    carry each episode starts afresh and hands from step to step), `batch_size` at a time (the
    last batch is padded with repeats, then cut): a test set of up to `batch_size` episodes is
    one batch, one compiled program whatever its policy, and on a GPU as fast as one episode's
    steps.

    `act_params`, optional, is either a pytree of per-episode arrays with leading axis
    `num_episodes`, or a host function `(start (B, 3), goal (B, 3), world) -> pytree` with
    leading axis B (`world`: the batch's `worlds.World`, host arrays), called on each batch after
    its reset (e.g. to plan paths); a single env's slice is passed to
    `act_fn(state, key, params)`. `policy_params`, optional instead, is one pytree passed
    whole to `act_fn(state, key, policy_params)` for every episode (e.g. a network's params:
    one compiled rollout then serves every policy of that network). Compiled functions are
    cached per (env, act_fn), so keep the same `act_fn` object across calls.

    Returns NumPy arrays with leading axis N = num_episodes: `goal_reached`, `collision`,
    `timeout`, `nonfinite` (bool, the outcome of the ending step), `length` (int, control steps),
    `return`, `path_length` (m, horizontal), `start`, `goal` (N, 3) m, `world_id` (N,) int
    (`worlds.world_from_id`; -1 for the fixed layout), `invalid_actions` (N,) int, the steps
    on which `act_fn` gave an action out of [0, num_actions), which the env flew as hovers
    (`Env.advance`: 0 for any policy that keeps to the range); with `record_trajectory`
    also `qpos` (N, T + 1, 7), the quad's free joint in the reset state and after each step
    (frozen after the end), its `xy` (N, T + 1, 2) m, and `valid` (N, T + 1) bool, true up to
    and including the ending step; with `record_depth` too, `depth` (N, T + 1, H, W), the
    observed depth images of the same states (in [0, 1]: z-depth / max_range_m), which is what
    a video of the episodes needs (`uav_rl.render`); with `record_actions` too, `action`
    (N, T + 1) int32, the action that led to each of those states (-1 in the reset state;
    what a flight log needs, `uav_rl.record`).
    """
    if (record_depth or record_actions) and not record_trajectory:
        raise ValueError(
            "record_depth and record_actions record along the trajectory: give "
            "record_trajectory too"
        )
    record = ("qpos", "depth") if record_depth else ("qpos",) if record_trajectory else ()
    record += ("action",) if record_actions else ()
    if act_params is not None and policy_params is not None:
        raise ValueError("give act_params (per episode) or policy_params (shared), not both")
    if num_episodes < 1 or batch_size < 1:
        raise ValueError(
            f"num_episodes and batch_size must be >= 1; got {num_episodes}, {batch_size}"
        )
    chunks = []
    for first, idx, state, batch_act_keys in _batches(env, key, num_episodes, batch_size):
        if callable(act_params):
            params = act_params(
                np.asarray(state.info["start"]),
                np.asarray(state.info["goal"]),
                jax.device_get(state.info["world"]),
            )
        elif act_params is not None:
            params = jax.tree.map(lambda x, idx=idx: jp.asarray(x)[idx], act_params)
        else:
            params = None
        final, path, invalid = _rollout(
            env, act_fn, record, state, batch_act_keys, params, policy_params
        )
        info = jax.device_get(final.info)
        out = {name: info[flag] > 0 for name, flag in OUTCOME_KEYS.items()}
        out.update(
            length=info["steps"],
            **{"return": info["return"]},
            path_length=info["path_length"],
            start=info["start"],
            goal=info["goal"],
            world_id=info["world"].id,
            invalid_actions=np.asarray(invalid),
        )
        for name, values in jax.device_get(path).items():  # (T + 1, B, ...) -> (B, T + 1, ...)
            out[name] = np.swapaxes(values, 0, 1)
        if record_trajectory:
            out["xy"] = out["qpos"][..., :2]
            t = np.arange(out["xy"].shape[1])
            out["valid"] = t[None] <= out["length"][:, None]
        chunks.append({k: v[: num_episodes - first] for k, v in out.items()})
    return {k: np.concatenate([c[k] for c in chunks]) for k in chunks[0]}


def warm_up(
    env: Env,
    act_fn: ActFn,
    key: jax.Array,
    num_episodes: int,
    *,
    policy_params: Any,
    batch_size: int = 2048,
    on_episodes: Callable[[dict[str, np.ndarray]], Any] | None = None,
) -> dict[str, np.ndarray]:
    """Compiles what `run_episodes(env, act_fn, key, num_episodes, policy_params=...)` runs
    (its resets and its rollout, for any params of the same structure) without flying: the
    rollout starts from states marked done, so its scan skips every step. Returns the episodes'
    `start`, `goal` (N, 3) and `world_id` (N,), all that `shortest_paths` reads, and passes them
    to `on_episodes` first, before the rollout compiles (e.g. to start planning them). Run it in
    a thread while something else keeps the device busy (training), and the evaluation after
    finds everything compiled."""
    out = []
    for first, _, state, keys in _batches(env, key, num_episodes, batch_size):
        info = jax.device_get(state.info)
        out.append({"start": info["start"], "goal": info["goal"], "world_id": info["world"].id})
        out[-1] = {k: v[: num_episodes - first] for k, v in out[-1].items()}
        last = state.replace(done=jp.ones_like(state.done)), keys  # any batch compiles it
    episodes = {k: np.concatenate([c[k] for c in out]) for k in out[0]}
    if on_episodes is not None:
        on_episodes(episodes)
    final, _, _ = _rollout(env, act_fn, (), *last, None, policy_params)
    jax.block_until_ready(final.done)
    return episodes


def shortest_paths(env: Env, episodes: dict[str, Any], workers: int | None = None) -> np.ndarray:
    """(N,) the SPL reference of each episode of `run_episodes`: the shortest horizontal path
    (m) from its start to within the goal radius of its goal, among its own world's obstacles
    inflated by the quad's radius (`planner`). Where no such path exists (obstacles that touch
    can wall a goal in) the straight-line distance stands in, a lower bound of any path.
    Sampled worlds are planned one by one, over `workers` processes when there are many
    (`Worlds.plan`)."""
    cfg = env.config
    start, goal = np.asarray(episodes["start"])[:, :2], np.asarray(episodes["goal"])[:, :2]
    paths = env.worlds.plan(start, goal, episodes["world_id"], cfg.quad_radius_m, 0.0, workers)
    straight = np.linalg.norm(goal - start, axis=-1)
    lengths = np.array(
        [
            planner.path_length(p) if p is not None else d
            for p, d in zip(paths, straight, strict=True)
        ]
    )
    return lengths - cfg.goal_radius_m


def summarize_by_family(
    episodes: dict[str, np.ndarray],
    families: np.ndarray,
    shortest_path: np.ndarray | None = None,
) -> dict[str, dict[str, Any]]:
    """`summarize` of each family's episodes apart, {family: summary} in order of first
    appearance; `families` (N,) names each episode's (`worlds.family_names(episodes
    ["world_id"], env.config.world)`: a mixture's world ids say theirs)."""
    families = np.asarray(families)
    out = {}
    for name in dict.fromkeys(families.tolist()):
        mine = families == name
        sub = {k: np.asarray(v)[mine] for k, v in episodes.items()}
        out[name] = summarize(sub, None if shortest_path is None else shortest_path[mine])
    return out


def wilson_interval(successes: float, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval (lo, hi) for a rate of `successes` out of `n` trials;
    z = 1.96 gives 95 %."""
    if n <= 0:
        raise ValueError(f"n must be > 0; got {n}")
    p = successes / n
    centre = p + z * z / (2 * n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    denom = 1 + z * z / n
    return max(0.0, (centre - half) / denom), min(1.0, (centre + half) / denom)


def spl(success: np.ndarray, shortest: np.ndarray, flown: np.ndarray) -> float:
    """Success weighted by (normalised inverse) Path Length (Anderson et al., 2018):
    mean(S_i * l_i / max(p_i, l_i)), S (N,) success 0/1, l (N,) shortest and p (N,) flown path
    lengths (m)."""
    success = np.asarray(success, np.float64)
    shortest = np.asarray(shortest, np.float64)
    flown = np.asarray(flown, np.float64)
    return float(np.mean(success * shortest / np.maximum(flown, shortest)))


def summarize(
    episodes: dict[str, np.ndarray], shortest_path: np.ndarray | None = None
) -> dict[str, Any]:
    """Rates of each outcome of `task.OUTCOMES` with 95 % Wilson intervals (`<outcome>_rate`,
    `<outcome>_rate_ci95` as [lo, hi]), `mean_episode_length` (control steps),
    `mean_path_length` (m), `mean_return`, `num_episodes`, and `spl` when the shortest path
    lengths (N,) m are given."""
    n = len(episodes[EPISODE_NAMES["goal"]])
    out: dict[str, Any] = {"num_episodes": n}
    for name, key in EPISODE_NAMES.items():
        k = int(np.sum(episodes[key]))
        out[f"{name}_rate"] = k / n
        out[f"{name}_rate_ci95"] = list(wilson_interval(k, n))
    out["mean_episode_length"] = float(np.mean(episodes["length"]))
    out["mean_path_length"] = float(np.mean(episodes["path_length"]))
    out["mean_return"] = float(np.mean(episodes["return"]))
    if shortest_path is not None:
        out["spl"] = spl(episodes[EPISODE_NAMES["goal"]], shortest_path, episodes["path_length"])
    return out
