"""The run driver's pieces: seeds vmapped in one state, a stopped seed frozen, JSON lines."""

import json

import jax
import jax.numpy as jp
import numpy as np

from uav_rl.ppo import runner


def test_seeds_run_apart_and_a_stopped_seed_freezes(fake_complete):
    cfg = fake_complete.config.replace(num_seeds=2)
    init, step = runner._seed_fns(fake_complete.trainer, 2)
    ts = init(runner._seed_keys(cfg))
    assert ts.iteration.shape == (2,)
    ts, m, finite = step(ts)
    assert all(np.asarray(f).tolist() == [True, True] for f in jax.tree.leaves(finite))
    assert not np.array_equal(m["policy_loss"][0], m["policy_loss"][1])
    ts = ts.replace(stop_code=jp.array([0, 1], jp.int32))  # seed 1 has stopped
    frozen = jax.tree.map(lambda x: x[1], ts)
    ts, m, _ = step(ts)
    np.testing.assert_array_equal(m["iteration"], [2, 0])  # zero metrics mark a frozen seed
    now = jax.tree_util.tree_leaves_with_path(jax.tree.map(lambda x: x[1], ts))
    differ = [
        jax.tree_util.keystr(p)
        for (p, a), b in zip(now, jax.tree.leaves(frozen), strict=True)
        if not np.array_equal(a, b)
    ]
    assert differ == []


def test_jsonl_lines_are_whole_and_nan_is_null(tmp_path):
    path = tmp_path / "m.jsonl"
    runner.append_jsonl(path, {"a": np.float32(1.5), "b": float("nan"), "c": np.int32(3)})
    runner.append_jsonl(path, {"a": 2})
    assert runner.read_jsonl(path) == [{"a": 1.5, "b": None, "c": 3}, {"a": 2}]
    assert all(json.loads(x) for x in path.read_text().splitlines())


def test_csv_rows_follow_the_header_and_nan_is_empty(tmp_path):
    path = tmp_path / "p.csv"
    # values as metrics.jsonl writes them: a float32 in full, NaN and None as nothing
    runner.append_csv(path, {"iteration": np.int32(1), "loss": np.float32(0.1), "why": None})
    runner.append_csv(path, {"loss": float("nan"), "iteration": 2, "why": "goal_rate"})
    assert path.read_text() == "iteration,loss,why\n1,0.10000000149011612,\n2,,goal_rate\n"
    runner.write_csv(path, [{"iteration": 1, "loss": 0.25, "why": None}])
    assert path.read_text() == "iteration,loss,why\n1,0.25,\n"
    runner.write_csv(path, [])
    assert not path.exists()
