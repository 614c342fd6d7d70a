"""The control step's fast geometry paths agree with the full signed distance."""

import jax
import jax.numpy as jnp
import numpy as np
from shapely.geometry import LineString, MultiPoint, Point, Polygon

from jaxposture.planar import geometry


def _pairs(n=3000, seed=0):
    rng = np.random.default_rng(seed)
    polys = []
    for _ in range(n):
        hull = np.asarray(MultiPoint(rng.normal(size=(rng.integers(3, 9), 2))).convex_hull.exterior.coords)[:-1]
        hull = hull[::-1] if rng.random() < 0.5 else hull
        polys.append(np.concatenate([hull, np.repeat(hull[-1:], 8 - len(hull), 0)]))
    p0 = rng.normal(size=(n, 2)) * 1.5
    p1 = p0 + rng.normal(size=(n, 2))
    p1[:100] = p0[:100]  # points
    return jnp.asarray(p0), jnp.asarray(p1), jnp.asarray(np.array(polys))


def test_signed_distance_and_escape_terms_match_the_full_function():
    p0, p1, V = _pairs()
    d, h, k, normal = jax.jit(jax.vmap(geometry.signed_segment_polygon_distance))(p0, p1, V)
    fast = jax.jit(jax.vmap(geometry.signed_distance))(p0, p1, V)
    np.testing.assert_allclose(fast, d, atol=1e-12)  # float64
    ed, hx, hy, nx, ny = jax.jit(jax.vmap(geometry.escape_terms))(p0, p1, V)
    np.testing.assert_allclose(ed, d, atol=1e-12)
    sep = np.asarray(d > 1e-9)
    assert sep.sum() > 1000 and (~sep).sum() > 300  # both regimes are exercised
    np.testing.assert_allclose(np.stack([hx, hy], -1)[sep], np.asarray(h)[sep], atol=1e-12)
    np.testing.assert_allclose(np.stack([nx, ny], -1), normal, atol=1e-9)
    # Overlapping: h is a point the segment and the polygon share (host arrays: no dispatch per index).
    hx, hy, p0, p1, V = map(np.asarray, (hx, hy, p0, p1, V))
    for i in np.flatnonzero(~sep)[:300]:
        point = Point(float(hx[i]), float(hy[i]))
        seg = LineString([p0[i], p1[i]]) if not np.allclose(p0[i], p1[i]) else Point(p0[i])
        assert seg.distance(point) < 1e-9 and Polygon(np.asarray(V[i])).distance(point) < 1e-9


@jax.jit
def _contact_gradients(a, b, square):
    """Both fast paths' gradients wrt (p0, p1, vertices), as one program: one compile serves
    every case (op-by-op eager dispatch compiled each primitive separately)."""
    return (
        jax.grad(geometry.signed_distance, argnums=(0, 1, 2))(a, b, square),
        jax.grad(lambda *x: sum(geometry.escape_terms(*x)), argnums=(0, 1, 2))(a, b, square),
    )


def test_fast_paths_have_finite_gradients_at_contact():
    square = jnp.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    cases = [([1.0, 0.5], [2.0, 0.5]), ([0.5, 0.5], [0.5, 0.5]), ([1.0, 1.0], [2.0, 2.0]), ([0.2, 0.5], [1.5, 0.5])]
    for a, b in cases:
        for grads in _contact_gradients(jnp.asarray(a), jnp.asarray(b), square):
            assert len(grads) == 3 and all(np.all(np.isfinite(g)) for g in grads)
