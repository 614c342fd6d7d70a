"""Tests for jaxposture.geometry.

Oracles: shapely (GEOS) for distances, intersection and containment; a dense (s, t) grid for
segment-segment closest points; shapely bisection over sampled directions for penetration depth;
central finite differences for gradients; a Python loop for vmap; float64 for float32.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, MultiPoint, Point, Polygon
from shapely.geometry.polygon import orient

from jaxposture.planar import geometry

# Absolute tolerances against float64 oracles, for coordinates of size O(1)-O(10).
ATOL64 = 1e-9
ATOL32 = 1e-5  # float32 against float64, scaled by the largest coordinate (~1e-5 relative)
# Few distinct shapes keep compilation (the bulk of the runtime) down: random unpadded polygons
# have UNPADDED_V vertices; padded ones 3 to PADDED_V - 1 real vertices padded to PADDED_V.
UNPADDED_V = 5
PADDED_V = 6  # compile time grows steeply with V; 6 still mixes padded and unpadded polygons

distance_batch = jax.jit(jax.vmap(geometry.segment_polygon_distance))
signed_batch = jax.jit(jax.vmap(geometry.signed_segment_polygon_distance))
closest_batch = jax.jit(jax.vmap(geometry.closest_points_segments))
inside_batch = jax.jit(jax.vmap(geometry.point_in_convex_polygon))
distance_one = jax.jit(geometry.segment_polygon_distance)
signed_one = jax.jit(geometry.signed_segment_polygon_distance)
closest_one = jax.jit(geometry.closest_points_segments)  # one compile per dtype, not per primitive
orientation_one = jax.jit(geometry.polygon_orientation)


# ----------------------------------------------------------------------------- data


def random_polygon(rng: np.random.Generator, vertex_count: int) -> np.ndarray:
    """Counter-clockwise convex hull of random points (near a random ellipse), (vertex_count, 2)."""
    while True:
        n = rng.integers(vertex_count, vertex_count + 3)
        angle = rng.uniform(0, 2 * np.pi)
        rotation = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        phase = rng.uniform(0, 2 * np.pi, size=n)
        circle = rng.uniform(0.7, 1.0, size=(n, 1)) * np.stack([np.cos(phase), np.sin(phase)], 1)
        points = (circle * rng.uniform(0.3, 2.0, size=2)) @ rotation.T + rng.uniform(-1, 1, size=2)
        hull = MultiPoint(points).convex_hull
        if hull.geom_type == "Polygon" and hull.area > 1e-2:
            vertices = np.asarray(orient(hull, 1.0).exterior.coords)[:-1]
            if len(vertices) == vertex_count:
                return vertices


def pad(vertices: np.ndarray, size: int = PADDED_V) -> np.ndarray:
    """Pad to `size` vertices by repeating the last one (zero-length edges)."""
    return np.concatenate([vertices, np.repeat(vertices[-1:], size - len(vertices), axis=0)])


def random_segments(rng: np.random.Generator, polygons: list) -> tuple[np.ndarray, np.ndarray]:
    """Segments that are separated, crossing, inside or zero-length, in roughly equal shares."""
    p0, p1 = [], []
    for vertices in polygons:
        kind = rng.integers(4)
        if kind == 0:  # anywhere, any length
            a = rng.uniform(-4, 4, size=2)
            b = a + rng.normal(size=2) * rng.choice([0.1, 1.0, 3.0])
        elif kind == 1:  # starting near the centroid: often inside or crossing
            a = vertices.mean(axis=0) + 0.3 * rng.normal(size=2)
            b = a + 2 * rng.normal(size=2)
        elif kind == 2:  # short, near the polygon
            a = vertices[rng.integers(len(vertices))] + 0.5 * rng.normal(size=2)
            b = a + 0.2 * rng.normal(size=2)
        else:  # a point
            a = rng.uniform(-3, 3, size=2)
            b = a.copy()
        p0.append(a)
        p1.append(b)
    return np.array(p0), np.array(p1)


def segment_geometry(p0, p1):
    """shapely geometry of a segment (a Point when it has zero length)."""
    p0, p1 = tuple(map(float, p0)), tuple(map(float, p1))
    return Point(p0) if p0 == p1 else LineString([p0, p1])


def unique_vertices(vertices: np.ndarray) -> np.ndarray:
    keep = np.any(vertices != np.roll(vertices, 1, axis=0), axis=1)
    return vertices[keep]


def shapely_polygon(vertices: np.ndarray) -> Polygon:
    return Polygon(unique_vertices(np.asarray(vertices, dtype=np.float64)))


def shapely_distances(p0, p1, polygons) -> np.ndarray:
    segments = [segment_geometry(a, b) for a, b in zip(p0, p1)]
    return shapely.distance(np.array(segments), np.array([shapely_polygon(v) for v in polygons]))


CHUNK = 1500  # evaluate() pads every call to this batch size, so compiled programs are reused


def evaluate(batched_fn, p0, p1, polygons, dtype=np.float64):
    """Call a jit(vmap(fn)) on (possibly ragged) polygons, in fixed-size chunks; numpy outputs."""
    sizes = np.array([len(v) for v in polygons])
    results = None
    for size in np.unique(sizes):
        group = np.flatnonzero(sizes == size)
        for start in range(0, len(group), CHUNK):
            rows = group[start : start + CHUNK]
            padded_rows = np.concatenate([rows, np.full(CHUNK - len(rows), rows[0])])
            outputs = batched_fn(
                jnp.asarray(p0[padded_rows], dtype),
                jnp.asarray(p1[padded_rows], dtype),
                jnp.asarray(np.stack([polygons[i] for i in padded_rows]), dtype),
            )
            if results is None:
                results = [np.zeros((len(polygons),) + o.shape[1:], o.dtype) for o in outputs]
            for result, output in zip(results, outputs):
                result[rows] = np.asarray(output)[: len(rows)]
    return results


def make_cases(seed: int, n: int, winding: str, padded: bool):
    rng = np.random.default_rng(seed)
    counts = rng.integers(3, PADDED_V, size=n) if padded else np.full(n, UNPADDED_V)
    polygons = [random_polygon(rng, count) for count in counts]
    p0, p1 = random_segments(rng, polygons)
    if winding == "cw":
        polygons = [v[::-1] for v in polygons]
    if padded:
        polygons = [pad(v) for v in polygons]
    return p0, p1, polygons


# ------------------------------------------------------------------- closest points


def brute_force_segment_distance(p0, p1, q0, q1, n=201, refine=101):
    """Minimum over a dense (s, t) grid, then over a finer grid around the best cell."""

    def grid_min(s, t):
        gap = (p0 + s[:, None, None] * (p1 - p0)) - (q0 + t[None, :, None] * (q1 - q0))
        distances = np.linalg.norm(gap, axis=-1)
        i, j = np.unravel_index(np.argmin(distances), distances.shape)
        return distances[i, j], s[i], t[j]

    coarse = np.linspace(0, 1, n)
    _, s, t = grid_min(coarse, coarse)
    half = 1.0 / (n - 1)
    fine_s = np.clip(np.linspace(s - half, s + half, refine), 0, 1)
    fine_t = np.clip(np.linspace(t - half, t + half, refine), 0, 1)
    return grid_min(fine_s, fine_t)[0]


def random_segment_pairs(rng, n):
    """Generic, parallel, collinear-overlapping, crossing and zero-length segment pairs."""
    pairs = []
    for i in range(n):
        p0, q0 = rng.uniform(-2, 2, size=(2, 2))
        d1, d2 = rng.normal(size=(2, 2))
        kind = i % 6
        if kind == 1:  # parallel (possibly anti-parallel) at an offset
            d2 = rng.uniform(-2, 2) * d1
        elif kind == 2:  # collinear, overlapping or not
            q0 = p0 + rng.uniform(-1, 1) * d1
            d2 = rng.uniform(-2, 2) * d1
        elif kind == 3:  # first segment is a point
            d1 = np.zeros(2)
        elif kind == 4:  # second segment is a point, or both
            d2 = np.zeros(2)
            d1 = d1 if rng.uniform() < 0.5 else np.zeros(2)
        pairs.append((p0, p0 + d1, q0, q0 + d2))
    return np.array(pairs)


def test_closest_points_segments_matches_brute_force_grid():
    pairs = random_segment_pairs(np.random.default_rng(0), 240)
    s, t = closest_batch(*(jnp.asarray(pairs[:, i]) for i in range(4)))
    s, t = np.asarray(s), np.asarray(t)
    assert np.all((s >= 0) & (s <= 1) & (t >= 0) & (t <= 1))
    p0, p1, q0, q1 = (pairs[:, i] for i in range(4))
    ours = np.linalg.norm((p0 + s[:, None] * (p1 - p0)) - (q0 + t[:, None] * (q1 - q0)), axis=1)
    for i, pair in enumerate(pairs):
        brute = brute_force_segment_distance(*pair)
        # The grid can only overestimate; after refinement by at most ~1e-4 * segment lengths.
        scale = np.linalg.norm(pair[1] - pair[0]) + np.linalg.norm(pair[3] - pair[2])
        assert ours[i] <= brute + 1e-12, i
        assert ours[i] >= brute - 1e-4 * scale - 1e-12, i
        # Also the exact distance from shapely.
        exact = segment_geometry(pair[0], pair[1]).distance(segment_geometry(pair[2], pair[3]))
        assert abs(ours[i] - exact) <= ATOL64, i


def test_closest_points_of_crossing_segments_is_the_intersection():
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(200):
        p0, p1, q0, q1 = rng.uniform(-2, 2, size=(4, 2))
        crossing = LineString([p0, p1]).intersection(LineString([q0, q1]))
        if crossing.geom_type != "Point":
            continue
        s, t = closest_one(*map(jnp.asarray, (p0, p1, q0, q1)))
        np.testing.assert_allclose(p0 + float(s) * (p1 - p0), crossing.coords[0], atol=ATOL64)
        np.testing.assert_allclose(q0 + float(t) * (q1 - q0), crossing.coords[0], atol=ATOL64)
        checked += 1
    assert checked > 30


# ----------------------------------------------------------------- polygon predicates


@pytest.mark.parametrize("winding", ["ccw", "cw"])
@pytest.mark.parametrize("padded", [False, True])
def test_point_in_convex_polygon_matches_shapely(winding, padded):
    rng = np.random.default_rng(2)
    _, _, polygons = make_cases(2, 400, winding, padded)
    near = np.array([v.mean(axis=0) for v in polygons]) + rng.normal(size=(400, 2))
    # Then every polygon's first and last (for padded ones: the repeated) vertex.
    points = np.concatenate([near, [v[0] for v in polygons], [v[-1] for v in polygons]])
    polygons = polygons * 3
    ours = evaluate(lambda p, _, v: (inside_batch(p, v),), points, points, polygons)[0]
    expected = [shapely_polygon(v).covers(Point(p)) for p, v in zip(points, polygons)]
    np.testing.assert_array_equal(ours, expected)
    assert ours[400:].all()  # vertices are on the boundary, hence inside
    assert 0.1 < ours[:400].mean() < 0.9  # the test sees both answers


def test_polygon_orientation():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    assert orientation_one(jnp.asarray(square)) == 1
    assert orientation_one(jnp.asarray(square[::-1])) == -1
    assert orientation_one(jnp.asarray(pad(square[::-1], 7))) == -1
    assert orientation_one(jnp.asarray(square, jnp.float32)).dtype == jnp.float32


# -------------------------------------------------------------- distance vs shapely


@pytest.mark.parametrize("winding", ["ccw", "cw"])
@pytest.mark.parametrize("padded", [False, True])
def test_distance_and_closest_points_match_shapely(winding, padded):
    p0, p1, polygons = make_cases(3, 1500, winding, padded)
    distance, h, k = evaluate(distance_batch, p0, p1, polygons)
    expected = shapely_distances(p0, p1, polygons)
    assert 0.2 < np.mean(expected == 0) < 0.8  # both separated and intersecting pairs are seen
    np.testing.assert_allclose(distance, expected, atol=ATOL64, rtol=0)
    np.testing.assert_allclose(np.linalg.norm(h - k, axis=1), distance, atol=ATOL64, rtol=0)
    segments = np.array([segment_geometry(a, b) for a, b in zip(p0, p1)])
    shapes = np.array([shapely_polygon(v) for v in polygons])
    assert np.all(shapely.distance(shapely.points(h), segments) <= ATOL64)  # h on the segment
    assert np.all(shapely.distance(shapely.points(k), shapes) <= ATOL64)  # k in the polygon


def rectangle(padded: bool = True) -> np.ndarray:
    """[0, 2] x [0, 1], counter-clockwise, optionally padded to PADDED_V."""
    vertices = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]])
    return pad(vertices) if padded else vertices


def test_distance_known_values():
    box = jnp.asarray(rectangle())
    d, h, k = distance_one(jnp.array([3.0, 2.0]), jnp.array([4.0, 2.0]), box)
    np.testing.assert_allclose([d, *h, *k], [np.sqrt(2), 3, 2, 2, 1], atol=1e-15)
    d, h, k = distance_one(jnp.array([0.5, 0.5]), jnp.array([1.0, 0.5]), box)
    np.testing.assert_allclose([d, *h, *k], [0, 0.5, 0.5, 0.5, 0.5], atol=0)  # inside
    d, h, k = distance_one(jnp.array([1.0, -1.0]), jnp.array([1.0, 3.0]), box)
    assert d == 0 and np.array_equal(h, k) and h[0] == 1 and h[1] in (0.0, 1.0)  # crossing
    d, h, k, normal = signed_one(jnp.array([0.5, 0.25]), jnp.array([1.5, 0.25]), box)
    np.testing.assert_allclose(
        [d, *h, *k, *normal], [-0.25, 0.5, 0.25, 0.5, 0, 0, -1], atol=1e-15
    )  # escape downward through the nearer long edge


# ------------------------------------------------------------- hypothesis edge cases


@st.composite
def polygons(draw):
    """Convex polygons from sorted angles on an ellipse, random winding, padded to PADDED_V
    (the repeated vertices rotated to a random position)."""
    n = draw(st.integers(3, PADDED_V))
    gaps = np.array(draw(st.lists(st.floats(0.2, 1.0), min_size=n, max_size=n)))
    angles = draw(st.floats(0, 2 * np.pi)) + 2 * np.pi * np.cumsum(gaps) / gaps.sum()
    radii = np.array([draw(st.floats(0.3, 2.0)), draw(st.floats(0.3, 2.0))])
    tilt = draw(st.floats(0, np.pi))
    rotation = np.array([[np.cos(tilt), -np.sin(tilt)], [np.sin(tilt), np.cos(tilt)]])
    center = np.array([draw(st.floats(-2, 2)), draw(st.floats(-2, 2))])
    vertices = (np.stack([np.cos(angles), np.sin(angles)], 1) * radii) @ rotation.T + center
    if draw(st.booleans()):
        vertices = vertices[::-1]
    return np.roll(pad(vertices), draw(st.integers(0, PADDED_V - 1)), axis=0)


def outward_normal(vertices, e):
    """Outward unit normal of (non-padding) edge e of a polygon of either winding."""
    edge = vertices[(e + 1) % len(vertices)] - vertices[e]
    normal = np.array([edge[1], -edge[0]]) / np.linalg.norm(edge)
    return normal * (1 if shapely_polygon(vertices).exterior.is_ccw else -1)


def real_edges(vertices):
    lengths = np.linalg.norm(np.roll(vertices, -1, axis=0) - vertices, axis=1)
    return np.flatnonzero(lengths > 0)


def edge_case_segment(kind, vertices, data):
    """A segment of the given kind, relative to the polygon's features."""
    fraction = st.floats(0, 1)
    edges = real_edges(vertices)
    e = edges[data.draw(st.integers(0, len(edges) - 1))]
    a, b = vertices[e], vertices[(e + 1) % len(vertices)]
    normal = outward_normal(vertices, e)
    tangent = (b - a) / np.linalg.norm(b - a)
    length = data.draw(st.floats(0.01, 3))
    if kind == "touch_edge":  # an endpoint on an edge, the segment leaves outward
        p0 = a + data.draw(fraction) * (b - a)
        return p0, p0 + length * (normal + data.draw(st.floats(-3, 3)) * tangent)
    if kind == "touch_vertex":  # an endpoint on a vertex, inside its normal cone
        previous = edges[(np.searchsorted(edges, e) - 1) % len(edges)]
        w = data.draw(fraction)
        direction = w * outward_normal(vertices, previous) + (1 - w) * normal
        return a, a + length * direction
    if kind == "crossing":  # through two boundary points, extended beyond both
        f = edges[data.draw(st.integers(0, len(edges) - 1))]
        start = a + data.draw(fraction) * (b - a)
        end = vertices[f] + data.draw(fraction) * (vertices[(f + 1) % len(vertices)] - vertices[f])
        return start + data.draw(st.floats(0, 1)) * (start - end), end + data.draw(st.floats(0, 1)) * (end - start)
    if kind == "inside":  # convex combinations of vertices
        weights = np.array(
            data.draw(st.lists(st.floats(0.01, 1), min_size=2 * len(vertices), max_size=2 * len(vertices)))
        ).reshape(2, -1)
        return tuple((weights / weights.sum(1, keepdims=True)) @ vertices)
    if kind in ("collinear", "parallel"):
        offset = 0.0 if kind == "collinear" else data.draw(st.floats(1e-6, 1))
        start, stop = data.draw(st.floats(-1, 2)), data.draw(st.floats(-1, 2))
        return (a + start * (b - a) + offset * normal, a + stop * (b - a) + offset * normal)
    assert kind == "point"  # anywhere: inside, outside or on a vertex
    if data.draw(st.booleans()):
        return a, a.copy()
    point = np.array([data.draw(st.floats(-4, 4)), data.draw(st.floats(-4, 4))])
    return point, point.copy()


