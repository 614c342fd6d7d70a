"""Tests for jaxposture.geometry3d.

Oracles: python-fcl (the Flexible Collision Library) for distances and intersection, with the
segment as an fcl Capsule of radius 0 (which fcl accepts and treats as the bare segment: it agrees
with fcl's mesh path to 1e-15) and the polyhedron as an fcl Convex built from a hull computed here
independently (or an fcl Box); a brute-force support-function minimum over all planes through
three points of the Minkowski difference for penetration depth; central finite differences for
gradients; a Python loop for vmap; eager for jit; float64 for float32.

Every device function is compiled once per dtype: `evaluate` pads every batch to CHUNK pairs and
one jitted function returns the outputs of all four device functions.
"""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxposture.spatial import geometry as g

fcl = pytest.importorskip("fcl")  # in the test extra; skipped only where it cannot be installed

ATOL64 = 1e-9  # float64 against fcl / brute force, coordinates O(1)-O(10)
ATOL32 = 1e-5  # float32 against float64, per unit of the largest coordinate
POINTS = 8  # random polyhedra: hulls of 8 points in general position, so V <= 8, E <= 18, F <= 12
PAD = dict(vertex_count=8, edge_count=18, face_count=12, direction_count=18)
CHUNK = 1024


def all_outputs(p0, p1, polyhedron):
    """The outputs of all four device functions, for one compile (unsigned, signed, escape, sd)."""
    return (
        *g.segment_polyhedron_distance(p0, p1, polyhedron),
        *g.signed_segment_polyhedron_distance(p0, p1, polyhedron),
        *g.escape_terms(p0, p1, polyhedron),
        g.signed_distance(p0, p1, polyhedron),
    )


NAMES = ("d", "h", "k", "sd", "sh", "sk", "sn", "ed", "eh", "en", "sdd")
batch_all = jax.jit(jax.vmap(all_outputs))
one_all = jax.jit(all_outputs)


def as_dtype(polyhedron, dtype):
    return jax.tree.map(lambda x: jnp.asarray(x, dtype), polyhedron)


def evaluate(p0, p1, polyhedra, dtype=np.float64) -> dict:
    """batch_all over (n,) pairs in CHUNK-sized calls; polyhedra: a list of prepared ones."""
    n = len(p0)
    out = None
    for start in range(0, n, CHUNK):
        rows = np.arange(start, min(start + CHUNK, n))
        rows = np.concatenate([rows, np.full(CHUNK - len(rows), rows[0])])
        batch = g.pad_polyhedra([polyhedra[i] for i in rows], **PAD)
        result = batch_all(jnp.asarray(p0[rows], dtype), jnp.asarray(p1[rows], dtype), as_dtype(batch, dtype))
        if out is None:
            out = {name: np.zeros((n,) + r.shape[1:], r.dtype) for name, r in zip(NAMES, result)}
        keep = min(CHUNK, n - start)
        for name, r in zip(NAMES, result):
            out[name][start : start + keep] = np.asarray(r)[:keep]
    return out


def padded(polyhedron):
    return jax.tree.map(lambda x: x[0], g.pad_polyhedra([polyhedron], **PAD))


# ----------------------------------------------------------------------------- oracles


def hull_triangles(points):
    """Independent hull for points in general position: every triple whose plane has all points on
    one side, oriented outward. (n, 3) points -> (hull vertex indices, (T, 3) triangles into them)."""
    triples = np.array(list(itertools.combinations(range(len(points)), 3)))
    i, j, k = triples.T
    normal = np.cross(points[j] - points[i], points[k] - points[i])
    side = np.einsum("pd,td->pt", points, normal) - np.sum(points[i] * normal, axis=1)  # (n, T)
    below, above = np.all(side <= 1e-12, axis=0), np.all(side >= -1e-12, axis=0)
    triangles = [tuple(t) for t in triples[below]] + [(a, c, b) for a, b, c in triples[above & ~below]]
    corners = sorted({i for t in triangles for i in t})
    index = {c: n for n, c in enumerate(corners)}
    return np.array(corners), np.array([[index[i] for i in t] for t in triangles])


def fcl_convex(points):
    corners, triangles = hull_triangles(points)
    faces = np.concatenate([np.full((len(triangles), 1), 3), triangles], axis=1).ravel()
    return fcl.Convex(points[corners], len(triangles), faces)


def rotation_to(z):
    """A rotation taking the z axis onto the unit vector z."""
    axis = np.cross([0.0, 0.0, 1.0], z)
    sin, cos = np.linalg.norm(axis), z[2]
    if sin < 1e-12:
        return np.eye(3) if cos > 0 else np.diag([1.0, -1.0, -1.0])
    axis /= sin
    cross = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + sin * cross + (1 - cos) * cross @ cross


def fcl_segment(p0, p1):
    """The segment as an fcl object: a Capsule of radius 0 (a Sphere of radius 0 for a point)."""
    length = np.linalg.norm(p1 - p0)
    if length == 0:
        return fcl.CollisionObject(fcl.Sphere(0.0), fcl.Transform(p0))
    pose = fcl.Transform(rotation_to((p1 - p0) / length), (p0 + p1) / 2)
    return fcl.CollisionObject(fcl.Capsule(0.0, length), pose)


def fcl_distance(p0, p1, shape):
    """(distance, nearest point on the segment, nearest on the shape); distance 0 when they meet."""
    request, result = fcl.DistanceRequest(enable_nearest_points=True), fcl.DistanceResult()
    distance = fcl.distance(fcl_segment(p0, p1), shape, request, result)
    return max(distance, 0.0), *result.nearest_points


