"""Env steps/s of our env against crazyflow (JAX + MJX drone simulator), same device, same env
counts, same obstacles, a 9x12 depth image on both.

    python experiments/compare_simulators.py                         # 1k, 4k, 16k envs
    python experiments/compare_simulators.py --num-envs 16 64 --steps 5 --reps 2  # CPU smoke

Every number is one 0.1 s control step (our env's action period) of every env, timed as a jitted
`lax.scan` of --steps control steps, median of --reps runs after a compile-and-warm-up run.

ours (`uav_rl`; `common.bench_full` and `common.bench_sensor`, bench_env.py's `full` and
`sensor` rows):
  ours_full     `AutoReset(env).step` vmapped, random actions: 10 substeps x (cascaded controller
                + `mjx.step` + analytic collision), the 9x12 depth image, reward, termination and
                auto-reset (with a second render for the reset observation).
  ours_depth    our analytic 9x12 caster alone (images/s).
crazyflow (its default drone cf21B_500, `first_principles` dynamics, `state` control at
100 Hz, physics at 500 Hz, so 50 physics steps per control step), in its own scene.xml with our
19 boxes and 14 capsule pillars added (colliding, as crazyflow's scene geoms do):
  cf_physics    `Sim._step(data, n_steps=50)`: crazyflow's numeric dynamics; no MJX step
                (crazyflow's drones are MJX mocap bodies, MJX only does kinematics, contacts and
                rays).
  cf_depth      what its public `render_depth(sim, camera, resolution=(12, 9))` runs on a
                stepped sim: `sync_sim2mjx` (mocap poses into MJX, `mjx.kinematics`,
                `mjx.camlight`, `mjx.collision`) and then `_render_depth`, one `mjx.ray` per pixel
                from the drone's `fpv_cam` (crazyflow's rays: 45 deg vertical FOV, hard-coded).
  cf_step_depth cf_physics + cf_depth in one step: crazyflow's counterpart of ours_full (no
                reward, termination or reset).
Writes experiments/results/compare_simulators_<device>.json (or --out), provenance inside.

crazyflow imports casadi (93 MB wheel) for its symbolic CasADi models only; where casadi is
missing (the GPU machine: the wheel is too big to carry) a stand-in module is registered before
the import and the run says so in its JSON (`casadi_stub`). The numeric JAX path measured here
never calls casadi.
"""

from __future__ import annotations

import os

# crazyflow needs scipy's array-API mode, which must be set before scipy is first imported.
os.environ.setdefault("SCIPY_ARRAY_API", "1")

import argparse  # noqa: E402
import importlib.metadata  # noqa: E402
import pathlib  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import types  # noqa: E402
import xml.etree.ElementTree as ET  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jp  # noqa: E402
import numpy as np  # noqa: E402
from common import (  # noqa: E402
    RESULTS,
    bench_full,
    bench_sensor,
    device_slug,
    provenance,
    timeit,
    write_result,
)

import uav_rl  # noqa: E402

CF_PHYSICS_HZ = 500
CF_STATE_HZ = 100


# --------------------------------------------------------------------------- crazyflow


def import_crazyflow() -> tuple[types.ModuleType, bool]:
    """`crazyflow` and whether casadi had to be stood in for."""
    stub = False
    try:
        import casadi  # noqa: F401
    except ImportError:
        sys.modules["casadi"] = _casadi_stub()
        stub = True
    import crazyflow

    return crazyflow, stub


def _casadi_stub() -> types.ModuleType:
    """A module whose every attribute, call, operator and item is a placeholder: enough for
    crazyflow's import-time symbol definitions, useless for computing anything."""

    class Placeholder:
        def __getattr__(self, _):
            return self

        def __call__(self, *a, **k):
            return self

        def __getitem__(self, _):
            return self

        def __setitem__(self, key, value):
            pass

        def __iter__(self):
            return iter(())

    ops = ("add", "sub", "mul", "truediv", "floordiv", "mod", "pow", "matmul", "and", "or")
    for op in ops:
        for name in (f"__{op}__", f"__r{op}__"):
            setattr(Placeholder, name, lambda self, *a: self)
    for name in ("neg", "pos", "abs", "invert", "lt", "le", "gt", "ge", "eq", "ne"):
        setattr(Placeholder, f"__{name}__", lambda self, *a: self)
    Placeholder.__hash__ = object.__hash__
    module = types.ModuleType("casadi")
    module.__getattr__ = lambda name: Placeholder()
    return module


