"""Nothing lost: a training run SIGKILLed at any point and restarted with `python -m uav_rl.train
--resume RUN_DIR` (no other flag) ends with the uninterrupted run's state, metrics and
evaluation, bit for bit on the CPU.

One chain of processes: a run is killed at the first point, resumed and killed at the next, ...,
and resumed a last time to its end; then compared with a reference run of the same seed. The
reference trains first, in the background beside the first (short) killed process, so that every
later process finds its programs in the session's XLA cache. The first kill is a SIGKILL from
this test as soon as the run's config.json is on disk (before its first checkpoint); each later
killed process is `python -m uav_rl.train` run through `DRIVER`, which SIGKILLs it (signal 9, as
from outside) at a named point. After each kill the run directory must hold only what the
reference wrote (complete metrics rows of the reference, finalized checkpoints) plus the kill
point's litter, which the next resume must ignore and clean.

Two more kills' litter is another's plus one file, so the chain adds that file to the other's
litter rather than spending a process (7 s on a 2-core CPU) on each: a kill once checkpoint N's
commit_success.txt is written, before the rename, leaves the litter of `tmp:N` plus that file;
a resume killed while it rewrites metrics.jsonl leaves the directory it found plus
metrics.jsonl.tmp (the rewrite is the resume's first write to the run directory).
`docs/robustness.md` tabulates the points.
"""

import json
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest

from uav_rl.runs import checkpoint, files

from ..conftest import train_in_background, unoptimised

TINY = [
    "--num-envs", "4",
    "--train-batch-size", "128",
    "--num-sgd-epochs", "1",
    "--minibatch-size", "64",
    "--max-iterations", "6",
    "--checkpoint-every", "1",
    "--keep-checkpoints", "2",
    "--eval-episodes", "2",
    "--extra-eval-episodes", "0",
    "--no-eval-sampled",
]  # fmt: skip
VOLATILE_METRICS = ("sps", "wall_s")
"""metrics.jsonl keys that measure the clock, the only ones a resume may change."""
VOLATILE_EVAL = ("eval_wall_s", "provenance", "wall_s")
"""eval.json keys (at any depth) that measure the clock or name the process."""

# Runs `python -m uav_rl.train ARGS` and SIGKILLs it at POINT (argv[1]):
#   half:N     half of iteration N's metrics row is written (a write cut short)
#   tmp:N      checkpoint N's items are written in N.orbax-checkpoint-tmp, it is not finalized
#   delete:N   checkpoint N is finalized; the retention deleting an old step is half done
#   eval       the final evaluation has begun
DRIVER = r"""
import os, signal, sys
point, argv = sys.argv[1], sys.argv[2:]
kind, _, n = point.partition(":")
n = int(n or 0)
die = lambda: os.kill(os.getpid(), signal.SIGKILL)
from orbax.checkpoint._src.path import atomicity, deleter
from uav_rl import train
from uav_rl.runs import evaluate, files
if kind == "half":
    append = files.append_jsonl
    def hook(path, rec):
        if int(rec["iteration"]) == n:
            with open(path, "a") as f:
                f.write(files.json.dumps({k: files.json_value(v) for k, v in rec.items()})[:40])
            die()
        append(path, rec)
    files.append_jsonl = hook
elif kind == "tmp":
    finalize = atomicity.AtomicRenameTemporaryPath.finalize
    async def hook(self, *a, **k):
        if self.get_final().name == str(n):
            die()
        return await finalize(self, *a, **k)
    atomicity.AtomicRenameTemporaryPath.finalize = hook
elif kind == "delete":
    import shutil
    delete = deleter.StandardCheckpointDeleter.delete
    def hook(self, step):
        if not (self._directory / str(n)).is_dir():
            return delete(self, step)
        shutil.rmtree(self._directory / str(step) / "packed")  # half deleted
        die()
    deleter.StandardCheckpointDeleter.delete = hook
elif kind == "eval":
    def hook(*a, **k):
        die()
    evaluate.evaluate_params = hook
train.main(argv)
raise SystemExit("the kill point was never reached")
"""

CHAIN = [
    "external",  # this test's SIGKILL once config.json is written: the resume starts afresh
    "half:2",
    "tmp:3",  # then commit_success.txt in 3's tmp dir and a cut-short rewrite (`plant`)
    "delete:5",
    "eval",
]


def rows(path):
    """metrics.jsonl's complete rows without the volatile keys."""
    if not path.exists():
        return []
    text = path.read_text()
    complete = text[: text.rfind("\n") + 1]
    return [
        {k: v for k, v in json.loads(line).items() if k not in VOLATILE_METRICS}
        for line in complete.splitlines()
    ]


