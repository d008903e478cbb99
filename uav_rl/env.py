"""The navigation environment: pure `reset` / `step` functions of one env, batched with vmap.

One control step (0.1 s by default) is `substeps` physics steps (`physics.py`: the quad's
rigid-body step, or `mjx.step` with `EnvConfig(physics="mjx")`); before each, the cascaded
controller turns the discrete action into rotor thrusts. After each, the hull sphere is checked
against the static scene analytically (the physics model simulates no contacts: the first one
ends the episode).

`reset` and `step` are built from three public phases, which wrappers (`AutoReset`, the
adapters) compose in other ways: `initial(key)`, a fresh episode's physics state and info;
`advance(state, action)`, physics, collisions, reward and termination of one control step;
`observe(qpos, info)`, the observation of a quad at `qpos` in the episode of `info`. Neither
`initial` nor `advance` renders: a wrapper renders what it needs, once.
"""

from __future__ import annotations

import threading
from typing import Any

import jax
import jax.numpy as jp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx

from uav_rl import compaction, physics, scene, sensor, sensor_kernel, task, worlds
from uav_rl.config import CAMERA_RANGE_FIELDS, ConfigError, EnvConfig
from uav_rl.quadrotor import GRAVITY_M_S2, MASS_KG, quat_to_mat, yaw_of

OUTCOME_FLAGS = tuple(task.OUTCOMES.values())
"""The info flags of the step that ends an episode (float32 0/1), `task.OUTCOMES`' values."""
INVALID_ACTION = "invalid_action"
"""The info flag (float32 0/1) of a step whose action was out of [0, num_actions) and could not be
refused on the host, being traced (inside jit, vmap or scan): that step flies a hover command
(forward speed 0, yaw rate 0) and sets `prev_action` to -1 (`Env.advance`)."""
STEP_FLAGS = (*OUTCOME_FLAGS, INVALID_ACTION)
"""The info flags (float32 0/1) that describe one step: the outcome flags and `INVALID_ACTION`."""
OBSERVED_KEYS = ("goal", "world", "prev_action", "rng", "steps")
"""The info keys an observation reads (`Env.observe`), besides the quad's qpos: rng and steps
key the depth sensor's noise (`EnvConfig.depth_noisy`; unread without it)."""
SENSOR_STREAM = 0x5E750
"""Folded into an episode's `info["rng"]` for the depth sensor's noise, a stream of its own
beside the splits that `AutoReset` takes of the same key."""
OBS_LATENCY_STREAM = 0x0B5DE1
"""Folded into an episode's key (`Env.initial`) for its observation latency
(`EnvConfig.obs_latency_steps`)."""
ACTION_LATENCY_STREAM = 0xAC7DE1
"""Folded into an episode's key (`Env.initial`) for its action latency
(`EnvConfig.action_latency_steps`)."""
CAMERA_STREAM = 0xCA3E7A
"""Folded into an episode's key (`Env.initial`) for its camera's mount offsets and field of
view (`EnvConfig.camera_randomized`)."""
AIRFRAME_STREAM = 0xA1F
"""Folded into an episode's key (`Env.initial`) for its airframe and air (`physics.Airframe`,
`info["airframe"]`, and the first gust, `info["gust_m_s"]`), drawn only where the config
randomises them."""
DYNAMICS_STREAM = 0xD1A
"""Folded into an episode's `info["rng"]` for a step's gust and control-period jitter
(`Env.dynamics_key`), a stream of its own beside `SENSOR_STREAM`."""
COMPILE_DEFAULTS = {
    "substep_unroll": 1,
    "sensor_culling": False,
    "culling_tiles": (1, 16),
    "culling_candidates": 4,
    "sensor_kernel": "xla",
}
"""`EnvConfig`'s compile options (how a step is compiled, not what it computes), each at one
value: configs that differ only in these share one scene."""
FINAL_OBS_CHUNK_FRACTION = 32
"""`AutoReset.step_batch` renders terminal observations in chunks of ceil(N / this) envs by
default: one pass where fewer than 1/32 of the envs end on a step, more passes (still exact)
where more do (`experiments/bench_env.py --sections cameras` reports the fractions)."""
OVERFLOW_CHUNK_FRACTION = 32
"""`Env.observe_batch` renders the images whose culled cast overflowed in chunks of
ceil(N / this) envs (`compaction.where_map`)."""


