"""The policies shipped in the package (`pretrained:NAME`) load and fly as recorded: on CPU, the
first held-out episodes of each family end as `experiments/generalize.py` recorded them on the
GPU (same episode keys; a few may differ where float rounding flips a close call)."""

import json

import jax
import numpy as np
import pytest

import uav_rl
from uav_rl import evaluation
from uav_rl.evaluation import EVAL_KEY
from uav_rl.ppo import networks as nets
from uav_rl.runs import policies

SHIPPED = ("pretrained:fast", "pretrained:random", "pretrained:general")
EPISODES = 100  # the recorded outcomes
MAX_DIFFERENT = 2  # episodes that may end otherwise (CPU vs GPU float rounding of a close call;
# measured: 0 for fast and random, 3 and 9 for their seed index 1, a different policy)

# the family each shipped policy is checked on: held-out random worlds (one compile for fast and
# random; general observes its previous action too), flown ideal as generalize.py flies them
FAMILY = "random"
RECORDED = ("paper", "random", "forest", "city")  # the families their figures were flown on


def _record(name: str) -> dict:
    return json.loads((policies.resolve_run(name) / "pretrained.json").read_text())


def test_the_documented_policies_are_shipped_with_their_figures():
    assert set(SHIPPED) <= set(policies.pretrained_names())
    for name in SHIPPED:
        record = _record(name)
        assert record["eval_key"] == EVAL_KEY
        for fam in RECORDED:
            seed0 = record["held_out"][fam]["seed_index_0"]
            assert len(seed0["outcomes_first_100"]) == 100
            assert seed0["num_episodes"] >= 1000


def test_unknown_pretrained_name_lists_the_shipped_ones():
    with pytest.raises(ValueError, match="pretrained:fast"):
        policies.resolve_run("pretrained:nope")


@pytest.fixture(scope="module")
def flown():
    """The first EPISODES held-out episodes of FAMILY for each shipped policy, one rollout
    compiled for all (same network and observation)."""
    envs, out = {}, {}
    for name in SHIPPED:
        cfg = policies.load_env_config(name).ideal()
        cfg = cfg.replace(world=uav_rl.FAMILIES[FAMILY], split="test")
        env = envs.setdefault(cfg, uav_rl.make_env(cfg))
        train_cfg = policies.load_config(name)
        networks = nets.make_networks(cfg.num_actions, train_cfg.ppo.hidden_sizes)
        act = policies.act_fn(networks, train_cfg.ppo, True)
        out[name] = evaluation.run_episodes(
            env,
            act,
            jax.random.key(EVAL_KEY),
            EPISODES,
            policy_params=policies.load_params(name),
        )
    return out


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_policy_flies_held_out_episodes_as_recorded(flown, name):
    recorded = _record(name)["held_out"][FAMILY]["seed_index_0"]["outcomes_first_100"]
    eps = flown[name]
    got = np.select(
        [eps["goal_reached"], eps["collision"], eps["nonfinite"]], ["g", "c", "n"], default="t"
    )
    different = int(np.sum(got != np.array(list(recorded[:EPISODES]))))
    assert different <= MAX_DIFFERENT, (name, "".join(got), recorded[:EPISODES])


def test_seed_index_picks_one_of_the_shipped_seeds():
    """`load_params` / `load_policy(seed_index=...)` pick seed k of a 3-seed run, and an index
    past the last names the range."""
    p0, p1 = (policies.load_params("pretrained:random", k) for k in (0, 1))
    leaves0, leaves1 = jax.tree.leaves(p0), jax.tree.leaves(p1)
    assert [x.shape for x in leaves0] == [x.shape for x in leaves1]
    assert not all(np.array_equal(a, b) for a, b in zip(leaves0, leaves1, strict=True))
    with pytest.raises(ValueError, match=r"seed_index must be in \[0, 3\)"):
        policies.load_params("pretrained:random", 3)
