"""The learner's pytrees and metrics keep their names and order: a checkpoint restores the
`TrainState` by key path, and metrics.jsonl's columns are the metrics' keys (in the sorted
order a jitted program returns a dict in)."""

import dataclasses

import jax

from uav_rl.ppo import train as T
from uav_rl.task import OUTCOMES

TRANSITION = (
    "obs", "action", "logits", "value", "reward", "done", "trunc_value", "ep_return",
    "ep_length", "goal", "collision", "timeout", "nonfinite",
)  # fmt: skip
TRAIN_STATE = (
    "params", "opt_state", "env_state", "carry", "carry_present", "rng", "iteration",
    "env_steps", "kl_coeff", "streak", "stop_code", "hidden",
)  # fmt: skip
"""`hidden` is None (no leaf) without memory, so runs written before it restore unchanged."""
METRICS = (
    "iteration", "env_steps", "iteration_env_steps", "batch_steps", "episodes", "mean_return",
    "goal_rate", "collision_rate", "timeout_rate", "nonfinite_rate", "mean_episode_length",
    "policy_loss", "vf_loss", "total_loss", "kl", "kl_coeff", "entropy", "streak", "stop_code",
)  # fmt: skip


def test_pytree_fields_are_the_checkpoints():
    assert T.Transition._fields == TRANSITION
    assert tuple(OUTCOMES) == TRANSITION[-4:]  # the outcome fields come from the task
    assert tuple(f.name for f in dataclasses.fields(T.TrainState)) == TRAIN_STATE


def test_metrics_keys_and_their_order(fake_complete):
    t = fake_complete.trainer
    ts = jax.eval_shape(t.init, jax.random.PRNGKey(0))
    ro = jax.eval_shape(t.rollout, ts, ts.rng)
    for metrics in (
        jax.eval_shape(t.iteration, ts)[1],
        jax.eval_shape(t.guarded_iteration, ts)[1],
        jax.eval_shape(t.learn, ts, ro)[1],
    ):
        assert tuple(metrics) == tuple(sorted(METRICS))
