"""Two reference policies with the paper's 15 discrete actions, for `evaluation.run_episodes`:

- `greedy_policy`: turn towards the goal and fly straight at it, blind to obstacles (the floor
  the learned policy must beat: it fails wherever the straight line is blocked).
- `oracle_policy`: pure pursuit along a path planned on the known map (`planner`), the ceiling
  a policy that sees only depth, heading and distance can hope to approach.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import jax
import jax.numpy as jp
import numpy as np

from uav_rl import planner, task
from uav_rl.env import Env, State
from uav_rl.quadrotor import quat_to_mat, yaw_of


def _discrete_action(
    env: Env, heading_err_rad: jax.Array, forward_m_s: jax.Array, yaw_gain_1_s: float
) -> jax.Array:
    """The action () int32 whose forward speed and yaw rate are nearest to `forward_m_s` and
    yaw_gain * heading error (a proportional heading loop)."""
    cfg = env.config
    speeds = jp.asarray(cfg.forward_speeds_m_s)
    rates = jp.asarray(cfg.yaw_rates_rad_s)
    f = jp.argmin(jp.abs(speeds - forward_m_s))
    y = jp.argmin(jp.abs(rates - yaw_gain_1_s * heading_err_rad))
    return (f * len(cfg.yaw_rates_rad_s) + y).astype(jp.int32)


def _speed_for(heading_err_rad: jax.Array, fast_rad: float, slow_rad: float) -> jax.Array:
    """Forward speed (m/s): 2 when roughly aligned (|err| < fast_rad), 1 when |err| < slow_rad,
    else 0 (turn in place)."""
    a = jp.abs(heading_err_rad)
    return jp.where(a < fast_rad, 2.0, jp.where(a < slow_rad, 1.0, 0.0))


@functools.lru_cache(maxsize=16)  # one act_fn object per env, so run_episodes compiles once
def greedy_policy(
    env: Env, yaw_gain_1_s: float = 4.0, fast_rad: float = 0.3, slow_rad: float = 0.8
) -> Callable[[State, jax.Array], jax.Array]:
    """`act_fn(state, key)`: steer the observed goal bearing to zero, fly at 2 m/s once within
    `fast_rad` of it (1 m/s within `slow_rad`, else turn in place). No obstacle avoidance."""

    def act(state: State, key: jax.Array) -> jax.Array:
        del key
        err = state.obs["heading"]
        return _discrete_action(env, err, _speed_for(err, fast_rad, slow_rad), yaw_gain_1_s)

    return act


def pursuit_target(
    waypoints: jax.Array, pos_xy: jax.Array, lookahead_m: float
) -> tuple[jax.Array, jax.Array]:
    """Pure-pursuit target on a polyline `waypoints` (K, 2) m (padded by repeating the goal):
    the point `lookahead_m` further along it than the polyline point closest to `pos_xy` (2,)
    (clamped at the goal). Returns the target (2,) and the remaining path length () m."""
    a, b = waypoints[:-1], waypoints[1:]  # (K-1, 2)
    seg = b - a
    seg_len = jp.linalg.norm(seg, axis=-1)  # (K-1,)
    arc0 = jp.concatenate([jp.zeros(1), jp.cumsum(seg_len)[:-1]])  # arclength at segment starts
    total = arc0[-1] + seg_len[-1]
    t = jp.clip(jp.sum((pos_xy - a) * seg, -1) / jp.maximum(seg_len**2, 1e-12), 0.0, 1.0)
    dist = jp.linalg.norm(a + t[:, None] * seg - pos_xy, axis=-1)
    i = jp.argmin(dist)
    s = jp.minimum(arc0[i] + t[i] * seg_len[i] + lookahead_m, total)
    j = jp.clip(jp.searchsorted(arc0, s, side="right") - 1, 0, len(seg_len) - 1)
    u = jp.clip((s - arc0[j]) / jp.maximum(seg_len[j], 1e-12), 0.0, 1.0)
    return a[j] + u * seg[j], total - (arc0[i] + t[i] * seg_len[i])


@functools.lru_cache(maxsize=16)
def oracle_policy(
    env: Env,
    margin_m: float = 0.5,
    lookahead_m: float = 1.0,
    num_waypoints: int = 128,
    yaw_gain_1_s: float = 4.0,
    fast_rad: float = 0.3,
    slow_rad: float = 0.8,
) -> tuple[Callable[[State, jax.Array, dict], jax.Array], Callable[..., dict]]:
    """A map-aware follower. Returns `(act_fn, plan_fn)` for
    `run_episodes(env, act_fn, key, n, act_params=plan_fn)`:

    - `plan_fn(start (B, 3), goal (B, 3), world=None) -> {"waypoints": (B, num_waypoints, 2)}`
      plans on the host the shortest path with obstacles inflated by quad radius + `margin_m`
      (m) and the arena's edge kept `margin_m` away, in each episode's own world (`world`, a
      batch of `worlds.World`; may be left out for the fixed layout) by `Worlds.plan`; where a
      sampled world leaves no such path, the straight line, which then fails honestly;
    - `act_fn(state, key, params)` steers at the pure-pursuit point `lookahead_m` (m) ahead on
      that path (yaw rate by heading error, as the greedy policy) and flies 2 m/s when aligned,
      slower in turns.
    """
    clearance = env.config.quad_radius_m + margin_m

    def plan_fn(start: np.ndarray, goal: np.ndarray, world=None) -> dict[str, np.ndarray]:
        start, goal = np.asarray(start)[:, :2], np.asarray(goal)[:, :2]
        paths = env.worlds.plan(start, goal, world, clearance, margin_m)
        paths = [
            p if p is not None else np.stack([s, g])
            for p, s, g in zip(paths, start, goal, strict=True)
        ]
        return {"waypoints": planner.pad_paths(paths, num_waypoints)}

    def act(state: State, key: jax.Array, params: dict) -> jax.Array:
        del key
        pos, quat = env.quad_pose(state.data)
        target, _ = pursuit_target(params["waypoints"], pos[:2], lookahead_m)
        delta = target - pos[:2]
        err = task.wrap_angle(jp.arctan2(delta[1], delta[0]) - yaw_of(quat_to_mat(quat)))
        return _discrete_action(env, err, _speed_for(err, fast_rad, slow_rad), yaw_gain_1_s)

    return act, plan_fn
