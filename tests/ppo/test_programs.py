"""The compiled programs a run drives: seeds vmapped in one state, a stopped seed frozen, the
step as two programs the same as the step as one."""

import jax
import jax.numpy as jp
import numpy as np

from uav_rl.ppo import distributed, programs
from uav_rl.ppo import train as T


def test_seeds_run_apart_and_a_stopped_seed_freezes(fake_complete):
    cfg = fake_complete.config.replace(num_seeds=2)
    init, step = programs.seed_fns(fake_complete.trainer, 2)
    ts = init(programs.seed_keys(cfg))
    assert ts.iteration.shape == (2,)
    ts, m, finite = step(ts)
    assert all(np.asarray(f).tolist() == [True, True] for f in jax.tree.leaves(finite))
    assert not np.array_equal(m["policy_loss"][0], m["policy_loss"][1])
    ts = ts.replace(stop_code=jp.array([0, 1], jp.int32))  # seed 1 has stopped
    frozen = jax.tree.map(lambda x: x[1], ts)
    ts, m, _ = step(ts)
    np.testing.assert_array_equal(m["iteration"], [2, 0])  # zero metrics mark a frozen seed
    now = jax.tree_util.tree_leaves_with_path(jax.tree.map(lambda x: x[1], ts))
    differ = [
        jax.tree_util.keystr(p)
        for (p, a), b in zip(now, jax.tree.leaves(frozen), strict=True)
        if not np.array_equal(a, b)
    ]
    assert differ == []


def test_rollout_and_learn_compiled_apart_are_the_iteration(fake_complete):
    """`learn(state, rollout(state, key))` as two programs (e.g. compiled in parallel) gives the
    iteration's state and metrics."""
    t = fake_complete.trainer
    ts = fake_complete.init(jax.random.PRNGKey(2))
    ref, m_ref = fake_complete.iteration(ts)
    ro = fake_complete.rollout(ts, jax.random.split(ts.rng, 3)[1])
    new, m = jax.jit(t.learn)(ts, ro)
    for a, b in zip(jax.tree.leaves((ref, m_ref)), jax.tree.leaves((new, m)), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6, atol=1e-6)
    assert int(m["episodes"]) > 0  # an iteration that trained on something, and moved the params
    moved = jax.tree.leaves(
        jax.tree.map(lambda a, b: float(jp.abs(a - b).max()), ref.params, ts.params)
    )
    assert max(moved) > 1e-5


def test_the_step_as_two_programs_is_the_step(fake_complete):
    """`seed_halves` (the CLI's step, compiled as two programs at once) gives `seed_fns`'s
    state, metrics and finite flags: two seeds of which one has stopped, without a mesh; and
    one seed on the one-device mesh the CLI builds (states and rollouts laid out on it), the
    CLI's default. The mesh (shardings on the two jits) and the seed count (the seed axis
    dropped for one seed, vmapped for several) are separate branches of `seed_halves`, so each
    of the two cases covers one side of both."""
    from tests.ppo.conftest import FAKE_L, FakeAutoResetEnv

    mesh = distributed.make_mesh(fake_complete.config.replace(devices=1))
    meshed = T.make_trainer(fake_complete.config, FakeAutoResetEnv(FAKE_L), mesh)
    for t, num_seeds in ((fake_complete.trainer, 2), (meshed, 1)):
        cfg = fake_complete.config.replace(num_seeds=num_seeds)
        init, step = programs.seed_fns(t, num_seeds)
        ts = init(distributed.place(programs.seed_keys(cfg), distributed.replicated(mesh)))
        if num_seeds == 2:
            ts = ts.replace(stop_code=jp.array([0, 1], jp.int32))
        abstract = jax.eval_shape(lambda x: x, ts)
        halves, seconds = programs.compile_halves(*programs.seed_halves(t, abstract), abstract)
        assert seconds > 0
        ref, got = step(ts), halves(ts)
        for a, b in zip(jax.tree.leaves(ref), jax.tree.leaves(got), strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6, atol=1e-6)
        if num_seeds == 2:
            np.testing.assert_array_equal(got[1]["iteration"], [1, 0])
        if t.mesh is not None:  # the new state keeps the layout the CLI checkpoints
            want = T.state_sharding(abstract, mesh, lead=1)
            for x, sharding in zip(jax.tree.leaves(got[0]), jax.tree.leaves(want), strict=True):
                assert x.sharding.is_equivalent_to(sharding, x.ndim)