def crazyflow_scene(layout) -> str:
    """crazyflow's scene.xml with our obstacles added; returns the path of a temporary file."""
    import crazyflow

    base = os.path.join(os.path.dirname(crazyflow.__file__), "scene.xml")
    root = ET.parse(base).getroot()
    asset = root.find("asset")
    ET.SubElement(asset, "material", name="obstacle", rgba="0.65 0.55 0.45 1")
    world = root.find("worldbody")
    for i, b in enumerate(layout.boxes):
        quat = f"{np.cos(b.yaw_rad / 2)} 0 0 {np.sin(b.yaw_rad / 2)}"
        ET.SubElement(
            world,
            "geom",
            name=f"box{i}",
            type="box",
            pos=f"{b.x_m} {b.y_m} {b.height_m / 2}",
            size=f"{b.half_x_m} {b.half_y_m} {b.height_m / 2}",
            quat=quat,
            material="obstacle",
        )
    for i, p in enumerate(layout.pillars):
        half = p.height_m / 2 - p.radius_m
        ET.SubElement(
            world,
            "geom",
            name=f"pillar{i}",
            type="capsule",
            pos=f"{p.x_m} {p.y_m} {p.radius_m + half}",
            size=f"{p.radius_m} {half}",
            material="obstacle",
        )
    # Relative asset paths resolve against the file's folder: write it next to the original.
    fd, path = tempfile.mkstemp(suffix=".xml", prefix="scene_uav_rl_", dir=os.path.dirname(base))
    with os.fdopen(fd, "w") as f:
        f.write(ET.tostring(root, encoding="unicode"))
    return path


def crazyflow_sim(n: int, scene_path: str, half_extent_m: float, altitude_m: float):
    from crazyflow.control import Control
    from crazyflow.sim import Sim

    sim = Sim(
        n_worlds=n,
        n_drones=1,
        control=Control.state,
        freq=CF_PHYSICS_HZ,
        state_freq=CF_STATE_HZ,
        device=jax.default_backend(),
        xml_path=pathlib.Path(scene_path),
    )
    rng = np.random.default_rng(0)
    xy = rng.uniform(-0.8 * half_extent_m, 0.8 * half_extent_m, (n, 1, 2))
    pos = np.concatenate([xy, np.full((n, 1, 1), altitude_m)], -1).astype(np.float32)
    sim.data = sim.data.replace(states=sim.data.states.replace(pos=jp.asarray(pos)))
    # Hover at the start, facing +x: a state command of [pos, vel, acc, quat xyzw, rates].
    cmd = np.zeros((n, 1, 16), np.float32)
    cmd[..., :3] = pos
    cmd[..., 12] = 1.0
    sim.state_control(jp.asarray(cmd))
    return sim


def bench_crazyflow(sim, section: str, n: int, steps: int, reps: int) -> float:
    from crazyflow.sim.sensors.depth import _render_depth
    from crazyflow.sim.sim import sync_sim2mjx

    substeps = CF_PHYSICS_HZ // 10  # one 0.1 s control step
    camera = sim.mj_model.camera("fpv_cam:0").id
    model, step = sim.mjx_model, sim._step

    def depth(data, mjx_data):
        data, mjx_data = sync_sim2mjx(data, mjx_data, model)
        img = _render_depth(mjx_data, model, camera=camera, resolution=(12, 9))
        return data, mjx_data, img

    @jax.jit
    def run(data, mjx_data):
        def body(carry, i):
            data, mjx_data, acc = carry
            if section in ("cf_physics", "cf_step_depth"):
                data = step(data, n_steps=substeps)
            else:  # depth alone: move the drones so nothing can be hoisted out of the loop
                pos = data.states.pos.at[..., 0].add(0.01)
                data = data.replace(states=data.states.replace(pos=pos))
            if section in ("cf_depth", "cf_step_depth"):
                data, mjx_data, img = depth(data, mjx_data)
                acc = acc + img.sum()
            return (data, mjx_data, acc + data.states.pos.sum()), None

        return jax.lax.scan(body, (data, mjx_data, 0.0), jp.arange(steps))[0][2]

    return n * steps / timeit(run, sim.data, sim.mjx_data, reps=reps)


