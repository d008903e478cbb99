"""Evaluate a trained run: `python -m uav_rl.evaluate RUN_DIR [flags]`. Writes the outcome
rates with 95 % Wilson intervals and SPL (JSON) of a checkpoint's policy, on the env the run
trained on or on another world family; episode i's start, goal and world are the same for
every run (key fold_in(key(EVAL_KEY), i), as `uav_rl.render`'s default `--eval-key 0` and
`uav_rl.plot`). Test-split worlds are never drawn in training (`uav_rl/worlds.py`).

    --episodes N                  episodes (100)
    --split test|train            start/goal rectangles, or training / held-out worlds (test)
    --world FAMILY                paper, random, forest or city; default the run's own
    --deterministic|--stochastic  argmax actions (default) or sampled ones
    --seed-index K                evaluate seed K of the run only; default every seed
    --step N                      checkpoint step; default the newest (a corrupt newest one is
                                  passed over for the one before, with a warning line)
    --out FILE.json               default RUN_DIR/eval_[WORLD_]SPLIT_MODE_N[_seedK][_stepN].json,
                                  e.g. RUN_DIR/eval_test_argmax_100.json; for a shipped policy
                                  (pretrained:NAME) eval_NAME_... in the working directory

The run's own eval.json (written by training) is never overwritten. A bad flag or run
directory, or a corrupt checkpoint (`--step N`'s, or every one), exits 2 with one line.
"""

from __future__ import annotations

import dataclasses
import sys

from uav_rl import compile_cache
from uav_rl.cli import flight
from uav_rl.cli.parsing import fail
from uav_rl.runs.checkpoint import CorruptCheckpoint
from uav_rl.runs.evaluate import evaluate_run


@dataclasses.dataclass(frozen=True)
class Args(flight.FlightArgs):
    """Evaluate a checkpoint of a trained run: outcome rates, their 95 % intervals and SPL."""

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
        fail(PROG, f"RUN_DIR: {e}")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
