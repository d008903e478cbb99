"""Env throughput: the full jitted, vmapped env step against raw MJX physics and the sensor alone.

    python experiments/bench_env.py                       # all sections, default sizes
    python experiments/bench_env.py --num-envs 1024 4096  # fewer sizes (CPU smoke run)

Sections (each timed as a jitted lax.scan of `--steps` steps, median of `--reps` runs after a
compile-and-warm-up run):
  full:     AutoReset(env).step vmapped: substeps x (controller + mjx.step + collision), sensor,
            reward, termination, auto-reset (fresh start/goal, second depth render).
  full_no_final_obs: the same with AutoReset(env, final_obs=False): one render per step.
  physics:  the same model's raw `mjx.step`, vmapped, `substeps` per env step, constant ctrl.
  rigid:    the reference path against the default: the full step with `physics="mjx"`
            (full_mjx), the raw rigid-body step (physics_rigid, like `physics`), the env
            state's bytes per env, the chip's measured copy bandwidth (a jitted elementwise pass
            over a 2 GiB array) and the bound it puts on env steps/s (state read and written once
            per step), with the full step's ratio to each.
  sensor:   our analytic 9x12 depth caster alone; and `mjx.ray` (108 rays) for reference.
  observe:  the observation alone (`Env.observe_batch`: images, culled or not, with their
            fallback) per `OBSERVE_CASES` case (paper 9x12, random 32x32 and 64x64, forest
            64x64), full and culled, XLA's programs and the fused kernel
            (`EnvConfig.sensor_kernel`): images/s, the kernel's ratio to XLA, the largest
            difference of their images at the same poses, the fraction of overflowing images.
  scaling:  the full step at a fixed N with 10 / 50 / 200 obstacles and 9x12 / 32x32 / 64x64 images.
  cameras:  the full step (terminal observation kept) per camera case (`CAMERAS`): the paper
            map at 9x12 through `vmap(AutoReset.step)` (every env's terminal observation
            rendered) and `step_batch` (only the ended envs'), and random (40 obstacle slots)
            and forest worlds at 9x12 / 32x32 / 64x64, full caster against the culled one
            (`EnvConfig.sensor_culling`); each with the fraction of envs ending per step and a
            roofline: XLA's flops and bytes per env step (`step_cost`), what the measured rate
            implies of them per second, and its fraction of the card's datasheet memory bandwidth
            and FP32 peak (`device_peaks`) and of the measured copy bandwidth.
  culling:  no timing: per world family, 32x32 and 64x64, 1x4 to 1x64 and 2x16 tiles
            (`CULLING_TILES`, as `tile_grid` fits them), the primitives that reach
            into each tile's frustum (`sensor.candidate_counts`) at `--culling-poses` poses
            anywhere over the arena (any yaw, level), and the fraction of images that overflow
            at 1-6 candidates: what `culling_tiles` and `culling_candidates` are chosen from.
  worlds:   the full step (final_obs=True, and False: worlds_no_final_obs) of a world per env
            against the fixed paper world: the "random" family with the paper's counts (19 boxes,
            14 pillars) and the default "random" family, each with its ratio to "paper"; and at
            --scaling-envs N, per-env random worlds of 10 / 25 / 50 / 100 / 200 obstacles
            (world_obstacles) with a linear fit of ns per env-step on the mean valid count.
Writes experiments/results/bench_env_<device>.json (or --out) with provenance inside.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
from unittest import mock

import jax
import jax.numpy as jp
import numpy as np
from common import (
    bench_full,
    bench_sensor,
    device_peaks,
    provenance,
    result_path,
    step_cost,
    timeit,
    write_result,
)
from mujoco import mjx

import uav_rl
from uav_rl import rigid_body, scene, sensor, worlds
from uav_rl.layout import DEFAULT_LAYOUT, Box, Pillar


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


def fixed_counts(boxes: int, pillars: int, **sizes) -> worlds.WorldConfig:
    """The "random" family with exactly `boxes` boxes and `pillars` pillars drawn per world
    (those within `clearance_m` of start or goal still drop)."""
    return worlds.FAMILIES["random"].replace(
        num_boxes=(boxes, boxes), num_pillars=(pillars, pillars), **sizes
    )


# the worlds section: per-env world families against the fixed paper world ...
WORLDS = {
    "random_paper_counts": fixed_counts(19, 14),  # the paper world has 19 boxes, 14 pillars
    "random": worlds.FAMILIES["random"],
}
# ... and per-env random worlds of these many obstacles (half boxes, half pillars), small
# enough that 200 fit the arena
SWEEP_OBSTACLES = (10, 25, 50, 100, 200)
SWEEP_SIZES = {"box_half_m": (0.2, 0.6), "pillar_radius_m": (0.15, 0.4)}


CULL = {"sensor_culling": True}  # the defaults: tiles (1, 16), 4 candidates of each kind
KERNEL = {"sensor_kernel": "pallas"}
CAMERAS = [  # (label, world family, rows, cols, env overrides, batch step*, roofline)
    # *False: vmap(AutoReset.step); True: step_batch; an int k: step_batch, chunks of N/k
    ("paper_vmap", "paper", 9, 12, {}, False, False),
    ("paper", "paper", 9, 12, {}, True, True),
    ("paper_culled", "paper", 9, 12, CULL, True, False),
    ("paper_chunk64", "paper", 9, 12, {}, 64, False),  # terminal obs chunk N/64
    ("random", "random", 9, 12, {}, True, True),
    ("random_culled", "random", 9, 12, CULL, True, True),
    ("random", "random", 32, 32, {}, True, True),
    ("random_culled", "random", 32, 32, CULL, True, True),
    ("random", "random", 64, 64, {}, True, True),
    ("random_culled", "random", 64, 64, CULL, True, True),
    ("random_culled_m3", "random", 32, 32, {**CULL, "culling_candidates": 3}, True, False),
    ("random_culled_m3", "random", 64, 64, {**CULL, "culling_candidates": 3}, True, False),
    ("random_culled_chunk64", "random", 64, 64, CULL, 64, False),
    ("random_culled_t8", "random", 64, 64, {**CULL, "culling_tiles": (1, 8)}, True, False),
    ("forest", "forest", 64, 64, {}, True, False),
    ("forest_culled", "forest", 64, 64, CULL, True, True),
    # the culled tiles cast in the broadcast form (all candidates against all rays at once)
    # instead of one candidate at a time (`sensor.PER_PRIMITIVE_MIN_TESTS`), the full fallback too
    ("random_culled_bcast", "random", 32, 32, CULL, True, False),
    ("random_culled_bcast", "random", 64, 64, CULL, True, False),
    ("forest_culled_bcast", "forest", 64, 64, CULL, True, False),
    # every image cast by the fused kernel (`EnvConfig.sensor_kernel`, `uav_rl/sensor_kernel.py`)
    ("paper_kernel", "paper", 9, 12, KERNEL, True, False),
    ("random_kernel", "random", 9, 12, KERNEL, True, False),
    ("random_kernel", "random", 32, 32, KERNEL, True, False),
    ("random_culled_kernel", "random", 32, 32, {**CULL, **KERNEL}, True, False),
    ("random_kernel", "random", 64, 64, KERNEL, True, False),
    ("random_culled_kernel", "random", 64, 64, {**CULL, **KERNEL}, True, False),
    ("forest_kernel", "forest", 64, 64, KERNEL, True, False),
    ("forest_culled_kernel", "forest", 64, 64, {**CULL, **KERNEL}, True, False),
]
# the observe section: (family, rows, cols), each observed by the full and the culled caster,
# with XLA's programs and with the fused kernel
OBSERVE_CASES = [("paper", 9, 12), ("random", 32, 32), ("random", 64, 64), ("forest", 64, 64)]


def observe_rows(n: int, steps: int, reps: int) -> list[dict]:
    """The observation alone (`Env.observe_batch`: the depth images, culled or not, with the
    fallback of the overflowing images, and the heading and distance) at `n` envs' start poses
    shifted every step, per `OBSERVE_CASES` case, full and culled, XLA and the fused kernel:
    images/s, the kernel's images against XLA's at the same poses (max abs difference, m)
    and the fraction of images that overflow their tiles' candidates."""
    rows = []
    for family, h, w in OBSERVE_CASES:
        world = None if family == "paper" else worlds.FAMILIES[family]
        for culled in (False, True):
            depth = {}
            for kernel in (False, True):
                env = uav_rl.make_env(
                    world=world,
                    image_rows=h,
                    image_cols=w,
                    sensor_culling=culled,
                    sensor_kernel="pallas" if kernel else "xla",
                )
                states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), n))
                qpos, info = states.data.qpos, states.info

                @jax.jit
                def run(qpos, info, env=env):
                    def body(c, i):  # poses shifted each step: nothing hoisted out of the loop
                        obs = env.observe_batch(qpos.at[:, 0].add(0.01 * i), info)
                        return c + obs["depth"].sum(), None

                    return jax.lax.scan(body, 0.0, jp.arange(steps))[0]

                t0 = time.perf_counter()
                jax.block_until_ready(run(qpos, info))
                compile_s = time.perf_counter() - t0
                rate = n * steps / timeit(run, qpos, info, reps=reps)
                observe = jax.jit(env.observe_batch)
                depth[kernel] = np.asarray(observe(qpos, info)["depth"]) * env.config.max_range_m
                row = {
                    "section": "observe",
                    "num_envs": n,
                    "world": family,
                    "image": f"{h}x{w}",
                    "culled": culled,
                    "kernel": kernel,
                    "images_per_s": rate,
                    "compile_s": compile_s,
                }
                if culled and not kernel:  # the same flags for both casts (tested)
                    pos = jax.vmap(env._pose)(qpos)
                    overflow = jax.jit(
                        jax.vmap(
                            lambda p, r, i, env=env: sensor.depth_image_culled(
                                env.worlds.geometry(i["world"]),
                                env.camera,
                                p,
                                r,
                                env.config.culling_tiles,
                                env.config.culling_candidates,
                            )[1]
                        )
                    )(*pos, info)
                    overflow_fraction = float(np.mean(overflow))
                if culled:
                    row["overflow_fraction"] = overflow_fraction
                if kernel:
                    row["max_abs_diff_m"] = float(np.max(np.abs(depth[True] - depth[False])))
                    row["over_xla"] = rate / rows[-1]["images_per_s"]
                rows.append(row)
    return rows


