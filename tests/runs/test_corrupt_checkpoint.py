"""Corrupt checkpoints: a checkpoint with any file that a read needs truncated or emptied, or
with an item directory missing, raises `checkpoint.CorruptCheckpoint`, one line naming the step,
its directory and what is wrong; evaluate exits 2 with that line where the step was asked for,
and otherwise flies the newest intact checkpoint after one warning line; `train --resume`
moves a corrupt newest checkpoint aside (`STEP.corrupt`, never deleted) with one warning line
and resumes from the one before exactly as a resume from that step would; with no intact
checkpoint it exits 2 and changes nothing.

Two run directories, each made once: `made`, a config.json and checkpoints 1-3 of random
params (no training; evaluate's episodes are stubbed, as in tests/test_evaluate_cli.py), and
`trained`, a 4-iteration run on the fake env through `python -m uav_rl.train`'s `main`
(checkpoints 2-4), for the resumes."""

import dataclasses
import json
import pathlib
import shutil
import sys
from types import SimpleNamespace

import jax
import numpy as np
import pytest

from uav_rl import evaluate, export, plot, render, rendering
from uav_rl import train as train_cli
from uav_rl.config import EnvConfig
from uav_rl.ppo import networks as nets
from uav_rl.ppo.config import PPOConfig, TrainConfig
from uav_rl.ppo.train import TrainState
from uav_rl.runs import checkpoint, loop
from uav_rl.runs import evaluate as run_evaluation

CONFIG = TrainConfig(seed=3, num_seeds=2, ppo=PPOConfig(hidden_sizes=(8,)))
"""`made`'s config: two seeds of a network whose kernels (110 x 8 random floats) are too big
for OCDBT to inline, so each item has a data file of its own to cut short."""
STEPS = (1, 2, 3)


def _file(step_dir: pathlib.Path, item: str, name: str) -> pathlib.Path:
    """File `name` of item `item` ("data": the item's largest data file, its values)."""
    if name != "data":
        return step_dir / item / name
    return max((p for p in (step_dir / item).rglob("*") if p.parent.name == "d"), key=_size)


def _size(p: pathlib.Path) -> int:
    return p.stat().st_size


# (kind, what is done to it, whether a params-only read (evaluate, render, plot, export) needs it)
KINDS = [
    ("params/data", "truncated", True),
    ("params/manifest.ocdbt", "truncated", True),
    ("params/_METADATA", "emptied", True),
    ("params/array_metadatas/process_0", "truncated", True),
    ("packed/data", "truncated", False),
    ("packed/manifest.ocdbt", "emptied", False),
    ("packed/_METADATA", "truncated", False),
    ("meta/metadata", "truncated", True),
    ("layout/metadata", "emptied", False),
    ("_CHECKPOINT_METADATA", "truncated", True),
    ("params", "missing", True),
    ("packed", "missing", False),
    ("meta", "missing", True),
    ("layout", "missing", False),
]


def corrupt(step_dir: pathlib.Path, kind: str, how: str) -> pathlib.Path:
    """Does `how` (truncated: half its bytes kept; emptied; missing: an item directory
    removed) to file or item `kind` of `step_dir`; returns its path."""
    if how == "missing":
        shutil.rmtree(step_dir / kind)
        return step_dir / kind
    item, _, name = kind.rpartition("/")
    path = _file(step_dir, item, name) if item else step_dir / name
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2] if how == "truncated" else b"")
    return path


def one_line(text: str) -> str:
    lines = text.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def _state(params) -> TrainState:
    empty = {f.name: None for f in dataclasses.fields(TrainState)}
    return TrainState(**{**empty, "params": params})


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """A run directory: config.json and checkpoints 1-3 of random params; its params by step."""
    run = tmp_path_factory.mktemp("made") / "run"
    run.mkdir()
    env = EnvConfig()
    loop.write_config(run, CONFIG, None, SimpleNamespace(config=env))
    networks = nets.make_networks(env.num_actions, CONFIG.ppo.hidden_sizes)
    shapes = jax.eval_shape(lambda k: networks.init(k, env.obs_size), jax.random.PRNGKey(0))
    mngr = checkpoint.manager(run / "checkpoints")
    saved = {}
    for step in STEPS:
        rng = np.random.default_rng(step)
        saved[step] = jax.tree.map(
            lambda x, rng=rng: rng.normal(size=(CONFIG.num_seeds, *x.shape)).astype(np.float32),
            shapes,
        )
        meta = {"wall_s": 0.0, "iteration": step}
        params = jax.tree.map(jax.numpy.asarray, saved[step])  # device arrays, as a run's
        checkpoint.save(mngr, step, _state(params), meta, config=CONFIG)
    mngr.close()
    return SimpleNamespace(run=run, params=saved, abstract=jax.eval_shape(lambda: _state(saved[3])))


