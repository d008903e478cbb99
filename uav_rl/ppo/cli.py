"""Shared by the command-line modules: tyro parsing whose errors are one line and status 2, the
flags of the config dataclasses, strict reading of a JSON config file (a run's config.json), the
checks of a run directory argument and the names of the default outputs of evaluate, render and
plot.
"""

from __future__ import annotations

import contextlib
import dataclasses
import difflib
import io
import json
import pathlib
import re
import sys
from collections.abc import Callable, Sequence
from typing import Any, NoReturn, TypeVar

from uav_rl import worlds

T = TypeVar("T")

from uav_rl.evaluation import EVAL_KEY  # noqa: E402  renovation: remove once callers move


def fail(prog: str, message: str) -> NoReturn:
    """Prints `prog: error: message` to stderr and exits with status 2 (argparse's)."""
    print(f"{prog}: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def flag(field: str) -> str:
    """The flag of a (possibly dotted) config field: `ppo.minibatch_size` -> `--minibatch-size`."""
    return "--" + field.split(".")[-1].replace("_", "-")


def config_flags() -> dict[str, str]:
    """{flag: dotted field} of every `TrainConfig` / `PPOConfig` field: `--lr` -> `ppo.lr`."""
    from uav_rl.ppo.config import PPOConfig, TrainConfig

    out = {flag(f.name): f.name for f in dataclasses.fields(TrainConfig) if f.name != "ppo"}
    out.update({flag(f.name): f"ppo.{f.name}" for f in dataclasses.fields(PPOConfig)})
    return out


def given(argv: Sequence[str], name: str) -> bool:
    """Whether `argv` sets flag `name` (`--x v`, `--x=v`, or `--no-x` for a bool)."""
    neg = "--no-" + name[2:]
    return any(a in (name, neg) or a.startswith(name + "=") for a in argv)


def one_line(text: str, argv: Sequence[str] = (), flags: Sequence[str] = ()) -> str:
    """tyro's boxed error as one line: the box's first section, frame characters removed, a
    config field's name replaced by its flag, a parse error turned into what the flag takes; an
    unknown flag gets the nearest of `flags`, a stray value the flag before it in `argv`."""
    sections: list[list[str]] = [[]]
    boxed = text.lstrip().startswith("╭")  # rich's box; without a terminal it may draw ASCII
    for raw in text.splitlines():
        raw = raw.strip()
        if raw.startswith(("╭", "╰")):  # the box's title and bottom edges
            continue
        if set(raw) <= set("│─- "):
            if sections[-1]:
                sections.append([])  # a rule: the title, message and help text are apart
            continue
        sections[-1].append(raw.strip("│ "))
    sections = [sec for sec in sections if sec]
    first = 0 if boxed or len(sections) < 2 else 1  # ASCII: the title is a section of its own
    msg = " ".join(sections[first]) if sections else "bad arguments (see --help)"
    msg = re.sub(
        r"(?:Error parsing config[a-z_.]*: )?(?:TrainConfig|PPOConfig)\.([a-z_.]+)",
        lambda m: flag(m.group(1)),
        msg,
    )
    for pattern, takes in _PARSE_ERRORS:
        m = re.fullmatch(r"Error parsing (--[a-z0-9-]+): " + pattern, msg)
        if m:
            return f"{m.group(1)} must be {takes}; got {m.group(2)}"
    m = re.fullmatch(r"Missing value for argument '(--[a-z0-9-]+)'\. Expected .*", msg)
    if m:
        return f"{m.group(1)} needs a value"
    m = re.fullmatch(r"invalid choice (.*) for argument '(--[a-z0-9-]+)'\. Expected (.*?)\.?", msg)
    if m:
        return f"{m.group(2)} must be {m.group(3)}; got {m.group(1)}"
    m = re.fullmatch(r"Unrecognized options: (.*)", msg)
    if m:
        return _unrecognized(m.group(1).split(", ")[0], list(argv), list(flags)) or msg
    return msg


_PARSE_ERRORS = (
    (r"invalid literal for int\(\) with base 10: (.*)", "an int"),
    (r"could not convert string to float: (.*)", "a number"),
    (r"no type matching \{None\}\|INT could be instantiated from \[(.*)\]\.?", "None or an int"),
    (
        r"no type matching \{None\}\|FLOAT could be instantiated from \[(.*)\]\.?",
        "None or a number",
    ),
    (r"Could not find valid parse for arguments: \[(.*)\]", "one or more ints"),
)


def _unrecognized(token: str, argv: list[str], flags: list[str]) -> str | None:
    if token.startswith("--"):
        near = difflib.get_close_matches(token.split("=")[0], flags, n=1)
        hint = f"did you mean {near[0]}?" if near else "see --help for the flags"
        return f"unknown flag {token} ({hint})"
    if token in argv:
        before = argv[argv.index(token) - 1] if argv.index(token) > 0 else ""
        if before.startswith("--"):
            return (
                f"{before} takes no value here ({before} or --no-{before[2:].removeprefix('no-')}"
                f" for a switch); got {token!r}"
            )
    return f"unexpected argument {token!r} (flags are --name value; see --help)"


def parse_or_exit(
    prog: str, parse: Callable[[], T], argv: Sequence[str] = (), flags: Sequence[str] = ()
) -> T:
    """`parse()` (a tyro.cli call) with its error box turned into one line and status 2; `argv`
    and `flags` (the known ones) sharpen the message of an unknown flag or a stray value."""
    from uav_rl.ppo.config import ConfigError

    stderr = io.StringIO()
    try:
        with contextlib.redirect_stderr(stderr):
            return parse()
    except ConfigError as e:
        fail(prog, f"{flag(e.field)} must be {e.allowed}; got {e.value!r}")
    except SystemExit as e:
        if e.code in (0, None):
            raise
        fail(prog, one_line(stderr.getvalue(), argv, flags))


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


def flags_of(cls: type) -> list[str]:
    """The flags of an argument dataclass's fields (`seed_index` -> `--seed-index`), for the
    "did you mean" of an unknown flag."""
    return [flag(f.name) for f in dataclasses.fields(cls)]


def policy_switch(argv: Sequence[str]) -> list[str]:
    """`argv` with `--stochastic` spelled as tyro's `--no-deterministic`: evaluate, render and
    plot share the switch `--deterministic` (argmax, the default) / `--stochastic` (sampled)."""
    return ["--no-deterministic" if a == "--stochastic" else a for a in argv]


def check_flown(prog: str, args: Any) -> bool:
    """The checks `render` and `plot` share on their `--world`, `--policy` / RUN_DIR and
    `--out`; exits 2 with one line. Whether the trained policy (not a baseline) flies."""
    if args.world is not None and args.world not in worlds.FAMILIES:
        fail(prog, f"--world must be one of {tuple(worlds.FAMILIES)}; got {args.world!r}")
    trained = args.policy == "trained"
    if trained:
        if args.run_dir is None:
            fail(prog, "RUN_DIR is required with --policy trained (or use greedy|oracle)")
        check_run(prog, args.run_dir, seed_index=args.seed_index)
    if args.out is not None and args.out.is_dir():
        fail(prog, f"--out must be a file path; {args.out} is a directory")
    return trained


def check_run(
    prog: str, run_dir: str, *, seed_index: int | None = None, step: int | None = None
) -> tuple[pathlib.Path, Any, int]:
    """(directory, TrainConfig, checkpoint step) of RUN_DIR, a run directory or a shipped
    policy (`pretrained:NAME`); the step is `step`, default the newest. Exits 2 with one line
    where RUN_DIR is unknown, missing or not a run, its config.json unreadable, it has no
    finalized checkpoint, or it lacks seed `seed_index` or checkpoint `step`."""
    from uav_rl.policy import resolve_run
    from uav_rl.ppo import checkpoint

    try:
        run = resolve_run(run_dir)
    except ValueError as e:
        fail(prog, f"RUN_DIR: {e}")
    if not (run / "config.json").is_file():
        fail(prog, f"RUN_DIR must be a run directory with config.json; got {run_dir!r}")
    try:
        config, _ = read_config_file(run / "config.json")
    except ConfigFileError as e:
        fail(prog, f"RUN_DIR: {e}")
    newest = checkpoint.latest_step(run / "checkpoints")
    if newest is None:
        fail(prog, f"RUN_DIR must hold a finalized checkpoint; {run_dir} has none")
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


def flown_output(args: Any, trained: bool, stem: str, ext: str) -> pathlib.Path:
    """The default output of `render` / `plot` (args with world, split, deterministic,
    episodes, seed_index, eval_key, run_dir and policy) for a trained policy or a baseline."""
    tags = output_tags(
        world=args.world,
        split=args.split,
        deterministic=args.deterministic if trained else None,
        episodes=args.episodes,
        seed_index=args.seed_index,
        eval_key=args.eval_key,
    )
    source = args.run_dir if trained else args.policy
    return default_output(source, stem, ext, tags, run=trained)


def default_output(source: str, stem: str, ext: str, tags: Sequence[str], *, run: bool = True):
    """The default output file of evaluate / render / plot: `SOURCE/STEM_TAGS.EXT` in the run
    directory `source`; for a shipped policy (`pretrained:NAME`) or a baseline (`run=False`,
    `source` its name) `STEM_NAME_TAGS.EXT` in the working directory, never in the installed
    package. E.g. `RUN/eval_forest_test_argmax_100.json`, `eval_fast_test_argmax_100.json`."""
    from uav_rl.policy import PRETRAINED

    if run and not source.startswith(PRETRAINED):
        return pathlib.Path(source) / f"{'_'.join([stem, *tags])}{ext}"
    return pathlib.Path(f"{'_'.join([stem, source.removeprefix(PRETRAINED), *tags])}{ext}")
