"""A training run on disk: drives `Trainer.iteration` from Python and writes the run directory.

    RUN_DIR/config.json         TrainConfig, EnvConfig, preset, provenance
    RUN_DIR/metrics.jsonl       one JSON object per iteration and seed, each line written whole
    RUN_DIR/progress.csv        the same rows as CSV (header + one row per iteration and seed,
                                Stable-Baselines3's progress.csv), for pandas or a spreadsheet
    RUN_DIR/checkpoints/        orbax checkpoints (`checkpoint.py`), enough to resume exactly
    RUN_DIR/eval.json           test-split evaluation of the final policy
    RUN_DIR/evaluations.jsonl   every evaluation training ran: one line per seed and mode
                                (argmax, sampled), tagged with the iteration it evaluated
    RUN_DIR/curves.png          mean return and goal rate per iteration (the paper's Figs. 3, 4)
    RUN_DIR/curves_env_steps.png  the same against env steps
    RUN_DIR/tensorboard/        with `tensorboard=True` (the `tensorboard` extra)

Each iteration logs one line: the iteration out of max_iterations, env steps, return, goal rate,
steps/s, the training time so far and an estimate of the time left to the cap (max_iterations, or
max_env_steps if it comes first; the goal-rate rule may stop the run earlier).

All seeds of a run live in one state with a leading seed axis [S]; with S = 1 the iteration is
jitted without vmap (a vmapped while loop pays for its batched predicate). The iteration runs
as two programs, its rollout and its learning half, compiled at once in two threads
(`STEP_PROGRAMS`).
"""

from __future__ import annotations

import concurrent.futures
import csv
import functools
import io
import json
import math
import os
import pathlib
import threading
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jp
import numpy as np

from uav_rl import evaluation
from uav_rl.config import EnvConfig
from uav_rl.env import Env, make_env
from uav_rl.policy import (
    act_fn,
    act_params,
    load_config,
    load_env_config,
    make_env_for,
    resolve_run,
)
from uav_rl.ppo import checkpoint, distributed
from uav_rl.ppo.cli import EVAL_KEY
from uav_rl.ppo.config import TrainConfig
from uav_rl.ppo.train import (
    STOP_REASONS,
    Trainer,
    make_trainer,
    rollout_sharding,
    state_sharding,
    stop_code_for,
)
from uav_rl.provenance import provenance

TENSORBOARD_INSTALL = 'pip install -e ".[tensorboard]"'
"""How to get tensorboardX: the `tensorboard` extra."""


def _json_value(v: Any) -> Any:
    if isinstance(v, np.generic | np.ndarray):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def append_jsonl(path: pathlib.Path, *records: dict[str, Any]) -> None:
    """Appends one JSON line per record with a single write, then flushes and fsyncs (once: an
    iteration's seeds together)."""
    line = "".join(json.dumps({k: _json_value(v) for k, v in r.items()}) + "\n" for r in records)
    with open(path, "a") as f:
        f.write(line)
        f.flush()
        os.fsync(f.fileno())


def read_jsonl(path: pathlib.Path) -> list[dict[str, Any]]:
    """The records of a JSON-lines file, without a last line cut short by a kill (no newline)."""
    if not path.exists():
        return []
    lines = path.read_text().split("\n")[:-1]  # the piece after the last newline is unfinished
    return [json.loads(line) for line in lines if line.strip()]


