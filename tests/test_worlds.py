"""Worlds: the generator's guarantees, and the per-world sensor and collision test against
MuJoCo's `mj_ray` and `mj_collision` on the model of `to_layout(world)`, over many worlds."""

import dataclasses

import jax
import jax.numpy as jp
import mujoco
import numpy as np
import pytest

import uav_rl
from tests.test_sensor import _mj_depth
from uav_rl import collision, scene, sensor, worlds
from uav_rl.config import EnvConfig
from uav_rl.validation import ConfigError

SAMPLED = ("random", "forest", "city", "dense", "walls", "maze")
STRUCTURED = ("dense", "walls", "maze")  # the oracle flies every one of their 64 worlds


@pytest.fixture(scope="module")
def many_worlds():
    """64 worlds of each sampled family (test-split ids), drawn on the device."""
    ids = 2 * jp.arange(64) + 1
    return {f: jax.jit(jax.vmap(lambda i, f=f: worlds.world_from_id(i, f)))(ids) for f in SAMPLED}


@pytest.fixture(scope="module")
def many_layouts(many_worlds):
    """The host `Layout` of each of `many_worlds`."""
    return {
        f: [worlds.to_layout(worlds.index(jax.device_get(w), i)) for i in range(64)]
        for f, w in many_worlds.items()
    }


@pytest.mark.parametrize("name", SAMPLED)
def test_sampled_worlds_keep_their_promises(many_worlds, name):
    c = worlds.FAMILIES[name]
    w = jax.device_get(many_worlds[name])
    a = c.half_extent_m - c.edge_margin_m
    assert np.all(np.abs(w.start) <= a) and np.all(np.abs(w.goal) <= a)
    assert np.all(np.linalg.norm(w.goal - w.start, axis=-1) >= c.min_start_goal_m - 1e-5)
    assert w.box_xy.shape == (64, c.max_boxes, 2) and w.pillar_xy.shape == (64, c.max_pillars, 2)
    counts = np.asarray(w.box_valid.sum(-1) + w.pillar_valid.sum(-1))
    if name == "maze":  # a spanning tree of n^2 cells opens n^2 - 1 of the 2n(n - 1) edges
        n = c.maze_cells
        assert np.all(counts == 2 * n * (n - 1) - (n * n - 1) + 4)
        assert len({tuple(v) for v in np.asarray(w.box_valid)}) == 64  # 64 different mazes
    else:
        assert counts.min() > 0 and len(np.unique(counts)) > 3  # counts vary, shapes do not
    for i in range(64):
        lay = worlds.to_layout(worlds.index(w, i))
        assert lay.num_obstacles == counts[i]
        clear = lay.clearance(np.stack([w.start[i], w.goal[i]]))
        assert clear.min() >= c.clearance_m - 1e-4, (name, i, clear)
        # and the layout is a valid fixed world of the same obstacles
        EnvConfig(world=worlds.of_layout(lay))


def test_city_streets_keep_their_width(many_worlds):
    c = worlds.FAMILIES["city"]
    w = jax.device_get(many_worlds["city"])
    n, cell = c.city_blocks, c.cell_m
    centres = -c.half_extent_m + cell * (np.arange(n) + 0.5)
    block = np.stack(np.meshgrid(centres, centres, indexing="ij"), -1).reshape(-1, 2)
    # every building stays inside its block less half the narrowest street
    inner = cell / 2 - c.city_street_m[0] / 2 + 1e-4
    assert np.all(np.abs(w.box_xy - block) + w.box_half <= inner)


PINNED = {"random": [29, 27, 27, 26], "forest": [58, 48, 64, 54], "city": [26, 27, 29, 29]}
"""Obstacle counts of worlds 1, 7, 41 and 101 (`many_worlds` 0, 3, 20, 50) of the families
that existed before dense, walls, maze and the mixture, drawn by the code before them: adding a
family or a field leaves every existing family's worlds as they were."""


@pytest.mark.parametrize("name", PINNED)
def test_existing_families_draw_the_worlds_they_drew(many_worlds, name):
    w = jax.device_get(many_worlds[name])
    assert np.asarray(w.num_obstacles)[[0, 3, 20, 50]].tolist() == PINNED[name]
    np.testing.assert_allclose(w.start[[0, 3]], [[-0.0490, -6.1573], [-8.4007, 6.8841]], atol=1e-4)
    np.testing.assert_allclose(w.goal[0], [-6.2783, 8.9746], atol=1e-4)


