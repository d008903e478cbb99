"""Generalisation to worlds never seen in training: a paper-world policy, random-world
policies and the general policy (the training mixture under realistic imperfections) on
held-out episodes of every world family, with the greedy and oracle baselines.

    python experiments/generalize.py                     # train every policy x 3 seeds, evaluate
    python experiments/generalize.py --policies general general-gru --conditions ideal realistic
    python experiments/generalize.py --phase train       # only train (run dirs in --runs-dir)
    python experiments/generalize.py --phase eval        # only evaluate the runs in --runs-dir
    python experiments/generalize.py --smoke             # tiny CPU run of the whole protocol

Policies, each trained by `python -m uav_rl.train` in its own process (so "train s" is process
start to trained, compile included), `--seeds` seeds vmapped in one program:
  paper-fast     `--preset fast`, the paper's fixed world;
  random         `--world random` (the `worlds` preset), a new random world every episode;
  random-prev    the same with the previous action in the observation (`obs_prev_action`);
  general        `--preset general`: the mixture (paper, random, dense, walls) under
                 `config.REALISTIC`, the previous action observed;
  general-gru    the same with a GRU in both networks (`--memory gru`).
Evaluation: `--episodes` held-out episodes per family, argmax actions: the paper world's test
split, and test-split worlds (odd world ids, never drawn in training) of the trained families
and of those no policy trains on (forest, city, maze). Each `--conditions` entry flies them
all again: ideal (every policy with its env's imperfections off, `EnvConfig.ideal`), realistic
(`config.REALISTIC` drawn per episode). Every policy flies the same episodes (episode i is key
fold_in(key(EVAL_KEY), i)); SPL's reference is the shortest path in each episode's own world.
The oracle's goal rate on each family says the episodes can be solved.

Writes experiments/results/generalize_<device>.json (or --out) with provenance inside.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import subprocess
import sys
import time

import jax
import numpy as np
import tyro
from common import HERE, RESULTS, device_slug, provenance, run_parts, write_result

import uav_rl
from uav_rl import baselines, evaluation
from uav_rl.config import REALISTIC
from uav_rl.evaluation import EVAL_KEY
from uav_rl.ppo import networks as nets_lib
from uav_rl.ppo.config import preset, preset_env
from uav_rl.runs import checkpoint, policies
from uav_rl.runs.files import read_jsonl

ROOT = HERE.parent

POLICIES = {  # name -> flags of `python -m uav_rl.train`, or the env of a worlds-preset config
    "paper-fast": ["--preset", "fast"],
    "random": ["--world", "random"],
    "random-prev": {"world": "random", "obs_prev_action": True},
    "general": ["--preset", "general"],
    "general-gru": ["--preset", "general", "--memory", "gru"],
    "camera": ["--preset", "camera"],  # the conv encoder on a 64x64 image of random worlds
}
DEFAULT_POLICIES = tuple(name for name in POLICIES if name != "camera")
FAMILIES = ("paper", "random", "forest", "city", "dense", "walls", "maze")
CONDITIONS = {"ideal": {}, "realistic": REALISTIC}
"""How the held-out episodes are flown: every policy with its env's imperfections off
(`EnvConfig.ideal`), then set to `CONDITIONS[name]`."""

SMOKE_FLAGS = [  # a whole protocol in minutes on 2 CPU cores; its numbers mean nothing
    "--num-envs", "16", "--train-batch-size", "256", "--minibatch-size", "64",
    "--max-iterations", "2",
]  # fmt: skip


@dataclasses.dataclass(frozen=True)
class Args:
    phase: str = "all"
    """train, eval or all."""
    seeds: int = 3
    """Seeds per policy, vmapped in one training program."""
    episodes: int = 1000
    """Held-out episodes per family and policy."""
    policies: tuple[str, ...] = DEFAULT_POLICIES
    """Which policies to train and evaluate: names of `POLICIES` (camera only when named),
    `pretrained:NAME`, or run directories."""
    families: tuple[str, ...] = FAMILIES
    """Which world families to evaluate on."""
    conditions: tuple[str, ...] = ("ideal",)
    """How to fly them (`CONDITIONS`): ideal (no imperfection), realistic (`config.REALISTIC`:
    the sensor's, camera's, timing's and airframe's, drawn per episode); each policy's own
    randomisation is set aside first."""
    runs_dir: pathlib.Path = ROOT / "runs" / "generalize"
    """Where the training runs are written (train) and read (eval)."""
    out: pathlib.Path | None = None
    """Result JSON; default experiments/results/generalize_<device>.json."""
    smoke: bool = False
    """Tiny sizes for a CPU check of the protocol."""
    batch_size: int = 1000
    """Episodes run in parallel in evaluation."""
    parallel: bool = False
    """Train the policies concurrently, one process each sharing the accelerator (each gets
    an equal share of its memory). Each "train s" is then measured under that contention."""
    jobs: int = 1
    """Evaluate in this many processes at once, one (condition, family) each, merged into one
    result: the evaluation's time is mostly XLA compiling a rollout per env config and policy,
    which the host's cores do in parallel. 1: everything in this process."""
    train_flags: tuple[str, ...] = ()
    """More flags for every policy's `python -m uav_rl.train`, each given as
    `--train-flags=--FLAG=VALUE` (e.g. `--train-flags=--max-train-s=300`);
    recorded in each policy's command."""


