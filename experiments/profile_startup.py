"""Where the train command's start-up goes: `python -m uav_rl.train` run in this process with
the phases before (and around) the iteration's compile timed, from this process's start.

    python experiments/profile_startup.py                    # --preset fast, 1 iteration
    python experiments/profile_startup.py -- --preset paper --max-iterations 1

Everything after `--` goes to the train command (default: the fast preset, one iteration, no
test evaluation, the compilation cache off, a temporary run directory). The imports are timed
one package at a time in the order the command imports them (each later one excludes the
earlier ones it shares); then every call of the runner's set-up functions, the first
initialisation of the JAX backend, `mjx.put_model` (its casts and every `jax.device_put`) and
every XLA compile (by the jitted function's name; a hit in a compilation cache counts too), each
as (start, seconds) from process start; the table printed last sums runs of one call. Writes
experiments/results/profile_startup_<device>.json (or --out).
"""

from __future__ import annotations

import time

T0 = time.perf_counter()

import argparse  # noqa: E402
import functools  # noqa: E402
import importlib  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402

IMPORTS = ("numpy", "jax", "mujoco", "mujoco.mjx", "flax", "optax", "orbax.checkpoint", "tyro")
IMPORTS += ("uav_rl.train",)
# (module attribute path, function name) timed at every call
CALLS = (
    ("uav_rl.ppo.runner.distributed", "setup"),
    ("uav_rl.ppo.runner", "make_env"),
    ("uav_rl.env", "_models"),
    ("uav_rl.ppo.runner", "make_trainer"),
    ("uav_rl.ppo.runner", "_seed_fns"),
    ("uav_rl.ppo.runner", "_seed_keys"),
    ("uav_rl.ppo.runner", "_seed_halves"),
    ("uav_rl.ppo.runner", "_compile_halves"),
    ("uav_rl.ppo.runner", "_compile"),
    ("uav_rl.ppo.runner", "_warm_evaluation"),
    ("uav_rl.ppo.runner.checkpoint", "manager"),
    ("uav_rl.ppo.runner.checkpoint", "save"),
    ("mujoco.mjx", "put_model"),
    # put_model's two parts, to tell which holds its time: its dtype casts (eager ops, the
    # process's first lowering and compile) and its transfers (every device_put is timed)
    ("mujoco.mjx._src.io", "_strip_weak_type"),
    ("jax", "device_put"),
)


def _now() -> float:
    return time.perf_counter() - T0


def main() -> None:
    argv = sys.argv[1:]
    train_args = argv[argv.index("--") + 1 :] if "--" in argv else None
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv[: argv.index("--")] if "--" in argv else argv)

    imports = []
    for name in IMPORTS:
        t = _now()
        importlib.import_module(name)
        imports.append({"module": name, "start_s": t, "s": _now() - t})

    from jax._src import xla_bridge
    from jax._src.interpreters import pxla

    from uav_rl import provenance, train

    events = []

    def timing(f, label):
        """`f`, recording each call as an event named `label` (or `label(*args)`)."""

        @functools.wraps(f)
        def wrapper(*a, **k):
            t = _now()
            try:
                return f(*a, **k)
            finally:
                name = label(*a) if callable(label) else label
                events.append({"call": name, "start_s": t, "s": _now() - t})

        return wrapper

    for path, name in CALLS:
        owner = _resolve(path)
        setattr(owner, name, timing(getattr(owner, name), name))
    # every XLA compile, jitted call or ahead of time, by the jitted function's name
    pxla.MeshComputation.compile = timing(
        pxla.MeshComputation.compile, lambda self, *_: f"compile {self._name}"
    )
    backends, init_backends = xla_bridge.backends, timing(xla_bridge.backends, "jax backend init")
    xla_bridge.backends = lambda *a, **k: (  # the first call initialises the platform
        backends if xla_bridge.backends_are_initialized() else init_backends
    )(*a, **k)

    with tempfile.TemporaryDirectory() as d:
        if train_args is None:
            train_args = ["--preset", "fast", "--max-iterations", "1", "--eval-episodes", "0"]
            train_args += ["--extra-eval-episodes", "0", "--no-compile-cache"]
        if "--out" not in train_args:
            train_args = [*train_args, "--out", f"{d}/run"]
        t = _now()
        train.main(train_args)
        main_s = _now() - t
    result = {
        "train_args": train_args,
        "imports": imports,
        "main_start_s": t,
        "main_s": main_s,
        "events": sorted(events, key=lambda e: e["start_s"]),
    }
    rows = [(e["module"], e["start_s"], e["s"], 1) for e in imports]
    for e in result["events"]:  # a run of one call (device_put) as one row
        if rows[-1][0] == e["call"]:
            rows[-1] = (e["call"], rows[-1][1], rows[-1][2] + e["s"], rows[-1][3] + 1)
        else:
            rows.append((e["call"], e["start_s"], e["s"], 1))
    for what, start, s, n in rows:
        print(f"{start:7.2f} s  {s:6.2f} s  {what}{f' x {n}' if n > 1 else ''}", flush=True)
    print(f"{t:7.2f} s  {main_s:6.2f} s  train.main", flush=True)
    out = args.out or f"experiments/results/profile_startup_{provenance.device_slug()}.json"
    provenance.write_result(out, {**provenance.provenance(), **result})


def _resolve(path: str):
    """The object at dotted `path`: a module, or an attribute of one (`runner.checkpoint`)."""
    parts = path.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
        except ImportError:
            continue
        for p in parts[i:]:
            obj = getattr(obj, p)
        return obj
    raise ImportError(path)


if __name__ == "__main__":
    main()