def weighted_outputs(p0, p1, vertices):
    """A fixed random combination of every output of both distance functions. Its gradient is
    finite iff (barring exact cancellation) every entry of the full Jacobian is; and it compiles
    far faster than `jax.jacrev`."""
    unsigned = geometry.segment_polygon_distance(p0, p1, vertices)
    signed = geometry.signed_segment_polygon_distance(p0, p1, vertices)
    outputs = jnp.concatenate([jnp.atleast_1d(x) for x in (*unsigned, *signed)])
    weights = jnp.asarray(np.random.default_rng(99).uniform(0.5, 1.5, 12), outputs.dtype)
    return jnp.dot(weights, outputs)


outputs_gradient = jax.jit(jax.grad(weighted_outputs, argnums=(0, 1, 2)))


EDGE_CASES = ["touch_edge", "touch_vertex", "crossing", "inside", "collinear", "parallel", "point"]


@pytest.mark.parametrize("kind", EDGE_CASES)
@settings(max_examples=40, deadline=None)
@given(vertices=polygons(), data=st.data())
def test_edge_cases_match_shapely(kind, vertices, data):
    p0, p1 = map(np.asarray, edge_case_segment(kind, vertices, data))
    args = tuple(map(jnp.asarray, (p0, p1, vertices)))
    distance, h, k = map(np.asarray, distance_one(*args))
    expected = segment_geometry(p0, p1).distance(shapely_polygon(vertices))
    if kind in ("touch_edge", "touch_vertex", "crossing", "inside"):
        assert expected <= ATOL64  # the constructed case is what it claims to be
    assert abs(distance - expected) <= ATOL64
    assert abs(np.linalg.norm(h - k) - distance) <= ATOL64
    assert segment_geometry(p0, p1).distance(Point(h)) <= ATOL64
    assert shapely_polygon(vertices).distance(Point(k)) <= ATOL64

    signed, signed_h, signed_k, normal = map(np.asarray, signed_one(*args))
    assert abs(np.linalg.norm(normal) - 1) <= 1e-12
    np.testing.assert_allclose(signed_h - signed_k, signed * normal, atol=ATOL64)
    if expected > ATOL64:
        assert signed == distance
    else:
        assert signed <= ATOL64
    if kind == "inside":
        assert signed < 0
    for gradient in outputs_gradient(*args):
        assert np.all(np.isfinite(gradient))


