"""Trainers compared on one task, one stopping rule and one wall-clock budget each.

    python experiments/compare_trainers.py --trainers ours-paper ours-fast brax --budget-s 120
    python experiments/compare_trainers.py --trainers rllib sb3 ours-paper --budget-s 1200  # CPU
    python experiments/compare_trainers.py --trainers ours-fast brax --budget-s 20 --smoke

Trainers (all on the train split of `uav_rl.make_env()`, all seeing the same flat observation:
the depth image raveled, the heading (rad) and the distance / 30 m, `uav_rl.brax_env.flatten_obs`):
- ours-paper, ours-fast: `uav_rl.ppo` with the `paper` / `fast` preset (the `fast` preset's own
  0.9 threshold is replaced by the common rule below).
- brax: `brax.training.agents.ppo.train` on `uav_rl.brax_env.BraxEnv` (2 continuous actions,
  each rounded to the nearest command of the paper's grid) wrapped by `wrap_for_training`, with
  the `fast` preset's sampling, SGD shape and hyperparameters (`brax_hparams`).
- rllib: RLlib PPO (old API stack, torch) with its defaults, which equal Ray 1.x's, and the
  paper's two changes (train_batch_size 10,000, batch_mode complete_episodes), stepping
  `uav_rl.gym_env.OpenSpaceEnv` one env per env runner.
- sb3: Stable-Baselines3 PPO with its defaults (`MlpPolicy`) on the same Gymnasium env.

Stopping rule (the paper's): the goal rate of an iteration's training episodes (each trainer's
own iteration: an RLlib / uav_rl iteration, an SB3 rollout + update, a brax training step) > 0.8
in 5 consecutive iterations; iterations that end no episode neither count nor break the
streak. Otherwise a trainer stops at --budget-s of wall-clock, measured from the call that builds
it (env, compile, worker start-up included). Then its deterministic policy (argmax; brax: the
tanh-Gaussian's mode) and its sampling policy play 1,000 test-split episodes through
`uav_rl.evaluation.run_episodes` with the key of `uav_rl.evaluation.EVAL_KEY`: the same starts and
goals for every trainer (torch policies run inside the JAX rollout through `jax.pure_callback`).

Writes experiments/results/compare_trainers_<device>.json (or --out) after each trainer, merged
with what the file already holds for other trainers; `--table` prints the Markdown table of every
compare_trainers_*.json instead.
"""

from __future__ import annotations

import time

PROCESS_START = time.perf_counter()

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import functools  # noqa: E402
import glob  # noqa: E402
import importlib.metadata  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import os  # noqa: E402
import traceback  # noqa: E402
from collections.abc import Callable  # noqa: E402
from typing import Any  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jp  # noqa: E402
import numpy as np  # noqa: E402
from common import RESULTS, device_slug, provenance, versions, write_result  # noqa: E402

from uav_rl import evaluation  # noqa: E402
from uav_rl.config import EnvConfig  # noqa: E402
from uav_rl.env import Env, make_env  # noqa: E402
from uav_rl.evaluation import EVAL_KEY  # noqa: E402  (the test episodes of every uav_rl run)
from uav_rl.ppo import networks  # noqa: E402
from uav_rl.ppo.config import TrainConfig, fast  # noqa: E402

TRAINERS = ("ours-paper", "ours-fast", "brax", "rllib", "sb3")
PEER_PACKAGES = ("brax", "gymnasium", "torch", "ray", "stable-baselines3")


# --------------------------------------------------------------------------- common parts


def tree_cpu_s() -> float:
    """User + system CPU seconds of this process and all its live descendants (Ray's env runners
    included) and of its reaped children: a measure that other jobs on a shared machine do not
    inflate, unlike wall-clock."""
    try:
        import psutil
    except ImportError:  # own and reaped children's CPU time only
        t = os.times()
        return t.user + t.system + t.children_user + t.children_system
    me = psutil.Process()
    total = 0.0
    for proc in [me, *me.children(recursive=True)]:
        try:
            t = proc.cpu_times()
        except psutil.Error:  # ended meanwhile
            continue
        total += t.user + t.system
    t = me.cpu_times()
    return total + t.children_user + t.children_system


