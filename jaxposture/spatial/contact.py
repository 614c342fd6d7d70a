"""The segment–polyhedron contact kernel that control and clearance run, written for speed.

Exact, as :mod:`jaxposture.spatial.geometry` (its module docstring) is, but with fewer candidates:
each edge is one segment–segment closest pair (which covers each segment end onto the edge and
each vertex onto the segment, so vertices need none of their own), and each segment end is offered
only to the face whose plane is highest over it. It is written as the planar kernel is
(:func:`jaxposture.planar.geometry._contact`): every loop over the features is unrolled in Python
and every quantity is a scalar per feature, so under ``jax.vmap`` XLA fuses the pair into a few
elementwise kernels over the batch, with no reduction over a tiny axis and no gather. For the
clearance, ``python experiments/profile3d.py`` read 854–1,265 ns of CPU per pair for the array
form in ``geometry`` (argmin, then a gather, per pair) and 68–70 for this, on a 2-core CPU.

Only running values are carried through the candidates: the best squared gap, the winner's
segment parameter and its gap h - k. Every candidate is a pair of actual points, so nothing is
rebuilt from an index afterwards, and the array form's separate method stays an independent
check of this one (``tests/test_geometry3d.py``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..core.numerics import safe_inverse, safe_sqrt

Array = jax.Array


class Contact(NamedTuple):
    """What one segment and one polyhedron give control and clearance (all ()-shaped but where named).

    squared: the squared distance when they miss.
    tau: the closest point's parameter on the segment, h = p0 + tau (p1 - p0).
    gap: (3,) h - k for the closest pair (a triple of ()).
    separation: the largest separating-axis gap (> 0 separated; else minus the exact depth).
    axis: (3,) its unit axis, from the polyhedron toward the segment (a triple of ()).
    """

    squared: Array
    tau: Array
    gap: tuple[Array, Array, Array]
    separation: Array
    axis: tuple[Array, Array, Array]


class Rows(NamedTuple):
    """What one polyhedron alone gives the kernel, made once per control step (:func:`rows`), not
    per pair: inside the backward pass's loop over links it would be recomputed for every link."""

    vertices: Array  # (V, 3), each an edge's end (so offered by the edges; the axes use them)
    starts: Array  # (E, 3) edge start points
    edges: Array  # (E, 3) edge vectors
    edge_inv_sq: Array  # (E,) 1 / |e|²
    normals: Array  # (F, 3) outward unit normals
    offsets: Array  # (F,) n · (a point of the face)
    directions: Array  # (D, 3) edge directions
    scale: Array  # () the largest vertex coordinate, for the noise floor


def rows(polyhedron) -> Rows:
    """The :class:`Rows` of one Polyhedron (vmap it for (P, ...) leaves)."""
    n = polyhedron.normals
    starts = polyhedron.edges[:, 0]
    edges = polyhedron.edges[:, 1] - starts
    return Rows(
        vertices=polyhedron.vertices,
        starts=starts,
        edges=edges,
        edge_inv_sq=safe_inverse(jnp.sum(edges * edges, axis=-1)),
        normals=n,
        offsets=jnp.sum(n * polyhedron.face_points, axis=-1),
        directions=polyhedron.edge_directions,
        scale=jnp.max(jnp.abs(polyhedron.vertices)),
    )


