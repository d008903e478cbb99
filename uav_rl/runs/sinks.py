"""Where a training run reports: each iteration's records (one per seed that ran it: the
learner's metrics with `seed`, `sps`, `wall_s` and `stop_reason`) go to every sink of the run's
list, in order. A sink is anything with `write(records)` and `close()`.

- `JsonlSink`: RUN_DIR/metrics.jsonl, one JSON object per iteration and seed, each line whole.
- `CsvSink`: RUN_DIR/progress.csv, the same rows as CSV (Stable-Baselines3's progress.csv).
- `TensorBoardSink`: RUN_DIR/tensorboard/, `seed<S>/training/<key>` scalars (tensorboardX).
- `ProgressLine`: the printed line: the iteration out of max_iterations, env steps, return,
  goal rate, steps/s, the training time so far and an estimate of the time left to the cap
  (max_iterations, or max_env_steps or max_train_s if it comes first; the goal-rate rule may
  stop the run earlier).
"""

from __future__ import annotations

import math
import pathlib
import time
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np

from uav_rl.ppo.config import TrainConfig
from uav_rl.runs import files

TENSORBOARD_INSTALL = 'pip install -e ".[tensorboard]"'
"""How to get tensorboardX: the `tensorboard` extra."""

Records = list[dict[str, Any]]


class Sink(Protocol):
    def write(self, records: Records) -> None: ...

    def close(self) -> None: ...


class JsonlSink:
    """Appends an iteration's records to a JSON-lines file, one write and one fsync."""

    def __init__(self, path: pathlib.Path):
        self.path = path

    def write(self, records: Records) -> None:
        files.append_jsonl(self.path, *records)

    def close(self) -> None:
        pass


class CsvSink:
    """Appends an iteration's records to a CSV file under its header, one write and one fsync."""

    def __init__(self, path: pathlib.Path):
        self.path = path

    def write(self, records: Records) -> None:
        files.append_csv(self.path, *records)

    def close(self) -> None:
        pass


def tensorboard_writer_class():
    """tensorboardX's SummaryWriter; ImportError naming the extra if it is not installed."""
    try:
        from tensorboardX import SummaryWriter
    except ImportError:
        raise ImportError(
            f"tensorboard logging needs tensorboardX, which is not installed: {TENSORBOARD_INSTALL}"
        ) from None
    return SummaryWriter


class TensorBoardSink:
    """Each record's numbers as `seed<S>/training/<key>` scalars at its iteration."""

    def __init__(self, writer_class: Any, directory: pathlib.Path):
        self.writer = writer_class(str(directory))

    def write(self, records: Records) -> None:
        for rec in records:
            for k, v in rec.items():
                v = files.json_value(v)
                if isinstance(v, int | float) and k not in ("iteration", "seed"):
                    tag = f"seed{rec['seed']}/training/{k}"
                    self.writer.add_scalar(tag, v, int(rec["iteration"]))

    def close(self) -> None:
        self.writer.close()


class ProgressLine:
    """The progress line of each iteration, through `log`; the estimate of the time left uses
    the mean iteration time of this process since `start()`."""

    def __init__(self, config: TrainConfig, log: Callable[[str], None]):
        self.config, self.log = config, log
        self.start()

    def start(self) -> None:
        self.t_start, self.iterations = time.perf_counter(), 0

    def write(self, records: Records) -> None:
        self.iterations += 1
        iteration_s = (time.perf_counter() - self.t_start) / self.iterations
        elapsed_s = max(float(r["wall_s"]) for r in records)
        self.log(progress_line(records, self.config, elapsed_s=elapsed_s, iteration_s=iteration_s))

    def close(self) -> None:
        pass


def hms(seconds: float) -> str:
    """`seconds` as H:MM:SS."""
    s = round(seconds)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def iterations_left(rec: dict[str, Any], config: TrainConfig) -> int:
    """Iterations until `rec`'s seed reaches max_iterations, or max_env_steps at its mean env
    steps per iteration so far if that comes first; 0 once it has stopped."""
    if rec["stop_reason"] is not None:
        return 0
    it, steps = int(rec["iteration"]), int(rec["env_steps"])
    left = config.max_iterations - it
    if config.max_env_steps is not None and steps > 0:
        left = min(left, math.ceil((config.max_env_steps - steps) / (steps / it)))
    return max(left, 0)


def progress_line(
    records: Records, config: TrainConfig, *, elapsed_s: float, iteration_s: float
) -> str:
    """The iteration's progress line: means over the seeds that ran it; `elapsed_s` the run's
    training time, `iteration_s` the mean time of an iteration so far (for the estimate)."""

    def mean(k: str) -> float:
        return np.nanmean([np.nan if r[k] is None else float(r[k]) for r in records])

    it = max(int(r["iteration"]) for r in records)
    steps = max(int(r["env_steps"]) for r in records)
    cap = config.max_iterations
    seeds = f" | seeds {len(records)}/{config.num_seeds}" if config.num_seeds > 1 else ""
    left = max(iterations_left(r, config) for r in records)
    eta_s = left * iteration_s
    if config.max_train_s is not None:
        eta_s = min(eta_s, max(config.max_train_s - elapsed_s, 0.0))
    eta = f"eta {hms(eta_s)} to the cap" if left else "eta 0:00:00 (stopped)"
    with np.errstate(all="ignore"):
        return (
            f"iter {it:{len(str(cap))}d}/{cap} | steps {steps:>10,d} | "
            f"return {mean('mean_return'):8.1f} | goal {mean('goal_rate'):.3f} | "
            f"{mean('sps'):8,.0f} steps/s{seeds} | elapsed {hms(elapsed_s)} | {eta}"
        )