def brute_force_depth(vertices, p0, p1):
    """Penetration depth: min over unit n of the Minkowski difference's support h(n), over every
    plane through three of its points (the facet normals are among them)."""
    points = np.concatenate([vertices - p0, vertices - p1])
    triples = np.array(list(itertools.combinations(range(len(points)), 3)))
    a, b, c = (points[triples[:, i]] for i in range(3))
    normals = np.cross(b - a, c - a)
    length = np.linalg.norm(normals, axis=1)
    normals = normals[length > 1e-12] / length[length > 1e-12, None]
    return np.min(np.max(points @ np.concatenate([normals, -normals]).T, axis=0))


def point_segment_distance(x, p0, p1):
    s = p1 - p0
    t = np.clip(np.sum((x - p0) * s, -1) / np.maximum(np.sum(s * s, -1), 1e-300), 0, 1)
    return np.linalg.norm(x - p0 - t[:, None] * s, axis=-1)


def outside_by(x, polyhedra):
    """How far each point is outside its polyhedron's face planes (<= 0 inside)."""
    return np.array([np.max((p.normals * (xi - p.face_points)).sum(1)) for xi, p in zip(x, polyhedra)])


# ----------------------------------------------------------------------------- data


def random_rotation(rng):
    """A uniformly random proper rotation (det +1: fcl transforms take no reflections)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q * np.array([1.0, 1.0, np.linalg.det(q)])


def random_points(rng):
    points = rng.normal(size=(POINTS, 3)) * rng.uniform(0.3, 2.0, 3)
    return points @ random_rotation(rng).T + rng.uniform(-1, 1, 3)


def random_box(rng):
    """(8 corners, fcl Box object) of a randomly placed and rotated box."""
    half, rotation, centre = rng.uniform(0.2, 1.2, 3), random_rotation(rng), rng.uniform(-1, 1, 3)
    corners = np.array(list(itertools.product(*[(-h, h) for h in half]))) @ rotation.T + centre
    return corners, fcl.CollisionObject(fcl.Box(*(2 * half)), fcl.Transform(rotation, centre))


def random_segment(rng, polyhedron, kind):
    """Separated, near, crossing, inside, zero-length or face-parallel segments."""
    vertices = polyhedron.vertices
    if kind == 0:  # anywhere, any length
        a = rng.uniform(-4, 4, 3)
        return a, a + rng.normal(size=3) * rng.choice([0.1, 1.0, 3.0])
    if kind == 1:  # from near the centroid: often inside or crossing
        a = vertices.mean(0) + 0.4 * rng.normal(size=3)
        return a, a + 2 * rng.normal(size=3)
    if kind == 2:  # short, near a vertex
        a = vertices[rng.integers(len(vertices))] + 0.3 * rng.normal(size=3)
        return a, a + 0.2 * rng.normal(size=3)
    if kind == 3:  # a point
        a = vertices.mean(0) + 1.5 * rng.normal(size=3)
        return a, a.copy()
    if kind == 4:  # both ends inside
        w = rng.dirichlet(np.ones(len(vertices)), size=2)
        return w[0] @ vertices, w[1] @ vertices
    # Parallel to a face, on its plane or just above it, across its edges or not.
    f = rng.integers(len(polyhedron.normals))
    normal, centre = polyhedron.normals[f], polyhedron.face_points[f]
    tangent = np.cross(normal, rng.normal(size=3))
    tangent /= np.linalg.norm(tangent)
    a = centre + rng.choice([0.0, 1e-4, 0.3]) * normal + rng.uniform(-1, 1) * tangent
    return a, a + rng.uniform(0.1, 2) * tangent


def make_cases(seed, n, per_shape=8):
    """(p0, p1, prepared polyhedra, fcl shapes): n pairs, each shape (3/4 random hulls, 1/4 boxes)
    met by per_shape segments of the six kinds."""
    rng = np.random.default_rng(seed)
    p0, p1, polyhedra, shapes = [], [], [], []
    for i in range(n // per_shape):
        if i % 4 == 3:
            corners, shape = random_box(rng)
        else:
            corners = random_points(rng)
            shape = fcl.CollisionObject(fcl_convex(corners), fcl.Transform())
        polyhedron = g.prepare_polyhedron(corners)
        for j in range(per_shape):
            a, b = random_segment(rng, polyhedron, (i + j) % 6)
            p0.append(a)
            p1.append(b)
            polyhedra.append(polyhedron)
            shapes.append(shape)
    return np.array(p0), np.array(p1), polyhedra, shapes


def kinds(n, per_shape=8):
    """The segment kind of each of make_cases' pairs."""
    i, j = np.divmod(np.arange(n), per_shape)
    return (i + j) % 6


@pytest.fixture(scope="module")
def cases():
    p0, p1, polyhedra, shapes = make_cases(0, 2 * CHUNK)
    return p0, p1, polyhedra, shapes, evaluate(p0, p1, polyhedra)


# ----------------------------------------------------------------------------- host side


