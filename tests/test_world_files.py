"""World files (`uav_rl.world_files`): the uav_rl schema, MJCF and ROS occupancy maps read into a
fixed world; exports that read back as the same geometry and the same depth images; the examples
in examples/worlds fly; every bad file is one line naming the file and the element."""

import json
import pathlib
import xml.etree.ElementTree as ET

import jax
import jax.numpy as jp
import mujoco
import numpy as np
import pytest
from PIL import Image

import uav_rl
from uav_rl import baselines, evaluation, planner, scene, sensor, world_export, world_files, worlds
from uav_rl.config import EnvConfig
from uav_rl.env import make_config
from uav_rl.layout import DEFAULT_LAYOUT, Box, Layout, Pillar, Rect
from uav_rl.validation import ConfigError
from uav_rl.world_files import WorldFileError

EXAMPLES = pathlib.Path(__file__).parent.parent / "examples" / "worlds"
WORLD_ID = 7  # a training world of "random" with boxes turned by a yaw, and pillars


@pytest.fixture(scope="module")
def generated():
    """World WORLD_ID of "random" and its floor (the sampled family's model)."""
    world = jax.device_get(worlds.world_from_id(WORLD_ID, "random"))
    floor = sensor.geometry_from_model(
        scene.build_model(EnvConfig(world=worlds.FAMILIES["random"]))
    )
    return world, floor


def _arrays(lay: Layout) -> dict[str, np.ndarray]:
    boxes = [(b.x_m, b.y_m, b.half_x_m, b.half_y_m, b.height_m, b.yaw_rad) for b in lay.boxes]
    pillars = [(p.x_m, p.y_m, p.radius_m, p.height_m) for p in lay.pillars]
    rects = [r.as_array() for r in lay.train_rects + lay.test_rects]
    return {
        "boxes": np.reshape(boxes, (-1, 6)),
        "pillars": np.reshape(pillars, (-1, 4)),
        "rects": np.reshape(rects, (-1, 4)),
        "half": np.array(lay.half_extent_m),
    }


def _depths(geometry: sensor.Geometry, model: mujoco.MjModel, poses: np.ndarray) -> np.ndarray:
    """Depth images (N, H, W) m from the camera of `model` at poses (N, 4): x, y, z, yaw."""
    cfg = EnvConfig()
    cam = sensor.camera_from_model(
        model, scene.DEPTH_CAMERA, cfg.image_rows, cfg.image_cols, cfg.max_range_m
    )
    quat = np.stack([np.cos(poses[:, 3] / 2), 0 * poses[:, 3], 0 * poses[:, 3]], -1)
    quat = np.concatenate([quat, np.sin(poses[:, 3:] / 2)], -1)
    image = jax.jit(jax.vmap(lambda p, q: sensor.depth_image(geometry, cam, p, q)))
    return np.asarray(image(jp.asarray(poses[:, :3], jp.float32), jp.asarray(quat, jp.float32)))


@pytest.mark.parametrize("suffix", [".json", ".yaml", ".xml"])
def test_export_reads_back_as_the_same_world(generated, tmp_path, suffix):
    """A generated world, exported and loaded, has the same obstacles and rectangles and its
    env (a fixed world of the file) sees the same depth images from the same poses."""
    world, floor = generated
    lay = worlds.to_layout(world)
    path = world_files.save(lay, tmp_path / f"world{suffix}")
    loaded = world_files.load(path)
    if suffix == ".xml":  # through MuJoCo's parser: yaw from the compiled rotation
        for key, a in _arrays(loaded).items():
            np.testing.assert_allclose(a, _arrays(lay)[key], atol=1e-9, err_msg=key)
    else:
        assert loaded == lay  # exact: every float written as its repr
    assert len(lay.boxes) > 3 and len(lay.pillars) > 3 and any(b.yaw_rad for b in lay.boxes)
    cfg = make_config(world=str(path))
    assert cfg.world.layout == loaded and cfg.world.family == "paper"
    model = scene.build_model(cfg)
    rng = np.random.default_rng(0)
    poses = np.concatenate(
        [rng.uniform(-14, 14, (64, 2)), np.full((64, 1), 1.5), rng.uniform(-np.pi, np.pi, (64, 1))],
        -1,
    )
    want = _depths(worlds.geometry(world, floor), model, poses)
    got = _depths(sensor.geometry_from_model(model), model, poses)
    assert (want < EnvConfig().max_range_m).mean() > 0.3  # obstacles in view
    np.testing.assert_allclose(got, want, atol=1e-4)


