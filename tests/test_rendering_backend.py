"""A GL backend for MuJoCo's renderer picked where the user set none (`ensure_gl_backend`):
the Gymnasium env renders headless with MUJOCO_GL unset, and no backend is one line."""

import os
import subprocess
import sys

import pytest

from uav_rl import rendering

# With MUJOCO_GL unset, mujoco's import takes its default (glfw), which needs a display: the env's
# render must switch the already imported mujoco to a headless backend itself.
RENDER = """
import os
import gymnasium as gym, numpy as np
import uav_rl
env = gym.make("uav_rl/OpenSpace-v0", render_mode="rgb_array", width=64, height=48)
env.reset(seed=0)
frame = env.render()
assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8 and frame.std() > 1, frame.std()
print(os.environ["MUJOCO_GL"])
"""


def test_gym_env_renders_with_mujoco_gl_unset(cache_env):
    env = {k: v for k, v in cache_env.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    env.pop("DISPLAY", None)
    env.pop("WAYLAND_DISPLAY", None)
    proc = subprocess.run(
        [sys.executable, "-c", RENDER], env=env, capture_output=True, text=True, timeout=600
    )
    if "no OpenGL backend starts" in proc.stderr:
        pytest.skip(proc.stderr.strip().splitlines()[-1])  # neither EGL nor OSMesa here
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.split()[-1] in rendering.GL_BACKENDS


def test_no_backend_is_one_line(monkeypatch):
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    with pytest.raises(rendering.NoGLBackend) as e:
        rendering.ensure_gl_backend(("nope", "neither"))
    message = str(e.value)
    assert "\n" not in message and "MUJOCO_GL unset" in message
    assert "nope: " in message and "neither: " in message  # what each candidate said
    assert "MUJOCO_GL" not in os.environ  # nothing switched


def test_a_given_mujoco_gl_is_left_alone(monkeypatch):
    def run(*args, **kwargs):
        raise AssertionError("probed a backend although MUJOCO_GL is set")

    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    monkeypatch.setattr(subprocess, "run", run)
    assert rendering.ensure_gl_backend() == "osmesa"
