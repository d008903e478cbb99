"""Trained policies and where they come from. A run directory written by `uav_rl.train` and the
name of a policy shipped in the package (`pretrained:fast`, the paper world; `pretrained:random`,
a new random world every episode) go wherever the other goes: `resolve_run` turns either into a
directory. `load_policy(run)(obs, key) -> action` is the run's policy as a function, acting on
the observations of `make_env_for(run)`; `policy_source(name, env)` is the one loader of
everything that can fly an episode of `evaluation.run_episodes`: a run, a shipped policy, or the
`greedy` and `oracle` baselines.

A policy sees the observation dict of one env (depth (H, W), heading (), distance (), and
prev_action (A,) where the run's env observes it) and returns an int32 action (); it is jitted
and works under `jax.vmap`. Deterministic (argmax of the logits) by default;
`deterministic=False` samples, as RLlib's `compute_action` did by default. A run with memory
(`PPOConfig.memory` gru) loads as a `RecurrentPolicy` instead, which takes and returns its
hidden state besides (`initial_carry()` at an episode's start), and flies `run_episodes` as an
`evaluation.StatefulAct`.
"""

from __future__ import annotations

import functools
import importlib.resources
import pathlib
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jp
from flax import struct

from uav_rl import baselines
from uav_rl.config import EnvConfig
from uav_rl.env import Env, make_env
from uav_rl.evaluation import StatefulAct
from uav_rl.ppo import networks as nets
from uav_rl.ppo.config import PPOConfig, TrainConfig
from uav_rl.runs import checkpoint, files

Policy = Callable[[dict[str, jax.Array], jax.Array], jax.Array]

PRETRAINED = "pretrained:"
"""Prefix of the names of the policies shipped in the package (`uav_rl/pretrained/`)."""

BASELINES = ("greedy", "oracle")
"""The policy sources that need no run: `baselines.greedy_policy`, `baselines.oracle_policy`."""

RUN_OBSERVATION = ("obs_prev_action", "image_rows", "image_cols")
"""EnvConfig fields a run's policy takes its input from: an env made for the run keeps them."""


class RecurrentPolicy(NamedTuple):
    """A run's policy with memory: `initial_carry()` is its hidden state (G,) at an episode's
    start, `apply(carry, obs, key) -> (carry, action)` () int32 one step (jitted, works under
    `jax.vmap`), the carry handed to the episode's next step; a new episode starts from
    `initial_carry()` again."""

    initial_carry: Callable[[], jax.Array]
    apply: Callable[[jax.Array, dict[str, jax.Array], jax.Array], tuple[jax.Array, jax.Array]]


def make_policy(
    networks: nets.Networks | nets.RecurrentNetworks,
    params: nets.Params,
    ppo: PPOConfig,
    deterministic: bool = True,
) -> Policy | RecurrentPolicy:
    """`policy(obs, key) -> action` () int32 for the params of one run (no seed axis); for
    networks with memory a `RecurrentPolicy`."""
    if nets.is_recurrent(networks):
        return _recurrent_policy(networks, params, ppo, deterministic)

    def policy(obs: dict[str, jax.Array], key: jax.Array) -> jax.Array:
        logits = networks.logits(params, nets.flatten_obs(obs, ppo.distance_scale_m))
        return nets.sample_action(key, logits, deterministic)

    return jax.jit(policy)


def _recurrent_policy(
    networks: nets.RecurrentNetworks, params: nets.Params, ppo: PPOConfig, deterministic: bool
) -> RecurrentPolicy:
    def apply(h: jax.Array, obs: dict[str, jax.Array], key: jax.Array):
        x = nets.flatten_obs(obs, ppo.distance_scale_m)
        h, logits = networks.logits_step(params, h, x)
        return h, nets.sample_action(key, logits, deterministic)

    return RecurrentPolicy(_policy_hidden(networks), jax.jit(apply))