def observation_shapes(config: EnvConfig) -> dict[str, tuple[int, ...]]:
    """{name: shape} of one env's observation dict (`Env.observe`), in its order: depth
    (rows, cols), heading (), distance (), and prev_action (A,) where the config observes it."""
    shapes = {"depth": (config.image_rows, config.image_cols), "heading": (), "distance": ()}
    if config.obs_prev_action:
        shapes["prev_action"] = (config.num_actions,)
    return shapes


def _describe(action: Any) -> str:
    """`action` for an error message, on one line (a traced array's repr may hold its values)."""
    if isinstance(action, jax.Array | np.ndarray):
        traced = " (traced)" if isinstance(action, jax.core.Tracer) else ""
        return f"an array of dtype {action.dtype} and shape {action.shape}{traced}"
    return repr(action)


@struct.dataclass
class State:
    data: mjx.Data
    obs: dict[str, jax.Array]  # depth (H, W) in [0, 1]; heading (); distance ()
    reward: jax.Array  # ()
    done: jax.Array  # () float32, 1.0 on the step that ends the episode
    info: dict[str, Any]
    # info: goal (3,), start (3,), world (`worlds.World`, the episode's), goal_reached,
    # collision, truncated, nonfinite, invalid_action () float32; steps () int32; prev_action
    # () int32 (-1 before the first and after an invalid one); return (), path_length () of the
    # episode so far; rng (2,) uint32. Only with the config's options on (`EnvConfig`), D
    # each latency range's high end: obs_latency_steps () int32, qpos_history (D, nq);
    # action_latency_steps () int32, command_queue (D, 2); camera_mount_rad (3,),
    # camera_hfov_rad (); airframe (`physics.Airframe`, the episode's); gust_m_s (2,),
    # the gust of the last step flown.


_MODELS: dict[tuple[EnvConfig, Any], tuple[mujoco.MjModel, mjx.Model]] = {}
_MODELS_LOCK = threading.Lock()


def _models(cfg: EnvConfig, device: Any) -> tuple[mujoco.MjModel, mjx.Model]:
    """`cfg`'s scene as a MuJoCo model and as an MJX model on `device`, built once per process
    for all splits and compile options: the scene depends on neither (tested), and
    `mjx.put_model`'s ~150 transfers take ~0.5 s on a GPU (the test env of every evaluation
    would pay them again). Neither model is ever written to."""
    key = (cfg.replace(split="train", **COMPILE_DEFAULTS), device)
    with _MODELS_LOCK:
        if key not in _MODELS:
            mj_model = scene.build_model(cfg)
            _MODELS[key] = (mj_model, mjx.put_model(mj_model, device=device))
        return _MODELS[key]