def test_paper_world_round_trips_exactly(tmp_path):
    for suffix in (".json", ".yaml"):
        assert world_files.load(world_files.save(DEFAULT_LAYOUT, tmp_path / f"p{suffix}")) == (
            DEFAULT_LAYOUT
        )
    assert mujoco.MjModel.from_xml_path(str(world_files.save(DEFAULT_LAYOUT, tmp_path / "p.xml")))


def test_sdf_export_holds_the_obstacles(generated, tmp_path):
    lay = worlds.to_layout(generated[0])
    root = ET.parse(world_files.save(lay, tmp_path / "w.sdf")).getroot()
    assert root.tag == "sdf" and root.get("version") == world_files.SDF_VERSION
    links = root.findall("./world/model[@name='obstacles']/link")
    assert len(links) == lay.num_obstacles
    assert root.find("./world/model[@name='obstacles']/static").text == "true"
    sizes = [
        [float(v) for v in link.find("collision/geometry/box/size").text.split()]
        for link in links
        if link.find("collision/geometry/box") is not None
    ]
    want = [[2 * b.half_x_m, 2 * b.half_y_m, b.height_m] for b in lay.boxes]
    np.testing.assert_allclose(sizes, want)
    cylinders = [link.find("visual/geometry/cylinder") for link in links]
    cylinders = [
        (float(c.find("radius").text), float(c.find("length").text))
        for c in cylinders
        if c is not None
    ]
    np.testing.assert_allclose(cylinders, [(p.radius_m, p.height_m) for p in lay.pillars])
    pose = [float(v) for v in links[0].find("pose").text.split()]
    b = lay.boxes[0]
    np.testing.assert_allclose(pose, [b.x_m, b.y_m, b.height_m / 2, 0, 0, b.yaw_rad])


def test_examples_load_and_every_split_has_a_path():
    found = {}
    for name in ("slalom.json", "warehouse.xml", "office.yaml"):
        path = EXAMPLES / name
        cfg = make_config(world=str(path))  # the env accepts the layout (clear rectangles)
        lay = cfg.world.layout
        found[name] = (len(lay.boxes), len(lay.pillars))
        graph = planner.build_graph(lay, EnvConfig().quad_radius_m + 0.5, 0.5)
        for split in ("train", "test"):
            rects = np.stack([r.as_array() for r in lay.rects(split)])
            centres = np.stack([rects[:, :2].mean(1), rects[:, 2:].mean(1)], -1)
            paths = planner.plan(graph, centres[:-1], centres[1:])  # consecutive rectangles
            assert all(p is not None for p in paths), (name, split)
    # the warehouse's crate rides a free joint: no obstacle; its cylinder and capsule are
    assert found == {"slalom.json": (5, 4), "warehouse.xml": (3, 2), "office.yaml": (9, 0)}
    ware = world_files.load(EXAMPLES / "warehouse.xml")
    assert ware.half_extent_m == 12.0  # the floor plane's half size
    tank, post = ware.pillars
    assert (tank.radius_m, tank.height_m) == pytest.approx((1.0, 4.0))  # cylinder: its top
    assert (post.radius_m, post.height_m) == pytest.approx((0.4, 3.9))  # capsule: cap's top
    assert ware.boxes[2].yaw_rad == pytest.approx(np.radians(30))
    assert [r.as_array().tolist() for r in ware.train_rects] == [
        [-10.5, -8.5, -9.0, -7.0],
        [8.5, 10.5, 7.0, 9.0],
    ]


