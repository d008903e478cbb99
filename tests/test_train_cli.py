"""`python -m uav_rl.train` / `uav_rl.evaluate` end to end on a tiny budget: every file of the
run directory of a two-seed run evaluated with argmax and sampled actions, resuming, evaluating,
loading each seed's policy. Bad flags exit 2 with one line (in process here;
tests/test_bad_input.py has the full table and a real process). A run on random worlds,
evaluated on a family it never saw, is tests/test_cnn_run.py's (the camera preset, whose
learner and env are `--world random`'s but for the encoder and the image)."""

import json
import re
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
from uav_rl.runs import checkpoint
from uav_rl.runs.files import read_jsonl
from uav_rl.runs.policies import load_params, load_policy

from .conftest import unoptimised

TINY = [
    "--num-envs", "4",
    "--train-batch-size", "256",
    "--num-sgd-epochs", "1",
    "--minibatch-size", "64",
    "--checkpoint-every", "1",
    "--eval-episodes", "3",
    "--extra-eval-episodes", "2",
]  # fmt: skip
SEEDS = 2  # the shared run's: the seed axis through training, checkpoints, evaluation, loading
METRIC_KEYS = {
    "iteration", "env_steps", "episodes", "mean_return", "goal_rate", "collision_rate",
    "timeout_rate", "mean_episode_length", "policy_loss", "vf_loss", "kl", "kl_coeff", "entropy",
    "sps", "wall_s", "seed", "stop_reason", "batch_steps",
}  # fmt: skip


@pytest.fixture(scope="module")
def cli_env(cache_env):
    """The CLI processes' environment: the session's XLA cache, unoptimised XLA (a tiny run is
    mostly compiles)."""
    return unoptimised(cache_env)


def run_module(module, *args, env=None, timeout=600):
    return subprocess.run(
        [sys.executable, "-m", module, *map(str, args)],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
    )


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory, cli_env):
    """Two iterations of two seeds, evaluated with argmax and (the default) sampled actions."""
    out = tmp_path_factory.mktemp("runs") / "smoke"
    proc = run_module(
        "uav_rl.train", "--out", out, "--max-iterations", "2", "--num-seeds", SEEDS, *TINY,
        env=cli_env,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("iter ")]
    assert len(lines) == 2 and "steps/s" in lines[0] and "goal" in lines[0]
    assert all(f"seeds {SEEDS}/{SEEDS}" in ln for ln in lines)
    assert "(two programs at once; traced in" in proc.stdout  # the CLI's step: two programs
    # the test evaluation compiled and planned in a thread while training ran
    assert re.search(r"compiled the test evaluation in [\d.]+ s and planned", proc.stdout)
    return out


OUTCOME_RATES = ("goal_rate", "collision_rate", "timeout_rate", "nonfinite_rate")


def check_evaluation(ev, deterministic):
    """An eval.json section of the two-seed run: per-seed summaries of 3 + 2 test episodes of
    seeds 0 and 1, each with its outcome rates summing to 1, and their means at the top."""
    assert ev["deterministic"] is deterministic and ev["split"] == "test"
    per_seed = ev["per_seed"]
    assert [p["seed"] for p in per_seed] == list(range(SEEDS))
    for p in per_seed:
        assert p["num_episodes"] == 5
        assert p["sets"]["first"]["num_episodes"] == 3 and p["sets"]["extra"]["num_episodes"] == 2
        assert sum(p[k] for k in OUTCOME_RATES) == pytest.approx(1.0)
        for k in ("goal_rate_ci95", "collision_rate_ci95", "timeout_rate_ci95"):
            lo, hi = p[k]
            assert 0.0 <= lo <= p[k[: -len("_ci95")]] <= hi <= 1.0
    for k in (*OUTCOME_RATES, "spl"):
        assert ev[k] == pytest.approx(np.mean([p[k] for p in per_seed]))
        assert 0.0 <= ev[k] <= 1.0
    assert sum(ev[k] for k in OUTCOME_RATES) == pytest.approx(1.0)


