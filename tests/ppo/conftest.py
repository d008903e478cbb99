"""Fixtures of the PPO tests. `FakeAutoResetEnv`: a tiny auto-resetting env with AutoReset's
info contract, for fast tests of batching.

Each episode lasts a random 1..max_episode_steps steps; the observation's first three depth
pixels hold (episode index within this env, step index within the episode, episode length),
so a test can tell from a flat observation which episode and step it belongs to. With
`truncate_every=k`, every k-th episode (index % k == k - 1) runs into the time limit instead and
ends truncated, as the real env's do, with its terminal observation in `info["final_obs"]`.

`probed(trainer)`: one iteration together with the SGD data it builds (advantages, targets) and
the rollout it draws, for tests of the iteration's wiring."""

import dataclasses
import functools
from types import SimpleNamespace

import jax
import jax.numpy as jp
import pytest
from flax import struct


@struct.dataclass
class FakeState:
    obs: dict
    reward: jax.Array
    done: jax.Array
    info: dict


class FakeAutoResetEnv:
    num_actions = 15

    def __init__(self, max_episode_steps: int = 20, goal_every: int = 2, truncate_every: int = 0):
        self.config = SimpleNamespace(
            image_rows=9, image_cols=12, max_episode_steps=max_episode_steps, obs_size=9 * 12 + 2
        )
        self.goal_every = goal_every
        self.truncate_every = truncate_every  # 0: no episode reaches the time limit

    def _obs(self, episode, steps, length):
        depth = jp.zeros((9, 12)).at[0, 0].set(episode).at[0, 1].set(steps).at[0, 2].set(length)
        return {"depth": depth, "heading": jp.zeros(()), "distance": jp.ones(())}

    def truncating(self, episode):
        """Whether episode `episode` (int or array) runs into the time limit."""
        k = self.truncate_every
        return episode % k == k - 1 if k else jp.zeros(jp.shape(episode), bool)

    def _length(self, key, episode=0):
        length = jax.random.randint(key, (), 1, self.config.max_episode_steps + 1)
        if not self.truncate_every:
            return length
        return jp.where(self.truncating(episode), self.config.max_episode_steps, length)

    def reset(self, key):
        k_len, k_rng = jax.random.split(key)
        length = self._length(k_len)
        zero = jp.zeros((), jp.float32)
        i0 = jp.zeros((), jp.int32)
        info = {
            "episode": i0,
            "steps": i0,
            "length": length,
            "rng": k_rng,
            "final_return": zero,
            "final_steps": i0,
            "goal_reached": zero,
            "collision": zero,
            "truncated": zero,
            "nonfinite": zero,
            "final_obs": self._obs(0, 0, length),
        }
        return FakeState(self._obs(0, 0, length), zero, zero, info)

    def step(self, state, action):
        info = state.info
        k_len, k_rng = jax.random.split(info["rng"])
        t = info["steps"] + 1
        ended = t >= info["length"]
        done = ended.astype(jp.float32)
        # as in the real env, the time limit truncates an episode that neither reached the goal
        # nor collided
        truncated = ended & self.truncating(info["episode"])
        goal = ended & (info["episode"] % self.goal_every == 0) & ~truncated
        episode = info["episode"] + ended
        length = jp.where(ended, self._length(k_len, episode), info["length"])
        steps = jp.where(ended, 0, t)
        f32 = lambda b: b.astype(jp.float32)
        new = {
            "episode": episode,
            "steps": steps,
            "length": length,
            "rng": k_rng,
            "final_return": t.astype(jp.float32),
            "final_steps": t,
            "goal_reached": f32(goal),
            "collision": f32(ended & ~goal & ~truncated),
            "truncated": f32(truncated),
            "nonfinite": jp.zeros((), jp.float32),
            "final_obs": self._obs(info["episode"], t, info["length"]),
        }
        reward = jp.ones(()) + action.astype(jp.float32) * 0.01
        return FakeState(self._obs(episode, steps, length), reward, done, new)


@pytest.fixture(scope="session")
def fake_env_cls():
    """The class, so tests build fakes with their own episode lengths."""
    return FakeAutoResetEnv


FAKE_L = 20  # max episode steps of the shared fake env