def test_hull_of_known_solids():
    cube = np.array(list(itertools.product((0.0, 1.0), repeat=3)))
    # Points inside, on a face and on edges are not corners.
    extra = np.array([[0.5, 0.5, 0.5], [0.5, 0.5, 1.0], [0.0, 0.5, 0.0], [1.0, 1.0, 0.3]])
    box = g.prepare_polyhedron(np.concatenate([cube, extra]))
    assert [len(getattr(box, f)) for f in g.FIELDS] == [8, 12, 6, 6, 3]
    assert {tuple(x) for x in box.vertices} == {tuple(x) for x in cube}
    axes = np.concatenate([np.eye(3), -np.eye(3)])
    np.testing.assert_allclose(np.sort(box.normals, axis=0), np.sort(axes, axis=0), atol=1e-15)
    tetrahedron = g.prepare_polyhedron(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]))
    assert [len(getattr(tetrahedron, f)) for f in g.FIELDS] == [4, 6, 4, 4, 6]
    octahedron = g.prepare_polyhedron(np.concatenate([np.eye(3), -np.eye(3)]))
    assert [len(getattr(octahedron, f)) for f in g.FIELDS] == [6, 12, 8, 8, 6]


def test_hull_of_random_points_is_the_convex_hull():
    rng = np.random.default_rng(1)
    for _ in range(30):
        points = rng.normal(size=(rng.integers(4, 14), 3))
        poly = g.prepare_polyhedron(points)
        corners, triangles = hull_triangles(points)
        assert {tuple(x) for x in poly.vertices} == {tuple(x) for x in points[corners]}
        height = np.sum((points[:, None, :] - poly.face_points[None]) * poly.normals[None], axis=-1)
        assert np.all(height <= 1e-12)  # every point inside every face plane: they are outward
        assert np.all(np.sum(np.abs(height) <= 1e-12, axis=0) >= 3)  # each plane holds a face
        np.testing.assert_allclose(np.linalg.norm(poly.normals, axis=1), 1, atol=1e-15)
        assert len(poly.vertices) - len(poly.edges) + len(poly.normals) == 2  # Euler
        # Every corner is an edge's end: the kernel (spatial/contact.py) offers no vertex alone.
        assert {tuple(x) for x in poly.edges.reshape(-1, 3)} == {tuple(x) for x in poly.vertices}
        assert len(poly.normals) == len(triangles)  # general position: all faces are triangles


@pytest.mark.parametrize(
    "points, message",
    [
        (np.zeros((5, 2)), "shape"),
        (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, np.nan]]), "finite"),
        (np.eye(3), "4 to 64 points"),
        (np.random.default_rng(0).normal(size=(65, 3)), "4 to 64 points"),
        (np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 3, 0.0]]), "coplanar"),
        (np.ones((6, 3)), "coplanar"),
        (np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0.0]]), "coplanar"),
    ],
)
def test_degenerate_points_are_refused(points, message):
    with pytest.raises(ValueError, match=message):
        g.prepare_polyhedron(points)


def test_pad_polyhedra_shapes():
    box = g.prepare_polyhedron(np.array(list(itertools.product((0.0, 1.0), repeat=3))))
    tetrahedron = g.prepare_polyhedron(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]))
    batch = g.pad_polyhedra([box, tetrahedron])
    shapes = [getattr(batch, f).shape for f in g.FIELDS]
    assert shapes == [(2, 8, 3), (2, 12, 2, 3), (2, 6, 3), (2, 6, 3), (2, 6, 3)]
    np.testing.assert_array_equal(batch.vertices[1, 4:], np.repeat(tetrahedron.vertices[-1:], 4, 0))
    assert g.pad_polyhedra([box], **PAD).edges.shape == (1, 18, 2, 3)
    with pytest.raises(ValueError, match="at least one"):
        g.pad_polyhedra([])


# ----------------------------------------------------------------------------- against fcl


def test_distance_and_closest_points_match_fcl(cases):
    p0, p1, polyhedra, shapes, out = cases
    reference = [fcl_distance(a, b, shape) for a, b, shape in zip(p0, p1, shapes)]
    expected = np.array([r[0] for r in reference])
    assert 0.2 < np.mean(expected == 0) < 0.8  # both separated and meeting pairs are seen
    np.testing.assert_allclose(out["d"], expected, atol=ATOL64, rtol=0)
    np.testing.assert_allclose(np.linalg.norm(out["h"] - out["k"], axis=1), out["d"], atol=1e-12, rtol=0)
    assert np.all(point_segment_distance(out["h"], p0, p1) <= ATOL64)  # h on the segment
    assert np.all(outside_by(out["k"], polyhedra) <= ATOL64)  # k in the polyhedron
    # Where fcl's nearest pair is unique (separated, not parallel), ours is the same pair.
    generic = np.flatnonzero((expected > 1e-3) & (kinds(len(p0)) != 5))
    assert len(generic) > 500
    np.testing.assert_allclose(out["h"][generic], np.array([reference[i][1] for i in generic]), atol=1e-6)
    np.testing.assert_allclose(out["k"][generic], np.array([reference[i][2] for i in generic]), atol=1e-6)


def test_signed_distance_and_fast_paths(cases):
    p0, p1, polyhedra, shapes, out = cases
    separated = out["d"] > ATOL64  # (below, rounding may call a touching pair either way)
    np.testing.assert_array_equal(out["sd"][separated], out["d"][separated])
    assert np.all(out["sd"][~separated] <= ATOL64)
    np.testing.assert_allclose(np.linalg.norm(out["sn"], axis=1), 1, atol=1e-12)
    np.testing.assert_allclose(out["sh"] - out["sk"], out["sd"][:, None] * out["sn"], atol=ATOL64)
    assert np.all(point_segment_distance(out["sh"], p0, p1) <= ATOL64)
    # The fast paths: escape_terms the same distance and normal; h the same where separated, else
    # inside both; signed_distance (the unrolled kernel, spatial/contact.py) the same but for rounding.
    np.testing.assert_array_equal(out["ed"], out["sd"])
    np.testing.assert_allclose(out["sdd"], out["sd"], atol=1e-12, rtol=0)
    np.testing.assert_array_equal(out["en"], out["sn"])
    positive = out["sd"] > 0
    np.testing.assert_array_equal(out["eh"][positive], out["sh"][positive])
    assert np.all(point_segment_distance(out["eh"], p0, p1) <= ATOL64)
    assert np.all(outside_by(out["eh"][~positive], [polyhedra[i] for i in np.flatnonzero(~positive)]) <= ATOL64)


