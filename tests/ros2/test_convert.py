"""What the pilot reads of a real ROS 2 system's depth images, and the odometry's frames."""

import numpy as np
import pytest

pytest.importorskip("cyclonedds")

from uav_rl.ros2 import convert  # noqa: E402
from uav_rl.ros2 import messages as m  # noqa: E402


def image(values: np.ndarray, encoding: str, big: bool = False, pad: int = 0) -> m.Image:
    rows, cols = values.shape
    data = values.astype(values.dtype.newbyteorder(">" if big else "<")).tobytes()
    row = cols * values.dtype.itemsize
    padded = b"".join(data[r * row : (r + 1) * row] + b"\xff" * pad for r in range(rows))
    return m.Image(m.Header(), rows, cols, encoding, int(big), row + pad, padded)


def test_depth_encodings_padding_and_no_returns():
    f = np.array([[1.0, np.nan, np.inf], [-np.inf, 12.0, 0.5]], np.float32)
    want = np.array([[1.0, 10.0, 10.0], [0.0, 10.0, 0.5]], np.float32)
    for big in (False, True):
        for pad in (0, 4):
            np.testing.assert_array_equal(
                convert.read_depth(image(f, "32FC1", big, pad), 10.0), want
            )
    mm = np.array([[1000, 0], [2500, 60000]], np.uint16)
    np.testing.assert_allclose(
        convert.read_depth(image(mm, "16UC1"), 10.0), [[1.0, 10.0], [2.5, 10.0]], rtol=1e-6
    )


def test_bad_depth_is_one_line():
    with pytest.raises(convert.BadInput, match=r"encoding 'rgb8' \(the pilot reads 32FC1"):
        convert.read_depth(m.Image(m.Header(), 1, 1, "rgb8", 0, 3, b"abc"), 10.0)
    short = m.Image(m.Header(), 2, 2, "32FC1", 0, 8, b"\x00" * 12)
    with pytest.raises(convert.BadInput, match="has 12 bytes"):
        convert.read_depth(short, 10.0)


def test_odometry_twist_is_in_the_body_frame():
    yaw = np.pi / 2  # facing +y: a world +y velocity is body +x
    qpos = np.array([0, 0, 1.5, np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)], np.float32)
    qvel = np.array([0.0, 2.0, 0.0, 0.0, 0.0, 0.3], np.float32)
    odom = convert.odometry(qpos, qvel, 0)
    lin, ang = odom.twist.twist.linear, odom.twist.twist.angular
    np.testing.assert_allclose([lin.x, lin.y, lin.z], [2.0, 0.0, 0.0], atol=1e-6)
    assert ang.z == pytest.approx(0.3)
    assert (odom.header.frame_id, odom.child_frame_id) == ("map", "base_link")
    q = odom.pose.pose.orientation
    assert (q.z, q.w) == (pytest.approx(np.sin(yaw / 2)), pytest.approx(np.cos(yaw / 2)))
