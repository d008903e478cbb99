"""Train PPO on the navigation task: `python -m uav_rl.train [--preset PRESET] [--world WORLD]
[flags]`, PRESET one of paper, fast, worlds, camera, general.

Every `TrainConfig` / `PPOConfig` field is a flag (`--num-envs`, `--lr`, ...) whose default
comes from the preset, and every `EnvConfig` field but its world, split and compile option is a
flag `--env.FIELD` (`--env.obs-prev-action`, `--env.max-range-m 8`) whose default is the
preset's env (or the --config-file's). With no flags: the paper preset (RLlib 1.x PPO, 10,000-step
batches of complete episodes), until the goal rate exceeds 0.8 in 5 consecutive iterations or 100
iterations (9.5 min on 2 CPU cores), then 100 + 1,000 test episodes with argmax and with sampled
actions. `--config-file FILE` takes the defaults from a JSON config (a run's config.json, whose
"env" sets the env too) instead of a preset.

`--world random` trains on a new world every episode (`uav_rl/worlds.py`), with the `worlds`
preset unless --preset or --config-file says otherwise; the test evaluation then flies held-out
worlds of the same family. `--preset camera` trains a conv encoder (`--encoder cnn`) on a 64x64
depth image of random worlds; its image size and world are its env's defaults, which
`--env.image-rows`, `--env.image-cols` and `--world` override. `--preset general` trains on
the mixture of worlds (`--world mix`: paper, random, dense, walls) under every realistic
imperfection of sensor, camera, timing and airframe (`config.REALISTIC`). The families forest,
city and maze are held out for evaluation (`python -m uav_rl.evaluate RUN --world maze`):
`--world` refuses them.

`--memory gru` gives both networks a GRU (`--gru-size` units) between their hidden layers and
their outputs, its hidden state carried through each episode (`PPOConfig.memory`); it trains on
whole sequences, so it needs truncate_episodes (the fast, worlds and camera presets) and a
--minibatch-size that is whole sequences of train_batch_size / num_envs steps.

`--resume RUN` continues a run from its newest finalized checkpoint, with the config of
RUN/config.json: a run killed at any moment ends as the uninterrupted one would, bit for bit
on the CPU (`docs/robustness.md`). A corrupt checkpoint (a file of it truncated or emptied) is
moved aside to RUN/checkpoints/STEP.corrupt with one warning line, and the run resumes from the
newest intact one before it; with none intact it exits 2, moving nothing. Only
`--max-iterations` / `--max-env-steps` / `--max-train-s` may change its limits; any other flag
given must match the run's config, and no --env. flag is taken.

A smoke run (`SMOKE`: three iterations to see that everything works) evaluates on 10 test
episodes, argmax only, instead of 100 + 1,000 with argmax and with sampled actions:

    python -m uav_rl.train --max-iterations 3 --eval-episodes 10 --extra-eval-episodes 0 \
        --no-eval-sampled

Each iteration prints one line (iteration / max_iterations, env steps, return, goal rate,
steps/s, elapsed training time, estimated time left to the cap); the run directory holds
metrics.jsonl and the same rows as progress.csv, curves.png (per iteration) and
curves_env_steps.png, eval.json and evaluations.jsonl (`uav_rl/runs/`).

A bad flag, config file or run directory exits with status 2 and one line naming it; a
non-finite loss or parameter stops the run with status 1 and one line naming the iteration.
"""

from __future__ import annotations

import dataclasses
import pathlib
import sys
import time
from typing import Annotated, Literal

import tyro

from uav_rl import compile_cache, worlds
from uav_rl.cli import parsing as cli
from uav_rl.cli.runs import check_output, read_config_or_exit
from uav_rl.config import EnvConfig
from uav_rl.ppo.config import (
    PRESETS,
    PROCESS_FIELDS,
    ConfigError,
    TrainConfig,
    preset,
    preset_env,
)
from uav_rl.runs import checkpoint, loop, sinks