SENSOR_OVERRIDES = {  # label -> `uav_rl.sensor` module constants set while the case is built
    label: {"PER_PRIMITIVE_MIN_TESTS": 1 << 40}
    for label in ("random_culled_bcast", "forest_culled_bcast")
}


def selected_cameras(cases=None):
    """The entries of `CAMERAS` named in `cases` ("LABEL:RxC"), all without `cases`."""
    return [c for c in CAMERAS if not cases or f"{c[0]}:{c[2]}x{c[3]}" in cases]


def isolated_camera_rows(
    n, steps, reps, cases=None, roofline=True, timeout_s=120.0, result=None, compile_only=False
):
    """`camera_rows`, each case in a child process of this script under `timeout_s` (a case
    whose compile or run never ends, or that takes the process down, is a row with its error,
    and the next case starts on a clean device). The children's "roofline" entry (the copy
    bandwidth each measured, the datasheet peaks) goes into `result`, the last one's."""
    for label, _, rows, cols, *_ in selected_cameras(cases):
        case = f"{label}:{rows}x{cols}"
        head = {"section": "cameras", "num_envs": n, "case": label, "image": f"{rows}x{cols}"}
        with tempfile.TemporaryDirectory() as tmp:
            out = os.path.join(tmp, "case.json")
            cmd = [sys.executable, __file__, "--sections", "cameras", "--num-envs", str(n)]
            cmd += ["--steps", str(steps), "--reps", str(reps), "--cases", case, "--out", out]
            cmd += [] if roofline else ["--no-roofline"]
            cmd += ["--compile-only"] if compile_only else []
            try:
                proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
            except subprocess.TimeoutExpired:
                yield {**head, "error": f"timeout: no result in {timeout_s:.0f} s"}
                continue
            if proc.returncode or not os.path.exists(out):
                tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
                yield {**head, "error": f"exit {proc.returncode}: {tail[0][:300]}"}
                continue
            with open(out) as f:
                child = json.load(f)
            if result is not None and "roofline" in child:
                result["roofline"] = child["roofline"]
            yield from child["rows"]