# ------------------------------------------------------------------ signed distance


def exit_distance(segment: np.ndarray, shape: Polygon, angles: np.ndarray, limit: float):
    """Smallest t with segment + t u(angle) disjoint from shape, by bisection (vectorized)."""
    directions = np.stack([np.cos(angles), np.sin(angles)], 1)
    low, high = np.zeros(len(angles)), np.full(len(angles), limit)
    for _ in range(48):  # limit / 2**48 < 1e-13
        middle = (low + high) / 2
        moved = segment[None, :, :] + middle[:, None, None] * directions[:, None, :]
        hit = shapely.intersects(shapely.linestrings(moved), shape)
        low, high = np.where(hit, middle, low), np.where(hit, high, middle)
    return high


def brute_force_depth(p0, p1, vertices):
    """min over directions of the exit distance: 720 directions, then refined around the best."""
    shape = shapely_polygon(vertices)
    shapely.prepare(shape)
    segment = np.stack([p0, p1])
    limit = 2 * (np.ptp(vertices, axis=0).sum() + np.linalg.norm(p1 - p0)) + 1
    angles = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    best = angles[np.argmin(exit_distance(segment, shape, angles, limit))]
    fine = best + np.linspace(-np.pi / 360, np.pi / 360, 101)
    return np.min(exit_distance(segment, shape, fine, limit))


