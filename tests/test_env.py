"""The environment: API, shapes, determinism, reward, termination, auto-reset."""

import jax
import jax.numpy as jp
import numpy as np
import pytest

import uav_rl
from uav_rl.env import OUTCOMES
from uav_rl.quadrotor import quat_to_mat, yaw_of

HOVER, FORWARD_2 = 2, 12  # (0 m/s, 0 rad/s) and (2 m/s, 0 rad/s)


def _greedy(obs):
    """Turn toward the goal, fly at 2 m/s when roughly facing it (no avoidance)."""
    yaw_idx = jp.clip(jp.round(obs["heading"] / (jp.pi / 4)), -2, 2).astype(jp.int32) + 2
    fwd = jp.where(jp.abs(obs["heading"]) < 0.4, 2, 0)
    return fwd * 5 + yaw_idx


@pytest.fixture(scope="module")
def rollout(env, batch_fns):
    """64 envs x 250 steps with auto-reset, half greedy (goals) and half random (collisions)."""
    reset, step = batch_fns
    n, t = 64, 250
    state = reset(jax.random.split(jax.random.PRNGKey(0), n))

    @jax.jit
    def run(state, key):
        def body(s, k):
            rand = jax.random.randint(k, (n,), 0, env.num_actions)
            act = jp.where(jp.arange(n) < n // 2, jax.vmap(_greedy)(s.obs), rand)
            nxt = step(s, act)
            return nxt, (s.obs, act, nxt)

        return jax.lax.scan(body, state, jax.random.split(key, t))

    _, traj = run(state, jax.random.PRNGKey(1))
    return jax.tree.map(np.asarray, traj)


def test_reset_step_shapes(env, jit_reset, jit_step):
    s = jit_reset(jax.random.PRNGKey(0))
    cfg = env.config
    assert s.obs["depth"].shape == (cfg.image_rows, cfg.image_cols)
    assert s.obs["depth"].dtype == jp.float32
    assert s.obs["heading"].shape == s.obs["distance"].shape == ()
    assert s.info["goal"].shape == (3,)
    s2 = jit_step(s, jp.int32(FORWARD_2))
    assert s2.reward.shape == s2.done.shape == ()
    assert set(OUTCOMES) <= set(s2.info)
    np.testing.assert_allclose(
        env.depth_image(s2.data), np.asarray(s2.obs["depth"]) * 10, atol=1e-5
    )


def test_long_rollout_finite_and_in_range(rollout):
    obs, act, nxt = rollout
    assert np.all(np.isfinite(nxt.reward))
    for o in (obs, nxt.obs, nxt.info["final_obs"]):
        assert np.all((o["depth"] >= 0) & (o["depth"] <= 1))
        assert np.all((o["heading"] > -np.pi) & (o["heading"] <= np.pi))
        assert np.all(np.isfinite(o["distance"])) and np.all(o["distance"] >= 0)
    assert np.all(np.isfinite(nxt.data.qpos))


def test_rollout_has_goals_and_collisions(rollout):
    _, _, nxt = rollout
    assert nxt.info["goal_reached"].sum() >= 3
    assert nxt.info["collision"].sum() >= 3
    # outcome flags are exclusive and each ends the episode
    flags = np.stack([nxt.info[k] for k in OUTCOMES])
    assert np.all(flags.sum(0) <= 1)
    np.testing.assert_array_equal(flags.sum(0), nxt.done)


def test_reward_is_equation_1(env, rollout):
    """r = 20 (d_{t-1} - d_t) + 2000 [goal] - 1000 [collision] - 1, on recorded transitions."""
    obs, _, nxt = rollout
    d_prev, d = obs["distance"], nxt.info["final_obs"]["distance"]
    expected = (
        20 * (d_prev - d) + 2000 * nxt.info["goal_reached"] - 1000 * nxt.info["collision"] - 1
    )
    np.testing.assert_allclose(nxt.reward, expected, atol=1e-3)
    goal_steps = nxt.info["goal_reached"] > 0
    assert np.all(d[goal_steps] < env.config.goal_radius_m)


def test_auto_reset_draws_fresh_episode(env, rollout):
    obs, _, nxt = rollout
    done = nxt.done > 0
    # the returned obs after a done is a new episode: distance jumps from the terminal one
    assert np.all(nxt.info["steps"][done] == 0)
    assert np.all(nxt.info["final_steps"][done] >= 1)
    starts = nxt.info["start"][done]
    assert len(np.unique(starts.round(3), axis=0)) == len(starts)  # no cached start reused
    term = nxt.info["final_obs"]["distance"][done]
    assert not np.allclose(term, nxt.obs["distance"][done])


def test_episode_return_accumulates(rollout):
    """final_return equals the sum of an episode's rewards, for episodes fully inside the log."""
    _, _, nxt = rollout
    done = nxt.done > 0
    for e in range(done.shape[1]):
        ends = np.flatnonzero(done[:, e])
        for a, b in zip(ends[:-1], ends[1:], strict=True):
            np.testing.assert_allclose(
                nxt.reward[a + 1 : b + 1, e].sum(),
                nxt.info["final_return"][b, e],
                rtol=1e-4,
                atol=1e-2,
            )


def test_same_key_same_rollout_different_key_differs(jit_reset, jit_step):
    def run(seed):
        s = jit_reset(jax.random.PRNGKey(seed))
        out = [s]
        for a in (12, 13, 11, 7, 12):
            s = jit_step(s, jp.int32(a))
            out.append(s)
        return out

    a, b, c = run(3), run(3), run(4)
    for x, y in zip(a, b, strict=True):
        jax.tree.map(np.testing.assert_array_equal, x, y)
    assert not np.allclose(a[0].info["start"], c[0].info["start"])
    assert not np.allclose(a[0].info["goal"], c[0].info["goal"])


def test_action_decoding(env):
    fwd, yaw = env.decode_action(jp.arange(15))
    np.testing.assert_allclose(fwd, np.repeat([0.0, 1.0, 2.0], 5))
    np.testing.assert_allclose(
        yaw, np.tile([-np.pi / 2, -np.pi / 4, 0, np.pi / 4, np.pi / 2], 3), rtol=1e-6
    )


@pytest.mark.parametrize("split", ["train", "test"])
def test_start_goal_in_split_rectangles(split, env, test_env):
    e = env if split == "train" else test_env
    keys = jax.random.split(jax.random.PRNGKey(7), 4000)
    s = jax.jit(jax.vmap(e.reset))(keys)
    lay = e.config.layout
    rects = np.stack([r.as_array() for r in lay.rects(split)])
    for name in ("start", "goal"):
        p = np.asarray(s.info[name])
        inside = (
            (p[:, None, 0] >= rects[:, 0])
            & (p[:, None, 0] <= rects[:, 1])
            & (p[:, None, 1] >= rects[:, 2])
            & (p[:, None, 1] <= rects[:, 3])
        )
        which = inside.argmax(1)
        assert np.all(inside.sum(1) == 1)
        assert np.all(lay.clearance(p[:, :2]) >= e.config.start_clearance_m)
        np.testing.assert_allclose(p[:, 2], e.config.flight_altitude_m)
        if name == "start":
            start_rect = which
        else:
            assert np.all(which != start_rect)
    # every ordered pair of rectangles occurs
    assert len({(a, b) for a, b in zip(start_rect, which, strict=True)}) == len(rects) * (
        len(rects) - 1
    )
    yaw = np.asarray(jax.vmap(lambda q: yaw_of(quat_to_mat(q)))(s.data.qpos[:, 3:7]))
    assert yaw.min() < -3.0 and yaw.max() > 3.0


def _facing(s, target_xy, dist, direction):
    """The state `s` moved to `dist` m from `target_xy` along -`direction`, facing it."""
    direction = np.asarray(direction) / np.linalg.norm(direction)
    xy = np.asarray(target_xy) - direction * dist
    yaw = np.arctan2(direction[1], direction[0])
    pose = jp.array([xy[0], xy[1], 1.5, np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])
    data = s.data.replace(qpos=s.data.qpos.at[:7].set(pose))
    obs = {**s.obs, "distance": jp.linalg.norm(s.info["goal"] - pose[:3])}
    return s.replace(data=data, obs=obs)


@pytest.mark.parametrize("kind", ["box", "pillar", "floor"])
def test_collision_detected(kind, env, jit_reset, jit_step):
    lay = env.config.layout
    s = jit_reset(jax.random.PRNGKey(0))
    if kind == "box":
        b = lay.boxes[4]
        s = _facing(s, (b.x_m, b.y_m), 4.0, (1.0, 0.3))
    elif kind == "pillar":
        p = lay.pillars[4]
        s = _facing(s, (p.x_m, p.y_m), 3.0, (0.0, 1.0))
    else:
        s = _facing(s, (-11.0, 0.0), 1.0, (1.0, 0.0))
        s = s.replace(data=s.data.replace(qvel=s.data.qvel.at[2].set(-8.0)))
    steps = 0
    while steps < 40:
        steps += 1
        prev = s
        s = jit_step(s, jp.int32(FORWARD_2 if kind != "floor" else HOVER))
        if s.done:
            break
    assert s.info["collision"] == 1 and s.done == 1
    assert steps > (5 if kind != "floor" else 0)  # flew some way first
    progress = float(prev.obs["distance"] - s.obs["distance"])
    assert float(s.reward) == pytest.approx(20 * progress - 1000 - 1, abs=1e-3)


def test_leaving_arena_is_collision(env, jit_reset, jit_step):
    s = jit_reset(jax.random.PRNGKey(0))
    qpos = s.data.qpos.at[:7].set(jp.array([14.9, 0.0, 1.5, 1.0, 0, 0, 0]))  # facing +x, the rim
    s = s.replace(data=s.data.replace(qpos=qpos))
    for _ in range(5):
        s = jit_step(s, jp.int32(FORWARD_2))
    assert s.info["collision"] == 1


def test_truncation_flagged_apart(env, jit_reset, jit_step):
    s = jit_reset(jax.random.PRNGKey(0))
    s = s.replace(info={**s.info, "steps": jp.int32(env.config.max_episode_steps - 1)})
    s = jit_step(s, jp.int32(HOVER))
    assert s.info["truncated"] == 1 and s.done == 1
    assert s.info["collision"] == 0 and s.info["goal_reached"] == 0


def test_nonfinite_state_ends_episode_and_never_reaches_obs(jit_reset, jit_step):
    s = jit_reset(jax.random.PRNGKey(0))
    s = jit_step(s, jp.int32(FORWARD_2))
    bad = s.replace(data=s.data.replace(qvel=s.data.qvel.at[0].set(jp.nan)))
    nxt = jit_step(bad, jp.int32(FORWARD_2))
    assert nxt.done == 1 and nxt.info["nonfinite"] == 1 and nxt.info["collision"] == 0
    assert np.isfinite(float(nxt.reward)) and float(nxt.reward) < -900
    for v in jax.tree.leaves(nxt.obs):
        assert np.all(np.isfinite(v))
    assert np.all(np.isfinite(nxt.data.qpos))


def test_vmapped_step_matches_single(env, jit_reset, jit_step, batch_fns):
    """The batched env computes the same function as the single env (guards against compiler
    differences between the two programs)."""
    reset, step = batch_fns  # the auto-reset batch of the rollout fixture: no extra compile
    states = reset(jax.random.split(jax.random.PRNGKey(5), 64))
    acts = jp.arange(64) % 15
    batched = step(states, acts)
    for i in (0, 17, 63):
        one = jax.tree.map(lambda x, i=i: x[i], states)
        one = one.replace(info={k: v for k, v in one.info.items() if not k.startswith("final_")})
        single = jit_step(one, acts[i])
        np.testing.assert_allclose(batched.obs["depth"][i], single.obs["depth"], atol=1e-5)
        np.testing.assert_allclose(batched.data.qpos[i], single.data.qpos, atol=1e-5)
        assert batched.reward[i] == pytest.approx(float(single.reward), abs=1e-3)


def test_auto_reset_without_final_obs_is_the_same_process(env, batch_fns):
    """final_obs=False renders once per step and otherwise steps the same episodes."""
    reset, step = batch_fns
    lean = uav_rl.AutoReset(env, final_obs=False)
    lean_reset, lean_step = jax.jit(jax.vmap(lean.reset)), jax.jit(jax.vmap(lean.step))
    keys = jax.random.split(jax.random.PRNGKey(11), 64)
    a, b = reset(keys), lean_reset(keys)
    assert "final_obs" not in b.info
    ended = 0
    for t in range(30):
        act = (jp.arange(64) + t) % 15
        a, b = step(a, act), lean_step(b, act)
        ended += int(a.done.sum())
        for x, y in (
            (a.obs, b.obs),
            (a.reward, b.reward),
            (a.done, b.done),
            (a.info["start"], b.info["start"]),
        ):
            jax.tree.map(lambda u, v: np.testing.assert_allclose(u, v, atol=1e-5), x, y)
    assert ended > 0
