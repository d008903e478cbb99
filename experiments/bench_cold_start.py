"""From a cold start: `python -m uav_rl.train --preset fast` timed as a user runs it, twice, and
the evaluator on its own.

    python experiments/bench_cold_start.py                 # the fast preset, cold then warm
    python experiments/bench_cold_start.py --train-args --max-iterations 2 --eval-episodes 20 \\
        --extra-eval-episodes 0 --num-envs 64 --train-batch-size 2048 --minibatch-size 512

1. The train command runs twice in fresh processes that share one new, empty compilation cache
   (`UAV_RL_COMPILE_CACHE`): the first run compiles everything, the second finds it cached.
   Each line the process prints is time-stamped as it arrives, which splits the wall-clock
   from process start to exit into start-up (imports, env, init: to the iteration's compile),
   compile, training (to the last iteration's line), evaluation (to the last "eval" line, with
   curves and the SPL planner) and writing (to exit).
   The checkpoints saved inside the loop show as late iteration lines (`checkpoints_in_loop`).
2. The evaluator (`uav_rl.runs.evaluate.evaluate_params`, what training and
   `python -m uav_rl.evaluate` call; no trainer built) on a shipped policy's seeds: argmax then
   sampled then argmax again over `--episodes` test episodes, each seed's wall-clock, and how
   many XLA compiles each call ran (one rollout serves every seed and mode, so the later calls
   should compile nothing).
Writes experiments/results/bench_cold_start_<device>.json (or --out) with provenance inside.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time

from common import provenance, result_path, write_result


def timed_lines(cmd: list[str], env: dict[str, str]) -> tuple[list[tuple[float, str]], float, int]:
    """Runs `cmd`; returns its output lines with their arrival time (s from process start), the
    wall-clock to exit and the exit status."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, bufsize=1
    )
    lines = []
    for line in proc.stdout:
        lines.append((time.perf_counter() - t0, line.rstrip("\n")))
        print(f"  {lines[-1][0]:7.2f} s | {lines[-1][1]}", flush=True)
    rc = proc.wait()
    return lines, time.perf_counter() - t0, rc


def breakdown(lines: list[tuple[float, str]], total: float) -> dict[str, float]:
    """Start-up, compile, train, evaluate, write (s) from the time-stamped log of a train run."""
    compiled = next((t, line) for t, line in lines if "compiled the iteration in" in line)
    compile_s = float(re.search(r"in ([\d.]+) s", compiled[1]).group(1))
    iters = [t for t, line in lines if re.match(r"iter\s+\d+/\d+", line)]
    evals = [t for t, line in lines if line.startswith("eval seed")]
    end_train = iters[-1] if iters else compiled[0]
    end_eval = evals[-1] if evals else end_train
    extra = {}
    if m := re.search(r"traced in ([\d.]+) s", compiled[1]):
        extra["trace_s"] = float(m.group(1))  # of compile_s: tracing and lowering
    warm = next((line for _, line in lines if "compiled the test evaluation in" in line), "")
    if m := re.search(r"in ([\d.]+) s and planned .* in ([\d.]+) s .*waited ([\d.]+) s", warm):
        # the test evaluation's compile and SPL planning in a thread, and the wait for them
        extra["eval_warm_up"] = dict(
            zip(("compile_s", "plan_s", "waited_s"), map(float, m.groups()), strict=True)
        )
    return {
        "startup_s": compiled[0] - compile_s,
        "compile_s": compile_s,
        "train_s": end_train - compiled[0],
        "evaluate_s": end_eval - end_train,
        "write_s": total - end_eval,
        "total_s": total,
        "iterations": len(iters),
        **extra,
    }


def checkpoint_cost(lines: list[tuple[float, str]], every: int) -> dict[str, float | list]:
    """What the checkpoints inside the loop cost, from the time-stamped iteration lines: the
    loop saves after it logs iteration k (k a multiple of `every`), so line k + 1 comes late.
    The median time between two lines without a save between them, the times of the lines
    after a save, and their excess over that median summed."""
    its = [(t, int(m.group(1))) for t, line in lines if (m := re.match(r"iter\s+(\d+)/\d+", line))]
    gaps = [(t1 - t0, k1) for (t0, _), (t1, k1) in zip(its, its[1:], strict=False)]
    after = [g for g, k in gaps if (k - 1) % every == 0]
    plain = [g for g, k in gaps[2:] if (k - 1) % every]  # the first ones warm up
    median = statistics.median(plain) if plain else float("nan")
    return {
        "iteration_median_s": median,
        "after_checkpoint_s": after,
        "checkpoint_excess_s": sum(g - median for g in after),
    }


