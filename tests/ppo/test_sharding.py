"""Data parallelism over devices: 2 CPU devices and 1 give the same training for the same global
batch (both batching modes, vmapped seeds), with the envs split and the gradients all-reduced;
the device count and its divisibility are validated; `--devices` is a flag."""

import os
import pathlib
import subprocess
import sys

import jax
import jax.numpy as jp
import numpy as np
import pytest
from jax.sharding import PartitionSpec as P

from uav_rl import train as train_cli
from uav_rl.ppo import config as C
from uav_rl.ppo import distributed, programs
from uav_rl.ppo import train as T

from ..conftest import unoptimised

ROOT = pathlib.Path(__file__).resolve().parents[2]


def _run(cfg, devices: int, iterations: int = 2, num_programs: int = 1):
    """(final state, metrics per iteration, compiled step) of `iterations` on `devices`, the
    step as one program or as the CLI's two (`programs.seed_halves`)."""
    from tests.ppo.conftest import FAKE_L, FakeAutoResetEnv

    cfg = cfg.replace(devices=devices)
    mesh = distributed.make_mesh(cfg)
    trainer = T.make_trainer(cfg, FakeAutoResetEnv(FAKE_L), mesh)
    init, step = programs.seed_fns(trainer, cfg.num_seeds)
    ts = init(distributed.place(programs.seed_keys(cfg), distributed.replicated(mesh)))
    if num_programs == 2:
        compiled, _ = programs.compile_halves(*programs.seed_halves(trainer, ts), ts)
    else:
        compiled = step.lower(ts).compile()
    metrics = []
    for _ in range(iterations):
        ts, m, _ = compiled(ts)
        metrics.append(jax.device_get(m))
    return ts, metrics, compiled


def two_device_worker() -> None:
    """Runs under XLA_FLAGS=--xla_force_host_platform_device_count=2 (`python -c`)."""
    from tests.ppo.conftest import fake_config

    assert len(jax.devices()) == 2
    base = fake_config()
    cases = {
        "complete_episodes, 2 seeds": base.replace(num_seeds=2),
        "truncate_episodes": base.replace(
            batch_mode="truncate_episodes", train_batch_size=32, bootstrap_truncated=True
        ),
    }
    for name, cfg in cases.items():
        one, m1, _ = _run(cfg, 1)
        two, m2, compiled = _run(cfg, 2)
        # Each device holds half of the envs; params are replicated.
        leaf = jax.tree.leaves(two.env_state)[0]
        assert leaf.sharding.spec == P(None, distributed.AXIS), leaf.sharding
        assert {s.data.shape[1] for s in leaf.addressable_shards} == {cfg.num_envs // 2}
        assert jax.tree.leaves(two.params)[0].sharding.is_fully_replicated
        assert "all-reduce" in compiled.as_text()  # the minibatch gradient mean
        for a, b in zip(jax.tree.leaves(one.params), jax.tree.leaves(two.params), strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
        for it, (a, b) in enumerate(zip(m1, m2, strict=True)):
            for k in a:
                np.testing.assert_allclose(a[k], b[k], rtol=1e-4, atol=1e-6, err_msg=f"{it} {k}")
        np.testing.assert_array_equal(np.asarray(one.env_steps), np.asarray(two.env_steps))
        # The CLI's step as two programs on the 2-device mesh: the same, laid out the same. With
        # 2 seeds only: the batch mode is the rollout's, not the split's; the split's one-seed
        # branch on a mesh is tests/ppo/test_programs.py's.
        if cfg.num_seeds > 1:
            halves, m2h, _ = _run(cfg, 2, num_programs=2)
            for a, b in zip(jax.tree.leaves(two), jax.tree.leaves(halves), strict=True):
                np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
                assert a.sharding.is_equivalent_to(b.sharding, a.ndim)
            for a, b in zip(m2, m2h, strict=True):
                for k in a:
                    np.testing.assert_allclose(a[k], b[k], rtol=1e-5, atol=1e-6, err_msg=k)
        print(f"same on 1 and 2 devices: {name}", flush=True)


@pytest.mark.slow
def test_two_devices_train_like_one():
    # unoptimised XLA: the worker's time is compiles of tiny programs, compared with each other
    env = unoptimised({**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"})
    env["JAX_PLATFORMS"] = "cpu"
    code = "from tests.ppo.test_sharding import two_device_worker; two_device_worker()"
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert proc.stdout.count("same on 1 and 2 devices") == 2, proc.stdout


def test_state_sharding_puts_the_env_axis_on_the_mesh(fake_complete):
    mesh = distributed.make_mesh(fake_complete.config)
    abstract = jax.eval_shape(jax.vmap(fake_complete.trainer.init), jp.zeros((2, 2), jp.uint32))
    shard = T.state_sharding(abstract, mesh, lead=1)
    assert {s.spec for s in jax.tree.leaves(shard.env_state)} == {P(None, "data")}
    assert {s.spec for s in jax.tree.leaves(shard.carry)} == {P(None, None, "data")}
    assert shard.carry_present.spec == P(None, None, "data")
    assert {s.spec for s in jax.tree.leaves((shard.params, shard.opt_state, shard.rng))} == {P()}


@pytest.mark.parametrize(
    "changes, field, allowed",
    [
        ({"devices": 0}, "devices", "None or an int > 0"),
        ({"devices": 1.0}, "devices", "None or an int > 0"),
        ({"devices": 3}, "num_envs", "multiple of devices x processes = 3"),
        ({"devices": 2, "num_processes": 3}, "num_envs", "= 6"),
        ({"devices": 32, "ppo": C.PPOConfig(minibatch_size=48)}, "ppo.minibatch_size", "= 32"),
        ({"num_processes": 0}, "num_processes", "None or an int > 0"),
        ({"process_id": 2, "num_processes": 2}, "process_id", "[0, 2)"),
        ({"process_id": -1}, "process_id", ">= 0"),
        ({"coordinator_address": "localhost"}, "coordinator_address", "'host:port'"),
    ],
)
def test_bad_parallel_fields_name_the_field(changes, field, allowed):
    with pytest.raises(C.ConfigError) as e:
        C.TrainConfig(**changes)
    assert e.value.field == field and allowed in str(e.value)


def test_mesh_checks_the_local_devices():
    n = len(jax.local_devices())
    with pytest.raises(C.ConfigError, match=rf"devices must be None or an int in \[1, {n}\]"):
        distributed.make_mesh(C.TrainConfig(devices=n + 1, num_envs=32 * (n + 1)))
    mesh = distributed.make_mesh(C.TrainConfig())  # None: all of them
    assert mesh.axis_names == (distributed.AXIS,) and mesh.size == n


def test_devices_is_a_flag(capsys):
    assert train_cli.parse(["--devices", "1"]).config.devices == 1
    assert train_cli.parse([]).config.devices is None
    with pytest.raises(SystemExit):
        train_cli.parse(["--help"])
    assert "--devices" in capsys.readouterr().out