@pytest.mark.parametrize("winding", ["ccw", "cw"])
@pytest.mark.parametrize("padded", [False, True])
def test_signed_distance_on_random_pairs(winding, padded):
    p0, p1, polygons = make_cases(4, 1500, winding, padded)
    distance, _, _ = evaluate(distance_batch, p0, p1, polygons)
    signed, h, k, normal = evaluate(signed_batch, p0, p1, polygons)
    separated = distance > 0
    np.testing.assert_array_equal(signed[separated], distance[separated])
    clear = distance > 1e-12  # above rounding noise, the normal is the closest-point direction
    np.testing.assert_allclose(normal[clear], (h - k)[clear] / distance[clear, None], atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(normal, axis=1), 1, atol=1e-12)
    np.testing.assert_allclose(h - k, signed[:, None] * normal, atol=ATOL64)

    segments = [segment_geometry(a, b) for a, b in zip(p0, p1)]
    shapes = [shapely_polygon(v) for v in polygons]
    interior_hit = shapely.intersects(np.array(segments), np.array([s.buffer(-1e-6) for s in shapes]))
    assert np.all(signed[interior_hit] < 0)
    assert np.all(shapely.distance(shapely.points(h), np.array(segments)) <= ATOL64)
    assert np.all(shapely.distance(shapely.points(k), np.array(shapes)) <= ATOL64)

    # Translating a penetrating segment by (depth + 1e-7) * normal separates it, by less does not.
    penetrating = np.flatnonzero(signed < -1e-6)
    assert len(penetrating) > 200
    for i in penetrating:
        for extra, separates in ((1e-7, True), (-1e-7, False)):
            shift = (-signed[i] + extra) * normal[i]
            moved = segment_geometry(p0[i] + shift, p1[i] + shift)
            assert moved.intersects(shapes[i]) != separates, (i, extra)
            assert moved.distance(shapes[i]) <= 2e-7


