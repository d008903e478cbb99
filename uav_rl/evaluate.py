"""Evaluate a trained run: `python -m uav_rl.evaluate RUN [flags]`. Writes the outcome
rates with 95 % Wilson intervals and SPL (JSON) of a checkpoint's policy, on the env the run
trained on or on another world family; episode i's start, goal and world are the same for
every run (key fold_in(key(EVAL_KEY), i), as `uav_rl.render`'s default `--eval-key 0` and
`uav_rl.plot`). Test-split worlds are never drawn in training (`uav_rl/worlds.py`).

    --episodes N                  episodes (100)
    --split test|train            start/goal rectangles, or training / held-out worlds (test)
    --world FAMILY                a family of `worlds.FAMILIES` (paper, random, forest, city,
                                  dense, walls, maze, mix); default the run's own
    --deterministic|--stochastic  argmax actions (default) or sampled ones
    --seed-index K                evaluate seed K of the run only; default every seed (a shipped
                                  policy has 3)
    --step N                      checkpoint step; default the newest (a corrupt newest one is
                                  passed over for the one before, with a warning line)
    --out FILE.json               default RUN/eval_[world-WORLD_]SPLIT_MODE_N[_seedK][_stepN].json,
                                  e.g. RUN/eval_world-forest_test_argmax_100.json; for a shipped
                                  policy eval_pretrained-NAME_... in the working directory

RUN is a run directory written by `python -m uav_rl.train` or a shipped policy,
pretrained:NAME. The run's own eval.json (written by training) is never overwritten. A bad
flag, run or --out exits 2 with one line, before any episode is flown, and so does a corrupt
checkpoint (`--step N`'s, or every one).
"""

from __future__ import annotations

import dataclasses
import sys
from typing import Annotated

import tyro

from uav_rl import compile_cache
from uav_rl.cli import flight
from uav_rl.cli.parsing import fail
from uav_rl.cli.runs import check_output
from uav_rl.runs.checkpoint import CorruptCheckpoint
from uav_rl.runs.evaluate import evaluate_run


@dataclasses.dataclass(frozen=True)
class Args(flight.FlightArgs):
    """Evaluate a checkpoint of a trained run on test episodes: outcome rates with 95 %
    intervals and SPL, of every seed of the run (a shipped policy has 3) unless --seed-index
    picks one. Writes JSON (default into RUN)."""

    run_dir: Annotated[str | None, tyro.conf.Positional, flight.run_arg("(required)")] = None
    """A run directory written by `python -m uav_rl.train`, or a shipped policy, pretrained:NAME
    (pretrained:fast, pretrained:general, pretrained:random); every seed of it flies unless
    --seed-index picks one."""
    seed_index: int | None = None
    """Evaluate this seed of the run only (0 .. num_seeds - 1); default every seed, each
    summarised and their mean at the top."""
    step: int | None = None
    """Checkpoint step to evaluate; default the newest."""


PROG = "python -m uav_rl.evaluate"


def parse(argv: list[str]) -> Args:
    """Args from the command line, with `out` filled in (`step` stays None where not given:
    the newest intact checkpoint is read); exits 2 with one line on a bad flag or run
    directory."""
    args = flight.parse(PROG, Args, argv)
    run, _ = flight.check_flight(PROG, args, step=args.step)
    out = args.out
    if out is None:
        out = flight.default_out(args, "eval", ".json", step=args.step)
        check_output(PROG, out, "the default output")
    if out.resolve() == (run / "eval.json").resolve():
        fail(PROG, f"--out {out} is the evaluation training wrote; give another path")
    return dataclasses.replace(args, out=out)


def main(argv: list[str] | None = None) -> None:
    args = parse(sys.argv[1:] if argv is None else list(argv))
    compile_cache.enable()
    try:
        evaluate_run(
            args.run_dir,
            episodes=args.episodes,
            split=args.split,
            deterministic=args.deterministic,
            world=args.world,
            seed_index=args.seed_index,
            step=args.step,
            eval_key=args.eval_key,
            out=args.out,
            skipped=flight.warn_skipped(PROG),
        )
    except CorruptCheckpoint as e:
        fail(PROG, f"RUN: {e}")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
