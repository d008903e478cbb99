"""What the benchmark scripts of this folder share: where a result file goes and how it is
written (`uav_rl.provenance`: device, versions, command and commit inside, written atomically),
timing a jitted function and the env step and sensor with it (`bench_env.py`,
`compare_simulators.py`), training one preset into a run directory and summarising it per seed
(`bench_train.py`, `reproduce_paper.py`), and the paper reproduction's table and curve figure
(`reproduce_paper.py`, `report.py`).

Each script runs as `python experiments/NAME.py`, which puts this folder first on `sys.path`,
so `import common` needs no path set-up; no script imports another. Importing it imports JAX:
a script that sets JAX's or XLA's environment variables does so first.
"""

from __future__ import annotations

import json
import os
import pathlib
import re
import subprocess
import sys
import time
import warnings

import jax
import jax.numpy as jp
import numpy as np

import uav_rl
from uav_rl import sensor
from uav_rl.ppo.config import preset, preset_env
from uav_rl.provenance import device_slug, provenance, versions, write_result
from uav_rl.runs.loop import train_run

__all__ = [
    "HERE",
    "RESULTS",
    "bench_full",
    "bench_sensor",
    "curves_figure",
    "device_slug",
    "interval",
    "provenance",
    "reproduction_table",
    "result_path",
    "run_jobs",
    "run_parts",
    "timeit",
    "train_preset",
    "versions",
    "write_result",
    "step_cost",
    "device_peaks",
]

HERE = pathlib.Path(__file__).resolve().parent
RESULTS = HERE / "results"
"""Where every script writes its result JSON unless told otherwise (`--out`)."""


def result_path(stem: str, out: str | os.PathLike | None = None) -> str:
    """`out`, or `results/<stem>_<device>.json` (e.g. `bench_env_h100.json`)."""
    return str(out) if out else str(RESULTS / f"{stem}_{device_slug()}.json")


def run_jobs(jobs: dict[str, list[str]], parallel: int, logs: pathlib.Path) -> None:
    """Runs each job's command line (`python experiments/...` arguments, without the
    interpreter) in its own process, at most `parallel` at once, each logging to
    `logs/<name>.log`; SystemExit naming the first that fails, after the others have ended.

    For evaluations whose time is XLA's compile of one program per env config (a CPU-bound
    step): the host's cores compile several at once while the accelerator runs what has
    compiled. Each process allocates accelerator memory as it needs it
    (XLA_PYTHON_CLIENT_PREALLOCATE=false) instead of 75% of the card."""
    logs.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "XLA_PYTHON_CLIENT_PREALLOCATE": "false", "PYTHONUNBUFFERED": "1"}
    waiting, running, failed = list(jobs.items()), {}, []
    while waiting or running:
        while waiting and len(running) < parallel:
            name, cmd = waiting.pop(0)
            log = (logs / f"{name}.log").open("w")
            proc = subprocess.Popen(
                [sys.executable, *cmd], stdout=log, stderr=subprocess.STDOUT, env=env
            )
            running[name] = (proc, log, time.perf_counter())
        for name, (proc, log, t0) in list(running.items()):
            if proc.poll() is None:
                continue
            log.close()
            del running[name]
            status = "ok" if proc.returncode == 0 else f"failed ({proc.returncode})"
            print(f"job {name}: {status} in {time.perf_counter() - t0:.1f} s", flush=True)
            if proc.returncode:
                failed.append(name)
        time.sleep(0.2)
    if failed:
        raise SystemExit(f"jobs failed: {', '.join(failed)}; logs in {logs}")


def run_parts(
    script: str, parts: dict[str, list[str]], parallel: int, out: str | os.PathLike
) -> dict[str, dict]:
    """Each part's result: `script` (an experiments/ script with `--jobs` and `--out`) run once
    per part with that part's arguments and `--jobs 1 --out <out stem>.jobs/<part>.json`,
    `parallel` at once (`run_jobs`; logs beside the parts), the JSON each wrote read back."""
    where = pathlib.Path(out).with_suffix(".jobs")
    files = {name: where / f"{name}.json" for name in parts}
    jobs = {
        name: [str(pathlib.Path(script).resolve()), *argv, "--jobs", "1", "--out", str(files[name])]
        for name, argv in parts.items()
    }
    run_jobs(jobs, parallel, where)
    return {name: json.loads(path.read_text()) for name, path in files.items()}


