"""A control step under a continuous velocity command, and the pieces the bridge translates
between the env's state and ROS 2 messages.

`step_command(env, state, forward, yaw_rate, action)` is `env.step` with the command given as
(forward speed m/s, yaw rate rad/s) instead of an action index (`Env.advance_command`, the
body of `Env.advance`), so the command flies through the same cascaded controller, collision
test, reward and termination. For a discrete action's own pair it is
bitwise `env.step(state, action)` (tested). `action` is what the step records as
`prev_action`: the discrete action whose pair the command is, or -1 (`action_of`).
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jp
import numpy as np

from uav_rl import task
from uav_rl.config import EnvConfig
from uav_rl.env import Env, State
from uav_rl.quadrotor import quat_to_mat, yaw_of


def step_command(
    env: Env, state: State, forward: jax.Array, yaw_rate: jax.Array, action: jax.Array
) -> State:
    """One control step of `env` from `state` flown at `forward` () m/s and `yaw_rate` () rad/s
    (float32, within the vehicle's limits: `clip_command`); `action` () int32 is recorded as
    the step's `prev_action` (`Env.advance_command`)."""
    data, reward, done, info = env.advance_command(state, forward, yaw_rate, action)
    return State(data, env.observe(data.qpos, info), reward, done, info)


def limits(cfg: EnvConfig) -> tuple[tuple[float, float], tuple[float, float]]:
    """((min, max) forward speed m/s, (min, max) yaw rate rad/s) of the discrete actions: the
    range a velocity command is clipped to."""
    f, y = cfg.forward_speeds_m_s, cfg.yaw_rates_rad_s
    return (min(f), max(f)), (min(y), max(y))


def clip_command(cfg: EnvConfig, forward: float, yaw_rate: float) -> tuple[np.float32, np.float32]:
    """A velocity command as the step flies it: float32, clipped to `limits(cfg)`; a non-finite
    component reads as 0 (hover on that axis)."""
    (f_lo, f_hi), (y_lo, y_hi) = limits(cfg)
    fix = lambda v, lo, hi: np.float32(np.clip(v, lo, hi) if np.isfinite(v) else 0.0)
    return fix(forward, f_lo, f_hi), fix(yaw_rate, y_lo, y_hi)


def action_table(cfg: EnvConfig) -> np.ndarray:
    """(A, 2) float32 (forward m/s, yaw rate rad/s) of each action: `Env.decode_action`'s."""
    fwd, yaw = np.meshgrid(cfg.forward_speeds_m_s, cfg.yaw_rates_rad_s, indexing="ij")
    return np.stack([fwd.ravel(), yaw.ravel()], -1, dtype=np.float32)


def action_of(table: np.ndarray, forward: np.float32, yaw_rate: np.float32) -> np.int32:
    """The index of the action whose (forward, yaw rate) is exactly the command, else -1."""
    hit = np.flatnonzero((table[:, 0] == forward) & (table[:, 1] == yaw_rate))
    return np.int32(hit[0] if hit.size else -1)


def depth_m(env: Env, qpos: jax.Array, info: dict[str, Any]) -> jax.Array:
    """(H, W) z-depth in metres of the quad at `qpos` in the episode of `info`, with the
    config's sensor noise: what `env.observe` divides by `max_range_m`."""
    return env.sensed_depth_m(qpos, info)


def observation(
    cfg: EnvConfig,
    depth_image_m: jax.Array,
    pos: jax.Array,
    quat_wxyz: jax.Array,
    goal: jax.Array,
    prev_action: jax.Array,
) -> dict[str, jax.Array]:
    """A policy's observation from what the bridge carries: the depth image (H, W) m, the
    quad's position (3,) and orientation (w, x, y, z) in the map frame, the goal (3,) m, the
    previous action () int32 (-1 for none; read where `cfg.obs_prev_action`). The same
    functions as `Env.observe`."""
    obs = {
        "depth": depth_image_m / cfg.max_range_m,
        "heading": task.heading_error(pos, yaw_of(quat_to_mat(quat_wxyz)), goal),
        "distance": jp.linalg.norm(goal - pos),
    }
    if cfg.obs_prev_action:
        obs["prev_action"] = jax.nn.one_hot(prev_action, cfg.num_actions)
    return obs


@functools.lru_cache(maxsize=8)
def compiled(env: Env):
    """Jitted (reset(key), step_command(state, forward, yaw_rate, action), depth_m(qpos, info))
    of `env`, built once per env."""
    return (
        jax.jit(env.reset),
        jax.jit(functools.partial(step_command, env)),
        jax.jit(functools.partial(depth_m, env)),
    )