SMOKE = (
    "--max-iterations", "3", "--eval-episodes", "10", "--extra-eval-episodes", "0",
    "--no-eval-sampled",
)  # fmt: skip
"""The flags of a smoke run (the module's docstring, README): 3 iterations, 10 test episodes."""

ENV_NOT_FLAGS = ("split", "world", "substep_unroll")
"""The `EnvConfig` fields that are no `--env.` flag: training flies the train split (its test
evaluation the test split), the world is --world's (a `WorldConfig`'s own fields only through
--config-file), and the compile option is --substep-unroll."""


@dataclasses.dataclass(frozen=True)
class Args:
    """Train PPO on the navigation task; the flags' defaults are the preset's (or the
    --config-file's)."""

    config: Annotated[TrainConfig, tyro.conf.OmitArgPrefixes]
    """The run's configuration (flags without a prefix)."""
    env: EnvConfig = EnvConfig()
    """The env to train on: the preset's (or the --config-file's), its world --world's. Each
    field is checked by `EnvConfig` and recorded in RUN/config.json's env."""
    preset: Literal[PRESETS] = "paper"
    """Which preset supplies the defaults: paper, fast, worlds (the default with a sampled
    --world), camera (a conv encoder on a 64x64 depth image of random worlds) or general (the
    training mixture of worlds under every realistic imperfection, `config.REALISTIC`)."""
    world: cli.TrainWorldName = None
    """The world to train on: paper (the fixed map), random, dense, walls (a new world of the
    family every episode), mix (paper, random, dense and walls mixed), or a world file (one
    fixed world: .json, .yaml, .xml, docs/worlds.md); forest, city and maze are held out for
    evaluation. Default: the preset's env's (random for camera, mix for general, else paper), or
    the --config-file's."""
    config_file: pathlib.Path | None = None
    """A JSON config (a run's config.json, or a TrainConfig dict) that supplies the defaults
    instead of a preset."""
    out: pathlib.Path | None = None
    """Run directory; default runs/<preset>__s<seed>__<time>."""
    resume: pathlib.Path | None = None
    """Continue the run in this directory from its newest finalized checkpoint, with its own
    config (only --max-iterations / --max-env-steps / --max-train-s may change)."""
    tensorboard: bool = False
    """Also log every metric to RUN/tensorboard (needs tensorboardX: the `tensorboard`
    extra)."""
    compile_cache: bool = True
    """Keep compiled programs on disk (`uav_rl/compile_cache.py`, ~/.cache/uav_rl/jax), so
    that the same run again skips its compile; --no-compile-cache turns it off."""
    substep_unroll: int | None = None
    """The env's compile option `EnvConfig.substep_unroll` (rigid-body substeps per iteration
    of the step's substep loop; the same results for any value): default the preset's (1 for
    fast and worlds, 2 for paper) or the --config-file's env's."""


PROG = "python -m uav_rl.train"


def _world(argv: list[str]) -> worlds.WorldConfig | None:
    """The family of --world, or None when not given; exits 2 on an unknown name."""
    name = cli.flag_value(PROG, argv, "--world", f"one of {tuple(worlds.FAMILIES)}")
    if name is None:
        return None
    trainable = [f for f in worlds.FAMILIES if f not in worlds.HELD_OUT]
    try:
        return worlds.family(cli.world_name(name, trainable))
    except ValueError as e:
        cli.fail(PROG, f"--world {e}")


