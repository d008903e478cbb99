"""Randomised airframe, air and control period (`EnvConfig`'s `DYNAMICS_FIELDS`): off means the
nominal step with no new key and no random draw; on, the draws have the laws their fields say,
the rigid step with an episode's mass, thrusts and drag is MuJoCo's (`mjx.step`, `mj_step`), both
physics paths fly one randomised episode alike, and a jittered step runs the substeps it drew."""

import dataclasses

import jax
import jax.numpy as jp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

import uav_rl
from uav_rl import physics, rigid_body, scene
from uav_rl.config import (
    AIRFRAME_FIELDS,
    DYNAMICS_FIELDS,
    REALISTIC_DYNAMICS,
    ConfigError,
    EnvConfig,
)
from uav_rl.env import State
from uav_rl.quadrotor import (
    GRAVITY_M_S2,
    INERTIA_KG_M2,
    MASS_KG,
    ROTOR_SPIN,
    ROTOR_TORQUE_PER_THRUST_M,
    ROTOR_XY_M,
    quat_to_mat,
    rotor_thrusts,
)

CFG = EnvConfig()
MODEL = scene.build_model(CFG)
RIGID = rigid_body.Rigid.from_model(MODEL)
BODY = int(MODEL.jnt_bodyid[0])
HEAD_INFO_KEYS = {
    "goal",
    "start",
    "world",
    "goal_reached",
    "collision",
    "truncated",
    "nonfinite",
    "invalid_action",
    "steps",
    "prev_action",
    "return",
    "path_length",
    "rng",
}
"""`Env.initial`'s info keys before these fields existed."""
STRONG = {  # every option on, wider than REALISTIC_DYNAMICS so that each one shows
    "mass_error": (-0.3, 0.4),
    "thrust_error": (-0.15, 0.15),
    "linear_drag_n_s_m": (0.5, 2.0),
    "wind_speed_m_s": (1.0, 3.0),
    "wind_gust_m_s": 0.8,
    "wind_gust_tau_s": 0.5,
    "control_jitter_substeps": 2,
}

FLIGHT = {  # every option on, within what the controller flies without upsets
    "mass_error": (-0.1, 0.2),
    "thrust_error": (-0.1, 0.1),
    "linear_drag_n_s_m": (0.5, 1.0),
    "wind_speed_m_s": (1.0, 3.0),
    "wind_gust_m_s": 0.8,
    "wind_gust_tau_s": 0.5,
    "control_jitter_substeps": 2,
}


def first_state(env, data, info) -> State:
    """The State `advance` reads: the physics, the info and the observation's distance."""
    zero = jp.zeros((), jp.float32)
    distance = jp.linalg.norm(info["goal"] - data.qpos[:3])
    return State(data, {"distance": distance}, zero, zero, info)


def fly(env, key, actions):
    """The physics state, reward and done (T,) of one episode under `actions` (T,), `advance`
    after `advance` (no render)."""

    def body(state, action):
        data, reward, done, info = env.advance(state, action)
        nxt = first_state(env, data, info).replace(reward=reward, done=done)
        return nxt, (data.qpos, data.time, reward, done, info.get("gust_m_s"))

    return jax.lax.scan(body, first_state(env, *env.initial(key)), actions)[1]


# -- off means off ---------------------------------------------------------------------------


