"""A trained policy as a function: `load_policy(run_dir)(obs, key) -> action`, and the env it
was trained on: `make_env_for(run_dir, **overrides)`. Wherever a run directory goes, the name of
a policy shipped in the package does too: `pretrained:fast` (the paper world), `pretrained:random`
(a new random world every episode).

The policy sees the observation dict of one env (depth (H, W), heading (), distance (), and
prev_action (A,) where the run's env observes it) and returns an int32 action (); it is jitted
and works under `jax.vmap`. Deterministic (argmax of the logits) by default;
`deterministic=False` samples, as RLlib's `compute_action` did by default.
"""

from __future__ import annotations

import functools
import importlib.resources
import json
import pathlib
from collections.abc import Callable

import jax
import jax.numpy as jp
from flax import struct

from uav_rl.config import EnvConfig
from uav_rl.env import Env, make_env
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


@struct.dataclass
class ActParams:
    """A policy's network params and its mode as data (`deterministic`: bool ()), for
    `act_fn(networks, ppo)`: one compiled rollout then serves every policy, seed and mode."""

    net: nets.Params
    deterministic: jax.Array


def act_params(params: nets.Params, deterministic: bool = True) -> ActParams:
    return ActParams(params, jp.asarray(deterministic, bool))


@functools.lru_cache(maxsize=32)
def act_fn(networks: nets.Networks, ppo: PPOConfig, deterministic: bool = True):
    """`act(state, key, params) -> action` of an env `State` for
    `evaluation.run_episodes(..., policy_params=params)`: one function object per network (and
    `deterministic`), so every policy of that network shares one compiled rollout. Given
    `ActParams` (`act_params(params, deterministic)`) the mode comes from them instead, and one
    compiled rollout serves both modes."""

    def act(state, key: jax.Array, params: nets.Params | ActParams) -> jax.Array:
        mode = deterministic
        if isinstance(params, ActParams):
            params, mode = params.net, params.deterministic
        logits = networks.logits(params, nets.flatten_obs(state.obs, ppo.distance_scale_m))
        return nets.sample_action(key, logits, mode)

    return act


PRETRAINED = "pretrained:"
"""Prefix of the names of the policies shipped in the package (`uav_rl/pretrained/`)."""


def pretrained_names() -> tuple[str, ...]:
    """The shipped policies, as `pretrained:NAME` strings."""
    root = importlib.resources.files("uav_rl") / "pretrained"
    if not root.is_dir():
        return ()
    return tuple(
        sorted(PRETRAINED + p.name for p in root.iterdir() if (p / "config.json").is_file())
    )


def resolve_run(run: str | pathlib.Path) -> pathlib.Path:
    """The directory of a run: `run` itself, or for `pretrained:NAME` the shipped policy's
    (a run directory with its config, metrics, provenance and final params). ValueError naming
    the shipped names for an unknown one."""
    text = str(run)
    if not text.startswith(PRETRAINED):
        return pathlib.Path(run)
    path = pathlib.Path(
        str(importlib.resources.files("uav_rl") / "pretrained" / text[len(PRETRAINED) :])
    )
    if not (path / "config.json").is_file():
        raise ValueError(
            f"unknown pretrained policy {text!r}; shipped: {', '.join(pretrained_names())}"
        )
    return path


def load_config(run_dir: str | pathlib.Path) -> TrainConfig:
    """The run's `TrainConfig` from its config.json."""
    record = json.loads((resolve_run(run_dir) / "config.json").read_text())
    return TrainConfig.from_dict(record["train"])


def load_env_config(run_dir: str | pathlib.Path) -> EnvConfig:
    """The `EnvConfig` the run trained on (world and observation options included), from its
    config.json; a run written before worlds existed trained on the paper world."""
    record = json.loads((resolve_run(run_dir) / "config.json").read_text())
    return EnvConfig.from_dict(record.get("env", {}))


def make_env_for(run_dir: str | pathlib.Path, **overrides) -> Env:
    """The env the run trained on, with `make_env`'s keyword overrides (e.g. `world="forest"`,
    `split="test"`, `layout=...`), so that its `load_policy` acts on this env's observations.
    The observation options stay the run's: its policy needs them."""
    for key in ("obs_prev_action", "image_rows", "image_cols"):
        if key in overrides:
            raise ValueError(f"make_env_for keeps the run's {key} (its policy's input); got {key}=")
    return make_env(load_env_config(run_dir), **overrides)


def load_params(run_dir: str | pathlib.Path, seed_index: int = 0, step: int | None = None):
    """Params of run `seed_index` (0 .. num_seeds - 1) from the newest checkpoint (or `step`)."""
    params, _ = checkpoint.restore_params(resolve_run(run_dir) / "checkpoints", step)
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
    """The jitted `policy(obs, key) -> action` of a run directory written by `uav_rl.train`, or
    of a shipped policy by name (`pretrained:fast`, `pretrained:random`; `pretrained_names()`);
    it acts on the observations of `make_env_for(run_dir)`."""
    config = load_config(run_dir)
    params = load_params(run_dir, seed_index, step)
    num_actions = params["policy"][f"Dense_{len(config.ppo.hidden_sizes)}"]["bias"].shape[0]
    networks = nets.make_networks(num_actions, config.ppo.hidden_sizes)
    return make_policy(networks, params, config.ppo, deterministic)
