"""PPO for the navigation task: RLlib 1.x's algorithm (the paper's `PPOTrainer`) in JAX.

- `config`: `PPOConfig` / `TrainConfig` and the `paper` and `fast` presets (measurements in
  their docstrings).
- `networks`: separate policy and value MLPs over the flat observation (depth raveled,
  heading rad, distance / 30 m), categorical policy.
- `losses`: RLlib's surrogate + KL penalty + clipped value loss - entropy, adaptive KL.
- `gae`: GAE as a reverse scan.
- `train`: `make_train(config)(key)` (a whole run, vmappable over seeds) and
  `make_trainer(config)` (`init` / `iteration` for a driver); batching modes in its docstring.
- `checkpoint`: orbax checkpoints that resume a run exactly.
- `runner`: the run directory (metrics.jsonl, checkpoints, eval.json, curves.png);
  `curves`: the plots; `cli`: one-line flag errors for `python -m uav_rl.train` / `evaluate`.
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