def _features(r: Rows):
    """The rows as lists of scalars (one per vertex, edge, face, direction), each with the rows'
    leading axes, if any (see :func:`contact`)."""
    triples = lambda x: [(x[..., i, 0], x[..., i, 1], x[..., i, 2]) for i in range(x.shape[-2])]  # noqa: E731
    return triples(r.vertices), triples(r.starts), triples(r.edges), triples(r.normals), triples(r.directions)


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def contact(p0, p1, polyhedron, clip: bool = False):
    """The :class:`Contact` of the segment [p0, p1] (triples of ()) and one Polyhedron (or its
    :class:`Rows`, made once for many segments).

    With ``clip``, also (meet, enter, leave): the Cyrus-Beck clip of the segment by the face
    planes, the part inside being tau in [enter, leave] (meet: enter <= leave).

    Every operation is elementwise, so the ends' coordinates and the :class:`Rows`' leaves (not a
    Polyhedron's) may carry leading axes that broadcast (many pairs at once,
    :func:`jaxposture.core.pairs.reduce_pairs`).
    """
    r = polyhedron if isinstance(polyhedron, Rows) else rows(polyhedron)
    vertices, starts, edges, normals, directions = _features(r)
    offsets = [r.offsets[..., f] for f in range(len(normals))]
    s = _sub(p1, p0)
    s_sq = _dot(s, s)
    s_inv_sq = safe_inverse(s_sq)
    one = jnp.ones_like(s_sq)
    zero = jnp.zeros_like(s_sq)
    # Running best: the squared gap, the segment parameter and the gap h - k (every candidate is a
    # pair of actual points, so nothing is carried as a fraction).
    state = None

    def offer(state, squared, t, g, valid=None):
        if state is None:
            return (squared, t, g)
        b_squared, b_t, b_g = state
        better = squared < b_squared
        if valid is not None:
            better = better & valid
        pick = lambda x, y: jnp.where(better, x, y)  # noqa: E731
        return (pick(squared, b_squared), pick(t, b_t), tuple(map(pick, g, b_g)))

    # Each edge as one segment-segment closest pair (Ericson, Real-Time Collision Detection,
    # 5.1.9): the lines' common perpendicular, its foot tau clamped to the segment, the edge's point
    # t closest to it clamped to the edge and, when t was clamped, tau again for that point. The
    # foot is found in the plane normal to e, u = s - (s.e / |e|^2) e: u's relative rounding is
    # eps / sin(angle), that of |s|^2 |e|^2 - (s.e)^2 eps / sin^2. Near parallel a rounded foot is
    # still a point of the segment, whose edge point follows it, so the distance is off by rounding.
    for j, (a, e) in enumerate(zip(starts, edges)):
        e_inv_sq = r.edge_inv_sq[..., j]
        w = _sub(a, p0)
        se, sw, ew = _dot(s, e), _dot(s, w), _dot(e, w)
        along = se * e_inv_sq
        u = (s[0] - along * e[0], s[1] - along * e[1], s[2] - along * e[2])
        tau = jnp.clip(_dot(u, w) * safe_inverse(_dot(u, u)), 0.0, 1.0)
        t_line = (tau * se - ew) * e_inv_sq
        t = jnp.clip(t_line, 0.0, 1.0)
        tau = jnp.where(t == t_line, tau, jnp.clip((sw + t * se) * s_inv_sq, 0.0, 1.0))
        g = tuple(tau * s[i] - t * e[i] - w[i] for i in range(3))
        state = offer(state, _dot(g, g), tau, g)
    # Each segment end onto a face: its foot on face g's plane is on the face iff
    # height_h <= height_g (n_h · n_g) for every other face h. Only the face whose plane is highest
    # over the end can win, so only it is tested (F comparisons, not F²): outside, a foot on face g
    # makes height_g the end's distance and every height_h at most it; inside, every height is
    # <= 0, and the highest has the least square and its foot is always on its face. The "other"
    # faces leave out g's padding copies, which have its very normal.
    heights = [[_dot(n, end) - o for n, o in zip(normals, offsets)] for end in (p0, p1)]
    for height, t_end in zip(heights, (zero, one)):
        top, n_top = height[0], normals[0]
        for h, n in zip(height[1:], normals[1:]):
            higher = h > top
            top = jnp.where(higher, h, top)
            n_top = tuple(jnp.where(higher, x, y) for x, y in zip(n, n_top))
        on = None
        for h, n in zip(height, normals):
            same = (n[0] == n_top[0]) & (n[1] == n_top[1]) & (n[2] == n_top[2])
            ok = same | (h <= top * _dot(n, n_top))
            on = ok if on is None else on & ok
        state = offer(state, top * top, t_end, (top * n_top[0], top * n_top[1], top * n_top[2]), on)
    squared, tau, gap = state
    # The separating axes: each face normal, then each s × u, the segment on its + or - side.
    separation, axis = None, None
    for g, n in enumerate(normals):
        value = jnp.minimum(heights[0][g], heights[1][g])
        if separation is None:
            separation, axis = value, n
        else:
            better = value > separation
            separation = jnp.where(better, value, separation)
            axis = tuple(jnp.where(better, x, y) for x, y in zip(n, axis))
    for u in directions:
        m = _cross(s, u)
        mm = _dot(m, m)
        spread = [_dot(v, m) for v in vertices]
        high, low = spread[0], spread[0]
        for x in spread[1:]:
            high, low = jnp.maximum(high, x), jnp.minimum(low, x)
        on0, on1 = _dot(m, p0), _dot(m, p1)  # both ends: rounding leaves m slightly off normal to s
        inv_length = safe_inverse(safe_sqrt(mm))
        unit = (m[0] * inv_length, m[1] * inv_length, m[2] * inv_length)
        for value, direction in (
            ((jnp.minimum(on0, on1) - high) * inv_length, unit),
            ((low - jnp.maximum(on0, on1)) * inv_length, (-unit[0], -unit[1], -unit[2])),
        ):
            better = (mm > 0) & (value > separation)
            separation = jnp.where(better, value, separation)
            axis = tuple(jnp.where(better, x, y) for x, y in zip(direction, axis))
    out = Contact(squared, tau, gap, separation, axis)
    if not clip:
        return out
    enter, leave = zero, one
    for g in range(len(normals)):
        room = -heights[0][g]  # >= 0: p0 on the inner side
        rate = heights[1][g] - heights[0][g]
        ratio = room * safe_inverse(rate)
        enter = jnp.where(rate < 0, jnp.maximum(enter, ratio), enter)
        # Parallel to a plane and outside it: nothing is inside (leave < enter).
        leave = jnp.where(rate > 0, jnp.minimum(leave, ratio), jnp.where((rate == 0) & (room < 0), -one, leave))
    return out, (enter <= leave, enter, leave)