def _defaults(argv: list[str]) -> tuple[str, TrainConfig, EnvConfig]:
    """(preset name, default config, env config) from --preset or --config-file, and --world."""
    world = _world(argv)
    sampled = world is not None and world.kind != "fixed"
    name = cli.flag_value(PROG, argv, "--preset", f"one of {PRESETS}")
    name = name or ("worlds" if sampled else "paper")
    if name not in PRESETS:
        cli.fail(PROG, f"--preset must be one of {PRESETS}; got {name!r}")
    file = cli.flag_value(PROG, argv, "--config-file", "a JSON config file")
    if file is None:
        env = preset_env(name)
        config = preset(name)
    else:
        if cli.given(argv, "--preset"):
            cli.fail(PROG, "--preset and --config-file both supply the defaults; give one of them")
        config, env, saved_preset, _ = read_config_or_exit(PROG, file, "--config-file")
        name = saved_preset or name
    if world is not None:
        env = env.replace(world=world)
    return name, config, env


def parse(argv: list[str]) -> Args:
    """Args from the command line; exits 2 with one line on a bad flag."""
    name, defaults, env = _defaults(argv)
    args = cli.parse_or_exit(
        PROG,
        lambda: tyro.cli(
            Args,
            args=argv,
            default=Args(config=defaults, env=env, preset=name),
            prog=PROG,
            description=cli.description(Args),
            registry=cli.registry({EnvConfig: ENV_NOT_FLAGS}),
        ),
        argv,
        [
            *cli.config_flags(),
            *env_flags(),
            "--preset",
            "--world",
            "--config-file",
            "--out",
            "--resume",
            "--tensorboard",
            "--compile-cache",
            "--no-compile-cache",
            "--substep-unroll",
        ],
    )
    if args.tensorboard:
        try:
            sinks.tensorboard_writer_class()
        except ImportError:
            cli.fail(
                PROG,
                f"--tensorboard needs tensorboardX, which is not installed: "
                f"{sinks.TENSORBOARD_INSTALL}",
            )
    return args


def env_flags() -> list[str]:
    """The `--env.` flags of the train command (`EnvConfig`'s fields but `ENV_NOT_FLAGS`)."""
    fields = [f for f in dataclasses.fields(EnvConfig) if f.name not in ENV_NOT_FLAGS]
    out = [cli.env_flag(f.name) for f in fields]
    return out + [cli.env_flag("no_" + f.name) for f in fields if isinstance(f.default, bool)]


def _resumed(args: Args, argv: list[str]) -> tuple[TrainConfig, str | None]:
    """(config, preset name) of the run in --resume's directory, its limits replaced by the
    flags given; exits 2 on a directory that is missing, not a run, unfinished or corrupt, or
    whose config another flag given contradicts."""
    run = args.resume
    given_env = [a.split("=")[0] for a in argv if a.startswith("--env.")]
    if given_env:
        cli.fail(
            PROG,
            f"{given_env[0]}: a resumed run flies the env it started with ({run}/config.json's "
            "env); train afresh with --out to change it",
        )
    if not run.is_dir():
        what = "a file" if run.exists() else "missing"
        cli.fail(
            PROG, f"--resume must be a run directory of python -m uav_rl.train; {run} is {what}"
        )
    if not (run / "config.json").is_file():
        cli.fail(
            PROG,
            f"--resume must be a run directory with config.json; {run} has none "
            "(not a run, or one killed before it started: train it afresh with --out)",
        )
    saved, _, _, record = read_config_or_exit(PROG, run / "config.json", "--resume")
    run_fields = checkpoint.fingerprint(saved)  # not the limits, nor a process's place
    for a, field in cli.config_flags().items():
        if field.split(".")[0] not in run_fields or not cli.given(argv, a):
            continue
        want, have = _field(args.config, field), _field(saved, field)
        if want != have:
            cli.fail(
                PROG,
                f"{a} {want!r} does not match the run in {run} ({field}={have!r}); --resume "
                "takes its config from RUN/config.json, only --max-iterations, "
                "--max-env-steps and --max-train-s may change",
            )
    if cli.given(argv, "--config-file") and checkpoint.fingerprint(
        args.config
    ) != checkpoint.fingerprint(saved):
        cli.fail(PROG, f"--config-file does not match the run in {run}; give one of them")
    if args.substep_unroll is not None:
        cli.fail(
            PROG,
            f"--substep-unroll: a resumed run compiles as it started ({run}/config.json's env)",
        )
    if cli.given(argv, "--world"):
        have = record.get("env", {}).get("world", {}).get("family", "paper")
        if args.world != have:
            cli.fail(PROG, f"--world {args.world} does not match the run in {run} ({have})")
    check_output(PROG, run, "--resume", directory=True)
    if cli.given(argv, "--preset") and args.preset != record.get("preset"):
        cli.fail(
            PROG, f"--preset {args.preset} does not match the run in {run} ({record.get('preset')})"
        )
    if args.out is not None and args.out.resolve() != run.resolve():
        cli.fail(PROG, f"--out {args.out} and --resume {run} name different run directories")
    limits = {
        f: getattr(args.config, f)
        for f in checkpoint.RESUMABLE_LIMITS
        if cli.given(argv, cli.flag(f))
    }
    # where this process sits in a job is this process's, not the run's (not in config.json)
    place = {f: getattr(args.config, f) for f in PROCESS_FIELDS}
    return saved.replace(**limits, **place), record.get("preset")


