"""A training run on disk: `train_run` compiles the learner's programs (`ppo.programs`), drives
the iterations from Python, reports each one's records to its sinks (`sinks.py`), checkpoints
(`checkpoint.py`) and evaluates the final policy (`evaluate.py`).

    RUN_DIR/config.json         TrainConfig, EnvConfig, preset, provenance
    RUN_DIR/metrics.jsonl       one JSON object per iteration and seed, each line written whole
    RUN_DIR/progress.csv        the same rows as CSV, for pandas or a spreadsheet
    RUN_DIR/checkpoints/        orbax checkpoints, enough to resume exactly
    RUN_DIR/eval.json           test-split evaluation of the final policy
    RUN_DIR/evaluations.jsonl   every evaluation training ran, one line per seed and mode
    RUN_DIR/curves.png          mean return and goal rate per iteration (the paper's Figs. 3, 4)
    RUN_DIR/curves_env_steps.png  the same against env steps
    RUN_DIR/tensorboard/        with `tensorboard=True` (the `tensorboard` extra)

The iteration runs as two programs, its rollout and its learning half, compiled at once in two
threads, while the initial state's program compiles in a third and the test evaluation in a
fourth: tracing holds the GIL, XLA's compile does not.
"""

from __future__ import annotations

import concurrent.futures
import functools
import json
import pathlib
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

from uav_rl.config import EnvConfig
from uav_rl.env import Env, make_env
from uav_rl.ppo import distributed, losses, programs
from uav_rl.ppo.config import TrainConfig
from uav_rl.ppo.learning import stop_code_for
from uav_rl.ppo.train import STOP_REASONS, make_trainer, state_sharding
from uav_rl.provenance import provenance
from uav_rl.runs import checkpoint, evaluate, files, sinks
from uav_rl.validation import ConfigError

print_flushed = functools.partial(print, flush=True)
"""`train_run`'s default log: each line out at once, also into a pipe or a file (`| tee`)."""
warn_stderr = functools.partial(print, file=sys.stderr, flush=True)
"""`train_run`'s default for its warnings: stderr, each line at once."""


class NonFiniteError(RuntimeError):
    """An iteration produced a non-finite loss or parameter; the run stops before checkpointing
    it, so the newest checkpoint is the last good one."""


def nonfinite(metrics: dict[str, Any], finite: Any, seed0: int) -> str | None:
    """What is not finite after an iteration ("iteration I: non-finite Q (seed S)"), or None:
    a loss statistic in `metrics` (host arrays [S]) or a params leaf whose
    `programs.finite_per_seed` flags `finite` hold a False."""
    bad = {k: ~np.isfinite(np.asarray(metrics[k])) for k in losses.STAT_KEYS if k in metrics}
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


def write_config(out: pathlib.Path, config: TrainConfig, preset_name: str | None, env) -> None:
    """RUN_DIR/config.json: `config`, `env.config`, the preset and this process's provenance."""
    record = {
        "preset": preset_name,
        "train": config.to_dict(),
        "env": env.config.to_dict(),
        "provenance": provenance(),
    }
    files.write_atomic(out / "config.json", json.dumps(record, indent=2, default=str) + "\n")


def seed_records(
    metrics: dict[str, np.ndarray], config: TrainConfig, *, sps_s: float, wall_s: float
) -> list[dict[str, Any]]:
    """An iteration's records, one per seed that ran it (host metrics [S]; a seed that had
    already stopped has iteration 0): the metrics with `seed`, `sps` (env steps over `sps_s`
    seconds), `wall_s` and `stop_reason` (None while running) in place of `stop_code`."""
    records = []
    for s in range(config.num_seeds):
        if metrics["iteration"][s] == 0:
            continue
        rec = {k: v[s] for k, v in metrics.items()}
        rec["seed"] = config.seed + s
        rec["sps"] = float(rec["iteration_env_steps"]) / sps_s
        rec["wall_s"] = wall_s
        rec["stop_reason"] = STOP_REASONS[int(rec["stop_code"])] if rec["stop_code"] else None
        del rec["stop_code"]
        records.append(rec)
    return records


def test_env(env: Env, config: TrainConfig) -> Env:
    """The env a run of `config` on `env` is evaluated on: its test split (compiled as the
    training env: the same `EnvConfig` compile options)."""
    return make_env(env.config, split="test")


