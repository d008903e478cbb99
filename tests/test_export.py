"""`python -m uav_rl.export` writes the policy network as ONNX whose logits are the JAX
network's, with metadata that lays out the observation and names the actions; bad input exits
2 with one line and writes nothing. The run directory is made, not trained: a config.json and
two checkpoints of random params, written by the run layer's own functions."""

import dataclasses
import json
import pathlib
from types import SimpleNamespace

import jax
import numpy as np
import pytest

from uav_rl import export
from uav_rl.config import EnvConfig
from uav_rl.ppo import networks as nets
from uav_rl.ppo.config import PPOConfig, TrainConfig
from uav_rl.ppo.train import TrainState
from uav_rl.runs import checkpoint, loop
from uav_rl.runs.policies import load_params

pytest.importorskip("jax2onnx")
onnx = pytest.importorskip("onnx")
ort = pytest.importorskip("onnxruntime")

ENV = EnvConfig(obs_prev_action=True)  # every observation field
CONFIG = TrainConfig(num_seeds=2, ppo=PPOConfig(hidden_sizes=(32, 32)))  # a square kernel
STEPS = (1, 2)
BATCH = 64
SCALE = CONFIG.ppo.distance_scale_m


def _params(seed: int):
    """[S]-stacked policy/value params of the networks' tree, drawn at O(1) scale (non-zero
    biases, logits far above the tolerance) with numpy: no compile."""
    networks = nets.make_networks(ENV.num_actions, CONFIG.ppo.hidden_sizes)
    shapes = jax.eval_shape(lambda k: networks.init(k, ENV.obs_size), jax.random.PRNGKey(0))
    rng = np.random.default_rng(seed)
    return jax.tree.map(
        lambda x: rng.normal(0, 0.3, (CONFIG.num_seeds, *x.shape)).astype(np.float32), shapes
    )


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    run = tmp_path_factory.mktemp("runs") / "tiny"
    run.mkdir()
    loop.write_config(run, CONFIG, None, SimpleNamespace(config=ENV))
    mngr = checkpoint.manager(run / "checkpoints")
    for step in STEPS:
        # export reads only the params; the rest of the state stays empty
        empty = {f.name: None for f in dataclasses.fields(TrainState)}
        state = TrainState(**{**empty, "params": _params(step)})
        checkpoint.save(mngr, step, state, {"wall_s": 0.0, "iteration": step}, config=CONFIG)
    mngr.close()
    return run


@pytest.fixture(scope="module")
def exported(run_dir, tmp_path_factory):
    """Seed index 1 of the newest checkpoint, through the CLI."""
    out = tmp_path_factory.mktemp("onnx") / "policy.onnx"
    export.main([str(run_dir), "--out", str(out), "--seed-index", "1"])
    return out


