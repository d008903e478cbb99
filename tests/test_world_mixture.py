"""The mixture of world families ("mix") and rim-to-rim flights: each world id draws its family
by weight and is that family's world of the same id; the paper map inside a mix is its layout
with start and goal from the id's split's rectangles; the split bit still keeps train and test
apart; configs round-trip and their errors name the field; the commands take "mix" and refuse
the held-out "maze"."""

import json

import jax
import jax.numpy as jp
import numpy as np
import pytest

import uav_rl
from uav_rl import evaluation, scene, task, worlds
from uav_rl.config import EnvConfig
from uav_rl.layout import DEFAULT_LAYOUT
from uav_rl.validation import ConfigError

MIX = worlds.FAMILIES["mix"]


def test_default_mix_trains_on_no_held_out_family():
    names = [name for name, _ in MIX.mixture]
    assert set(names) == {"paper", "random", "dense", "walls"}
    assert not set(names) & set(worlds.HELD_OUT)
    assert set(worlds.HELD_OUT) == {"forest", "city", "maze"}
    assert MIX.max_boxes == max(worlds.FAMILIES[n].max_boxes for n in names)
    assert MIX.max_pillars == max(worlds.FAMILIES[n].max_pillars for n in names)


def test_family_frequencies_follow_the_weights():
    """2,000 ids of a mix weighted 1 : 2 : 3 : 4: each family's count within 4 binomial
    standard deviations of its expectation."""
    mix = MIX.replace(mixture=(("paper", 1.0), ("random", 2.0), ("dense", 3.0), ("walls", 4.0)))
    names = worlds.family_names(np.arange(2000), mix)
    for (name, weight), p in zip(mix.mixture, (0.1, 0.2, 0.3, 0.4), strict=True):
        assert weight / 10 == pytest.approx(p)
        count = int(np.sum(names == name))
        assert abs(count - 2000 * p) <= 4 * np.sqrt(2000 * p * (1 - p)), (name, count)


@pytest.fixture(scope="module")
def mixed():
    """World ids 0..47 of the default mix (both splits), drawn on the device, and their
    families."""
    ids = np.arange(48)
    return ids, worlds.from_ids(ids, MIX), worlds.family_names(ids, MIX)


def test_a_mixture_world_is_its_familys_world_of_the_same_id(mixed):
    ids, w, names = mixed
    assert set(names) == {"paper", "random", "dense", "walls"}
    assert w.box_xy.shape == (48, MIX.max_boxes, 2)
    assert w.pillar_xy.shape == (48, MIX.max_pillars, 2)
    np.testing.assert_array_equal(w.id, ids)
    for name in ("walls",):  # a compile each: the other components take the same path
        own = ids[names == name]
        ref = worlds.from_ids(own, name)
        got = jax.tree.map(lambda x, own=own: x[own], w)
        nb, npl = ref.box_xy.shape[1], ref.pillar_xy.shape[1]
        for field in ("box_xy", "box_half", "box_yaw", "box_height", "box_valid"):
            np.testing.assert_array_equal(getattr(got, field)[:, :nb], getattr(ref, field))
        for field in ("pillar_xy", "pillar_radius", "pillar_height", "pillar_valid"):
            np.testing.assert_array_equal(getattr(got, field)[:, :npl], getattr(ref, field))
        assert not got.box_valid[:, nb:].any() and not got.pillar_valid[:, npl:].any()
        np.testing.assert_array_equal(got.start, ref.start)
        np.testing.assert_array_equal(got.goal, ref.goal)


