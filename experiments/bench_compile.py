"""Where the CLI step's compile goes: the whole iteration against its two halves (the rollout, and
GAE + SGD + metrics: `Trainer.rollout`, `Trainer.learn`), compiled one after the other and in two
threads at once, for XLA flag variants, each in a fresh process without a compilation cache.

    python experiments/bench_compile.py                     # the fast preset, default flags
    python experiments/bench_compile.py --variants default cublas --preset paper --num-seeds 5

Per variant: compile seconds of the whole step (`runner._seed_fns`, what `python -m
uav_rl.train` compiles), of each half alone, of both halves in parallel threads (wall-clock), and
the whole step's seconds per iteration (median of `--iterations` after one). Writes
experiments/results/bench_compile_<preset>_<device>.json (or --out) with provenance inside.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import os
import subprocess
import sys
import time

VARIANTS = {
    "default": "",
    "cublas": "--xla_gpu_enable_triton_gemm=false",  # MLP GEMMs to cuBLAS: no Triton autotuning
    "autotune0": "--xla_gpu_autotune_level=0",
}


def measure(preset_name: str, num_seeds: int, iterations: int) -> dict:
    import jax
    import numpy as np

    import uav_rl
    from uav_rl.ppo import runner
    from uav_rl.ppo.config import preset

    config = preset(preset_name).replace(num_seeds=num_seeds, stop_patience=0)
    trainer = runner.make_trainer(config, uav_rl.make_env())
    init, step = runner._seed_fns(trainer, num_seeds)
    keys = runner._seed_keys(config)
    abstract = jax.eval_shape(init, keys)

    def halves():  # new functions each call: nothing reused from an earlier compile
        roll = jax.vmap(lambda ts: trainer.rollout(ts, jax.random.split(ts.rng, 3)[1]))
        learn = jax.vmap(trainer.learn)
        rolled = jax.eval_shape(roll, abstract)
        return (lambda: jax.jit(roll).lower(abstract).compile()), (
            lambda: jax.jit(learn).lower(abstract, rolled).compile()
        )

    def timed(fn):
        t = time.perf_counter()
        out = fn()
        return out, time.perf_counter() - t

    compiled, whole_s = timed(lambda: step.lower(abstract).compile())
    roll_c, learn_c = halves()
    _, roll_s = timed(roll_c)
    _, learn_s = timed(learn_c)
    roll_c, learn_c = halves()
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        t = time.perf_counter()
        futures = [pool.submit(roll_c), pool.submit(learn_c)]
        for f in futures:
            f.result()
        parallel_s = time.perf_counter() - t
    ts = init(keys)
    times = []
    for _ in range(iterations + 1):
        t = time.perf_counter()
        ts, m, _ = compiled(ts)
        jax.block_until_ready(m)
        times.append(time.perf_counter() - t)
    return {
        "whole_compile_s": whole_s,
        "rollout_compile_s": roll_s,
        "learn_compile_s": learn_s,
        "halves_in_parallel_s": parallel_s,
        "s_per_iteration": float(np.median(times[1:])),
    }


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--variants", nargs="+", default=["default"], choices=list(VARIANTS))
    p.add_argument("--preset", default="fast")
    p.add_argument("--num-seeds", type=int, default=1)
    p.add_argument("--iterations", type=int, default=5)
    p.add_argument("--out", default=None)
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:  # one variant, in this fresh process: print the record
        print(json.dumps(measure(args.preset, args.num_seeds, args.iterations)))
        return
    from uav_rl import provenance

    out = args.out or os.path.join(
        os.path.dirname(__file__),
        "results",
        f"bench_compile_{args.preset}_{provenance.device_slug()}.json",
    )
    result = {**provenance.provenance(), "preset": args.preset, "num_seeds": args.num_seeds}
    result["variants"] = []
    for label in args.variants:
        env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
        env["XLA_FLAGS"] = f"{env.get('XLA_FLAGS', '')} {VARIANTS[label]}".strip()
        env["UAV_RL_COMPILE_CACHE"] = "off"
        cmd = [sys.executable, __file__, "--child", "--preset", args.preset]
        cmd += ["--num-seeds", str(args.num_seeds), "--iterations", str(args.iterations)]
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
        rec = {"variant": label, "xla_flags": VARIANTS[label]}
        if proc.returncode:
            rec["error"] = (proc.stdout + proc.stderr)[-2000:]
        else:
            rec.update(json.loads(proc.stdout.strip().splitlines()[-1]))
        result["variants"].append(rec)
        print(json.dumps(rec), flush=True)
        provenance.write_result(out, result)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