@pytest.mark.parametrize("name", STRUCTURED)
def test_the_oracle_flies_every_world(many_worlds, many_layouts, name):
    """A shortest path (the quad's radius clear of every obstacle) exists in each of 64
    worlds; through the walls and the maze it detours well away from the straight line."""
    from uav_rl import planner

    w = jax.device_get(many_worlds[name])
    paths = planner.plan_each(many_layouts[name], w.start, w.goal, 0.3, workers=1)
    assert all(p is not None for p in paths), [i for i, p in enumerate(paths) if p is None]
    ratio = np.array([planner.path_length(p) for p in paths]) / np.linalg.norm(
        w.goal - w.start, axis=-1
    )
    assert np.all(ratio >= 1 - 1e-5)
    if name != "dense":  # walls of 2-3 gaps a row: median 1.12 (one gap a row zigzagged more)
        assert np.median(ratio) > {"walls": 1.08, "maze": 1.2}[name]
    # and it fits the episode: within 90% of the farthest the fastest action flies in the
    # default episode limit (walls of one gap a row zigzagged past it, the oracle timing out)
    cfg = EnvConfig()
    reach = max(cfg.forward_speeds_m_s) * cfg.max_episode_steps * cfg.control_dt_s
    lengths = np.array([planner.path_length(p) for p in paths])
    assert lengths.max() <= 0.9 * reach, (name, lengths.max(), reach)


def test_walls_block_the_straight_line_and_keep_their_gaps(many_worlds, many_layouts):
    """Start before the first row, goal beyond the last: the straight line meets a wall in
    (nearly) every world; the rows run edge to edge, their gaps `walls_gap_m` wide and never
    in line with a neighbouring row's."""
    c = worlds.FAMILIES["walls"]
    w = jax.device_get(many_worlds["walls"])
    t = np.linspace(0, 1, 400)[:, None]
    blocked = [
        lay.clearance(w.start[i] + t * (w.goal[i] - w.start[i])).min() < 0
        for i, lay in enumerate(many_layouts["walls"])
    ]
    assert np.mean(blocked) >= 0.95
    assert np.all(np.linalg.norm(w.goal - w.start, axis=-1) >= 2 * c.walls_reach_m)
    for lay in many_layouts["walls"][:16]:
        # each row: boxes along one line, ends at the arena's edges, gaps between them
        across = 0 if lay.boxes[0].half_x_m < lay.boxes[0].half_y_m else 1  # rows along y or x
        rows: dict[float, list] = {}
        for b in lay.boxes:
            at = round((b.x_m, b.y_m)[across], 3)
            rows.setdefault(at, []).append(b)
        assert c.walls_rows[0] <= len(rows) <= c.walls_rows[1]
        openings = []  # each row's gaps (from, to) along the row, rows in order
        for _, row in sorted(rows.items()):
            spans = sorted(
                (b.y_m - b.half_y_m, b.y_m + b.half_y_m)
                if across == 0
                else (b.x_m - b.half_x_m, b.x_m + b.half_x_m)
                for b in row
            )
            assert spans[0][0] == pytest.approx(-c.half_extent_m, abs=1e-4)
            assert spans[-1][1] == pytest.approx(c.half_extent_m, abs=1e-4)
            gaps = [(a[1], b[0]) for a, b in zip(spans, spans[1:], strict=False)]
            widths = [hi - lo for lo, hi in gaps]
            assert len(gaps) >= c.walls_gaps[0]
            assert min(widths) >= c.walls_gap_m[0] - 1e-4
            assert max(widths) <= c.walls_gap_m[1] + 1e-4
            openings.append(gaps)
        for here, there in zip(openings, openings[1:], strict=False):
            for lo, hi in here:
                assert all(hi <= lo2 or hi2 <= lo for lo2, hi2 in there)


