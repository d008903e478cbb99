"""The navigation environment: pure `reset` / `step` functions of one env, batched with vmap.

One control step (0.1 s by default) is `substeps` physics steps (the quad's rigid-body step,
`rigid_body.py`, or `mjx.step` with `EnvConfig(physics="mjx")`); before each, the cascaded
controller turns the discrete action into rotor thrusts. After each, the hull sphere is checked
against the static scene analytically (the physics model simulates no contacts: the first one
ends the episode).
"""

from __future__ import annotations

import copy
import os
import threading
from typing import Any

import jax
import jax.numpy as jp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx

from uav_rl import collision, rigid_body, scene, sensor, task, worlds
from uav_rl.config import EnvConfig
from uav_rl.quadrotor import (
    GRAVITY_M_S2,
    MASS_KG,
    quat_to_mat,
    rotor_thrusts,
    rotor_thrusts_parts,
    yaw_of,
)

# Info flags of the step that ended an episode (float32 0/1).
OUTCOMES = ("goal_reached", "collision", "truncated", "nonfinite")
_OBSERVED = ("goal", "world", "prev_action")
"""The info keys an observation reads (`Env._observe_qpos`), besides the quad's qpos."""


@struct.dataclass
class State:
    data: mjx.Data
    obs: dict[str, jax.Array]  # depth (H, W) in [0, 1]; heading (); distance ()
    reward: jax.Array  # ()
    done: jax.Array  # () float32, 1.0 on the step that ends the episode
    info: dict[str, Any]
    # info: goal (3,), start (3,), world (`worlds.World`, the episode's), goal_reached,
    # collision, truncated, nonfinite () float32; steps () int32; prev_action () int32 (-1
    # before the first); return (), path_length () of the episode so far; rng (2,) uint32.


SUBSTEP_UNROLL = 2
"""Rigid-body substeps per loop iteration of a control step, unless an env is made with another
(`Env.with_substep_unroll`; the trainers take `TrainConfig.substep_unroll`). All 10 in one fused
kernel made XLA's GPU compile of a program with an env step ~15 s longer; one per iteration
launches a few kernels for each. Any value runs the same operations in the same order (a scan's
unroll); only the compiled loop changes."""


_MODELS: dict[tuple[EnvConfig, Any], tuple[mujoco.MjModel, mjx.Model]] = {}
_MODELS_LOCK = threading.Lock()


def _models(cfg: EnvConfig, device: Any) -> tuple[mujoco.MjModel, mjx.Model]:
    """`cfg`'s scene as a MuJoCo model and as an MJX model on `device`, built once per process
    for all splits: the scene does not depend on the split (tested), and `mjx.put_model`'s ~150
    transfers take ~0.5 s on a GPU (the test env of every evaluation would pay them again).
    Neither model is ever written to."""
    key = (cfg.replace(split="train"), device)
    with _MODELS_LOCK:
        if key not in _MODELS:
            mj_model = scene.build_model(cfg)
            _MODELS[key] = (mj_model, mjx.put_model(mj_model, device=device))
        return _MODELS[key]


