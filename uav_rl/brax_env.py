"""Brax adapter: the task as a `brax.envs.base.Env`, so brax's trainers run on it unchanged.

    from brax.training.agents.ppo import train as ppo
    env = BraxEnv(split="train")
    with jax_compat():  # brax 0.14 on JAX >= 0.10, see below
        make_policy, params, metrics = ppo.train(
            environment=env, episode_length=env.episode_length, wrap_env_fn=wrap_for_training, ...)

Observation: one flat float32 vector (rows * cols + 2,): the depth image raveled (in [0, 1]),
the heading (rad) and the distance to the goal (m) divided by the arena's side (m).

Action: brax's PPO samples continuous actions in [-1, 1]^action_size (a tanh-squashed Gaussian).
`ActionMode.GRID` (the default) takes 2 of them, (forward, yaw), each mapped to the nearest
command of the paper's grid: forward -1 -> 0 m/s, 0 -> 1 m/s, 1 -> 2 m/s; yaw -1 -> -pi/2 rad/s
... 1 -> pi/2 rad/s. `ActionMode.ARGMAX` takes one number per discrete action (15) and plays the
largest. GRID is the default because it keeps the paper's factored (forward x yaw) grid and the
commands' order: a small change of the Gaussian's mean is a small change of flight, and PPO's
log-probabilities cover 2 numbers rather than 15 of which only the largest counts. (A reasoned
choice: the two have not been compared in training here.)

Episodes: `BraxEnv.done` is termination only (goal, collision, non-finite physics); the time limit
is the trainer's `episode_length`, as brax's `EpisodeWrapper` expects (its `truncation` flag marks
time-limit ends, which PPO does not treat as terminal). `BraxEnv.step` never resets.

Two ways to wrap it for training:
- brax's default (`wrap_env_fn=None`): `VmapWrapper`, `EpisodeWrapper`, `AutoResetWrapper`.
  Correct, but brax's auto-reset returns each env to the state of its first reset: every episode
  of env i flies the same start and goal.
- `wrap_for_training` (recommended): the same `info` layout (`steps`, `truncation`,
  `episode_done`, `episode_metrics`), with `uav_rl.AutoReset` drawing a new start and goal for
  every episode and rendering one depth image per step.

brax 0.14's trainers call `jax.device_put_replicated`, which JAX 0.10 removed (google/brax#671):
run them inside `with jax_compat():`, which puts back JAX's documented replacement for the call.
"""

from __future__ import annotations

import contextlib
import enum
from collections.abc import Iterator
from typing import Any

import jax
import jax.numpy as jp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from uav_rl import extras, task

try:
    from brax.envs.base import Env as BraxBaseEnv
    from brax.envs.base import State as BraxState
    from brax.envs.base import Wrapper
except ImportError as _e:
    raise extras.missing("brax", "the Brax env (uav_rl.brax_env)", _e) from _e
from uav_rl.config import EnvConfig
from uav_rl.env import AutoReset, Env, make_env
from uav_rl.env import State as UavState
from uav_rl.ppo import networks

METRICS = tuple(flag for name, flag in task.OUTCOMES.items() if name != "timeout")
"""Per-step metrics, the outcome flags of `task.OUTCOMES` (float32 0/1 of the ending step) but
the env's time limit, which is not brax's (the trainer's `episode_length` is); brax sums them
over an episode, so `episode/goal_reached` is the success rate of the episodes that ended."""


class ActionMode(enum.StrEnum):
    """How a continuous brax action becomes one of the env's discrete actions."""

    GRID = "grid"
    """2 numbers in [-1, 1], (forward, yaw), each rounded to the nearest grid command."""
    ARGMAX = "argmax"
    """One number per discrete action; the largest one is played."""


def flatten_obs(obs: dict[str, jax.Array], config: EnvConfig) -> jax.Array:
    """(..., rows * cols + 2) float32: depth raveled, heading (rad), and distance (m) divided by
    the arena side (m): the trainer's own network input (`ppo.networks.flatten_obs`)."""
    return networks.flatten_obs(obs, 2 * config.half_extent_m)


