"""Checkpoints hold everything a run needs: resuming from one reproduces the run exactly."""

import json

import jax
import jax.numpy as jp
import numpy as np
import pytest

from uav_rl.runs import checkpoint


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


def test_one_process_packs_and_the_flat_layout_still_restores(tmp_path, fake_truncate):
    """A one-process save writes the state as one array per dtype; a checkpoint in the flat
    layout (several processes, and runs saved before packing) restores to the same state."""
    import orbax.checkpoint as ocp

    ts, _ = fake_truncate.iteration(fake_truncate.init(jax.random.PRNGKey(3)))
    abstract = jax.eval_shape(fake_truncate.trainer.init, jax.random.PRNGKey(0))
    mngr = checkpoint.manager(tmp_path / "packed")
    checkpoint.save(mngr, 1, ts, {"wall_s": 0.0})
    mngr.close()
    items = {p.name for p in (tmp_path / "packed" / "1").iterdir() if p.is_dir()}
    assert items == {checkpoint.PACKED, checkpoint.LAYOUT, "params", "meta"}
    with checkpoint._reader(tmp_path / "packed") as m:
        packed = m.restore(1, args=ocp.args.Composite(packed=ocp.args.StandardRestore()))
    dtypes = {x.dtype.name for x in checkpoint._flat(ts).values()}
    assert set(packed[checkpoint.PACKED]) == dtypes  # one array per dtype
    assert len(checkpoint._flat(ts)) > 2 * len(dtypes)

    mngr = checkpoint.manager(tmp_path / "flat")
    checkpoint.save(mngr, 1, ts, {"wall_s": 0.0}, packed=False)
    mngr.close()
    for layout in ("packed", "flat"):
        restored, _, _ = checkpoint.restore(tmp_path / layout, abstract)
        assert leaves_equal(restored, ts), layout
        assert jax.tree.structure(restored) == jax.tree.structure(ts)
    a = checkpoint.restore_arrays(tmp_path / "packed")
    b = checkpoint.restore_arrays(tmp_path / "flat")
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    assert all(a[k].dtype == b[k].dtype for k in a)


def test_a_leaf_added_since_restores_as_zeros_and_no_other_is_missed(tmp_path, fake_truncate):
    """A checkpoint written before a leaf of `checkpoint.ADDED` existed (the env's
    invalid_action flag; the fake env has none, so its checkpoint is such a one) resumes with
    that leaf zero and every other leaf as saved, in both layouts; a leaf missing from the
    checkpoint that is not in ADDED is still refused, naming it."""
    ts, _ = fake_truncate.iteration(fake_truncate.init(jax.random.PRNGKey(3)))
    abstract = jax.eval_shape(fake_truncate.trainer.init, jax.random.PRNGKey(0))

    def grown(key):
        info = abstract.env_state.info
        leaf = jax.ShapeDtypeStruct(info["steps"].shape, jp.float32)
        return abstract.replace(env_state=abstract.env_state.replace(info={**info, key: leaf}))

    assert checkpoint.ADDED == (".env_state.info['invalid_action']",)
    for layout, packed in (("packed", True), ("flat", False)):
        mngr = checkpoint.manager(tmp_path / layout)
        checkpoint.save(mngr, 1, ts, {"wall_s": 0.0}, packed=packed)
        mngr.close()
        restored, _, _ = checkpoint.restore(tmp_path / layout, grown("invalid_action"))
        flag = restored.env_state.info.pop("invalid_action")
        assert flag.shape == ts.env_state.info["steps"].shape and flag.dtype == jp.float32
        assert not np.any(flag)
        assert leaves_equal(restored, ts) and jax.tree.structure(restored) == jax.tree.structure(ts)
        with pytest.raises(checkpoint.IncompatibleCheckpoint, match="does not fit") as e:
            checkpoint.restore(tmp_path / layout, grown("other_flag"))
        if packed:  # the flat layout's message is orbax's
            assert "other_flag" in str(e.value)


def test_keeps_newest(tmp_path, fake_complete):
    ts = fake_complete.init(jax.random.PRNGKey(0))
    mngr = checkpoint.manager(tmp_path, keep=2)
    for s in (1, 2, 3):
        checkpoint.save(mngr, s, ts, {"wall_s": float(s)})
    mngr.close()
    assert sorted(int(p.name) for p in tmp_path.iterdir() if p.name.isdigit()) == [2, 3]
    assert checkpoint.latest_step(tmp_path) == 3
    assert checkpoint.latest_step(tmp_path / "missing") is None