def sensor_overrides(label):
    """`SENSOR_OVERRIDES[label]` set on `uav_rl.sensor` (traced into what is compiled inside)
    for the `with` block, restored after."""
    over = SENSOR_OVERRIDES.get(label)
    return mock.patch.multiple(sensor, **over) if over else contextlib.nullcontext()


def camera_rows(n, steps, reps, peaks, copy_bw, cases=None, roofline=True, compile_only=False):
    """The cameras section's rows at N (see the module docstring); only `cases` ("LABEL:RxC")
    where given; no cost analysis without `roofline`; with `compile_only`, each case's programs
    compiled (into JAX's persistent cache where one is set) and not run: rows of compile_s."""
    for label, family, rows, cols, over, batch, roof in selected_cameras(cases):
        roof = roof and roofline and not compile_only
        env = uav_rl.make_env(world=family, image_rows=rows, image_cols=cols, **over)
        row = {"section": "cameras", "num_envs": n, "case": label, "world": family}
        row["image"] = f"{rows}x{cols}"
        if label in SENSOR_OVERRIDES:
            row["sensor_overrides"] = SENSOR_OVERRIDES[label]
        chunk = -(-n // batch) if batch is not True and batch else None
        with sensor_overrides(label):
            try:
                got = bench_full(
                    env,
                    n,
                    steps,
                    reps,
                    batch=bool(batch),
                    ended=True,
                    chunk=chunk,
                    memory=row,
                    compile_only=compile_only,
                )
            except Exception as e:  # e.g. out of memory: the row says so, the others still run
                yield {**row, "error": f"{type(e).__name__}: {str(e).splitlines()[0][:300]}"}
                continue
            cost = step_cost(env, n) if roof else None
        if compile_only:
            yield {**row, "compile_s": got}
            continue
        rate, mean_end, max_end, compile_s = got
        row.update(
            env_steps_per_s=rate, ended_mean=mean_end, ended_max=max_end, compile_s=compile_s
        )
        if cost is not None:
            row.update(flops_per_env_step=cost["flops"], bytes_per_env_step=cost["bytes"])
            row["achieved_bytes_per_s"] = cost["bytes"] * rate
            row["achieved_flops_per_s"] = cost["flops"] * rate
            row["of_copy_bandwidth"] = row["achieved_bytes_per_s"] / copy_bw
            if peaks:
                row["of_peak_bandwidth"] = row["achieved_bytes_per_s"] / peaks[0]
                row["of_peak_fp32"] = row["achieved_flops_per_s"] / peaks[1]
        yield row


CULLING_IMAGES = (32, 64)  # square images the culling section counts at
CULLING_TILES = ((1, 4), (1, 16), (1, 32), (1, 64), (2, 16))


def culling_rows(poses: int, seed: int = 0):
    """The culling section's rows (see the module docstring)."""
    for family in ("random", "forest", "city", "paper"):
        # the worlds and poses, the same for every image size (they do not depend on it)
        env = uav_rl.make_env(world=family)
        k_world, k_xy, k_yaw = jax.random.split(jax.random.PRNGKey(seed), 3)
        world = jax.vmap(env.worlds.sample)(jax.random.split(k_world, poses))
        half = env.config.world.arena_half_extent_m - 2.0
        xy = jax.random.uniform(k_xy, (poses, 2), minval=-half, maxval=half)
        yaw = jax.random.uniform(k_yaw, (poses,), minval=-jp.pi, maxval=jp.pi)
        pos = jp.concatenate([xy, jp.full((poses, 1), env.config.flight_altitude_m)], -1)
        zero = jp.zeros_like(yaw)
        quat = jp.stack([jp.cos(yaw / 2), zero, zero, jp.sin(yaw / 2)], -1)
        for size in CULLING_IMAGES:
            env = uav_rl.make_env(world=family, image_rows=size, image_cols=size)
            for tiles in dict.fromkeys(sensor.tile_grid(size, size, t) for t in CULLING_TILES):

                def counts(w, p, q, tiles=tiles, env=env):
                    geom = env.worlds.geometry(w)
                    return sensor.candidate_counts(geom, env.camera, p, q, tiles)

                boxes, caps = (np.asarray(x) for x in jax.jit(jax.vmap(counts))(world, pos, quat))
                worst = np.maximum(boxes, caps).max(-1)  # (poses,) the fullest tile of each image
                yield {
                    "section": "culling",
                    "world": family,
                    "image": f"{size}x{size}",
                    "tiles": list(tiles),
                    "poses": poses,
                    "mean_boxes_per_tile": float(boxes.mean()),
                    "mean_capsules_per_tile": float(caps.mean()),
                    "overflow_fraction_by_candidates": {
                        str(m): float(np.mean(worst > m)) for m in range(1, 7)
                    },
                }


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


def bench_rigid_physics(env, n, steps, reps):
    """Raw rigid-body substeps per second (`rigid_body.Rigid.step`), as `bench_physics`."""
    rigid = rigid_body.Rigid.from_model(env.mj_model)
    data = jax.vmap(lambda k: env.reset(k).data)(jax.random.split(jax.random.PRNGKey(0), n))
    ctrl = jp.full((n, env.mj_model.nu), 3.62)

    @jax.jit
    def run(qpos, qvel):
        def body(c, _):
            return jax.vmap(rigid.step)(*c, ctrl), None

        return jax.lax.scan(body, (qpos, qvel), None, length=steps * env.config.substeps)[0]

    t = timeit(run, data.qpos, data.qvel, reps=reps)
    return n * steps * env.config.substeps / t


def state_bytes_per_env(env) -> int:
    """Bytes of one env's `AutoReset` state (what a step reads and writes)."""
    state = jax.eval_shape(uav_rl.AutoReset(env).reset, jax.random.PRNGKey(0))
    return int(sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(state)))


