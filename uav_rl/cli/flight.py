"""What evaluate, render and plot share: the fields that say which policy flies which episodes
and where the output goes (`FlightArgs`; `PolicyArgs` adds the baselines), declared and checked
once. The env and the policy a source flies are `uav_rl.runs.policies.source_env` and
`policy_source`."""

from __future__ import annotations

import dataclasses
import pathlib
import sys
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Annotated, Literal, TypeVar

import tyro

from uav_rl.cli.parsing import (
    WorldName,
    description,
    fail,
    flags_of,
    parse_or_exit,
    policy_switch,
    registry,
)
from uav_rl.cli.runs import check_output, check_run, default_output, missing_run, output_tags
from uav_rl.evaluation import EVAL_KEY
from uav_rl.validation import check, is_int

if TYPE_CHECKING:
    from uav_rl.runs.checkpoint import CorruptCheckpoint

Split = Literal["train", "test"]
"""Start/goal rectangles (`uav_rl.config.SPLITS`), or for sampled worlds training or held-out
worlds: the one type of every `--split`."""

A = TypeVar("A", bound="FlightArgs")


def run_arg(hint: str):
    """The positional RUN of a command, `hint` in place of tyro's "(default: None)"."""
    return tyro.conf.arg(metavar="RUN", help_behavior_hint=hint)


@dataclasses.dataclass(frozen=True)
class FlightArgs:
    """Which policy flies which test episodes, and where the output goes."""

    run_dir: Annotated[str | None, tyro.conf.Positional, run_arg("(required)")] = None
    """A run directory written by `python -m uav_rl.train`, or a shipped policy, pretrained:NAME
    (pretrained:fast, pretrained:general, pretrained:random)."""
    episodes: int = 100
    """Episodes to fly."""
    split: Split = "test"
    """Start/goal rectangles (or, for sampled worlds, training or held-out worlds)."""
    world: WorldName = None
    """World to fly: a family (paper, random, forest, city, dense, walls, maze, mix: each
    episode but the paper's drawn in its own world) or a world file (.json, .yaml, .xml;
    docs/worlds.md); default the run's own (the paper's for a baseline)."""
    stochastic: bool = False
    """Sampled actions (--stochastic, RLlib's default) instead of argmax ones (--deterministic,
    the default)."""
    seed_index: int | None = None
    """Which seed of the run flies (0 .. num_seeds - 1); default seed 0."""
    eval_key: int = EVAL_KEY
    """Episode i uses fold_in(key(eval_key), i): the default is the test set every run,
    `python -m uav_rl.evaluate`, `uav_rl.render` and `uav_rl.plot` fly."""
    out: pathlib.Path | None = None
    """Output file; default named by the flags given, in RUN (for a shipped policy or a
    baseline in the working directory), e.g. RUN/eval_world-forest_test_argmax_100.json or
    video_pretrained-fast_test_argmax_3.mp4."""

    def __post_init__(self):
        check(
            type(self).__name__,
            is_int(self.episodes) and 0 < self.episodes < 2**31,
            "episodes",
            "an int in [1, 2**31)",
            self.episodes,
        )

    @property
    def deterministic(self) -> bool:
        """Argmax actions (True, the default) or sampled ones (--stochastic)."""
        return not self.stochastic

    @property
    def trained(self) -> bool:
        """Whether a run's trained policy flies (not a baseline)."""
        return True

    @property
    def source(self) -> str | None:
        """What flies: RUN, or a baseline's name."""
        return self.run_dir


@dataclasses.dataclass(frozen=True)
class PolicyArgs(FlightArgs):
    """`FlightArgs` whose policy may be a baseline instead of a run's (render, plot): one seed
    of a run flies."""

    run_dir: Annotated[
        str | None, tyro.conf.Positional, run_arg("(required with --policy trained)")
    ] = None
    """A run directory written by `python -m uav_rl.train`, or a shipped policy, pretrained:NAME
    (pretrained:fast, pretrained:general, pretrained:random); one seed of it flies (--seed-index,
    default 0)."""
    policy: Literal["trained", "greedy", "oracle"] = "trained"
    """Which policy flies: the run's trained one (RUN), or a baseline (no run needed)."""

    @property
    def trained(self) -> bool:
        return self.policy == "trained"

    @property
    def source(self) -> str | None:
        return self.run_dir if self.trained else self.policy


def parse(prog: str, cls: type[A], argv: Sequence[str]) -> A:
    """`cls` (a `FlightArgs`) from the command line, `--deterministic` read as
    `--no-stochastic`; exits 2 with one line on a bad flag or value."""
    switched = policy_switch(argv)
    return parse_or_exit(
        prog,
        lambda: tyro.cli(
            cls, args=switched, prog=prog, description=description(cls), registry=registry()
        ),
        argv,
        [*flags_of(cls), "--deterministic", "--no-stochastic"],
    )


def check_flight(
    prog: str, args: FlightArgs, *, step: int | None = None
) -> tuple[pathlib.Path | None, int | None]:
    """The checks of parsed `args` that look at files: --out a file that can be written, RUN
    given where a trained policy flies, and a run with seed `seed_index` and checkpoint
    `step`. Exits 2 with one line. (run directory, checkpoint step: `step`, default the
    newest) of a trained policy, (None, None) for a baseline."""
    if args.out is not None:
        check_output(prog, args.out)
    if not args.trained:
        return None, None
    if args.run_dir is None:
        hint = (
            " with --policy trained (or --policy greedy|oracle)"
            if isinstance(args, PolicyArgs)
            else ""
        )
        fail(prog, f"RUN is required{hint}: {missing_run()}")
    run, _, step = check_run(prog, args.run_dir, seed_index=args.seed_index, step=step)
    return run, step


def default_out(args: FlightArgs, stem: str, ext: str, *, step: int | None = None):
    """The default output of `args` (`default_output` named by `output_tags`): the mode of a
    trained policy, the step where given."""
    tags = output_tags(
        world=args.world,
        split=args.split,
        deterministic=args.deterministic if args.trained else None,
        episodes=args.episodes,
        seed_index=args.seed_index,
        step=step,
        eval_key=args.eval_key,
    )
    return default_output(args.source, stem, ext, tags, run=args.trained)


def warn_skipped(prog: str) -> Callable[[CorruptCheckpoint, int], None]:
    """The `skipped` of a command that reads a run's newest checkpoint (evaluate, render, plot,
    export): one line on stderr, `PROG: warning: checkpoint N in DIR is corrupt: WHY; using
    checkpoint M instead`, for each corrupt checkpoint passed over. The user named the run, not
    a step, so the newest intact one is flown; a corrupt `--step N` is an error instead."""

    def warn(error: CorruptCheckpoint, instead: int) -> None:
        print(f"{prog}: warning: {error}; using checkpoint {instead} instead", file=sys.stderr)

    return warn
