"""Multi-host training with `jax.distributed`: two processes on loopback, one CPU device each,
train a tiny real-env run together, and a second job resumes it exactly; where a process sits in
the job comes from flags or the environment."""

import json
import os
import pathlib
import re
import shutil
import socket
import subprocess
import sys

import pytest

from uav_rl.ppo import config as C
from uav_rl.ppo import distributed

ROOT = pathlib.Path(__file__).resolve().parents[2]

TINY = C.TrainConfig(
    ppo=C.PPOConfig(num_sgd_epochs=1, minibatch_size=16, hidden_sizes=(16,)),
    num_envs=4,
    batch_mode="truncate_episodes",
    train_batch_size=32,
    max_iterations=3,
    checkpoint_every=1,
    eval_episodes=0,
    extra_eval_episodes=0,
)


SUMMARY = ("stop_reason", "iterations", "env_steps")  # what every process must agree on


def worker(out: str, resume: str) -> None:
    """One process of the job (`python -c`; where it sits comes from UAV_RL_* variables):
    trains TINY for 3 iterations, or resumes it."""
    from uav_rl.runs import files, loop

    mesh = distributed.setup(TINY)
    assert [d.process_index for d in mesh.devices.flat] == [0, 1]
    result = loop.train_run(TINY, out, resume=resume == "resume")
    summary = {k: result["training"]["per_seed"][0][k] for k in SUMMARY}
    print("RESULT " + json.dumps(summary, default=files.json_value), flush=True)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _job(out: pathlib.Path, resume: bool, cache: pathlib.Path) -> list[str]:
    """Runs `worker` as 2 processes on a fresh loopback port; their stdouts."""
    port = _free_port()
    code = "import sys; from tests.ppo.test_distributed import worker; worker(*sys.argv[1:])"
    env = {
        **os.environ,
        "JAX_PLATFORMS": "cpu",
        "XLA_FLAGS": "",
        "JAX_COMPILATION_CACHE_DIR": str(cache),
        "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
        "UAV_RL_COORDINATOR": f"127.0.0.1:{port}",
        "UAV_RL_NUM_PROCESSES": "2",
    }
    args = [sys.executable, "-c", code, str(out), "resume" if resume else "train"]
    procs = [
        subprocess.Popen(
            args,
            cwd=ROOT,
            env={**env, "UAV_RL_PROCESS_ID": str(i)},
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(2)
    ]
    try:
        outputs = [p.communicate(timeout=480) for p in procs]
    finally:
        for p in procs:
            p.kill()
    for p, (_, err) in zip(procs, outputs, strict=True):
        assert p.returncode == 0, err[-3000:]
    return [o for o, _ in outputs]


@pytest.mark.slow
def test_two_processes_train_and_resume_together(tmp_path):
    out, cache = tmp_path / "run", tmp_path / "xla_cache"
    stdout = _job(out, False, cache)
    results = [json.loads(s.split("RESULT ", 1)[1]) for s in stdout]
    assert results[0] == results[1]  # both processes ran the same iterations
    assert results[0]["iterations"] == 3 and results[0]["stop_reason"] == "max_iterations"
    # Process 0 alone logs and writes the run directory; the checkpoints are written together.
    assert re.search(r"^iter +3/3 ", stdout[0], re.M) and "iter " not in stdout[1]
    metrics = out / "metrics.jsonl"
    records = [json.loads(x) for x in metrics.read_text().splitlines()]
    assert [r["iteration"] for r in records] == [1, 2, 3]
    assert [r["env_steps"] for r in records] == [32, 64, 96]  # 4 envs x 8 steps over 2 hosts
    saved = json.loads((out / "config.json").read_text())
    assert saved["provenance"]["device_count"] == 2
    assert not set(C.PROCESS_FIELDS) & set(saved["train"])
    steps = sorted(int(p.name) for p in (out / "checkpoints").iterdir() if p.name.isdigit())
    assert steps == [1, 2, 3]

    # A new job on the same topology, cut back to iteration 2, redoes iteration 3 exactly.
    shutil.rmtree(out / "checkpoints" / "3")
    metrics.write_text("".join(json.dumps(r) + "\n" for r in records[:2]))
    stdout = _job(out, True, cache)
    assert "resumed" in stdout[0] and "at iteration 2" in stdout[0] and "resumed" not in stdout[1]
    again = [json.loads(x) for x in metrics.read_text().splitlines()]
    volatile = {"sps", "wall_s"}
    assert [{k: v for k, v in r.items() if k not in volatile} for r in again] == [
        {k: v for k, v in r.items() if k not in volatile} for r in records
    ]


def test_process_fields_from_flags_then_environment():
    environ = {"UAV_RL_COORDINATOR": "10.0.0.1:1234", "JAX_NUM_PROCESSES": "4"}
    s = distributed.process_settings(C.TrainConfig(process_id=3), environ)
    assert s == {"coordinator_address": "10.0.0.1:1234", "num_processes": 4, "process_id": 3}
    s = distributed.process_settings(C.TrainConfig(num_processes=2), environ)
    assert s["num_processes"] == 2  # a flag wins over the environment
    assert distributed.process_settings(C.TrainConfig(), {}) == dict.fromkeys(C.PROCESS_FIELDS)
    assert not distributed.initialize(C.TrainConfig(), {})  # nothing set: one process


@pytest.mark.parametrize(
    "environ, name",
    [
        ({"UAV_RL_NUM_PROCESSES": "two"}, "UAV_RL_NUM_PROCESSES"),
        ({"UAV_RL_NUM_PROCESSES": "2", "UAV_RL_PROCESS_ID": "2"}, "process_id"),
        ({"UAV_RL_COORDINATOR": "localhost"}, "coordinator_address"),
    ],
)
def test_bad_process_environment_names_the_variable_or_field(environ, name):
    with pytest.raises(C.ConfigError) as e:
        distributed.process_settings(C.TrainConfig(), environ)
    assert e.value.field == name


def test_multi_host_needs_all_three():
    with pytest.raises(C.ConfigError, match="process_id") as e:
        distributed.initialize(
            C.TrainConfig(coordinator_address="127.0.0.1:1", num_processes=2), {}
        )
    assert e.value.field == "process_id"


def test_process_fields_stay_out_of_the_saved_config():
    cfg = C.TrainConfig(coordinator_address="h:1", num_processes=2, process_id=1, devices=2)
    d = cfg.to_dict()
    assert not set(C.PROCESS_FIELDS) & set(d) and d["devices"] == 2
    assert C.TrainConfig.from_dict(d) == cfg.replace(
        coordinator_address=None, num_processes=None, process_id=None
    )
