"""A recurrent (GRU) run end to end on a tiny budget: `python -m uav_rl.train --preset fast
--memory gru` (2 iterations of 8 envs x 8 steps, episodes capped at 8 steps) trains,
checkpoints its hidden state and evaluates; it resumes bit for bit; `run_episodes` carries the
hidden state through an episode as a step-by-step replay of `load_policy`'s `RecurrentPolicy`
does; `evaluate` and `plot` fly it and `export` converts it (ONNX parity over steps with the
hidden state fed back). `render` flies its episodes through the same `policy_source` and
`run_episodes` as `plot` (tests/test_render.py tests the video itself). One run, trained in
process, serves every test."""

import json

import jax
import numpy as np
import pytest

from tests.test_cnn_run import resume_from_the_first_checkpoint
from uav_rl import evaluate as eval_cli
from uav_rl import evaluation
from uav_rl import plot as plot_cli
from uav_rl import train as train_cli
from uav_rl.ppo import networks as nets
from uav_rl.runs import checkpoint, policies
from uav_rl.runs.files import read_jsonl

GRU = 8
TINY_GRU = [
    "--preset", "fast", "--memory", "gru", "--gru-size", str(GRU), "--hidden-sizes", "16",
    "--env.max-episode-steps", "8",
    "--num-envs", "8", "--train-batch-size", "64", "--minibatch-size", "32",
    "--max-iterations", "2", "--checkpoint-every", "1", "--checkpoint-min-interval-s", "0",
    "--eval-episodes", "2", "--extra-eval-episodes", "0", "--no-eval-sampled",
]  # fmt: skip
"""8-step sequences of 8 envs: a 32-step minibatch is 4 whole sequences, 2 an epoch."""


@pytest.fixture(scope="module")
def gru_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "gru"
    train_cli.main([*TINY_GRU, "--out", str(out)])
    return out


@pytest.mark.slow
def test_a_gru_run_trains_checkpoints_and_evaluates(gru_run):
    ppo = json.loads((gru_run / "config.json").read_text())["train"]["ppo"]
    assert (ppo["memory"], ppo["gru_size"]) == ("gru", GRU)
    assert policies.load_config(gru_run).ppo.memory == "gru"
    assert [r["iteration"] for r in read_jsonl(gru_run / "metrics.jsonl")] == [1, 2]
    params, _ = checkpoint.restore_params(gru_run / "checkpoints")
    shapes = jax.tree.map(np.shape, params["policy"])
    assert shapes["GRUCell_0"]["hr"]["kernel"] == (1, GRU, GRU)  # [seed, G, G]
    assert shapes["Dense_1"]["kernel"] == (1, GRU, 15)
    state = checkpoint.restore_arrays(gru_run / "checkpoints")
    hidden = {k: v for k, v in state.items() if k.startswith(".hidden")}
    assert {k: v.shape for k, v in hidden.items()} == {
        ".hidden['policy']": (1, 8, GRU),
        ".hidden['value']": (1, 8, GRU),
    }
    assert json.loads((gru_run / "eval.json").read_text())["num_episodes"] == 2


@pytest.mark.slow
def test_a_gru_run_resumes_bit_for_bit(gru_run, tmp_path):
    run = tmp_path / "gru"
    before, after = resume_from_the_first_checkpoint(gru_run, run)
    assert after == before
    a = checkpoint.restore_arrays(gru_run / "checkpoints")
    b = checkpoint.restore_arrays(run / "checkpoints")
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@pytest.mark.slow
def test_episodes_carry_the_hidden_state_as_a_step_by_step_replay(gru_run):
    """`run_episodes` with the run's act (an `evaluation.StatefulAct`) flies the trajectories
    that `load_policy`'s `RecurrentPolicy`, its hidden state handed from step to step by hand,
    flies on the same episodes; and the hidden state changes the action somewhere (a policy
    fed zeros each step acts otherwise)."""
    env = policies.make_env_for(gru_run, split="test")
    source = policies.policy_source(gru_run, env)
    assert isinstance(source.act, evaluation.StatefulAct)
    key = jax.random.key(evaluation.EVAL_KEY)
    # what `plot` runs (record_trajectory): the test after it finds this compiled
    eps = evaluation.run_episodes(env, source.act, key, 2, True, **source.episode_kwargs)
    policy = policies.load_policy(gru_run)
    assert isinstance(policy, policies.RecurrentPolicy)
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    forgets = 0
    for i in range(2):
        reset_key, act_key = jax.random.split(jax.random.fold_in(key, i))
        state, h = reset(reset_key), policy.initial_carry()
        for t in range(int(eps["length"][i])):
            k = jax.random.fold_in(act_key, t)
            h_next, a = policy.apply(h, state.obs, k)
            forgets += int(policy.apply(policy.initial_carry(), state.obs, k)[1] != a)
            state, h = step(state, a), h_next
            np.testing.assert_allclose(eps["qpos"][i, t + 1], state.data.qpos, atol=1e-4)
        assert bool(state.done)
    assert forgets > 0


@pytest.mark.slow
def test_evaluate_and_plot_fly_a_gru_run(gru_run, tmp_path, capsys):
    """The CLIs on the run's own test split (the programs the run's evaluation and the replay
    above compiled)."""
    out = tmp_path / "eval.json"
    eval_cli.main([str(gru_run), "--episodes", "3", "--out", str(out)])
    ev = json.loads(out.read_text())
    assert ev["split"] == "test" and ev["num_episodes"] == 3 and ev["checkpoint_step"] == 2
    png = tmp_path / "flights.png"
    plot_cli.main([str(gru_run), "--episodes", "2", "--out", str(png)])
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert "/2 goals; wrote" in capsys.readouterr().out


@pytest.mark.slow
def test_export_a_gru_run_with_onnx_parity(gru_run, tmp_path):
    """The ONNX model is one step with the hidden state in and out: fed back over 5 steps from
    zeros, its logits and hidden states are the policy network's."""
    pytest.importorskip("jax2onnx")
    onnx = pytest.importorskip("onnx")
    ort = pytest.importorskip("onnxruntime")
    from uav_rl import export

    out = tmp_path / "gru.onnx"
    export.main([str(gru_run), "--out", str(out)])
    env = policies.load_env_config(gru_run)
    config = policies.load_config(gru_run)
    networks = policies.networks_for(config.ppo, env.num_actions, nets.image_shape(env))
    params = policies.load_params(gru_run)
    session = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    meta = json.loads(export.onnx_meta(onnx.load(str(out)))["provenance"])
    assert (meta["memory"]["hidden_size"], meta["memory"]["input"]) == (GRU, export.HIDDEN_IN)
    rng = np.random.default_rng(0)
    h = h_onnx = np.zeros((4, GRU), np.float32)
    for _ in range(5):
        flat = rng.uniform(0, 1, (4, env.obs_size)).astype(np.float32)
        h, want = networks.logits_step(params, h, flat)
        got, h_onnx = session.run(
            [export.OUTPUT, export.HIDDEN_OUT], {export.INPUT: flat, export.HIDDEN_IN: h_onnx}
        )
        assert got.shape == (4, 15)
        assert np.abs(got - np.asarray(want)).max() < 1e-5
        assert np.abs(h_onnx - np.asarray(h)).max() < 1e-5
    assert np.abs(h_onnx).max() > 0.01  # a hidden state that moved
