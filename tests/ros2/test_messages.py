"""The ROS 2 message types: DDS type names, field layout and CDR bytes as a ROS 2 node sends
them (XCDR1, little endian: a 4-byte encapsulation header 00 01 00 00, then each field at its
natural alignment counted from after the header)."""

import os
import random
import struct
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("cyclonedds")

from uav_rl.ros2 import convert  # noqa: E402
from uav_rl.ros2 import messages as m  # noqa: E402

HEADER = b"\x00\x01\x00\x00"  # CDR_LE encapsulation, options 0


class Cdr:
    """Hand-built XCDR1 little-endian bytes: each primitive aligned to its size, counted from
    after the encapsulation header."""

    def __init__(self):
        self.buf = bytearray()

    def pack(self, fmt: str, *values) -> "Cdr":  # fmt: struct codes of one size, e.g. "6d"
        self.buf += b"\x00" * (-len(self.buf) % struct.calcsize(fmt[-1]))
        self.buf += struct.pack("<" + fmt, *values)
        return self

    def string(self, s: str) -> "Cdr":
        self.pack("I", len(s) + 1)
        self.buf += s.encode() + b"\x00"
        return self

    def raw(self, data: bytes) -> "Cdr":
        self.buf += data
        return self

    def bytes(self) -> bytes:
        return HEADER + bytes(self.buf)


# The .msg definitions (Humble and later), field names in order.
ROS_FIELDS = {
    m.Time: ("sec", "nanosec"),
    m.Header: ("stamp", "frame_id"),
    m.String: ("data",),
    m.Clock: ("clock",),
    m.Vector3: ("x", "y", "z"),
    m.Point: ("x", "y", "z"),
    m.Quaternion: ("x", "y", "z", "w"),
    m.Pose: ("position", "orientation"),
    m.PoseWithCovariance: ("pose", "covariance"),
    m.PoseStamped: ("header", "pose"),
    m.Twist: ("linear", "angular"),
    m.TwistWithCovariance: ("twist", "covariance"),
    m.Odometry: ("header", "child_frame_id", "pose", "twist"),
    m.Image: ("header", "height", "width", "encoding", "is_bigendian", "step", "data"),
    m.TransformStamped: ("header", "child_frame_id", "transform"),
    m.TFMessage: ("transforms",),
    m.MarkerArray: ("markers",),
    m.Marker: (
        "header",
        "ns",
        "id",
        "type",
        "action",
        "pose",
        "scale",
        "color",
        "lifetime",
        "frame_locked",
        "points",
        "colors",
        "texture_resource",
        "texture",
        "uv_coordinates",
        "text",
        "mesh_resource",
        "mesh_file",
        "mesh_use_embedded_materials",
    ),  # fmt: skip
}


def test_type_names_and_fields_are_ros2s():
    packages = {
        m.Time: "builtin_interfaces", m.Header: "std_msgs", m.String: "std_msgs",
        m.Clock: "rosgraph_msgs", m.Image: "sensor_msgs", m.Odometry: "nav_msgs",
        m.PoseStamped: "geometry_msgs", m.Twist: "geometry_msgs", m.TFMessage: "tf2_msgs",
        m.MarkerArray: "visualization_msgs", m.Marker: "visualization_msgs",
    }  # fmt: skip
    for cls, package in packages.items():
        assert cls.__idl_typename__ == f"{package}::msg::dds_::{cls.__name__}_"
    for cls, names in ROS_FIELDS.items():
        assert m.fields(cls) == names, cls.__name__
    assert set(m.TOPICS.values()) <= set(ROS_FIELDS)


def test_topics_are_ros2_names_on_dds():
    assert m.dds_topic(m.DEPTH) == "rt/uav/depth"
    assert m.dds_topic(m.CLOCK) == "rt/clock"
    with pytest.raises(ValueError, match="absolute"):
        m.dds_topic("uav/depth")


def test_twist_is_six_float64_after_the_header():
    msg = m.Twist(m.Vector3(1.5, -2.0, 0.25), m.Vector3(0.0, 3.0, -0.785))
    expected = HEADER + struct.pack("<6d", 1.5, -2.0, 0.25, 0.0, 3.0, -0.785)
    assert msg.serialize() == expected
    assert m.Twist.deserialize(expected) == msg


