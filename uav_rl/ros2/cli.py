"""`python -m uav_rl.ros2 sim|pilot|dds-config`: parse and call (`sim.Sim`, `pilot.Pilot`).

    sim [--world NAME] [--split test] [--seed N] [--episodes N]
        [--rate-hz R | --as-fast-as-possible] [--out EVENTS.jsonl]
    pilot RUN [--stale-after-s S] [--exit-on-stale]
    dds-config                      the loopback-only Cyclone DDS XML both use (for ROS 2 nodes)

Both keep DDS on the loopback interface unless given `--use-env-dds-config`; `--domain-id`
picks the DDS domain (ROS_DOMAIN_ID; default 0). A bad flag exits 2 with one line.
"""

from __future__ import annotations

import dataclasses
import pathlib
import signal
import sys
from typing import Annotated

import tyro

from uav_rl import extras
from uav_rl.cli.flight import Split
from uav_rl.cli.parsing import WorldName, fail, flags_of, parse_or_exit
from uav_rl.evaluation import EVAL_KEY
from uav_rl.validation import check, is_int, is_real

PROG = "python -m uav_rl.ros2"
COMMANDS = ("sim", "pilot", "dds-config")


def _positive(owner: str, name: str, value, allow_none: bool = True) -> None:
    ok = (allow_none and value is None) or (is_real(value) and value > 0)
    check(owner, ok, name, "a number > 0" + (" (or left out)" if allow_none else ""), value)


@dataclasses.dataclass(frozen=True)
class DdsArgs:
    domain_id: int = 0
    """DDS domain (a ROS 2 system's ROS_DOMAIN_ID), 0..232."""
    use_env_dds_config: bool = False
    """Use Cyclone DDS's own configuration ($CYCLONEDDS_URI, or its defaults: every interface)
    instead of the loopback-only one (`dds-config` prints it)."""

    def __post_init__(self):
        ok = is_int(self.domain_id) and 0 <= self.domain_id <= 232
        check(type(self).__name__, ok, "domain_id", "an int in [0, 232]", self.domain_id)


@dataclasses.dataclass(frozen=True)
class SimArgs(DdsArgs):
    """Run the env as a ROS 2 participant: depth, odometry, goal, obstacles, episode events
    and /clock out; velocity commands (geometry_msgs/Twist on /uav/cmd_vel) in."""

    world: WorldName = None
    """World family (`worlds.FAMILIES`); default the paper's (or --env-of's)."""
    split: Split = "test"
    """Start/goal rectangles (or, for sampled worlds, training or held-out worlds)."""
    seed: int = EVAL_KEY
    """Episode i resets from fold_in(key(seed), i): the default flies the test set that
    `python -m uav_rl.evaluate` flies."""
    episodes: int = 100
    """Episodes to fly, then exit."""
    rate_hz: float | None = None
    """Control steps per second of wall time; default real time (1 / control_dt_s)."""
    as_fast_as_possible: bool = False
    """Lock-step: each step waits for the pilot's answer to the last observation."""
    command_timeout_s: float | None = None
    """No command for this long: hover (real time; default 3 control periods), or give up
    (lock-step; default 10 s after the first answer)."""
    env_of: str | None = None
    """Fly the env a run trained on (a run directory or pretrained:NAME): its image size,
    speeds and world; default the paper's defaults."""
    out: pathlib.Path | None = None
    """Also write each episode's end event (JSON) as a line of this file, as it ends."""

    def __post_init__(self):
        super().__post_init__()
        own = type(self).__name__
        check(
            own,
            is_int(self.episodes) and self.episodes >= 1,
            "episodes",
            "an int >= 1",
            self.episodes,
        )
        check(
            own,
            is_int(self.seed) and 0 <= self.seed < 2**32,
            "seed",
            "an int in [0, 2**32)",
            self.seed,
        )
        _positive(own, "rate_hz", self.rate_hz)
        _positive(own, "command_timeout_s", self.command_timeout_s)


@dataclasses.dataclass(frozen=True)
class PilotArgs(DdsArgs):
    """Fly a trained policy over ROS 2: depth, odometry and goal in, geometry_msgs/Twist out."""

    run: Annotated[str, tyro.conf.Positional, tyro.conf.arg(metavar="RUN")] = ""
    """A run directory written by `python -m uav_rl.train`, or a shipped policy
    (pretrained:fast, pretrained:general, pretrained:random)."""
    seed_index: int = 0
    """Which seed of the run flies."""
    stale_after_s: float | None = None
    """An input with nothing new for this long is stale: hover (default 3 control periods)."""
    exit_on_stale: bool = False
    """Exit (status 1) when inputs go stale after flying, instead of hovering until they are
    fresh again."""

    def __post_init__(self):
        super().__post_init__()
        own = type(self).__name__
        check(
            own,
            is_int(self.seed_index) and self.seed_index >= 0,
            "seed_index",
            "an int >= 0",
            self.seed_index,
        )
        _positive(own, "stale_after_s", self.stale_after_s)