def write_atomic(path: pathlib.Path, text: str) -> None:
    """Writes `text` to a temporary file beside `path`, fsyncs it and renames it over `path`: a
    kill leaves the old file or the new one, never a part."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    tmp.replace(path)


def _csv_text(rows: list[list[Any]]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    return buf.getvalue()


def _csv_row(columns: list[str], record: dict[str, Any]) -> list[Any]:
    """`record`'s values in `columns`' order as metrics.jsonl writes them; null (NaN) and a
    missing key as an empty cell."""
    values = [_json_value(record.get(k)) for k in columns]
    return ["" if v is None else v for v in values]


def _csv_columns(record: dict[str, Any]) -> list[str]:
    return [k for k, v in record.items() if not isinstance(_json_value(v), list | dict)]


def append_csv(path: pathlib.Path, *records: dict[str, Any]) -> None:
    """Appends each record as one CSV row in the columns of the file's header (the first
    record's scalar keys, in order, written first when the file is new) with a single write,
    then flushes and fsyncs."""
    header = ""
    if path.exists():
        with open(path) as f:
            header = f.readline()
    rows = [] if header else [_csv_columns(records[0])]
    columns = next(csv.reader([header])) if header else rows[0]
    rows.extend(_csv_row(columns, r) for r in records)
    with open(path, "a") as f:
        f.write(_csv_text(rows))
        f.flush()
        os.fsync(f.fileno())


def write_csv(path: pathlib.Path, records: list[dict[str, Any]]) -> None:
    """`records` as a CSV file (header + one row each), atomically; no file for no records."""
    if not records:
        path.unlink(missing_ok=True)
        return
    columns = _csv_columns(records[0])
    write_atomic(path, _csv_text([columns, *(_csv_row(columns, r) for r in records)]))


def _step_programs() -> int:
    value = os.environ.get("UAV_RL_STEP_PROGRAMS", "2").strip()
    if value not in ("1", "2"):
        raise ValueError(f"UAV_RL_STEP_PROGRAMS must be 1 or 2; got {value!r}")
    return int(value)


STEP_PROGRAMS = _step_programs()
"""How `train_run` compiles the iteration: 2, as its rollout and its learning
half, two programs compiled at once (`_compile_halves`); 1, as one program (`_seed_fns`).
The same numbers either way (tests/ppo/test_runner.py); UAV_RL_STEP_PROGRAMS overrides."""

print_flushed = functools.partial(print, flush=True)
"""`train_run`'s default log: each line out at once, also into a pipe or a file (`| tee`)."""


class NonFiniteError(RuntimeError):
    """An iteration produced a non-finite loss or parameter; the run stops before checkpointing
    it, so the newest checkpoint is the last good one."""


def finite_per_seed(params: Any) -> Any:
    """Per leaf of `params` ([S, ...]), (S,) whether each seed's entries are all finite; the
    CLI's step computes it inside the iteration's program (`_seed_fns`)."""
    return jax.tree.map(lambda x: jp.all(jp.isfinite(x), axis=tuple(range(1, x.ndim))), params)


def nonfinite(metrics: dict[str, Any], finite: Any, seed0: int) -> str | None:
    """What is not finite after an iteration ("iteration I: non-finite Q (seed S)"), or None:
    a loss statistic in `metrics` (host arrays [S]) or a params leaf whose `finite_per_seed`
    flags `finite` hold a False."""
    losses = ("total_loss", "policy_loss", "vf_loss", "kl", "entropy")
    bad = {k: ~np.isfinite(np.asarray(metrics[k])) for k in losses if k in metrics}
    for path, ok in jax.tree_util.tree_leaves_with_path(jax.device_get(finite)):
        bad["params" + jax.tree_util.keystr(path)] = ~np.asarray(ok)
    for name, flags in bad.items():
        if flags.any():
            s = int(np.argmax(flags))
            it = int(np.asarray(metrics["iteration"])[s])
            return f"iteration {it}: non-finite {name} (seed {seed0 + s})"
    return None


def check_finite(metrics: dict[str, Any], finite: Any, seed0: int) -> None:
    """NonFiniteError with `nonfinite`'s message if anything is not finite."""
    message = nonfinite(metrics, finite, seed0)
    if message is not None:
        raise NonFiniteError(message)