@dataclasses.dataclass
class Progress:
    """One trainer's clock, iteration history, stopping rule and budget.

    `record` is called once per iteration; it returns the stop reason ("goal_rate" or
    "budget") once the run should stop, else None."""

    threshold: float
    patience: int
    budget_s: float
    log: Callable[[str], None]
    t0: float = dataclasses.field(default_factory=time.perf_counter)
    cpu0: float = dataclasses.field(default_factory=tree_cpu_s)
    streak: int = 0
    stop_reason: str | None = None
    history: list[dict[str, Any]] = dataclasses.field(default_factory=list)

    def elapsed(self) -> float:
        return time.perf_counter() - self.t0

    def over_budget(self) -> bool:
        return self.elapsed() >= self.budget_s

    def record(self, env_steps: int, goal_rate: float | None, episodes: int | None) -> str | None:
        """`episodes` None: unknown, but `goal_rate` is over some."""
        if self.stop_reason is not None:
            return self.stop_reason
        wall = self.elapsed()
        ended = (
            goal_rate is not None
            and math.isfinite(goal_rate)
            and (episodes is None or episodes > 0)
        )
        if ended:
            self.streak = self.streak + 1 if goal_rate > self.threshold else 0
        self.history.append(
            {
                "iteration": len(self.history) + 1,
                "wall_s": round(wall, 3),
                "cpu_s": round(tree_cpu_s() - self.cpu0, 1),
                "env_steps": int(env_steps),
                "episodes": None if episodes is None else int(episodes),
                "goal_rate": float(goal_rate) if ended else None,
            }
        )
        if self.patience > 0 and self.streak >= self.patience:
            self.stop_reason = "goal_rate"
        elif wall >= self.budget_s:
            self.stop_reason = "budget"
        it = self.history[-1]
        if it["iteration"] % 10 == 1 or self.stop_reason:
            rate = "  -  " if it["goal_rate"] is None else f"{it['goal_rate']:.3f}"
            self.log(
                f"iter {it['iteration']:5d} | {wall:7.1f} s | steps {env_steps:>11,d} | "
                f"goal {rate} | streak {self.streak}"
                + (f" | stop: {self.stop_reason}" if self.stop_reason else "")
            )
        return self.stop_reason

    def summary(self) -> dict[str, Any]:
        h = self.history
        rates = [r["goal_rate"] for r in h if r["goal_rate"] is not None]
        out: dict[str, Any] = {
            "stopped_by": self.stop_reason,
            "iterations": len(h),
            "env_steps": h[-1]["env_steps"] if h else 0,
            "wall_to_stop_s": h[-1]["wall_s"] if h else self.elapsed(),
            "cpu_to_stop_s": h[-1]["cpu_s"] if h else None,
            "load_average_at_stop": os.getloadavg(),
            "first_iteration_s": h[0]["wall_s"] if h else None,
            "last_goal_rate": rates[-1] if rates else None,
            "max_goal_rate": max(rates) if rates else None,
            "mean_goal_rate_last_5": float(np.mean(rates[-5:])) if rates else None,
        }
        # Throughput after the first iteration, which carries the compile / start-up.
        if len(h) >= 2 and h[-1]["wall_s"] > h[0]["wall_s"]:
            out["env_steps_per_s"] = (h[-1]["env_steps"] - h[0]["env_steps"]) / (
                h[-1]["wall_s"] - h[0]["wall_s"]
            )
        else:
            out["env_steps_per_s"] = None
        out["env_steps_per_s_overall"] = (
            out["env_steps"] / out["wall_to_stop_s"] if out["wall_to_stop_s"] else None
        )
        out["history"] = h
        return out


def evaluate(act_fn, num_episodes: int, batch_size: int) -> dict[str, Any]:
    """Outcome rates (Wilson 95 % intervals) and SPL of `act_fn(state, key) -> action` over the
    first `num_episodes` test episodes of `uav_rl.runs.evaluate.evaluate_params`."""
    env = make_env(split="test")
    t0 = time.perf_counter()
    eps = evaluation.run_episodes(
        env, act_fn, jax.random.key(EVAL_KEY), num_episodes, batch_size=batch_size
    )
    wall = time.perf_counter() - t0
    shortest = evaluation.shortest_paths(env, eps)
    return {**evaluation.summarize(eps, shortest), "eval_wall_s": wall}


