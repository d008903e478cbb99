"""What a user follows a run by: the progress line (iteration / cap, elapsed, time left),
progress.csv (metrics.jsonl's rows as CSV, also across a resume), the evaluation log beside
metrics.jsonl, curves against env steps, and the one-line error of --tensorboard without
tensorboardX.

One two-seed run on the fake env (4 iterations) is cut back to checkpoint 2 with a CSV row cut
short, as by a kill, and resumed with the cap raised to 5. Its evaluation is a stand-in (the fake
env cannot be flown): what is tested is where the results go.

`TrainConfig.max_train_s`, the wall-clock limit: its validation, where a run stops (the first
iteration whose training time reaches it, every running seed with stop_reason max_train_s, a
seed stopped before keeping its own reason), the checkpoint it leaves and its resume, and the
progress line's estimate. That run is the first one's config with the limit, under a fake clock
that advances 10 s at every reading, so where the limit falls does not depend on this machine's
speed; its programs are the first run's."""

import csv
import json
import os
import re
import shutil
import sys
import threading
import types

import jax
import numpy as np
import pytest

from tests.ppo.conftest import fake_config
from uav_rl import train as train_cli
from uav_rl.evaluation import EVAL_KEY
from uav_rl.ppo import curves
from uav_rl.ppo.config import TrainConfig
from uav_rl.ppo.state import STOP_REASONS
from uav_rl.runs import checkpoint, evaluate, loop, sinks
from uav_rl.runs.files import read_jsonl
from uav_rl.validation import ConfigError

sys.path.insert(0, os.path.join(os.path.dirname(__file__), os.pardir, os.pardir, "experiments"))

import determinism  # noqa: E402
import generalize  # noqa: E402
import reproduce_paper  # noqa: E402

SEEDS = (0, 1)
VOLATILE = ("sps", "wall_s")  # the clock's keys: a resume may change them
LINE = re.compile(
    r"iter +(?P<it>\d+)/(?P<cap>\d+) \| steps +[\d,]+ \| return +\S+ \| goal \S+ \| +[\d,]+ "
    r"steps/s \| seeds 2/2 \| elapsed \d+:\d\d:\d\d \| "
    r"(?P<eta>eta \d+:\d\d:\d\d to the cap|eta 0:00:00 \(stopped\))"
)


def fake_evaluate(
    networks, ppo, params, env, *, num_episodes, extra_episodes=0, deterministic=True, seed=0, **_
):
    """`evaluate.evaluate_params`'s result for every seed, with made-up rates."""
    per_seed = []
    for s in range(jax.tree.leaves(params)[0].shape[0]):
        rate = 0.25 * (s + 1) + 0.125 * (not deterministic)
        per_seed.append(
            {
                "seed": seed + s,
                "num_episodes": num_episodes + extra_episodes,
                "goal_rate": rate,
                "goal_rate_ci95": [rate / 2, (1 + rate) / 2],
                "spl": rate / 2,
                "sets": {"first": {"num_episodes": num_episodes, "goal_rate": rate}},
                "eval_wall_s": 0.5,
            }
        )
    return {
        "split": "test",
        "world": "paper",
        "deterministic": deterministic,
        "eval_key": EVAL_KEY,
        "episodes_first": num_episodes,
        "episodes_extra": extra_episodes,
        "goal_rate": float(np.mean([r["goal_rate"] for r in per_seed])),
        "per_seed": per_seed,
    }


def no_warm_up(*args, **kwargs) -> threading.Thread:
    """A finished thread in place of `evaluate.warm_evaluation`'s."""
    thread = threading.Thread(target=lambda: None)
    thread.start()
    return thread


CUT = "12345,0.5,2.7"  # the start of a row, no newline: a write cut short by a kill
FILES = ("metrics.jsonl", "progress.csv", "evaluations.jsonl", "eval.json")


def files(run) -> dict[str, str]:
    """The text of those of FILES that are in `run`."""
    return {name: (run / name).read_text() for name in FILES if (run / name).exists()}


def run_config() -> TrainConfig:
    """The config of this module's runs: two seeds, 4 iterations, a checkpoint each."""
    return fake_config().replace(
        num_seeds=len(SEEDS),
        max_iterations=4,
        checkpoint_every=1,
        keep_checkpoints=4,
        eval_episodes=3,
        extra_eval_episodes=0,
        eval_sampled=True,
    )


