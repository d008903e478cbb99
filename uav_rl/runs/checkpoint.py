"""Checkpoints with orbax: the whole `TrainState` (params, optimizer state, RNG, counters,
kl_coeff, stopping-rule streak, env states and carried episode steps: enough to resume a run
bit for bit), the policy/value params on their own (to load a policy without building a
trainer), and a JSON of host-side counters.

Atomic: orbax writes step N into `N.orbax-checkpoint-tmp`, writes `commit_success.txt` there
and renames it to `N`; only renamed (finalized) steps are listed, so a checkpoint interrupted
mid-write (a SIGKILL at any moment) is never restored. `manager` removes such unfinished
directories before it lists the steps; `max_to_keep` retention deletes the oldest steps after
each finalized save. Saves are synchronous (no `wait_until_finished` to forget before exit).
Each checkpoint's meta holds `fingerprint(config)`, so a resume can tell a checkpoint written
under another config (`IncompatibleCheckpoint`). Orbax refuses arrays
of size 0 (the env's empty `act`, the carry rows of truncate_episodes), so the state is saved
without them and rebuilt against an abstract state on restore.

Layout of the state: in a one-process run it is item `packed`, one 1-D array per dtype of every
leaf raveled in key-path order, with item `layout` ([key path, dtype, shape] per leaf) to read
it back: orbax writes each array as its own store at a few milliseconds apiece, so four arrays
save much faster than the state's hundred-odd leaves. A multi-process run, where no process
holds the whole state, saves item `state`, a flat {key path: array} dict sharded as the state
is; `restore` reads either.

Corrupt checkpoints: any failure to read a finalized checkpoint (a file of it truncated or
emptied, an item directory missing) raises `CorruptCheckpoint`, one line naming the step, its
directory and what is wrong; `restore` reads the params item too, so a checkpoint it resumes
from is whole. `newest_intact` reads the newest checkpoint and only where that one is corrupt
the one before, and so on; the writer moves a corrupt step aside (`move_aside`, to
`STEP.corrupt`) and never deletes it.
"""

from __future__ import annotations

import contextlib
import json
import logging
import pathlib
import shutil
import sys
import traceback
from collections.abc import Callable
from typing import Any, TypeVar

import jax
import numpy as np
import orbax.checkpoint as ocp

from uav_rl.ppo.config import TrainConfig
from uav_rl.ppo.train import TrainState

TMP_SUFFIX = ".orbax-checkpoint-tmp"
"""Orbax's name suffix of a step directory that is still being written."""
PACKED, LAYOUT, STATE = "packed", "layout", "state"
"""Item names of the state: packed (one process) with its layout, or flat (several)."""
RESUMABLE_LIMITS = ("max_iterations", "max_env_steps", "max_train_s")
"""Config fields a resumed run may change (`fingerprint` leaves them out)."""
RESULT_NEUTRAL = ("sgd_unroll", "checkpoint_min_interval_s")
"""Config fields that change how a run is compiled or saved, not what it computes: `fingerprint`
leaves them out too, so a checkpoint written before one of them existed (or with another value)
resumes."""
MOVED = ("substep_unroll",)
"""Fields a `TrainConfig` once had that now live elsewhere (`EnvConfig.substep_unroll`, a
compile option of the env): a fingerprint that holds them still fits."""
ADDED_FIELDS = (
    "ppo.encoder",
    "ppo.cnn_channels",
    "ppo.cnn_kernels",
    "ppo.cnn_strides",
    "ppo.memory",
    "ppo.gru_size",
)
"""Config fields (dotted) added since checkpoints were first written, each with a default that
computes what the config did before it existed (the mlp encoder, no memory): a fingerprint
without one was written with its default."""
CORRUPT_SUFFIX = ".corrupt"
"""Name suffix of a corrupt step directory moved aside by `move_aside` (orbax lists only the
directories named by a number, so neither a reader nor retention sees it)."""
REASON_CHARS = 240
"""The most characters of the underlying error a `CorruptCheckpoint` message quotes."""

STEP_METADATA = "_CHECKPOINT_METADATA"
"""Orbax's file of a step's own metadata (item handlers, timestamps), JSON."""

