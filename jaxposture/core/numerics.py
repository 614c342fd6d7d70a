"""NaN-safe elementwise helpers shared by every layer: the double-``where`` pattern, written once.

Each guards a point where the plain operation has an infinite or undefined derivative (sqrt at 0,
1/x at 0, a norm of the zero vector): the inner ``where`` keeps that point out of the operation,
the outer one picks the exact value there, so values and reverse-mode gradients stay finite.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def safe_sqrt(x: jax.Array) -> jax.Array:
    """√x for x ≥ 0, and 0 (with gradient 0, not inf) where x ≤ 0."""
    positive = x > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, x, 1.0)), 0.0)


def safe_inverse(x: jax.Array) -> jax.Array:
    """1/x, and 0 where x == 0 (finite gradient there)."""
    nonzero = x != 0
    return jnp.where(nonzero, 1.0 / jnp.where(nonzero, x, 1.0), 0.0)


def safe_divide(numerator: jax.Array, denominator: jax.Array) -> jax.Array:
    """numerator / denominator, and 0 where the denominator is 0 (finite gradient there)."""
    nonzero = denominator != 0
    return jnp.where(nonzero, numerator / jnp.where(nonzero, denominator, 1.0), 0.0)


def safe_norm(v: jax.Array) -> jax.Array:
    """Euclidean norm over the last axis, with gradient 0 (not NaN) at v = 0."""
    return safe_sqrt(jnp.sum(v * v, axis=-1))


def safe_normalize(v: jax.Array) -> jax.Array:
    """v / ‖v‖ over the last axis, and 0 for v = 0."""
    norm = safe_norm(v)
    positive = norm > 0
    return jnp.where(positive[..., None], v / jnp.where(positive, norm, 1.0)[..., None], 0.0)


def wrap_angle(angle: jax.Array) -> jax.Array:
    """Angle wrapped to (-π, π], smooth away from ±π."""
    return jnp.arctan2(jnp.sin(angle), jnp.cos(angle))


def wrap_by_rounding(angle: jax.Array) -> jax.Array:
    """:func:`wrap_angle` without transcendental functions: angle - 2π round(angle / 2π).

    The angle itself for |angle| < π, a few ulps from wrap_angle beyond; in (-π, π] like it, with
    the same derivative, 1. (Three transcendental functions per joint cost a tenth of a step on CPU.)
    """
    turns = jnp.round(angle / (2 * jnp.pi))  # round has a zero derivative
    wrapped = angle - (2 * jnp.pi) * turns
    return jnp.where(wrapped <= -jnp.pi, wrapped + 2 * jnp.pi, wrapped)
