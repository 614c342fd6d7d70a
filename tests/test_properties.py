"""Hypothesis properties: control steps and loss gradients over random valid scenes, the fast
distance paths at degenerate contacts, and the invariances of the distances.

Compilation is the cost here (XLA needs seconds to tens of seconds per program that differentiates
the distance code), so every property runs a few fixed shapes, each compiled once on its first
example and reused by the rest:

* scenes: 6 links, two polygon slots of 4 vertices, 20 steps, float64: the control-step
  programs of test_singular.py and the loss gradient of test_singular.py and test_tune.py, so
  that a process running several of these files compiles each once;
* degenerate contacts: one polygon of 4 vertices (a quadrilateral, or a triangle with a padding
  vertex), a batch of 10 segments;
* invariances: polygons of 3, 4 and 5 vertices and their padding to 6.
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import shapely
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import jaxposture as jp
from jaxposture import config, tune
from jaxposture.planar import geometry

F64 = jnp.float64
LINKS = 6
STEPS = 20
VERTICES = 4  # per polygon slot in the scenes, and in the degenerate-contact batch
SLOTS = 2
STEP_TOL = 1e-12  # |Δθ_i| ≤ bound and θ within its limits: float64 rounding of θ + Δθ - θ

_step = jax.jit(jp.posture_step, static_argnames="method")


def _all_finite(tree) -> bool:
    return all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree.leaves(tree))


# ------------------------------------------------------------------------ random polygons


def _convex(draw, count, size, centre):
    """A convex polygon of ``count`` vertices on a jittered ellipse, in a random winding. The
    angular gaps are at least 0.3 / (count - 1 + 0.3) of a turn, so no vertex is near-collinear."""
    gaps = np.array(draw(st.lists(st.floats(0.3, 1.0), min_size=count, max_size=count)))
    angles = draw(st.floats(0, 2 * np.pi)) + 2 * np.pi * np.cumsum(gaps) / gaps.sum()
    radii = np.array([draw(st.floats(0.4, 1.0)), draw(st.floats(0.4, 1.0))]) * size
    tilt = draw(st.floats(0, np.pi))
    rotation = np.array([[np.cos(tilt), -np.sin(tilt)], [np.sin(tilt), np.cos(tilt)]])
    vertices = (np.stack([np.cos(angles), np.sin(angles)], 1) * radii) @ rotation.T + centre
    return vertices[::-1] if draw(st.booleans()) else vertices


# --------------------------------------------------- (a) control steps and loss gradients


@st.composite
def scenarios(draw):
    """A scenario that config.parse accepts (so: valid), drawn wide: any pose, obstacles
    anywhere but on the base (possibly on the arm: penetration is a valid start), any path
    within reach, any controller values the file allows, and joint limits around the start
    that are tight (margins from 0°, the start on its limit, to 30°) or wide (±720°)."""
    lengths = np.array(draw(st.lists(st.floats(0.5, 1.5), min_size=LINKS, max_size=LINKS)))
    reach = float(lengths.sum())
    angles = np.array(draw(st.lists(st.floats(-170, 170), min_size=LINKS, max_size=LINKS)))
    phi = np.radians(np.cumsum(angles))
    tip = np.array([np.sum(lengths * np.cos(phi)), np.sum(lengths * np.sin(phi))])
    waypoints = [tip.tolist()]
    for _ in range(draw(st.integers(1, 2))):
        r, a = draw(st.floats(0.05, 0.98)) * reach, draw(st.floats(0, 2 * np.pi))
        waypoints.append([r * math.cos(a), r * math.sin(a)])
    obstacles = []
    for _ in range(draw(st.integers(1, SLOTS))):
        r, a = draw(st.floats(0.3, 1.2)) * reach, draw(st.floats(0, 2 * np.pi))
        centre = np.array([r * math.cos(a), r * math.sin(a)])
        vertices = _convex(draw, draw(st.integers(3, VERTICES)), draw(st.floats(0.2, 1.2)), centre)
        velocity = [draw(st.floats(-1, 1)), draw(st.floats(-1, 1))]
        obstacles.append({"vertices": vertices.tolist(), "velocity": velocity})
    margin = st.one_of(st.just(0.0), st.floats(0.0, 30.0))
    if draw(st.booleans()):
        low, high = np.array([draw(margin) for _ in angles]), np.array([draw(margin) for _ in angles])
        high = np.where(low + high == 0, 1.0, high)
        limits = np.stack([angles - low, angles + high], axis=1)
    else:
        limits = np.tile([-720.0, 720.0], (LINKS, 1))
    data = {
        "arm": {
            "lengths": lengths.tolist(),
            "initial_angles_deg": angles.tolist(),
            "link_radius": draw(st.sampled_from([0.0, 0.05])),
            "joint_limits_deg": limits.tolist(),
        },
        "controller": {
            "safe_distance": draw(st.floats(0.05, 2.0)),
            "rotation_step_deg": draw(st.floats(0.5, 30.0)),
            "null_space_gain": draw(st.floats(0.0, 3.0)),
            "tracking_gain": draw(st.floats(0.2, 2.0)),
            "damping": draw(st.floats(1e-3, 0.2)),
            "max_joint_step_deg": draw(st.floats(0.5, 10.0)),
        },
        "path": {"waypoints": waypoints, "steps": STEPS},
        "obstacles": obstacles,
    }
    try:
        return config.parse(data)
    except config.ConfigError:  # e.g. the base inside a polygon
        assume(False)


def _build(scenario, theta0, limits=True):
    """The scenario's Scene (float64, padded to the shared shape) started from ``theta0``."""
    if not limits:
        scenario = dataclasses.replace(scenario, joint_limits=None)
    scene = config.build_scene(scenario, F64, num_vertices=VERTICES, num_polygons=SLOTS)
    return dataclasses.replace(scene, theta0=jnp.asarray(theta0, F64))


