"""Where the seconds of the CLI step's XLA compile go, from the host trace of one compile.

    python experiments/profile_compile.py --preset fast
    XLA_FLAGS=--xla_gpu_force_compilation_parallelism=16 python experiments/profile_compile.py

Compiles `runner._seed_fns`'s step on the CLI's mesh (the iteration as one program: what
`python -m uav_rl.train` compiles as two, `UAV_RL_STEP_PROGRAMS=1` as one) under
`jax.profiler.trace`, in this fresh process with the compilation cache off, and sums the trace's
host events of XLA (its C++ `TraceMe` scopes: passes, autotuning, LLVM and PTX codegen; Python
frames left out) by name: total milliseconds, how many, and on how many threads. Events nest, so
totals overlap; `threads` above 1 shows work that ran in parallel. Also the busy time of each
thread that compiled. Writes experiments/results/profile_compile_<preset>_<device>.json (or
--out) with provenance inside.
"""

from __future__ import annotations

import argparse
import collections
import glob
import os
import tempfile
import time


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--preset", default="fast")
    p.add_argument("--num-seeds", type=int, default=1)
    p.add_argument("--top", type=int, default=60, help="event names kept, by total time")
    p.add_argument("--out", default=None)
    args = p.parse_args()
    os.environ["UAV_RL_COMPILE_CACHE"] = "off"
    os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)
    import jax
    from jax.profiler import ProfileData

    import uav_rl
    from uav_rl import provenance
    from uav_rl.ppo import runner
    from uav_rl.ppo.config import preset

    config = preset(args.preset).replace(num_seeds=args.num_seeds, stop_patience=0)
    trainer = runner.cli_trainer(config, uav_rl.make_env())  # on the CLI's mesh
    init, step = runner._seed_fns(trainer, args.num_seeds)
    abstract = jax.eval_shape(init, runner._seed_keys(config))
    lowered = step.lower(abstract)
    trace_dir = tempfile.mkdtemp(prefix="uav_rl_compile_trace_")
    jax.profiler.start_trace(trace_dir)
    t0 = time.perf_counter()
    lowered.compile()
    compile_s = time.perf_counter() - t0
    jax.profiler.stop_trace()
    (path,) = glob.glob(f"{trace_dir}/**/*.xplane.pb", recursive=True)
    data = ProfileData.from_file(path)

    total = collections.Counter()
    count = collections.Counter()
    threads = collections.defaultdict(set)
    busy = collections.Counter()  # per thread: the time covered by its outermost events
    for plane in data.planes:
        if not plane.name.startswith("/host"):
            continue
        for line in plane.lines:
            end = 0
            for ev in sorted(line.events, key=lambda e: e.start_ns):
                if ev.name.startswith("$"):  # a Python frame
                    continue
                total[ev.name] += ev.duration_ns
                count[ev.name] += 1
                threads[ev.name].add(line.name)
                stop = ev.start_ns + ev.duration_ns
                if stop > end:
                    busy[line.name] += stop - max(ev.start_ns, end)
                    end = stop
    events = [
        {
            "name": name,
            "total_ms": ns / 1e6,
            "count": count[name],
            "threads": len(threads[name]),
        }
        for name, ns in total.most_common(args.top)
    ]
    result = {
        **provenance.provenance(),
        "preset": args.preset,
        "num_seeds": args.num_seeds,
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "compile_s": compile_s,
        "events": events,
        "thread_busy_ms": {k: v / 1e6 for k, v in busy.most_common(40)},
    }
    print(f"compile {compile_s:.2f} s")
    for e in events:
        name = e["name"][:100]
        print(f"{e['total_ms']:10.1f} ms {e['count']:6d} x {e['threads']:3d} thr  {name}")
    for k, v in busy.most_common(20):
        print(f"busy {v / 1e6:10.1f} ms  {k}")
    out = args.out or os.path.join(
        os.path.dirname(__file__),
        "results",
        f"profile_compile_{args.preset}_{provenance.device_slug()}.json",
    )
    provenance.write_result(out, result)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
