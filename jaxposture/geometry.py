"""Planar geometry: distances between a segment (an arm link) and a convex polygon (an obstacle).

Every function takes ONE segment and ONE polygon; batch with `jax.vmap`. The code is
branch-free, so it runs under `jax.jit`, `jax.vmap` and `jax.grad`, and its values and
reverse-mode gradients are finite everywhere: the singular points (distance 0, zero-length
segments, zero-length padding edges, parallel edges) are guarded by the double-`where` pattern.

Polygon convention: `vertices: (V, 2)` is convex, in either winding, possibly padded to a fixed V
by repeating the last vertex. Edge e runs from `vertices[e]` to `vertices[(e + 1) % V]`; padding
edges have zero length and never change a result. Convexity and at least three distinct,
non-collinear vertices are checked on the host when a scene is built, not here.
"""

import jax
import jax.numpy as jnp

Array = jax.Array


def _check_point(x: Array, name: str) -> None:
    assert x.shape == (2,), f"{name} must have shape (2,), got {x.shape}"


def _check_polygon(vertices: Array) -> None:
    assert vertices.ndim == 2 and vertices.shape[1] == 2 and vertices.shape[0] >= 3, (
        f"vertices must have shape (V >= 3, 2), got {vertices.shape}"
    )


def _cross(a: Array, b: Array) -> Array:
    """z-component of the planar cross product; a, b: (..., 2) -> (...)."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _safe_norm(v: Array) -> Array:
    """Euclidean norm over the last axis, with gradient 0 (not NaN) at v = 0."""
    squared = jnp.sum(v * v, axis=-1)
    positive = squared > 0
    # Double where: sqrt has an infinite derivative at 0, so sqrt never sees 0, and the outer
    # where picks the exact 0; the unselected branch then contributes a zero cotangent.
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, squared, 1.0)), 0.0)


def _safe_divide(numerator: Array, denominator: Array) -> Array:
    """numerator / denominator, and 0 where denominator == 0 (finite gradient there)."""
    nonzero = denominator != 0
    # Double where: the division never sees a zero denominator, so no inf/NaN reaches the VJP.
    return jnp.where(nonzero, numerator / jnp.where(nonzero, denominator, 1.0), 0.0)


def _project_onto_segment(point: Array, a: Array, b: Array) -> Array:
    """Clamped parameter in [0, 1] of the point of [a, b] closest to point; 0 if a == b."""
    direction = b - a
    along = _safe_divide(jnp.dot(point - a, direction), jnp.dot(direction, direction))
    return jnp.clip(along, 0.0, 1.0)


def _closest_points_and_crossing(p0, p1, q0, q1):
    """(s, t, crosses) for segments [p0, p1] and [q0, q1]; see `closest_points_segments`."""
    d1, d2, r = p1 - p0, q1 - q0, q0 - p0
    # Crossing: solve p0 + s d1 = q0 + t d2 by Cramer's rule; only valid off-parallel.
    denominator = _cross(d1, d2)
    s_cross = _safe_divide(_cross(r, d2), denominator)
    t_cross = _safe_divide(_cross(r, d1), denominator)
    in_range = (s_cross >= 0) & (s_cross <= 1) & (t_cross >= 0) & (t_cross <= 1)
    crosses = (denominator != 0) & in_range
    # Otherwise an endpoint of one segment is a closest point (planar segments): project each
    # of the four endpoints onto the other segment. These candidates need no parallel test.
    zero, one = jnp.zeros_like(s_cross), jnp.ones_like(s_cross)
    s = jnp.stack([s_cross, zero, one,
                   _project_onto_segment(q0, p0, p1), _project_onto_segment(q1, p0, p1)])
    t = jnp.stack([t_cross, _project_onto_segment(p0, q0, q1),
                   _project_onto_segment(p1, q0, q1), zero, one])
    # Near-parallel pairs can pass the range test with garbage (s, t); so the crossing candidate
    # competes on its actual gap and counts as a crossing only if it wins.
    gaps = (p0[None, :] + s[:, None] * d1[None, :]) - (q0[None, :] + t[:, None] * d2[None, :])
    squared = jnp.sum(gaps * gaps, axis=-1)
    squared = jnp.where(jnp.arange(5) == 0, jnp.where(crosses, squared, jnp.inf), squared)
    best = jnp.argmin(squared)  # ties go to the crossing candidate (index 0)
    crosses = best == 0
    return s[best], t[best], crosses


def closest_points_segments(p0: Array, p1: Array, q0: Array, q1: Array) -> tuple[Array, Array]:
    """Parameters of the closest points of two planar segments.

    The closest points are `p0 + s (p1 - p0)` and `q0 + t (q1 - q0)`. Crossing segments give the
    intersection point. Parallel, collinear-overlapping and zero-length segments (either or both)
    are handled; there the closest pair may not be unique and one of them is returned.

    Instead of Ericson's clamped line-line solution (Real-Time Collision Detection, 5.1.9), which
    needs a parallel tolerance, this uses the planar fact that non-crossing segments attain their
    distance at an endpoint: the best of the crossing point and four endpoint projections.

    Args:
      p0: (2,) start of the first segment.
      p1: (2,) end of the first segment.
      q0: (2,) start of the second segment.
      q1: (2,) end of the second segment.

    Returns:
      s: () parameter in [0, 1] on the first segment.
      t: () parameter in [0, 1] on the second segment.
    """
    for x, name in ((p0, "p0"), (p1, "p1"), (q0, "q0"), (q1, "q1")):
        _check_point(x, name)
    s, t, _ = _closest_points_and_crossing(p0, p1, q0, q1)
    return s, t


def polygon_orientation(vertices: Array) -> Array:
    """Winding of a polygon: +1 counter-clockwise, -1 clockwise (sign of the signed area).

    Args:
      vertices: (V, 2) polygon vertices; repeated (padding) vertices add no area.

    Returns:
      () +1 or -1 in the dtype of vertices.
    """
    _check_polygon(vertices)
    twice_area = jnp.sum(_cross(vertices, jnp.roll(vertices, -1, axis=0)))  # shoelace formula
    return jnp.where(twice_area >= 0, 1.0, -1.0).astype(vertices.dtype)


def _outward_edge_normals(vertices: Array) -> tuple[Array, Array]:
    """(V, 2) outward unit edge normals and (V,) mask of edges with non-zero length."""
    edges = jnp.roll(vertices, -1, axis=0) - vertices
    length = _safe_norm(edges)
    has_length = length > 0
    # (e_y, -e_x) points outward for counter-clockwise winding; flip it for clockwise.
    normals = polygon_orientation(vertices) * jnp.stack([edges[:, 1], -edges[:, 0]], axis=-1)
    # Double where: padding edges have length 0; their normal is set to 0 and masked by callers.
    return normals / jnp.where(has_length, length, 1.0)[:, None], has_length


def point_in_convex_polygon(point: Array, vertices: Array) -> Array:
    """Whether a point lies inside or on the boundary of a convex polygon.

    Tolerance-free: a point is inside when it is on the inner side of (or on) every edge line.
    The side test cross(a - p, b - p) is exactly 0 at both ends a, b of an edge, even when XLA
    fuses it into an FMA, so vertices count as inside; padding edges (a == b) are skipped.

    Args:
      point: (2,) query point.
      vertices: (V, 2) convex polygon, either winding, possibly padded.

    Returns:
      () bool, True inside or on the boundary.
    """
    _check_point(point, "point")
    _check_polygon(vertices)
    to_start = vertices - point[None, :]
    to_end = jnp.roll(vertices, -1, axis=0) - point[None, :]
    padding = jnp.all(to_start == to_end, axis=-1)
    side = polygon_orientation(vertices) * _cross(to_start, to_end)
    return jnp.all((side >= 0) | padding)


def segment_polygon_distance(p0: Array, p1: Array, vertices: Array) -> tuple[Array, Array, Array]:
    """Unsigned distance between a segment and a filled convex polygon, with closest points.

    Fig. 4 of the paper: d = ||h - k||, h on the link, k on the obstacle. The distance is the
    minimum over edges of the segment-segment distance, or 0 when the segment crosses an edge or
    has an endpoint inside (which also covers a segment fully inside). Then h = k = a common
    point: the inside endpoint, else the crossing point with an edge.

    Args:
      p0: (2,) segment start.
      p1: (2,) segment end.
      vertices: (V, 2) convex polygon, either winding, possibly padded.

    Returns:
      distance: () minimum Euclidean distance, >= 0.
      h: (2,) closest point on the segment.
      k: (2,) closest point on the polygon.
    """
    _check_point(p0, "p0")
    _check_point(p1, "p1")
    _check_polygon(vertices)
    edge_starts, edge_ends = vertices, jnp.roll(vertices, -1, axis=0)
    per_edge = jax.vmap(_closest_points_and_crossing, in_axes=(None, None, 0, 0))
    s, t, crosses = per_edge(p0, p1, edge_starts, edge_ends)
    on_segment = p0[None, :] + s[:, None] * (p1 - p0)[None, :]
    on_edge = edge_starts + t[:, None] * (edge_ends - edge_starts)
    distances = jnp.where(crosses, 0.0, _safe_norm(on_segment - on_edge))
    best = jnp.argmin(distances)
    h = on_segment[best]
    k = jnp.where(crosses[best], h, on_edge[best])  # a crossing is one point: make h == k exactly

    p0_inside = point_in_convex_polygon(p0, vertices)
    p1_inside = point_in_convex_polygon(p1, vertices)
    inside_point = jnp.where(p0_inside, p0, p1)
    any_inside = p0_inside | p1_inside
    h = jnp.where(any_inside, inside_point, h)
    k = jnp.where(any_inside, inside_point, k)
    distance = jnp.where(any_inside, 0.0, distances[best])
    return distance, h, k


def _penetration(p0: Array, p1: Array, vertices: Array) -> tuple[Array, Array]:
    """Penetration depth and escape direction by the separating-axis theorem.

    The minimum translation of the segment S out of the polygon P is along a face normal u of the
    Minkowski difference P - S, i.e. an outward polygon edge normal or either segment normal, and
    has length min_u [max_P (u . v) - min_S (u . x)]. Extra directions can only raise that minimum,
    so the mask just drops undefined normals (padding edges, a zero-length segment).

    Returns:
      depth: () minimum translation distance (<= 0 when the shapes are separated along an axis).
      normal: (2,) unit escape direction of the segment.
    """
    edge_normals, has_length = _outward_edge_normals(vertices)
    direction = p1 - p0
    length = _safe_norm(direction)
    segment_normal = jnp.stack([direction[1], -direction[0]]) / jnp.where(length > 0, length, 1.0)
    axes = jnp.concatenate([edge_normals, segment_normal[None, :], -segment_normal[None, :]])
    valid = jnp.concatenate([has_length, jnp.stack([length > 0, length > 0])])

    polygon_support = jnp.max(vertices @ axes.T, axis=0)  # (V + 2,) max_P u . v
    segment_low = jnp.minimum(axes @ p0, axes @ p1)       # (V + 2,) min_S u . x
    overlap = jnp.where(valid, polygon_support - segment_low, jnp.inf)
    best = jnp.argmin(overlap)
    return overlap[best], axes[best]


def signed_segment_polygon_distance(
    p0: Array, p1: Array, vertices: Array
) -> tuple[Array, Array, Array, Array]:
    """Signed distance between a segment and a convex polygon: negative when they penetrate.

    A departure from the paper, whose d is unsigned: inside an obstacle the unsigned distance is
    flat 0 and gives no gradient, so here it is minus the penetration depth (the minimum
    translation distance that separates the shapes), which is continuous through 0.

    Separated (distance > 0): as `segment_polygon_distance`, with normal = (h - k) / distance.
    Touching or penetrating (distance <= 0), or separated by less than rounding noise (64 eps
    times the largest coordinate): normal is the separating-axis escape direction
    (translating the segment by depth * normal makes it touch; at exactly 0 it is the axis of
    least overlap, e.g. the normal of the touched edge), k is the contact point after that
    translation and h = k - depth * normal its pre-image on the segment (the deepest point).

    Args:
      p0: (2,) segment start.
      p1: (2,) segment end.
      vertices: (V, 2) convex polygon, either winding, possibly padded.

    Returns:
      distance: () signed distance; > 0 separated, 0 touching, < 0 penetrating.
      h: (2,) witness point on the segment.
      k: (2,) witness point on the polygon, with h - k = distance * normal.
      normal: (2,) unit vector in which the segment should move to get away.
    """
    distance, h, k = segment_polygon_distance(p0, p1, vertices)
    separated = distance > 0
    depth, escape = _penetration(p0, p1, vertices)
    # Rounding may leave a touching pair slightly "separated" along an axis; clamp to touching.
    # (where, not maximum: at depth == 0 the gradient is that of depth, not half of it.)
    depth = jnp.where(depth >= 0, depth, 0.0)

    # Witness pair for penetration: translate out by the escape vector, take the contact point.
    shift = depth * escape
    _, contact, _ = segment_polygon_distance(p0 + shift, p1 + shift, vertices)

    # Below rounding noise, h - k has no reliable direction (e.g. a segment lying on an edge);
    # there the separating axis is used, which is also a direction that increases the distance.
    scale = jnp.max(jnp.abs(jnp.concatenate([p0[None, :], p1[None, :], vertices])))
    reliable = distance > 64 * jnp.finfo(distance.dtype).eps * scale
    # Double where: the division never sees distance == 0.
    safe_distance = jnp.where(reliable, distance, 1.0)
    normal = jnp.where(reliable, (h - k) / safe_distance, escape)
    h = jnp.where(separated, h, contact - shift)
    k = jnp.where(separated, k, contact)
    return jnp.where(separated, distance, -depth), h, k, normal