def test_penetration_depth_matches_brute_force_over_directions():
    p0, p1, polygons = make_cases(5, 200, "ccw", True)
    signed, _, _, _ = evaluate(signed_batch, p0, p1, polygons)
    chosen = [i for i in np.flatnonzero(signed < -1e-3) if np.any(p0[i] != p1[i])][:15]
    assert len(chosen) == 15
    for i in chosen:
        brute = brute_force_depth(p0[i], p1[i], polygons[i])
        # Sampled directions can only overestimate the minimum (by ~(spacing)^2 / 2 relative).
        assert -signed[i] <= brute + 1e-9, i
        assert brute <= -signed[i] * (1 + 1e-6) + 1e-9, i


def test_signed_distance_of_a_point_inside_is_distance_to_boundary():
    rng = np.random.default_rng(6)
    polygons = [pad(random_polygon(rng, rng.integers(3, PADDED_V))) for _ in range(300)]
    points = np.array([v[:3].mean(axis=0) for v in polygons])  # centroid of 3 vertices: inside
    signed, h, _, _ = evaluate(signed_batch, points, points, polygons)
    boundary = [shapely_polygon(v).exterior.distance(Point(p)) for p, v in zip(points, polygons)]
    np.testing.assert_allclose(-signed, boundary, atol=ATOL64)
    np.testing.assert_allclose(h, points, atol=ATOL64)


