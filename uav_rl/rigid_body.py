"""A specialised physics step for the quad: one free rigid body under gravity and its rotor
thrusts, integrated exactly as MuJoCo's Euler integrator does (`mj_step` with contacts and
constraints disabled, which is what the env simulates).

For a free joint whose centre of mass is the body origin and whose principal axes are the body
axes (`body_ipos` = 0, `body_iquat` = identity), `mj_step` reduces to

  force (world)  f = R @ F_body(ctrl) + m g          torque (body) tau = T_body(ctrl)
  qacc = [f / m, I^-1 (tau - w x I w)]               (M = diag(m, m, m, I); bias: gravity, gyro)
  qvel' = qvel + h qacc                              (semi-implicit Euler)
  pos' = pos + h v',   quat' = normalise(quat * exp(h w' / 2))   (`mj_integratePos`)

where F_body, T_body are the actuators' site wrenches summed in the body frame. That is ~150
FLOP per substep against the generic pipeline's kinematics, composite inertia, RNE, actuation,
factorisation and solve. `Rigid.from_model` reads every constant from the compiled model and
refuses a model this reduction does not hold for (checked against `mjx.step` and `mj_step` in
tests/test_rigid_body.py). The MJX step stays the reference path: `EnvConfig(physics="mjx")`.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jp
import mujoco
import numpy as np


@dataclasses.dataclass(frozen=True)
class Rigid:
    """Constants of one free body's step, read from a compiled `mujoco.MjModel`."""

    dt: float  # s, the model's timestep
    mass: float  # kg
    inertia: tuple[float, float, float]  # kg m^2, principal, body axes
    gravity: tuple[float, float, float]  # m/s^2, world
    wrench: np.ndarray  # (6, nu) body-frame [force; torque] per unit ctrl of each actuator
    ctrl_range: np.ndarray | None  # (nu, 2) where every actuator is ctrllimited, else None

    @classmethod
    def from_model(cls, m: mujoco.MjModel) -> Rigid:
        """The step of model `m`; ValueError naming the first property it needs and `m` lacks."""

        def need(ok, what: str):
            if not ok:
                raise ValueError(f"the rigid-body step needs {what}; use physics='mjx' instead")

        need(m.nq == 7 and m.nv == 6 and m.njnt == 1, "one free joint (nq=7, nv=6)")
        need(m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE, "a free joint")
        need(m.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER, "the Euler integrator")
        off = mujoco.mjtDisableBit
        need(
            m.opt.disableflags & off.mjDSBL_CONTACT and m.opt.disableflags & off.mjDSBL_CONSTRAINT,
            "contacts and constraints disabled",
        )
        need(not m.opt.disableflags & off.mjDSBL_GRAVITY, "gravity enabled")
        need(not m.opt.enableflags, "no enable flags")
        body = m.jnt_bodyid[0]
        need(m.body_parentid[body] == 0, "the free body to be a child of the world")
        need(np.allclose(m.body_ipos[body], 0.0), "the centre of mass at the body origin")
        need(np.allclose(m.body_iquat[body], [1, 0, 0, 0]), "principal axes = body axes")
        need(m.nbody == 2, "the free body to be the model's only body")
        need(
            not (m.dof_damping.any() or m.dof_armature.any() or m.dof_frictionloss.any()),
            "no joint damping, armature or friction loss",
        )
        need(
            m.opt.density == 0 and m.opt.viscosity == 0 and not np.any(m.opt.wind),
            "no fluid forces",
        )
        need(
            np.all(m.actuator_trntype == mujoco.mjtTrn.mjTRN_SITE)
            and np.all(m.actuator_trnid[:, 1] == -1),
            "site actuators without a reference site",
        )
        need(
            np.all(m.actuator_dyntype == mujoco.mjtDyn.mjDYN_NONE)
            and np.all(m.actuator_gaintype == mujoco.mjtGain.mjGAIN_FIXED)
            and np.all(m.actuator_biastype == mujoco.mjtBias.mjBIAS_NONE),
            "direct actuators (no dynamics, fixed gain, no bias)",
        )
        need(not m.actuator_forcelimited.any(), "no actuator force limits")
        sites = m.actuator_trnid[:, 0]
        need(np.all(m.site_bodyid[sites] == body), "actuator sites on the free body")
        wrench = np.zeros((6, m.nu))
        for i, s in enumerate(sites):
            rot = np.zeros(9)
            mujoco.mju_quat2Mat(rot, m.site_quat[s])
            rot = rot.reshape(3, 3)  # site to body
            gain = m.actuator_gainprm[i, 0]
            force = rot @ m.actuator_gear[i, :3] * gain
            torque = rot @ m.actuator_gear[i, 3:] * gain + np.cross(m.site_pos[s], force)
            wrench[:, i] = np.concatenate([force, torque])
        limited = m.actuator_ctrllimited.astype(bool)
        need(limited.all() or not limited.any(), "every actuator ctrl-limited, or none")
        return cls(
            dt=float(m.opt.timestep),
            mass=float(m.body_mass[body]),
            inertia=tuple(float(x) for x in m.body_inertia[body]),
            gravity=tuple(float(x) for x in m.opt.gravity),
            wrench=wrench,
            ctrl_range=np.array(m.actuator_ctrlrange) if limited.all() else None,
        )

    def step(
        self,
        qpos: jax.Array,  # (7,) position (3, world), quaternion (4, w x y z)
        qvel: jax.Array,  # (6,) linear velocity (world), angular velocity (body)
        ctrl: jax.Array,  # (nu,)
    ) -> tuple[jax.Array, jax.Array]:
        """(qpos', qvel') after one timestep, as `mj_step` computes them."""
        dt = jp.float32(self.dt)
        if self.ctrl_range is not None:
            lo, hi = (jp.asarray(self.ctrl_range[:, j], jp.float32) for j in (0, 1))
            ctrl = jp.clip(ctrl, lo, hi)
        wrench = jp.asarray(self.wrench, jp.float32) @ ctrl  # (6,) body frame
        pos, quat = qpos[:3], qpos[3:7]
        vel, omega = qvel[:3], qvel[3:]
        inertia = jp.asarray(self.inertia, jp.float32)
        force = _rotate(quat, wrench[:3]) + self.mass * jp.asarray(self.gravity, jp.float32)
        torque = wrench[3:] - jp.cross(omega, inertia * omega)
        vel = vel + dt * force / self.mass
        omega = omega + dt * torque / inertia
        return jp.concatenate([pos + dt * vel, _integrate_quat(quat, omega, dt)]), jp.concatenate(
            [vel, omega]
        )


def _rotate(q: jax.Array, v: jax.Array) -> jax.Array:
    """(3,) vector `v` rotated by unit quaternion `q` (w, x, y, z): R(q) @ v."""
    w, u = q[0], q[1:]
    t = 2.0 * jp.cross(u, v)
    return v + w * t + jp.cross(u, t)


def _integrate_quat(q: jax.Array, omega: jax.Array, dt: jax.Array) -> jax.Array:
    """`mju_quatIntegrate`: q * [cos(a/2), axis sin(a/2)] with a = |omega| dt, normalised."""
    speed = jp.linalg.norm(omega)
    axis = omega / jp.where(speed > 0, speed, 1.0)
    half = 0.5 * dt * speed
    r = jp.concatenate([jp.cos(half)[None], axis * jp.sin(half)])
    w1, v1, w2, v2 = q[0], q[1:], r[0], r[1:]
    out = jp.concatenate([(w1 * w2 - v1 @ v2)[None], w1 * v2 + w2 * v1 + jp.cross(v1, v2)])
    return out / jp.linalg.norm(out)
