"""The CLIs' persistent compilation cache: where it goes, how it is turned off, and that JAX
writes compiled programs into it. Each case runs in a fresh interpreter (JAX's cache settings
are process-wide)."""

import json
import os
import subprocess
import sys

SCRIPT = """
import json, os, jax, jax.numpy as jp
from uav_rl import compile_cache
path = compile_cache.enable(os.environ.get("ON", "1") == "1")
out = {"path": None if path is None else str(path), "jax_dir": jax.config.jax_compilation_cache_dir}
if path is not None:
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)  # cache even tiny ones
    jax.jit(lambda x: jp.sin(x) * 3)(jp.ones(7)).block_until_ready()
print(json.dumps(out))
"""


def _run(env: dict) -> dict:
    base = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_", "UAV_RL_"))}
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT], env={**base, **env}, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_default_dir_is_the_user_cache_and_receives_programs(tmp_path):
    r = _run({"XDG_CACHE_HOME": str(tmp_path), "JAX_PLATFORMS": "cpu"})
    cache = tmp_path / "uav_rl" / "jax"
    assert r == {"path": str(cache), "jax_dir": str(cache)}
    assert any(cache.iterdir()), "no compiled program was written"


def test_turned_off_by_the_variable_or_the_flag(tmp_path):
    for env in ({"UAV_RL_COMPILE_CACHE": "0"}, {"ON": "0"}):
        r = _run({"XDG_CACHE_HOME": str(tmp_path), "JAX_PLATFORMS": "cpu", **env})
        assert r == {"path": None, "jax_dir": None}
    assert not (tmp_path / "uav_rl").exists()


def test_a_directory_given_and_jax_own_setting_win(tmp_path):
    mine, jaxs = tmp_path / "mine", tmp_path / "jaxs"
    r = _run({"UAV_RL_COMPILE_CACHE": str(mine), "JAX_PLATFORMS": "cpu"})
    assert r["path"] == str(mine) and any(mine.iterdir())
    r = _run(
        {
            "UAV_RL_COMPILE_CACHE": str(mine),
            "JAX_COMPILATION_CACHE_DIR": str(jaxs),
            "JAX_PLATFORMS": "cpu",
        }
    )
    assert r == {"path": str(jaxs), "jax_dir": str(jaxs)}


PARALLEL = """
import json, os, jax, jax.numpy as jp
from uav_rl import compile_cache
on = compile_cache.parallel_compile()
jax.jit(lambda x: jp.sin(x) * 3)(jp.ones(7)).block_until_ready()  # XLA accepts the flags
print(json.dumps({"on": on, "flags": os.environ.get("XLA_FLAGS")}))
"""


def test_parallel_compile_is_added_once_and_yields_to_the_user():
    flag = "--xla_gpu_enable_llvm_module_compilation_parallelism"
    cases = [
        ({}, True, f"{flag}=true"),
        ({"XLA_FLAGS": "--xla_dump_hlo_as_text"}, True, f"--xla_dump_hlo_as_text {flag}=true"),
        ({"UAV_RL_PARALLEL_COMPILE": "0"}, False, None),
        ({"XLA_FLAGS": f"{flag}=false"}, False, f"{flag}=false"),
        ({"XLA_FLAGS": f"{flag}=false {flag}=1", "UAV_RL_PARALLEL_COMPILE": "0"}, True, None),
    ]
    for env, on, flags in cases:
        base = {k: v for k, v in os.environ.items() if not k.startswith(("XLA_", "UAV_RL_"))}
        out = subprocess.run(
            [sys.executable, "-c", PARALLEL],
            env={**base, "JAX_PLATFORMS": "cpu", **env},
            capture_output=True,
            text=True,
        )
        assert out.returncode == 0, (env, out.stderr)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        assert r["on"] is on, env
        assert r["flags"] == (flags if flags is not None else env.get("XLA_FLAGS")), env