T = TypeVar("T")

ADDED = (".env_state.info['invalid_action']",)
"""Leaves (key paths) the state has gained since checkpoints were first written, each a value
that the next step overwrites (the env's `INVALID_ACTION` flag of the last step): a checkpoint
written before one existed lacks it, and resumes with it zero, its value on a reset."""


class IncompatibleCheckpoint(ValueError):
    """A checkpoint that does not belong to the config it is restored for."""


class CorruptCheckpoint(ValueError):
    """A finalized checkpoint that cannot be read: a file of it truncated, emptied or missing,
    or an item directory missing. One line: `checkpoint STEP in DIR is corrupt: REASON`; `step`
    is None where it says that no checkpoint of `directory` is intact."""

    def __init__(self, directory: str | pathlib.Path, step: int | None, reason: str):
        self.directory, self.step, self.reason = pathlib.Path(directory), step, reason
        super().__init__(
            f"checkpoint {step} in {directory} is corrupt: {reason}"
            if step is not None
            else f"no intact checkpoint in {directory}: {reason}"
        )


def _reason(e: BaseException) -> str:
    """The first line of the innermost error `e` was raised from (orbax wraps TensorStore's
    errors in messages that point at it), at most `REASON_CHARS` characters."""
    while e.__cause__ is not None:
        e = e.__cause__
    text = str(e).strip()
    line = text.splitlines()[0] if text else type(e).__name__
    return line if len(line) <= REASON_CHARS else line[: REASON_CHARS - 3] + "..."


@contextlib.contextmanager
def _reading(directory: str | pathlib.Path, step: int, *items: str, what: str = ""):
    """Any error while items `items` of checkpoint `step` are read (orbax's, TensorStore's,
    the JSON decoder's) raised as a CorruptCheckpoint naming them (the one whose directory the
    error names, where it names one) and `what` of them (e.g. "'s metadata");
    IncompatibleCheckpoint and CorruptCheckpoint pass as they are. Meanwhile the log messages of
    `QUIET` are dropped."""
    try:
        with _quiet():
            yield
    except (IncompatibleCheckpoint, CorruptCheckpoint):
        raise
    except Exception as e:
        _drop_late_callbacks()
        reason = _reason(e)
        named = [i for i in items if f"/{step}/{i}/" in reason]
        found = _diagnose(directory, step, named if len(named) == 1 else items)
        if found:  # the file at fault, and its item
            named, reason = [found[0]], f"{found[1]}: {reason}"
        which = ", ".join(f"{i}/" for i in (named if len(named) == 1 else items))
        raise CorruptCheckpoint(directory, step, f"{which}{what} cannot be read ({reason})") from e


def _drop_late_callbacks() -> None:
    """After a failed read, for the rest of the process: TensorStore reads of the same restore
    that were still in flight complete later and call back into orbax's event loop, which the
    failure has closed; Python reports each as an unraisable `RuntimeError: Event loop is
    closed` (a traceback on stderr, perhaps minutes later in a resumed run); with orbax >= 0.12
    the read's other shard coroutines are collected unawaited, each with the read's error. Only
    those are dropped; every other unraisable goes to the hook that was there."""
    previous = sys.unraisablehook
    if getattr(previous, "drops_late_callbacks", False):
        return

    def hook(unraisable) -> None:
        e = unraisable.exc_value
        frames = traceback.extract_tb(unraisable.exc_traceback)
        late = isinstance(e, RuntimeError) and str(e) == "Event loop is closed"
        if late and any(f.name == "call_soon_threadsafe" for f in frames):
            return
        # orbax >= 0.12: the failed read's other shard reads, never awaited, are collected with
        # their own error, which the CorruptCheckpoint already reported
        coroutine = getattr(getattr(unraisable, "object", None), "__qualname__", "")
        if coroutine == "_read_array_index_and_device_put" and str(e).startswith(
            "Encountered error while reading array index"
        ):
            return
        previous(unraisable)

    hook.drops_late_callbacks = True
    sys.unraisablehook = hook


