"""Seconds per iteration of the paper preset with several seeds vmapped, for SGD loop variants.

    python experiments/bench_paper_iteration.py                      # 5 seeds, every variant
    python experiments/bench_paper_iteration.py --variants unroll1 unroll4 --iterations 6

Each variant runs `python -m uav_rl.train --preset paper --num-seeds S` in a fresh process for
`--iterations` iterations with the stopping rule off and no evaluation, and reads the run's
metrics.jsonl: s/iteration is the training wall-clock from the end of the first iteration to the
end of the last over the iterations between (the first one warms up), also split into the
rollout and the SGD part by the env steps/s each record holds. Variants differ in how the SGD
loop runs, never in what it computes (`TrainConfig.sgd_unroll`, XLA's GPU command buffers).
Writes experiments/results/bench_paper_iteration_<device>.json (or --out).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time

from common import provenance, result_path, timeit, write_result

# label -> (train flags, extra XLA flags)
VARIANTS = {
    "unroll1": (["--sgd-unroll", "1"], ""),
    "unroll1_autotune0": (["--sgd-unroll", "1"], "--xla_gpu_autotune_level=0"),
    "unroll4": (["--sgd-unroll", "4"], ""),
    "unroll13": (["--sgd-unroll", "13"], ""),
    "unroll4_cmdbuf_while": (
        ["--sgd-unroll", "4"],
        "--xla_gpu_enable_command_buffer=+WHILE,+CONDITIONAL",
    ),
}


def run_variant(label: str, num_seeds: int, iterations: int, root: str) -> dict:
    flags, xla = VARIANTS[label]
    run_dir = os.path.join(root, label)
    cmd = [
        sys.executable,
        "-m",
        "uav_rl.train",
        "--preset",
        "paper",
        "--num-seeds",
        str(num_seeds),
        "--max-iterations",
        str(iterations),
        "--stop-patience",
        "0",
        "--eval-episodes",
        "0",
        "--extra-eval-episodes",
        "0",
        "--no-compile-cache",
        *flags,
        "--out",
        run_dir,
    ]
    env = dict(os.environ)
    if xla:
        env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " " + xla).strip()
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    total = time.perf_counter() - t0
    rec = {"variant": label, "flags": flags, "xla_flags": xla, "total_s": total}
    if proc.returncode:
        rec["error"] = (proc.stdout + proc.stderr)[-2000:]
        return rec
    m = re.search(r"compiled the iteration in ([\d.]+) s", proc.stdout)
    rec["compile_s"] = float(m.group(1)) if m else None
    with open(os.path.join(run_dir, "metrics.jsonl")) as f:
        rows = [json.loads(line) for line in f]
    walls = sorted({r["iteration"]: r["wall_s"] for r in rows}.items())
    (i0, w0), (i1, w1) = walls[0], walls[-1]
    rec["iterations_timed"] = i1 - i0
    rec["s_per_iteration"] = (w1 - w0) / (i1 - i0)
    rec["env_steps_per_iteration"] = sum(r["iteration_env_steps"] for r in rows) / len(walls)
    rec["goal_rate_last"] = [r["goal_rate"] for r in rows if r["iteration"] == i1]
    return rec


def split(num_seeds: int, reps: int) -> dict:
    """In this process: the paper preset's vmapped iteration and its rollout alone (the same
    state, jitted apart), median of `reps` after a warm-up; the rest of the iteration is GAE
    and SGD."""
    import jax
    import numpy as np

    import uav_rl
    from uav_rl.ppo import programs
    from uav_rl.ppo.config import preset, preset_env
    from uav_rl.ppo.train import make_trainer

    config = preset("paper").replace(num_seeds=num_seeds, stop_patience=0)
    trainer = make_trainer(config, uav_rl.make_env(preset_env("paper")))  # as the CLI's env
    init, step = programs.seed_fns(trainer, num_seeds)
    ts = init(programs.seed_keys(config))
    iteration = jax.jit(jax.vmap(trainer.iteration))
    rollout = jax.jit(jax.vmap(trainer.rollout))
    keys = jax.random.split(jax.random.PRNGKey(0), num_seeds)

    it_s = timeit(iteration, ts, reps=reps)
    roll_s = timeit(rollout, ts, keys, reps=reps)
    # the CLI's step (guarded for stopped seeds, with the params' finite flags), its outputs
    # brought to the host and checked
    state = jax.tree.map(lambda x: x.copy(), ts)
    times = []
    for _ in range(reps + 1):
        t = time.perf_counter()
        state, m, finite = step(state)
        m, finite = jax.device_get((m, finite))
        if not all(np.all(f) for f in jax.tree.leaves(finite)):
            raise SystemExit("non-finite params in the paper preset's step")
        times.append(time.perf_counter() - t)
    return {
        "iteration_s": it_s,
        "rollout_s": roll_s,
        "gae_and_sgd_s": it_s - roll_s,
        "cli_step_s": float(np.median(times[1:])),
    }


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    p.add_argument("--num-seeds", type=int, default=5)
    p.add_argument("--iterations", type=int, default=12)
    p.add_argument("--split-reps", type=int, default=5, help="0: no rollout / SGD split")
    p.add_argument("--out", default=None)
    args = p.parse_args()
    result = {
        **provenance(),
        "num_seeds": args.num_seeds,
        "iterations": args.iterations,
        "variants": [],
    }
    out = result_path("bench_paper_iteration", args.out)
    with tempfile.TemporaryDirectory() as root:
        for label in args.variants:
            rec = run_variant(label, args.num_seeds, args.iterations, root)
            result["variants"].append(rec)
            print(json.dumps(rec), flush=True)
            write_result(out, result)  # after each variant: a cut-off run keeps the rest
    if args.split_reps:
        result["split"] = split(args.num_seeds, args.split_reps)
        print(json.dumps(result["split"]))
        write_result(out, result)
    print(f"\nwrote {out}")
    for r in result["variants"]:
        if "error" in r:
            print(f"{r['variant']:<24} failed: {r['error'][-200:]}")
        else:
            print(
                f"{r['variant']:<24} {r['s_per_iteration']:.3f} s/iteration "
                f"(compile {r['compile_s']:.1f} s, {r['env_steps_per_iteration']:,.0f} steps)"
            )


if __name__ == "__main__":
    main()