@settings(max_examples=30, deadline=None)
@given(scenario=scenarios(), data=st.data())
def test_a_control_step_and_the_loss_gradient_are_finite_and_within_bounds(scenario, data):
    """One step of every method from the scene's start, or from a random configuration within
    the limits (endpoints included), toward the scene's first target: θ', z, Δθ and ẋ_e finite;
    |Δθ_i| ≤ max_joint_step (+1e-12); θ' within the joint limits (+1e-12). Then the tuning loss
    over the 20-step episode from that configuration (no limits: the shape test_tune.py compiles)
    and its gradient with respect to d_s, Δω, the null-space gain, the tracking gain and the
    damping (tune's unconstrained values; softplus and sigmoid have finite, non-zero slopes)."""
    low, high = scenario.joint_limits[:, 0], scenario.joint_limits[:, 1]
    if data.draw(st.booleans(), label="random configuration"):
        u = np.array(data.draw(st.lists(st.sampled_from([0.0, 1.0]) | st.floats(0, 1), min_size=LINKS, max_size=LINKS)))
        span_low, span_high = np.maximum(low, -np.pi), np.minimum(high, np.pi)
        theta = span_low + u * (span_high - span_low)
    else:
        theta = scenario.initial_angles
    scene = _build(scenario, theta)
    params = config.build_params(scenario, F64)
    bound = float(params.max_joint_step)
    vertices, active = scene.obstacles.vertices, scene.obstacles.active
    for method in jp.METHODS:
        own = config.build_params(scenario.with_controller(method=method), F64)  # its own settings
        theta_next, info = _step(
            scene.arm, vertices, active, scene.theta0, scene.targets[0], scene.targets[1], own, method
        )
        assert _all_finite((theta_next, info)), method
        assert float(jnp.max(jnp.abs(info.joint_step))) <= bound + STEP_TOL, method
        assert np.all(np.asarray(theta_next) >= low - STEP_TOL) and np.all(np.asarray(theta_next) <= high + STEP_TOL), (
            method
        )

    scenes = jax.tree.map(lambda x: x[None], _build(scenario, theta, limits=False))
    value, grad = tune.loss_and_grad(
        tune.to_raw(params), scenes, params, params.safe_distance, tune.Weights(), "posture"
    )
    assert np.isfinite(float(value))
    assert _all_finite(grad), grad


