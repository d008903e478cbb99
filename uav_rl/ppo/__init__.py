"""PPO for the navigation task: RLlib 1.x's algorithm (the paper's `PPOTrainer`) in JAX.

- `config`: `PPOConfig` / `TrainConfig` and the `paper`, `fast`, `worlds` and `camera` presets.
- `networks`: separate policy and value networks over the flat observation (depth raveled,
  heading rad, distance / 30 m): MLPs, or with the cnn encoder conv layers over the depth
  image before the MLP layers; with `memory` gru a GRU cell between each network's hidden
  layers and its output (`RecurrentNetworks`); categorical policy.
- `losses`: RLlib's surrogate + KL penalty + clipped value loss - entropy, adaptive KL; of
  whole sequences for networks with memory (`sequence_loss`).
- `gae`: GAE as a reverse scan.
- `state`: the static `Learner` bundle, `TrainState`, `Transition` (its outcome fields from
  `uav_rl.task.OUTCOMES`), `Rollout`.
- `acting`: the rollout; `learning`: GAE, SGD and the learn step.
- `train`: `make_train(config)(key)` (a whole run, vmappable over seeds) and
  `make_trainer(config)` (`init` / `iteration` for a driver); batching modes in its docstring.
- `programs`: the jitted per-seed programs a run compiles (`seed_fns`, `seed_halves`,
  `compile_halves`).
- `distributed`: the device mesh and multi-host start-up; `curves`: the training plots.

The run directory (files, checkpoints, the loop, evaluation, policies) is `uav_rl.runs`.
"""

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
