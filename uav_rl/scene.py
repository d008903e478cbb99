"""MJCF for the arena and the quadrotor, built in code with `mujoco.MjSpec`."""

from __future__ import annotations

import mujoco
import numpy as np

from uav_rl import quadrotor as quad
from uav_rl.config import EnvConfig

QUAD_BODY = "quad"
HULL_GEOM = "hull"  # the collision sphere of the airframe
DEPTH_CAMERA = "depth"
FLOOR_GEOM = "floor"


def build_spec(cfg: EnvConfig, contacts: bool = False) -> mujoco.MjSpec:
    """The scene as an MjSpec.

    With `contacts=False` (what the env simulates) no geom collides: collisions end an episode and
    are detected analytically (`collision.py`), so MJX never pays for contact physics. With
    `contacts=True` the hull and the obstacles collide, for checking that analysis against
    MuJoCo's own collision detection.
    """
    spec = mujoco.MjSpec()
    spec.modelname = "uav_rl_open_space"
    spec.option.timestep = cfg.physics_dt_s
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    if not contacts:
        spec.option.disableflags |= (
            mujoco.mjtDisableBit.mjDSBL_CONTACT | mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
        )
    # mjx.ray needs at least one material (mujoco-mjx 3.17 indexes mat_rgba).
    for name, rgba in (
        ("floor", (0.45, 0.5, 0.45, 1)),
        ("obstacle", (0.65, 0.55, 0.45, 1)),
        ("quad", (0.15, 0.15, 0.2, 1)),
        ("rotor", (0.8, 0.2, 0.2, 0.6)),
    ):
        spec.add_material(name=name, rgba=rgba)
    col = dict(contype=1 if contacts else 0, conaffinity=1 if contacts else 0)
    # a sampled family's obstacles are per-episode arrays (`worlds.py`), not model geoms
    lay = cfg.world.fixed_layout
    world = spec.worldbody
    world.add_light(pos=[0, 0, 20], dir=[0, 0, -1], diffuse=[0.8, 0.8, 0.8])
    size = cfg.half_extent_m + cfg.max_range_m + 5.0  # every in-range ray from the arena hits it
    world.add_geom(
        name=FLOOR_GEOM,
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[size, size, 0.1],
        material="floor",
        **col,
    )
    for i, b in enumerate(lay.boxes if lay else ()):
        world.add_geom(
            name=f"box{i}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=[b.x_m, b.y_m, b.height_m / 2],
            size=[b.half_x_m, b.half_y_m, b.height_m / 2],
            quat=[np.cos(b.yaw_rad / 2), 0, 0, np.sin(b.yaw_rad / 2)],
            material="obstacle",
            **col,
        )
    for i, p in enumerate(lay.pillars if lay else ()):
        half = p.height_m / 2 - p.radius_m  # the capsule's top cap ends at height_m
        world.add_geom(
            name=f"pillar{i}",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            pos=[p.x_m, p.y_m, p.radius_m + half],
            size=[p.radius_m, half, 0],
            material="obstacle",
            **col,
        )

    body = world.add_body(name=QUAD_BODY, pos=[0, 0, cfg.flight_altitude_m])
    body.add_freejoint(name="root")
    body.explicitinertial = True
    body.mass = quad.MASS_KG
    body.ipos = [0, 0, 0]
    body.iquat = [1, 0, 0, 0]
    body.inertia = list(quad.INERTIA_KG_M2)
    body.add_geom(
        name=HULL_GEOM,
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[cfg.quad_radius_m, 0, 0],
        rgba=[0, 0, 0, 0],
        group=3,
        **col,
    )
    visual = dict(contype=0, conaffinity=0, group=1)
    body.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.08, 0.06, 0.04], material="quad", **visual
    )
    for i, (x, y) in enumerate(quad.ROTOR_XY_M):
        body.add_geom(
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=[0, 0, 0, x, y, 0],
            size=[0.012, 0, 0],
            material="quad",
            **visual,
        )
        body.add_geom(
            type=mujoco.mjtGeom.mjGEOM_ELLIPSOID,
            pos=[x, y, 0.03],
            size=[0.1, 0.1, 0.005],
            material="rotor",
            **visual,
        )
        body.add_site(name=f"rotor{i}", pos=[x, y, 0.03])
        spec.add_actuator(
            name=f"thrust{i}",
            trntype=mujoco.mjtTrn.mjTRN_SITE,
            target=f"rotor{i}",
            gear=[0, 0, 1, 0, 0, quad.ROTOR_SPIN[i] * quad.ROTOR_TORQUE_PER_THRUST_M],
            ctrllimited=1,
            ctrlrange=[0, quad.ROTOR_THRUST_MAX_N],
        )
    # MuJoCo camera frame: looks along -z, +y up. Body +x forward, +z up => xyaxes (0 -1 0, 0 0 1).
    body.add_camera(
        name=DEPTH_CAMERA,
        pos=list(cfg.camera_offset_m),
        xyaxes=[0, -1, 0, 0, 0, 1],
        fovy=cfg.fovy_deg,
        resolution=[cfg.image_cols, cfg.image_rows],
    )
    return spec


def build_model(cfg: EnvConfig, contacts: bool = False) -> mujoco.MjModel:
    return build_spec(cfg, contacts).compile()
