"""Where a number came from: device, library versions, command and commit, for result files."""

from __future__ import annotations

import importlib.metadata
import json
import os
import re
import subprocess
import sys

import jax

from uav_rl.runs.files import write_atomic

_PACKAGES = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "flax", "optax", "orbax-checkpoint", "numpy")


def device_name() -> str:
    """The first JAX device's kind, e.g. 'NVIDIA H100 80GB HBM3' or 'cpu'."""
    return jax.devices()[0].device_kind


def device_slug() -> str:
    """A short file-name form of the device: 'h100', 'h200', 'cpu', ..."""
    kind = device_name().lower()
    match = re.search(r"\b([a-z]\d{2,4}[a-z]?)\b", kind)
    if jax.devices()[0].platform == "cpu":
        return "cpu"
    return match.group(1) if match else re.sub(r"[^a-z0-9]+", "_", kind).strip("_")


def versions(packages: tuple[str, ...] = _PACKAGES) -> dict[str, str]:
    """Installed versions of `packages` (those installed), and Python's."""
    out = {"python": sys.version.split()[0]}
    for name in packages:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            pass
    return out


def commit() -> str:
    """The git commit of the working tree (UAV_RL_COMMIT where the tree travels without .git)."""
    if os.environ.get("UAV_RL_COMMIT"):
        return os.environ["UAV_RL_COMMIT"]
    try:
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        return subprocess.check_output(
            ["git", "rev-parse", "HEAD"], cwd=root, stderr=subprocess.DEVNULL, text=True
        ).strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def provenance() -> dict:
    """Device, versions, command line and commit of this process."""
    devices = jax.devices()
    return {
        "device": device_name(),
        "platform": devices[0].platform,
        "device_count": len(devices),
        "versions": versions(),
        "command": " ".join([os.path.basename(sys.executable), *sys.argv]),
        "commit": commit(),
    }


def write_result(path: str, result: dict) -> None:
    """`result` as indented JSON at `path` (folders made), atomically (`runs.files.write_atomic`),
    so a benchmark cut off mid-write keeps its previous file."""
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    write_atomic(path, json.dumps(result, indent=2, default=str) + "\n")