def test_oracle_flies_the_json_example_to_its_goals():
    """The oracle reaches the goal in a world read from a file: its start and goal rectangles
    are clear and joined (the same env and episodes as tests/test_record.py: one compile)."""
    env = uav_rl.make_env(world=str(EXAMPLES / "slalom.json"), split="test")
    act, plan = baselines.oracle_policy(env)
    eps = evaluation.run_episodes(  # as `uav_rl.record` flies them (tests/test_record.py)
        env,
        act,
        jax.random.key(0),
        2,
        True,
        record_depth=True,
        record_actions=True,
        act_params=plan,
    )
    assert eps["goal_reached"].all(), {k: eps[k] for k in ("collision", "timeout", "length")}
    clear = env.config.world.layout.clearance(eps["xy"][eps["valid"]])
    assert clear.min() > env.config.quad_radius_m


def test_occupancy_map_cells_become_boxes_in_the_map_frame(tmp_path):
    """Occupied cells (p = (255 - v) / 255 > occupied_thresh; negated: v / 255) become boxes; the
    map's centre is the arena's origin; `uav_rl.train/test` rectangles are in the map frame."""
    img = np.full((100, 120), 254, np.uint8)  # 24 m wide, 20 m tall at 0.2 m
    img[10:12, 30:60] = 0  # an occupied strip: 2 rows x 30 columns
    img[50, 5] = 100  # p = 0.61: not occupied at 0.65
    img[80:90, 100] = 205  # unknown: free
    Image.fromarray(img).save(tmp_path / "m.pgm")
    doc = {
        "image": "m.pgm",
        "resolution": 0.2,
        "origin": [-2.0, -5.0, 0.0],
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
        "negate": 0,
        "uav_rl": {
            "height_m": 3.0,
            "train": [
                {"x": [-1.0, 0.0], "y": [-4.0, -3.0]},
                {"x": [20.0, 21.0], "y": [-4.0, -3.0]},
            ],
        },
    }
    (tmp_path / "m.yaml").write_text(json.dumps(doc))  # JSON is YAML
    lay = world_files.load(tmp_path / "m.yaml")
    (box,) = lay.boxes
    cx, cy = -2.0 + 12.0, -5.0 + 10.0  # the map's centre
    # columns 30..60 -> x 6..12 m, rows 10..12 -> y 20 - (2.0 .. 2.4) m, in the map frame
    assert (box.x_m + cx, box.y_m + cy) == pytest.approx((-2.0 + 9.0, -5.0 + 20 - 2.2))
    assert (box.half_x_m, box.half_y_m, box.height_m) == pytest.approx((3.0, 0.2, 3.0))
    assert lay.half_extent_m == 12.0
    assert lay.train_rects[0].as_array() == pytest.approx([-1.0 - cx, -cx, -4.0 - cy, -3.0 - cy])
    assert len(lay.test_rects) == 2  # defaults
    inverted = 255 - img
    Image.fromarray(inverted).save(tmp_path / "m.pgm")
    (tmp_path / "m.yaml").write_text(json.dumps({**doc, "negate": 1}))
    assert world_files.load(tmp_path / "m.yaml").boxes == lay.boxes


def test_merged_rectangles_tile_the_occupied_cells():
    rng = np.random.default_rng(1)
    for _ in range(20):
        occ = rng.random((rng.integers(1, 30), rng.integers(1, 30))) < rng.uniform(0.1, 0.9)
        cover = np.zeros(occ.shape, int)
        rects = world_files.merge_cells(occ)
        for r0, r1, c0, c1 in rects:
            cover[r0:r1, c0:c1] += 1
        assert (cover == occ).all()  # every occupied cell once, no free one
    blocks = np.zeros((60, 50), bool)  # three separate solid rectangles: one box each
    blocks[2:30, 3:9] = blocks[40:42, 0:50] = blocks[10:20, 20:45] = True
    assert sorted(world_files.merge_cells(blocks)) == [
        (2, 30, 3, 9),
        (10, 20, 20, 45),
        (40, 42, 0, 50),
    ]