JSON_FILES = ("metadata", "_METADATA", "_sharding", "process_0")
"""Names of the JSON files orbax writes in an item (`process_0`: under array_metadatas/)."""


def _diagnose(directory: str | pathlib.Path, step: int, items) -> tuple[str, str] | None:
    """After a failed read only: (item, "FILE is empty") for the first empty file of `items`,
    or (item, "FILE is not JSON") for the first of their `JSON_FILES` that does not parse;
    None where neither is found."""
    here = pathlib.Path(directory) / str(step)
    files = [
        (i, p)
        for i in items
        if (here / i).is_dir()
        for p in sorted((here / i).rglob("*"))
        if p.is_file()
    ]
    for i, p in files:
        if p.stat().st_size == 0:
            return i, f"{p.relative_to(here)} is empty"
    for i, p in files:
        if p.name in JSON_FILES:
            try:
                json.loads(p.read_bytes())
            except ValueError:
                return i, f"{p.relative_to(here)} is not JSON"
    return None


def _require(directory: str | pathlib.Path, step: int, items: tuple[str, ...]) -> None:
    """CorruptCheckpoint where checkpoint `step` lacks one of item directories `items`, or its
    step metadata (`STEP_METADATA`, where there is one: orbax writes it when it finalizes a
    step) is no JSON object: orbax would log that and read on, but a file of the step cut short
    says the step was damaged after it was written."""
    here = pathlib.Path(directory) / str(step)
    for item in items:
        if not (here / item).is_dir():
            raise CorruptCheckpoint(directory, step, f"its item directory {item}/ is missing")
    if (here / STEP_METADATA).is_file():
        text = (here / STEP_METADATA).read_bytes()
        try:
            ok = isinstance(json.loads(text), dict)
        except ValueError as e:
            why = "is empty" if not text else f"is not JSON ({_reason(e)})"
            raise CorruptCheckpoint(directory, step, f"{STEP_METADATA} {why}") from e
        if not ok:
            raise CorruptCheckpoint(directory, step, f"{STEP_METADATA} holds no JSON object")


def _state_items(directory: str | pathlib.Path, step: int) -> tuple[str, ...]:
    """The items checkpoint `step` holds its state in: (packed, layout) (one process) or
    (state,) (several); CorruptCheckpoint where it has neither."""
    here = pathlib.Path(directory) / str(step)
    if (here / PACKED).is_dir() or (here / LAYOUT).is_dir():
        return PACKED, LAYOUT
    if (here / STATE).is_dir():
        return (STATE,)
    raise CorruptCheckpoint(directory, step, f"it has neither {PACKED}/ nor {STATE}/")


def fingerprint(config: TrainConfig) -> dict[str, Any]:
    """What a checkpoint must have been written with to resume `config`: its JSON form without
    `RESUMABLE_LIMITS` and `RESULT_NEUTRAL`."""
    free = (*RESUMABLE_LIMITS, *RESULT_NEUTRAL)
    return {k: v for k, v in config.to_dict().items() if k not in free}


def check_fingerprint(meta: dict[str, Any], config: TrainConfig, where: str) -> None:
    """IncompatibleCheckpoint naming the first differing field if `meta` (a checkpoint's) was
    written under another config than `config`; a meta without a fingerprint passes, and one
    without a field of `ADDED_FIELDS` was written with its default."""
    if "fingerprint" not in meta:
        return
    saved = {k: v for k, v in _dotted(meta["fingerprint"]).items() if k not in MOVED}
    defaults = _dotted(json.loads(json.dumps(fingerprint(TrainConfig()))))
    saved = {**{k: defaults[k] for k in ADDED_FIELDS}, **saved}
    want = _dotted(json.loads(json.dumps(fingerprint(config))))
    for key in sorted(set(saved) | set(want)):
        if saved.get(key) != want.get(key):
            raise IncompatibleCheckpoint(
                f"{where} was written with {key}={saved.get(key)!r}; "
                f"the run's config has {key}={want.get(key)!r}"
            )


def _dotted(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """{"ppo.lr": ..., "seed": ...} of a nested dict."""
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_dotted(v, f"{prefix}{k}."))
        else:
            out[prefix + k] = v
    return out