def copy_bandwidth(reps) -> float:
    """Bytes/s of a jitted elementwise pass over 2 GiB (read once, written once)."""
    x = jp.ones((2**29,), jp.float32)
    f = jax.jit(lambda x: x * 1.0000001)
    return 2 * x.size * 4 / timeit(f, x, reps=reps)


def bench_mjx_ray(env, n, steps, reps):
    """The same image through `mjx.ray` (unit directions, converted to z-depth)."""
    m = env.mjx_model
    data = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), n)).data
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


def world_rows(env, world_envs, fixed, n, steps, reps):
    """The worlds section's rows at N: the fixed paper world (`env`, its rates `fixed` by
    final_obs, measured by the caller) and each per-env world family, with the ratio to it."""
    for label, e in {"paper": env, **world_envs}.items():
        for final_obs in (True, False):
            if e is env:
                rate, valid = fixed[final_obs], env.config.world.layout.num_obstacles
            else:
                rate, valid = bench_full(e, n, steps, reps, final_obs, with_obstacles=True)
            yield {
                "section": "worlds" if final_obs else "worlds_no_final_obs",
                "num_envs": n,
                "world": label,
                "num_obstacles": valid,
                "env_steps_per_s": rate,
                "over_fixed": rate / fixed[final_obs],
            }