def test_signed_distance_is_continuous_through_touching():
    """Push a perpendicular segment through the middle of an edge: signed distance = offset."""
    box = jnp.asarray(rectangle())
    normal_down = np.array([0.0, -1.0])
    for offset in [-1e-3, -1e-9, -1e-15, 0.0, 1e-15, 1e-9, 1e-3]:
        p0 = np.array([1.0, 0.0]) + offset * normal_down
        signed, _, _, normal = signed_one(jnp.asarray(p0), jnp.asarray(p0 + normal_down), box)
        assert abs(signed - offset) <= 1e-15, offset
        np.testing.assert_allclose(normal, normal_down, atol=1e-12)


# ----------------------------------------------------------------------- invariance


def test_distances_invariant_under_rotation_reversal_and_padding():
    p0, p1, polygons = make_cases(7, 300, "ccw", False)
    reference = evaluate(distance_batch, p0, p1, polygons)[0]
    signed_reference = evaluate(signed_batch, p0, p1, polygons)[0]
    rng = np.random.default_rng(7)
    variants = {
        "rotated": [np.roll(v, rng.integers(1, len(v)), axis=0) for v in polygons],
        "reversed": [v[::-1] for v in polygons],
        "padded": [pad(v) for v in polygons],
        "padded_rotated": [np.roll(pad(v), rng.integers(1, PADDED_V), axis=0) for v in polygons],
    }
    for name, variant in variants.items():
        np.testing.assert_allclose(evaluate(distance_batch, p0, p1, variant)[0], reference, atol=1e-12, err_msg=name)
        np.testing.assert_allclose(
            evaluate(signed_batch, p0, p1, variant)[0], signed_reference, atol=1e-12, err_msg=name
        )