def flat_obs_space(config: EnvConfig):
    """The Box of `uav_rl.brax_env.flatten_obs`: depth in [0, 1], heading in [-pi, pi],
    distance / arena side in [0, inf)."""
    from gymnasium import spaces

    n = config.image_rows * config.image_cols
    low = np.concatenate([np.zeros(n), [-np.pi, 0.0]]).astype(np.float32)
    high = np.concatenate([np.ones(n), [np.pi, np.inf]]).astype(np.float32)
    return spaces.Box(low, high, dtype=np.float32)


def make_flat_gym_env(split: str = "train"):
    """`uav_rl.gym_env.OpenSpaceEnv` with the flat observation of `brax_env.flatten_obs`."""
    import gymnasium

    from uav_rl.gym_env import OpenSpaceEnv

    class FlatObs(gymnasium.ObservationWrapper):
        def __init__(self, env):
            super().__init__(env)
            cfg = env.unwrapped.config
            self._scale = np.float32(2 * cfg.half_extent_m)
            self.observation_space = flat_obs_space(cfg)

        def observation(self, obs):
            depth = np.asarray(obs["depth"], np.float32).ravel()
            tail = np.array([obs["heading"], obs["distance"] / self._scale], np.float32)
            return np.concatenate([depth, tail])

    return FlatObs(OpenSpaceEnv(split=split))


def host_act_fn(logits_fn: Callable[[np.ndarray], np.ndarray], env: Env, deterministic: bool):
    """`act_fn(state, key) -> action` for `run_episodes` around a host (NumPy / torch) policy:
    `logits_fn(obs (B, D) float32) -> logits (B, A)`, called through `jax.pure_callback`. The
    sampled action is the inverse CDF of the softmax at a uniform drawn from `key`, so it is
    reproducible."""
    scale_m = 2 * env.config.half_extent_m  # = brax_env.flatten_obs, without brax

    def host(obs, u):
        obs = np.asarray(obs, np.float32)
        batch = obs.shape[:-1]
        logits = np.asarray(logits_fn(obs.reshape(-1, obs.shape[-1])), np.float64)
        if deterministic:
            a = np.argmax(logits, axis=-1)
        else:
            p = np.exp(logits - logits.max(axis=-1, keepdims=True))
            cdf = np.cumsum(p / p.sum(axis=-1, keepdims=True), axis=-1)
            a = np.minimum((np.asarray(u).reshape(-1, 1) > cdf).sum(-1), logits.shape[-1] - 1)
        return a.astype(np.int32).reshape(batch)

    def act(state, key):
        x = networks.flatten_obs(state.obs, scale_m)
        u = jax.random.uniform(key)
        out = jax.ShapeDtypeStruct((), jp.int32)
        return jax.pure_callback(host, out, x, u, vmap_method="expand_dims")

    return act


def evaluate_both(make_act: Callable[[bool], Any], args) -> dict[str, Any]:
    out = {}
    for name, det in (("test", True), ("test_sampled", False)):
        if args.eval_episodes > 0 and (det or args.eval_sampled):
            out[name] = evaluate(make_act(det), args.eval_episodes, args.eval_batch)
    return out


# --------------------------------------------------------------------------- the trainers


