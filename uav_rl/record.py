"""Evaluation flights as a ROS 2 bag (MCAP) for Foxglove, RViz and `ros2 bag`.

    python -m uav_rl.record pretrained:fast --out flights.mcap
    python -m uav_rl.record oracle --world examples/worlds/slalom.json --episodes 3 --out f.mcap

POLICY is a run directory, a shipped policy (`pretrained:NAME`) or a baseline (greedy, oracle).
`--world` is a family of `worlds.FAMILIES` or a world file (`uav_rl.world_files`);
default the run's own (the paper's for a baseline). Episode i is episode i of `python -m
uav_rl.evaluate` with the same `--eval-key`. The topics are `uav_rl.bags.TOPICS` (/uav/depth,
/uav/odom, /uav/cmd_vel, /uav/goal, /uav/obstacles; `uav_rl/bags.py` documents each). Needs
the `ros2` extra (`pip install 'uav_rl[ros2]'`). A bad flag, policy or world exits 2 with one line.
"""

from __future__ import annotations

import dataclasses
import pathlib
import sys
from typing import Annotated, Literal

import tyro

from uav_rl.cli import flight
from uav_rl.cli.parsing import fail, flags_of, parse_or_exit
from uav_rl.evaluation import EVAL_KEY
from uav_rl.validation import check, is_int

PROG = "python -m uav_rl.record"


@dataclasses.dataclass(frozen=True)
class RecordArgs:
    """Fly evaluation episodes of a policy and write them as a ROS 2 bag (MCAP)."""

    policy: Annotated[str, tyro.conf.Positional, tyro.conf.arg(metavar="POLICY")]
    """A run directory, pretrained:NAME, or a baseline: greedy, oracle."""
    out: pathlib.Path
    """The MCAP file to write (.mcap)."""
    world: str | None = None
    """A world family (`worlds.FAMILIES`) or a world file; default the run's own."""
    episodes: int = 1
    """Episodes to fly, one after another in the bag."""
    split: Literal["train", "test"] = "test"
    """Start/goal rectangles (or, for sampled worlds, training or held-out worlds)."""
    eval_key: int = EVAL_KEY
    """Episode i uses fold_in(key(eval_key), i), as `python -m uav_rl.evaluate`."""
    seed_index: int = 0
    """Which seed of the run flies."""
    deterministic: bool = True
    """Argmax actions (--deterministic) or sampled ones (--no-deterministic)."""

    def __post_init__(self):
        check(
            "RecordArgs",
            is_int(self.episodes) and 0 < self.episodes <= 10_000,
            "episodes",
            "an int in [1, 10000]",
            self.episodes,
        )


def parse(argv: list[str]) -> RecordArgs:
    """RecordArgs from the command line; exits 2 with one line on a bad flag."""
    args = parse_or_exit(
        PROG, lambda: tyro.cli(RecordArgs, args=argv, prog=PROG), argv, flags_of(RecordArgs)
    )
    if args.out.suffix.lower() != ".mcap":
        fail(PROG, f"--out must be an .mcap file; got {str(args.out)!r}")
    if args.out.is_dir():
        fail(PROG, f"--out must be a file path; {args.out} is a directory")
    return args


def run(args: RecordArgs) -> dict[str, int]:
    """Flies the episodes of parsed `args` and writes the bag; returns the messages per topic."""
    import jax
    import jax.numpy as jp
    import numpy as np

    from uav_rl import bags, evaluation, extras, world_files
    from uav_rl.runs import policies
    from uav_rl.validation import ConfigError

    try:
        extras.require("ros2", "writing MCAP", "mcap", "mcap_ros2.writer")
    except extras.MissingExtra as e:
        fail(PROG, str(e))
    try:
        env = policies.source_env(args.policy, split=args.split, world=args.world)
        source = policies.policy_source(
            args.policy,
            env,
            deterministic=args.deterministic,
            seed_index=args.seed_index,
            skipped=flight.warn_skipped(PROG),
        )
    except (ConfigError, world_files.WorldFileError) as e:
        fail(PROG, f"--world: {e}")
    except ValueError as e:
        fail(PROG, f"POLICY: {e}")
    eps = evaluation.run_episodes(
        env,
        source.act,
        jax.random.key(args.eval_key),
        args.episodes,
        record_trajectory=True,
        record_depth=True,
        record_actions=True,
        **source.episode_kwargs,
    )
    counts = bags.write_flights(
        args.out,
        eps,
        env.worlds.layouts(eps["world_id"]),
        control_dt_s=env.config.control_dt_s,
        max_range_m=env.config.max_range_m,
        commands=np.stack(
            jax.device_get(jax.vmap(env.decode_action)(jp.arange(env.num_actions))), -1
        ),
    )
    for i in range(args.episodes):
        print(f"episode {i}: {evaluation.outcome_name(eps, i)} after {int(eps['length'][i])} steps")
    print(f"wrote {args.out} ({sum(counts.values())} messages)")
    return counts


def main(argv: list[str] | None = None) -> None:
    run(parse(sys.argv[1:] if argv is None else list(argv)))


if __name__ == "__main__":
    main()
