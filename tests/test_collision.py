"""Analytic hull collisions against MuJoCo's own collision detection (contacts on)."""

import jax
import jax.numpy as jp
import mujoco
import numpy as np

from uav_rl import collision, scene


def test_matches_mujoco_contacts(env):
    m = scene.build_model(env.config, contacts=True)
    d = mujoco.MjData(m)
    hull = m.geom(scene.HULL_GEOM).id
    rng = np.random.default_rng(0)
    lay = env.config.world.layout
    # points near obstacle surfaces and the floor, where the answer is in doubt
    pts = []
    for b in lay.boxes:
        pts.append(
            np.c_[rng.normal(b.x_m, 1.2, (40, 2)) + [0, b.y_m - b.x_m], rng.uniform(0.1, 4.5, 40)]
        )
    for p in lay.pillars:
        pts.append(np.c_[rng.normal([p.x_m, p.y_m], 0.8, (40, 2)), rng.uniform(0.1, 4.5, 40)])
    pts.append(np.c_[rng.uniform(-14, 14, (200, 2)), rng.uniform(0.0, 0.6, 200)])
    pts = np.concatenate(pts)
    ours = np.asarray(
        jax.jit(jax.vmap(lambda c: collision.clearance(env.geometry, c, env.config.quad_radius_m)))(
            jp.asarray(pts, jp.float32)
        )
    )
    checked = 0
    for p, clear in zip(pts, ours, strict=True):
        if abs(clear) < 1e-4:  # touching to float32 precision: either answer is right
            continue
        d.qpos[:3], d.qpos[3:7] = p, [1, 0, 0, 0]
        mujoco.mj_forward(m, d)
        touching = any(hull in (c.geom1, c.geom2) and c.dist < 0 for c in d.contact[: d.ncon])
        assert touching == (clear < 0), (p, clear)
        checked += 1
    assert checked > 0.95 * len(pts)
    assert 0.2 < (ours < 0).mean() < 0.8  # both answers well represented
