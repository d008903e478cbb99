"""uav_rl: a JAX-native UAV motion-planning simulator (MuJoCo MJX) and PPO trainer."""

from uav_rl.config import EnvConfig
from uav_rl.env import AutoReset, Env, State, make_env

__all__ = ["AutoReset", "Env", "EnvConfig", "State", "make_env"]
