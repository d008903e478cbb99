"""The run directory's files: whole JSON lines, CSV rows under their header, the atomic writer,
and the one reader of config.json (strict, one-line errors, old files load)."""

import json

import numpy as np
import pytest

from tests import behaviour
from uav_rl.config import EnvConfig
from uav_rl.ppo.config import TrainConfig, camera, fast, preset_env
from uav_rl.runs import files


def test_jsonl_lines_are_whole_and_nan_is_null(tmp_path):
    path = tmp_path / "m.jsonl"
    files.append_jsonl(path, {"a": np.float32(1.5), "b": float("nan"), "c": np.int32(3)})
    files.append_jsonl(path, {"a": 2})
    assert files.read_jsonl(path) == [{"a": 1.5, "b": None, "c": 3}, {"a": 2}]
    assert all(json.loads(x) for x in path.read_text().splitlines())


def test_csv_rows_follow_the_header_and_nan_is_empty(tmp_path):
    path = tmp_path / "p.csv"
    # values as metrics.jsonl writes them: a float32 in full, NaN and None as nothing
    files.append_csv(path, {"iteration": np.int32(1), "loss": np.float32(0.1), "why": None})
    files.append_csv(path, {"loss": float("nan"), "iteration": 2, "why": "goal_rate"})
    assert path.read_text() == "iteration,loss,why\n1,0.10000000149011612,\n2,,goal_rate\n"
    files.write_csv(path, [{"iteration": 1, "loss": 0.25, "why": None}])
    assert path.read_text() == "iteration,loss,why\n1,0.25,\n"
    files.write_csv(path, [])
    assert not path.exists()


def test_atomic_write_leaves_no_temporary_and_a_cut_line_is_dropped(tmp_path):
    path = tmp_path / "m.jsonl"
    files.write_atomic(str(path), '{"iteration": 1}\n{"iteration": 2}\n{"iter')
    assert [r["iteration"] for r in files.read_jsonl(path)] == [1, 2]
    assert not path.with_name("m.jsonl.tmp").exists()


def test_config_reader_reads_runs_old_and_new(tmp_path):
    old = files.read_config(behaviour.OLD_RUN / "config.json")
    assert old.preset == "worlds" and old.env.world.family == "random"
    assert old.train.ppo.hidden_sizes == (16,) and old.record["train"]["num_envs"] == 8
    assert old.train.ppo.encoder == "mlp"  # written before the encoder fields: their defaults
    path = tmp_path / "config.json"
    record = {"preset": "fast", "train": fast().to_dict(), "env": EnvConfig().to_dict()}
    path.write_text(json.dumps(record))
    assert files.read_config(path)[:3] == (fast(), EnvConfig(), "fast")
    cam = {"preset": "camera", "train": camera().to_dict(), "env": preset_env("camera").to_dict()}
    path.write_text(json.dumps(cam))  # lists in JSON, tuples again
    assert files.read_config(path)[:3] == (camera(), preset_env("camera"), "camera")
    path.write_text(json.dumps({"num_envs": 8}))  # a bare TrainConfig, fields left out
    assert files.read_config(path)[:3] == (TrainConfig(num_envs=8), EnvConfig(), None)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (None, "is missing"),
        ('{"train": {', "is not complete JSON"),
        ("[1]", "must hold a JSON object; got list"),
        ('{"train": {"nope": 1}}', "unknown key train.nope; allowed: ppo, seed"),
        ('{"train": {"ppo": {"lr": -1}}}', r"train\.ppo\.lr must be a finite number > 0; got -1"),
        ('{"train": {}, "env": {"split": "val"}}', r"env\.split must be"),
        ('{"train": {}, "env": {"nope": 1}}', r"unknown key env\.nope; allowed: split, world"),
    ],
)
def test_config_reader_errors_are_one_line_naming_the_key(tmp_path, text, message):
    path = tmp_path / "config.json"
    if text is not None:
        path.write_text(text)
    with pytest.raises(files.ConfigFileError, match=message) as e:
        files.read_config(path)
    assert len(str(e.value).splitlines()) == 1 and str(path) in str(e.value)
