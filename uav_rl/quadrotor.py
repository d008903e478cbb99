"""Quadrotor constants and the cascaded flight controller (pure JAX).

The airframe follows the Hector quadrotor that ROS/Gazebo UAV studies such as the paper fly:
~1.5 kg, X configuration. The controller tracks the paper's commands (forward speed in the body
frame and yaw rate) and holds a fixed altitude:

  velocity error -> desired acceleration -> desired thrust vector (attitude + collective thrust)
  -> SO(3) attitude error (Lee et al., 2010) -> body torques -> motor mixing -> motor limits.
"""

from __future__ import annotations

import jax.numpy as jp
import numpy as np

GRAVITY_M_S2 = 9.81
MASS_KG = 1.477
INERTIA_KG_M2 = (0.01152, 0.01152, 0.0218)
ARM_LENGTH_M = 0.215  # hub to rotor axis
ROTOR_THRUST_MAX_N = 8.0  # per rotor; hover needs MASS * g / 4 = 3.62 N
ROTOR_TORQUE_PER_THRUST_M = 0.016  # drag torque about the rotor axis per newton of thrust

# Rotors in body frame (x forward, y left, z up): front-left, back-left, back-right, front-right.
_S = ARM_LENGTH_M / np.sqrt(2.0)
ROTOR_XY_M = np.array([[_S, _S], [-_S, _S], [-_S, -_S], [_S, -_S]])  # (4, 2)
ROTOR_SPIN = np.array([1.0, -1.0, 1.0, -1.0])  # sign of each rotor's drag torque about body z

# [thrust, tau_x, tau_y, tau_z] = MIX @ rotor_thrusts
MIX = np.stack(
    [np.ones(4), ROTOR_XY_M[:, 1], -ROTOR_XY_M[:, 0], ROTOR_SPIN * ROTOR_TORQUE_PER_THRUST_M]
)
MIX_INV = np.linalg.inv(MIX)

# Gains: velocity loop ~0.5 s, altitude loop w_n = 2 rad/s, attitude loop w_n = 16 rad/s.
K_VEL_XY = 2.0  # 1/s
MAX_ACCEL_XY = 4.0  # m/s^2, limits the tilt to ~22 deg
K_POS_Z = 4.0  # 1/s^2
K_VEL_Z = 3.0  # 1/s
ATT_WN = 16.0  # rad/s
ATT_ZETA = 0.9
YAW_RATE_GAIN = 12.0  # 1/s, body-z rate loop


def quat_to_mat(q: jp.ndarray) -> jp.ndarray:
    """(4,) unit quaternion (w, x, y, z) -> (3, 3) rotation matrix (body to world)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return jp.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def yaw_of(rot: jp.ndarray) -> jp.ndarray:
    """Heading (rad) of a (3, 3) body-to-world rotation: the angle of body x in the xy plane."""
    return jp.arctan2(rot[1, 0], rot[0, 0])


def _vee(m: jp.ndarray) -> jp.ndarray:
    return jp.array([m[2, 1], m[0, 2], m[1, 0]])


def rotor_thrusts(
    qpos: jp.ndarray,  # (7,) free joint: position (3), quaternion (4)
    qvel: jp.ndarray,  # (6,) linear velocity (world, 3), angular velocity (body, 3)
    forward_m_s: jp.ndarray,  # () commanded speed along the heading
    yaw_rate_rad_s: jp.ndarray,  # () commanded yaw rate
    altitude_m: float,
) -> jp.ndarray:
    """The four rotor thrusts (N), clipped to [0, ROTOR_THRUST_MAX_N], that track the command."""
    rot = quat_to_mat(qpos[3:7])
    psi = yaw_of(rot)
    heading = jp.array([jp.cos(psi), jp.sin(psi), 0.0])
    vel, omega = qvel[:3], qvel[3:]

    # Velocity loop, with the turn's centripetal acceleration fed forward.
    turn = forward_m_s * yaw_rate_rad_s * jp.array([-heading[1], heading[0]])
    acc_xy = K_VEL_XY * (forward_m_s * heading[:2] - vel[:2]) + turn
    acc_xy = acc_xy * jp.minimum(1.0, MAX_ACCEL_XY / (jp.linalg.norm(acc_xy) + 1e-9))
    acc_z = K_POS_Z * (altitude_m - qpos[2]) - K_VEL_Z * vel[2]
    force = MASS_KG * jp.array([acc_xy[0], acc_xy[1], acc_z + GRAVITY_M_S2])  # (3,) world

    b3_des = force / jp.linalg.norm(force)
    b2_des = jp.cross(b3_des, heading)
    b2_des = b2_des / jp.linalg.norm(b2_des)
    rot_des = jp.stack([jp.cross(b2_des, b3_des), b2_des, b3_des], axis=1)
    thrust = force @ rot[:, 2]

    inertia = jp.asarray(INERTIA_KG_M2)
    e_rot = 0.5 * _vee(rot_des.T @ rot - rot.T @ rot_des)
    omega_des = rot.T @ jp.array([0.0, 0.0, yaw_rate_rad_s])  # the heading turns about world z
    k_rot = inertia * ATT_WN**2
    k_omega = inertia * jp.array([2 * ATT_ZETA * ATT_WN, 2 * ATT_ZETA * ATT_WN, YAW_RATE_GAIN])
    torque = -k_rot * e_rot - k_omega * (omega - omega_des) + jp.cross(omega, inertia * omega)

    wrench = jp.concatenate([thrust[None], torque])
    return jp.clip(jp.asarray(MIX_INV, wrench.dtype) @ wrench, 0.0, ROTOR_THRUST_MAX_N)
