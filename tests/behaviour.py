"""What a fixed-seed CPU run of the train command writes, reduced to what must never change when
the code is reorganised: every metrics.jsonl row (less its wall-clock fields) and every
evaluation outcome of eval.json (less its timings and provenance).

`python -m tests.behaviour` records the runs of `RUNS` into `tests/data/behaviour.json`, one
record per machine and versions they ran on (a record of the same machine is replaced, others are
kept); `tests/test_behaviour.py` runs them again and compares, bit for bit with the record of this
machine where there is one. XLA compiles for the host CPU's instruction set, so two CPUs that both
read "AMD EPYC" (Zen 4 and Zen 5) round differently: the CPU's family, model and vector
extensions are part of the machine.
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


NUMERIC_PACKAGES = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "numpy", "flax", "optax")
_ISA_PREFIXES = ("avx", "fma", "sse", "amx", "f16c", "bmi")  # what XLA's CPU codegen may use


def machine() -> dict[str, str]:
    """What a bitwise comparison needs to be the same: the CPU (model name, family, model and
    vector extensions from /proc/cpuinfo) and the numeric packages."""
    cpu = {"cpu": "unknown", "cpu_family": "unknown", "cpu_model": "unknown", "isa": "unknown"}
    keys = {"model name": "cpu", "cpu family": "cpu_family", "model": "cpu_model"}
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            name, _, value = (s.strip() for s in line.partition(":"))
            if name in keys and cpu[keys[name]] == "unknown":
                cpu[keys[name]] = value
            elif name == "flags" and cpu["isa"] == "unknown":
                flags = sorted(f for f in value.split() if f.startswith(_ISA_PREFIXES))
                cpu["isa"] = " ".join(flags)
            elif not line.strip() and cpu["isa"] != "unknown":
                break  # the first processor's block is enough
    except OSError:
        pass
    versions = {p: importlib.metadata.version(p) for p in NUMERIC_PACKAGES}
    return {**cpu, "machine": platform.machine(), **versions}


def this_machines_record(golden: dict) -> dict | None:
    """The record of `golden` (behaviour.json's contents) made on this machine, or None."""
    here = machine()
    return next((r for r in golden["records"] if r["machine"] == here), None)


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


def resume_old_run(run_dir: pathlib.Path) -> list[dict]:
    """A copy of `OLD_RUN` at `run_dir` resumed to its third iteration by the train command in
    this process; its metrics.jsonl rows after."""
    from uav_rl import train as train_cli

    train_cli.main(["--resume", str(run_dir), "--max-iterations", "3", "--no-compile-cache"])
    return record(run_dir)["metrics"]


def main() -> None:
    import shutil
    import tempfile

    entry = {"machine": machine(), "runs": {}}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        for name, flags in RUNS.items():
            train(flags, tmp / name)
            entry["runs"][name] = record(tmp / name)
        if "--write-old-run" in sys.argv:  # resumed, it must be the uninterrupted 3 iterations
            shutil.rmtree(OLD_RUN, ignore_errors=True)
            train([*OLD_RUN_FLAGS, "--max-iterations", "2"], tmp / "old")
            shutil.copytree(tmp / "old", OLD_RUN)
            train([*OLD_RUN_FLAGS, "--max-iterations", "3"], tmp / "old3")
            entry["old_run_resumed"] = record(tmp / "old3")["metrics"]
        else:  # its first two iterations came from the machine that wrote it: its resume here
            shutil.copytree(OLD_RUN, tmp / "resumed")
            entry["old_run_resumed"] = resume_old_run(tmp / "resumed")
    golden = json.loads(GOLDEN.read_text()) if GOLDEN.exists() else {"records": []}
    others = [r for r in golden["records"] if r["machine"] != entry["machine"]]
    golden["records"] = [*others, entry]
    GOLDEN.write_text(json.dumps(golden, indent=1) + "\n")
    print(f"wrote {GOLDEN}")


if __name__ == "__main__":
    main()
