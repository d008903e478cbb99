"""`TrainConfig.max_train_s`, the wall-clock limit: its validation, where a run stops (the first
iteration whose training time reaches it, every running seed with stop_reason max_train_s, a
seed stopped before keeping its own reason), the checkpoint it leaves and its resume, and the
progress line's estimate.

The run is the fake env's (tests/ppo/conftest.py) under a fake clock that advances 10 s at
every reading, so where the limit falls does not depend on this machine's speed."""

import types

import numpy as np
import pytest

from tests.ppo.conftest import fake_config
from tests.runs.test_loop import fake_evaluate, no_warm_up
from uav_rl.ppo.config import TrainConfig
from uav_rl.ppo.state import STOP_REASONS
from uav_rl.runs import checkpoint, evaluate, loop, sinks
from uav_rl.runs.files import read_jsonl
from uav_rl.validation import ConfigError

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
def runs(tmp_path_factory, fake_env_cls):
    """{"limited": records of a 2-seed run with max_train_s, "resumed": records after resuming
    it without the limit and a cap of 5 iterations, "stopped_step": the limited run's last
    checkpoint's step and "stop_code": its stop codes, "run": the directory}."""
    # tests/runs/test_loop.py's run (the same compiled programs: max_train_s is the host's)
    config = fake_config().replace(
        num_seeds=2,
        max_iterations=4,
        max_train_s=LIMIT_S,
        checkpoint_every=1,
        keep_checkpoints=4,
        eval_episodes=3,
        extra_eval_episodes=0,
        eval_sampled=True,
    )
    real = loop.make_trainer
    run = tmp_path_factory.mktemp("time_limit") / "run"
    out = {"run": run}
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(loop, "make_trainer", lambda c, env=None, *a, **k: real(c, fake_env_cls()))
        mp.setattr(evaluate, "evaluate_params", fake_evaluate)
        mp.setattr(evaluate, "warm_evaluation", no_warm_up)  # the fake env cannot be flown
        mp.setattr(loop, "time", fake_clock())
        loop.train_run(config, run, log=lambda _: None)
        out["limited"] = read_jsonl(run / "metrics.jsonl")
        step = checkpoint.latest_step(run / "checkpoints")
        out["stopped_step"] = step
        arrays = checkpoint.restore_arrays(run / "checkpoints", step)
        (key,) = [k for k in arrays if k.split("/")[-1].split(".")[-1] == "stop_code"]
        out["stop_code"] = np.asarray(arrays[key])
        more = config.replace(max_train_s=None, max_iterations=5)
        loop.train_run(more, run, resume=True, log=lambda _: None)
        out["resumed"] = read_jsonl(run / "metrics.jsonl")
    return out


def test_the_run_stops_at_the_first_iteration_whose_training_time_reaches_the_limit(runs):
    records = runs["limited"]
    last = max(r["iteration"] for r in records)
    assert 1 <= last < 4
    for r in records:
        if r["iteration"] < last:
            assert r["wall_s"] < LIMIT_S and r["stop_reason"] is None, r
        else:
            assert r["wall_s"] >= LIMIT_S and r["stop_reason"] == "max_train_s", r
    assert sorted(r["seed"] for r in records if r["iteration"] == last) == [0, 1]


def test_the_stopped_state_is_checkpointed_with_its_reason(runs):
    last = max(r["iteration"] for r in runs["limited"])
    assert runs["stopped_step"] == last
    assert runs["stop_code"].tolist() == [STOP_REASONS.index("max_train_s")] * 2


def test_a_resume_without_the_limit_trains_on_to_the_cap(runs):
    last = max(r["iteration"] for r in runs["limited"])
    resumed = runs["resumed"]
    assert [r for r in resumed if r["iteration"] <= last] == runs["limited"]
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