def test_maze_corridors_are_wide_and_connect_every_cell(many_worlds, many_layouts):
    """Every cell's centre is half a corridor (>= 1.25 m) from every wall, and the oracle
    reaches every cell from the start (the maze is one spanning tree)."""
    from uav_rl import planner

    c = worlds.FAMILIES["maze"]
    n, cell = c.maze_cells, c.maze_cell_m
    assert cell - c.wall_thickness_m >= 2.5
    centres = -c.half_extent_m + cell * (np.stack(np.meshgrid(range(n), range(n)), -1) + 0.5)
    centres = centres.reshape(-1, 2)
    w = jax.device_get(many_worlds["maze"])
    for i, lay in enumerate(many_layouts["maze"][:6]):
        assert lay.clearance(centres).min() >= (cell - c.wall_thickness_m) / 2 - 1e-4
        graph = planner.build_graph(lay, 0.3, 0.0)
        paths = planner.plan(graph, np.repeat(w.start[i : i + 1], n * n, 0), centres)
        assert all(p is not None for p in paths)


def test_world_is_a_function_of_its_id():
    a = worlds.world_from_id(41, "random")
    b = jax.jit(worlds.world_from_id, static_argnums=1)(41, "random")
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(x, y)
    c = worlds.world_from_id(43, "random")
    assert not np.allclose(a.box_xy, c.box_xy)


def _poses(rng, n, lay):
    """Poses clear of the layout's obstacles, with roll and pitch, at all heights."""
    out = []
    while len(out) < n:
        xy = rng.uniform(-lay.half_extent_m + 0.5, lay.half_extent_m - 0.5, 2)
        if lay.num_obstacles and lay.clearance(xy[None])[0] < 0.35:
            continue
        quat = np.zeros(4)
        euler = [rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(-np.pi, np.pi)]
        mujoco.mju_euler2Quat(quat, np.array(euler), "xyz")
        out.append((np.array([*xy, rng.uniform(0.3, 3.5)]), quat))
    return out


@pytest.mark.parametrize("name", SAMPLED)
def test_depth_matches_mj_ray_on_to_layout(many_worlds, name):
    """The env's per-world depth image equals mj_ray on the model of the fixed world of
    to_layout(world) within 1e-3 m on every pixel: 12 worlds x 4 poses per family."""
    cfg = EnvConfig(world=worlds.FAMILIES[name])
    model = scene.build_model(cfg)
    room = worlds.make_worlds(cfg.world, cfg.split, cfg.flight_altitude_m, model)
    cam = sensor.camera_from_model(
        model, scene.DEPTH_CAMERA, cfg.image_rows, cfg.image_cols, cfg.max_range_m
    )
    depth = jax.jit(
        jax.vmap(lambda w, p, q: sensor.depth_image(room.geometry(w), cam, p, q), (None, 0, 0))
    )
    rng = np.random.default_rng(1)
    worst = 0.0
    for i in range(12):
        w = worlds.index(many_worlds[name], i)
        lay = worlds.to_layout(w)
        poses = _poses(rng, 4, lay)
        pos = jp.asarray(np.stack([p for p, _ in poses]), jp.float32)
        quat = jp.asarray(np.stack([q for _, q in poses]), jp.float32)
        ours = np.asarray(depth(w, pos, quat))
        m = scene.build_model(EnvConfig(world=worlds.of_layout(lay)))
        d = mujoco.MjData(m)
        for k, (p, q) in enumerate(poses):
            d.qpos[:3], d.qpos[3:7] = p, q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_camlight(m, d)
            ref = _mj_depth(m, d, cam, cfg.max_range_m)
            worst = max(worst, float(np.abs(ours[k] - ref).max()))
            assert (ref < cfg.max_range_m).any()
    assert worst < 1e-3


