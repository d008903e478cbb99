"""A conv-encoder run end to end on a tiny budget: `python -m uav_rl.train --preset camera` at a
16x16 image (2 iterations of 8 envs, episodes capped at 8 steps so that every iteration ends
some) trains, checkpoints and evaluates; it resumes bit for bit; `evaluate` (on the held-out
forest family, to --out), `plot`, `render` and `export` (ONNX parity) fly or convert it. It is
also the suite's CLI run on random worlds (tests/test_train_cli.py's is on the paper's map).
One run, trained in process, serves every test; the tools run in process too (render in a
subprocess, so that its GL backend is chosen before MuJoCo is imported)."""

import json
import re
import shutil
import subprocess
import sys

import jax
import numpy as np
import pytest

from uav_rl import evaluate as eval_cli
from uav_rl import plot as plot_cli
from uav_rl import train as train_cli
from uav_rl.config import EnvConfig
from uav_rl.ppo import networks as nets
from uav_rl.runs import checkpoint, policies
from uav_rl.runs.files import read_jsonl

from .test_render import gl_env

TINY_CNN = [
    "--preset", "camera",
    "--env.image-rows", "16", "--env.image-cols", "16", "--env.max-episode-steps", "8",
    "--cnn-channels", "4", "8", "--cnn-kernels", "4", "3", "--cnn-strides", "2", "1",
    "--hidden-sizes", "16",
    "--num-envs", "8", "--train-batch-size", "64", "--minibatch-size", "32",
    "--max-iterations", "2", "--checkpoint-every", "1", "--checkpoint-min-interval-s", "0",
    "--eval-episodes", "2", "--extra-eval-episodes", "0", "--no-eval-sampled",
]  # fmt: skip
"""16 -> 7 -> 5 pixels through the two conv layers: 5 x 5 x 8 = 200 features, with heading and
distance 202 inputs to the hidden layer."""


def resume_from_the_first_checkpoint(source, run):
    """A copy `run` of the 2-iteration run `source` cut back to its first checkpoint, then
    resumed: (its metrics.jsonl rows before, after), without their timings."""
    shutil.copytree(source, run)
    metrics = run / "metrics.jsonl"
    lines = metrics.read_text().splitlines()
    metrics.write_text(lines[0] + "\n")
    shutil.rmtree(run / "checkpoints" / "2")
    train_cli.main(["--resume", str(run)])

    def stable(line):
        return {k: v for k, v in json.loads(line).items() if k not in {"sps", "wall_s"}}

    return [stable(x) for x in lines], [stable(x) for x in metrics.read_text().splitlines()]


@pytest.fixture(scope="module")
def cnn_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "camera"
    train_cli.main([*TINY_CNN, "--out", str(out)])
    return out


@pytest.mark.slow
def test_a_camera_run_trains_checkpoints_and_evaluates(cnn_run):
    cfg = json.loads((cnn_run / "config.json").read_text())
    assert cfg["preset"] == "camera"
    env = cfg["env"]
    assert (env["image_rows"], env["image_cols"], env["world"]["family"]) == (16, 16, "random")
    assert cfg["train"]["max_iterations"] == 2  # the flag over the preset's 400
    made = policies.make_env_for(cnn_run).config
    assert made == EnvConfig.from_dict(env) and made.world.kind != "fixed"
    ppo = cfg["train"]["ppo"]
    assert (ppo["encoder"], ppo["cnn_channels"], ppo["cnn_kernels"]) == ("cnn", [4, 8], [4, 3])
    assert policies.load_config(cnn_run).ppo.cnn_strides == (2, 1)  # read back as tuples

    assert [r["iteration"] for r in read_jsonl(cnn_run / "metrics.jsonl")] == [1, 2]
    assert checkpoint.finalized_steps(cnn_run / "checkpoints") == [1, 2]
    params, _ = checkpoint.restore_params(cnn_run / "checkpoints")
    shapes = jax.tree.map(np.shape, params["policy"])
    assert shapes["Conv_0"]["kernel"] == (1, 4, 4, 1, 4)  # [seed, k, k, in, out]
    assert shapes["Conv_1"]["kernel"] == (1, 3, 3, 4, 8)
    assert shapes["Dense_0"]["kernel"] == (1, 5 * 5 * 8 + 2, 16)
    assert shapes["Dense_1"]["kernel"] == (1, 16, 15)

    ev = json.loads((cnn_run / "eval.json").read_text())
    assert ev["world"] == "random" and ev["split"] == "test" and ev["num_episodes"] == 2
    assert "sampled" not in ev  # --no-eval-sampled
    assert [r["deterministic"] for r in read_jsonl(cnn_run / "evaluations.jsonl")] == [True]

    policy = policies.load_policy(cnn_run)
    obs = {"depth": np.full((16, 16), 0.5, np.float32), "heading": 0.1, "distance": 12.0}
    assert 0 <= int(policy(obs, jax.random.PRNGKey(0))) < 15