def _parse(cls, prog: str, argv: list[str]):
    return parse_or_exit(prog, lambda: tyro.cli(cls, args=argv, prog=prog), argv, flags_of(cls))


def _stop_on_sigterm() -> None:
    """SIGTERM ends a command as Ctrl-C does (a final hover, the summary)."""

    def handler(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, handler)


def sim_main(argv: list[str]) -> int:
    prog = f"{PROG} sim"
    args = _parse(SimArgs, prog, argv)
    if args.rate_hz is not None and args.as_fast_as_possible:
        fail(prog, "give --rate-hz R (real time x R / 10 Hz) or --as-fast-as-possible, not both")
    if args.out is not None and args.out.is_dir():
        fail(prog, f"--out must be a file path; {args.out} is a directory")

    import jax

    from uav_rl import compile_cache
    from uav_rl.env import make_env
    from uav_rl.ros2 import sim, transport
    from uav_rl.runs import policies

    where = {"split": args.split, **({"world": args.world} if args.world else {})}
    try:
        env = policies.make_env_for(args.env_of, **where) if args.env_of else make_env(**where)
    except (ValueError, OSError) as e:
        fail(prog, f"--env-of: {e}")
    rate = None if args.as_fast_as_possible else args.rate_hz or 1.0 / env.config.control_dt_s
    compile_cache.enable()
    _stop_on_sigterm()
    bus = transport.connect(args.domain_id, use_env_config=args.use_env_dds_config, prog=prog)
    runner = sim.Sim(env, bus, log=lambda line: print(line, flush=True))
    key = jax.random.key(args.seed)
    runner.warm_up(key)
    mode = "lock-step" if rate is None else f"{rate:g} Hz"
    print(f"sim: {args.episodes} episodes on DDS domain {args.domain_id} ({mode})", flush=True)
    out = open(args.out, "a") if args.out is not None else None  # noqa: SIM115
    ends: list[dict] = []
    try:
        ends = runner.run(key, args.episodes, rate, args.command_timeout_s, out, ends)
    except KeyboardInterrupt:
        pass
    except sim.NoCommand as e:
        print(f"sim: {sim.summary(ends)}", flush=True)
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 1
    finally:
        if out is not None:
            out.close()
    print(f"sim: {sim.summary(ends)}", flush=True)
    return 0


def pilot_main(argv: list[str]) -> int:
    prog = f"{PROG} pilot"
    args = _parse(PilotArgs, prog, argv)
    if not args.run:
        fail(prog, "give RUN: a run directory or pretrained:NAME (e.g. pretrained:fast)")

    from uav_rl import compile_cache
    from uav_rl.ros2 import pilot, transport
    from uav_rl.runs import policies

    try:
        cfg = policies.load_env_config(policies.source_run(args.run))
        memory = policies.load_config(args.run).ppo.memory
        if memory != "none":  # the pilot's Brain is one function of an observation
            fail(
                prog,
                f"RUN {args.run} has memory (ppo.memory {memory}); the pilot flies "
                "memoryless policies only",
            )
        policy = policies.load_policy(args.run, seed_index=args.seed_index)
    except (ValueError, OSError) as e:
        fail(prog, str(e))
    compile_cache.enable()
    _stop_on_sigterm()
    brain = pilot.Brain(policy, cfg)
    brain.warm_up()  # compiled before it listens: no input waits on a compile
    bus = transport.connect(args.domain_id, use_env_config=args.use_env_dds_config, prog=prog)
    p = pilot.Pilot(
        brain,
        bus,
        stale_after_s=args.stale_after_s,
        exit_on_stale=args.exit_on_stale,
        log=lambda line: print(line, flush=True),
    )
    print(f"pilot: {args.run} on DDS domain {args.domain_id}", flush=True)
    status = 0
    try:
        while True:
            p.poll(p.period_s / 2)
    except KeyboardInterrupt:
        pass
    except pilot.Stale as e:
        print(f"{prog}: error: inputs stale: {e}", file=sys.stderr)
        status = 1
    p.hover()
    print(f"pilot: {p.commands} commands sent", flush=True)
    return status


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] not in COMMANDS:
        if argv and argv[0] in ("-h", "--help"):
            print(__doc__)
            raise SystemExit(0)
        got = repr(argv[0]) if argv else "nothing"
        fail(PROG, f"the command must be one of {', '.join(COMMANDS)}; got {got}")
    cmd, rest = argv[0], argv[1:]
    try:
        extras.require("ros2", "the ROS 2 bridge", "cyclonedds")
    except extras.MissingExtra as e:
        fail(f"{PROG} {cmd}", str(e))
    if cmd == "dds-config":
        if rest:
            fail(f"{PROG} dds-config", f"takes no arguments; got {' '.join(rest)}")
        from uav_rl.ros2 import transport

        print(transport.loopback_config())
        raise SystemExit(0)
    raise SystemExit(sim_main(rest) if cmd == "sim" else pilot_main(rest))
