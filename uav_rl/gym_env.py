"""Gymnasium adapters: `OpenSpaceEnv` (one env) and `OpenSpaceVectorEnv` (N envs in one jitted,
vmapped call), both backed by the pure JAX env of `uav_rl.env`.

`import uav_rl` registers them as "uav_rl/OpenSpace-v0" where Gymnasium is installed:

    env = gymnasium.make("uav_rl/OpenSpace-v0", split="test")
    envs = gymnasium.make_vec("uav_rl/OpenSpace-v0", num_envs=64,
                              vectorization_mode="vector_entry_point")

Every keyword reaches `uav_rl.make_env` (`split`, or any `EnvConfig` field). Note that
`gymnasium.make(..., max_episode_steps=n)` is taken by `make` itself (a `TimeLimit` wrapper); the
env's own limit is `EnvConfig.max_episode_steps` (400), which `make_vec` passes through.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jp
import mujoco
import numpy as np

from uav_rl import extras

try:
    import gymnasium
    from gymnasium import spaces
    from gymnasium.vector import AutoresetMode
    from gymnasium.vector.utils import batch_space
except ImportError as _e:
    raise extras.missing("gym", "the Gymnasium env (uav_rl.gym_env)", _e) from _e

from uav_rl.config import EnvConfig
from uav_rl.env import OUTCOME_FLAGS, AutoReset, Env, State, make_config

ENV_ID = "uav_rl/OpenSpace-v0"


class _Compiled(NamedTuple):
    """One env and its jitted functions, shared by every adapter built on the same config."""

    env: Env
    reset: Any  # key (2,) -> State
    step: Any  # (State, action () int32) -> State
    vreset: Any  # keys (N, 2) -> batched AutoReset State
    vstep: Any  # (batched State, actions (N,) int32) -> batched State


@functools.lru_cache(maxsize=8)
def _compiled(config: EnvConfig) -> _Compiled:
    # jax.jit caches compilations per function object: building them once per config means a
    # second `gymnasium.make` of the same task reuses the first one's executables.
    env = Env(config)
    auto = AutoReset(env, final_obs=True)
    return _Compiled(
        env,
        jax.jit(env.reset),
        jax.jit(env.step),
        jax.jit(jax.vmap(auto.reset)),
        jax.jit(auto.step_batch),
    )


def _config(config: EnvConfig | None, overrides: dict[str, Any]) -> EnvConfig:
    # What `make_env(config, **overrides)` would build, without building a scene to learn it.
    return make_config(config, **overrides)


def observation_space(config: EnvConfig) -> spaces.Dict:
    """The Dict space of one observation: depth (rows, cols) in [0, 1], heading () rad in
    [-pi, pi], distance () m in [0, inf); and prev_action (A,) one-hot in {0, 1} where the
    config observes it."""
    f32 = np.float32
    parts = {
        "depth": spaces.Box(0.0, 1.0, (config.image_rows, config.image_cols), f32),
        "heading": spaces.Box(-f32(np.pi), f32(np.pi), (), f32),
        "distance": spaces.Box(0.0, np.inf, (), f32),
    }
    if config.obs_prev_action:
        parts["prev_action"] = spaces.Box(0.0, 1.0, (config.num_actions,), f32)
    return spaces.Dict(parts)


def _to_numpy(obs: dict[str, Any]) -> dict[str, np.ndarray]:
    # Fresh, writable float32 arrays: callers may keep or modify what they get.
    return {k: np.array(v, dtype=np.float32) for k, v in obs.items()}


def _key(seed: int | None, np_random: np.random.Generator) -> jax.Array:
    """PRNGKey(seed) for a 32-bit seed (PRNGKey keeps only 32 bits); otherwise a key drawn from
    `np_random`, which gymnasium has seeded with `seed` where one was given."""
    if seed is not None and 0 <= seed < 2**32:
        return jax.random.PRNGKey(seed)
    return jax.random.PRNGKey(int(np_random.integers(2**32)))


class OpenSpaceEnv(gymnasium.Env):
    """The paper's task as a `gymnasium.Env`, stepped by a jitted JAX env.

    Observation: Dict(depth (9, 12) float32 in [0, 1], heading () float32 rad, distance () float32
    m). Action: Discrete(15), `forward_index * 5 + yaw_index` (Table 2). `terminated` is a goal,
    a collision (or leaving the arena) or a non-finite physics state; `truncated` is the time
    limit (`EnvConfig.max_episode_steps`). `info` holds the step's outcome flags (`goal_reached`,
    `collision`, `truncated`, `nonfinite`: bool), the episode's `steps`, `return` and
    `path_length` so far, its `goal` and `start` (3,) m and its `world_id` (-1: the fixed map).

    `reset(seed=s)` starts the same episode as `uav_rl.make_env(...).reset(PRNGKey(s))` (for
    s < 2**32); `reset()` without a seed draws the key from `self.np_random`.

    `render_mode="rgb_array"`: `render()` returns the current state as an (height, width, 3)
    uint8 frame of MuJoCo's renderer, drawn as `python -m uav_rl.render` draws it (a camera
    following the quad, the goal marked, the depth image inset); in sampled worlds over the
    episode's own world. With `MUJOCO_GL` unset a headless GL backend is picked on the first
    render (`uav_rl.rendering.ensure_gl_backend`: EGL, then OSMesa); `render()` raises
    `uav_rl.rendering.NoGLBackend`, one line, where none starts.

    Args:
        config: a whole `EnvConfig`; or keywords for `uav_rl.make_env` (`split="test"`, any
            `EnvConfig` field).
        render_mode: None or "rgb_array".
        width, height: the size of a rendered frame in pixels (at most 640 x 480, MuJoCo's
            offscreen buffer).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        config: EnvConfig | None = None,
        render_mode: str | None = None,
        *,
        width: int = 640,
        height: int = 480,
        **overrides,
    ):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}; "
                f"got {render_mode!r}"
            )
        self.render_mode = render_mode
        self.width, self.height = width, height
        self._renderer = None  # (world id, mujoco.Renderer, MjData) once render() is called
        self._fns = _compiled(_config(config, overrides))
        self.config = self._fns.env.config
        self.metadata = {**self.metadata, "render_fps": round(1 / self.config.control_dt_s)}
        self.observation_space = observation_space(self.config)
        self.action_space = spaces.Discrete(self.config.num_actions)
        self._state: State | None = None

    @property
    def jax_env(self) -> Env:
        """The pure JAX env behind this adapter."""
        return self._fns.env

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._state = self._fns.reset(_key(seed, self.np_random))
        obs, info = jax.device_get((self._state.obs, self._state.info))
        return _to_numpy(obs), _info(info)

    def step(self, action):
        if self._state is None:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        self._state = self._fns.step(self._state, _check_action(action, self.config.num_actions))
        s = self._state
        obs, reward, done, info = jax.device_get((s.obs, s.reward, s.done, s.info))
        truncated = bool(info["truncated"])
        terminated = bool(done) and not truncated
        return _to_numpy(obs), float(reward), terminated, truncated, _info(info)

    def render(self) -> np.ndarray | None:
        """The current state as an (height, width, 3) uint8 frame (render_mode "rgb_array");
        None, with a warning, without a render_mode."""
        if self.render_mode is None:
            gymnasium.logger.warn('render() needs render_mode="rgb_array"; this env has None')
            return None
        if self._state is None:
            raise gymnasium.error.ResetNeeded("call reset() before render()")
        from uav_rl import rendering  # MuJoCo's renderer only where frames are drawn

        s = self._state
        qpos, depth, goal, world = jax.device_get(
            (s.data.qpos, s.obs["depth"], s.info["goal"], s.info["world"])
        )
        if self._renderer is None or self._renderer[0] != int(world.id):
            self.close()  # a new sampled world: its own scene
            model = rendering.world_scene(self.jax_env, self.jax_env.worlds.layout(world)).mj_model
            renderer = rendering.make_renderer(model, self.width, self.height)
            self._renderer = (int(world.id), renderer, mujoco.MjData(model))
        _, renderer, data = self._renderer
        depth_m = np.asarray(depth) * self.config.max_range_m
        return rendering.draw_frame(renderer, data, self.config, np.asarray(qpos), depth_m, goal)

    def close(self):
        if self._renderer is not None:
            self._renderer[1].close()
            self._renderer = None


