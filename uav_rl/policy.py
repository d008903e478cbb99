"""A trained policy as a function: `load_policy(run_dir)(obs, key) -> action`.

The policy sees the observation dict of one env (depth (H, W), heading (), distance ()) and
returns an int32 action (); it is jitted and works under `jax.vmap`. Deterministic (argmax of
the logits) by default; `deterministic=False` samples, as RLlib's `compute_action` did by
default.
"""

from __future__ import annotations

import json
import pathlib
from collections.abc import Callable

import jax

from uav_rl.ppo import checkpoint
from uav_rl.ppo import networks as nets
from uav_rl.ppo.config import PPOConfig, TrainConfig

Policy = Callable[[dict[str, jax.Array], jax.Array], jax.Array]


def make_policy(
    networks: nets.Networks,
    params: nets.Params,
    ppo: PPOConfig,
    deterministic: bool = True,
) -> Policy:
    """`policy(obs, key) -> action` () int32 for the params of one run (no seed axis)."""

    def policy(obs: dict[str, jax.Array], key: jax.Array) -> jax.Array:
        logits = networks.logits(params, nets.flatten_obs(obs, ppo.distance_scale_m))
        return nets.sample_action(key, logits, deterministic)

    return jax.jit(policy)


def load_config(run_dir: str | pathlib.Path) -> TrainConfig:
    """The run's `TrainConfig` from its config.json."""
    record = json.loads((pathlib.Path(run_dir) / "config.json").read_text())
    return TrainConfig.from_dict(record["train"])


def load_params(run_dir: str | pathlib.Path, seed_index: int = 0, step: int | None = None):
    """Params of run `seed_index` (0 .. num_seeds - 1) from the newest checkpoint (or `step`)."""
    params, _ = checkpoint.restore_params(pathlib.Path(run_dir) / "checkpoints", step)
    num_seeds = jax.tree.leaves(params)[0].shape[0]
    if not 0 <= seed_index < num_seeds:
        raise ValueError(f"seed_index must be in [0, {num_seeds}); got {seed_index}")
    return jax.tree.map(lambda x: x[seed_index], params)


def load_policy(
    run_dir: str | pathlib.Path,
    *,
    deterministic: bool = True,
    seed_index: int = 0,
    step: int | None = None,
) -> Policy:
    """The jitted `policy(obs, key) -> action` of a run directory written by `uav_rl.train`."""
    config = load_config(run_dir)
    params = load_params(run_dir, seed_index, step)
    num_actions = params["policy"][f"Dense_{len(config.ppo.hidden_sizes)}"]["bias"].shape[0]
    networks = nets.make_networks(num_actions, config.ppo.hidden_sizes)
    return make_policy(networks, params, config.ppo, deterministic)