def run_ours(preset_name: str, args, progress: Progress) -> dict[str, Any]:
    from uav_rl.ppo.config import preset, preset_env
    from uav_rl.ppo.train import make_trainer
    from uav_rl.runs.policies import make_policy

    # The common rule is applied here (stop_patience 0 switches the trainer's own off).
    config = preset(preset_name).replace(
        seed=args.seed,
        max_iterations=10**6,
        stop_patience=0,
        eval_episodes=0,
        extra_eval_episodes=0,
    )
    if args.smoke:
        small = dataclasses.replace(config.ppo, minibatch_size=128, num_sgd_epochs=2)
        config = config.replace(
            ppo=small, num_envs=64, train_batch_size=64 * 8, batch_mode="truncate_episodes"
        )
    env = make_env(preset_env(preset_name))  # the preset's compile options, as its CLI runs
    trainer = make_trainer(config, env)
    ts = jax.jit(trainer.init)(jax.random.PRNGKey(args.seed))
    compiled = jax.jit(trainer.iteration, donate_argnums=0).lower(ts).compile()
    setup_s = progress.elapsed()
    progress.log(f"env + compile {setup_s:.1f} s")
    while True:
        ts, m = compiled(ts)
        m = jax.device_get(m)
        rate = float(m["goal_rate"])
        if progress.record(int(m["env_steps"]), rate, int(m["episodes"])):
            break
    params = jax.device_get(ts.params)

    def make_act(det):
        policy = make_policy(trainer.networks, params, config.ppo, det)
        return lambda st, k: policy(st.obs, k)

    return {
        "library": "uav_rl.ppo",
        "config": {"preset": preset_name, **config.to_dict()},
        "setup_s": setup_s,
        **progress.summary(),
        **evaluate_both(make_act, args),
    }


def brax_hparams(config: TrainConfig) -> dict[str, Any]:
    """brax PPO's settings for `config` (the `fast` preset's): its sampling and update shape
    (`num_envs` envs x `rollout_length` steps a training step, minibatches of
    `minibatch_size` steps as unrolls of that length, `num_sgd_epochs` passes) and every
    hyperparameter brax has a knob for; brax's defaults elsewhere (normalised advantages, value
    loss 0.5, no value clipping, swish MLPs), and brax's observation normalisation on."""
    ppo, unroll = config.ppo, config.rollout_length
    return dict(
        num_envs=config.num_envs,
        unroll_length=unroll,
        batch_size=ppo.minibatch_size // unroll,
        num_minibatches=config.train_batch_size // ppo.minibatch_size,
        num_updates_per_batch=ppo.num_sgd_epochs,
        learning_rate=ppo.lr,
        entropy_cost=ppo.entropy_coeff,
        discounting=ppo.gamma,
        gae_lambda=ppo.gae_lambda,
        clipping_epsilon=ppo.clip_param,
        reward_scaling=ppo.reward_scale,
        max_grad_norm=ppo.grad_clip,
        normalize_observations=True,
    )


class _StopBrax(Exception):
    """Raised from brax's progress_fn to end `ppo.train` at an iteration boundary."""


def run_brax(args, progress: Progress) -> dict[str, Any]:
    from brax.training.agents.ppo import networks as brax_networks
    from brax.training.agents.ppo import train as brax_ppo

    from uav_rl.brax_env import BraxEnv, flatten_obs, jax_compat, wrap_for_training

    env = BraxEnv(split="train")
    config = fast()
    hp = brax_hparams(config)
    hidden = config.ppo.hidden_sizes
    if args.smoke:
        hp.update(num_envs=64, unroll_length=8, batch_size=16, num_minibatches=4)
    steps_per_iteration = hp["batch_size"] * hp["num_minibatches"] * hp["unroll_length"]
    max_iterations = args.brax_max_iterations
    networks = functools.partial(
        brax_networks.make_ppo_networks,
        policy_hidden_layer_sizes=hidden,
        value_hidden_layer_sizes=hidden,
    )
    held: dict[str, Any] = {}

    def policy_params_fn(step, make_policy, params):
        held["make_policy"], held["params"] = make_policy, params

    def progress_fn(step, metrics):
        if "episode/sps" in metrics:
            # brax's training-metrics logger, once per training step (from a host callback):
            # the goal rate of the last 100 episodes that ended (brax's buffer), the episodes of
            # this training step where it ended more than 100.
            rate = metrics.get("episode/goal_reached")  # absent until an episode ends
            progress.record(int(step), None if rate is None else float(rate), None)
            return
        # Once per brax epoch (= one training step here), after policy_params_fn.
        held["steps"] = int(step)
        if progress.stop_reason or progress.over_budget():
            raise _StopBrax

    with jax_compat():
        try:
            brax_ppo.train(
                environment=env,
                num_timesteps=steps_per_iteration * max_iterations,
                episode_length=env.episode_length,
                wrap_env_fn=wrap_for_training,
                network_factory=networks,
                seed=args.seed,
                num_evals=max_iterations + 1,  # one epoch = one training step = an iteration
                run_evals=False,
                log_training_metrics=True,
                training_metrics_steps=steps_per_iteration,
                progress_fn=progress_fn,
                policy_params_fn=policy_params_fn,
                **hp,
            )
        except _StopBrax:
            pass
    if progress.stop_reason is None:
        progress.stop_reason = "budget" if progress.over_budget() else "max_iterations"
    make_policy, params = held["make_policy"], held["params"]

    def make_act(det):
        policy = make_policy(params, deterministic=det)

        def act(st, k):
            a, _ = policy(flatten_obs(st.obs, env.config)[None], k)
            return env.discrete_action(a[0])

        return act

    return {
        "library": f"brax {importlib.metadata.version('brax')} ppo.train",
        "config": {
            **hp,
            "hidden": hidden,
            "action_mode": env.action_mode.value,
            "steps_per_iteration": steps_per_iteration,
            "goal_rate_source": "brax training metrics (last 100 ended episodes per step)",
        },
        **progress.summary(),
        **evaluate_both(make_act, args),
    }