@pytest.mark.slow
def test_a_camera_run_resumes_bit_for_bit(cnn_run, tmp_path):
    run = tmp_path / "camera"
    before, after = resume_from_the_first_checkpoint(cnn_run, run)
    assert after == before
    a, _ = checkpoint.restore_params(cnn_run / "checkpoints")
    b, _ = checkpoint.restore_params(run / "checkpoints")
    jax.tree.map(np.testing.assert_array_equal, a, b)


@pytest.mark.slow
def test_evaluate_and_plot_fly_a_camera_run(cnn_run, tmp_path, capsys):
    own = (cnn_run / "eval.json").read_text()
    out = tmp_path / "forest.json"
    eval_cli.main([str(cnn_run), "--world", "forest", "--episodes", "3", "--out", str(out)])
    ev = json.loads(out.read_text())
    assert ev["world"] == "forest" and ev["num_episodes"] == 3 and ev["checkpoint_step"] == 2
    assert ev["split"] == "test" and (cnn_run / "eval.json").read_text() == own  # untouched

    png = tmp_path / "flights.png"
    plot_cli.main([str(cnn_run), "--episodes", "2", "--out", str(png)])
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert "/2 goals; wrote" in capsys.readouterr().out


@pytest.mark.slow
def test_render_insets_a_camera_runs_depth_image(cnn_run, tmp_path):
    """One episode as a GIF (every frame kept as drawn): a 16x16 image in a 160x120 frame is
    inset at 2 pixels a depth pixel, 32x32 in the top-right corner inside its white border."""
    from PIL import Image

    out = tmp_path / "camera.gif"
    cmd = [
        sys.executable, "-m", "uav_rl.render", str(cnn_run), "--episodes", "1",
        "--width", "160", "--height", "120", "--out", str(out),
    ]  # fmt: skip
    res = subprocess.run(cmd, env=gl_env(), capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    (steps,) = re.findall(r"episode 0: \w+ after (\d+) steps", res.stdout)
    with Image.open(out) as im:
        assert im.size == (160, 120) and im.n_frames == int(steps) + 1 <= 9
        frame = np.asarray(im.convert("RGB"))
    border = frame[4 : 8 + 32, -8 - 32 : -4]
    assert (border[0] == 255).all() and (border[:, 0] == 255).all()  # the white border
    inset = frame[6 : 6 + 32, -6 - 32 : -6, 0].astype(int)
    assert np.array_equal(inset[::2, ::2], inset[1::2, 1::2])  # 2x2 blocks
    assert inset.std() > 1  # a depth image (the floor near, the rest far), not a blank


@pytest.mark.slow
def test_export_a_camera_run_with_onnx_parity(cnn_run, tmp_path):
    pytest.importorskip("jax2onnx")
    ort = pytest.importorskip("onnxruntime")
    from uav_rl import export

    out = tmp_path / "camera.onnx"
    export.main([str(cnn_run), "--out", str(out)])
    env = policies.load_env_config(cnn_run)
    config = policies.load_config(cnn_run)
    networks = policies.networks_for(config.ppo, env.num_actions, nets.image_shape(env))
    rng = np.random.default_rng(0)
    flat = rng.uniform(0, 1, (32, env.obs_size)).astype(np.float32)
    want = np.asarray(networks.logits(policies.load_params(cnn_run), flat))
    session = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    got = session.run([export.OUTPUT], {export.INPUT: flat})[0]
    assert got.shape == (32, 15) and np.abs(got - want).max() < 1e-5