# ----------------------------------------------------- (b) degenerate contacts, fast paths

KINDS = (
    "vertex_outward",  # an endpoint on a vertex, the segment leaving through its normal cone: touching
    "vertex_inward",  # an endpoint on a vertex, the segment pointing inside: penetrating
    "tangent_at_vertex",  # through a vertex along a supporting line: touching only there
    "along_edge",  # on an edge's line, from before its start to beyond its end or within it
    "point_on_vertex",  # zero length, on a vertex
    "point_on_edge",  # zero length, on an edge
    "point_inside",  # zero length, inside
    "inside",  # both endpoints inside
    "point_outside",  # zero length, outside
    "edge_itself",  # exactly an edge, end to end
)
TOUCHING = {"vertex_outward", "tangent_at_vertex", "along_edge", "point_on_vertex", "point_on_edge", "edge_itself"}
CONTACT_TOL = 1e-9  # |signed distance| of constructed touching cases: rounding of O(1) coordinates


def _fast_values(p0, p1, vertices):
    """signed_distance and the five escape_terms."""
    return (geometry.signed_distance(p0, p1, vertices), *geometry.escape_terms(p0, p1, vertices))


def _fast_gradients(p0, p1, vertices):
    """escape_terms, and the gradient of a fixed positive combination of its five outputs with
    respect to p0, p1 and the vertices: finite iff every partial derivative is (barring exact
    cancellation), in one reverse pass instead of a Jacobian. Its signed distance is
    signed_distance's expression, where(sep > 0, sqrt(best), sep) on the same _contact, so
    this is signed_distance's gradient too; differentiating both would double the compile."""

    def combined(a, b, v):
        return sum(w * x for w, x in zip((0.7, 0.9, 1.1, 0.8, 1.2), geometry.escape_terms(a, b, v)))

    return geometry.escape_terms(p0, p1, vertices), jax.grad(combined, argnums=(0, 1, 2))(p0, p1, vertices)


_values_batch = jax.jit(jax.vmap(_fast_values, in_axes=(0, 0, None)))
_gradients_batch = jax.jit(jax.vmap(_fast_gradients, in_axes=(0, 0, None)))


@st.composite
def contact_polygons(draw):
    """A quadrilateral, or a triangle padded to 4 by repeating its last vertex and rolled so the
    repeat sits anywhere; either winding. Returns (padded (4, 2), distinct vertices (m, 2))."""
    count = draw(st.integers(3, VERTICES))
    vertices = _convex(
        draw, count, draw(st.floats(0.5, 2.0)), np.array([draw(st.floats(-2, 2)), draw(st.floats(-2, 2))])
    )
    padded = np.concatenate([vertices, np.repeat(vertices[-1:], VERTICES - count, axis=0)])
    return np.roll(padded, draw(st.integers(0, VERTICES - 1)), axis=0), vertices


