"""The files of a run directory: the one atomic writer, JSON lines, CSV, JSON values of metrics,
and the one reader of a run's config.json.

Every file a run or a benchmark rewrites goes through `write_atomic` (a kill leaves the old file
or the new one); append-only logs (metrics.jsonl, progress.csv) are appended one whole write at
a time and fsynced, and their readers drop a last line cut short by a kill.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import pathlib
import re
from typing import Any, NamedTuple

import numpy as np

from uav_rl.config import EnvConfig
from uav_rl.ppo.config import PPO_TUPLES, PRESETS, ConfigError, PPOConfig, TrainConfig


def json_value(v: Any) -> Any:
    """`v` as JSON writes it: a NumPy scalar or 0-d array as its Python value, a non-finite
    float as None (null)."""
    if isinstance(v, np.generic | np.ndarray):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def write_atomic(path: str | pathlib.Path, data: str | bytes) -> None:
    """Writes `data` (text, or bytes such as an ONNX model) to a temporary file beside `path`
    (PATH.tmp), fsyncs it and renames it over `path`: a kill leaves the old file or the new one,
    never a part; an error leaves no temporary."""
    path = pathlib.Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb" if isinstance(data, bytes) else "w") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def append_jsonl(path: pathlib.Path, *records: dict[str, Any]) -> None:
    """Appends one JSON line per record with a single write, then flushes and fsyncs (once: an
    iteration's seeds together)."""
    line = "".join(json.dumps({k: json_value(v) for k, v in r.items()}) + "\n" for r in records)
    with open(path, "a") as f:
        f.write(line)
        f.flush()
        os.fsync(f.fileno())


def read_jsonl(path: pathlib.Path) -> list[dict[str, Any]]:
    """The records of a JSON-lines file, without a last line cut short by a kill (no newline)."""
    if not path.exists():
        return []
    lines = path.read_text().split("\n")[:-1]  # the piece after the last newline is unfinished
    return [json.loads(line) for line in lines if line.strip()]


def _csv_text(rows: list[list[Any]]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    return buf.getvalue()


def _csv_row(columns: list[str], record: dict[str, Any]) -> list[Any]:
    """`record`'s values in `columns`' order as metrics.jsonl writes them; null (NaN) and a
    missing key as an empty cell."""
    values = [json_value(record.get(k)) for k in columns]
    return ["" if v is None else v for v in values]


def _csv_columns(record: dict[str, Any]) -> list[str]:
    return [k for k, v in record.items() if not isinstance(json_value(v), list | dict)]


def append_csv(path: pathlib.Path, *records: dict[str, Any]) -> None:
    """Appends each record as one CSV row in the columns of the file's header (the first
    record's scalar keys, in order, written first when the file is new) with a single write,
    then flushes and fsyncs."""
    header = ""
    if path.exists():
        with open(path) as f:
            header = f.readline()
    rows = [] if header else [_csv_columns(records[0])]
    columns = next(csv.reader([header])) if header else rows[0]
    rows.extend(_csv_row(columns, r) for r in records)
    with open(path, "a") as f:
        f.write(_csv_text(rows))
        f.flush()
        os.fsync(f.fileno())


def write_csv(path: pathlib.Path, records: list[dict[str, Any]]) -> None:
    """`records` as a CSV file (header + one row each), atomically; no file for no records."""
    if not records:
        path.unlink(missing_ok=True)
        return
    columns = _csv_columns(records[0])
    write_atomic(path, _csv_text([columns, *(_csv_row(columns, r) for r in records)]))


class ConfigFileError(ValueError):
    """A config file that cannot be used; the message (one line) names the file and the key."""


class RunConfig(NamedTuple):
    """What a run's config.json says: the run's configs and the file's JSON."""

    train: TrainConfig
    env: EnvConfig  # the env the run trained on; the paper's for a file without "env"
    preset: str | None  # the preset the run started from, if any
    record: dict[str, Any]  # the whole JSON object (provenance included)


RUN_KEYS = ("preset", "train", "env", "provenance")
"""The keys of a run's config.json (`runs.loop.write_config`); a file with none of them is a
bare `TrainConfig.to_dict()`."""


def read_config(path: str | pathlib.Path) -> RunConfig:
    """The configs of a run's config.json (`train`, `env`, `preset`, `provenance`), or of a bare
    `TrainConfig.to_dict()` JSON (the paper's env then). Fields left out take their defaults, so
    files written before a field existed load; `EnvConfig.from_dict` reads the env's older forms,
    and `train.substep_unroll` (the trainer's once) is read as `env.substep_unroll`.
    ConfigFileError (one line: the file, the section.field and what it allows) for a file that
    is missing, not complete JSON, not an object, a run's without "train", or has an unknown key
    or a bad value."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise ConfigFileError(f"{path} is missing")
    try:
        record = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ConfigFileError(f"{path} is not complete JSON (unfinished or corrupt): {e}") from e
    if not isinstance(record, dict):
        raise ConfigFileError(f"{path} must hold a JSON object; got {type(record).__name__}")
    bare = not any(k in record for k in RUN_KEYS)
    if not bare:
        for key in record:
            if key not in RUN_KEYS:
                raise ConfigFileError(f"{path}: unknown key {key}; allowed: {', '.join(RUN_KEYS)}")
        if "train" not in record:
            raise ConfigFileError(
                f"{path}: train is missing (a run's config.json holds {', '.join(RUN_KEYS)})"
            )
        name = record.get("preset")
        if name is not None and name not in PRESETS:
            raise ConfigFileError(f"{path}: preset must be one of {PRESETS} or null; got {name!r}")
    train, env = (record, {}) if bare else (record["train"], record.get("env", {}))
    if isinstance(train, dict) and "substep_unroll" in train and isinstance(env, dict):
        # written when the substep unroll was the trainer's: an env compile option now
        train, env = dict(train), dict(env)
        env.setdefault("substep_unroll", train.pop("substep_unroll"))
    train = _train_config(path, train, "" if bare else "train.")
    if not isinstance(env, dict):
        raise ConfigFileError(f"{path}: env must be a JSON object; got {env!r}")
    try:
        env = EnvConfig.from_dict(env)
    except ConfigError as e:
        known = re.fullmatch(r"a known key \((.*)\)", e.allowed)
        if known:
            raise ConfigFileError(
                f"{path}: unknown key env.{e.field}; allowed: {known.group(1)}"
            ) from e
        raise ConfigFileError(f"{path}: env.{e.field} must be {e.allowed}; got {e.value!r}") from e
    except (TypeError, ValueError) as e:  # a shape no check foresaw: still one line
        raise ConfigFileError(f"{path}: env is not a valid EnvConfig: {e}") from e
    return RunConfig(train, env, None if bare else record.get("preset"), record)


def _train_config(path: pathlib.Path, train: Any, where: str) -> TrainConfig:
    """The `TrainConfig` of `train` (the file's JSON under `where`), strictly."""
    ppo = train.get("ppo", {}) if isinstance(train, dict) else None
    for d, cls, prefix in ((train, TrainConfig, where), (ppo, PPOConfig, f"{where}ppo.")):
        if not isinstance(d, dict):
            raise ConfigFileError(f"{path}: {prefix.rstrip('.')} must be a JSON object")
        names = [f.name for f in dataclasses.fields(cls)]
        for key in d:
            if key not in names:
                raise ConfigFileError(
                    f"{path}: unknown key {prefix}{key}; allowed: {', '.join(names)}"
                )
    ppo = dict(ppo)
    for name in PPO_TUPLES:
        if isinstance(ppo.get(name), list):
            ppo[name] = tuple(ppo[name])
    try:
        return TrainConfig(**{**train, "ppo": PPOConfig(**ppo)})
    except ConfigError as e:
        inner = f"{where}ppo." if str(e).startswith("PPOConfig.") else where
        raise ConfigFileError(
            f"{path}: {inner}{e.field} must be {e.allowed}; got {e.value!r}"
        ) from e
    except TypeError as e:  # a shape no check foresaw: still one line
        what = where.rstrip(".") or "the file"
        raise ConfigFileError(f"{path}: {what} is not a valid TrainConfig: {e}") from e
