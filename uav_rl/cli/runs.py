"""Run directories and output files on the command line: strict reading of a run's
config.json, the checks of a run argument and of an output path (each failure one line, status
2), and the names of the default outputs of evaluate, render and plot."""

from __future__ import annotations

import errno
import os
import pathlib
import tempfile
from collections.abc import Sequence
from typing import Any

from uav_rl.cli.parsing import fail
from uav_rl.evaluation import EVAL_KEY
from uav_rl.runs import files


def read_config_or_exit(prog: str, path: str | pathlib.Path, what: str) -> files.RunConfig:
    """`runs.files.read_config(path)`, or exit 2 with one line `WHAT: the file's error`."""
    try:
        return files.read_config(path)
    except files.ConfigFileError as e:
        fail(prog, f"{what}: {e}")


def missing_run() -> str:
    """What a command's RUN argument may be, for the error of one not given."""
    from uav_rl.runs.policies import pretrained_names

    shipped = ", ".join(pretrained_names()) or "none installed"
    return (
        "a run directory written by python -m uav_rl.train, or a shipped policy "
        f"pretrained:NAME ({shipped})"
    )


def output_problem(path: pathlib.Path, *, directory: bool = False) -> str | None:
    """Why file `path` (a directory with `directory`) cannot be written, or None where it can:
    it is a directory (a file), an existing part of its parent path is a file, its nearest
    existing parent refuses a new file (tried with a temporary file, as the atomic writer
    makes one beside it: permission denied, a read-only file system, a system directory such
    as /proc). A parent still missing is made by the command where it makes directories (a
    run directory), else named."""
    if path.is_dir() != directory and path.exists():
        return "is a directory" if path.is_dir() else "is a file, not a directory"
    parent = path if directory else path.parent
    missing = None
    while not parent.exists():
        missing, parent = parent, parent.parent
    if not parent.is_dir():
        return f"{parent} is a file, not a directory"
    if missing is not None and not directory:
        return f"its directory {missing} does not exist"
    try:
        with tempfile.NamedTemporaryFile(dir=parent, prefix=".uav_rl-probe-"):
            pass
    except OSError as e:
        why = {
            errno.EACCES: "permission denied",
            errno.EPERM: "permission denied",
            errno.EROFS: "a read-only file system",
            errno.ENOENT: "it takes no new files",  # /proc
        }.get(e.errno, e.strerror or os.strerror(e.errno or 0))
        return f"cannot create a file in {parent} ({why})"
    return None


def check_output(prog: str, path: pathlib.Path, flag: str = "--out", *, directory=False) -> None:
    """Exits 2 with one line naming `flag`, `path` and why it cannot be written
    (`output_problem`); before any long work, so that none is lost."""
    problem = output_problem(pathlib.Path(path), directory=directory)
    if problem is not None:
        fail(prog, f"{flag} {path} cannot be written: {problem}")


def check_run(
    prog: str,
    run_dir: str,
    *,
    seed_index: int | None = None,
    step: int | None = None,
    name: str = "RUN",
) -> tuple[pathlib.Path, Any, int]:
    """(directory, TrainConfig, checkpoint step) of the argument `name` (`RUN`), a run
    directory or a shipped policy (`pretrained:NAME`); the step is `step`, default the newest.
    Exits 2 with one line where it is unknown, missing or not a run, its config.json unreadable,
    it has no finalized checkpoint, or it lacks seed `seed_index` or checkpoint `step`."""
    from uav_rl.runs import checkpoint
    from uav_rl.runs.policies import resolve_run

    try:
        run = resolve_run(run_dir)
    except ValueError as e:
        fail(prog, f"{name}: {e}")
    if not (run / "config.json").is_file():
        what = "has none" if run.is_dir() else "is a file" if run.exists() else "is missing"
        fail(prog, f"{name} must be a run directory with config.json; {run_dir} {what}")
    config = read_config_or_exit(prog, run / "config.json", name).train
    newest = checkpoint.latest_step(run / "checkpoints")
    if newest is None:
        fail(prog, f"{name} must hold a finalized checkpoint; {run_dir} has none")
    if seed_index is not None and not 0 <= seed_index < config.num_seeds:
        fail(
            prog,
            f"--seed-index must be in [0, {config.num_seeds}) (the run's seeds); got {seed_index}",
        )
    # a finalized step is a directory named by its number (an unfinished one has a suffix)
    if step is not None and not (run / "checkpoints" / str(step)).is_dir():
        steps = sorted(int(p.name) for p in (run / "checkpoints").iterdir() if p.name.isdigit())
        fail(prog, f"--step must be one of the run's checkpoints {steps}; got {step}")
    return run, config, newest if step is None else step


def world_tag(world: str) -> str:
    """A `--world` value as a file name takes it: a family's name, or a world file's stem
    (`worlds/office.yaml` -> `office`)."""
    from uav_rl import world_files

    return pathlib.Path(world).stem if world_files.is_world_path(world) else world


def output_tags(
    *,
    world: str | None,
    split: str,
    deterministic: bool | None,
    episodes: int,
    seed_index: int | None = None,
    step: int | None = None,
    eval_key: int | None = None,
) -> list[str]:
    """What names a default output: [world-WORLD,] SPLIT, argmax|sampled, EPISODES[, seedK]
    [, stepN][, keyK]; a flag not given (None) is left out, and so are the mode of a baseline
    (None) and the default `EVAL_KEY`. A world is tagged `world-` so that it never reads as a
    policy's name (`pretrained-random_world-forest_...`)."""
    mode = None if deterministic is None else "argmax" if deterministic else "sampled"
    eval_key = None if eval_key == EVAL_KEY else eval_key
    given = {"seed": seed_index, "step": step, "key": eval_key}
    tags = [
        None if world is None else f"world-{world_tag(world)}",
        split,
        mode,
        str(episodes),
        *(f"{k}{v}" for k, v in given.items() if v is not None),
    ]
    return [t for t in tags if t is not None]


def default_output(
    source: str, stem: str, ext: str, tags: Sequence[str], *, run: bool = True
) -> pathlib.Path:
    """The default output file of evaluate / render / plot: `SOURCE/STEM_TAGS.EXT` in the run
    directory `source`; for a shipped policy (`pretrained:NAME`) `STEM_pretrained-NAME_TAGS.EXT`
    and for a baseline (`run=False`, `source` its name) `STEM_NAME_TAGS.EXT`, both in the
    working directory, never in the installed package. E.g.
    `RUN/eval_world-forest_test_argmax_100.json`, `eval_pretrained-fast_test_argmax_100.json`,
    `video_greedy_test_3.mp4`."""
    from uav_rl.runs.policies import PRETRAINED

    if run and not source.startswith(PRETRAINED):
        return pathlib.Path(source) / f"{'_'.join([stem, *tags])}{ext}"
    name = source.replace(PRETRAINED, "pretrained-", 1) if run else source
    return pathlib.Path(f"{'_'.join([stem, name, *tags])}{ext}")
