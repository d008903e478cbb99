"""`--eval-key`: evaluate, plot and render draw episode i from fold_in(key(eval_key), i), the
same episodes in all three; the default key is the test set training evaluates."""

import json

import jax
import numpy as np

from uav_rl import evaluate, plot, plotting
from uav_rl.runs.evaluate import evaluate_run


def test_flag_names_the_default_output():
    args = evaluate.parse(["pretrained:fast", "--episodes", "4", "--eval-key", "3"])
    assert args.eval_key == 3 and "key3" in args.out.name
    assert "key" not in evaluate.parse(["pretrained:fast", "--episodes", "4"]).out.name
    assert "key3" in plot.parse(["pretrained:fast", "--eval-key", "3"]).out.name


def test_evaluate_and_plot_fly_the_keys_episodes(tmp_path):
    default, _, _ = plotting.policy_episodes("pretrained:fast", episodes=3)
    other, _, env = plotting.policy_episodes("pretrained:fast", episodes=3, eval_key=3)
    assert not np.allclose(default["start"], other["start"])
    keys = jax.vmap(jax.random.fold_in, (None, 0))(jax.random.key(3), np.arange(3))
    starts = jax.vmap(lambda k: env.reset(jax.random.split(k)[0]).info["start"])(keys)
    np.testing.assert_allclose(other["start"], starts, atol=1e-6)
    out = tmp_path / "e.json"
    evaluate_run("pretrained:fast", episodes=3, seed_index=0, eval_key=3, out=out)
    record = json.loads(out.read_text())
    assert record["eval_key"] == 3
    # the same three episodes as plot's: their outcomes agree
    assert record["goal_rate"] == float(np.mean(other["goal_reached"]))
