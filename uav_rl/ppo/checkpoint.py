"""Moved to `uav_rl.runs.checkpoint` (checkpoints are run-directory I/O).

renovation: remove once callers move (uav_rl/train.py, uav_rl/export.py, uav_rl/ppo/cli.py,
experiments/, tests outside tests/ppo and tests/runs).
"""

from uav_rl.runs.checkpoint import (  # noqa: F401  renovation: remove once callers move
    LAYOUT,
    PACKED,
    RESULT_NEUTRAL,
    RESUMABLE_LIMITS,
    STATE,
    TMP_SUFFIX,
    IncompatibleCheckpoint,
    _flat,
    check_fingerprint,
    clean_unfinished,
    fingerprint,
    latest_step,
    manager,
    restore,
    restore_arrays,
    restore_params,
    save,
)
