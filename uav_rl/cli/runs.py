"""Run directories on the command line: strict reading of a run's config.json, the checks of a
run directory argument (each failure one line, status 2) and the names of the default outputs of
evaluate, render and plot."""

from __future__ import annotations

import dataclasses
import json
import pathlib
from collections.abc import Sequence
from typing import Any

from uav_rl.cli.parsing import fail
from uav_rl.evaluation import EVAL_KEY


class ConfigFileError(ValueError):
    """A config file that cannot be used; the message names the file and the key."""


def read_config_file(path: str | pathlib.Path) -> tuple[Any, dict[str, Any]]:
    """(TrainConfig, the file's JSON) of a run's config.json (the config under "train") or of a
    bare `TrainConfig.to_dict()` JSON; fields left out take their defaults. ConfigFileError for
    a file that is missing, not complete JSON, not an object, or has an unknown key or a bad
    value, naming the key and what it allows."""
    from uav_rl.ppo.config import ConfigError, PPOConfig, TrainConfig

    path = pathlib.Path(path)
    if not path.is_file():
        raise ConfigFileError(f"{path} is missing")
    try:
        record = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ConfigFileError(f"{path} is not complete JSON (unfinished or corrupt): {e}") from e
    if not isinstance(record, dict):
        raise ConfigFileError(f"{path} must hold a JSON object; got {type(record).__name__}")
    train, where = (record["train"], "train.") if "train" in record else (record, "")
    ppo = train.get("ppo", {}) if isinstance(train, dict) else None
    for d, cls, prefix in ((train, TrainConfig, where), (ppo, PPOConfig, f"{where}ppo.")):
        if not isinstance(d, dict):
            raise ConfigFileError(f"{path}: {prefix.rstrip('.')} must be a JSON object")
        names = [f.name for f in dataclasses.fields(cls)]
        for key in d:
            if key not in names:
                raise ConfigFileError(
                    f"{path}: unknown key {prefix}{key}; allowed: {', '.join(names)}"
                )
    ppo = dict(ppo)
    if isinstance(ppo.get("hidden_sizes"), list):
        ppo["hidden_sizes"] = tuple(ppo["hidden_sizes"])
    try:
        config = TrainConfig(**{**train, "ppo": PPOConfig(**ppo)})
    except ConfigError as e:
        inner = f"{where}ppo." if str(e).startswith("PPOConfig.") else where
        raise ConfigFileError(
            f"{path}: {inner}{e.field} must be {e.allowed}; got {e.value!r}"
        ) from e
    return config, record


def read_config_or_exit(prog: str, path: str | pathlib.Path, what: str):
    """`read_config_file(path)`, or exit 2 with one line `WHAT: the file's error`."""
    try:
        return read_config_file(path)
    except ConfigFileError as e:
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
    from uav_rl.policy import resolve_run
    from uav_rl.ppo import checkpoint

    try:
        run = resolve_run(run_dir)
    except ValueError as e:
        fail(prog, f"{name}: {e}")
    if not (run / "config.json").is_file():
        what = "has none" if run.is_dir() else "is a file" if run.exists() else "is missing"
        fail(prog, f"{name} must be a run directory with config.json; {run_dir} {what}")
    config, _ = read_config_or_exit(prog, run / "config.json", name)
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
    from uav_rl.policy import PRETRAINED

    if run and not source.startswith(PRETRAINED):
        return pathlib.Path(source) / f"{'_'.join([stem, *tags])}{ext}"
    return pathlib.Path(f"{'_'.join([stem, source.removeprefix(PRETRAINED), *tags])}{ext}")
