"""Env throughput: the full jitted, vmapped env step against raw MJX physics and the sensor alone.

    python experiments/bench_env.py                       # all sections, default sizes
    python experiments/bench_env.py --num-envs 1024 4096  # fewer sizes (CPU smoke run)

Sections (each timed as a jitted lax.scan of `--steps` steps, median of `--reps` runs after a
compile-and-warm-up run):
  full:     AutoReset(env).step vmapped: substeps x (controller + mjx.step + collision), sensor,
            reward, termination, auto-reset (fresh start/goal, second depth render).
  full_no_final_obs: the same with AutoReset(env, final_obs=False): one render per step.
  physics:  the same model's raw `mjx.step`, vmapped, `substeps` per env step, constant ctrl.
  sensor:   our analytic 9x12 depth caster alone; and `mjx.ray` (108 rays) for reference.
  scaling:  the full step at a fixed N with 10 / 50 / 200 obstacles and 9x12 / 32x32 / 64x64 images.
Writes experiments/results/bench_env_<device>.json (or --out) with provenance inside.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time

import jax
import jax.numpy as jp
import numpy as np
from mujoco import mjx

import uav_rl
from uav_rl import provenance, scene, sensor
from uav_rl.layout import DEFAULT_LAYOUT, Box, Pillar


def timeit(fn, *args, reps):
    out = fn(*args)
    jax.block_until_ready(out)  # compile + warm-up
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def random_layout(n: int, seed: int = 0):
    """`n` obstacles (half boxes, half pillars) scattered over the middle of the default arena,
    clear of every start/goal rectangle (all of which lie beyond |x| or |y| = 11 m)."""
    rng = np.random.default_rng(seed)
    boxes, pillars = [], []
    for i in range(n):
        x, y = rng.uniform(-9.0, 9.0, 2)
        if i % 2:
            boxes.append(Box(x, y, *rng.uniform(0.2, 0.6, 2), 4.0, rng.uniform(-np.pi, np.pi)))
        else:
            pillars.append(Pillar(x, y, rng.uniform(0.15, 0.4), 4.0))
    return dataclasses.replace(DEFAULT_LAYOUT, boxes=tuple(boxes), pillars=tuple(pillars))


def bench_full(env, n, steps, reps, final_obs=True):
    wrapped = uav_rl.AutoReset(env, final_obs=final_obs)
    state = jax.jit(jax.vmap(wrapped.reset))(jax.random.split(jax.random.PRNGKey(0), n))

    @jax.jit
    def run(state, key):
        def body(s, k):
            a = jax.random.randint(k, (n,), 0, env.num_actions)
            return jax.vmap(wrapped.step)(s, a), None

        s, _ = jax.lax.scan(body, state, jax.random.split(key, steps))
        return s  # the whole state, so XLA cannot drop the sensor as dead code

    t = timeit(run, state, jax.random.PRNGKey(1), reps=reps)
    return n * steps / t


def bench_physics(env, n, steps, reps):
    m = env.mjx_model
    data = jax.vmap(lambda k: env.reset(k).data)(jax.random.split(jax.random.PRNGKey(0), n))
    ctrl = jp.full((n, env.mj_model.nu), 3.62)

    @jax.jit
    def run(d):
        def body(d, _):
            return jax.vmap(mjx.step, in_axes=(None, 0))(m, d.replace(ctrl=ctrl)), None

        d, _ = jax.lax.scan(body, d, None, length=steps * env.config.substeps)
        return d.qpos

    t = timeit(run, data, reps=reps)
    return n * steps * env.config.substeps / t  # physics substeps per second


def _poses(env, n):
    s = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), n))
    return s.data


def bench_sensor(env, n, steps, reps):
    data = _poses(env, n)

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


def bench_mjx_ray(env, n, steps, reps):
    """The same image through `mjx.ray` (unit directions, converted to z-depth)."""
    m = env.mjx_model
    data = _poses(env, n)
    data = jax.jit(jax.vmap(mjx.kinematics, in_axes=(None, 0)))(m, data)
    quad = env.mj_model.body(scene.QUAD_BODY).id
    rays = env.camera.rays.reshape(-1, 3)
    norm = jp.linalg.norm(rays, axis=-1)

    def image(d, qp):
        pos, rot = sensor.camera_pose(env.camera, qp[:3], qp[3:7])
        dirs = jp.sum(rot * rays[:, None, :], -1) / norm[:, None]
        dist = jax.vmap(lambda v: mjx.ray(m, d, pos, v, bodyexclude=quad)[0])(dirs)
        return jp.where(dist < 0, env.config.max_range_m, dist / norm)

    @jax.jit
    def run(data):
        def body(c, i):
            q = data.qpos.at[:, 0].add(0.01 * i)
            return c + jax.vmap(image)(data, q).sum(), None

        return jax.lax.scan(body, 0.0, jp.arange(steps))[0]

    return n * steps / timeit(run, data, reps=reps)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--num-envs", type=int, nargs="+", default=[1024, 4096, 16384, 65536])
    p.add_argument("--scaling-envs", type=int, default=16384, help="N for the scaling section")
    p.add_argument("--steps", type=int, default=20, help="env steps per timed scan")
    p.add_argument("--reps", type=int, default=5)
    p.add_argument("--sections", nargs="+", default=["full", "physics", "sensor", "scaling"])
    p.add_argument("--out", default=None)
    args = p.parse_args()

    env = uav_rl.make_env()
    prov = provenance.provenance()
    print(
        f"device: {prov['device']}  jax {prov['versions'].get('jax')}  "
        f"mujoco-mjx {prov['versions'].get('mujoco-mjx')}",
        flush=True,
    )
    result = {
        **prov,
        "substeps": env.config.substeps,
        "steps_per_scan": args.steps,
        "num_obstacles": env.config.layout.num_obstacles,
        "primitives": env.geometry.num_primitives,
        "rows": [],
    }

    def record(**row):
        result["rows"].append(row)
        print(json.dumps(row), flush=True)

    for n in args.num_envs:
        if "full" in args.sections:
            record(
                section="full",
                num_envs=n,
                env_steps_per_s=bench_full(env, n, args.steps, args.reps),
            )
            record(
                section="full_no_final_obs",
                num_envs=n,
                env_steps_per_s=bench_full(env, n, args.steps, args.reps, final_obs=False),
            )
        if "physics" in args.sections:
            sub = bench_physics(env, n, args.steps, args.reps)
            record(
                section="physics",
                num_envs=n,
                physics_steps_per_s=sub,
                physics_env_steps_per_s=sub / env.config.substeps,
            )
        if "sensor" in args.sections:
            record(
                section="sensor",
                num_envs=n,
                sensor_images_per_s=bench_sensor(env, n, args.steps, args.reps),
            )
            if n <= 16384:
                record(
                    section="sensor_mjx_ray",
                    num_envs=n,
                    mjx_ray_images_per_s=bench_mjx_ray(env, n, args.steps, args.reps),
                )
    if "scaling" in args.sections:
        n = args.scaling_envs
        for k in (10, 50, 200):
            e = uav_rl.make_env(layout=random_layout(k))
            record(
                section="obstacles",
                num_envs=n,
                num_obstacles=k,
                env_steps_per_s=bench_full(e, n, args.steps, args.reps),
            )
        for rows, cols in ((9, 12), (32, 32), (64, 64)):
            e = uav_rl.make_env(image_rows=rows, image_cols=cols)
            record(
                section="image",
                num_envs=n,
                image=f"{rows}x{cols}",
                env_steps_per_s=bench_full(e, n, args.steps, args.reps),
            )

    # ratios within this run: the full env step against its own raw physics substeps
    full = {r["num_envs"]: r["env_steps_per_s"] for r in result["rows"] if r["section"] == "full"}
    phys = {
        r["num_envs"]: r["physics_env_steps_per_s"]
        for r in result["rows"]
        if r["section"] == "physics"
    }
    result["full_over_physics_time_ratio"] = {str(n): phys[n] / full[n] for n in full if n in phys}
    lean = {
        r["num_envs"]: r["env_steps_per_s"]
        for r in result["rows"]
        if r["section"] == "full_no_final_obs"
    }
    result["full_no_final_obs_over_physics_time_ratio"] = {
        str(n): phys[n] / lean[n] for n in lean if n in phys
    }
    if full:
        best = max(full, key=full.get)
        result["best"] = {"num_envs": best, "env_steps_per_s": full[best]}

    out = args.out or os.path.join(
        os.path.dirname(__file__), "results", f"bench_env_{provenance.device_slug()}.json"
    )
    os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
    with open(out + ".tmp", "w") as f:
        json.dump(result, f, indent=2)
    os.replace(out + ".tmp", out)
    print(f"\nwrote {out}")
    print(f"{'section':<16}{'N':>8}  {'what':<22}{'per s':>14}")
    for r in result["rows"]:
        key = next(k for k in r if k.endswith("_per_s"))
        what = r.get("image") or (
            f"{r['num_obstacles']} obstacles" if "num_obstacles" in r else key
        )
        print(f"{r['section']:<16}{r['num_envs']:>8}  {what:<22}{r[key]:>14,.0f}")
    for key in ("full_over_physics_time_ratio", "full_no_final_obs_over_physics_time_ratio"):
        print(key, {k: round(v, 2) for k, v in result[key].items()})


if __name__ == "__main__":
    main()
