"""The train command computes what it computed before the code was reorganised: fixed-seed CPU
runs of the fast preset (3 iterations), the paper preset (2) and `--world random` (2) write the
metrics.jsonl rows and evaluation outcomes recorded in `tests/data/behaviour.json`, bit for bit
on the machine and versions that recorded them; a run directory written before the renovation
(`tests/data/old_run`) still evaluates and resumes to the recorded third iteration.

Elsewhere (another CPU, other jax/jaxlib/mujoco/numpy versions) float rounding may differ, so
the bitwise comparison is skipped with the reason; the old run's load/evaluate/resume is checked
everywhere. `python -m tests.behaviour` records the figures anew. They were recorded with the
code of 940784a for the renovation, and again when the trainer's batch step began to render
terminal observations only where an episode ends: the same function, rounded differently
(NOTES.md, "The terminal observation and sensor culling").
"""

import json
import shutil

import pytest

from tests import behaviour

pytestmark = pytest.mark.slow

GOLDEN = json.loads(behaviour.GOLDEN.read_text())
SAME_MACHINE = GOLDEN["machine"] == behaviour.machine()
WHY = f"recorded on {GOLDEN['machine']}; this is {behaviour.machine()}"


@pytest.mark.parametrize("name", list(behaviour.RUNS))
def test_train_command_writes_the_recorded_metrics_and_outcomes(tmp_path, name):
    if not SAME_MACHINE:
        pytest.skip(WHY)
    behaviour.train(behaviour.RUNS[name], tmp_path / name)
    got = behaviour.record(tmp_path / name)
    want = GOLDEN["runs"][name]
    assert len(got["metrics"]) == len(want["metrics"])
    for i, (g, w) in enumerate(zip(got["metrics"], want["metrics"], strict=True)):
        assert g == w, f"{name}: metrics.jsonl row {i} differs"
    assert got["eval"] == want["eval"], f"{name}: eval.json differs"


def test_old_run_directory_evaluates_and_resumes(tmp_path):
    from uav_rl import evaluate
    from uav_rl import train as train_cli

    run = tmp_path / "old_run"
    shutil.copytree(behaviour.OLD_RUN, run)
    out = tmp_path / "eval.json"
    evaluate.main([str(run), "--episodes", "4", "--out", str(out)])
    result = json.loads(out.read_text())
    assert result["num_episodes"] == 4 and result["world"] == "random"
    before = behaviour.record(run)["metrics"]
    train_cli.main(["--resume", str(run), "--max-iterations", "3", "--no-compile-cache"])
    rows = behaviour.record(run)["metrics"]
    assert [r["iteration"] for r in rows] == [1, 2, 3]
    assert rows[:2] == before  # the old rows are kept as they were
    if SAME_MACHINE:  # the third is the uninterrupted 3-iteration run's
        assert rows[2] == GOLDEN["old_run_resumed"][2]
