"""The paper's protocol end to end, over seeds, with its figures and our baselines.

    python experiments/reproduce_paper.py                 # 5 seeds of paper and fast, baselines
    python experiments/reproduce_paper.py --num-seeds 2 --max-iterations 2 --num-envs 64 \
        --train-batch-size 2048 --extra-episodes 20 --out-dir /tmp/repro   # a smoke run

For each preset (`paper`, `fast`) it trains `--num-seeds` seeds vmapped in one program (what
`python -m uav_rl.train --num-seeds N` runs) to the stopping rule, and records per seed: the
iterations and env steps to the stopping rule (paper: 54), the mean return and goal rate of every
iteration (the paper's Figs. 3 and 4), and the test split's goal / collision / timeout rates
over the paper's 100 episodes and over 1,000 more, with 95% Wilson intervals, and SPL (argmax
policy), and the sampling policy's goal rate over the 1,000 (RLlib 1.x's `compute_action`
sampled by default: the paper does not say which its test used). The greedy and oracle
baselines fly the same test episodes. Timings as `bench_train.py` (compile apart;
`common.train_preset`).

The paper's run had no iteration cap: it trained until the rule held. The `paper` preset's
cap of 100 iterations exists so that `python -m uav_rl.train` ends within 15 minutes on 2 CPU
cores, and it cuts seeds that would stop at 100-200 (one seed on the CPU stopped after 143), so
here the `paper` preset runs up to `PAPER_PROTOCOL_MAX_ITERATIONS` (300) unless
`--max-iterations` says otherwise; the `fast` preset keeps its own cap (150).

`--merge` keeps the presets and baselines that the existing `paper_<device>.json` holds and
this run does not redo (same device, versions and commit, else it refuses), for a protocol
split over several calls of a time-limited machine: `--presets paper --no-baselines`, then
`--presets fast --merge`.

Writes `<out-dir>/paper_<device>.json` (provenance inside) and the figures
`<out-dir>/figures/paper_<device>_{curves,trajectories_paper,trajectories_fast,
trajectories_oracle}.png`, then regenerates `experiments/REPORT.md` from every result file
(`python experiments/report.py`) when `<out-dir>` is this folder's `results/`.
"""

from __future__ import annotations

import time

PROCESS_START = time.perf_counter()

import argparse  # noqa: E402
import json  # noqa: E402
import pathlib  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402
from common import (  # noqa: E402
    HERE,
    RESULTS,
    curves_figure,
    device_slug,
    provenance,
    reproduction_table,
    train_preset,
    write_result,
)

import uav_rl  # noqa: E402
from uav_rl import baselines, evaluation, plotting  # noqa: E402
from uav_rl.evaluation import EVAL_KEY  # noqa: E402
from uav_rl.runs.files import read_jsonl  # noqa: E402

PAPER = {  # Kim et al., Sec. 4: what the paper reports
    "iterations_to_stop": 54,
    "test_goals_of_100": 81,
    "train_batch_size": 10_000,
}
CURVE_KEYS = ("iteration", "env_steps", "mean_return", "goal_rate", "collision_rate")
PAPER_PROTOCOL_MAX_ITERATIONS = 300
"""The `paper` preset's cap here: the paper trained until its rule held, with no cap."""
SAME_RUN_KEYS = ("device", "platform", "device_count", "versions", "commit")
"""What a merged file's parts must share."""


def curves_per_seed(metrics_path: pathlib.Path) -> dict[str, dict[str, list]]:
    """metrics.jsonl -> {seed: {key: [per iteration]}} for the curve keys."""
    out: dict[str, dict[str, list]] = {}
    for rec in read_jsonl(metrics_path):
        seed = out.setdefault(str(rec["seed"]), {k: [] for k in CURVE_KEYS})
        for k in CURVE_KEYS:
            seed[k].append(rec[k])
    return out