@pytest.fixture(scope="module")
def runs(tmp_path_factory, fake_env_cls):
    """{"first": files after the 4-iteration run, "resumed": after the resume, "first_log" and
    "resumed_log": their log lines, "run": the run directory}."""
    config = run_config()
    real = loop.make_trainer
    run = tmp_path_factory.mktemp("progress") / "run"
    out = {"run": run, "first_log": [], "resumed_log": []}
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(loop, "make_trainer", lambda c, env=None, *a, **k: real(c, fake_env_cls()))
        mp.setattr(evaluate, "evaluate_params", fake_evaluate)
        mp.setattr(evaluate, "warm_evaluation", no_warm_up)  # the fake env cannot be flown
        loop.train_run(config, run, log=out["first_log"].append)
        out["first"] = files(run)
        # Killed as iteration 3's checkpoint was being saved and a CSV row written: the rows of
        # iterations 3 and 4 are on disk, their checkpoints are not.
        for step in ("3", "4"):
            shutil.rmtree(run / "checkpoints" / step)
        with open(run / "progress.csv", "a") as f:
            f.write(CUT)
        more = config.replace(max_iterations=5)
        loop.train_run(more, run, resume=True, log=out["resumed_log"].append)
        out["resumed"] = files(run)
    return out


def test_progress_line_has_iteration_of_cap_elapsed_and_eta(runs):
    for log, iterations, cap in (
        (runs["first_log"], [1, 2, 3, 4], "4"),
        (runs["resumed_log"], [3, 4, 5], "5"),
    ):
        lines = [m for m in map(LINE.fullmatch, log) if m]
        assert [int(m["it"]) for m in lines] == iterations, log
        assert {m["cap"] for m in lines} == {cap}
        stopped = [m["eta"].endswith("(stopped)") for m in lines]
        assert stopped == [False] * (len(lines) - 1) + [True], log
    assert f"resumed {runs['run']} at iteration 2" in runs["resumed_log"]


def test_eta_is_the_mean_iteration_time_to_the_cap_or_to_the_step_limit():
    rec = {"iteration": 2, "env_steps": 200, "stop_reason": None}
    rec |= {"mean_return": 1.0, "goal_rate": 0.5, "sps": 1000.0}
    line = sinks.progress_line(
        [rec], TrainConfig(max_iterations=10), elapsed_s=3725, iteration_s=30
    )
    assert line.startswith("iter  2/10 | steps        200 | return      1.0 | goal 0.500 |")
    assert line.endswith(" 1,000 steps/s | elapsed 1:02:05 | eta 0:04:00 to the cap"), line
    # 100 env steps per iteration so far: max_env_steps 500 is 3 iterations away, before the cap
    steps = TrainConfig(max_iterations=10, max_env_steps=500)
    line = sinks.progress_line([rec], steps, elapsed_s=0, iteration_s=30)
    assert line.endswith("| elapsed 0:00:00 | eta 0:01:30 to the cap"), line
    line = sinks.progress_line(
        [{**rec, "stop_reason": "goal_rate"}], steps, elapsed_s=0, iteration_s=30
    )
    assert line.endswith("| eta 0:00:00 (stopped)"), line


def csv_matches_jsonl(csv_text: str, jsonl_text: str) -> list[dict]:
    """Asserts that progress.csv is a header and then metrics.jsonl's rows, value for value (an
    empty cell for null); returns the rows."""
    rows = list(csv.reader(csv_text.splitlines()))
    records = [json.loads(line) for line in jsonl_text.splitlines()]
    header = rows[0]
    assert header == list(records[0]), header
    assert len(rows) == len(records) + 1
    for row, rec in zip(rows[1:], records, strict=True):
        assert row == ["" if rec[k] is None else str(rec[k]) for k in header], rec["iteration"]
    assert csv_text.endswith("\n")
    return records


def test_progress_csv_holds_the_metrics_rows(runs):
    first = runs["first"]
    records = csv_matches_jsonl(first["progress.csv"], first["metrics.jsonl"])
    pairs = [(r["iteration"], r["seed"]) for r in records]
    assert pairs == [(i, s) for i in (1, 2, 3, 4) for s in SEEDS]
    assert records[-1]["stop_reason"] == "max_iterations"
    assert first["progress.csv"].count("batch_steps,") == 1


