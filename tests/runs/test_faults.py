"""Numerical faults, injected: a non-finite loss or parameter stops the run with one line naming
the iteration, before that iteration's checkpoint, so the newest checkpoint is the last good one
and loads; a non-finite env state ends its episode as a failure that the iteration's metrics
count, and nothing non-finite reaches the learner."""

import json

import jax
import jax.numpy as jp
import numpy as np
import pytest

from uav_rl import train as train_cli
from uav_rl.ppo import config as C
from uav_rl.ppo import programs
from uav_rl.ppo.train import make_trainer
from uav_rl.runs import checkpoint, loop
from uav_rl.runs.policies import load_policy

FAKE_RUN = [
    "--num-envs", "4",
    "--train-batch-size", "60",
    "--chunk-steps", "4",
    "--num-sgd-epochs", "1",
    "--minibatch-size", "16",
    "--hidden-sizes", "16",
    "--max-iterations", "5",
    "--checkpoint-every", "1",
    "--eval-episodes", "0",
    "--extra-eval-episodes", "0",
]  # fmt: skip


def poisoned_trainers(monkeypatch, fake_env_cls, what: str, at: int):
    """`loop.make_trainer` on the fake env whose iteration `at` returns a NaN `what` (a loss
    statistic, or "params"): its `iteration` (the step as one program) and its `learn` (the
    CLI's step as two) alike."""
    real = loop.make_trainer

    def make(config, env=None, *args, **kwargs):
        t = real(config, fake_env_cls(20), *args, **kwargs)

        def poison(ts, m):
            nan = lambda x: jp.where(ts.iteration == at, jp.nan, x)
            if what == "params":
                return ts.replace(params=jax.tree.map(nan, ts.params)), m
            return ts, {**m, what: nan(m[what])}

        return t._replace(
            iteration=lambda ts: poison(*t.iteration(ts)),
            learn=lambda ts, ro: poison(*t.learn(ts, ro)),
        )

    monkeypatch.setattr(loop, "make_trainer", make)


@pytest.mark.parametrize(
    ("what", "at", "named"), [("total_loss", 3, "total_loss"), ("params", 2, "params['")]
)
def test_nonfinite_stops_with_one_line_and_last_good_checkpoint(
    what, at, named, monkeypatch, fake_env_cls, tmp_path, capsys
):
    poisoned_trainers(monkeypatch, fake_env_cls, what, at)
    run = tmp_path / "run"
    with pytest.raises(SystemExit) as e:
        train_cli.main(["--out", str(run), *FAKE_RUN])
    assert e.value.code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"iteration {at}: non-finite {named}" in err[0], err
    assert f"checkpoint {at - 1} is the last good one" in err[0], err

    assert checkpoint.latest_step(run / "checkpoints") == at - 1
    params, meta = checkpoint.restore_params(run / "checkpoints")
    assert meta["iteration"] == at - 1
    assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(params))
    policy = load_policy(run)
    obs = {"depth": jp.full((9, 12), 0.5), "heading": jp.zeros(()), "distance": jp.ones(())}
    assert 0 <= int(policy(obs, jax.random.PRNGKey(0))) < 15
    # The failing iteration's row is kept as evidence (NaN written as null); a resume drops it.
    rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == list(range(1, at + 1))
    if what != "params":
        assert rows[-1][what] is None


def test_check_finite_names_iteration_seed_and_leaf():
    metrics = {"iteration": np.array([4, 4]), "total_loss": np.array([1.0, 2.0])}
    params = {"policy": {"w": jp.array([[1.0, 2.0], [3.0, jp.inf]])}}
    with pytest.raises(
        loop.NonFiniteError,
        match=r"iteration 4: non-finite params\['policy'\]\['w'\] \(seed 11\)",
    ):
        loop.check_finite(metrics, programs.finite_per_seed(params), seed0=10)
    metrics["total_loss"] = np.array([np.nan, 2.0])
    with pytest.raises(
        loop.NonFiniteError, match=r"iteration 4: non-finite total_loss \(seed 10\)"
    ):
        loop.check_finite(metrics, programs.finite_per_seed(params), seed0=10)
    loop.check_finite(
        {"iteration": np.array([1]), "kl": np.array([0.0])},
        programs.finite_per_seed({"w": jp.ones((1, 3))}),
        seed0=0,
    )


def test_nonfinite_state_resets_to_a_fresh_episode(batch_fns):
    reset, step = batch_fns
    s = reset(jax.random.split(jax.random.PRNGKey(3), 2))
    s = s.replace(data=s.data.replace(qvel=s.data.qvel.at[0, 2].set(jp.nan)))
    nxt = step(s, jp.array([12, 12], jp.int32))
    assert nxt.done.tolist() == [1.0, 0.0]
    assert nxt.info["nonfinite"].tolist() == [1.0, 0.0]
    assert nxt.info["collision"][0] == 0 and nxt.info["goal_reached"][0] == 0
    assert int(nxt.info["steps"][0]) == 0 and int(nxt.info["final_steps"][0]) == 1  # fresh
    assert np.isfinite(np.asarray(nxt.reward)).all()
    assert np.isfinite(np.asarray(nxt.data.qvel)).all()
    assert all(np.isfinite(np.asarray(v)).all() for v in jax.tree.leaves(nxt.obs))


def test_nonfinite_state_is_counted_and_never_reaches_the_learner(env):
    config = C.TrainConfig(
        ppo=C.PPOConfig(num_sgd_epochs=1, minibatch_size=8, hidden_sizes=(16,)),
        num_envs=2,
        batch_mode="truncate_episodes",
        train_batch_size=8,
    )
    trainer = make_trainer(config, env)
    ts = jax.jit(trainer.init)(jax.random.PRNGKey(0))
    qvel = ts.env_state.data.qvel
    ts = ts.replace(
        env_state=ts.env_state.replace(
            data=ts.env_state.data.replace(qvel=qvel.at[0, 0].set(jp.nan))
        )
    )
    ts, m = jax.jit(trainer.iteration)(ts)
    m = jax.device_get(m)
    assert m["episodes"] >= 1
    assert m["nonfinite_rate"] * m["episodes"] == pytest.approx(1.0)  # exactly that episode
    rates = ("goal_rate", "collision_rate", "timeout_rate", "nonfinite_rate")
    assert sum(float(m[k]) for k in rates) == pytest.approx(1.0)
    assert m["mean_return"] < -900  # a failure: the collision penalty
    loop.check_finite(
        jax.tree.map(lambda x: np.asarray(x)[None], m),
        programs.finite_per_seed(jax.tree.map(lambda x: x[None], ts.params)),
        0,
    )
    assert np.isfinite(np.asarray(ts.env_state.data.qvel)).all()
