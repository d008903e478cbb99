"""Same seed, same config, same numbers? Trains one seed three times on this device and compares.

    python experiments/determinism.py                                  # fast preset, 5 iterations
    python experiments/determinism.py --deterministic-ops              # XLA's deterministic GPU ops
    python experiments/determinism.py --num-envs 64 --train-batch-size 2048 --minibatch-size 512

Runs (each with `uav_rl.runs.loop.train_run` on the preset's env, what
`python -m uav_rl.train --preset NAME` runs, in one process):
`a` and `b` train `--iterations` iterations from scratch; `c` does too, then loses every
checkpoint after the middle one (as if killed there) and resumes to the end (`--resume`). `a` vs
`b` measures repeatability, `a` vs `c` the exactness of a resume. For each pair: every
metrics.jsonl key but the clock's (max |difference| over the iterations, equal or not), every
array of the final checkpoint's state (params, optimizer state, RNG, env states; max
|difference|, bitwise equal or not) and eval.json (test split, argmax). Writes
experiments/results/determinism_<device>.json (or --out) with provenance.
Runs b and c load a's compiled programs from a persistent cache, so the comparison is of
executions of the same programs (`--recompile` compiles each run afresh, in this process).
`--fresh-process` runs b instead as `python -m uav_rl.train --config-file A/config.json` in a
new process with no compilation cache: a compile of its own, with XLA's GPU autotuning run
again, as when a user runs the same command twice (docs/robustness.md). `--autotune-level N`
sets `--xla_gpu_autotune_level=N` (0: no autotuning) for every run.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile

VOLATILE = ("sps", "wall_s", "eval_wall_s", "provenance")
"""Keys that measure the clock or name the process: left out of every comparison."""


def parse(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--preset", default="fast", choices=("paper", "fast"))
    p.add_argument("--iterations", type=int, default=5, help="iterations per run (>= 2)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--num-envs", type=int, help="override the preset's")
    p.add_argument("--train-batch-size", type=int, help="override the preset's")
    p.add_argument("--minibatch-size", type=int, help="override the preset's")
    p.add_argument("--eval-episodes", type=int, default=100)
    p.add_argument(
        "--deterministic-ops",
        action="store_true",
        help="set XLA_FLAGS=--xla_gpu_deterministic_ops=true before JAX starts",
    )
    p.add_argument(
        "--recompile",
        action="store_true",
        help="compile every run afresh (default: runs b and c load a's programs from a cache)",
    )
    p.add_argument(
        "--fresh-process",
        action="store_true",
        help="run b in a new process that compiles afresh (no cache shared with a)",
    )
    p.add_argument(
        "--autotune-level",
        type=int,
        choices=range(5),
        metavar="{0..4}",
        help="set XLA_FLAGS=--xla_gpu_autotune_level=N for every run (0: off)",
    )
    p.add_argument("--out", help="result JSON (default experiments/results/determinism_<dev>.json)")
    args = p.parse_args(argv)
    if args.iterations < 2:
        p.error(f"--iterations must be an int >= 2; got {args.iterations}")
    return args


def max_abs_diff(a, b) -> float | None:
    """max |a - b| over numbers; for None (a NaN rate) or a string, 0 if equal, else None."""
    import numpy as np

    if a is None or b is None or isinstance(a, str) or isinstance(b, str):
        return 0.0 if a == b else None
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if a.shape != b.shape:
        return float("inf")
    return float(np.max(np.abs(a - b), initial=0.0))


def compare_metrics(rows_a: list[dict], rows_b: list[dict]) -> dict:
    keys = sorted({k for r in rows_a + rows_b for k in r} - set(VOLATILE))
    out = {}
    for k in keys:
        va, vb = [r.get(k) for r in rows_a], [r.get(k) for r in rows_b]
        diffs = [max_abs_diff(x, y) for x, y in zip(va, vb, strict=False)]
        numeric = [d for d in diffs if d is not None]
        out[k] = {
            "equal": va == vb,
            "max_abs_diff": max(numeric) if numeric else None,
            "first_differing_iteration": next(
                (r.get("iteration") for r, x, y in zip(rows_a, va, vb, strict=False) if x != y),
                None,
            ),
        }
    return {
        "rows": [len(rows_a), len(rows_b)],
        "all_equal": len(rows_a) == len(rows_b) and all(v["equal"] for v in out.values()),
        "keys": out,
    }


def compare_states(a: dict, b: dict) -> dict:
    leaves = {}
    for k in sorted(set(a) | set(b)):
        if k not in a or k not in b:
            leaves[k] = {"bitwise_equal": False, "max_abs_diff": None, "missing": True}
            continue
        x, y = a[k], b[k]
        same = x.dtype == y.dtype and x.shape == y.shape
        bitwise = bool(same and x.tobytes() == y.tobytes())
        leaves[k] = {"bitwise_equal": bitwise, "max_abs_diff": max_abs_diff(x, y)}
    params = {k: v for k, v in leaves.items() if k.startswith(".params")}
    finite = [v["max_abs_diff"] for v in params.values() if v["max_abs_diff"] is not None]
    return {
        "leaves": len(leaves),
        "bitwise_equal_leaves": sum(v["bitwise_equal"] for v in leaves.values()),
        "all_bitwise_equal": all(v["bitwise_equal"] for v in leaves.values()),
        "params_max_abs_diff": max(finite) if finite else None,
        "differing": {k: v for k, v in leaves.items() if not v["bitwise_equal"]},
    }


def stable(x):
    if isinstance(x, dict):
        return {k: stable(v) for k, v in x.items() if k not in VOLATILE}
    if isinstance(x, list):
        return [stable(v) for v in x]
    return x


def fresh_process_run(config_file: pathlib.Path, out: pathlib.Path) -> None:
    """`python -m uav_rl.train --config-file config_file --out out` in a new process that
    shares no compilation cache with this one (XLA_FLAGS are inherited)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_PERSISTENT_CACHE")}
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    env["UAV_RL_COMPILE_CACHE"] = "0"  # nor the CLI's own cache
    cmd = [sys.executable, "-m", "uav_rl.train", "--config-file", str(config_file)]
    subprocess.run([*cmd, "--out", str(out)], env=env, check=True)


