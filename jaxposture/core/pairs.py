"""Every link against every obstacle, as ONE ``vmap`` over the flattened pairs.

Nesting two ``vmap`` (links, then obstacles) traces each operation of the distance kernel through
two batching levels, and the outer level broadcasts the obstacle's operands in each operation: the
3-D clearance then took a quarter of its rollout's compile (docs/performance.md#compile-time).
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp


def every_pair(distance: Callable, starts: jax.Array, ends: jax.Array, obstacles: Any) -> jax.Array:
    """(n, P) ``distance(p0, p1, obstacle)`` of every segment [starts[i], ends[i]] and every obstacle.

    Args: starts, ends: (n, d) the segments' ends; obstacles: a pytree of (P, ...) leaves.
    """
    n = starts.shape[0]
    P = jax.tree.leaves(obstacles)[0].shape[0]
    each_link = lambda x: jnp.repeat(x, P, axis=0)  # noqa: E731  (i, j) -> row i P + j
    each_obstacle = lambda x: jnp.tile(x, (n,) + (1,) * (x.ndim - 1))  # noqa: E731
    d = jax.vmap(distance)(each_link(starts), each_link(ends), jax.tree.map(each_obstacle, obstacles))
    return d.reshape(n, P)