def test_signed_distance_under_differentiation_has_its_values(cases):
    """Differentiated, signed_distance's values come from its array form (the custom JVP): equal
    to the unrolled kernel's to rounding, so a rollout under jvp or grad follows the plain one."""
    p0, p1, polyhedra, shapes, out = cases
    rows = np.arange(CHUNK)
    batch = g.pad_polyhedra([polyhedra[i] for i in rows], **PAD)

    def primal(a, b, poly):
        return jax.jvp(lambda x, y: g.signed_distance(x, y, poly), (a, b), (jnp.ones(3), jnp.ones(3)))

    values, slopes = jax.jit(jax.vmap(primal))(jnp.asarray(p0[rows]), jnp.asarray(p1[rows]), batch)
    np.testing.assert_allclose(values, out["sdd"][rows], atol=1e-12, rtol=0)
    assert np.all(np.isfinite(slopes))


def test_penetration_depth_matches_brute_force(cases):
    p0, p1, polyhedra, shapes, out = cases
    deep = np.flatnonzero(out["sd"] < -1e-3)[:200]
    assert len(deep) == 200
    for i in deep:
        expected = brute_force_depth(polyhedra[i].vertices, p0[i], p1[i])
        assert abs(out["sd"][i] + expected) <= ATOL64, i
        # Moving the segment by the depth along the normal makes it touch; a little less, not.
        for extra, meets in ((1e-4, False), (-1e-4, True)):
            shift = (-out["sd"][i] + extra) * out["sn"][i]
            assert (fcl_distance(p0[i] + shift, p1[i] + shift, shapes[i])[0] == 0) == meets, i


def test_float32_matches_float64(cases):
    p0, p1, polyhedra, shapes, out = cases
    out32 = evaluate(p0, p1, polyhedra, np.float32)
    scale = 1 + np.maximum(np.abs(p0).max(1), np.abs(p1).max(1))
    for name in ("d", "sd", "ed"):
        assert np.all(np.abs(out32[name] - out[name]) <= ATOL32 * scale), name
    for name in ("h", "k", "sn"):
        assert np.all(np.isfinite(out32[name])), name
    # Witnesses where they are unique and stable: not face-parallel, away from touching.
    robust = (np.abs(out["sd"]) > 1e-2) & (kinds(len(p0)) != 5)
    np.testing.assert_allclose(np.linalg.norm(out32["sn"], axis=1), 1, atol=1e-5)
    assert np.mean(np.all(np.abs(out32["h"] - out["h"]) <= 1e-3 * scale[:, None], axis=1)[robust]) > 0.99


# ----------------------------------------------------------------------------- transformations


def test_vmap_equals_loop_and_jit_equals_eager(cases):
    p0, p1, polyhedra, shapes, out = cases
    for i in range(0, 24, 3):
        single = one_all(jnp.asarray(p0[i]), jnp.asarray(p1[i]), padded(polyhedra[i]))
        for name, value in zip(NAMES, single):
            np.testing.assert_allclose(value, out[name][i], atol=1e-14, rtol=0, err_msg=name)
    # Eager (op by op, slow to start): the controller's fast path, on a pair that meets.
    i = 4  # both ends inside
    with jax.disable_jit():
        eager = g.escape_terms(jnp.asarray(p0[i]), jnp.asarray(p1[i]), padded(polyhedra[i]))
    for name, value in zip(("ed", "eh", "en"), eager):
        np.testing.assert_allclose(value, out[name][i], atol=1e-12, rtol=0, err_msg=name)


def transformed(polyhedron, rotation, offset):
    return g.Polyhedron(
        vertices=polyhedron.vertices @ rotation.T + offset,
        edges=polyhedron.edges @ rotation.T + offset,
        face_points=polyhedron.face_points @ rotation.T + offset,
        normals=polyhedron.normals @ rotation.T,
        edge_directions=polyhedron.edge_directions @ rotation.T,
    )


def test_rigid_motion_and_feature_order_invariance(cases):
    p0, p1, polyhedra, shapes, out = cases
    rng = np.random.default_rng(5)
    n = CHUNK
    rotation, offset = random_rotation(rng), rng.uniform(-3, 3, 3)
    moved = evaluate(
        p0[:n] @ rotation.T + offset,
        p1[:n] @ rotation.T + offset,
        [transformed(p, rotation, offset) for p in polyhedra[:n]],
    )
    for name in ("d", "sd"):
        np.testing.assert_allclose(moved[name], out[name][:n], atol=ATOL64, rtol=0)
    robust = (np.abs(out["sd"][:n]) > 1e-3) & (kinds(n) != 5)  # unique witnesses
    np.testing.assert_allclose(moved["h"][robust], (out["h"][:n] @ rotation.T + offset)[robust], atol=1e-6)
    np.testing.assert_allclose(moved["sn"][robust], (out["sn"][:n] @ rotation.T)[robust], atol=1e-6)

    # Shuffled features (padding copies included): the same shape, the same answers.
    def shuffle(polyhedron):
        fields = jax.tree.map(np.asarray, padded(polyhedron))
        faces = rng.permutation(len(fields.normals))  # normals and face points stay paired
        return g.Polyhedron(
            vertices=rng.permutation(fields.vertices),
            edges=rng.permutation(fields.edges),
            face_points=fields.face_points[faces],
            normals=fields.normals[faces],
            edge_directions=rng.permutation(fields.edge_directions),
        )

    again = evaluate(p0[:n], p1[:n], [shuffle(p) for p in polyhedra[:n]])
    np.testing.assert_allclose(again["d"], out["d"][:n], atol=1e-12, rtol=0)
    np.testing.assert_allclose(again["sd"], out["sd"][:n], atol=1e-12, rtol=0)