def clean_unfinished(directory: str | pathlib.Path) -> list[str]:
    """Removes the unfinished (never renamed) step directories of a killed save; returns their
    names. Only process 0 does (the others see the same file system)."""
    path = pathlib.Path(directory)
    if jax.process_index() != 0 or not path.is_dir():
        return []
    gone = sorted(p.name for p in path.iterdir() if TMP_SUFFIX in p.name)
    for name in gone:
        shutil.rmtree(path / name, ignore_errors=True)
    return gone


def manager(directory: str | pathlib.Path, keep: int = 3) -> ocp.CheckpointManager:
    """The writer's CheckpointManager over `directory`, keeping the newest `keep` steps, after
    removing unfinished ones (synchronously: orbax's own clean-up runs in a thread that a second
    manager could race)."""
    clean_unfinished(directory)
    with _quiet():
        return ocp.CheckpointManager(
            pathlib.Path(directory).absolute(),
            options=ocp.CheckpointManagerOptions(
                max_to_keep=keep,
                create=True,
                enable_async_checkpointing=False,
                cleanup_tmp_directories=True,
            ),
        )


def _reader(directory: str | pathlib.Path) -> ocp.CheckpointManager:
    """A manager for reading: it lists finalized steps only and removes nothing (orbax's
    `read_only` says so in two warnings a call), so evaluating or loading a policy never
    disturbs a run that is saving."""
    with _quiet():
        return ocp.CheckpointManager(
            pathlib.Path(directory).absolute(),
            options=ocp.CheckpointManagerOptions(
                create=False, enable_async_checkpointing=False, cleanup_tmp_directories=False
            ),
        )


def _flat(tree: Any) -> dict[str, Any]:
    """{key path: leaf} of the leaves with size > 0."""
    leaves = jax.tree_util.tree_leaves_with_path(tree)
    return {jax.tree_util.keystr(p): x for p, x in leaves if x.size > 0}


def _unflat(flat: dict[str, Any], abstract: Any) -> Any:
    """The tree of `abstract` with its leaves from `flat`, zeros for the size-0 ones."""
    paths, treedef = jax.tree_util.tree_flatten_with_path(abstract)
    leaves = [
        flat[jax.tree_util.keystr(p)] if x.size > 0 else jax.numpy.zeros(x.shape, x.dtype)
        for p, x in paths
    ]
    return jax.tree_util.tree_unflatten(treedef, leaves)


def _pack(flat: dict[str, Any]) -> tuple[dict[str, np.ndarray], list[list[Any]]]:
    """({dtype name: 1-D host array}, layout) of `flat`: each dtype's leaves raveled and joined
    in key order; layout is [key path, dtype name, shape] per leaf, in that order."""
    host = jax.device_get(flat)
    groups: dict[str, list[np.ndarray]] = {}
    layout = []
    for key, x in host.items():
        x = np.asarray(x)
        groups.setdefault(x.dtype.name, []).append(x.ravel())
        layout.append([key, x.dtype.name, list(x.shape)])
    return {d: np.concatenate(v) for d, v in groups.items()}, layout


def _unpack(packed: dict[str, np.ndarray], layout: list[list[Any]]) -> dict[str, np.ndarray]:
    """The {key path: array} dict that `_pack` made `packed` and `layout` of."""
    offsets = dict.fromkeys(packed, 0)
    out = {}
    for key, dtype, shape in layout:
        n, at = int(np.prod(shape, dtype=np.int64)), offsets[dtype]
        out[key] = packed[dtype][at : at + n].reshape(shape)
        offsets[dtype] = at + n
    return out


def _check_layout(layout: list[list[Any]], abstract: dict[str, Any], where: str) -> None:
    """IncompatibleCheckpoint naming the first leaf where a packed checkpoint's `layout` and
    the run's flat abstract state differ."""
    saved = {key: (dtype, tuple(shape)) for key, dtype, shape in layout}
    want = {k: (np.dtype(x.dtype).name, tuple(x.shape)) for k, x in abstract.items()}
    for key in sorted(set(saved) | set(want)):
        if saved.get(key) != want.get(key):
            got, need = saved.get(key, "no such leaf"), want.get(key, "no such leaf")
            raise IncompatibleCheckpoint(
                f"{where} does not fit the run's state: {key} is {got} there, {need} here"
            )


