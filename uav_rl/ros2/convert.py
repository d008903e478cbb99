"""Conversions between the env's arrays and the bridge's ROS 2 messages, both ways, on the host
(NumPy; no DDS). The sim writes with `depth_image`, `odometry`, `goal_pose`, `transforms`,
`obstacle_markers`; the pilot reads with `read_depth`, `read_pose`, `read_goal`, which also take
what a real ROS 2 system sends (other depth encodings, padded rows, big-endian data).

Frames (REP 103 / 105): `map` is the arena's world frame (x, y horizontal, z up, the env's
coordinates); `base_link` the quad's body (x forward, y left, z up); the depth camera's optical
frame looks along body +x with x right and y down. Quaternions are (w, x, y, z) in the env and
(x, y, z, w) in geometry_msgs.
"""

from __future__ import annotations

import numpy as np

from uav_rl.layout import Layout
from uav_rl.ros2 import messages as m


def stamp(ns: int) -> m.Time:
    return m.Time.from_ns(int(ns))


def header(ns: int, frame_id: str = m.MAP_FRAME) -> m.Header:
    return m.Header(stamp(ns), frame_id)


def _rot(q_wxyz: np.ndarray) -> np.ndarray:
    """(3, 3) body-to-world rotation of a unit quaternion (w, x, y, z) (`quat_to_mat`)."""
    w, x, y, z = (float(c) for c in q_wxyz)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _quat(q_wxyz) -> m.Quaternion:
    w, x, y, z = (float(c) for c in q_wxyz)
    return m.Quaternion(x, y, z, w)


def _point(p) -> m.Point:
    return m.Point(*(float(c) for c in p[:3]))


def depth_image(depth_m: np.ndarray, ns: int) -> m.Image:
    """sensor_msgs/Image of an (H, W) z-depth image in metres: 32FC1, row-major, row 0 at the
    top, little endian, in the camera's optical frame."""
    d = np.ascontiguousarray(depth_m, dtype="<f4")
    rows, cols = d.shape
    return m.Image(header(ns, m.CAMERA_FRAME), rows, cols, "32FC1", 0, 4 * cols, d.tobytes())


def odometry(qpos: np.ndarray, qvel: np.ndarray, ns: int) -> m.Odometry:
    """nav_msgs/Odometry of the quad's free joint: pose in `map`; twist in `base_link` (linear
    velocity rotated into the body frame; MuJoCo's free-joint angular velocity already is).
    Covariances are zero: the pose is the simulator's own."""
    qpos, qvel = np.asarray(qpos), np.asarray(qvel)
    lin_body = _rot(qpos[3:7]).T @ np.asarray(qvel[0:3], np.float64)
    pose = m.PoseWithCovariance(m.Pose(_point(qpos[0:3]), _quat(qpos[3:7])))
    twist = m.TwistWithCovariance(
        m.Twist(m.Vector3(*map(float, lin_body)), m.Vector3(*(float(c) for c in qvel[3:6])))
    )
    return m.Odometry(header(ns), m.BODY_FRAME, pose, twist)


def goal_pose(goal: np.ndarray, ns: int) -> m.PoseStamped:
    """geometry_msgs/PoseStamped of the goal position (3,) m in `map` (orientation identity)."""
    return m.PoseStamped(header(ns), m.Pose(_point(goal)))


def transforms(qpos: np.ndarray, ns: int) -> m.TFMessage:
    """/tf: map -> base_link at the quad's pose."""
    t = m.Transform(m.Vector3(*(float(c) for c in qpos[0:3])), _quat(qpos[3:7]))
    return m.TFMessage([m.TransformStamped(header(ns), m.BODY_FRAME, t)])


def camera_transform(camera_offset_m: tuple[float, float, float]) -> m.TFMessage:
    """/tf_static: base_link -> the depth camera's optical frame (z along body +x, x along
    body -y, y along body -z)."""
    optical = m.Quaternion(-0.5, 0.5, -0.5, 0.5)  # rotation with columns (-y, -z, x) of the body
    t = m.Transform(m.Vector3(*map(float, camera_offset_m)), optical)
    return m.TFMessage([m.TransformStamped(header(0, m.BODY_FRAME), m.CAMERA_FRAME, t)])


_GREY = m.ColorRGBA(0.6, 0.6, 0.65, 1.0)
_EDGE = m.ColorRGBA(1.0, 1.0, 1.0, 1.0)