def test_translation_moves_the_obstacle():
    """translate_polyhedron(poly, v t) is the polyhedron of the moved points (rollout's obstacles)."""
    rng = np.random.default_rng(6)
    n = CHUNK // 8
    points = [random_points(rng) for _ in range(n)]
    velocity, time = rng.normal(size=(n, 3)), 0.7
    p0, p1 = rng.uniform(-3, 3, (n, 3)), rng.uniform(-3, 3, (n, 3))
    batch = g.pad_polyhedra([g.prepare_polyhedron(x) for x in points] * 8, **PAD)
    moved = jax.jit(g.translate_polyhedron)(batch, np.tile(velocity * time, (8, 1)))  # one program, not op by op
    moved = jax.tree.map(np.asarray, moved)
    ends = [jnp.asarray(np.tile(x, (8, 1))) for x in (p0, p1)]
    ours = batch_all(*ends, as_dtype(moved, jnp.float64))
    expected = evaluate(p0, p1, [g.prepare_polyhedron(x + v * time) for x, v in zip(points, velocity)])
    np.testing.assert_allclose(np.asarray(ours[0])[:n], expected["d"], atol=ATOL64, rtol=0)
    np.testing.assert_allclose(np.asarray(ours[3])[:n], expected["sd"], atol=ATOL64, rtol=0)
    np.testing.assert_array_equal(moved.normals, batch.normals)
    np.testing.assert_array_equal(moved.edge_directions, batch.edge_directions)


# ----------------------------------------------------------------------------- edge cases


CUBOID = np.array(list(itertools.product((0.0, 2.0), (0.0, 1.0), (0.0, 1.5))))
TETRAHEDRON = np.array([[0, 0, 0], [2, 0, 0], [0, 1.5, 0], [0.3, 0.2, 1.8]])


def weighted_outputs(p0, p1, polyhedron):
    """A fixed random combination of every output: its gradient is finite iff (barring exact
    cancellation) every entry of the full Jacobian is. (signed_distance3d is the signed
    distance's own code path, left out to save compilation.)"""
    outputs = jnp.concatenate([jnp.atleast_1d(x) for x in all_outputs(p0, p1, polyhedron)[:-1]])
    weights = jnp.asarray(np.random.default_rng(99).uniform(0.5, 1.5, outputs.shape[0]), outputs.dtype)
    return jnp.dot(weights, outputs)


outputs_gradient = jax.jit(jax.grad(weighted_outputs, argnums=(0, 1, 2)))
WEIGHTS = np.random.default_rng(99).uniform(0.5, 1.5, 1 + 3 + 3 + 1 + 9 + 1 + 6)


def weighted_value(p0, p1, polyhedron):
    outputs = one_all(p0, p1, polyhedron)[:-1]
    return float(np.dot(WEIGHTS, np.concatenate([np.atleast_1d(x) for x in outputs])))


def edge_case(kind, corners, data):
    """(p0, p1, polyhedron, rotation, offset) of the given kind, relative to the solid's features
    in its own frame; the caller moves everything by a random rigid motion."""
    poly = g.prepare_polyhedron(corners)
    unit = st.floats(0, 1)
    f = data.draw(st.integers(0, len(poly.normals) - 1))
    normal, centre = poly.normals[f], poly.face_points[f]
    on_face = corners[np.abs((corners - centre) @ normal) < 1e-12]
    w = np.array(data.draw(st.lists(st.floats(0.01, 1), min_size=len(on_face), max_size=len(on_face))))
    inside_face = (w / w.sum()) @ on_face
    j = data.draw(st.integers(0, len(poly.edges) - 1))
    a, b = poly.edges[j]
    length = data.draw(st.floats(0.01, 3))
    vertex = poly.vertices[data.draw(st.integers(0, len(poly.vertices) - 1))]
    outward = vertex - poly.vertices.mean(0)
    tangent = np.cross(normal, [1.0, 0.3, 0.1])
    tangent /= np.linalg.norm(tangent)
    if kind == "touch_vertex":  # an endpoint on a vertex, pointing away from the centroid
        return vertex, vertex + length * outward
    if kind == "touch_edge":  # an endpoint on an edge, pointing away from the centroid
        start = a + data.draw(unit) * (b - a)
        return start, start + length * (start - poly.vertices.mean(0))
    if kind == "touch_face":  # an endpoint inside a face, pointing outward
        return inside_face, inside_face + length * (normal + data.draw(st.floats(-0.5, 0.5)) * tangent)
    if kind == "on_face":  # lying in the face's plane through a point of the face
        shift = -data.draw(unit) * length * tangent
        return inside_face + shift, inside_face + shift + length * tangent
    if kind == "parallel_face":  # parallel to a face at a small height
        lift = data.draw(st.floats(1e-7, 0.5)) * normal
        return inside_face + lift, inside_face + lift + length * tangent
    if kind == "parallel_edge":  # parallel to an edge, beside it or along it
        beside = data.draw(st.sampled_from([0.0, 1e-6, 0.3])) * (a + b - 2 * poly.vertices.mean(0))
        start, stop = data.draw(st.floats(-1, 2)), data.draw(st.floats(-1, 2))
        return a + start * (b - a) + beside, a + stop * (b - a) + beside
    if kind == "crossing":  # from outside one face to outside another, through the solid
        return inside_face + length * normal, 2 * poly.vertices.mean(0) - inside_face - length * normal
    if kind == "inside":
        count = 2 * len(corners)
        weights = np.array(data.draw(st.lists(st.floats(0.01, 1), min_size=count, max_size=count)))
        weights = weights.reshape(2, -1)
        return tuple((weights / weights.sum(1, keepdims=True)) @ corners)
    assert kind == "point"  # on a vertex, an edge, a face, inside or outside
    choice = data.draw(st.integers(0, 4))
    point = [vertex, (a + b) / 2, inside_face, poly.vertices.mean(0), vertex + outward][choice]
    return point, point.copy()


