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