def test_default_rects_are_clear_and_on_their_sides():
    lay = world_files.default_rects(
        Layout(15.0, DEFAULT_LAYOUT.boxes, DEFAULT_LAYOUT.pillars, (), ())
    )
    EnvConfig(world=worlds.of_layout(lay))  # clear of every obstacle, disjoint, inside
    (w, e), (s, n) = lay.train_rects, lay.test_rects
    assert w.x_max < -5 < 5 < e.x_min and s.y_max < -5 < 5 < n.y_min
    wall = Layout(12.0, (Box(-7.0, 0.0, 5.0, 12.0, 4.0),), (), (), ())  # fills the west third
    with pytest.raises(WorldFileError, match="default train rectangle near the west edge"):
        world_files.default_rects(wall, "w.json")


def _doc(**changes):
    doc = json.loads((EXAMPLES / "slalom.json").read_text())
    doc.update(changes)
    return doc


_MJCF = '<mujoco><worldbody><geom type="plane" size="20 20 .1"/>{}</worldbody></mujoco>'


@pytest.mark.parametrize(
    "name, content, message",
    [
        ("w.json", '{"format": "uav_rl.world/1", ', "w.json: line 1 column 30: not valid JSON"),
        ("w.json", _doc(format="uav_rl.world/2"), "w.json: format: must be 'uav_rl.world/1'"),
        ("w.json", _doc(obstacles=[]), "w.json: unknown key 'obstacles'"),
        ("w.json", _doc(arena={"half_extent": 5}), "w.json: arena.half_extent: must be >= 10"),
        (
            "w.yaml",
            _doc(boxes=[{"center": [0, 0], "size": [1, -1]}]),
            r"w.yaml: boxes\[0\].size: must be > 0",
        ),
        (
            "w.json",
            _doc(pillars=[{"center": [0], "radius": 1}]),
            r"w.json: pillars\[0\].center: must be a list of 2 numbers",
        ),
        (
            "w.json",
            _doc(pillars=[{"center": [0, 0], "radius": 1, "height": 1.5}]),
            r"pillars\[0\].height: must be >= 2 x radius",
        ),
        (
            "w.json",
            _doc(test=[{"x": [1, 0], "y": [0, 1]}]),
            r"w.json: test\[0\]: must have x\[0\] < x\[1\]",
        ),
        (
            "w.json",
            _doc(boxes=[{"center": [i, 0], "size": [0.1, 0.1]} for i in range(300)], pillars=[]),
            "w.json: 300 obstacles; a world holds at most 256",
        ),
        ("w.yaml", "a: [1, 2", "w.yaml: line 1 column 9: not valid YAML"),
        ("w.yaml", "boxes: []", "w.yaml: neither a uav_rl world"),
        (
            "w.xml",
            _MJCF.format('<geom name="b" type="box" size="1 1 1" pos="0 0 1" euler="0.3 0 0"/>'),
            "w.xml: geom 'b': a tilted box",
        ),
        (
            "w.xml",
            _MJCF.format('<geom name="ball" type="sphere" size="1" pos="0 0 1"/>'),
            "w.xml: geom 'ball': type sphere is not supported",
        ),
        (
            "w.xml",
            _MJCF.format('<geom name="beam" type="box" size="1 1 .2" pos="0 0 2"/>'),
            "w.xml: geom 'beam': spans z = 1.8 .. 2.2 m",
        ),
        (
            "w.xml",
            _MJCF.format('<geom name="wall" type="plane" size="1 1 1" euler="90 0 0"/>'),
            "w.xml: geom 'wall': a plane that is not the floor",
        ),
        ("w.xml", "<mujoco><worldbody>", "w.xml: not a loadable MJCF file"),
        ("w.sdf", "<sdf/>", "w.sdf: SDF is written for Gazebo, not read"),
        ("w.txt", "", "w.txt: unknown world file suffix '.txt'"),
    ],
)
def test_bad_files_are_one_line_naming_file_and_element(tmp_path, name, content, message):
    path = tmp_path / name
    path.write_text(content if isinstance(content, str) else json.dumps(content))
    with pytest.raises(WorldFileError, match=message) as e:
        world_files.load(path)
    assert "\n" not in str(e.value) and str(e.value).startswith(str(path))


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(origin=[0, 0, 0.5]), "origin: a turned map"),
        (dict(image="missing.pgm"), "image: cannot read"),
        (dict(mode="bits"), "mode: must be trinary, scale or raw"),
        (dict(image="checker.pgm"), "image: 400 occupied rectangles after merging cells"),
        (dict(uav_rl={"heigth_m": 3}), "uav_rl: unknown key 'heigth_m'"),
    ],
)
def test_bad_maps_are_one_line(tmp_path, change, message):
    checker = np.full((20, 40), 254, np.uint8)
    checker[::2, ::2] = checker[1::2, 1::2] = 0  # 400 lone cells: no merging helps
    Image.fromarray(checker).save(tmp_path / "checker.pgm")
    Image.fromarray(np.full((60, 60), 254, np.uint8)).save(tmp_path / "m.pgm")
    doc = {"image": "m.pgm", "resolution": 0.5, "origin": [0, 0, 0], **change}
    (tmp_path / "m.yaml").write_text(json.dumps(doc))
    with pytest.raises(WorldFileError, match=f"m.yaml: {message}") as e:
        world_files.load(tmp_path / "m.yaml")
    assert "\n" not in str(e.value)


