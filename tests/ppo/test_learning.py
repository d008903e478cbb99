"""Learning: a fixed seed and budget on CPU must beat the greedy baseline on the test split by
a wide margin (greedy: 0.0 % goal rate over 1,000 test episodes,
experiments/results/baselines_cpu.json; it is rerun here on the same episodes)."""

import jax
import jax.numpy as jp
import pytest

from uav_rl import baselines, evaluation
from uav_rl.ppo import config as C
from uav_rl.ppo import networks as nets
from uav_rl.ppo import train as T

# The paper's algorithm (complete episodes, lambda = 1, adaptive KL) with a smaller batch, fewer
# epochs and a larger step: ~200 k env steps, about a minute on 2 CPU cores.
CONFIG = C.paper().replace(
    train_batch_size=5000,
    max_iterations=40,
    stop_patience=0,
    ppo=C.PPOConfig(lr=2e-4, num_sgd_epochs=10, minibatch_size=256),
)
EPISODES = 200


@pytest.mark.slow
def test_beats_greedy_on_test_split(test_env):
    train = jax.jit(T.make_train(CONFIG))
    ts, metrics = train(jax.random.PRNGKey(0))
    assert int(ts.iteration) == CONFIG.max_iterations
    assert float(jp.max(metrics["goal_rate"][-10:])) > 0.3  # training episodes

    networks = nets.make_networks(test_env.num_actions, CONFIG.ppo.hidden_sizes)
    scale = CONFIG.ppo.distance_scale_m

    def sampled(state, key):
        # RLlib's compute_action samples by default; an early policy's argmax loops in place
        logits = networks.logits(ts.params, nets.flatten_obs(state.obs, scale))
        return nets.sample_action(key, logits)

    key = jax.random.key(0)
    learned = evaluation.run_episodes(test_env, sampled, key, EPISODES)
    greedy = evaluation.run_episodes(test_env, baselines.greedy_policy(test_env), key, EPISODES)
    rate, floor = float(learned["goal_reached"].mean()), float(greedy["goal_reached"].mean())
    print(f"test goal rate: PPO {rate:.3f}, greedy {floor:.3f} over {EPISODES} episodes")
    assert rate >= 0.15 and rate >= floor + 0.1, (rate, floor)