# --------------------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--num-envs", type=int, nargs="+", default=[1024, 4096, 16384])
    p.add_argument("--steps", type=int, default=20, help="control steps per timed scan")
    p.add_argument("--reps", type=int, default=5)
    p.add_argument(
        "--sections",
        nargs="+",
        default=["ours_full", "ours_depth", "cf_physics", "cf_depth", "cf_step_depth"],
    )
    p.add_argument("--out", default=None)
    p.add_argument(
        "--out-dir", default=str(RESULTS), help="where compare_simulators_<device>.json goes"
    )
    args = p.parse_args(argv)

    env = uav_rl.make_env()
    result = {**provenance(), "args": vars(args), "rows": []}
    cf_sections = [s for s in args.sections if s.startswith("cf_")]
    scene_path = None
    if cf_sections:
        try:
            _, result["casadi_stub"] = import_crazyflow()
            scene_path = crazyflow_scene(env.config.world.layout)
        except Exception as e:  # e.g. an old scipy: our rows are still measured
            result["crazyflow_error"] = f"{type(e).__name__}: {str(e)[:500]}"
            print(f"crazyflow unavailable: {result['crazyflow_error']}", flush=True)
            args.sections = [s for s in args.sections if not s.startswith("cf_")]
    for name in ("crazyflow", "scipy", "casadi", "gymnasium"):
        try:
            result["versions"][name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            pass
    name = f"compare_simulators_{device_slug()}.json"
    out = args.out or os.path.join(args.out_dir, name)
    os.makedirs(os.path.dirname(out), exist_ok=True)
    try:
        for n in args.num_envs:
            row: dict = {"num_envs": n}
            sim = None
            for section in args.sections:
                t0 = time.perf_counter()
                try:
                    if section == "ours_full":
                        rate = bench_full(env, n, args.steps, args.reps)
                    elif section == "ours_depth":
                        rate = bench_sensor(env, n, args.steps, args.reps)
                    else:
                        if sim is None:
                            sim = crazyflow_sim(
                                n,
                                scene_path,
                                env.config.half_extent_m,
                                env.config.flight_altitude_m,
                            )
                        rate = bench_crazyflow(sim, section, n, args.steps, args.reps)
                    row[section] = rate
                except Exception as e:  # e.g. out of memory at one size: keep the rest
                    row[section] = None
                    row[f"{section}_error"] = f"{type(e).__name__}: {str(e)[:300]}"
                row[f"{section}_wall_s"] = round(time.perf_counter() - t0, 1)
                print(f"N={n:>6} {section:<14} {_fmt(row[section])}", flush=True)
            result["rows"].append(row)
            write_result(out, result)
    finally:
        if scene_path:
            os.unlink(scene_path)
    print(f"\nwrote {out}\ndevice: {result['device']}")
    print(table(result))


def _fmt(v) -> str:
    if v is None:
        return "-"
    return f"{v / 1e6:.2f} M/s" if v >= 1e6 else f"{v:,.0f}/s"


def table(result: dict) -> str:
    cols = [
        c
        for c in ("ours_full", "ours_depth", "cf_physics", "cf_depth", "cf_step_depth")
        if any(c in r for r in result["rows"])
    ]
    lines = ["| N envs | " + " | ".join(cols) + " | ours_full / cf_step_depth |"]
    lines.append("|---:|" + "---:|" * (len(cols) + 1))
    for r in result["rows"]:
        ratio = (
            f"{r['ours_full'] / r['cf_step_depth']:.2f}"
            if r.get("ours_full") and r.get("cf_step_depth")
            else "-"
        )
        lines.append(
            f"| {r['num_envs']:,} | " + " | ".join(_fmt(r.get(c)) for c in cols) + f" | {ratio} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    main()