def _seed_fns(trainer: Trainer, num_seeds: int):
    """(init(keys [S]) -> state [S], step(state [S]) -> (state, metrics [S], finite)), both
    jitted; `finite` is `finite_per_seed` of the new params. With `trainer.mesh`, states laid out
    by `state_sharding`, metrics and flags replicated. The step does not donate its input: the
    CLI checkpoints a state while the next iteration runs from it."""
    init = jax.vmap(trainer.init)
    if num_seeds == 1:
        add = lambda t: jax.tree.map(lambda x: x[None], t)
        drop = lambda t: jax.tree.map(lambda x: x[0], t)
        iterate = lambda ts: add(trainer.iteration(drop(ts)))
    else:
        iterate = jax.vmap(trainer.guarded_iteration)

    def step(ts):
        ts, metrics = iterate(ts)
        return ts, metrics, finite_per_seed(ts.params)

    if trainer.mesh is None:
        return jax.jit(init), jax.jit(step)
    keys = jax.ShapeDtypeStruct((num_seeds, 2), jp.uint32)
    shard = state_sharding(jax.eval_shape(init, keys), trainer.mesh, lead=1)
    rep = distributed.replicated(trainer.mesh)
    return (
        jax.jit(init, in_shardings=rep, out_shardings=shard),
        jax.jit(step, in_shardings=(shard,), out_shardings=(shard, rep, rep)),
    )


def _seed_halves(trainer: Trainer, abstract: Any):
    """`_seed_fns`'s step for states like `abstract` ([S] seeds, concrete or abstract) as two
    jitted programs, `rollout(state [S]) -> Rollout [S]` and `learn(state, rollout) -> (state,
    metrics [S], finite)`: learn(ts, rollout(ts)) is step(ts). Two programs compile in two
    threads at once (`_compile_halves`). With `trainer.mesh`, states laid out by
    `state_sharding`, rollouts by `rollout_sharding`, metrics and flags replicated."""
    num_seeds = abstract.iteration.shape[0]
    sample = lambda ts: trainer.rollout(ts, jax.random.split(ts.rng, 3)[1])
    if num_seeds == 1:
        add = lambda t: jax.tree.map(lambda x: x[None], t)
        drop = lambda t: jax.tree.map(lambda x: x[0], t)
        roll = lambda ts: add(sample(drop(ts)))
        learn = lambda ts, ro: add(trainer.learn(drop(ts), drop(ro)))
    else:

        def guarded(ts, ro):  # trainer.guarded_iteration's rule: a stopped seed stays as it is
            shapes = jax.eval_shape(trainer.learn, ts, ro)[1]
            zeros = lambda: jax.tree.map(lambda x: jp.zeros(x.shape, x.dtype), shapes)
            skipped = lambda ts, _: (ts, zeros())
            return jax.lax.cond(ts.stop_code > 0, skipped, trainer.learn, ts, ro)

        roll = jax.vmap(sample)
        learn = jax.vmap(guarded)

    def rollout_step(ts):  # named: the program's name in profiles and XLA dumps
        return roll(ts)

    def learn_step(ts, ro):
        ts, metrics = learn(ts, ro)
        return ts, metrics, finite_per_seed(ts.params)

    if trainer.mesh is None:
        return jax.jit(rollout_step), jax.jit(learn_step)
    # the rollout's shapes: one trace, which the sharded jit below lowers without tracing again
    shapes = jax.eval_shape(jax.jit(rollout_step), abstract)
    shard = state_sharding(abstract, trainer.mesh, lead=1)
    ro_shard = rollout_sharding(shapes, trainer.mesh, lead=1)
    rep = distributed.replicated(trainer.mesh)
    return (
        jax.jit(rollout_step, in_shardings=(shard,), out_shardings=ro_shard),
        jax.jit(learn_step, in_shardings=(shard, ro_shard), out_shardings=(shard, rep, rep)),
    )


def cli_trainer(config: TrainConfig, env: Env | None = None) -> Trainer:
    """The trainer `train_run` builds for `config` in one process (default env: the paper's):
    on the mesh of `config.devices` (`distributed.make_mesh`; one device, a mesh of one), so
    that benchmarks of the CLI's programs compile what it compiles."""
    env = env if env is not None else make_env()
    return make_trainer(config, env, distributed.make_mesh(config))


