"""The arena from above (the paper's Fig. 2) with test trajectories drawn over it.

    python -m uav_rl.plot RUN_DIR --out trajectories.png          # a trained policy
    python -m uav_rl.plot --policy oracle --out oracle.png        # a baseline, no run needed

Training rectangles are red, test rectangles blue; trajectories are green (goal), red
(collision) or orange (timeout). Episode i has the start and goal of `python -m uav_rl.evaluate`'s
episode i.
"""

from __future__ import annotations

import dataclasses
import pathlib
import sys
from typing import Literal

import tyro

from uav_rl import worlds
from uav_rl.policy import resolve_run
from uav_rl.ppo import cli

PROG = "python -m uav_rl.plot"


@dataclasses.dataclass(frozen=True)
class PlotArgs:
    """Draw test trajectories of a policy over the arena."""

    run_dir: tyro.conf.Positional[str | None] = None
    """RUN_DIR: a training run directory or a shipped policy (`pretrained:fast`,
    `pretrained:random`); omit with --policy greedy/oracle."""
    out: pathlib.Path = pathlib.Path("trajectories.png")
    """Output image (PNG, or any format matplotlib writes)."""
    policy: Literal["trained", "greedy", "oracle"] = "trained"
    """Which policy flies: the run's trained one, or a baseline."""
    episodes: int = 100
    """Episodes drawn (the paper's 100)."""
    split: Literal["train", "test"] = "test"
    """Start/goal rectangles."""
    seed_index: int = 0
    """Which seed of a multi-seed run (0 .. num_seeds - 1)."""
    deterministic: bool = True
    """Argmax actions, or sampled ones (--no-deterministic)."""
    world: str | None = None
    """World family to fly (paper, random, forest, city); default the run's own (the paper's
    for a baseline). In sampled worlds the first 9 episodes are drawn, each over its world."""


def parse(argv: list[str]) -> PlotArgs:
    args = cli.parse_or_exit(PROG, lambda: tyro.cli(PlotArgs, args=argv, prog=PROG))
    if args.episodes < 1:
        cli.fail(PROG, f"--episodes must be an int > 0; got {args.episodes}")
    if args.world is not None and args.world not in worlds.FAMILIES:
        cli.fail(PROG, f"--world must be one of {tuple(worlds.FAMILIES)}; got {args.world!r}")
    if args.seed_index < 0:
        cli.fail(PROG, f"--seed-index must be an int >= 0; got {args.seed_index}")
    if args.policy == "trained":
        if args.run_dir is None:
            cli.fail(PROG, "RUN_DIR is required with --policy trained (or use greedy|oracle)")
        try:
            run = resolve_run(args.run_dir)
        except ValueError as e:
            cli.fail(PROG, f"RUN_DIR: {e}")
        if not (run / "config.json").exists():
            cli.fail(PROG, f"RUN_DIR must be a run directory with config.json; got {args.run_dir}")
    return args


def main(argv: list[str] | None = None) -> None:
    args = parse(sys.argv[1:] if argv is None else list(argv))
    from uav_rl import plotting

    policy = args.run_dir if args.policy == "trained" else args.policy
    try:
        _, eps = plotting.trajectories_figure(
            policy,
            args.out,
            episodes=args.episodes,
            split=args.split,
            seed_index=args.seed_index,
            deterministic=args.deterministic,
            world=args.world,
        )
    except ValueError as e:  # e.g. a seed index past the run's seeds
        cli.fail(PROG, str(e))
    goals = int(eps["goal_reached"].sum())
    print(f"{goals}/{args.episodes} goals; wrote {args.out}")


if __name__ == "__main__":
    main()
