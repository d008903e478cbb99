"""Evaluate the greedy and oracle baselines on the train and test splits.

    python experiments/eval_baselines.py                     # 1,000 episodes per split and policy
    python experiments/eval_baselines.py --num-episodes 100 --out /tmp/b.json

Prints a table and writes a JSON file (default experiments/results/baselines_<device>.json) with
each (policy, split)'s outcome rates, 95 % Wilson intervals, SPL and mean episode/path lengths,
with provenance (device, versions, command and commit) inside.
SPL's reference l_i is the geometric shortest path from the start to the goal's disk (quad
radius inflation, `planner.shortest_path_length` minus the goal radius).
"""

from __future__ import annotations

import dataclasses
import pathlib
import time

import jax
import numpy as np
import tyro
from common import provenance, result_path, write_result

import uav_rl
from uav_rl import baselines, evaluation, planner


@dataclasses.dataclass(frozen=True)
class Args:
    num_episodes: int = 1000
    """Episodes per (policy, split)."""
    seed: int = 0
    """Episode i of a split uses the i-th key of split(PRNGKey(seed)); both policies see the same
    starts and goals."""
    batch_size: int = 250
    """Episodes run in parallel (bounds memory)."""
    splits: tuple[str, ...] = ("test", "train")
    """Which start/goal splits to evaluate."""
    out: pathlib.Path | None = None
    """Where to write the results (JSON); default experiments/results/baselines_<device>.json."""


def evaluate(args: Args) -> dict:
    """Runs every (policy, split) and returns the results dict written to `args.out`."""
    results = {}
    for split in args.splits:
        env = uav_rl.make_env(split=split)
        cfg = env.config
        oracle_act, oracle_plan = baselines.oracle_policy(env)
        policies = {
            "greedy": (baselines.greedy_policy(env), None),
            "oracle": (oracle_act, oracle_plan),
        }
        runs, walls = {}, {}
        for name, (act, params) in policies.items():
            t0 = time.perf_counter()
            runs[name] = evaluation.run_episodes(
                env,
                act,
                jax.random.key(args.seed),  # the same starts and goals for every policy
                args.num_episodes,
                act_params=params,
                batch_size=args.batch_size,
            )
            walls[name] = time.perf_counter() - t0
            print(f"{name}/{split}: {args.num_episodes} episodes in {walls[name]:.1f} s")
        start, goal = runs["greedy"]["start"][:, :2], runs["greedy"]["goal"][:, :2]
        to_goal = planner.shortest_path_length(cfg.world.layout, start, goal, cfg.quad_radius_m)
        shortest = to_goal - cfg.goal_radius_m  # to the goal's disk: the episode ends there
        for name, eps in runs.items():
            results[f"{name}/{split}"] = {
                **evaluation.summarize(eps, shortest),
                "wall_s": walls[name],
            }
        results[f"shortest/{split}"] = {
            "mean_shortest_path_m": float(np.mean(to_goal)),
            "mean_straight_line_m": float(np.mean(np.linalg.norm(goal - start, axis=-1))),
            "blocked_fraction": float(
                np.mean(to_goal > np.linalg.norm(goal - start, axis=-1) + 1e-6)
            ),
        }
    return results


def _rate(s: dict, name: str) -> str:
    lo, hi = s[f"{name}_rate_ci95"]
    return f"{s[f'{name}_rate']:.3f} [{lo:.3f},{hi:.3f}]"


def _table(results: dict) -> str:
    rows = [
        f"{'policy/split':<14} {'goal':>22} {'collision':>22} {'timeout':>8} {'SPL':>6} "
        f"{'steps':>7} {'path m':>7}"
    ]
    for name, s in results.items():
        if name.startswith("shortest/"):
            continue
        rows.append(
            f"{name:<14} {_rate(s, 'goal'):>22} {_rate(s, 'collision'):>22} "
            f"{s['timeout_rate']:>8.3f} {s['spl']:>6.3f} {s['mean_episode_length']:>7.1f} "
            f"{s['mean_path_length']:>7.2f}"
        )
    return "\n".join(rows)


def main(args: Args) -> None:
    t0 = time.perf_counter()
    results = evaluate(args)
    total = time.perf_counter() - t0
    print(_table(results))
    print(f"total wall time {total:.1f} s")
    record = {
        **provenance(),
        "results": results,
        "num_episodes": args.num_episodes,
        "seed": args.seed,
        "batch_size": args.batch_size,
        "total_wall_s": total,
    }
    out = result_path("baselines", args.out)
    write_result(out, record)
    print(f"wrote {out}")


if __name__ == "__main__":
    main(tyro.cli(Args))
