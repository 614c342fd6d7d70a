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

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..core.numerics import safe_divide, safe_inverse, safe_norm, safe_sqrt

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


def _project_onto_segment(point: Array, a: Array, b: Array) -> Array:
    """Clamped parameter in [0, 1] of the point of [a, b] closest to point; 0 if a == b."""
    direction = b - a
    along = safe_divide(jnp.dot(point - a, direction), jnp.dot(direction, direction))
    return jnp.clip(along, 0.0, 1.0)


def _closest_points_and_crossing(p0, p1, q0, q1):
    """(s, t, crosses) for segments [p0, p1] and [q0, q1]; see `closest_points_segments`."""
    d1, d2, r = p1 - p0, q1 - q0, q0 - p0
    # Crossing: solve p0 + s d1 = q0 + t d2 by Cramer's rule; only valid off-parallel.
    denominator = _cross(d1, d2)
    s_cross = safe_divide(_cross(r, d2), denominator)
    t_cross = safe_divide(_cross(r, d1), denominator)
    in_range = (s_cross >= 0) & (s_cross <= 1) & (t_cross >= 0) & (t_cross <= 1)
    crosses = (denominator != 0) & in_range
    # Otherwise an endpoint of one segment is a closest point (planar segments): project each
    # of the four endpoints onto the other segment. These candidates need no parallel test.
    zero, one = jnp.zeros_like(s_cross), jnp.ones_like(s_cross)
    s = jnp.stack([s_cross, zero, one, _project_onto_segment(q0, p0, p1), _project_onto_segment(q1, p0, p1)])
    t = jnp.stack([t_cross, _project_onto_segment(p0, q0, q1), _project_onto_segment(p1, q0, q1), zero, one])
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
    length = safe_norm(edges)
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


def _vector(x: Array, y: Array) -> Array:
    """(2,) from two scalars, behind an optimisation barrier: fused into a concatenate, the long
    elementwise chains that make x and y would be emitted per output element with a branch per
    operand, unvectorised (10–100× slower on CPU)."""
    x, y = jax.lax.optimization_barrier((x, y))
    return jnp.stack([x, y])


class _Selection(NamedTuple):
    """Which features won in :func:`_contact` (integers and booleans: no derivative).

    Attributes: edge i and kind (0 vertex i onto the segment, 1 p0 onto edge i, 2 p1 onto it) of
    the closest pair; the winning edge axis of the SAT and whether the segment's axis beat it,
    the polygon's side of the segment and its extreme vertices along the segment's normal; the
    last edge the segment crosses; whether each end is inside; whether the pair touches; the
    polygon's orientation (±1).
    """

    edge: Array
    kind: Array
    axis: Array
    use_segment: Array
    polygon_left: Array
    lowest: Array
    highest: Array
    crossed: Array
    inside_a: Array
    inside_b: Array
    touching: Array
    orient: Array


