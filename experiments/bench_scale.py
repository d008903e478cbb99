"""Data-parallel scaling: env steps/s, training steps/s and time to the stopping rule against the
number of devices (`TrainConfig.devices`, `uav_rl/ppo/distributed.py`).

    python experiments/bench_scale.py                       # 1, 2, 4, ... all local devices
    python experiments/bench_scale.py --devices 1 --max-seconds 150      # one GPU
    XLA_FLAGS=--xla_force_host_platform_device_count=2 python experiments/bench_scale.py \\
        --max-iterations 2 --env-batch-per-device 64 --num-envs 64 --train-batch-size 1024 \\
        --minibatch-size 256 --num-sgd-epochs 1                         # CPU smoke run

For each device count D (powers of two up to the local device count by default):
  env:   the jitted, vmapped `AutoReset(env).step` alone (random actions, `--env-steps-per-call`
         steps in a lax.scan, median of `--env-calls` calls after a compile-and-warm-up call) on
         `--env-batch-per-device` x D envs split over the D devices: weak scaling, efficiency =
         steps/s(D) / (D x steps/s(1)).
  train: each preset (`--presets`) trained from seed 0 until its stopping rule, `--max-iterations`
         (default the preset's) or `--max-seconds` of training (compile excluded), whichever
         comes first, with the preset's global batch split over D devices (strong scaling; with
         `--scaling weak` num_envs, train_batch_size and minibatch_size are multiplied by D, a
         different algorithm per D). Recorded: compile time, training env steps/s (median over
         iterations 2..), iterations/s, the goal rate reached, and the training time until the
         paper's rule (goal rate > 0.8 in 5 consecutive iterations) and the fast preset's target
         (> 0.9 in 5) held, when they did; speedup and efficiency against D = 1.
Writes experiments/results/bench_scale_<device>.json (or --out) after every measurement, with
provenance (device names, versions, command, commit) inside; prints a table at the end.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import jax
import numpy as np
from common import provenance, result_path, write_result
from jax.sharding import NamedSharding
from jax.sharding import PartitionSpec as P

import uav_rl
from uav_rl.ppo import distributed, programs
from uav_rl.ppo.config import PPOConfig, TrainConfig, preset, preset_env
from uav_rl.ppo.train import STOP_REASONS, make_trainer
from uav_rl.runs.files import json_value

RULES = {"paper_rule": (0.8, 5), "fast_target": (0.9, 5)}
"""Goal-rate rules timed in every run: (threshold, consecutive iterations)."""


def bench_env(env, devices: int, per_device: int, steps: int, calls: int) -> dict:
    """Env steps/s of `per_device` x `devices` envs split over `devices` devices."""
    n = per_device * devices
    mesh = distributed.make_mesh(
        TrainConfig(devices=devices, num_envs=n, ppo=PPOConfig(minibatch_size=devices))
    )
    envs, rep = NamedSharding(mesh, P(distributed.AXIS)), distributed.replicated(mesh)
    wrapped = uav_rl.AutoReset(env, final_obs=True)  # as the fast preset trains
    reset = jax.jit(jax.vmap(wrapped.reset), in_shardings=envs, out_shardings=envs)
    keys = distributed.place(jax.random.split(jax.random.PRNGKey(0), n), envs)
    state = reset(keys)

    def run(state, key):
        def body(s, k):
            a = jax.random.randint(k, (n,), 0, env.num_actions)
            a = jax.lax.with_sharding_constraint(a, envs)
            return jax.lax.with_sharding_constraint(jax.vmap(wrapped.step)(s, a), envs), None

        return jax.lax.scan(body, state, jax.random.split(key, steps))[0]

    run = jax.jit(run, in_shardings=(envs, rep), out_shardings=envs, donate_argnums=0)
    key = distributed.place(jax.random.PRNGKey(1), rep)
    t = time.perf_counter()
    state = jax.block_until_ready(run(state, key))
    compile_s = time.perf_counter() - t
    times = []
    for _ in range(calls):
        t = time.perf_counter()
        state = jax.block_until_ready(run(state, key))
        times.append(time.perf_counter() - t)
    return {
        "devices": devices,
        "num_envs": n,
        "steps_per_call": steps,
        "compile_and_first_call_s": compile_s,
        "env_steps_per_s": n * steps / float(np.median(times)),
    }


def time_to_rule(history: list[dict], threshold: float, patience: int) -> dict | None:
    """Training time and iteration at which the goal rate had exceeded `threshold` in `patience`
    consecutive iterations (those that finished no episode neither count nor break it)."""
    streak = 0
    for h in history:
        if h["episodes"] > 0 and h["goal_rate"] is not None:
            streak = streak + 1 if h["goal_rate"] > threshold else 0
        if streak >= patience:
            return {
                "train_s": h["wall_s"],
                "iteration": h["iteration"],
                "env_steps": h["env_steps"],
            }
    return None


def bench_train(env, name: str, devices: int, overrides: dict, args) -> dict:
    """Trains preset `name` on `env` (the preset's, `preset_env(name)`) on `devices` devices
    until a stopping rule or the budget."""
    cfg = preset(name)
    scale = devices if args.scaling == "weak" else 1
    ppo = {k: overrides.pop(k) for k in ("minibatch_size", "num_sgd_epochs") if k in overrides}
    ppo.setdefault("minibatch_size", cfg.ppo.minibatch_size)
    ppo["minibatch_size"] *= scale
    changes = {"num_envs": cfg.num_envs, "train_batch_size": cfg.train_batch_size, **overrides}
    changes["num_envs"] *= scale
    changes["train_batch_size"] *= scale
    cfg = cfg.replace(
        ppo=dataclasses.replace(cfg.ppo, **ppo),
        devices=devices,
        eval_episodes=0,
        extra_eval_episodes=0,
        **changes,
    )
    mesh = distributed.make_mesh(cfg)
    trainer = make_trainer(cfg, env, mesh)
    init, step = programs.seed_fns(trainer, 1)
    ts = init(distributed.place(programs.seed_keys(cfg), distributed.replicated(mesh)))
    t = time.perf_counter()
    compiled = step.lower(ts).compile()
    compile_s = time.perf_counter() - t
    history, stop = [], None
    t_start = time.perf_counter()
    while stop is None:
        t = time.perf_counter()
        ts, m, _ = compiled(ts)
        m = jax.tree.map(lambda x: json_value(x[0]), jax.device_get(m))
        now = time.perf_counter()
        keys = ("iteration", "env_steps", "iteration_env_steps", "episodes", "goal_rate")
        history.append({**{k: m[k] for k in keys}, "iter_s": now - t, "wall_s": now - t_start})
        if m["stop_code"]:
            stop = STOP_REASONS[m["stop_code"]]
        elif now - t_start >= args.max_seconds:
            stop = "max_seconds"
        print(
            f"[{name} x{devices}] iter {m['iteration']:4d} | goal {m['goal_rate'] or 0:.3f} | "
            f"{m['iteration_env_steps'] / (now - t):>11,.0f} steps/s",
            flush=True,
        )
    iter_s = float(np.median([h["iter_s"] for h in history[1:] or history]))
    steps = float(np.median([h["iteration_env_steps"] for h in history[1:] or history]))
    goals = [h["goal_rate"] for h in history if h["goal_rate"] is not None]
    return {
        "preset": name,
        "devices": devices,
        "config": cfg.to_dict(),
        "compile_s": compile_s,
        "stop_reason": stop,
        "iterations": history[-1]["iteration"],
        "env_steps": history[-1]["env_steps"],
        "train_s": history[-1]["wall_s"],
        "train_env_steps_per_s": steps / iter_s,
        "iterations_per_s": 1.0 / iter_s,
        "final_goal_rate": goals[-1] if goals else None,
        "best_goal_rate": max(goals) if goals else None,
        **{rule: time_to_rule(history, *RULES[rule]) for rule in RULES},
        "history": history,
    }


def add_efficiency(rows: list[dict], key: str) -> None:
    """rows[i][key + '_speedup'] against the 1-device row, and that / devices ('_efficiency')."""
    base = next((r[key] for r in rows if r["devices"] == 1), None)
    for r in rows:
        if base:
            r[f"{key}_speedup"] = r[key] / base
            r[f"{key}_efficiency"] = r[key] / base / r["devices"]


def add_time_efficiency(rows: list[dict], rule: str) -> None:
    base = next((r[rule] for r in rows if r["devices"] == 1), None)
    for r in rows:
        if base and r[rule]:
            speedup = base["train_s"] / r[rule]["train_s"]
            r[rule] = {**r[rule], "speedup": speedup, "efficiency": speedup / r["devices"]}


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--devices", type=int, nargs="+", default=None)
    p.add_argument("--presets", nargs="*", default=["fast", "paper"])
    p.add_argument("--max-seconds", type=float, default=300.0, help="training budget per run")
    p.add_argument("--max-iterations", type=int, default=None, help="default: the preset's")
    p.add_argument("--scaling", choices=("strong", "weak"), default="strong")
    p.add_argument("--env-batch-per-device", type=int, default=16384)
    p.add_argument("--env-steps-per-call", type=int, default=32)
    p.add_argument("--env-calls", type=int, default=5)
    p.add_argument("--skip-env", action="store_true", help="no env-step measurement")
    for flag in ("num-envs", "train-batch-size", "minibatch-size", "num-sgd-epochs"):
        p.add_argument(f"--{flag}", type=int, default=None, help="override the presets' value")
    p.add_argument("--out", default=None)
    args = p.parse_args()
    local = len(jax.local_devices())
    counts = args.devices or [2**i for i in range(local.bit_length()) if 2**i <= local]
    overrides = {
        k: getattr(args, k)
        for k in ("num_envs", "train_batch_size", "minibatch_size", "num_sgd_epochs")
        if getattr(args, k) is not None
    }
    if args.max_iterations is not None:
        overrides["max_iterations"] = args.max_iterations

    out = result_path("bench_scale", args.out)
    result = {
        **provenance(),
        "devices_used": [str(d) for d in jax.local_devices()[: max(counts)]],
        "device_kinds": sorted({d.device_kind for d in jax.local_devices()}),
        "args": vars(args),
        "device_counts": counts,
        "env": [],
        "train": [],
    }
    env = uav_rl.make_env()
    if not args.skip_env:
        for d in counts:
            row = bench_env(
                env, d, args.env_batch_per_device, args.env_steps_per_call, args.env_calls
            )
            result["env"].append(row)
            add_efficiency(result["env"], "env_steps_per_s")
            print(f"[env x{d}] {row['num_envs']} envs: {row['env_steps_per_s']:,.0f} steps/s")
            write_result(out, result)
    for name in args.presets:
        train_env = uav_rl.make_env(preset_env(name))  # as `python -m uav_rl.train --preset`
        rows = []
        for d in counts:
            rows.append(bench_train(train_env, name, d, dict(overrides), args))
            add_efficiency(rows, "train_env_steps_per_s")
            for rule in RULES:
                add_time_efficiency(rows, rule)
            result["train"] = [r for r in result["train"] if r["preset"] != name] + rows
            write_result(out, result)
    print(f"\nwrote {out}\ndevice: {result['device']} x {counts}")
    _table(result)


def _table(result: dict) -> None:
    pct = lambda r, k: f"{100 * r[k]:.0f}%" if k in r else "-"
    if result["env"]:
        print(f"\n{'devices':>7}{'envs':>9}{'env steps/s':>14}{'eff':>6}")
        for r in result["env"]:
            print(
                f"{r['devices']:>7}{r['num_envs']:>9}{r['env_steps_per_s']:>14,.0f}"
                f"{pct(r, 'env_steps_per_s_efficiency'):>6}"
            )
    if result["train"]:
        print(
            f"\n{'preset':<7}{'devices':>8}{'stop':>15}{'iters':>6}{'train s':>9}"
            f"{'steps/s':>12}{'eff':>6}{'goal':>7}{'s to 0.8x5':>12}{'s to 0.9x5':>12}"
        )
        for r in result["train"]:
            rule = lambda k, r=r: f"{r[k]['train_s']:.1f}" if r[k] else "-"
            goal = "-" if r["final_goal_rate"] is None else f"{r['final_goal_rate']:.3f}"
            print(
                f"{r['preset']:<7}{r['devices']:>8}{r['stop_reason']:>15}{r['iterations']:>6}"
                f"{r['train_s']:>9.1f}{r['train_env_steps_per_s']:>12,.0f}"
                f"{pct(r, 'train_env_steps_per_s_efficiency'):>6}{goal:>7}"
                f"{rule('paper_rule'):>12}{rule('fast_target'):>12}"
            )


if __name__ == "__main__":
    main()