def main(argv: list[str] | None = None) -> dict:
    args = parse(sys.argv[1:] if argv is None else argv)

    def add_flag(flag: str) -> None:  # before JAX starts
        os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {flag}".strip()

    if args.deterministic_ops:
        add_flag("--xla_gpu_deterministic_ops=true")
    if args.autotune_level is not None:
        add_flag(f"--xla_gpu_autotune_level={args.autotune_level}")
    cache = tempfile.TemporaryDirectory()
    if not args.recompile:  # before JAX starts: b and c then run a's executables
        os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", cache.name)
        os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
        os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")

    from common import provenance, result_path, write_result

    from uav_rl.ppo.config import preset, preset_env
    from uav_rl.runs import checkpoint
    from uav_rl.runs.files import read_jsonl
    from uav_rl.runs.loop import train_run

    changes = {
        "seed": args.seed,
        "max_iterations": args.iterations,
        "checkpoint_every": 1,
        "keep_checkpoints": args.iterations,  # run c resumes from the middle one
        "stop_patience": 0,  # the same number of iterations in every run
        "eval_episodes": args.eval_episodes,
        "extra_eval_episodes": 0,
        "eval_sampled": False,
    }
    for k in ("num_envs", "train_batch_size"):
        if getattr(args, k) is not None:
            changes[k] = getattr(args, k)
    base = preset(args.preset)
    if args.minibatch_size is not None:
        changes["ppo"] = dataclasses.replace(base.ppo, minibatch_size=args.minibatch_size)
    config = base.replace(**changes)
    env_config = preset_env(args.preset)  # the preset's compile options, as its CLI runs

    log = lambda line: print(line, flush=True)
    run_kwargs = dict(env_config=env_config, preset_name=args.preset, log=log)
    with tempfile.TemporaryDirectory() as root:
        runs = {name: pathlib.Path(root) / name for name in "abc"}
        for name in "ab":
            print(f"== run {name}: {args.iterations} iterations", flush=True)
            if name == "b" and args.fresh_process:
                fresh_process_run(runs["a"] / "config.json", runs["b"])
            else:
                train_run(config, runs[name], **run_kwargs)
        half = args.iterations // 2
        print(f"== run c: trained, cut back to checkpoint {half}, resumed", flush=True)
        train_run(config, runs["c"], **run_kwargs)
        for step in runs["c"].joinpath("checkpoints").iterdir():
            if step.name.isdigit() and int(step.name) > half:  # as if killed after `half`
                shutil.rmtree(step)
        (runs["c"] / "eval.json").unlink()
        train_run(config, runs["c"], resume=True, **run_kwargs)

        read = {n: read_jsonl(d / "metrics.jsonl") for n, d in runs.items()}
        state = {n: checkpoint.restore_arrays(d / "checkpoints") for n, d in runs.items()}
        evals = {n: json.loads((d / "eval.json").read_text()) for n, d in runs.items()}

    result = {
        "config": config.to_dict(),
        "preset": args.preset,
        "iterations": args.iterations,
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "recompiled": args.recompile,
        "b_in_fresh_process": args.fresh_process,
        "volatile_keys_ignored": list(VOLATILE),
        "provenance": provenance(),
    }
    for pair, (x, y) in {"repeat": ("a", "b"), "resume": ("a", "c")}.items():
        metrics = compare_metrics(read[x], read[y])
        states = compare_states(state[x], state[y])
        same_eval = stable(evals[x]) == stable(evals[y])
        result[pair] = {
            "runs": [x, y],
            "bitwise_equal": metrics["all_equal"] and states["all_bitwise_equal"] and same_eval,
            "metrics": metrics,
            "final_state": states,
            "eval_equal": same_eval,
            "eval_goal_rate": [evals[x].get("goal_rate"), evals[y].get("goal_rate")],
        }
        print(
            f"{pair}: bitwise equal {result[pair]['bitwise_equal']} "
            f"(metrics {metrics['all_equal']}, "
            f"state leaves {states['bitwise_equal_leaves']}/{states['leaves']}, "
            f"params max |diff| {states['params_max_abs_diff']}, eval {same_eval})"
        )

    out = result_path("determinism", args.out)
    write_result(out, result)
    print(f"wrote {out}")
    return result


if __name__ == "__main__":
    main()
