"""The environment: API, shapes, determinism, reward, termination, auto-reset."""

import dataclasses

import jax
import jax.numpy as jp
import mujoco
import numpy as np
import pytest

import uav_rl
from tests.test_sensor import _mj_depth
from uav_rl import task
from uav_rl.config import SPLITS
from uav_rl.env import OUTCOME_FLAGS

HOVER, FORWARD_2 = 2, 12  # (0 m/s, 0 rad/s) and (2 m/s, 0 rad/s)


def _yaw(quat):
    """Heading (rad) of (..., 4) quaternions (w, x, y, z): the angle of body x in the xy plane."""
    w, x, y, z = np.moveaxis(np.asarray(quat, np.float64), -1, 0)
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def _mj_obs_depth(env, qpos):
    """The depth observation (H, W) that MuJoCo's mj_ray sees from the quad at `qpos` (7,),
    divided by the max range."""
    m = env.mj_model
    d = mujoco.MjData(m)
    d.qpos[:7] = np.asarray(qpos, np.float64)
    mujoco.mj_kinematics(m, d)
    mujoco.mj_camlight(m, d)
    return _mj_depth(m, d, env.camera, env.config.max_range_m) / env.config.max_range_m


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
    assert set(OUTCOME_FLAGS) <= set(s2.info)
    # the depth observation is what mj_ray sees from the state's own pose (within 1e-3 m)
    for state in (s, s2):
        ref = _mj_obs_depth(env, state.data.qpos)
        np.testing.assert_allclose(state.obs["depth"], ref, atol=1e-3 / cfg.max_range_m)
    # the step pitched the quad forward: the image changed (not a stale render)
    assert np.abs(np.asarray(s.obs["depth"]) - np.asarray(s2.obs["depth"])).max() > 0.01


def test_long_rollout_finite_and_in_range(rollout):
    obs, act, nxt = rollout
    assert np.all(np.isfinite(nxt.reward))
    for o in (obs, nxt.obs, nxt.info["final_obs"]):
        assert np.all((o["depth"] >= 0) & (o["depth"] <= 1))
        assert np.all((o["heading"] > -np.pi) & (o["heading"] <= np.pi))
        assert np.all(np.isfinite(o["distance"])) and np.all(o["distance"] >= 0)
        # near the flight altitude the floor is always in view (bottom rows)
        assert np.all(o["depth"].min((-2, -1)) < 1)
    assert np.all(np.isfinite(nxt.data.qpos))
    # distance and heading are those of the returned state's own pose and goal
    pos, goal = nxt.data.qpos[..., :3], nxt.info["goal"]
    np.testing.assert_allclose(nxt.obs["distance"], np.linalg.norm(goal - pos, axis=-1), atol=1e-4)
    bearing = np.arctan2(goal[..., 1] - pos[..., 1], goal[..., 0] - pos[..., 0])
    err = nxt.obs["heading"] - (bearing - _yaw(nxt.data.qpos[..., 3:7]))
    np.testing.assert_allclose(np.angle(np.exp(1j * err)), 0, atol=1e-4)


def test_rollout_depth_matches_mj_ray(env, rollout):
    """Depth observations of the rollout, on ordinary steps and on the first step of an
    auto-reset episode, against mj_ray from the returned state's pose."""
    _, _, nxt = rollout
    done = np.argwhere(nxt.done > 0)[:6]
    picks = [tuple(x) for x in done] + [(7, 3), (120, 40), (249, 63)]
    for t, e in picks:
        np.testing.assert_allclose(
            nxt.obs["depth"][t, e],
            _mj_obs_depth(env, nxt.data.qpos[t, e]),
            atol=1e-3 / env.config.max_range_m,
            err_msg=f"step {t}, env {e}",
        )


def test_rollout_has_goals_and_collisions(rollout):
    _, _, nxt = rollout
    assert nxt.info["goal_reached"].sum() >= 3
    assert nxt.info["collision"].sum() >= 3
    # outcome flags are exclusive and each ends the episode
    flags = np.stack([nxt.info[k] for k in OUTCOME_FLAGS])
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
    # steps count up by one, and final_steps on a done is the length of the episode just ended
    # (the first episode of each env began at reset, step 0 of the log)
    steps, final = nxt.info["steps"], nxt.info["final_steps"]
    np.testing.assert_array_equal(steps[1:][~done[1:]], steps[:-1][~done[1:]] + 1)
    for e in range(done.shape[1]):
        ends = np.flatnonzero(done[:, e])
        np.testing.assert_array_equal(final[ends, e], np.diff(ends, prepend=-1))
    starts = nxt.info["start"][done]
    assert len(np.unique(starts.round(3), axis=0)) == len(starts)  # no cached start reused
    term = nxt.info["final_obs"]["distance"][done]
    assert not np.allclose(term, nxt.obs["distance"][done])


