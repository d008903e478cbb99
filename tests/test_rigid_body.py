"""The quad's rigid-body step against `mjx.step` (float32, closed loop under the controller) and
MuJoCo's own `mj_step` (float64), and the env on either physics path."""

import jax
import jax.numpy as jp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

import uav_rl
from uav_rl import rigid_body, scene
from uav_rl.config import EnvConfig
from uav_rl.quadrotor import rotor_thrusts

from .conftest import UNOPTIMISED_OPTIONS

CFG = EnvConfig()
MODEL = scene.build_model(CFG)
RIGID = rigid_body.Rigid.from_model(MODEL)
CONTROL_STEPS = 100  # 10 s at 0.1 s


def _sequences() -> np.ndarray:
    """(45, 100) action sequences: each of the 15 actions held for 10 s, and 30 random ones."""
    rng = np.random.default_rng(0)
    held = np.repeat(np.arange(CFG.num_actions)[:, None], CONTROL_STEPS, 1)
    return np.concatenate([held, rng.integers(0, CFG.num_actions, (30, CONTROL_STEPS))])


@pytest.fixture(scope="module")
def trajectories():
    """qpos (45, 100, 7) after each control step, rigid step and mjx.step."""
    mx = mjx.put_model(MODEL)
    d0 = mjx.make_data(mx)
    table = jp.asarray(
        np.stack(np.meshgrid(CFG.forward_speeds_m_s, CFG.yaw_rates_rad_s, indexing="ij"), -1)
    ).reshape(-1, 2)

    def fly(actions, rigid):
        def control(carry, a):
            def sub(c, _):
                qpos, qvel = c
                ctrl = rotor_thrusts(qpos, qvel, table[a, 0], table[a, 1], CFG.flight_altitude_m)
                if rigid:
                    return RIGID.step(qpos, qvel, ctrl), None
                d = mjx.step(mx, d0.replace(qpos=qpos, qvel=qvel, ctrl=ctrl))
                return (d.qpos, d.qvel), None

            carry, _ = jax.lax.scan(sub, carry, None, length=CFG.substeps)
            return carry, carry[0]

        q0 = jp.array([0.0, 0.0, CFG.flight_altitude_m, 1.0, 0.0, 0.0, 0.0])
        return jax.lax.scan(control, (q0, jp.zeros(6)), actions)[1]

    run = jax.jit(jax.vmap(fly, (0, None)), static_argnums=1)
    acts = jp.asarray(_sequences(), jp.int32)
    return np.asarray(run(acts, True)), np.asarray(run(acts, False)), table


def test_matches_mjx_step_over_10_s(trajectories):
    rigid, ref, _ = trajectories
    # Both are float32 versions of one float64 function; a closed loop under a stable controller
    # keeps rounding from growing: 1 mm and 1e-4 of a unit quaternion after 1,000 substeps is
    # ~100x what was measured (4e-5 m, 4e-6), and far below anything the task resolves (the
    # goal radius is 1 m, the sensor 1 cm).
    assert np.abs(rigid[..., :3] - ref[..., :3]).max() < 1e-3
    assert np.abs(rigid[..., 3:] - ref[..., 3:]).max() < 1e-4
    # the flights go somewhere: 2 m/s straight ahead travels >= 15 m in 10 s, and the
    # turning ones end off the x axis
    assert np.linalg.norm(ref[12, -1, :2]) > 15.0
    assert np.abs(ref[[10, 11, 13, 14], -1, 1]).min() > 1.0


def test_as_close_to_mj_step_as_mjx_is(trajectories):
    """Against MuJoCo's C step in float64 (the controller in float32 as the env runs it): the
    rigid step's error is of the order of mjx's own float32 error."""
    rigid, ref, table = trajectories
    thrusts = jax.jit(rotor_thrusts, static_argnums=4)
    data = mujoco.MjData(MODEL)
    for i in (10, 14, 20):  # straight and turning at full speed, and a random sequence
        data.qpos[:] = [0.0, 0.0, CFG.flight_altitude_m, 1.0, 0.0, 0.0, 0.0]
        data.qvel[:] = 0.0
        c_ref = []
        for a in _sequences()[i, :30]:
            for _ in range(CFG.substeps):
                q, v = (jp.asarray(x, jp.float32) for x in (data.qpos, data.qvel))
                data.ctrl[:] = thrusts(q, v, table[a, 0], table[a, 1], CFG.flight_altitude_m)
                mujoco.mj_step(MODEL, data)
            c_ref.append(data.qpos.copy())
        c_ref = np.array(c_ref)
        err_rigid = np.abs(rigid[i, :30] - c_ref).max()
        err_mjx = np.abs(ref[i, :30] - c_ref).max()
        assert err_rigid < 10 * err_mjx + 1e-5, (i, err_rigid, err_mjx)


def test_refuses_a_model_it_does_not_reduce():
    spec = scene.build_spec(CFG)
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
    with pytest.raises(ValueError, match="Euler integrator.*physics='mjx'"):
        rigid_body.Rigid.from_model(spec.compile())
    spec = scene.build_spec(CFG)
    spec.body("quad").ipos = [0.0, 0.0, 0.05]
    with pytest.raises(ValueError, match="centre of mass"):
        rigid_body.Rigid.from_model(spec.compile())
    with pytest.raises(ValueError, match="contacts and constraints disabled"):
        rigid_body.Rigid.from_model(scene.build_model(CFG, contacts=True))


def test_wrench_is_the_mixer():
    """The site wrenches read from the model give the controller's mixing matrix."""
    from uav_rl.quadrotor import MIX

    np.testing.assert_allclose(RIGID.wrench[[2, 3, 4, 5]], MIX, atol=1e-12)
    assert not RIGID.wrench[:2].any()


def test_env_paths_agree(env, jit_step):
    """One episode's observations, rewards and flags on `physics="rigid"` (the suite's env)
    and `"mjx"`."""
    assert env.config.physics == "rigid"
    envs = [env, uav_rl.make_env(physics="mjx")]
    # the mjx path's programs with LLVM unoptimised: compared only with the rigid path, to
    # tolerances far above any rounding (`conftest.UNOPTIMISED_OPTIONS`)
    steps = [jit_step, jax.jit(envs[1].step, compiler_options=UNOPTIMISED_OPTIONS)]
    resets = [jax.jit(e.reset, compiler_options=UNOPTIMISED_OPTIONS) for e in envs]
    states = [r(jax.random.key(3)) for r in resets]
    actions = np.random.default_rng(1).integers(0, CFG.num_actions, 40)
    for a in actions:
        states = [f(s, jp.int32(a)) for f, s in zip(steps, states, strict=True)]
        r, m = states
        np.testing.assert_allclose(r.data.qpos, m.data.qpos, atol=1e-4)
        np.testing.assert_allclose(r.obs["depth"], m.obs["depth"], atol=1e-3)
        np.testing.assert_allclose(r.reward, m.reward, atol=1e-2)
        assert float(r.done) == float(m.done)
        if float(r.done):
            break
    assert float(states[0].data.time) == pytest.approx(float(states[1].data.time))


def test_config_names_the_choices():
    from uav_rl import config, physics

    assert tuple(physics.BY_NAME) == config.PHYSICS
    assert isinstance(uav_rl.make_env().physics, physics.RigidPhysics)
    with pytest.raises(ValueError, match=r"physics.*\('rigid', 'mjx'\)"):
        EnvConfig(physics="brax")