class Env:
    """The paper's task. `make_env()` builds one with the defaults."""

    def __init__(self, config: EnvConfig | None = None):
        self.config = cfg = config if config is not None else EnvConfig()
        self.substep_unroll = SUBSTEP_UNROLL
        # this process's own first device: in a multi-host job, jax.devices()[0] (MJX's default)
        # belongs to process 0 and other processes cannot reach it
        self._device = jax.local_devices()[0]
        self.mj_model, self.mjx_model = _models(cfg, self._device)
        self.worlds = worlds.Worlds(cfg, self.mj_model)
        self.camera = sensor.camera_from_model(
            self.mj_model, scene.DEPTH_CAMERA, cfg.image_rows, cfg.image_cols, cfg.max_range_m
        )
        if self.mj_model.nq != 7:  # the quad's free joint is the model's only joint
            raise ValueError(f"scene must have one free joint (nq=7); got nq={self.mj_model.nq}")
        self._qadr = 0
        fwd, yaw = np.meshgrid(cfg.forward_speeds_m_s, cfg.yaw_rates_rad_s, indexing="ij")
        # float32 on the host: a device-side conversion would compile a program for each
        self._action_table = jax.device_put(
            np.stack([fwd.ravel(), yaw.ravel()], -1, dtype=np.float32)
        )
        # the quad's own step, or None for the generic mjx.step (cfg.physics == "mjx")
        self._rigid = rigid_body.Rigid.from_model(self.mj_model) if cfg.physics == "rigid" else None

    def with_substep_unroll(self, n: int) -> Env:
        """This env (the same model and arrays, nothing rebuilt) with its step's substep loop
        unrolled `n` times (`SUBSTEP_UNROLL`): the same function, compiled differently."""
        if not (isinstance(n, int) and not isinstance(n, bool) and n >= 1):
            raise ValueError(f"substep_unroll must be an int >= 1; got {n!r}")
        if n == self.substep_unroll:
            return self
        env = copy.copy(self)
        env.substep_unroll = n
        return env

    # An env is a pure function of its config: two of the same config (and substep unroll) are
    # equal, so that jitted functions taking an env as a static argument compile once for both.
    @property
    def _key(self) -> tuple:
        return (type(self), self.config, self._device, self.substep_unroll)

    def __eq__(self, other) -> bool:
        return isinstance(other, Env) and self._key == other._key

    def __hash__(self) -> int:
        return hash(self._key)

    @property
    def num_actions(self) -> int:
        return self.config.num_actions

    def decode_action(self, action: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Action index -> (forward speed m/s, yaw rate rad/s)."""
        row = self._action_table[action]
        return row[..., 0], row[..., 1]

    def quad_pose(self, data: mjx.Data) -> tuple[jax.Array, jax.Array]:
        """Position (3,) and quaternion (4,) of the quad's free joint."""
        return self._pose(data.qpos)

    def _pose(self, qpos: jax.Array) -> tuple[jax.Array, jax.Array]:
        return qpos[self._qadr : self._qadr + 3], qpos[self._qadr + 3 : self._qadr + 7]

    @property
    def geometry(self) -> sensor.Geometry:
        """The fixed layout's primitives (family "paper"); sampled families have one per world:
        `env.worlds.geometry(state.info["world"])`."""
        if not self.worlds.fixed:
            raise AttributeError(
                f"a {self.config.world.family!r} env has a geometry per world: "
                'use env.worlds.geometry(state.info["world"])'
            )
        return self.worlds.geometry(None)

    def depth_image(self, data: mjx.Data, world: worlds.World | None = None) -> jax.Array:
        """(H, W) z-depth in metres seen by camera `depth` for an mjx.Data in `world` (the
        episode's, `state.info["world"]`; may be left out for the fixed "paper" family)."""
        if world is None and not self.worlds.fixed:
            raise ValueError(f"a {self.config.world.family!r} env needs the world to render in")
        geom = self.worlds.geometry(world)
        return sensor.depth_image(geom, self.camera, *self.quad_pose(data))

    def _observe(self, data: mjx.Data, info: dict[str, Any]) -> dict[str, jax.Array]:
        return self._observe_qpos(data.qpos, {k: info[k] for k in _OBSERVED if k in info})

    def _observe_qpos(self, qpos: jax.Array, info: dict[str, Any]) -> dict[str, jax.Array]:
        """The observation of a quad at `qpos` (nq,) in the episode of `info` (its `_OBSERVED`
        keys): what `_observe` reads of the state, so that several can be batched."""
        pos, quat = self._pose(qpos)
        goal = info["goal"]
        geom = self.worlds.geometry(info["world"])
        obs = {
            "depth": sensor.depth_image(geom, self.camera, pos, quat) / self.config.max_range_m,
            "heading": task.heading_error(pos, yaw_of(quat_to_mat(quat)), goal),
            "distance": jp.linalg.norm(goal - pos),
        }
        if self.config.obs_prev_action:  # one_hot(-1) is all zeros
            obs["prev_action"] = jax.nn.one_hot(info["prev_action"], self.num_actions)
        return obs

    def _initial(self, key: jax.Array) -> tuple[mjx.Data, dict[str, Any]]:
        """A fresh episode's physics state and info (everything of `reset` but the render)."""
        cfg = self.config
        k_task, k_yaw, k_next = jax.random.split(key, 3)
        world = self.worlds.sample(k_task)
        start, goal = (
            jp.append(xy, jp.float32(cfg.flight_altitude_m)) for xy in (world.start, world.goal)
        )
        yaw = jax.random.uniform(k_yaw, (), minval=-jp.pi, maxval=jp.pi)
        data0 = mjx.make_data(self.mjx_model)  # inside the caller's jit: constants, no compile
        qpos = data0.qpos.at[self._qadr : self._qadr + 7].set(
            jp.concatenate([start, jp.array([jp.cos(yaw / 2), 0.0, 0.0, jp.sin(yaw / 2)])])
        )
        hover = jp.full((self.mj_model.nu,), MASS_KG * GRAVITY_M_S2 / self.mj_model.nu, jp.float32)
        data = data0.replace(qpos=qpos, ctrl=hover)
        zero = jp.zeros((), jp.float32)
        info = {
            "goal": goal,
            "start": start,
            "world": world,
            **{k: zero for k in OUTCOMES},
            "steps": jp.zeros((), jp.int32),
            "prev_action": jp.full((), -1, jp.int32),
            "return": zero,
            "path_length": zero,
            "rng": k_next,
        }
        return data, info

    def _where_data(self, cond: jax.Array, a: mjx.Data, b: mjx.Data) -> mjx.Data:
        """`a` where `cond` () else `b`, field by field. On the rigid path only the fields it
        writes (`rigid_body.WRITES`): the others hold `make_data`'s values in every state, so
        they are equal in `a` and `b` (~100 selects fewer per step)."""
        if self._rigid is None:
            return jax.tree.map(lambda x, y: jp.where(cond, x, y), a, b)
        return b.replace(
            **{f: jp.where(cond, getattr(a, f), getattr(b, f)) for f in rigid_body.WRITES}
        )

    def reset(self, key: jax.Array) -> State:
        data, info = self._initial(key)
        zero = jp.zeros((), jp.float32)
        return State(data, self._observe(data, info), zero, zero, info)

    def _advance(self, state: State, action: jax.Array):
        """Physics, collisions, reward and termination of one control step; no render.
        Returns (data, reward (), done (), info)."""
        cfg, geom = self.config, self.worlds.geometry(state.info["world"])
        forward, yaw_rate = self.decode_action(action)

        def substep(carry, _):
            data, hit = carry
            ctrl = rotor_thrusts(data.qpos, data.qvel, forward, yaw_rate, cfg.flight_altitude_m)
            data = mjx.step(self.mjx_model, data.replace(ctrl=ctrl))
            pos = data.qpos[self._qadr : self._qadr + 3]
            hit = hit | collision.collides(geom, pos, cfg.quad_radius_m)
            return (data, hit), None

        no_hit = jp.zeros((), bool)
        if self._rigid is None:
            (data, hit), _ = jax.lax.scan(substep, (state.data, no_hit), None, length=cfg.substeps)
        else:
            # On the state's components, elementwise (`rotor_thrusts_parts`, `Rigid.step_parts`):
            # XLA fuses each loop iteration's `substep_unroll` substeps into a kernel or two. The
            # hull is checked at every substep's position, all at once after them.
            d = state.data

            def rigid_substep(parts, _):
                pos, quat, vel, omega, _ = parts
                ctrl = rotor_thrusts_parts(
                    pos, quat, vel, omega, forward, yaw_rate, cfg.flight_altitude_m
                )
                pos, quat, vel, omega = self._rigid.step_parts(pos, quat, vel, omega, ctrl)
                return (pos, quat, vel, omega, ctrl), jp.stack(pos)

            ctrl0 = tuple(d.ctrl[i] for i in range(self.mj_model.nu))
            parts = (*rigid_body.split_state(d.qpos, d.qvel), ctrl0)
            parts, visited = jax.lax.scan(
                rigid_substep, parts, None, length=cfg.substeps, unroll=self.substep_unroll
            )
            pos, quat, vel, omega, ctrl = parts
            collides = lambda c: collision.collides(geom, c, cfg.quad_radius_m)
            hit = jp.any(jax.vmap(collides)(visited))  # (substeps, 3) -> ()
            time = d.time + cfg.substeps * self.mj_model.opt.timestep
            data = d.replace(
                qpos=jp.stack([*pos, *quat]),
                qvel=jp.stack([*vel, *omega]),
                ctrl=jp.stack(ctrl),
                time=time,
            )
        finite = jp.all(jp.isfinite(data.qpos)) & jp.all(jp.isfinite(data.qvel))
        # A non-finite state never reaches an observation: keep the last finite one.
        data = self._where_data(finite, data, state.data)
        pos, _ = self.quad_pose(data)
        prev_pos, _ = self.quad_pose(state.data)
        distance = jp.linalg.norm(state.info["goal"] - pos)

        collided = (hit | task.out_of_arena(cfg, pos)) & finite
        failed = collided | ~finite
        goal_reached = (distance < cfg.goal_radius_m) & ~failed
        steps = state.info["steps"] + 1
        truncated = (steps >= cfg.max_episode_steps) & ~failed & ~goal_reached
        reward = task.reward(cfg, state.obs["distance"], distance, goal_reached, failed)
        f32 = lambda b: b.astype(jp.float32)
        info = {
            **state.info,
            "goal_reached": f32(goal_reached),
            "collision": f32(collided),
            "truncated": f32(truncated),
            "nonfinite": f32(~finite),
            "steps": steps,
            "prev_action": jp.asarray(action, jp.int32),
            "return": state.info["return"] + reward,
            "path_length": state.info["path_length"] + jp.linalg.norm(pos[:2] - prev_pos[:2]),
        }
        return data, reward, f32(failed | goal_reached | truncated), info

    def step(self, state: State, action: jax.Array) -> State:
        data, reward, done, info = self._advance(state, action)
        return State(data, self._observe(data, info), reward, done, info)


_EPISODE_KEYS = ("goal", "start", "world", "steps", "prev_action", "return", "path_length")
FINAL_RENDERS = ("separate", "loop", "stacked")
"""How `AutoReset(final_obs=True)` renders the terminal and the next observation of a step:
"separate", two sensor calls in the program; "loop", one sensor call in a loop of two;
"stacked", one sensor call batched over both. The same observations either way
(tests/test_env.py)."""


def _check_final_render(value: str, name: str) -> str:
    if value not in FINAL_RENDERS:
        raise ValueError(f"{name} must be one of {FINAL_RENDERS}; got {value!r}")
    return value


FINAL_RENDER = _check_final_render(
    os.environ.get("UAV_RL_FINAL_RENDER", "separate").strip(), "UAV_RL_FINAL_RENDER"
)
"""`AutoReset`'s default `final_render`; UAV_RL_FINAL_RENDER overrides it for a process."""


class AutoReset:
    """Auto-reset for batched training: on the step that ends an episode the returned state is a
    fresh episode (new start, goal and world drawn from the state's own RNG, not a cached reset),
    while
    `reward`, `done` and the outcome flags are those of the ending step. The finished episode's
    totals are in `info["final_return"]`, `info["final_steps"]`, `info["final_path_length"]`.

    With `final_obs=True` (default) the terminal observation is kept in `info["final_obs"]`,
    which costs a second depth render per step under vmap (both branches of a select run). A
    trainer that never bootstraps from the terminal observation passes `final_obs=False`: one
    render per step, and no `final_obs` key. `final_render` (one of `FINAL_RENDERS`; default
    `FINAL_RENDER`) says how the two renders are laid out in the program: "separate" stepped
    16.2 M env steps/s at 65,536 envs on one H100, "stacked" 5.5 M
    (experiments/results/bench_env_full_h100_b6bf026_*.json).
    """

    def __init__(self, env: Env, final_obs: bool = True, final_render: str | None = None):
        self.env = env
        self.final_obs = final_obs
        self.final_render = (
            FINAL_RENDER
            if final_render is None
            else _check_final_render(final_render, "final_render")
        )

    def __getattr__(self, name):
        return getattr(self.env, name)

    def reset(self, key: jax.Array) -> State:
        state = self.env.reset(key)
        zero = jp.zeros((), jp.float32)
        info = {
            **state.info,
            "final_return": zero,
            "final_steps": jp.zeros((), jp.int32),
            "final_path_length": zero,
        }
        if self.final_obs:
            info["final_obs"] = state.obs
        return state.replace(info=info)

    def step(self, state: State, action: jax.Array) -> State:
        env = self.env
        key_next, key_reset = jax.random.split(state.info["rng"])
        inner = {k: v for k, v in state.info.items() if not k.startswith("final_")}
        data, reward, done, nxt = env._advance(
            state.replace(info={**inner, "rng": key_next}), action
        )
        fresh_data, fresh = env._initial(key_reset)
        ended = done > 0
        pick = lambda a, b: jax.tree.map(lambda x, y: jp.where(ended, x, y), a, b)
        info = {
            **pick({k: fresh[k] for k in _EPISODE_KEYS}, {k: nxt[k] for k in _EPISODE_KEYS}),
            **{k: nxt[k] for k in OUTCOMES},
            "rng": nxt["rng"],
            "final_return": nxt["return"],
            "final_steps": nxt["steps"],
            "final_path_length": nxt["path_length"],
        }
        data_next = env._where_data(ended, fresh_data, data)
        if not self.final_obs:
            return State(data_next, env._observe(data_next, info), reward, done, info)
        seen = lambda i: {k: i[k] for k in _OBSERVED if k in i}
        info["final_obs"], obs = self.render_pair(data.qpos, seen(nxt), data_next.qpos, seen(info))
        return State(data_next, obs, reward, done, info)

    def render_pair(self, qpos_a, info_a, qpos_b, info_b):
        """(`_observe_qpos(qpos_a, info_a)`, `_observe_qpos(qpos_b, info_b)`) for qpos (nq,) and
        infos of the observed keys (goal, world, prev_action), rendered as `final_render` says."""
        observe = self.env._observe_qpos
        if self.final_render == "separate":
            return observe(qpos_a, info_a), observe(qpos_b, info_b)
        both = jax.tree.map(lambda a, b: jp.stack([a, b]), (qpos_a, info_a), (qpos_b, info_b))
        if self.final_render == "loop":
            obs = jax.lax.map(lambda qi: observe(*qi), both)
        else:
            obs = jax.vmap(observe)(*both)
        return jax.tree.map(lambda x: x[0], obs), jax.tree.map(lambda x: x[1], obs)


def make_config(
    config: EnvConfig | None = None,
    *,
    split: str | None = None,
    world: str | worlds.WorldConfig | None = None,
    **overrides,
) -> EnvConfig:
    """The `EnvConfig` that `make_env` with the same arguments builds its env from."""
    cfg = config if config is not None else EnvConfig()
    if split is not None:
        overrides["split"] = split
    if world is not None:
        overrides["world"] = worlds.family(world)
    elif "layout" in overrides:
        overrides["world"] = worlds.FAMILIES["paper"]
    return cfg.replace(**overrides) if overrides else cfg


def make_env(
    config: EnvConfig | None = None,
    *,
    split: str | None = None,
    world: str | worlds.WorldConfig | None = None,
    **overrides,
) -> Env:
    """The env with the paper's defaults; `split="test"` for the test rectangles (or held-out
    worlds), `world="random"` (a family of `worlds.FAMILIES` or a `WorldConfig`) for a new
    world every episode, any other `EnvConfig` field as a keyword, or a whole `EnvConfig`.
    A `layout=` given without `world=` makes a fixed-world ("paper" family) env of it."""
    return Env(make_config(config, split=split, world=world, **overrides))