def run_preset(name: str, args, run_root: pathlib.Path) -> dict:
    overrides = {}
    if args.max_iterations is not None:
        overrides["max_iterations"] = args.max_iterations
    elif name == "paper":
        overrides["max_iterations"] = PAPER_PROTOCOL_MAX_ITERATIONS
    overrides["extra_eval_episodes"] = args.extra_episodes
    overrides["eval_sampled"] = True  # argmax is the one reported; sampled beside it
    for field in ("num_envs", "train_batch_size"):
        if getattr(args, field) is not None:
            overrides[field] = getattr(args, field)
    startup_s = time.perf_counter() - PROCESS_START
    rec = train_preset(name, args.num_seeds, overrides, str(run_root), startup_s)
    rec["curves"] = curves_per_seed(run_root / name / "metrics.jsonl")
    return rec


def baseline(name: str, num_episodes: int, extra: int) -> dict:
    """The greedy or oracle baseline on the test split: the trained policies' episodes."""
    env = uav_rl.make_env(split="test")
    if name == "greedy":
        act, params = baselines.greedy_policy(env), None
    else:
        act, params = baselines.oracle_policy(env)
    total = num_episodes + extra
    t0 = time.perf_counter()
    eps = evaluation.run_episodes(env, act, jax.random.key(EVAL_KEY), total, act_params=params)
    wall = time.perf_counter() - t0
    shortest = evaluation.shortest_paths(env, eps)
    sets = {"first": slice(0, num_episodes), "extra": slice(num_episodes, total)}
    out = {
        name_: evaluation.summarize({k: v[sl] for k, v in eps.items()}, shortest[sl])
        for name_, sl in sets.items()
        if sl.stop > sl.start
    }
    print(f"[{name}] {total} test episodes in {wall:.1f} s: goal {out['first']['goal_rate']:.2f}")
    return {"policy": name, "eval_wall_s": wall, **out}


def pooled(per_seed: list[dict], key: str, n_key: str = "num_episodes_1000") -> dict:
    """A rate pooled over seeds (all their episodes together) with its Wilson interval, and its
    mean / std / min / max over seeds."""
    rates = np.array([s[key] for s in per_seed], float)
    ns = np.array([s[n_key] for s in per_seed], int)
    successes = float(np.sum(rates * ns))
    lo, hi = evaluation.wilson_interval(successes, int(ns.sum()))
    return {
        "pooled": successes / ns.sum(),
        "pooled_ci95": [lo, hi],
        "episodes": int(ns.sum()),
        "mean_over_seeds": float(rates.mean()),
        "std_over_seeds": float(rates.std()),
        "min_over_seeds": float(rates.min()),
        "max_over_seeds": float(rates.max()),
    }


def summarize_preset(rec: dict) -> dict:
    seeds = rec["per_seed"]
    for s in seeds:
        s["num_episodes_1000"] = s["num_episodes_extra"]
        s["num_episodes_100"] = s["num_episodes_first"]
    iters = [s["iterations"] for s in seeds]
    by_rule = [s["stop_reason"] == "goal_rate" for s in seeds]
    return {
        "iterations_to_stop": iters,
        "stopped_by_goal_rule": by_rule,
        "env_steps_to_stop": [s["env_steps"] for s in seeds],
        "test_goal_rate_100": pooled(seeds, "test_goal_rate_100", "num_episodes_100"),
        "test_goal_rate_1000": pooled(seeds, "test_goal_rate_1000"),
        "test_collision_rate_1000": pooled(seeds, "test_collision_rate_1000"),
        "test_timeout_rate_1000": pooled(seeds, "test_timeout_rate_1000"),
        "spl_1000_mean_over_seeds": float(np.mean([s["spl_1000"] for s in seeds])),
        **(
            {"test_goal_rate_1000_sampled": pooled(seeds, "test_goal_rate_1000_sampled")}
            if all("test_goal_rate_1000_sampled" in s for s in seeds)
            else {}
        ),
    }


