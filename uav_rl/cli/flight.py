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

from uav_rl.cli.parsing import WorldName, fail, flags_of, parse_or_exit, policy_switch
from uav_rl.cli.runs import check_run, default_output, output_tags
from uav_rl.evaluation import EVAL_KEY
from uav_rl.validation import check, is_int

if TYPE_CHECKING:
    from uav_rl.runs.checkpoint import CorruptCheckpoint

Split = Literal["train", "test"]
"""Start/goal rectangles (`uav_rl.config.SPLITS`), or for sampled worlds training or held-out
worlds."""

A = TypeVar("A", bound="FlightArgs")


@dataclasses.dataclass(frozen=True)
class FlightArgs:
    """Which policy flies which test episodes, and where the output goes."""

    run_dir: Annotated[str | None, tyro.conf.Positional, tyro.conf.arg(metavar="RUN_DIR")] = None
    """RUN_DIR: a run directory written by `python -m uav_rl.train`, or a shipped policy
    (`pretrained:fast`, `pretrained:random`)."""
    episodes: int = 100
    """Episodes to fly."""
    split: Split = "test"
    """Start/goal rectangles (or, for sampled worlds, training or held-out worlds)."""
    world: WorldName = None
    """World family to fly (paper, random, forest, city); default the run's own (the paper's
    for a baseline). Each episode is drawn in its own world."""
    deterministic: bool = True
    """Argmax actions (--deterministic) or sampled ones (--stochastic, RLlib's default)."""
    seed_index: int | None = None
    """Which seed of the run flies (0 .. num_seeds - 1); default every seed (evaluate) or seed
    0 (render, plot)."""
    eval_key: int = EVAL_KEY
    """Episode i uses fold_in(key(eval_key), i): the default is the test set every run,
    `python -m uav_rl.evaluate`, `uav_rl.render` and `uav_rl.plot` fly."""
    out: pathlib.Path | None = None
    """Output file; default named by the flags given, in RUN_DIR (for a shipped policy or a
    baseline in the working directory): e.g. RUN_DIR/eval_[WORLD_]SPLIT_MODE_EPISODES.json,
    video_..._keyK.mp4, trajectories_..._seedK.png."""

    def __post_init__(self):
        check(
            type(self).__name__,
            is_int(self.episodes) and 0 < self.episodes < 2**31,
            "episodes",
            "an int in [1, 2**31)",
            self.episodes,
        )

    @property
    def trained(self) -> bool:
        """Whether a run's trained policy flies (not a baseline)."""
        return True

    @property
    def source(self) -> str | None:
        """What flies: RUN_DIR, or a baseline's name."""
        return self.run_dir


@dataclasses.dataclass(frozen=True)
class PolicyArgs(FlightArgs):
    """`FlightArgs` whose policy may be a baseline instead of a run's (render, plot)."""

    policy: Literal["trained", "greedy", "oracle"] = "trained"
    """Which policy flies: the run's trained one (RUN_DIR), or a baseline (no run needed)."""

    @property
    def trained(self) -> bool:
        return self.policy == "trained"

    @property
    def source(self) -> str | None:
        return self.run_dir if self.trained else self.policy


def parse(prog: str, cls: type[A], argv: Sequence[str]) -> A:
    """`cls` (a `FlightArgs`) from the command line, `--stochastic` read as
    `--no-deterministic`; exits 2 with one line on a bad flag or value."""
    argv = policy_switch(argv)
    return parse_or_exit(
        prog,
        lambda: tyro.cli(cls, args=argv, prog=prog),
        argv,
        [*flags_of(cls), "--stochastic"],
    )


def check_flight(
    prog: str, args: FlightArgs, *, step: int | None = None
) -> tuple[pathlib.Path | None, int | None]:
    """The checks of parsed `args` that look at files: --out not a directory, RUN_DIR given
    where a trained policy flies, and a run with seed `seed_index` and checkpoint `step`. Exits
    2 with one line. (run directory, checkpoint step: `step`, default the newest) of a trained
    policy, (None, None) for a baseline."""
    if args.out is not None and args.out.is_dir():
        fail(prog, f"--out must be a file path; {args.out} is a directory")
    if not args.trained:
        return None, None
    if args.run_dir is None:
        hint = (
            " with --policy trained (or use greedy|oracle)"
            if isinstance(args, PolicyArgs)
            else ": a run directory of python -m uav_rl.train, or pretrained:NAME"
        )
        fail(prog, f"RUN_DIR is required{hint}")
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