def _field(config: TrainConfig, dotted: str):
    obj = config
    for part in dotted.split("."):
        obj = getattr(obj, part)
    return obj


def _fresh_out(args: Args) -> pathlib.Path:
    """--out (default runs/<preset>__s<seed>__<time>); exits 2 if it holds a run already or
    cannot be made or written."""
    if args.out is None:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        world = f"{args.world}__" if args.world and args.world != "paper" else ""
        out = pathlib.Path("runs") / f"{args.preset}__{world}s{args.config.seed}__{stamp}"
        check_output(PROG, out, "the run directory", directory=True)
        return out
    out = args.out
    check_output(PROG, out, directory=True)
    ckpts = out / "checkpoints"
    if (out / "config.json").exists() or (ckpts.is_dir() and any(ckpts.iterdir())):
        cli.fail(
            PROG,
            f"--out {out} holds a run already; continue it with --resume {out} or give another "
            "--out",
        )
    return out


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parse(argv)
    compile_cache.enable(args.compile_cache)
    env_config = args.env
    if args.substep_unroll is not None:
        try:
            env_config = env_config.replace(substep_unroll=args.substep_unroll)
        except ConfigError as e:
            cli.fail(PROG, f"--substep-unroll must be {e.allowed}; got {e.value!r}")
    if args.resume is not None:
        (config, preset_name), out = _resumed(args, argv), args.resume
    else:
        try:  # before anything is made: an encoder that cannot read the env's image
            args.config.ppo.check_image(env_config.image_rows, env_config.image_cols)
        except ConfigError as e:
            cli.fail(PROG, f"{cli.flag(e.field)} must be {e.allowed}; got {e.value!r}")
        config, preset_name, out = args.config, args.preset, _fresh_out(args)
    print(f"run directory: {out}", flush=True)
    try:
        loop.train_run(
            config,
            out,
            env_config=env_config,
            preset_name=preset_name,
            resume=args.resume is not None,
            tensorboard=args.tensorboard,
            warn=lambda line: print(f"{PROG}: warning: {line}", file=sys.stderr, flush=True),
        )
    except (checkpoint.IncompatibleCheckpoint, checkpoint.CorruptCheckpoint) as e:
        cli.fail(PROG, f"--resume {out}: {e}")
    except ConfigError as e:  # found at start-up against the machine, e.g. --devices 2 on 1
        cli.fail(PROG, f"{cli.flag(e.field)} must be {e.allowed}; got {e.value!r}")
    except loop.NonFiniteError as e:
        last = checkpoint.latest_step(out / "checkpoints")
        good = f"checkpoint {last} is the last good one" if last else "no checkpoint was written"
        print(f"{PROG}: error: {e}; stopped ({good}, in {out / 'checkpoints'})", file=sys.stderr)
        raise SystemExit(1) from None


if __name__ == "__main__":
    main()
