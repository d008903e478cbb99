"""Flown episodes as a ROS 2 bag: MCAP with ROS 2 (CDR) messages that Foxglove and `ros2 bag`
open (`mcap` and `mcap-ros2-support`, the `ros2` extra).

Topics (the names the DDS bridge in `uav_rl/ros2/` publishes too), one message per recorded
state unless said otherwise:

- `/uav/depth` sensor_msgs/Image: the depth image in metres, encoding 32FC1 (little endian),
  frame `uav/depth_camera`;
- `/uav/odom` nav_msgs/Odometry: the quad's pose in frame `world` (child `uav/base_link`), its
  twist in the body frame from finite differences of the recorded poses (zero in an episode's
  first state);
- `/uav/cmd_vel` geometry_msgs/Twist: the command chosen in each state (forward speed m/s as
  linear.x, yaw rate rad/s as angular.z), from the step's action; none in an episode's last
  state;
- `/uav/goal` geometry_msgs/PoseStamped: the episode's goal, once at its start;
- `/uav/obstacles` visualization_msgs/MarkerArray: the episode's world (a DELETEALL, then a
  CUBE per box and a CYLINDER per pillar, 4 m tall by default), once at its start.

Time: state t of an episode is stamped (s + t) * control_dt_s, s the states of the episodes
before it, so episodes follow one another on one clock from 0. The schemas are ROS 2 Humble's
message definitions.
"""

from __future__ import annotations

import math
import pathlib
from collections.abc import Sequence

import numpy as np

from uav_rl.layout import Layout

TOPICS = {
    "depth": "/uav/depth",
    "odom": "/uav/odom",
    "cmd_vel": "/uav/cmd_vel",
    "goal": "/uav/goal",
    "obstacles": "/uav/obstacles",
}
"""The topics of a flight bag, by what they carry."""
# the frames of the live bridge (`uav_rl.ros2.messages`), so a bag and the live topics agree
WORLD_FRAME = "map"
BODY_FRAME = "base_link"
CAMERA_FRAME = "depth_camera_optical_frame"

_SEP = "=" * 80
_DEFS = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec",
    "builtin_interfaces/Duration": "int32 sec\nuint32 nanosec",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id",
    "std_msgs/ColorRGBA": "float32 r\nfloat32 g\nfloat32 b\nfloat32 a",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1",
    "geometry_msgs/Pose": "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation",
    "geometry_msgs/PoseWithCovariance": "geometry_msgs/Pose pose\nfloat64[36] covariance",
    "geometry_msgs/Twist": "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular",
    "geometry_msgs/TwistWithCovariance": "geometry_msgs/Twist twist\nfloat64[36] covariance",
    "geometry_msgs/PoseStamped": "std_msgs/Header header\ngeometry_msgs/Pose pose",
    "sensor_msgs/Image": (
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\n"
        "uint8 is_bigendian\nuint32 step\nuint8[] data"
    ),
    "nav_msgs/Odometry": (
        "std_msgs/Header header\nstring child_frame_id\n"
        "geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist"
    ),
    "visualization_msgs/Marker": (
        "int32 ARROW=0\nint32 CUBE=1\nint32 SPHERE=2\nint32 CYLINDER=3\nint32 ADD=0\n"
        "int32 MODIFY=0\nint32 DELETE=2\nint32 DELETEALL=3\n"
        "std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\n"
        "geometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\n"
        "builtin_interfaces/Duration lifetime\nbool frame_locked\n"
        "geometry_msgs/Point[] points\nstd_msgs/ColorRGBA[] colors\nstring text\n"
        "string mesh_resource\nbool mesh_use_embedded_materials"
    ),
    "visualization_msgs/MarkerArray": "visualization_msgs/Marker[] markers",
}
_TYPES = {
    "depth": "sensor_msgs/Image",
    "odom": "nav_msgs/Odometry",
    "cmd_vel": "geometry_msgs/Twist",
    "goal": "geometry_msgs/PoseStamped",
    "obstacles": "visualization_msgs/MarkerArray",
}
"""Each topic's message type."""


