"""Spatial obstacles as a pytree (convex polyhedra, each moving at a constant velocity), and
the arm's clearance from them.

The 3-D counterpart of :mod:`jaxposture.planar.obstacles`. A spatial episode is a
:class:`~jaxposture.scene.Scene` whose ``arm`` is a SpatialArm, whose ``obstacles`` are
:class:`SpatialObstacles`, whose targets are (T+1, 3) and whose theta0 is (n, 2).
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ..core.pairs import every_pair, flat_pairs, reduce_pairs
from ..core.pytree import pytree_dataclass
from . import contact
from .geometry import Polyhedron, pad_polyhedra, prepare_polyhedron, signed_distance_given_rows, translate_polyhedron
from .kinematics import SpatialArm, joint_positions


@pytree_dataclass
class SpatialObstacles:
    """Convex polyhedra, padded to a fixed count and size, each translating at a constant velocity.

    Attributes:
      polyhedra: a :class:`~jaxposture.spatial.geometry.Polyhedron` at time 0 whose leaves carry a
        leading axis P: vertices (P, V, 3), edges (P, E, 2, 3), face_points (P, F, 3),
        normals (P, F, 3), edge_directions (P, D, 3) (padded by repeating the last entry, see
        ``pad_polyhedra``).
      velocity: (P, 3) velocity of each polyhedron [length / s].
      active: (P,) bool; False marks a padding slot, which never acts.
    """

    polyhedra: Polyhedron
    velocity: jax.Array
    active: jax.Array

    def at(self, time: jax.Array) -> Polyhedron:
        """The polyhedra at ``time`` [s], translated by time · velocity (leaves (P, ...))."""
        return translate_polyhedron(self.polyhedra, time * self.velocity)

    @property
    def vertices(self) -> jax.Array:
        """(P, V, 3) padded vertices at time 0 (as the planar ``Obstacles.vertices``)."""
        return self.polyhedra.vertices


# A far-away unit cube: the padding slot of a scene without obstacles (never active).
_NOWHERE = np.array(list(np.ndindex(2, 2, 2)), float) + 1e6


def spatial_obstacles(
    hulls,
    velocities,
    dtype=jnp.float32,
    num_vertices: int = 0,
    num_polyhedra: int = 0,
    sizes: tuple[int, int, int, int] | None = None,
) -> SpatialObstacles:
    """Prepared hulls (host-side :class:`Polyhedron`s) and (P, 3) velocities as a pytree.

    Padded to at least ``num_vertices`` vertices and ``num_polyhedra`` slots; edges, faces and
    edge directions follow the largest hull unless ``sizes`` = (vertices, edges, faces,
    directions) sets their least counts too (as :func:`hull_sizes` gives, to stack scenes).
    Extra slots (and a scene without obstacles) get an inactive copy.
    """
    hulls = list(hulls)
    velocities = [np.asarray(v, float) for v in velocities]
    count = len(hulls)
    filler = hulls[-1] if hulls else prepare_polyhedron(_NOWHERE)
    slots = max(count, 1, num_polyhedra)
    hulls = hulls + [filler] * (slots - count)
    velocities = velocities + [np.zeros(3)] * (slots - count)
    V, E, F, D = sizes or (0, 0, 0, 0)
    padded = pad_polyhedra(hulls, max(V, num_vertices), E, F, D)
    return SpatialObstacles(
        polyhedra=jax.tree.map(lambda x: jnp.asarray(x, dtype), padded),
        velocity=jnp.asarray(np.stack(velocities), dtype),
        active=jnp.asarray(np.arange(slots) < count),
    )


def hull_sizes(hulls) -> tuple[int, int, int, int]:
    """(vertices, edges, faces, edge directions): the largest counts over prepared hulls."""
    counts = [(len(h.vertices), len(h.edges), len(h.normals), len(h.edge_directions)) for h in hulls]
    return tuple(max(c) for c in zip(*counts)) if counts else (0, 0, 0, 0)


def clearance(
    arm: SpatialArm, theta: jax.Array, polyhedra, active: jax.Array, distance: Callable | None = None
) -> jax.Array:
    """() smallest signed distance between any link (a capsule of arm.radius) and any obstacle.

    Args: theta (n, 2) [rad]; polyhedra a Polyhedron with (P, ...) leaves, or any pytree of (P, ...)
    leaves that ``distance(p0, p1, obstacle) -> (d, ...)`` measures (None: the exact signed
    segment–polyhedron distance, :func:`jaxposture.spatial.geometry.signed_distance`); active (P,) bool.
    """
    H = joint_positions(arm, theta)
    if distance is None:  # the polyhedra's rows made once, not once per link
        pairs = flat_pairs(H[:-1], H[1:], (polyhedra, jax.vmap(contact.rows)(polyhedra), active))
        return reduce_pairs(_active_distance, _closest, None, pairs) - arm.radius
    d = every_pair(lambda p0, p1, o: distance(p0, p1, o)[0], H[:-1], H[1:], polyhedra)
    return jnp.min(jnp.where(active[None, :], d, jnp.inf)) - arm.radius


def _closest(d):
    return jnp.min(d, axis=0)


def _active_distance(_, pair):
    p0, p1, (polyhedron, rows, on) = pair
    return jnp.where(on, signed_distance_given_rows(p0, p1, polyhedron, rows), jnp.inf)