class Env:
    """The paper's task. `make_env()` builds one with the defaults."""

    def __init__(self, config: EnvConfig | None = None):
        self.config = cfg = config if config is not None else EnvConfig()
        # this process's own first device: in a multi-host job, jax.devices()[0] (MJX's default)
        # belongs to process 0 and other processes cannot reach it
        self._device = jax.local_devices()[0]
        self.mj_model, self.mjx_model = _models(cfg, self._device)
        self.worlds = worlds.make_worlds(cfg.world, cfg.split, cfg.flight_altitude_m, self.mj_model)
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
        self.physics = physics.make(cfg, self.mj_model, self.mjx_model)

    # An env is a pure function of its config: two of the same config are equal, so that
    # jitted functions taking an env as a static argument compile once for both.
    @property
    def _key(self) -> tuple:
        return (type(self), self.config, self._device)

    def __eq__(self, other) -> bool:
        return isinstance(other, Env) and self._key == other._key

    def __hash__(self) -> int:
        return hash(self._key)

    @property
    def num_actions(self) -> int:
        """The number of discrete actions (forward speeds x yaw rates; 15 by default)."""
        return self.config.num_actions

    @property
    def action_size(self) -> int:
        """The number of discrete actions, `num_actions` (Brax / MuJoCo Playground's name). The
        action space is discrete: `step` takes one integer index in [0, action_size), not a
        vector of this size as Brax's continuous envs do (`uav_rl.BraxEnv` adapts those)."""
        return self.num_actions

    @property
    def observation_size(self) -> dict[str, tuple[int, ...]]:
        """{key: shape} of one observation dict, MuJoCo Playground's convention for dict
        observations: depth (rows, cols), heading (), distance (), prev_action (A,) where the
        config observes it."""
        return observation_shapes(self.config)

    def _action(self, action: Any) -> tuple[jax.Array, jax.Array]:
        """(index (), valid () bool) of one action, an integer scalar in [0, num_actions): a
        Python int, a NumPy integer or an integer array of shape (), of any integer dtype.

        Checked when traced, whatever the value: TypeError for another dtype (float, bool,
        None, object), ValueError for another shape. A value known on the host (not a tracer)
        is checked too: ValueError outside [0, num_actions); `valid` is then True. A traced
        value cannot be: `valid` is False where it is out of range, and `index` then indexes
        some row of the action table (which the caller must not use)."""
        n = self.num_actions
        allowed = f"action must be an integer scalar in [0, {n})"
        if isinstance(action, int) and not isinstance(action, bool):
            dtype, shape = np.dtype(np.int64), ()
        elif isinstance(action, jax.Array | np.ndarray | np.generic):  # tracers included
            dtype, shape = action.dtype, action.shape
        else:  # None, float, bool, str, a list, ...
            dtype = shape = None
        if dtype is None or not jp.issubdtype(dtype, jp.integer):
            raise TypeError(f"{allowed}; got {_describe(action)}")
        if shape != ():
            raise ValueError(f"{allowed}; got {_describe(action)}")
        if not isinstance(action, jax.core.Tracer):
            value = int(action)
            if not 0 <= value < n:
                raise ValueError(f"{allowed}; got {value}")
            return jp.int32(value), jp.bool_(True)
        valid = action >= 0
        if n <= jp.iinfo(dtype).max:  # else every value of the dtype is below n
            valid &= action < n
        return action, valid

    def _command(self, index: jax.Array, valid: jax.Array) -> tuple[jax.Array, jax.Array]:
        """(forward speed () m/s, yaw rate () rad/s) of action `index`; hover (0, 0) where not
        `valid`."""
        row = jp.where(valid, self._action_table[index], 0.0)
        return row[0], row[1]

    def decode_action(self, action: jax.Array) -> tuple[jax.Array, jax.Array]:
        """One action, an integer scalar in [0, num_actions), -> (forward speed () m/s, yaw
        rate () rad/s); for a batch, `jax.vmap(env.decode_action)`. TypeError for another
        dtype, ValueError for another shape or for a value out of range known on the host; a
        traced out-of-range value decodes to the hover command (0, 0), as `advance` flies it."""
        return self._command(*self._action(action))

    def quad_pose(self, data: mjx.Data) -> tuple[jax.Array, jax.Array]:
        """Position (3,) and quaternion (4,) of the quad's free joint."""
        return self._pose(data.qpos)

    def _pose(self, qpos: jax.Array) -> tuple[jax.Array, jax.Array]:
        return qpos[self._qadr : self._qadr + 3], qpos[self._qadr + 3 : self._qadr + 7]

    @property
    def geometry(self) -> sensor.Geometry:
        """The fixed layout's primitives (family "paper"); sampled families have one per world
        (ValueError here): `env.worlds.geometry(state.info["world"])`."""
        return self.worlds.geometry(None)

    def depth_image(self, data: mjx.Data, world: worlds.World | None = None) -> jax.Array:
        """(H, W) z-depth in metres seen by camera `depth` for an mjx.Data in `world` (the
        episode's, `state.info["world"]`; may be left out for the fixed "paper" family)."""
        geom = self.worlds.geometry(world)
        return sensor.depth_image(geom, self.camera, *self.quad_pose(data))

    @property
    def observed_keys(self) -> tuple[str, ...]:
        """The info keys `observe` reads under this config (`OBSERVED_KEYS`, and those of the
        config's options that an observation depends on): what the batched paths pass it."""
        cfg, keys = self.config, OBSERVED_KEYS
        if cfg.obs_delayed:
            keys += ("obs_latency_steps", "qpos_history")
        if cfg.camera_randomized:
            keys += ("camera_mount_rad", "camera_hfov_rad")
        return keys

    def observe(self, qpos: jax.Array, info: dict[str, Any]) -> dict[str, jax.Array]:
        """The observation of a quad at `qpos` (nq,) in the episode of `info`, of which it reads
        the `observed_keys`: depth (H, W) in [0, 1] (with the sensor noise of the config's
        `depth_*` fields, drawn from `sensor_key(info)`), heading () rad, distance () m, and
        prev_action (A,) one-hot where the config observes it. With `obs_latency_steps` on,
        the depth, heading and distance are those of the pose `obs_latency_steps` steps before
        `qpos` (`observed_qpos`)."""
        qpos = self.observed_qpos(qpos, info)
        return self._observation(qpos, info, self._depth(qpos, info))

    def observed_qpos(self, qpos: jax.Array, info: dict[str, Any]) -> jax.Array:
        """The pose (nq,) an observation at `qpos` shows in the episode of `info`: `qpos` itself,
        or with `obs_latency_steps` on the one of info's `obs_latency_steps` steps earlier
        (from its `qpos_history`; the start pose before the episode's first steps)."""
        if not self.config.obs_delayed:
            return qpos
        poses = jp.concatenate([qpos[None], info["qpos_history"]])  # (D + 1, nq), newest first
        return poses[info["obs_latency_steps"]]

    def episode_camera(self, info: dict[str, Any]) -> sensor.Camera:
        """The depth camera of the episode of `info`: `camera`, or with the config's camera
        ranges on (`EnvConfig.camera_randomized`) it turned on its mount by info's
        camera_mount_rad and with its horizontal FOV camera_hfov_rad (`sensor.mounted`)."""
        if not self.config.camera_randomized:
            return self.camera
        nominal = np.tan(np.radians(self.config.horizontal_fov_deg) / 2)
        scale = jp.tan(info["camera_hfov_rad"] / 2) / nominal
        return sensor.mounted(self.camera, info["camera_mount_rad"], scale)

    @property
    def _kernel(self) -> bool:
        """Whether the images are cast by the fused kernel (`EnvConfig.sensor_kernel`)."""
        return sensor_kernel.chosen(self.config.sensor_kernel)

    def _depth(self, qpos: jax.Array, info: dict[str, Any]) -> jax.Array:
        """(H, W) z-depth in metres, every ray against every primitive."""
        geom = self.worlds.geometry(info["world"])
        return sensor.depth_image(geom, self.episode_camera(info), *self._pose(qpos), self._kernel)

    def _observation(self, qpos, info, depth: jax.Array) -> dict[str, jax.Array]:
        """`observe`'s dict with the exact depth image (H, W) in metres already cast; the
        sensor's noise, where the config has some, is drawn here, so that every path
        (`observe`, `observe_batch`, `AutoReset`'s terminal observations) reads the same."""
        depth = self._sensed(depth, info)
        pos, quat = self._pose(qpos)
        goal = info["goal"]
        obs = {
            "depth": depth / self.config.max_range_m,
            "heading": task.heading_error(pos, yaw_of(quat_to_mat(quat)), goal),
            "distance": jp.linalg.norm(goal - pos),
        }
        if self.config.obs_prev_action:  # one_hot(-1) is all zeros
            obs["prev_action"] = jax.nn.one_hot(info["prev_action"], self.num_actions)
        return obs

    def sensed_depth_m(self, qpos: jax.Array, info: dict[str, Any]) -> jax.Array:
        """(H, W) z-depth in metres as the config's sensor reads it at `qpos` in the episode of
        `info`: what `observe` divides by the max range (the exact image where every `depth_*`
        field is off; of the delayed pose with `obs_latency_steps`). The ROS 2 sim publishes
        it."""
        return self._sensed(self._depth(self.observed_qpos(qpos, info), info), info)

    def _sensed(self, depth: jax.Array, info: dict[str, Any]) -> jax.Array:
        """The exact image `depth` (H, W) m with the config's sensor noise; itself without."""
        cfg = self.config
        if not cfg.depth_noisy:
            return depth
        return sensor.noisy_depth(
            depth,
            self.sensor_key(info),
            cfg.max_range_m,
            noise_std=cfg.depth_noise_std,
            dropout=cfg.depth_dropout,
            quantization_m=cfg.depth_quantization_m,
            min_range_m=cfg.depth_min_range_m,
        )

    def sensor_key(self, info: dict[str, Any]) -> jax.Array:
        """The key of the depth noise of an observation in the episode of `info`: its rng
        (split every step by `AutoReset`) with its step count folded in, so that steps differ
        under a plain `step` too (whose rng stays the episode's), and so do the terminal
        observation and the next episode's first, which `AutoReset` keys alike."""
        stream = jax.random.fold_in(info["rng"], SENSOR_STREAM)
        return jax.random.fold_in(stream, info["steps"])

    def observe_batch(self, qpos: jax.Array, info: dict[str, Any]) -> dict[str, jax.Array]:
        """`observe` of a batch: qpos (N, nq), info with a leading env axis N. With
        `EnvConfig.sensor_culling` each image is cast against the primitives that reach its
        tiles (`sensor.depth_image_culled`), and the images where a tile overflowed are cast
        again in full, only those (`compaction.where_map`); without it, `vmap(observe)`."""
        cfg = self.config
        if not cfg.sensor_culling:
            return jax.vmap(self.observe)(qpos, info)
        seen = {k: info[k] for k in self.observed_keys}
        qpos = jax.vmap(self.observed_qpos)(qpos, seen)

        def culled(q, i):
            geom, cam = self.worlds.geometry(i["world"]), self.episode_camera(i)
            return sensor.depth_image_culled(
                geom,
                cam,
                *self._pose(q),
                cfg.culling_tiles,
                cfg.culling_candidates,
                kernel=self._kernel,
            )

        depth, overflow = jax.vmap(culled)(qpos, seen)  # (N, H, W), (N,)
        n = qpos.shape[0]
        depth = compaction.where_map(
            self._depth, overflow, (qpos, seen), depth, -(-n // OVERFLOW_CHUNK_FRACTION)
        )
        return jax.vmap(self._observation)(qpos, seen, depth)

    def initial(self, key: jax.Array) -> tuple[mjx.Data, dict[str, Any]]:
        """A fresh episode's physics state and info drawn from `key` (`reset` without its
        observation)."""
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
            **{k: zero for k in STEP_FLAGS},
            "steps": jp.zeros((), jp.int32),
            "prev_action": jp.full((), -1, jp.int32),
            "return": zero,
            "path_length": zero,
            "rng": k_next,
        }
        if cfg.airframe_randomised:
            k_airframe, k_gust = jax.random.split(jax.random.fold_in(key, AIRFRAME_STREAM))
            info["airframe"] = physics.draw(cfg, k_airframe, self.mj_model.nu)
            if cfg.wind_gust_m_s > 0:
                info["gust_m_s"] = physics.stationary_gust(cfg, k_gust)
        info.update(self._timing_and_camera(key, qpos))
        return data, info

    def _timing_and_camera(self, key: jax.Array, qpos: jax.Array) -> dict[str, Any]:
        """The info entries of the config's latency and camera options for an episode drawn
        from `key` (a stream of its own per option) and starting at `qpos` (nq,); none for an
        option that is off (`EnvConfig.obs_latency_steps`, `action_latency_steps`,
        `camera_randomized`)."""
        cfg, out = self.config, {}

        def steps(stream, low_high):  # () int32 uniform in [low, high]
            low, high = low_high
            return jax.random.randint(jax.random.fold_in(key, stream), (), low, high + 1)

        if cfg.obs_delayed:
            out["obs_latency_steps"] = steps(OBS_LATENCY_STREAM, cfg.obs_latency_steps)
            out["qpos_history"] = jp.tile(qpos, (cfg.obs_latency_steps[1], 1))
        if cfg.action_delayed:
            out["action_latency_steps"] = steps(ACTION_LATENCY_STREAM, cfg.action_latency_steps)
            out["command_queue"] = jp.zeros((cfg.action_latency_steps[1], 2), jp.float32)
        if cfg.camera_randomized:
            low, high = np.radians(
                [getattr(cfg, name) for name in CAMERA_RANGE_FIELDS], dtype=np.float32
            ).T  # (4,) each: roll, pitch, yaw, FOV offset
            u = jax.random.uniform(jax.random.fold_in(key, CAMERA_STREAM), (4,), jp.float32)
            draw = low + u * (high - low)
            out["camera_mount_rad"] = draw[:3]
            out["camera_hfov_rad"] = np.radians(np.float32(cfg.horizontal_fov_deg)) + draw[3]
        return out

    def dynamics_key(self, info: dict[str, Any]) -> jax.Array:
        """The key of the gust and the control-period jitter of the next step in the episode of
        `info`: its rng with its step count folded in, as `sensor_key` (so steps differ under a
        plain `step` too), in a stream of its own."""
        stream = jax.random.fold_in(info["rng"], DYNAMICS_STREAM)
        return jax.random.fold_in(stream, info["steps"])

    def step_dynamics(
        self, info: dict[str, Any]
    ) -> tuple[physics.Airframe | None, jax.Array | None, dict[str, Any]]:
        """(the airframe the next step flies, in its wind with the step's new gust; the step's
        substep count () int32; the info entries it updates) from the episode of `info`, each
        None / empty where the config leaves it off."""
        cfg = self.config
        airframe, count, updates = info.get("airframe"), None, {}
        if airframe is None and not cfg.control_jitter_substeps:
            return None, None, updates
        key = self.dynamics_key(info)
        if cfg.wind_gust_m_s > 0:
            gust = physics.next_gust(cfg, info["gust_m_s"], jax.random.fold_in(key, 0))
            airframe = physics.with_gust(airframe, gust)
            updates["gust_m_s"] = gust
        if cfg.control_jitter_substeps:
            j = cfg.control_jitter_substeps
            count = cfg.substeps + jax.random.randint(jax.random.fold_in(key, 1), (), -j, j + 1)
        return airframe, count, updates

    def where_data(self, cond: jax.Array, a: mjx.Data, b: mjx.Data) -> mjx.Data:
        """Physics state `a` where `cond` () else `b` (`physics`' select)."""
        return self.physics.where(cond, a, b)

    def reset(self, key: jax.Array) -> State:
        data, info = self.initial(key)
        zero = jp.zeros((), jp.float32)
        return State(data, self.observe(data.qpos, info), zero, zero, info)

    def advance(
        self, state: State, action: jax.Array
    ) -> tuple[mjx.Data, jax.Array, jax.Array, dict[str, Any]]:
        """Physics, collisions, reward and termination of one control step from `state` under
        `action`, an integer scalar in [0, num_actions) (any integer dtype); no render. Returns
        (data, reward (), done (), info).

        A bad action is refused when traced: TypeError for a dtype that is not an integer one
        (float, bool, None, object), ValueError for a shape other than (); and ValueError for
        a value out of range known on the host (a Python int, a NumPy integer, an array that
        is not traced). A traced value out of range (inside jit, vmap or scan, where it cannot
        be raised on) is flown as a hover command (forward speed 0, yaw rate 0), the step has
        `info["invalid_action"]` 1.0 (0.0 on every other step) and `prev_action` -1 (observed
        as no previous action); the step is otherwise a step like any other."""
        index, valid = self._action(action)
        forward, yaw_rate = self._command(index, valid)
        prev_action = jp.where(valid, index.astype(jp.int32), -1)
        return self.advance_command(state, forward, yaw_rate, prev_action, invalid=~valid)

    def advance_command(
        self,
        state: State,
        forward: jax.Array,
        yaw_rate: jax.Array,
        prev_action: jax.Array | int = -1,
        *,
        invalid: jax.Array | bool = False,
    ) -> tuple[mjx.Data, jax.Array, jax.Array, dict[str, Any]]:
        """`advance` under a velocity command instead of an action index: forward speed ()
        m/s and yaw rate () rad/s (float32), flown through the same cascaded controller,
        collision test, reward and termination (a ROS 2 `Twist`, `uav_rl.ros2`). The caller
        keeps the command within the vehicle's limits. `prev_action` () int32 is recorded as
        the step's previous action (-1: none of the discrete ones), `invalid` as
        `info["invalid_action"]`. With `action_latency_steps` on, the command is queued and the
        one chosen `info["action_latency_steps"]` steps earlier flies (hover before the first)."""
        cfg, geom = self.config, self.worlds.geometry(state.info["world"])
        forward, yaw_rate, queued = self._flown_command(state.info, forward, yaw_rate)
        airframe, count, dynamics = self.step_dynamics(state.info)
        data, hit = self.physics.substeps(state.data, forward, yaw_rate, geom, airframe, count)
        finite = jp.all(jp.isfinite(data.qpos)) & jp.all(jp.isfinite(data.qvel))
        # A non-finite state never reaches an observation: keep the last finite one.
        data = self.where_data(finite, data, state.data)
        pos, _ = self.quad_pose(data)
        prev_pos, _ = self.quad_pose(state.data)
        distance = jp.linalg.norm(state.info["goal"] - pos)

        collided = (hit | task.out_of_arena(cfg, pos)) & finite
        failed = collided | ~finite
        goal_reached = (distance < cfg.goal_radius_m) & ~failed
        steps = state.info["steps"] + 1
        truncated = (steps >= cfg.max_episode_steps) & ~failed & ~goal_reached
        # the observed distance is the delayed pose's under obs latency: the reward's is true
        prev_distance = (
            jp.linalg.norm(state.info["goal"] - prev_pos)
            if cfg.obs_delayed
            else state.obs["distance"]
        )
        reward = task.reward(cfg, prev_distance, distance, goal_reached, failed)
        f32 = lambda b: b.astype(jp.float32)
        info = {
            **state.info,
            "goal_reached": f32(goal_reached),
            "collision": f32(collided),
            "truncated": f32(truncated),
            "nonfinite": f32(~finite),
            "steps": steps,
            INVALID_ACTION: f32(jp.asarray(invalid)),
            "prev_action": jp.asarray(prev_action, jp.int32),
            "return": state.info["return"] + reward,
            "path_length": state.info["path_length"] + jp.linalg.norm(pos[:2] - prev_pos[:2]),
            **queued,
            **dynamics,
        }
        if cfg.obs_delayed:  # this step's start pose joins the history, newest first
            history = state.info["qpos_history"]
            info["qpos_history"] = jp.concatenate([state.data.qpos[None], history[:-1]])
        return data, reward, f32(failed | goal_reached | truncated), info

    def _flown_command(
        self, info: dict[str, Any], forward: jax.Array, yaw_rate: jax.Array
    ) -> tuple[jax.Array, jax.Array, dict[str, Any]]:
        """(forward () m/s, yaw rate () rad/s, info entries) of the command that flies this step
        given the one chosen: itself; with `action_latency_steps` on the one chosen
        `info["action_latency_steps"]` steps earlier, from `info["command_queue"]` (hover before
        the first), and the queue with the chosen one pushed in."""
        if not self.config.action_delayed:
            return forward, yaw_rate, {}
        chosen = jp.stack([jp.asarray(forward, jp.float32), jp.asarray(yaw_rate, jp.float32)])
        queue = jp.concatenate([chosen[None], info["command_queue"]])  # (D + 1, 2), newest first
        flown = queue[info["action_latency_steps"]]
        return flown[0], flown[1], {"command_queue": queue[:-1]}

    def step(self, state: State, action: jax.Array) -> State:
        """One control step under `action`, an integer scalar in [0, num_actions): `advance`
        (which says what a bad action does), then the observation."""
        data, reward, done, info = self.advance(state, action)
        return State(data, self.observe(data.qpos, info), reward, done, info)

    def step_batch(self, state: State, action: jax.Array) -> State:
        """`vmap(step)` over a batch (state (N,), action (N,)), observed by `observe_batch`
        (culled where the config says so)."""
        data, reward, done, info = jax.vmap(self.advance)(state, action)
        return State(data, self.observe_batch(data.qpos, info), reward, done, info)