class BraxEnv(BraxBaseEnv):
    """The task as a brax env. `pipeline_state` is the `uav_rl.State` of the JAX env.

    Args:
        env: the JAX env; None builds `uav_rl.make_env(**make_env_kwargs)`.
        action_mode: `ActionMode.GRID` (action_size 2) or `ActionMode.ARGMAX` (action_size 15).
        **make_env_kwargs: `split="test"` or any `EnvConfig` field, when `env` is None.
    """

    def __init__(
        self,
        env: Env | None = None,
        *,
        action_mode: ActionMode | str = ActionMode.GRID,
        **make_env_kwargs,
    ):
        if env is not None and make_env_kwargs:
            raise ValueError(f"pass an env or make_env keywords, not both; got {make_env_kwargs}")
        self.env = env if env is not None else make_env(**make_env_kwargs)
        try:
            self.action_mode = ActionMode(action_mode)
        except ValueError:
            allowed = [m.value for m in ActionMode]
            raise ValueError(f"action_mode must be one of {allowed}; got {action_mode!r}") from None
        cfg = self.env.config
        self._n_forward, self._n_yaw = len(cfg.forward_speeds_m_s), len(cfg.yaw_rates_rad_s)

    @property
    def config(self) -> EnvConfig:
        return self.env.config

    @property
    def episode_length(self) -> int:
        """The env's time limit in steps: pass it as the trainer's `episode_length`."""
        return self.config.max_episode_steps

    @property
    def observation_size(self) -> int:
        return self.config.obs_size

    @property
    def action_size(self) -> int:
        return 2 if self.action_mode is ActionMode.GRID else self.config.num_actions

    @property
    def backend(self) -> str:
        return "mjx"

    def discrete_action(self, action: jax.Array) -> jax.Array:
        """(..., action_size) continuous action -> (...) int32 action index."""
        if self.action_mode is ActionMode.ARGMAX:
            return jp.argmax(action, axis=-1).astype(jp.int32)
        a = jp.clip(action, -1.0, 1.0)
        fwd = jp.round((a[..., 0] + 1) / 2 * (self._n_forward - 1)).astype(jp.int32)
        yaw = jp.round((a[..., 1] + 1) / 2 * (self._n_yaw - 1)).astype(jp.int32)
        return fwd * self._n_yaw + yaw

    def metrics(self, info: dict[str, Any]) -> dict[str, jax.Array]:
        return {k: info[k] for k in METRICS}

    def reset(self, rng: jax.Array) -> BraxState:
        inner = self.env.reset(rng)
        return self._wrap(inner, inner.done, {})

    def step(self, state: BraxState, action: jax.Array) -> BraxState:
        inner = self.env.step(state.pipeline_state, self.discrete_action(action))
        # The time limit is the trainer's (EpisodeWrapper): the env's own truncation is no end.
        done = inner.done * (1 - inner.info["truncated"])
        return self._wrap(inner, done, state.info)

    def _wrap(self, inner: UavState, done: jax.Array, info: dict[str, Any]) -> BraxState:
        return BraxState(
            pipeline_state=inner,
            obs=flatten_obs(inner.obs, self.config),
            reward=inner.reward,
            done=done,
            metrics=self.metrics(inner.info),
            info=info,
        )