# --------------------------------------------------------------- jit, vmap, dtypes


PAIRS = [
    (geometry.segment_polygon_distance, distance_one, distance_batch),
    (geometry.signed_segment_polygon_distance, signed_one, signed_batch),
]


def test_jit_equals_eager():
    p0, p1, polygons = make_cases(8, 2, "cw", True)  # eager dispatch is slow: two cases
    for i in range(len(p0)):
        args = (jnp.asarray(p0[i]), jnp.asarray(p1[i]), jnp.asarray(polygons[i]))
        for eager_fn, jitted_fn, _ in PAIRS:
            for eager, jitted in zip(eager_fn(*args), jitted_fn(*args)):
                np.testing.assert_allclose(jitted, eager, atol=1e-14, rtol=0)


def test_vmap_equals_loop():
    p0, p1, polygons = make_cases(8, 40, "cw", True)
    for _, single_fn, batched_fn in PAIRS:
        batched = evaluate(batched_fn, p0, p1, polygons)
        for i in range(len(p0)):
            single = single_fn(jnp.asarray(p0[i]), jnp.asarray(p1[i]), jnp.asarray(polygons[i]))
            for one, rows in zip(single, batched):
                np.testing.assert_allclose(rows[i], one, atol=1e-14, rtol=0)


# float32 is compiled only here, where both functions are always needed: one program for both
# (float64 reuses the programs the other tests compiled).
both_batch = jax.jit(
    jax.vmap(
        lambda *args: (*geometry.segment_polygon_distance(*args), *geometry.signed_segment_polygon_distance(*args))
    )
)


def test_float32_matches_float64():
    p0, p1, polygons = make_cases(9, 1500, "ccw", True)
    scale = max(np.abs(p0).max(), np.abs(p1).max(), np.abs(np.stack(polygons)).max())
    both32 = evaluate(both_batch, p0, p1, polygons, np.float32)
    assert len(both32) == 7 and all(r.dtype == np.float32 for r in both32)
    for batched, results32 in ((distance_batch, both32[:3]), (signed_batch, both32[3:])):
        results64 = evaluate(batched, p0, p1, polygons, np.float64)
        np.testing.assert_allclose(results32[0], results64[0], atol=ATOL32 * scale, rtol=0)
        if batched is signed_batch:
            np.testing.assert_allclose(np.linalg.norm(results32[3], axis=1), 1, atol=1e-6)
    s, t = closest_one(*(jnp.ones(2, jnp.float32) for _ in range(4)))
    assert s.dtype == t.dtype == jnp.float32


# ------------------------------------------------------------------------ gradients

