"""Videos through MuJoCo's renderer, in a subprocess so the GL backend is chosen before MuJoCo is
imported: the environment's MUJOCO_GL, else the first of EGL and OSMesa that starts here."""

import functools
import os
import pathlib
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

from uav_rl import render, rendering
from uav_rl.runs import policies
from uav_rl.runs.policies import resolve_run

# A renderer on an empty model: does this backend start in a fresh process?
PROBE = "import mujoco; mujoco.Renderer(mujoco.MjModel.from_xml_string('<mujoco/>'), 8, 8).close()"


@functools.cache
def gl_backend() -> tuple[str | None, str]:
    """(MUJOCO_GL, "") of the first backend whose renderer starts in a fresh process (the
    environment's MUJOCO_GL if set, else egl, then osmesa); (None, why not) where none does."""
    given = os.environ.get("MUJOCO_GL")
    why = []
    for gl in [given] if given else ["egl", "osmesa"]:
        proc = subprocess.run(
            [sys.executable, "-c", PROBE], env=gl_env(gl), capture_output=True, text=True
        )
        if proc.returncode == 0:
            return gl, ""
        last = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        why.append(f"MUJOCO_GL={gl}: {last}")
    return None, "; ".join(why)


def gl_env(gl: str | None = None) -> dict[str, str]:
    """The environment of a subprocess that renders with `gl` (default: `gl_backend()`'s, or a
    skip with the reason where no backend starts)."""
    if gl is None:
        gl, why = gl_backend()
        if gl is None:
            pytest.skip(f"no GL backend for MuJoCo's renderer: {why}")
    env = {**os.environ, "MUJOCO_GL": gl}
    if gl == "osmesa":
        env.setdefault("PYOPENGL_PLATFORM", "osmesa")
    return env


@pytest.mark.slow
def test_render_cli_writes_an_mp4(tmp_path):
    """The MP4 path (imageio-ffmpeg, in the test extra): one frame per state of the episode,
    the first before any step, each of the size asked for."""
    imageio = pytest.importorskip("imageio.v2")
    pytest.importorskip("imageio_ffmpeg")
    out = tmp_path / "greedy.mp4"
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
    res = subprocess.run(cmd, env=gl_env(), capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    (steps,) = re.findall(r"episode 0: \w+ after (\d+) steps", res.stdout)
    assert f"wrote {out}" in res.stdout and not list(tmp_path.glob("*.gif"))
    assert "os.fork()" not in res.stderr  # JAX's at-fork warning when imageio starts ffmpeg
    with imageio.get_reader(out, format="FFMPEG") as reader:
        frames = list(reader.iter_data())  # list(reader) takes its length, inf, as a size hint
    assert int(steps) >= 2 and len(frames) == int(steps) + 1
    assert all(f.shape == (120, 160, 3) and f.dtype == np.uint8 for f in frames)
    assert np.std(frames[0]) > 1  # a scene, not a blank frame


def test_gif_path_writes_every_frame(tmp_path):
    """A .gif path: Pillow, each frame as given, at the frame rate asked for."""
    from PIL import Image

    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (3, 24, 32, 3), dtype=np.uint8)
    frames[1] = 0  # frames that differ, so the GIF keeps all three
    path = rendering.write_video(frames, str(tmp_path / "v.gif"), fps=5)
    assert path == str(tmp_path / "v.gif")
    with Image.open(path) as im:
        assert im.size == (32, 24) and im.n_frames == 3
        assert im.info["duration"] == 200


def test_main_never_reexecutes(monkeypatch):
    """Called from Python, main runs in this process even with MUJOCO_GL unset: it gets as far
    as building the env (stubbed here) without replacing the interpreter."""

    class Reached(Exception):
        pass

    def execve(*args):
        raise AssertionError("render.main re-executed the interpreter")

    def make_env(*args, **kwargs):
        raise Reached

    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setattr(os, "execve", execve)
    monkeypatch.setattr(policies, "make_env", make_env)
    with pytest.raises(Reached):
        render.main(["--policy", "greedy", "--episodes", "1"])


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A copy of the shipped `fast` policy (3 seeds): a run directory outputs may go into."""
    run = tmp_path_factory.mktemp("runs") / "fast"
    shutil.copytree(resolve_run("pretrained:fast"), run)
    return run


def test_default_outputs_and_shared_flags(run_dir, monkeypatch, tmp_path, capsys):
    monkeypatch.chdir(tmp_path)
    assert render.parse([str(run_dir)]).out == run_dir / "video_test_argmax_3.mp4"
    args = render.parse([str(run_dir), "--world", "forest", "--stochastic", "--seed-index", "2"])
    assert not args.deterministic and args.seed_index == 2
    assert args.out == run_dir / "video_world-forest_test_sampled_3_seed2.mp4"
    # a shipped policy or a baseline: the working directory, never the installed package
    args = render.parse(["pretrained:fast", "--episodes", "2", "--eval-key", "5"])
    assert (
        args.out == pathlib.Path("video_pretrained-fast_test_argmax_2_key5.mp4")
        and args.eval_key == 5
    )
    assert render.parse(["--policy", "greedy"]).out == pathlib.Path("video_greedy_test_3.mp4")
    assert render.parse(["--policy", "greedy", "--out", "v.gif"]).out == pathlib.Path("v.gif")
    capsys.readouterr()
    assert render.parse(["--policy", "greedy", "--seed", "4"]).eval_key == 4  # deprecated
    assert "--seed is deprecated; use --eval-key" in capsys.readouterr().err


def test_depth_inset_near_is_bright():
    frame = np.zeros((120, 160, 3), np.uint8)
    depth = np.full((9, 12), 10.0)
    depth[0, 0] = 0.0
    out = rendering.depth_inset(frame, depth, 10.0, 4)
    assert out[6, -6 - 48, 0] == 255  # pixel (0, 0) of the inset: nearest, white
    assert out[6 + 35, -7, 0] == 0  # a far pixel: black


def test_inset_scale_keeps_a_camera_image_legible_and_inside_the_frame():
    """9x12 in the default 640x480 frame: 12 pixels a depth pixel, as before; a 64x64 camera
    image: 2 (a 128x128 inset, each depth pixel a 2x2 block); a small frame: fewer, never 0,
    and the inset still fits."""
    assert rendering.inset_scale_for(640, 480, (9, 12), 12) == 12
    assert rendering.inset_scale_for(160, 120, (9, 12), 12) == 3  # test_render_cli's frame
    assert rendering.inset_scale_for(640, 480, (64, 64), 12) == 2
    assert rendering.inset_scale_for(640, 480, (48, 64), 12) == 2
    assert rendering.inset_scale_for(160, 120, (64, 64), 12) == 1
    depth = np.full((64, 64), 10.0)
    depth[10:20, 30:34] = 2.0  # a near pillar
    frame = np.zeros((480, 640, 3), np.uint8)
    out = rendering.depth_inset(
        frame, depth, 10.0, rendering.inset_scale_for(640, 480, (64, 64), 12)
    )
    inset = out[6 : 6 + 128, -6 - 128 : -6, 0]
    np.testing.assert_array_equal(inset[::2, ::2], inset[1::2, 1::2])  # 2x2 blocks
    assert (inset[::2, ::2] > 0).sum() == 40 and inset[2 * 15, 2 * 31] == 204  # 255 * (1 - 0.2)
    small = rendering.depth_inset(np.zeros((120, 160, 3), np.uint8), depth, 10.0, 1)
    assert small.shape == (120, 160, 3)