class TrainingWrapper(Wrapper):
    """Batched `BraxEnv` for brax's trainers, in place of `brax.envs.training.wrap`.

    reset(rng (N, 2)) and step(state, action (N, action_size)) run N envs under one vmap. An
    episode ends on termination or after `episode_length` steps; on that step `uav_rl.AutoReset`
    starts a new episode from a new start and goal (drawn from the env's own RNG), while `reward`,
    `done` and `metrics` stay those of the ending step. `info` has what brax's `EpisodeWrapper`
    gives: `steps` (of the episode that the step belongs to), `truncation` (1.0 on a time-limit
    end), `episode_done`, and `episode_metrics` (`sum_reward`, `length` and the `METRICS`, summed
    over the current episode; on a `done` step, the ended episode's totals).
    """

    def __init__(self, env: BraxEnv, episode_length: int):
        if not isinstance(env, BraxEnv):
            raise TypeError(f"env must be a uav_rl BraxEnv; got {type(env).__name__}")
        if episode_length != env.config.max_episode_steps:
            inner = Env(env.config.replace(max_episode_steps=episode_length))
            env = BraxEnv(inner, action_mode=env.action_mode)
        super().__init__(env)
        self._auto = AutoReset(env.env, final_obs=False)

    def reset(self, rng: jax.Array) -> BraxState:
        return jax.vmap(self._reset)(rng)

    def step(self, state: BraxState, action: jax.Array) -> BraxState:
        return jax.vmap(self._step)(state, action)

    def _reset(self, rng: jax.Array) -> BraxState:
        inner = self._auto.reset(rng)
        zero = jp.zeros((), jp.float32)
        metrics = self.env.metrics(inner.info)
        info = {
            "steps": zero,
            "truncation": zero,
            "episode_done": zero,
            "episode_metrics": {"sum_reward": zero, "length": zero, **{k: zero for k in metrics}},
        }
        return BraxState(inner, flatten_obs(inner.obs, self.env.config), zero, zero, metrics, info)

    def _step(self, state: BraxState, action: jax.Array) -> BraxState:
        inner = self._auto.step(state.pipeline_state, self.env.discrete_action(action))
        metrics = self.env.metrics(inner.info)
        # As EpisodeWrapper: totals restart on the step after a done.
        keep = 1 - state.info["episode_done"]
        totals = state.info["episode_metrics"]
        episode_metrics = {
            "sum_reward": totals["sum_reward"] * keep + inner.reward,
            "length": totals["length"] * keep + 1,
            **{k: totals[k] * keep + metrics[k] for k in metrics},
        }
        info = {
            **state.info,
            "steps": inner.info["final_steps"].astype(jp.float32),
            "truncation": inner.info["truncated"],
            "episode_done": inner.done,
            "episode_metrics": episode_metrics,
        }
        obs = flatten_obs(inner.obs, self.env.config)
        return BraxState(inner, obs, inner.reward, inner.done, metrics, info)


def wrap_for_training(
    env: BraxEnv,
    episode_length: int | None = None,
    action_repeat: int = 1,
    randomization_fn=None,
) -> TrainingWrapper:
    """`wrap_env_fn` for brax's trainers: `TrainingWrapper(env, episode_length)`.

    `episode_length` None means the env's `max_episode_steps`. Only `action_repeat=1` and no
    `randomization_fn` (brax's domain randomisation edits a brax `System`, which this env has
    not) are supported."""
    if action_repeat != 1:
        raise ValueError(f"action_repeat must be 1; got {action_repeat!r}")
    if randomization_fn is not None:
        raise ValueError("randomization_fn is not supported (the env has no brax System)")
    length = env.config.max_episode_steps if episode_length is None else episode_length
    if not isinstance(length, int | np.integer) or length < 1:
        raise ValueError(f"episode_length must be an int >= 1; got {episode_length!r}")
    return TrainingWrapper(env, int(length))


def _device_put_replicated(x: Any, devices: list) -> Any:
    # JAX's documented drop-in for the removed function (docs.jax.dev, migrate_pmap.html).
    sharding = NamedSharding(Mesh(np.array(devices), ("x",)), PartitionSpec("x"))
    return jax.tree.map(lambda y: jax.device_put(jp.stack([y] * len(devices)), sharding), x)


@contextlib.contextmanager
def jax_compat() -> Iterator[None]:
    """Within the block, `jax.device_put_replicated` exists (brax 0.14 needs it; JAX >= 0.10
    removed it). A no-op where JAX still has it; the attribute is removed again on exit."""
    if hasattr(jax, "device_put_replicated"):
        yield
        return
    jax.device_put_replicated = _device_put_replicated
    try:
        yield
    finally:
        del jax.device_put_replicated