def bench_command(train_args: list[str], runs: int, root: str) -> list[dict]:
    cache = os.path.join(root, "compile_cache")
    env = {**os.environ, "UAV_RL_COMPILE_CACHE": cache, "PYTHONUNBUFFERED": "1"}
    env.pop("JAX_COMPILATION_CACHE_DIR", None)  # it would win over ours
    out = []
    for i in range(runs):
        run_dir = os.path.join(root, f"run{i}")
        cmd = [sys.executable, "-m", "uav_rl.train", *train_args, "--out", run_dir]
        print(f"run {i} ({'cold' if i == 0 else 'warm'} cache): {' '.join(cmd)}", flush=True)
        lines, total, rc = timed_lines(cmd, env)
        if rc:
            raise SystemExit(f"train exited with status {rc}")
        rec = {"run": i, "cache": "cold" if i == 0 else "warm", **breakdown(lines, total)}
        with open(os.path.join(run_dir, "eval.json")) as f:
            ev = json.load(f)
        rec["test_goal_rate"] = ev["goal_rate"]
        rec["test_goal_rate_sampled"] = ev.get("sampled", {}).get("goal_rate")
        with open(os.path.join(run_dir, "config.json")) as f:
            every = json.load(f)["train"]["checkpoint_every"]
        rec["checkpoints_in_loop"] = checkpoint_cost(lines, every)
        rec["log"] = [f"{t:.2f} {line}" for t, line in lines]
        out.append(rec)
        print(json.dumps({k: v for k, v in rec.items() if k != "log"}), flush=True)
    return out


COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"
"""JAX's monitoring event of one XLA compile."""


def bench_evaluator(policy_name: str, episodes: int) -> dict:
    import jax

    from uav_rl.ppo.networks import image_shape
    from uav_rl.runs import checkpoint, evaluate
    from uav_rl.runs.policies import load_config, make_env_for, networks_for, resolve_run

    compiles = []
    jax.monitoring.register_event_duration_secs_listener(
        lambda event, _s, **_kw: compiles.append(1) if event == COMPILE_EVENT else None
    )

    run = resolve_run(policy_name)
    config = load_config(run)
    params, _ = checkpoint.restore_params(run / "checkpoints")
    env = make_env_for(run, split="test")
    networks = networks_for(config.ppo, env.num_actions, image_shape(env.config))
    calls = []
    for deterministic in (True, False, True):
        before, t0 = len(compiles), time.perf_counter()
        res = evaluate.evaluate_params(
            networks,
            config.ppo,
            params,
            env,
            num_episodes=episodes,
            deterministic=deterministic,
            seed=config.seed,
        )
        per_seed = res.get("per_seed", [res])
        calls.append(
            {
                "deterministic": deterministic,
                "wall_s": time.perf_counter() - t0,
                "per_seed_rollout_s": [r["eval_wall_s"] for r in per_seed],
                "goal_rate": res["goal_rate"],
                "xla_compiles": len(compiles) - before,
            }
        )
        print(json.dumps(calls[-1]), flush=True)
    return {
        "policy": policy_name,
        "episodes": episodes,
        "num_seeds": len(per_seed),
        "xla_compiles": sum(c["xla_compiles"] for c in calls),
        "calls": calls,
        # every rollout after the first one of the process: compiled already
        "rollout_s_after_compile": [s for c in calls for s in c["per_seed_rollout_s"]][1:],
    }


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--runs", type=int, default=2, help="train commands (the first one cold)")
    p.add_argument("--policy", default="pretrained:fast", help="the evaluator's policy")
    p.add_argument(
        "--episodes", type=int, default=1000, help="the evaluator's test episodes (0: skip it)"
    )
    p.add_argument(
        "--xla-flags", default="", help="added to XLA_FLAGS of every process (e.g. autotuning)"
    )
    p.add_argument("--out", default=None)
    p.add_argument(
        "--train-args",
        nargs=argparse.REMAINDER,
        default=["--preset", "fast"],
        help="the train command's flags (default: --preset fast); must come last",
    )
    args = p.parse_args()
    if args.xla_flags:  # before JAX starts here; the train processes inherit it
        os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {args.xla_flags}".strip()
    result = {
        **provenance(),
        "train_args": args.train_args,
        "xla_flags": args.xla_flags,
        "settings": {k: v for k, v in os.environ.items() if k.startswith("UAV_RL_")},
    }
    with tempfile.TemporaryDirectory() as root:
        result["train_command"] = bench_command(args.train_args, args.runs, root)
    if args.episodes:
        result["evaluator"] = bench_evaluator(args.policy, args.episodes)
    out = result_path("bench_cold_start", args.out)
    write_result(out, result)
    print(f"\nwrote {out}")
    for r in result["train_command"]:
        print(
            f"{r['cache']:>5}: {r['total_s']:.1f} s = start-up {r['startup_s']:.1f} + compile "
            f"{r['compile_s']:.1f} + train {r['train_s']:.1f} ({r['iterations']} iterations) + "
            f"evaluate {r['evaluate_s']:.1f} + write {r['write_s']:.1f}"
        )
    ev = result.get("evaluator")
    if ev is None:
        return
    print(
        f"evaluator: {ev['episodes']} episodes x {ev['num_seeds']} seeds x 3 calls, "
        f"XLA compiles per call {[c['xla_compiles'] for c in ev['calls']]}; after compile "
        f"{min(ev['rollout_s_after_compile']):.3f}-{max(ev['rollout_s_after_compile']):.3f} s"
    )


if __name__ == "__main__":
    main()
