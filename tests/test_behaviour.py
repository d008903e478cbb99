"""The train command computes what it computed before the code was reorganised: fixed-seed CPU
runs of the fast preset (3 iterations), the paper preset (2) and `--world random` (2) write the
metrics.jsonl rows and evaluation outcomes recorded in `tests/data/behaviour.json`, bit for bit
on the machine and versions that recorded them; a run directory written before the renovation
(`tests/data/old_run`) still evaluates and resumes to the recorded third iteration.

Elsewhere (another CPU, even another generation under the same model name, or other numeric
package versions) float rounding may differ, so the bitwise comparison is skipped with the reason
where `behaviour.json` holds no record of this machine; the old run's load/evaluate/resume is
checked everywhere. `python -m tests.behaviour` records this machine's figures (a record per
machine). They were recorded with the code of 940784a for the renovation; again when the
trainer's batch step began to render terminal observations only where an episode ends (the same
function, rounded differently: NOTES.md, "The terminal observation and sensor culling"); and
for a Zen 5 CPU (same code and recorded versions), where every run's first iteration differed
from the earlier record in the last digits.
"""

import json
import shutil

import pytest

from tests import behaviour

pytestmark = pytest.mark.slow

GOLDEN = behaviour.this_machines_record(json.loads(behaviour.GOLDEN.read_text()))
SAME_MACHINE = GOLDEN is not None
WHY = f"no record of this machine in {behaviour.GOLDEN.name}: {behaviour.machine()}"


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

    run = tmp_path / "old_run"
    shutil.copytree(behaviour.OLD_RUN, run)
    out = tmp_path / "eval.json"
    evaluate.main([str(run), "--episodes", "4", "--out", str(out)])
    result = json.loads(out.read_text())
    assert result["num_episodes"] == 4 and result["world"] == "random"
    before = behaviour.record(run)["metrics"]
    rows = behaviour.resume_old_run(run)
    assert [r["iteration"] for r in rows] == [1, 2, 3]
    assert rows[:2] == before  # the old rows are kept as they were
    if SAME_MACHINE:  # the third as recorded here (on the machine that wrote the old run: the
        assert rows[2] == GOLDEN["old_run_resumed"][2]  # uninterrupted 3-iteration run's)