SPECIAL = {  # (p0, p1, padded) against the rectangle [0, 2] x [0, 1]
    "touching_edge": ([1.0, 1.0], [1.0, 2.0], False),
    "touching_vertex": ([2.0, 1.0], [3.0, 2.0], False),
    "crossing_at_vertex": ([1.0, 2.0], [3.0, 0.0], False),
    "parallel_to_edge": ([0.5, 1.5], [1.5, 1.5], False),
    "parallel_edges_crossing": ([-1.0, 0.5], [3.0, 0.5], False),
    "collinear_with_edge": ([-1.0, 0.0], [1.0, 0.0], False),
    "along_edge_beyond_vertex": ([2.5, 0.0], [3.5, 0.0], False),
    "zero_length_outside": ([3.0, 3.0], [3.0, 3.0], False),
    "zero_length_inside": ([0.5, 0.5], [0.5, 0.5], False),
    "zero_length_on_vertex": ([2.0, 0.0], [2.0, 0.0], False),
    "inside": ([0.5, 0.5], [1.5, 0.5], False),
    "inside_padded": ([0.5, 0.5], [1.5, 0.5], True),
    "separated_padded": ([0.5, -0.5], [1.5, -0.7], True),
    "padding_vertex_closest": ([-1.0, 2.0], [-0.5, 2.5], True),
    "zero_length_on_padding_vertex": ([0.0, 1.0], [0.0, 1.0], True),
    "equal_depth_axes": ([1.0, 0.5], [1.0, 0.5], False),
}


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
@pytest.mark.parametrize("name", sorted(SPECIAL))
def test_gradients_finite_at_singular_configurations(name, dtype):
    """Gradient wrt p0, p1 and vertices of every output (distances, h, k, normal) is finite."""
    p0, p1, padded = SPECIAL[name]
    padded = padded or dtype == jnp.float32  # one compiled float32 shape; padding is harmless
    args = (jnp.asarray(p0, dtype), jnp.asarray(p1, dtype), jnp.asarray(rectangle(padded), dtype))
    for gradient in outputs_gradient(*args):
        assert gradient.dtype == dtype
        assert np.all(np.isfinite(gradient)), name


def finite_difference_gradients(batched_fn, p0, p1, polygons, step=1e-6):
    """Central differences of the distance wrt every coordinate of p0, p1 and vertices."""
    rows = []  # for each case, each coordinate: the +step then the -step perturbation
    for case in zip(p0, p1, polygons):
        flat = np.concatenate([np.ravel(a) for a in case])
        for j in range(len(flat)):
            for sign in (1, -1):
                moved = flat.copy()
                moved[j] += sign * step
                rows.append((moved[:2], moved[2:4], moved[4:].reshape(-1, 2)))
    moved_p0, moved_p1, moved_polygons = (np.array([r[i] for r in rows]) for i in range(3))
    values = evaluate(batched_fn, moved_p0, moved_p1, list(moved_polygons))[0]
    return ((values[0::2] - values[1::2]) / (2 * step)).reshape(len(p0), -1)


@pytest.mark.parametrize("signed", [False, True])
def test_gradient_matches_finite_differences(signed):
    """At generic configurations: separated (unsigned) or penetrating (signed, SAT branch)."""
    fn = geometry.signed_segment_polygon_distance if signed else geometry.segment_polygon_distance
    batched_fn = signed_batch if signed else distance_batch
    p0, p1, polygons = make_cases(10, 200, "ccw", False)
    distance = evaluate(distance_batch, p0, p1, polygons)[0]
    depth = -evaluate(signed_batch, p0, p1, polygons)[0]
    wanted = (depth > 1e-2) if signed else (distance > 1e-2)
    chosen = [i for i in np.flatnonzero(wanted) if np.any(p0[i] != p1[i])][:15]
    assert len(chosen) == 15
    p0, p1, polygons = p0[chosen], p1[chosen], np.stack([polygons[i] for i in chosen])
    numeric = finite_difference_gradients(batched_fn, p0, p1, polygons)
    gradient = jax.jit(jax.vmap(jax.grad(lambda *a: fn(*a)[0], argnums=(0, 1, 2))))
    analytic = gradient(jnp.asarray(p0), jnp.asarray(p1), jnp.asarray(polygons))
    analytic = np.concatenate([np.reshape(g, (len(p0), -1)) for g in analytic], axis=1)
    np.testing.assert_allclose(analytic, numeric, atol=1e-7, rtol=1e-6)