def test_progress_csv_after_resume_has_each_row_once(runs):
    first, resumed = runs["first"], runs["resumed"]
    records = csv_matches_jsonl(resumed["progress.csv"], resumed["metrics.jsonl"])
    pairs = [(r["iteration"], r["seed"]) for r in records]
    assert pairs == [(i, s) for i in (1, 2, 3, 4, 5) for s in SEEDS]
    assert resumed["progress.csv"].count("batch_steps,") == 1  # one header
    assert CUT not in resumed["progress.csv"]  # the row cut short is gone
    # rows 1-2 were kept, 3-4 computed again: the same numbers but the clock's, and iteration 4
    # no longer stops the run
    strip = lambda text: [
        {k: v for k, v in json.loads(x).items() if k not in (*VOLATILE, "stop_reason")}
        for x in text.splitlines()
    ]
    assert strip(resumed["metrics.jsonl"])[:8] == strip(first["metrics.jsonl"])
    assert [r["stop_reason"] for r in records[6:]] == [None, None] + ["max_iterations"] * 2


def test_train_run_writes_nothing_when_tensorboard_x_is_missing(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "tensorboardX", None)  # `import tensorboardX` fails
    with pytest.raises(ImportError, match=re.escape('pip install -e ".[tensorboard]"')):
        loop.train_run(fake_config(), tmp_path / "run", tensorboard=True)
    assert not (tmp_path / "run").exists()


def test_tensorboard_flag_without_tensorboard_x_exits_2_with_one_line(
    monkeypatch, tmp_path, capsys
):
    monkeypatch.setitem(sys.modules, "tensorboardX", None)

    def train_run(*args, **kwargs):
        raise AssertionError("training started without tensorboardX")

    monkeypatch.setattr(train_cli.loop, "train_run", train_run)
    run = tmp_path / "run"
    with pytest.raises(SystemExit) as e:
        train_cli.main(["--tensorboard", "--out", str(run)])
    assert e.value.code == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert err == [
        "python -m uav_rl.train: error: --tensorboard needs tensorboardX, which is not "
        'installed: pip install -e ".[tensorboard]"'
    ]
    assert captured.out == "" and not run.exists()


def test_evaluations_are_logged_beside_the_metrics(runs):
    for files, iterations in ((runs["first"], [4]), (runs["resumed"], [4, 5])):
        evals = [json.loads(x) for x in files["evaluations.jsonl"].splitlines()]
        keys = [(r["iteration"], r["deterministic"], r["seed"]) for r in evals]
        assert keys == [(i, d, s) for i in iterations for d in (True, False) for s in SEEDS]
        ev = json.loads(files["eval.json"])
        last = [r for r in evals if r["iteration"] == iterations[-1]]
        per_seed = ev["per_seed"] + ev["sampled"]["per_seed"]
        for rec, want in zip(last, per_seed, strict=True):
            assert rec["event"] == "eval" and rec["split"] == "test" and rec["world"] == "paper"
            assert {k: rec[k] for k in want} == want
            trained = ev["training"]["per_seed"][rec["seed"]]
            assert rec["env_steps"] == trained["env_steps"]


def test_evaluating_again_replaces_the_records(tmp_path):
    path = tmp_path / "evaluations.jsonl"
    result = {
        **fake_evaluate(None, None, {"w": np.zeros((2, 1))}, None, num_episodes=3),
        "training": {"per_seed": [{"seed": s, "iterations": 7, "env_steps": 70} for s in SEEDS]},
    }
    evaluate.log_evaluations(path, result)
    text = path.read_text()
    evaluate.log_evaluations(path, result)  # a resumed run that had already finished
    assert path.read_text() == text and len(text.splitlines()) == 2


