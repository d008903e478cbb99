"""Data-parallel training over devices and hosts: `jax.distributed` start-up, the 1-D device
mesh, and putting host values onto it.

The parallel envs are split over the mesh axis `AXIS` ("data"): the env state, the rollout
buffer and the carried episode steps keep their env axis there, while the parameters,
optimizer state, RNG and counters are replicated (`train.state_sharding`). The iteration is
one jitted program that XLA partitions (GSPMD) along that layout; `make_trainer(config, env,
mesh)` pins the layout inside it: each device steps its own envs, the train batch is gathered
onto every device once an iteration, every SGD minibatch is split over the devices, and the
minibatch's gradient mean becomes an all-reduce. The program computes what it computes on one
device (the same minibatches of the same global batch), up to the order of float sums.

Multi-host: every process runs the same program on `devices` local devices of its own; the
mesh spans all processes, so each host steps num_envs / processes of the envs. Process 0
writes the run directory (config, metrics, eval, plots); orbax checkpoints are written by all
processes together (each its own env shards, process 0 the metadata and the commit), so the
run directory must be on a file system all hosts see. A run resumes on the same topology.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import jax
import numpy as np
from jax.sharding import AxisType, Mesh, NamedSharding, PartitionSpec

from uav_rl.ppo.config import ConfigError, TrainConfig

AXIS = "data"
"""The mesh axis the envs (and each SGD minibatch) are split over."""

ENV_VARS = {
    "coordinator_address": ("UAV_RL_COORDINATOR", "JAX_COORDINATOR_ADDRESS"),
    "num_processes": ("UAV_RL_NUM_PROCESSES", "JAX_NUM_PROCESSES"),
    "process_id": ("UAV_RL_PROCESS_ID", "JAX_PROCESS_ID"),
}
"""Where a `TrainConfig` process field left None is read from, first match first."""


def process_settings(config: TrainConfig, environ: Mapping[str, str] = os.environ) -> dict:
    """{coordinator_address, num_processes, process_id}: each from `config`, else the first set
    variable of `ENV_VARS`, else None. A malformed variable raises ConfigError naming it."""
    out: dict[str, Any] = {}
    for field, names in ENV_VARS.items():
        value = getattr(config, field)
        for name in names:
            if value is not None or not environ.get(name):
                continue
            value = environ[name]
            if field != "coordinator_address":
                if not value.strip().isdigit():
                    raise ConfigError("environment", name, "an int >= 0", value)
                value = int(value)
        out[field] = value
    # Validated as a whole, e.g. a process id from the environment against a flag's count.
    TrainConfig(**out)
    return out


def initialize(config: TrainConfig, environ: Mapping[str, str] = os.environ) -> bool:
    """Starts `jax.distributed` if `process_settings` name a job of more than one process
    (before any JAX computation; once per process). Returns whether this is a multi-process job."""
    s = process_settings(config, environ)
    if jax.distributed.is_initialized():
        return True
    if s["num_processes"] in (None, 1) and s["coordinator_address"] is None:
        return False
    missing = [f for f, v in s.items() if v is None]
    if missing:
        raise ConfigError(
            "TrainConfig",
            missing[0],
            f"set (flag or ${ENV_VARS[missing[0]][0]}) for multi-host",
            None,
        )
    if s["num_processes"] == 1:
        return False
    jax.distributed.initialize(**s)
    # Host-local work (building the env's MJX model, evaluation) goes to this host's first
    # device; JAX's default is the job's first device, which only process 0 can address.
    jax.config.update("jax_default_device", jax.local_devices()[0])
    return True


def make_mesh(config: TrainConfig) -> Mesh:
    """The 1-D mesh over the first `config.devices` (None: all) local devices of every process,
    process by process. Raises ConfigError if there are fewer local devices, or if num_envs or
    ppo.minibatch_size does not split evenly over the mesh."""
    local = len(jax.local_devices())
    d = local if config.devices is None else config.devices
    if not 1 <= d <= local:
        raise ConfigError(
            "TrainConfig", "devices", f"None or an int in [1, {local}] (the local devices)", d
        )
    by_process = sorted(jax.devices(), key=lambda x: (x.process_index, x.id))
    devices = [
        x
        for p in range(jax.process_count())
        for x in [x for x in by_process if x.process_index == p][:d]
    ]
    total = len(devices)
    where = f"a multiple of {total} ({d} devices x {jax.process_count()} processes)"
    if config.num_envs % total:
        raise ConfigError("TrainConfig", "num_envs", where, config.num_envs)
    if config.ppo.minibatch_size % total:
        raise ConfigError("TrainConfig", "ppo.minibatch_size", where, config.ppo.minibatch_size)
    return Mesh(np.array(devices), (AXIS,), axis_types=(AxisType.Auto,))


def setup(config: TrainConfig) -> Mesh:
    """`initialize`, then `make_mesh`: what a training process does first."""
    initialize(config)
    return make_mesh(config)


def is_main_process() -> bool:
    """Process 0 writes the run directory and logs."""
    return jax.process_index() == 0


def replicated(mesh: Mesh) -> NamedSharding:
    return NamedSharding(mesh, PartitionSpec())


def constrain(mesh: Mesh | None, spec: PartitionSpec, tree: Any) -> Any:
    """`tree`'s leaves constrained to `spec` on `mesh` inside a traced function; no-op without a
    mesh (wherever JAX puts the arrays)."""
    if mesh is None:
        return tree
    return jax.lax.with_sharding_constraint(tree, NamedSharding(mesh, spec))


def place(tree: Any, shardings: Any) -> Any:
    """`tree` with each leaf on its sharding. A leaf already a `jax.Array` with that sharding is
    kept; any other (NumPy, a single-device array) must hold the whole value, the same in every
    process, and each process puts its own devices' parts."""

    def put(x, sharding):
        if isinstance(x, jax.Array) and x.sharding == sharding:
            return x
        if isinstance(x, jax.Array) and x.is_fully_addressable and sharding.is_fully_addressable:
            return jax.device_put(x, sharding)
        host = np.asarray(x)
        return jax.make_array_from_callback(host.shape, sharding, lambda idx: host[idx])

    return jax.tree.map(put, tree, shardings)