def _seed_keys(config: TrainConfig) -> jax.Array:
    return jax.vmap(jax.random.PRNGKey)(jp.arange(config.num_seeds) + config.seed)


def write_config(out: pathlib.Path, config: TrainConfig, preset_name: str | None, env) -> None:
    record = {
        "preset": preset_name,
        "train": config.to_dict(),
        "env": env.config.to_dict(),
        "provenance": provenance(),
    }
    write_atomic(out / "config.json", json.dumps(record, indent=2, default=str) + "\n")


def train_run(
    config: TrainConfig,
    out: str | pathlib.Path,
    *,
    env_config: EnvConfig | None = None,
    preset_name: str | None = None,
    resume: bool = False,
    tensorboard: bool = False,
    log: Callable[[str], None] = print_flushed,
) -> dict[str, Any]:
    """Trains on `env_config` (default the paper's env; with `resume`, the run's own from its
    config.json) (or, with `resume`, continues the run in `out` from its newest checkpoint),
    then evaluates on the test split. Returns eval.json's content. The envs are split over
    `config.devices` of every process of a `jax.distributed` job (`distributed.py`); only
    process 0 logs and writes files other than checkpoints. ImportError before anything is
    written if `tensorboard` is asked for without tensorboardX."""
    mesh = distributed.setup(config)
    main = distributed.is_main_process()
    log = log if main else lambda _: None
    summary_writer = tensorboard_writer_class() if tensorboard and main else None
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if resume and (out / "config.json").is_file():
        env_config = load_env_config(out)
    env = make_env(env_config)
    trainer = make_trainer(config, env, mesh)
    init, step = _seed_fns(trainer, config.num_seeds)
    keys = distributed.place(_seed_keys(config), distributed.replicated(mesh))
    ckpt_dir = out / "checkpoints"
    metrics_path = out / "metrics.jsonl"
    progress_path = out / "progress.csv"
    wall0 = 0.0
    abstract = jax.eval_shape(init, keys)
    fresh = not (resume and checkpoint.latest_step(ckpt_dir) is not None)
    if fresh:  # the initial state's program, traced first and compiled in a thread: on a GPU
        # its compile took as long as the iteration's (13.3 s against 12.3 s, H200) and, started
        # after the iteration's trace, ended last (profile_startup.py)
        init_compiling = concurrent.futures.ThreadPoolExecutor(1).submit(init.lower(keys).compile)
    # the iteration compiles from the state's shapes in a thread, while the state is built, and
    # the test evaluation in another, while the state is built and training runs. Both start
    # once the iteration is traced: tracing holds the GIL, XLA's compile does not.
    lowered = threading.Event()
    t_lower = time.perf_counter()
    if STEP_PROGRAMS == 2:
        halves = _seed_halves(trainer, abstract)
        compiling = concurrent.futures.ThreadPoolExecutor(1).submit(
            _compile_halves, *halves, abstract, lowered
        )
    else:
        compiling = concurrent.futures.ThreadPoolExecutor(1).submit(
            _compile, step, abstract, lowered
        )
    lowered.wait()
    lower_s = time.perf_counter() - t_lower
    # matplotlib's import (~0.4 s) while XLA compiles, off the path to the first iteration
    threading.Thread(target=_import_curves, name="uav_rl-import-curves", daemon=True).start()
    warm, warm_s = None, {}
    if config.eval_episodes + config.extra_eval_episodes > 0:
        warm = _warm_evaluation(
            trainer, abstract.params, config.eval_episodes + config.extra_eval_episodes, warm_s
        )
    if not fresh:
        ts, meta, ckpt_step = checkpoint.restore(ckpt_dir, abstract, config=config)
        wall0 = float(meta["wall_s"])
        if main:
            kept = [r for r in read_jsonl(metrics_path) if r["iteration"] <= ckpt_step]
            write_atomic(metrics_path, "".join(json.dumps(r) + "\n" for r in kept))
            write_csv(progress_path, kept)  # progress.csv is metrics.jsonl's rows, resumed alike
            # The limits of `config` (e.g. a larger max_iterations) apply to the resumed run.
            saved = json.loads((out / "config.json").read_text())
            write_config(out, config, saved.get("preset"), env)
        log(f"resumed {out} at iteration {ckpt_step}")
        ts = ts.replace(
            stop_code=jax.vmap(lambda i, e, k: stop_code_for(config, i, e, k))(
                ts.iteration, ts.env_steps, ts.streak
            )
        )
        ts = distributed.place(ts, state_sharding(abstract, mesh, lead=1))
    else:
        if main:
            metrics_path.unlink(missing_ok=True)
            progress_path.unlink(missing_ok=True)
            write_config(out, config, preset_name, env)
        ts = init_compiling.result()(keys)
    writer = summary_writer(str(out / "tensorboard")) if summary_writer is not None else None
    history = []  # this process's records (process 0 reads metrics.jsonl instead)

    compiled, compile_s = compiling.result()
    programs = "two programs at once" if STEP_PROGRAMS == 2 else "one program"
    log(f"compiled the iteration in {compile_s:.1f} s ({programs}; traced in {lower_s:.1f} s)")
    mngr = checkpoint.manager(ckpt_dir, config.keep_checkpoints)
    t_start = t_last = t_saved = time.perf_counter()
    done_here = 0  # iterations of this process: the mean iteration time for the estimate
    # Each iteration is dispatched as soon as the one before has finished, before that one's
    # records, files and checkpoint are written: the host work runs while the device trains.
    pending = compiled(ts) if not (np.asarray(ts.stop_code) > 0).all() else None
    while pending is not None:
        ts, m, finite = pending
        m, finite, stop_code = jax.device_get((m, finite, ts.stop_code))
        stopped = stop_code > 0
        healthy = nonfinite(m, finite, config.seed) is None
        pending = compiled(ts) if healthy and not stopped.all() else None
        now = time.perf_counter()
        wall = wall0 + now - t_start
        t_iter, t_last = t_last, now
        records = []
        for s in range(config.num_seeds):
            if m["iteration"][s] == 0:  # this seed had already stopped
                continue
            rec = {k: v[s] for k, v in m.items()}
            rec["seed"] = config.seed + s
            rec["sps"] = float(rec["iteration_env_steps"]) / (now - t_iter)
            rec["wall_s"] = wall
            rec["stop_reason"] = STOP_REASONS[int(rec["stop_code"])] if rec["stop_code"] else None
            del rec["stop_code"]
            records.append(rec)
            if writer is not None:
                _tensorboard_add(writer, rec)
        if main and records:  # one write and one fsync per file and iteration
            append_jsonl(metrics_path, *records)
            append_csv(progress_path, *records)
        history.extend(records)
        done_here += 1
        log(_line(records, config, elapsed_s=wall, iteration_s=(now - t_start) / done_here))
        check_finite(m, finite, config.seed)  # before its checkpoint: the last stays good
        iteration = int(np.max(np.asarray(m["iteration"])))
        due = iteration % config.checkpoint_every == 0
        if stopped.all() or (due and now - t_saved >= config.checkpoint_min_interval_s):
            meta = {"wall_s": wall, "iteration": iteration}
            checkpoint.save(mngr, iteration, ts, meta, config=config)
            t_saved = time.perf_counter()
    mngr.close()
    if writer is not None:
        writer.close()

    records = read_jsonl(metrics_path) if main else history
    # the figures are drawn in a thread while the test evaluation runs on the device; a
    # failure to draw them is raised before the result is returned
    figures = concurrent.futures.ThreadPoolExecutor(1).submit(_plot_curves, records, out, main)
    training = _training_summary(records, config)
    for s in training["per_seed"]:
        log(f"seed {s['seed']}: stopped by {s['stop_reason']} after {s['iterations']} iterations")
    episodes = dict(num_episodes=config.eval_episodes, extra_episodes=config.extra_eval_episodes)
    if config.eval_episodes + config.extra_eval_episodes == 0:
        result = {"training": training}
        figures.result()
        if main:
            write_eval(out, result)
        return result
    t_wait = time.perf_counter()
    warm.join()
    if "compile_s" in warm_s:
        log(
            f"compiled the test evaluation in {warm_s['compile_s']:.1f} s and planned its "
            f"SPL references in {warm_s.get('plan_s', 0.0):.1f} s beside training and each "
            f"other (waited {time.perf_counter() - t_wait:.1f} s for them)"
        )
    # On the host: every process evaluates on its own device (in step, so none waits long).
    params = jax.device_get(ts.params)
    result = evaluate_params(trainer, params, **episodes, log=log)
    if config.eval_sampled:
        result["sampled"] = evaluate_params(
            trainer, params, **episodes, deterministic=False, log=log
        )
    result["training"] = training
    figures.result()
    if main:
        write_eval(out, result)
        log_evaluations(out / "evaluations.jsonl", result)
    return result


