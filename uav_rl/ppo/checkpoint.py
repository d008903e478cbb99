"""Checkpoints with orbax: the whole `TrainState` (params, optimizer state, RNG, counters,
kl_coeff, stopping-rule streak, env states and carried episode steps: enough to resume a run
bit for bit), the policy/value params on their own (to load a policy without building a
trainer), and a JSON of host-side counters.

Orbax lists only committed steps, so a checkpoint interrupted mid-write is never restored;
saves are synchronous (no `wait_until_finished` to forget before exit). Orbax refuses arrays
of size 0 (the env's empty `act`, the carry rows of truncate_episodes), so the state is saved as
a flat {path: array} dict without them and rebuilt against an abstract state on restore.
"""

from __future__ import annotations

import pathlib
from typing import Any

import jax
import orbax.checkpoint as ocp

from uav_rl.ppo.train import TrainState


def manager(directory: str | pathlib.Path, keep: int = 3) -> ocp.CheckpointManager:
    """A CheckpointManager over `directory` keeping the newest `keep` steps."""
    return ocp.CheckpointManager(
        pathlib.Path(directory).absolute(),
        options=ocp.CheckpointManagerOptions(
            max_to_keep=keep,
            create=True,
            enable_async_checkpointing=False,
            cleanup_tmp_directories=True,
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


def save(mngr: ocp.CheckpointManager, step: int, state: TrainState, meta: dict[str, Any]) -> None:
    """Saves `state`, its params alone, and `meta` (JSON-able) as checkpoint `step`."""
    mngr.save(
        step,
        args=ocp.args.Composite(
            state=ocp.args.StandardSave(_flat(state)),
            params=ocp.args.StandardSave(state.params),
            meta=ocp.args.JsonSave(meta),
        ),
    )
    mngr.wait_until_finished()


def latest_step(directory: str | pathlib.Path) -> int | None:
    """The newest committed step, read with a fresh manager (a manager that saved may list a
    step before it is committed)."""
    path = pathlib.Path(directory)
    if not path.is_dir():
        return None
    with manager(path) as m:
        return m.latest_step()


def _step_or_raise(m, directory, step: int | None) -> int:
    """`step`, or the newest committed one; FileNotFoundError if there is none."""
    step = m.latest_step() if step is None else step
    if step is None:
        raise FileNotFoundError(f"no checkpoint in {directory}")
    return step


def restore(
    directory: str | pathlib.Path, abstract_state: TrainState, step: int | None = None
) -> tuple[TrainState, dict[str, Any], int]:
    """(state, meta, step) of checkpoint `step` (default the newest); `abstract_state` gives the
    tree structure, shapes and dtypes (e.g. `jax.eval_shape(trainer.init, key)`)."""
    with manager(directory) as m:
        step = _step_or_raise(m, directory, step)
        out = m.restore(
            step,
            args=ocp.args.Composite(
                state=ocp.args.StandardRestore(_flat(abstract_state)),
                meta=ocp.args.JsonRestore(),
            ),
        )
    return _unflat(out["state"], abstract_state), out["meta"], step


def restore_params(
    directory: str | pathlib.Path, step: int | None = None
) -> tuple[Any, dict[str, Any]]:
    """(params, meta) of checkpoint `step` (default the newest), as nested dicts of arrays."""
    with manager(directory) as m:
        step = _step_or_raise(m, directory, step)
        out = m.restore(
            step,
            args=ocp.args.Composite(params=ocp.args.StandardRestore(), meta=ocp.args.JsonRestore()),
        )
    return jax.tree.map(jax.numpy.asarray, out["params"]), out["meta"]
