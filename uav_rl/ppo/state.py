"""The learner's data: the static bundle its functions are built over (`Learner`), the state a
run carries from iteration to iteration (`TrainState`) and what a rollout samples
(`Transition`, `Rollout`).

A checkpoint restores a `TrainState` by key path, so the field names and their order of these
pytrees are part of the checkpoint format.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import optax
from flax import struct
from jax.sharding import Mesh

from uav_rl.env import State
from uav_rl.ppo import networks as nets
from uav_rl.ppo.config import TrainConfig
from uav_rl.task import OUTCOMES

STOP_REASONS = ("running", "goal_rate", "max_iterations", "max_env_steps", "max_train_s")
"""`TrainState.stop_code` indexes this. The first four are decided on the device after each
iteration (`learning.stop_code_for`); max_train_s, a wall-clock limit, by the loop that drives
the iterations (`runs/loop.py`)."""

Transition = NamedTuple(
    "Transition",
    [
        ("obs", jax.Array),  # (R, N, D) flat observation the action was chosen on
        ("action", jax.Array),  # (R, N) int32
        ("logits", jax.Array),  # (R, N, A) behaviour policy's logits
        ("value", jax.Array),  # (R, N) value when sampled
        ("reward", jax.Array),  # (R, N) raw env reward
        ("done", jax.Array),  # (R, N) 1.0 on an episode's last step
        ("trunc_value", jax.Array),  # (R, N) V(final obs) at a bootstrapped truncation, else 0
        ("ep_return", jax.Array),  # (R, N) the finished episode's return at a done step, else 0
        ("ep_length", jax.Array),  # (R, N) its length (steps) at a done step, else 0
        *((name, jax.Array) for name in OUTCOMES),  # (R, N) 1.0 where it ended so, else 0
    ],
)
Transition.__doc__ = """Per-step rollout data; every field has leading axes [R, N] (rows, envs).
After the per-step fields, one float32 field per outcome of `uav_rl.task.OUTCOMES` (goal,
collision, timeout, nonfinite): 1.0 on the step that ended the episode that way."""


class Rollout(NamedTuple):
    """One iteration's samples."""

    env_state: State  # (N,) env states after the last step
    buffer: Transition  # [R, N]
    mask: jax.Array  # (R, N) bool, the steps the loss sees
    last_value: jax.Array  # (N,) bootstrap value after the last row (truncate_episodes)
    carry: Transition  # [C, N] the next iteration's carry rows
    carry_present: jax.Array  # (C, N) bool
    env_steps: jax.Array  # () int32, env steps taken (all envs)
    hidden: nets.Hidden | None = None  # (N, G) each, the GRU states after the last row
    # (`PPOConfig.memory`; None without)


@struct.dataclass
class TrainState:
    params: nets.Params  # {"policy", "value"} flax params
    opt_state: optax.OptState
    env_state: State  # (N,) AutoReset env states
    carry: Transition  # [C, N] steps of each env's unfinished episode (complete_episodes)
    carry_present: jax.Array  # (C, N) bool, which carry rows hold such steps
    rng: jax.Array  # (2,) uint32
    iteration: jax.Array  # () int32, iterations done
    env_steps: jax.Array  # () int32, env steps sampled so far (all envs)
    kl_coeff: jax.Array  # () float32, current KL penalty weight
    streak: jax.Array  # () int32, consecutive iterations with goal rate > stop_goal_rate
    stop_code: jax.Array  # () int32, index into STOP_REASONS; > 0 once stopped
    hidden: nets.Hidden | None = None  # {"policy", "value"} (N, G) GRU states the next step
    # starts from (`PPOConfig.memory` gru; None without, which adds no leaf to a checkpoint)


@struct.dataclass
class Learner:
    """What the learner's functions (`acting`, `learning`, `train`) are built over for one run:
    static, no arrays (every field `pytree_node=False`)."""

    config: TrainConfig = struct.field(pytree_node=False)
    networks: nets.Networks = struct.field(pytree_node=False)
    env: Any = struct.field(pytree_node=False)  # AutoReset (or an env with its info contract)
    optimizer: optax.GradientTransformation = struct.field(pytree_node=False)
    mesh: Mesh | None = struct.field(pytree_node=False)  # None: no sharding constraints
    carry_rows: int = struct.field(pytree_node=False)  # C
    new_rows: int = struct.field(pytree_node=False)  # T_max, rows sampled at most per iteration
    rows: int = struct.field(pytree_node=False)  # R = C + T_max

    @property
    def num_envs(self) -> int:
        return self.config.num_envs

    @property
    def obs_size(self) -> int:
        return self.env.config.obs_size