@pytest.mark.slow
def test_run_directory(run_dir):
    cfg = json.loads((run_dir / "config.json").read_text())
    assert {"preset", "train", "env", "provenance"} <= set(cfg)
    assert cfg["preset"] == "paper" and cfg["train"]["num_envs"] == 4
    assert cfg["train"]["ppo"]["lr"] == 5e-5 and cfg["train"]["num_seeds"] == SEEDS
    assert cfg["train"]["eval_sampled"] is True  # the default

    records = [json.loads(x) for x in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert [(r["iteration"], r["seed"]) for r in records] == [(1, 0), (1, 1), (2, 0), (2, 1)]
    assert all(METRIC_KEYS <= set(r) for r in records)
    for first, second in zip(records[:SEEDS], records[SEEDS:], strict=True):
        assert second["env_steps"] > first["env_steps"] > 0
        assert first["stop_reason"] is None and second["stop_reason"] == "max_iterations"
    assert all(r["batch_steps"] >= 256 for r in records)
    assert records[0]["mean_return"] != records[1]["mean_return"]  # two seeds, two rollouts

    steps = sorted(int(p.name) for p in (run_dir / "checkpoints").iterdir() if p.name.isdigit())
    assert steps == [1, 2]
    params, _ = checkpoint.restore_params(run_dir / "checkpoints")
    assert {x.shape[0] for x in jax.tree.leaves(params)} == {SEEDS}  # a seed axis on every leaf
    seed0, seed1 = (jax.tree.leaves(jax.tree.map(lambda x, s=s: x[s], params)) for s in (0, 1))
    assert not all(np.array_equal(a, b) for a, b in zip(seed0, seed1, strict=True))

    ev = json.loads((run_dir / "eval.json").read_text())
    check_evaluation(ev, deterministic=True)
    check_evaluation(ev["sampled"], deterministic=False)
    training = ev["training"]["per_seed"]
    assert [(p["seed"], p["stop_reason"], p["iterations"]) for p in training] == [
        (s, "max_iterations", 2) for s in range(SEEDS)
    ]

    # evaluations.jsonl: one record per seed and mode, each eval.json's per-seed summary
    logged = read_jsonl(run_dir / "evaluations.jsonl")
    assert sorted((r["deterministic"], r["seed"]) for r in logged) == [
        (d, s) for d in (False, True) for s in range(SEEDS)
    ]
    for r in logged:
        section = ev if r["deterministic"] else ev["sampled"]
        summary = section["per_seed"][r["seed"]]
        assert r["event"] == "eval" and r["iteration"] == 2 and r["split"] == "test"
        assert {k: r[k] for k in OUTCOME_RATES} == {k: summary[k] for k in OUTCOME_RATES}

    png = (run_dir / "curves.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000


@pytest.mark.slow
def test_resume_evaluate_and_load(run_dir, cli_env):
    # Drop the last checkpoint and its metrics lines: resuming from iteration 1 must give both
    # seeds the same iteration 2 (same config, so the persistent XLA cache serves the compiled
    # step), and evaluate again, replacing evaluations.jsonl's records of it.
    metrics = run_dir / "metrics.jsonl"
    before = metrics.read_text().splitlines()
    metrics.write_text("".join(line + "\n" for line in before[:SEEDS]))
    shutil.rmtree(run_dir / "checkpoints" / "2")
    proc = run_module("uav_rl.train", "--resume", run_dir, env=cli_env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "resumed" in proc.stdout and "at iteration 1" in proc.stdout
    after = [json.loads(x) for x in metrics.read_text().splitlines()]
    assert [(r["iteration"], r["seed"]) for r in after] == [(1, 0), (1, 1), (2, 0), (2, 1)]
    volatile = {"sps", "wall_s"}
    stable = lambda r: {k: v for k, v in r.items() if k not in volatile}
    assert [stable(r) for r in after[SEEDS:]] == [stable(json.loads(x)) for x in before[SEEDS:]]
    assert len(read_jsonl(run_dir / "evaluations.jsonl")) == 2 * SEEDS

    trained = (run_dir / "eval.json").read_text()
    proc = run_module("uav_rl.evaluate", run_dir, "--episodes", "5", env=cli_env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ev = json.loads((run_dir / "eval_test_argmax_5.json").read_text())
    assert ev["deterministic"] and ev["split"] == "test" and ev["checkpoint_step"] == 2
    assert [(p["seed"], p["num_episodes"]) for p in ev["per_seed"]] == [(0, 5), (1, 5)]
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

    # each seed's own params; past the last seed, an error naming the range
    second = load_policy(run_dir, seed_index=1)
    assert second({k: v[0] for k, v in obs.items()}, jax.random.PRNGKey(1)).shape == ()
    params, _ = checkpoint.restore_params(run_dir / "checkpoints")
    for s in range(SEEDS):
        jax.tree.map(
            lambda a, b, s=s: np.testing.assert_array_equal(a[s], b),
            params,
            load_params(run_dir, seed_index=s),
        )
    with pytest.raises(ValueError, match=r"seed_index must be in \[0, 2\); got 2"):
        load_policy(run_dir, seed_index=SEEDS)


def test_evaluate_bad_flags(tmp_path, capsys):
    for argv, name in [
        ([str(tmp_path)], "RUN"),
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


def test_unknown_world_exits_2_with_one_line(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        train_cli.parse(["--world", "moon"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--world must be one of" in err[0] and "random" in err[0], err
    assert train_cli.parse(["--world", "random"]).preset == "worlds"
    assert train_cli.parse(["--world", "random", "--preset", "fast"]).preset == "fast"


def test_env_flags_reach_the_run_and_win_over_the_preset(tmp_path, monkeypatch):
    """`--env.FIELD` sets the env the run trains on (what `loop.write_config` records as
    config.json's env), over the preset's env (fast: substep_unroll 1) and a --config-file's,
    and --world still picks the world."""
    given = {}

    def train_run(config, out, *, env_config, **kwargs):
        given.update(config=config, env=env_config)

    monkeypatch.setattr(train_cli.loop, "train_run", train_run)
    argv = ["--preset", "fast", "--env.obs-prev-action", "--env.max-range-m", "8"]
    train_cli.main([*argv, "--out", str(tmp_path / "a")])
    env = given["env"]
    assert env == EnvConfig(substep_unroll=1, obs_prev_action=True, max_range_m=8.0)
    assert given["config"] == train_cli.preset("fast")
    file = tmp_path / "config.json"
    record = {"preset": "paper", "train": {}, "env": {"goal_reward": 5.0, "max_range_m": 6.0}}
    file.write_text(json.dumps(record))
    train_cli.main(
        ["--config-file", str(file), "--env.max-range-m=7", "--world", "random", "--out",
         str(tmp_path / "b")]
    )  # fmt: skip
    env = given["env"]
    assert (env.goal_reward, env.max_range_m, env.world.family) == (5.0, 7.0, "random")
    assert train_cli.parse([]).env == EnvConfig()  # the paper's env, bit for bit


def test_the_smoke_run_evaluates_ten_episodes():
    """The smoke command of train's docstring (README's) is `SMOKE`, and its evaluation is 10
    argmax test episodes (the paper preset's is 100 + 1,000, with argmax and sampled)."""
    doc = " ".join(train_cli.__doc__.replace("\\\n", " ").split())
    command = "python -m uav_rl.train " + " ".join(train_cli.SMOKE)
    assert command in doc
    config = train_cli.parse(list(train_cli.SMOKE)).config
    assert config.max_iterations == 3
    assert (config.eval_episodes + config.extra_eval_episodes, config.eval_sampled) == (10, False)
    paper = train_cli.parse([]).config
    assert (paper.eval_episodes + paper.extra_eval_episodes, paper.eval_sampled) == (1100, True)


def test_the_camera_preset_sets_the_image_and_the_world_and_flags_override_them(tmp_path):
    """--preset camera: the cnn learner on a 64x64 image of random worlds (its env's defaults,
    as config.json records them); --env.image-rows / --env.image-cols and --world override
    them, and the cnn flags the encoder's layers. fast, paper and worlds keep their envs."""
    args = train_cli.parse(["--preset", "camera"])
    assert args.config == train_cli.preset("camera") and args.config.ppo.encoder == "cnn"
    env = args.env
    assert (env.image_rows, env.image_cols, env.world.family, env.substep_unroll) == (
        64, 64, "random", 1
    )  # fmt: skip
    args = train_cli.parse(
        ["--preset", "camera", "--env.image-rows", "48", "--world", "paper",
         "--cnn-channels", "16", "32", "32", "--cnn-strides", "2", "2", "1"]
    )  # fmt: skip
    assert (args.env.image_rows, args.env.image_cols, args.env.world.family) == (48, 64, "paper")
    assert (args.config.ppo.cnn_channels, args.config.ppo.cnn_strides) == ((16, 32, 32), (2, 2, 1))
    assert train_cli.parse(["--preset", "fast"]).env == EnvConfig(substep_unroll=1)
    assert train_cli.parse(["--world", "random"]).env == EnvConfig(
        substep_unroll=1, world=train_cli.worlds.family("random")
    )


@pytest.mark.parametrize(
    ("argv", "names"),
    [
        (["--encoder", "cnn"], ["--cnn-kernels must be", "9x12 depth image is 1x2 pixels"]),
        (
            ["--preset", "camera", "--env.image-rows", "32"],
            ["--cnn-kernels must be", "32x64 depth image is 2x6 pixels at layer 3 of 3"],
        ),
        (["--encoder", "conv"], ["--encoder", "mlp", "cnn"]),
        (["--preset", "camera", "--cnn-kernels", "8", "4"], ["--cnn-kernels", "3"]),
    ],
)
def test_a_cnn_that_cannot_read_the_image_exits_2_before_the_run_exists(
    argv, names, tmp_path, capsys
):
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as e:
        train_cli.main([*argv, "--out", str(out)])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and all(n in err[0] for n in names), err
    assert not out.exists()