@pytest.fixture
def copy(made, tmp_path):
    """A copy of `made`'s run directory, to corrupt."""
    run = tmp_path / "run"
    shutil.copytree(made.run, run)
    return run


@pytest.fixture
def fake_episodes(monkeypatch):
    """runs.evaluate.evaluate_params replaced by a recorder of the params it was given."""
    calls = []

    def evaluate_params(networks, ppo, params, env, **kw):
        calls.append(params)
        return {"seeds": [0, 1]}

    monkeypatch.setattr(run_evaluation, "evaluate_params", evaluate_params)
    return calls


def same(a, b) -> bool:
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    return len(la) == len(lb) and all(np.array_equal(x, y) for x, y in zip(la, lb, strict=True))


def test_the_flat_layout_tells_corrupt_from_incompatible(made, tmp_path):
    """A multi-process run's checkpoint (item `state`, no packing): an abstract state it does
    not fit is IncompatibleCheckpoint, found from the item's metadata before any array is read;
    a cut-short array is CorruptCheckpoint."""
    ckpts = tmp_path / "flat"
    mngr = checkpoint.manager(ckpts)
    checkpoint.save(mngr, 1, _state(made.params[1]), {"wall_s": 0.0}, packed=False)
    mngr.close()
    restored, _, _ = checkpoint.restore(ckpts, made.abstract)
    assert same(restored.params, made.params[1])
    wrong = jax.eval_shape(lambda: _state(jax.tree.map(lambda x: x[:1], made.params[1])))
    with pytest.raises(checkpoint.IncompatibleCheckpoint, match="does not fit the run's state"):
        checkpoint.restore(ckpts, wrong)
    corrupt(ckpts / "1", "state/data", "truncated")
    with pytest.raises(checkpoint.CorruptCheckpoint, match=r"is corrupt: state/ cannot be read"):
        checkpoint.restore(ckpts, made.abstract)
    with pytest.raises(checkpoint.CorruptCheckpoint, match=r"is corrupt: state/ cannot be read"):
        checkpoint.restore_arrays(ckpts)


@pytest.mark.parametrize(("kind", "how", "params_need_it"), KINDS)
def test_each_file_kind_raises_one_line_and_evaluate_exits_2(
    kind, how, params_need_it, made, copy, fake_episodes, capfd
):
    ckpts = copy / "checkpoints"
    corrupt(ckpts / "3", kind, how)
    # the whole checkpoint (a resume's read): always
    with pytest.raises(checkpoint.CorruptCheckpoint) as e:
        checkpoint.restore(ckpts, made.abstract, 3, config=CONFIG)
    message = str(e.value)
    assert "\n" not in message and message.startswith(f"checkpoint 3 in {ckpts} is corrupt: ")
    assert kind.split("/")[0] in message, message  # names the item (or the file) at fault
    assert e.value.step == 3 and e.value.directory == ckpts
    capfd.readouterr()
    # params and meta only (evaluate, render, plot, export): where they need the file
    if params_need_it:
        with pytest.raises(checkpoint.CorruptCheckpoint, match=r"^checkpoint 3 in .* is corrupt"):
            checkpoint.restore_params(ckpts, 3)
        with pytest.raises(SystemExit) as exit_:
            evaluate.main([str(copy), "--step", "3", "--episodes", "2"])
        assert exit_.value.code == 2
        err = one_line(capfd.readouterr().err)
        assert err.startswith(f"{evaluate.PROG}: error: RUN: checkpoint 3 in {ckpts}"), err
        assert not fake_episodes
    else:  # the params are whole: evaluate flies them
        params, _ = checkpoint.restore_params(ckpts, 3)
        assert same(params, made.params[3])
        evaluate.main([str(copy), "--step", "3", "--episodes", "2"])
        assert same(fake_episodes[0], made.params[3])
        assert not capfd.readouterr().err.strip()