def test_off_adds_no_key_and_draws_nothing():
    """Every field at its default (also when given explicitly): no new info key, and a step's
    program holds no random draw, no xfrc_applied write; each field on alone adds its key."""
    explicit = EnvConfig(**{name: getattr(EnvConfig(), name) for name in DYNAMICS_FIELDS})
    assert explicit == EnvConfig() and not explicit.airframe_randomised
    key = jax.random.PRNGKey(0)
    for phys in ("rigid", "mjx"):
        env = uav_rl.make_env(explicit.replace(physics=phys))
        _, info = jax.eval_shape(env.initial, key)
        assert set(info) == HEAD_INFO_KEYS
        state = jax.eval_shape(env.reset, key)
        jaxpr = str(jax.make_jaxpr(env.advance)(state, jp.int32(3)))
        assert "random_" not in jaxpr and "threefry" not in jaxpr
    on = {
        "mass_error": ((0.1, 0.1), {"airframe"}),
        "thrust_error": ((-0.1, 0.1), {"airframe"}),
        "linear_drag_n_s_m": ((0.5, 0.5), {"airframe"}),
        "control_jitter_substeps": (1, set()),
    }
    for name, (value, keys) in on.items():
        env = uav_rl.make_env(**{name: value})
        _, info = jax.eval_shape(env.initial, key)
        assert set(info) == HEAD_INFO_KEYS | keys, name
        if keys:  # only the field that is on is drawn
            drawn = {f.name for f in dataclasses.fields(info["airframe"])}
            present = {f for f in drawn if getattr(info["airframe"], f) is not None}
            assert len(present) == 1, (name, present)
        state = jax.eval_shape(env.reset, key)
        assert "random_" in str(jax.make_jaxpr(env.advance)(state, jp.int32(3))), name
    gusty = uav_rl.make_env(linear_drag_n_s_m=(0.5, 0.5), wind_gust_m_s=0.5)
    _, info = jax.eval_shape(gusty.initial, key)
    assert set(info) == HEAD_INFO_KEYS | {"airframe", "gust_m_s"}
    assert info["gust_m_s"].shape == (2,)


# -- the rigid step against MuJoCo -----------------------------------------------------------

CASES = 6
SUBSTEPS = 300


def _cases():
    """Per case: start qpos (7,), qvel (6,), command (2,), mass scale (), thrust scales (4,),
    drag (), wind (2,); float32."""
    rng = np.random.default_rng(7)
    tilt = rng.uniform(-0.15, 0.15, (CASES, 3))
    quat = np.concatenate([np.ones((CASES, 1)), tilt], 1)
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    pos = np.concatenate([rng.uniform(-3, 3, (CASES, 2)), np.full((CASES, 1), 1.5)], 1)
    f32 = lambda x: np.asarray(x, np.float32)
    return (
        f32(np.concatenate([pos, quat], 1)),
        f32(np.concatenate([rng.uniform(-1, 1, (CASES, 3)), rng.uniform(-2, 2, (CASES, 3))], 1)),
        f32(np.stack([rng.choice([0.0, 1.0, 2.0], CASES), rng.uniform(-1.5, 1.5, CASES)], 1)),
        f32(rng.uniform(0.7, 1.5, CASES)),
        f32(rng.uniform(0.85, 1.15, (CASES, 4))),
        f32(rng.uniform(0.0, 2.0, CASES)),
        f32(rng.uniform(-3, 3, (CASES, 2))),
    )


def _drag(qvel, drag, wind):
    """(3,) the drag -c (v - w) at qvel (6,), w = (wind, 0)."""
    return -drag * (qvel[:3] - jp.append(wind, 0.0))


