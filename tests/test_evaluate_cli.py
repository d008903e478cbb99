"""`python -m uav_rl.evaluate`: default output names that never touch the eval.json training
wrote, `--step` and `--seed-index`, and the flags it shares with render and plot. The run
directory is made, not trained (a config.json and two checkpoints of random params, as in
tests/test_export.py), and the episodes are stubbed: what is tested is which params, seed and
file the CLI picks; the episode runner has tests of its own."""

import dataclasses
import json
import pathlib
from types import SimpleNamespace

import jax
import numpy as np
import pytest

from uav_rl import evaluate, plot, render
from uav_rl.config import EnvConfig
from uav_rl.ppo import networks as nets
from uav_rl.ppo.config import PPOConfig, TrainConfig
from uav_rl.ppo.train import TrainState
from uav_rl.runs import checkpoint, loop
from uav_rl.runs import evaluate as run_evaluation
from uav_rl.runs.policies import load_params

CONFIG = TrainConfig(seed=7, num_seeds=2, ppo=PPOConfig(hidden_sizes=(8,)))
STEPS = (1, 2)
TRAINING_EVAL = '{"written by": "training"}\n'


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    run = tmp_path_factory.mktemp("runs") / "tiny"
    run.mkdir()
    env = EnvConfig()
    loop.write_config(run, CONFIG, None, SimpleNamespace(config=env))
    networks = nets.make_networks(env.num_actions, CONFIG.ppo.hidden_sizes)
    shapes = jax.eval_shape(lambda k: networks.init(k, env.obs_size), jax.random.PRNGKey(0))
    mngr = checkpoint.manager(run / "checkpoints")
    for step in STEPS:
        rng = np.random.default_rng(step)
        params = jax.tree.map(
            lambda x, rng=rng: rng.normal(size=(CONFIG.num_seeds, *x.shape)).astype(np.float32),
            shapes,
        )
        empty = {f.name: None for f in dataclasses.fields(TrainState)}
        state = TrainState(**{**empty, "params": params})
        checkpoint.save(mngr, step, state, {"wall_s": 0.0, "iteration": step}, config=CONFIG)
    mngr.close()
    rows = [{"iteration": 2, "seed": CONFIG.seed + s, "wall_s": 1.0} for s in range(2)]
    (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    (run / "eval.json").write_text(TRAINING_EVAL)
    return run


def test_default_out_names(run_dir, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = evaluate.parse([str(run_dir)])
    # no --step: None, and main reads the newest intact checkpoint (tests/runs/
    # test_corrupt_checkpoint.py), recorded as checkpoint_step (test_every_seed_of_the_newest...)
    assert args.out == run_dir / "eval_test_argmax_100.json" and args.step is None
    args = evaluate.parse([str(run_dir), "--world", "forest", "--stochastic", "--episodes", "7"])
    assert args.out == run_dir / "eval_world-forest_test_sampled_7.json" and not args.deterministic
    args = evaluate.parse([str(run_dir), "--split", "train", "--seed-index", "1", "--step", "1"])
    assert args.out == run_dir / "eval_train_argmax_100_seed1_step1.json"
    # a shipped policy: the working directory, never the installed package
    args = evaluate.parse(["pretrained:fast", "--world", "city", "--episodes", "10"])
    assert args.out == pathlib.Path("eval_pretrained-fast_world-city_test_argmax_10.json")


@pytest.mark.parametrize("out", ["eval.json", "./eval.json"])
def test_training_eval_json_is_never_the_output(run_dir, out, capsys):
    with pytest.raises(SystemExit) as e:
        evaluate.parse([str(run_dir), "--out", str(run_dir / out)])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is the evaluation training wrote" in err[0], err


@pytest.fixture
def fake_episodes(monkeypatch):
    """runs.evaluate.evaluate_params replaced by a recorder of what it was given."""
    calls = []

    def evaluate_params(networks, ppo, params, env, *, num_episodes, deterministic, seed, **kw):
        calls.append(SimpleNamespace(params=params, env=env))
        n = jax.tree.leaves(params)[0].shape[0]
        seeds = [seed + s for s in range(n)]
        return {"num_episodes": num_episodes, "deterministic": deterministic, "seeds": seeds}

    monkeypatch.setattr(run_evaluation, "evaluate_params", evaluate_params)
    return calls


def test_step_and_seed_index_pick_the_params(run_dir, fake_episodes, capsys):
    evaluate.main([str(run_dir), "--episodes", "3", "--seed-index", "1", "--step", "1"])
    out = run_dir / "eval_test_argmax_3_seed1_step1.json"
    assert f"wrote {out}" in capsys.readouterr().out
    result = json.loads(out.read_text())
    assert result["checkpoint_step"] == 1 and result["seed_index"] == 1
    assert result["seeds"] == [CONFIG.seed + 1] and result["num_episodes"] == 3
    assert [r["seed"] for r in result["training"]["per_seed"]] == [CONFIG.seed + 1]
    (call,) = fake_episodes
    want = load_params(run_dir, seed_index=1, step=1)
    jax.tree.map(lambda a, b: np.testing.assert_array_equal(a[0], b), call.params, want)
    assert (run_dir / "eval.json").read_text() == TRAINING_EVAL


def test_every_seed_of_the_newest_step_by_default(run_dir, fake_episodes):
    evaluate.main([str(run_dir), "--episodes", "2", "--world", "forest"])
    result = json.loads((run_dir / "eval_world-forest_test_argmax_2.json").read_text())
    assert result["checkpoint_step"] == 2 and result["seed_index"] is None
    assert result["seeds"] == [CONFIG.seed, CONFIG.seed + 1]
    (call,) = fake_episodes
    assert call.env.config.world.family == "forest" and call.env.config.split == "test"
    want = load_params(run_dir, seed_index=0, step=2)
    jax.tree.map(lambda a, b: np.testing.assert_array_equal(a[0], b), call.params, want)
    assert (run_dir / "eval.json").read_text() == TRAINING_EVAL


def test_one_vocabulary(run_dir, tmp_path, monkeypatch):
    """evaluate, render and plot take the same flags for the same things, into the run
    directory by default."""
    monkeypatch.chdir(tmp_path)
    common = ["--split", "train", "--world", "random", "--episodes", "4"]
    argv = [str(run_dir), *common, "--stochastic", "--seed-index", "1"]
    for cli, stem in ((evaluate, "eval"), (render, "video"), (plot, "trajectories")):
        args = cli.parse(argv)
        assert (args.split, args.world, args.episodes) == ("train", "random", 4), cli
        assert args.deterministic is False and args.seed_index == 1, cli
        assert args.out.parent == run_dir, cli
        assert args.out.stem == f"{stem}_world-random_train_sampled_4_seed1", cli
        assert cli.parse([str(run_dir), "--deterministic"]).deterministic is True