@pytest.mark.parametrize("kind", ["params/data", "meta/metadata"])
def test_evaluate_falls_back_to_the_newest_intact_checkpoint(
    kind, made, copy, fake_episodes, capfd
):
    """No --step: the user named the run, so a corrupt newest checkpoint is passed over with
    one warning line, and the result names the step flown."""
    ckpts = copy / "checkpoints"
    corrupt(ckpts / "3", kind, "truncated")
    capfd.readouterr()
    evaluate.main([str(copy), "--episodes", "2"])
    err = one_line(capfd.readouterr().err)
    assert err.startswith(f"{evaluate.PROG}: warning: checkpoint 3 in {ckpts} is corrupt: "), err
    assert err.endswith("; using checkpoint 2 instead"), err
    result = json.loads((copy / "eval_test_argmax_2.json").read_text())
    assert result["checkpoint_step"] == 2
    assert same(fake_episodes[0], made.params[2])
    assert sorted(p.name for p in ckpts.iterdir()) == ["1", "2", "3"]  # a reader moves nothing


def test_evaluate_with_no_intact_checkpoint_exits_2(copy, fake_episodes, capfd):
    ckpts = copy / "checkpoints"
    for step in STEPS:
        corrupt(ckpts / str(step), "params/data", "emptied")
    capfd.readouterr()
    with pytest.raises(SystemExit) as e:
        evaluate.main([str(copy), "--episodes", "2"])
    assert e.value.code == 2
    err = one_line(capfd.readouterr().err)
    assert err.startswith(
        f"{evaluate.PROG}: error: RUN: no intact checkpoint in {ckpts}: "
        "checkpoint 3, 2, 1 are all corrupt (3: params/"
    ), err
    assert not fake_episodes


@pytest.mark.parametrize("cli", [evaluate, render, plot, export])
def test_every_reading_command_exits_2_where_no_checkpoint_is_intact(
    cli, copy, tmp_path, monkeypatch, capfd
):
    """evaluate, render, plot and export: one line, status 2, nothing written (render's
    renderer stubbed: it is started before the policy is loaded, and needs OpenGL; export
    with its extra, as CI's second pass runs it)."""
    if cli is export:
        pytest.importorskip("jax2onnx")
    monkeypatch.setattr(
        rendering, "make_renderer", lambda *a, **k: SimpleNamespace(close=lambda: None)
    )
    ckpts = copy / "checkpoints"
    for step in STEPS:
        corrupt(ckpts / str(step), "meta/metadata", "emptied")
    out = tmp_path / "out"
    argv = {
        evaluate: ["--episodes", "1", "--out", f"{out}.json"],
        render: ["--episodes", "1", "--out", f"{out}.gif"],
        plot: ["--episodes", "1", "--out", f"{out}.png"],
        export: ["--out", f"{out}.onnx"],
    }[cli]
    capfd.readouterr()
    with pytest.raises(SystemExit) as e:
        cli.main([str(copy), *argv])
    assert e.value.code == 2
    err = one_line(capfd.readouterr().err)
    name = "RUN"
    assert err == (
        f"{cli.PROG}: error: {name}: no intact checkpoint in {ckpts}: checkpoint 3, 2, 1 are "
        "all corrupt (3: meta/ cannot be read (meta/metadata is empty: Expecting value: line 1 "
        "column 1 (char 0)))"
    ), err
    assert not list(tmp_path.glob("out*"))


def test_export_falls_back_and_names_the_step_it_read(made, copy, tmp_path, capfd):
    pytest.importorskip("jax2onnx")
    onnx = pytest.importorskip("onnx")

    ckpts = copy / "checkpoints"
    corrupt(ckpts / "3", "params/data", "emptied")
    capfd.readouterr()
    export.main([str(copy), "--out", str(tmp_path / "p.onnx")])
    err = one_line(capfd.readouterr().err)
    assert err.startswith(f"{export.PROG}: warning: checkpoint 3 in {ckpts} is corrupt: "), err
    assert err.endswith("; using checkpoint 2 instead"), err
    meta = export.onnx_meta(onnx.load(tmp_path / "p.onnx"))
    assert json.loads(meta["provenance"])["step"] == 2