_STEP_KEYS = (*STEP_FLAGS, "rng")
"""The info keys of a step rather than of an episode: every other key of `Env.initial`'s info
(goal, start, world, steps, prev_action, return, path_length, and those of the config's
options) is the episode's, and `AutoReset` takes the next episode's where one ends."""


class AutoReset:
    """Auto-reset for batched training: on the step that ends an episode the returned state is a
    fresh episode (new start, goal and world drawn from the state's own RNG, not a cached
    reset), while `reward`, `done` and the step's flags (`STEP_FLAGS`: the outcome flags and
    `invalid_action`) are those of the ending step. The
    finished episode's totals are in `info["final_return"]`, `info["final_steps"]`,
    `info["final_path_length"]`.

    With `final_obs=True` (default) the terminal observation is kept in `info["final_obs"]`:
    `step` (one env, vmapped by the caller) renders it beside the next episode's first
    observation on every step (under vmap both branches of a select run); `step_batch` (a batch)
    renders it only for the envs that ended. A trainer that never bootstraps from the terminal
    observation passes `final_obs=False`: no `final_obs` key.
    """

    def __init__(self, env: Env, final_obs: bool = True, final_obs_chunk: int | None = None):
        if final_obs_chunk is not None and not (
            isinstance(final_obs_chunk, int) and final_obs_chunk >= 1
        ):
            raise ValueError(
                f"final_obs_chunk must be None or an int >= 1; got {final_obs_chunk!r}"
            )
        self.env = env
        self.final_obs = final_obs
        self.final_obs_chunk = final_obs_chunk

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

    def _transition(self, state: State, action: jax.Array):
        """One env's step before any render: (data, the step's physics state; data_next, the
        next episode's where this one ended; reward; done; nxt, the step's info; info, the
        returned info without final_obs)."""
        env = self.env
        key_next, key_reset = jax.random.split(state.info["rng"])
        inner = {k: v for k, v in state.info.items() if not k.startswith("final_")}
        data, reward, done, nxt = env.advance(
            state.replace(info={**inner, "rng": key_next}), action
        )
        fresh_data, fresh = env.initial(key_reset)
        ended = done > 0
        pick = lambda a, b: jax.tree.map(lambda x, y: jp.where(ended, x, y), a, b)
        episode = [k for k in fresh if k not in _STEP_KEYS]
        info = {
            **pick({k: fresh[k] for k in episode}, {k: nxt[k] for k in episode}),
            **{k: nxt[k] for k in STEP_FLAGS},
            "rng": nxt["rng"],
            "final_return": nxt["return"],
            "final_steps": nxt["steps"],
            "final_path_length": nxt["path_length"],
        }
        return data, env.where_data(ended, fresh_data, data), reward, done, nxt, info

    def step(self, state: State, action: jax.Array) -> State:
        env = self.env
        data, data_next, reward, done, nxt, info = self._transition(state, action)
        if not self.final_obs:
            return State(data_next, env.observe(data_next.qpos, info), reward, done, info)
        final_obs = env.observe(data.qpos, nxt)
        obs = env.observe(data_next.qpos, info)
        info["final_obs"] = final_obs
        return State(data_next, obs, reward, done, info)

    def step_batch(self, state: State, action: jax.Array) -> State:
        """`vmap(step)` over a batch (state (N,), action (N,)), rendering what is needed once:
        the next observations by `Env.observe_batch` (culled where the config says so), and
        the terminal observations of the envs whose episode ended this step only, in chunks of
        `final_obs_chunk` envs (default ceil(N / `FINAL_OBS_CHUNK_FRACTION`);
        `compaction.where_map`, exact for any count). Every other env's terminal observation
        is its next observation, which is what `step` renders for it (the same episode at the
        same pose). The result equals
        `vmap(step)`'s; with `sensor_culling` the depth images agree to float32 rounding."""
        env = self.env
        data, data_next, reward, done, nxt, info = jax.vmap(self._transition)(state, action)
        obs = env.observe_batch(data_next.qpos, info)
        if not self.final_obs:
            return State(data_next, obs, reward, done, info)
        n = done.shape[0]
        chunk = self.final_obs_chunk or -(-n // FINAL_OBS_CHUNK_FRACTION)
        seen = {k: nxt[k] for k in env.observed_keys}
        info["final_obs"] = compaction.where_map(
            env.observe, done > 0, (data.qpos, seen), obs, chunk
        )
        return State(data_next, obs, reward, done, info)


def make_config(
    config: EnvConfig | None = None,
    *,
    split: str | None = None,
    world: str | worlds.WorldConfig | None = None,
    **overrides,
) -> EnvConfig:
    """The `EnvConfig` that `make_env` with the same arguments builds its env from. A world
    file (`world=PATH`, `uav_rl.world_files`) whose layout the env rejects raises
    `WorldFileError` naming the file."""
    cfg = config if config is not None else EnvConfig()
    if split is not None:
        overrides["split"] = split
    if world is not None:
        overrides["world"] = worlds.family(world)
    try:
        return cfg.replace(**overrides) if overrides else cfg
    except ConfigError as e:
        if isinstance(world, worlds.WorldConfig) or world is None or world in worlds.FAMILIES:
            raise
        from uav_rl.world_files import WorldFileError

        raise WorldFileError(f"{world}: {e}") from e


def make_env(
    config: EnvConfig | None = None,
    *,
    split: str | None = None,
    world: str | worlds.WorldConfig | None = None,
    **overrides,
) -> Env:
    """The env with the paper's defaults; `split="test"` for the test rectangles (or held-out
    worlds), `world="random"` (a family of `worlds.FAMILIES` or a `WorldConfig`, e.g.
    `worlds.of_layout(layout)` for a fixed world of another map) for a new world every
    episode, any other `EnvConfig` field as a keyword, or a whole `EnvConfig`."""
    return Env(make_config(config, split=split, world=world, **overrides))
