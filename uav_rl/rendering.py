"""Frames of episodes with MuJoCo's own renderer: a camera that follows the quad, the goal as a
green marker and the depth image inset; the MuJoCo model of a world (`world_scene`) and the
video file. `python -m uav_rl.render` is the command over it; `uav_rl.gym_env` draws its
`render()` frames with it.

Headless rendering needs no setup: where `MUJOCO_GL` is unset, `make_renderer` first picks a
backend with `ensure_gl_backend` (EGL, then OSMesa; glfw first where a display is set) and
switches MuJoCo to it, also after `import mujoco`; it raises `NoGLBackend`, one line, where none
starts. A `MUJOCO_GL` set by the user is left alone.
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import warnings
from collections.abc import Sequence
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


GL_BACKENDS = ("egl", "osmesa")
"""The headless backends `ensure_gl_backend` tries, in order: EGL (a GPU, or Mesa's EGL on the
CPU), then OSMesa (Mesa's software renderer; Debian: libosmesa6)."""

# a renderer on an empty model: does a backend start in a fresh process?
_PROBE = "import mujoco; mujoco.Renderer(mujoco.MjModel.from_xml_string('<mujoco/>'), 8, 8).close()"


def _backend_env(gl: str) -> dict[str, str]:
    env = {**os.environ, "MUJOCO_GL": gl}
    if gl in ("egl", "osmesa"):  # PyOpenGL's platform must agree with MuJoCo's context
        env.setdefault("PYOPENGL_PLATFORM", gl)
    return env


def _switch_to(gl: str) -> None:
    """Makes `gl` MuJoCo's backend in this process: the environment for an `import mujoco` still
    to come, and the context class its renderer reads when it is made for one already done
    (`mujoco.Renderer` looks up `gl_context.GLContext` at construction)."""
    os.environ["MUJOCO_GL"] = gl
    if gl in ("egl", "osmesa"):
        os.environ.setdefault("PYOPENGL_PLATFORM", gl)
    if "mujoco" not in sys.modules:
        return
    context = importlib.import_module(f"mujoco.{gl}").GLContext
    for name in ("mujoco.rendering.classic.gl_context", "mujoco.gl_context", "mujoco"):
        if name in sys.modules:
            sys.modules[name].GLContext = context


def ensure_gl_backend(candidates: Sequence[str] | None = None) -> str:
    """The OpenGL backend MuJoCo's renderer uses in this process, chosen where the user did not
    set `MUJOCO_GL`: the first of `candidates` (default: glfw where a display is set, then
    `GL_BACKENDS`) whose renderer starts in a fresh process (~1 s each, once per process), made
    this process's (`MUJOCO_GL`, and MuJoCo's context class if mujoco is already imported).
    A `MUJOCO_GL` already set is returned as it is; off Linux MuJoCo's own default stands ("").
    NoGLBackend, one line naming what each candidate said, where none starts."""
    if "MUJOCO_GL" in os.environ:
        return os.environ["MUJOCO_GL"]
    if candidates is None:
        if not sys.platform.startswith("linux"):
            return ""  # macOS and Windows: MuJoCo's default (cgl, wgl) needs no choice
        display = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
        candidates = (("glfw",) if display else ()) + GL_BACKENDS
    why = []
    for gl in candidates:
        try:
            with warnings.catch_warnings():  # fork then exec: JAX's at-fork warning does not apply
                warnings.filterwarnings("ignore", "os.fork", RuntimeWarning)
                proc = subprocess.run(
                    [sys.executable, "-c", _PROBE],
                    env=_backend_env(gl),
                    capture_output=True,
                    text=True,
                    timeout=120,
                )
        except subprocess.TimeoutExpired:
            why.append(f"{gl}: no answer in 120 s")
            continue
        if proc.returncode == 0:
            try:
                _switch_to(gl)
            except ImportError as e:  # e.g. PYOPENGL_PLATFORM set to another platform
                why.append(f"{gl}: {str(e).splitlines()[0] if str(e) else type(e).__name__}")
                continue
            return gl
        lines = proc.stderr.strip().splitlines()
        why.append(f"{gl}: {lines[-1] if lines else f'exit status {proc.returncode}'}")
    raise NoGLBackend(
        "no OpenGL backend starts for MuJoCo's renderer (MUJOCO_GL unset; tried "
        f"{'; '.join(why) or 'none'}): install EGL (a GPU driver, or libegl1 with Mesa) or "
        "OSMesa (apt-get install libosmesa6), or set MUJOCO_GL to one that works"
    )


def make_renderer(model, width: int, height: int):
    """A `mujoco.Renderer` of `model` for width x height frames; ValueError if they do not fit
    the model's offscreen buffer, NoGLBackend (one line naming MUJOCO_GL) if no OpenGL backend
    starts (with MUJOCO_GL unset, `ensure_gl_backend` picks one first)."""
    import mujoco

    buffer = model.vis.global_  # the largest frame MuJoCo draws offscreen
    if not (0 < width <= buffer.offwidth and 0 < height <= buffer.offheight):
        raise ValueError(
            f"a frame must fit the scene's offscreen buffer, {buffer.offwidth} x "
            f"{buffer.offheight}; got {width} x {height}"
        )
    ensure_gl_backend()
    try:
        return mujoco.Renderer(model, height, width)
    except Exception as e:  # noqa: BLE001 - every GL failure means the same to the user
        reason = f"{type(e).__name__}: {e}".splitlines()[0]
        raise NoGLBackend(
            f"MuJoCo's renderer could not start with MUJOCO_GL={os.environ.get('MUJOCO_GL')!r} "
            f"({reason}). Set MUJOCO_GL to a backend that starts here, or unset it to let "
            "uav_rl pick one: egl (a GPU, or Mesa's EGL), or osmesa on a CPU machine (apt-get "
            "install libosmesa6)."
        ) from e


def draw_frame(renderer, data, config, qpos, depth_m, goal, inset_scale: int = 12) -> np.ndarray:
    """One RGB frame (height, width, 3) uint8 of the quad at `qpos` (7,), from a camera that
    follows it, the goal (3,) m as a green marker and the depth image `depth_m` (rows, cols) in
    metres inset (`inset_scale` pixels a depth pixel, fewer in a small frame: `inset_scale_for`);
    `data` is an `MjData` of the renderer's model, `config` the env's."""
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
    scale = inset_scale_for(renderer.width, renderer.height, depth_m.shape, inset_scale)
    return depth_inset(renderer.render(), depth_m, config.max_range_m, scale)


def inset_scale_for(width: int, height: int, image_shape: tuple[int, int], most: int) -> int:
    """Pixels a depth pixel in the inset of a width x height frame: `most`, fewer where the
    inset would be wider than a quarter of the frame or taller than a third, at least 1 (9x12
    in 640x480: 12, a 108x144 inset; 64x64: 2, 128x128)."""
    rows, cols = image_shape
    return max(1, min(most, width // (4 * cols), height // (3 * rows)))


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