def test_make_config_takes_a_path_and_names_the_file_it_rejects(tmp_path):
    path = tmp_path / "w.json"
    assert not path.exists()
    with pytest.raises(WorldFileError, match="w.json: no such file"):
        make_config(world=str(path))
    # a rectangle on an obstacle: the env's own check, named by the file
    world_files.save(
        Layout(
            12.0,
            (Box(0.0, 0.0, 1.0, 1.0, 4.0),),
            (Pillar(5.0, 5.0, 0.5, 4.0),),
            (Rect(-0.5, 0.5, -0.5, 0.5), Rect(8.0, 9.0, 8.0, 9.0)),
            (Rect(-9.0, -8.0, 8.0, 9.0), Rect(-9.0, -8.0, -9.0, -8.0)),
        ),
        path,
    )
    with pytest.raises(WorldFileError, match=r"w.json: EnvConfig.world.layout.train_rects must"):
        make_config(world=str(path))
    with pytest.raises(ConfigError, match="EnvConfig.world must be one of"):  # still a family
        make_config(world="moon")
    assert make_config(world="paper") == EnvConfig()  # the paper world is untouched
    assert worlds.family(EXAMPLES / "slalom.json").layout == world_files.load(
        EXAMPLES / "slalom.json"
    )


def test_export_command_writes_the_world_of_an_id(tmp_path, capsys):
    out = tmp_path / "r.json"
    world_export.main(["random", "--id", str(WORLD_ID), "--out", str(out)])
    assert world_files.load(out) == worlds.to_layout(worlds.world_from_id(WORLD_ID, "random"))
    assert "wrote" in capsys.readouterr().out
    world_export.main([str(out), "--out", str(tmp_path / "r.xml")])  # a file to another format
    assert world_files.load(tmp_path / "r.xml").num_obstacles == world_files.load(out).num_obstacles
    for argv, message in [
        (["random", "--out", str(out)], "--id must be a world id"),
        (["paper", "--id", "3", "--out", str(out)], "--id picks a sampled family's world"),
        (["moon", "--out", str(out)], "WORLD: EnvConfig.world must be one of"),
        (["paper", "--out", str(tmp_path / "p.txt")], "--out must end with one of"),
        (["paper", "--out", str(tmp_path)], "--out must end with one of"),
    ]:
        with pytest.raises(SystemExit) as e:
            world_export.main(argv)
        err = capsys.readouterr().err
        assert e.value.code == 2 and err.count("\n") == 1, err
        assert err.startswith(f"{world_export.PROG}: error: {message}"), err