def test_the_paper_map_in_a_mix_draws_from_its_splits_rectangles(mixed):
    ids, w, names = mixed
    paper = ids[names == "paper"]
    assert len(paper) > 4 and {i % 2 for i in paper} == {0, 1}
    for i in paper:
        rects = DEFAULT_LAYOUT.rects(("train", "test")[i % 2])
        k_task = jax.random.split(jax.random.PRNGKey(i))[0]
        start, goal = task.sample_start_goal(
            k_task, jp.asarray(np.stack([r.as_array() for r in rects])), 0.0
        )
        # the same draw (to a float32 rounding: eager here, compiled in the mix)
        np.testing.assert_allclose(w.start[i], start[:2], rtol=1e-6)
        np.testing.assert_allclose(w.goal[i], goal[:2], rtol=1e-6)
        ref = jax.device_get(worlds.from_layout(DEFAULT_LAYOUT, start[:2], goal[:2]))
        got = worlds.index(w, i)
        nb, npl = ref.box_xy.shape[0], ref.pillar_xy.shape[0]
        assert got.box_valid[:nb].all() and not got.box_valid[nb:].any()
        assert got.pillar_valid[:npl].all() and not got.pillar_valid[npl:].any()
        for field in ("box_xy", "box_half", "box_yaw", "box_height"):
            np.testing.assert_array_equal(getattr(got, field)[:nb], getattr(ref, field))
        for field in ("pillar_xy", "pillar_radius", "pillar_height"):
            np.testing.assert_array_equal(getattr(got, field)[:npl], getattr(ref, field))


def test_train_and_test_ids_never_meet():
    for split, bit in (("train", 0), ("test", 1)):
        cfg = EnvConfig(world=MIX, split=split)
        room = worlds.make_worlds(cfg.world, split, 1.5, scene.build_model(cfg))
        ids = jax.jit(jax.vmap(lambda k, room=room: room.sample(k).id))(
            jax.random.split(jax.random.PRNGKey(0), 64)
        )
        assert np.all(np.asarray(ids) % 2 == bit)


def test_plan_and_layouts_by_id_work_on_a_mixture(mixed):
    """`Worlds.layouts` and `Worlds.plan` from ids alone, as evaluation calls them: the layouts
    of the worlds, and a path in every one."""
    ids, w, _ = mixed
    cfg = EnvConfig(world=MIX, split="test")
    room = worlds.make_worlds(cfg.world, cfg.split, 1.5, scene.build_model(cfg))
    assert room.layouts(ids) == [worlds.to_layout(worlds.index(w, i)) for i in ids]
    paths = room.plan(w.start, w.goal, ids, cfg.quad_radius_m)
    assert all(p is not None for p in paths)


def test_outcomes_break_down_by_family(mixed):
    ids, _, names = mixed
    rng = np.random.default_rng(0)
    episodes = {
        "goal_reached": rng.random(48) < 0.5,
        "collision": np.zeros(48, bool),
        "timeout": np.zeros(48, bool),
        "nonfinite": np.zeros(48, bool),
        "length": np.ones(48, int),
        "return": np.zeros(48),
        "path_length": np.ones(48),
    }
    episodes["timeout"] = ~episodes["goal_reached"]
    by = evaluation.summarize_by_family(episodes, names)
    assert set(by) == set(names)
    for name, summary in by.items():
        mine = names == name
        assert summary["num_episodes"] == mine.sum()
        assert summary["goal_rate"] == pytest.approx(episodes["goal_reached"][mine].mean())
    assert list(worlds.family_names(np.array([-1, -1]), worlds.FAMILIES["paper"])) == [
        "paper",
        "paper",
    ]


