"""Bad input never gives a traceback: every bad flag, config file or run directory exits with
status 2 and one line that names it and what it allows. `CASES` is the table of what is tried
(listed in docs/robustness.md)."""

import json
import pathlib
import subprocess
import sys

import numpy as np
import orbax.checkpoint as ocp
import pytest

from uav_rl import evaluate as eval_cli
from uav_rl import export as export_cli
from uav_rl import plot as plot_cli
from uav_rl import render as render_cli
from uav_rl import train as train_cli
from uav_rl.ppo.config import PPOConfig, TrainConfig
from uav_rl.runs import checkpoint

SMALL = TrainConfig(ppo=PPOConfig(minibatch_size=64, hidden_sizes=(16,)), num_envs=4)

# (argv of python -m uav_rl.train, fragments of its one error line). RUN is a run directory
# with config.json (SMALL, preset paper) and no checkpoint; FILE a JSON file; DIR an empty
# directory; the files of `files` below.
CASES = [
    # presets, unknown flags and stray values
    (["--preset", "slow"], ["--preset", "paper", "fast", "'slow'"]),
    (["--preset"], ["--preset needs a value: one of ('paper', 'fast', 'worlds', 'camera', "]),
    (["--config-file"], ["--config-file needs a value: a JSON config file"]),
    (["--no-such-flag"], ["unknown flag --no-such-flag"]),
    (["--nm-envs", "3"], ["unknown flag --nm-envs", "did you mean --num-envs?"]),
    (["positional"], ["unexpected argument 'positional'"]),
    (["--eval-sampled", "yes"], ["--eval-sampled takes no value", "--no-eval-sampled"]),
    (["--bootstrap-truncated", "1"], ["--bootstrap-truncated takes no value"]),
    (["--lr"], ["--lr needs a value"]),
    # types
    (["--num-envs", "4.5"], ["--num-envs must be an int; got '4.5'"]),
    (["--num-envs", "many"], ["--num-envs must be an int; got 'many'"]),
    (["--lr", "abc"], ["--lr must be a number; got 'abc'"]),
    (["--max-env-steps", "abc"], ["--max-env-steps must be None or an int"]),
    (["--grad-clip", "abc"], ["--grad-clip must be None or a number"]),
    (["--hidden-sizes", "a"], ["--hidden-sizes must be one or more ints"]),
    (["--batch-mode", "x"], ["--batch-mode must be one of", "truncate_episodes"]),
    # ranges: PPOConfig
    (["--lr", "-1"], ["--lr must be a finite number > 0"]),
    (["--lr", "nan"], ["--lr must be a finite number > 0; got nan"]),
    (["--lr", "inf"], ["--lr must be a finite number > 0; got inf"]),
    (["--gamma", "1.5"], ["--gamma must be a number in [0, 1]"]),
    (["--gae-lambda", "-0.1"], ["--gae-lambda must be a number in [0, 1]"]),
    (["--clip-param", "0"], ["--clip-param must be a finite number > 0"]),
    (["--num-sgd-epochs", "0"], ["--num-sgd-epochs must be an int > 0"]),
    (["--minibatch-size", "20000"], ["--minibatch-size must be <= train_batch_size=10000"]),
    (["--kl-coeff", "-0.1"], ["--kl-coeff must be a finite number >= 0"]),
    (["--kl-target", "0"], ["--kl-target must be a finite number > 0"]),
    (["--vf-clip-param", "-1"], ["--vf-clip-param must be a finite number > 0"]),
    (["--vf-loss-coeff", "-1"], ["--vf-loss-coeff must be a finite number >= 0"]),
    (["--entropy-coeff", "-1"], ["--entropy-coeff must be a finite number >= 0"]),
    (["--grad-clip", "-1"], ["--grad-clip must be None or a finite number > 0"]),
    (["--adam-eps", "0"], ["--adam-eps must be a finite number > 0"]),
    (["--hidden-sizes"], ["--hidden-sizes must be a non-empty tuple of ints > 0"]),
    (["--hidden-sizes", "64", "0"], ["--hidden-sizes must be a non-empty tuple of ints > 0"]),
    (["--reward-scale", "0"], ["--reward-scale must be a finite number > 0"]),
    (["--distance-scale-m", "-30"], ["--distance-scale-m must be a finite number > 0"]),
    (["--encoder", "rnn"], ["--encoder must be one of ('mlp', 'cnn'); got 'rnn'"]),
    (["--cnn-kernels", "8", "4"], ["--cnn-kernels must be one int per conv layer, 3"]),
    (["--cnn-channels", "32", "0", "64"], ["--cnn-channels must be a non-empty tuple of ints"]),
    # an encoder that cannot read the env's image, refused before the run directory is made
    (["--encoder", "cnn"], ["--cnn-kernels must be", "9x12 depth image is 1x2 pixels at layer 2"]),
    (
        ["--preset", "camera", "--env.image-rows", "32"],
        ["--cnn-kernels must be", "32x64 depth image is 2x6 pixels at layer 3 of 3"],
    ),
    # ranges: TrainConfig
    (["--seed", "-1"], ["--seed must be an int >= 0"]),
    (["--seed", "99999999999"], ["--seed must be an int < 2**31"]),
    (["--seed", "2147483640", "--num-seeds", "10"], ["--seed must be an int in [0, 2147483638]"]),
    (["--num-seeds", "0"], ["--num-seeds must be an int > 0"]),
    (["--num-envs", "-3"], ["--num-envs must be an int > 0"]),
    (["--train-batch-size", "-1"], ["--train-batch-size must be an int > 0"]),
    (["--train-batch-size", "99999999999"], ["--train-batch-size must be an int < 2**31"]),
    (["--preset", "fast", "--num-envs", "1000"], ["--train-batch-size", "multiple of num_envs"]),
    (["--chunk-steps", "0"], ["--chunk-steps must be an int > 0"]),
    (["--max-iterations", "0"], ["--max-iterations must be an int > 0"]),
    (["--max-iterations", "99999999999"], ["--max-iterations must be an int < 2**31"]),
    (["--max-env-steps", "0"], ["--max-env-steps must be None or an int > 0"]),
    (["--max-train-s", "0"], ["--max-train-s must be None or a number > 0 (seconds)"]),
    (["--stop-goal-rate", "2"], ["--stop-goal-rate must be a number in [0, 1]"]),
    (["--stop-patience", "-1"], ["--stop-patience must be an int >= 0"]),
    (["--checkpoint-every", "0"], ["--checkpoint-every must be an int > 0"]),
    # the env's compile option
    (["--substep-unroll", "0"], ["--substep-unroll must be an int >= 1; got 0"]),
    (["--substep-unroll", "x"], ["--substep-unroll must be None or an int"]),
    (["--keep-checkpoints", "0"], ["--keep-checkpoints must be an int > 0"]),
    (["--eval-episodes", "-1"], ["--eval-episodes must be an int >= 0"]),
    (["--extra-eval-episodes", "-1"], ["--extra-eval-episodes must be an int >= 0"]),
    # the env's fields (--env.FIELD), checked by EnvConfig
    (["--env.max-range-m", "ten"], ["--env.max-range-m must be a number; got 'ten'"]),
    (["--env.max-range-m", "-1"], ["--env.max-range-m must be a finite number > 0; got -1.0"]),
    (["--env.physics", "x"], ["--env.physics must be one of ('rigid', 'mjx'); got 'x'"]),
    (["--env.quad-radius-m", "2"], ["--env.start-clearance-m must be >= quad_radius_m=2.0"]),
    (["--env.obs-prev-actio"], ["unknown flag --env.obs-prev-actio", "--env.obs-prev-action?"]),
    (["--env.world.family", "x"], ["unknown flag --env.world.family"]),
    (["--env.split", "test"], ["unknown flag --env.split"]),
    # the held-out world families
    (
        ["--world", "forest"],
        ["--world forest is a held-out family", "('paper', 'random', 'dense', 'walls', 'mix')"],
    ),
    (["--world", "maze"], ["--world maze is a held-out family", "--world maze`"]),
    (["--world", "city"], ["--world city is a held-out family", "--world city`"]),
    # run directories
    (["--out", "FILE"], ["--out", "cannot be written: is a file, not a directory"]),
    (["--out", "RUN"], ["--out", "holds a run already", "--resume"]),
    # config files
    (["--config-file", "MISSING"], ["--config-file", "is missing"]),
    (["--config-file", "HALF"], ["--config-file", "not complete JSON"]),
    (["--config-file", "LIST"], ["--config-file", "must hold a JSON object"]),
    (["--config-file", "UNKNOWN"], ["unknown key train.foo", "allowed: ppo, seed"]),
    (["--config-file", "UNKNOWN_PPO"], ["unknown key ppo.lrr", "allowed: lr, gamma"]),
    (["--config-file", "WRONG_TYPE"], ["num_envs must be an int > 0; got '4'"]),
    (["--config-file", "BAD_PPO"], ["ppo.hidden_sizes must be a non-empty tuple"]),
    (["--config-file", "RUN/config.json", "--preset", "fast"], ["give one of them"]),
    # --resume
    (["--resume", "MISSING"], ["--resume must be a run directory", "is missing"]),
    (["--resume", "FILE"], ["--resume must be a run directory", "is a file"]),
    (["--resume", "DIR"], ["--resume must be a run directory with config.json", "has none"]),
    (["--resume", "HALF_RUN"], ["--resume", "not complete JSON (unfinished or corrupt)"]),
    (["--resume", "UNKNOWN_RUN"], ["--resume", "unknown key train.foo"]),
    (["--resume", "RUN", "--num-envs", "8"], ["--num-envs 8 does not match", "num_envs=4"]),
    (["--resume", "RUN", "--lr", "1e-3"], ["--lr 0.001 does not match", "ppo.lr=5e-05"]),
    (["--resume", "RUN", "--no-eval-sampled"], ["--eval-sampled False does not match"]),
    (["--resume", "RUN", "--substep-unroll", "1"], ["--substep-unroll: a resumed run compiles"]),
    (
        ["--resume", "RUN", "--env.obs-prev-action"],
        ["--env.obs-prev-action: a resumed run flies the env it started with", "--out"],
    ),
    (["--resume", "RUN", "--env.max-range-m=8"], ["--env.max-range-m: a resumed run flies"]),
    (["--resume", "RUN", "--preset", "fast"], ["--preset fast does not match", "(paper)"]),
    (["--resume", "RUN", "--out", "DIR"], ["name different run directories"]),
    (["--resume", "RUN", "--config-file", "GOOD"], ["--config-file does not match the run"]),
]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("bad")
    run = root / "run"
    run.mkdir()
    record = {"preset": "paper", "train": SMALL.to_dict(), "env": {}, "provenance": {}}
    (run / "config.json").write_text(json.dumps(record))
    texts = {
        "FILE": "not a directory",
        "HALF": '{"train": {"num_envs": 4',
        "LIST": "[1, 2]",
        "UNKNOWN": json.dumps({"train": {**SMALL.to_dict(), "foo": 1}}),
        "UNKNOWN_PPO": json.dumps({"ppo": {"lrr": 1e-3}}),
        "WRONG_TYPE": json.dumps({"num_envs": "4"}),
        "BAD_PPO": json.dumps({"ppo": {"hidden_sizes": [0]}}),
        "GOOD": json.dumps(SMALL.replace(seed=5).to_dict()),
    }
    out = {"RUN": run, "MISSING": root / "missing", "DIR": root / "empty"}
    out["DIR"].mkdir()
    for name, text in texts.items():
        out[name] = root / f"{name.lower()}.json"
        out[name].write_text(text)
    for name, text in (("HALF_RUN", texts["HALF"]), ("UNKNOWN_RUN", texts["UNKNOWN"])):
        out[name] = root / name.lower()
        out[name].mkdir()
        (out[name] / "config.json").write_text(text)
    return out