def save(
    mngr: ocp.CheckpointManager,
    step: int,
    state: TrainState,
    meta: dict[str, Any],
    config: TrainConfig | None = None,
    packed: bool | None = None,
) -> None:
    """Saves `state`, its params alone, and `meta` (JSON-able; with `config`'s fingerprint) as
    checkpoint `step`; the state `packed` (default: in a one-process run) or leaf by leaf."""
    if config is not None:
        meta = {**meta, "fingerprint": fingerprint(config)}
    items = dict(params=ocp.args.StandardSave(state.params), meta=ocp.args.JsonSave(meta))
    if packed is None:
        packed = jax.process_count() == 1
    if packed:
        arrays, layout = _pack(_flat(state))
        items.update(packed=ocp.args.StandardSave(arrays), layout=ocp.args.JsonSave(layout))
    else:
        items.update(state=ocp.args.StandardSave(_flat(state)))
    mngr.save(step, args=ocp.args.Composite(**items))
    mngr.wait_until_finished()


def latest_step(directory: str | pathlib.Path) -> int | None:
    """The newest committed step, read with a fresh manager (a manager that saved may list a
    step before it is committed)."""
    path = pathlib.Path(directory)
    if not path.is_dir():
        return None
    with _reader(path) as m:
        return m.latest_step()


def finalized_steps(directory: str | pathlib.Path) -> list[int]:
    """The committed steps, oldest first (a fresh reader's list, as `latest_step`)."""
    path = pathlib.Path(directory)
    if not path.is_dir():
        return []
    with _reader(path) as m:
        return sorted(m.all_steps())


def newest_intact(
    directory: str | pathlib.Path,
    read: Callable[[int], T],
    skipped: Callable[[CorruptCheckpoint, int], None] | None = None,
) -> tuple[T, int]:
    """(read(step), step) of the newest committed step that `read` does not find corrupt: the
    newest is read and, only where it raises CorruptCheckpoint, the one before, and so on (an
    intact run reads one). Once one reads, `skipped(error, step read instead)` is called for
    each corrupt one passed over, newest first. FileNotFoundError where there is no checkpoint;
    CorruptCheckpoint (step None; one line naming every step and the newest one's reason) where
    none is intact."""
    steps = finalized_steps(directory)[::-1]
    if not steps:
        raise FileNotFoundError(f"no checkpoint in {directory}")
    errors: list[CorruptCheckpoint] = []
    for step in steps:
        try:
            out = read(step)
        except CorruptCheckpoint as e:
            errors.append(e)
            continue
        for e in errors:
            if skipped is not None:
                skipped(e, step)
        return out, step
    which = ", ".join(str(e.step) for e in errors)
    verb = "is" if len(errors) == 1 else "are all"
    newest = errors[0]
    raise CorruptCheckpoint(
        directory, None, f"checkpoint {which} {verb} corrupt ({newest.step}: {newest.reason})"
    )


def move_aside(directory: str | pathlib.Path, step: int) -> pathlib.Path:
    """Renames step directory `step` to `STEP.corrupt` (`STEP.corrupt.2`, ... where that is
    taken): out of orbax's list of steps, so a resume saves that step afresh and retention never
    deletes it; it is kept for the user to inspect or remove. Returns its new path."""
    path = pathlib.Path(directory)
    aside, n = path / f"{step}{CORRUPT_SUFFIX}", 1
    while aside.exists():
        n += 1
        aside = path / f"{step}{CORRUPT_SUFFIX}.{n}"
    (path / str(step)).rename(aside)
    return aside


def _step_or_raise(m, directory, step: int | None) -> int:
    """`step`, or the newest committed one; FileNotFoundError if there is none."""
    step = m.latest_step() if step is None else step
    if step is None:
        raise FileNotFoundError(f"no checkpoint in {directory}")
    return step