def timeit(fn, *args, reps: int) -> float:
    """Median seconds of `fn(*args)` over `reps` calls, each waited for, after one call that
    compiles and warms up."""
    jax.block_until_ready(fn(*args))
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def bench_full(
    env,
    n,
    steps,
    reps,
    final_obs=True,
    with_obstacles=False,
    batch=True,
    ended=False,
    chunk=None,
    warmup=None,
    memory=None,
    compile_only=False,
):
    """Env steps per second of `AutoReset(env, final_obs).step_batch` over `n` envs (with
    `batch=False`, `vmap(AutoReset.step)`: both observations rendered for every env), random
    actions, `steps` per timed scan; with `with_obstacles`, (that, the mean valid obstacle count
    of the worlds of the N reset states the scan starts from; with `ended`, (that, the mean and
    the largest fraction of the envs whose episode ended on one step of the scan, and the
    seconds the scan's program took to compile). `chunk`:
    AutoReset's `final_obs_chunk`. The timed scans start after `warmup` env steps (default the
    episode limit, `max_episode_steps`), so that episodes are at every phase and end on every
    step as they do in training, not all at their first steps as after a reset. A dict
    `memory` gets the compiled scan's temporary bytes per env ("temp_bytes_per_env"). With
    `compile_only`, the programs are compiled (the reset's run, for the scan's arguments) and
    the scan's compile seconds returned, nothing timed: what fills a persistent compile cache."""
    wrapped = uav_rl.AutoReset(env, final_obs=final_obs, final_obs_chunk=chunk)
    state = jax.jit(jax.vmap(wrapped.reset))(jax.random.split(jax.random.PRNGKey(0), n))
    step = wrapped.step_batch if batch else jax.vmap(wrapped.step)

    @jax.jit
    def run(state, key):
        def body(s, k):
            a = jax.random.randint(k, (n,), 0, env.num_actions)
            s = step(s, a)
            return s, jp.sum(s.done)

        s, ended = jax.lax.scan(body, state, jax.random.split(key, steps))
        return s, ended  # the whole state, so XLA cannot drop the sensor as dead code

    start = time.perf_counter()
    run = run.lower(state, jax.random.PRNGKey(1)).compile()
    compile_s = time.perf_counter() - start
    if memory is not None:  # XLA's buffer assignment of the timed program
        stats = run.memory_analysis()
        if stats is not None:
            memory["temp_bytes_per_env"] = stats.temp_size_in_bytes / n
    if compile_only:
        return compile_s
    warmup = env.config.max_episode_steps if warmup is None else warmup
    for i in range(-(-warmup // steps)):  # the timed program itself: no second compile
        state = run(state, jax.random.PRNGKey(100 + i))[0]
    t = timeit(run, state, jax.random.PRNGKey(1), reps=reps)
    if ended:
        counts = np.asarray(run(state, jax.random.PRNGKey(1))[1]) / n
        return n * steps / t, float(counts.mean()), float(counts.max()), compile_s
    if with_obstacles:
        return n * steps / t, float(jp.mean(state.info["world"].num_obstacles))
    return n * steps / t


def step_cost(env, n, final_obs=True):
    """XLA's cost analysis of one `AutoReset(env).step_batch` of `n` envs, per env step:
    {"flops", "bytes"}. XLA counts a while loop's body once, so the substep loop is counted
    from two compiles of the step, its loop unrolled once (C + B) and twice (C + 2B, for an even
    substep count), as C + substeps * B; compiling the fully unrolled loop instead ran past
    230 s on an H100. The depth caster's scan over primitives (casts of
    `sensor.PER_PRIMITIVE_MIN_TESTS` ray-primitive tests or more) is traced unrolled for the count
    (`sensor.UNROLL_PRIMITIVE_SCAN`): the same operations, compiled but never run. The
    terminal observation's and the overflow's chunk loops are counted once, one pass each,
    their usual count. On a GPU the counted programs compile without autotuning (the count
    does not depend on the kernels' tiling, and the unrolled cast's buffers are the ones whose
    profiling made 64x64 compiles slow)."""
    s = env.config.substeps
    if s % 2:
        raise ValueError(f"step_cost: an even substep count, not {s}")
    costs = []
    keys = jax.random.split(jax.random.PRNGKey(0), n)
    action = jax.ShapeDtypeStruct((n,), jp.int32)
    for unroll in (1, 2):
        e = type(env)(env.config.replace(substep_unroll=unroll))
        wrapped = uav_rl.AutoReset(e, final_obs=final_obs)
        state = jax.eval_shape(jax.vmap(wrapped.reset), keys)
        sensor.UNROLL_PRIMITIVE_SCAN = True  # the caster's primitive loop counted in full
        try:
            lowered = jax.jit(wrapped.step_batch).lower(state, action)
        finally:
            sensor.UNROLL_PRIMITIVE_SCAN = False
        try:  # an XLA without the option compiles as usual
            gpu = jax.default_backend() == "gpu"
            compiled = lowered.compile({"xla_gpu_autotune_level": 0} if gpu else None)
        except Exception:
            compiled = lowered.compile()
        cost = compiled.cost_analysis()
        if isinstance(cost, list | tuple):  # older jax: one dict per program
            cost = cost[0]
        costs.append(
            {k: cost.get(v, 0.0) for k, v in (("flops", "flops"), ("bytes", "bytes accessed"))}
        )
    one, two = costs
    return {k: (one[k] + (s - 1) * (two[k] - one[k])) / n for k in one}


PEAKS = {  # device name substring -> (memory bandwidth B/s, FP32 non-tensor FLOP/s), datasheets
    "H100": (3.35e12, 66.9e12),  # H100 SXM5 80 GB HBM3
    "H200": (4.8e12, 66.9e12),  # H200 SXM 141 GB HBM3e
}


def device_peaks(name: str) -> tuple[float, float] | None:
    """(bytes/s, FP32 FLOP/s) of the datasheet of the device called `name`, or None."""
    for key, peaks in PEAKS.items():
        if key in name:
            return peaks
    return None


def bench_sensor(env, n, steps, reps):
    """Images/s of our analytic depth caster alone (`sensor.depth_image`) at the start poses of
    `n` envs, shifted every step."""
    data = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), n)).data

    @jax.jit
    def run(data):
        def body(c, i):
            # shift the poses each iteration so no work can be hoisted out of the loop
            q = data.qpos.at[:, 0].add(0.01 * i)
            img = jax.vmap(
                lambda qp: sensor.depth_image(env.geometry, env.camera, qp[:3], qp[3:7])
            )(q)
            return c + img.sum(), None

        return jax.lax.scan(body, 0.0, jp.arange(steps))[0]

    return n * steps / timeit(run, data, reps=reps)


