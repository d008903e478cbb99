"""A persistent XLA compilation cache for the command-line tools, on by default.

The second `python -m uav_rl.train` (or `evaluate`) of the same configuration loads its
compiled programs from disk instead of compiling them again. The cache lives in
`$XDG_CACHE_HOME/uav_rl/jax` (default `~/.cache/uav_rl/jax`); JAX keys every entry by the
program, the JAX/XLA version and the device, so a stale entry is never used for another.

    UAV_RL_COMPILE_CACHE=0        turn it off (also `python -m uav_rl.train --no-compile-cache`)
    UAV_RL_COMPILE_CACHE=DIR      use DIR instead
    JAX_COMPILATION_CACHE_DIR=DIR JAX's own setting wins when given

Importing `uav_rl` as a library changes nothing: only the CLIs call `enable()`.
"""

from __future__ import annotations

import os
import pathlib
import sys

import jax

ENV = "UAV_RL_COMPILE_CACHE"
OFF = ("0", "off", "false", "no")
MIN_COMPILE_S = 1.0
"""Programs that compile faster than this are not worth a disk entry."""


def default_dir() -> pathlib.Path:
    base = os.environ.get("XDG_CACHE_HOME") or pathlib.Path.home() / ".cache"
    return pathlib.Path(base) / "uav_rl" / "jax"


def enable(on: bool = True) -> pathlib.Path | None:
    """Turns the persistent cache on (unless `on` is False or UAV_RL_COMPILE_CACHE is 0) and
    returns its directory, or None when it is off or its directory cannot be made."""
    value = os.environ.get(ENV, "").strip()
    if not on or value.lower() in OFF:
        return None
    if jax.config.jax_compilation_cache_dir:  # JAX_COMPILATION_CACHE_DIR or the caller's own
        return pathlib.Path(jax.config.jax_compilation_cache_dir)
    path = pathlib.Path(value) if value else default_dir()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        print(f"uav_rl: compilation cache off ({path}: {e.strerror})", file=sys.stderr)
        return None
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_S)
    return path