def _import_curves() -> None:
    from uav_rl.ppo import curves  # noqa: F401


def _plot_curves(records: list[dict[str, Any]], out: pathlib.Path, main: bool) -> None:
    """curves.png and curves_env_steps.png of `records` in `out` (the main process only)."""
    if not main:
        return
    from uav_rl.ppo import curves

    curves.plot(records, out / "curves.png")
    curves.plot(records, out / "curves_env_steps.png", x="env_steps")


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
    ident = lambda r: tuple(
        r.get(k) for k in ("seed", "iteration", "split", "world", "deterministic")
    )
    replaced = {ident(r) for r in new}
    kept = [r for r in read_jsonl(path) if ident(r) not in replaced]
    lines = [json.dumps(r, default=_json_value) + "\n" for r in kept + new]
    write_atomic(path, "".join(lines))


def _hms(seconds: float) -> str:
    s = round(seconds)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def _iterations_left(rec: dict[str, Any], config: TrainConfig) -> int:
    """Iterations until `rec`'s seed reaches max_iterations, or max_env_steps at its mean env
    steps per iteration so far if that comes first; 0 once it has stopped."""
    if rec["stop_reason"] is not None:
        return 0
    it, steps = int(rec["iteration"]), int(rec["env_steps"])
    left = config.max_iterations - it
    if config.max_env_steps is not None and steps > 0:
        left = min(left, math.ceil((config.max_env_steps - steps) / (steps / it)))
    return max(left, 0)


