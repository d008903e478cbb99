"""The CLI kit (`uav_rl/cli/`): the flight commands' shared fields checked once, the typed
`--world` and the scene of a sampled world built without an env. No compiles: envs are built,
never stepped."""

import json
import pathlib
import typing

import numpy as np
import pytest

import uav_rl
from uav_rl import evaluate, plot, render, rendering, worlds
from uav_rl import train as train_cli
from uav_rl.cli import flight
from uav_rl.config import SPLITS
from uav_rl.validation import ConfigError

WORLD_ERROR = (
    "--world must be one of ('paper', 'random', 'forest', 'city', 'dense', 'walls', 'maze', "
    "'mix') or a world file (.json, .yaml, .yml, .xml: docs/worlds.md); got 'moon'"
)
EXAMPLE = pathlib.Path(__file__).resolve().parents[2] / "examples" / "worlds" / "slalom.json"
COMMANDS = {  # command -> argv that flies without a run
    "train": (train_cli, []),
    "evaluate": (evaluate, ["pretrained:fast"]),
    "render": (render, ["--policy", "greedy"]),
    "plot": (plot, ["--policy", "greedy"]),
}


def error_line(module, argv, capsys) -> str:
    with pytest.raises(SystemExit) as e:
        module.parse(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0].split(": error: ", 1)[1]


@pytest.mark.parametrize("prog", COMMANDS)
@pytest.mark.parametrize("world", [["--world", "moon"], ["--world=moon"]])
def test_every_command_checks_world_the_same_way(prog, world, capsys):
    module, argv = COMMANDS[prog]
    assert error_line(module, [*argv, *world], capsys) == WORLD_ERROR
    assert module.parse([*argv, "--world", "random"]).world == "random"
    if prog != "train":  # the held-out families fly, and only fly
        assert module.parse([*argv, "--world", "forest"]).world == "forest"


@pytest.mark.parametrize("prog", COMMANDS)
def test_every_command_takes_a_world_file(prog, tmp_path, capsys):
    module, argv = COMMANDS[prog]
    assert module.parse([*argv, "--world", str(EXAMPLE)]).world == str(EXAMPLE)
    bad = tmp_path / ("a_long_name_" * 12 + "bad.json")  # longer than a terminal is wide
    bad.write_text(json.dumps({"format": "uav_rl.world/1", "boxes": "many"}))
    line = error_line(module, [*argv, "--world", str(bad)], capsys)
    assert line.startswith(f"--world must be a world file that loads: {bad}:"), line


def test_train_flies_a_world_file_as_its_fixed_world():
    from uav_rl import world_files

    world = train_cli._world(["--world", str(EXAMPLE)])
    assert world.kind == "fixed" and world.layout == world_files.load(EXAMPLE)


def test_a_world_file_names_outputs_by_its_stem():
    from uav_rl.cli import runs

    tags = runs.output_tags(world=str(EXAMPLE), split="test", deterministic=True, episodes=5)
    assert tags[0] == "world-slalom" and "/" not in "_".join(tags)


@pytest.mark.parametrize("family", worlds.HELD_OUT)
def test_train_refuses_a_held_out_family(family, capsys):
    line = error_line(train_cli, ["--world", family], capsys)
    assert line.startswith(f"--world {family} is a held-out family, kept for evaluation"), line
    assert "train on one of ('paper', 'random', 'dense', 'walls', 'mix')" in line
    assert f"python -m uav_rl.evaluate RUN --world {family}" in line


@pytest.mark.parametrize("prog", ["evaluate", "render", "plot"])
def test_episodes_are_checked_by_the_shared_fields(prog, capsys):
    module, argv = COMMANDS[prog]
    line = error_line(module, [*argv, "--episodes", "0"], capsys)
    assert line == "--episodes must be an int in [1, 2**31); got 0"


def test_the_fields_validate_themselves():
    with pytest.raises(ConfigError, match=r"episodes must be an int in \[1, 2\*\*31\); got 0"):
        flight.FlightArgs(episodes=0)
    with pytest.raises(ConfigError, match="fps must be an int > 0; got 0"):
        render.RenderArgs(fps=0)
    assert render.RenderArgs().episodes == 3 and plot.PlotArgs().episodes == 100
    assert typing.get_args(flight.Split) == SPLITS


WHAT_RUN_IS = (
    "a run directory written by python -m uav_rl.train, or a shipped policy pretrained:NAME "
    "(pretrained:fast, pretrained:general, pretrained:random)"
)