def run_rllib(args, progress: Progress) -> dict[str, Any]:
    import ray
    import torch
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.callbacks.callbacks import RLlibCallback
    from ray.tune.registry import register_env

    class GoalMetric(RLlibCallback):
        def on_episode_end(self, *, episode, **kwargs):
            info = episode.last_info_for()
            episode.custom_metrics["goal_reached"] = float(info["goal_reached"])

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    path = os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p)
    ray.init(
        num_cpus=args.rllib_num_cpus,
        include_dashboard=False,
        object_store_memory=500 * 2**20,
        runtime_env={"env_vars": {"PYTHONPATH": path, "JAX_PLATFORMS": "cpu"}},
        log_to_driver=False,
    )
    register_env("uav_rl_flat", lambda _: make_flat_gym_env("train"))
    config = (
        PPOConfig()
        .api_stack(enable_rl_module_and_learner=False, enable_env_runner_and_connector_v2=False)
        .environment("uav_rl_flat")
        .framework("torch")
        .env_runners(
            num_env_runners=args.rllib_num_runners,
            rollout_fragment_length=200,  # Ray 1.x's default ("auto" now)
            batch_mode="complete_episodes",  # the paper
        )
        .training(train_batch_size=10_000)  # the paper; the rest RLlib's defaults
        .callbacks(GoalMetric)
        .reporting(metrics_num_episodes_for_smoothing=1)  # rates over this iteration only
        .debugging(seed=args.seed)
    )
    if args.smoke:
        config = config.training(train_batch_size=400, minibatch_size=64, num_epochs=2)
    algo = config.build_algo()
    setup_s = progress.elapsed()
    progress.log(f"ray + {args.rllib_num_runners} env runners {setup_s:.1f} s")
    while True:
        r = algo.train()
        runners = r["env_runners"]
        rate = runners.get("custom_metrics", {}).get("goal_reached_mean")
        episodes = runners.get("episodes_this_iter", 0)
        steps = r.get("num_env_steps_sampled_lifetime", runners.get("num_env_steps_sampled"))
        if progress.record(int(steps), rate, episodes):
            break
    policy = algo.get_policy()
    learned = {k: v for k, v in config.to_dict().items() if k in RLLIB_KEYS}

    def logits_fn(obs):
        with torch.no_grad():
            out, _ = policy.model({"obs": torch.from_numpy(np.array(obs))}, [], None)
        return out.numpy()

    env = make_env(split="test")
    try:
        result = {
            "library": f"ray[rllib] {ray.__version__} PPO (old API stack, torch)",
            "config": learned,
            "setup_s": setup_s,
            **progress.summary(),
            **evaluate_both(lambda det: host_act_fn(logits_fn, env, det), args),
        }
    finally:
        algo.stop()
        ray.shutdown()
    return result


RLLIB_KEYS = (
    "lr",
    "gamma",
    "lambda",
    "clip_param",
    "num_epochs",
    "minibatch_size",
    "train_batch_size",
    "batch_mode",
    "rollout_fragment_length",
    "num_env_runners",
    "num_envs_per_env_runner",
    "kl_coeff",
    "kl_target",
    "vf_clip_param",
    "vf_loss_coeff",
    "entropy_coeff",
    "grad_clip",
    "model",
    "observation_filter",
    "framework",
    "enable_rl_module_and_learner",
)


