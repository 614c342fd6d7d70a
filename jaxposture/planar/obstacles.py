"""Planar obstacles as a pytree (convex polygons, each moving at a constant velocity), and the
arm's clearance from them."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..core.pytree import pytree_dataclass
from .geometry import signed_distance
from .kinematics import PlanarArm, joint_positions


@pytree_dataclass
class Obstacles:
    """Convex polygons, each moving at a constant velocity, padded to a fixed count and size.

    Attributes:
      vertices: (P, V, 2) vertices at time 0, either winding; a polygon with fewer than V
        vertices repeats its last one.
      velocity: (P, 2) velocity of each polygon [length / s].
      active: (P,) bool; False marks a padding slot, which never acts.
    """

    vertices: jax.Array
    velocity: jax.Array
    active: jax.Array

    def at(self, time: jax.Array) -> jax.Array:
        """(P, V, 2) vertices at ``time`` [s]: vertices + time · velocity."""
        return self.vertices + time * self.velocity[:, None, :]


def no_obstacles(dtype=jnp.float32, num_vertices: int = 3) -> Obstacles:
    """A single inactive padding obstacle, for scenes without obstacles."""
    return Obstacles(
        vertices=jnp.zeros((1, num_vertices, 2), dtype),
        velocity=jnp.zeros((1, 2), dtype),
        active=jnp.zeros((1,), bool),
    )


def clearance(arm: PlanarArm, theta: jax.Array, vertices: jax.Array, active: jax.Array) -> jax.Array:
    """() smallest signed distance between any link (a capsule of arm.radius) and any polygon.

    Negative is penetration depth. Args: theta (n,) [rad]; vertices (P, V, 2); active (P,) bool.
    """
    H = joint_positions(arm, theta)
    per_polygon = jax.vmap(signed_distance, in_axes=(None, None, 0))
    per_link = jax.vmap(per_polygon, in_axes=(0, 0, None))
    d = per_link(H[:-1], H[1:], vertices)  # (n, P)
    return jnp.min(jnp.where(active[None, :], d, jnp.inf)) - arm.radius


def pair_clearances(arm: PlanarArm, theta: jax.Array, vertices: jax.Array, active: jax.Array) -> jax.Array:
    """(n, P) signed clearance of every link (a capsule) from every polygon; inf for padding."""
    H = joint_positions(arm, theta)
    per_polygon = jax.vmap(signed_distance, in_axes=(None, None, 0))
    d = jax.vmap(per_polygon, in_axes=(0, 0, None))(H[:-1], H[1:], vertices) - arm.radius
    return jnp.where(active[None, :], d, jnp.inf)