def merge_base(old: dict, new: dict, args, error) -> dict:
    """The existing result `old` as the base of this run's `new`: its presets, baselines and
    figures kept unless this run redoes them; refused (`error`) unless both come from the same
    device, versions and commit and the same seed count."""
    for key in (*SAME_RUN_KEYS, "num_seeds"):
        if old.get(key) != new.get(key):
            error(
                f"--merge: the existing file's {key} is {old.get(key)!r}, this run's "
                f"{new.get(key)!r}; merge only parts of one protocol (move the old file away)"
            )
    kept = {k: v for k, v in old["presets"].items() if k not in args.presets}
    merged = {
        **new,
        "presets": kept,
        "baselines": old["baselines"] if args.no_baselines else {},
    }
    merged["figures"] = {
        k: v
        for k, v in old.get("figures", {}).items()
        if k not in {f"trajectories_{n}" for n in args.presets}
        and (args.no_baselines or k != "trajectories_oracle")
    }
    merged["parts"] = [
        *old.get("parts", [{"command": old["command"]}]),
        {"command": new["command"]},
    ]
    merged["command"] = " ; ".join(part["command"] for part in merged["parts"])
    return merged


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--presets", nargs="+", default=["paper", "fast"], choices=["paper", "fast"])
    p.add_argument("--num-seeds", type=int, default=5)
    p.add_argument("--max-iterations", type=int, default=None, help="override the presets' cap")
    p.add_argument("--num-envs", type=int, default=None, help="override (smoke runs)")
    p.add_argument("--train-batch-size", type=int, default=None, help="override (smoke runs)")
    p.add_argument("--extra-episodes", type=int, default=1000, help="test episodes after the 100")
    p.add_argument("--out-dir", type=pathlib.Path, default=RESULTS)
    p.add_argument("--keep-runs", type=pathlib.Path, default=None, help="keep run directories")
    p.add_argument("--no-baselines", action="store_true", help="skip the greedy / oracle runs")
    p.add_argument(
        "--merge", action="store_true", help="keep what the existing result file holds (above)"
    )
    args = p.parse_args()
    if args.num_seeds < 1 or args.extra_episodes < 1:
        p.error("--num-seeds and --extra-episodes must be >= 1")

    slug = device_slug()
    fig_dir = args.out_dir / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    out = args.out_dir / f"paper_{slug}.json"
    result = {
        **provenance(),
        "paper": PAPER,
        "num_seeds": args.num_seeds,
        "presets": {},
        "baselines": {},
        "figures": {},
    }
    command = result["command"]  # this run's; a merged file's joins its parts'
    if args.merge and out.exists():
        result = merge_base(json.loads(out.read_text()), result, args, p.error)

    def save():  # after each part: a cut-off run keeps what it finished
        write_result(str(out), result)

    run_root = pathlib.Path(tempfile.mkdtemp(prefix="reproduce_"))
    try:
        for name in args.presets:
            rec = run_preset(name, args, run_root)
            rec["summary"] = summarize_preset(rec)
            rec["command"] = command
            result["presets"][name] = rec
            fig = fig_dir / f"paper_{slug}_trajectories_{name}.png"
            plotting.trajectories_figure(run_root / name, fig, episodes=100)
            result["figures"][f"trajectories_{name}"] = str(fig.relative_to(args.out_dir))
            save()
        if not args.no_baselines:
            for name in ("greedy", "oracle"):
                result["baselines"][name] = baseline(name, 100, args.extra_episodes)
                save()
            fig = fig_dir / f"paper_{slug}_trajectories_oracle.png"
            plotting.trajectories_figure("oracle", fig, episodes=100)
            result["figures"]["trajectories_oracle"] = str(fig.relative_to(args.out_dir))
        result["figures"]["curves"] = str(
            curves_figure(result, fig_dir / f"paper_{slug}_curves.png").relative_to(args.out_dir)
        )
        result["total_wall_s"] = time.perf_counter() - PROCESS_START
        save()
        if args.keep_runs is not None:
            shutil.copytree(run_root, args.keep_runs, dirs_exist_ok=True)
    finally:
        shutil.rmtree(run_root, ignore_errors=True)
    print(f"wrote {out}")
    print(reproduction_table(result))
    if args.out_dir.resolve() == RESULTS.resolve():
        subprocess.run([sys.executable, str(HERE / "report.py")], check=True)


if __name__ == "__main__":
    main()