def test_metrics_jsonl_readers_still_read_the_run(runs, tmp_path):
    """metrics.jsonl keeps one row per iteration and seed, so every reader of it works: the
    run layer's summary and curves, the experiments' curve tables and training summaries, the
    determinism comparison and the kill-resume test's row check."""
    run = runs["run"]
    records = read_jsonl(run / "metrics.jsonl")
    assert all("iteration" in r and "event" not in r for r in records)
    summary = evaluate.training_summary(records, TrainConfig(num_seeds=2))
    assert [(p["iterations"], p["stop_reason"]) for p in summary["per_seed"]] == [
        (5, "max_iterations")
    ] * 2
    table = reproduce_paper.curves_per_seed(run / "metrics.jsonl")
    assert table["1"]["iteration"] == [1, 2, 3, 4, 5]
    (tmp_path / "metrics.jsonl").write_text(runs["resumed"]["metrics.jsonl"])
    (tmp_path / "train_wall_s.json").write_text('{"command": ["x", "train"], "wall_s": 1.0}')
    trained = generalize._training(tmp_path)
    assert [s["iterations"] for s in trained["per_seed"]] == [5, 5]
    assert determinism.compare_metrics(records, records)["all_equal"]
    assert [r["iteration"] for r in records] == sorted(r["iteration"] for r in records)


def test_curves_against_iterations_and_env_steps(runs):
    run = runs["run"]
    records = read_jsonl(run / "metrics.jsonl")
    for x, label in (("iteration", "iteration"), ("env_steps", "env steps")):
        fig = curves.plot(records, x=x)
        for ax in fig.axes:
            assert ax.get_xlabel() == label
            seed0 = ax.get_lines()[0].get_xdata()
            assert list(seed0) == [r[x] for r in records if r["seed"] == 0]
    for name in ("curves.png", "curves_env_steps.png"):
        assert (run / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="x must be one of"):
        curves.plot(records, x="wall_s")


def test_checkpoints_wait_for_their_minimum_interval(tmp_path, fake_env_cls):
    """checkpoint_min_interval_s skips the checkpoints due every `checkpoint_every` iterations
    while the newest is younger than it (the fast preset's 30 s); the last iteration's is always
    saved. With 0, every due iteration saves."""
    real = loop.make_trainer
    saved = {}
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(loop, "make_trainer", lambda c, env=None, *a, **k: real(c, fake_env_cls()))
        for interval in (0.0, 3600.0):
            config = fake_config().replace(
                max_iterations=4,
                checkpoint_every=1,
                keep_checkpoints=10,
                checkpoint_min_interval_s=interval,
                eval_episodes=0,
                extra_eval_episodes=0,
            )
            run = tmp_path / f"every_{interval:.0f}"
            loop.train_run(config, run, log=lambda _: None)
            saved[interval] = sorted(int(p.name) for p in (run / "checkpoints").iterdir())
    assert saved == {0.0: [1, 2, 3, 4], 3600.0: [4]}


LIMIT_S = 25.0


@pytest.mark.parametrize("bad", [0, -1.0, "60", True, float("nan")])
def test_max_train_s_must_be_a_positive_number(bad):
    with pytest.raises(ConfigError, match="max_train_s"):
        TrainConfig(max_train_s=bad)


def test_max_train_s_is_refused_for_a_job_of_several_processes():
    with pytest.raises(ConfigError, match="max_train_s.*num_processes"):
        TrainConfig(max_train_s=60.0, num_processes=2, process_id=0)


def test_max_train_s_is_a_limit_a_resume_may_change():
    assert "max_train_s" in checkpoint.RESUMABLE_LIMITS
    assert checkpoint.fingerprint(TrainConfig(max_train_s=5.0)) == checkpoint.fingerprint(
        TrainConfig()
    )


def fake_clock(step_s: float = 10.0) -> types.SimpleNamespace:
    """A `time` module whose perf_counter advances `step_s` at every reading."""
    state = {"t": 0.0}

    def perf_counter() -> float:
        state["t"] += step_s
        return state["t"]

    return types.SimpleNamespace(perf_counter=perf_counter, time=perf_counter)


