"""`compaction.where_map` against the masked vmap it replaces."""

import jax
import jax.numpy as jp
import numpy as np
import pytest

from uav_rl import compaction


def _fn(x, y):
    return {"a": jp.sin(x) * y["s"], "b": jp.stack([x, x * 2.0])}


def _reference(mask, x, y, out):
    full = jax.vmap(_fn)(x, y)
    pick = lambda f, o: jp.where(mask.reshape(mask.shape + (1,) * (o.ndim - 1)), f, o)
    return jax.tree.map(pick, full, out)


@pytest.mark.parametrize("count", [0, 1, 3, 4, 5, 11, 16])
@pytest.mark.parametrize("chunk", [1, 4, 40])
def test_where_map_equals_the_masked_vmap(count, chunk):
    n = 16
    rng = np.random.default_rng(count * 100 + chunk)
    mask = np.zeros(n, bool)
    mask[rng.choice(n, count, replace=False)] = True
    x = jp.asarray(rng.normal(size=n), jp.float32)
    y = {"s": jp.asarray(rng.normal(size=n), jp.float32)}
    out = {"a": jp.full((n,), -7.0), "b": jp.full((n, 2), -9.0)}
    f = jax.jit(lambda m, x, y, o: compaction.where_map(_fn, m, (x, y), o, chunk))
    got = f(jp.asarray(mask), x, y, out)
    want = _reference(jp.asarray(mask), x, y, out)
    for k in got:
        np.testing.assert_array_equal(got[k], want[k])


def test_where_map_runs_once_per_chunk_of_the_mask():
    """The function is applied ceil(count / chunk) times (a host callback counts the passes),
    not at all for an empty mask."""
    calls = []

    def fn(x):
        jax.debug.callback(lambda: calls.append(1))
        return x + 1.0

    n, chunk = 12, 4
    f = jax.jit(lambda m, x: compaction.where_map(fn, m, (x,), x, chunk))
    x = jp.zeros(n)
    for count, passes in [(0, 0), (1, 1), (4, 1), (5, 2), (12, 3)]:
        calls.clear()
        jax.block_until_ready(f(jp.arange(n) < count, x))
        jax.effects_barrier()
        assert len(calls) == passes, (count, len(calls))  # one batched callback a pass


def test_where_map_under_vmap_over_seeds():
    """Under a further vmap (seeds) each seed gets its own mask's result."""
    n = 8
    masks = jp.asarray([[True] * 3 + [False] * 5, [False] * 8, [True] * 8])
    x = jp.arange(n, dtype=jp.float32)
    f = jax.jit(jax.vmap(lambda m: compaction.where_map(lambda v: v * 10.0, m, (x,), x, 2)))
    got = f(masks)
    np.testing.assert_array_equal(got, jp.where(masks, x * 10.0, x))