def run_sb3(args, progress: Progress) -> dict[str, Any]:
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    class Iterations(BaseCallback):
        """Counts the episodes of each rollout; the iteration (rollout + update) is recorded
        on the first step after the update."""

        def __init__(self):
            super().__init__()
            self.goals = self.episodes = 0
            self.pending = None
            self.stop = False

        def _on_step(self) -> bool:
            if self.pending is not None:
                self.stop = progress.record(self.num_timesteps, *self.pending) is not None
                self.pending = None
            for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
                if done:
                    self.episodes += 1
                    self.goals += bool(info["goal_reached"])
            return not self.stop

        def _on_rollout_end(self) -> None:
            rate = self.goals / self.episodes if self.episodes else None
            self.pending = (rate, self.episodes)
            self.goals = self.episodes = 0

    vec = make_vec_env(lambda: make_flat_gym_env("train"), n_envs=args.sb3_num_envs, seed=args.seed)
    kwargs = dict(n_steps=64, batch_size=32, n_epochs=1) if args.smoke else {}
    model = PPO("MlpPolicy", vec, seed=args.seed, device="cpu", verbose=0, **kwargs)
    setup_s = progress.elapsed()
    cb = Iterations()
    model.learn(total_timesteps=10**10, callback=cb)
    if cb.pending is not None:
        progress.record(model.num_timesteps, *cb.pending)

    def logits_fn(obs):
        with torch.no_grad():
            dist = model.policy.get_distribution(torch.from_numpy(np.array(obs)))
        return dist.distribution.logits.numpy()

    env = make_env(split="test")
    hp = {k: getattr(model, k) for k in SB3_KEYS if hasattr(model, k)}
    hp["learning_rate"] = model.learning_rate
    hp["net_arch"] = str(model.policy.net_arch)
    hp["activation_fn"] = model.policy.activation_fn.__name__
    hp["n_envs"] = args.sb3_num_envs
    return {
        "library": f"stable-baselines3 {importlib.metadata.version('stable-baselines3')} PPO",
        "config": {
            k: (v if isinstance(v, int | float | str | bool) else str(v)) for k, v in hp.items()
        },
        "setup_s": setup_s,
        **progress.summary(),
        **evaluate_both(lambda det: host_act_fn(logits_fn, env, det), args),
    }


SB3_KEYS = (
    "n_steps",
    "batch_size",
    "n_epochs",
    "gamma",
    "gae_lambda",
    "clip_range",
    "ent_coef",
    "vf_coef",
    "max_grad_norm",
    "normalize_advantage",
)

RUNNERS = {
    "ours-paper": functools.partial(run_ours, "paper"),
    "ours-fast": functools.partial(run_ours, "fast"),
    "brax": run_brax,
    "rllib": run_rllib,
    "sb3": run_sb3,
}


# --------------------------------------------------------------------------- output


def peer_versions() -> dict[str, str]:
    out = versions(PEER_PACKAGES)
    del out["python"]
    return out


def _fmt(v, spec: str, none: str = "-") -> str:
    return none if v is None else format(v, spec)


