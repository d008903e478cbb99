"""Test-split evaluation of trained params: `evaluate_params` for the params of every seed of a
run (what training runs at its end), `evaluate_run` for a run directory's checkpoint (what
`python -m uav_rl.evaluate` runs), from the run's networks and config alone.

    RUN_DIR/eval.json           test-split evaluation of the final policy
    RUN_DIR/evaluations.jsonl   every evaluation training ran: one line per seed and mode
                                (argmax, sampled), tagged with the iteration it evaluated
"""

from __future__ import annotations

import json
import pathlib
import threading
import time
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

from uav_rl import evaluation, worlds
from uav_rl.env import Env
from uav_rl.evaluation import EVAL_KEY
from uav_rl.ppo import networks as nets
from uav_rl.ppo.config import PPOConfig, TrainConfig
from uav_rl.provenance import provenance
from uav_rl.runs import checkpoint, files, policies

SHORTEST: dict[tuple[Env, int, int], np.ndarray] = {}
"""SPL references of `evaluate_params`'s episodes by (env, key, number of episodes): episode
i's start, goal and world depend on the key and i alone, the same for every seed and mode, so
they are planned once per process."""


def evaluate_params(
    networks: nets.Networks,
    ppo: PPOConfig,
    params: Any,
    env: Env,
    *,
    num_episodes: int,
    extra_episodes: int = 0,
    deterministic: bool = True,
    seed: int = 0,
    eval_key: int = EVAL_KEY,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Runs `num_episodes + extra_episodes` episodes of each seed's policy (`networks` with
    `params` with a leading seed axis [S]; seed s is named `seed + s`) on `env`. Returns
    summaries: the whole, and the first `num_episodes` ("first") and the rest ("extra") apart,
    and on a mixture of families each family apart ("families"); over seeds, rates are
    averaged. One compiled rollout serves every seed."""
    split = env.config.split
    total = num_episodes + extra_episodes
    num_seeds = jax.tree.leaves(params)[0].shape[0]
    act = policies.act_fn(networks, ppo)  # the mode is data: one compile for both
    per_seed = []
    shortest = SHORTEST.get((env, eval_key, total))
    for s in range(num_seeds):
        p = policies.act_params(jax.tree.map(lambda x, s=s: x[s], params), deterministic)
        t0 = time.perf_counter()
        eps = evaluation.run_episodes(env, act, jax.random.key(eval_key), total, policy_params=p)
        wall = time.perf_counter() - t0
        if shortest is None:
            shortest = SHORTEST[env, eval_key, total] = evaluation.shortest_paths(env, eps)
        rec = {"seed": seed + s, **evaluation.summarize(eps, shortest)}
        sets = {"first": slice(0, num_episodes), "extra": slice(num_episodes, total)}
        rec["sets"] = {
            name: evaluation.summarize({k: v[sl] for k, v in eps.items()}, shortest[sl])
            for name, sl in sets.items()
            if sl.stop > sl.start
        }
        if env.config.world.kind == "mixture":  # each family of the mix apart
            names = worlds.family_names(eps["world_id"], env.config.world)
            rec["families"] = evaluation.summarize_by_family(eps, names, shortest)
        rec["eval_wall_s"] = wall
        per_seed.append(rec)
        first = rec["sets"].get("first", rec)
        log(
            f"eval seed {rec['seed']} ({split}, {'argmax' if deterministic else 'sampled'}): "
            f"goal {first['goal_rate']:.2f} over the first {num_episodes}, "
            f"{rec['goal_rate']:.3f} {_ci(rec['goal_rate_ci95'])} over {total}; "
            f"collision {rec['collision_rate']:.3f}, timeout {rec['timeout_rate']:.3f}, "
            f"SPL {rec['spl']:.3f} ({wall:.0f} s)"
        )
    out: dict[str, Any] = {
        "split": split,
        "world": env.config.world.family,
        "deterministic": deterministic,
        "eval_key": eval_key,
        "episodes_first": num_episodes,
        "episodes_extra": extra_episodes,
    }
    if num_seeds == 1:
        out.update(per_seed[0])
    else:
        for k in ("goal_rate", "collision_rate", "timeout_rate", "nonfinite_rate", "spl"):
            vals = [r[k] for r in per_seed]
            out[k] = float(np.mean(vals))
            out[f"{k}_std_over_seeds"] = float(np.std(vals))
        out["per_seed"] = per_seed
    return out


def _ci(ci: list[float]) -> str:
    return f"[{ci[0]:.3f}, {ci[1]:.3f}]"


def warm_evaluation(
    networks: nets.Networks,
    ppo: PPOConfig,
    params: Any,
    env: Callable[[], Env],
    total: int,
    seconds: dict[str, float],
) -> threading.Thread:
    """A started thread that compiles `evaluate_params`' rollout for `total` episodes on the
    env `env()` builds (params [S, ...] of the trained structure, concrete or abstract) and
    plans their SPL references, while training runs: on an accelerator that takes the
    evaluation's compile off the critical path. Best effort: if it fails, the evaluation
    compiles and plans as it would have. The planning starts as soon as the episodes are drawn
    and runs beside the compile. `seconds` receives the compile's (with the env's build) and
    the planning's ("compile_s", "plan_s") as they finish."""
    # host arrays of one seed's shapes, as evaluated (the values do not matter)
    one = jax.tree.map(lambda x: np.zeros(x.shape[1:], x.dtype), params)
    return _started(_warm, networks, ppo, one, env, total, seconds, name="uav_rl-warm-evaluation")


