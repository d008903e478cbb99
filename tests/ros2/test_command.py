"""A step under a continuous velocity command: bitwise `env.step` for a discrete action's own
(forward, yaw rate); the policy's observation rebuilt from the bridge's messages is the env's."""

import jax
import numpy as np
import pytest

pytest.importorskip("cyclonedds")

from uav_rl.ros2 import command, convert  # noqa: E402
from uav_rl.ros2 import messages as m  # noqa: E402
from uav_rl.ros2.pilot import Brain  # noqa: E402


@pytest.fixture(scope="module")
def fns(env):
    return command.compiled(env)


def same(a, b) -> bool:
    """Bitwise equality of two pytrees of arrays."""
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    return len(la) == len(lb) and all(
        np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(la, lb, strict=True)
    )


def test_discrete_pairs_step_bitwise_as_env_step(env, jit_step, fns):
    reset, step_command, _ = fns
    table = command.action_table(env.config)
    np.testing.assert_array_equal(table, np.asarray(env._action_table))
    a = c = reset(jax.random.PRNGKey(3))
    for action in [14, 10, 3, 7, 12, 0, 2, 9, 11, 4]:
        a = jit_step(a, np.int32(action))
        f, y = table[action]
        c = step_command(c, f, y, command.action_of(table, f, y))
        assert same(a, c), action
    assert int(c.info["prev_action"]) == 4


def test_continuous_command_flies_between_the_discrete_ones(env, fns):
    reset, step_command, _ = fns
    table = command.action_table(env.config)
    s0 = reset(jax.random.PRNGKey(5))
    runs = {}
    for forward in (1.0, 1.5, 2.0):
        f, y = command.clip_command(env.config, forward, 0.0)
        s = s0
        for _ in range(10):
            s = step_command(s, f, y, command.action_of(table, f, y))
        runs[forward] = float(s.info["path_length"])
    assert runs[1.0] < runs[1.5] < runs[2.0]
    assert int(s.info["prev_action"]) == 12  # (2 m/s, 0 rad/s) is action 12


def test_commands_are_clipped_to_the_vehicle_limits(env):
    cfg = env.config
    assert command.limits(cfg) == ((0.0, 2.0), (-np.pi / 2, np.pi / 2))
    assert command.clip_command(cfg, 5.0, -9.0) == (np.float32(2.0), np.float32(-np.pi / 2))
    assert command.clip_command(cfg, -1.0, float("nan")) == (0.0, 0.0)
    f, y = command.clip_command(cfg, 0.7, 0.3)
    assert (f.dtype, y.dtype) == (np.float32, np.float32)
    assert command.action_of(command.action_table(cfg), f, y) == -1


def test_observation_from_messages_is_the_envs(env, jit_step, fns):
    """Through serialized bytes, as the pilot receives them."""
    reset, _, depth_m = fns
    brain = Brain(lambda obs, key: 0, env.config)
    state = reset(jax.random.PRNGKey(11))
    for action in (12, 12, 13, 11):
        state = jit_step(state, np.int32(action))
    qpos, qvel, goal = jax.device_get((state.data.qpos, state.data.qvel, state.info["goal"]))
    img = m.Image.deserialize(
        convert.depth_image(np.asarray(depth_m(state.data.qpos, state.info)), 1).serialize()
    )
    odom = m.Odometry.deserialize(convert.odometry(qpos, qvel, 1).serialize())
    pose = m.PoseStamped.deserialize(convert.goal_pose(goal, 1).serialize())
    pos, quat = convert.read_pose(odom)
    np.testing.assert_array_equal(pos, qpos[:3])
    np.testing.assert_array_equal(quat, qpos[3:7])
    obs = brain._observe(
        convert.read_depth(img, env.config.max_range_m),
        pos,
        quat,
        convert.read_goal(pose),
        np.int32(-1),
    )
    for k, v in state.obs.items():
        np.testing.assert_array_equal(np.asarray(obs[k]), np.asarray(v), err_msg=k)
