"""Every link against every obstacle, as the flattened pairs: :func:`every_pair` as ONE ``vmap``
over them, :func:`reduce_pairs` as one elementwise call over them all, reduced.

Batched by ``vmap``, :func:`reduce_pairs` lays its values (pairs, batch), the layout that
vectorises (docs/performance.md#pairs-major-under-vmap).

Nesting two ``vmap`` (links, then obstacles) traces each operation of the distance kernel through
two batching levels, and the outer level broadcasts the obstacle's operands in each operation
(docs/performance.md#the-3-d-compile-by-stage). What the obstacle alone gives is then made per
pair, not per obstacle: pass it in, made once, with the obstacles.
"""

from __future__ import annotations

import functools
from typing import Any, Callable

import jax
import jax.numpy as jnp


def every_pair(distance: Callable, starts: jax.Array, ends: jax.Array, obstacles: Any) -> jax.Array:
    """(n, P) ``distance(p0, p1, obstacle)`` of every segment [starts[i], ends[i]] and every obstacle.

    Args: starts, ends: (n, d) the segments' ends; obstacles: a pytree of (P, ...) leaves.
    """
    p0, p1, each = flat_pairs(starts, ends, obstacles)
    return jax.vmap(distance)(p0, p1, each).reshape(starts.shape[0], -1)


def flat_pairs(starts: jax.Array, ends: jax.Array, obstacles: Any) -> tuple[jax.Array, jax.Array, Any]:
    """Every segment with every obstacle as (n P, ...) leaves, pair (i, j) at row i P + j.

    Args: starts, ends: (n, d) the segments' ends; obstacles: a pytree of (P, ...) leaves.
    """
    n, leaves = starts.shape[0], jax.tree.leaves(obstacles)
    P = leaves[0].shape[0] if leaves and leaves[0].ndim else -1
    if P < 0 or any(x.ndim == 0 or x.shape[0] != P for x in leaves):
        raise ValueError(f"obstacles must be leaves of one leading size P, got {[x.shape for x in leaves]}")
    each_link = lambda x: jnp.repeat(x, P, axis=0)
    each_obstacle = lambda x: jnp.tile(x, (n,) + (1,) * (x.ndim - 1))
    return each_link(starts), each_link(ends), jax.tree.map(each_obstacle, obstacles)


def reduce_pairs(term: Callable, reduce: Callable, shared: Any, pairs: Any) -> Any:
    """``reduce(jax.vmap(term, in_axes=(None, 0))(shared, pairs))``: ``term`` of every pair (the
    leading axis of ``pairs``' leaves), then ``reduce`` over that axis.

    ``term`` must be elementwise: written for one pair, its leaves' trailing axes indexed
    ``x[..., i]``, so that when every leaf carries the same number of leading axes (which
    broadcast: size 1 for a shared leaf) it gives one value per pair
    (:func:`jaxposture.spatial.contact.contact` is). So it must not reduce, stack or concatenate
    over its leaves' leading axes, and a per-pair scalar meets a shared vector as ``s[..., None]``.
    ``reduce`` reduces axis 0 only and keeps the other axes in place (``jnp.min(x, axis=0)``, not
    ``jnp.min``). Then no ``vmap`` batches ``term``: it runs once over all the pairs, which traces each of its
    operations once (an unrolled kernel has thousands; under two levels of ``vmap`` their batching
    was most of a 3-D program's trace, docs/performance.md#the-3-d-compile-by-stage).

    Under ``jax.vmap`` its values lie (pairs, batch), so a pair's obstacle operands are one value
    per vector of the batch (a ``custom_vmap`` rule). Differentiated, it is the ``vmap`` form
    above, values too (``custom_vmap`` has no reverse mode; ``term``'s own custom JVPs then see
    one pair). ``term`` and ``reduce`` are static and key a cache: pass module-level functions
    that close over no arrays.
    """
    return _pair_major(term, reduce)(shared, pairs)


@functools.lru_cache(maxsize=64)
def _pair_major(term: Callable, reduce: Callable) -> Callable:
    def per_pair(shared, pairs):  # the definition, differentiated
        return reduce(jax.vmap(term, in_axes=(None, 0))(shared, pairs))

    @jax.jit  # traced once per shape, then reused by every program that runs it (JAX's cache)
    def broadcast(shared, pairs):
        return reduce(term(shared, pairs))

    def at_once(shared, pairs):  # the same values, term broadcast over the pairs' leading axis
        return broadcast(jax.tree.map(lambda x: jnp.asarray(x)[None], shared), pairs)

    batched = jax.custom_batching.custom_vmap(at_once)

    @batched.def_vmap
    def rule(axis_size, in_batched, shared, pairs):
        shared_b, pairs_b = in_batched
        # Pairs (N, B, ...), shared (1, B, ...); size 1 where not batched. The same ranks
        # throughout, so that term broadcasts with no rank promotion.
        element = lambda x, b: x[0] if b else x  # noqa: E731
        one = jax.tree.map(element, shared, shared_b), jax.tree.map(element, pairs, pairs_b)
        want = [x.shape for x in jax.tree.leaves(jax.eval_shape(at_once, *one))]
        lift = lambda x, b: jnp.asarray(x)[None] if b else jnp.asarray(x)[None, None]  # noqa: E731
        shared = jax.tree.map(lift, shared, shared_b)
        pairs = jax.tree.map(lambda x, b: jnp.moveaxis(x, 0, 1) if b else jnp.asarray(x)[:, None], pairs, pairs_b)
        out = broadcast(shared, pairs)
        for x, shape in zip(jax.tree.leaves(out), want):
            if x.ndim != len(shape) + 1 or x.shape[0] not in (1, axis_size) or x.shape[1:] != shape:
                raise ValueError(
                    f"reduce must reduce axis 0 only and keep the rest: got {x.shape}, one element's {shape}"
                )
        out = jax.tree.map(lambda x: jnp.broadcast_to(x, (axis_size, *x.shape[1:])), out)
        return out, jax.tree.map(lambda _: True, out)

    @jax.custom_jvp
    def f(shared, pairs):
        return batched(shared, pairs)

    @f.defjvp
    def f_jvp(primals, tangents):  # custom_vmap has no reverse mode: derivatives by the vmap form
        return jax.jvp(per_pair, primals, tangents)

    return f
