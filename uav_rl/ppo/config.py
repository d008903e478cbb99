"""`PPOConfig` (the learner) and `TrainConfig` (sampling, stopping, evaluation), with presets.

`paper` is RLlib 1.x `PPOTrainer`'s defaults with the paper's two changes (a 10,000-step batch
of complete episodes); `fast` trades fidelity for time to a high test goal rate; `worlds` is
`fast` for a new world every episode, and `camera` is `worlds` with a conv encoder on a 64x64
depth image. Bad values raise `ConfigError` (a `ValueError`) naming the field and what it
allows.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

from uav_rl import worlds as world_families
from uav_rl.config import REALISTIC, EnvConfig
from uav_rl.validation import ConfigError, is_real

BATCH_MODES = ("complete_episodes", "truncate_episodes")
ENCODERS = ("mlp", "cnn")
MEMORIES = ("none", "gru")
PRESETS = ("paper", "fast", "worlds", "camera", "general")
PPO_TUPLES = ("hidden_sizes", "cnn_channels", "cnn_kernels", "cnn_strides")
"""`PPOConfig` fields that are tuples (JSON writes them as lists; the readers turn them back)."""
PROCESS_FIELDS = ("coordinator_address", "num_processes", "process_id")
"""`TrainConfig` fields that place this process in a multi-host job (`ppo/distributed.py`)."""


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """The PPO learner. Defaults are RLlib 1.x `PPOTrainer`'s (Ray 1.0-1.2)."""

    lr: float = 5e-5
    """Adam learning rate."""
    gamma: float = 0.99
    """Discount factor."""
    gae_lambda: float = 1.0
    """GAE lambda; 1.0 makes the advantage the discounted return minus the value."""
    clip_param: float = 0.3
    """PPO ratio clip: the surrogate clips the ratio to [1 - clip, 1 + clip]."""
    num_sgd_epochs: int = 30
    """Passes over the train batch per iteration (RLlib `num_sgd_iter`)."""
    minibatch_size: int = 128
    """Steps per SGD minibatch (RLlib `sgd_minibatch_size`)."""
    kl_coeff: float = 0.2
    """Initial weight of the KL(old || new) penalty; 0 switches the penalty and its adaptation
    off."""
    kl_target: float = 0.01
    """Adaptive KL: once per iteration, KL > 2 target multiplies kl_coeff by 1.5 and
    KL < target / 2 halves it."""
    vf_clip_param: float = 10.0
    """Value clipping: the clipped prediction stays within this of the sampling-time value."""
    vf_loss_coeff: float = 1.0
    """Weight of the value loss in the total loss."""
    entropy_coeff: float = 0.0
    """Weight of the entropy bonus."""
    grad_clip: float | None = None
    """Global gradient-norm clip; None for none."""
    adam_eps: float = 1e-8
    """Adam epsilon (tf1 `AdamOptimizer`'s, which RLlib 1.x used)."""
    hidden_sizes: tuple[int, ...] = (256, 256)
    """Hidden layer widths of the policy MLP and, separately, of the value MLP (tanh)."""
    encoder: Literal["mlp", "cnn"] = "mlp"
    """What reads the depth image (`ppo/networks.py`): mlp, the hidden layers over the whole
    flat observation (RLlib's fcnet; for the paper's 9x12), or cnn, conv layers (ReLU) over the
    image whose features join the scalar observations into the hidden layers (for camera-sized
    images). Policy and value each have their own."""
    cnn_channels: tuple[int, ...] = (32, 64, 64)
    """cnn encoder: output channels of each conv layer (Nature DQN's)."""
    cnn_kernels: tuple[int, ...] = (8, 4, 3)
    """cnn encoder: each conv layer's square kernel (pixels), one per cnn_channels entry."""
    cnn_strides: tuple[int, ...] = (4, 2, 1)
    """cnn encoder: each conv layer's stride (pixels), one per cnn_channels entry. No padding:
    a layer maps n pixels to (n - kernel) // stride + 1, so (8, 4, 3) / (4, 2, 1) take 64x64 to
    15x15, 6x6, 4x4; the image must keep at least one pixel through every layer."""
    memory: Literal["none", "gru"] = "none"
    """Whether the networks remember (`ppo/networks.py`): none, each acts on the current
    observation alone; gru, a GRU cell of `gru_size` units between the encoder's hidden layers
    and the linear output of the policy and, separately, of the value network (RLlib's
    `use_lstm` wrapper with a GRU), its hidden state carried through the rollout and reset to
    zeros after an episode's last step, so a policy can recall what its view no longer shows
    (the wall it turned away from). Trained on whole sequences: it needs batch_mode
    truncate_episodes, and an SGD minibatch is then minibatch_size / T whole length-T
    sequences of as many envs (T = train_batch_size / num_envs, the GRU re-run from each
    sequence's first hidden state), so minibatch_size must be a multiple of T and num_envs a
    multiple of minibatch_size / T; an epoch still has train_batch_size / minibatch_size
    minibatches (num_envs / the sequences of one)."""
    gru_size: int = 128
    """memory gru: units of the hidden state of each network's GRU."""
    reward_scale: float = 1.0
    """Rewards are multiplied by this for learning (values, advantages); reported returns stay
    raw. 1.0 is RLlib's."""
    distance_scale_m: float = 30.0
    """The network sees distance / this (m); about the arena's size, so the input is O(1). (RLlib
    fed raw metres; up to ~40 m would saturate the first tanh layer.)"""

    def __post_init__(self):
        owner = "PPOConfig"
        positive = ("lr", "clip_param", "kl_target", "vf_clip_param", "adam_eps")
        for name in positive + ("reward_scale", "distance_scale_m"):
            v = getattr(self, name)
            if not (is_real(v) and v > 0):
                raise ConfigError(owner, name, "a finite number > 0", v)
        for name in ("gamma", "gae_lambda"):
            v = getattr(self, name)
            if not (is_real(v) and 0 <= v <= 1):
                raise ConfigError(owner, name, "a number in [0, 1]", v)
        for name in ("kl_coeff", "vf_loss_coeff", "entropy_coeff"):
            v = getattr(self, name)
            if not (is_real(v) and v >= 0):
                raise ConfigError(owner, name, "a finite number >= 0", v)
        for name in ("num_sgd_epochs", "minibatch_size", "gru_size"):
            v = getattr(self, name)
            if not (_is_int(v) and v > 0):
                raise ConfigError(owner, name, "an int > 0", v)
        if self.grad_clip is not None and not (is_real(self.grad_clip) and self.grad_clip > 0):
            raise ConfigError(owner, "grad_clip", "None or a finite number > 0", self.grad_clip)
        for name in PPO_TUPLES:
            h = getattr(self, name)
            if not (isinstance(h, tuple) and len(h) > 0 and all(_is_int(x) and x > 0 for x in h)):
                raise ConfigError(owner, name, "a non-empty tuple of ints > 0", h)
        if self.encoder not in ENCODERS:
            raise ConfigError(owner, "encoder", f"one of {ENCODERS}", self.encoder)
        if self.memory not in MEMORIES:
            raise ConfigError(owner, "memory", f"one of {MEMORIES}", self.memory)
        layers = len(self.cnn_channels)
        for name in ("cnn_kernels", "cnn_strides"):
            v = getattr(self, name)
            if len(v) != layers:
                where = f"one int per conv layer, {layers} (as cnn_channels {self.cnn_channels})"
                raise ConfigError(owner, name, where, v)

    def conv_shapes(self, image_rows: int, image_cols: int) -> tuple[tuple[int, int, int], ...]:
        """(rows, cols, channels) of each conv layer's output on an image_rows x image_cols
        depth image. ConfigError naming cnn_kernels where a layer's kernel is larger than its
        input: the strides before it (or the image itself) left fewer pixels than it needs."""
        rows, cols, out = image_rows, image_cols, []
        kernels = self.cnn_kernels
        layers = zip(self.cnn_channels, kernels, self.cnn_strides, strict=True)
        for i, (c, k, s) in enumerate(layers):
            if k > min(rows, cols):
                raise ConfigError(
                    "PPOConfig",
                    "cnn_kernels",
                    f"kernels that fit each conv layer's input: the {image_rows}x{image_cols} "
                    f"depth image is {rows}x{cols} pixels at layer {i + 1} of {len(kernels)} "
                    f"(cnn_strides {self.cnn_strides}), smaller than its {k}x{k} kernel",
                    kernels,
                )
            rows, cols = (rows - k) // s + 1, (cols - k) // s + 1
            out.append((rows, cols, c))
        return tuple(out)

    def check_image(self, image_rows: int, image_cols: int) -> None:
        """ConfigError naming the field where this learner's encoder cannot read an image_rows x
        image_cols depth image (`conv_shapes`); the mlp encoder reads any."""
        if self.encoder == "cnn":
            self.conv_shapes(image_rows, image_cols)


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Sampling, stopping and evaluation around the learner. Defaults are the `paper` preset."""

    ppo: PPOConfig = PPOConfig()
    """The learner."""
    seed: int = 0
    """Seed of the first run; run i of `num_seeds` uses `seed + i`."""
    num_seeds: int = 1
    """Independent runs trained together (vmapped over seeds)."""
    num_envs: int = 32
    """Parallel environments."""
    batch_mode: Literal["complete_episodes", "truncate_episodes"] = "complete_episodes"
    """complete_episodes (RLlib's, the paper's): each batch holds only whole episodes, at least
    `train_batch_size` steps of them; an episode still running when the batch is full carries
    its steps into the next batch, so nothing is lost or bootstrapped. truncate_episodes: each
    batch is `train_batch_size / num_envs` steps of every env, bootstrapped with the value of the
    last observation."""
    train_batch_size: int = 10_000
    """Steps per iteration: at least this many (complete_episodes) or exactly this many, a
    multiple of num_envs (truncate_episodes)."""
    chunk_steps: int = 16
    """complete_episodes: steps of every env between two checks of the batch's size."""
    sgd_unroll: int = 1
    """Minibatch updates per iteration of the SGD loop: more cuts an accelerator's per-loop
    overhead (many small minibatches, the paper preset) and costs compile time; the updates,
    their order and results are the same for any value."""
    bootstrap_truncated: bool = False
    """At a time-limit truncation, bootstrap the target with the value of the final observation
    (True) or treat it as terminal, as RLlib 1.x did (False)."""
    max_iterations: int = 100
    """Stop after this many iterations."""
    max_env_steps: int | None = None
    """Stop after the iteration that takes the cumulative env steps to at least this; None for
    no limit."""
    max_train_s: float | None = None
    """Stop after the iteration at which the run's training time (wall-clock seconds since its
    first iteration was dispatched, a resumed run's earlier time included; compile and
    evaluation not counted) reaches this; None for no limit. Unlike the other limits it depends
    on the machine, so two runs with the same config may stop at different iterations (each
    run's metrics.jsonl says where and why: `stop_reason` max_train_s). One process only."""
    stop_goal_rate: float = 0.8
    """The paper's rule: stop once the iteration goal rate exceeds this ..."""
    stop_patience: int = 5
    """... in this many consecutive iterations (iterations that finish no episode neither count
    nor break the streak); 0 switches the rule off."""
    checkpoint_every: int = 10
    """Save a checkpoint every this many iterations (and always after the last)."""
    checkpoint_min_interval_s: float = 0.0
    """... unless the newest checkpoint (or the loop's start) is younger than this many seconds
    of wall-clock: a run whose iterations take milliseconds then does not spend its time saving
    (the fast and worlds presets: 30 s; a save costs ~0.2 s on a GPU host). The last
    iteration's checkpoint is always saved. 0: every `checkpoint_every` iterations."""
    keep_checkpoints: int = 3
    """How many checkpoints to keep."""
    eval_episodes: int = 100
    """Test episodes after training (the paper's 100)."""
    extra_eval_episodes: int = 1000
    """Further test episodes (disjoint starts and goals) for tighter intervals; 0 for none."""
    eval_sampled: bool = True
    """Also evaluate the sampling policy (RLlib's `compute_action` default, so likely the
    paper's), besides the argmax one."""
    devices: int | None = None
    """Local devices of each process that the envs and each SGD minibatch are split over (data
    parallel, `ppo/distributed.py`); None for all. num_envs and ppo.minibatch_size must be
    multiples of devices x processes."""
    coordinator_address: str | None = None
    """Multi-host: host:port of process 0's `jax.distributed` coordinator; None for
    $UAV_RL_COORDINATOR, else $JAX_COORDINATOR_ADDRESS, else a single process."""
    num_processes: int | None = None
    """Multi-host: processes in the job; None for $UAV_RL_NUM_PROCESSES or $JAX_NUM_PROCESSES."""
    process_id: int | None = None
    """Multi-host: this process's index in [0, num_processes) (process 0 writes the run
    directory); None for $UAV_RL_PROCESS_ID or $JAX_PROCESS_ID."""

    def __post_init__(self):
        owner = "TrainConfig"
        if not isinstance(self.ppo, PPOConfig):
            raise ConfigError(owner, "ppo", "a PPOConfig", self.ppo)
        if not _is_int(self.seed) or self.seed < 0:
            raise ConfigError(owner, "seed", "an int >= 0", self.seed)
        for name in (
            "num_seeds",
            "num_envs",
            "train_batch_size",
            "chunk_steps",
            "sgd_unroll",
        ):
            v = getattr(self, name)
            if not (_is_int(v) and v > 0):
                raise ConfigError(owner, name, "an int > 0", v)
        for name in ("max_iterations", "checkpoint_every", "keep_checkpoints"):
            v = getattr(self, name)
            if not (_is_int(v) and v > 0):
                raise ConfigError(owner, name, "an int > 0", v)
        for name in ("stop_patience", "eval_episodes", "extra_eval_episodes"):
            v = getattr(self, name)
            if not (_is_int(v) and v >= 0):
                raise ConfigError(owner, name, "an int >= 0", v)
        for f in dataclasses.fields(self):  # the device counts iterations, steps, seeds in int32
            v = getattr(self, f.name)
            if _is_int(v) and v >= 2**31:
                raise ConfigError(owner, f.name, "an int < 2**31", v)
        if self.seed + self.num_seeds > 2**31:
            raise ConfigError(owner, "seed", f"an int in [0, {2**31 - self.num_seeds}]", self.seed)
        if self.batch_mode not in BATCH_MODES:
            raise ConfigError(owner, "batch_mode", f"one of {BATCH_MODES}", self.batch_mode)
        if self.max_env_steps is not None and not (
            _is_int(self.max_env_steps) and self.max_env_steps > 0
        ):
            raise ConfigError(owner, "max_env_steps", "None or an int > 0", self.max_env_steps)
        v = self.max_train_s
        if v is not None and not (is_real(v) and v > 0):
            raise ConfigError(owner, "max_train_s", "None or a number > 0 (seconds)", v)
        if v is not None and (self.num_processes or 1) > 1:
            where = "None with num_processes > 1 (a wall-clock stop is one process's)"
            raise ConfigError(owner, "max_train_s", where, v)
        v = self.checkpoint_min_interval_s
        if not (is_real(v) and v >= 0):
            raise ConfigError(owner, "checkpoint_min_interval_s", "a number >= 0 (seconds)", v)
        if not (is_real(self.stop_goal_rate) and 0 <= self.stop_goal_rate <= 1):
            raise ConfigError(owner, "stop_goal_rate", "a number in [0, 1]", self.stop_goal_rate)
        for name in ("bootstrap_truncated", "eval_sampled"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(owner, name, "a bool", getattr(self, name))
        if self.batch_mode == "truncate_episodes":
            if self.train_batch_size % self.num_envs:
                raise ConfigError(
                    owner,
                    "train_batch_size",
                    f"a multiple of num_envs={self.num_envs} with truncate_episodes",
                    self.train_batch_size,
                )
        for name in ("devices", "num_processes"):
            v = getattr(self, name)
            if v is not None and not (_is_int(v) and v > 0):
                raise ConfigError(owner, name, "None or an int > 0", v)
        pid, procs = self.process_id, self.num_processes
        if pid is not None and not (_is_int(pid) and 0 <= pid < (procs or pid + 1)):
            allowed = f"an int in [0, {procs})" if procs else "an int >= 0"
            raise ConfigError(owner, "process_id", f"None or {allowed}", pid)
        addr = self.coordinator_address
        if addr is not None and not (
            isinstance(addr, str) and addr.rpartition(":")[0] and addr.rpartition(":")[2].isdigit()
        ):
            raise ConfigError(owner, "coordinator_address", "None or 'host:port'", addr)
        if self.devices is not None:
            total = self.devices * (procs or 1)
            where = f"a multiple of devices x processes = {total}"
            if self.num_envs % total:
                raise ConfigError(owner, "num_envs", where, self.num_envs)
            if self.ppo.minibatch_size % total:
                raise ConfigError(owner, "ppo.minibatch_size", where, self.ppo.minibatch_size)
        if self.ppo.memory != "none":
            self._check_sequences()
        if self.ppo.minibatch_size > self.train_batch_size:
            raise ConfigError(
                owner,
                "ppo.minibatch_size",
                f"<= train_batch_size={self.train_batch_size}",
                self.ppo.minibatch_size,
            )

    def _check_sequences(self) -> None:
        """ConfigError naming the field where a recurrent learner (`PPOConfig.memory`) cannot
        cut the batch into minibatches of whole env sequences (`sequences_per_minibatch`)."""
        owner, memory = "TrainConfig", self.ppo.memory
        if self.batch_mode != "truncate_episodes":
            where = f"truncate_episodes with ppo.memory {memory} (minibatches of whole sequences)"
            raise ConfigError(owner, "batch_mode", where, self.batch_mode)
        t, n, mb = self.rollout_length, self.num_envs, self.ppo.minibatch_size
        if mb % t or n % (mb // t):
            where = (
                f"a multiple of the rollout length T={t} (train_batch_size / num_envs) whose "
                f"sequences (minibatch_size / T) divide num_envs={n}, with ppo.memory {memory}"
            )
            raise ConfigError(owner, "ppo.minibatch_size", where, mb)
        if self.devices is not None:
            total = self.devices * (self.num_processes or 1)
            if self.sequences_per_minibatch % total:
                where = (
                    f"T={t} times a multiple of devices x processes = {total} (each device "
                    f"takes whole sequences), with ppo.memory {memory}"
                )
                raise ConfigError(owner, "ppo.minibatch_size", where, mb)

    @property
    def rollout_length(self) -> int:
        """truncate_episodes: steps of every env per iteration."""
        return self.train_batch_size // self.num_envs

    @property
    def sequences_per_minibatch(self) -> int:
        """A recurrent learner's (`PPOConfig.memory`) SGD minibatch: this many envs' whole
        length-`rollout_length` sequences, `ppo.minibatch_size` steps."""
        return self.ppo.minibatch_size // self.rollout_length

    def replace(self, **changes) -> TrainConfig:
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """JSON-able form (`from_dict` inverts it) without `PROCESS_FIELDS`: where a process
        sits in a job is not part of the run, so a resumed process takes its own."""
        d = dataclasses.asdict(self)
        return {k: v for k, v in d.items() if k not in PROCESS_FIELDS}

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        ppo = dict(d["ppo"])
        for name in PPO_TUPLES:
            if name in ppo:
                ppo[name] = tuple(ppo[name])
        return cls(**{**d, "ppo": PPOConfig(**ppo)})


def paper() -> TrainConfig:
    """RLlib 1.x PPO defaults with a 10,000-step batch of complete episodes (the paper, Sec. 3.3).
    32 envs: on 2 CPU cores an iteration samples ~10,000 steps in ~1.5 s and spends ~3 s on its
    2,340 Adam steps; with carried episodes the env count changes only how stale a carried
    episode's first steps are. 100 iterations (~1 M steps) bound the run so that
    `python -m uav_rl.train` ends within 15 minutes on 2 cores (measured: 9.5 min, evaluation
    included); the paper's run stopped by its goal-rate rule after 54."""
    return TrainConfig()


def fast() -> TrainConfig:
    """brax/purejaxrl-style PPO for time to a high test goal rate: 2048 envs x 32-step
    fragments (65,536 steps an iteration), truncation and the fragment tail bootstrapped from
    the value, gamma 0.995 and GAE lambda 0.95, 4 epochs of 32 minibatches of 2048 (128 Adam
    steps an iteration) at lr 3e-4 with global-norm clipping 0.5, entropy 0.01, no KL penalty
    and no value clipping. Rewards are scaled by 0.01 for learning so values are O(10) and the
    value loss does not swamp the clipped gradient. Stops at a goal rate > 0.9 in 5 iterations.

    Why: with gamma 0.99 the policy first settles on hovering until the time limit (~1.5 M
    steps, test goal rate 0.86 only at 2.3 M); gamma 0.995 makes the goal worth more than
    hovering from the start (0.89 at 2.0 M). Measured with `python -m uav_rl.train --preset
    fast` on the 2-core CPU, seed 0: stopped by the goal-rate rule after 45 iterations (2.9 M
    steps, 393 s of training, 8.4 min in all); test goal rate 0.981 [0.971, 0.987] over 1,100
    episodes (argmax), 0.943 sampled. The paper preset: 0.818 after 100 iterations (1.0 M
    steps, 446 s). Thousands of envs pay off more on an accelerator, where a step of 2048 envs
    costs about what a step of 32 does."""
    return TrainConfig(
        ppo=PPOConfig(
            lr=3e-4,
            gamma=0.995,
            gae_lambda=0.95,
            num_sgd_epochs=4,
            minibatch_size=2048,
            kl_coeff=0.0,
            vf_clip_param=1e9,
            entropy_coeff=0.01,
            grad_clip=0.5,
            reward_scale=0.01,
        ),
        num_envs=2048,
        batch_mode="truncate_episodes",
        train_batch_size=2048 * 32,
        bootstrap_truncated=True,
        max_iterations=150,
        stop_goal_rate=0.9,
        # a GPU runs the whole preset in seconds: the five saves every 10 iterations cost
        # 0.8-1.0 s of its ~3.5 s of training (the same files, `checkpoints_in_loop`)
        checkpoint_min_interval_s=30.0,
    )


def worlds() -> TrainConfig:
    """`fast` for a new world every episode (`python -m uav_rl.train --world random`): the same
    learner and sampling, up to 400 iterations instead of 150, because a policy that must read
    its depth image in worlds it has never seen takes more steps than one that can learn a
    single map's routes. The stopping rule is `fast`'s (goal rate > 0.9 in 5 iterations)."""
    return fast().replace(max_iterations=400)


def camera() -> TrainConfig:
    """`worlds` with the cnn encoder, for a camera-sized depth image: its env (`PRESET_ENV`) is
    a 64x64 image on random worlds, a new world every episode. The encoder is Nature DQN's
    three conv layers, 32/64/64 channels, 8/4/3 kernels, 4/2/1 strides (`PPOConfig`'s cnn
    defaults), which take 64x64 to 4x4x64 = 1,024 features whose receptive field is 36 pixels
    (half the 90-degree view); a pillar of 0.15 m at 8 m, which 9x12 pixels cannot resolve
    (7.5 degrees a pixel), spans 1.5 of these (1.4 degrees a pixel). The learner, sampling and
    stopping rule are `worlds`'s (2048 envs x 32 steps, lr 3e-4, up to 400 iterations); the
    hidden layers (256, 256) take the conv features with heading and distance. Untuned: the
    GPU run that measures it is still to come."""
    base = worlds()
    return base.replace(ppo=dataclasses.replace(base.ppo, encoder="cnn"))


def general() -> TrainConfig:
    """`worlds` for one policy of every world: its env (`PRESET_ENV`) draws each episode's world
    from the training mixture (`--world mix`: the paper map's rim rectangles, random scatters,
    dense fields with rim-to-rim flights, rows of walls) under every realistic imperfection of
    the sensor, camera, timing and airframe (`config.REALISTIC`), and observes the previous
    action. The learner and sampling are `worlds`'s; up to 600 iterations (39 M steps), since
    the mixture asks more of a policy than one family, and the stopping rule is a goal rate
    above 0.95 (sampled actions, under the randomisation) in 5 iterations.

    Measured on one H100 (README "One policy for every world"): with `--max-train-s 270` the
    3 vmapped seeds ran 581 iterations (38 M steps each); the training goal rate (sampled,
    randomised, every family of the mixture) rose to ~0.70 by iteration 150 and stayed there,
    so the 0.95 rule does not fire and the time limit ends the run. The MLP flies the held-out
    families as well as `--memory gru` at 2.3x the iterations per second; `pretrained:general`
    is that MLP."""
    return worlds().replace(max_iterations=600, stop_goal_rate=0.95)


PRESET_FNS = {
    "paper": paper,
    "fast": fast,
    "worlds": worlds,
    "camera": camera,
    "general": general,
}


PRESET_ENV = {
    "paper": {},
    # compiles in 10.5-12.3 s instead of 13.6-15.4 s from a cold cache, same training time
    # (one H200, experiments/results/bench_cold_start_h200_28a9be2*.json)
    "fast": {"substep_unroll": 1},
    "worlds": {"substep_unroll": 1},
    "camera": {
        "substep_unroll": 1,
        "image_rows": 64,
        "image_cols": 64,
        "world": world_families.FAMILIES["random"],
    },
    "general": {
        "substep_unroll": 1,
        "world": world_families.FAMILIES["mix"],
        "obs_prev_action": True,
        **REALISTIC,
    },
}
"""Preset name -> what its runs set of the env (`preset_env`): its compile options, and where a
preset is made for another image or world family (camera), the image size (`image_rows`,
`image_cols`) and the `world`. `--env.FIELD` and `--world` override each; config.json records
the env the run flew."""


def preset_env(name: str, env: EnvConfig | None = None) -> EnvConfig:
    """`env` (default `EnvConfig()`) with what preset `name` sets of it (`PRESET_ENV`)."""
    if name not in PRESET_ENV:
        raise ConfigError("train", "preset", f"one of {PRESETS}", name)
    return (env or EnvConfig()).replace(**PRESET_ENV[name])


def preset(name: str) -> TrainConfig:
    """The named preset, one of `PRESETS`."""
    if name not in PRESET_FNS:
        raise ConfigError("train", "preset", f"one of {PRESETS}", name)
    return PRESET_FNS[name]()
