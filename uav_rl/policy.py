"""Moved to `uav_rl.runs.policies` (run directories, shipped policies and policy sources).

renovation: remove once callers move (uav_rl/__init__.py, uav_rl/export.py, uav_rl/plotting.py,
uav_rl/ppo/cli.py, experiments/, tests outside tests/ppo and tests/runs).
"""

# ruff: noqa: F401  renovation: remove once callers move
from uav_rl.runs.policies import (
    PRETRAINED,
    ActParams,
    Policy,
    act_fn,
    act_params,
    load_config,
    load_env_config,
    load_params,
    load_policy,
    make_env_for,
    make_policy,
    pretrained_names,
    resolve_run,
)
