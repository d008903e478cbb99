"""experiments/reproduce_paper.py's merge of protocol parts and the reproduction table of
experiments/common.py (reproduce_paper.py and report.py print it): pure functions over result
dicts, no training."""

import argparse
import os
import sys

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), os.pardir, "experiments"))

import common  # noqa: E402
import reproduce_paper as rp  # noqa: E402


def _seed(seed: int, goal: float, sampled: float | None = None) -> dict:
    rec = {
        "seed": seed,
        "stop_reason": "goal_rate" if goal > 0.8 else "max_iterations",
        "iterations": 50 + seed,
        "env_steps": 500_000 + seed,
        "test_goal_rate_100": goal,
        "test_goal_rate_1000": goal,
        "test_collision_rate_1000": 1 - goal,
        "test_timeout_rate_1000": 0.0,
        "spl_1000": goal * 0.9,
        "num_episodes_first": 100,
        "num_episodes_extra": 1000,
    }
    if sampled is not None:
        rec["test_goal_rate_1000_sampled"] = sampled
    return rec


def _result(commit: str, presets: dict, command: str = "cmd a") -> dict:
    return {
        "device": "gpu0",
        "platform": "gpu",
        "device_count": 1,
        "versions": {"jax": "x"},
        "commit": commit,
        "command": command,
        "paper": rp.PAPER,
        "num_seeds": 2,
        "presets": presets,
        "baselines": {"greedy": {"first": {}, "extra": {}}},
        "figures": {"trajectories_paper": "p.png", "trajectories_oracle": "o.png"},
    }


def _preset(seeds: list[dict]) -> dict:
    rec = {"per_seed": seeds, "train_wall_s": 10.0}
    rec["summary"] = rp.summarize_preset(rec)
    return rec


def _args(presets, no_baselines=False):
    return argparse.Namespace(presets=presets, no_baselines=no_baselines)


def _error(msg):
    raise SystemExit(msg)


def test_summary_pools_seeds_and_sampled_rate():
    s = _preset([_seed(0, 0.9, 0.8), _seed(1, 0.5, 0.6)])["summary"]
    assert s["stopped_by_goal_rule"] == [True, False]
    assert s["test_goal_rate_1000"]["pooled"] == pytest.approx(0.7)
    assert s["test_goal_rate_1000"]["episodes"] == 2000
    lo, hi = s["test_goal_rate_1000"]["pooled_ci95"]
    assert lo < 0.7 < hi
    assert s["test_goal_rate_1000_sampled"]["pooled"] == pytest.approx(0.7)
    # without the sampled evaluation in every seed there is no pooled sampled rate
    assert "test_goal_rate_1000_sampled" not in _preset([_seed(0, 0.9)])["summary"]


def test_merge_keeps_other_parts_and_records_both_commands():
    old = _result("abc", {"paper": _preset([_seed(0, 0.7), _seed(1, 0.7)])}, "cmd paper")
    new = _result("abc", {}, "cmd fast")
    merged = rp.merge_base(old, new, _args(["fast"]), _error)
    assert list(merged["presets"]) == ["paper"]  # this run adds "fast"
    assert merged["baselines"] == {}  # this run redoes the baselines
    assert "trajectories_oracle" not in merged["figures"]
    assert merged["figures"]["trajectories_paper"] == "p.png"
    assert merged["command"] == "cmd paper ; cmd fast"
    kept = rp.merge_base(old, new, _args(["fast"], no_baselines=True), _error)
    assert kept["baselines"] == old["baselines"]
    assert kept["figures"]["trajectories_oracle"] == "o.png"
    redo = rp.merge_base(old, new, _args(["paper"]), _error)
    assert redo["presets"] == {}


@pytest.mark.parametrize("key,value", [("commit", "def"), ("device", "gpu1"), ("num_seeds", 5)])
def test_merge_refuses_parts_of_different_runs(key, value):
    old = _result("abc", {"paper": _preset([_seed(0, 0.7), _seed(1, 0.7)])})
    new = {**_result("abc", {}), key: value}
    with pytest.raises(SystemExit, match=f"existing file's {key}"):
        rp.merge_base(old, new, _args(["fast"]), _error)


def test_reproduction_table_rows_and_columns():
    result = _result("abc", {"paper": _preset([_seed(0, 0.9, 0.85), _seed(1, 0.5, 0.55)])})
    result["baselines"] = {}
    table = common.reproduction_table(result).splitlines()
    widths = {line.count("|") for line in table}
    assert len(widths) == 1  # every row has the header's columns
    assert table[2].startswith("| paper (Kim et al.) | 1 | 54 |")
    row = table[3]
    assert "50 / 51 (1/2 by the goal rule)" in row
    assert "0.700 [" in row and row.rstrip(" |").endswith("]")  # sampled column filled


def test_report_shows_commands_as_a_user_types_them():
    """REPORT.md's commands hold no path of the machine a result ran on: a script's --out under
    scratch is dropped (its default is the results folder), other scratch paths move to runs/."""
    import pathlib

    import report

    cmd = "python experiments/generalize.py --runs-dir /tmp/gen --out /root/out/g.json"
    assert report.as_typed(cmd) == "python experiments/generalize.py --runs-dir runs/gen"
    assert report.as_typed("-m uav_rl.train --out /tmp/gen/a") == "-m uav_rl.train --out runs/gen/a"
    text = (pathlib.Path(__file__).parents[1] / "experiments" / "REPORT.md").read_text()
    assert not any(p in text for p in report.SCRATCH)