def _policy_hidden(networks: nets.RecurrentNetworks) -> Callable[[], jax.Array]:
    """The policy network's hidden state (G,) at an episode's start, as a function."""

    def initial_carry() -> jax.Array:
        return networks.initial_hidden()["policy"]

    return initial_carry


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
    compiled rollout serves both modes. For networks with memory, an `evaluation.StatefulAct`
    whose carry is the policy network's hidden state (G,)."""
    if nets.is_recurrent(networks):
        return _recurrent_act(networks, ppo, deterministic)

    def act(state, key: jax.Array, params: nets.Params | ActParams) -> jax.Array:
        mode = deterministic
        if isinstance(params, ActParams):
            params, mode = params.net, params.deterministic
        logits = networks.logits(params, nets.flatten_obs(state.obs, ppo.distance_scale_m))
        return nets.sample_action(key, logits, mode)

    return act


def _recurrent_act(
    networks: nets.RecurrentNetworks, ppo: PPOConfig, deterministic: bool
) -> StatefulAct:
    """`act_fn` of networks with memory: `step(h, state, key, params) -> (h, action)`."""

    def step(h: jax.Array, state, key: jax.Array, params: nets.Params | ActParams):
        mode = deterministic
        if isinstance(params, ActParams):
            params, mode = params.net, params.deterministic
        x = nets.flatten_obs(state.obs, ppo.distance_scale_m)
        h, logits = networks.logits_step(params, h, x)
        return h, nets.sample_action(key, logits, mode)

    return StatefulAct(_policy_hidden(networks), step)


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


def run_config(run: str | pathlib.Path) -> files.RunConfig:
    """What the run's config.json says (`files.read_config`)."""
    return files.read_config(resolve_run(run) / "config.json")


def load_config(run: str | pathlib.Path) -> TrainConfig:
    """The run's `TrainConfig`."""
    return run_config(run).train


def load_env_config(run: str | pathlib.Path) -> EnvConfig:
    """The `EnvConfig` the run trained on (world and observation options included); a run
    written before worlds existed trained on the paper world."""
    return run_config(run).env


def env_for(env_config: EnvConfig, **overrides) -> Env:
    """The env of a run's `env_config` with `make_env`'s keyword overrides (e.g.
    `world="forest"`, `split="test"`); ValueError for an override of the observation
    (`RUN_OBSERVATION`): the run's policy needs it as it trained."""
    for key in RUN_OBSERVATION:
        if key in overrides:
            raise ValueError(f"make_env_for keeps the run's {key} (its policy's input); got {key}=")
    return make_env(env_config, **overrides)


def make_env_for(run: str | pathlib.Path, **overrides) -> Env:
    """The env the run trained on, with `make_env`'s keyword overrides (`env_for`), so that its
    `load_policy` acts on this env's observations."""
    return env_for(load_env_config(run), **overrides)


def load_params(
    run: str | pathlib.Path,
    seed_index: int = 0,
    step: int | None = None,
    skipped: Callable[[checkpoint.CorruptCheckpoint, int], None] | None = None,
):
    """Params of run `seed_index` (0 .. num_seeds - 1) from checkpoint `step`, default the
    newest, or given `skipped` the newest intact one (`checkpoint.restore_params_step`).
    CorruptCheckpoint where the checkpoint read is corrupt."""
    params, _, _ = checkpoint.restore_params_step(resolve_run(run) / "checkpoints", step, skipped)
    return seed_params(params, seed_index)


def seed_params(params: Any, seed_index: int) -> Any:
    """Seed `seed_index`'s params of a checkpoint's `params` [S, ...]; ValueError naming the
    range where the run has no such seed."""
    num_seeds = jax.tree.leaves(params)[0].shape[0]
    if not 0 <= seed_index < num_seeds:
        raise ValueError(f"seed_index must be in [0, {num_seeds}); got {seed_index}")
    return jax.tree.map(lambda x: x[seed_index], params)


def networks_for(
    ppo: PPOConfig, num_actions: int, image: tuple[int, int] | None = None
) -> nets.Networks | nets.RecurrentNetworks:
    """The networks of a run with learner `ppo` on an env of `num_actions` actions and a depth
    image of `image` (H, W) pixels, which the cnn encoder needs (`nets.networks_for`)."""
    return nets.networks_for(ppo, num_actions, image)