def stable(x):
    """eval.json without its volatile keys."""
    if isinstance(x, dict):
        return {k: stable(v) for k, v in x.items() if k not in VOLATILE_EVAL}
    if isinstance(x, list):
        return [stable(v) for v in x]
    return x


def steps_on_disk(run):
    ckpts = run / "checkpoints"
    return sorted(p.name for p in ckpts.iterdir()) if ckpts.is_dir() else []


def train_cmd(*args):
    return [sys.executable, "-m", "uav_rl.train", *map(str, args)]


def driver_cmd(point, *args):
    return [sys.executable, "-c", DRIVER, point, *map(str, args)]


@pytest.fixture(scope="module")
def fast_env(cache_env):
    """`cache_env` with LLVM unoptimised: every process of this module compiles the same tiny
    run's programs and the runs are compared only with each other (`conftest.unoptimised`)."""
    return unoptimised(cache_env)


@pytest.fixture(scope="module")
def reference(tmp_path_factory, fast_env):
    """The uninterrupted run, started in the background: a function that waits for it to end
    and returns its run directory."""
    out = tmp_path_factory.mktemp("ref") / "run"
    yield from train_in_background(["--out", out, *TINY], fast_env, out)


def kill_once_config_is_written(cmd, run, env):
    """Runs `cmd` and SIGKILLs it as soon as `run`/config.json exists."""
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    while proc.poll() is None:
        if (run / "config.json").exists():
            proc.send_signal(signal.SIGKILL)
            break
        time.sleep(0.002)
    _, err = proc.communicate()
    return proc.returncode, err.decode()


def plant(run, step):
    """Adds to a `tmp:STEP` kill's litter what two other kills would have left on top of it:
    checkpoint STEP's commit_success.txt (the kill after it is written, before the rename)
    and the metrics.jsonl.tmp of a resume killed while rewriting metrics.jsonl (the rows up to
    the newest finalized checkpoint, written whole beside the file, not renamed over it)."""
    (run / "checkpoints" / f"{step}{checkpoint.TMP_SUFFIX}" / "commit_success.txt").write_text(
        "committed"
    )
    kept = [r for r in files.read_jsonl(run / "metrics.jsonl") if r["iteration"] < step]
    (run / "metrics.jsonl.tmp").write_text("".join(json.dumps(r) + "\n" for r in kept))


def litter(point, run):
    """What a kill at `point` left in the run directory, for `check_litter`: metrics.jsonl's
    text and complete rows, the checkpoint directory's names, and the point's own litter."""
    kind, _, n = point.partition(":")
    return {
        "config": (run / "config.json").exists(),
        "text": (run / "metrics.jsonl").read_text() if (run / "metrics.jsonl").exists() else "",
        "done": rows(run / "metrics.jsonl"),
        "names": steps_on_disk(run),
        "tmp_dir": (run / "checkpoints" / (n + checkpoint.TMP_SUFFIX)).is_dir(),
        "eval": (run / "eval.json").exists(),
    }


def check_litter(point, left, ref_rows):
    """The run directory after a kill at `point` (`litter`): complete rows are the
    reference's; the point's own litter is there (so the kill happened where it was meant to)."""
    text, done, names = left["text"], left["done"], left["names"]
    assert done == ref_rows[: len(done)], point
    assert [r["iteration"] for r in done] == list(range(1, len(done) + 1)), point
    kind, _, n = point.partition(":")
    if kind == "external":
        assert left["config"] and not done and not names, left
    elif kind == "half":
        assert not text.endswith("\n") and len(done) == int(n) - 1
    elif kind == "tmp":
        assert left["tmp_dir"] and n not in names and len(done) == int(n), names
    elif kind == "delete":
        assert n in names and len([s for s in names if s.isdigit()]) == 3, names
    elif kind == "eval":
        assert not left["eval"] and len(done) == len(ref_rows)


