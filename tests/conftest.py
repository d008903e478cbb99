"""Shared fixtures: one env and one set of compiled functions for the whole session (XLA compiles
of MJX code are the slow part of this suite on a 2-core CPU)."""

import os

import jax
import pytest

import uav_rl


@pytest.fixture(scope="session")
def env():
    return uav_rl.make_env()


@pytest.fixture(scope="session")
def test_env():
    return uav_rl.make_env(split="test")


@pytest.fixture(scope="session")
def jit_reset(env):
    return jax.jit(env.reset)


@pytest.fixture(scope="session")
def jit_step(env):
    return jax.jit(env.step)


@pytest.fixture(scope="session")
def batch_fns(env):
    """vmapped auto-reset reset/step, jitted once."""
    wrapped = uav_rl.AutoReset(env)
    return jax.jit(jax.vmap(wrapped.reset)), jax.jit(jax.vmap(wrapped.step))


@pytest.fixture(scope="module")
def cache_env(tmp_path_factory):
    """Environment for subprocesses that share a persistent XLA cache (one per test module),
    so that only a module's first run compiles."""
    cache = tmp_path_factory.mktemp("xla_cache")
    return {
        **os.environ,
        "JAX_COMPILATION_CACHE_DIR": str(cache),
        "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
        "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "0",
    }
