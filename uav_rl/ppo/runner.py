"""Moved: the run directory's files to `uav_rl.runs.files`, the training loop to
`uav_rl.runs.loop`, its reports to `uav_rl.runs.sinks`, evaluation to `uav_rl.runs.evaluate` and
the compiled programs to `uav_rl.ppo.programs`.

renovation: remove once callers move (uav_rl/train.py, uav_rl/evaluate.py, experiments/, tests
outside tests/ppo and tests/runs).
"""

# ruff: noqa: F401  renovation: remove once callers move
from uav_rl.env import make_env
from uav_rl.evaluation import EVAL_KEY
from uav_rl.ppo.programs import cli_trainer, finite_per_seed
from uav_rl.ppo.programs import compile_halves as _compile_halves
from uav_rl.ppo.programs import compile_step as _compile
from uav_rl.ppo.programs import seed_fns as _seed_fns
from uav_rl.ppo.programs import seed_halves as _seed_halves
from uav_rl.ppo.programs import seed_keys as _seed_keys
from uav_rl.ppo.train import make_trainer
from uav_rl.runs import evaluate as _evaluate
from uav_rl.runs.evaluate import evaluate_run, log_evaluations, write_eval
from uav_rl.runs.evaluate import training_summary as _training_summary
from uav_rl.runs.files import (
    append_csv,
    append_jsonl,
    read_jsonl,
    write_atomic,
    write_csv,
)
from uav_rl.runs.files import json_value as _json_value
from uav_rl.runs.loop import (
    NonFiniteError,
    check_finite,
    nonfinite,
    print_flushed,
    train_run,
    write_config,
)
from uav_rl.runs.sinks import TENSORBOARD_INSTALL, tensorboard_writer_class
from uav_rl.runs.sinks import progress_line as _line


def evaluate_params(trainer, params, *, split="test", env=None, **kwargs):
    """The old `evaluate_params(trainer, params, ...)`: `uav_rl.runs.evaluate.evaluate_params`
    with the trainer's networks, learner and first seed, on `env` (default the trainer's env on
    `split`, compiled as the trainer's). renovation: remove once callers move."""
    if env is None:
        env = make_env(trainer.env.config, split=split)
        env = env.with_substep_unroll(trainer.env.substep_unroll)
    return _evaluate.evaluate_params(
        trainer.networks, trainer.config.ppo, params, env, seed=trainer.config.seed, **kwargs
    )
