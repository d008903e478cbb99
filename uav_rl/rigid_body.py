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

`Rigid.step_parts` works on the state's components held as tuples of arrays (elementwise
operations only, the wrench matrix's nonzero entries as constants), so that a control step's
substeps fuse into a few GPU kernels; `Rigid.step` is the same on (7,) / (6,) arrays.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jp
import mujoco
import numpy as np

from uav_rl.quadrotor import cross, norm

WRITES = ("qpos", "qvel", "ctrl", "time")
"""The `mjx.Data` fields an env step on this path writes; every other field keeps the value
`mjx.make_data` gave it, in every state of every episode."""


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
        *,
        mass_scale: jax.Array | None = None,  # () mass and inertia over the model's
        thrust_scale: jax.Array | None = None,  # (nu,) each actuator's gain over the model's
        force: jax.Array | None = None,  # (3,) external force (N, world) at the centre of mass
    ) -> tuple[jax.Array, jax.Array]:
        """(qpos', qvel') after one timestep, as `mj_step` computes them (with the model's
        `body_mass`, `body_inertia` scaled by `mass_scale`, `actuator_gainprm[:, 0]` by
        `thrust_scale`, and `force` in the body's `xfrc_applied`, where given)."""
        pos, quat, vel, omega = self.step_parts(
            *split_state(qpos, qvel),
            tuple(ctrl[i] for i in range(ctrl.shape[0])),
            mass_scale=mass_scale,
            thrust_scale=None if thrust_scale is None else tuple(thrust_scale),
            force=None if force is None else tuple(force),
        )
        return jp.stack([*pos, *quat]), jp.stack([*vel, *omega])

    def step_parts(
        self,
        pos: tuple,
        quat: tuple,
        vel: tuple,
        omega: tuple,
        ctrl: tuple,
        *,
        mass_scale: jax.Array | None = None,
        thrust_scale: tuple | None = None,
        force: tuple | None = None,
    ):
        """`step` on components: position (3), quaternion (4, w x y z), linear velocity (3,
        world), angular velocity (3, body) and ctrl (nu), each a tuple of arrays of one batch
        shape. Returns (pos, quat, vel, omega) after one timestep.

        An episode's airframe, each left out for the model's own: `mass_scale` (an array)
        scales the mass and the inertia; `thrust_scale` (nu arrays) each actuator's force per
        unit of its (clipped) ctrl; `force` (3 arrays) is an external world-frame force (N) at
        the centre of mass, which is where MuJoCo applies a body's `xfrc_applied`."""
        dt = np.float32(self.dt)
        if self.ctrl_range is not None:
            ctrl = tuple(
                jp.clip(c, np.float32(lo), np.float32(hi))
                for c, (lo, hi) in zip(ctrl, self.ctrl_range, strict=True)
            )
        if thrust_scale is not None:
            ctrl = tuple(c * s for c, s in zip(ctrl, thrust_scale, strict=True))
        w32 = self.wrench.astype(np.float32)
        zero = jp.zeros_like(ctrl[0])
        wrench = [  # body frame [force; torque], the matrix's zeros left out
            sum((w32[r, k] * ctrl[k] for k in range(len(ctrl)) if w32[r, k] != 0), zero)
            for r in range(6)
        ]
        inertia = tuple(np.float32(i) for i in self.inertia)
        mass = np.float32(self.mass)
        if mass_scale is not None:
            inertia = tuple(i * mass_scale for i in inertia)
            mass = mass * mass_scale
        gravity = tuple(mass * np.float32(g) for g in self.gravity)
        rotated = _rotate(quat, tuple(wrench[:3]))
        total = tuple(rotated[i] + gravity[i] for i in range(3))
        if force is not None:
            total = tuple(total[i] + force[i] for i in range(3))
        gyro = cross(omega, tuple(inertia[i] * omega[i] for i in range(3)))
        torque = tuple(wrench[3 + i] - gyro[i] for i in range(3))
        vel = tuple(vel[i] + dt * total[i] / mass for i in range(3))
        omega = tuple(omega[i] + dt * torque[i] / inertia[i] for i in range(3))
        pos = tuple(pos[i] + dt * vel[i] for i in range(3))
        return pos, _integrate_quat(quat, omega, dt), vel, omega


def split_state(qpos: jax.Array, qvel: jax.Array) -> tuple[tuple, tuple, tuple, tuple]:
    """(pos, quat, vel, omega) components of a free joint's qpos (..., 7) and qvel (..., 6)."""
    part = lambda x, lo, hi: tuple(x[..., i] for i in range(lo, hi))
    return part(qpos, 0, 3), part(qpos, 3, 7), part(qvel, 0, 3), part(qvel, 3, 6)


def _rotate(q: tuple, v: tuple) -> tuple:
    """Vector `v` rotated by unit quaternion `q` (w, x, y, z): R(q) @ v."""
    w, u = q[0], q[1:]
    t = tuple(2.0 * c for c in cross(u, v))
    ut = cross(u, t)
    return tuple(v[i] + w * t[i] + ut[i] for i in range(3))


def _integrate_quat(q: tuple, omega: tuple, dt) -> tuple:
    """`mju_quatIntegrate`: q * [cos(a/2), axis sin(a/2)] with a = |omega| dt, normalised."""
    speed = norm(omega)
    safe = jp.where(speed > 0, speed, 1.0)
    half = 0.5 * dt * speed
    s = jp.sin(half)
    w2, v2 = jp.cos(half), tuple(omega[i] / safe * s for i in range(3))
    w1, v1 = q[0], q[1:]
    c = cross(v1, v2)
    out = (
        w1 * w2 - (v1[0] * v2[0] + v1[1] * v2[1] + v1[2] * v2[2]),
        *(w1 * v2[i] + w2 * v1[i] + c[i] for i in range(3)),
    )
    n = jp.sqrt(sum(x * x for x in out))
    return tuple(x / n for x in out)