def table(paths: list[str]) -> str:
    """The Markdown table of the trainers in the given result files."""
    lines = [
        "| device | trainer | stopped by | iterations | env steps | wall-clock to stop | "
        "CPU time to stop | "
        "env steps/s | last / max iteration goal rate | test goal rate, 1,000 episodes "
        "(argmax) | sampled |",
        "|---|---|---|---:|---:|---:|---:|---:|---|---|---:|",
    ]
    for path in paths:
        with open(path) as f:
            res = json.load(f)
        for name in TRAINERS:
            r = res["trainers"].get(name)
            if r is None:
                continue
            device = r.get("provenance", res).get("device", res["device"])
            if "error" in r:
                lines.append(f"| {device} | {name} | error: {r['error'][:60]} |||||||")
                continue
            test, samp = r.get("test", {}), r.get("test_sampled", {})
            ci = test.get("goal_rate_ci95")
            test_s = f"{test['goal_rate']:.3f} [{ci[0]:.3f}, {ci[1]:.3f}]" if test else "-"
            lines.append(
                f"| {device} | {name} | {r['stopped_by']} | {r['iterations']} | "
                f"{r['env_steps']:,} | {r['wall_to_stop_s']:.0f} s | "
                f"{_fmt(r.get('cpu_to_stop_s'), '.0f')} s | "
                f"{_fmt(r['env_steps_per_s'], ',.0f')} | "
                f"{_fmt(r['last_goal_rate'], '.2f')} / {_fmt(r['max_goal_rate'], '.2f')} | "
                f"{test_s} | {_fmt(samp.get('goal_rate'), '.3f')} |"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--trainers", nargs="+", choices=TRAINERS, default=list(TRAINERS))
    p.add_argument("--budget-s", type=float, default=1200.0, help="wall-clock cap per trainer")
    p.add_argument(
        "--budget",
        nargs="+",
        default=[],
        metavar="TRAINER=S",
        help="per-trainer caps overriding --budget-s, e.g. brax=150 ours-fast=60",
    )
    p.add_argument("--stop-goal-rate", type=float, default=0.8)
    p.add_argument("--stop-patience", type=int, default=5)
    p.add_argument("--eval-episodes", type=int, default=1000)
    p.add_argument("--eval-batch", type=int, default=250, help="episodes per evaluation batch")
    p.add_argument(
        "--eval-sampled",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="also evaluate the sampling policy (one more rollout compile per trainer)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--brax-max-iterations", type=int, default=2000)
    p.add_argument("--rllib-num-runners", type=int, default=2, help="RLlib's (and Ray 1.x's) 2")
    p.add_argument("--rllib-num-cpus", type=int, default=None)
    p.add_argument("--sb3-num-envs", type=int, default=1, help="SB3's default: one env")
    p.add_argument("--smoke", action="store_true", help="tiny batches: checks the code paths")
    p.add_argument("--out", default=None)
    p.add_argument(
        "--out-dir", default=str(RESULTS), help="where compare_trainers_<device>.json goes"
    )
    p.add_argument("--table", action="store_true", help="print the table of all result files")
    args = p.parse_args(argv)
    budgets = {name: args.budget_s for name in TRAINERS}
    for item in args.budget:
        name, _, sec = item.partition("=")
        if name not in TRAINERS or not sec:
            p.error(f"--budget takes TRAINER=SECONDS with TRAINER in {TRAINERS}; got {item!r}")
        budgets[name] = float(sec)
    if args.table:
        print(table(sorted(glob.glob(str(RESULTS / "compare_trainers_*.json")))))
        return

    out = args.out or os.path.join(args.out_dir, f"compare_trainers_{device_slug()}.json")
    result = {"trainers": {}}
    if os.path.exists(out):
        with open(out) as f:
            result = json.load(f)
    result.update(provenance())
    result["peer_versions"] = peer_versions()
    result["stop_rule"] = {"goal_rate_above": args.stop_goal_rate, "patience": args.stop_patience}
    for name in args.trainers:
        log = lambda line, name=name: print(f"[{name}] {line}", flush=True)
        progress = Progress(args.stop_goal_rate, args.stop_patience, budgets[name], log)
        try:
            record = RUNNERS[name](args, progress)
        except Exception as e:  # one failing peer must not lose the others' results
            traceback.print_exc()
            record = {"error": f"{type(e).__name__}: {e}", **progress.summary()}
        record["budget_s"] = budgets[name]
        record["smoke"] = args.smoke
        record["provenance"] = {
            **provenance(),
            "peer_versions": peer_versions(),
            "process_start_s": round(progress.t0 - PROCESS_START, 1),
            "cpu_count": os.cpu_count(),
        }
        result["trainers"][name] = record
        write_result(out, result)
        test = record.get("test", {})
        log(
            f"stopped by {record.get('stopped_by')} after {record.get('wall_to_stop_s', 0):.0f} s,"
            f" {record.get('env_steps', 0):,} steps; test goal rate {test.get('goal_rate')}"
        )
    print(f"\nwrote {out}\n")
    print(table([out]))


if __name__ == "__main__":
    main()
