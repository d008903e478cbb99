"""Checkpoints hold everything a run needs: resuming from one reproduces the run exactly."""

import jax
import numpy as np

from uav_rl.ppo import checkpoint


def leaves_equal(a, b) -> bool:
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    return len(la) == len(lb) and all(np.array_equal(x, y) for x, y in zip(la, lb, strict=True))


def test_resume_is_exact(tmp_path, fake_complete, fake_truncate):
    for mode, fake in [("complete", fake_complete), ("truncate", fake_truncate)]:
        trainer, step = fake.trainer, fake.iteration
        ts = fake.init(jax.random.PRNGKey(7))
        ts, _ = step(ts)
        mngr = checkpoint.manager(tmp_path / mode, keep=2)
        checkpoint.save(mngr, 1, ts, {"wall_s": 1.5})
        mngr.close()
        straight = [step(ts)]
        straight.append(step(straight[0][0]))

        assert checkpoint.latest_step(tmp_path / mode) == 1
        abstract = jax.eval_shape(trainer.init, jax.random.PRNGKey(0))
        restored, meta, at = checkpoint.restore(tmp_path / mode, abstract)
        assert at == 1 and meta == {"wall_s": 1.5}
        assert leaves_equal(restored, ts)  # params, opt state, rng, env, carry, kl_coeff, ...
        resumed = step(restored)
        resumed = [resumed, step(resumed[0])]
        for (s1, m1), (s2, m2) in zip(straight, resumed, strict=True):
            assert leaves_equal(m1, m2) and leaves_equal(s1, s2)

        params, _ = checkpoint.restore_params(tmp_path / mode)
        assert leaves_equal(params, ts.params)


def test_keeps_newest(tmp_path, fake_complete):
    ts = fake_complete.init(jax.random.PRNGKey(0))
    mngr = checkpoint.manager(tmp_path, keep=2)
    for s in (1, 2, 3):
        checkpoint.save(mngr, s, ts, {"wall_s": float(s)})
    mngr.close()
    assert sorted(int(p.name) for p in tmp_path.iterdir() if p.name.isdigit()) == [2, 3]
    assert checkpoint.latest_step(tmp_path) == 3
    assert checkpoint.latest_step(tmp_path / "missing") is None