def fake_config():
    """A tiny complete_episodes config for the fake env."""
    from uav_rl.ppo import config as C

    return C.TrainConfig(
        ppo=C.PPOConfig(num_sgd_epochs=2, minibatch_size=16, hidden_sizes=(16,)),
        num_envs=4,
        train_batch_size=60,
        chunk_steps=4,
        max_iterations=4,
    )


@functools.cache
def _compiled(cfg):

    from uav_rl.ppo import train as T

    trainer = T.make_trainer(cfg, FakeAutoResetEnv(FAKE_L))
    return SimpleNamespace(
        trainer=trainer,
        config=cfg,
        init=jax.jit(trainer.init),
        iteration=jax.jit(trainer.iteration),
        rollout=jax.jit(trainer.rollout),
    )


@pytest.fixture(scope="session")
def fake_complete():
    """Trainer and jitted init/iteration/rollout on the fake env, complete_episodes."""
    return _compiled(fake_config())


@pytest.fixture(scope="session")
def fake_truncate():
    """The same with truncate_episodes: 8 steps of 4 envs, bootstrapped truncations."""
    cfg = fake_config().replace(
        batch_mode="truncate_episodes", train_batch_size=32, bootstrap_truncated=True
    )
    return _compiled(cfg)


TRUNC_L = 6  # max episode steps of the truncating fake env
TRUNC_EVERY = 3  # its every third episode is truncated


def truncating_fake_env():
    """A fake whose episodes end at the goal, in a collision and at the time limit."""
    return FakeAutoResetEnv(TRUNC_L, goal_every=2, truncate_every=TRUNC_EVERY)


def fast_fake_config(batch_mode: str = "truncate_episodes", bootstrap_truncated: bool = True):
    """The `fast` preset's learner (gamma, GAE lambda, reward scale, no KL, entropy, clipping)
    on 4 envs with a 48-step batch, tiny networks."""
    from uav_rl.ppo import config as C

    fast = C.fast()
    return fast.replace(
        ppo=dataclasses.replace(fast.ppo, minibatch_size=16, hidden_sizes=(16,)),
        num_envs=4,
        batch_mode=batch_mode,
        train_batch_size=48,
        chunk_steps=4,
        bootstrap_truncated=bootstrap_truncated,
        max_iterations=4,
    )


def probed(trainer):
    """jitted `probe(ts) -> (next state, metrics, data, rollout)`: `trainer.iteration(ts)`, the
    `losses.Minibatch` it builds for SGD (flat [R * N]: standardised advantages, value targets),
    and `trainer.rollout` on the key the iteration samples with (re-drawn: the iteration does
    not return its rollout; compare `data.obs` with it to be sure it is the same)."""
    from uav_rl.ppo import losses

    def probe(ts):
        seen = []
        real = losses.Minibatch

        def spy(*args, **kwargs):
            seen.append(real(*args, **kwargs))
            return seen[-1]

        # active while `iteration` is traced, which is the only time this body runs
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(losses, "Minibatch", spy)
            new, metrics = trainer.iteration(ts)
        (data,) = seen
        _, k_roll, _ = jax.random.split(ts.rng, 3)
        return new, metrics, data, trainer.rollout(ts, k_roll)

    return jax.jit(probe)


@functools.cache
def _truncating_probe(batch_mode: str, bootstrap_truncated: bool):
    from uav_rl.ppo import train as T

    cfg = fast_fake_config(batch_mode, bootstrap_truncated)
    trainer = T.make_trainer(cfg, truncating_fake_env())
    return SimpleNamespace(
        trainer=trainer, config=cfg, init=jax.jit(trainer.init), probe=probed(trainer)
    )


WIRING_CASES = [
    ("complete_episodes", False),
    ("complete_episodes", True),
    ("truncate_episodes", False),
    ("truncate_episodes", True),
]


@pytest.fixture(
    scope="session", params=WIRING_CASES, ids=[f"{m}-bootstrap_{b}" for m, b in WIRING_CASES]
)
def truncating_probe(request):
    """Trainer, jitted init and `probed` iteration on the truncating fake env, `fast` learner,
    for each batch mode with bootstrap_truncated off and on."""
    return _truncating_probe(*request.param)


@pytest.fixture(scope="session")
def fast_probe():
    """`truncating_probe`'s truncate_episodes, bootstrap_truncated case: the `fast` preset."""
    return _truncating_probe("truncate_episodes", True)