def _deps(name: str, seen: list[str]) -> list[str]:
    """The types `name`'s definition uses, depth first, each once."""
    for line in _DEFS[name].splitlines():
        field_type = line.split()[0].split("[")[0]
        if "/" in field_type and field_type not in seen:
            seen.append(field_type)
            _deps(field_type, seen)
    return seen


def schema_text(name: str) -> str:
    """The ROS 2 message definition of type `name` with its dependencies, as rosbag2 stores it
    in MCAP (encoding "ros2msg")."""
    parts = [_DEFS[name]]
    for dep in _deps(name, []):
        parts.append(f"{_SEP}\nMSG: {dep}\n{_DEFS[dep]}")
    return "\n".join(parts) + "\n"


def _stamp(t_s: float) -> dict:
    ns = round(t_s * 1e9)
    return {"sec": ns // 10**9, "nanosec": ns % 10**9}


def _header(t_s: float, frame: str) -> dict:
    return {"stamp": _stamp(t_s), "frame_id": frame}


def _quat(wxyz) -> dict:
    """MuJoCo's (w, x, y, z) as a ROS quaternion (x, y, z, w)."""
    w, x, y, z = (float(v) for v in wxyz)
    return {"x": x, "y": y, "z": z, "w": w}


def _yaw_quat(yaw: float) -> dict:
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}


def _vec(x=0.0, y=0.0, z=0.0) -> dict:
    return {"x": float(x), "y": float(y), "z": float(z)}


