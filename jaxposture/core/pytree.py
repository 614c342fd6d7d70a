"""One pytree mechanism for the whole package: frozen dataclasses.

Fields marked with :func:`static_field` are pytree metadata (hashed into the jit cache, so they
fix shapes or choices); every other field is a traced leaf that can be swept or differentiated.
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

import jax
import jax.numpy as jnp

T = TypeVar("T")


def static_field(**kwargs: Any) -> Any:
    """A dataclass field that is pytree metadata rather than a leaf."""
    return dataclasses.field(metadata={"static": True}, **kwargs)


def pytree_dataclass(cls: type[T]) -> type[T]:
    """Freeze ``cls`` as a dataclass and register it as a JAX pytree."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    return jax.tree_util.register_dataclass(cls)


def replace(obj: T, **changes: Any) -> T:
    """A copy of a pytree dataclass with some fields changed."""
    return dataclasses.replace(obj, **changes)


def traced_fields(obj: Any) -> tuple[str, ...]:
    """The names of a pytree dataclass's traced fields (its leaves), in order; () for None."""
    if obj is None:
        return ()
    return tuple(f.name for f in dataclasses.fields(obj) if not f.metadata.get("static"))


def stack(trees: list) -> Any:
    """Stack pytrees of equal structure and shapes along a new leading batch axis."""
    return jax.tree.map(lambda *xs: jnp.stack(xs), *trees)