@pytest.mark.slow
def test_kill_anywhere_then_resume_is_exact(reference, fast_env, tmp_path):
    run = tmp_path / "run"
    tried, ref_rows = [], None
    for i, point in enumerate(CHAIN):
        args = ["--out", run, *TINY] if i == 0 else ["--resume", run]
        if point == "external":
            rc, err = kill_once_config_is_written(train_cmd(*args), run, fast_env)
        else:
            proc = subprocess.run(
                driver_cmd(point, *args), capture_output=True, text=True, env=fast_env
            )
            rc, err = proc.returncode, proc.stderr
        assert rc == -signal.SIGKILL, (point, rc, err[-3000:])
        if ref_rows is None:  # the next processes find the reference's compiled programs
            ref_dir = reference()
            ref_rows = rows(ref_dir / "metrics.jsonl")
            assert [r["iteration"] for r in ref_rows] == list(range(1, 7))
        check_litter(point, litter(point, run), ref_rows)
        if point.startswith("tmp:"):
            plant(run, int(point.split(":")[1]))
        tried.append(point)
    proc = subprocess.run(train_cmd("--resume", run), capture_output=True, text=True, env=fast_env)
    assert proc.returncode == 0, proc.stderr[-3000:]

    # The same rows, once each, whole; the same checkpoints (bitwise), nothing left over.
    assert rows(run / "metrics.jsonl") == ref_rows
    assert (run / "metrics.jsonl").read_text().endswith("\n")
    assert steps_on_disk(run) == steps_on_disk(ref_dir) == ["5", "6"]
    assert not (run / "metrics.jsonl.tmp").exists()
    for step in (5, 6):
        a = checkpoint.restore_arrays(run / "checkpoints", step)
        b = checkpoint.restore_arrays(ref_dir / "checkpoints", step)
        assert a.keys() == b.keys()
        for k in a:
            assert a[k].dtype == b[k].dtype and np.array_equal(a[k], b[k]), (step, k)
    ev = json.loads((run / "eval.json").read_text())
    assert stable(ev) == stable(json.loads((ref_dir / "eval.json").read_text()))
    # Every segment's rows were the reference's (check_litter) and so is the end: all exact.
    print(f"kill points tried {len(tried)}, resumed exactly {len(tried)}: {', '.join(tried)}")


def test_unfinished_steps_and_cut_short_rows_are_ignored(tmp_path, fake_complete):
    ts = fake_complete.init(jax.random.PRNGKey(0))
    mngr = checkpoint.manager(tmp_path, keep=2)
    checkpoint.save(mngr, 1, ts, {"wall_s": 0.0})
    mngr.close()
    litter = tmp_path / ("2" + checkpoint.TMP_SUFFIX)
    litter.mkdir()
    (litter / "commit_success.txt").write_text("half")
    (tmp_path / ("3" + checkpoint.TMP_SUFFIX)).mkdir()  # a save cut before its commit file
    assert checkpoint.latest_step(tmp_path) == 1
    assert litter.exists()  # readers (evaluate, load_policy) never remove a save in progress
    checkpoint.manager(tmp_path).close()  # the writer does
    assert sorted(p.name for p in tmp_path.iterdir()) == ["1"]

    path = tmp_path / "m.jsonl"
    files.write_atomic(path, '{"iteration": 1}\n{"iteration": 2}\n{"iter')
    assert [r["iteration"] for r in files.read_jsonl(path)] == [1, 2]
    assert not path.with_name("m.jsonl.tmp").exists()


def test_checkpoint_of_another_config_is_refused(tmp_path, fake_complete, fake_truncate):
    config = fake_complete.config
    ts = fake_complete.init(jax.random.PRNGKey(0))
    mngr = checkpoint.manager(tmp_path)
    checkpoint.save(mngr, 1, ts, {"wall_s": 0.0}, config=config)
    mngr.close()
    abstract = jax.eval_shape(fake_complete.trainer.init, jax.random.PRNGKey(0))
    more = config.replace(max_iterations=50, max_env_steps=10**6)  # limits may change
    restored, meta, _ = checkpoint.restore(tmp_path, abstract, config=more)
    assert meta["fingerprint"]["num_envs"] == config.num_envs
    other = config.replace(ppo=config.ppo.__class__(**{**vars(config.ppo), "lr": 1e-3}))
    with pytest.raises(checkpoint.IncompatibleCheckpoint, match=r"ppo\.lr=5e-05.*ppo\.lr=0\.001"):
        checkpoint.restore(tmp_path, abstract, config=other)
    wrong = jax.eval_shape(fake_truncate.trainer.init, jax.random.PRNGKey(0))
    with pytest.raises(checkpoint.IncompatibleCheckpoint, match="does not fit"):
        checkpoint.restore(tmp_path, wrong)


def test_same_seed_same_numbers(fake_complete):
    """Determinism in one process (the kill chain above shows it across processes)."""

    def run(seed):
        ts = fake_complete.init(jax.random.PRNGKey(seed))
        out = []
        for _ in range(3):
            ts, m = fake_complete.iteration(ts)
            out.append(jax.device_get(m))
        return ts, out

    (ts_a, m_a), (ts_b, m_b), (_, m_c) = run(1), run(1), run(2)
    assert all(
        np.array_equal(x, y)
        for x, y in zip(jax.tree.leaves(ts_a), jax.tree.leaves(ts_b), strict=True)
    )
    assert jax.tree.map(np.array_equal, m_a, m_b) == jax.tree.map(lambda _: True, m_a)
    assert not all(
        np.array_equal(x, y)
        for x, y in zip(jax.tree.leaves(m_a), jax.tree.leaves(m_c), strict=True)
    )