def substitute(argv, files):
    out = []
    for a in argv:
        head, _, tail = a.partition("/")
        out.append(str(files[head] / tail if tail else files[head]) if head in files else a)
    return out


def one_error_line(capsys, prog) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith(f"python -m uav_rl.{prog}: error: "), err
    assert "Traceback" not in err[0]
    return err[0]


@pytest.mark.parametrize(("argv", "fragments"), CASES, ids=[" ".join(a) for a, _ in CASES])
def test_bad_train_input_exits_2_with_one_line(argv, fragments, files, capsys, monkeypatch):
    def train_run(*args, **kwargs):
        raise AssertionError("the bad input was let through")

    monkeypatch.setattr(train_cli.loop, "train_run", train_run)
    with pytest.raises(SystemExit) as e:
        train_cli.main(substitute(argv, files))
    assert e.value.code == 2
    line = one_error_line(capsys, "train")
    assert all(f in line for f in fragments), line


def test_resume_from_checkpoint_of_another_config(files, capsys, tmp_path):
    """A checkpoint whose fingerprint is not config.json's (the directory belongs to another
    config): refused after the env is built, before anything is written."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text((files["RUN"] / "config.json").read_text())
    other = SMALL.replace(num_envs=8)
    with ocp.CheckpointManager(run / "checkpoints") as m:
        m.save(
            1,
            args=ocp.args.Composite(
                state=ocp.args.StandardSave({"x": np.zeros(2)}),
                meta=ocp.args.JsonSave(
                    {"wall_s": 0.0, "fingerprint": checkpoint.fingerprint(other)}
                ),
            ),
        )
    before = sorted(p.name for p in run.iterdir())
    with pytest.raises(SystemExit) as e:
        train_cli.main(["--resume", str(run)])
    assert e.value.code == 2
    line = one_error_line(capsys, "train")
    assert "was written with num_envs=8; the run's config has num_envs=4" in line, line
    assert sorted(p.name for p in run.iterdir()) == before


EVAL_CASES = [
    (["MISSING"], ["RUN must be a run directory with config.json"]),
    (["DIR"], ["RUN must be a run directory with config.json"]),
    (["HALF_RUN"], ["RUN: ", "not complete JSON"]),
    (["UNKNOWN_RUN"], ["RUN: ", "unknown key train.foo"]),
    (["RUN"], ["RUN must hold a finalized checkpoint"]),
    (["RUN", "--episodes", "0"], ["--episodes must be an int in [1, 2**31)"]),
    (["RUN", "--episodes", "many"], ["--episodes must be an int; got 'many'"]),
    (["RUN", "--split", "val"], ["--split must be one of", "train", "test"]),
    (["RUN", "--deterministic", "yes"], ["--deterministic takes no value"]),
    (["RUN", "--episode", "5"], ["unknown flag --episode", "did you mean --episodes?"]),
    (["pretrained:fast", "--step", "3"], ["--step must be one of the run's checkpoints [47]"]),
    (["pretrained:fast", "--seed-index", "3"], ["--seed-index must be in [0, 3)"]),
    (["pretrained:fast", "--seed-idx", "1"], ["unknown flag", "did you mean --seed-index?"]),
]


@pytest.mark.parametrize(
    ("argv", "fragments"), EVAL_CASES, ids=[" ".join(a) for a, _ in EVAL_CASES]
)
def test_bad_evaluate_input_exits_2_with_one_line(argv, fragments, files, capsys):
    with pytest.raises(SystemExit) as e:
        eval_cli.main(substitute(argv, files))
    assert e.value.code == 2
    line = one_error_line(capsys, "evaluate")
    assert all(f in line for f in fragments), line


def test_a_process_sees_one_line_and_status_2():
    """The same through the real `python -m` entry, once for the whole suite (stdout a pipe:
    tyro then draws its error box in ASCII, which must still come out as one line)."""
    proc = subprocess.run(
        [sys.executable, "-m", "uav_rl.train", "--num-envs", "4.5"], capture_output=True, text=True
    )
    err = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(err) == 1 and err[0] == (
        "python -m uav_rl.train: error: --num-envs must be an int; got '4.5'"
    ), err


# Every CLI, each through its own main(argv) in this process: an unknown flag, a missing run
# directory and a run without a checkpoint (for train: --resume of a directory that is no run).
CLIS = {
    "train": train_cli,
    "evaluate": eval_cli,
    "render": render_cli,
    "plot": plot_cli,
    "export": export_cli,
}
CLI_CASES = [
    ("train", ["--no-such-flag"], ["unknown flag --no-such-flag"]),
    ("train", ["--resume", "MISSING"], ["--resume must be a run directory", "is missing"]),
    ("train", ["--resume", "DIR"], ["--resume must be a run directory with config.json"]),
    ("evaluate", ["RUN", "--no-such-flag"], ["unknown flag --no-such-flag"]),
    ("evaluate", ["MISSING"], ["RUN must be a run directory with config.json"]),
    ("evaluate", ["RUN"], ["RUN must hold a finalized checkpoint"]),
    ("render", ["RUN", "--no-such-flag"], ["unknown flag --no-such-flag"]),
    ("render", ["RUN", "--seed-idx", "1"], ["unknown flag", "did you mean --seed-index?"]),
    ("render", ["MISSING"], ["RUN must be a run directory with config.json"]),
    ("render", ["RUN"], ["RUN must hold a finalized checkpoint"]),
    ("render", ["--policy", "trained"], ["RUN is required with --policy trained"]),
    ("render", ["pretrained:fast", "--seed-index", "3"], ["--seed-index must be in [0, 3)"]),
    ("render", ["--policy", "greedy", "--width", "0"], ["--width must be an int > 0"]),
    ("plot", ["RUN", "--no-such-flag"], ["unknown flag --no-such-flag"]),
    ("plot", ["MISSING"], ["RUN must be a run directory with config.json"]),
    ("plot", ["RUN"], ["RUN must hold a finalized checkpoint"]),
    ("plot", ["pretrained:fast", "--seed-index", "3"], ["--seed-index must be in [0, 3)"]),
    ("export", ["RUN", "--no-such-flag"], ["unknown flag --no-such-flag"]),
    ("export", ["MISSING"], ["RUN must be a run directory", "is missing"]),
    ("export", ["RUN"], ["RUN must hold a finalized checkpoint"]),
]


@pytest.mark.parametrize(
    ("prog", "argv", "fragments"),
    CLI_CASES,
    ids=[f"{prog} {' '.join(a)}" for prog, a, _ in CLI_CASES],
)
def test_every_cli_exits_2_with_one_line(prog, argv, fragments, files, capsys, monkeypatch):
    monkeypatch.setattr(train_cli.loop, "train_run", _let_through)
    monkeypatch.setattr(render_cli, "run", _let_through)
    with pytest.raises(SystemExit) as e:
        CLIS[prog].main(substitute(argv, files))
    assert e.value.code == 2
    line = one_error_line(capsys, prog)
    assert all(f in line for f in fragments), line


def _let_through(*args, **kwargs):
    raise AssertionError("the bad input was let through")


# A run's config.json, broken one way each (the run's record is `files`' RUN's): every command
# that reads a run says so in one line naming the file, the section.field and what it allows.
RECORD = {"preset": "paper", "train": SMALL.to_dict(), "env": {}, "provenance": {}}
BROKEN_CONFIGS = {
    "bad env value": (
        {**RECORD, "env": {"max_range_m": "ten"}},
        "env.max_range_m must be a finite number > 0; got 'ten'",
    ),
    "unknown env key": (
        {**RECORD, "env": {"bogus_field": 1}},
        "unknown key env.bogus_field; allowed: split, world, physics, substep_unroll,",
    ),
    "unknown world key": (
        {**RECORD, "env": {"world": {"family": "random", "bogus": 1}}},
        "unknown key env.world.bogus; allowed: family, layout, half_extent_m,",
    ),
    "env not an object": ({**RECORD, "env": [1]}, "env must be a JSON object; got [1]"),
    "layout boxes not a list": (
        {**RECORD, "env": {"world": {"layout": {"boxes": 5}}}},
        "env.world.layout.boxes must be a list of objects with x_m, y_m,",
    ),
    "camera offset a number": (
        {**RECORD, "env": {"camera_offset_m": 5}},
        "env.camera_offset_m must be 3 finite numbers (m); got 5",
    ),
    "train deleted": (
        {k: v for k, v in RECORD.items() if k != "train"},
        "train is missing (a run's config.json holds preset, train, env, provenance)",
    ),
    "unknown preset": (
        {**RECORD, "preset": "slow"},
        "preset must be one of ('paper', 'fast', 'worlds', 'camera', 'general') or null; "
        "got 'slow'",
    ),
    "unknown top-level key": (
        {**RECORD, "bogus": 1},
        "unknown key bogus; allowed: preset, train, env, provenance",
    ),
}
READERS = {  # command -> (module, the argv before the run directory)
    "evaluate": (eval_cli, []),
    "render": (render_cli, []),
    "plot": (plot_cli, []),
    "export": (export_cli, []),
    "train --resume": (train_cli, ["--resume"]),
    "train --config-file": (train_cli, ["--config-file"]),
}


@pytest.mark.parametrize("broken", BROKEN_CONFIGS)
@pytest.mark.parametrize("reader", READERS)
def test_every_reader_of_a_run_names_a_broken_config(reader, broken, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(train_cli.loop, "train_run", _let_through)
    monkeypatch.setattr(render_cli, "run", _let_through)
    record, message = BROKEN_CONFIGS[broken]
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps(record))
    module, before = READERS[reader]
    target = run / "config.json" if reader.endswith("--config-file") else run
    with pytest.raises(SystemExit) as e:
        module.main([*before, str(target)])
    assert e.value.code == 2
    line = one_error_line(capsys, reader.split()[0])
    assert f"{run / 'config.json'}: {message}" in line, line


# --out that cannot be written: refused before any work (a compile, an episode), one line
# naming the path and why. (/sys refuses a new file even to root; /proc takes none.)
OUTS = {
    "a directory": (lambda tmp: tmp, "cannot be written: is a directory"),
    "under a file": (
        lambda tmp: tmp / "file" / "out.x",
        "cannot be written: {tmp}/file is a file, not a directory",
    ),
    "in a missing directory": (
        lambda tmp: tmp / "missing" / "out.x",
        "cannot be written: its directory {tmp}/missing does not exist",
    ),
    "permission denied": (
        lambda tmp: pathlib.Path("/sys/out.x"),
        "cannot be written: cannot create a file in /sys (permission denied)",
    ),
    "in /proc": (
        lambda tmp: pathlib.Path("/proc/out.x"),
        "cannot be written: cannot create a file in /proc (it takes no new files)",
    ),
}
WRITERS = {  # command -> (module, argv before --out, the suffix of a file it writes)
    "evaluate": (eval_cli, ["pretrained:fast"], ".json"),
    "render": (render_cli, ["--policy", "greedy"], ".mp4"),
    "plot": (plot_cli, ["--policy", "greedy"], ".png"),
    "export": (export_cli, ["pretrained:fast"], ".onnx"),
}


@pytest.mark.parametrize("case", OUTS)
@pytest.mark.parametrize("writer", WRITERS)
def test_an_unwritable_out_is_refused_before_any_work(writer, case, tmp_path, capsys, monkeypatch):
    system = {"permission denied": "/sys", "in /proc": "/proc"}.get(case)
    if system and not pathlib.Path(system).is_dir():
        pytest.skip(f"no {system} here")
    monkeypatch.setattr(render_cli, "run", _let_through)
    monkeypatch.setattr(export_cli, "export_model", _let_through)
    monkeypatch.setattr(eval_cli, "evaluate_run", _let_through)
    (tmp_path / "file").write_text("a file")
    make, message = OUTS[case]
    module, argv, suffix = WRITERS[writer]
    out = make(tmp_path)
    out = out if out.is_dir() else out.with_suffix(suffix)
    with pytest.raises(SystemExit) as e:
        module.main([*argv, "--out", str(out)])
    assert e.value.code == 2
    line = one_error_line(capsys, writer)
    assert f"--out {out} {message.format(tmp=tmp_path)}" in line, line


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--out", "FILE"], "--out FILE cannot be written: is a file, not a directory"),
        (
            ["--out", "FILE/run"],
            "--out FILE/run cannot be written: FILE is a file, not a directory",
        ),
        (["--out", "/sys/run"], "--out /sys/run cannot be written: cannot create a file in /sys"),
    ],
)
def test_an_unwritable_run_directory_is_refused(argv, message, files, capsys, monkeypatch):
    monkeypatch.setattr(train_cli.loop, "train_run", _let_through)
    with pytest.raises(SystemExit) as e:
        train_cli.main(substitute(argv, files))
    assert e.value.code == 2
    line = one_error_line(capsys, "train")
    want = message.replace("FILE", str(files["FILE"]))
    assert want in line, line


def test_robustness_doc_lists_the_config_keys_the_cli_allows():
    """docs/robustness.md quotes the "unknown key" lines; their allowed keys are the config
    dataclasses' fields, in order (a new field shows up in the doc or fails here)."""
    import dataclasses
    import pathlib
    import re

    doc = (pathlib.Path(__file__).parents[1] / "docs" / "robustness.md").read_text()
    quoted = re.findall(r"unknown key (train|ppo)\.\w+; allowed: ([\w, ]+?) \|", doc)
    assert {kind for kind, _ in quoted} == {"train", "ppo"}, quoted
    for kind, allowed in quoted:
        cls = TrainConfig if kind == "train" else PPOConfig
        assert allowed.split(", ") == [f.name for f in dataclasses.fields(cls)], kind