def _train_command(name: str, args: Args) -> list[str]:
    flags = POLICIES[name]
    if isinstance(flags, dict):  # an env option no flag sets: a config file of the worlds preset
        path = args.runs_dir / f"{name}.config.json"
        env_config = preset_env(  # with the preset's compile options, as `--preset worlds`
            "worlds", uav_rl.EnvConfig(**{**flags, "world": uav_rl.FAMILIES[flags["world"]]})
        )
        record = {
            "preset": "worlds",
            "train": preset("worlds").to_dict(),
            "env": env_config.to_dict(),
        }
        path.write_text(json.dumps(record, indent=2, default=str))
        flags = ["--config-file", str(path)]
    out = args.runs_dir / name
    extra = ["--num-seeds", str(args.seeds), "--eval-episodes", "0", "--extra-eval-episodes", "0"]
    return [
        sys.executable,
        "-m",
        "uav_rl.train",
        *flags,
        *extra,
        *(SMOKE_FLAGS if args.smoke else []),
        *args.train_flags,
        "--out",
        str(out),
    ]


def train(args: Args) -> dict:
    args.runs_dir.mkdir(parents=True, exist_ok=True)
    for name in args.policies:
        if (args.runs_dir / name / "config.json").exists():
            raise SystemExit(
                f"{args.runs_dir / name} holds a run already: remove it, or use --phase eval"
            )
    env = dict(os.environ)
    if args.parallel:  # JAX preallocates 75% of the accelerator's memory per process otherwise
        env["XLA_PYTHON_CLIENT_MEM_FRACTION"] = f"{0.9 / len(args.policies):.2f}"
    out, running = {}, {}

    def finish(name: str) -> None:
        cmd, log, t0, proc = running.pop(name)
        wall = time.perf_counter() - t0
        if proc.returncode:
            for _, _, _, other in running.values():
                other.kill()
            raise SystemExit(f"training {name} failed ({proc.returncode}); see {log.name}")
        record = {"wall_s": wall, "command": cmd, "concurrent": args.parallel}
        (args.runs_dir / name / "train_wall_s.json").write_text(json.dumps(record))
        print(f"trained {name} in {wall:.1f} s (process start to trained)", flush=True)
        out[name] = wall

    for name in args.policies:
        cmd = _train_command(name, args)
        log = (args.runs_dir / f"{name}.log").open("w")
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT, env=env)
        running[name] = (cmd, log, t0, proc)
        if not args.parallel:
            proc.wait()
            finish(name)
    while running:
        for name in [n for n, job in running.items() if job[3].poll() is not None]:
            finish(name)
        time.sleep(0.5)
    return out


def _run_dir(name: str, args: Args) -> pathlib.Path:
    """A policy's run: `pretrained:NAME` (a shipped policy, evaluated only) or
    `runs_dir/name`."""
    if name.startswith(policies.PRETRAINED):
        return policies.resolve_run(name)
    return args.runs_dir / name


def _training(run: pathlib.Path) -> dict:
    shipped = run / "pretrained.json"
    if shipped.exists():  # a shipped policy: how it was trained, from its record
        return json.loads(shipped.read_text())["trained"]
    records = read_jsonl(run / "metrics.jsonl")
    per_seed = {}
    for r in records:
        per_seed[r["seed"]] = r
    timing = json.loads((run / "train_wall_s.json").read_text())
    return {
        "command": " ".join(timing["command"][1:]),
        "process_start_to_trained_s": timing["wall_s"],
        "trained_concurrently_with_the_others": timing.get("concurrent", False),
        "per_seed": [
            {
                "seed": s,
                "iterations": r["iteration"],
                "env_steps": r["env_steps"],
                "stop_reason": r["stop_reason"],
                "last_train_goal_rate": r["goal_rate"],
            }
            for s, r in sorted(per_seed.items())
        ],
    }


def outcomes(eps: dict, n: int = 100) -> str:
    """The first `n` episodes' outcomes as one letter each: g(oal), c(ollision), t(imeout),
    n(on-finite state); kept per seed so a shipped policy can be checked episode by episode."""
    letters = np.select(
        [eps["goal_reached"], eps["collision"], eps["nonfinite"]], ["g", "c", "n"], default="t"
    )
    return "".join(letters[:n])