def _selection(p0: Array, p1: Array, vertices: Array) -> _Selection:
    """The choices of :func:`_contact` (same candidates, same order, first of equals), computed
    with array reductions rather than the unrolled loop. A reduction is computed once, so the
    pair (edge, kind) always comes from one argmin: XLA copies an unrolled chain into each of
    its consumers, where rounding can break a tie differently in each copy (seen: a wrong
    Hessian). Used only by the derivative rules (:func:`_exact_jvp`)."""
    dtype = vertices.dtype
    dot = lambda u, v: u[..., 0] * v[..., 0] + u[..., 1] * v[..., 1]
    cross = lambda u, v: u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
    s = p1 - p0
    s_sq = dot(s, s)
    e = jnp.roll(vertices, -1, axis=0) - vertices
    e_sq = dot(e, e)

    def gap_sq(point, start, direction, inverse):  # point onto the segment start + [0, 1] direction
        t = jnp.clip(dot(point - start, direction) * inverse, 0.0, 1.0)
        return jnp.sum((point - start - t[..., None] * direction) ** 2, axis=-1)

    candidates = jnp.stack(
        [
            gap_sq(vertices, p0[None, :], s[None, :], safe_inverse(s_sq)),  # vertex i onto the segment
            gap_sq(p0[None, :], vertices, e, safe_inverse(e_sq)),  # p0 onto edge i
            gap_sq(p1[None, :], vertices, e, safe_inverse(e_sq)),  # p1 onto edge i
        ],
        axis=1,
    ).reshape(-1)  # index 3 i + kind, as in _contact
    which = jnp.argmin(candidates).astype(jnp.int32)
    best = jnp.min(candidates)
    area = jnp.sum(cross(vertices, jnp.roll(vertices, -1, axis=0)))
    orient = jnp.where(area >= 0, 1.0, -1.0).astype(dtype)
    normals = orient * jnp.stack([e[:, 1], -e[:, 0]], axis=1) * safe_inverse(safe_sqrt(e_sq))[:, None]
    ga, gb = dot(p0[None, :] - vertices, normals), dot(p1[None, :] - vertices, normals)
    gaps = jnp.where(e_sq > 0, jnp.minimum(ga, gb), -jnp.inf)
    proj = dot(vertices - p0[None, :], jnp.stack([s[1], -s[0]])[None, :])
    pmin, pmax = jnp.min(proj), jnp.max(proj)
    segment_gap = jnp.where(s_sq > 0, jnp.maximum(pmin, -pmax) * safe_inverse(safe_sqrt(s_sq)), -jnp.inf)
    den = cross(s[None, :], e)
    r = vertices - p0[None, :]
    s_par, t_par = cross(r, e) * safe_inverse(den), cross(r, s[None, :]) * safe_inverse(den)
    hits = (den != 0) & (s_par >= 0) & (s_par <= 1) & (t_par >= 0) & (t_par <= 1)
    V = vertices.shape[0]
    return _Selection(
        edge=which // 3,
        kind=which % 3,
        axis=jnp.argmax(gaps).astype(jnp.int32),
        use_segment=segment_gap > jnp.max(gaps),
        polygon_left=pmin >= -pmax,
        lowest=jnp.argmin(proj).astype(jnp.int32),
        highest=jnp.argmax(proj).astype(jnp.int32),
        crossed=(V - 1 - jnp.argmax(hits[::-1])).astype(jnp.int32),  # the last edge crossed
        inside_a=jnp.all((ga <= 0) | (e_sq == 0)),
        inside_b=jnp.all((gb <= 0) | (e_sq == 0)),
        touching=~jnp.any(hits) | (best <= (64 * jnp.finfo(dtype).eps) ** 2 * (1.0 + s_sq)),
        orient=orient,
    )


def _pair_formula(a: Array, b: Array, vertices: Array, sel: _Selection) -> dict[str, Array]:
    """The quantities of :func:`_contact` as closed forms of the features ``sel`` names.

    With the choices held fixed these are smooth functions of the segment and polygon, and equal
    (to rounding) to what the unrolled candidate loop computes; their derivatives are the
    derivatives of the fast functions wherever those are differentiable (at ties of two
    candidates, one side's). The custom JVP rules (:func:`_exact_jvp`) differentiate these small expressions
    instead of the loop, whose reverse-mode program is ~10× larger and slow to compile.
    """
    V = vertices.shape[0]

    def take(index):  # one-hot select of vertex `index` (linear in vertices)
        return jnp.sum(jnp.where((jnp.arange(V) == index)[:, None], vertices, 0.0), axis=0)

    def after(index):
        return jnp.where(index + 1 >= V, 0, index + 1)

    dot = lambda u, v: u[0] * v[0] + u[1] * v[1]
    cross = lambda u, v: u[0] * v[1] - u[1] * v[0]
    s = b - a
    s_sq = dot(s, s)
    q0, q1 = take(sel.edge), take(after(sel.edge))
    e = q1 - q0
    t_vertex = jnp.clip(dot(q0 - a, s) * safe_inverse(s_sq), 0.0, 1.0)
    end = jnp.where(sel.kind == 1, a, b)
    t_edge = jnp.clip(dot(end - q0, e) * safe_inverse(dot(e, e)), 0.0, 1.0)
    vertex_kind = sel.kind == 0
    h = jnp.where(vertex_kind, a + t_vertex * s, end)
    k = jnp.where(vertex_kind, q0, q0 + t_edge * e)
    gap = h - k
    distance = safe_sqrt(dot(gap, gap))
    lever = jnp.where(vertex_kind, 1.0 - t_vertex, jnp.where(sel.kind == 1, 1.0, 0.0))
    # The separating axis: the winning edge's outward normal, or the segment's normal.
    r0, r1 = take(sel.axis), take(after(sel.axis))
    u = sel.orient * jnp.stack([r1[1] - r0[1], r0[0] - r1[0]])
    n_edge = u * safe_inverse(safe_sqrt(dot(u, u)))
    edge_gap = jnp.minimum(dot(a - r0, n_edge), dot(b - r0, n_edge))
    m = jnp.stack([s[1], -s[0]])
    s_inv = safe_inverse(safe_sqrt(s_sq))
    extreme = take(jnp.where(sel.polygon_left, sel.lowest, sel.highest))
    along = dot(extreme - a, m) * s_inv
    segment_gap = jnp.where(sel.polygon_left, along, -along)
    separation = jnp.where(sel.use_segment, segment_gap, edge_gap)
    escape = jnp.where(sel.use_segment, jnp.where(sel.polygon_left, -1.0, 1.0) * m * s_inv, n_edge)
    # The common point when they meet (as _contact: an end inside, the touching pair, a crossing).
    c0, c1 = take(sel.crossed), take(after(sel.crossed))
    crossing_s = cross(c0 - a, c1 - c0) * safe_inverse(cross(s, c1 - c0))
    common = jnp.where(sel.inside_a, a, jnp.where(sel.inside_b, b, jnp.where(sel.touching, h, a + crossing_s * s)))
    lever_common = jnp.where(
        sel.inside_a, 1.0, jnp.where(sel.inside_b, 0.0, jnp.where(sel.touching, lever, 1.0 - crossing_s))
    )
    return dict(
        distance=distance,
        h=h,
        k=k,
        separation=separation,
        escape=escape,
        common=common,
        lever=lever,
        moment=cross(s, gap),
        lever_common=lever_common,
        length=safe_sqrt(s_sq),
        s=s,
    )


