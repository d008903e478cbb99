"""uav_rl: a JAX-native UAV motion-planning simulator (MuJoCo MJX) and PPO trainer."""

# first, so that no later import prints MJX's notice about its optional Warp backend
from uav_rl.mjx_import import mjx as _mjx  # noqa: F401

# isort: split

from uav_rl.baselines import greedy_policy, oracle_policy
from uav_rl.config import EnvConfig
from uav_rl.env import AutoReset, Env, State, make_env
from uav_rl.evaluation import run_episodes, spl, summarize, wilson_interval
from uav_rl.planner import shortest_path_length
from uav_rl.runs.policies import load_policy, make_env_for
from uav_rl.worlds import FAMILIES, World, WorldConfig

__all__ = [
    "AutoReset",
    "Env",
    "EnvConfig",
    "FAMILIES",
    "State",
    "World",
    "WorldConfig",
    "greedy_policy",
    "load_policy",
    "make_env",
    "make_env_for",
    "oracle_policy",
    "run_episodes",
    "shortest_path_length",
    "spl",
    "summarize",
    "wilson_interval",
]

try:  # Gymnasium (>= 1.1) is optional: where it is installed, register "uav_rl/OpenSpace-v0".
    from uav_rl.gym_env import register as _register_gym
except ImportError as err:  # the `gym` extra is not installed
    if not (err.name or "").startswith("gymnasium"):
        raise
else:
    _register_gym()