def test_newest_intact_reads_the_newest_only_unless_it_is_corrupt(made, copy):
    ckpts = copy / "checkpoints"
    read = []

    def params_of(step):
        read.append(step)
        return checkpoint.restore_params(ckpts, step)[0]

    skipped = []
    params, step = checkpoint.newest_intact(ckpts, params_of, lambda e, s: skipped.append((e, s)))
    assert (step, read, skipped) == (3, [3], []) and same(params, made.params[3])

    corrupt(ckpts / "3", "params/data", "truncated")
    corrupt(ckpts / "2", "meta", "missing")
    read.clear()
    params, step = checkpoint.newest_intact(ckpts, params_of, lambda e, s: skipped.append((e, s)))
    assert (step, read) == (1, [3, 2, 1]) and same(params, made.params[1])
    assert [(e.step, s) for e, s in skipped] == [(3, 1), (2, 1)]  # newest first
    assert "its item directory meta/ is missing" in str(skipped[1][0])
    # an explicit step is read as asked, corrupt or not
    with pytest.raises(checkpoint.CorruptCheckpoint):
        checkpoint.restore_params_step(ckpts, 3, skipped=lambda e, s: None)
    with pytest.raises(FileNotFoundError):
        checkpoint.newest_intact(copy / "none", params_of)


def test_late_callbacks_of_a_failed_read_are_dropped(copy, monkeypatch):
    """TensorStore reads still in flight when a restore fails call back into orbax's closed
    event loop later; Python reports those as unraisable `RuntimeError: Event loop is closed`
    tracebacks on stderr. After a failed read they are dropped, and nothing else is."""
    seen = []
    monkeypatch.setattr(sys, "unraisablehook", seen.append)

    def call_soon_threadsafe():  # where asyncio raises it
        raise RuntimeError("Event loop is closed")

    def unraisable(f):
        try:
            f()
        except Exception as e:
            return SimpleNamespace(exc_type=type(e), exc_value=e, exc_traceback=e.__traceback__)

    def other():
        raise RuntimeError("Event loop is closed")

    sys.unraisablehook(late := unraisable(call_soon_threadsafe))
    assert seen == [late]  # before a failed read: as ever
    corrupt(copy / "checkpoints" / "3", "packed/data", "truncated")
    with pytest.raises(checkpoint.CorruptCheckpoint):
        checkpoint.restore_arrays(copy / "checkpoints", 3)
    sys.unraisablehook(unraisable(call_soon_threadsafe))
    sys.unraisablehook(elsewhere := unraisable(other))
    assert seen == [late, elsewhere]

    def shard_read():  # orbax >= 0.12: a shard read of the failed restore, collected unawaited
        raise Exception("Encountered error while reading array index: (slice(0, 2, 1),)")

    def coroutine(name):
        return SimpleNamespace(
            **vars(unraisable(shard_read)), object=SimpleNamespace(__qualname__=name)
        )

    sys.unraisablehook(coroutine("_read_array_index_and_device_put"))
    sys.unraisablehook(mine := coroutine("my_coroutine"))
    assert seen == [late, elsewhere, mine]


def test_move_aside_keeps_every_corrupt_copy(copy):
    ckpts = copy / "checkpoints"
    assert checkpoint.move_aside(ckpts, 3) == ckpts / "3.corrupt"
    shutil.copytree(ckpts / "2", ckpts / "3")
    assert checkpoint.move_aside(ckpts, 3) == ckpts / "3.corrupt.2"
    assert checkpoint.finalized_steps(ckpts) == [1, 2]  # out of orbax's list (and retention's)
    assert checkpoint.latest_step(ckpts) == 2


# ---------------------------------------------------------------- train --resume

TINY = [
    "--num-envs", "4",
    "--train-batch-size", "60",
    "--chunk-steps", "4",
    "--num-sgd-epochs", "1",
    "--minibatch-size", "16",
    "--hidden-sizes", "16",
    "--max-iterations", "4",
    "--checkpoint-every", "1",
    "--keep-checkpoints", "3",
    "--eval-episodes", "0",
    "--extra-eval-episodes", "0",
]  # fmt: skip
VOLATILE = ("sps", "wall_s")