@pytest.mark.parametrize("name", SAMPLED)
def test_collisions_match_mj_collision_on_to_layout(many_worlds, name):
    cfg = EnvConfig(world=worlds.FAMILIES[name])
    room = worlds.make_worlds(cfg.world, cfg.split, 1.5, scene.build_model(cfg))
    clear = jax.jit(
        jax.vmap(
            lambda w, c: collision.clearance(room.geometry(w), c, cfg.quad_radius_m), (None, 0)
        )
    )
    rng = np.random.default_rng(2)
    checked = hits = total = 0
    for i in range(4):
        w = worlds.index(many_worlds[name], i)
        lay = worlds.to_layout(w)
        # points near obstacle surfaces and the floor, where the answer is in doubt
        near = lambda xy, s, k=8: np.c_[rng.normal(xy, s, (k, 2)), rng.uniform(0.1, 4.6, k)]
        pts = [near([b.x_m, b.y_m], 1.2) for b in lay.boxes]
        pts += [near([p.x_m, p.y_m], 0.8) for p in lay.pillars]
        pts.append(np.c_[rng.uniform(-14, 14, (30, 2)), rng.uniform(0.0, 0.6, 30)])
        pts = np.concatenate(pts)
        ours = np.asarray(clear(w, jp.asarray(pts, jp.float32)))
        m = scene.build_model(EnvConfig(world=worlds.of_layout(lay)), contacts=True)
        d = mujoco.MjData(m)
        hull = m.geom(scene.HULL_GEOM).id
        for p, c in zip(pts, ours, strict=True):
            total += 1
            if abs(c) < 1e-4:  # touching to float32 precision: either answer is right
                continue
            d.qpos[:3], d.qpos[3:7] = p, [1, 0, 0, 0]
            mujoco.mj_forward(m, d)
            touching = any(hull in (k.geom1, k.geom2) and k.dist < 0 for k in d.contact[: d.ncon])
            assert touching == (c < 0), (name, i, p, c)
            checked += 1
            hits += touching
    assert checked > 0.95 * total and 0.15 < hits / checked < 0.85


def test_invalid_obstacles_are_invisible():
    """An obstacle whose mask is cleared is neither seen nor hit, wherever its arrays put it."""
    w = worlds.world_from_id(7, "random")
    cfg = EnvConfig(world=worlds.FAMILIES["random"])
    model = scene.build_model(cfg)
    room = worlds.make_worlds(cfg.world, cfg.split, cfg.flight_altitude_m, model)
    cam = sensor.camera_from_model(model, scene.DEPTH_CAMERA, 9, 12, 10.0)
    pos, quat = jp.array([0.0, 0.0, 1.5]), jp.array([1.0, 0.0, 0.0, 0.0])
    # a box right in front of the camera and one pillar around the quad: seen and hit ...
    w = w.replace(
        box_xy=w.box_xy.at[0].set(jp.array([2.0, 0.0])),
        box_valid=w.box_valid.at[0].set(True),
        pillar_xy=w.pillar_xy.at[0].set(jp.array([0.0, 0.0])),
        pillar_valid=w.pillar_valid.at[0].set(True),
    )
    assert float(sensor.depth_image(room.geometry(w), cam, pos, quat).min()) < 2.0
    assert bool(collision.collides(room.geometry(w), pos, 0.3))
    # ... and with every mask cleared, only the floor is left
    none = w.replace(box_valid=w.box_valid & False, pillar_valid=w.pillar_valid & False)
    floor_only = EnvConfig(
        world=worlds.of_layout(dataclasses.replace(cfg.world.layout, boxes=(), pillars=()))
    )
    ref = sensor.depth_image(
        sensor.geometry_from_model(scene.build_model(floor_only)), cam, pos, quat
    )
    np.testing.assert_allclose(sensor.depth_image(room.geometry(none), cam, pos, quat), ref)
    assert not bool(collision.collides(room.geometry(none), pos, 0.3))


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (dict(box_half_m=(-0.5, 1.0)), "box_half_m"),
        (dict(pillar_radius_m=(0.5, 0.2)), "pillar_radius_m"),
        (dict(num_pillars=(10, 5000)), "num_pillars"),
        (dict(num_pillars=(2000, 3000), pillar_radius_m=(0.5, 0.6)), "num_pillars"),
        (dict(min_start_goal_m=40.0), "min_start_goal_m"),
        (dict(family="moon"), "family"),
        (dict(edge_margin_m=0.0), "edge_margin_m"),
        (dict(height_m=1.0, pillar_radius_m=(0.2, 0.7)), "height_m"),
        (dict(family="city", city_street_m=(2.0, 6.0)), "city_street_m"),
        (dict(rim_to_rim=1.5), "rim_to_rim"),
        (dict(rim_to_rim=0.5, min_start_goal_m=25.0), "min_start_goal_m"),
        (dict(family="walls", walls_rows=(3, 2)), "walls_rows"),
        (dict(family="walls", walls_rows=(2, 12)), "walls_rows"),
        (dict(family="walls", walls_gaps=(0, 2)), "walls_gaps"),
        (dict(family="walls", walls_gap_m=(2.0, 7.0)), "walls_gap_m"),
        (dict(family="walls", wall_thickness_m=0.0), "wall_thickness_m"),
        (dict(family="maze", maze_cells=9), "maze_cells"),
        (dict(family="maze", maze_cells=1), "maze_cells"),
    ],
)
def test_bad_world_config_names_the_field(change, field):
    with pytest.raises(ConfigError) as e:
        worlds.FAMILIES["random"].replace(**change)
    assert e.value.field == field
    assert f"WorldConfig.{field} must be" in str(e.value)