def train_run(
    config: TrainConfig,
    out: str | pathlib.Path,
    *,
    env_config: EnvConfig | None = None,
    preset_name: str | None = None,
    resume: bool = False,
    tensorboard: bool = False,
    log: Callable[[str], None] = print_flushed,
    warn: Callable[[str], None] = warn_stderr,
) -> dict[str, Any]:
    """Trains on `env_config` (default the paper's env; with `resume`, the run's own from its
    config.json) (or, with `resume`, continues the run in `out` from its newest checkpoint),
    then evaluates on the test split. Returns eval.json's content. The envs are split over
    `config.devices` of every process of a `jax.distributed` job (`distributed.py`); only
    process 0 logs and writes files other than checkpoints. ImportError before anything is
    written if `tensorboard` is asked for without tensorboardX.

    A resume whose newest checkpoint is corrupt resumes from the newest intact one
    (`checkpoint.newest_intact`, which reads no more than it must), as if killed before the
    corrupt ones were written: process 0 moves each corrupt one aside (`STEP.corrupt`, never
    deleted) and `warn`s one line for it, and the metrics rows after the step resumed from are
    trained again. CorruptCheckpoint, with nothing written, moved or deleted, where no
    checkpoint is intact."""
    mesh = distributed.setup(config)
    if config.max_train_s is not None and jax.process_count() > 1:
        where = "None in a job of several processes (a wall-clock stop is one process's)"
        raise ConfigError("TrainConfig", "max_train_s", where, config.max_train_s)
    main = distributed.is_main_process()
    log = log if main else _silent
    warn = warn if main else _silent
    writer_class = sinks.tensorboard_writer_class() if tensorboard and main else None
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    saved = None
    if resume and (out / "config.json").is_file():
        saved = files.read_config(out / "config.json")
        env_config = saved.env
    env = make_env(env_config)
    trainer = make_trainer(config, env, mesh)
    init, _ = programs.seed_fns(trainer, config.num_seeds)
    keys = distributed.place(programs.seed_keys(config), distributed.replicated(mesh))
    ckpt_dir = out / "checkpoints"
    metrics_path = out / "metrics.jsonl"
    progress_path = out / "progress.csv"
    wall0 = 0.0
    abstract = jax.eval_shape(init, keys)
    fresh = not (resume and checkpoint.latest_step(ckpt_dir) is not None)
    if not fresh:  # before anything compiles: a run that cannot resume (no intact checkpoint,
        # or another config's) stops at once, with no compile left running in the background
        (restored, meta, _), ckpt_step = _restore_intact(ckpt_dir, abstract, config, main, warn)
    else:  # the initial state's program, traced first and compiled in a thread
        init_compiling = concurrent.futures.ThreadPoolExecutor(1).submit(init.lower(keys).compile)
    # the iteration compiles from the state's shapes in a thread, while the initial state is
    # built, and the test evaluation in another, while training runs. Both start once the
    # iteration is traced.
    lowered = threading.Event()
    t_lower = time.perf_counter()
    halves = programs.seed_halves(trainer, abstract)
    compiling = concurrent.futures.ThreadPoolExecutor(1).submit(
        programs.compile_halves, *halves, abstract, lowered
    )
    lowered.wait()
    lower_s = time.perf_counter() - t_lower
    # matplotlib's import (~0.4 s) while XLA compiles, off the path to the first iteration
    threading.Thread(target=_import_curves, name="uav_rl-import-curves", daemon=True).start()
    total = config.eval_episodes + config.extra_eval_episodes
    warm, warm_s = None, {}
    if total > 0:
        warm = evaluate.warm_evaluation(
            trainer.networks,
            config.ppo,
            abstract.params,
            functools.partial(test_env, env, config),
            total,
            warm_s,
        )
    if not fresh:
        ts, wall0 = restored, float(meta["wall_s"])
        if main:
            kept = [r for r in files.read_jsonl(metrics_path) if r["iteration"] <= ckpt_step]
            files.write_atomic(metrics_path, "".join(json.dumps(r) + "\n" for r in kept))
            files.write_csv(progress_path, kept)  # progress.csv is metrics.jsonl's rows
            # The limits of `config` (e.g. a larger max_iterations) apply to the resumed run.
            write_config(out, config, saved.preset if saved else None, env)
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
    report: list[sinks.Sink] = []
    if writer_class is not None:
        report.append(sinks.TensorBoardSink(writer_class, out / "tensorboard"))
    if main:  # one write and one fsync per file and iteration
        report += [sinks.JsonlSink(metrics_path), sinks.CsvSink(progress_path)]
    line = sinks.ProgressLine(config, log)
    report.append(line)

    compiled, compile_s = compiling.result()
    log(
        f"compiled the iteration in {compile_s:.1f} s "
        f"(two programs at once; traced in {lower_s:.1f} s)"
    )
    ts, history = _loop(compiled, ts, config, ckpt_dir, report, line, wall0)
    for sink in report:
        sink.close()
    records = files.read_jsonl(metrics_path) if main else history
    return _finish(out, config, env, trainer.networks, ts, records, warm, warm_s, main, log)