def load_policy(
    run: str | pathlib.Path,
    *,
    deterministic: bool = True,
    seed_index: int = 0,
    step: int | None = None,
) -> Policy | RecurrentPolicy:
    """The jitted `policy(obs, key) -> action` of a run directory written by `uav_rl.train`, or
    of a shipped policy by name (`pretrained:fast`, `pretrained:general`, `pretrained:random`;
    `pretrained_names()`); it acts on the observations of `make_env_for(run)`. A run with memory
    gives a `RecurrentPolicy`."""
    record = run_config(run)
    config = record.train
    params = load_params(run, seed_index, step)
    num_actions = params["policy"][f"Dense_{len(config.ppo.hidden_sizes)}"]["bias"].shape[0]
    networks = networks_for(config.ppo, num_actions, nets.image_shape(record.env))
    return make_policy(networks, params, config.ppo, deterministic)


class PolicySource(NamedTuple):
    """A policy that flies episodes of `evaluation.run_episodes(env, act, key, n,
    **source.episode_kwargs)`: `act(state, key[, params]) -> action` () int32, and its params:
    a trained policy's network (`policy_params`, the same for every episode) or the oracle's
    planner (`plan(start (B, 3), goal (B, 3), world) -> per-episode params`)."""

    act: Callable[..., jax.Array]
    title: str  # what flies, e.g. "fast (seed index 0)", "greedy baseline"
    policy_params: Any = None
    plan: Callable[..., Any] | None = None

    @property
    def episode_kwargs(self) -> dict[str, Any]:
        if self.plan is not None:
            return {"act_params": self.plan}
        if self.policy_params is not None:
            return {"policy_params": self.policy_params}
        return {}


def source_run(name: str | pathlib.Path) -> pathlib.Path:
    """The run directory of a policy source that is no baseline (a run directory or
    `pretrained:NAME`); ValueError where it is an unknown shipped name or a path without
    config.json."""
    run = resolve_run(name)
    if not (run / "config.json").is_file():
        raise ValueError(
            f"policy must be 'greedy', 'oracle' or a run directory with config.json; "
            f"got {str(name)!r}"
        )
    return run


def source_env(name: str | pathlib.Path, *, split: str, world: str | None = None) -> Env:
    """The env policy source `name` flies: a run's own (`make_env_for`), or the paper's
    defaults for a baseline (`BASELINES`), on split `split` and, where given, world family
    `world`."""
    where = {"split": split, **({"world": world} if world else {})}
    if name in BASELINES:
        return make_env(**where)
    return make_env_for(source_run(name), **where)


def policy_source(
    name: str | pathlib.Path,
    env: Env,
    *,
    deterministic: bool = True,
    seed_index: int = 0,
    step: int | None = None,
    skipped: Callable[[checkpoint.CorruptCheckpoint, int], None] | None = None,
) -> PolicySource:
    """The policy `name` names, on `env`: `greedy` or `oracle` (a baseline), else a run
    directory or `pretrained:NAME` (checkpoint `step`, default the newest, or given `skipped`
    the newest intact one, `load_params`; seed `seed_index`; argmax or sampled by
    `deterministic`). ValueError for a name that is none of them; CorruptCheckpoint where the
    checkpoint read is corrupt."""
    if name == "greedy":
        return PolicySource(baselines.greedy_policy(env), "greedy baseline")
    if name == "oracle":
        act, plan = baselines.oracle_policy(env)
        return PolicySource(act, "oracle baseline", plan=plan)
    run = source_run(name)
    config = load_config(run)
    params = load_params(run, seed_index, step, skipped)
    return PolicySource(
        act_fn(networks_for(config.ppo, env.num_actions, nets.image_shape(env.config)), config.ppo),
        f"{run.name} (seed index {seed_index})",
        policy_params=act_params(params, deterministic),
    )
