"""Evaluate a trained run: `python -m uav_rl.evaluate RUN_DIR [--episodes 100] [--split test]
[--deterministic | --stochastic]`. Writes RUN_DIR/eval.json (rates with 95 % Wilson intervals,
SPL) for the newest checkpoint; episode i's start and goal are the same for every run."""

from __future__ import annotations

import dataclasses
import pathlib
import sys
from typing import Annotated

import tyro

from uav_rl.config import SPLITS
from uav_rl.ppo import checkpoint, cli, runner


@dataclasses.dataclass(frozen=True)
class Args:
    run_dir: Annotated[pathlib.Path, tyro.conf.Positional]
    """A run directory written by `python -m uav_rl.train`."""
    episodes: int = 100
    """Test episodes."""
    split: str = "test"
    """Start/goal rectangles: test or train."""
    deterministic: bool = True
    """Argmax actions (--deterministic) or sampled ones (--stochastic, RLlib's default)."""


PROG = "python -m uav_rl.evaluate"


def parse(argv: list[str]) -> Args:
    """Args from the command line; exits 2 with one line on a bad flag."""
    argv = ["--no-deterministic" if a == "--stochastic" else a for a in argv]
    args = cli.parse_or_exit(
        PROG,
        lambda: tyro.cli(Args, args=argv, prog=PROG),
        argv,
        ["--episodes", "--split", "--deterministic", "--stochastic"],
    )
    if not 0 < args.episodes < 2**31:
        cli.fail(PROG, f"--episodes must be an int in [1, 2**31); got {args.episodes}")
    if args.split not in SPLITS:
        cli.fail(PROG, f"--split must be one of {SPLITS}; got {args.split!r}")
    if not (args.run_dir / "config.json").is_file():
        cli.fail(
            PROG, f"RUN_DIR must be a run directory with config.json; got {str(args.run_dir)!r}"
        )
    try:
        cli.read_config_file(args.run_dir / "config.json")
    except cli.ConfigFileError as e:
        cli.fail(PROG, f"RUN_DIR: {e}")
    if checkpoint.latest_step(args.run_dir / "checkpoints") is None:
        cli.fail(PROG, f"RUN_DIR must hold a finalized checkpoint; {args.run_dir} has none")
    return args


def main(argv: list[str] | None = None) -> None:
    args = parse(sys.argv[1:] if argv is None else list(argv))
    runner.evaluate_run(
        args.run_dir, episodes=args.episodes, split=args.split, deterministic=args.deterministic
    )
    print(f"wrote {args.run_dir / 'eval.json'}")


if __name__ == "__main__":
    main()
