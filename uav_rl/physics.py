"""The physics of one control step, chosen once per env from `EnvConfig.physics`, and the
randomised airframe it can fly (`Airframe`).

Both objects have one interface: `substeps(data, forward, yaw_rate, geom, airframe, count) ->
(data, hit)` runs a control step's `EnvConfig.substeps` physics steps (`count` of them where
given: the control period's jitter) under the cascaded controller (the action's forward speed
(m/s) and yaw rate (rad/s) held) and says whether the hull sphere touched any primitive of
`geom` after any of them; `airframe` (the episode's, where the config randomises one) scales
the mass, inertia and rotor thrusts and adds the drag of the air; `where(cond, a, b)` selects
between two physics states.

- `RigidPhysics` ("rigid", the default): the quad's own free-body step (`rigid_body.py`) on the
  state's components, elementwise, so that XLA fuses each loop iteration's substeps into a
  kernel or two; the hull is checked at every substep's position, all at once after them.
- `MjxPhysics` ("mjx"): the generic `mjx.step`, the reference path.
"""

from __future__ import annotations

import functools
import math
from typing import Protocol

import jax
import jax.numpy as jp
import mujoco
from flax import struct
from mujoco import mjx

from uav_rl import collision, rigid_body
from uav_rl.config import EnvConfig
from uav_rl.quadrotor import rotor_thrusts, rotor_thrusts_parts
from uav_rl.sensor import Geometry


@struct.dataclass
class Airframe:
    """One episode's airframe and air (`EnvConfig`'s `AIRFRAME_FIELDS`, drawn by `draw`), each
    field None where its config field is off. The controller flies the nominal airframe: it
    sees none of this."""

    mass_scale: jax.Array | None = None  # () mass and inertia over the nominal, 1 + u
    thrust_scale: jax.Array | None = None  # (nu,) each rotor's delivered over commanded thrust
    drag_n_s_m: jax.Array | None = None  # () linear drag coefficient c (N per m/s)
    wind_m_s: jax.Array | None = None  # (2,) horizontal wind (world): the episode's constant
    # wind in `info["airframe"]`; in a step's physics, with the step's gust added


def draw(cfg: EnvConfig, key: jax.Array, nu: int) -> Airframe:
    """An episode's `Airframe` drawn from `key`: each range of `cfg` uniform (one thrust error
    per rotor of `nu`), the wind's direction uniform."""
    k_mass, k_thrust, k_drag, k_speed, k_heading = jax.random.split(key, 5)

    def uniform(k, bounds, shape=()):
        return jax.random.uniform(k, shape, minval=bounds[0], maxval=bounds[1])

    airframe = Airframe()
    if cfg.mass_error != (0.0, 0.0):
        airframe = airframe.replace(mass_scale=1.0 + uniform(k_mass, cfg.mass_error))
    if cfg.thrust_error != (0.0, 0.0):
        airframe = airframe.replace(thrust_scale=1.0 + uniform(k_thrust, cfg.thrust_error, (nu,)))
    if cfg.linear_drag_n_s_m != (0.0, 0.0):
        airframe = airframe.replace(drag_n_s_m=uniform(k_drag, cfg.linear_drag_n_s_m))
    if cfg.wind_speed_m_s != (0.0, 0.0):
        speed = uniform(k_speed, cfg.wind_speed_m_s)
        heading = uniform(k_heading, (-math.pi, math.pi))
        airframe = airframe.replace(wind_m_s=speed * jp.stack([jp.cos(heading), jp.sin(heading)]))
    return airframe


def stationary_gust(cfg: EnvConfig, key: jax.Array) -> jax.Array:
    """(2,) m/s an episode's first gust, drawn from the gust process's stationary law:
    N(0, wind_gust_m_s^2) per horizontal axis."""
    return cfg.wind_gust_m_s * jax.random.normal(key, (2,))


def next_gust(cfg: EnvConfig, gust: jax.Array, key: jax.Array) -> jax.Array:
    """(2,) m/s the gust one control step after `gust` (2,): the exact discretisation of an
    Ornstein-Uhlenbeck process of std `wind_gust_m_s` and correlation time `wind_gust_tau_s`,
    a gust + sqrt(1 - a^2) std N(0, 1) with a = exp(-control_dt_s / wind_gust_tau_s), so that
    the stationary std stays `wind_gust_m_s` and lag-1 correlation is a."""
    a = math.exp(-cfg.control_dt_s / cfg.wind_gust_tau_s)
    noise = cfg.wind_gust_m_s * math.sqrt(1.0 - a * a)
    return a * gust + noise * jax.random.normal(key, (2,))


