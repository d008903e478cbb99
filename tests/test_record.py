"""Flights as ROS 2 bags (`uav_rl.record`, `uav_rl.bags`): the MCAP read back with
`mcap_ros2.reader` holds the flown episodes, message by message."""

import pathlib
import warnings

import jax
import numpy as np
import pytest

pytest.importorskip("mcap_ros2")
with warnings.catch_warnings():  # mcap_ros2.reader imports a deprecated mcap_ros1 module
    warnings.simplefilter("ignore", DeprecationWarning)
    from mcap_ros2.reader import read_ros2_messages

import uav_rl  # noqa: E402
from uav_rl import bags, baselines, evaluation, record  # noqa: E402

WORLD = str(pathlib.Path(__file__).parent.parent / "examples" / "worlds" / "slalom.json")
EPISODES = 2


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """The bag of `python -m uav_rl.record oracle` in the JSON example world, and the same
    episodes flown here (the same program: one compile)."""
    out = tmp_path_factory.mktemp("bags") / "flights.mcap"
    counts = record.run(
        record.parse(["oracle", "--world", WORLD, "--episodes", str(EPISODES), "--out", str(out)])
    )
    env = uav_rl.make_env(world=WORLD, split="test")
    act, plan = baselines.oracle_policy(env)
    eps = evaluation.run_episodes(
        env,
        act,
        jax.random.key(evaluation.EVAL_KEY),
        EPISODES,
        True,
        record_depth=True,
        record_actions=True,
        act_params=plan,
    )
    by_topic = {}
    for m in read_ros2_messages(str(out)):
        by_topic.setdefault(m.channel.topic, []).append(m)
    return env, eps, counts, by_topic


def test_every_state_is_a_depth_image_and_an_odometry(flown):
    env, eps, counts, by_topic = flown
    states = int(np.sum(eps["length"] + 1))
    assert eps["goal_reached"].all()
    assert {t: len(m) for t, m in by_topic.items()} == counts
    assert counts == {
        "/uav/depth": states,
        "/uav/odom": states,
        "/uav/cmd_vel": states - EPISODES,  # none in an episode's last state
        "/uav/goal": EPISODES,
        "/uav/obstacles": EPISODES,
    }
    assert set(counts) == set(bags.TOPICS.values())
    depth = [m.ros_msg for m in by_topic["/uav/depth"]]
    odom = [m.ros_msg for m in by_topic["/uav/odom"]]
    want_depth = np.concatenate(
        [eps["depth"][i, : n + 1] for i, n in enumerate(eps["length"])]
    ) * np.float32(env.config.max_range_m)
    got_depth = np.stack(
        [np.frombuffer(bytes(m.data), "<f4").reshape(m.height, m.width) for m in depth]
    )
    assert depth[0].encoding == "32FC1" and depth[0].step == 4 * env.config.image_cols
    np.testing.assert_array_equal(got_depth, want_depth)
    qpos = np.concatenate([eps["qpos"][i, : n + 1] for i, n in enumerate(eps["length"])])
    pos = [[m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z] for m in odom]
    quat = [[getattr(m.pose.pose.orientation, k) for k in "wxyz"] for m in odom]
    np.testing.assert_allclose(pos, qpos[:, :3], rtol=0, atol=1e-6)
    np.testing.assert_allclose(quat, qpos[:, 3:7], rtol=0, atol=1e-6)
    assert odom[0].header.frame_id == bags.WORLD_FRAME and odom[0].child_frame_id == bags.BODY_FRAME


def test_stamps_follow_the_control_steps(flown):
    env, eps, _, by_topic = flown
    dt = env.config.control_dt_s
    stamps = [m.log_time_ns for m in by_topic["/uav/odom"]]
    assert stamps == [round(k * dt * 1e9) for k in range(len(stamps))]
    header = by_topic["/uav/depth"][5].ros_msg.header.stamp
    assert header.sec * 10**9 + header.nanosec == stamps[5]
    second = int(eps["length"][0]) + 1  # the second episode's first state
    goals = by_topic["/uav/goal"]
    assert [g.log_time_ns for g in goals] == [0, stamps[second]]
    np.testing.assert_allclose(
        [[g.ros_msg.pose.position.x, g.ros_msg.pose.position.y] for g in goals], eps["goal"][:, :2]
    )


def test_commands_are_the_flown_actions(flown):
    env, eps, _, by_topic = flown
    cmds = [(m.ros_msg.linear.x, m.ros_msg.angular.z) for m in by_topic["/uav/cmd_vel"]]
    speeds, rates = jax.device_get(
        jax.vmap(env.decode_action)(eps["action"][0, 1 : eps["length"][0] + 1])
    )
    np.testing.assert_allclose(cmds[: eps["length"][0]], np.stack([speeds, rates], -1))
    assert (eps["action"][:, 0] == -1).all() and speeds.max() == 2.0  # it flew


def test_obstacles_are_the_world(flown):
    env, _, _, by_topic = flown
    lay = env.config.world.layout
    markers = by_topic["/uav/obstacles"][0].ros_msg.markers
    assert markers[0].action == 3  # DELETEALL: the previous episode's world goes
    cubes = [m for m in markers[1:] if m.type == 1]
    cylinders = [m for m in markers[1:] if m.type == 3]
    assert len(cubes) == len(lay.boxes) and len(cylinders) == len(lay.pillars)
    np.testing.assert_allclose(
        [[c.scale.x, c.scale.y, c.scale.z] for c in cubes],
        [[2 * b.half_x_m, 2 * b.half_y_m, b.height_m] for b in lay.boxes],
    )
    yaw = [2 * np.arctan2(c.pose.orientation.z, c.pose.orientation.w) for c in cubes]
    np.testing.assert_allclose(yaw, [b.yaw_rad for b in lay.boxes], atol=1e-9)


def test_body_twist_of_a_turning_flight():
    t = np.arange(5) * 0.1
    yaw = 0.5 * t  # 0.5 rad/s about z, 2 m/s along the body's x
    xy = np.cumsum(np.stack([2 * np.cos(yaw), 2 * np.sin(yaw)], -1) * 0.1, 0)
    qpos = np.concatenate(
        [xy, np.ones((5, 1)), np.cos(yaw / 2)[:, None], np.zeros((5, 2)), np.sin(yaw / 2)[:, None]],
        -1,
    )
    lin, ang = bags.body_twist(qpos, 0.1)
    np.testing.assert_allclose(ang[1:], [[0, 0, 0.5]] * 4, atol=1e-9)
    assert np.allclose(lin[0], 0) and np.all(np.abs(lin[1:, 0] - 2) < 0.01)


def test_schema_text_holds_each_dependency_once():
    text = bags.schema_text("nav_msgs/Odometry")
    assert text.startswith("std_msgs/Header header\n")
    for dep in ("std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Quaternion"):
        assert text.count(f"MSG: {dep}\n") == 1


def test_bad_flags_are_one_line(capsys, tmp_path):
    for argv, message in [
        (["oracle", "--out", str(tmp_path / "f.bag")], "--out must be an .mcap file"),
        (["oracle", "--episodes", "0", "--out", str(tmp_path / "f.mcap")], "--episodes must be"),
        (["oracle", "--world", "moon", "--out", str(tmp_path / "f.mcap")], "--world: "),
        (["nobody", "--out", str(tmp_path / "f.mcap")], "POLICY: policy must be"),
    ]:
        with pytest.raises(SystemExit) as e:
            record.main(argv)
        err = capsys.readouterr().err
        assert e.value.code == 2 and err.count("\n") == 1, err
        assert err.startswith(f"{record.PROG}: error: {message}"), err