def _warm(networks, ppo, one, make, total: int, seconds: dict[str, float]) -> None:
    planning: list[threading.Thread] = []
    try:
        t0 = time.perf_counter()
        env = make()
        evaluation.warm_up(
            env,
            policies.act_fn(networks, ppo),
            jax.random.key(EVAL_KEY),
            total,
            policy_params=policies.act_params(one, True),
            on_episodes=lambda eps: planning.append(_started(_plan, env, eps, total, seconds)),
        )
        seconds["compile_s"] = time.perf_counter() - t0
    except Exception:  # noqa: BLE001 - the evaluation itself will raise what matters
        pass
    for thread in planning:
        thread.join()


def _plan(env: Env, eps: dict[str, np.ndarray], total: int, seconds: dict[str, float]) -> None:
    """The SPL references of `eps` into `SHORTEST`, on the host, while XLA compiles."""
    try:
        t0 = time.perf_counter()
        SHORTEST.setdefault((env, EVAL_KEY, total), evaluation.shortest_paths(env, eps))
        seconds["plan_s"] = time.perf_counter() - t0
    except Exception:  # noqa: BLE001 - the evaluation plans again and raises
        pass


def _started(target: Callable[..., Any], *args: Any, name: str | None = None) -> threading.Thread:
    """A started daemon thread running `target(*args)`."""
    thread = threading.Thread(target=target, args=args, name=name, daemon=True)
    thread.start()
    return thread


def training_summary(records: list[dict[str, Any]], config: TrainConfig) -> dict[str, Any]:
    """eval.json's "training": per seed of `config`, its stop reason, iterations, env steps and
    wall-clock seconds from its last metrics record, and the longest wall-clock time."""
    per_seed = []
    for s in range(config.num_seeds):
        rs = [r for r in records if r["seed"] == config.seed + s]
        last = rs[-1] if rs else {}
        per_seed.append(
            {
                "seed": config.seed + s,
                "stop_reason": last.get("stop_reason"),
                "iterations": last.get("iteration", 0),
                "env_steps": last.get("env_steps", 0),
                "wall_s": last.get("wall_s", 0.0),
            }
        )
    return {"per_seed": per_seed, "wall_s": max(p["wall_s"] for p in per_seed)}


def write_eval(
    out: pathlib.Path, result: dict[str, Any], path: str | pathlib.Path | None = None
) -> None:
    """`result` with provenance, atomically, to `path` (default out/eval.json)."""
    result = {**result, "provenance": provenance()}
    path = pathlib.Path(path) if path is not None else out / "eval.json"
    files.write_atomic(path, json.dumps(result, indent=2, default=files.json_value) + "\n")