def test_a_missing_run_is_named_with_what_it_may_be(capsys):
    from uav_rl import export

    assert error_line(evaluate, [], capsys) == f"RUN is required: {WHAT_RUN_IS}"
    assert error_line(export, [], capsys) == f"RUN is required: {WHAT_RUN_IS}"
    line = error_line(render, [], capsys)
    assert (
        line == f"RUN is required with --policy trained (or --policy greedy|oracle): {WHAT_RUN_IS}"
    )


def test_a_sampled_worlds_scene_is_its_model_alone(monkeypatch):
    """The scene of a sampled world is the MuJoCo model a fixed-world env of its layout would
    build (the same obstacles), built without an `Env` (no MJX model, nothing cached); the fixed
    map's scene is the env's own model."""
    env = uav_rl.make_env(world="random")
    (layout,) = env.worlds.layouts(np.array([3]))
    world = worlds.index(worlds.from_ids(np.array([3]), env.config.world), 0)
    assert layout == env.worlds.layout(world)
    want = uav_rl.make_env(env.config, world=worlds.of_layout(layout))
    fixed = uav_rl.make_env()
    (fixed_layout,) = fixed.worlds.layouts(np.array([-1]))

    def no_env(*args, **kwargs):
        raise AssertionError("world_scene built an Env")

    monkeypatch.setattr(uav_rl.env.Env, "__init__", no_env)
    scene = rendering.world_scene(env, layout)
    assert scene.config == want.config
    assert scene.mj_model.ngeom == want.mj_model.ngeom
    np.testing.assert_array_equal(scene.mj_model.geom_size, want.mj_model.geom_size)
    np.testing.assert_array_equal(scene.mj_model.geom_pos, want.mj_model.geom_pos)
    own = rendering.world_scene(fixed, fixed_layout)
    assert own.config == fixed.config
    np.testing.assert_array_equal(own.mj_model.geom_size, fixed.mj_model.geom_size)
    np.testing.assert_array_equal(own.mj_model.geom_pos, fixed.mj_model.geom_pos)


def test_why_an_output_cannot_be_written(tmp_path, monkeypatch):
    """`output_problem` names the reason a file or a directory cannot be written; a read-only
    file system (which root meets too) is found by the probe file, as the others."""
    import errno

    from uav_rl.cli import runs

    (tmp_path / "file").write_text("x")
    assert runs.output_problem(tmp_path / "new.json") is None
    assert runs.output_problem(tmp_path / "file") is None  # replaced atomically
    assert runs.output_problem(tmp_path / "a" / "b", directory=True) is None  # made by train
    assert runs.output_problem(tmp_path) == "is a directory"
    assert runs.output_problem(tmp_path / "file", directory=True) == "is a file, not a directory"
    assert runs.output_problem(tmp_path / "file" / "x.json") == (
        f"{tmp_path / 'file'} is a file, not a directory"
    )
    assert runs.output_problem(tmp_path / "no" / "x.json") == (
        f"its directory {tmp_path / 'no'} does not exist"
    )
    for code, why in (
        (errno.EROFS, "a read-only file system"),
        (errno.EACCES, "permission denied"),
    ):

        def refuse(*args, code=code, **kwargs):
            raise OSError(code, "refused")

        monkeypatch.setattr(runs.tempfile, "NamedTemporaryFile", refuse)
        assert (
            runs.output_problem(tmp_path / "x.json")
            == f"cannot create a file in {tmp_path} ({why})"
        )
    assert list(tmp_path.iterdir()) == [tmp_path / "file"]  # no probe left behind


def test_default_output_names_never_confuse_a_policy_with_a_world(tmp_path):
    """A shipped policy is tagged pretrained-NAME and a world world-NAME: `pretrained:random`
    flying the random family, or `pretrained:fast` flying forest, name their files apart."""
    both = evaluate.parse(["pretrained:random", "--world", "random"]).out
    assert both.name == "eval_pretrained-random_world-random_test_argmax_100.json"
    assert evaluate.parse(["pretrained:fast", "--world", "forest"]).out.name == (
        "eval_pretrained-fast_world-forest_test_argmax_100.json"
    )
    assert plot.parse(["--policy", "greedy", "--world", "city"]).out.name == (
        "trajectories_greedy_world-city_test_100.png"
    )


def test_an_output_format_the_writer_lacks_is_refused_before_flying(capsys):
    line = error_line(render, ["--policy", "greedy", "--out", "video.avi"], capsys)
    assert line == "--out must end in one of ('.mp4', '.gif'); got 'video.avi'"
    line = error_line(plot, ["--policy", "greedy", "--out", "arena.xyz"], capsys)
    assert (
        line.startswith("--out must end in an image format matplotlib writes (") and "png" in line
    )
    assert plot.parse(["--policy", "greedy", "--out", "arena.PDF"]).out.name == "arena.PDF"