@pytest.fixture(scope="module")
def trajectories():
    """qpos (CASES, 30, 7) every 10 substeps, the rigid step and mjx.step on a model with the
    case's mass, inertia, gains and xfrc_applied (set here, not by `physics`)."""
    mx = mjx.put_model(MODEL)
    d0 = mjx.make_data(mx)

    def run(qpos, qvel, cmd, mass_scale, thrust_scale, drag, wind, rigid):
        model = mx.replace(
            body_mass=mx.body_mass.at[BODY].set(np.float32(MASS_KG) * mass_scale),
            body_inertia=mx.body_inertia.at[BODY].set(jp.asarray(INERTIA_KG_M2) * mass_scale),
            actuator_gainprm=mx.actuator_gainprm.at[:, 0].multiply(thrust_scale),
        )

        def sub(c, _):
            q, v = c
            ctrl = rotor_thrusts(q, v, cmd[0], cmd[1], CFG.flight_altitude_m)
            force = _drag(v, drag, wind)
            if rigid:
                kw = dict(mass_scale=mass_scale, thrust_scale=thrust_scale, force=force)
                return RIGID.step(q, v, ctrl, **kw), None
            xfrc = d0.xfrc_applied.at[BODY, :3].set(force)
            d = mjx.step(model, d0.replace(qpos=q, qvel=v, ctrl=ctrl, xfrc_applied=xfrc))
            return (d.qpos, d.qvel), None

        def ten(c, _):
            c, _ = jax.lax.scan(sub, c, None, length=10)
            return c, c[0]

        return jax.lax.scan(ten, (qpos, qvel), None, length=SUBSTEPS // 10)[1]

    go = jax.jit(jax.vmap(run, (0,) * 7 + (None,)), static_argnums=7)
    cases = _cases()
    return np.asarray(go(*cases, True)), np.asarray(go(*cases, False)), cases


def test_rigid_step_with_an_airframe_matches_mjx_step(trajectories):
    rigid, ref, _ = trajectories
    # the tolerances of tests/test_rigid_body.py (1,000 substeps there, 300 here)
    assert np.abs(rigid[..., :3] - ref[..., :3]).max() < 1e-3
    assert np.abs(rigid[..., 3:] - ref[..., 3:]).max() < 1e-4
    # the cases differ: the airframes and winds move the flights apart
    assert np.ptp(ref[:, -1, :2], axis=0).min() > 1.0


def test_rigid_step_with_an_airframe_is_as_close_to_mj_step_as_mjx_is(trajectories):
    """One case against MuJoCo's C step (float64) on an MjModel / MjData set the same way: the
    rigid step's error is of the order of mjx's own float32 error."""
    rigid, ref, (qpos, qvel, cmd, mass_scale, thrust_scale, drag, wind) = trajectories
    thrusts = jax.jit(rotor_thrusts, static_argnums=4)
    for i in (0, 3):
        m = scene.build_model(CFG)
        m.body_mass[BODY] *= mass_scale[i]
        m.body_inertia[BODY] *= mass_scale[i]
        m.actuator_gainprm[:, 0] *= thrust_scale[i]
        data = mujoco.MjData(m)
        data.qpos[:], data.qvel[:] = qpos[i], qvel[i]
        c_ref = []
        for t in range(SUBSTEPS):
            q, v = (jp.asarray(x, jp.float32) for x in (data.qpos, data.qvel))
            data.ctrl[:] = thrusts(q, v, cmd[i, 0], cmd[i, 1], CFG.flight_altitude_m)
            data.xfrc_applied[BODY, :3] = -float(drag[i]) * (data.qvel[:3] - [*wind[i], 0.0])
            mujoco.mj_step(m, data)
            if t % 10 == 9:
                c_ref.append(data.qpos.copy())
        c_ref = np.array(c_ref)
        err_rigid = np.abs(rigid[i] - c_ref).max()
        err_mjx = np.abs(ref[i] - c_ref).max()
        assert err_rigid < 10 * err_mjx + 1e-5, (i, err_rigid, err_mjx)


# -- the env on both physics paths -----------------------------------------------------------


@pytest.fixture(scope="module")
def flights():
    """Two episodes of `FLIGHT` randomisation (jitter included) on "rigid" and on "mjx": per
    path qpos (2, T, 7), time (2, T), reward, done, gust (2, T, 2)."""
    actions = jp.asarray(np.random.default_rng(1).integers(0, CFG.num_actions, (2, 40)), jp.int32)
    keys = jax.random.split(jax.random.PRNGKey(3), 2)
    out = {}
    for phys in ("rigid", "mjx"):
        env = uav_rl.make_env(physics=phys, **FLIGHT)
        run = jax.jit(jax.vmap(lambda k, a, env=env: fly(env, k, a)))
        out[phys] = jax.tree.map(np.asarray, run(keys, actions))
    return out


def test_both_physics_paths_fly_a_randomised_episode_alike(flights):
    """Up to the step that ends each episode (`advance` flies on past it, unchecked)."""
    (qr, tr, rr, dr, gr), (qm, tm, rm, dm, gm) = flights["rigid"], flights["mjx"]
    live = np.cumsum(np.cumsum(dr, axis=1), axis=1) <= 1  # (2, T) up to the first done
    assert live.sum(1).min() >= 20
    np.testing.assert_allclose(qr[live], qm[live], atol=1e-4)  # test_rigid_body's env tolerance
    np.testing.assert_allclose(tr[live], tm[live], atol=1e-5)
    np.testing.assert_allclose(rr[live], rm[live], atol=1e-2)
    np.testing.assert_array_equal(dr[live], dm[live])
    np.testing.assert_array_equal(gr, gm)
    assert np.abs(np.diff(gr, axis=1)).min() > 0  # a plain step's gust moves every step


def test_jittered_steps_run_every_count_in_range(flights):
    """The substeps of each step (from `data.time`) lie in substeps +- j and take every value."""
    _, time, _, _, _ = flights["rigid"]
    run = np.diff(np.concatenate([np.zeros((2, 1)), time], 1), axis=1) / CFG.physics_dt_s
    counts = np.round(run).astype(int)
    np.testing.assert_allclose(run, counts, atol=1e-3)
    j = FLIGHT["control_jitter_substeps"]
    assert set(counts.ravel()) == set(range(CFG.substeps - j, CFG.substeps + j + 1))


def test_a_masked_substep_changes_nothing():
    """A step drawn to run 8 of its 12 substeps ends where an 8-substep control step does."""
    jittered = uav_rl.make_env(control_jitter_substeps=2)
    short = uav_rl.make_env(control_dt_s=0.08)
    data, info = jax.jit(jittered.initial)(jax.random.PRNGKey(4))
    data = data.replace(qvel=data.qvel.at[:6].set(jp.array([1.0, -0.5, 0.2, 0.3, -0.2, 0.5])))
    geom = jittered.worlds.geometry(info["world"])
    fwd, yaw = jp.float32(2.0), jp.float32(0.7)
    run = jax.jit(jittered.physics.substeps)
    got, hit = run(data, fwd, yaw, geom, None, jp.int32(8))
    want, want_hit = jax.jit(short.physics.substeps)(data, fwd, yaw, geom)
    for f in ("qpos", "qvel", "ctrl"):
        np.testing.assert_allclose(getattr(got, f), getattr(want, f), rtol=1e-6, atol=1e-6)
    assert float(got.time) == pytest.approx(float(data.time) + 0.08, abs=1e-6)
    assert bool(hit) == bool(want_hit)
    full, _ = run(data, fwd, yaw, geom, None, jp.int32(12))
    assert np.abs(np.asarray(full.qpos) - np.asarray(got.qpos)).max() > 1e-3  # 4 more ran


# -- the force in the equations of motion ----------------------------------------------------


def test_one_substep_is_newton_euler_of_the_drawn_airframe():
    """With one substep per control step: the velocity change is (R F_body + m' g + F_drag) /
    m' dt, the angular one I'^-1 (tau - w x I' w) dt, with the drawn mass m' (and inertia I'),
    the delivered thrusts, the drag in the episode's wind plus the step's gust; the controller
    commands what it commands for the nominal airframe."""
    cfg = EnvConfig(control_dt_s=CFG.physics_dt_s, **{**STRONG, "control_jitter_substeps": 0})
    env = uav_rl.make_env(cfg)
    keys = jax.random.split(jax.random.PRNGKey(5), 8)
    rng = np.random.default_rng(2)
    tilt = rng.uniform(-0.2, 0.2, (8, 3))
    qvel = jp.asarray(rng.uniform(-1.5, 1.5, (8, 6)), jp.float32)
    actions = jp.arange(8, dtype=jp.int32) + 3

    def one(key, tilt, qvel, action):
        data, info = env.initial(key)
        quat = jp.concatenate([jp.ones(1), tilt])
        data = data.replace(qpos=data.qpos.at[3:7].set(quat / jp.linalg.norm(quat)), qvel=qvel)
        state = first_state(env, data, info)
        fwd, yaw = env.decode_action(action)
        nominal = rotor_thrusts(data.qpos, data.qvel, fwd, yaw, cfg.flight_altitude_m)
        return state.data, nominal, env.advance(state, action)

    run = jax.jit(jax.vmap(one))
    before, ctrl, (after, _, _, info) = run(keys, jp.asarray(tilt), qvel, actions)
    before, ctrl, after, info = jax.tree.map(np.asarray, (before, ctrl, after, info))
    dt, air = cfg.physics_dt_s, info["airframe"]
    np.testing.assert_allclose(after.ctrl, ctrl, rtol=1e-6, atol=1e-6)
    for i in range(8):
        thrust = after.ctrl[i].astype(np.float64) * air.thrust_scale[i]  # (4,) delivered
        rot = np.asarray(quat_to_mat(before.qpos[i, 3:7]), np.float64)
        mass = MASS_KG * float(air.mass_scale[i])
        inertia = np.asarray(INERTIA_KG_M2) * float(air.mass_scale[i])
        wind = np.append(air.wind_m_s[i] + info["gust_m_s"][i], 0.0)
        v, w = before.qvel[i, :3].astype(np.float64), before.qvel[i, 3:].astype(np.float64)
        drag = -float(air.drag_n_s_m[i]) * (v - wind)
        force = rot @ [0.0, 0.0, thrust.sum()] + mass * np.array([0, 0, -GRAVITY_M_S2]) + drag
        dv = after.qvel[i, :3] - before.qvel[i, :3]
        np.testing.assert_allclose(dv, force / mass * dt, rtol=1e-3, atol=2e-6)
        torque = np.array(
            [
                ROTOR_XY_M[:, 1] @ thrust,
                -ROTOR_XY_M[:, 0] @ thrust,
                (ROTOR_SPIN * ROTOR_TORQUE_PER_THRUST_M) @ thrust,
            ]
        )
        dw = after.qvel[i, 3:] - before.qvel[i, 3:]
        want = (torque - np.cross(w, inertia * w)) / inertia * dt
        np.testing.assert_allclose(dw, want, rtol=1e-3, atol=2e-5)
        # and not the nominal airframe's
        nominal_dv = (rot @ [0.0, 0.0, after.ctrl[i].sum()] / MASS_KG - [0, 0, GRAVITY_M_S2]) * dt
        assert np.abs(dv - nominal_dv).max() > 1e-3


# -- the laws of the draws -------------------------------------------------------------------

EPISODES = 4096
GUST_STEPS = 48


@pytest.fixture(scope="module")
def draws():
    """`STRONG`'s airframes of EPISODES episodes (`initial`), and per episode GUST_STEPS steps
    of gusts (GUST_STEPS + 1, EPISODES, 2) and substep counts (GUST_STEPS, EPISODES) from
    `Env.step_dynamics` (a plain step's: the rng stays, the step count advances)."""
    env = uav_rl.make_env(**STRONG)

    def episode(key):
        _, info = env.initial(key)

        def step(info, _):
            _, count, updates = env.step_dynamics(info)
            info = {**info, **updates, "steps": info["steps"] + 1}
            return info, (info["gust_m_s"], count)

        _, (gusts, counts) = jax.lax.scan(step, info, None, length=GUST_STEPS)
        return info["airframe"], jp.concatenate([info["gust_m_s"][None], gusts]), counts

    keys = jax.random.split(jax.random.PRNGKey(11), EPISODES)
    air, gusts, counts = jax.jit(jax.vmap(episode))(keys)
    return jax.tree.map(np.asarray, air), np.asarray(gusts).swapaxes(0, 1), np.asarray(counts).T


def _uniform(x, lo, hi):
    """x (n,) lies in [lo, hi], fills it, and has a uniform's mean and std (5 sigma)."""
    n, width = x.size, hi - lo
    assert x.min() >= lo - 1e-6 and x.max() <= hi + 1e-6
    assert x.min() < lo + 0.01 * width and x.max() > hi - 0.01 * width
    assert abs(x.mean() - (lo + hi) / 2) < 5 * width / np.sqrt(12 * n)
    # the sample variance of a uniform has std width^2 sqrt(1/180 n) (its 4th central moment)
    assert abs(x.var() - width**2 / 12) < 5 * width**2 * np.sqrt(1 / (180 * n))


def test_drawn_airframes_are_uniform_in_their_ranges(draws):
    air, _, _ = draws
    _uniform(air.mass_scale, 1 + STRONG["mass_error"][0], 1 + STRONG["mass_error"][1])
    lo, hi = STRONG["thrust_error"]
    for k in range(4):
        _uniform(air.thrust_scale[:, k], 1 + lo, 1 + hi)
    corr = np.corrcoef(air.thrust_scale.T)  # one error per rotor: independent
    assert np.abs(corr - np.eye(4)).max() < 5 / np.sqrt(EPISODES)
    _uniform(air.drag_n_s_m, *STRONG["linear_drag_n_s_m"])
    _uniform(np.linalg.norm(air.wind_m_s, axis=1), *STRONG["wind_speed_m_s"])
    heading = np.arctan2(air.wind_m_s[:, 1], air.wind_m_s[:, 0])
    _uniform(heading, -np.pi, np.pi)


def test_gusts_are_the_ou_process(draws):
    """Stationary std `wind_gust_m_s` at every step (the first included) and lag-1
    correlation exp(-control_dt / tau), the same on both axes and across episodes."""
    _, gusts, _ = draws  # (T + 1, N, 2)
    sigma, a = STRONG["wind_gust_m_s"], np.exp(-CFG.control_dt_s / STRONG["wind_gust_tau_s"])
    n = EPISODES * 2
    for t in (0, GUST_STEPS // 2, GUST_STEPS):
        assert abs(gusts[t].std() / sigma - 1) < 5 / np.sqrt(2 * n), t
    x, y = gusts[:-1].ravel(), gusts[1:].ravel()
    lag1 = np.mean(x * y) / sigma**2
    # the estimate's std: sqrt((1 + a^2) / N) for independent pairs; the overlapping pairs of
    # one episode covary by 2 a^(2k) at lag k, which adds 4 a^2 / (1 - a^2)
    spread = np.sqrt((1 + a * a + 4 * a * a / (1 - a * a)) / x.size)
    assert abs(lag1 - a) < 5 * spread, (lag1, a)
    assert abs(np.mean(gusts)) < 5 * sigma * np.sqrt((1 + a) / (1 - a) / gusts.size)


def test_jitter_counts_are_uniform(draws):
    _, _, counts = draws
    j = STRONG["control_jitter_substeps"]
    values, freq = np.unique(counts, return_counts=True)
    assert list(values) == list(range(CFG.substeps - j, CFG.substeps + j + 1))
    p = 1 / (2 * j + 1)
    assert np.abs(freq / counts.size - p).max() < 5 * np.sqrt(p * (1 - p) / counts.size)


# -- validation and the preset ---------------------------------------------------------------


@pytest.mark.parametrize(
    "field, value",
    [
        ("mass_error", (-0.5, 0.0)),
        ("mass_error", (0.2, 0.1)),
        ("mass_error", (0.0, 1.5)),
        ("mass_error", 0.1),
        ("thrust_error", (-0.6, 0.0)),
        ("thrust_error", (0.0, float("nan"))),
        ("linear_drag_n_s_m", (-0.1, 0.5)),
        ("linear_drag_n_s_m", (0.0, 11.0)),
        ("wind_speed_m_s", (-1.0, 1.0)),
        ("wind_speed_m_s", (1.0, 2.0)),  # no drag for the wind to act through
        ("wind_gust_m_s", 0.5),  # likewise
        ("wind_gust_m_s", -0.1),
        ("wind_gust_tau_s", 0.0),
        ("control_jitter_substeps", 10),  # substeps = 10
        ("control_jitter_substeps", -1),
        ("control_jitter_substeps", 1.0),
    ],
)
def test_bad_values_are_refused_naming_the_field(field, value):
    with pytest.raises(ConfigError, match=field) as e:
        EnvConfig(**{field: value})
    assert e.value.field == field


def test_the_realistic_preset_is_a_valid_config_of_the_dynamics_fields():
    assert set(REALISTIC_DYNAMICS) == set(DYNAMICS_FIELDS)
    cfg = EnvConfig(**REALISTIC_DYNAMICS)
    assert cfg.airframe_randomised
    assert all(getattr(cfg, name) != getattr(EnvConfig(), name) for name in AIRFRAME_FIELDS)
    assert EnvConfig.from_dict(cfg.to_dict()) == cfg
    wind = EnvConfig(linear_drag_n_s_m=(0.5, 0.6), wind_speed_m_s=(0.0, 2.0))
    assert EnvConfig.from_dict(wind.to_dict()) == wind
    assert physics.Airframe().mass_scale is None
