"""Fixtures of the PPO tests. `FakeAutoResetEnv`: a tiny auto-resetting env with AutoReset's
info contract, for fast tests of batching.

Each episode lasts a random 1..max_episode_steps steps; the observation's first three depth
pixels hold (episode index within this env, step index within the episode, episode length),
so a test can tell from a flat observation which episode and step it belongs to."""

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

    def __init__(self, max_episode_steps: int = 20, goal_every: int = 2):
        self.config = SimpleNamespace(
            image_rows=9, image_cols=12, max_episode_steps=max_episode_steps, obs_size=9 * 12 + 2
        )
        self.goal_every = goal_every

    def _obs(self, episode, steps, length):
        depth = jp.zeros((9, 12)).at[0, 0].set(episode).at[0, 1].set(steps).at[0, 2].set(length)
        return {"depth": depth, "heading": jp.zeros(()), "distance": jp.ones(())}

    def _length(self, key):
        return jax.random.randint(key, (), 1, self.config.max_episode_steps + 1)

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
        goal = ended & (info["episode"] % self.goal_every == 0)
        episode = info["episode"] + ended
        length = jp.where(ended, self._length(k_len), info["length"])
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
            "collision": f32(ended & ~goal),
            "truncated": jp.zeros((), jp.float32),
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


def _compiled(cfg):
    from types import SimpleNamespace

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
