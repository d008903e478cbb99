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
exits 2 with one line; a renderer that cannot start exits 1 with one line.
"""

from __future__ import annotations

import ctypes.util
import dataclasses
import os
import pathlib
import sys
from typing import Literal

import numpy as np
import tyro

from uav_rl import worlds
from uav_rl.ppo import cli
from uav_rl.ppo.cli import EVAL_KEY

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


class NoGLBackend(RuntimeError):
    """No OpenGL backend could start for MuJoCo's renderer."""


def record_episode(env, act_fn, key, act_params=None):
    """One episode: qpos (T + 1, 7), depth (T + 1, H, W) in metres, and the outcome name."""
    import jax

    step = jax.jit(env.step)
    act = jax.jit(act_fn)
    k_reset, k_act = jax.random.split(key)
    state = jax.jit(env.reset)(k_reset)
    qpos, depth = [np.asarray(state.data.qpos)], [np.asarray(state.obs["depth"])]
    for t in range(env.config.max_episode_steps):
        a = act(state, jax.random.fold_in(k_act, t), *([] if act_params is None else [act_params]))
        state = step(state, a)
        qpos.append(np.asarray(state.data.qpos))
        depth.append(np.asarray(state.obs["depth"]))
        if state.done:
            break
    info = state.info
    outcome = (
        "goal"
        if info["goal_reached"]
        else "collision"
        if info["collision"]
        else "timeout"
        if info["truncated"]
        else "nonfinite"
    )
    scale = env.config.max_range_m
    return np.stack(qpos), np.stack(depth) * scale, outcome, np.asarray(info["goal"])


def _inset(frame: np.ndarray, depth_m: np.ndarray, max_range_m: float, scale: int) -> np.ndarray:
    """The depth image (near = bright) pasted into the frame's top-right corner."""
    grey = (255 * (1 - np.clip(depth_m / max_range_m, 0, 1))).astype(np.uint8)
    big = np.kron(grey, np.ones((scale, scale), np.uint8))
    h, w = big.shape
    out = frame.copy()
    out[4 : 8 + h, -8 - w : -4] = 255  # a white border
    out[6 : 6 + h, -6 - w : -6] = big[..., None]
    return out


def make_renderer(model, width: int, height: int):
    """A `mujoco.Renderer` of `model` for width x height frames; ValueError if they do not fit
    the model's offscreen buffer, NoGLBackend (one line naming MUJOCO_GL) if no OpenGL backend
    starts."""
    import mujoco

    buffer = model.vis.global_  # the largest frame MuJoCo draws offscreen
    if not (0 < width <= buffer.offwidth and 0 < height <= buffer.offheight):
        raise ValueError(
            f"a frame must fit the scene's offscreen buffer, {buffer.offwidth} x "
            f"{buffer.offheight}; got {width} x {height}"
        )
    try:
        return mujoco.Renderer(model, height, width)
    except Exception as e:  # noqa: BLE001 - every GL failure means the same to the user
        reason = f"{type(e).__name__}: {e}".splitlines()[0]
        raise NoGLBackend(
            f"MuJoCo's renderer could not start with MUJOCO_GL={os.environ.get('MUJOCO_GL')!r} "
            f"({reason}). Set MUJOCO_GL before mujoco is first imported (before `import uav_rl`):"
            " egl (a GPU, or Mesa's EGL), or osmesa on a CPU machine (apt-get install "
            "libosmesa6)."
        ) from e


def scene_env(env, world):
    """The env whose MuJoCo model draws `world` (a `worlds.World` of one env, host arrays):
    `env` itself for the fixed map, else one built from the world's layout (MuJoCo draws a
    model, and a sampled world has none of its own)."""
    import uav_rl

    if env.worlds.fixed:
        return env
    return uav_rl.make_env(env.config, layout=worlds.to_layout(world))