def log_evaluations(path: pathlib.Path, result: dict[str, Any]) -> None:
    """Adds `result`'s evaluations (eval.json's content: argmax, and "sampled" if there) to the
    JSON-lines log at `path`, one record per seed and mode: eval.json's per-seed summary with
    `"event": "eval"`, the seed's last iteration and env steps, split, world and `deterministic`.
    A record of the same seed, iteration, split, world and mode is replaced (a resumed run that
    evaluates again), the file rewritten atomically. Kept apart from metrics.jsonl, whose
    readers take every line for an iteration's row."""
    trained = {p["seed"]: p for p in result["training"]["per_seed"]}
    new = []
    for res in (result, result.get("sampled")):
        if res is None:
            continue
        for summary in res.get("per_seed", [res]):
            p = trained[summary["seed"]]
            head = {k: res[k] for k in ("split", "world", "deterministic", "eval_key")}
            body = {k: v for k, v in summary.items() if k not in (*head, "sampled", "training")}
            new.append(
                {
                    "event": "eval",
                    "seed": p["seed"],
                    "iteration": p["iterations"],
                    "env_steps": p["env_steps"],
                    **head,
                    "episodes_first": res["episodes_first"],
                    "episodes_extra": res["episodes_extra"],
                    **body,
                }
            )
    replaced = {_evaluation_id(r) for r in new}
    kept = [r for r in files.read_jsonl(path) if _evaluation_id(r) not in replaced]
    lines = [json.dumps(r, default=files.json_value) + "\n" for r in kept + new]
    files.write_atomic(path, "".join(lines))


def _evaluation_id(r: dict[str, Any]) -> tuple:
    return tuple(r.get(k) for k in ("seed", "iteration", "split", "world", "deterministic"))


def evaluate_run(
    run_dir: str | pathlib.Path,
    *,
    episodes: int = 100,
    extra_episodes: int = 0,
    split: str = "test",
    deterministic: bool = True,
    world: str | None = None,
    step: int | None = None,
    seed_index: int | None = None,
    eval_key: int = EVAL_KEY,
    out: str | pathlib.Path | None = None,
    log: Callable[[str], None] = print,
    skipped: Callable[[checkpoint.CorruptCheckpoint, int], None] | None = None,
) -> dict[str, Any]:
    """Evaluates checkpoint `step` (default the newest, or given `skipped` the newest whose
    params read, `checkpoint.restore_params_step`) of a run directory, every seed or seed
    `seed_index` alone, on `split` of the env it trained on or of world family `world`, and
    writes the result (which names the step and seed index) to `out` (default the run's
    eval.json). Test worlds are held out: their ids are odd, every training world's even
    (`worlds.py`). The run's config.json is read once and one env is built. CorruptCheckpoint
    where the checkpoint read is corrupt."""
    run_dir = policies.resolve_run(run_dir)
    run = policies.run_config(run_dir)
    config = run.train
    params, _, step = checkpoint.restore_params_step(run_dir / "checkpoints", step, skipped)
    if seed_index is not None:  # a one-seed run of that seed, so the result names it
        params = jax.tree.map(lambda x: x[seed_index : seed_index + 1], params)
        config = config.replace(seed=config.seed + seed_index, num_seeds=1)
    env = policies.env_for(run.env, split=split, **({"world": world} if world else {}))
    result = evaluate_params(
        policies.networks_for(config.ppo, env.num_actions, nets.image_shape(env.config)),
        config.ppo,
        params,
        env,
        num_episodes=episodes,
        extra_episodes=extra_episodes,
        deterministic=deterministic,
        seed=config.seed,
        eval_key=eval_key,
        log=log,
    )
    result.update(checkpoint_step=step, seed_index=seed_index)
    records = files.read_jsonl(run_dir / "metrics.jsonl")
    if records:
        result["training"] = training_summary(records, config)
    write_eval(run_dir, result, out)
    return result