EDGE_CASES = [
    "touch_vertex",
    "touch_edge",
    "touch_face",
    "on_face",
    "parallel_face",
    "parallel_edge",
    "crossing",
    "inside",
    "point",
]


@pytest.mark.parametrize("kind", EDGE_CASES)
@settings(max_examples=25, deadline=None)
@given(data=st.data(), tetrahedron=st.booleans(), seed=st.integers(0, 2**32 - 1))
def test_edge_cases_match_fcl_with_finite_gradients(kind, data, tetrahedron, seed):
    corners = TETRAHEDRON if tetrahedron else CUBOID
    p0, p1 = map(np.asarray, edge_case(kind, corners, data))
    rng = np.random.default_rng(seed)
    rotation, offset = random_rotation(rng), rng.uniform(-2, 2, 3)
    corners, p0, p1 = corners @ rotation.T + offset, p0 @ rotation.T + offset, p1 @ rotation.T + offset
    poly = g.prepare_polyhedron(corners)
    shape = fcl.CollisionObject(fcl_convex(corners), fcl.Transform())
    args = (jnp.asarray(p0), jnp.asarray(p1), padded(poly))
    out = dict(zip(NAMES, map(np.asarray, one_all(*args))))
    expected = fcl_distance(p0, p1, shape)[0]
    if kind in ("touch_vertex", "touch_edge", "touch_face", "on_face", "crossing", "inside"):
        assert expected <= ATOL64  # the constructed case is what it claims to be
    assert abs(out["d"] - expected) <= ATOL64
    assert abs(np.linalg.norm(out["h"] - out["k"]) - out["d"]) <= 1e-12
    assert point_segment_distance(out["h"][None], p0[None], p1[None])[0] <= ATOL64
    assert outside_by(out["k"][None], [poly])[0] <= ATOL64
    assert abs(np.linalg.norm(out["sn"]) - 1) <= 1e-12
    np.testing.assert_allclose(out["sh"] - out["sk"], out["sd"] * out["sn"], atol=ATOL64)
    if expected > ATOL64:
        assert out["sd"] == out["d"]
    else:
        assert out["sd"] <= ATOL64
    if kind == "inside":
        assert out["sd"] < 0
    for gradient in jax.tree.leaves(outputs_gradient(*args)):
        assert np.all(np.isfinite(gradient))


def test_gradients_match_finite_differences(cases):
    """Away from ties, the weighted outputs are smooth: reverse mode equals central differences,
    for separated and for penetrating pairs."""
    p0, p1, polyhedra, shapes, out = cases
    checked = {"separated": 0, "penetrating": 0}
    generic = np.isin(kinds(len(p0)), [0, 1, 2, 4])  # not points or face-parallel (kinks, ties)
    for i in np.flatnonzero(generic):
        kind = "separated" if out["sd"][i] > 0.05 else "penetrating" if out["sd"][i] < -0.05 else None
        if kind is None or checked[kind] >= 4:
            continue
        poly = padded(polyhedra[i])
        gradient = outputs_gradient(jnp.asarray(p0[i]), jnp.asarray(p1[i]), poly)
        step = 1e-6
        for argument in (0, 1):
            numeric = np.zeros(3)
            for axis in range(3):
                ends = [p0[i].copy(), p1[i].copy()]
                ends[argument][axis] += step
                up = weighted_value(jnp.asarray(ends[0]), jnp.asarray(ends[1]), poly)
                ends[argument][axis] -= 2 * step
                down = weighted_value(jnp.asarray(ends[0]), jnp.asarray(ends[1]), poly)
                numeric[axis] = (up - down) / (2 * step)
            np.testing.assert_allclose(gradient[argument], numeric, atol=1e-5, rtol=1e-5)
        checked[kind] += 1
        if min(checked.values()) >= 4:
            break
    assert min(checked.values()) >= 4


