"""The arena from above (the paper's Fig. 2) with test trajectories drawn over it.

    python -m uav_rl.plot RUN                                     # a trained policy, into RUN
    python -m uav_rl.plot --policy oracle --out oracle.png        # a baseline, no run needed

    --episodes N                  episodes drawn (the paper's 100)
    --split test|train            start/goal rectangles, or training / held-out worlds (test)
    --world FAMILY                paper, random, forest, city, dense, walls, maze or mix;
                                  default the run's own (in sampled worlds the first 9
                                  episodes, each over its world)
    --deterministic|--stochastic  argmax actions (default) or sampled ones
    --seed-index K                which seed of the run flies; default 0 (one seed, where
                                  `python -m uav_rl.evaluate` flies every seed)
    --out FILE                    PNG (or any format matplotlib writes); default
                                  RUN/trajectories_[world-WORLD_]SPLIT_MODE_N[_seedK].png; for a
                                  shipped policy trajectories_pretrained-NAME_..., for a
                                  baseline trajectories_NAME_..., in the working directory

Training rectangles are red, test rectangles blue; trajectories are green (goal), red
(collision) or orange (timeout). Episode i has the start, goal and world of `python -m
uav_rl.evaluate`'s episode i (and `uav_rl.render`'s with its default --eval-key 0). A bad flag,
run or --out exits 2 with one line before any episode is flown, and so does a run whose every
checkpoint is corrupt (a corrupt newest one is passed over for the one before, with a warning
line).
"""

from __future__ import annotations

import dataclasses
import sys

from uav_rl.cli import flight
from uav_rl.cli.parsing import fail
from uav_rl.cli.runs import check_output

PROG = "python -m uav_rl.plot"


@dataclasses.dataclass(frozen=True)
class PlotArgs(flight.PolicyArgs):
    """Draw test trajectories of a policy (one seed of a run: --seed-index, default 0) over the
    arena, as an image (in sampled worlds the first 9 episodes, each over its world)."""


def parse(argv: list[str]) -> PlotArgs:
    """PlotArgs from the command line, with `out` filled in; exits 2 with one line on a bad
    flag or run directory."""
    args = flight.parse(PROG, PlotArgs, argv)
    flight.check_flight(PROG, args)
    if args.out is not None:
        formats = image_formats()
        if args.out.suffix.lower().lstrip(".") not in formats:
            fail(
                PROG,
                f"--out must end in an image format matplotlib writes ({', '.join(formats)}); "
                f"got {str(args.out)!r}",
            )
        return args
    out = flight.default_out(args, "trajectories", ".png")
    check_output(PROG, out, "the default output")
    return dataclasses.replace(args, out=out)


def image_formats() -> list[str]:
    """The file suffixes matplotlib writes (png, pdf, svg, ...)."""
    from matplotlib.backend_bases import FigureCanvasBase

    return sorted(FigureCanvasBase.get_supported_filetypes())


def main(argv: list[str] | None = None) -> None:
    args = parse(sys.argv[1:] if argv is None else list(argv))
    from uav_rl import plotting
    from uav_rl.runs.checkpoint import CorruptCheckpoint

    try:
        _, eps = plotting.trajectories_figure(
            args.source,
            args.out,
            episodes=args.episodes,
            split=args.split,
            seed_index=args.seed_index or 0,
            deterministic=args.deterministic,
            world=args.world,
            eval_key=args.eval_key,
            skipped=flight.warn_skipped(PROG),
        )
    except CorruptCheckpoint as e:
        fail(PROG, f"RUN: {e}")
    goals = int(eps["goal_reached"].sum())
    print(f"{goals}/{args.episodes} goals; wrote {args.out}")


if __name__ == "__main__":
    main()