def rows(run: pathlib.Path) -> list[dict]:
    lines = (run / "metrics.jsonl").read_text().splitlines()
    return [{k: v for k, v in json.loads(x).items() if k not in VOLATILE} for x in lines]


@pytest.fixture(scope="module")
def trained(tmp_path_factory, fake_env_cls):
    """A 4-iteration run on the fake env (checkpoints 2, 3, 4), and `loop.make_trainer` kept
    on the fake env for the module's resumes."""
    real = loop.make_trainer
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(
            loop, "make_trainer", lambda config, env=None, *a, **k: real(config, fake_env_cls(20))
        )
        run = tmp_path_factory.mktemp("trained") / "run"
        train_cli.main(["--out", str(run), *TINY])
        assert checkpoint.finalized_steps(run / "checkpoints") == [2, 3, 4]
        yield run


@pytest.mark.parametrize(("kind", "how"), [("packed/data", "truncated"), ("params", "missing")])
def test_resume_moves_a_corrupt_newest_aside_and_resumes_from_the_one_before(
    kind, how, trained, tmp_path, capfd
):
    run = tmp_path / "run"
    shutil.copytree(trained, run)
    ckpts = run / "checkpoints"
    bad = corrupt(ckpts / "4", kind, how).relative_to(ckpts / "4")
    size = (ckpts / "4" / bad).stat().st_size if how != "missing" else None
    left = sorted(str(p.relative_to(ckpts / "4")) for p in (ckpts / "4").rglob("*"))
    capfd.readouterr()
    train_cli.main(["--resume", str(run)])
    out, err = capfd.readouterr()
    err = one_line(err)
    assert err.startswith(f"{train_cli.PROG}: warning: checkpoint 4 in {ckpts} is corrupt: "), err
    assert err.endswith(
        f"; moved it to {ckpts / '4.corrupt'}, resuming from checkpoint 3 (the iterations "
        "after it train again)"
    ), err
    assert f"resumed {run} at iteration 3" in out
    # the corrupt checkpoint is kept as it was, beside the new one
    aside = ckpts / "4.corrupt"
    assert sorted(str(p.relative_to(aside)) for p in aside.rglob("*")) == left
    if size is not None:
        assert (aside / bad).stat().st_size == size
    assert sorted(p.name for p in ckpts.iterdir()) == ["2", "3", "4", "4.corrupt"]
    # iteration 4 trained again: the same state, bit for bit, and the same rows, once each
    a = checkpoint.restore_arrays(ckpts, 4)
    b = checkpoint.restore_arrays(trained / "checkpoints", 4)
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    assert rows(run) == rows(trained)
    assert len((run / "progress.csv").read_text().splitlines()) == 1 + len(rows(trained))


def test_resume_with_no_intact_checkpoint_exits_2_and_changes_nothing(
    trained, tmp_path, capfd, monkeypatch
):
    """At once: before the iteration is traced or any compile is started in the background."""
    traced = []
    monkeypatch.setattr(loop.programs, "seed_halves", lambda *a: traced.append(a))
    run = tmp_path / "run"
    shutil.copytree(trained, run)
    ckpts = run / "checkpoints"
    for step, kind in zip((2, 3, 4), ("packed/data", "meta/metadata", "layout"), strict=True):
        corrupt(ckpts / str(step), kind, "missing" if kind == "layout" else "truncated")
    before = {str(p.relative_to(run)): p.read_bytes() for p in run.rglob("*") if p.is_file()}
    capfd.readouterr()
    with pytest.raises(SystemExit) as e:
        train_cli.main(["--resume", str(run)])
    assert e.value.code == 2
    err = one_line(capfd.readouterr().err)
    assert err.startswith(
        f"{train_cli.PROG}: error: --resume {run}: no intact checkpoint in {ckpts}: "
        "checkpoint 4, 3, 2 are all corrupt (4: "
    ), err
    after = {str(p.relative_to(run)): p.read_bytes() for p in run.rglob("*") if p.is_file()}
    assert after == before
    assert not traced