def _contact_segment(kind, vertices, draw):
    """A segment of ``kind`` (see KINDS) against the distinct vertices (m, 2)."""
    m = len(vertices)
    i = draw(st.integers(0, m - 1))
    a, b, before = vertices[i], vertices[(i + 1) % m], vertices[i - 1]
    inward = vertices.mean(axis=0) - a
    length = draw(st.floats(0.05, 3.0))
    # The vertex's normal cone lies between the outward normals of its two edges.
    winding = np.sign((b - a)[0] * inward[1] - (b - a)[1] * inward[0])  # +1 counter-clockwise
    n_before = winding * np.array([(a - before)[1], -(a - before)[0]])
    n_after = winding * np.array([(b - a)[1], -(b - a)[0]])
    w = draw(st.floats(0, 1))
    cone = w * n_before / np.linalg.norm(n_before) + (1 - w) * n_after / np.linalg.norm(n_after)
    if kind == "vertex_outward":
        return a, a + length * cone
    if kind == "vertex_inward":
        return a, a + min(length, 0.9) * inward
    if kind == "tangent_at_vertex":  # perpendicular to a direction inside the normal cone
        tangent = np.array([-cone[1], cone[0]])
        return a - draw(st.floats(0.01, 2.0)) * tangent, a + draw(st.floats(0.01, 2.0)) * tangent
    if kind == "along_edge":  # overlapping the edge at least at its middle
        s, u = draw(st.floats(-0.5, 0.5)), draw(st.floats(0.5, 1.5))
        s, u = (u, s) if draw(st.booleans()) else (s, u)
        return a + s * (b - a), a + u * (b - a)
    if kind == "point_on_vertex":
        return a, a.copy()
    if kind == "point_on_edge":
        p = a + w * (b - a)
        return p, p.copy()
    if kind in ("point_inside", "inside"):
        weights = np.array(draw(st.lists(st.floats(0.05, 1), min_size=2 * m, max_size=2 * m))).reshape(2, m)
        p, q = (weights / weights.sum(axis=1, keepdims=True)) @ vertices
        return (p, p.copy()) if kind == "point_inside" else (p, q)
    if kind == "point_outside":
        p = a + draw(st.floats(0.01, 3.0)) * cone
        return p, p.copy()
    assert kind == "edge_itself"
    return a, b


@settings(max_examples=25, deadline=None)
@given(polygon=contact_polygons(), data=st.data())
def test_fast_paths_are_finite_with_finite_gradients_at_degenerate_contacts(polygon, data):
    """Touching a vertex, lying along an edge, zero length (on a vertex, on an edge, inside,
    outside), fully inside: signed_distance and all of escape_terms finite, and their gradient
    with respect to both endpoints and the vertices finite. Values checked too: the two paths
    agree (1e-12), the escape normal is a unit vector away from contact (1e-9), touching cases are within
    CONTACT_TOL of 0, a point's signed distance is shapely's (to the boundary, negative inside;
    1e-9), and segments inside are strictly negative."""
    padded, vertices = polygon
    segments = [_contact_segment(kind, vertices, data.draw) for kind in KINDS]
    p0 = jnp.asarray(np.array([s[0] for s in segments]), F64)
    p1 = jnp.asarray(np.array([s[1] for s in segments]), F64)
    padded = jnp.asarray(padded, F64)
    values, gradients = _gradients_batch(p0, p1, padded)
    assert _all_finite(values) and _all_finite(gradients)
    # The values from a program without the gradient (see the xfail below for why).
    signed, d, hx, hy, nx, ny = map(np.asarray, _values_batch(p0, p1, padded))
    np.testing.assert_allclose(values[0], signed, atol=1e-12)  # the same distance either way
    np.testing.assert_allclose(d, signed, atol=1e-12)  # escape_terms' distance is signed_distance
    # Away from contact the escape normal is a unit vector; within rounding noise of contact it
    # may not be (the two xfail tests below), so it is not checked there.
    clear = np.abs(signed) > CONTACT_TOL
    assert clear.sum() >= 3  # inside, point_inside, point_outside at least
    np.testing.assert_allclose(np.hypot(nx, ny)[clear], 1.0, atol=1e-9)
    shape = shapely.Polygon(vertices)
    for j, kind in enumerate(KINDS):
        if kind in TOUCHING:
            assert abs(float(signed[j])) <= CONTACT_TOL, (kind, float(signed[j]))
        if kind == "vertex_inward":
            assert float(signed[j]) <= CONTACT_TOL, kind
        if kind == "inside":
            assert float(signed[j]) < 0, kind
        if kind.startswith("point_"):
            point = shapely.Point(np.asarray(p0[j]))
            boundary = shape.exterior.distance(point)
            expected = -boundary if shape.covers(point) else boundary
            assert abs(float(signed[j]) - expected) <= 1e-9, (kind, float(signed[j]), expected)