def test_gradients_finite_at_singular_points():
    """Distance exactly 0 at a vertex, an edge and a face; a segment on a face and along an edge;
    zero-length segments on a vertex and inside; a segment inside along a symmetry axis (tied
    escape directions)."""
    poly = padded(g.prepare_polyhedron(CUBOID))
    singular = [
        ([2.0, 1.0, 1.5], [3.0, 2.0, 2.5]),  # touching a vertex
        ([1.0, 1.0, 1.5], [1.0, 2.0, 2.5]),  # touching an edge
        ([1.0, 0.5, 1.5], [1.0, 0.5, 2.5]),  # touching a face
        ([0.5, 0.5, 1.5], [1.5, 0.5, 1.5]),  # lying on a face
        ([-1.0, 0.0, 0.0], [3.0, 0.0, 0.0]),  # along an edge, through two vertices
        ([2.0, 1.0, 1.5], [2.0, 1.0, 1.5]),  # a point on a vertex
        ([1.0, 0.5, 0.75], [1.0, 0.5, 0.75]),  # a point at the centre
        ([0.5, 0.5, 0.75], [1.5, 0.5, 0.75]),  # inside, on the centre line
        ([3.0, 0.5, 0.75], [4.0, 0.5, 0.75]),  # separated, along a face normal
    ]
    for a, b in singular:
        gradient = outputs_gradient(jnp.asarray(a), jnp.asarray(b), poly)
        for leaf in jax.tree.leaves(gradient):
            assert np.all(np.isfinite(leaf)), (a, b)


def test_known_values():
    poly = padded(g.prepare_polyhedron(CUBOID))

    def outputs(a, b):
        return dict(zip(NAMES, map(np.asarray, one_all(jnp.array(a), jnp.array(b), poly))))

    out = outputs([3.0, 0.5, 0.5], [3.0, 0.5, 1.0])  # beside the x = 2 face
    np.testing.assert_allclose(
        [out["d"], *out["h"], *out["k"], *out["sn"]], [1, 3, 0.5, 0.5, 2, 0.5, 0.5, 1, 0, 0], atol=1e-15
    )
    out = outputs([-1.0, 0.5, 0.2], [3.0, 0.5, 0.2])  # through it, nearest the bottom
    np.testing.assert_allclose([out["sd"], *out["sn"]], [-0.2, 0, 0, -1], atol=1e-15)
    np.testing.assert_allclose(out["sh"] - out["sk"], out["sd"] * out["sn"], atol=1e-15)
    assert out["d"] == 0 and out["h"][0] == 1  # the middle of the part inside
    out = outputs([1.0, 0.3, 0.6], [1.0, 0.3, 0.6])  # a point inside, nearest the y = 0 face
    np.testing.assert_allclose([out["ed"], *out["eh"], *out["en"]], [-0.3, 1, 0.3, 0.6, 0, -1, 0], atol=1e-15)


