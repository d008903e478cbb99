"""Quadrotor constants and the cascaded flight controller (pure JAX).

The airframe follows the Hector quadrotor that ROS/Gazebo UAV studies such as the paper fly:
~1.5 kg, X configuration. The controller tracks the paper's commands (forward speed in the body
frame and yaw rate) and holds a fixed altitude:

  velocity error -> desired acceleration -> desired thrust vector (attitude + collective thrust)
  -> SO(3) attitude error (Lee et al., 2010) -> body torques -> motor mixing -> motor limits.

`rotor_thrusts_parts` computes it on 3-vectors held as tuples of arrays (one entry per component,
any batch shape): only elementwise operations, so that XLA fuses a control step's substeps into a
few kernels instead of launching reductions, small matrix products and concatenations for each
(`rotor_thrusts` is the same function on (7,) / (6,) arrays).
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
    return jp.array(rot_rows((q[0], q[1], q[2], q[3])))


def yaw_of(rot: jp.ndarray) -> jp.ndarray:
    """Heading (rad) of a (3, 3) body-to-world rotation: the angle of body x in the xy plane."""
    return jp.arctan2(rot[1, 0], rot[0, 0])


Vec = tuple  # a 3-vector as (x, y, z), each an array of the same (batch) shape


def dot(a: Vec, b: Vec) -> jp.ndarray:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a: Vec, b: Vec) -> Vec:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def norm(a: Vec) -> jp.ndarray:
    return jp.sqrt(dot(a, a))


def rot_rows(q: tuple) -> tuple[Vec, Vec, Vec]:
    """`quat_to_mat` of q = (w, x, y, z) as its three rows."""
    w, x, y, z = q
    return (
        (1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
        (2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
        (2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)),
    )


_K_ROT = tuple(np.float32(i) * np.float32(ATT_WN**2) for i in INERTIA_KG_M2)
_K_OMEGA = tuple(
    np.float32(i) * np.float32(k)
    for i, k in zip(
        INERTIA_KG_M2, (2 * ATT_ZETA * ATT_WN, 2 * ATT_ZETA * ATT_WN, YAW_RATE_GAIN), strict=True
    )
)


def rotor_thrusts_parts(
    pos: Vec,  # world position
    quat: tuple,  # (w, x, y, z) body to world
    vel: Vec,  # linear velocity, world
    omega: Vec,  # angular velocity, body
    forward_m_s: jp.ndarray,  # commanded speed along the heading
    yaw_rate_rad_s: jp.ndarray,  # commanded yaw rate
    altitude_m: float,
) -> tuple:
    """The four rotor thrusts (N) as a tuple, clipped to [0, ROTOR_THRUST_MAX_N], that track
    the command."""
    rot = rot_rows(quat)
    psi = jp.arctan2(rot[1][0], rot[0][0])  # yaw_of
    hx, hy = jp.cos(psi), jp.sin(psi)

    # Velocity loop, with the turn's centripetal acceleration fed forward.
    turn = forward_m_s * yaw_rate_rad_s
    ax = K_VEL_XY * (forward_m_s * hx - vel[0]) + turn * -hy
    ay = K_VEL_XY * (forward_m_s * hy - vel[1]) + turn * hx
    limit = jp.minimum(1.0, MAX_ACCEL_XY / (jp.sqrt(ax * ax + ay * ay) + 1e-9))
    az = K_POS_Z * (altitude_m - pos[2]) - K_VEL_Z * vel[2]
    force = (MASS_KG * (ax * limit), MASS_KG * (ay * limit), MASS_KG * (az + GRAVITY_M_S2))

    f = norm(force)
    b3 = (force[0] / f, force[1] / f, force[2] / f)
    b2 = cross(b3, (hx, hy, jp.zeros_like(hx)))
    n2 = norm(b2)
    b2 = (b2[0] / n2, b2[1] / n2, b2[2] / n2)
    des = (cross(b2, b3), b2, b3)  # the desired rotation's columns
    col = lambda j: (rot[0][j], rot[1][j], rot[2][j])
    thrust = dot(force, col(2))

    # e_rot = vee(Rd^T R - R^T Rd) / 2 with (Rd^T R)_ij = des_i . col_j
    a = lambda i, j: dot(des[i], col(j))
    e_rot = (0.5 * (a(2, 1) - a(1, 2)), 0.5 * (a(0, 2) - a(2, 0)), 0.5 * (a(1, 0) - a(0, 1)))
    omega_des = tuple(rot[2][i] * yaw_rate_rad_s for i in range(3))  # R^T [0, 0, yaw rate]
    gyro = cross(omega, tuple(INERTIA_KG_M2[i] * omega[i] for i in range(3)))
    torque = tuple(
        -_K_ROT[i] * e_rot[i] - _K_OMEGA[i] * (omega[i] - omega_des[i]) + gyro[i] for i in range(3)
    )
    wrench = (thrust, *torque)
    return tuple(
        jp.clip(sum(float(MIX_INV[k, j]) * wrench[j] for j in range(4)), 0.0, ROTOR_THRUST_MAX_N)
        for k in range(4)
    )


def rotor_thrusts(
    qpos: jp.ndarray,  # (7,) free joint: position (3), quaternion (4)
    qvel: jp.ndarray,  # (6,) linear velocity (world, 3), angular velocity (body, 3)
    forward_m_s: jp.ndarray,  # () commanded speed along the heading
    yaw_rate_rad_s: jp.ndarray,  # () commanded yaw rate
    altitude_m: float,
) -> jp.ndarray:
    """(4,) the four rotor thrusts (N), clipped to [0, ROTOR_THRUST_MAX_N], that track the
    command."""
    parts = rotor_thrusts_parts(
        tuple(qpos[i] for i in range(3)),
        tuple(qpos[i] for i in range(3, 7)),
        tuple(qvel[i] for i in range(3)),
        tuple(qvel[i] for i in range(3, 6)),
        forward_m_s,
        yaw_rate_rad_s,
        altitude_m,
    )
    return jp.stack(parts)
