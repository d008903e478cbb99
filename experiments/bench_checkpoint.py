"""What one checkpoint save of the CLI's train state costs: the state as one array per dtype
(`checkpoint.save` in a one-process run) against the flat {key path: array} layout of a
multi-process run, saved the same way (params and meta beside it, synchronous, into one
manager that keeps 3 steps).

    python experiments/bench_checkpoint.py                  # the fast preset, 10 saves each
    python experiments/bench_checkpoint.py --preset paper --num-seeds 5

Writes experiments/results/bench_checkpoint_<preset>_<device>.json (or --out): the state's
leaves and bytes, and per layout the seconds of each save and their median.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time

import jax

from uav_rl import provenance
from uav_rl.ppo import checkpoint, config, runner


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", choices=config.PRESETS, default="fast")
    ap.add_argument("--num-seeds", type=int, default=1)
    ap.add_argument("--saves", type=int, default=10)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()

    cfg = config.PRESET_FNS[args.preset]().replace(num_seeds=args.num_seeds)
    trainer = runner.cli_trainer(cfg)
    ts = jax.block_until_ready(jax.jit(jax.vmap(trainer.init))(runner._seed_keys(cfg)))
    flat = checkpoint._flat(ts)
    layouts = {
        "packed": lambda m, i: checkpoint.save(m, i, ts, {"iteration": i}, config=cfg),
        "flat": lambda m, i: checkpoint.save(m, i, ts, {"iteration": i}, config=cfg, packed=False),
    }
    result = {
        "preset": args.preset,
        "num_seeds": args.num_seeds,
        "state_leaves": len(flat),
        "state_bytes": int(sum(x.nbytes for x in flat.values())),
        "state_dtypes": sorted({x.dtype.name for x in flat.values()}),
    }
    for name, save in layouts.items():
        with tempfile.TemporaryDirectory() as d:
            mngr = checkpoint.manager(d)
            times = []
            for i in range(1, args.saves + 2):  # the first save sets up the manager: left out
                t = time.perf_counter()
                save(mngr, i)
                times.append(time.perf_counter() - t)
            mngr.close()
        result[name] = {"save_s": times[1:], "median_s": statistics.median(times[1:])}
        print(f"{name}: median {result[name]['median_s']:.3f} s a save", flush=True)
    result["packed_speedup"] = result["flat"]["median_s"] / result["packed"]["median_s"]
    result["provenance"] = provenance.provenance()
    out = args.out or (
        f"experiments/results/bench_checkpoint_{args.preset}_{provenance.device_slug()}.json"
    )
    provenance.write_result(out, result)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