def train_preset(
    name: str, num_seeds: int, overrides: dict, run_root: str, startup_s: float
) -> dict:
    """Trains and evaluates preset `name` with `num_seeds` seeds vmapped into run_root/name
    (`uav_rl.runs.loop.train_run` on the preset's env, `preset_env(name)`: what
    `python -m uav_rl.train --preset NAME` runs) and returns its record: compile time,
    training wall-clock, process start to trained (`startup_s`, the caller's seconds from
    process start to its imports done, plus this call's time to trained), and per seed the
    iterations, stop reason and test rates over the first `eval_episodes` and the
    `extra_eval_episodes` after them."""
    config = preset(name).replace(
        **{"num_seeds": num_seeds, "extra_eval_episodes": 1000, **overrides}
    )
    lines: list[str] = []
    trained_at: list[float] = []  # when train_run logged the first "stopped by" line

    def log(line: str) -> None:
        if not trained_at and re.match(r"seed \d+: stopped by", line):
            trained_at.append(time.perf_counter())
        lines.append(line)
        print(f"[{name}] {line}", flush=True)

    t0 = time.perf_counter()
    result = train_run(
        config,
        os.path.join(run_root, name),
        env_config=preset_env(name),
        preset_name=name,
        log=log,
    )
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
        "process_start_to_trained_s": startup_s + trained_at[0] - t0,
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


# --------------------------------------------------------------------------- the paper's table


def interval(ci) -> str:
    """A (lo, hi) interval as `[0.123, 0.456]`."""
    return f"[{ci[0]:.3f}, {ci[1]:.3f}]"