def test_rigid_step_writes_only_its_fields(env, rollout):
    """On the rigid path every `mjx.Data` field but `rigid_body.WRITES` keeps `make_data`'s
    value through steps, goals, collisions and resets: what lets the env select only those
    fields on a reset or a non-finite step."""
    from mujoco import mjx

    from uav_rl import rigid_body

    _, _, nxt = rollout
    assert (nxt.done > 0).sum() > 64  # many resets in the log
    fresh = mjx.make_data(env.mjx_model)
    kept = [f for f in type(fresh).__dataclass_fields__ if f not in rigid_body.WRITES]
    assert len(kept) > 30
    for f in kept:
        for want, got in zip(
            jax.tree.leaves(getattr(fresh, f)), jax.tree.leaves(getattr(nxt.data, f)), strict=True
        ):
            np.testing.assert_array_equal(got, np.broadcast_to(want, got.shape), err_msg=f)
    for f in rigid_body.WRITES:  # these do change
        assert np.unique(np.asarray(getattr(nxt.data, f))).size > 1, f


def test_episode_return_accumulates(rollout):
    """final_return equals the sum of an episode's rewards, for every episode that ended in the
    log (each env's first one began at the rollout's reset)."""
    _, _, nxt = rollout
    done = nxt.done > 0
    checked = 0
    for e in range(done.shape[1]):
        ends = np.flatnonzero(done[:, e])
        for a, b in zip([-1, *ends[:-1]], ends, strict=True):
            np.testing.assert_allclose(
                nxt.reward[a + 1 : b + 1, e].sum(),
                nxt.info["final_return"][b, e],
                rtol=1e-4,
                atol=1e-2,
            )
            checked += 1
    assert checked >= 20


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
    fwd, yaw = jax.vmap(env.decode_action)(jp.arange(15))  # one action a call
    np.testing.assert_allclose(fwd, np.repeat([0.0, 1.0, 2.0], 5))
    np.testing.assert_allclose(
        yaw, np.tile([-np.pi / 2, -np.pi / 4, 0, np.pi / 4, np.pi / 2], 3), rtol=1e-6
    )


def _rect_of(p, rects):
    """(N,) index of the rectangle of `rects` (K, 4) holding each point p (N, >= 2); -1 for a
    point in none, -2 for one in several."""
    x, y = p[:, None, 0], p[:, None, 1]
    inside = (x >= rects[:, 0]) & (x <= rects[:, 1]) & (y >= rects[:, 2]) & (y <= rects[:, 3])
    return np.select([inside.sum(1) == 1, inside.sum(1) == 0], [inside.argmax(1), -1], -2)


def _split_rects(env, split):
    return np.stack([r.as_array() for r in env.config.world.layout.rects(split)])


SAMPLE_KEYS = jax.random.split(jax.random.PRNGKey(7), 4000)


@pytest.fixture(scope="module")
def sampled(env):
    """4,000 (start, goal) pairs (each (N, 3)) of each split from `task.sample_start_goal`
    under vmap, without the env (no physics, no render)."""
    sample = jax.jit(jax.vmap(task.sample_start_goal, (0, None, None)), static_argnums=2)
    alt = env.config.flight_altitude_m
    return {
        split: jax.tree.map(
            np.asarray, sample(SAMPLE_KEYS, jp.asarray(_split_rects(env, split)), alt)
        )
        for split in SPLITS
    }


@pytest.mark.parametrize("split", SPLITS)
def test_start_goal_in_split_rectangles(split, env, sampled):
    """Start and goal each lie in exactly one of the split's rectangles and in none of the
    other split's, in two different rectangles, every ordered pair about equally often, spread
    over the whole rectangle, clear of obstacles, at the flight altitude."""
    cfg, lay = env.config, env.config.world.layout
    rects = _split_rects(env, split)
    other = _split_rects(env, SPLITS[1 - SPLITS.index(split)])
    start, goal = sampled[split]
    which = {}
    for name, p in (("start", start), ("goal", goal)):
        which[name] = _rect_of(p, rects)
        assert np.all(which[name] >= 0), name
        assert np.all(_rect_of(p, other) == -1), name  # train and test never meet
        assert np.all(lay.clearance(p[:, :2]) >= cfg.start_clearance_m)
        np.testing.assert_allclose(p[:, 2], cfg.flight_altitude_m)
        # uniform in its rectangle: relative coordinates fill [0, 1] with mean 1/2
        r = rects[which[name]]
        u = (p[:, :2] - r[:, [0, 2]]) / (r[:, [1, 3]] - r[:, [0, 2]])
        assert np.all(u.min(0) < 0.01) and np.all(u.max(0) > 0.99)
        np.testing.assert_allclose(u.mean(0), 0.5, atol=0.02)
    k = len(rects)
    pairs = np.zeros((k, k), int)
    np.add.at(pairs, (which["start"], which["goal"]), 1)
    assert np.all(np.diag(pairs) == 0)  # two different rectangles
    off = pairs[~np.eye(k, dtype=bool)]
    expected = len(start) / (k * (k - 1))
    assert np.all(np.abs(off - expected) < 0.25 * expected), pairs


