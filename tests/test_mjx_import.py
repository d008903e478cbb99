"""`import uav_rl` keeps MJX's optional-Warp notice out of the output, and only that."""

import subprocess
import sys

from uav_rl.mjx_import import without_notice


def test_import_prints_nothing():
    out = subprocess.run(
        [sys.executable, "-c", "import uav_rl"], capture_output=True, text=True, check=True
    )
    assert "warp" not in (out.stdout + out.stderr).lower(), out


def test_only_the_not_installed_notice_is_dropped():
    text = (
        "Failed to import warp: No module named 'warp'\n"
        "Failed to import mujoco_warp: No module named 'warp'\n"
        "Failed to import warp: CUDA driver version is insufficient\n"
        "something else\n"
    )
    assert without_notice(text) == (
        "Failed to import warp: CUDA driver version is insufficient\nsomething else\n"
    )