def _exact_jvp(primals, tangents, outputs):
    """(values, tangents) for a custom JVP: those of ``outputs(p0, p1, vertices)``, the closed
    forms of :func:`_pair_formula` with the choices held, so derivatives of every order are the
    closed forms' (a gradient of a gradient, the potential-field baseline's under tuning, never
    differentiates the unrolled loop). The values too: the distances equal the fast code's to
    rounding (at an exact tie of two candidates the witnesses may be the other one's), and the
    unrolled loop stays out of every derivative program: XLA copied its chain into each of the
    many consumers a derivative has (the tuning gradient had 2.2× the optimised operations)."""
    return jax.jvp(outputs, primals, tangents)


def _held(primals):
    return tuple(jax.lax.stop_gradient(x) for x in primals)


def _orientation(vx, vy) -> Array:
    """+1 for a counter-clockwise polygon, -1 for clockwise, from its V vertex coordinates."""
    V = len(vx)
    area = sum(vx[i] * vy[(i + 1) % V] - vy[i] * vx[(i + 1) % V] for i in range(V))
    return jnp.where(area >= 0, 1.0, -1.0).astype(area.dtype)


def _edge_terms(ex, ey, orient):
    """|e|², 1 / |e|² and the outward unit normal (e_y, -e_x) / |e| (counter-clockwise; flipped
    for clockwise) of edges e (0 for padding edges), elementwise."""
    e_sq = ex * ex + ey * ey
    e_inv = safe_inverse(safe_sqrt(e_sq))
    return e_sq, safe_inverse(e_sq), orient * ey * e_inv, -orient * ex * e_inv


def edge_rows(vertices: Array) -> tuple[Array, ...]:
    """What the polygons alone give :func:`_contact`, for polygons (P, V, 2): six (V, P) arrays,
    edge-major: edge e_i = v_{i+1} - v_i (x, y), |e_i|², 1 / |e_i|², outward unit normal (x, y).

    For callers that ``vmap`` a distance over the P polygons (``in_axes=1``): made once, each
    term is one kernel instead of one per vertex. The same values as :func:`_contact`'s own, to
    an ulp (tests/test_speed_paths.py).
    """
    assert vertices.ndim == 3 and vertices.shape[1] >= 3 and vertices.shape[2] == 2, (
        f"vertices must have shape (P, V >= 3, 2), got {vertices.shape}"
    )
    vx, vy = jnp.moveaxis(vertices[..., 0], -1, 0), jnp.moveaxis(vertices[..., 1], -1, 0)  # (V, P)
    ex, ey = jnp.roll(vx, -1, axis=0) - vx, jnp.roll(vy, -1, axis=0) - vy
    return (ex, ey, *_edge_terms(ex, ey, _orientation(vx, vy)[None]))


