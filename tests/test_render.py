"""Videos through MuJoCo's renderer (OSMesa on this CPU machine), in a subprocess so the GL
backend is chosen before MuJoCo is imported."""

import ctypes.util
import os
import subprocess
import sys

import numpy as np
import pytest

from uav_rl import render


@pytest.mark.skipif(ctypes.util.find_library("OSMesa") is None, reason="needs libosmesa6")
def test_render_cli_writes_a_video(tmp_path):
    out = tmp_path / "greedy.gif"
    env = {**os.environ, "MUJOCO_GL": "osmesa", "PYOPENGL_PLATFORM": "osmesa"}
    cmd = [
        sys.executable,
        "-m",
        "uav_rl.render",
        "--policy",
        "greedy",
        "--episodes",
        "1",
        "--width",
        "160",
        "--height",
        "120",
        "--out",
        str(out),
    ]
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    assert "episode 0:" in res.stdout and out.exists()
    from PIL import Image

    with Image.open(out) as im:
        assert im.size == (160, 120) and im.n_frames >= 2


def test_trained_policy_needs_run_dir(capsys, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "osmesa")  # never re-execute the test process
    assert render.main(["--policy", "trained"]) == 2
    assert "RUN_DIR is required" in capsys.readouterr().err


def test_depth_inset_near_is_bright():
    frame = np.zeros((120, 160, 3), np.uint8)
    depth = np.full((9, 12), 10.0)
    depth[0, 0] = 0.0
    out = render._inset(frame, depth, 10.0, 4)
    assert out[6, -6 - 48, 0] == 255  # pixel (0, 0) of the inset: nearest, white
    assert out[6 + 35, -7, 0] == 0  # a far pixel: black
