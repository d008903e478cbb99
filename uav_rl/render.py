"""Videos of test episodes with MuJoCo's own renderer, the depth image inset (the run's size).

    python -m uav_rl.render RUN                              # a trained policy, video into RUN
    python -m uav_rl.render --policy oracle --out video.gif  # a baseline, no run needed

    --episodes N                  episodes, one after another (3)
    --split test|train            start/goal rectangles, or training / held-out worlds (test)
    --world FAMILY                a family of `worlds.FAMILIES` (paper, random, forest, city,
                                  dense, walls, maze, mix); default the run's own
    --deterministic|--stochastic  argmax actions (default) or sampled ones
    --seed-index K                which seed of the run flies; default 0 (one seed, where
                                  `python -m uav_rl.evaluate` flies every seed)
    --eval-key K                  episode i is fold_in(key(K), i); the default 0 flies episode i
                                  of `python -m uav_rl.evaluate` and `uav_rl.plot` (--seed: the
                                  old, deprecated name)
    --out FILE                    .mp4 or .gif; default RUN/video_[world-WORLD_]SPLIT_MODE_N
                                  [_seedK][_keyK].mp4; for a shipped policy (pretrained:NAME)
                                  video_pretrained-NAME_..., for a baseline video_NAME_..., in
                                  the working directory
    --width, --height, --fps      frame size in pixels (640 x 480), frames per second (10)

Headless: MuJoCo's EGL backend (a GPU, or Mesa's EGL), or OSMesa on a CPU machine (Debian:
`libosmesa6`). With `MUJOCO_GL` unset the first of them that starts is picked in this process
(`rendering.ensure_gl_backend`), from the command and from Python (`main(argv)`, a notebook)
alike; a `MUJOCO_GL` that is set is used as it is. MP4 and GIF need the `render` extra (`pip
install 'uav_rl[render]'`); without it the command stops with one line first. A bad flag, run
or --out exits 2 with one line before any episode is flown, and so does a run whose every
checkpoint is corrupt (a corrupt newest one is passed over for the one before, with a warning
line); a renderer that cannot start exits 1 with one line. The frames are drawn by
`uav_rl/rendering.py`.
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np

from uav_rl import evaluation, extras, rendering
from uav_rl.cli import flight
from uav_rl.cli.parsing import fail
from uav_rl.cli.runs import check_output
from uav_rl.runs import checkpoint, policies
from uav_rl.validation import check, is_int

PROG = "python -m uav_rl.render"
VIDEO_SUFFIXES = (".mp4", ".gif")
"""What `rendering.write_video` writes: MP4 or GIF (both with the `render` extra)."""


@dataclasses.dataclass(frozen=True)
class RenderArgs(flight.PolicyArgs):
    """Render test episodes of a policy (one seed of a run: --seed-index, default 0) to an MP4
    or GIF video, MuJoCo's view with the depth image inset."""

    episodes: int = 3
    """Episodes, one after another."""
    width: int = 640
    """Frame width in pixels (at most the scene's offscreen buffer's, 640)."""
    height: int = 480
    """Frame height in pixels (at most the offscreen buffer's, 480)."""
    fps: int = 10
    """Frames per second: 10 is real time (one frame per 0.1 s control step)."""

    def __post_init__(self):
        super().__post_init__()
        for name in ("width", "height", "fps"):
            value = getattr(self, name)
            check("RenderArgs", is_int(value) and value > 0, name, "an int > 0", value)


def parse(argv: list[str]) -> RenderArgs:
    """RenderArgs from the command line, with `out` filled in; exits 2 with one line on a bad
    flag or run directory."""
    if any(a.split("=")[0] == "--seed" for a in argv):  # the old name of --eval-key
        print(f"{PROG}: warning: --seed is deprecated; use --eval-key", file=sys.stderr)
        argv = [
            a.replace("--seed", "--eval-key", 1) if a.split("=")[0] == "--seed" else a for a in argv
        ]
    args = flight.parse(PROG, RenderArgs, argv)
    flight.check_flight(PROG, args)
    if args.out is not None:
        if args.out.suffix.lower() not in VIDEO_SUFFIXES:
            fail(PROG, f"--out must end in one of {VIDEO_SUFFIXES}; got {str(args.out)!r}")
    else:
        out = flight.default_out(args, "video", ".mp4")
        check_output(PROG, out, "the default output")
        args = dataclasses.replace(args, out=out)
    try:  # before anything is compiled or flown
        rendering.check_writer(str(args.out))
    except extras.MissingExtra as e:
        fail(PROG, f"--out {args.out}: {e}")
    return args


def run(args: RenderArgs) -> None:
    """Flies and renders the episodes of parsed `args`, and writes the video."""
    import jax

    env = policies.source_env(args.source, split=args.split, world=args.world)
    try:  # before any episode is flown
        rendering.make_renderer(env.mj_model, args.width, args.height).close()
    except ValueError as e:
        fail(PROG, f"--width x --height: {e}")
    except rendering.NoGLBackend as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        raise SystemExit(1) from None
    try:
        source = policies.policy_source(
            args.source,
            env,
            deterministic=args.deterministic,
            seed_index=args.seed_index or 0,
            skipped=flight.warn_skipped(PROG),
        )
    except checkpoint.CorruptCheckpoint as e:
        fail(PROG, f"RUN: {e}")
    # episode i is episode i of `python -m uav_rl.evaluate` and `uav_rl.plot` (the same keys)
    eps = evaluation.run_episodes(
        env,
        source.act,
        jax.random.key(args.eval_key),
        args.episodes,
        record_trajectory=True,
        record_depth=True,
        **source.episode_kwargs,
    )
    layouts = env.worlds.layouts(eps["world_id"])
    frames = []
    for i in range(args.episodes):
        n = int(eps["length"][i]) + 1  # the reset state and each step's, to the ending one
        print(f"episode {i}: {evaluation.outcome_name(eps, i)} after {n - 1} steps")
        depth_m = eps["depth"][i, :n] * env.config.max_range_m
        frames.append(
            rendering.render_frames(
                rendering.world_scene(env, layouts[i]),
                eps["qpos"][i, :n],
                depth_m,
                eps["goal"][i],
                args.width,
                args.height,
            )
        )
    path = rendering.write_video(np.concatenate(frames), str(args.out), args.fps)
    print(f"wrote {path}")


def main(argv: list[str] | None = None) -> None:
    """The command, in this process (never re-executed: `rendering.ensure_gl_backend` picks a
    GL backend here where MUJOCO_GL is unset)."""
    run(parse(sys.argv[1:] if argv is None else list(argv)))


if __name__ == "__main__":
    main()
