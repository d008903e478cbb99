"""Run directories on the command line: strict reading of a run's config.json, the checks of a
run directory argument (each failure one line, status 2) and the names of the default outputs of
evaluate, render and plot."""

from __future__ import annotations

import pathlib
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


def check_run(
    prog: str,
    run_dir: str,
    *,
    seed_index: int | None = None,
    step: int | None = None,
    name: str = "RUN_DIR",
) -> tuple[pathlib.Path, Any, int]:
    """(directory, TrainConfig, checkpoint step) of the argument `name` (`RUN_DIR`), a run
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
    """What names a default output: [WORLD,] SPLIT, argmax|sampled, EPISODES[, seedK][, stepN]
    [, keyK]; a flag not given (None) is left out, and so are the mode of a baseline (None) and
    the default `EVAL_KEY`."""
    mode = None if deterministic is None else "argmax" if deterministic else "sampled"
    eval_key = None if eval_key == EVAL_KEY else eval_key
    given = {"seed": seed_index, "step": step, "key": eval_key}
    tags = [
        world,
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
    directory `source`; for a shipped policy (`pretrained:NAME`) or a baseline (`run=False`,
    `source` its name) `STEM_NAME_TAGS.EXT` in the working directory, never in the installed
    package. E.g. `RUN/eval_forest_test_argmax_100.json`, `eval_fast_test_argmax_100.json`."""
    from uav_rl.runs.policies import PRETRAINED

    if run and not source.startswith(PRETRAINED):
        return pathlib.Path(source) / f"{'_'.join([stem, *tags])}{ext}"
    return pathlib.Path(f"{'_'.join([stem, source.removeprefix(PRETRAINED), *tags])}{ext}")