def test_header_is_stamp_then_frame_id():
    msg = m.Header(m.Time(7, 123456789), "map")
    expected = HEADER + struct.pack("<iI", 7, 123456789) + struct.pack("<I", 4) + b"map\x00"
    assert msg.serialize() == expected == Cdr().pack("iI", 7, 123456789).string("map").bytes()
    assert m.Time.from_ns(7_123_456_789) == m.Time(7, 123456789)
    assert m.Time(7, 123456789).to_ns() == 7_123_456_789


def test_image_layout():
    depth = np.array([[1.0, 2.5, 4.0], [10.0, 0.5, 3.0]], np.float32)
    msg = convert.depth_image(depth, 1_500_000_000)
    expected = (
        Cdr()
        .pack("iI", 1, 500_000_000)
        .string(m.CAMERA_FRAME)
        .pack("II", 2, 3)  # height, width
        .string("32FC1")
        .pack("B", 0)  # is_bigendian
        .pack("I", 12)  # step = 4 * width
        .pack("I", 24)  # data: a uint8 sequence of height * step bytes
        .raw(depth.astype("<f4").tobytes())
        .bytes()
    )
    assert msg.serialize() == expected
    back = m.Image.deserialize(expected)
    assert (back.encoding, back.is_bigendian, back.step) == ("32FC1", 0, 12)
    np.testing.assert_array_equal(convert.read_depth(back, 10.0), depth)


def test_odometry_layout_has_two_covariances_of_36():
    qpos = np.array([1.0, 2.0, 1.5, 1.0, 0.0, 0.0, 0.0], np.float32)
    qvel = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.25], np.float32)
    msg = convert.odometry(qpos, qvel, 200_000_000)
    zeros = [0.0] * 36
    expected = (
        Cdr()
        .pack("iI", 0, 200_000_000)
        .string("map")
        .string("base_link")
        .pack("7d", 1.0, 2.0, 1.5, 0.0, 0.0, 0.0, 1.0)  # position, orientation x y z w
        .pack("36d", *zeros)
        .pack("6d", 0.5, 0.0, 0.0, 0.0, 0.0, 0.25)  # twist in base_link
        .pack("36d", *zeros)
        .bytes()
    )
    assert msg.serialize() == expected
    assert len(msg.pose.covariance) == len(msg.twist.covariance) == 36


def test_marker_array_round_trips():
    from uav_rl.layout import DEFAULT_LAYOUT

    msg = convert.obstacle_markers(DEFAULT_LAYOUT, 0)
    back = m.MarkerArray.deserialize(msg.serialize())
    assert back.serialize() == msg.serialize()
    kinds = [k.type for k in back.markers[1:]]
    assert kinds.count(m.MARKER_CUBE) == len(DEFAULT_LAYOUT.boxes)
    assert kinds.count(m.MARKER_CYLINDER) == len(DEFAULT_LAYOUT.pillars)
    assert back.markers[0].action == m.MARKER_DELETEALL
    assert back.markers[-1].type == m.MARKER_LINE_STRIP and len(back.markers[-1].points) == 5
    box = back.markers[1]
    b = DEFAULT_LAYOUT.boxes[0]
    assert (box.scale.x, box.scale.y, box.scale.z) == (2 * b.half_x_m, 2 * b.half_y_m, b.height_m)


SOCKETS = """
import os
import random
def sockets():
    out = []
    for f in os.listdir('/proc/self/fd'):
        try:
            out.append(os.readlink(f'/proc/self/fd/{f}'))
        except OSError:  # the listing's own descriptor
            pass
    return [f for f in out if f.startswith('socket:')]
"""


@pytest.mark.skipif(not os.path.isdir("/proc/self/fd"), reason="needs /proc")
def test_messages_import_starts_no_dds():
    """A recorder may import the types: doing so and serializing opens no socket (no
    participant, no domain), where a participant opens some."""
    code = SOCKETS + (
        "import uav_rl.ros2.messages as m; m.Twist().serialize(); assert not sockets()\n"
        "from uav_rl.ros2 import transport; transport.connect(int(os.environ['D'])); "
        "assert sockets()"
    )
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "D": str(random.randrange(150, 230))}
    subprocess.run([sys.executable, "-c", code], check=True, env=env)
