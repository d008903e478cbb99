"""What a fixed-seed CPU run of the train command writes, reduced to what must never change when
the code is reorganised: every metrics.jsonl row (less its wall-clock fields) and every
evaluation outcome of eval.json (less its timings and provenance).

`python -m tests.behaviour` records the runs of `RUNS` into `tests/data/behaviour.json`, with the
machine and versions they ran on; `tests/test_behaviour.py` runs them again and compares, bit for
bit where the machine and versions are the same.
"""

from __future__ import annotations

import importlib.metadata
import json
import pathlib
import platform
import sys

GOLDEN = pathlib.Path(__file__).parent / "data" / "behaviour.json"
OLD_RUN = pathlib.Path(__file__).parent / "data" / "old_run"
"""A small run directory written by the train command before the renovation (config.json,
metrics.jsonl, checkpoints): it must still load, evaluate and resume."""

_EVAL = ["--eval-episodes", "20", "--extra-eval-episodes", "10"]
RUNS = {
    "fast": ["--preset", "fast", "--max-iterations", "3", *_EVAL],
    "paper": ["--preset", "paper", "--max-iterations", "2", *_EVAL],
    "random": ["--world", "random", "--max-iterations", "2", *_EVAL],
}
"""Name -> train command flags (besides --out)."""

OLD_RUN_FLAGS = [
    "--world",
    "random",
    "--num-envs",
    "8",
    "--train-batch-size",
    "64",
    "--minibatch-size",
    "32",
    "--hidden-sizes",
    "16",
    "--eval-episodes",
    "0",
    "--extra-eval-episodes",
    "0",
    "--checkpoint-every",
    "1",
    "--checkpoint-min-interval-s",
    "0",
]
"""The old run's flags; it stopped after 2 iterations, and `old_run_resumed` is its third."""

TIME_FIELDS = ("wall_s", "sps", "eval_wall_s", "provenance")


def machine() -> dict[str, str]:
    """What a bitwise comparison needs to be the same: the CPU and the numeric packages."""
    cpu = "unknown"
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    versions = {p: importlib.metadata.version(p) for p in ("jax", "jaxlib", "mujoco", "numpy")}
    return {"cpu": cpu, "machine": platform.machine(), **versions}


def _strip(x):
    if isinstance(x, dict):
        return {k: _strip(v) for k, v in x.items() if k not in TIME_FIELDS}
    if isinstance(x, list):
        return [_strip(v) for v in x]
    return x


def record(run_dir: pathlib.Path) -> dict:
    """metrics.jsonl rows and eval.json of a run directory, without timings."""
    lines = (run_dir / "metrics.jsonl").read_text().splitlines()
    rows = [_strip(json.loads(line)) for line in lines if line.strip()]
    result = json.loads((run_dir / "eval.json").read_text())
    result.get("training", {}).pop("wall_s", None)
    return {"metrics": rows, "eval": _strip(result)}


def train(flags: list[str], out: pathlib.Path) -> None:
    """The train command in this process (its compile cache off)."""
    from uav_rl import train as train_cli

    train_cli.main([*flags, "--out", str(out), "--no-compile-cache"])


def main() -> None:
    import shutil
    import tempfile

    golden = {"machine": machine(), "runs": {}}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        for name, flags in RUNS.items():
            train(flags, tmp / name)
            golden["runs"][name] = record(tmp / name)
        train([*OLD_RUN_FLAGS, "--max-iterations", "3"], tmp / "old3")
        golden["old_run_resumed"] = record(tmp / "old3")["metrics"]
        if "--write-old-run" in sys.argv:
            shutil.rmtree(OLD_RUN, ignore_errors=True)
            train([*OLD_RUN_FLAGS, "--max-iterations", "2"], tmp / "old")
            shutil.copytree(tmp / "old", OLD_RUN)
    GOLDEN.write_text(json.dumps(golden, indent=1) + "\n")
    print(f"wrote {GOLDEN}")


if __name__ == "__main__":
    main()