def obstacle_markers(layout: Layout, ns: int) -> m.MarkerArray:
    """visualization_msgs/MarkerArray of a world: a DELETEALL (so that a new world replaces the
    last), a CUBE per box, a CYLINDER per pillar (the capsule's bounding cylinder: as high as
    the pillar), and the arena's edge as a LINE_STRIP on the floor; all in `map`."""
    h = header(ns)
    out = [m.Marker(h, "uav_rl", 0, m.MARKER_CUBE, m.MARKER_DELETEALL)]

    def add(kind, pose, scale, color=_GREY, points=()):
        out.append(
            m.Marker(
                h, "uav_rl", len(out), kind, m.MARKER_ADD, pose, scale, color, points=list(points)
            )  # fmt: skip
        )

    for b in layout.boxes:
        yaw = m.Quaternion(0.0, 0.0, float(np.sin(b.yaw_rad / 2)), float(np.cos(b.yaw_rad / 2)))
        pose = m.Pose(m.Point(b.x_m, b.y_m, b.height_m / 2), yaw)
        add(m.MARKER_CUBE, pose, m.Vector3(2 * b.half_x_m, 2 * b.half_y_m, b.height_m))
    for p in layout.pillars:
        pose = m.Pose(m.Point(p.x_m, p.y_m, p.height_m / 2))
        add(m.MARKER_CYLINDER, pose, m.Vector3(2 * p.radius_m, 2 * p.radius_m, p.height_m))
    e = layout.half_extent_m
    corners = [m.Point(x, y, 0.0) for x, y in ((-e, -e), (e, -e), (e, e), (-e, e), (-e, -e))]
    add(m.MARKER_LINE_STRIP, m.Pose(), m.Vector3(0.05, 0.0, 0.0), _EDGE, corners)
    return m.MarkerArray(out)


class BadInput(ValueError):
    """A message the pilot cannot use; its text says why, in one line."""


_ENCODINGS = {"32FC1": ("f4", 1.0), "16UC1": ("u2", 1e-3), "mono16": ("u2", 1e-3)}
"""Depth encodings the pilot reads -> (dtype, metres per unit): 32FC1 in metres (REP 118);
16UC1 / mono16 in millimetres, as most depth cameras send them (0: no return)."""


def read_depth(img: m.Image, max_range_m: float) -> np.ndarray:
    """(H, W) float32 z-depth in metres of a depth image, clipped to [0, max_range_m]: no
    return (NaN, +inf, 0 in a 16-bit image) reads as max_range_m, as the env's camera reports
    it; -inf (too close, REP 118) as 0. BadInput for another encoding or a short buffer."""
    if img.encoding not in _ENCODINGS:
        raise BadInput(f"depth encoding {img.encoding!r} (the pilot reads {', '.join(_ENCODINGS)})")
    kind, scale = _ENCODINGS[img.encoding]
    dtype = np.dtype((">" if img.is_bigendian else "<") + kind)
    rows, cols, step = int(img.height), int(img.width), int(img.step)
    data = bytes(img.data)
    if step < cols * dtype.itemsize or len(data) < rows * step:
        raise BadInput(
            f"depth image {rows}x{cols} with step {step} has {len(data)} bytes of data "
            f"(needs {rows} rows of >= {cols * dtype.itemsize} bytes)"
        )
    raw = np.frombuffer(data, np.uint8, rows * step).reshape(rows, step)[:, : cols * dtype.itemsize]
    values = raw.copy().view(dtype).reshape(rows, cols)
    if kind == "u2":
        depth = np.where(values == 0, np.float32(max_range_m), values * np.float32(scale))
    else:
        depth = values.astype(np.float32)
        depth = np.where(np.isnan(depth) | (depth == np.inf), np.float32(max_range_m), depth)
    return np.clip(depth, 0.0, max_range_m).astype(np.float32)


def read_pose(odom: m.Odometry) -> tuple[np.ndarray, np.ndarray]:
    """Position (3,) and orientation (w, x, y, z) (4,), float32, of an Odometry's pose."""
    p, q = odom.pose.pose.position, odom.pose.pose.orientation
    return np.array([p.x, p.y, p.z], np.float32), np.array([q.w, q.x, q.y, q.z], np.float32)


def read_goal(goal: m.PoseStamped) -> np.ndarray:
    """Position (3,) float32 of a goal pose."""
    p = goal.pose.position
    return np.array([p.x, p.y, p.z], np.float32)


def twist(forward_m_s: float, yaw_rate_rad_s: float) -> m.Twist:
    """geometry_msgs/Twist of a command: linear.x forward speed, angular.z yaw rate."""
    return m.Twist(
        m.Vector3(float(forward_m_s), 0.0, 0.0), m.Vector3(0.0, 0.0, float(yaw_rate_rad_s))
    )
