"""Shared fixtures: one env and one set of compiled functions for the whole session (XLA compiles
of MJX code are the slow part of this suite on a 2-core CPU)."""

import atexit
import os
import shutil
import tempfile

# in-process CLIs keep no compiled programs in the user's cache (tests/test_compile_cache.py)
os.environ.setdefault("UAV_RL_COMPILE_CACHE", "0")
# one persistent XLA cache for the whole session, in-process and in every subprocess it starts:
# a program that several tests compile (the fast preset's step, an evaluation) compiles once.
# It lives in a temporary directory removed at exit, never in the user's cache.
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    _XLA_CACHE = tempfile.mkdtemp(prefix="uav_rl-tests-xla-")
    atexit.register(shutil.rmtree, _XLA_CACHE, ignore_errors=True)
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _XLA_CACHE
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.2")
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")

import jax  # noqa: E402
import pytest  # noqa: E402

import uav_rl  # noqa: E402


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


@pytest.fixture(scope="session")
def cache_env():
    """Environment for subprocesses: this process's, whose persistent XLA cache (above) the
    whole session shares, so that only the first run of a configuration compiles."""
    return dict(os.environ)


UNOPTIMISED_XLA = "--xla_backend_optimization_level=0"
"""XLA flag for a process whose time is mostly compiles of programs that run briefly: LLVM
unoptimised, they compile in about half the time (and run a few times slower). Only where
results are compared with others of the same flag or with nothing: they may round otherwise
than optimised code's, so never against recorded figures (tests/test_behaviour.py)."""


UNOPTIMISED_OPTIONS = {"xla_backend_optimization_level": 0}
"""`UNOPTIMISED_XLA` as `jax.jit(..., compiler_options=...)`, for one program in process."""


def unoptimised(env: dict) -> dict:
    """`env` (a subprocess's environment) with `UNOPTIMISED_XLA` added to its XLA_FLAGS."""
    return {**env, "XLA_FLAGS": f"{env.get('XLA_FLAGS', '')} {UNOPTIMISED_XLA}".strip()}


def train_in_background(args, env, result):
    """For a fixture to `yield from`: starts `python -m uav_rl.train ARGS` with `env`, yields a
    function that waits for it to succeed and returns `result` (e.g. its run directory), and
    kills it at teardown if it still runs."""
    import subprocess
    import sys

    proc = subprocess.Popen(
        [sys.executable, "-m", "uav_rl.train", *map(str, args)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )

    def finished():
        _, err = proc.communicate(timeout=600)
        assert proc.returncode == 0, err[-3000:]
        return result

    yield finished
    if proc.poll() is None:
        proc.kill()
        proc.communicate()


HEAVY_FIRST = (
    "tests/test_behaviour.py",
    "tests/runs/test_kill_resume.py",
    "tests/test_notebooks.py",
    "tests/ppo/test_distributed.py",
    "tests/ppo/test_learning.py",
    "tests/test_cnn_run.py",
    "tests/ppo/test_programs.py",
    "tests/test_train_cli.py",
    "tests/test_env_batch.py",
    "tests/ppo/test_sharding.py",
    "tests/test_gru_run.py",
    "tests/test_dynamics_randomization.py",
    "tests/test_world_mixture.py",
)
"""The modules that take longest on a 2-core CPU (minutes each), run first: with
`pytest -n 2 --dist loadfile` (CI, the README) a worker that draws one of them early leaves the
many short modules to fill in beside it, instead of one long module ending the run alone."""


def pytest_collection_modifyitems(session, config, items):
    rank = {path: i for i, path in enumerate(HEAVY_FIRST)}
    items.sort(key=lambda item: rank.get(item.nodeid.split("::")[0], len(rank)))  # stable