def _summary(eps: dict, shortest: np.ndarray) -> dict:
    s = evaluation.summarize(eps, shortest)
    return {
        k: s[k]
        for k in (
            "goal_rate",
            "goal_rate_ci95",
            "collision_rate",
            "timeout_rate",
            "spl",
            "num_episodes",
        )
    }


_ENVS: dict = {}


def _env(config: uav_rl.EnvConfig) -> uav_rl.Env:
    """One Env object per config: compiled rollouts are cached per Env object, so the
    baselines and every policy of the same observation share theirs."""
    if config not in _ENVS:
        _ENVS[config] = uav_rl.make_env(config)
    return _ENVS[config]


def evaluate(args: Args, save=lambda results: None) -> dict:
    """{condition: {family: row}} over `args.conditions` and `args.families`."""
    out: dict = {}
    for condition in args.conditions:
        out[condition] = evaluate_condition(
            args, CONDITIONS[condition], lambda r, c=condition: save({**out, c: r})
        )
    return out


def _shortest(env: uav_rl.Env, eps: dict, fam: str, args: Args) -> np.ndarray:
    """`evaluation.shortest_paths` of the episodes `eps` of family `fam`, planned once and kept
    in `runs_dir/shortest/` with the episodes' starts, goals and worlds: every condition flies
    the same episodes, so only the first to get there plans them (dense and forest worlds take
    ~0.1 s each on one core). A file whose episodes differ is planned again."""
    path = args.runs_dir / "shortest" / f"{fam}_{len(eps['start'])}_{EVAL_KEY}.npz"
    keys = ("start", "goal", "world_id")
    if path.exists():
        kept = np.load(path)
        if all(np.array_equal(kept[k], eps[k]) for k in keys):
            return kept["shortest"]
    shortest = evaluation.shortest_paths(env, eps)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npz")
    np.savez(tmp, shortest=shortest, **{k: np.asarray(eps[k]) for k in keys})
    tmp.replace(path)
    return shortest


def evaluate_condition(args: Args, imperfections: dict, save=lambda results: None) -> dict:
    """{family: row}: the policies' (and, in the ideal condition, the greedy and oracle
    baselines') held-out episodes of each family under `imperfections`. The baselines fly the
    ideal condition only: they read the true state, so the imperfections would change nothing
    but the airframe under them."""
    key = jax.random.key(EVAL_KEY)
    n = args.episodes
    results: dict = {}
    runs = {name: _run_dir(name, args) for name in args.policies}
    for fam in args.families:
        t_fam = time.perf_counter()
        held_out = dict(world=uav_rl.FAMILIES[fam], split="test", **imperfections)
        env = _env(uav_rl.EnvConfig(**held_out))
        row: dict = {}
        reference = shortest = None
        for base in ("greedy", "oracle") if not imperfections else ():
            t0 = time.perf_counter()
            if base == "greedy":
                eps = evaluation.run_episodes(
                    env, baselines.greedy_policy(env), key, n, batch_size=args.batch_size
                )
            else:
                act, plan = baselines.oracle_policy(env)
                eps = evaluation.run_episodes(
                    env, act, key, n, act_params=plan, batch_size=args.batch_size
                )
            if reference is None:
                reference = eps
                shortest = _shortest(env, eps, fam, args)
            row[base] = _summary(eps, shortest)
            print(f"{fam} {base}: {time.perf_counter() - t0:.1f} s", flush=True)
        for name, run in runs.items():
            t0 = time.perf_counter()
            penv = _env(policies.load_env_config(run).ideal().replace(**held_out))
            ppo = policies.load_config(run).ppo
            image = nets_lib.image_shape(penv.config)  # the cnn encoder reads its size
            nets = policies.networks_for(ppo, penv.num_actions, image)
            params, _ = checkpoint.restore_params(run / "checkpoints")
            act = policies.act_fn(nets, ppo, True)
            seeds, pooled = [], []
            for s in range(jax.tree.leaves(params)[0].shape[0]):
                p = jax.tree.map(lambda x, s=s: x[s], params)
                eps = evaluation.run_episodes(
                    penv, act, key, n, policy_params=p, batch_size=args.batch_size
                )
                if reference is None:
                    reference = eps
                    shortest = _shortest(env, eps, fam, args)
                for k in ("start", "goal", "world_id"):  # the same episodes as the baselines'
                    np.testing.assert_array_equal(eps[k], reference[k])
                seeds.append({**_summary(eps, shortest), "outcomes_first_100": outcomes(eps)})
                pooled.append(eps)
            both = {k: np.concatenate([e[k] for e in pooled]) for k in pooled[0]}
            row[name] = {
                "pooled": _summary(both, np.tile(shortest, len(pooled))),
                "per_seed": seeds,
            }
            print(f"{fam} {name}: {time.perf_counter() - t0:.1f} s", flush=True)
        row["eval_wall_s"] = time.perf_counter() - t_fam
        results[fam] = row
        save(results)
        print(_table_rows(fam, row), flush=True)
    return results