def with_gust(airframe: Airframe, gust: jax.Array) -> Airframe:
    """`airframe` in the wind of its episode's constant wind plus `gust` (2,) m/s."""
    wind = gust if airframe.wind_m_s is None else airframe.wind_m_s + gust
    return airframe.replace(wind_m_s=wind)


def drag_force(airframe: Airframe, vel: tuple) -> tuple | None:
    """The air's force on the quad (N, world; 3 arrays) at velocity `vel` (3 arrays, m/s,
    world): -c (v - w), w the airframe's horizontal wind; None without drag."""
    c = airframe.drag_n_s_m
    if c is None:
        return None
    if airframe.wind_m_s is None:
        return tuple(-c * v for v in vel)
    w = airframe.wind_m_s
    return (-c * (vel[0] - w[0]), -c * (vel[1] - w[1]), -c * vel[2])


class Physics(Protocol):
    """What an env needs of its physics."""

    def substeps(
        self,
        data: mjx.Data,
        forward: jax.Array,
        yaw_rate: jax.Array,
        geom: Geometry,
        airframe: Airframe | None = None,
        count: jax.Array | None = None,
    ) -> tuple[mjx.Data, jax.Array]: ...

    def where(self, cond: jax.Array, a: mjx.Data, b: mjx.Data) -> mjx.Data: ...


class RigidPhysics:
    """Substeps of `rigid_body.Rigid`, `substep_unroll` of them per iteration of the loop."""

    def __init__(self, cfg: EnvConfig, mj_model: mujoco.MjModel, mjx_model: mjx.Model):
        del mjx_model  # the rigid step reads its constants from the MuJoCo model
        self._rigid = rigid_body.Rigid.from_model(mj_model)
        self._nu = mj_model.nu
        self._dt_s = mj_model.opt.timestep
        self._substeps = cfg.substeps
        self._unroll = cfg.substep_unroll
        self._altitude_m = cfg.flight_altitude_m
        self._radius_m = cfg.quad_radius_m
        self._max_substeps = cfg.substeps + cfg.control_jitter_substeps

    def substeps(
        self,
        data: mjx.Data,
        forward: jax.Array,
        yaw_rate: jax.Array,
        geom: Geometry,
        airframe: Airframe | None = None,
        count: jax.Array | None = None,
    ) -> tuple[mjx.Data, jax.Array]:
        """`data` after one control step of `count` () int32 substeps (default `substeps`;
        at most `substeps + control_jitter_substeps`, the loop's length, whose substeps past
        `count` change nothing) of `airframe` (default the nominal one in still air), and
        whether the hull touched `geom` () bool."""
        scales = {}
        if airframe is not None:
            thrust = airframe.thrust_scale
            per_rotor = None if thrust is None else tuple(thrust[i] for i in range(self._nu))
            scales = {"mass_scale": airframe.mass_scale, "thrust_scale": per_rotor}

        def substep(parts, active):
            pos, quat, vel, omega, _ = parts
            ctrl = rotor_thrusts_parts(pos, quat, vel, omega, forward, yaw_rate, self._altitude_m)
            if airframe is None:
                pos, quat, vel, omega = self._rigid.step_parts(pos, quat, vel, omega, ctrl)
            else:
                force = drag_force(airframe, vel)
                pos, quat, vel, omega = self._rigid.step_parts(
                    pos, quat, vel, omega, ctrl, force=force, **scales
                )
            stepped = (pos, quat, vel, omega, ctrl)
            if active is not None:  # a substep past the step's count keeps the state
                stepped = jax.tree.map(lambda a, b: jp.where(active, a, b), stepped, parts)
            return stepped, jp.stack(stepped[0])

        ctrl0 = tuple(data.ctrl[i] for i in range(self._nu))
        parts = (*rigid_body.split_state(data.qpos, data.qvel), ctrl0)
        if count is None:
            active, length = None, self._substeps
        else:
            active, length = jp.arange(self._max_substeps) < count, self._max_substeps
        parts, visited = jax.lax.scan(substep, parts, active, length=length, unroll=self._unroll)
        pos, quat, vel, omega, ctrl = parts
        collides = functools.partial(collision.collides, geom, radius=self._radius_m)
        hit = jp.any(jax.vmap(collides)(visited))  # (length, 3) -> (); a kept substep's
        # position is the last one run
        steps = self._substeps if count is None else count
        time = data.time + steps * self._dt_s
        data = data.replace(
            qpos=jp.stack([*pos, *quat]),
            qvel=jp.stack([*vel, *omega]),
            ctrl=jp.stack(ctrl),
            time=time,
        )
        return data, hit

    def where(self, cond: jax.Array, a: mjx.Data, b: mjx.Data) -> mjx.Data:
        """`a` where `cond` () else `b`, on the fields the rigid step writes
        (`rigid_body.WRITES`): the others hold `make_data`'s values in every state, so they
        are equal in `a` and `b`."""
        return b.replace(
            **{f: jp.where(cond, getattr(a, f), getattr(b, f)) for f in rigid_body.WRITES}
        )


