"""The physics of one control step, chosen once per env from `EnvConfig.physics`.

Both objects have one interface: `substeps(data, forward, yaw_rate, geom) -> (data, hit)` runs
a control step's `EnvConfig.substeps` physics steps under the cascaded controller (the action's
forward speed (m/s) and yaw rate (rad/s) held) and says whether the hull sphere touched any
primitive of `geom` after any of them; `where(cond, a, b)` selects between two physics states.

- `RigidPhysics` ("rigid", the default): the quad's own free-body step (`rigid_body.py`) on the
  state's components, elementwise, so that XLA fuses each loop iteration's substeps into a
  kernel or two; the hull is checked at every substep's position, all at once after them.
- `MjxPhysics` ("mjx"): the generic `mjx.step`, the reference path.
"""

from __future__ import annotations

import functools
from typing import Protocol

import jax
import jax.numpy as jp
import mujoco
from mujoco import mjx

from uav_rl import collision, rigid_body
from uav_rl.config import EnvConfig
from uav_rl.quadrotor import rotor_thrusts, rotor_thrusts_parts
from uav_rl.sensor import Geometry


class Physics(Protocol):
    """What an env needs of its physics."""

    def substeps(
        self, data: mjx.Data, forward: jax.Array, yaw_rate: jax.Array, geom: Geometry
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

    def substeps(
        self, data: mjx.Data, forward: jax.Array, yaw_rate: jax.Array, geom: Geometry
    ) -> tuple[mjx.Data, jax.Array]:
        """`data` after one control step, and whether the hull touched `geom` () bool."""

        def substep(parts, _):
            pos, quat, vel, omega, _ = parts
            ctrl = rotor_thrusts_parts(pos, quat, vel, omega, forward, yaw_rate, self._altitude_m)
            pos, quat, vel, omega = self._rigid.step_parts(pos, quat, vel, omega, ctrl)
            return (pos, quat, vel, omega, ctrl), jp.stack(pos)

        ctrl0 = tuple(data.ctrl[i] for i in range(self._nu))
        parts = (*rigid_body.split_state(data.qpos, data.qvel), ctrl0)
        parts, visited = jax.lax.scan(
            substep, parts, None, length=self._substeps, unroll=self._unroll
        )
        pos, quat, vel, omega, ctrl = parts
        collides = functools.partial(collision.collides, geom, radius=self._radius_m)
        hit = jp.any(jax.vmap(collides)(visited))  # (substeps, 3) -> ()
        time = data.time + self._substeps * self._dt_s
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
        del mj_model
        self._model = mjx_model
        self._substeps = cfg.substeps
        self._altitude_m = cfg.flight_altitude_m
        self._radius_m = cfg.quad_radius_m

    def substeps(
        self, data: mjx.Data, forward: jax.Array, yaw_rate: jax.Array, geom: Geometry
    ) -> tuple[mjx.Data, jax.Array]:
        """`data` after one control step, and whether the hull touched `geom` () bool."""

        def substep(carry, _):
            data, hit = carry
            ctrl = rotor_thrusts(data.qpos, data.qvel, forward, yaw_rate, self._altitude_m)
            data = mjx.step(self._model, data.replace(ctrl=ctrl))
            hit = hit | collision.collides(geom, data.qpos[0:3], self._radius_m)
            return (data, hit), None

        no_hit = jp.zeros((), bool)
        (data, hit), _ = jax.lax.scan(substep, (data, no_hit), None, length=self._substeps)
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
