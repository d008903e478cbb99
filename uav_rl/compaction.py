"""Work on the few: a per-env function applied only where a mask holds, over a batch.

Under `vmap` both sides of a select are computed for every env, so a render that only a few
envs need (the terminal observation of the envs whose episode ends this step, the exact image of
the envs whose culled one overflowed) would cost a render of the whole batch. `where_map` instead
gathers the envs where `mask` holds into fixed-size chunks of `chunk` envs, applies the function
to each chunk (vmapped) and scatters the results back: the work is `chunk` envs per chunk, and
the chunks are a `lax.while_loop` that runs as many times as needed (ceil(count / chunk); not
at all where the mask holds nowhere), so the result is exact however many envs the mask holds.

It is a batch-level function (its arguments have the env axis first); under a further `vmap`
(seeds), the loop runs for the largest count of the seeds.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jp


def where_map(fn: Callable[..., Any], mask: jax.Array, args: tuple, out: Any, chunk: int) -> Any:
    """`out` (a pytree with leading axis N) with `fn(*args_i)` written at each env i where
    `mask` (N,) bool holds; elsewhere `out` is returned as it is. `args` are pytrees with leading
    axis N, `fn` maps one env's args to one env's leaf shapes of `out`. `chunk` (static, >= 1) is
    how many envs one pass of `fn` takes (vmapped)."""
    n = mask.shape[0]
    chunk = max(1, min(int(chunk), n))
    count = jp.sum(mask, dtype=jp.int32)
    # mask's indices first, in order; the rest of the slots are n (out of bounds: dropped)
    (order,) = jp.nonzero(mask, size=n, fill_value=n)
    order = jp.concatenate([order, jp.full((chunk,), n, order.dtype)])  # (n + chunk,)
    vfn = jax.vmap(fn)

    def body(c):
        i, acc = c
        idx = jax.lax.dynamic_slice_in_dim(order, i * chunk, chunk)  # (chunk,)
        safe = jp.minimum(idx, n - 1)  # the filler slots compute env n - 1's, then are dropped
        vals = vfn(*jax.tree.map(lambda x: x[safe], args))
        acc = jax.tree.map(lambda a, v: a.at[idx].set(v, mode="drop"), acc, vals)
        return i + 1, acc

    def more(c):
        return c[0] * chunk < count

    return jax.lax.while_loop(more, body, (jp.int32(0), out))[1]
