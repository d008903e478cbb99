"""Ship a trained run as a policy of the package: `uav_rl/pretrained/NAME/`, loadable anywhere
as `pretrained:NAME` (`uav_rl.load_policy`, `python -m uav_rl.evaluate pretrained:NAME`).

    python experiments/ship_pretrained.py runs/generalize/random random \\
        --figures experiments/results/generalize_nvidia_h100.json --policy random

Copies the run's config.json, metrics.jsonl and its newest checkpoint's params (no optimiser
state: a shipped policy is for flying, not for resuming), and writes `pretrained.json`: where
the run came from (its training command, wall time, commit and device from the figures file) and
the held-out figures of seed index 0 (the seed `load_policy` loads by default) from the
`experiments/generalize.py` result, first 100 outcomes included, which
tests/test_pretrained.py checks on CPU.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import shutil
from typing import Annotated

import tyro

from uav_rl.runs import checkpoint

ROOT = pathlib.Path(__file__).resolve().parents[1]
PRETRAINED = ROOT / "uav_rl" / "pretrained"


@dataclasses.dataclass(frozen=True)
class Args:
    run: Annotated[pathlib.Path, tyro.conf.Positional]
    """A run directory written by `python -m uav_rl.train`."""
    name: Annotated[str, tyro.conf.Positional]
    """The shipped name: `pretrained:NAME`."""
    figures: pathlib.Path
    """The `experiments/generalize.py` result that evaluated this run."""
    policy: str
    """The run's policy name in that result (e.g. `paper-fast`, `random`)."""
    force: bool = False
    """Replace a shipped policy of the same name."""
    figures_realistic: pathlib.Path | None = None
    """The `experiments/generalize.py --conditions realistic` result of this run, if any: its
    rows go to `held_out_realistic`."""


def main(argv: list[str] | None = None) -> None:
    args = tyro.cli(Args, args=argv)
    figures = json.loads(args.figures.read_text())
    if args.policy not in figures["policies"]:
        raise SystemExit(f"--policy must be one of {sorted(figures['policies'])}")
    dest = PRETRAINED / args.name
    if dest.exists() and not args.force:
        raise SystemExit(f"{dest} exists: pass --force to replace it")
    step = checkpoint.latest_step(args.run / "checkpoints")
    if step is None:
        raise SystemExit(f"{args.run} has no checkpoints")
    tmp = dest.with_name(dest.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "checkpoints" / str(step)).mkdir(parents=True)
    for f in ("config.json", "metrics.jsonl"):
        shutil.copy2(args.run / f, tmp / f)
    src = args.run / "checkpoints" / str(step)
    for item in src.iterdir():
        if item.name not in (checkpoint.STATE, checkpoint.PACKED, checkpoint.LAYOUT):
            copy = shutil.copytree if item.is_dir() else shutil.copy2
            copy(item, tmp / "checkpoints" / str(step) / item.name)
    held_out = {
        fam: {
            "baselines": {b: row[b] for b in ("greedy", "oracle")},
            "seed_index_0": row[args.policy]["per_seed"][0],
            "pooled_over_seeds": row[args.policy]["pooled"],
        }
        for fam, row in figures["results"].items()
    }
    realistic = None
    if args.figures_realistic is not None:
        rows = json.loads(args.figures_realistic.read_text())["results_realistic"]
        realistic = {
            fam: {
                "seed_index_0": row[args.policy]["per_seed"][0],
                "pooled_over_seeds": row[args.policy]["pooled"],
            }
            for fam, row in rows.items()
        }
    record = {
        "name": args.name,
        "trained": figures["policies"][args.policy],
        "checkpoint_step": step,
        "provenance_of_figures": figures["provenance"],
        "episodes_per_family": figures["episodes"],
        "eval_key": figures["eval_key"],
        "held_out": held_out,
    }
    if realistic is not None:
        record["held_out_realistic"] = realistic
    (tmp / "pretrained.json").write_text(json.dumps(record, indent=2) + "\n")
    shutil.rmtree(dest, ignore_errors=True)
    tmp.replace(dest)
    print(f"shipped {args.run} (step {step}) as pretrained:{args.name} in {dest}")


if __name__ == "__main__":
    main()