def test_unknown_family_name_names_world():
    with pytest.raises(ConfigError, match="EnvConfig.world must be one of"):
        uav_rl.make_env(world="moon")


def test_paper_family_draws_as_before(env):
    """The default env's start and goal are the split rectangles' draw from the same key as
    before worlds existed (so every paper-world figure stands)."""
    from uav_rl import task

    key = jax.random.PRNGKey(3)
    state = env.reset(key)
    k_task = jax.random.split(key, 3)[0]
    rects = jp.asarray(np.stack([r.as_array() for r in env.config.world.layout.train_rects]))
    start, goal = task.sample_start_goal(k_task, rects, env.config.flight_altitude_m)
    np.testing.assert_array_equal(state.info["start"], start)
    np.testing.assert_array_equal(state.info["goal"], goal)
    assert int(state.info["world"].id) == -1
    assert state.info["world"].box_xy.shape == (len(env.config.world.layout.boxes), 2)


@pytest.fixture(scope="module")
def random_batch():
    """A random-world env with the previous action observed, its auto-reset batch functions
    (jitted once), and 60 steps of 16 envs under random actions."""
    env = uav_rl.make_env(world="random", obs_prev_action=True)
    auto = uav_rl.AutoReset(env, final_obs=False)
    reset, step = jax.jit(jax.vmap(auto.reset)), jax.jit(jax.vmap(auto.step))
    state = reset(jax.random.split(jax.random.PRNGKey(0), 16))
    key = jax.random.PRNGKey(1)
    states, actions = [state], []
    for t in range(60):
        a = jax.random.randint(jax.random.fold_in(key, t), (16,), 0, env.num_actions)
        # fly forward most of the time, so that episodes end by collision within the budget
        a = jp.where(a < 10, 12, a)
        state = step(state, a)
        states.append(state)
        actions.append(a)
    return env, states, actions


def test_auto_reset_draws_a_new_world(random_batch):
    env, states, _ = random_batch
    ids = np.stack([np.asarray(s.info["world"].id) for s in states])  # (T + 1, 16)
    done = np.stack([np.asarray(s.done) for s in states[1:]]) > 0
    assert done.any()
    assert np.all(ids % 2 == 0)  # training worlds only
    changed = ids[1:] != ids[:-1]
    np.testing.assert_array_equal(changed, done)  # a new world exactly when an episode ends
    # and the depth image is of the new world from the new episode's first observation
    t, i = np.argwhere(done)[0]
    s = jax.tree.map(lambda x: x[i], states[t + 1])
    np.testing.assert_allclose(
        env.depth_image(s.data, s.info["world"]) / env.config.max_range_m, s.obs["depth"], atol=1e-6
    )


def test_prev_action_observed(random_batch):
    env, states, actions = random_batch
    assert np.all(np.asarray(states[0].obs["prev_action"]) == 0)
    for t in (5, 40):
        s, a = states[t + 1], np.asarray(actions[t])
        fresh = np.asarray(s.done) > 0  # a fresh episode has no previous action
        expect = np.where(fresh[:, None], 0.0, np.eye(env.num_actions)[a])
        np.testing.assert_array_equal(np.asarray(s.obs["prev_action"]), expect)


def test_test_split_draws_held_out_worlds():
    env = uav_rl.make_env(world="city", split="test")
    ids = jax.jit(jax.vmap(lambda k: env.worlds.sample(k).id))(
        jax.random.split(jax.random.PRNGKey(0), 256)
    )
    assert np.all(np.asarray(ids) % 2 == 1)
    assert len(np.unique(np.asarray(ids))) == 256