@pytest.mark.parametrize("split", SPLITS)
def test_env_draws_start_goal_with_the_sampler(split, env, test_env, sampled):
    """The env's episode draw is `task.sample_start_goal` over its own split's rectangles (so the
    sampler's guarantees above hold for the env's episodes); no render."""
    e = env if split == "train" else test_env
    worlds = jax.jit(jax.vmap(e.worlds.sample))(SAMPLE_KEYS)
    start, goal = sampled[split]
    np.testing.assert_allclose(worlds.start, start[:, :2], atol=1e-5)
    np.testing.assert_allclose(worlds.goal, goal[:, :2], atol=1e-5)


def test_reset_starts_in_the_train_rectangles_facing_any_way(env, batch_fns):
    """64 resets (the rollout's compiled batch reset): the quad sits at the drawn start, both
    start and goal in training rectangles, and the initial yaw covers all four quadrants."""
    reset, _ = batch_fns
    s = jax.tree.map(np.asarray, reset(jax.random.split(jax.random.PRNGKey(9), 64)))
    rects = _split_rects(env, "train")
    np.testing.assert_array_equal(s.data.qpos[:, :3], s.info["start"])
    start, goal = _rect_of(s.info["start"], rects), _rect_of(s.info["goal"], rects)
    assert np.all(start >= 0) and np.all(goal >= 0) and np.all(start != goal)
    quadrant = np.floor(_yaw(s.data.qpos[:, 3:7]) / (np.pi / 2)).astype(int)
    assert np.all(np.bincount(quadrant + 2, minlength=4) >= 6)
    np.testing.assert_allclose(np.linalg.norm(s.data.qpos[:, 3:7], axis=-1), 1, atol=1e-6)
    np.testing.assert_array_equal(s.data.qpos[:, 4:6], 0)  # level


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
    lay = env.config.world.layout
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
    # flagged on the step that brought the hull sphere into the aimed-at obstacle: clear of it
    # before, at most one control step (2 m/s x 0.1 s) deep into it after
    r = env.config.quad_radius_m
    before, after = np.asarray(prev.data.qpos[:3]), np.asarray(s.data.qpos[:3])
    if kind == "floor":
        assert before[2] > r and before[2] - 1.0 < after[2] < r  # falling at ~8 m/s
        assert lay.clearance(after[None, :2])[0] > r
    else:
        assert steps > 5  # flew some way first
        target = dataclasses.replace(
            lay,
            boxes=lay.boxes[4:5] if kind == "box" else (),
            pillars=lay.pillars[4:5] if kind == "pillar" else (),
        )
        assert lay.clearance(before[None, :2])[0] > r
        assert r - 0.25 < target.clearance(after[None, :2])[0] < r
    progress = float(prev.obs["distance"] - s.obs["distance"])
    assert float(s.reward) == pytest.approx(20 * progress - 1000 - 1, abs=1e-3)


def test_leaving_arena_is_collision(env, jit_reset, jit_step):
    s = jit_reset(jax.random.PRNGKey(0))
    qpos = s.data.qpos.at[:7].set(jp.array([14.9, 0.0, 1.5, 1.0, 0, 0, 0]))  # facing +x, the rim
    s = s.replace(data=s.data.replace(qpos=qpos))
    out, flagged = [], []
    for _ in range(5):
        s = jit_step(s, jp.int32(FORWARD_2))
        out.append(float(s.data.qpos[0]) > env.config.half_extent_m)
        flagged.append(bool(s.info["collision"]))
    assert flagged == out and not out[0] and out[-1]  # exactly once the centre is outside


def test_truncation_flagged_apart(env, jit_reset, jit_step):
    s0 = jit_reset(jax.random.PRNGKey(0))
    limit = env.config.max_episode_steps
    early = jit_step(s0.replace(info={**s0.info, "steps": jp.int32(limit - 2)}), jp.int32(HOVER))
    assert early.info["truncated"] == 0 and early.done == 0  # one step before the limit
    s = jit_step(s0.replace(info={**s0.info, "steps": jp.int32(limit - 1)}), jp.int32(HOVER))
    assert s.info["truncated"] == 1 and s.done == 1 and s.info["steps"] == limit
    assert s.info["collision"] == 0 and s.info["goal_reached"] == 0
    assert float(s.reward) == pytest.approx(float(early.reward), abs=1e-6)  # no penalty


