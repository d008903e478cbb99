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
"""

from __future__ import annotations

import contextlib
import json
import logging
import pathlib
import shutil
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp

from uav_rl.ppo.config import TrainConfig
from uav_rl.ppo.train import TrainState

TMP_SUFFIX = ".orbax-checkpoint-tmp"
"""Orbax's name suffix of a step directory that is still being written."""
PACKED, LAYOUT, STATE = "packed", "layout", "state"
"""Item names of the state: packed (one process) with its layout, or flat (several)."""
RESUMABLE_LIMITS = ("max_iterations", "max_env_steps")
"""Config fields a resumed run may change (`fingerprint` leaves them out)."""
RESULT_NEUTRAL = ("sgd_unroll", "checkpoint_min_interval_s")
"""Config fields that change how a run is compiled or saved, not what it computes: `fingerprint`
leaves them out too, so a checkpoint written before one of them existed (or with another value)
resumes."""
MOVED = ("substep_unroll",)
"""Fields a `TrainConfig` once had that now live elsewhere (`EnvConfig.substep_unroll`, a
compile option of the env): a fingerprint that holds them still fits."""

ADDED = (".env_state.info['invalid_action']",)
"""Leaves (key paths) the state has gained since checkpoints were first written, each a value
that the next step overwrites (the env's `INVALID_ACTION` flag of the last step): a checkpoint
written before one existed lacks it, and resumes with it zero, its value on a reset."""


class IncompatibleCheckpoint(ValueError):
    """A checkpoint that does not belong to the config it is restored for."""


def fingerprint(config: TrainConfig) -> dict[str, Any]:
    """What a checkpoint must have been written with to resume `config`: its JSON form without
    `RESUMABLE_LIMITS` and `RESULT_NEUTRAL`."""
    free = (*RESUMABLE_LIMITS, *RESULT_NEUTRAL)
    return {k: v for k, v in config.to_dict().items() if k not in free}


def check_fingerprint(meta: dict[str, Any], config: TrainConfig, where: str) -> None:
    """IncompatibleCheckpoint naming the first differing field if `meta` (a checkpoint's) was
    written under another config than `config`; a meta without a fingerprint passes."""
    if "fingerprint" not in meta:
        return
    saved = {k: v for k, v in _dotted(meta["fingerprint"]).items() if k not in MOVED}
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


def _has_item(m: ocp.CheckpointManager, step: int, item: str) -> bool:
    return (pathlib.Path(m.directory) / str(step) / item).is_dir()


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
    `abstract_state`."""
    with _reader(directory) as m:
        step = _step_or_raise(m, directory, step)
        where = f"checkpoint {step} in {directory}"
        meta = m.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]
        if config is not None:
            check_fingerprint(meta, config, where)
        abstract = _flat(abstract_state)
        if _has_item(m, step, PACKED):
            flat, layout = _restore_packed(m, step)
            saved = {key for key, _, _ in layout}
        else:
            saved = set(_local_target(m, step, STATE))
        added = {k: abstract.pop(k) for k in ADDED if k in abstract and k not in saved}
        if _has_item(m, step, PACKED):
            _check_layout(layout, abstract, where)
        else:
            try:
                out = m.restore(
                    step, args=ocp.args.Composite(state=ocp.args.StandardRestore(abstract))
                )
            except (ValueError, KeyError, TypeError) as e:
                first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
                raise IncompatibleCheckpoint(
                    f"{where} does not fit the run's state: {first}"
                ) from e
            flat = out[STATE]
    flat = {**flat, **{k: jax.numpy.zeros(x.shape, x.dtype) for k, x in added.items()}}
    return _unflat(flat, abstract_state), meta, step


def _restore_packed(
    m: ocp.CheckpointManager, step: int
) -> tuple[dict[str, np.ndarray], list[list[Any]]]:
    """({key path: host array}, layout) of a packed checkpoint's state."""
    with _quiet_missing_item_metadata():
        out = m.restore(
            step,
            args=ocp.args.Composite(
                packed=ocp.args.StandardRestore(), layout=ocp.args.JsonRestore()
            ),
        )
    return _unpack(out[PACKED], out[LAYOUT]), out[LAYOUT]


def _local_target(m: ocp.CheckpointManager, step: int, item: str) -> Any:
    """A restore target for checkpoint item `item`: its saved shapes and dtypes, every array
    whole on this process's first local device. Restoring without a target uses the saved
    shardings, which fails (orbax: "Topology mismatch") on another device count than the one
    that saved, e.g. a policy trained on 2 GPUs loaded on a laptop."""
    device = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
    path = pathlib.Path(m.directory) / str(step) / item
    tree = ocp.StandardCheckpointer().metadata(path).item_metadata.tree
    return jax.tree.map(
        lambda a: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=device),
        tree,
        is_leaf=lambda a: hasattr(a, "shape") and hasattr(a, "dtype"),
    )


def restore_arrays(directory: str | pathlib.Path, step: int | None = None) -> dict[str, Any]:
    """{key path: numpy array} of the whole state saved as checkpoint `step` (default the
    newest), without an abstract state: for comparing two runs leaf by leaf."""
    with _reader(directory) as m:
        step = _step_or_raise(m, directory, step)
        if _has_item(m, step, PACKED):
            return _restore_packed(m, step)[0]
        target = _local_target(m, step, STATE)
        out = m.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore(target)))
    return {k: np.asarray(v) for k, v in out[STATE].items()}


class _DropMissingMetadata(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.msg).startswith("Metadata file does not exist")


@contextlib.contextmanager
def _quiet_missing_item_metadata():
    """Orbax warns "Metadata file does not exist: .../params/_CHECKPOINT_METADATA" on every
    restore of one item of a composite checkpoint (it writes that file for the whole step
    only); the restore is complete without it, so only that warning is dropped."""
    log = logging.getLogger("absl")
    drop = _DropMissingMetadata()
    log.addFilter(drop)
    try:
        yield
    finally:
        log.removeFilter(drop)


def restore_params(
    directory: str | pathlib.Path, step: int | None = None
) -> tuple[Any, dict[str, Any]]:
    """(params, meta) of checkpoint `step` (default the newest), as nested dicts of arrays."""
    with _reader(directory) as m, _quiet_missing_item_metadata():
        step = _step_or_raise(m, directory, step)
        target = _local_target(m, step, "params")
        out = m.restore(
            step,
            args=ocp.args.Composite(
                params=ocp.args.StandardRestore(target), meta=ocp.args.JsonRestore()
            ),
        )
    return jax.tree.map(jax.numpy.asarray, out["params"]), out["meta"]
