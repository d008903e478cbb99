"""Videos of test episodes with MuJoCo's own renderer, the 9x12 depth image inset.

    python -m uav_rl.render RUN_DIR                          # a trained policy, video into RUN_DIR
    python -m uav_rl.render --policy oracle --out video.gif  # a baseline, no run needed

    --episodes N                  episodes, one after another (3)
    --split test|train            start/goal rectangles, or training / held-out worlds (test)
    --world FAMILY                paper, random, forest or city; default the run's own
    --deterministic|--stochastic  argmax actions (default) or sampled ones
    --seed-index K                which seed of the run flies; default 0
    --eval-key K                  episode i is fold_in(key(K), i); the default 0 flies episode i
                                  of `python -m uav_rl.evaluate` and `uav_rl.plot` (--seed: the
                                  old, deprecated name)
    --out FILE                    .mp4 or .gif; default RUN_DIR/video_[WORLD_]SPLIT_MODE_N
                                  [_seedK][_keyK].mp4; for a shipped policy (pretrained:NAME) or
                                  a baseline video_NAME_... in the working directory
    --width, --height, --fps      frame size in pixels (640 x 480), frames per second (10)

Headless: MuJoCo's EGL backend (a GPU, or Mesa's EGL), or OSMesa on a CPU machine (Debian:
`libosmesa6`). `MUJOCO_GL` picks the backend when mujoco is first imported; `python -m
uav_rl.render` with it unset takes EGL where a GPU is visible, else OSMesa where it is installed,
else EGL, and re-executes itself once with it. Called from Python (`main(argv)`, a notebook)
nothing is re-executed: set MUJOCO_GL before `import uav_rl`. MP4 needs `imageio-ffmpeg`;
without it, or for a `.gif` path, the video is written as a GIF. A bad flag or run directory
exits 2 with one line, and so does a run whose every checkpoint is corrupt (a corrupt newest one
is passed over for the one before, with a warning line); a renderer that cannot start exits 1
with one line. The frames are
drawn by `uav_rl/rendering.py`.
"""

from __future__ import annotations

import ctypes.util
import dataclasses
import os
import sys

import numpy as np

from uav_rl import evaluation, rendering
from uav_rl.cli import flight
from uav_rl.cli.parsing import fail
from uav_rl.runs import checkpoint, policies
from uav_rl.validation import check, is_int

PROG = "python -m uav_rl.render"


def _ensure_gl_backend(argv: list[str]) -> None:
    """For `python -m uav_rl.render` only: MuJoCo picks its GL backend when it is first
    imported, which `import uav_rl` already did; so when MUJOCO_GL is unset, set it (EGL where
    a GPU is visible, else OSMesa where it is installed, else EGL) and re-execute this command
    once with it."""
    if "MUJOCO_GL" in os.environ:
        return
    gpu = os.path.exists("/dev/nvidia0") or bool(os.environ.get("CUDA_VISIBLE_DEVICES"))
    if gpu:
        gl = "egl"
    elif ctypes.util.find_library("OSMesa"):
        gl = "osmesa"
    elif ctypes.util.find_library("EGL"):
        gl = "egl"  # Mesa's EGL renders on the CPU too
    else:
        gl = "osmesa"  # neither: its error names the package to install
    env = {**os.environ, "MUJOCO_GL": gl}
    if gl == "osmesa":
        env.setdefault("PYOPENGL_PLATFORM", "osmesa")
    os.execve(sys.executable, [sys.executable, "-m", "uav_rl.render", *argv], env)


@dataclasses.dataclass(frozen=True)
class RenderArgs(flight.PolicyArgs):
    """Render test episodes of a policy to a video."""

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
        return args
    return dataclasses.replace(args, out=flight.default_out(args, "video", ".mp4"))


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
        fail(PROG, f"RUN_DIR: {e}")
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
    """The command, in this process: never re-executed (set MUJOCO_GL before `import uav_rl`)."""
    run(parse(sys.argv[1:] if argv is None else list(argv)))


if __name__ == "__main__":
    _args = parse(sys.argv[1:])  # bad input: one line, before any re-execution
    _ensure_gl_backend(sys.argv[1:])
    run(_args)