@pytest.mark.parametrize(
    "config",
    [
        EnvConfig(),
        EnvConfig(world=worlds.FAMILIES["random"], obs_prev_action=True, split="test"),
        EnvConfig(world=worlds.FAMILIES["city"].replace(city_blocks=5), max_episode_steps=300),
    ],
)
def test_env_config_round_trips_through_json(config):
    import json

    back = EnvConfig.from_dict(json.loads(json.dumps(config.to_dict())))
    assert back == config


def test_env_config_from_dict_names_unknown_keys():
    with pytest.raises(ConfigError, match="world.num_trees"):
        EnvConfig.from_dict({"world": {"family": "forest", "num_trees": 3}})
    with pytest.raises(ConfigError, match="EnvConfig.world.num_pillars must be"):
        EnvConfig.from_dict({"world": {"family": "forest", "num_pillars": [9, 2]}})


@pytest.fixture(scope="module", params=["paper", "random"])
def family_worlds(request):
    """The `Worlds` of a fixed and of a sampled family (test split), with 6 episodes' worlds
    drawn by it (host arrays)."""
    cfg = EnvConfig(world=worlds.FAMILIES[request.param], split="test")
    room = worlds.make_worlds(cfg.world, cfg.split, cfg.flight_altitude_m, scene.build_model(cfg))
    drawn = jax.device_get(jax.vmap(room.sample)(jax.random.split(jax.random.PRNGKey(4), 6)))
    return cfg, room, drawn


def test_worlds_interface(family_worlds):
    """Both kinds of `Worlds` answer the same questions: a world's geometry is what the sensor
    sees of its host layout, and `plan` finds each episode's shortest path in its own world
    (the fixed family's on the one layout's graph; a sampled family's from the worlds or from
    their ids alike)."""
    from uav_rl import planner

    cfg, room, drawn = family_worlds
    fixed = cfg.world.kind == "fixed"
    ids = np.asarray(drawn.id)
    assert room.layouts(ids) == [room.layout(worlds.index(drawn, i)) for i in range(len(ids))]
    for i in range(6):
        w = worlds.index(drawn, i)
        lay = room.layout(w)
        assert lay.num_obstacles == int(w.num_obstacles)
        clear = lay.clearance(np.stack([w.start, w.goal]))
        assert clear.min() >= cfg.start_clearance_m - 1e-4
        model_geom = sensor.geometry_from_model(
            scene.build_model(EnvConfig(world=worlds.of_layout(lay)))
        )
        assert room.geometry(w).num_primitives >= model_geom.num_primitives
    paths = room.plan(drawn.start, drawn.goal, drawn, cfg.quad_radius_m)
    assert len(paths) == 6 and all(p is not None for p in paths)
    lengths = np.array([planner.path_length(p) for p in paths])
    if fixed:
        want = planner.shortest_path_length(cfg.world.layout, drawn.start, drawn.goal, 0.3)
        np.testing.assert_array_equal(lengths, want)
        with pytest.raises(ValueError, match="geometry per world"):
            worlds.make_worlds(
                worlds.FAMILIES["random"], "test", 1.5, scene.build_model(EnvConfig())
            ).geometry(None)
    else:
        by_id = room.plan(drawn.start, drawn.goal, drawn.id, cfg.quad_radius_m)
        for a, b in zip(paths, by_id, strict=True):
            np.testing.assert_array_equal(a, b)
    assert np.all(lengths >= np.linalg.norm(drawn.goal - drawn.start, axis=-1) - 1e-4)


def test_plan_each_in_worker_processes_matches_serial(many_worlds):
    """The SPL reference of 64 worlds: worker processes give the serial answer."""
    from uav_rl import planner

    w = jax.device_get(many_worlds["random"])
    layouts = [worlds.to_layout(worlds.index(w, i)) for i in range(64)]
    serial = planner.plan_each(layouts, w.start, w.goal, 0.3, workers=1)
    parallel = planner.plan_each(layouts, w.start, w.goal, 0.3, workers=2)
    assert all(p is not None for p in serial)
    for a, b in zip(serial, parallel, strict=True):
        np.testing.assert_array_equal(a, b)
    straight = np.linalg.norm(w.goal - w.start, axis=-1)
    lengths = np.array([planner.path_length(p) for p in serial])
    assert np.all(lengths >= straight - 1e-4) and np.any(lengths > straight + 0.1)
