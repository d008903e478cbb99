"""ROS 2 message types as Cyclone DDS `IdlStruct`s, and the bridge's topics.

Each class carries the DDS type name that a ROS 2 system's `rmw_cyclonedds_cpp` gives the
message (`<package>::msg::dds_::<Name>_`) and the fields of its `.msg` definition (Humble and
later) in order, with the same types: a sample serializes to the bytes a ROS 2 node sends (plain
CDR, XCDR1, little endian; tested) and a ROS 2 node reads it as its own message. Constants of
a `.msg` are module constants (`MARKER_CUBE`).

Importing this module starts nothing: it needs only `cyclonedds.idl` (no participant, no
network), so a recorder can serialize these messages too.

Topics (`TOPICS`) are ROS 2 names; on DDS a ROS 2 topic `/a/b` is `rt/a/b` (`dds_topic`).
"""

# No `from __future__ import annotations`: cyclonedds reads the field types from the annotations.
import dataclasses
from dataclasses import dataclass, field

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float32, float64, int32, sequence, uint8, uint32

_NS = "{}::msg::dds_::{}_"


def _zeros(n: int):
    return field(default_factory=lambda: [0.0] * n)


# builtin_interfaces


@dataclass
class Time(IdlStruct, typename=_NS.format("builtin_interfaces", "Time")):
    sec: int32 = 0
    nanosec: uint32 = 0

    @classmethod
    def from_ns(cls, ns: int) -> "Time":
        return cls(ns // 1_000_000_000, ns % 1_000_000_000)

    def to_ns(self) -> int:
        return self.sec * 1_000_000_000 + self.nanosec


@dataclass
class Duration(IdlStruct, typename=_NS.format("builtin_interfaces", "Duration")):
    sec: int32 = 0
    nanosec: uint32 = 0


# std_msgs


@dataclass
class Header(IdlStruct, typename=_NS.format("std_msgs", "Header")):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ""


@dataclass
class String(IdlStruct, typename=_NS.format("std_msgs", "String")):
    data: str = ""


@dataclass
class ColorRGBA(IdlStruct, typename=_NS.format("std_msgs", "ColorRGBA")):
    r: float32 = 0.0
    g: float32 = 0.0
    b: float32 = 0.0
    a: float32 = 0.0


# rosgraph_msgs


@dataclass
class Clock(IdlStruct, typename=_NS.format("rosgraph_msgs", "Clock")):
    clock: Time = field(default_factory=Time)


# geometry_msgs


@dataclass
class Vector3(IdlStruct, typename=_NS.format("geometry_msgs", "Vector3")):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Point(IdlStruct, typename=_NS.format("geometry_msgs", "Point")):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Quaternion(IdlStruct, typename=_NS.format("geometry_msgs", "Quaternion")):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0
    w: float64 = 1.0  # the .msg's default: the identity


@dataclass
class Pose(IdlStruct, typename=_NS.format("geometry_msgs", "Pose")):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
class PoseWithCovariance(IdlStruct, typename=_NS.format("geometry_msgs", "PoseWithCovariance")):
    pose: Pose = field(default_factory=Pose)
    covariance: array[float64, 36] = _zeros(36)  # row-major 6x6: x, y, z, rot x, rot y, rot z


@dataclass
class PoseStamped(IdlStruct, typename=_NS.format("geometry_msgs", "PoseStamped")):
    header: Header = field(default_factory=Header)
    pose: Pose = field(default_factory=Pose)


@dataclass
class Twist(IdlStruct, typename=_NS.format("geometry_msgs", "Twist")):
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass
class TwistWithCovariance(IdlStruct, typename=_NS.format("geometry_msgs", "TwistWithCovariance")):
    twist: Twist = field(default_factory=Twist)
    covariance: array[float64, 36] = _zeros(36)


@dataclass
class Transform(IdlStruct, typename=_NS.format("geometry_msgs", "Transform")):
    translation: Vector3 = field(default_factory=Vector3)
    rotation: Quaternion = field(default_factory=Quaternion)


@dataclass
class TransformStamped(IdlStruct, typename=_NS.format("geometry_msgs", "TransformStamped")):
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    transform: Transform = field(default_factory=Transform)


# tf2_msgs


@dataclass
class TFMessage(IdlStruct, typename=_NS.format("tf2_msgs", "TFMessage")):
    transforms: sequence[TransformStamped] = field(default_factory=list)


# nav_msgs


@dataclass
class Odometry(IdlStruct, typename=_NS.format("nav_msgs", "Odometry")):
    """Pose in `header.frame_id`; twist in `child_frame_id` (REP 105)."""

    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    pose: PoseWithCovariance = field(default_factory=PoseWithCovariance)
    twist: TwistWithCovariance = field(default_factory=TwistWithCovariance)


# sensor_msgs


@dataclass
class Image(IdlStruct, typename=_NS.format("sensor_msgs", "Image")):
    header: Header = field(default_factory=Header)
    height: uint32 = 0
    width: uint32 = 0
    encoding: str = ""
    is_bigendian: uint8 = 0
    step: uint32 = 0  # bytes per row
    data: sequence[uint8] = field(default_factory=bytes)  # height * step bytes


@dataclass
class CompressedImage(IdlStruct, typename=_NS.format("sensor_msgs", "CompressedImage")):
    header: Header = field(default_factory=Header)
    format: str = ""
    data: sequence[uint8] = field(default_factory=bytes)


# visualization_msgs


@dataclass
class UVCoordinate(IdlStruct, typename=_NS.format("visualization_msgs", "UVCoordinate")):
    u: float32 = 0.0
    v: float32 = 0.0


@dataclass
class MeshFile(IdlStruct, typename=_NS.format("visualization_msgs", "MeshFile")):
    filename: str = ""
    data: sequence[uint8] = field(default_factory=bytes)


@dataclass
class Marker(IdlStruct, typename=_NS.format("visualization_msgs", "Marker")):
    """visualization_msgs/Marker as of Humble (texture, uv_coordinates and mesh_file fields;
    Foxy's lacks them and cannot read these bytes). Its constants are `MARKER_*` below."""

    header: Header = field(default_factory=Header)
    ns: str = ""
    id: int32 = 0
    type: int32 = 0
    action: int32 = 0
    pose: Pose = field(default_factory=Pose)
    scale: Vector3 = field(default_factory=Vector3)
    color: ColorRGBA = field(default_factory=ColorRGBA)
    lifetime: Duration = field(default_factory=Duration)  # 0: forever
    frame_locked: bool = False
    points: sequence[Point] = field(default_factory=list)
    colors: sequence[ColorRGBA] = field(default_factory=list)
    texture_resource: str = ""
    texture: CompressedImage = field(default_factory=CompressedImage)
    uv_coordinates: sequence[UVCoordinate] = field(default_factory=list)
    text: str = ""
    mesh_resource: str = ""
    mesh_file: MeshFile = field(default_factory=MeshFile)
    mesh_use_embedded_materials: bool = False


MARKER_CUBE = 1
MARKER_CYLINDER = 3
MARKER_LINE_STRIP = 4
MARKER_ADD = 0
MARKER_DELETEALL = 3
"""Marker.msg's constants (type and action) that the bridge sends (cyclonedds would take a
class attribute for a field)."""


@dataclass
class MarkerArray(IdlStruct, typename=_NS.format("visualization_msgs", "MarkerArray")):
    markers: sequence[Marker] = field(default_factory=list)


def fields(msg_type: type) -> tuple[str, ...]:
    """The field names of a message type, in wire order."""
    return tuple(f.name for f in dataclasses.fields(msg_type))


# The bridge's topics: ROS 2 name -> message type.
DEPTH = "/uav/depth"
"""sensor_msgs/Image, 32FC1 z-depth in metres (no return reads `max_range_m`)."""
ODOM = "/uav/odom"
"""nav_msgs/Odometry, `map` -> `base_link`: pose in `map`, twist in `base_link`."""
GOAL = "/uav/goal"
"""geometry_msgs/PoseStamped in `map`, once per episode (transient local)."""
CMD_VEL = "/uav/cmd_vel"
"""geometry_msgs/Twist: linear.x forward speed (m/s), angular.z yaw rate (rad/s)."""
EPISODE = "/uav/episode"
"""std_msgs/String, a JSON object per episode start and end (`sim.episode_event`)."""
OBSTACLES = "/uav/obstacles"
"""visualization_msgs/MarkerArray of the world's obstacles and arena (transient local)."""
TF = "/tf"
"""tf2_msgs/TFMessage: map -> base_link at every step."""
TF_STATIC = "/tf_static"
"""tf2_msgs/TFMessage: base_link -> the depth camera's optical frame (transient local)."""
CLOCK = "/clock"
"""rosgraph_msgs/Clock: the simulation time, for nodes with `use_sim_time`."""

TOPICS: dict[str, type] = {
    DEPTH: Image,
    ODOM: Odometry,
    GOAL: PoseStamped,
    CMD_VEL: Twist,
    EPISODE: String,
    OBSTACLES: MarkerArray,
    TF: TFMessage,
    TF_STATIC: TFMessage,
    CLOCK: Clock,
}

MAP_FRAME = "map"
BODY_FRAME = "base_link"
CAMERA_FRAME = "depth_camera_optical_frame"
"""z forward (the camera's axis, body +x), x right, y down (REP 103's optical frame)."""


def dds_topic(ros_name: str) -> str:
    """The DDS topic of ROS 2 topic `ros_name`: `/uav/depth` -> `rt/uav/depth`."""
    if not ros_name.startswith("/"):
        raise ValueError(f"a ROS 2 topic name must be absolute (start with '/'); got {ros_name!r}")
    return "rt" + ros_name
