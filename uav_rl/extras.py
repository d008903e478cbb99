"""The optional parts of uav_rl and the extra that installs each: a missing one is one
`MissingExtra` error that says what to install, never a traceback or a silent substitute.

| extra | brings | for |
|---|---|---|
| `gym` | gymnasium | `gymnasium.make("uav_rl/OpenSpace-v0")`, `uav_rl.gym_env` |
| `brax` | brax | `uav_rl.brax_env` (brax's trainers) |
| `render` | imageio, imageio-ffmpeg, pillow | `python -m uav_rl.render` videos (MP4, GIF) |
| `export` | jax2onnx, onnx, onnxruntime | `python -m uav_rl.export` (ONNX) |
| `tensorboard` | tensorboardX | `python -m uav_rl.train --tensorboard` |
| `ros2` | cyclonedds, mcap, mcap-ros2-support | `python -m uav_rl.ros2`, `uav_rl.record` |
"""

from __future__ import annotations

import importlib
from types import ModuleType

EXTRAS: dict[str, tuple[str, ...]] = {
    "gym": ("gymnasium",),
    "brax": ("brax",),
    "render": ("imageio", "imageio_ffmpeg", "PIL"),
    "export": ("jax2onnx", "onnx", "onnxruntime"),
    "tensorboard": ("tensorboardX",),
    "ros2": ("cyclonedds", "mcap", "mcap_ros2"),
}
"""{extra: the modules it installs}, as pyproject.toml's optional dependencies."""


class MissingExtra(ImportError):
    """An optional dependency is not installed; the message names the extra that brings it."""


def install_hint(extra: str) -> str:
    return f"pip install 'uav_rl[{extra}]' (in a clone: pip install -e '.[{extra}]')"


def missing(extra: str, what: str, error: ImportError) -> MissingExtra:
    """The `MissingExtra` for an ImportError met while importing `what`'s dependencies."""
    name = error.name or str(error)
    return MissingExtra(
        f"{what} needs {name}, which is not installed: {install_hint(extra)}", name=name
    )


def require(extra: str, what: str, *modules: str) -> list[ModuleType]:
    """Imports `modules` (default: all of the extra's) and returns them, or raises
    `MissingExtra`: "WHAT needs MODULE, which is not installed: pip install 'uav_rl[EXTRA]'"."""
    if extra not in EXTRAS:
        raise ValueError(f"extra must be one of {sorted(EXTRAS)}; got {extra!r}")
    out = []
    for name in modules or EXTRAS[extra]:
        try:
            out.append(importlib.import_module(name))
        except ImportError as e:
            raise missing(extra, what, e) from e
    return out