def restore(
    directory: str | pathlib.Path,
    abstract_state: TrainState,
    step: int | None = None,
    config: TrainConfig | None = None,
) -> tuple[TrainState, dict[str, Any], int]:
    """(state, meta, step) of checkpoint `step` (default the newest); `abstract_state` gives the
    tree structure, shapes and dtypes (e.g. `jax.eval_shape(trainer.init, key)`).
    IncompatibleCheckpoint if it was written under another `config` or does not fit
    `abstract_state`; CorruptCheckpoint if any of its items (the params too, which the state
    holds again) cannot be read."""
    with _reader(directory) as m:
        step = _step_or_raise(m, directory, step)
        where = f"checkpoint {step} in {directory}"
        _require(directory, step, ("meta",))
        meta = _restore_meta(m, directory, step)
        if config is not None:  # first: a checkpoint of another run is that, whole or not
            check_fingerprint(meta, config, where)
        items = _state_items(directory, step)
        _require(directory, step, ("params", *items))
        abstract = _flat(abstract_state)
        params = ocp.args.StandardRestore(_local_target(m, directory, step, "params"))
        if items == (STATE,):
            saved = _local_target(m, directory, step, STATE)
            layout = [[k, np.dtype(a.dtype).name, list(a.shape)] for k, a in saved.items()]
            added = _missing_added(abstract, layout)
            _check_layout(layout, abstract, where)
            with _reading(directory, step, STATE, "params"):
                out = m.restore(
                    step,
                    args=ocp.args.Composite(
                        state=ocp.args.StandardRestore(abstract), params=params
                    ),
                )
            flat = out[STATE]
        else:
            flat, layout = _restore_packed(m, directory, step, params=params)
            added = _missing_added(abstract, layout)
            _check_layout(layout, abstract, where)
    flat = {**flat, **{k: jax.numpy.zeros(x.shape, x.dtype) for k, x in added.items()}}
    return _unflat(flat, abstract_state), meta, step


def _missing_added(abstract: dict[str, Any], layout: list[list[Any]]) -> dict[str, Any]:
    """Pops from `abstract` the `ADDED` leaves that a checkpoint of `layout` lacks, and returns
    them: they restore as zeros."""
    saved = {key for key, _, _ in layout}
    return {k: abstract.pop(k) for k in ADDED if k in abstract and k not in saved}


def _restore_meta(m: ocp.CheckpointManager, directory, step: int) -> dict[str, Any]:
    with _reading(directory, step, "meta"):
        meta = m.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]
    if not isinstance(meta, dict):
        raise CorruptCheckpoint(directory, step, "meta/ holds no JSON object")
    return meta


def _restore_packed(
    m: ocp.CheckpointManager, directory, step: int, **also: Any
) -> tuple[dict[str, np.ndarray], list[list[Any]]]:
    """({key path: host array}, layout) of a packed checkpoint's state, read with the items
    `also` (e.g. `params=...`, read to know they are whole)."""
    _require(directory, step, (PACKED, LAYOUT))
    with _reading(directory, step, PACKED, LAYOUT, *also):
        out = m.restore(
            step,
            args=ocp.args.Composite(
                packed=ocp.args.StandardRestore(), layout=ocp.args.JsonRestore(), **also
            ),
        )
        flat = _unpack(out[PACKED], out[LAYOUT])
    return flat, out[LAYOUT]


def _local_target(m: ocp.CheckpointManager, directory, step: int, item: str) -> Any:
    """A restore target for checkpoint item `item`: its saved shapes and dtypes, every array
    whole on this process's first local device. Restoring without a target uses the saved
    shardings, which fails (orbax: "Topology mismatch") on another device count than the one
    that saved, e.g. a policy trained on 2 GPUs loaded on a laptop. CorruptCheckpoint where
    the item's metadata cannot be read (orbax then returns None)."""
    device = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
    path = pathlib.Path(m.directory) / str(step) / item
    with _reading(directory, step, item, what="'s metadata"):
        saved = ocp.StandardCheckpointer().metadata(path)
    if saved is None or saved.item_metadata is None:
        found = _diagnose(directory, step, (item,))
        why = found[1] if found else "orbax reads none from it"
        raise CorruptCheckpoint(directory, step, f"{item}/'s metadata cannot be read ({why})")
    return jax.tree.map(
        lambda a: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=device),
        saved.item_metadata.tree,
        is_leaf=lambda a: hasattr(a, "shape") and hasattr(a, "dtype"),
    )