def _line(
    records: list[dict[str, Any]], config: TrainConfig, *, elapsed_s: float, iteration_s: float
) -> str:
    """The iteration's progress line: means over the seeds that ran it; `elapsed_s` the run's
    training time, `iteration_s` the mean time of an iteration so far (for the estimate)."""
    mean = lambda k: np.nanmean([np.nan if r[k] is None else float(r[k]) for r in records])
    it = max(int(r["iteration"]) for r in records)
    steps = max(int(r["env_steps"]) for r in records)
    cap = config.max_iterations
    seeds = f" | seeds {len(records)}/{config.num_seeds}" if config.num_seeds > 1 else ""
    left = max(_iterations_left(r, config) for r in records)
    eta = f"eta {_hms(left * iteration_s)} to the cap" if left else "eta 0:00:00 (stopped)"
    with np.errstate(all="ignore"):
        return (
            f"iter {it:{len(str(cap))}d}/{cap} | steps {steps:>10,d} | "
            f"return {mean('mean_return'):8.1f} | goal {mean('goal_rate'):.3f} | "
            f"{mean('sps'):8,.0f} steps/s{seeds} | elapsed {_hms(elapsed_s)} | {eta}"
        )


def _training_summary(records: list[dict[str, Any]], config: TrainConfig) -> dict[str, Any]:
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


def tensorboard_writer_class():
    """tensorboardX's SummaryWriter; ImportError naming the extra if it is not installed."""
    try:
        from tensorboardX import SummaryWriter
    except ImportError:
        raise ImportError(
            f"tensorboard logging needs tensorboardX, which is not installed: {TENSORBOARD_INSTALL}"
        ) from None
    return SummaryWriter