def _contact(p0: Array, p1: Array, vertices: Array, levers: bool = False, edges=None):
    """The distance computation shared by both distance functions, written for speed.

    The loop over the V edges is unrolled in Python and every quantity is a scalar per edge, so
    under ``jax.vmap`` XLA fuses it into elementwise kernels with no reduction over a tiny axis.
    Only running minima, the escape normal and the index of the closest candidate are carried
    through the loop; the witness points are rebuilt from that index afterwards. What depends on
    the polygon alone (edges, their inverse squared lengths, outward unit normals) is computed
    once per polygon, not per pair: under ``vmap`` over segments it is not batched.

    Speed on CPU depends on what XLA fuses, and a caller should consume these outputs in ONE
    expression: XLA duplicates cheap producers into every consumer fusion, so each separately
    materialised output recomputes the loop (see ``posture.escape_angles``). The candidate loop
    divides by nothing that depends on the pair, and there is no integer division (the
    candidate's edge and kind are recovered from its index by comparisons): XLA does not
    duplicate such "expensive" operations, so each one with several users becomes a kernel of
    its own.

    ``edges``: the polygon's :func:`edge_rows` (six (V,) arrays), when the caller made them.

    With ``levers`` (for :func:`turning_terms`), a seventh output (lever, moment, lever_common):
    h = p1 - lever s and moment = s × (h - k) for the closest pair, and the lever of ``common``,
    all carried through the candidate loop instead of rebuilding the witnesses.

    Returns:
      distance_sq: () squared Euclidean distance when separated (candidates: each vertex onto
        the segment, each endpoint onto each edge; in the plane one of them is the closest pair).
      h, k: (2,) the closest pair.
      separation: () the largest separating-axis gap (SAT over the outward edge normals and the
        segment's normals): > 0 separated, ≤ 0 touching or overlapping, then minus the depth.
      escape: (2,) unit axis of that gap, pointing the way the segment should move.
      crossing: (2,) a common point when they meet (an endpoint inside, else a crossing point).
    """
    V = vertices.shape[0]
    dtype = vertices.dtype
    vx = [vertices[i, 0] for i in range(V)]
    vy = [vertices[i, 1] for i in range(V)]
    ax, ay, bx, by = p0[0], p0[1], p1[0], p1[1]
    sx, sy = bx - ax, by - ay
    s_sq = sx * sx + sy * sy
    s_inv_sq = safe_inverse(s_sq)
    if edges is None:  # the polygon alone, per edge (see edge_rows)
        orient = _orientation(vx, vy)
        ex = [vx[(i + 1) % V] - vx[i] for i in range(V)]
        ey = [vy[(i + 1) % V] - vy[i] for i in range(V)]
        e_sq, e_inv_sq, nx, ny = (list(t) for t in zip(*(_edge_terms(ex[i], ey[i], orient) for i in range(V))))
    else:
        ex, ey, e_sq, e_inv_sq, nx, ny = ([rows[i] for i in range(V)] for rows in edges)

    def dist_sq(px, py, qx, qy, dx, dy, inv_sq):
        t = jnp.clip(((px - qx) * dx + (py - qy) * dy) * inv_sq, 0.0, 1.0)
        return (px - qx - t * dx) ** 2 + (py - qy - t * dy) ** 2, t

    best = which = None  # candidate c = 3 i + {0: vertex i onto segment, 1: p0 onto edge i, 2: p1}
    sep = escape_x = escape_y = None  # best SAT gap over the edge normals, and that normal
    inside_a = inside_b = None
    pmin = pmax = None
    lever = moment = None
    cross_se = [sx * ey[i] - sy * ex[i] for i in range(V)]  # s × e_i
    for i in range(V):
        proj = (vx[i] - ax) * sy - (vy[i] - ay) * sx  # s × (p0 - v_i): |s| × offset of v_i from the line
        (d0, t0), (d1, t1), (d2, t2) = (
            dist_sq(vx[i], vy[i], ax, ay, sx, sy, s_inv_sq),
            dist_sq(ax, ay, vx[i], vy[i], ex[i], ey[i], e_inv_sq[i]),
            dist_sq(bx, by, vx[i], vy[i], ex[i], ey[i], e_inv_sq[i]),
        )
        if levers:  # (lever, s × (h - k)) for h = p0 + t0 s, k = v_i;  h = p0 or p1, k = v_i + t e_i
            # (s × (p1 - v_i) = s × (p0 - v_i) = proj)
            arms = ((1.0 - t0, proj), (jnp.ones_like(t1), proj - t1 * cross_se[i]),
                    (jnp.zeros_like(t2), proj - t2 * cross_se[i]))  # fmt: skip
        for c, d_sq in enumerate((d0, d1, d2)):
            if best is None:
                best, which = d_sq, jnp.zeros((), jnp.int32)
                lever, moment = arms[c] if levers else (None, None)
            else:
                better = d_sq < best
                best, which = jnp.where(better, d_sq, best), jnp.where(better, 3 * i + c, which)
                if levers:
                    lever, moment = jnp.where(better, arms[c][0], lever), jnp.where(better, arms[c][1], moment)
        ga = (ax - vx[i]) * nx[i] + (ay - vy[i]) * ny[i]
        gb = (bx - vx[i]) * nx[i] + (by - vy[i]) * ny[i]
        gap = jnp.where(e_sq[i] > 0, jnp.minimum(ga, gb), -jnp.inf)
        if sep is None:
            sep, escape_x, escape_y = gap, nx[i], ny[i]
        else:
            better = gap > sep
            sep = jnp.where(better, gap, sep)
            escape_x, escape_y = jnp.where(better, nx[i], escape_x), jnp.where(better, ny[i], escape_y)
        in_a, in_b = (ga <= 0) | (e_sq[i] == 0), (gb <= 0) | (e_sq[i] == 0)
        inside_a = in_a if inside_a is None else inside_a & in_a
        inside_b = in_b if inside_b is None else inside_b & in_b
        pmin = proj if pmin is None else jnp.minimum(pmin, proj)
        pmax = proj if pmax is None else jnp.maximum(pmax, proj)
    # Materialise the loop's results once where the backend honours the barrier (CPU XLA drops it).
    best, which, sep, escape_x, escape_y, inside_a, inside_b, pmin, pmax = jax.lax.optimization_barrier(
        (best, which, sep, escape_x, escape_y, inside_a, inside_b, pmin, pmax)
    )
    s_inv = safe_inverse(safe_sqrt(s_sq))
    polygon_left = pmin >= -pmax  # the polygon lies mostly on the +n_s side, n_s = (sy, -sx)/|s|
    seg_gap = jnp.where(s_sq > 0, jnp.maximum(pmin, -pmax) * s_inv, -jnp.inf)
    use_segment = seg_gap > sep
    separation = jnp.maximum(sep, seg_gap)

    # Rebuild the witnesses from the winner's index (one-hot selects, not gathers: a gather
    # per pair is slow on CPU).
    def pick(index, xs):
        out = xs[0]
        for n in range(1, V):
            out = jnp.where(index == n, xs[n], out)
        return out

    i = sum((which >= 3 * n).astype(jnp.int32) for n in range(1, V))  # which // 3
    kind = which - 3 * i
    q0x, q0y, qex, qey = pick(i, vx), pick(i, vy), pick(i, ex), pick(i, ey)
    t_vertex = jnp.clip(((q0x - ax) * sx + (q0y - ay) * sy) * s_inv_sq, 0.0, 1.0)
    px, py = jnp.where(kind == 1, ax, bx), jnp.where(kind == 1, ay, by)
    t_edge = jnp.clip(((px - q0x) * qex + (py - q0y) * qey) * pick(i, e_inv_sq), 0.0, 1.0)
    vertex_kind = kind == 0
    h = (jnp.where(vertex_kind, ax + t_vertex * sx, px), jnp.where(vertex_kind, ay + t_vertex * sy, py))
    k = (jnp.where(vertex_kind, q0x, q0x + t_edge * qex), jnp.where(vertex_kind, q0y, q0y + t_edge * qey))

    side = jnp.where(polygon_left, -1.0, 1.0)
    escape = (
        jnp.where(use_segment, side * sy * s_inv, escape_x),
        jnp.where(use_segment, -side * sx * s_inv, escape_y),
    )

    # A common point when they meet: an endpoint inside, else a crossing of the segment with an edge.
    crossing_s = jnp.zeros((), dtype)
    any_hit = jnp.zeros((), bool)
    for n in range(V):
        den = cross_se[n]
        rx, ry = vx[n] - ax, vy[n] - ay
        inv_den = safe_inverse(den)
        s_par, t_par = (rx * ey[n] - ry * ex[n]) * inv_den, (rx * sy - ry * sx) * inv_den
        hits = (den != 0) & (s_par >= 0) & (s_par <= 1) & (t_par >= 0) & (t_par <= 1)
        crossing_s = jnp.where(hits, s_par, crossing_s)
        any_hit = any_hit | hits
    # Where the closest pair already touches (a segment along an edge, through a vertex), it is
    # the common point: crossings of nearly parallel lines are at the mercy of rounding there.
    touching = ~any_hit | (best <= (64 * jnp.finfo(dtype).eps) ** 2 * (1.0 + s_sq))
    common = (
        jnp.where(inside_a, ax, jnp.where(inside_b, bx, jnp.where(touching, h[0], ax + crossing_s * sx))),
        jnp.where(inside_a, ay, jnp.where(inside_b, by, jnp.where(touching, h[1], ay + crossing_s * sy))),
    )
    outputs = (best, h, k, separation, escape, common)
    if levers:
        lever_common = jnp.where(touching, lever, 1.0 - crossing_s)  # as `common`: a, b, h or the crossing
        lever_common = jnp.where(inside_a, 1.0, jnp.where(inside_b, 0.0, lever_common))
        outputs += ((lever, moment, lever_common),)
    return outputs


