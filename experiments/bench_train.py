"""Time to train: both presets, several seeds vmapped in one program, to the stopping rule.

    python experiments/bench_train.py                           # paper and fast, 3 seeds each
    python experiments/bench_train.py --presets fast --num-seeds 1 --max-iterations 3  # smoke

For each preset it runs `uav_rl.runs.loop.train_run` on the preset's env (what
`python -m uav_rl.train --preset NAME` runs) into a fresh run directory (`common.train_preset`)
and records: the compile time of the iteration, the training wall-clock to the stopping rule
(compile excluded), process start to the end of training (as if the preset ran alone in its
process), iterations and env steps per seed, the stop reason, and the test split's goal /
collision rates over the paper's 100 episodes and 1,000 more (argmax policy). Writes
experiments/results/bench_train_<device>.json (or --out) with provenance inside.
"""

from __future__ import annotations

import time

PROCESS_START = time.perf_counter()

import argparse  # noqa: E402
import tempfile  # noqa: E402

from common import provenance, result_path, train_preset, write_result  # noqa: E402

IMPORT_S = time.perf_counter() - PROCESS_START  # interpreter start to uav_rl imported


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

    result = {**provenance(), "presets": []}
    out = result_path("bench_train", args.out)
    with tempfile.TemporaryDirectory() as root:
        for name in args.presets:
            rec = train_preset(name, args.num_seeds, overrides, root, IMPORT_S)
            result["presets"].append(rec)
            write_result(out, result)  # after each preset: a cut-off run keeps the rest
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
