"""Train PPO on the navigation task: `python -m uav_rl.train [--preset paper|fast] [flags]`.

Every `TrainConfig` / `PPOConfig` field is a flag (`--num-envs`, `--lr`, ...) whose default
comes from the preset. With no flags: the paper preset (RLlib 1.x PPO, 10,000-step batches of
complete episodes), until the goal rate exceeds 0.8 in 5 consecutive iterations or 100
iterations (9.5 min on 2 CPU cores), then 100 + 1,000 test episodes with argmax and with
sampled actions. `--resume RUN_DIR` continues a run from its newest
checkpoint (with its own config; only `--max-iterations` / `--max-env-steps` given here
replace its limits).

A bad flag exits with status 2 and one line naming it.
"""

from __future__ import annotations

import dataclasses
import pathlib
import sys
import time

import tyro

from uav_rl.policy import load_config
from uav_rl.ppo import cli, runner
from uav_rl.ppo.config import PRESETS, TrainConfig, preset


@dataclasses.dataclass(frozen=True)
class Args:
    config: TrainConfig
    """The run's configuration (flags without a prefix)."""
    preset: str = "paper"
    """Which preset supplies the defaults: paper or fast."""
    out: pathlib.Path | None = None
    """Run directory; default runs/<preset>__s<seed>__<time>."""
    resume: pathlib.Path | None = None
    """Continue the run in this directory from its newest checkpoint."""
    tensorboard: bool = False
    """Also log every metric to RUN_DIR/tensorboard (needs tensorboardX)."""


PROG = "python -m uav_rl.train"


def _preset_name(argv: list[str]) -> str:
    name = "paper"
    for i, a in enumerate(argv):
        if a == "--preset":
            if i + 1 >= len(argv):
                cli.fail(PROG, f"--preset needs a value, one of {PRESETS}")
            name = argv[i + 1]
        elif a.startswith("--preset="):
            name = a.split("=", 1)[1]
    if name not in PRESETS:
        cli.fail(PROG, f"--preset must be one of {PRESETS}; got {name!r}")
    return name


def parse(argv: list[str]) -> Args:
    """Args from the command line; exits 2 with one line on a bad flag."""
    name = _preset_name(argv)
    args = cli.parse_or_exit(
        PROG,
        lambda: tyro.cli(
            Args,
            args=argv,
            default=Args(config=preset(name), preset=name),
            config=(tyro.conf.OmitArgPrefixes,),
            prog=PROG,
        ),
    )
    if args.tensorboard:
        try:
            import tensorboardX  # noqa: F401
        except ImportError:
            cli.fail(PROG, "--tensorboard needs tensorboardX (pip install tensorboardX)")
    return args


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parse(argv)
    config = args.config
    if args.resume is not None:
        if not (args.resume / "config.json").exists():
            cli.fail(
                PROG, f"--resume must be a run directory with config.json; got {str(args.resume)!r}"
            )
        saved = load_config(args.resume)
        given = lambda flag: any(a == flag or a.startswith(flag + "=") for a in argv)
        limits = {
            f: getattr(config, f) for f in ("max_iterations", "max_env_steps") if given(cli.flag(f))
        }
        config, out = saved.replace(**limits), args.resume
    else:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        out = args.out or pathlib.Path("runs") / f"{args.preset}__s{config.seed}__{stamp}"
    print(f"run directory: {out}")
    runner.train_run(
        config,
        out,
        preset_name=args.preset,
        resume=args.resume is not None,
        tensorboard=args.tensorboard,
    )


if __name__ == "__main__":
    main()