def _tensorboard_add(writer, rec: dict[str, Any]) -> None:
    for k, v in rec.items():
        v = _json_value(v)
        if isinstance(v, int | float) and k not in ("iteration", "seed"):
            writer.add_scalar(f"seed{rec['seed']}/training/{k}", v, int(rec["iteration"]))


def _compile(step, abstract, lowered: threading.Event | None = None) -> tuple[Any, float]:
    """`step` compiled for states like `abstract`, and the seconds that took; `lowered` is set
    once it is traced and lowered (also if that fails)."""
    t0 = time.perf_counter()
    try:
        lowering = step.lower(abstract)
    finally:
        if lowered is not None:
            lowered.set()
    return lowering.compile(), time.perf_counter() - t0


def _compile_halves(
    roll, learn, abstract, lowered: threading.Event | None = None
) -> tuple[Any, float]:
    """`_seed_halves`' programs traced and lowered for states like `abstract` (then `lowered`
    is set, also if that fails), then compiled in two threads at once (XLA compiles each
    program on one thread for the most part), as one step `ts -> learn(ts, roll(ts))`, and the
    seconds that took. The rollout's compile starts as soon as it is lowered, while the
    learner is traced."""
    t0 = time.perf_counter()
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        try:
            roll_c = pool.submit(roll.lower(abstract).compile)
            learn_c = pool.submit(learn.lower(abstract, jax.eval_shape(roll, abstract)).compile)
        finally:
            if lowered is not None:
                lowered.set()
        roll_c, learn_c = roll_c.result(), learn_c.result()
    return (lambda ts: learn_c(ts, roll_c(ts))), time.perf_counter() - t0


def _warm_evaluation(
    trainer: Trainer, params: Any, total: int, seconds: dict[str, float]
) -> threading.Thread:
    """A started thread that compiles `evaluate_params`' rollout for `total` test episodes
    (params [S, ...] of the trained structure, concrete or abstract) and plans their SPL
    references, while training runs: on an accelerator that takes the evaluation's compile off
    the critical path. Best effort: if it fails, the evaluation compiles and plans as it would
    have. The planning starts as soon as the episodes are drawn and runs beside the compile.
    `seconds` receives the compile's (with the test env's build) and the planning's
    ("compile_s", "plan_s") as they finish."""
    # host arrays of one seed's shapes, as evaluated (the values do not matter)
    one = jax.tree.map(lambda x: np.zeros(x.shape[1:], x.dtype), params)

    def work():
        planning = []

        def plan(env, eps):  # on the host, while XLA compiles the rollout
            try:
                t0 = time.perf_counter()
                _SHORTEST.setdefault((env, EVAL_KEY, total), evaluation.shortest_paths(env, eps))
                seconds["plan_s"] = time.perf_counter() - t0
            except Exception:  # noqa: BLE001 - the evaluation plans again and raises
                pass

        try:
            t0 = time.perf_counter()
            env = _eval_env(trainer, "test")
            act = act_fn(trainer.networks, trainer.config.ppo)
            start = lambda eps: planning.append(_started(plan, env, eps))
            evaluation.warm_up(
                env,
                act,
                jax.random.key(EVAL_KEY),
                total,
                policy_params=act_params(one, True),
                on_episodes=start,
            )
            seconds["compile_s"] = time.perf_counter() - t0
        except Exception:  # noqa: BLE001 - the evaluation itself will raise what matters
            pass
        for thread in planning:
            thread.join()

    return _started(work, name="uav_rl-warm-evaluation")


def _started(target: Callable[..., Any], *args: Any, name: str | None = None) -> threading.Thread:
    """A started daemon thread running `target(*args)`."""
    thread = threading.Thread(target=target, args=args, name=name, daemon=True)
    thread.start()
    return thread


def _eval_env(trainer: Trainer, split: str) -> Env:
    """The trainer's env on `split`, compiled as the trainer's (its substep unroll)."""
    env = make_env(trainer.env.config, split=split)
    return env.with_substep_unroll(trainer.env.substep_unroll)