@pytest.fixture(scope="module")
def time_limited(tmp_path_factory, fake_env_cls):
    """{"records": the rows of a 2-seed run with max_train_s, "resumed": its rows after
    resuming it without the limit and a cap of 5 iterations, "stopped_step": the limited run's last
    checkpoint's step and "stop_code": its stop codes, "run": the directory}."""
    # `runs`' config and resume: the same programs, which the session's XLA cache holds once
    # `runs` has compiled them (max_train_s is the host's)
    config = run_config().replace(max_train_s=LIMIT_S)
    real = loop.make_trainer
    run = tmp_path_factory.mktemp("time_limit") / "run"
    out = {"run": run}
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(loop, "make_trainer", lambda c, env=None, *a, **k: real(c, fake_env_cls()))
        mp.setattr(evaluate, "evaluate_params", fake_evaluate)
        mp.setattr(evaluate, "warm_evaluation", no_warm_up)  # the fake env cannot be flown
        mp.setattr(loop, "time", fake_clock())
        loop.train_run(config, run, log=lambda _: None)
        out["records"] = read_jsonl(run / "metrics.jsonl")
        step = checkpoint.latest_step(run / "checkpoints")
        out["stopped_step"] = step
        arrays = checkpoint.restore_arrays(run / "checkpoints", step)
        (key,) = [k for k in arrays if k.split("/")[-1].split(".")[-1] == "stop_code"]
        out["stop_code"] = np.asarray(arrays[key])
        more = config.replace(max_train_s=None, max_iterations=5)
        loop.train_run(more, run, resume=True, log=lambda _: None)
        out["resumed"] = read_jsonl(run / "metrics.jsonl")
    return out


def test_the_run_stops_at_the_first_iteration_whose_training_time_reaches_the_limit(time_limited):
    records = time_limited["records"]
    last = max(r["iteration"] for r in records)
    assert 1 <= last < 4
    for r in records:
        if r["iteration"] < last:
            assert r["wall_s"] < LIMIT_S and r["stop_reason"] is None, r
        else:
            assert r["wall_s"] >= LIMIT_S and r["stop_reason"] == "max_train_s", r
    assert sorted(r["seed"] for r in records if r["iteration"] == last) == [0, 1]


def test_the_stopped_state_is_checkpointed_with_its_reason(time_limited):
    last = max(r["iteration"] for r in time_limited["records"])
    assert time_limited["stopped_step"] == last
    assert time_limited["stop_code"].tolist() == [STOP_REASONS.index("max_train_s")] * 2


def test_a_resume_without_the_limit_trains_on_to_the_cap(time_limited):
    last = max(r["iteration"] for r in time_limited["records"])
    resumed = time_limited["resumed"]
    assert [r for r in resumed if r["iteration"] <= last] == time_limited["records"]
    final = [r for r in resumed if r["iteration"] == 5]
    assert len(final) == 2 and all(r["stop_reason"] == "max_iterations" for r in final)
    assert sorted({r["iteration"] for r in resumed}) == list(range(1, 6))


def test_a_seed_stopped_before_the_limit_keeps_its_reason():
    class State:  # what _stop_by_time reads and writes of a TrainState
        def __init__(self, stop_code):
            self.stop_code = stop_code

        def replace(self, stop_code):
            return State(stop_code)

    code = np.array([1, 0, 2], np.int32)  # goal_rate, running, max_iterations
    metrics = {"iteration": np.array([0, 7, 7]), "stop_code": np.array([0, 0, 2], np.int32)}
    ts, m, stop = loop._stop_by_time(State(code), metrics, code)
    limit = STOP_REASONS.index("max_train_s")
    assert np.asarray(ts.stop_code).tolist() == [1, limit, 2]
    assert stop.tolist() == [1, limit, 2]
    # seed 0 stopped in an earlier iteration (no row this time): its metrics stay as they were
    assert m["stop_code"].tolist() == [0, limit, 2]


def test_the_eta_counts_down_to_the_time_limit_when_it_comes_first():
    rec = {"iteration": 2, "env_steps": 200, "stop_reason": None}
    rec |= {"mean_return": 1.0, "goal_rate": 0.5, "sps": 1000.0}
    config = TrainConfig(max_iterations=10, max_train_s=100.0)
    line = sinks.progress_line([rec], config, elapsed_s=60, iteration_s=30)
    assert line.endswith("| elapsed 0:01:00 | eta 0:00:40 to the cap"), line
    far = TrainConfig(max_iterations=10, max_train_s=1e6)
    line = sinks.progress_line([rec], far, elapsed_s=60, iteration_s=30)
    assert line.endswith("| eta 0:04:00 to the cap"), line