def test_the_posture_kernel_gives_escape_terms_values(cases):
    """spatial.contact.turning_terms (the unrolled kernel the posture method runs) against
    escape_terms (checked against fcl and brute force above): the same distance, lever and
    Eq. 23 moments, but for rounding; the lever where the closest point is unique."""
    from jaxposture.spatial import contact

    p0, p1, polyhedra, shapes, out = cases
    n = 1024
    tilt = np.random.default_rng(5).normal(size=(n, 3))
    tilt /= np.linalg.norm(tilt, axis=1, keepdims=True)
    batch = as_dtype(g.pad_polyhedra(polyhedra[:n], **PAD), np.float64)
    d, lever, m1, m2, den = (
        np.asarray(x)
        for x in jax.jit(jax.vmap(contact.turning_terms))(
            jnp.asarray(p0[:n]), jnp.asarray(p1[:n]), batch, jnp.asarray(tilt)
        )
    )
    s = p1[:n] - p0[:n]
    ok = np.linalg.norm(s, axis=1) > 0  # (a point has no moment: the rows below skip it)
    s, p0, p1, d, lever, m1, m2, den = (x[ok] for x in (s, p0[:n], p1[:n], d, lever, m1, m2, den))
    out = {key: out[key][:n][ok] for key in ("ed", "en", "eh", "sd")}
    moment = np.cross(s, out["en"]) / np.linalg.norm(s, axis=1, keepdims=True)
    np.testing.assert_allclose(d, out["ed"], atol=1e-12, rtol=0)
    np.testing.assert_allclose(m1 / den, moment[:, 2], atol=1e-9, rtol=0)
    np.testing.assert_allclose(m2 / den, np.sum(tilt[ok] * moment, axis=1), atol=1e-9, rtol=0)
    unique = (out["sd"] > 0) & (kinds(n)[ok] != 5)
    expected = np.linalg.norm(p1 - out["eh"], axis=1) / np.linalg.norm(s, axis=1)
    np.testing.assert_allclose(lever[unique], expected[unique], atol=1e-9, rtol=0)
    assert unique.sum() > 300 and (out["sd"] < 0).sum() > 100


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_the_posture_kernel_finds_an_end_over_each_face_and_off_every_vertex(dtype):
    """Segments leaving each face's centroid along its normal, and each vertex along the sum of
    its faces' normals (inside its normal cone), by 0.3: the closest pair is the start and that
    centroid or vertex, on padded random hulls. The kernel tests only the face highest over an
    end, against every other face: its own row (n · n is not exactly 1 in rounding) and its padding
    copies must be left out, and off a vertex that face's foot is off the face, so rejected."""
    from jaxposture.spatial import contact

    rng = np.random.default_rng(11)
    hulls = [g.prepare_polyhedron(random_points(rng)) for _ in range(24)]
    cases, starts, leaving, face = [], [], [], []
    for i, h in enumerate(hulls):
        for centre, n in zip(h.face_points, h.normals):
            cases.append(i), starts.append(centre), leaving.append(n), face.append(True)
        for v in h.vertices:
            on = np.abs(h.normals @ v - np.sum(h.normals * h.face_points, axis=1)) < 1e-9
            cone = h.normals[on].sum(axis=0)
            cases.append(i), starts.append(v), leaving.append(cone / np.linalg.norm(cone)), face.append(False)
    batch = as_dtype(g.pad_polyhedra([hulls[i] for i in cases], **PAD), dtype)
    direction = np.array(leaving)
    p0 = np.array(starts) + 0.3 * direction
    p1 = p0 + 0.5 * direction

    def closest(a, b, polyhedron):
        c = contact.contact(tuple(a), tuple(b), polyhedron)
        return c.squared, c.tau, jnp.stack(c.gap), c.separation

    squared, tau, gap, separation = map(
        np.asarray, jax.jit(jax.vmap(closest))(jnp.asarray(p0, dtype), jnp.asarray(p1, dtype), batch)
    )
    tol = 1e-5 if dtype == np.float32 else 1e-12
    np.testing.assert_allclose(squared, 0.09, atol=tol)
    np.testing.assert_allclose(separation[np.array(face)], 0.3, atol=tol)  # off a vertex, the axes give less
    assert np.all(tau == 0) and 0 < sum(face) < len(face)
    np.testing.assert_allclose(gap / np.linalg.norm(gap, axis=1, keepdims=True), direction, atol=10 * tol)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_the_posture_kernel_near_parallel_to_an_edge(dtype):
    """Segments over each edge of random hulls, in the plane 0.1 out along the bisector of its two
    faces' normals (a supporting plane), turned in that plane by 0 to 0.1 rad from the edge and
    crossing it at its middle: the distance is 0.1 and, once turned, the closest point on the
    segment its middle. The kernel takes each edge's pair from the lines' common perpendicular,
    whose foot rounding spoils near parallel (the edge point follows it, so the distance holds)."""
    from jaxposture.spatial import contact

    rng = np.random.default_rng(12)
    turns = np.array([0.0, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1])
    hulls, starts, ends, turn = [], [], [], []
    for _ in range(16):
        h = g.prepare_polyhedron(random_points(rng))
        offsets = np.sum(h.normals * h.face_points, axis=1)
        for a, b in h.edges:
            on = (np.abs(h.normals @ a - offsets) < 1e-9) & (np.abs(h.normals @ b - offsets) < 1e-9)
            assert on.sum() == 2
            bisector = h.normals[on].sum(axis=0)
            bisector /= np.linalg.norm(bisector)
            along = (b - a) / np.linalg.norm(b - a)
            across = np.cross(bisector, along)
            for angle in turns:
                r = np.cos(angle) * along + np.sin(angle) * across
                middle, half = 0.5 * (a + b) + 0.1 * bisector, 0.25 * np.linalg.norm(b - a) * r
                hulls.append(h), starts.append(middle - half), ends.append(middle + half), turn.append(angle)
    batch = as_dtype(g.pad_polyhedra(hulls, **PAD), dtype)

    def closest(a, b, polyhedron):
        c = contact.contact(tuple(a), tuple(b), polyhedron)
        return c.squared, c.tau, c.separation

    squared, tau, separation = map(
        np.asarray, jax.jit(jax.vmap(closest))(jnp.asarray(starts, dtype), jnp.asarray(ends, dtype), batch)
    )
    tol = 4 * np.finfo(dtype).eps * np.max(np.abs(np.array(starts)))  # 2e-6 in float32
    np.testing.assert_allclose(np.sqrt(squared.astype(np.float64)), 0.1, atol=tol)
    assert np.all(separation > 0)
    turned = np.array(turn) >= 1e-2  # the middle, unique once turned; nearer parallel, rounding rules
    np.testing.assert_allclose(tau[turned], 0.5, atol=1e4 * tol)


def test_the_posture_kernel_under_differentiation_has_its_values(cases):
    """Differentiated, the posture kernel's escape angles (spatial.posture._fast_pair) are its
    array form's, values too: the same distance and angles as the plain kernel's but for
    rounding (the angles where the closest point is unique)."""
    from jaxposture.spatial import contact, posture

    p0, p1, polyhedra, shapes, out = cases
    n = 1024
    tilt = np.random.default_rng(6).normal(size=(n, 3))
    tilt /= np.linalg.norm(tilt, axis=1, keepdims=True)
    batch = as_dtype(g.pad_polyhedra(polyhedra[:n], **PAD), np.float64)
    rows = jax.vmap(contact.rows)(batch)

    def angles(a, b, axis, obstacle, row):
        return posture._fast_pair(b, b - a, axis, obstacle, row, True, 0.0, 100.0, 0.1, None)

    def differentiated(a, b, axis, obstacle, row):
        return jax.jvp(lambda x: angles(x, b, axis, obstacle, row), (a,), (jnp.ones(3),))[0]

    inputs = (jnp.asarray(p0[:n]), jnp.asarray(p1[:n]), jnp.asarray(tilt), batch, rows)
    (plain, d), (primal, d_primal) = (jax.jit(jax.vmap(f))(*inputs) for f in (angles, differentiated))
    np.testing.assert_allclose(d_primal, d, atol=1e-12, rtol=0)
    unique = (out["sd"][:n] > 0) & (kinds(n) != 5) & (np.linalg.norm(p1[:n] - p0[:n], axis=1) > 0)
    np.testing.assert_allclose(np.asarray(primal)[unique], np.asarray(plain)[unique], atol=1e-9, rtol=0)
    assert unique.sum() > 300