_SHORTEST: dict[tuple[Env, int, int], np.ndarray] = {}
"""SPL references of `evaluate_params`'s episodes by (env, key, number of episodes)."""


def evaluate_params(
    trainer: Trainer,
    params: Any,
    *,
    num_episodes: int,
    extra_episodes: int = 0,
    split: str = "test",
    deterministic: bool = True,
    env: Env | None = None,
    eval_key: int = EVAL_KEY,
    log: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Runs `num_episodes + extra_episodes` episodes of each seed's policy (params with a
    leading seed axis [S]) on `split` of the trainer's env (or on `env`, e.g. another world
    family). Returns summaries: the whole, and the first `num_episodes` ("first") and the rest
    ("extra") apart; over seeds, rates are averaged. One compiled rollout serves every seed."""
    env = env if env is not None else _eval_env(trainer, split)
    split = env.config.split
    total = num_episodes + extra_episodes
    num_seeds = jax.tree.leaves(params)[0].shape[0]
    act = act_fn(trainer.networks, trainer.config.ppo)  # the mode is data: one compile for both
    per_seed = []
    # episode i's start, goal and world depend on the key and i alone: the same for every seed
    # and mode, so planned once per process
    shortest = _SHORTEST.get((env, eval_key, total))
    for s in range(num_seeds):
        p = act_params(jax.tree.map(lambda x, s=s: x[s], params), deterministic)
        t0 = time.perf_counter()
        eps = evaluation.run_episodes(env, act, jax.random.key(eval_key), total, policy_params=p)
        wall = time.perf_counter() - t0
        if shortest is None:
            shortest = _SHORTEST[env, eval_key, total] = evaluation.shortest_paths(env, eps)
        rec = {"seed": trainer.config.seed + s, **evaluation.summarize(eps, shortest)}
        sets = {"first": slice(0, num_episodes), "extra": slice(num_episodes, total)}
        rec["sets"] = {
            name: evaluation.summarize({k: v[sl] for k, v in eps.items()}, shortest[sl])
            for name, sl in sets.items()
            if sl.stop > sl.start
        }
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


def write_eval(
    out: pathlib.Path, result: dict[str, Any], path: str | pathlib.Path | None = None
) -> None:
    """`result` with provenance, atomically, to `path` (default out/eval.json)."""
    result = {**result, "provenance": provenance()}
    path = pathlib.Path(path) if path is not None else out / "eval.json"
    write_atomic(path, json.dumps(result, indent=2, default=_json_value) + "\n")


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
) -> dict[str, Any]:
    """Evaluates checkpoint `step` (default the newest) of a run directory, every seed or seed
    `seed_index` alone, on `split` of the env it trained on or of world family `world`, and
    writes the result (which names the step and seed index) to `out` (default the run's
    eval.json). Test worlds are held out: their ids are odd, every training world's even
    (`worlds.py`)."""
    run_dir = resolve_run(run_dir)
    config = load_config(run_dir)
    if step is None:
        step = checkpoint.latest_step(run_dir / "checkpoints")
    params, _ = checkpoint.restore_params(run_dir / "checkpoints", step)
    if seed_index is not None:  # a one-seed run of that seed, so the result names it
        params = jax.tree.map(lambda x: x[seed_index : seed_index + 1], params)
        config = config.replace(seed=config.seed + seed_index, num_seeds=1)
    result = evaluate_params(
        make_trainer(config, make_env_for(run_dir)),
        params,
        num_episodes=episodes,
        extra_episodes=extra_episodes,
        deterministic=deterministic,
        env=make_env_for(run_dir, split=split, **({"world": world} if world else {})),
        eval_key=eval_key,
        log=log,
    )
    result.update(checkpoint_step=step, seed_index=seed_index)
    records = read_jsonl(run_dir / "metrics.jsonl")
    if records:
        result["training"] = _training_summary(records, config)
    write_eval(run_dir, result, out)
    return result
