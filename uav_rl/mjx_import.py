"""Imports `mujoco.mjx` without its notice about the optional Warp backend.

mujoco-mjx prints `Failed to import warp: No module named 'warp'` (and the same for
`mujoco_warp`) on stdout at import when the optional `warp-lang` package is absent. That is
not an error for us (we use the JAX backend), but it reads like one at the top of every CLI's
output and in every notebook. This module imports `mujoco.mjx` once with stdout captured and
drops exactly those lines; anything else printed (a warp that is installed but fails to load,
for example) is printed as it was.
"""

from __future__ import annotations

import contextlib
import io
import re
import sys

_ABSENT = re.compile(
    r"^Failed to import (mujoco_)?warp: No module named '(warp|mujoco_warp)[\w.]*'$"
)


def without_notice(text: str) -> str:
    """`text` without the lines that only say the optional Warp packages are not installed."""
    return "".join(ln for ln in text.splitlines(keepends=True) if not _ABSENT.match(ln.rstrip()))


def import_mjx():
    """`mujoco.mjx`, imported with the optional-Warp notice dropped."""
    if "mujoco.mjx" in sys.modules:
        return sys.modules["mujoco.mjx"]
    captured = io.StringIO()
    with contextlib.redirect_stdout(captured):
        from mujoco import mjx
    sys.stdout.write(without_notice(captured.getvalue()))
    return mjx


mjx = import_mjx()
