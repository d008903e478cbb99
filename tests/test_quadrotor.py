"""The cascaded controller tracks the paper's commands (3 s of a constant command)."""

import dataclasses

import jax
import jax.numpy as jp
import numpy as np
import pytest

import uav_rl
from uav_rl import worlds
from uav_rl.layout import DEFAULT_LAYOUT
from uav_rl.quadrotor import quat_to_mat, yaw_of


@pytest.fixture(scope="module")
def open_env():
    """No obstacles, so 3 s at 2 m/s from the arena's centre never collides."""
    empty = dataclasses.replace(DEFAULT_LAYOUT, boxes=(), pillars=())
    return uav_rl.make_env(world=worlds.of_layout(empty))


@pytest.fixture(scope="module")
def tracked(open_env):
    """For every action: body-frame velocity, heading rate and altitude after 3 s from hover."""
    env = open_env
    s0 = env.reset(jax.random.PRNGKey(0))
    qpos = s0.data.qpos.at[:7].set(jp.array([0.0, 0.0, 1.5, np.cos(0.35), 0, 0, np.sin(0.35)]))
    s0 = s0.replace(data=s0.data.replace(qpos=qpos))

    @jax.jit
    def fly(action):
        def body(s, _):
            s = env.step(s, action)
            return s, (s.data.qpos, s.data.qvel)

        return jax.lax.scan(body, s0, None, length=40)[1]

    out = []
    for a in range(env.num_actions):
        qpos, qvel = jax.tree.map(np.asarray, fly(jp.int32(a)))
        yaws = np.unwrap([float(yaw_of(quat_to_mat(q[3:7]))) for q in qpos])
        rot = np.asarray(quat_to_mat(qpos[29, 3:7]))  # 3.0 s
        vb = rot.T @ qvel[29, :3]
        rate = (yaws[39] - yaws[29]) / 1.0  # mean heading rate over 3-4 s
        out.append((vb, rate, qpos[29:, 2], qpos))
    return out


def test_forward_speed_tracked(open_env, tracked):
    for a, (vb, _, _, _) in enumerate(tracked):
        fwd, _ = open_env.decode_action(a)
        assert abs(vb[0] - float(fwd)) < 0.1, (a, vb)
        assert abs(vb[1]) < 0.1, (a, vb)


def test_yaw_rate_tracked(open_env, tracked):
    for a, (_, rate, _, _) in enumerate(tracked):
        _, yaw = open_env.decode_action(a)
        assert abs(rate - float(yaw)) <= 0.05 * abs(float(yaw)) + 1e-3, (a, rate, float(yaw))


def test_altitude_held(tracked):
    for a, (_, _, z, _) in enumerate(tracked):
        assert np.all(np.abs(z - 1.5) < 0.15), (a, z.min(), z.max())


def test_hover_without_drift(tracked):
    qpos = tracked[2][3]  # action 2: 0 m/s, 0 rad/s
    assert np.abs(qpos[:, :2]).max() < 0.01
    assert np.abs(qpos[:, 2] - 1.5).max() < 0.01
