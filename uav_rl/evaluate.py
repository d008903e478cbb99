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
    --step N                      checkpoint step; default the newest
    --out FILE.json               default RUN_DIR/eval_[WORLD_]SPLIT_MODE_N[_seedK][_stepN].json,
                                  e.g. RUN_DIR/eval_test_argmax_100.json; for a shipped policy
                                  (pretrained:NAME) eval_NAME_... in the working directory

The run's own eval.json (written by training) is never overwritten. A bad flag or run
directory exits 2 with one line.
"""

from __future__ import annotations

import dataclasses
import pathlib
import sys
from typing import Annotated

import tyro

from uav_rl import compile_cache, worlds
from uav_rl.config import SPLITS
from uav_rl.ppo import cli, runner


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
    seed_index: int | None = None
    """Evaluate this seed of the run only (0 .. num_seeds - 1); default every seed."""
    step: int | None = None
    """Checkpoint step to evaluate; default the newest."""
    eval_key: int = runner.EVAL_KEY
    """Episode i uses fold_in(key(eval_key), i); the default is the test set every run,
    `uav_rl.render` and `uav_rl.plot` fly."""
    out: pathlib.Path | None = None
    """Where to write the result (JSON); default RUN_DIR/eval_[WORLD_]SPLIT_MODE_EPISODES.json
    (with _seedK / _stepN where given); for a shipped policy eval_NAME_... in the working
    directory. Never the run's eval.json."""


PROG = "python -m uav_rl.evaluate"


def parse(argv: list[str]) -> Args:
    """Args from the command line, with `out` and `step` (default the newest) filled in; exits
    2 with one line on a bad flag or run directory."""
    argv = cli.policy_switch(argv)
    args = cli.parse_or_exit(
        PROG,
        lambda: tyro.cli(Args, args=argv, prog=PROG),
        argv,
        [*cli.flags_of(Args), "--stochastic"],
    )
    if args.world is not None and args.world not in worlds.FAMILIES:
        cli.fail(PROG, f"--world must be one of {tuple(worlds.FAMILIES)}; got {args.world!r}")
    if args.out is not None and args.out.is_dir():
        cli.fail(PROG, f"--out must be a file path; {args.out} is a directory")
    if not 0 < args.episodes < 2**31:
        cli.fail(PROG, f"--episodes must be an int in [1, 2**31); got {args.episodes}")
    if args.split not in SPLITS:
        cli.fail(PROG, f"--split must be one of {SPLITS}; got {args.split!r}")
    run, _, step = cli.check_run(PROG, args.run_dir, seed_index=args.seed_index, step=args.step)
    out = args.out
    if out is None:
        tags = cli.output_tags(
            world=args.world,
            split=args.split,
            deterministic=args.deterministic,
            episodes=args.episodes,
            seed_index=args.seed_index,
            step=args.step,
            eval_key=args.eval_key,
        )
        out = cli.default_output(args.run_dir, "eval", ".json", tags)
    if out.resolve() == (run / "eval.json").resolve():
        cli.fail(PROG, f"--out {out} is the evaluation training wrote; give another path")
    return dataclasses.replace(args, out=out, step=step)


def main(argv: list[str] | None = None) -> None:
    args = parse(sys.argv[1:] if argv is None else list(argv))
    compile_cache.enable()
    runner.evaluate_run(
        args.run_dir,
        episodes=args.episodes,
        split=args.split,
        deterministic=args.deterministic,
        world=args.world,
        seed_index=args.seed_index,
        step=args.step,
        eval_key=args.eval_key,
        out=args.out,
    )
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
