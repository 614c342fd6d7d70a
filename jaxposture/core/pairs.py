"""Every link against every obstacle, as ONE ``vmap`` over the flattened pairs.

Nesting two ``vmap`` (links, then obstacles) traces each operation of the distance kernel through
two batching levels, and the outer level broadcasts the obstacle's operands in each operation
(docs/performance.md#the-3-d-compile-by-stage). What the obstacle alone gives is then made per
pair, not per obstacle: pass it in, made once, with the obstacles.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp


def every_pair(distance: Callable, starts: jax.Array, ends: jax.Array, obstacles: Any) -> jax.Array:
    """(n, P) ``distance(p0, p1, obstacle)`` of every segment [starts[i], ends[i]] and every obstacle.

    Args: starts, ends: (n, d) the segments' ends; obstacles: a pytree of (P, ...) leaves.
    """
    n, leaves = starts.shape[0], jax.tree.leaves(obstacles)
    P = leaves[0].shape[0] if leaves and leaves[0].ndim else -1
    if P < 0 or any(x.ndim == 0 or x.shape[0] != P for x in leaves):
        raise ValueError(f"obstacles must be leaves of one leading size P, got {[x.shape for x in leaves]}")
    each_link = lambda x: jnp.repeat(x, P, axis=0)  # noqa: E731  (i, j) -> row i P + j
    each_obstacle = lambda x: jnp.tile(x, (n,) + (1,) * (x.ndim - 1))  # noqa: E731
    d = jax.vmap(distance)(each_link(starts), each_link(ends), jax.tree.map(each_obstacle, obstacles))
    return d.reshape(n, P)
