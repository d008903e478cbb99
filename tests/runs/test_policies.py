"""One loader of what flies an episode: a run directory or shipped policy, `greedy`, `oracle`."""

import jax
import numpy as np
import pytest

import uav_rl
from uav_rl.runs import policies


@pytest.fixture(scope="module")
def env():
    return policies.make_env_for("pretrained:fast", split="test")


def test_a_run_flies_its_networks_with_the_loaded_params(env):
    source = policies.policy_source("pretrained:fast", env, deterministic=True)
    assert set(source.episode_kwargs) == {"policy_params"} and source.plan is None
    assert source.title == "fast (seed index 0)"
    state = jax.vmap(env.reset)(jax.random.split(jax.random.key(1), 4))
    keys = jax.random.split(jax.random.key(2), 4)
    got = jax.vmap(source.act, in_axes=(0, 0, None))(state, keys, source.policy_params)
    want = jax.vmap(policies.load_policy("pretrained:fast"))(state.obs, keys)
    np.testing.assert_array_equal(got, want)


def test_baselines_and_unknown_names(env, tmp_path):
    greedy = policies.policy_source("greedy", env)
    assert greedy.episode_kwargs == {} and greedy.title == "greedy baseline"
    oracle = policies.policy_source("oracle", env)
    assert oracle.episode_kwargs == {"act_params": oracle.plan} and callable(oracle.plan)
    with pytest.raises(ValueError, match="greedy.*oracle.*or a run directory"):
        policies.policy_source(tmp_path, env)
    with pytest.raises(ValueError, match="pretrained:fast"):
        policies.policy_source("pretrained:nope", env)


def test_an_env_for_a_run_keeps_its_observation():
    cfg = policies.load_env_config("pretrained:random")
    assert policies.env_for(cfg, split="test").config.image_rows == cfg.image_rows
    with pytest.raises(ValueError, match="keeps the run's image_rows"):
        policies.env_for(cfg, image_rows=3)
    assert uav_rl.make_env_for is policies.make_env_for


def test_the_env_a_source_flies():
    env = policies.source_env("greedy", split="test", world="forest")
    assert env.config.world.family == "forest" and env.config.split == "test"
    run_env = policies.source_env("pretrained:random", split="train")
    assert run_env.config.world.family == "random" and run_env.config.split == "train"
    with pytest.raises(ValueError, match="policy must be 'greedy', 'oracle' or a run directory"):
        policies.source_env("no/such/run", split="test")
