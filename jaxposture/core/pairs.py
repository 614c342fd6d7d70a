"""Every link against every obstacle, as the flattened pairs: :func:`every_pair` as ONE ``vmap``
over them, :func:`reduce_pairs` as one elementwise call over them all, reduced.

Batched by ``vmap``, :func:`reduce_pairs` lays its values (pairs, batch), the layout that
vectorises (docs/performance.md#pairs-major-under-vmap); with the pairs batched too, their leaves
feature-major (docs/performance.md#wide-kernels-vectorised).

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
from jax.experimental.layout import Layout, with_layout_constraint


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
    per vector of the batch (a ``custom_vmap`` rule). Where a pair leaf is batched too (each arm
    its own obstacles), the pair leaves are laid feature-major, (features..., pairs, batch), and
    ``term`` sees each as a :class:`Lanes` view of shape (pairs, batch, features...): it may only
    be indexed ``x[..., i]`` (its ``shape``, ``ndim`` and ``dtype`` read), and each index gives a
    contiguous (pairs, batch) array. Differentiated, it is the ``vmap`` form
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
    def terms(shared, pairs):
        return term(shared, pairs)

    @jax.jit
    def terms_lanes(shared, pairs):  # pairs' leaves (features..., N, B), seen as (N, B, features...)
        return term(shared, jax.tree.map(lambda t: Lanes(t) if t.ndim > 2 else t, pairs))

    def at_once(shared, pairs):  # the same values, term broadcast over the pairs' leading axis
        return reduce(terms(jax.tree.map(lambda x: jnp.asarray(x)[None], shared), pairs))

    batched = jax.custom_batching.custom_vmap(at_once)

    @batched.def_vmap
    def rule(axis_size, in_batched, shared, pairs):
        shared_b, pairs_b = in_batched
        # Pairs (N, B, ...), shared (1, B, ...); size 1 where not batched. The same ranks
        # throughout, so that term broadcasts with no rank promotion.
        lift = lambda x, b: jnp.asarray(x)[None] if b else jnp.asarray(x)[None, None]  # noqa: E731
        shared = jax.tree.map(lift, shared, shared_b)
        if any(jax.tree.leaves(pairs_b)):  # obstacles per arm: each feature a contiguous (N, B)
            values = terms_lanes(shared, jax.tree.map(_feature_major, pairs, pairs_b))
        else:
            pairs = jax.tree.map(lambda x, b: jnp.moveaxis(x, 0, 1) if b else jnp.asarray(x)[:, None], pairs, pairs_b)
            values = terms(shared, pairs)
        for v in jax.tree.leaves(values):  # the term kept the leading (pairs, batch) axes
            if v.ndim < 2 or v.shape[1] not in (1, axis_size):
                raise ValueError(f"term must be elementwise, keeping the leading (pairs, batch) axes: got {v.shape}")
        # One element's output: reduce over the pairs alone, from the shapes (tracing the primal
        # again here was one of each unrolled kernel's three traces).
        one = jax.tree.map(lambda v: jax.ShapeDtypeStruct(v.shape[:1] + v.shape[2:], v.dtype), values)
        want = [x.shape for x in jax.tree.leaves(jax.eval_shape(reduce, one))]
        out = reduce(values)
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


def _feature_major(x, batched: bool) -> jax.Array:
    """(B, N, features...) if batched, else (N, features...) -> (features..., N, B or 1), laid out
    so: XLA's layout assignment would otherwise make the transpose a bitcast again, and each
    feature would be read strided by the batch (LLVM then leaves the kernel scalar)."""
    x = jnp.asarray(x) if batched else jnp.asarray(x)[None]
    t = jnp.transpose(x, (*range(2, x.ndim), 1, 0))
    return with_layout_constraint(t, Layout(major_to_minor=tuple(range(t.ndim))))


@jax.tree_util.register_pytree_node_class
class Lanes:
    """A pair leaf of shape (N, B, features...) held feature-major as ``t`` (features..., N, B):
    ``x[..., i]`` indexes its trailing features, each giving a contiguous (N, B) array (or a
    :class:`Lanes` of the features left). Nothing else: a term that computes on a whole pair leaf
    gets a TypeError naming it."""

    def __init__(self, t: jax.Array):
        self.t = t

    @property
    def shape(self) -> tuple[int, ...]:
        return self.t.shape[-2:] + self.t.shape[:-2]

    @property
    def ndim(self) -> int:
        return self.t.ndim

    @property
    def dtype(self):
        return self.t.dtype

    def __getitem__(self, key):
        index = key[1:] if isinstance(key, tuple) and key and key[0] is Ellipsis else None
        if index is None or not all(isinstance(i, int) for i in index) or len(index) > self.t.ndim - 2:
            raise TypeError(f"reduce_pairs: a pair leaf of a batched call is indexed x[..., i] only, got [{key!r}]")
        left = self.t.ndim - 2 - len(index)
        out = self.t[(slice(None),) * left + index]
        return Lanes(out) if left else out

    def __jax_array__(self):
        raise TypeError(f"reduce_pairs: a pair leaf {self.shape} of a batched call is indexed x[..., i] only")

    def tree_flatten(self):
        return (self.t,), None

    @classmethod
    def tree_unflatten(cls, _, children):
        return cls(*children)
