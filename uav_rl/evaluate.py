"""Evaluate a trained run: `python -m uav_rl.evaluate RUN_DIR [--episodes 100] [--split test]
[--world forest] [--deterministic | --stochastic] [--out FILE.json]`. Writes RUN_DIR/eval.json
(or --out: rates with 95 % Wilson intervals, SPL) for the newest checkpoint, on the env the run
trained on or on another world family; episode i's start, goal and world are the same for
every run. Test-split worlds are never drawn in training (`uav_rl/worlds.py`)."""

from __future__ import annotations

import dataclasses
import pathlib
import sys
from typing import Annotated

import tyro

from uav_rl import worlds
from uav_rl.config import SPLITS
from uav_rl.policy import PRETRAINED, resolve_run
from uav_rl.ppo import checkpoint, cli, runner


@dataclasses.dataclass(frozen=True)
class Args:
    run_dir: Annotated[str, tyro.conf.Positional]
    """A run directory written by `python -m uav_rl.train`, or a shipped policy
    (`pretrained:fast`, `pretrained:random`)."""
    episodes: int = 100
    """Test episodes."""
    split: str = "test"
    """Start/goal rectangles: test or train."""
    deterministic: bool = True
    """Argmax actions (--deterministic) or sampled ones (--stochastic, RLlib's default)."""
    world: str | None = None
    """World family to fly (paper, random, forest, city); default the run's own."""
    out: pathlib.Path | None = None
    """Where to write the result (JSON); default RUN_DIR/eval.json (for a shipped policy,
    eval_<name>.json in the working directory)."""


PROG = "python -m uav_rl.evaluate"


def parse(argv: list[str]) -> Args:
    """Args from the command line; exits 2 with one line on a bad flag."""
    argv = ["--no-deterministic" if a == "--stochastic" else a for a in argv]
    args = cli.parse_or_exit(
        PROG,
        lambda: tyro.cli(Args, args=argv, prog=PROG),
        argv,
        ["--episodes", "--split", "--world", "--out", "--deterministic", "--stochastic"],
    )
    if args.world is not None and args.world not in worlds.FAMILIES:
        cli.fail(PROG, f"--world must be one of {tuple(worlds.FAMILIES)}; got {args.world!r}")
    if args.out is not None and args.out.is_dir():
        cli.fail(PROG, f"--out must be a file path; {args.out} is a directory")
    if not 0 < args.episodes < 2**31:
        cli.fail(PROG, f"--episodes must be an int in [1, 2**31); got {args.episodes}")
    if args.split not in SPLITS:
        cli.fail(PROG, f"--split must be one of {SPLITS}; got {args.split!r}")
    try:
        run = resolve_run(args.run_dir)
    except ValueError as e:
        cli.fail(PROG, f"RUN_DIR: {e}")
    if not (run / "config.json").is_file():
        cli.fail(PROG, f"RUN_DIR must be a run directory with config.json; got {args.run_dir!r}")
    try:
        cli.read_config_file(run / "config.json")
    except cli.ConfigFileError as e:
        cli.fail(PROG, f"RUN_DIR: {e}")
    if checkpoint.latest_step(run / "checkpoints") is None:
        cli.fail(PROG, f"RUN_DIR must hold a finalized checkpoint; {args.run_dir} has none")
    return args


def main(argv: list[str] | None = None) -> None:
    args = parse(sys.argv[1:] if argv is None else list(argv))
    run = resolve_run(args.run_dir)
    if args.out is not None:
        out = args.out
    elif args.run_dir.startswith(PRETRAINED):  # never into the installed package
        out = pathlib.Path(f"eval_{args.run_dir[len(PRETRAINED) :]}.json")
    else:
        out = run / "eval.json"
    runner.evaluate_run(
        run,
        episodes=args.episodes,
        split=args.split,
        deterministic=args.deterministic,
        world=args.world,
        out=out,
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
