"""Time to train: both presets, several seeds vmapped in one program, to the stopping rule.

    python experiments/bench_train.py                           # paper and fast, 3 seeds each
    python experiments/bench_train.py --presets fast --num-seeds 1 --max-iterations 3  # smoke

For each preset it runs `uav_rl.ppo.runner.train_run` (what `python -m uav_rl.train` runs) into a
fresh run directory and records: the compile time of the iteration, the training wall-clock to
the stopping rule (compile excluded), process start to the end of training, iterations and env
steps per seed, the stop reason, and the test split's goal / collision rates over the paper's
100 episodes and 1,000 more (argmax policy). Writes
experiments/results/bench_train_<device>.json (or --out) with provenance inside.
"""

from __future__ import annotations

import time

PROCESS_START = time.perf_counter()

import argparse  # noqa: E402
import os  # noqa: E402
import re  # noqa: E402
import tempfile  # noqa: E402

from uav_rl import provenance  # noqa: E402
from uav_rl.ppo import runner  # noqa: E402
from uav_rl.ppo.config import preset  # noqa: E402

IMPORT_S = time.perf_counter() - PROCESS_START  # interpreter start to uav_rl imported


def bench_preset(
    name: str, num_seeds: int, overrides: dict, run_root: str, process_start: float | None = None
) -> dict:
    """Trains and evaluates one preset into run_root/name; `process_start` (perf_counter) is the
    caller's start, for the process-start-to-trained time (default: this module's import)."""
    import_s = IMPORT_S if process_start is None else time.perf_counter() - process_start
    config = preset(name).replace(
        **{"num_seeds": num_seeds, "extra_eval_episodes": 1000, **overrides}
    )
    lines: list[str] = []
    trained_at: list[float] = []  # when the runner logged the first "stopped by" line

    def log(line: str) -> None:
        if not trained_at and re.match(r"seed \d+: stopped by", line):
            trained_at.append(time.perf_counter())
        lines.append(line)
        print(f"[{name}] {line}", flush=True)

    t0 = time.perf_counter()
    result = runner.train_run(config, os.path.join(run_root, name), preset_name=name, log=log)
    total = time.perf_counter() - t0
    compile_s = next(
        float(m.group(1))
        for line in lines
        if (m := re.search(r"compiled the iteration in ([\d.]+) s", line))
    )
    training = result["training"]
    per_seed_eval = result.get("per_seed", [result])
    first = [r["sets"]["first"] for r in per_seed_eval]
    extra = [r["sets"]["extra"] for r in per_seed_eval]
    sampled = result.get("sampled")  # the sampling policy's evaluation, when the config asks
    sampled_extra = (
        [r["sets"]["extra"] for r in sampled.get("per_seed", [sampled])]
        if sampled
        else [None] * len(extra)
    )
    return {
        "preset": name,
        "config": config.to_dict(),
        "num_seeds": num_seeds,
        "compile_s": compile_s,
        "train_wall_s": training["wall_s"],  # compile excluded, all seeds together
        "preset_total_s": total,  # env build + compile + training + evaluation
        # as if this preset ran alone in its own process: imports, env build, compile, training
        "process_start_to_trained_s": import_s + trained_at[0] - t0,
        "per_seed": [
            {
                **s,
                "test_goal_rate_100": g["goal_rate"],
                "test_goal_rate_100_ci95": g["goal_rate_ci95"],
                "test_collision_rate_100": g["collision_rate"],
                "num_episodes_first": g["num_episodes"],
                "num_episodes_extra": e["num_episodes"],
                "test_goal_rate_1000": e["goal_rate"],
                "test_goal_rate_1000_ci95": e["goal_rate_ci95"],
                "test_collision_rate_1000": e["collision_rate"],
                "test_timeout_rate_1000": e["timeout_rate"],
                "spl_1000": e.get("spl"),
                **(
                    {
                        "test_goal_rate_1000_sampled": x["goal_rate"],
                        "test_goal_rate_1000_sampled_ci95": x["goal_rate_ci95"],
                    }
                    if x
                    else {}
                ),
            }
            for s, g, e, x in zip(training["per_seed"], first, extra, sampled_extra, strict=True)
        ],
        "test_goal_rate_1000_mean": sum(e["goal_rate"] for e in extra) / len(extra),
        "test_collision_rate_1000_mean": sum(e["collision_rate"] for e in extra) / len(extra),
        "log": lines,
    }


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--presets", nargs="+", default=["paper", "fast"])
    p.add_argument("--num-seeds", type=int, default=3)
    p.add_argument("--num-envs", type=int, default=None, help="override the presets' env count")
    p.add_argument("--max-iterations", type=int, default=None)
    p.add_argument("--out", default=None)
    args = p.parse_args()
    overrides = {}
    if args.num_envs is not None:
        overrides["num_envs"] = args.num_envs
    if args.max_iterations is not None:
        overrides["max_iterations"] = args.max_iterations

    result = {**provenance.provenance(), "presets": []}
    out = args.out or os.path.join(
        os.path.dirname(__file__), "results", f"bench_train_{provenance.device_slug()}.json"
    )
    with tempfile.TemporaryDirectory() as root:
        for name in args.presets:
            result["presets"].append(bench_preset(name, args.num_seeds, overrides, root))
            provenance.write_result(out, result)  # after each preset: a cut-off run keeps the rest
    print(f"\nwrote {out}\ndevice: {result['device']}")
    print(
        f"{'preset':<8}{'seed':>5}{'stop':>16}{'iters':>7}{'env steps':>12}{'train s':>9}"
        f"{'goal@100':>10}{'goal@1000':>11}{'coll@1000':>11}"
    )
    for r in result["presets"]:
        for s in r["per_seed"]:
            print(
                f"{r['preset']:<8}{s['seed']:>5}{str(s['stop_reason']):>16}{s['iterations']:>7}"
                f"{s['env_steps']:>12,}{s['wall_s']:>9.1f}{s['test_goal_rate_100']:>10.2f}"
                f"{s['test_goal_rate_1000']:>11.3f}{s['test_collision_rate_1000']:>11.3f}"
            )
        print(
            f"{r['preset']:<8} compile {r['compile_s']:.1f} s, training {r['train_wall_s']:.1f} s,"
            f" process start to trained {r['process_start_to_trained_s']:.1f} s"
        )


if __name__ == "__main__":
    main()