def _silent(_: str) -> None:
    pass


def _restore_intact(ckpt_dir: pathlib.Path, abstract, config: TrainConfig, main: bool, warn):
    """`checkpoint.restore` of the newest intact checkpoint, and its step; each corrupt one
    passed over is moved aside (by process 0), with one line to `warn`."""
    skipped: list[checkpoint.CorruptCheckpoint] = []
    out = checkpoint.newest_intact(
        ckpt_dir,
        lambda step: checkpoint.restore(ckpt_dir, abstract, step, config=config),
        lambda e, _: skipped.append(e),
    )
    for e in skipped:
        aside = checkpoint.move_aside(ckpt_dir, e.step) if main else None
        warn(
            f"{e}; moved it to {aside}, resuming from checkpoint {out[1]} (the iterations "
            "after it train again)"
        )
    return out


def _loop(compiled, ts, config: TrainConfig, ckpt_dir, report, line, wall0: float):
    """The iterations from `ts` until every seed has stopped: (the last state, this process's
    records). Each iteration is dispatched as soon as the one before has finished, before that
    one's records, files and checkpoint are written: the host work runs while the device
    trains."""
    history = []
    mngr = checkpoint.manager(ckpt_dir, config.keep_checkpoints)
    line.start()
    t_start = t_last = t_saved = time.perf_counter()
    pending = compiled(ts) if not (np.asarray(ts.stop_code) > 0).all() else None
    while pending is not None:
        ts, m, finite = pending
        m, finite, stop_code = jax.device_get((m, finite, ts.stop_code))
        now = time.perf_counter()
        wall = wall0 + now - t_start
        if config.max_train_s is not None and wall >= config.max_train_s:
            ts, m, stop_code = _stop_by_time(ts, m, stop_code)
        stopped = stop_code > 0
        healthy = nonfinite(m, finite, config.seed) is None
        pending = compiled(ts) if healthy and not stopped.all() else None
        t_iter, t_last = t_last, now
        records = seed_records(m, config, sps_s=now - t_iter, wall_s=wall)
        if records:
            for sink in report:
                sink.write(records)
        history.extend(records)
        check_finite(m, finite, config.seed)  # before its checkpoint: the last stays good
        iteration = int(np.max(np.asarray(m["iteration"])))
        due = iteration % config.checkpoint_every == 0
        if stopped.all() or (due and now - t_saved >= config.checkpoint_min_interval_s):
            meta = {"wall_s": wall, "iteration": iteration}
            checkpoint.save(mngr, iteration, ts, meta, config=config)
            t_saved = time.perf_counter()
    mngr.close()
    return ts, history


def _stop_by_time(ts, metrics: dict[str, Any], stop_code: np.ndarray):
    """`max_train_s` reached: every seed still running stops with reason max_train_s, in the
    state (so its checkpoint records the stop) and in this iteration's metrics [S] (so its
    record says why)."""
    code = np.int32(STOP_REASONS.index("max_train_s"))
    running = stop_code == 0
    ts = ts.replace(stop_code=jax.numpy.where(ts.stop_code > 0, ts.stop_code, code))
    ran = np.asarray(metrics["iteration"]) > 0  # a seed that had stopped before ran no iteration
    metrics = {**metrics, "stop_code": np.where(running & ran, code, metrics["stop_code"])}
    return ts, metrics, np.where(running, code, stop_code)


def _finish(out, config, env, networks, ts, records, warm, warm_s, main: bool, log) -> dict:
    """After the loop: the curves, the training summary and the test evaluation (eval.json,
    evaluations.jsonl); eval.json's content."""
    # the figures are drawn in a thread while the test evaluation runs on the device; a
    # failure to draw them is raised before the result is returned
    figures = concurrent.futures.ThreadPoolExecutor(1).submit(_plot_curves, records, out, main)
    training = evaluate.training_summary(records, config)
    for s in training["per_seed"]:
        log(f"seed {s['seed']}: stopped by {s['stop_reason']} after {s['iterations']} iterations")
    if config.eval_episodes + config.extra_eval_episodes == 0:
        result = {"training": training}
        figures.result()
        if main:
            evaluate.write_eval(out, result)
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
    run_eval = functools.partial(
        evaluate.evaluate_params,
        networks,
        config.ppo,
        params,
        test_env(env, config),
        num_episodes=config.eval_episodes,
        extra_episodes=config.extra_eval_episodes,
        seed=config.seed,
        log=log,
    )
    result = run_eval()
    if config.eval_sampled:
        result["sampled"] = run_eval(deterministic=False)
    result["training"] = training
    figures.result()
    if main:
        evaluate.write_eval(out, result)
        evaluate.log_evaluations(out / "evaluations.jsonl", result)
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