def segment_polygon_distance(p0: Array, p1: Array, vertices: Array) -> tuple[Array, Array, Array]:
    """Minimum distance between a segment and a filled convex polygon, with closest points.

    Args:
      p0, p1: (2,) the segment's ends.  vertices: (V, 2) a convex polygon, either winding,
        possibly padded by repeating its last vertex.

    Returns:
      distance: () d ≥ 0, 0 when they meet; h: (2,) closest point on the segment; k: (2,)
      closest point on the polygon (Fig. 4: d = ‖h - k‖). When they meet, h = k = a common
      point (an endpoint inside the polygon, or a crossing of the segment with an edge).
    """
    _check_point(p0, "p0")
    _check_point(p1, "p1")
    _check_polygon(vertices)
    return _unsigned(p0, p1, vertices)


def _unsigned_values(contact):
    _, h, k, sep, _, common = contact[:6]
    best = (h[0] - k[0]) ** 2 + (h[1] - k[1]) ** 2  # from the witnesses, so d = ‖h - k‖ exactly
    meet = sep <= 0
    h = _vector(*[jnp.where(meet, c, x) for c, x in zip(common, h)])
    k = _vector(*[jnp.where(meet, c, x) for c, x in zip(common, k)])
    return jnp.where(meet, 0.0, safe_sqrt(best)), h, k