def _observations(n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """n random observation dicts of ENV's env, batched [n]."""
    return {
        "depth": rng.uniform(0, 1, (n, ENV.image_rows, ENV.image_cols)).astype(np.float32),
        "heading": rng.uniform(-np.pi, np.pi, n).astype(np.float32),
        "distance": rng.uniform(0, 40, n).astype(np.float32),
        "prev_action": np.eye(ENV.num_actions, dtype=np.float32)[rng.integers(0, 15, n)],
    }


def _jax_logits(run_dir, flat, seed_index, step=None):
    networks = nets.make_networks(ENV.num_actions, CONFIG.ppo.hidden_sizes)
    return np.asarray(networks.logits(load_params(run_dir, seed_index, step), flat))


def _onnx_logits(path, flat):
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return session.run([export.OUTPUT], {export.INPUT: np.asarray(flat)})[0]


def test_logits_equal_the_jax_network(run_dir, exported):
    flat = nets.flatten_obs(_observations(BATCH, np.random.default_rng(0)), SCALE)
    want = _jax_logits(run_dir, flat, seed_index=1)
    got = _onnx_logits(exported, flat)
    assert got.shape == (BATCH, ENV.num_actions) and got.dtype == np.float32
    assert np.abs(got - want).max() < 1e-5
    assert np.abs(want).max() > 0.1  # logits large enough for the tolerance to mean something
    assert np.abs(_onnx_logits(exported, flat[:1]) - want[:1]).max() < 1e-5  # dynamic batch
    other_seed = _jax_logits(run_dir, flat, seed_index=0)
    assert np.abs(got - other_seed).max() > 1e-2


def test_metadata_lays_out_the_observation_and_names_the_actions(run_dir, exported):
    model = onnx.load(str(exported))
    meta = {k: json.loads(v) for k, v in export.onnx_meta(model).items()}
    assert set(meta) == {"observation_layout", "action_table", "provenance"}

    table = meta["action_table"]
    assert len(table) == 15 and [a["index"] for a in table] == list(range(15))
    fwd, yaw = np.meshgrid(ENV.forward_speeds_m_s, ENV.yaw_rates_rad_s, indexing="ij")
    np.testing.assert_array_equal([a["forward_speed_m_s"] for a in table], fwd.ravel())
    np.testing.assert_array_equal([a["yaw_rate_rad_s"] for a in table], yaw.ravel())

    layout = meta["observation_layout"]
    assert (
        layout["size"]
        == ENV.obs_size
        == model.graph.input[0].type.tensor_type.shape.dim[1].dim_value
    )
    obs = _observations(8, np.random.default_rng(1))
    flat = np.asarray(nets.flatten_obs(obs, SCALE))
    names = [f["name"] for f in layout["fields"]]
    assert names == ["depth", "heading", "distance", "prev_action"]
    for f in layout["fields"]:
        part = flat[:, f["offset"] : f["offset"] + f["size"]]
        assert list(obs[f["name"]].shape[1:]) == f["shape"]
        np.testing.assert_allclose(part, obs[f["name"]].reshape(8, -1) * f["scale"], rtol=1e-6)
    assert layout["fields"][2]["scale"] == pytest.approx(1 / SCALE)

    prov = meta["provenance"]
    assert prov["source"] == str(run_dir) and prov["step"] == STEPS[-1]
    assert prov["seed_index"] == 1 and prov["uav_rl"] and prov["commit"]
    assert prov["run_provenance"]["commit"]  # the training run's own record


def test_paper_layout():
    fields = export.observation_layout(EnvConfig(), PPOConfig())["fields"]
    got = [(f["name"], f["offset"], f["shape"]) for f in fields]
    assert got == [("depth", 0, [9, 12]), ("heading", 108, []), ("distance", 109, [])]


def test_step_flag_picks_the_checkpoint(run_dir, tmp_path):
    out = tmp_path / "old.onnx"
    export.main([str(run_dir), "--out", str(out), "--step", str(STEPS[0])])
    flat = nets.flatten_obs(_observations(BATCH, np.random.default_rng(2)), SCALE)
    want = _jax_logits(run_dir, flat, seed_index=0, step=STEPS[0])
    assert np.abs(_onnx_logits(out, flat) - want).max() < 1e-5
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.onnx"]  # no temporary left


@pytest.mark.parametrize("case", ["missing", "no_checkpoints", "pretrained", "seed_index", "step"])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(case, run_dir, tmp_path, capsys):
    bare = tmp_path / "bare"
    bare.mkdir()
    (bare / "config.json").write_text((run_dir / "config.json").read_text())
    out = tmp_path / "policy.onnx"
    argv = {
        "missing": [str(tmp_path / "nope")],
        "no_checkpoints": [str(bare)],
        "pretrained": ["pretrained:no_such_policy"],
        "seed_index": [str(run_dir), "--seed-index", "2"],
        "step": [str(run_dir), "--step", "7"],
    }[case]
    with pytest.raises(SystemExit) as e:
        export.main([*argv, "--out", str(out)])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith(f"{export.PROG}: error: ") and "Traceback" not in err
    assert not out.exists()


CNN_ENV = EnvConfig(image_rows=16, image_cols=12, obs_prev_action=True)  # rows != cols
CNN_CONFIG = TrainConfig(
    ppo=PPOConfig(
        encoder="cnn", cnn_channels=(4, 8), cnn_kernels=(4, 3), cnn_strides=(2, 1),
        hidden_sizes=(16,),
    )
)  # fmt: skip


def _cnn_run(root, config: TrainConfig, params) -> pathlib.Path:
    run = root / "cnn"
    run.mkdir()
    loop.write_config(run, config, "camera", SimpleNamespace(config=CNN_ENV))
    mngr = checkpoint.manager(run / "checkpoints")
    empty = {f.name: None for f in dataclasses.fields(TrainState)}
    state = TrainState(**{**empty, "params": params})
    checkpoint.save(mngr, 1, state, {"wall_s": 0.0, "iteration": 1}, config=config)
    mngr.close()
    return run


def _cnn_params(ppo: PPOConfig, seed: int):
    """[1]-stacked params of the cnn networks of `ppo` on CNN_ENV, at O(1) scale."""
    networks = nets.networks_for(ppo, CNN_ENV.num_actions, (16, 12))
    shapes = jax.eval_shape(lambda k: networks.init(k, CNN_ENV.obs_size), jax.random.PRNGKey(0))
    rng = np.random.default_rng(seed)
    return jax.tree.map(lambda x: rng.normal(0, 0.3, (1, *x.shape)).astype(np.float32), shapes)


def test_a_cnn_policy_exports_with_the_jax_networks_logits(tmp_path, capsys):
    """The cnn encoder's graph (Conv, Relu, the image sliced and reshaped from the flat
    observation) gives the JAX network's logits on a 16x12 image with the previous action,
    for any batch; the provenance names the encoder and its layers."""
    run = _cnn_run(tmp_path, CNN_CONFIG, _cnn_params(CNN_CONFIG.ppo, 0))
    out = tmp_path / "cnn.onnx"
    export.main([str(run), "--out", str(out)])
    assert capsys.readouterr().err == ""  # no warning lines from the conversion
    model = onnx.load(str(out))
    assert {"Conv", "Relu", "Tanh", "Gemm"} <= {n.op_type for n in model.graph.node}
    rng = np.random.default_rng(3)
    obs = {
        "depth": rng.uniform(0, 1, (BATCH, 16, 12)).astype(np.float32),
        "heading": rng.uniform(-np.pi, np.pi, BATCH).astype(np.float32),
        "distance": rng.uniform(0, 40, BATCH).astype(np.float32),
        "prev_action": np.eye(15, dtype=np.float32)[rng.integers(0, 15, BATCH)],
    }
    flat = np.asarray(nets.flatten_obs(obs, SCALE))
    networks = nets.networks_for(CNN_CONFIG.ppo, 15, (16, 12))
    want = np.asarray(networks.logits(load_params(run), flat))
    got = _onnx_logits(out, flat)
    assert got.shape == (BATCH, 15) and np.abs(got - want).max() < 1e-5
    assert np.abs(want).max() > 0.1
    assert np.abs(_onnx_logits(out, flat[:1]) - want[:1]).max() < 1e-5
    meta = {k: json.loads(v) for k, v in export.onnx_meta(model).items()}
    assert meta["observation_layout"]["size"] == 16 * 12 + 2 + 15
    prov = meta["provenance"]
    assert (prov["encoder"], prov["hidden_sizes"], prov["cnn_channels"]) == ("cnn", [16], [4, 8])
    assert (prov["cnn_kernels"], prov["cnn_strides"]) == ([4, 3], [2, 1])


def test_params_of_another_network_exit_2_naming_the_layer(tmp_path, capsys):
    """Params whose conv layers are not the config's (another run's checkpoint) are one line
    naming the first leaf that differs, before anything is converted."""
    other = dataclasses.replace(CNN_CONFIG.ppo, cnn_channels=(4, 6))
    run = _cnn_run(tmp_path, CNN_CONFIG, _cnn_params(other, 0))
    out = tmp_path / "cnn.onnx"
    with pytest.raises(SystemExit) as e:
        export.main([str(run), "--out", str(out)])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "the params' ['Conv_1']['bias'] is (6,)" in err[0], err
    assert "16x12 image" in err[0] and "needs (8,)" in err[0] and not out.exists()