def _info(info: dict[str, Any]) -> dict[str, Any]:
    out = {k: bool(info[k]) for k in OUTCOME_FLAGS}
    out["steps"] = int(info["steps"])
    out["return"] = float(info["return"])
    out["path_length"] = float(info["path_length"])
    out["goal"] = np.array(info["goal"], np.float32)
    out["start"] = np.array(info["start"], np.float32)
    out["world_id"] = int(info["world"].id)  # worlds.world_from_id; -1 for the fixed layout
    return out


def _check_action(action, num_actions: int) -> np.ndarray:
    a = np.asarray(action)
    if a.shape != () or not np.issubdtype(a.dtype, np.integer) or not 0 <= a < num_actions:
        raise ValueError(f"action must be an integer in [0, {num_actions}); got {action!r}")
    return a.astype(np.int32)  # one dtype, so the jitted step never retraces


class OpenSpaceVectorEnv(gymnasium.vector.VectorEnv):
    """`num_envs` copies of the task stepped together by one jitted, vmapped `uav_rl.AutoReset`.

    Autoreset mode: SAME_STEP (`metadata["autoreset_mode"]`). An env whose episode ends on a step
    returns the first observation of its next episode (new start and goal) at once; that step's
    reward, `terminations` and `truncations` are those of the ending step, and its terminal
    observation is `infos["final_obs"][i]` (an object array of per-env observation dicts, None
    where no episode ended) with the mask `infos["_final_obs"]`, as Gymnasium's `SyncVectorEnv`
    in SAME_STEP mode gives it. `infos["final_info"]` holds the ended episodes' `steps`, `return`,
    `path_length` and outcome flags, masked by `infos["_final_info"]`.

    Every step's `infos` also has the outcome flags of that step (`goal_reached`, `collision`,
    `truncated`, `nonfinite`: bool (N,)) and `steps` (N,) of the current episode, each key with
    its `_key` mask (all True).

    `reset(seed=s)` derives the N keys from `PRNGKey(s)`; a list of N seeds gives env i
    `PRNGKey(seed[i])`; no seed draws from `self.np_random`. `options` are not supported.

    Args:
        num_envs: number of envs N.
        config: a whole `EnvConfig`; or keywords for `uav_rl.make_env`.
        render_mode: must be None.
    """

    metadata = {"autoreset_mode": AutoresetMode.SAME_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int = 1,
        config: EnvConfig | None = None,
        render_mode: str | None = None,
        **overrides,
    ):
        if not isinstance(num_envs, int) or isinstance(num_envs, bool) or num_envs < 1:
            raise ValueError(f"num_envs must be an int >= 1; got {num_envs!r}")
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (no renderer); got {render_mode!r}")
        self.render_mode = render_mode
        self.num_envs = num_envs
        self._fns = _compiled(_config(config, overrides))
        self.config = self._fns.env.config
        self.single_observation_space = observation_space(self.config)
        self.single_action_space = spaces.Discrete(self.config.num_actions)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._state: State | None = None

    @property
    def jax_env(self) -> Env:
        return self._fns.env

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        if options:
            raise ValueError(f"OpenSpaceVectorEnv.reset takes no options; got {options!r}")
        if isinstance(seed, list | tuple):
            if len(seed) != self.num_envs:
                raise ValueError(f"seed must be an int or {self.num_envs} ints; got {seed!r}")
            super().reset(seed=seed[0])
            keys = jp.stack([_key(s, self.np_random) for s in seed])
        else:
            super().reset(seed=seed)
            keys = jax.random.split(_key(seed, self.np_random), self.num_envs)
        self._state = self._fns.vreset(keys)
        obs, steps = jax.device_get((self._state.obs, self._state.info["steps"]))
        return _to_numpy(obs), _masked({"steps": steps.astype(np.int64)}, self.num_envs)

    def step(self, actions):
        if self._state is None:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        a = np.asarray(actions)
        n, num_actions = self.num_envs, self.config.num_actions
        if (
            a.shape != (n,)
            or not np.issubdtype(a.dtype, np.integer)
            or np.any((a < 0) | (a >= num_actions))
        ):
            raise ValueError(
                f"actions must be {n} integers, each in [0, {num_actions}); got {actions!r}"
            )
        self._state = self._fns.vstep(self._state, a.astype(np.int32))
        s = self._state
        obs, reward, done, info = jax.device_get((s.obs, s.reward, s.done, s.info))
        truncated = info["truncated"] > 0
        ended = done > 0
        terminated = ended & ~truncated
        flags = {k: info[k] > 0 for k in OUTCOME_FLAGS}
        infos = _masked({**flags, "steps": info["steps"].astype(np.int64)}, n)
        if ended.any():
            final = _to_numpy(info["final_obs"])
            final_obs = np.full(n, None, dtype=object)
            for i in np.flatnonzero(ended):
                final_obs[i] = {k: np.array(v[i]) for k, v in final.items()}
            final_info = {
                **flags,
                "steps": info["final_steps"].astype(np.int64),
                "return": info["final_return"].astype(np.float32),
                "path_length": info["final_path_length"].astype(np.float32),
            }
            final_info = {k: np.where(ended, v, np.zeros_like(v)) for k, v in final_info.items()}
            final_info.update({f"_{k}": ended.copy() for k in list(final_info)})
            infos.update(
                final_obs=final_obs,
                _final_obs=ended.copy(),
                final_info=final_info,
                _final_info=ended.copy(),
            )
        return (
            _to_numpy(obs),
            np.array(reward, np.float32),
            terminated,
            truncated.copy(),
            infos,
        )


def _masked(info: dict[str, np.ndarray], n: int) -> dict[str, np.ndarray]:
    """Gymnasium's vector info layout: each key with a `_key` mask of the envs that have it."""
    return {**info, **{f"_{k}": np.ones(n, bool) for k in info}}


def register() -> None:
    """Register "uav_rl/OpenSpace-v0" (single and vector entry points) once."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(
            id=ENV_ID,
            entry_point="uav_rl.gym_env:OpenSpaceEnv",
            vector_entry_point="uav_rl.gym_env:OpenSpaceVectorEnv",
        )