def _rot(wxyz) -> np.ndarray:
    """Body-to-world rotation (3, 3) of a unit quaternion (w, x, y, z)."""
    w, x, y, z = wxyz
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def body_twist(qpos: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Linear (T, 3) m/s and angular (T, 3) rad/s velocity in the body frame of poses qpos
    (T, 7), by backward differences over `dt_s`; zero in the first pose."""
    qpos = np.asarray(qpos, np.float64)
    lin, ang = np.zeros((len(qpos), 3)), np.zeros((len(qpos), 3))
    for t in range(1, len(qpos)):
        r0, r1 = _rot(qpos[t - 1, 3:7]), _rot(qpos[t, 3:7])
        lin[t] = r1.T @ (qpos[t, :3] - qpos[t - 1, :3]) / dt_s
        delta = r0.T @ r1  # the rotation over the step, in the body frame
        angle = math.acos(max(-1.0, min(1.0, (np.trace(delta) - 1) / 2)))
        axis = np.array(
            [delta[2, 1] - delta[1, 2], delta[0, 2] - delta[2, 0], delta[1, 0] - delta[0, 1]]
        )
        norm = np.linalg.norm(axis)
        ang[t] = axis / norm * angle / dt_s if norm > 1e-12 else 0.0
    return lin, ang


def obstacle_markers(layout: Layout, t_s: float) -> dict:
    """The MarkerArray of `layout`'s obstacles at time `t_s`: a DELETEALL (the previous
    episode's world goes), then a CUBE per box and a CYLINDER per pillar."""
    colour = {"r": 0.65, "g": 0.55, "b": 0.45, "a": 1.0}

    def marker(i, kind, pose, scale, action=0):
        return {
            "header": _header(t_s, WORLD_FRAME),
            "ns": "obstacles",
            "id": i,
            "type": kind,
            "action": action,
            "pose": pose,
            "scale": scale,
            "color": colour,
            "lifetime": {"sec": 0, "nanosec": 0},
            "frame_locked": False,
            "points": [],
            "colors": [],
            "text": "",
            "mesh_resource": "",
            "mesh_use_embedded_materials": False,
        }

    still = {"position": _vec(), "orientation": _yaw_quat(0.0)}
    markers = [marker(0, 1, still, _vec(1, 1, 1), action=3)]
    for b in layout.boxes:
        pose = {"position": _vec(b.x_m, b.y_m, b.height_m / 2), "orientation": _yaw_quat(b.yaw_rad)}
        markers.append(
            marker(len(markers), 1, pose, _vec(2 * b.half_x_m, 2 * b.half_y_m, b.height_m))
        )
    for p in layout.pillars:
        pose = {"position": _vec(p.x_m, p.y_m, p.height_m / 2), "orientation": _yaw_quat(0.0)}
        markers.append(
            marker(len(markers), 3, pose, _vec(2 * p.radius_m, 2 * p.radius_m, p.height_m))
        )
    return {"markers": markers}


def write_flights(
    path: str | pathlib.Path,
    episodes: dict[str, np.ndarray],
    layouts: Sequence[Layout],
    *,
    control_dt_s: float,
    max_range_m: float,
    commands: np.ndarray,
) -> dict[str, int]:
    """Writes the episodes of `evaluation.run_episodes(..., record_trajectory=True,
    record_depth=True, record_actions=True)` to an MCAP file at `path` (the module docstring
    lists its topics), episode i in world `layouts[i]`; `commands` (A, 2) is the env's
    (forward speed m/s, yaw rate rad/s) of each action. Returns the messages written per
    topic."""
    from mcap_ros2.writer import Writer

    counts = dict.fromkeys(TOPICS.values(), 0)
    with open(path, "wb") as f:
        writer = Writer(f)
        schemas = {k: writer.register_msgdef(_TYPES[k], schema_text(_TYPES[k])) for k in TOPICS}

        def write(kind: str, message: dict, t_s: float) -> None:
            ns = round(t_s * 1e9)
            writer.write_message(TOPICS[kind], schemas[kind], message, log_time=ns, publish_time=ns)
            counts[TOPICS[kind]] += 1

        offset = 0
        for i, layout in enumerate(layouts):
            n = int(episodes["length"][i]) + 1  # the reset state and each step's, to the end
            qpos = np.asarray(episodes["qpos"][i, :n], np.float64)
            depth = np.asarray(episodes["depth"][i, :n], np.float32) * np.float32(max_range_m)
            actions = np.asarray(episodes["action"][i, :n])
            lin, ang = body_twist(qpos, control_dt_s)
            t0 = offset * control_dt_s
            goal = episodes["goal"][i]
            write("obstacles", obstacle_markers(layout, t0), t0)
            write(
                "goal",
                {
                    "header": _header(t0, WORLD_FRAME),
                    "pose": {"position": _vec(*goal), "orientation": _yaw_quat(0.0)},
                },
                t0,
            )
            for t in range(n):
                t_s = (offset + t) * control_dt_s
                rows, cols = depth[t].shape
                write(
                    "depth",
                    {
                        "header": _header(t_s, CAMERA_FRAME),
                        "height": rows,
                        "width": cols,
                        "encoding": "32FC1",
                        "is_bigendian": 0,
                        "step": 4 * cols,
                        "data": depth[t].astype("<f4").tobytes(),
                    },
                    t_s,
                )
                write(
                    "odom",
                    {
                        "header": _header(t_s, WORLD_FRAME),
                        "child_frame_id": BODY_FRAME,
                        "pose": {
                            "pose": {
                                "position": _vec(*qpos[t, :3]),
                                "orientation": _quat(qpos[t, 3:7]),
                            },
                            "covariance": [0.0] * 36,
                        },
                        "twist": {
                            "twist": {"linear": _vec(*lin[t]), "angular": _vec(*ang[t])},
                            "covariance": [0.0] * 36,
                        },
                    },
                    t_s,
                )
                if t + 1 < n:  # the action chosen here is the one that led to state t + 1
                    speed, rate = commands[int(actions[t + 1])]
                    write("cmd_vel", {"linear": _vec(speed), "angular": _vec(0.0, 0.0, rate)}, t_s)
            offset += n
        writer.finish()
    return counts
