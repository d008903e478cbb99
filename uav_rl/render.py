"""Videos of test episodes with MuJoCo's own renderer, the 9x12 depth image inset.

    python -m uav_rl.render RUN_DIR --out video.mp4          # a trained policy
    python -m uav_rl.render --policy oracle --out video.gif  # a baseline, no run needed

Headless: MuJoCo's EGL backend on a GPU machine, OSMesa on a CPU one (Debian: `libosmesa6`).
`MUJOCO_GL` picks the backend; unset, the CLI takes EGL where a GPU is visible, else OSMesa.
MP4 needs `imageio-ffmpeg`; without it, or for a `.gif` path, the video is written as a GIF.
"""

from __future__ import annotations

import dataclasses
import os
import sys
from typing import Literal

import numpy as np
import tyro


def _ensure_gl_backend(argv) -> None:
    """MuJoCo picks its GL backend when it is first imported, which `import uav_rl` already did;
    so when MUJOCO_GL is unset, set it (EGL where a GPU is visible, else OSMesa) and re-execute
    this command once with it."""
    if "MUJOCO_GL" in os.environ:
        return
    gpu = os.path.exists("/dev/nvidia0") or bool(os.environ.get("CUDA_VISIBLE_DEVICES"))
    env = {**os.environ, "MUJOCO_GL": "egl" if gpu else "osmesa"}
    if env["MUJOCO_GL"] == "osmesa":
        env.setdefault("PYOPENGL_PLATFORM", "osmesa")
    argv = sys.argv[1:] if argv is None else list(argv)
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


def render_frames(env, qpos, depth, goal, width=640, height=480, inset_scale=12):
    """RGB frames (T, height, width, 3) of a recorded episode, from a camera that follows the
    quad, with the depth image inset."""
    import mujoco

    m = env.mj_model
    d = mujoco.MjData(m)
    try:
        renderer = mujoco.Renderer(m, height, width)
    except Exception as e:  # noqa: BLE001 - every GL failure means the same to the user
        raise NoGLBackend(
            f"MuJoCo's renderer could not start with MUJOCO_GL={os.environ.get('MUJOCO_GL')!r} "
            f"({type(e).__name__}: {e}). On a CPU machine install OSMesa (apt-get install "
            "libosmesa6) and set MUJOCO_GL=osmesa; on a GPU machine use MUJOCO_GL=egl."
        ) from e
    cam = mujoco.MjvCamera()
    cam.distance, cam.elevation = 12.0, -65.0  # high enough to see over the 4 m obstacles
    frames = []
    try:
        for q, img in zip(qpos, depth, strict=True):
            d.qpos[:] = q
            mujoco.mj_forward(m, d)
            cam.lookat[:] = q[:3]
            yaw = np.degrees(
                np.arctan2(2 * (q[3] * q[6] + q[4] * q[5]), 1 - 2 * (q[5] ** 2 + q[6] ** 2))
            )
            cam.azimuth = yaw
            renderer.update_scene(d, camera=cam)
            scn = renderer.scene
            if scn.ngeom < scn.maxgeom:  # the goal as a green marker
                mujoco.mjv_initGeom(
                    scn.geoms[scn.ngeom],
                    mujoco.mjtGeom.mjGEOM_SPHERE,
                    np.array([env.config.goal_radius_m, 0, 0]),
                    goal,
                    np.eye(3).ravel(),
                    np.array([0.1, 0.8, 0.2, 0.4], np.float32),
                )
                scn.ngeom += 1
            frames.append(_inset(renderer.render(), img, env.config.max_range_m, inset_scale))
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
    """RUN_DIR: a training run directory (its policy is loaded); omit with --policy
    greedy/oracle."""
    out: str = "video.mp4"
    """Output video (.mp4, or .gif)."""
    policy: Literal["trained", "greedy", "oracle"] = "trained"
    """Which policy flies: the run's trained one, or a baseline."""
    episodes: int = 3
    """Episodes, one after another."""
    split: Literal["train", "test"] = "test"
    """Start/goal rectangles (or, for sampled worlds, training or held-out worlds)."""
    world: str | None = None
    """World family to fly (paper, random, forest, city); default the run's own (the paper's
    for a baseline). Each episode is drawn in its own world."""
    seed: int = 0
    """Episode i uses fold_in(PRNGKey(seed), i)."""
    width: int = 640
    height: int = 480
    fps: int = 10
    """Frames per second: 10 is real time (one frame per 0.1 s control step)."""


def main(argv=None) -> int:
    args = tyro.cli(RenderArgs, args=argv)
    if args.policy == "trained" and args.run_dir is None:
        print(
            "render: RUN_DIR is required for --policy trained (or use --policy greedy|oracle)",
            file=sys.stderr,
        )
        return 2
    if min(args.episodes, args.width, args.height, args.fps) <= 0:
        print("render: --episodes, --width, --height and --fps must be > 0", file=sys.stderr)
        return 2
    _ensure_gl_backend(argv)
    import jax

    import uav_rl
    from uav_rl import baselines, worlds

    if args.world is not None and args.world not in worlds.FAMILIES:
        print(f"render: --world must be one of {tuple(worlds.FAMILIES)}", file=sys.stderr)
        return 2
    where = {"split": args.split, **({"world": args.world} if args.world else {})}
    if args.policy == "trained":
        env = uav_rl.make_env_for(args.run_dir, **where)
    else:
        env = uav_rl.make_env(**where)
    if args.policy == "greedy":
        act = baselines.greedy_policy(env)
    elif args.policy == "oracle":
        act, plan = baselines.oracle_policy(env)
    else:
        policy = uav_rl.load_policy(args.run_dir)

        def act(state, k):
            return policy(state.obs, k)

    frames = []
    for i in range(args.episodes):
        key = jax.random.fold_in(jax.random.PRNGKey(args.seed), i)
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
        # MuJoCo draws a model: a sampled world's is built from the episode's world
        scene_env = (
            env if env.worlds.fixed else uav_rl.make_env(env.config, layout=worlds.to_layout(world))
        )
        try:
            frames.append(render_frames(scene_env, qpos, depth, goal, args.width, args.height))
        except NoGLBackend as e:
            print(f"render: {e}", file=sys.stderr)
            return 1
    path = write_video(np.concatenate(frames), args.out, args.fps)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