def restore_arrays(directory: str | pathlib.Path, step: int | None = None) -> dict[str, Any]:
    """{key path: numpy array} of the whole state saved as checkpoint `step` (default the
    newest), without an abstract state: for comparing two runs leaf by leaf. CorruptCheckpoint
    where the state cannot be read."""
    with _reader(directory) as m:
        step = _step_or_raise(m, directory, step)
        if _state_items(directory, step) != (STATE,):
            return _restore_packed(m, directory, step)[0]
        target = _local_target(m, directory, step, STATE)
        with _reading(directory, step, STATE):
            out = m.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore(target)))
            return {k: np.asarray(v) for k, v in out[STATE].items()}


QUIET = {
    "absl": (
        "Metadata file does not exist",
        "Failed to get item metadata",
        "Failed to json parse Metadata file",
    ),
    "asyncio": ("unhandled exception during asyncio.run() shutdown",),
}
"""Log messages a checkpoint read drops, by logger: orbax warns "Metadata file does not exist:
.../params/_CHECKPOINT_METADATA" on every restore of one item of a composite checkpoint (it
writes that file for the whole step only, and the restore is complete without it); the other
two come with a read that fails, which raises CorruptCheckpoint saying so in one line (asyncio
logs the other reads' tracebacks, each dozens of lines, as orbax's event loop shuts down), and a
manager lists steps with an unreadable `STEP_METADATA` after one line of it, for each, that
`_require` turns into the step's CorruptCheckpoint where the step is read."""


class _DropMessages(logging.Filter):
    def __init__(self, prefixes: tuple[str, ...]):
        super().__init__()
        self.prefixes = prefixes

    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.msg).startswith(self.prefixes)


@contextlib.contextmanager
def _quiet():
    """The messages of `QUIET` dropped, only those and only meanwhile."""
    filters = [(logging.getLogger(name), _DropMessages(p)) for name, p in QUIET.items()]
    for log, drop in filters:
        log.addFilter(drop)
    try:
        yield
    finally:
        for log, drop in filters:
            log.removeFilter(drop)


def restore_params(
    directory: str | pathlib.Path, step: int | None = None
) -> tuple[Any, dict[str, Any]]:
    """(params, meta) of checkpoint `step` (default the newest), as nested dicts of arrays;
    CorruptCheckpoint where either cannot be read (the rest of the checkpoint is not read)."""
    with _reader(directory) as m:
        step = _step_or_raise(m, directory, step)
        _require(directory, step, ("params", "meta"))
        target = _local_target(m, directory, step, "params")
        with _reading(directory, step, "params", "meta"):
            out = m.restore(
                step,
                args=ocp.args.Composite(
                    params=ocp.args.StandardRestore(target), meta=ocp.args.JsonRestore()
                ),
            )
            params = jax.tree.map(jax.numpy.asarray, out["params"])
        if not isinstance(out["meta"], dict):
            raise CorruptCheckpoint(directory, step, "meta/ holds no JSON object")
    return params, out["meta"]


def restore_params_step(
    directory: str | pathlib.Path,
    step: int | None = None,
    skipped: Callable[[CorruptCheckpoint, int], None] | None = None,
) -> tuple[Any, dict[str, Any], int]:
    """(params, meta, step) of checkpoint `step` (`restore_params`); where `step` is None, of
    the newest, or given `skipped`, of the newest whose params and meta read
    (`newest_intact`: `skipped(error, step read instead)` for each corrupt one passed over)."""
    if step is None and skipped is not None:
        (params, meta), step = newest_intact(
            directory, lambda s: restore_params(directory, s), skipped
        )
        return params, meta, step
    if step is None:
        step = latest_step(directory)
        if step is None:
            raise FileNotFoundError(f"no checkpoint in {directory}")
    return (*restore_params(directory, step), step)
