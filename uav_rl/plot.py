"""The arena from above (the paper's Fig. 2) with test trajectories drawn over it.

    python -m uav_rl.plot RUN_DIR                                 # a trained policy, into RUN_DIR
    python -m uav_rl.plot --policy oracle --out oracle.png        # a baseline, no run needed

    --episodes N                  episodes drawn (the paper's 100)
    --split test|train            start/goal rectangles, or training / held-out worlds (test)
    --world FAMILY                paper, random, forest or city; default the run's own (in
                                  sampled worlds the first 9 episodes, each over its world)
    --deterministic|--stochastic  argmax actions (default) or sampled ones
    --seed-index K                which seed of the run flies; default 0
    --out FILE                    PNG (or any format matplotlib writes); default
                                  RUN_DIR/trajectories_[WORLD_]SPLIT_MODE_N[_seedK].png; for a
                                  shipped policy (pretrained:NAME) or a baseline
                                  trajectories_NAME_... in the working directory

Training rectangles are red, test rectangles blue; trajectories are green (goal), red
(collision) or orange (timeout). Episode i has the start, goal and world of `python -m
uav_rl.evaluate`'s episode i (and `uav_rl.render`'s with its default --eval-key 0). A bad flag or
run directory exits 2 with one line.
"""

from __future__ import annotations

import dataclasses
import pathlib
import sys
from typing import Literal

import tyro

from uav_rl.ppo import cli

PROG = "python -m uav_rl.plot"


@dataclasses.dataclass(frozen=True)
class PlotArgs:
    """Draw test trajectories of a policy over the arena."""

    run_dir: tyro.conf.Positional[str | None] = None
    """RUN_DIR: a training run directory or a shipped policy (`pretrained:fast`,
    `pretrained:random`); omit with --policy greedy/oracle."""
    out: pathlib.Path | None = None
    """Output image (PNG, or any format matplotlib writes); default
    RUN_DIR/trajectories_[WORLD_]SPLIT_MODE_EPISODES.png (with _seedK where given), for a
    shipped policy or a baseline trajectories_NAME_... in the working directory."""
    policy: Literal["trained", "greedy", "oracle"] = "trained"
    """Which policy flies: the run's trained one, or a baseline."""
    episodes: int = 100
    """Episodes drawn (the paper's 100)."""
    split: Literal["train", "test"] = "test"
    """Start/goal rectangles."""
    world: str | None = None
    """World family to fly (paper, random, forest, city); default the run's own (the paper's
    for a baseline). In sampled worlds the first 9 episodes are drawn, each over its world."""
    deterministic: bool = True
    """Argmax actions (--deterministic) or sampled ones (--stochastic)."""
    seed_index: int | None = None
    """Which seed of the run flies (0 .. num_seeds - 1); default 0."""
    eval_key: int = cli.EVAL_KEY
    """Episode i uses fold_in(key(eval_key), i): the default is `python -m uav_rl.evaluate`'s
    test set; another key draws other episodes."""


def parse(argv: list[str]) -> PlotArgs:
    """PlotArgs from the command line, with `out` filled in; exits 2 with one line on a bad
    flag or run directory."""
    argv = cli.policy_switch(argv)
    args = cli.parse_or_exit(
        PROG,
        lambda: tyro.cli(PlotArgs, args=argv, prog=PROG),
        argv,
        [*cli.flags_of(PlotArgs), "--stochastic"],
    )
    if args.episodes < 1:
        cli.fail(PROG, f"--episodes must be an int > 0; got {args.episodes}")
    trained = cli.check_flown(PROG, args)
    if args.out is not None:
        return args
    return dataclasses.replace(args, out=cli.flown_output(args, trained, "trajectories", ".png"))


def main(argv: list[str] | None = None) -> None:
    args = parse(sys.argv[1:] if argv is None else list(argv))
    from uav_rl import plotting

    policy = args.run_dir if args.policy == "trained" else args.policy
    _, eps = plotting.trajectories_figure(
        policy,
        args.out,
        episodes=args.episodes,
        split=args.split,
        seed_index=args.seed_index or 0,
        deterministic=args.deterministic,
        world=args.world,
        eval_key=args.eval_key,
    )
    goals = int(eps["goal_reached"].sum())
    print(f"{goals}/{args.episodes} goals; wrote {args.out}")


if __name__ == "__main__":
    main()