class MjxPhysics:
    """Substeps of `mjx.step`, the hull checked after each."""

    def __init__(self, cfg: EnvConfig, mj_model: mujoco.MjModel, mjx_model: mjx.Model):
        self._model = mjx_model
        self._body = int(mj_model.jnt_bodyid[0])  # the quad's, whose free joint is the first
        self._substeps = cfg.substeps
        self._max_substeps = cfg.substeps + cfg.control_jitter_substeps
        self._altitude_m = cfg.flight_altitude_m
        self._radius_m = cfg.quad_radius_m

    def model(self, airframe: Airframe | None) -> mjx.Model:
        """The MJX model of `airframe` (the scene's own for None): the quad's `body_mass` and
        `body_inertia` scaled by its mass scale, each actuator's `actuator_gainprm[:, 0]` by
        its rotor's thrust scale (traced per env, as MuJoCo Playground randomises a model)."""
        m = self._model
        if airframe is None:
            return m
        changes = {}
        if airframe.mass_scale is not None:
            changes["body_mass"] = m.body_mass.at[self._body].multiply(airframe.mass_scale)
            changes["body_inertia"] = m.body_inertia.at[self._body].multiply(airframe.mass_scale)
        if airframe.thrust_scale is not None:
            changes["actuator_gainprm"] = m.actuator_gainprm.at[:, 0].multiply(
                airframe.thrust_scale
            )
        return m.replace(**changes)

    def substeps(
        self,
        data: mjx.Data,
        forward: jax.Array,
        yaw_rate: jax.Array,
        geom: Geometry,
        airframe: Airframe | None = None,
        count: jax.Array | None = None,
    ) -> tuple[mjx.Data, jax.Array]:
        """`data` after one control step of `count` () int32 substeps (default `substeps`;
        the loop runs `substeps + control_jitter_substeps`, and those past `count` change
        nothing) of `airframe` (default the nominal one in still air; its drag in the quad's
        `xfrc_applied`, which MJX applies at the body's centre of mass), and whether the hull
        touched `geom` () bool."""
        model = self.model(airframe)

        def substep(carry, active):
            data, hit = carry
            ctrl = rotor_thrusts(data.qpos, data.qvel, forward, yaw_rate, self._altitude_m)
            stepped = data.replace(ctrl=ctrl)
            force = None if airframe is None else drag_force(airframe, tuple(data.qvel[0:3]))
            if force is not None:
                xfrc = stepped.xfrc_applied.at[self._body, 0:3].set(jp.stack(force))
                stepped = stepped.replace(xfrc_applied=xfrc)
            stepped = mjx.step(model, stepped)
            touched = collision.collides(geom, stepped.qpos[0:3], self._radius_m)
            if active is None:
                return (stepped, hit | touched), None
            # a substep past the step's count keeps the state
            stepped = jax.tree.map(lambda a, b: jp.where(active, a, b), stepped, data)
            return (stepped, hit | (active & touched)), None

        no_hit = jp.zeros((), bool)
        if count is None:
            active, length = None, self._substeps
        else:
            active, length = jp.arange(self._max_substeps) < count, self._max_substeps
        (data, hit), _ = jax.lax.scan(substep, (data, no_hit), active, length=length)
        return data, hit

    def where(self, cond: jax.Array, a: mjx.Data, b: mjx.Data) -> mjx.Data:
        """`a` where `cond` () else `b`, field by field."""
        return jax.tree.map(lambda x, y: jp.where(cond, x, y), a, b)


BY_NAME: dict[str, type[Physics]] = {"rigid": RigidPhysics, "mjx": MjxPhysics}
"""`EnvConfig.physics` (one of `config.PHYSICS`) -> its physics."""


def make(cfg: EnvConfig, mj_model: mujoco.MjModel, mjx_model: mjx.Model) -> Physics:
    """The physics `cfg.physics` names, for the scene `mj_model` / `mjx_model` (the quad's free
    joint first in qpos)."""
    return BY_NAME[cfg.physics](cfg, mj_model, mjx_model)