def noise_floor(p0, p1, r: Rows) -> Array:
    """Distances below this (64 eps times the largest coordinate) have no reliable direction."""
    largest = lambda p: jnp.maximum(jnp.maximum(jnp.abs(p[0]), jnp.abs(p[1])), jnp.abs(p[2]))  # noqa: E731
    ends = jnp.maximum(largest(p0), largest(p1))
    scale = jnp.maximum(r.scale, ends)
    return jax.lax.stop_gradient(64 * jnp.finfo(scale.dtype).eps * scale)


def turning_terms(p0: Array, p1: Array, polyhedron, tilt: Array) -> tuple[Array, ...]:
    """What turning the link [p0, p1] about p1 needs (Eq. 23): (d, lever, m_1, m_2, den).

    d is :func:`jaxposture.spatial.geometry.escape_terms`' signed distance; the witness on the
    link is h = p1 - lever (p1 - p0); with its escape normal n̂ and M = s × n̂ (s = p1 - p0),
    (m_1, m_2) / den = (M_z, tilt · M) / |s|, the two moments of Eq. 23's scaled gradient. The
    division is left to the caller, so that one kernel ends with it (``posture.escape_angles``).

    Args: p0, p1: (3,) the link's ends; polyhedron: one Polyhedron or its :class:`Rows`;
    tilt: (3,) the θ̃_2 axis k. Elementwise as :func:`contact`: the ends, the tilt and the
    polyhedron's :class:`Rows` (not a Polyhedron: :func:`rows` is per polyhedron) may carry
    leading axes that broadcast.
    """
    a, b = (p0[..., 0], p0[..., 1], p0[..., 2]), (p1[..., 0], p1[..., 1], p1[..., 2])
    r = polyhedron if isinstance(polyhedron, Rows) else rows(polyhedron)
    c, (meet, enter, leave) = contact(a, b, r, clip=True)
    separated = c.separation > 0
    distance = safe_sqrt(c.squared)
    reliable = separated & (distance > noise_floor(a, b, r))
    g = tuple(jnp.where(reliable, x, y) for x, y in zip(c.gap, c.axis))
    length = jnp.where(reliable, distance, 1.0)  # |h - k|: the gap's length (the axis is a unit)
    s = _sub(b, a)
    moment = _cross(s, g)
    # Touching by the axes but missed by the clip (rounding): the closest point is a common point.
    tau = jnp.where(separated | ~meet, c.tau, 0.5 * (enter + leave))
    den = safe_sqrt(_dot(s, s)) * length
    m2 = tilt[..., 0] * moment[0] + tilt[..., 1] * moment[1] + tilt[..., 2] * moment[2]
    return jnp.where(separated, distance, c.separation), 1.0 - tau, moment[2], m2, den
