"""Compile time against run time for `TrainConfig.substep_unroll`, the rigid-body substeps fused
per loop iteration of a control step.

    python experiments/bench_substeps.py --unroll 1 2 5 10

For each value: the CLI's compiled step (`runner._seed_fns`) of the fast preset (1 seed) and of
the paper preset (5 seeds), each compiled from the state's shapes (seconds), then run for
`--iterations` iterations after one warm-up (seconds per iteration). Writes
experiments/results/bench_substeps_<device>.json (or --out) with provenance inside.
"""

from __future__ import annotations

import argparse
import json
import os
import time


def measure(preset_name: str, num_seeds: int, iterations: int, unroll: int) -> dict:
    import jax

    import uav_rl
    from uav_rl.ppo import runner
    from uav_rl.ppo.config import preset

    config = preset(preset_name).replace(
        num_seeds=num_seeds, stop_patience=0, substep_unroll=unroll
    )
    trainer = runner.make_trainer(config, uav_rl.make_env())
    init, step = runner._seed_fns(trainer, num_seeds)
    keys = runner._seed_keys(config)
    t = time.perf_counter()
    compiled = step.lower(jax.eval_shape(init, keys)).compile()
    compile_s = time.perf_counter() - t
    ts = init(keys)
    ts, m, _ = compiled(ts)
    jax.block_until_ready(m)
    t = time.perf_counter()
    for _ in range(iterations):
        ts, m, _ = compiled(ts)
    jax.block_until_ready(m)
    return {
        "preset": preset_name,
        "num_seeds": num_seeds,
        "compile_s": compile_s,
        "s_per_iteration": (time.perf_counter() - t) / iterations,
    }


def main():
    from uav_rl import provenance
    from uav_rl.ppo.config import preset

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--unroll", type=int, nargs="+", default=[1, 2, 5, 10])
    p.add_argument("--iterations", type=int, default=5)
    p.add_argument("--out", default=None)
    args = p.parse_args()
    out = args.out or os.path.join(
        os.path.dirname(__file__), "results", f"bench_substeps_{provenance.device_slug()}.json"
    )
    defaults = {name: preset(name).substep_unroll for name in ("fast", "paper")}
    result = {**provenance.provenance(), "presets_substep_unroll": defaults, "runs": []}
    for u in args.unroll:
        for preset_name, seeds in (("fast", 1), ("paper", 5)):
            rec = {"substep_unroll": u, **measure(preset_name, seeds, args.iterations, u)}
            result["runs"].append(rec)
            print(json.dumps(rec), flush=True)
            provenance.write_result(out, result)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
