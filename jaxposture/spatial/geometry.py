"""Spatial geometry: distances between a segment (an arm link) and a convex polyhedron (obstacle).

The 3-D counterpart of :mod:`jaxposture.planar.geometry`. Every device function takes ONE segment and ONE
polyhedron; batch with `jax.vmap`. The code is branch-free, so it runs under `jax.jit`, `jax.vmap`
and `jax.grad`, with finite values and reverse-mode gradients everywhere: distance 0, vertices,
segments parallel to faces or edges, zero-length segments and segments inside are guarded by the
double-`where` pattern.

Representation: a :class:`Polyhedron`, built on the host by :func:`prepare_polyhedron`, with

* ``vertices: (V, 3)`` the hull's corners (points);
* ``edges: (E, 2, 3)`` its true edges, between faces that are not coplanar, as end points (points);
* ``face_points: (F, 3)`` a point on each face, its centroid (points);
* ``normals: (F, 3)`` each face's outward unit normal (directions); face f is the part of the
  boundary on the plane ``normals[f] . (x - face_points[f]) = 0``; coplanar triangles are merged;
* ``edge_directions: (D, 3)`` the edges' unit directions, one per class of parallel edges
  (directions; a box has 3), for the separating-axis test.

A translation adds the offset to the point arrays and leaves the directions alone
(:func:`translate_polyhedron`; an obstacle moving at constant velocity v is
``translate_polyhedron(poly, v * t)``). Padding (:func:`pad_polyhedra`) repeats the last entry of
each array, which never changes a result: every quantity is a minimum or maximum over these lists,
and a face's copies are recognised by their identical normals. Host-side checks (finite, at least
four non-coplanar points) happen once in :func:`prepare_polyhedron`, never in traced code.

Method (exact, no iteration). When the segment misses the solid, the closest pair is one of
  each vertex onto the segment; each edge against the segment (the common perpendicular when both
  feet are inside, else each segment end onto the edge); each segment end onto each face, when its
  foot on the face's plane is inside every other face's half-space (then it is on the face);
and the distance is the best of these. Whether they meet is a Cyrus-Beck clip of the segment by
the face planes. The signed variant's depth comes from the separating-axis theorem over the face
normals and the cross products of the segment with every edge direction: these contain every facet
normal of the Minkowski difference of the two shapes, so the least overlap along them is the exact
penetration depth (the minimum translation distance), not a bound.

Under ``vmap`` the code works on component arrays (x, y, z separately, each (V,), (E,) or (F,)):
arrays with a minor axis of 3 vectorise badly on CPU. The loops over features are array
operations rather than unrolled Python as in :mod:`jaxposture.planar.geometry`: on CPU that runs as fast
here (XLA copies an unrolled loop's cheap chains into every consumer) and compiles about 10x faster.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..core.hull import convex_hull_faces, np_cross
from ..core.numerics import safe_inverse, safe_sqrt
from ..core.pytree import pytree_dataclass
from .contact import contact

Array = jax.Array


@pytree_dataclass
class Polyhedron:
    """A convex polyhedron; see the module docstring. Leaves may carry leading batch axes."""

    vertices: Array  # (V, 3) corners
    edges: Array  # (E, 2, 3) true edges, as (start, end)
    face_points: Array  # (F, 3) a point on each face
    normals: Array  # (F, 3) outward unit face normals
    edge_directions: Array  # (D, 3) unit edge directions, one per parallel class


# ----------------------------------------------------------------------------- host side


def prepare_polyhedron(vertices) -> Polyhedron:
    """Convex hull of points, as the fixed-shape :class:`Polyhedron` the device functions take.

    Args:
      vertices: (n, 3) points, 4 <= n <= 64, finite, not all coplanar; points that are not
        corners of their convex hull are dropped.

    Returns:
      A Polyhedron of float64 NumPy arrays: vertices (V, 3), edges (E, 2, 3), face_points (F, 3),
      normals (F, 3), edge_directions (D, 3), with V - E + F = 2.

    Raises:
      ValueError: as :func:`convex_hull_faces`.
    """
    points, faces = convex_hull_faces(vertices)
    corners = sorted({i for ring in faces for i in ring})
    edges = sorted({(min(i, j), max(i, j)) for ring in faces for i, j in zip(ring, ring[1:] + ring[:1])})
    face_points, normals = [], []
    for ring in faces:
        corner = points[ring]
        centre = corner.mean(axis=0)
        newell = np.sum(np_cross(corner - centre, np.roll(corner, -1, axis=0) - centre), axis=0)
        face_points.append(centre)
        normals.append(newell / np.linalg.norm(newell))
    units = np.stack([points[j] - points[i] for i, j in edges])
    units /= np.linalg.norm(units, axis=1, keepdims=True)
    parallel = np.linalg.norm(np_cross(units[:, None, :], units[None, :, :]), axis=-1) <= 1e-9
    directions: list[int] = []  # one edge per class of parallel edges
    for i in range(len(units)):
        if not parallel[i, directions].any():
            directions.append(i)
    return Polyhedron(
        vertices=points[corners],
        edges=np.stack([points[[i, j]] for i, j in edges]),
        face_points=np.stack(face_points),
        normals=np.stack(normals),
        edge_directions=units[directions],
    )


FIELDS = ("vertices", "edges", "face_points", "normals", "edge_directions")


def pad_polyhedra(
    polyhedra,
    vertex_count: int = 0,
    edge_count: int = 0,
    face_count: int = 0,
    direction_count: int = 0,
) -> Polyhedron:
    """Stack prepared polyhedra into one batched Polyhedron, padding by repeating the last entry.

    Args:
      polyhedra: a non-empty sequence of Polyhedron (from :func:`prepare_polyhedron`).
      vertex_count, edge_count, face_count, direction_count: pad to at least this many (to keep
        shapes, and so compilations, fixed across scenes); by default the largest in polyhedra.

    Returns:
      A Polyhedron with leaves (P, V, 3), (P, E, 2, 3), (P, F, 3), (P, F, 3), (P, D, 3).
    """
    polyhedra = list(polyhedra)
    if not polyhedra:
        raise ValueError("pad_polyhedra needs at least one polyhedron")
    counts = (vertex_count, edge_count, face_count, face_count, direction_count)
    minimum = dict(zip(FIELDS, counts))

    def stack(field):
        arrays = [np.asarray(getattr(p, field)) for p in polyhedra]
        size = max(minimum[field], *(len(x) for x in arrays))
        return np.stack([np.concatenate([x, np.repeat(x[-1:], size - len(x), 0)]) for x in arrays])

    return Polyhedron(**{field: stack(field) for field in FIELDS})


def translate_polyhedron(polyhedron: Polyhedron, offset) -> Polyhedron:
    """The polyhedron moved by ``offset: (*batch, 3)``, for leaves (*batch, ...).

    Points (vertices, edges, face_points) move; directions (normals, edge_directions) do not.
    """
    offset = jnp.asarray(offset)
    return Polyhedron(
        vertices=polyhedron.vertices + offset[..., None, :],
        edges=polyhedron.edges + offset[..., None, None, :],
        face_points=polyhedron.face_points + offset[..., None, :],
        normals=jnp.asarray(polyhedron.normals),
        edge_directions=jnp.asarray(polyhedron.edge_directions),
    )


# ----------------------------------------------------------------------------- device side


def _check(p0: Array, p1: Array, polyhedron: Polyhedron, lead: int = 0) -> None:
    """Shapes of one pair, past ``lead`` leading (broadcasting) axes."""
    shape = lambda x: x.shape[lead:]  # noqa: E731
    assert shape(p0) == (3,) and shape(p1) == (3,), f"p0, p1 must be (3,), got {p0.shape}, {p1.shape}"
    v, e, c, n, u = (shape(getattr(polyhedron, field)) for field in FIELDS)
    assert len(v) == 2 and v[1] == 3, f"vertices must be (V, 3), got {v}"
    assert len(e) == 3 and e[1:] == (2, 3), f"edges must be (E, 2, 3), got {e}"
    assert len(c) == 2 and c[1] == 3, f"face_points must be (F, 3), got {c}"
    assert n == c, f"normals must be (F, 3) like face_points, got {n}"
    assert len(u) == 2 and u[1] == 3, f"edge_directions must be (D, 3), got {u}"


# Points and directions are triples of arrays: (x, y, z), each () or one entry per feature.


def _xyz(x: Array):
    return (x[..., 0], x[..., 1], x[..., 2])


def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _scale(a, t):
    return (a[0] * t, a[1] * t, a[2] * t)


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _where(condition, a, b):
    return tuple(jnp.where(condition, x, y) for x, y in zip(a, b))


def _outer(a, b):
    """(len(a), len(b)) array of a_i . b_j for triples of 1-D arrays."""
    return sum(x[:, None] * y[None, :] for x, y in zip(a, b))


def _same_direction(n):
    """(F, F) whether n_h == n_g exactly: a face and its padding copies (distinct faces of a
    convex polyhedron have distinct outward normals)."""
    x, y, z = n
    return (x[:, None] == x[None, :]) & (y[:, None] == y[None, :]) & (z[:, None] == z[None, :])


def _closest_pair(p0, p1, polyhedron: Polyhedron):
    """(h, k) triples of (): the closest pair of segment and surface, exact when they miss.

    Candidates (module docstring) are ranked on their actual gap, so a near-parallel common
    perpendicular spoiled by rounding simply loses to an endpoint candidate. h is rebuilt as
    p0 + tau s from the winner's segment parameter tau, k from its feature.
    """
    s = _sub(p1, p0)
    s_inv_sq = safe_inverse(_dot(s, s))
    # Each vertex onto the segment.
    v = _xyz(polyhedron.vertices)
    to_vertex = _sub(v, p0)
    tau_vertex = jnp.clip(_dot(to_vertex, s) * s_inv_sq, 0.0, 1.0)
    gap_vertex = _sub(_scale(s, tau_vertex), to_vertex)
    # Each edge: the common perpendicular of the two lines, m = s x e (|m|^2, not
    # |s|^2 |e|^2 - (s.e)^2, which cancels catastrophically near parallel).
    a = _xyz(polyhedron.edges[:, 0])
    e = _sub(_xyz(polyhedron.edges[:, 1]), a)
    m = _cross(s, e)
    m_inv_sq = safe_inverse(_dot(m, m))
    to_edge = _sub(a, p0)
    tau_line = _dot(_cross(to_edge, e), m) * m_inv_sq
    t_line = _dot(_cross(to_edge, s), m) * m_inv_sq
    line_ok = (m_inv_sq > 0) & (tau_line >= 0) & (tau_line <= 1) & (t_line >= 0) & (t_line <= 1)
    gap_line = _sub(_scale(s, tau_line), _add(to_edge, _scale(e, t_line)))
    # Each segment end onto each edge.
    e_inv_sq = safe_inverse(_dot(e, e))
    t0 = jnp.clip(-_dot(to_edge, e) * e_inv_sq, 0.0, 1.0)
    gap0 = _sub(_scale(to_edge, -1.0), _scale(e, t0))
    t1 = jnp.clip(_dot(_sub(p1, a), e) * e_inv_sq, 0.0, 1.0)
    gap1 = _sub(_sub(p1, a), _scale(e, t1))
    # Each segment end onto each face: the foot p - height_g n_g is inside face h's half-space iff
    # height_h <= height_g (n_h . n_g); a face and its padding copies (same normal) are skipped.
    n = _xyz(polyhedron.normals)
    c = _xyz(polyhedron.face_points)
    cosine = _outer(n, n)  # [h, g]
    same = _same_direction(n)
    height0, height1 = _dot(_sub(p0, c), n), _dot(_sub(p1, c), n)

    def on_face(height):
        return jnp.all(same | (height[:, None] <= height[None, :] * cosine), axis=0)

    squared = jnp.concatenate(
        [
            _dot(gap_vertex, gap_vertex),
            jnp.where(line_ok, _dot(gap_line, gap_line), jnp.inf),
            _dot(gap0, gap0),
            _dot(gap1, gap1),
            jnp.where(on_face(height0), height0 * height0, jnp.inf),
            jnp.where(on_face(height1), height1 * height1, jnp.inf),
        ]
    )
    best = jnp.argmin(squared)
    E, F = t0.shape[0], height0.shape[0]
    ends = [jnp.full((count,), end, t0.dtype) for count in (E, F) for end in (0.0, 1.0)]
    tau = jnp.concatenate([tau_vertex, tau_line, *ends[:2], *ends[2:]])[best]
    k = tuple(
        jnp.concatenate(
            [
                v[i],
                a[i] + t_line * e[i],
                a[i] + t0 * e[i],
                a[i] + t1 * e[i],
                p0[i] - height0 * n[i],
                p1[i] - height1 * n[i],
            ]
        )[best]
        for i in range(3)
    )
    return _add(p0, _scale(s, tau)), k


def _clip(p0, p1, polyhedron: Polyhedron):
    """(meet, common): Cyrus-Beck clip of the segment by the face planes; common (a triple) is the
    middle of the part inside. An exact test, without tolerance."""
    s = _sub(p1, p0)
    n = _xyz(polyhedron.normals)
    room = _dot(_sub(_xyz(polyhedron.face_points), p0), n)  # >= 0: p0 on the inner side
    rate = _dot(n, s)
    ratio = room * safe_inverse(rate)
    enter = jnp.maximum(0.0, jnp.max(jnp.where(rate < 0, ratio, -jnp.inf)))
    # Parallel to a plane and outside it: nothing is inside (leave < enter).
    leave = jnp.where(rate > 0, ratio, jnp.where((rate == 0) & (room < 0), -1.0, jnp.inf))
    leave = jnp.minimum(1.0, jnp.min(leave))
    return enter <= leave, _add(p0, _scale(s, 0.5 * (enter + leave)))


def _separating_axis(p0, p1, polyhedron: Polyhedron):
    """(gap, axis): the largest separating-axis gap over the face normals and the segment x edge
    directions (> 0 separated, <= 0 meeting, then minus the exact depth), and its unit axis (a
    triple) pointing from the polyhedron toward the segment.

    Candidates: each outward face normal n (the polyhedron's support along n is the face's plane),
    then each m = s x u with the segment on its + side, then on its - side (skipped where s is
    parallel to u, or zero).
    """
    s = _sub(p1, p0)
    n = _xyz(polyhedron.normals)
    face_gap = jnp.minimum(_dot(n, p0), _dot(n, p1)) - _dot(n, _xyz(polyhedron.face_points))
    m = _cross(s, _xyz(polyhedron.edge_directions))
    m_sq = _dot(m, m)
    inv_length = safe_inverse(safe_sqrt(m_sq))
    spread = _outer(_xyz(polyhedron.vertices), m)  # (V, D): the polyhedron's extent along each m
    on0, on1 = _dot(m, p0), _dot(m, p1)  # both ends: rounding leaves m slightly off normal to s
    above = (jnp.minimum(on0, on1) - jnp.max(spread, axis=0)) * inv_length
    below = (jnp.min(spread, axis=0) - jnp.maximum(on0, on1)) * inv_length
    above, below = jnp.where(m_sq > 0, above, -jnp.inf), jnp.where(m_sq > 0, below, -jnp.inf)
    gaps = jnp.concatenate([face_gap, above, below])
    best = jnp.argmax(gaps)
    unit = _scale(m, inv_length)
    axis = tuple(jnp.concatenate([n[i], unit[i], -unit[i]])[best] for i in range(3))
    return gaps[best], axis


def _noise_floor(p0, p1, polyhedron: Polyhedron):
    """Distances below this (64 eps times the largest coordinate) have no reliable direction."""
    ends = jnp.maximum(jnp.max(jnp.abs(p0)), jnp.max(jnp.abs(p1)))
    scale = jnp.maximum(jnp.max(jnp.abs(polyhedron.vertices)), ends)
    return jax.lax.stop_gradient(64 * jnp.finfo(scale.dtype).eps * scale)


def _unsigned(p0, p1, polyhedron: Polyhedron):
    h, k = _closest_pair(p0, p1, polyhedron)
    meet, common = _clip(p0, p1, polyhedron)
    h, k = _where(meet, common, h), _where(meet, common, k)
    gap = _sub(h, k)
    return safe_sqrt(_dot(gap, gap)), h, k


def segment_polyhedron_distance(p0: Array, p1: Array, polyhedron: Polyhedron) -> tuple[Array, Array, Array]:
    """Minimum distance between a segment and a solid convex polyhedron, with closest points.

    Args:
      p0: (3,) segment start.
      p1: (3,) segment end (equal to p0 for a point).
      polyhedron: a Polyhedron (see the module docstring), unbatched.

    Returns:
      distance: () d >= 0, 0 when they meet.
      h: (3,) closest point on the segment.
      k: (3,) closest point on the polyhedron, d = |h - k|. When they meet, h = k = the middle
        of the part of the segment inside the solid.
    """
    _check(p0, p1, polyhedron)
    distance, h, k = _unsigned(_xyz(p0), _xyz(p1), polyhedron)
    return distance, jnp.stack(h), jnp.stack(k)


def _contact(p0, p1, polyhedron: Polyhedron):
    """What the signed functions share: (separated, distance, h, k, separation, axis, normal).

    normal is (h - k) / distance where that is reliable (separated by more than rounding noise),
    else the separating axis.
    """
    h, k = _closest_pair(p0, p1, polyhedron)
    separation, axis = _separating_axis(p0, p1, polyhedron)
    separated = separation > 0
    gap = _sub(h, k)
    distance = safe_sqrt(_dot(gap, gap))
    reliable = separated & (distance > _noise_floor(jnp.stack(p0), jnp.stack(p1), polyhedron))
    normal = _where(reliable, _scale(gap, safe_inverse(jnp.where(reliable, distance, 1.0))), axis)
    return separated, distance, h, k, separation, axis, normal


def signed_segment_polyhedron_distance(
    p0: Array, p1: Array, polyhedron: Polyhedron
) -> tuple[Array, Array, Array, Array]:
    """Signed distance between a segment and a convex polyhedron: negative when they penetrate.

    A departure from the paper, whose d is unsigned: inside an obstacle the unsigned distance is
    flat 0 and gives no gradient, so here it is minus the penetration depth (the minimum
    translation distance that separates the shapes, exact by the separating-axis theorem over the
    face normals and the segment x edge directions), which is continuous through 0.

    Separated (distance > 0): as `segment_polyhedron_distance`, with normal = (h - k) / distance.
    Touching or penetrating (distance <= 0), or separated by less than rounding noise (64 eps
    times the largest coordinate): normal is the separating-axis escape direction (translating
    the segment by depth * normal makes it touch; at exactly 0 it is the axis of least overlap,
    e.g. the normal of the touched face), k is the contact point after that translation and
    h = k - depth * normal its pre-image on the segment (a deepest point).

    Args:
      p0: (3,) segment start.
      p1: (3,) segment end.
      polyhedron: a Polyhedron (see the module docstring), unbatched.

    Returns:
      distance: () signed distance; > 0 separated, 0 touching, < 0 penetrating.
      h: (3,) witness point on the segment.
      k: (3,) witness point on the polyhedron, with h - k = distance * normal.
      normal: (3,) unit vector in which the segment should move to get away.
    """
    _check(p0, p1, polyhedron)
    p0, p1 = _xyz(p0), _xyz(p1)
    separated, distance, h, k, separation, axis, normal = _contact(p0, p1, polyhedron)
    # (where, not minimum: at depth == 0 the gradient is that of depth, not half of it.)
    depth = jnp.where(separated, 0.0, -separation)
    # Witness pair for penetration: translate out by the escape vector, take the contact point.
    shift = _scale(axis, depth)
    _, contact, _ = _unsigned(_add(p0, shift), _add(p1, shift), polyhedron)
    h = _where(separated, h, _sub(contact, shift))
    k = _where(separated, k, contact)
    return jnp.where(separated, distance, -depth), jnp.stack(h), jnp.stack(k), jnp.stack(normal)


def signed_distance(p0: Array, p1: Array, polyhedron: Polyhedron) -> Array:
    """() the signed distance of :func:`signed_segment_polyhedron_distance` alone (no second
    pass, no witnesses): what clearance checks need, by the unrolled kernel
    (:func:`jaxposture.spatial.contact.contact`); differentiated, the array form's values and
    derivatives (equal to rounding)."""
    _check(p0, p1, polyhedron)
    return _signed_distance(p0, p1, polyhedron)


@jax.custom_jvp
def _signed_distance(p0, p1, polyhedron):
    c = contact(_xyz(p0), _xyz(p1), polyhedron)
    return jnp.where(c.separation > 0, safe_sqrt(c.squared), c.separation)


@_signed_distance.defjvp
def _signed_distance_jvp(primals, tangents):
    # The array form's values too (equal to rounding): differentiating the unrolled kernel
    # compiles for minutes, and XLA copies it into each consumer of its values in a derivative.
    return jax.jvp(_signed_distance_arrays, primals, tangents)


def signed_distance_given_rows(p0: Array, p1: Array, polyhedron: Polyhedron, rows) -> Array:
    """:func:`signed_distance`, with the polyhedron's :func:`jaxposture.spatial.contact.rows` made
    by the caller (once for all the links, not once per pair). ``rows`` must be
    ``contact.rows(polyhedron)``: the value comes from the rows, and differentiated, the value and
    derivative from the polyhedron (the rows' own tangents are not used).

    Elementwise as the kernel is: all arguments may carry the same number of leading axes, which
    broadcast (many pairs at once, :func:`jaxposture.core.pairs.reduce_pairs`); differentiated,
    one pair only."""
    _check(p0, p1, polyhedron, p0.ndim - 1)
    return _signed_distance_given_rows(p0, p1, polyhedron, rows)


@jax.custom_jvp
def _signed_distance_given_rows(p0, p1, polyhedron, rows):
    c = contact(_xyz(p0), _xyz(p1), rows)
    return jnp.where(c.separation > 0, safe_sqrt(c.squared), c.separation)


@_signed_distance_given_rows.defjvp
def _signed_distance_given_rows_jvp(primals, tangents):
    return jax.jvp(_signed_distance_arrays, primals[:3], tangents[:3])


def _signed_distance_arrays(p0, p1, polyhedron):
    p0, p1 = _xyz(p0), _xyz(p1)
    h, k = _closest_pair(p0, p1, polyhedron)
    separation, _ = _separating_axis(p0, p1, polyhedron)
    gap = _sub(h, k)
    return jnp.where(separation > 0, safe_sqrt(_dot(gap, gap)), separation)


def escape_terms(p0: Array, p1: Array, polyhedron: Polyhedron) -> tuple[Array, Array, Array]:
    """What the 3-D Eq. 18 needs: (signed distance (), h (3,), normal (3,)).

    As :func:`signed_segment_polyhedron_distance` where separated. Overlapping, h is a common
    point (the middle of the part of the segment inside) rather than the deepest point, and the
    normal is the escape axis; this skips that function's second pass, which control does not need.
    The posture method itself takes the same values from the unrolled kernel
    (:func:`jaxposture.spatial.contact.turning_terms`); this array form stays for the baselines,
    whose second derivatives (the potential field's gradient, differentiated) it keeps small.
    """
    _check(p0, p1, polyhedron)
    p0, p1 = _xyz(p0), _xyz(p1)
    separated, distance, h, _, separation, _, normal = _contact(p0, p1, polyhedron)
    meet, common = _clip(p0, p1, polyhedron)
    # Touching by the axes but missed by the clip (rounding): the closest point is a common point.
    h = _where(separated | ~meet, h, common)
    return jnp.where(separated, distance, separation), jnp.stack(h), jnp.stack(normal)


__all__ = [
    "Polyhedron",
    "convex_hull_faces",
    "escape_terms",
    "pad_polyhedra",
    "prepare_polyhedron",
    "segment_polyhedron_distance",
    "signed_distance",
    "signed_segment_polyhedron_distance",
    "translate_polyhedron",
]
