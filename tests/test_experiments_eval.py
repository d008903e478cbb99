"""The evaluation scripts' plumbing: `common.run_jobs` (parts in parallel processes, a failure
named), `generalize.py`'s shortest paths planned once per family and kept for every condition,
its argument checks, and the report's sections for a second condition and the robustness
sweeps."""

import os
import sys

import numpy as np
import pytest

import uav_rl
from uav_rl import worlds

sys.path.insert(0, os.path.join(os.path.dirname(__file__), os.pardir, "experiments"))

import common  # noqa: E402
import generalize  # noqa: E402
import report  # noqa: E402


def test_run_jobs_runs_every_job_and_names_the_ones_that_fail(tmp_path):
    out = tmp_path / "out"
    ok = ["-c", f"open({str(out / 'a')!r}, 'w').write('a')"]
    bad = ["-c", "import sys; print('broken'); sys.exit(3)"]
    out.mkdir()
    with pytest.raises(SystemExit, match="jobs failed: bad"):
        common.run_jobs({"ok": ok, "bad": bad, "ok2": ok}, 2, tmp_path / "logs")
    assert (out / "a").read_text() == "a"
    assert "broken" in (tmp_path / "logs" / "bad.log").read_text()
    common.run_jobs({"ok": ok}, 1, tmp_path / "logs")  # all good: returns


def _episodes(env, ids):
    ws = worlds.from_ids(np.asarray(ids), env.config.world)
    return {
        "start": np.asarray(ws.start),
        "goal": np.asarray(ws.goal),
        "world_id": np.asarray(ids),
    }


def test_shortest_paths_are_planned_once_per_family_and_episodes(tmp_path, monkeypatch):
    env = uav_rl.make_env(world="random", split="test")
    args = generalize.Args(runs_dir=tmp_path)
    eps = _episodes(env, [1, 3, 5])
    planned = []
    real = generalize.evaluation.shortest_paths

    def counting(env, eps):
        planned.append(len(eps["start"]))
        return real(env, eps)

    monkeypatch.setattr(generalize.evaluation, "shortest_paths", counting)
    first = generalize._shortest(env, eps, "random", args)
    again = generalize._shortest(env, eps, "random", args)  # another condition, same episodes
    assert planned == [3]
    np.testing.assert_array_equal(first, again)
    np.testing.assert_allclose(first, real(env, eps))
    other = _episodes(env, [7, 9, 11])  # other episodes under the same name: planned again
    np.testing.assert_allclose(generalize._shortest(env, other, "random", args), real(env, other))
    assert planned == [3, 3]


@pytest.mark.parametrize(
    "argv, named",
    [
        (["--conditions", "windy"], "windy"),
        (["--families", "moon"], "moon"),
        (["--policies", "pretrained:nope"], "pretrained:nope"),
        (["--policies", "pretrained:fast", "--phase", "all"], "evaluated only"),
        (["--jobs", "0"], "0"),
    ],
)
def test_generalize_refuses_bad_arguments_before_anything_runs(argv, named, tmp_path):
    with pytest.raises(SystemExit, match=named):
        generalize.main([*argv, "--runs-dir", str(tmp_path), "--out", str(tmp_path / "g.json")])
    assert not list(tmp_path.iterdir())


def test_report_renders_each_condition_and_the_robustness_sweeps():
    text = report.build()
    assert "Flown under `config.REALISTIC`" in text
    assert "## Robustness to one perturbation at a time (`robustness.py`)" in text
    assert "| mass | 0.0 | 0.1 | 0.2 | 0.3 |" in text
