"""PPO for the navigation task (RLlib 1.x's algorithm, in JAX)."""

from uav_rl.ppo.config import PPOConfig, TrainConfig, fast, paper, preset
from uav_rl.ppo.train import Trainer, TrainState, make_train, make_trainer

__all__ = [
    "PPOConfig",
    "TrainConfig",
    "TrainState",
    "Trainer",
    "fast",
    "make_train",
    "make_trainer",
    "paper",
    "preset",
]