def obstacle_sweep_rows(n, steps, reps):
    """The full step at N of per-env random worlds with `SWEEP_OBSTACLES` obstacles drawn."""
    for k in SWEEP_OBSTACLES:
        e = uav_rl.make_env(world=fixed_counts(k // 2, k - k // 2, **SWEEP_SIZES))
        rate, valid = bench_full(e, n, steps, reps, with_obstacles=True)
        yield {
            "section": "world_obstacles",
            "num_envs": n,
            "drawn_obstacles": k,
            "num_obstacles": valid,
            "env_steps_per_s": rate,
            "batch_step_ms": 1e3 * n / rate,  # one vmapped step of all N envs
            "ns_per_env_step": 1e9 / rate,
        }


def linear_fit(x, y):
    """Least-squares y = slope * x + intercept, with its R^2."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    slope, intercept = np.polyfit(x, y, 1)
    residual = y - (slope * x + intercept)
    r2 = 1.0 - np.sum(residual**2) / np.sum((y - y.mean()) ** 2)
    return {
        "slope_ns_per_obstacle": float(slope),
        "intercept_ns": float(intercept),
        "r2": float(r2),
    }


def _summary_columns(r, key):
    """The `what` and `note` columns of the printed table for one row."""
    if r["section"] == "cameras":
        note = f"ends {r['ended_mean']:.4f} (max {r['ended_max']:.4f}) of envs per step"
        note += f", compiled in {r['compile_s']:.1f} s"
        if "of_peak_bandwidth" in r:
            note += (
                f"; {r['bytes_per_env_step']:,.0f} B, {r['flops_per_env_step']:,.0f} FLOP per "
                f"env step: {r['of_peak_bandwidth']:.1%} of peak bandwidth, "
                f"{r['of_peak_fp32']:.1%} of FP32 peak"
            )
        return f"{r['case']} {r['image']}", note
    if r["section"] == "observe":
        what = f"{r['world']} {r['image']} {'culled' if r['culled'] else 'full'}"
        what += " kernel" if r["kernel"] else " xla"
        note = f"compiled in {r['compile_s']:.1f} s"
        if r["kernel"]:
            note += f"; {r['over_xla']:.2f}x xla, max diff {r['max_abs_diff_m']:.1e} m"
        if r["culled"]:
            note += f"; overflow {r['overflow_fraction']:.4f}"
        return what, note
    obstacles = f"{r['num_obstacles']:.4g} obstacles" if "num_obstacles" in r else key
    if "world" in r:
        return f"{r['world']} ({obstacles})", f"{r['over_fixed']:.2f} x fixed"
    if "drawn_obstacles" in r:
        return f"{obstacles} of {r['drawn_obstacles']}", f"{r['ns_per_env_step']:,.0f} ns/env-step"
    return r.get("image") or obstacles, ""


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--num-envs", type=int, nargs="+", default=[1024, 4096, 16384, 65536])
    p.add_argument("--scaling-envs", type=int, default=16384, help="N for the scaling section")
    p.add_argument("--steps", type=int, default=20, help="env steps per timed scan")
    p.add_argument("--reps", type=int, default=5)
    p.add_argument(
        "--sections", nargs="+", default=["full", "physics", "sensor", "scaling", "worlds"]
    )
    p.add_argument("--cases", nargs="+", default=None, help="cameras: only these LABEL:RxC")
    p.add_argument("--no-roofline", action="store_true", help="cameras: no cost analysis")
    p.add_argument(
        "--case-timeout",
        type=float,
        default=None,
        help="cameras: each case in a child process, given up after this many seconds",
    )
    p.add_argument(
        "--compile-only",
        action="store_true",
        help="cameras: compile each case's programs (into JAX_COMPILATION_CACHE_DIR), no timing",
    )
    p.add_argument("--culling-poses", type=int, default=4096, help="culling: poses per family")
    p.add_argument("--out", default=None)
    args = p.parse_args()
    isolate = "cameras" in args.sections and args.case_timeout
    if isolate:  # the children need the device's memory: this process takes none up front
        os.environ["XLA_PYTHON_CLIENT_PREALLOCATE"] = "false"

    env = uav_rl.make_env()
    prov = provenance()
    print(
        f"device: {prov['device']}  jax {prov['versions'].get('jax')}  "
        f"mujoco-mjx {prov['versions'].get('mujoco-mjx')}",
        flush=True,
    )
    result = {
        **prov,
        "substeps": env.config.substeps,
        "substep_unroll": env.config.substep_unroll,
        "steps_per_scan": args.steps,
        "num_obstacles": env.config.world.layout.num_obstacles,
        "primitives": env.geometry.num_primitives,
        "rows": [],
    }

    out = result_path("bench_env", args.out)

    def record(**row):  # written after every row: a run cut short keeps what it measured
        result["rows"].append(row)
        print(json.dumps(row), flush=True)
        write_result(out, result)

    world_envs = {}
    if "worlds" in args.sections:
        world_envs = {label: uav_rl.make_env(world=c) for label, c in WORLDS.items()}
        result["world_families"] = {
            label: dataclasses.asdict(e.config.world) for label, e in world_envs.items()
        }
        result["world_sweep_sizes"] = SWEEP_SIZES
    if "cameras" in args.sections and not isolate:
        peaks = device_peaks(prov["device"])
        copy_bw = copy_bandwidth(args.reps)
        result["roofline"] = {
            "datasheet_bytes_per_s": peaks[0] if peaks else None,
            "datasheet_fp32_flops_per_s": peaks[1] if peaks else None,
            "copy_bandwidth_bytes_per_s": copy_bw,
        }
    if "culling" in args.sections:
        for row in culling_rows(args.culling_poses):
            record(**row)
    for n in args.num_envs:
        if isolate:
            rows = isolated_camera_rows(
                n,
                args.steps,
                args.reps,
                args.cases,
                not args.no_roofline,
                args.case_timeout,
                result,
                args.compile_only,
            )
            for row in rows:
                record(**row)
        elif "cameras" in args.sections:
            rows = camera_rows(
                n,
                args.steps,
                args.reps,
                peaks,
                copy_bw,
                args.cases,
                not args.no_roofline,
                args.compile_only,
            )
            for row in rows:
                record(**row)
        if "full" in args.sections or "worlds" in args.sections:
            # the fixed world's full step, final_obs True / False: the full rows and the worlds
            # section's baseline (one compile each)
            fixed = {fo: bench_full(env, n, args.steps, args.reps, fo) for fo in (True, False)}
        if "full" in args.sections:
            record(section="full", num_envs=n, env_steps_per_s=fixed[True])
            record(section="full_no_final_obs", num_envs=n, env_steps_per_s=fixed[False])
        if "physics" in args.sections:
            sub = bench_physics(env, n, args.steps, args.reps)
            record(
                section="physics",
                num_envs=n,
                physics_steps_per_s=sub,
                physics_env_steps_per_s=sub / env.config.substeps,
            )
        if "observe" in args.sections:
            for row in observe_rows(n, args.steps, args.reps):
                record(**row)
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
        if "worlds" in args.sections:
            for row in world_rows(env, world_envs, fixed, n, args.steps, args.reps):
                record(**row)
        if "rigid" in args.sections:
            mjx_env = uav_rl.make_env(physics="mjx")
            record(
                section="full_mjx",
                num_envs=n,
                env_steps_per_s=bench_full(mjx_env, n, args.steps, args.reps),
            )
            sub = bench_rigid_physics(env, n, args.steps, args.reps)
            record(
                section="physics_rigid",
                num_envs=n,
                physics_steps_per_s=sub,
                physics_env_steps_per_s=sub / env.config.substeps,
            )
    if "scaling" in args.sections:
        n = args.scaling_envs
        for k in (10, 50, 200):
            e = uav_rl.make_env(world=worlds.of_layout(random_layout(k)))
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
    if "worlds" in args.sections:
        for row in obstacle_sweep_rows(args.scaling_envs, args.steps, args.reps):
            record(**row)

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
    ratios = {}
    for r in result["rows"]:
        if r["section"].startswith("worlds") and r["world"] != "paper":
            name = r["world"] + r["section"][len("worlds") :]  # e.g. random_no_final_obs
            ratios.setdefault(name, {})[str(r["num_envs"])] = r["over_fixed"]
    result["world_over_fixed_ratio"] = ratios
    sweep = [r for r in result["rows"] if r["section"] == "world_obstacles"]
    if len(sweep) >= 2:
        result["world_obstacles_fit"] = {
            "num_envs": sweep[0]["num_envs"],
            "x": "mean valid obstacles",
            "y": "ns per env-step",
            **linear_fit(
                [r["num_obstacles"] for r in sweep], [r["ns_per_env_step"] for r in sweep]
            ),
        }
    if full:
        best = max(full, key=full.get)
        result["best"] = {"num_envs": best, "env_steps_per_s": full[best]}
    if "rigid" in args.sections:
        by = lambda sec, key: {r["num_envs"]: r[key] for r in result["rows"] if r["section"] == sec}
        ref, rigid = (
            by("full_mjx", "env_steps_per_s"),
            by("physics_rigid", "physics_env_steps_per_s"),
        )
        bw, nbytes = copy_bandwidth(args.reps), state_bytes_per_env(env)
        bound = bw / (2 * nbytes)
        result["memory_bound"] = {
            "copy_bandwidth_bytes_per_s": bw,
            "state_bytes_per_env": nbytes,
            "env_steps_per_s_bound": bound,
            "note": "the env state read and written once per step at the measured copy rate",
        }
        result["full_over_mjx_full"] = {str(n): full[n] / ref[n] for n in full if n in ref}
        result["full_over_raw_mjx_physics"] = {str(n): full[n] / phys[n] for n in full if n in phys}
        result["full_over_raw_rigid_physics"] = {
            str(n): full[n] / rigid[n] for n in full if n in rigid
        }
        result["full_over_memory_bound"] = {str(n): full[n] / bound for n in full}
        for key in ("full_over_mjx_full", "full_over_raw_mjx_physics", "full_over_memory_bound"):
            print(key, {k: round(v, 3) for k, v in result[key].items()})
        print(f"memory bound: {bound:,.0f} env steps/s ({nbytes} B/env, {bw / 1e12:.2f} TB/s)")

    write_result(out, result)
    print(f"\nwrote {out}")
    print(f"{'section':<20}{'N':>8}  {'what':<40}{'per s':>14}  note")
    for r in result["rows"]:
        if r["section"] == "culling":
            over = " ".join(f"{v:.3f}" for v in r["overflow_fraction_by_candidates"].values())
            print(
                f"culling {r['world']:<7} {r['image']} tiles {r['tiles']}: candidates per tile "
                f"{r['mean_boxes_per_tile']:.2f} boxes, {r['mean_capsules_per_tile']:.2f} "
                f"capsules; images overflowing at 1-6: {over}"
            )
            continue
        if "error" in r:
            print(f"{r['section']:<20}{r['num_envs']:>8}  {r['case']} {r['image']}: {r['error']}")
            continue
        key = next((k for k in r if k.endswith("_per_s")), None)
        if key is None:  # --compile-only
            print(
                f"{r['section']:<20}{r['num_envs']:>8}  {r['case']} {r['image']}: compiled in "
                f"{r['compile_s']:.1f} s"
            )
            continue
        what, note = _summary_columns(r, key)
        print(f"{r['section']:<20}{r['num_envs']:>8}  {what:<40}{r[key]:>14,.0f}  {note}".rstrip())
    for key in ("full_over_physics_time_ratio", "full_no_final_obs_over_physics_time_ratio"):
        print(key, {k: round(v, 2) for k, v in result[key].items()})
    for name, by_n in ratios.items():
        print(f"world_over_fixed_ratio {name}", {k: round(v, 2) for k, v in by_n.items()})
    if "world_obstacles_fit" in result:
        f = result["world_obstacles_fit"]
        print(
            f"world_obstacles_fit at N={f['num_envs']}: {f['slope_ns_per_obstacle']:.3g} ns per "
            f"obstacle, intercept {f['intercept_ns']:.4g} ns, R^2 {f['r2']:.4f}"
        )


if __name__ == "__main__":
    main()