def test_nonfinite_state_ends_episode_and_never_reaches_obs(jit_reset, jit_step):
    s = jit_reset(jax.random.PRNGKey(0))
    s = jit_step(s, jp.int32(FORWARD_2))
    bad = s.replace(data=s.data.replace(qvel=s.data.qvel.at[0].set(jp.nan)))
    nxt = jit_step(bad, jp.int32(FORWARD_2))
    assert nxt.done == 1 and nxt.info["nonfinite"] == 1 and nxt.info["collision"] == 0
    # the state stays at the last finite one: no progress, the failure penalty and a step
    np.testing.assert_array_equal(nxt.data.qpos, bad.data.qpos)
    assert float(nxt.reward) == pytest.approx(-1000 - 1, abs=1e-3)
    for v in jax.tree.leaves(nxt.obs):
        assert np.all(np.isfinite(v))
    np.testing.assert_array_equal(nxt.obs["depth"], s.obs["depth"])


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


def test_final_obs_is_the_ending_steps_observation(env, jit_step, batch_fns):
    """AutoReset's terminal observation is what the plain step observes from the same state,
    on the steps that end an episode and on the others; the next observation is the fresh
    episode's where one ended."""
    reset, step = batch_fns
    states = reset(jax.random.split(jax.random.PRNGKey(3), 64))
    acts = jp.full((64,), FORWARD_2, jp.int32)
    for _ in range(60):  # until a step ends an episode (flying straight: into an obstacle)
        moved = step(states, acts)
        ended = np.flatnonzero(np.asarray(moved.done) > 0)
        if len(ended):
            break
        states = moved
    assert len(ended) > 0
    for i in (*ended[:2], int(np.argmin(np.asarray(moved.done)))):
        one = jax.tree.map(lambda x, i=i: x[i], states)
        one = one.replace(info={k: v for k, v in one.info.items() if not k.startswith("final_")})
        single = jit_step(one, acts[i])
        final = jax.tree.map(lambda x, i=i: x[i], moved.info["final_obs"])
        jax.tree.map(lambda u, v: np.testing.assert_allclose(u, v, atol=1e-5), final, single.obs)
        if moved.done[i] > 0:
            assert moved.info["steps"][i] == 0
            assert not np.allclose(moved.obs["distance"][i], single.obs["distance"])


def test_substep_unroll_is_the_same_step(env, jit_reset, jit_step):
    """An env whose substep loop is unrolled once per iteration (the fast preset's) steps the
    same episodes as the default (2): the same function, compiled differently."""
    once = uav_rl.make_env(substep_unroll=1)
    assert once != env and once.config.substep_unroll == 1 and env.config.substep_unroll == 2
    assert once.mjx_model is env.mjx_model  # the scene is not rebuilt
    step_once = jax.jit(once.step)
    a = b = jit_reset(jax.random.PRNGKey(3))
    for t in range(12):
        act = jp.int32((7 * t + 2) % env.num_actions)
        a, b = jit_step(a, act), step_once(b, act)
        np.testing.assert_allclose(a.data.qpos, b.data.qpos, atol=1e-5)
        np.testing.assert_allclose(a.data.qvel, b.data.qvel, atol=1e-4)
        np.testing.assert_allclose(a.obs["depth"], b.obs["depth"], atol=1e-5)
        assert float(a.reward) == pytest.approx(float(b.reward), abs=1e-3)
        assert float(a.done) == float(b.done)


def test_substep_unroll_is_a_config_field(env):
    three = uav_rl.make_env(substep_unroll=3)
    assert three == uav_rl.make_env(substep_unroll=3) and three != env
    assert hash(three) == hash(uav_rl.make_env(substep_unroll=3))
    for bad in (0, -1, 1.0, True, "2"):
        with pytest.raises(ValueError, match=r"EnvConfig\.substep_unroll must be an int >= 1"):
            uav_rl.EnvConfig(substep_unroll=bad)


def test_splits_share_one_scene(env, test_env):
    """The scene does not depend on the split, so every split's env of a config shares one
    MuJoCo model and one device copy of it (`env._models`)."""
    import mujoco

    from uav_rl import scene

    def saved(m):
        buf = np.zeros(mujoco.mj_sizeModel(m), np.uint8)
        mujoco.mj_saveModel(m, None, buf)
        return buf

    built = [scene.build_model(e.config) for e in (env, test_env)]
    assert np.array_equal(saved(built[0]), saved(built[1]))
    assert test_env.mj_model is env.mj_model and test_env.mjx_model is env.mjx_model
    other = uav_rl.make_env(quad_radius_m=0.25)
    assert other.mjx_model is not env.mjx_model