def test_escape_normal_of_a_segment_along_an_edge_is_the_edge_normal():
    """Hypothesis's find: a triangle's edge 0 is the line x = -0.625 (up to rounding); the
    segment lies on that line, beyond both ends of the edge. The full function's normal is the
    edge's outward normal (-1, 0); escape_terms gives the same direction (documented: "as
    signed_segment_polygon_distance where separated"; a regression test: it was |n| = 5.28)."""
    triangle = np.array(
        [
            [-0.6249999999999998, 0.5412658773652742],
            [-0.6250000000000006, -0.541265877365274],
            [1.25, -1.5308084989341916e-16],
            [1.25, -1.5308084989341916e-16],
        ]
    )
    p0 = np.repeat([[-0.6249999999999991, 1.5412658773652743]], len(KINDS), axis=0)
    p1 = np.repeat([[-0.6250000000000012, -1.4587341226347257]], len(KINDS), axis=0)
    signed, _, _, _, nx, ny = _values_batch(jnp.asarray(p0), jnp.asarray(p1), jnp.asarray(triangle))
    assert abs(float(signed[0])) <= CONTACT_TOL  # touching, up to rounding
    np.testing.assert_allclose(np.stack([nx, ny], axis=1), np.tile([-1.0, 0.0], (len(KINDS), 1)), atol=1e-9)


@pytest.mark.xfail(
    strict=False,
    reason=(
        "geometry.escape_terms: at a tie between separating axes (a point exactly on a vertex) the normal's "
        "x and y can come from different axes when the values are compiled together with their gradient, "
        "batched: |normal| = 1.32 here. Depends on XLA's fusion, hence not strict."
    ),
)
def test_escape_normal_is_a_unit_vector_where_two_axes_tie_in_a_program_with_its_gradient():
    """A zero-length segment exactly on a vertex of a padded triangle: the escape axes of both
    edges at the vertex tie at gap 0. Computed on their own the normal is one of the two edge
    normals; computed by the same program as the gradient (the way a differentiated control
    step computes it) it is half of each. The values are the batch of the program above (no
    further compile)."""
    angles = 2 * np.pi * np.arange(1, 4) / 3
    triangle = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    padded = jnp.asarray(np.concatenate([triangle, triangle[-1:]]), F64)
    points = jnp.asarray(np.repeat(triangle[:1], len(KINDS), axis=0), F64)
    alone = _values_batch(points, points, padded)
    np.testing.assert_allclose(np.hypot(alone[4], alone[5]), 1.0, atol=1e-12)  # passes: one edge normal
    (_, _, _, nx, ny), _ = _gradients_batch(points, points, padded)
    np.testing.assert_allclose(np.hypot(nx, ny), 1.0, atol=1e-9)  # fails: 1.3228756555322954


# ----------------------------------------------------------- (c) distance invariances

INVARIANCE_TOL = 1e-9  # relative to 1 + the largest coordinate (translations reach 50)
PADDED = 6  # polygons of 3–5 vertices padded to 6


def _distances(p0, p1, vertices):
    """The unsigned distance, the signed one (full witnesses) and the fast signed one."""
    unsigned, _, _ = geometry.segment_polygon_distance(p0, p1, vertices)
    signed, _, _, _ = geometry.signed_segment_polygon_distance(p0, p1, vertices)
    return jnp.stack([unsigned, signed, geometry.signed_distance(p0, p1, vertices)])


_distance_batch = jax.jit(jax.vmap(_distances))