SAVE_ON_TWO_DEVICES = """
import jax, jax.numpy as jp, numpy as np, orbax.checkpoint as ocp, sys
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P
from uav_rl.runs import checkpoint
mesh = Mesh(np.array(jax.devices()), ("data",))
x = jax.device_put(jp.arange(8.0).reshape(4, 2), NamedSharding(mesh, P("data")))
w = jax.device_put(jp.ones(3), NamedSharding(mesh, P()))
m = checkpoint.manager(sys.argv[1])
m.save(1, args=ocp.args.Composite(state=ocp.args.StandardSave({"x": x}),
       params=ocp.args.StandardSave({"w": w, "x": x}), meta=ocp.args.JsonSave({"wall_s": 0})))
m.wait_until_finished()
m.close()
"""


def test_restores_on_another_device_count(tmp_path):
    """Params saved sharded over 2 devices load whole on this 1-device process (a policy
    trained on several GPUs, evaluated on a laptop)."""
    import os
    import subprocess
    import sys

    import numpy as np

    env = {
        **os.environ,
        "JAX_PLATFORMS": "cpu",
        "XLA_FLAGS": "--xla_force_host_platform_device_count=2",
    }
    ckpt = tmp_path / "ckpt"
    subprocess.run([sys.executable, "-c", SAVE_ON_TWO_DEVICES, str(ckpt)], env=env, check=True)
    params, _ = checkpoint.restore_params(ckpt)
    np.testing.assert_array_equal(params["x"], np.arange(8.0).reshape(4, 2))
    np.testing.assert_array_equal(params["w"], np.ones(3))
    assert checkpoint.restore_arrays(ckpt)["x"].shape == (4, 2)


def test_params_restore_is_quiet_but_other_warnings_pass(caplog):
    """Orbax's "Metadata file does not exist" on a params-only restore is dropped, only there."""
    import logging

    from uav_rl.runs.policies import resolve_run

    absl = logging.getLogger("absl")
    with caplog.at_level(logging.WARNING, logger="absl"):
        params, _ = checkpoint.restore_params(resolve_run("pretrained:fast") / "checkpoints")
        assert set(params) == {"policy", "value"}
        assert not [r for r in caplog.records if "Metadata file" in r.getMessage()]
        absl.warning("Metadata file does not exist: elsewhere")  # outside a restore: kept
    assert [r for r in caplog.records if "elsewhere" in r.getMessage()]


def test_compile_only_fields_do_not_block_a_resume():
    """A checkpoint written before `sgd_unroll` / `checkpoint_min_interval_s` existed, or with
    other values of them, or with the trainer's `substep_unroll` of before it became the env's,
    fits the config (they change how the step compiles or when it saves, not what it computes);
    any other field still has to match."""
    from uav_rl.ppo import config as C

    config = C.fast()
    new = ("sgd_unroll", "checkpoint_min_interval_s")
    old = {k: v for k, v in config.to_dict().items() if k not in new}
    old = {k: v for k, v in old.items() if k not in checkpoint.RESUMABLE_LIMITS}
    old = json.loads(json.dumps(old))  # as a checkpoint's meta holds it
    checkpoint.check_fingerprint({"fingerprint": old}, config, "checkpoint 10")
    checkpoint.check_fingerprint(
        json.loads(
            json.dumps(
                {
                    "fingerprint": checkpoint.fingerprint(
                        config.replace(sgd_unroll=5, checkpoint_min_interval_s=0.0)
                    )
                }
            )
        ),
        config,
        "checkpoint 10",
    )
    moved = {**old, "substep_unroll": 1}  # a trainer field once
    checkpoint.check_fingerprint({"fingerprint": moved}, config, "checkpoint 10")
    with pytest.raises(checkpoint.IncompatibleCheckpoint, match="num_envs=2048"):
        checkpoint.check_fingerprint({"fingerprint": old}, config.replace(num_envs=1024), "ck")


def test_a_fingerprint_from_before_the_encoder_fields_is_the_mlps():
    """A checkpoint written before `ppo.encoder` and the cnn fields existed was an mlp run: it
    fits the mlp config and not a cnn one, whose first differing field it names."""
    import dataclasses

    from uav_rl.ppo import config as C

    config = C.worlds()
    old = json.loads(json.dumps(checkpoint.fingerprint(config)))
    for key in checkpoint.ADDED_FIELDS:
        section, name = key.split(".")
        del old[section][name]
    checkpoint.check_fingerprint({"fingerprint": old}, config, "checkpoint 2")
    cnn = config.replace(ppo=dataclasses.replace(config.ppo, encoder="cnn"))
    with pytest.raises(checkpoint.IncompatibleCheckpoint, match="ppo.encoder='mlp'.*'cnn'"):
        checkpoint.check_fingerprint({"fingerprint": old}, cnn, "checkpoint 2")
    wider = cnn.replace(ppo=dataclasses.replace(cnn.ppo, cnn_channels=(16, 32, 32)))
    new = json.loads(json.dumps(checkpoint.fingerprint(cnn)))
    with pytest.raises(checkpoint.IncompatibleCheckpoint, match="ppo.cnn_channels"):
        checkpoint.check_fingerprint({"fingerprint": new}, wider, "checkpoint 2")