def test_rim_to_rim_flights_cross_the_arena():
    """256 random worlds with rim_to_rim 0.5: about half keep the anywhere-draw's start and
    goal exactly (no other numbers drawn for them), the others lie on opposite rims, from every
    side, farther apart."""
    c = worlds.FAMILIES["random"]
    a, m = c.half_extent_m - c.edge_margin_m, c.edge_margin_m
    anywhere = worlds.from_ids(np.arange(256), "random")
    w = worlds.from_ids(np.arange(256), c.replace(rim_to_rim=0.5))
    kept = np.all(w.start == anywhere.start, -1) & np.all(w.goal == anywhere.goal, -1)
    assert abs(np.mean(~kept) - 0.5) <= 4 * np.sqrt(0.25 / 256)
    np.testing.assert_array_equal(w.box_xy, anywhere.box_xy)  # the obstacles' draws stay
    start, goal = np.asarray(w.start)[~kept], np.asarray(w.goal)[~kept]
    assert np.all(np.abs(start) <= a + 1e-5) and np.all(np.abs(goal) <= a + 1e-5)

    def in_rim(v):
        return np.abs(v) >= a - m - 1e-5

    # on one axis both lie in the rim band, on opposite sides
    rim = in_rim(start) & in_rim(goal) & (np.sign(start) == -np.sign(goal))  # (N, 2)
    assert np.all(rim.any(-1))
    axis = np.argmax(rim, -1)  # the coordinate across the rim
    across_s = start[np.arange(len(axis)), axis]
    dist = np.linalg.norm(goal - start, axis=-1)
    assert dist.min() >= 2 * (a - m) - 1e-4 >= 1.6 * c.half_extent_m - 1e-4
    sides = {(int(k), int(np.sign(s))) for k, s in zip(axis, across_s, strict=True)}
    assert len(sides) == 4  # every side is a start's
    before = np.linalg.norm(anywhere.goal - anywhere.start, axis=-1)[~kept]
    assert np.median(dist) > np.median(before) + 8
    # start and goal keep their clearance where the rim draw moved them
    for i in np.flatnonzero(~kept)[:8]:
        lay = worlds.to_layout(worlds.index(w, i))
        assert lay.clearance(np.stack([w.start[i], w.goal[i]])).min() >= c.clearance_m - 1e-4


@pytest.mark.parametrize(
    "config",
    [
        EnvConfig(world=MIX),
        EnvConfig(world=MIX.replace(mixture=(("maze", 2.0), ("paper", 0.5))), split="test"),
        EnvConfig(world=worlds.FAMILIES["dense"].replace(rim_to_rim=0.25)),
        EnvConfig(world=worlds.FAMILIES["walls"].replace(walls_gaps=(2, 3), walls_rows=(1, 3))),
        EnvConfig(world=worlds.FAMILIES["maze"].replace(maze_cells=5)),
    ],
)
def test_config_round_trips_through_json(config):
    back = EnvConfig.from_dict(json.loads(json.dumps(config.to_dict())))
    assert back == config
    assert back.world.mixture == config.world.mixture


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (dict(mixture=()), "mixture"),
        (dict(mixture=(("moon", 1.0),)), "mixture"),
        (dict(mixture=(("mix", 1.0),)), "mixture"),
        (dict(mixture=(("random", 1.0), ("random", 2.0))), "mixture"),
        (dict(mixture=(("random", 0.0),)), "mixture"),
        (dict(mixture=(("random", "1"),)), "mixture"),
        (dict(mixture=(("random", 1.0),), half_extent_m=20.0), "half_extent_m"),
    ],
)
def test_bad_mixture_names_the_field(change, field):
    with pytest.raises(ConfigError) as e:
        MIX.replace(**change)
    assert e.value.field == field
    assert f"WorldConfig.{field} must be" in str(e.value)


def test_a_mix_env_checks_its_components_against_the_env():
    """The paper component's rectangles are checked against the env's start clearance, as the
    fixed family's are; the sampled components' clearance too."""
    EnvConfig(world=MIX, start_clearance_m=1.25)
    with pytest.raises(ConfigError, match="world.clearance_m"):
        EnvConfig(world=MIX.replace(mixture=(("random", 1.0),)), start_clearance_m=1.3)
    with pytest.raises(ConfigError, match="world.layout.train_rects"):
        EnvConfig(world=MIX.replace(mixture=(("paper", 1.0),)), start_clearance_m=1.4)


def test_commands_take_mix_and_refuse_maze(capsys):
    from tests.cli.test_kit import error_line
    from uav_rl import evaluate
    from uav_rl import train as train_cli

    assert train_cli._world(["--world", "mix"]) == MIX
    assert train_cli.parse(["--world", "mix"]).env.world == MIX
    line = error_line(train_cli, ["--world", "maze"], capsys)
    assert line.startswith("--world maze is a held-out family, kept for evaluation"), line
    args = evaluate.parse(["pretrained:random", "--world", "walls", "--episodes", "8"])
    assert args.world == "walls"
    env = uav_rl.make_env(world=args.world, split="test")
    assert env.config.world == worlds.FAMILIES["walls"]
