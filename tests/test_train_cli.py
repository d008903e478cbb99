"""`python -m uav_rl.train` / `uav_rl.evaluate` end to end on a tiny budget: every file of the
run directory, resuming, evaluating, loading the policy; bad flags exit 2 with one line."""

import json
import shutil
import subprocess
import sys

import jax
import jax.numpy as jp
import numpy as np
import pytest

from uav_rl import evaluate as eval_cli
from uav_rl import train as train_cli
from uav_rl.config import EnvConfig
from uav_rl.policy import load_policy, make_env_for

TINY = [
    "--num-envs", "4",
    "--train-batch-size", "256",
    "--num-sgd-epochs", "1",
    "--minibatch-size", "64",
    "--checkpoint-every", "1",
    "--eval-episodes", "3",
    "--extra-eval-episodes", "2",
    "--no-eval-sampled",
]  # fmt: skip
METRIC_KEYS = {
    "iteration", "env_steps", "episodes", "mean_return", "goal_rate", "collision_rate",
    "timeout_rate", "mean_episode_length", "policy_loss", "vf_loss", "kl", "kl_coeff", "entropy",
    "sps", "wall_s", "seed", "stop_reason", "batch_steps",
}  # fmt: skip


def run_module(module, *args, env=None, timeout=600):
    return subprocess.run(
        [sys.executable, "-m", module, *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory, cache_env):
    out = tmp_path_factory.mktemp("runs") / "smoke"
    proc = run_module("uav_rl.train", "--out", out, "--max-iterations", "2", *TINY, env=cache_env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("iter ")]
    assert len(lines) == 2 and "steps/s" in lines[0] and "goal" in lines[0]
    return out


@pytest.mark.slow
def test_run_directory(run_dir):
    cfg = json.loads((run_dir / "config.json").read_text())
    assert {"preset", "train", "env", "provenance"} <= set(cfg)
    assert cfg["preset"] == "paper" and cfg["train"]["num_envs"] == 4
    assert cfg["train"]["ppo"]["lr"] == 5e-5

    records = [json.loads(x) for x in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in records] == [1, 2]
    assert all(METRIC_KEYS <= set(r) for r in records)
    assert records[1]["env_steps"] > records[0]["env_steps"] > 0
    assert records[0]["stop_reason"] is None and records[1]["stop_reason"] == "max_iterations"
    assert all(r["batch_steps"] >= 256 for r in records)

    steps = sorted(int(p.name) for p in (run_dir / "checkpoints").iterdir() if p.name.isdigit())
    assert steps == [1, 2]

    ev = json.loads((run_dir / "eval.json").read_text())
    for k in ("goal_rate", "collision_rate", "timeout_rate", "spl"):
        assert 0.0 <= ev[k] <= 1.0
    for k in ("goal_rate_ci95", "collision_rate_ci95", "timeout_rate_ci95"):
        lo, hi = ev[k]
        assert 0.0 <= lo <= hi <= 1.0
    assert ev["num_episodes"] == 5 and ev["split"] == "test" and ev["deterministic"]
    assert ev["sets"]["first"]["num_episodes"] == 3 and ev["sets"]["extra"]["num_episodes"] == 2
    assert ev["training"]["per_seed"][0]["stop_reason"] == "max_iterations"
    assert "sampled" not in ev  # --no-eval-sampled

    png = (run_dir / "curves.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


@pytest.mark.slow
def test_resume_evaluate_and_load(run_dir, cache_env):
    # Drop the last checkpoint and its metrics line: resuming from iteration 1 must give the
    # same iteration 2 (same config, so the persistent XLA cache serves the compiled step).
    metrics = run_dir / "metrics.jsonl"
    before = metrics.read_text().splitlines()
    metrics.write_text(before[0] + "\n")
    shutil.rmtree(run_dir / "checkpoints" / "2")
    proc = run_module("uav_rl.train", "--resume", run_dir, env=cache_env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "resumed" in proc.stdout and "at iteration 1" in proc.stdout
    after = [json.loads(x) for x in metrics.read_text().splitlines()]
    first = json.loads(before[1])
    assert [r["iteration"] for r in after] == [1, 2]
    volatile = {"sps", "wall_s"}
    assert {k: v for k, v in after[1].items() if k not in volatile} == {
        k: v for k, v in first.items() if k not in volatile
    }

    trained = (run_dir / "eval.json").read_text()
    proc = run_module("uav_rl.evaluate", run_dir, "--episodes", "5", env=cache_env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ev = json.loads((run_dir / "eval_test_argmax_5.json").read_text())
    assert ev["num_episodes"] == 5 and ev["deterministic"] and ev["split"] == "test"
    assert ev["checkpoint_step"] == 2
    assert (run_dir / "eval.json").read_text() == trained  # training's, never overwritten
    assert eval_cli.parse([str(run_dir), "--stochastic"]).deterministic is False

    policy = load_policy(run_dir)
    obs = {"depth": jp.ones((6, 9, 12)) * 0.5, "heading": jp.zeros(6), "distance": jp.ones(6)}
    actions = jax.vmap(policy)(obs, jax.random.split(jax.random.PRNGKey(0), 6))
    assert actions.dtype == jp.int32 and actions.shape == (6,)
    assert np.all((np.asarray(actions) >= 0) & (np.asarray(actions) < 15))
    assert np.all(actions == actions[0])  # argmax: the same observation, the same action
    one = policy({k: v[0] for k, v in obs.items()}, jax.random.PRNGKey(1))
    assert one.shape == () and int(one) == int(actions[0])
    sampled = load_policy(run_dir, deterministic=False)
    assert sampled({k: v[0] for k, v in obs.items()}, jax.random.PRNGKey(2)).shape == ()


def test_evaluate_bad_flags(tmp_path, capsys):
    for argv, name in [
        ([str(tmp_path)], "RUN_DIR"),
        ([str(tmp_path), "--episodes", "0"], "--episodes"),
    ]:
        with pytest.raises(SystemExit) as e:
            eval_cli.parse(argv)
        assert e.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and name in err[0], err


@pytest.mark.parametrize(
    ("argv", "names"),
    [
        (["--preset", "slow"], ["--preset", "paper", "fast"]),
        (["--num-envs", "-3"], ["--num-envs", "> 0"]),
    ],
)
def test_bad_flags_exit_2_with_one_line(argv, names):
    proc = run_module("uav_rl.train", *argv, timeout=120)
    assert proc.returncode == 2
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in proc.stderr
    assert all(n in err[0] for n in names), err[0]


@pytest.mark.parametrize(
    ("argv", "names"),
    [
        (["--max-iterations", "0"], ["--max-iterations", "> 0"]),
        (["--train-batch-size", "-1"], ["--train-batch-size"]),
        (["--lr", "-1"], ["--lr", "> 0"]),
        (["--batch-mode", "x"], ["--batch-mode", "complete_episodes", "truncate_episodes"]),
        (["--num-envs", "many"], ["--num-envs"]),
        (["--no-such-flag"], ["--no-such-flag"]),
        (["--preset", "fast", "--num-envs", "1000"], ["--train-batch-size", "multiple"]),
        (["--minibatch-size", "20000"], ["--minibatch-size", "<= train_batch_size"]),
    ],
)
def test_bad_flags_in_process(argv, names, capsys):
    with pytest.raises(SystemExit) as e:
        train_cli.parse(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and all(n in err[0] for n in names), err


def test_flags_override_the_preset():
    args = train_cli.parse(
        ["--preset", "fast", "--num-envs", "2048", "--lr", "1e-3", "--seed", "3"]
    )
    assert args.preset == "fast" and args.config.num_envs == 2048 and args.config.seed == 3
    assert args.config.ppo.lr == 1e-3 and args.config.batch_mode == "truncate_episodes"
    assert train_cli.parse([]).config == train_cli.preset("paper")


@pytest.mark.slow
def test_train_on_random_worlds_and_evaluate_on_a_held_out_family(tmp_path, cache_env):
    """`--world random` trains on sampled worlds, config.json records the env, and evaluate
    flies a family the run never saw, writing to --out and leaving eval.json alone."""
    out = tmp_path / "worlds"
    tiny = [a for a in TINY if a not in ("--extra-eval-episodes", "2")]
    proc = run_module(
        "uav_rl.train", "--world", "random", "--out", out, "--max-iterations", "1",
        *tiny, "--extra-eval-episodes", "0", env=cache_env,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["preset"] == "worlds" and cfg["env"]["world"]["family"] == "random"
    assert cfg["train"]["max_iterations"] == 1  # the flag over the preset's 400
    env = make_env_for(out)
    assert env.config == EnvConfig.from_dict(cfg["env"]) and not env.worlds.fixed
    own = json.loads((out / "eval.json").read_text())
    assert own["world"] == "random" and own["num_episodes"] == 3

    f = tmp_path / "forest.json"
    proc = run_module(
        "uav_rl.evaluate", out, "--world", "forest", "--episodes", "4", "--out", f, env=cache_env
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    ev = json.loads(f.read_text())
    assert ev["world"] == "forest" and ev["split"] == "test" and ev["num_episodes"] == 4
    assert json.loads((out / "eval.json").read_text()) == own  # untouched


def test_unknown_world_exits_2_with_one_line(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        train_cli.parse(["--world", "moon"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--world must be one of" in err[0] and "random" in err[0], err
    assert train_cli.parse(["--world", "random"]).preset == "worlds"
    assert train_cli.parse(["--world", "random", "--preset", "fast"]).preset == "fast"
