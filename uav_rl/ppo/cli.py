"""The command-line kit moved to `uav_rl.cli`; this module re-exports what other modules still
import from here."""

# renovation: remove once callers move
from uav_rl.cli.runs import ConfigFileError, read_config_file  # noqa: F401
from uav_rl.evaluation import EVAL_KEY  # noqa: F401