def evaluate_in_jobs(args: Args, out: pathlib.Path) -> dict:
    """`evaluate`'s result, each (condition, family) evaluated by this script in its own
    process (`args.jobs` at once, `common.run_parts`), then merged."""
    cells = {f"{c}_{f}": (c, f) for c in args.conditions for f in args.families}
    parts = run_parts(
        __file__,
        {
            name: [
                "--phase",
                "eval",
                "--policies",
                *args.policies,
                "--families",
                fam,
                "--conditions",
                condition,
                "--runs-dir",
                str(args.runs_dir),
                "--episodes",
                str(args.episodes),
                "--batch-size",
                str(args.batch_size),
                *(["--smoke"] if args.smoke else []),
            ]  # fmt: skip
            for name, (condition, fam) in cells.items()
        },
        args.jobs,
        out,
    )
    merged: dict = {}
    for name, (condition, fam) in cells.items():
        key = "results" if condition == "ideal" else f"results_{condition}"
        merged.setdefault(condition, {})[fam] = row = parts[name][key][fam]
        print(_table_rows(fam, row), flush=True)
    return merged


def _table_rows(fam: str, row: dict) -> str:
    lines = []
    for name, r in row.items():
        if name == "eval_wall_s":
            continue
        s = r.get("pooled", r)
        seeds = r.get("per_seed")
        rates = [x["goal_rate"] for x in seeds or []]
        spread = f" (seeds {min(rates):.3f}-{max(rates):.3f})" if rates else ""
        lines.append(
            f"{fam:7s} {name:12s} goal {s['goal_rate']:.3f} [{s['goal_rate_ci95'][0]:.3f}, "
            f"{s['goal_rate_ci95'][1]:.3f}]{spread} collision {s['collision_rate']:.3f} "
            f"timeout {s['timeout_rate']:.3f} SPL {s['spl']:.3f}"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    args = tyro.cli(Args, args=argv)
    if args.smoke:
        args = dataclasses.replace(args, seeds=min(args.seeds, 2), episodes=min(args.episodes, 8))
    shipped = [p for p in args.policies if p.startswith(policies.PRETRAINED)]
    unknown = [p for p in args.policies if p not in POLICIES and p not in shipped]
    unknown += [p for p in shipped if p not in policies.pretrained_names()]
    if unknown or args.phase not in ("train", "eval", "all"):
        raise SystemExit(
            f"--policies must be some of {tuple(POLICIES)} or {policies.pretrained_names()} "
            f"(those evaluated only), and --phase train|eval|all; got {unknown or args.phase}"
        )
    if shipped and args.phase != "eval":
        raise SystemExit(f"{shipped}: a shipped policy is evaluated only (--phase eval)")
    bad = [c for c in args.conditions if c not in CONDITIONS]
    bad += [f for f in args.families if f not in uav_rl.FAMILIES]
    if bad or args.jobs < 1:
        raise SystemExit(
            f"--conditions must be some of {tuple(CONDITIONS)}, --families of "
            f"{tuple(uav_rl.FAMILIES)} and --jobs >= 1; got {bad or args.jobs}"
        )
    out = args.out or RESULTS / f"generalize_{device_slug()}.json"
    t0 = time.perf_counter()
    if args.phase in ("train", "all"):
        train(args)
    if args.phase == "train":
        return
    result = {
        "provenance": provenance(),
        "episodes": args.episodes,
        "eval_key": EVAL_KEY,
        "policies": {name: _training(_run_dir(name, args)) for name in args.policies},
        "conditions": {c: CONDITIONS[c] for c in args.conditions},
        "complete": False,
        "smoke": args.smoke,
    }

    def save(by_condition: dict) -> None:  # after every family: a cut-off run keeps its part
        # "results" holds the ideal condition (the form earlier files have), and
        # "results_<condition>" each other one
        for condition, results in by_condition.items():
            name = "results" if condition == "ideal" else f"results_{condition}"
            result[name] = results
        result["wall_s"] = time.perf_counter() - t0
        write_result(str(out), result)

    by_condition = evaluate_in_jobs(args, out) if args.jobs > 1 else evaluate(args, save)
    result["complete"] = True
    save(by_condition)
    print(f"wrote {out}")


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    main()