def draw_frame(renderer, data, config, qpos, depth_m, goal, inset_scale: int = 12) -> np.ndarray:
    """One RGB frame (height, width, 3) uint8 of the quad at `qpos` (7,), from a camera that
    follows it, the goal (3,) m as a green marker and the depth image `depth_m` (rows, cols) in
    metres inset (`inset_scale` pixels a depth pixel, fewer where the inset would be wider than a
    quarter of the frame); `data` is an `MjData` of the renderer's model, `config` the env's."""
    import mujoco

    m = renderer.model
    data.qpos[:] = qpos
    mujoco.mj_forward(m, data)
    cam = mujoco.MjvCamera()
    cam.distance, cam.elevation = 12.0, -65.0  # high enough to see over the 4 m obstacles
    cam.lookat[:] = qpos[:3]
    q = qpos[3:7]
    cam.azimuth = np.degrees(
        np.arctan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))
    )
    renderer.update_scene(data, camera=cam)
    scn = renderer.scene
    if scn.ngeom < scn.maxgeom:  # the goal as a green marker
        mujoco.mjv_initGeom(
            scn.geoms[scn.ngeom],
            mujoco.mjtGeom.mjGEOM_SPHERE,
            np.array([config.goal_radius_m, 0, 0]),
            np.asarray(goal, np.float64),
            np.eye(3).ravel(),
            np.array([0.1, 0.8, 0.2, 0.4], np.float32),
        )
        scn.ngeom += 1
    scale = max(1, min(inset_scale, renderer.width // (4 * depth_m.shape[1])))  # a small frame
    return _inset(renderer.render(), depth_m, config.max_range_m, scale)


def render_frames(env, qpos, depth, goal, width=640, height=480, inset_scale=12):
    """RGB frames (T, height, width, 3) of a recorded episode (`record_episode`), from a camera
    that follows the quad, with the depth image inset."""
    import mujoco

    renderer = make_renderer(env.mj_model, width, height)
    data = mujoco.MjData(env.mj_model)
    try:
        frames = [
            draw_frame(renderer, data, env.config, q, img, goal, inset_scale)
            for q, img in zip(qpos, depth, strict=True)
        ]
    finally:
        renderer.close()
    return np.stack(frames)


def write_video(frames: np.ndarray, path: str, fps: int) -> str:
    """MP4 through imageio-ffmpeg where available, else GIF (Pillow). Returns the path written."""
    if not path.endswith(".gif"):
        try:
            import imageio.v2 as imageio
            import imageio_ffmpeg  # noqa: F401

            with imageio.get_writer(path, fps=fps, macro_block_size=8) as w:
                for f in frames:
                    w.append_data(f)
            return path
        except ImportError:
            path = os.path.splitext(path)[0] + ".gif"
            print(
                f"no MP4 encoder (pip install imageio imageio-ffmpeg); writing {path}",
                file=sys.stderr,
            )
    from PIL import Image

    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    return path


@dataclasses.dataclass(frozen=True)
class RenderArgs:
    """Render test episodes of a policy to a video."""

    run_dir: tyro.conf.Positional[str | None] = None
    """RUN_DIR: a training run directory or a shipped policy (`pretrained:fast`,
    `pretrained:random`); omit with --policy greedy/oracle."""
    out: pathlib.Path | None = None
    """Output video (.mp4, or .gif); default RUN_DIR/video_[WORLD_]SPLIT_MODE_EPISODES.mp4
    (with _seedK / _keyK where given), for a shipped policy or a baseline video_NAME_... in the
    working directory."""
    policy: Literal["trained", "greedy", "oracle"] = "trained"
    """Which policy flies: the run's trained one, or a baseline."""
    episodes: int = 3
    """Episodes, one after another."""
    split: Literal["train", "test"] = "test"
    """Start/goal rectangles (or, for sampled worlds, training or held-out worlds)."""
    world: str | None = None
    """World family to fly (paper, random, forest, city); default the run's own (the paper's
    for a baseline). Each episode is drawn in its own world."""
    deterministic: bool = True
    """Argmax actions (--deterministic) or sampled ones (--stochastic)."""
    seed_index: int | None = None
    """Which seed of the run flies (0 .. num_seeds - 1); default 0."""
    eval_key: int = EVAL_KEY
    """Episode i uses fold_in(key(eval_key), i): the default is `python -m uav_rl.evaluate`'s
    and `uav_rl.plot`'s episode i."""
    width: int = 640
    """Frame width in pixels (at most the scene's offscreen buffer's, 640)."""
    height: int = 480
    """Frame height in pixels (at most the offscreen buffer's, 480)."""
    fps: int = 10
    """Frames per second: 10 is real time (one frame per 0.1 s control step)."""


def parse(argv: list[str]) -> RenderArgs:
    """RenderArgs from the command line, with `out` filled in; exits 2 with one line on a bad
    flag or run directory."""
    argv = cli.policy_switch(argv)
    if any(a.split("=")[0] == "--seed" for a in argv):  # the old name of --eval-key
        print(f"{PROG}: warning: --seed is deprecated; use --eval-key", file=sys.stderr)
        argv = [
            a.replace("--seed", "--eval-key", 1) if a.split("=")[0] == "--seed" else a for a in argv
        ]
    args = cli.parse_or_exit(
        PROG,
        lambda: tyro.cli(RenderArgs, args=argv, prog=PROG),
        argv,
        [*cli.flags_of(RenderArgs), "--stochastic"],
    )
    for name in ("episodes", "width", "height", "fps"):
        if getattr(args, name) <= 0:
            cli.fail(PROG, f"{cli.flag(name)} must be an int > 0; got {getattr(args, name)}")
    trained = cli.check_flown(PROG, args)
    if args.out is not None:
        return args
    return dataclasses.replace(args, out=cli.flown_output(args, trained, "video", ".mp4"))


def run(args: RenderArgs) -> None:
    """Flies and renders the episodes of parsed `args`, and writes the video."""
    import jax

    import uav_rl
    from uav_rl import baselines

    where = {"split": args.split, **({"world": args.world} if args.world else {})}
    if args.policy == "trained":
        env = uav_rl.make_env_for(args.run_dir, **where)
    else:
        env = uav_rl.make_env(**where)
    try:  # before any episode is flown
        make_renderer(env.mj_model, args.width, args.height).close()
    except ValueError as e:
        cli.fail(PROG, f"--width x --height: {e}")
    except NoGLBackend as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        raise SystemExit(1) from None
    if args.policy == "greedy":
        act = baselines.greedy_policy(env)
    elif args.policy == "oracle":
        act, plan = baselines.oracle_policy(env)
    else:
        policy = uav_rl.load_policy(
            args.run_dir, deterministic=args.deterministic, seed_index=args.seed_index or 0
        )

        def act(state, k):
            return policy(state.obs, k)

    frames = []
    for i in range(args.episodes):
        key = jax.random.fold_in(jax.random.key(args.eval_key), i)  # as evaluation.run_episodes
        params = None
        first = env.reset(jax.random.split(key)[0])  # the state record_episode starts from
        world = jax.device_get(first.info["world"])
        if args.policy == "oracle":  # plan on the map for this episode's start and goal
            start, goal = (
                np.asarray(first.info["start"])[None],
                np.asarray(first.info["goal"])[None],
            )
            batch = jax.tree.map(lambda x: x[None], world)
            params = jax.tree.map(lambda x: x[0], plan(start, goal, batch))
        qpos, depth, outcome, goal = record_episode(env, act, key, params)
        print(f"episode {i}: {outcome} after {len(qpos) - 1} steps")
        frames.append(
            render_frames(scene_env(env, world), qpos, depth, goal, args.width, args.height)
        )
    path = write_video(np.concatenate(frames), str(args.out), args.fps)
    print(f"wrote {path}")


def main(argv: list[str] | None = None) -> None:
    """The command, in this process: never re-executed (set MUJOCO_GL before `import uav_rl`)."""
    run(parse(sys.argv[1:] if argv is None else list(argv)))


if __name__ == "__main__":
    _args = parse(sys.argv[1:])  # bad input: one line, before any re-execution
    _ensure_gl_backend(sys.argv[1:])
    run(_args)