def reproduction_table(result: dict) -> str:
    """Markdown: the paper's numbers beside ours, per preset and baseline, of a
    `reproduce_paper.py` result."""
    paper = result["paper"]
    rows = [
        "| run | seeds | iterations to stop | env steps to stop | train s (all seeds) "
        "| test goals, first 100 | test goals, 1,000 more (pooled, 95% CI) | collisions (1,000) "
        "| SPL | sampled policy, 1,000 (pooled, 95% CI) |",
        "|---|---:|---|---|---:|---|---|---|---:|---|",
        f"| paper (Kim et al.) | 1 | {paper['iterations_to_stop']} | "
        f"{paper['iterations_to_stop'] * paper['train_batch_size']:,} (>=) | hours (real time) "
        f"| {paper['test_goals_of_100']}/100 | - | - | - | - |",
    ]
    for name, rec in result["presets"].items():
        s = rec["summary"]
        iters = s["iterations_to_stop"]
        rule = sum(s["stopped_by_goal_rule"])
        g100, g1k, c1k = (
            s["test_goal_rate_100"],
            s["test_goal_rate_1000"],
            s["test_collision_rate_1000"],
        )
        steps = np.array(s["env_steps_to_stop"]) / 1e6
        smp = s.get("test_goal_rate_1000_sampled")
        sampled = f"{smp['pooled']:.3f} {interval(smp['pooled_ci95'])}" if smp else "-"
        rows.append(
            f"| ours, {name} | {len(iters)} | {' / '.join(map(str, iters))} "
            f"({rule}/{len(iters)} by the goal rule) | {steps.mean():.2f} M "
            f"({steps.min():.2f}-{steps.max():.2f}) | {rec['train_wall_s']:.0f} "
            f"| {g100['mean_over_seeds'] * 100:.1f}/100 mean "
            f"({g100['min_over_seeds'] * 100:.0f}-{g100['max_over_seeds'] * 100:.0f}) "
            f"| {g1k['pooled']:.3f} {interval(g1k['pooled_ci95'])}, seeds "
            f"{g1k['min_over_seeds']:.3f}-{g1k['max_over_seeds']:.3f} "
            f"| {c1k['pooled']:.3f} | {s['spl_1000_mean_over_seeds']:.3f} | {sampled} |"
        )
    for name, b in result.get("baselines", {}).items():
        first, extra = b["first"], b["extra"]
        rows.append(
            f"| {name} baseline | - | - | - | - | {first['goal_rate'] * 100:.0f}/100 "
            f"| {extra['goal_rate']:.3f} {interval(extra['goal_rate_ci95'])} "
            f"| {extra['collision_rate']:.3f} | {extra['spl']:.3f} | - |"
        )
    return "\n".join(rows)


def curves_figure(result: dict, path: pathlib.Path) -> pathlib.Path:
    """Mean return (the paper's Fig. 3) and goal rate (Fig. 4) per iteration for each preset of
    a `reproduce_paper.py` result: the mean over seeds with the min-max band of the seeds still
    training at that iteration. Returns `path`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    presets = list(result["presets"])
    fig, axes = plt.subplots(2, len(presets), figsize=(5.5 * len(presets), 6.5), squeeze=False)
    for col, name in enumerate(presets):
        curves = result["presets"][name]["curves"]
        n_iter = max(len(c["iteration"]) for c in curves.values())
        for row, key in enumerate(("mean_return", "goal_rate")):
            ax = axes[row, col]
            table = np.full((len(curves), n_iter), np.nan)
            for i, c in enumerate(curves.values()):
                vals = [np.nan if v is None else float(v) for v in c[key]]
                table[i, : len(vals)] = vals
            it = np.arange(1, n_iter + 1)
            for i in range(len(table)):
                ax.plot(it, table[i], lw=0.6, alpha=0.35, color="tab:blue")
            # columns past every seed's end are all-NaN: numpy's warnings about them are noise
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                ax.fill_between(
                    it, np.nanmin(table, 0), np.nanmax(table, 0), color="tab:blue", alpha=0.15
                )
                ax.plot(it, np.nanmean(table, 0), color="tab:blue", lw=1.8, label="mean of seeds")
            if key == "goal_rate":
                cfg = result["presets"][name]["config"]
                thr = cfg["stop_goal_rate"]
                ax.axhline(
                    thr,
                    color="k",
                    ls=":",
                    lw=1,
                    label=f"stop: > {thr} in {cfg['stop_patience']} consecutive iterations",
                )
                ax.set_ylim(-0.02, 1.02)
            if name == "paper":
                ax.axvline(54, color="tab:red", ls="--", lw=1, label="paper: stopped at 54")
            ax.set_xlabel("iteration")
            ax.set_ylabel({"mean_return": "mean return", "goal_rate": "goal rate"}[key])
            ax.set_title(f"{name} preset, {len(curves)} seeds")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
