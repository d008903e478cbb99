"""Where the CLI step's compile goes: the whole iteration against its two halves (the rollout, and
GAE + SGD + metrics: `Trainer.rollout`, `Trainer.learn`), each alone and both in two threads at
once, and the initial state's program, for XLA flag variants; every (variant, mode) in a fresh
process without a compilation cache, so that no measurement gets XLA's in-process autotuning
results of another.

    python experiments/bench_compile.py                     # the fast preset, default flags
    python experiments/bench_compile.py --variants default par16 --modes rollout learn parallel
    python experiments/bench_compile.py --modes init rollout learn   # each program alone

Per (variant, mode): seconds of tracing and lowering (`lower_s`) and of XLA's compile
(`compile_s`) of the program (whole, rollout, learn, init), the wall-clock of all (`total_s`),
and, for `whole` and `parallel`, the seconds per iteration (median of `--iterations` after one).
Writes experiments/results/bench_compile_<preset>_<device>.json (or --out) with provenance inside.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

VARIANTS = {
    "default": "",
    "cublas": "--xla_gpu_enable_triton_gemm=false",  # MLP GEMMs to cuBLAS: no Triton autotuning
    "autotune0": "--xla_gpu_autotune_level=0",
    # LLVM and PTX codegen of the module split over 16 threads (jaxlib 0.11 has no
    # --xla_gpu_enable_llvm_module_compilation_parallelism: it exits on that flag)
    "par16": "--xla_gpu_force_compilation_parallelism=16",
    "cublas_par16": "--xla_gpu_enable_triton_gemm=false --xla_gpu_force_compilation_parallelism=16",
    "ptxas_O0": "--xla_gpu_disable_gpuasm_optimizations=true",  # ptxas -O0 instead of -O3
    "llvm_O1": "--xla_backend_optimization_level=1",  # LLVM's passes at O1
}
MODES = ("whole", "rollout", "learn", "init", "parallel")
"""whole: the step as one program (`runner._seed_fns`); rollout / learn: one of its halves
(`runner._seed_halves`) alone; init: the initial state's program (`runner._seed_fns`) alone,
which the CLI compiles beside the halves; parallel: both halves traced, then compiled in two
threads at once (`runner._compile_halves`, what the CLI does) and run for the seconds per
iteration."""


def measure(preset_name: str, num_seeds: int, iterations: int, mode: str) -> dict:
    import jax
    import numpy as np

    import uav_rl
    from uav_rl.ppo import runner
    from uav_rl.ppo.config import preset

    config = preset(preset_name).replace(num_seeds=num_seeds, stop_patience=0)
    trainer = runner.cli_trainer(config, uav_rl.make_env())  # on the CLI's mesh
    init, step = runner._seed_fns(trainer, num_seeds)
    keys = runner._seed_keys(config)
    abstract = jax.eval_shape(init, keys)
    roll, learn = runner._seed_halves(trainer, abstract)  # the CLI's two programs

    def timed(fn, *args):  # (compiled, lower seconds, compile seconds)
        t0 = time.perf_counter()
        lowered = fn.lower(*args)
        t1 = time.perf_counter()
        compiled = lowered.compile()
        return compiled, t1 - t0, time.perf_counter() - t1

    rec: dict = {"mode": mode}
    t0 = time.perf_counter()
    if mode == "whole":
        compiled, rec["lower_s"], rec["compile_s"] = timed(step, abstract)
        run = lambda ts: compiled(ts)[:2]
    elif mode in ("rollout", "learn", "init"):
        if mode == "rollout":
            _, rec["lower_s"], rec["compile_s"] = timed(roll, abstract)
        elif mode == "init":
            _, rec["lower_s"], rec["compile_s"] = timed(init, keys)
        else:
            rolled = jax.eval_shape(roll, abstract)
            _, rec["lower_s"], rec["compile_s"] = timed(learn, abstract, rolled)
        rec["total_s"] = time.perf_counter() - t0
        return rec
    else:  # as `python -m uav_rl.train` compiles it
        both, _ = runner._compile_halves(roll, learn, abstract)
        run = lambda ts: both(ts)[:2]
    rec["total_s"] = time.perf_counter() - t0  # wall-clock: lowering and compiling
    ts = init(keys)
    times = []
    for _ in range(iterations + 1):
        t = time.perf_counter()
        ts, m = run(ts)
        jax.block_until_ready(m)
        times.append(time.perf_counter() - t)
    rec["s_per_iteration"] = float(np.median(times[1:]))
    return rec


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--variants", nargs="+", default=["default"], choices=list(VARIANTS))
    p.add_argument("--modes", nargs="+", default=["whole", "parallel"], choices=MODES)
    p.add_argument("--preset", default="fast")
    p.add_argument("--num-seeds", type=int, default=1)
    p.add_argument("--iterations", type=int, default=5)
    p.add_argument("--out", default=None)
    p.add_argument("--child", choices=MODES, default=None, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:  # one variant, in this fresh process: print the record
        print(json.dumps(measure(args.preset, args.num_seeds, args.iterations, args.child)))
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
        for mode in args.modes:
            env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
            env["XLA_FLAGS"] = f"{env.get('XLA_FLAGS', '')} {VARIANTS[label]}".strip()
            env["UAV_RL_COMPILE_CACHE"] = "off"
            cmd = [sys.executable, __file__, "--child", mode, "--preset", args.preset]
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