@st.composite
def invariance_cases(draw):
    """A polygon of 3–5 vertices and four segments: anywhere (mostly separated), crossing it,
    inside it (penetrating) and from inside to outside."""
    count = draw(st.integers(3, 5))
    vertices = _convex(
        draw, count, draw(st.floats(0.5, 2.0)), np.array([draw(st.floats(-2, 2)), draw(st.floats(-2, 2))])
    )

    def inner():
        weights = np.array(draw(st.lists(st.floats(0.05, 1), min_size=count, max_size=count)))
        return weights @ vertices / weights.sum()

    def anywhere():
        return np.array([draw(st.floats(-5, 5)), draw(st.floats(-5, 5))])

    centre = vertices.mean(axis=0)
    through = draw(st.floats(0, 2 * np.pi))
    direction = 4.0 * np.array([math.cos(through), math.sin(through)])
    segments = [
        (anywhere(), anywhere()),
        (centre - direction, centre + direction),
        (inner(), inner()),
        (inner(), anywhere() + 3 * direction),
    ]
    return vertices, segments


def _rigid(points, angle, shift):
    c, s = math.cos(angle), math.sin(angle)
    return points @ np.array([[c, s], [-s, c]]) + shift  # row vectors: R p + t


@settings(max_examples=30, deadline=None)
@given(case=invariance_cases(), data=st.data())
def test_distances_are_invariant_under_reordering_padding_and_rigid_motion(case, data):
    """Unsigned, signed and fast signed distance unchanged (to INVARIANCE_TOL × (1 + largest
    coordinate)) by a cyclic shift of the vertices, reversing the winding, both, padding with
    repeats of the last vertex (then rolled, so the repeats sit anywhere) and a rotation plus
    translation of segment and polygon together. The inside segment penetrates (< 0), so the
    signed invariances are checked on a penetrating case in every example."""
    vertices, segments = case
    count = len(vertices)
    shift = data.draw(st.integers(1, count - 1), label="shift")
    angle = data.draw(st.floats(0, 2 * np.pi), label="angle")
    offset = np.array([data.draw(st.floats(-50, 50)), data.draw(st.floats(-50, 50))])
    roll = data.draw(st.integers(1, PADDED - 1), label="padding roll")
    padded = np.concatenate([vertices, np.repeat(vertices[-1:], PADDED - count, axis=0)])
    same_size = {  # variant: (polygon, motion applied to the segment)
        "original": (vertices, None),
        "shifted": (np.roll(vertices, shift, axis=0), None),
        "reversed": (vertices[::-1], None),
        "reversed_shifted": (np.roll(vertices[::-1], shift, axis=0), None),
        "rigid": (_rigid(vertices, angle, offset), (angle, offset)),
    }
    padded_variants = {"padded": padded, "padded_rolled": np.roll(padded, roll, axis=0)}
    p0 = np.array([s[0] for s in segments])
    p1 = np.array([s[1] for s in segments])
    k = len(segments)

    def evaluate(polygons, motions):
        a = np.concatenate([p0 if m is None else _rigid(p0, *m) for m in motions])
        b = np.concatenate([p1 if m is None else _rigid(p1, *m) for m in motions])
        v = np.concatenate([np.repeat(poly[None], k, axis=0) for poly in polygons])
        return np.asarray(_distance_batch(jnp.asarray(a, F64), jnp.asarray(b, F64), jnp.asarray(v, F64))).reshape(
            len(polygons), k, 3
        )

    results = evaluate([v for v, _ in same_size.values()], [m for _, m in same_size.values()])
    results = dict(zip(same_size, results))
    results.update(zip(padded_variants, evaluate(list(padded_variants.values()), [None, None])))
    reference = results["original"]
    scale = 1.0 + max(np.abs(p0).max(), np.abs(p1).max(), np.abs(vertices).max(), np.abs(offset).max() + 10)
    assert np.all(np.isfinite(reference))
    assert reference[2, 1] < 0 and reference[2, 2] < 0 and reference[2, 0] == 0  # inside: penetrating
    assert reference[1, 0] == 0  # the crossing segment meets it
    for name, values in results.items():
        np.testing.assert_allclose(values, reference, atol=INVARIANCE_TOL * scale, rtol=0, err_msg=name)
    # The unsigned distance is the signed one clamped at 0 (two independent code paths).
    np.testing.assert_allclose(reference[:, 0], np.maximum(reference[:, 1], 0), atol=1e-12)