@jax.custom_jvp
def _unsigned(p0, p1, vertices):
    return _unsigned_values(_contact(p0, p1, vertices))


@_unsigned.defjvp
def _unsigned_jvp(primals, tangents):
    selection = _selection(*_held(primals))

    def outputs(a, b, v):
        f = _pair_formula(a, b, v, selection)
        meet = jax.lax.stop_gradient(f["separation"]) <= 0
        h, k = jnp.where(meet, f["common"], f["h"]), jnp.where(meet, f["common"], f["k"])
        return jnp.where(meet, 0.0, f["distance"]), h, k

    return _exact_jvp(primals, tangents, outputs)


def signed_segment_polygon_distance(p0: Array, p1: Array, vertices: Array) -> tuple[Array, Array, Array, Array]:
    """Signed distance between a segment and a convex polygon: negative when they penetrate.

    A departure from the paper, whose d is unsigned: inside an obstacle the unsigned distance is
    flat 0 and gives no gradient, so here it is minus the penetration depth (the minimum
    translation distance that separates the shapes, by the separating-axis theorem over the
    polygon's edge normals and the segment's normals), which is continuous through 0.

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
    _check_point(p0, "p0")
    _check_point(p1, "p1")
    _check_polygon(vertices)
    return _signed(p0, p1, vertices)


def _signed_values(p0, p1, vertices):
    """The outputs of signed_segment_polygon_distance, by the fast loop."""
    first = _contact(p0, p1, vertices)
    _, (hx, hy), (kx, ky), sep, (ex, ey), _ = first[:6]
    separated = sep > 0
    distance = safe_sqrt((hx - kx) ** 2 + (hy - ky) ** 2)  # from the witnesses: d = ‖h - k‖ exactly
    # Rounding may leave a touching pair slightly "separated" along an axis; clamp to touching.
    # (where, not minimum: at depth == 0 the gradient is that of depth, not half of it.)
    depth = jnp.where(separated, 0.0, -sep)
    # Witness pair for penetration: translate out by the escape vector, take the contact point
    # (the deepest endpoint alone could land beyond the end of the escape edge).
    shift = depth * _vector(ex, ey)
    second = _contact(p0 + shift, p1 + shift, vertices)
    cx, cy = second[1]
    # Below rounding noise, h - k has no reliable direction (e.g. a segment lying on an edge);
    # there the separating axis is used, which is also a direction that increases the distance.
    reliable = _reliable(p0, p1, vertices, separated, distance)
    inv_distance = safe_inverse(jnp.where(reliable, distance, 1.0))
    normal = _vector(
        jnp.where(reliable, (hx - kx) * inv_distance, ex), jnp.where(reliable, (hy - ky) * inv_distance, ey)
    )
    h = _vector(jnp.where(separated, hx, cx - depth * ex), jnp.where(separated, hy, cy - depth * ey))
    k = _vector(jnp.where(separated, kx, cx), jnp.where(separated, ky, cy))
    return jnp.where(separated, distance, -depth), h, k, normal


@jax.custom_jvp
def _signed(p0, p1, vertices):
    return _signed_values(p0, p1, vertices)


@_signed.defjvp
def _signed_jvp(primals, tangents):
    held = _held(primals)
    first = _selection(*held)
    f = _pair_formula(*held, first)
    separated = f["separation"] > 0
    shift = jnp.where(separated, 0.0, -f["separation"]) * f["escape"]
    second = _selection(held[0] + shift, held[1] + shift, held[2])
    reliable = _reliable(*held, separated, f["distance"])

    def outputs(a, b, v):  # the same two passes, with both passes' choices held
        f = _pair_formula(a, b, v, first)
        depth = jnp.where(separated, 0.0, -f["separation"])
        shift = depth * f["escape"]
        c = _pair_formula(a + shift, b + shift, v, second)["h"]
        inv_distance = safe_inverse(jnp.where(reliable, f["distance"], 1.0))
        normal = jnp.where(reliable, (f["h"] - f["k"]) * inv_distance, f["escape"])
        h = jnp.where(separated, f["h"], c - depth * f["escape"])
        k = jnp.where(separated, f["k"], c)
        return jnp.where(separated, f["distance"], -depth), h, k, normal

    return _exact_jvp(primals, tangents, outputs)


def _reliable(p0: Array, p1: Array, vertices: Array, separated: Array, distance: Array) -> Array:
    """Whether h - k has a direction: separated by more than rounding noise (64 eps times the
    largest coordinate); below that (e.g. a segment on an edge's line) the separating axis is used."""
    scale = functools.reduce(jnp.maximum, [jnp.abs(x) for x in (*p0, *p1, *vertices.reshape(-1))])
    return separated & (distance > 64 * jnp.finfo(distance.dtype).eps * scale)


@jax.custom_jvp
def signed_distance(p0: Array, p1: Array, vertices: Array) -> Array:
    """() the signed distance of :func:`signed_segment_polygon_distance` alone, at a tenth of
    its cost (no witness points): what clearance checks need.

    Its derivative is a custom JVP (:func:`_pair_formula`: the winning candidate's closed form),
    equal to autodiff's of this code and much cheaper to compile; differentiated, the values are
    the closed form's too (equal to rounding). So are escape_terms' and turning_terms'.
    """
    best, _, _, sep, _, _ = _contact(p0, p1, vertices)
    return jnp.where(sep > 0, safe_sqrt(best), sep)


@signed_distance.defjvp
def _signed_distance_jvp(primals, tangents):
    selection = _selection(*_held(primals))

    def outputs(a, b, v):
        f = _pair_formula(a, b, v, selection)
        return jnp.where(jax.lax.stop_gradient(f["separation"]) > 0, f["distance"], f["separation"])

    return _exact_jvp(primals, tangents, outputs)


def _escape_values(p0, p1, vertices, contact):
    best, (hx, hy), (kx, ky), sep, (ex, ey), (cx, cy) = contact[:6]
    separated = sep > 0
    distance = safe_sqrt(best)
    reliable = _reliable(p0, p1, vertices, separated, distance)
    inv_distance = safe_inverse(jnp.where(reliable, distance, 1.0))
    nx = jnp.where(reliable, (hx - kx) * inv_distance, ex)
    ny = jnp.where(reliable, (hy - ky) * inv_distance, ey)
    return jnp.where(separated, distance, sep), jnp.where(separated, hx, cx), jnp.where(separated, hy, cy), nx, ny


@jax.custom_jvp
def escape_terms(p0: Array, p1: Array, vertices: Array, edges=None) -> tuple[Array, Array, Array, Array, Array]:
    """What Eq. 18 needs, as scalars: (signed distance, h_x, h_y, normal_x, normal_y).

    As :func:`signed_segment_polygon_distance` where separated. Overlapping, h is a common point
    (an endpoint inside, else a crossing) rather than the deepest point, and the normal is the
    escape axis; this skips that function's second pass, which the control step does not need.
    Below rounding noise h - k has no direction (e.g. a segment on an edge's line), so the
    separating axis is used there, as in signed_segment_polygon_distance.
    Scalars rather than (2,) vectors because that is what keeps the control step fast: stacking
    the results makes XLA emit the whole computation once per vector element, unvectorised.

    ``edges``: optionally the polygon's :func:`edge_rows`, as for :func:`turning_terms`.
    """
    return _escape_values(p0, p1, vertices, _contact(p0, p1, vertices, edges=edges))


@escape_terms.defjvp
def _escape_terms_jvp(primals, tangents):
    held = _held(primals[:3])
    selection = _selection(*held)
    primals, tangents = primals[:3], tangents[:3]  # edges are a function of the vertices

    def outputs(a, b, v):
        f = _pair_formula(a, b, v, selection)
        separated = jax.lax.stop_gradient(f["separation"]) > 0
        reliable = _reliable(*held, separated, jax.lax.stop_gradient(f["distance"]))
        inv_distance = safe_inverse(jnp.where(reliable, f["distance"], 1.0))
        normal = jnp.where(reliable, (f["h"] - f["k"]) * inv_distance, f["escape"])
        h = jnp.where(separated, f["h"], f["common"])
        return jnp.where(separated, f["distance"], f["separation"]), h[0], h[1], normal[0], normal[1]

    return _exact_jvp(primals, tangents, outputs)


def _turning_values(p0, p1, contact):
    best, _, _, sep, (ex, ey), _, (lever, moment, lever_common) = contact[:7]
    sx, sy = p1[0] - p0[0], p1[1] - p0[1]
    separated = sep > 0
    distance = safe_sqrt(best)
    positive = separated & (distance > 0)  # as escape_terms: otherwise the normal is the axis
    length = safe_sqrt(sx * sx + sy * sy)
    sine_num = jnp.where(positive, moment, sx * ey - sy * ex)
    sine_den = jnp.where(positive, distance, 1.0) * length
    lever = jnp.where(separated, lever, lever_common)
    return jnp.where(separated, distance, sep), lever, sine_num, sine_den


@jax.custom_jvp
def turning_terms(p0: Array, p1: Array, vertices: Array, edges=None) -> tuple[Array, Array, Array, Array]:
    """What turning the segment about p1 needs (Eq. 18): (d, lever, sine_num, sine_den).

    d is :func:`escape_terms`' signed distance; its witness point on the segment is
    h = p1 - lever (p1 - p0), lever ∈ [0, 1]; and its escape normal n̂ makes
    ŝ × n̂ = sine_num / sine_den with the segment's unit direction ŝ. The same quantities as
    escape_terms gives, without rebuilding the witness points (about a third cheaper on CPU).
    The division is left to the caller, so that a kernel can end with it (see
    ``posture.escape_angles``). Separated, ŝ × n̂ = s × (h - k) / (|s| d); otherwise n̂ is the
    escape axis and ŝ × n̂ = s × n̂ / |s|.

    ``edges``: optionally the polygon's :func:`edge_rows` (six (V,) arrays), made by the caller
    for all its polygons at once. It only saves work: derivatives come from ``vertices``.
    """
    return _turning_values(p0, p1, _contact(p0, p1, vertices, levers=True, edges=edges))


@turning_terms.defjvp
def _turning_terms_jvp(primals, tangents):
    selection = _selection(*_held(primals[:3]))
    primals, tangents = primals[:3], tangents[:3]  # edges are a function of the vertices

    def outputs(a, b, v):
        f = _pair_formula(a, b, v, selection)
        separated = jax.lax.stop_gradient(f["separation"]) > 0
        positive = separated & (jax.lax.stop_gradient(f["distance"]) > 0)
        s, escape = f["s"], f["escape"]
        sine_num = jnp.where(positive, f["moment"], s[0] * escape[1] - s[1] * escape[0])
        sine_den = jnp.where(positive, f["distance"], 1.0) * f["length"]
        lever = jnp.where(separated, f["lever"], f["lever_common"])
        return jnp.where(separated, f["distance"], f["separation"]), lever, sine_num, sine_den

    return _exact_jvp(primals, tangents, outputs)
