"""Frames of episodes with MuJoCo's own renderer: a camera that follows the quad, the goal as a
green marker and the depth image inset; the MuJoCo model of a world (`world_scene`) and the
video file. `python -m uav_rl.render` is the command over it; `uav_rl.gym_env` draws its
`render()` frames with it.

MuJoCo picks its OpenGL backend (`MUJOCO_GL`: egl, osmesa) when it is first imported, so set it
before `import uav_rl`; `make_renderer` raises `NoGLBackend` where none starts.
"""

from __future__ import annotations

import os
import warnings
from typing import Any, NamedTuple

import numpy as np

from uav_rl import extras, worlds
from uav_rl.config import EnvConfig


class NoGLBackend(RuntimeError):
    """No OpenGL backend could start for MuJoCo's renderer."""


class Scene(NamedTuple):
    """What a frame is drawn from: the MuJoCo model of one world and the env config (goal
    radius, depth range). An `Env` has both fields too: its fixed map's scene."""

    mj_model: Any  # mujoco.MjModel
    config: EnvConfig


def world_scene(env, layout) -> Scene:
    """The scene of `layout` (a host `Layout`, e.g. `env.worlds.layouts(ids)[i]`) with `env`'s
    config: the MuJoCo model of that layout (`scene.build_model`; a sampled world has no model
    of its own, and the fixed map's is the env's)."""
    from uav_rl import scene

    config = env.config.replace(world=worlds.of_layout(layout))  # a fixed world of it
    return Scene(scene.build_model(config), config)


def depth_inset(
    frame: np.ndarray, depth_m: np.ndarray, max_range_m: float, scale: int
) -> np.ndarray:
    """`frame` (height, width, 3) with the depth image `depth_m` (rows, cols) pasted into its
    top-right corner, near = bright, `scale` pixels a depth pixel, in a white border."""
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
    return depth_inset(renderer.render(), depth_m, config.max_range_m, scale)


def render_frames(scene, qpos, depth, goal, width=640, height=480, inset_scale=12):
    """RGB frames (T, height, width, 3) uint8 of a recorded episode (qpos (T, 7), depth (T, rows,
    cols) m, goal (3,) m; `evaluation.run_episodes(..., record_depth=True)`) in `scene` (a
    `Scene`, or an `Env` for its fixed map)."""
    import mujoco

    renderer = make_renderer(scene.mj_model, width, height)
    data = mujoco.MjData(scene.mj_model)
    try:
        frames = [
            draw_frame(renderer, data, scene.config, q, img, goal, inset_scale)
            for q, img in zip(qpos, depth, strict=True)
        ]
    finally:
        renderer.close()
    return np.stack(frames)


def check_writer(path: str) -> None:
    """Raises `extras.MissingExtra` where the `render` extra needed to write a video at `path`
    (MP4: imageio-ffmpeg; GIF: Pillow) is not installed: for a command to say so before it
    flies anything."""
    if path.endswith(".gif"):
        extras.require("render", "writing a GIF", "PIL")
    else:
        extras.require("render", "writing an MP4", "imageio", "imageio_ffmpeg")


def write_video(frames: np.ndarray, path: str, fps: int) -> str:
    """MP4 (imageio-ffmpeg) or, for a `.gif` path, GIF (Pillow); both come with the `render`
    extra, and a missing one is `extras.MissingExtra`. Returns the path written."""
    check_writer(path)
    if not path.endswith(".gif"):
        import imageio.v2 as imageio

        # imageio-ffmpeg starts ffmpeg with subprocess (fork then exec, no Python in the child),
        # which JAX's at-fork hook warns about as if it were a bare os.fork()
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", "os.fork", RuntimeWarning)
            with imageio.get_writer(path, fps=fps, macro_block_size=8) as w:
                for f in frames:
                    w.append_data(f)
        return path
    from PIL import Image

    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)
    return path
